"""The lab answers edits (part of ``Session``): the deployed policy follows every edit, and
"retrain on change" trains afresh after every edit.

One live thread does both, newest request first:

* **What-if.** After a training (or with uploaded weights) every scene edit re-simulates the
  shown result's deployed policy (35) on the edited scene (``deploy.what_if``, 2-5 ms, in the
  thread of the edit, so that the edit and its what-if are drawn in one frame) and the view
  redraws it with its metrics. While an obstacle is dragged, ``preview_obstacle`` asks the live
  thread for the same without committing the edit; previews that arrive while one is computed
  coalesce (only the newest is run).
* **Retrain on change.** With ``retrain_on_change`` on, every parameter or scene edit schedules
  a fresh training of the chosen learner, ``RETRAIN_DEBOUNCE_S`` after the last edit (a burst
  of edits coalesces). A newer edit stops the running training between two chunks of its pass.
  The training runs unpaced and is installed whole when it ends: its converged trajectory,
  curves and metrics replace the shown result. The scenario is never locked for it (edits stay
  allowed). A training estimated or measured above ``RETRAIN_MAX_S`` turns the option off,
  with a message: Train, paced pass by pass (Fig. 5), is then the way.
"""
from __future__ import annotations

import threading
import time
import traceback
from dataclasses import replace
from typing import Optional

import numpy as np

from ..config import Scenario
from ..deploy import what_if
from ..learn import DoneEvent, ErrorEvent, IterationEvent, Trainer, max_passes
from ..methods import LEARNERS
from .plots import RunHistory
from .run import phase1_note
from .state import BUSY, Part, WhatIf, validated

__all__ = ["LiveMixin", "RETRAIN_DEBOUNCE_S", "RETRAIN_MAX_S"]

RETRAIN_DEBOUNCE_S = 0.15     # edits closer together than this start one training
RETRAIN_MAX_S = 1.0           # "retrain on change" is for trainings shorter than this
SEED_STEP_S = 0.3e-6          # estimated cost of one seed-step of a pass (bench: 0.16-0.25 us)


class LiveMixin:
    """What-if rollouts and retrain-on-change (state lives in ``Session``)."""

    def _init_live(self) -> None:
        self._whatif: Optional[WhatIf] = None
        self._whatif_count = 0
        self.retrain_on_change = False       # pdhp-lab serve turns it on
        self._live_cv = threading.Condition()
        self._whatif_req: Optional[tuple] = None      # (scenario, origin, t_request, committed)
        self._retrain_due: Optional[float] = None     # perf_counter time the next retrain may start
        self._retrain_seq = 0                         # bumped by every edit (a newer edit cancels)
        self._retraining = False
        self._retrain_forced = False
        self._retrain_source = ""
        self._retrain_held = False                    # an edit's retrain waits for the running sweep
        self._live_trainer: Optional[Trainer] = None
        self._live_last: dict = {}                    # what the last retrain did (panel, tests)
        self._live_thread: Optional[threading.Thread] = None
        self.whatif_times: list[tuple[float, float]] = []   # (t_request, t_done) perf_counter, instrumentation
        self.retrain_runs = 0                               # trainings the live thread started (tests)
        self._slow_retrains = 0                             # retrains in a row over RETRAIN_MAX_S
        self._last_slow_s = 0.0

    # -- commands -------------------------------------------------------------------
    def set_retrain_on_change(self, on: bool) -> None:
        """Retrain on every edit (see the module docstring)."""
        self.retrain_on_change = bool(on)
        if on:
            with self._lock:
                self._slow_retrains = 0            # (a slow training before it was ticked again: forgotten)
                msg = self._retrain_too_slow()
            if msg:
                self.retrain_on_change = False
                self.show_message(msg, "warning")
                return
            self._after_edit("params")         # train the current scene now
        else:
            self._cancel_live()
        self.mark(Part.GUI, Part.SYNC)

    def preview_obstacle(self, i: int, x: float, y: float) -> None:
        """The what-if of obstacle i at (x, y) while it is dragged (the scenario is not changed)."""
        with self._lock:
            sc = self._scenario
            if self._trained is None or self._state in BUSY or not 0 <= i < len(sc.obstacles):
                return
            obs = list(sc.obstacles)
            obs[i] = replace(obs[i], x=float(x), y=float(y))
            self._request_whatif(replace(sc, obstacles=tuple(obs)), committed=False)

    # -- from the edits -----------------------------------------------------------
    def _after_edit(self, kind: str) -> None:
        """An edit was applied: "scene" (geometry) or "params" (learner parameters, run options)."""
        job = None
        with self._lock:
            if self._state in BUSY:
                return
            if kind == "scene" and self._trained is not None:
                job = (self._scenario, self._origin, time.perf_counter(), True)
            if self.method not in LEARNERS:
                self._retrain_held = False      # (an MPC: nothing to retrain)
            elif self.retrain_on_change and self._sweep is not None and self._sweep.running:
                self._retrain_held = True       # a sweep has the cores: retrained when it ends
                self.mark(Part.GUI)
            elif self.retrain_on_change:
                msg = self._retrain_too_slow()
                if msg:
                    self.retrain_on_change = False
                    self._message, self._message_level = msg, "warning"
                    self.mark(Part.GUI, Part.SYNC)
                else:
                    self._schedule_retrain()
        if job is not None:
            # in the caller's thread (a few ms): the edit and its what-if reach the page in one frame
            with self._live_cv:
                self._whatif_req = None             # (a drag's preview still queued is older)
            self._run_whatif(*job)

    def _schedule_retrain(self, force: bool = False, source: str = "") -> None:
        """A fresh unpaced training of the current scene after ``RETRAIN_DEBOUNCE_S``; a newer
        request cancels the running one. ``force``: even with retrain on change off (a sweep cell);
        ``source`` names what asked for it in the result ("sweep cell 3 (…)"; "": an edit)."""
        with self._live_cv:
            self._retrain_seq += 1
            self._retrain_due = time.perf_counter() + RETRAIN_DEBOUNCE_S
            self._retrain_forced = force
            self._retrain_source = source
            if self._live_trainer is not None:
                self._live_trainer.stop()      # a newer edit cancels the running training
            self._live_cv.notify_all()
        self._ensure_live_thread()
        self.mark(Part.GUI)

    def _retrain_too_slow(self) -> str:
        """(under _lock) Why retrain on change should be off for this scenario ("" if it is fine)."""
        sc = self._scenario
        iters = max_passes(sc, self.method)
        est = sc.steps * iters * self.n_seeds * SEED_STEP_S
        last = self._live_last.get("seconds", 0.0) if self._live_last.get("scenario") == sc else 0.0
        t = max(est, last)
        if t <= RETRAIN_MAX_S:
            return ""
        return (f"Retrain on change is off: a training of this scenario takes about {t:.1f} s "
                f"(more than {RETRAIN_MAX_S:.0f} s; {self.n_seeds} seed(s) × {iters} passes × {sc.steps} steps). "
                "Press Train, or use fewer seeds or iterations and tick it again.")

    def _request_whatif(self, sc: Scenario, committed: bool) -> None:
        """(under _lock) Ask the live thread for the deployed policy on ``sc`` (newest wins)."""
        with self._live_cv:
            self._whatif_req = (sc, self._origin, time.perf_counter(), committed)
            self._live_cv.notify_all()
        self._ensure_live_thread()

    def _cancel_live(self) -> None:
        """Drop pending requests and stop a running retrain (Train, Reset, an upload, close)."""
        self._retrain_held = False
        with self._live_cv:
            self._whatif_req = None
            self._retrain_due = None
            self._retrain_seq += 1
            if self._live_trainer is not None:
                self._live_trainer.stop()
            self._live_cv.notify_all()

    def _close_live(self) -> None:
        with self._live_cv:
            self._live_cv.notify_all()
        th = self._live_thread
        if th is not None and th is not threading.current_thread():
            th.join(5.0)

    def _ensure_live_thread(self) -> None:
        if self._live_thread is None or not self._live_thread.is_alive():
            self._live_thread = threading.Thread(target=self._live_loop, name="pdhp-lab-live", daemon=True)
            self._live_thread.start()

    # -- for the status line and the panel ---------------------------------------------
    def _live_status(self) -> str:
        """(under _lock) The live part of the status line ("" when there is none)."""
        if self._retraining or self._retrain_due is not None:
            return "retraining on the edit…"
        if self._retrain_held and self.retrain_on_change and self.method in LEARNERS:
            return "retrain on change waits for the sweep"
        w = self._whatif
        if w is not None and self._state not in BUSY:
            verdict = "success" if w.metrics.get("success") else (
                "collision" if w.metrics.get("collided") else "no success")
            return f"what-if: {verdict}"
        return ""

    def _live_snapshot(self) -> dict:
        """(under _lock) Retrain-on-change state for the panel."""
        return {"on": self.retrain_on_change, "running": self._retraining or self._retrain_due is not None,
                "last": dict(self._live_last)}

    # -- the live thread ----------------------------------------------------------------
    def _live_loop(self) -> None:
        while not self._closed.is_set():
            job = None
            with self._live_cv:
                while not self._closed.is_set():
                    if self._whatif_req is not None:
                        job, self._whatif_req = ("whatif", self._whatif_req), None
                        break
                    due = self._retrain_due
                    if due is not None:
                        wait = due - time.perf_counter()
                        if wait <= 0:
                            job, self._retrain_due = ("retrain", self._retrain_seq), None
                            break
                        self._live_cv.wait(wait)
                    else:
                        self._live_cv.wait(1.0)
            if job is None:
                return
            try:
                if job[0] == "whatif":
                    self._run_whatif(*job[1])
                else:
                    self._run_retrain(job[1])
            except Exception as exc:      # never let the live thread die
                traceback.print_exc()
                self.show_message(f"live update failed: {type(exc).__name__}: {exc}", "error")

    def _run_whatif(self, sc: Scenario, origin: tuple, t_req: float, committed: bool) -> None:
        with self._lock:
            trained = self._trained
        if trained is None:
            return
        run = what_if(trained, sc, origin)
        self._whatif_count += 1
        w = WhatIf(sc, trained.label, run.metrics, np.asarray(run.rollout.p)[:, 0, :3].copy(), run.mapping,
                   run.note, run.seconds, committed, self._whatif_count, t_req)
        with self._lock:
            if self._trained is not trained or self._state in BUSY:
                return               # a new result meanwhile: this what-if is of the old policy
            self._whatif = w
            t = self._replay_t
            self._set_replay(run.rollout, run.scenario, policy=run.policy)
            self._replay_t = min(t, (len(self._replay_p) - 1) * self._replay_dt)
        self.whatif_times.append((t_req, time.perf_counter()))
        del self.whatif_times[:-1000]
        self.mark(Part.WHATIF, Part.REPLAY, Part.METRICS, Part.GUI, Part.PLOTS)

    def _run_retrain(self, seq: int) -> None:
        with self._lock:
            wanted = self.retrain_on_change or self._retrain_forced
            if self._state in BUSY or not wanted or self.method not in LEARNERS:
                return
            sc = validated(self._scenario)
            method, n_seeds = self.method, self.n_seeds
        passes: list = []
        hist = RunHistory.for_run(method, sc)
        box: dict = {}

        def on_event(ev):
            if isinstance(ev, IterationEvent):
                hist.add(ev)
                passes.append(ev)
                del passes[:-max(self.keep, 1)]
            elif isinstance(ev, (DoneEvent, ErrorEvent)):
                box["ev"] = ev
            if self._retrain_seq != seq:
                trainer.stop()

        trainer = Trainer(sc, method=method, n_seeds=n_seeds, seed=sc.params.seed, on_event=on_event)
        with self._live_cv:
            if self._retrain_seq != seq:
                return
            self._live_trainer = trainer
            self._retraining = True
            self.retrain_runs += 1
        self.mark(Part.GUI)
        t0 = time.perf_counter()
        try:
            trainer.run()
        finally:
            with self._live_cv:
                self._live_trainer = None
                self._retraining = False
        seconds = time.perf_counter() - t0
        ev = box.get("ev")
        with self._lock:
            superseded = self._retrain_seq != seq or self._state in BUSY or sc != self._scenario
            if isinstance(ev, ErrorEvent):
                self._message, self._message_level = ev.message, "error"
            elif isinstance(ev, DoneEvent) and not superseded and ev.result.status == "done":
                self._install_live(ev.result, sc, passes, hist, seconds, self._retrain_source)
            self._live_last = {"seconds": seconds, "scenario": sc,
                               "status": "superseded" if superseded else getattr(getattr(ev, "result", None),
                                                                                 "status", "error")}
            if not superseded:
                # two slow trainings in a row turn it off: one alone may be the kernels' first
                # load or a busy machine (the first retrain took 1.07 s once at a load of 6)
                self._slow_retrains = self._slow_retrains + 1 if seconds > RETRAIN_MAX_S else 0
            if (not superseded and self._slow_retrains >= 2 and self.retrain_on_change
                    and not self._retrain_forced):
                self.retrain_on_change = False
                self._slow_retrains = 0
                self._message = (f"Retrain on change is off: the last two trainings took {self._last_slow_s:.1f} "
                                 f"and {seconds:.1f} s (more than {RETRAIN_MAX_S:.0f} s each). Press Train, or "
                                 "tick it again.")
                self._message_level = "warning"
            if not superseded and seconds > RETRAIN_MAX_S:
                self._last_slow_s = seconds
        self.mark(Part.GUI, Part.SYNC)

    def _install_live(self, r, sc: Scenario, passes: list, hist: RunHistory, seconds: float,
                      source: str = "") -> None:
        """(under _lock) A finished retrain becomes the shown run, as a paced Train would leave it;
        what was said about the run before it goes (a sweep cell's run says which cell it was)."""
        self._run_id += 1
        self._clear_run()
        self._run_method = r.method
        self._run_scenario = sc
        self._n_iter_done = len(hist.it_all) - len(passes)
        for ev in passes:                 # the last passes: drawn trajectories, nominal, progress
            self._add_pass(ev)
        self._hist = hist                 # every pass's curves
        self._run_seeds = tuple(r.seeds)
        self._run_note = phase1_note(sc)          # (a retrain is a learner's: LEARNERS)
        self._install_training(r, sc, live=True, source=source)
        n = len(r.seeds)
        self._message = (f"{source[:1].upper()}{source[1:]}: " + (f"its {n} seeds" if n != 1 else "its seed")
                         + " trained.") if source else ""
        self._message_level = "info"
        if passes:
            ph, it, mx, _ = self._progress
            self._progress = (ph, it, mx, seconds)
        self._state = "done"
        self._stale = False
        if sc == self._scenario:
            self._retrain_held = False    # (this training is of the scene a held retrain was for)
        self._dirty.update((Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.PLOTS, Part.OBSTACLES,
                            Part.METRICS, Part.COMPARE, Part.WHATIF))
        self._wake.set()
