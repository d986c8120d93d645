"""Where J_e comes from: the mean |e| components within r_d of an obstacle, P-DHP against MPC-lc.

usage: python benchmarks/error_parts.py PRESET[@v_r] [N_SEEDS]

J_e (evaluate.rollout_metrics) is the mean ||e|| over the steps with an obstacle within r_d;
this prints its value and the mean |e_x|, |e_y|, |e_theta|, |e_v|, |e_omega| over the same steps
for one MPC-lc closed loop and for P-DHP seeds 0 .. N-1 (default 3).
"""
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from phase2_sweep import scenario_at  # noqa: E402

from pdhp_lab.evaluate import obstacle_arrays, simulate  # noqa: E402
from pdhp_lab.learn import Learner  # noqa: E402
from pdhp_lab.mpc import MPCController  # noqa: E402


def parts(sc, ro, j):
    q_o, _ = obstacle_arrays(sc)
    q, e = ro.q[:, j], ro.e[:, j]
    near = (np.linalg.norm(q[:, None] - q_o, axis=-1) <= sc.params.r_d).any(1)
    a = np.abs(e[near]).mean(0)
    return (f"J_e {np.linalg.norm(e[near], axis=-1).mean():.3f} over {near.sum()} steps: |e_x| {a[0]:.3f} "
            f"|e_y| {a[1]:.3f} |e_theta| {a[2]:.3f} |e_v| {a[3]:.3f} |e_omega| {a[4]:.3f}")


def main(argv) -> int:
    sc = scenario_at(argv[0])
    n = int(argv[1]) if len(argv) > 1 else 3
    print("mpc-lc   ", parts(sc, simulate(sc, MPCController(sc, "lc"), compiled=False), 0), flush=True)
    L = Learner(sc, "pdhp", seeds=range(n))
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    ro = L.result().rollout
    for j in range(n):
        print(f"pdhp {j:3d} ", parts(sc, ro, j))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
