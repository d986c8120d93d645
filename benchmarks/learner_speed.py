"""Speed of the learner (issue 3 targets): deployed-policy step with 3 obstacles,
one seed 30 + 30 passes on single-obstacle (eps = 0 forces every pass), N seeds batched.

usage: python benchmarks/learner_speed.py [N_BATCH=100]
"""
import json
import platform
import sys
import time

import numpy as np

from pdhp_lab.evaluate import simulate
from pdhp_lab.learner import Learner, PDHPPolicy, Variant
from pdhp_lab.scenario_io import resolve_scenario


def train_time(sc, seeds):
    t = time.perf_counter()
    L = Learner(sc, "pdhp", seeds=seeds)
    n = {1: 0, 2: 0}
    for ph in L.phases():
        for _ in L.iterate(ph):
            n[ph] += 1
    return time.perf_counter() - t, n, L


NB = int(sys.argv[1]) if len(sys.argv) > 1 else 100
sc = resolve_scenario("single-obstacle").with_params(eps1=0.0, eps2=0.0)
t1, n1, L1 = train_time(sc, [0])
# per-pass profile of one seed
a = np.ones(1, bool)
tp1 = min(timeit for timeit in [(lambda: (lambda t: (L1._pass(1, a, lambda: None), time.perf_counter() - t)[1])(time.perf_counter()))() for _ in range(3)])
L1.e_nominal = L1._nominal()
tp2 = min((lambda: (lambda t: (L1._pass(2, a, lambda: None), time.perf_counter() - t)[1])(time.perf_counter()))() for _ in range(3))
tN, nN, _ = train_time(sc, list(range(NB)))
sc3 = resolve_scenario("three-obstacles")
rng = np.random.default_rng(0)
pol = PDHPPolicy(sc3, L1.W_a, None, -5 * np.eye(2) + rng.uniform(-0.1, 0.1, (1, 3, 2, 2)), "pdhp", Variant())
steps = np.concatenate([simulate(sc3, pol, 1).step_time_s for _ in range(3)])
print(json.dumps({
    "policy_step_us": round(float(np.median(steps) * 1e6), 2),
    "train_one_seed_s": round(t1, 3), "passes_one_seed": n1,
    "phase1_pass_ms": round(tp1 * 1e3, 1), "phase2_pass_ms": round(tp2 * 1e3, 1),
    f"train_{NB}_seeds_s": round(tN, 3), "passes_batch": nN, "ratio_batch_over_one": round(tN / t1, 2),
    "numpy": np.__version__, "python": platform.python_version(), "machine": platform.machine(),
    "cpus": __import__("os").cpu_count(), "loadavg": open("/proc/loadavg").read().split()[:3],
}))
