"""How close actor-1 is to the best path follower of its cost, and how fast it returns to the path.

usage: python benchmarks/phase1_return.py [N_SEEDS] [OFFSET_M] [GAMMA1]

1. The discounted LQR gain K of the error model (6) linearised on a straight path at v_r = 1 m/s
   (u = -K e minimises sum_k gamma^k (e^T Q1 e + u^T R1 u) with the paper's gamma, Q1, R1), beside
   the slope at e = 0 of actor-1's trained law u = W_a^T h(e) for seeds 0 .. N-1 (default 3) on
   single-obstacle (phase 1 has no obstacle; h'(0) = 1, so the slope is W_a^T).
2. The return from OFFSET_M (default 2.3 m, about where the way back from an obstacle starts)
   beside single-obstacle's path without its obstacle, robot parallel to it at the leader's
   speed: MPC-lc, and actor-1 as trained on single-obstacle (the law (35) without field terms),
   the LQR law of 1 (and the undiscounted one), the mean ||e|| over the first 100 and 200 steps
   and the first step with |e_y| < 0.25 m.
With GAMMA1, phase 1 trains with that discount instead (Variant.phase1_gamma).
"""
import sys
from dataclasses import replace

import numpy as np

from _args import check
from pdhp_lab.evaluate import simulate
from pdhp_lab.learn import Learner, PDHPPolicy, Variant
from pdhp_lab.model import jac_f, jac_g
from pdhp_lab.mpc import MPCController
from pdhp_lab.scenario_io import resolve_scenario


def lqr_gain(A, B, Q, R, gamma, tol=1e-12, max_iter=100_000):
    """K of u = -K e for the discounted infinite-horizon LQR, by value iteration on P."""
    P = Q.copy()
    for _ in range(max_iter):
        K = gamma * np.linalg.solve(R + gamma * B.T @ P @ B, B.T @ P @ A)
        Acl = A - B @ K
        P_next = Q + K.T @ R @ K + gamma * Acl.T @ P @ Acl
        if np.abs(P_next - P).max() < tol:
            return K
        P = P_next
    raise RuntimeError("value iteration did not converge")


class _Linear:
    """u = -K e + u_r (u_r = 0 on a straight path), the LQR law on the nonlinear error model."""
    name = "lqr"

    def __init__(self, K):
        self.K = K

    def reset(self, n):
        pass

    def __call__(self, k, p, e):
        return -e @ self.K.T


def _return(label, e):
    n = np.linalg.norm(e, axis=-1)
    k = int(np.argmax(np.abs(e[:, 1]) < 0.25))
    print(f"{label:10s} mean ||e|| steps 0-99 {n[:100].mean():.3f}, 0-199 {n[:200].mean():.3f}; "
          f"|e_y| < 0.25 m from step {k}; largest |e_theta| {np.abs(e[:200, 2]).max():.2f} rad")


def main(argv) -> int:
    if (rc := check(argv, __doc__, 0)) is not None:
        return rc
    n = int(argv[0]) if argv else 3
    offset = float(argv[1]) if len(argv) > 1 else 2.3
    gamma1 = float(argv[2]) if len(argv) > 2 else None
    sc = resolve_scenario("single-obstacle")
    P, dh = sc.params, sc.dh
    A = jac_f(np.zeros(5), np.array([0.0, 0.0, 0.0, sc.v_r, 0.0]), dh)
    B = jac_g(dh)
    K = lqr_gain(A, B, np.diag(P.Q1), np.diag(P.R1), P.gamma)
    np.set_printoptions(precision=2, suppress=True)
    print(f"discounted LQR, gamma {P.gamma}: u = -K e, -K =\n{-K}")
    L = Learner(sc, "pdhp", seeds=range(n), variant=Variant(phase1_gamma=gamma1))
    for _ in L.iterate(1):
        pass
    print(f"phase 1 ({'gamma ' + str(gamma1) if gamma1 else 'Params.gamma'}): passes {L.iters[1].tolist()}")
    for j in range(n):
        print(f"seed {j}: W_a^T =\n{L.W_a[j].T}")
    empty = replace(sc, obstacles=(), robot=replace(sc.robot, y=-offset, v=sc.v_r))
    _return("mpc-lc", simulate(empty, MPCController(empty, "lc"), compiled=False).e[:, 0])
    _return("lqr", simulate(empty, _Linear(K)).e[:, 0])
    _return("lqr, γ 1", simulate(empty, _Linear(lqr_gain(A, B, np.diag(P.Q1), np.diag(P.R1), 1.0))).e[:, 0])
    for j in range(n):
        pol = PDHPPolicy(empty, L.W_a[j], None, np.zeros((0, 2, 2)), "pdhp", L.variant)
        _return(f"pdhp {j}", simulate(empty, pol).e[:, 0])
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
