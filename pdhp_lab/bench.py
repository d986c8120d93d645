"""``pdhp-lab bench``: the speed targets of the compiled learner (issue "One compiled learner"),
as one JSON object. Each timing is the best of a few repeats (the machines are shared).

  train_one_seed_s        one seed, both phases, single-obstacle, a fixed 30 + 30 passes
  train_100_seeds_s       the same with 100 seeds (prange over the seeds)
  train_1000_seeds_s      the same with 1000 seeds; train_1000_over_100 = their ratio (linear: 10)
  phase1_seed_step_us / phase2_seed_step_us   cost per seed-step of a pass, 100 seeds, three-obstacles
  policy_step_us          median of one deployed-policy step (35) called from Python, 3 obstacles
  rollout_1000_steps_ms   a whole compiled closed-loop rollout of 1000 steps (single-obstacle)
  compile_cold_s / compile_cached_s   every kernel compiled from nothing / loaded from the disk
                          cache, in a fresh process with a private cache folder
  numpy_phase1_pass_s / kernel_phase1_pass_s / kernel_speedup_over_numpy   one phase-1 pass in
                          plain numpy (benchmarks/numpy_phase1.py, "what a user would write")
                          against the kernel, from the same run
  mpc_lc_step_ms / mpc_dc_step_ms   median solve time per MPC step on three-obstacles
  mpc_over_policy_step    the faster MPC step over policy_step_us

``--quick`` runs fewer repeats and seeds (for tests). Timings are wall-clock on a shared
machine: read them as orders of magnitude.
"""
from __future__ import annotations

import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .evaluate import leader_of
from .learn import Learner, PDHPPolicy, init_weights, warm
from .scenario_io import resolve_scenario

TARGETS = {"train_one_seed_s": 0.03, "train_100_seeds_s": 1.0, "train_1000_seeds_s": 10.0,
           "phase2_seed_step_us": 0.5, "policy_step_us": 3.0, "rollout_1000_steps_ms": 1.0,
           "compile_cold_s": 20.0, "compile_cached_s": 2.0}


def policy_step_us(repeats: int = 2000) -> float:
    sc = resolve_scenario("three-obstacles")
    w = init_weights(0, len(sc.obstacles), sc.params.init_scale)
    pol = PDHPPolicy(sc, w["W_a"], None, w["eta"], "pdhp")
    pol.reset(1)
    p = np.array([[10.0, 0.5, 0.1, 1.0, 0.0]])   # near the first obstacle: fields are live
    e = np.array([[0.1, -0.2, 0.05, 0.0, 0.0]])
    times = np.empty(repeats)
    for i in range(repeats):
        k = 200 + i % 100
        t0 = time.perf_counter()
        pol(k, p, e)
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def rollout_ms(repeats: int = 20) -> tuple[float, int]:
    sc = resolve_scenario("single-obstacle")
    w = init_weights(0, 1, sc.params.init_scale)
    pol = PDHPPolicy(sc, w["W_a"], None, w["eta"] - 8 * np.eye(2), "pdhp")
    best = min(_timed(lambda: pol.rollout(1)) for _ in range(repeats))
    return best * 1e3, leader_of(sc).K


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def train_seconds(n_seeds: int, passes: int = 30, preset: str = "single-obstacle") -> float:
    """Both phases, a fixed number of passes (no early stop), the deployed rollout not included;
    one pass trajectory kept (what ``pdhp-lab train`` keeps)."""
    sc = resolve_scenario(preset).with_params(max_iter_phase1=passes, max_iter_phase2=passes, eps1=0.0, eps2=0.0)
    t0 = time.perf_counter()
    L = Learner(sc, "pdhp", seeds=range(n_seeds), keep=1)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    return time.perf_counter() - t0


def seed_step_us(n_seeds: int = 100, passes: int = 5) -> dict:
    """Cost per seed-step of phase-1 and phase-2 passes, three-obstacles."""
    sc = resolve_scenario("three-obstacles").with_params(max_iter_phase1=passes, max_iter_phase2=passes,
                                                         eps1=0.0, eps2=0.0)
    L = Learner(sc, "pdhp", seeds=range(n_seeds), keep=1)
    out = {}
    for ph in (1, 2):
        t = _timed(lambda: [None for _ in L.iterate(ph)])
        out[f"phase{ph}_seed_step_us"] = t / (passes * L.K * n_seeds) * 1e6
    return out


def compile_seconds() -> dict:
    """Cold (empty cache) and cached compile of every kernel (``learn.warm()``), each in a fresh
    process with a private NUMBA_CACHE_DIR, so the user's own cache is left alone."""
    code = "import time; t = time.perf_counter(); from pdhp_lab.learn import warm; warm(); print(time.perf_counter() - t)"
    out = {}
    with tempfile.TemporaryDirectory(prefix="pdhp-lab-bench-") as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        for key in ("compile_cold_s", "compile_cached_s"):
            r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
            if r.returncode:
                raise RuntimeError(f"warm-up failed: {r.stderr.strip().splitlines()[-1:]}")
            out[key] = float(r.stdout.strip().splitlines()[-1])
    return out


def numpy_baseline() -> dict:
    """benchmarks/numpy_phase1.py of the source checkout, if there is one."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "numpy_phase1.py"
    if not path.exists():
        return {"numpy_baseline": "benchmarks/numpy_phase1.py is in the source checkout, not in this install"}
    spec = importlib.util.spec_from_file_location("pdhp_lab_numpy_phase1", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.compare()


def run_bench(quick: bool = False, compile_times: bool = True) -> dict:
    out = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "processor": platform.machine(), "cpus": os.cpu_count(), "system": platform.system(),
                    "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None},
        "targets": TARGETS,
    }
    try:
        import numba

        out["machine"]["numba"] = numba.__version__
        out["machine"]["numba_threads"] = numba.get_num_threads()
    except ImportError:
        pass
    if compile_times:
        out.update(compile_seconds())
    warm()
    reps = 1 if quick else 3
    passes = 5 if quick else 30
    out["train_passes_per_phase"] = passes
    out["policy_step_us"] = policy_step_us(300 if quick else 3000)
    out["rollout_1000_steps_ms"], out["rollout_steps"] = rollout_ms(3 if quick else 20)
    out["train_one_seed_s"] = min(train_seconds(1, passes) for _ in range(3 * reps))
    out["train_100_seeds_s"] = min(train_seconds(100, passes) for _ in range(reps))
    if not quick:
        out["train_1000_seeds_s"] = train_seconds(1000, passes)
        out["train_1000_over_100"] = out["train_1000_seeds_s"] / out["train_100_seeds_s"]
    out.update(seed_step_us(20 if quick else 100, 2 if quick else 5))
    out.update(numpy_baseline())
    try:
        from .mpc import bench_mpc

        mpc = bench_mpc(steps=40 if quick else 400)   # 400 steps include the first avoidance
        out.update(mpc)
        fast = min(v for k, v in mpc.items() if k.endswith("_step_ms"))
        out["mpc_over_policy_step"] = fast * 1e3 / out["policy_step_us"]
    except Exception as exc:  # casadi missing or the baseline failed: say so, keep the rest
        out["mpc_error"] = f"{type(exc).__name__}: {exc}"
    out["targets_met"] = {k: out[k] <= v for k, v in TARGETS.items() if k in out}
    return out


def bench_command(args) -> int:
    print(json.dumps(run_bench(quick=args.quick, compile_times=not getattr(args, "no_compile", False)),
                     indent=1))
    return 0
