"""``pdhp-lab bench``: speed targets of issues #3 and #5, as one JSON object.

  policy_step_us      median us of one deployed-policy step (35), 3 obstacles, one robot
  train_one_seed_s    one seed, both phases, single-obstacle, a fixed 30 + 30 passes
                      (one seed runs the scalar training path, learner._scalar)
  train_one_seed_batched_path_s   the same on the batched numpy path (Learner(fast=False))
  train_4_seeds_s     the same with 4 seeds (the scalar path, seed after seed: up to
                      learner.SCALAR_MAX_SEEDS seeds train there)
  train_100_seeds_s   the same with 100 seeds batched
  train_100_over_1    100 seeds / one seed (the scalar path): the per-seed cost of a batch
  train_100_over_1_same_path      100 seeds / one seed, both on the batched path: what
                      batching saves over running the seeds one by one on that code
  mpc_lc_step_ms / mpc_dc_step_ms   median solve time per MPC step on three-obstacles

Timings are wall-clock on a shared machine: read them as orders of magnitude.
"""
from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import replace

import numpy as np

from .evaluate import leader_of
from .learner import Learner, PDHPPolicy, init_weights
from .scenario_io import resolve_scenario


def policy_step_us(repeats: int = 2000) -> float:
    sc = resolve_scenario("three-obstacles")
    w = init_weights(0, len(sc.obstacles), sc.params.init_scale)
    pol = PDHPPolicy(sc, w["W_a"], None, w["eta"], "pdhp")
    pol.reset(1)
    lead = leader_of(sc)
    p = np.array([[10.0, 0.5, 0.1, 1.0, 0.0]])   # near the first obstacle: fields are live
    e = np.array([[0.1, -0.2, 0.05, 0.0, 0.0]])
    times = np.empty(repeats)
    for i in range(repeats):
        k = 200 + i % 100
        t0 = time.perf_counter()
        pol(k, p, e)
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def train_seconds(n_seeds: int, passes: int = 30, fast=None) -> float:
    sc = resolve_scenario("single-obstacle")
    sc = sc.with_params(max_iter_phase1=passes, max_iter_phase2=passes, eps1=0.0, eps2=0.0)
    t0 = time.perf_counter()
    L = Learner(sc, "pdhp", seeds=range(n_seeds), fast=fast)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    return time.perf_counter() - t0


def run_bench(quick: bool = False) -> dict:
    out = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "processor": platform.machine(), "cpus": os.cpu_count(), "system": platform.system()},
        "policy_step_us": policy_step_us(500 if quick else 3000),
    }
    passes = 5 if quick else 30
    out["train_passes_per_phase"] = passes
    out["train_one_seed_s"] = train_seconds(1, passes)
    out["train_one_seed_batched_path_s"] = train_seconds(1, passes, fast=False)
    out["train_4_seeds_s"] = train_seconds(4, passes)
    out["train_100_seeds_s"] = train_seconds(100, passes)
    out["train_100_over_1"] = out["train_100_seeds_s"] / out["train_one_seed_s"]
    out["train_100_over_1_same_path"] = out["train_100_seeds_s"] / out["train_one_seed_batched_path_s"]
    try:
        from .mpc import bench_mpc

        mpc = bench_mpc(steps=40 if quick else 400)   # 400 steps include the first avoidance
        out.update(mpc)
        fast = min(v for k, v in mpc.items() if k.endswith("_step_ms"))
        out["mpc_over_policy_step"] = fast * 1e3 / out["policy_step_us"]
    except Exception as exc:  # casadi missing or the baseline failed: say so, keep the rest
        out["mpc_error"] = f"{type(exc).__name__}: {exc}"
    return out


def bench_command(args) -> int:
    print(json.dumps(run_bench(quick=args.quick), indent=1))
    return 0
