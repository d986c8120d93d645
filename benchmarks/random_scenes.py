"""P-DHP on random scenes nobody tuned for.

Two suites:

* legacy (the positional form, as quoted in docs/algorithm.md): straight or spline paths, 1-3
  obstacles with a random lateral offset (|offset| <= 1.5 m, so each one blocks the path),
  radius 0.5-1.3 m, spaced >= 13 m along the path, robot r 0.8-1.3 m starting 1 m off the path,
  v_r in {1, 1.3, 1.6}:

      python benchmarks/random_scenes.py N_SCENES N_SEEDS ['VARIANT_JSON'] [SCENE_SEED]

* categories (issue "Avoidance that wins"): every combination of a path (line, arc, sine,
  spline), an obstacle layout (blocking: 1-4 obstacles offset <= 1.5 m, >= 13 m apart; slalom:
  3-4 obstacles alternately 0.5-1.0 m left and right of the path, 9-12 m apart; inside-curve:
  1-3 obstacles 0.5-1.5 m inside the path's sharpest bends) and a start (on the path, heading
  along it; or 0.5-1.5 m off it with a heading error of up to 0.3 rad), robot r 0.5-1.5 m,
  obstacle radius 0.5-1.3 m, v_r 0.5-2.0 m/s. A line has no bends, so it has no inside-curve
  layout: 22 categories. One line per scene into --out (JSON lines), then a table per category:

      python benchmarks/random_scenes.py --categories SCENES_PER_CATEGORY N_SEEDS
             [--variant JSON] [--seed S] [--out FILE]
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
from pdhp_lab.paths import ArcPath, LinePath, SinePath, SplinePath

PATHS = ("line", "arc", "sine", "spline")
LAYOUTS = ("blocking", "slalom", "inside-curve")
STARTS = ("on", "off")


def categories() -> list[tuple[str, str, str]]:
    """(path, layout, start) of every category (a line has no inside-curve layout)."""
    return [(p, lay, st) for p in PATHS for lay in LAYOUTS for st in STARTS
            if not (p == "line" and lay == "inside-curve")]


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


# -- the category suite -------------------------------------------------------------------
def random_path(rng, kind: str):
    if kind == "line":
        return LinePath(length_m=float(rng.uniform(45, 70)))
    if kind == "arc":
        r = float(rng.uniform(15, 30))
        ang = float(rng.uniform(100, 180)) * float(rng.choice([-1.0, 1.0]))
        return ArcPath(radius=r, angle_deg=ang)
    if kind == "sine":
        return SinePath(length_m=float(rng.uniform(50, 70)), amplitude=float(rng.uniform(1.5, 4.0)),
                        wavelength=float(rng.uniform(25, 40)))
    xs = np.linspace(0, float(rng.uniform(50, 70)), 6)
    ys = np.concatenate([[0.0], rng.uniform(-3, 3, 5)])
    return SplinePath(waypoints=tuple((float(x), float(y)) for x, y in zip(xs, ys)))


def _beside(path, s: float, offset: float, radius: float) -> Obstacle:
    """An obstacle ``offset`` metres left of the path (right when negative) at arc length s."""
    p, h, _ = path.sample(np.array([s]))
    return Obstacle(x=float(p[0, 0] - offset * np.sin(h[0])), y=float(p[0, 1] + offset * np.cos(h[0])),
                    radius=radius)


def obstacle_layout(rng, path, layout: str) -> tuple[list[float], list[float]]:
    """Arc lengths s and signed lateral offsets (left > 0) [m] of the layout's obstacles."""
    L = path.length
    lo, hi = 12.0, L - 12.0
    if layout == "blocking":
        n = int(rng.integers(1, 5))
        s = np.sort(rng.uniform(lo, hi, n))
        s = list(s[np.concatenate([[True], np.diff(s) >= 13])])
        return s, [float(rng.uniform(-1.5, 1.5)) for _ in s]
    if layout == "slalom":
        n = int(rng.integers(3, 5))
        gap = float(rng.uniform(9, 12))
        while n > 1 and (n - 1) * gap > hi - lo:
            n -= 1
        s0 = float(rng.uniform(lo, hi - (n - 1) * gap))
        sign = float(rng.choice([-1.0, 1.0]))
        return ([s0 + k * gap for k in range(n)],
                [sign * (-1.0) ** k * float(rng.uniform(0.5, 1.0)) for k in range(n)])
    # inside-curve: the sharpest bends, >= 13 m apart, each obstacle on the bend's inner side
    grid = np.linspace(lo, hi, 400)
    _, _, kappa = path.sample(grid)
    order = np.argsort(-np.abs(kappa))
    n = int(rng.integers(1, 4))
    s, off = [], []
    for i in order:
        if len(s) == n or abs(kappa[i]) < 1e-3:
            break
        if all(abs(grid[i] - t) >= 13 for t in s):
            s.append(float(grid[i]))
            off.append(float(np.sign(kappa[i]) * rng.uniform(0.5, 1.5)))
    return s, off


def category_scene(rng, path_kind: str, layout: str, start: str, name: str) -> Scenario:
    path = random_path(rng, path_kind)
    s, off = obstacle_layout(rng, path, layout)
    obs = tuple(_beside(path, si, oi, float(rng.uniform(0.5, 1.3))) for si, oi in zip(s, off))
    r = float(rng.uniform(0.5, 1.5))
    p0, h0, _ = path.sample(np.array([0.0]))
    x, y, th = float(p0[0, 0]), float(p0[0, 1]), float(h0[0])
    if start == "off":
        d = float(rng.uniform(0.5, 1.5)) * float(rng.choice([-1.0, 1.0]))
        x, y = x - d * np.sin(th), y + d * np.cos(th)
        th += float(rng.uniform(-0.3, 0.3))
    return Scenario(name=name, path=path, obstacles=obs, robot=Robot(radius=r, x=x, y=y, theta=th),
                    v_r=float(rng.uniform(0.5, 2.0)))


def category_scenes(per_category: int, seed: int = 2026):
    """(category, scene) pairs, ``per_category`` of each category, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for cat in categories():
        for k in range(per_category):
            out.append((cat, category_scene(rng, *cat, name=f"{'/'.join(cat)}-{k}")))
    return out


def train(sc: Scenario, n_seeds: int, V: Variant) -> list[dict]:
    L = Learner(sc, "pdhp", seeds=range(n_seeds), variant=V)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    return L.result().metrics


def summarise(rows: list[dict]) -> str:
    """A markdown table per category: scenes, trainings, successes, collisions, divergences, runs
    ending >= 0.1 m from the path's end, the median J_e of the successful runs and the median
    minimum clearance of all."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["category"], []).append(r)
    lines = ["| category (path / layout / start) | scenes | trainings | success | collided | diverged "
             "| final error ≥ 0.1 m | J_e median (successes) | min clearance median [m] |",
             "|---|---|---|---|---|---|---|---|---|"]

    def line(name, rs):
        runs = [m for r in rs for m in r["runs"]]
        ok = [m for m in runs if m["success"]]
        je = f"{np.median([m['J_e'] for m in ok]):.2f}" if ok else "—"
        cl = f"{np.median([m['min_clearance_m'] for m in runs]):.2f}"
        return (f"| {name} | {len(rs)} | {len(runs)} | {len(ok)} ({100 * len(ok) / len(runs):.1f} %) | "
                f"{sum(m['collided'] for m in runs)} | {sum(m['diverged'] for m in runs)} | "
                f"{sum(m['final_tracking_error_m'] >= 0.1 for m in runs)} | {je} | {cl} |")
    for cat in ["/".join(c) for c in categories()]:
        if cat in by:
            lines.append(line(cat, by[cat]))
    lines.append(line("**all**", rows))
    return "\n".join(lines)


def run_categories(args) -> int:
    V = replace(Variant(), **json.loads(args.variant))
    scenes = category_scenes(args.categories, args.seed)
    rows = []
    out = open(args.out, "w") if args.out else None
    t0 = time.perf_counter()
    try:
        for i, (cat, sc) in enumerate(scenes):
            ms = train(sc, args.seeds, V)
            row = {"scene": i, "category": "/".join(cat), "name": sc.name, "length": round(sc.path.length, 1),
                   "v_r": round(sc.v_r, 2), "r": round(sc.robot.radius, 2),
                   "obstacles": [[round(o.x, 2), round(o.y, 2), round(o.radius, 2)] for o in sc.obstacles],
                   "runs": [{k: m[k] for k in ("seed", "success", "collided", "diverged", "J_e",
                                               "min_clearance_m", "final_tracking_error_m")} for m in ms]}
            rows.append(row)
            if out:
                out.write(json.dumps(row) + "\n")
                out.flush()
            if (i + 1) % 50 == 0:
                print(f"{i + 1}/{len(scenes)} scenes, {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    finally:
        if out:
            out.close()
    print(summarise(rows))
    print(f"\n{len(scenes)} scenes x {args.seeds} seeds in {time.perf_counter() - t0:.0f} s "
          f"(scene seed {args.seed}, variant {args.variant})")
    return 0


def run_legacy(argv) -> int:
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
    ap.add_argument("--seed", type=int, default=2026, help="scene seed")
    ap.add_argument("--out", help="JSON lines, one per scene")
    return run_categories(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
