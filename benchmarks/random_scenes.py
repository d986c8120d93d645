"""P-DHP on random scenes nobody tuned for.

Two suites:

* legacy (the positional form, as quoted in docs/algorithm.md): straight or spline paths, 1-3
  obstacles with a random lateral offset (|offset| <= 1.5 m, so each one blocks the path),
  radius 0.5-1.3 m, spaced >= 13 m along the path, robot r 0.8-1.3 m starting 1 m off the path,
  v_r in {1, 1.3, 1.6}:

      python benchmarks/random_scenes.py N_SCENES N_SEEDS ['VARIANT_JSON'] [SCENE_SEED]

* categories (issue "Avoidance that wins"; the generator is ``pdhp_lab.scenes``, which
  documents the 22 categories, and ``pdhp-lab reproduce`` runs the same suite): one line per
  scene into --out (JSON lines), then a table per category:

      python benchmarks/random_scenes.py --categories SCENES_PER_CATEGORY N_SEEDS
             [--variant JSON] [--params JSON] [--seed S] [--out FILE]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace

import numpy as np

from pdhp_lab.config import Obstacle, Robot, Scenario
from pdhp_lab.learn import Learner, Variant
from pdhp_lab.paths import LinePath, SplinePath
from pdhp_lab.scenes import category_scenes, category_table, run_scenes, speed_table

# -- the legacy suite ---------------------------------------------------------------------
def scene(rng, i):
    if i % 2 == 0:
        path = LinePath(length_m=float(rng.uniform(45, 70)))
    else:
        xs = np.linspace(0, float(rng.uniform(50, 70)), 6)
        ys = np.concatenate([[0.0], rng.uniform(-3, 3, 5)])
        path = SplinePath(waypoints=tuple((float(x), float(y)) for x, y in zip(xs, ys)))
    L = path.length
    n = int(rng.integers(1, 4))
    s = np.sort(rng.uniform(12, L - 15, n))
    s = s[np.concatenate([[True], np.diff(s) >= 13])]
    pts, heading, _ = path.sample(s)
    obs = []
    for p, h in zip(np.atleast_2d(pts), np.atleast_1d(heading)):
        off = float(rng.uniform(-1.5, 1.5))
        obs.append(Obstacle(x=float(p[0] - off * np.sin(h)), y=float(p[1] + off * np.cos(h)),
                            radius=float(rng.uniform(0.5, 1.3))))
    r = float(rng.uniform(0.8, 1.3))
    return Scenario(name=f"random-{i}", path=path, obstacles=tuple(obs),
                    robot=Robot(radius=r, x=0.0, y=-1.0), v_r=float(rng.choice([1.0, 1.3, 1.6])))


def train(sc: Scenario, n_seeds: int, V: Variant) -> list[dict]:
    L = Learner(sc, "pdhp", seeds=range(n_seeds), variant=V)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    return L.result().metrics


def run_categories(args) -> int:
    V = replace(Variant(), **json.loads(args.variant))
    params = json.loads(args.params)
    scenes = [(cat, sc.with_params(**params) if params else sc) for cat, sc in category_scenes(args.categories, args.seed)]
    out = open(args.out, "w") if args.out else None
    t0 = time.perf_counter()

    def on_scene(i, row):
        if out:
            out.write(json.dumps(row) + "\n")
            out.flush()
        if (i + 1) % 50 == 0:
            print(f"{i + 1}/{len(scenes)} scenes, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)

    try:
        rows = run_scenes(scenes, args.seeds, V, on_scene)
    finally:
        if out:
            out.close()
    print(category_table(rows))
    print()
    print(speed_table(rows))
    print(f"\n{len(scenes)} scenes x {args.seeds} seeds in {time.perf_counter() - t0:.0f} s "
          f"(scene seed {args.seed}, variant {args.variant}, params {args.params})")
    return 0


def run_legacy(argv) -> int:
    if len(argv) < 2 or not (argv[0].isdigit() and argv[1].isdigit()):
        print(__doc__)
        return 0 if argv[:1] in (["-h"], ["--help"]) else 2
    n_sc, n_seeds = int(argv[0]), int(argv[1])
    V = replace(Variant(), **(json.loads(argv[2]) if len(argv) > 2 else {}))
    rng = np.random.default_rng(int(argv[3]) if len(argv) > 3 else 12345)
    tot = 0
    for i in range(n_sc):
        sc = scene(rng, i)
        ms = train(sc, n_seeds, V)
        ok = sum(m["success"] for m in ms)
        tot += ok
        print(json.dumps({"scene": i, "path": sc.path.type, "length": round(sc.path.length, 1), "v_r": sc.v_r,
                          "r": round(sc.robot.radius, 2),
                          "obstacles": [[round(o.x, 2), round(o.y, 2), round(o.radius, 2)] for o in sc.obstacles],
                          "success": ok, "N": n_seeds, "collided": sum(m["collided"] for m in ms),
                          "final_err_ok": sum(m["final_tracking_error_m"] < 0.1 for m in ms),
                          "diverged": sum(m["diverged"] for m in ms),
                          "min_clear": round(min(m["min_clearance_m"] for m in ms), 2)}), flush=True)
    print("total", tot, "/", n_sc * n_seeds)
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--categories" not in argv:
        return run_legacy(argv)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--categories", type=int, required=True, metavar="SCENES_PER_CATEGORY")
    ap.add_argument("seeds", type=int)
    ap.add_argument("--variant", default="{}", help="Variant fields as JSON")
    ap.add_argument("--params", default="{}", help="Params fields as JSON, for every scene (e.g. '{\"detect_half_angle_deg\": 90}')")
    ap.add_argument("--seed", type=int, default=2026, help="scene seed")
    ap.add_argument("--out", help="JSON lines, one per scene")
    return run_categories(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
