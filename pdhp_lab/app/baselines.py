"""The MPC baselines in the lab: one closed-loop evaluation in a background thread.

    run = MpcRun(scenario, "mpc-lc", on_event=callback)
    threading.Thread(target=run.run, daemon=True).start()
    run.pause(); run.resume(); run.stop()      # from any thread

Shaped like ``trainer.Trainer`` so the lab drives both the same way. The run
thread alone owns the controller (``mpc.MPCController``, warm starts and
statistics); ``on_event`` receives immutable snapshots:

  StepEvent      every 50 steps (``evaluate.simulate``'s ``on_step``): the
                 progress and the positions driven so far
  MpcDoneEvent   once at the end: the rollout and its metrics (status "done"),
                 or no rollout (status "stopped": the run was aborted)
  ErrorEvent     (from ``trainer``) when the controller or simulator fails

Stop is honoured before every MPC solve (one solve is 5-50 ms); Pause between
the 50-step blocks, outside the timed controller calls, so a pause does not
count as compute time.
"""
from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass
from typing import Callable, Literal, Optional

import numpy as np

from ..config import Scenario
from ..learn import ErrorEvent
from ..methods import MPCS

__all__ = ["MpcRun", "StepEvent", "MpcDoneEvent", "MPC_METHODS"]

MPC_METHODS = MPCS
LIVE_POINTS = 300          # positions sent with a StepEvent (downsampled)


@dataclass(frozen=True)
class StepEvent:
    step: int                 # k, steps simulated so far
    steps: int                # K, steps of the whole path
    elapsed_s: float
    q: np.ndarray             # (n, 2) positions driven so far [m] (downsampled copy)


@dataclass(frozen=True)
class MpcDoneEvent:
    status: Literal["done", "stopped"]
    method: str
    step: int
    steps: int
    elapsed_s: float
    rollout: object = None    # evaluate.Rollout (None when stopped)
    metrics: tuple = ()       # per robot dicts: rollout_metrics + solver statistics


class _Stopped(Exception):
    pass


class _Watched:
    """The controller, checked for Stop before every solve; records the positions."""

    def __init__(self, ctrl, check: Callable[[], None], q: list):
        self._ctrl, self._check, self._q = ctrl, check, q
        self.name = ctrl.name

    def reset(self, n: int) -> None:
        self._ctrl.reset(n)

    def __call__(self, k, p, e):
        self._check()
        self._q.append((float(p[0, 0]), float(p[0, 1])))
        return self._ctrl(k, p, e)


class MpcRun:
    """A closed-loop evaluation of MPC-lc or MPC-dc on one scenario (runs once)."""

    def __init__(self, scenario: Scenario, method: str, on_event: Optional[Callable] = None):
        if method not in MPC_METHODS:
            raise ValueError(f"method must be one of {MPC_METHODS}, got {method!r}")
        self.scenario = scenario
        self.method = method
        self.on_event = on_event or (lambda ev: None)
        self._run_flag = threading.Event()      # set = running, clear = paused
        self._run_flag.set()
        self._stop = threading.Event()
        self._q: list[tuple[float, float]] = []
        self._t0 = 0.0
        self._paused_s = 0.0                    # time spent paused, left out of the elapsed time [s]
        self._k = 0

    def pause(self) -> None:
        self._run_flag.clear()

    def resume(self) -> None:
        self._run_flag.set()

    def stop(self) -> None:
        self._stop.set()
        self._run_flag.set()

    # -- run thread --------------------------------------------------------
    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise _Stopped

    def _on_step(self, k: int) -> None:
        """simulate's progress hook (every 50 steps): report, then honour Pause/Stop."""
        self._k = k
        q = np.asarray(self._q, float).reshape(-1, 2)
        if len(q) > LIVE_POINTS:
            q = q[np.linspace(0, len(q) - 1, LIVE_POINTS).round().astype(int)]
        self._emit(StepEvent(k, self.scenario.steps, self._elapsed(), q.copy()))
        t = time.perf_counter()
        try:
            while not self._run_flag.wait(0.05):
                self._check_stop()
        finally:
            self._paused_s += time.perf_counter() - t
        self._check_stop()

    def _elapsed(self) -> float:
        """Seconds since the run started, without the time paused."""
        return time.perf_counter() - self._t0 - self._paused_s

    def _emit(self, ev) -> None:
        try:
            self.on_event(ev)
        except Exception:  # a broken listener must not kill the run
            traceback.print_exc()

    def run(self) -> None:
        from ..evaluate import rollout_metrics, simulate
        from ..mpc import MPCController

        sc = self.scenario
        K = sc.steps
        self._t0 = time.perf_counter()
        try:
            ctrl = MPCController(sc, kind=self.method.split("-", 1)[1])
            ro = simulate(sc, _Watched(ctrl, self._check_stop, self._q), n=1, on_step=self._on_step)
            ms = rollout_metrics(sc, ro)
            t = np.asarray(ctrl.solve_times_s, float)
            for m in ms:
                m["solver_failures"] = int(ctrl.failures)
                m["solves"] = int(len(t))
                m["solve_time_ms_median"] = float(np.median(t) * 1e3) if len(t) else None
                m["solve_time_ms_max"] = float(t.max() * 1e3) if len(t) else None
            self._emit(MpcDoneEvent("done", self.method, K, K, self._elapsed(), ro, tuple(ms)))
        except _Stopped:
            self._emit(MpcDoneEvent("stopped", self.method, self._k, K, self._elapsed()))
        except Exception as exc:  # nothing raises out of the run thread
            self._emit(ErrorEvent(f"{self.method} evaluation failed: {type(exc).__name__}: {exc}",
                                  traceback.format_exc()))
