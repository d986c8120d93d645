"""How a trained policy deploys on edited scenes: resized obstacles (deploy.RESIZE_GAIN measured)
and other speeds.

usage: python benchmarks/deploy_edits.py PRESET[@v_r] [N_SEEDS] [GAINS]

Trains N seeds (default 20) on PRESET, then deploys each seed's policy (deploy.what_if, no
retraining) on the preset with every obstacle's radius scaled by 0.6, 1.3, 1.6 and 2, and with
the robot's radius changed by +0.5 and -0.3 m. For each resize_gain of GAINS (comma-separated,
default 0,1,2,2.5: 0 is the trained field of the centre distance, 2.5 the default; a shrunk ring
keeps the trained field whatever the gain) it prints the
successes, the lowest min clearance over the seeds [m] and the median J_e. Then the same for
the preset at v_r = 0.5, 0.7, 1.3, 1.6 and 2.0 m/s (the leader's speed; nothing resized), and,
on a preset with one obstacle, with a second obstacle added beside it (deploy.map_obstacles:
the added one takes the trained obstacle's eta_o, its field moved out when it is bigger).
"""
import dataclasses
import sys

import numpy as np

from pdhp_lab.deploy import Trained, what_if
from pdhp_lab.learn import Learner
from pdhp_lab.scenario_io import resolve_scenario

EDITS = [("r_o x 0.6", 0.6, 0.0), ("r_o x 1.3", 1.3, 0.0), ("r_o x 1.6", 1.6, 0.0), ("r_o x 2", 2.0, 0.0),
         ("robot +0.5 m", 1.0, 0.5), ("robot -0.3 m", 1.0, -0.3)]


def main(argv: list[str]) -> None:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return
    preset, _, v = argv[0].partition("@")
    N = int(argv[1]) if len(argv) > 1 else 20
    gains = [float(g) for g in (argv[2] if len(argv) > 2 else "0,1,2,2.5").split(",")]
    sc = resolve_scenario(preset)
    if v:
        sc = dataclasses.replace(sc, v_r=float(v))
    L = Learner(sc, "pdhp", seeds=range(N))
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    trained = [Trained.from_result("pdhp", sc, L.weights(j), L.variant) for j in range(N)]
    origin = tuple(range(len(sc.obstacles)))
    print(f"{preset} at {sc.v_r} m/s, {N} seeds: successes, lowest clearance [m], median J_e per resize_gain")
    for name, f, dr in EDITS:
        edited = dataclasses.replace(
            sc, obstacles=tuple(dataclasses.replace(o, radius=o.radius * f) for o in sc.obstacles),
            robot=dataclasses.replace(sc.robot, radius=sc.robot.radius + dr))
        cols = []
        for g in gains:
            ms = [what_if(t, edited, origin, resize_gain=g).metrics for t in trained]
            cols.append(f"{g:g}: {sum(m['success'] for m in ms)}/{N}, {min(m['min_clearance_m'] for m in ms):.2f}, "
                        f"{np.median([m['J_e'] for m in ms]):.2f}")
        print(f"  {name:13s} " + " | ".join(cols), flush=True)
    print("at other speeds: successes, lowest clearance [m], median J_e, median final error [m]")
    for v_r in (0.5, 0.7, 1.3, 1.6, 2.0):
        ms = [what_if(t, dataclasses.replace(sc, v_r=v_r), origin).metrics for t in trained]
        print(f"  v_r {v_r:.1f} m/s   {sum(m['success'] for m in ms)}/{N}, "
              f"{min(m['min_clearance_m'] for m in ms):.2f}, {np.median([m['J_e'] for m in ms]):.2f}, "
              f"{np.median([m['final_tracking_error_m'] for m in ms]):.3f}", flush=True)
    if len(sc.obstacles) != 1:
        return
    print("a second obstacle added (dx, dy from the first [m], r_o [m]): successes, lowest clearance, median J_e")
    o = sc.obstacles[0]
    for dx, dy, r_o in ((8, 0, 1.0), (10, 0, 1.0), (10, 1.0, 1.0), (10, -1.0, 1.0), (12, 0.5, 1.5), (15, 0, 0.7),
                        (-10, 0, 1.0), (8, 1.5, 1.0)):
        two = dataclasses.replace(sc, obstacles=(o, dataclasses.replace(o, x=o.x + dx, y=o.y + dy, radius=r_o)))
        ms = [what_if(t, two, (0, None)).metrics for t in trained]
        print(f"  {dx:+4.0f} {dy:+4.1f} {r_o:3.1f}   {sum(m['success'] for m in ms)}/{N}, "
              f"{min(m['min_clearance_m'] for m in ms):.2f}, {np.median([m['J_e'] for m in ms]):.2f}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
