"""A trainer for a background thread: both P-DHP phases, pass by pass.

    trainer = Trainer(scenario, method="pdhp", n_seeds=1, on_event=callback)
    threading.Thread(target=trainer.run, daemon=True).start()
    trainer.pause(); trainer.resume(); trainer.stop()   # from any thread

``run()`` blocks, never raises (errors become an ``ErrorEvent`` and status
"error"), and calls ``on_event`` from the trainer thread with:

  IterationEvent  after every pass (iteration) of phase 1 or phase 2
  DoneEvent       once at the end (status "done" or "stopped"), with the result

pause/resume/stop are honoured between passes and, in a long pass, between the
kernel's chunks of about ``learner.CHUNK_SEED_STEPS`` seed-steps (10-20 ms of work).
The kernels release the GIL, so the lab's view thread stays responsive while
they run. Only the trainer thread touches learning state; ``on_event``
receives immutable snapshots (copies). This module imports numpy only.
"""
from __future__ import annotations

import math
import threading
import time
import traceback
from dataclasses import dataclass, replace
from typing import Callable, Literal, Optional, Sequence, Union

import numpy as np

from ..config import Scenario
from .learner import Learner, TrainResult

__all__ = ["Trainer", "IterationEvent", "DoneEvent", "ErrorEvent", "TrainResult", "Status"]

Status = Literal["idle", "training", "paused", "done", "stopped", "error"]


@dataclass(frozen=True)
class IterationEvent:
    """One finished pass. Arrays are per seed (N) and copies."""

    phase: int                        # 1 (path following) or 2 (obstacle avoidance)
    iteration: int                    # 1-based within the phase
    max_iterations: int               # the phase's maximum
    J: np.ndarray                     # (N,) J_r1 or J_r2 of this pass
    q: np.ndarray                     # (K+1, M, 2) positions driven in this pass by the first M seeds [m]
    q_nominal: Optional[np.ndarray]   # (K+1, M, 2) nominal trajectory e-bar (phase 2), else None
    eta: Optional[np.ndarray]         # (N, n_obs, 2, 2) after this pass (phase 2), else None
    clearance: np.ndarray             # (N,) min ||q - q_o|| - r - r_o in this pass [m] (inf: no obstacles)
    diverged: np.ndarray              # (N,) bool
    elapsed_s: float                  # since run() started, without the time paused [s]
    seeds: tuple[int, ...] = ()

    def mean_J(self) -> float:
        """J_r of this pass averaged over the seeds that have not diverged (nan if none is left)."""
        live = np.isfinite(self.J) & ~np.asarray(self.diverged, dtype=bool)
        return float(self.J[live].mean()) if live.any() else math.nan


@dataclass(frozen=True)
class DoneEvent:
    result: TrainResult


@dataclass(frozen=True)
class ErrorEvent:
    message: str
    detail: str = ""


Event = Union[IterationEvent, DoneEvent, ErrorEvent]


class _Stopped(Exception):
    pass


class Trainer:
    """Runs phase 1 then phase 2 (P-DHP) or the CS-based RL baseline (one phase)."""

    def __init__(self, scenario: Scenario, method: str = "pdhp", n_seeds: int = 1,
                 seed: Optional[int] = None, on_event: Optional[Callable[[Event], None]] = None,
                 seeds: Optional[Sequence[int]] = None, variant=None, keep: Optional[int] = None):
        """``keep``: how many seeds' trajectories each IterationEvent and the result's rollout carry
        (the first ``keep``; None = all), see ``Learner``."""
        if method not in ("pdhp", "cs-rl"):
            raise ValueError(f"method must be 'pdhp' or 'cs-rl', got {method!r}")
        if seeds is None:
            if not 1 <= int(n_seeds) <= 1000:
                raise ValueError(f"n_seeds must be in 1..1000, got {n_seeds}")
            s0 = scenario.params.seed if seed is None else int(seed)
            seeds = tuple(range(s0, s0 + int(n_seeds)))
        self.scenario = scenario
        self.method = method
        self.seeds = tuple(int(s) for s in seeds)
        self.on_event = on_event or (lambda ev: None)
        self.variant = variant
        self.keep = keep
        self._lock = threading.Lock()
        self._run_flag = threading.Event()   # set = running, clear = paused
        self._run_flag.set()
        self._stop = threading.Event()
        self._status: Status = "idle"
        self._paused_s = 0.0                 # time spent paused, left out of elapsed_s [s]
        self.result: Optional[TrainResult] = None

    # -- commands (any thread) ----------------------------------------------
    @property
    def status(self) -> Status:
        return self._status

    def pause(self) -> None:
        """Pause between passes (or chunks of a long pass); before ``run`` has started, make it start paused (a Pause
        posted while the thread is still starting is not lost)."""
        with self._lock:
            if self._status in ("idle", "training"):
                self._run_flag.clear()
                if self._status == "training":
                    self._status = "paused"

    def resume(self) -> None:
        with self._lock:
            if self._status == "paused":
                self._status = "training"
                self._run_flag.set()
            elif self._status == "idle":
                self._run_flag.set()

    def stop(self) -> None:
        with self._lock:
            self._stop.set()
            self._run_flag.set()

    # -- trainer thread -------------------------------------------------------
    def _poll(self) -> None:
        """Called by the learner between passes and chunks: blocks while paused, raises on stop."""
        if self._stop.is_set():
            raise _Stopped
        if not self._run_flag.is_set():
            t = time.perf_counter()
            try:
                while not self._run_flag.wait(0.05):
                    if self._stop.is_set():
                        raise _Stopped
            finally:
                self._paused_s += time.perf_counter() - t
            if self._stop.is_set():
                raise _Stopped

    def _emit(self, ev: Event) -> None:
        try:
            self.on_event(ev)
        except Exception:  # a broken listener must not kill training
            traceback.print_exc()

    def run(self) -> Optional[TrainResult]:
        t0 = time.perf_counter()
        with self._lock:
            if self._status != "idle":
                raise RuntimeError("a Trainer runs once; make a new one")
            self._status = "paused" if not self._run_flag.is_set() else "training"
        learner = None
        status: Status = "done"
        try:
            kw = {} if self.variant is None else {"variant": self.variant}
            learner = Learner(self.scenario, method=self.method, seeds=self.seeds, keep=self.keep, **kw)
            try:
                for phase in learner.phases():
                    for it, pr in learner.iterate(phase, self._poll):
                        # a pass's arrays are its own (the learner never touches them again)
                        self._emit(IterationEvent(
                            phase=phase, iteration=it, max_iterations=learner.max_iterations(phase),
                            J=pr.J, q=pr.q, q_nominal=pr.q_nominal, eta=pr.eta,
                            clearance=pr.clearance, diverged=pr.diverged,
                            elapsed_s=time.perf_counter() - t0 - self._paused_s, seeds=self.seeds))
            except _Stopped:
                status = "stopped"
            result = replace(learner.result(status), variant=getattr(learner, "variant", None))
            self.result = result
            with self._lock:
                self._status = status
            self._emit(DoneEvent(result))
            return result
        except Exception as exc:  # nothing raises out of the trainer
            with self._lock:
                self._status = "error"
            self._emit(ErrorEvent(f"training failed: {type(exc).__name__}: {exc}", traceback.format_exc()))
            return None
