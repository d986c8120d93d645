"""Where J_e comes from: the mean |e| components within r_d of an obstacle, P-DHP against MPC-lc,
and how much of it lies on the way to each obstacle and how much on the way back.

usage: python benchmarks/error_parts.py PRESET[@v_r] [N_SEEDS] ['VARIANT_JSON'] [--discount=G] [--gamma1=G]

J_e (evaluate.rollout_metrics) is the mean ||e|| over the steps with an obstacle within r_d;
this prints its value and the mean |e_x|, |e_y|, |e_theta|, |e_v|, |e_omega| over the same steps
for one MPC-lc closed loop and for P-DHP seeds 0 .. N-1 (default 3), trained with the Variant
fields of VARIANT_JSON (default: the defaults). Below each, per obstacle (the nearest one at
each step): the sum of ||e|| and of |e_y| over the steps within r_d on which the distance to it
falls ("to", the approach) and the others ("back", from the closest approach on).
--discount=G also rolls out MPC-lc with its horizon's stage costs discounted by G
(``MPCConfig.discount``; 0.95 is the learner's gamma). --gamma1=G trains P-DHP's phase 1 with
the discount G (``Variant.phase1_gamma``; phase 2 keeps Params.gamma).
"""
import json
import sys
from dataclasses import replace

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _args import check  # noqa: E402
from phase2_sweep import scenario_at  # noqa: E402

from pdhp_lab.evaluate import obstacle_arrays, simulate  # noqa: E402
from pdhp_lab.learn import Learner, Variant  # noqa: E402
from pdhp_lab.mpc import MPCConfig, MPCController  # noqa: E402


def parts(sc, ro, j):
    q_o, _ = obstacle_arrays(sc)
    q, e = ro.q[:, j], ro.e[:, j]
    near = (np.linalg.norm(q[:, None] - q_o, axis=-1) <= sc.params.r_d).any(1)
    a = np.abs(e[near]).mean(0)
    return (f"J_e {np.linalg.norm(e[near], axis=-1).mean():.3f} over {near.sum()} steps: |e_x| {a[0]:.3f} "
            f"|e_y| {a[1]:.3f} |e_theta| {a[2]:.3f} |e_v| {a[3]:.3f} |e_omega| {a[4]:.3f}")


def to_and_back(sc, ro, j):
    """Per obstacle: (sum ||e||, sum |e_y|, steps) on the way to it and on the way back, over the
    steps within r_d at which it is the nearest obstacle."""
    q_o, _ = obstacle_arrays(sc)
    q, e = ro.q[:, j], ro.e[:, j]
    D = np.linalg.norm(q[:, None] - q_o, axis=-1)
    nearest, d = D.argmin(1), D.min(1)
    near = d <= sc.params.r_d
    to = near & np.r_[False, np.diff(d) < 0]
    n = np.linalg.norm(e, axis=-1)
    out = []
    for o in range(len(q_o)):
        m = near & (nearest == o)
        out.append([(n[s].sum(), np.abs(e[s, 1]).sum(), int(s.sum())) for s in (m & to, m & ~to)])
    return out


def show(label, sc, ro, j):
    print(f"{label:9s}", parts(sc, ro, j))
    for o, (a, b) in enumerate(to_and_back(sc, ro, j)):
        print(f"          obstacle {o}: to {a[0]:6.1f} (|e_y| {a[1]:6.1f}, {a[2]:3d} steps)  "
              f"back {b[0]:6.1f} (|e_y| {b[1]:6.1f}, {b[2]:3d} steps)")


def main(argv) -> int:
    if (rc := check(argv, __doc__, 1)) is not None:
        return rc
    g = [float(a.split("=", 1)[1]) for a in argv if a.startswith("--discount=")]
    g1 = [float(a.split("=", 1)[1]) for a in argv if a.startswith("--gamma1=")]
    argv = [a for a in argv if not a.startswith("--")]
    sc = scenario_at(argv[0])
    n = int(argv[1]) if len(argv) > 1 else 3
    V = replace(Variant(), **json.loads(argv[2])) if len(argv) > 2 else Variant()
    show("mpc-lc", sc, simulate(sc, MPCController(sc, "lc"), compiled=False), 0)
    for gamma in g:
        show(f"lc g{gamma:g}", sc, simulate(sc, MPCController(sc, "lc", MPCConfig(discount=gamma)),
                                            compiled=False), 0)
    if g1:
        V = replace(V, phase1_gamma=g1[0])
    L = Learner(sc, "pdhp", seeds=range(n), variant=V)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    ro = L.result().rollout
    for j in range(n):
        show(f"pdhp {j:3d}", sc, ro, j)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
