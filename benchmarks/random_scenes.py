"""P-DHP on random scenes nobody tuned for: straight or spline paths, 1-3 obstacles with a
random lateral offset (|offset| <= 1.5 m, so each one blocks the path), radius 0.5-1.3 m,
spaced >= 13 m along the path (non-overlapping expanded fields, as the paper assumes).

usage: python benchmarks/random_scenes.py N_SCENES N_SEEDS ['VARIANT_JSON'] [SCENE_SEED]
"""
import json
import sys
from dataclasses import replace

import numpy as np

from pdhp_lab.config import Obstacle, Robot, Scenario
from pdhp_lab.learn import Learner, Variant
from pdhp_lab.paths import LinePath, SplinePath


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


if __name__ == "__main__":
    n_sc, n_seeds = int(sys.argv[1]), int(sys.argv[2])
    V = replace(Variant(), **(json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}))
    rng = np.random.default_rng(int(sys.argv[4]) if len(sys.argv) > 4 else 12345)
    tot = 0
    for i in range(n_sc):
        sc = scene(rng, i)
        L = Learner(sc, "pdhp", seeds=range(n_seeds), variant=V)
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        ms = L.result().metrics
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
