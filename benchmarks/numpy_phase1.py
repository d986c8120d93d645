"""What a user would write: one phase-1 training pass (eqs. 22-27) in plain numpy.

The baseline of ``pdhp-lab bench`` (``numpy_phase1_pass_s`` against the kernel's
``kernel_phase1_pass_s`` on the same pass): numpy calls per step on 5-vectors, the
error model and its Jacobian from ``pdhp_lab.model``. Never used for training.

    python benchmarks/numpy_phase1.py      # one pass of single-obstacle, both ways
"""
from __future__ import annotations

import time

import numpy as np

from pdhp_lab.evaluate import leader_of
from pdhp_lab.model import error_step, jac_f, jac_g, tracking_error


def numpy_phase1_pass(sc, W_a: np.ndarray, W_c: np.ndarray, e0: np.ndarray | None = None, s=None) -> float:
    """One pass of K steps from the error e0 (default: the scene's e(0)), W_a (5, 2) and W_c (5, 5)
    updated in place (NLMS steps, feed-forward u_r, features s tanh(e / s) with s the default
    Variant.feature_scale unless given: the default reading); returns J_r1 of the pass."""
    from pdhp_lab.learn import Variant

    P, dh = sc.params, sc.dh
    lead = leader_of(sc)
    Q1, R1, _, _ = P.matrices()
    G = jac_g(dh)
    R1_inv = np.linalg.inv(R1)
    e = tracking_error(lead.p_r[0], np.asarray(sc.robot.p0, dtype=float)) if e0 is None else np.array(e0, dtype=float)
    s = np.asarray(Variant().feature_scale if s is None else s, dtype=float)
    r = np.empty(lead.K)
    for k in range(lead.K):
        p_r, u_r = lead.p_r[k], lead.u_r[k]
        h = s * np.tanh(e / s)
        u = W_a.T @ h + u_r                                          # actor-1 (25)
        e1 = error_step(e, u, p_r, u_r, dh)                          # error model (6)
        lam1 = W_c.T @ (s * np.tanh(e1 / s))                         # critic-1 at k+1 (22)
        lam_d = 2 * Q1 @ e + P.gamma * jac_f(e, p_r, dh).T @ lam1    # target (23)
        u_d = -0.5 * P.gamma * R1_inv @ G.T @ lam1 + u_r             # target (26)
        step = 1.0 / (1.0 + h @ h)                                   # NLMS (D8)
        W_c -= 2 * P.alpha_c * step * np.outer(h, W_c.T @ h - lam_d)  # (24)
        W_a -= 2 * P.alpha_a * step * np.outer(h, u - u_d)           # (27)
        r[k] = e @ Q1 @ e + (u - u_r) @ R1 @ (u - u_r)               # r_1 (13)
        e = e1
    J, total = 0.0, 0.0
    for x in r[::-1]:                                                # J_r1 = sum_k J(k)
        J = x + P.gamma * J
        total += J
    return total


def compare(preset: str = "single-obstacle", seed: int = 0) -> dict:
    """One pass both ways from the same initial weights: seconds, speed-up, and |dJ| / J."""
    from pdhp_lab.learn import Learner
    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario(preset).with_params(max_iter_phase1=1)
    L = Learner(sc, "pdhp", seeds=[seed], keep=0)
    W_a, W_c = L.W_a[0].copy(), L.W_c[0].copy()
    t0 = time.perf_counter()
    J_np = numpy_phase1_pass(sc, W_a, W_c, L.e0_phase1, L.variant.feature_scale)   # phase 1's start (D12, D14)
    t_np = time.perf_counter() - t0
    times = []
    for _ in range(5):                                               # best of 5 (the kernel is warm)
        L = Learner(sc, "pdhp", seeds=[seed], keep=0)
        t0 = time.perf_counter()
        pr = L._pass(1, np.ones(1, dtype=bool))
        times.append(time.perf_counter() - t0)
    t_k = min(times)
    return {"numpy_phase1_pass_s": t_np, "kernel_phase1_pass_s": t_k, "kernel_speedup_over_numpy": t_np / t_k,
            "numpy_vs_kernel_J_rel_diff": abs(J_np - float(pr.J[0])) / abs(J_np),
            "numpy_vs_kernel_W_max_diff": float(max(np.abs(W_a - L.W_a[0]).max(), np.abs(W_c - L.W_c[0]).max()))}


if __name__ == "__main__":
    import json

    print(json.dumps(compare(), indent=1))
