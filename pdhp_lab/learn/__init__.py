"""The learner: P-DHP (Section 3, Algorithm 1) and the CS-based RL baseline on one compiled kernel.

    variant.py   Variant: the readings of the paper, a docstring per field
    kernel.py    the compiled passes, the deployed policy and its closed loop (numba)
    setup.py     the numpy setup of the kernel: constants, obstacle table, initial weights
    learner.py   Learner: weights, schedule, convergence, divergence, results
    policy.py    PDHPPolicy: the deployed policy (35) through the kernel
    trainer.py   Trainer: the background thread and its events (imports learner, never the reverse)

The kernels compile on first use and are cached on disk (docs/files.md): next to this package
when it is writable, otherwise in the per-user cache directory (``NUMBA_CACHE_DIR``, set here
before numba is imported unless the user set it). ``warm()`` compiles or loads every kernel.
"""
from __future__ import annotations

import os
import sys
import threading
from pathlib import Path


def user_cache_dir() -> Path:
    """Per-user cache directory of pdhp-lab's compiled kernels."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pdhp-lab" / "numba"


def _set_cache_dir() -> None:
    """If this package's folder is not writable (a site-packages install as another user, the
    Docker image's non-root user), cache the compiled kernels per user instead."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    here = Path(__file__).resolve().parent
    if os.access(here, os.W_OK) and (not (here / "__pycache__").exists() or os.access(here / "__pycache__", os.W_OK)):
        return
    path = user_cache_dir()
    os.environ["NUMBA_CACHE_DIR"] = str(path)
    if "numba" in sys.modules:                 # imported before us: tell its config too
        import numba

        numba.config.CACHE_DIR = str(path)


_set_cache_dir()

from .variant import Variant  # noqa: E402
from .setup import init_weights, side_signs  # noqa: E402
from .policy import PDHPPolicy, deployed, uses_field  # noqa: E402
from .learner import CHUNK_SEED_STEPS, W_MAX, Learner, PassResult, TrainResult, max_passes, phase1_start, phases  # noqa: E402
from .trainer import DoneEvent, ErrorEvent, IterationEvent, Status, Trainer  # noqa: E402

__all__ = ["Variant", "Learner", "PassResult", "TrainResult", "PDHPPolicy", "deployed", "uses_field", "Trainer",
           "IterationEvent",
           "DoneEvent", "ErrorEvent", "Status", "init_weights", "side_signs", "W_MAX", "CHUNK_SEED_STEPS",
           "warm", "warm_in_background", "warming", "user_cache_dir", "phase1_start", "phases", "max_passes"]

_warm_thread: threading.Thread | None = None
_warm_error: list[str] = []


def warm() -> float:
    """Compile (first start) or load from the cache every kernel, on a tiny scenario: phase 1,
    CS-based RL, phase 2, the deployed rollout and a policy step. Returns the seconds it took."""
    import time

    from ..config import Obstacle, Robot, Scenario
    from ..paths import LinePath

    t0 = time.perf_counter()
    sc = Scenario(name="warm-up", path=LinePath(length_m=1.0), robot=Robot(radius=0.5, y=-0.5),
                  obstacles=(Obstacle(x=0.5, y=0.0, radius=0.2),))
    sc = sc.with_params(max_iter_phase1=1, max_iter_phase2=1, r_d=3.0, delta_bar_o=2.5, delta_o=0.3)
    for method in ("pdhp", "cs-rl"):
        L = Learner(sc, method, seeds=[0])
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        pol = L.policy()
        pol.parts(pol.rollout(1))
        pol.reset(1)
        pol(0, L.lead_k[:1, :5], L.lead_k[:1, :5])
    return time.perf_counter() - t0


def warm_in_background() -> threading.Thread:
    """Start ``warm()`` in a daemon thread (``pdhp-lab serve`` does at start); ``warming()`` tells
    whether it is still running. A failure is kept for ``warming`` and the first training, which
    compiles again and reports it."""
    global _warm_thread

    def run():
        try:
            warm()
        except Exception as exc:  # the trainer compiles again and reports the error itself
            _warm_error.append(f"{type(exc).__name__}: {exc}")

    if _warm_thread is None or not _warm_thread.is_alive():
        _warm_thread = threading.Thread(target=run, name="pdhp-lab-warm-kernels", daemon=True)
        _warm_thread.start()
    return _warm_thread


def warming() -> bool:
    """Is the background warm-up of the kernels still compiling (or loading) them?"""
    return _warm_thread is not None and _warm_thread.is_alive()
