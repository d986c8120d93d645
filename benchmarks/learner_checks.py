"""Learner checks: seed independence (seed k of a batch == seed k alone on the same
batched numpy path, bit for bit; on the one-seed scalar path to 1e-9), determinism, and
the deployed rollout of a batch vs one seed.

usage: python benchmarks/learner_checks.py [PRESET] [METHOD]
"""
import sys

import numpy as np

from pdhp_lab.evaluate import simulate
from pdhp_lab.learner import Learner
from pdhp_lab.scenario_io import resolve_scenario

name = sys.argv[1] if len(sys.argv) > 1 else "three-obstacles"
method = sys.argv[2] if len(sys.argv) > 2 else "pdhp"
sc = resolve_scenario(name).with_params(max_iter_phase1=6, max_iter_phase2=6)


def train(seeds, fast=False):
    L = Learner(sc, method, seeds=seeds, fast=fast)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    return L


B = train([3, 7, 11])
ok = True
for j, s in enumerate([3, 7, 11]):
    A = train([s])
    for key in ("W_a", "W_c", "eta", "rho"):
        same = np.array_equal(getattr(A, key)[0], getattr(B, key)[j])
        ok &= same
        if not same:
            print("MISMATCH", s, key, np.abs(getattr(A, key)[0] - getattr(B, key)[j]).max())
    ok &= A.J_r1[0] == B.J_r1[j] and A.J_r2[0] == B.J_r2[j]
    # the same seed alone on the scalar training path (the default for one seed): to rounding
    S = train([s], fast=None)
    for key in ("W_a", "W_c", "eta", "rho"):
        x, y = getattr(S, key)[0], getattr(B, key)[j]
        close = np.allclose(x, y, rtol=1e-9, atol=1e-12)
        ok &= close
        if not close:
            print("scalar MISMATCH", s, key, np.abs(x - y).max())
    # the deployed rollout of one robot takes PDHPPolicy's scalar path, a batch the numpy
    # path: equal to rounding, not bit for bit (docs/algorithm.md, "Speed")
    ra, rb = simulate(sc, A.policy(), 1), simulate(sc, B.policy(), 3)
    same = np.allclose(ra.p[:, 0], rb.p[:, j], rtol=0, atol=1e-9)
    ok &= same
    if not same:
        print("rollout MISMATCH", s, np.abs(ra.p[:, 0] - rb.p[:, j]).max())
    # one robot alone, twice: bit for bit
    ok &= np.array_equal(ra.p, simulate(sc, A.policy(), 1).p)
C = train([3, 7, 11])
ok &= all(np.array_equal(getattr(B, k), getattr(C, k)) for k in ("W_a", "W_c", "eta", "rho"))
print(name, method, "independent + deterministic (weights and J_r bit for bit on the batched path, scalar "
      "one-seed training and batched vs single rollout to 1e-9):", bool(ok))
