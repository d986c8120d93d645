"""Running the lab (part of ``Session``): a paced training or an MPC run in a background
thread, its events, the kept results of each method, run control and the replay.

The trainer thread (``Trainer.run`` or ``MpcRun.run``) alone owns the learning state. Its event
callback (``_on_event``) copies what the view needs under ``_lock`` and then sleeps to the
chosen pace (in small slices, so Stop stays responsive).
"""
from __future__ import annotations

import threading
import time
import traceback
from typing import Optional

import numpy as np

from ..config import Scenario
from ..deploy import Trained, deploy
from ..errors import LabBusy
from ..evaluate import cost_breakdown, passing_sides
from ..evaluate import leader_of
from ..learn import DoneEvent, ErrorEvent, IterationEvent, Trainer, Variant, phase1_start
from ..model import tracking_error
from ..methods import METHOD_LABELS, MPCS
from . import scene as draw
from .baselines import MpcDoneEvent, MpcRun, StepEvent
from .plots import RunHistory
from .state import BUSY, MAX_TRAJ_POINTS, PACES, Evaluation, Kept, Part, State, validated

__all__ = ["RunMixin"]


def phase1_note(sc: Scenario, variant: Variant = Variant()) -> str:
    """The Run tab's note on a training whose phase 1 does not start where the robot is (D12, D14,
    D16), else ""."""
    e0 = tracking_error(leader_of(sc).p_r[0], np.asarray(sc.robot.p0, dtype=float))
    e1 = phase1_start(e0, variant)
    if np.array_equal(e1, e0):
        return ""
    v_r = float(sc.v_r)
    ahead = "behind" if e1[0] >= 0 else "ahead of"

    def heading(e):          # e_theta = theta_r - theta [rad]
        d = float(np.degrees(e[2]))
        return "parallel" if abs(d) < 0.05 else f"{abs(d):.0f}° to the path"

    return (f"Phase 1 trains from {abs(e1[0]):.2f} m {ahead} the leader, {abs(e1[1]):.2f} m off the path, "
            f"{heading(e1)}, at {v_r - e1[3]:.2f} m/s (D12, D14, D16); phase 2 and the replay from the robot: "
            f"{abs(e0[1]):.2f} m off, {heading(e0)}, at {v_r - e0[3]:.2f} m/s.")


class RunMixin:
    """Train, Pause, Stop, Reset, the trainer's events and the replay (state lives in ``Session``)."""

    # ------------------------------------------------------------- training
    def train(self, method: str | None = None, n_seeds: int | None = None, seed: int | None = None) -> None:
        """Start a fresh run in a background thread: training (P-DHP, CS-based RL), paced pass
        by pass, or a closed-loop evaluation (MPC-lc, MPC-dc)."""
        with self._lock:
            if self._state in BUSY:
                raise LabBusy("already training: Pause, Stop or Reset first" if self._state == "training" else
                              "already training, paused: Resume, Stop or Reset first")
            if self._sweep is not None and self._sweep.running:
                raise LabBusy("a sweep is running: Stop it before training (both would share the cores)")
            # (after the checks: a refused Train dropped a held retrain and a cell's training)
            self._cancel_live()
            if method is not None or n_seeds is not None:
                self.set_run_options(method=method, n_seeds=n_seeds)
            sc = validated(self._scenario)
            self._run_id += 1
            rid = self._run_id
            self._run_method = self.method
            self._clear_run()
            self._hist = RunHistory.for_run(self.method, sc)
            self._run_scenario = sc
            stop_flag = threading.Event()
            self._stop_flag = stop_flag
            on_event = lambda ev: self._on_event(rid, stop_flag, ev)  # noqa: E731
            if self.method in MPCS:
                trainer = MpcRun(sc, self.method, on_event=on_event)
                self._mpc_steps = (0, sc.steps, 0.0)
            else:
                trainer = Trainer(sc, method=self.method, n_seeds=self.n_seeds,
                                  seed=sc.params.seed if seed is None else int(seed), on_event=on_event)
            self._trainer = trainer
            self._run_seeds = tuple(getattr(trainer, "seeds", ()))
            self._progress = (1, 0, sc.params.max_iter_phase1, 0.0)
            self._state = "training"
            self._stale = False
            self._message = ""
            self._message_level = "info"
            # (in the Run tab, not on the message line: a line there at every Train moved the tabs down)
            self._run_note = "" if self.method in MPCS else phase1_note(sc)
            self._last_release = 0.0
            th = threading.Thread(target=self._run_trainer, args=(trainer, rid),
                                  name=f"pdhp-lab-trainer-{rid}", daemon=True)
            self._thread = th
            th.start()
        self.mark(Part.OBSTACLES, Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.WHATIF)

    def _run_trainer(self, trainer, rid: int) -> None:
        try:
            trainer.run()
        except Exception as exc:  # Trainer.run does not raise; belt and braces
            self._on_event(rid, self._stop_flag, ErrorEvent(f"training failed: {exc}", traceback.format_exc()))

    def _clear_run(self) -> None:
        """(under _lock) Forget the run and what it showed."""
        self._traj = []
        self._nominal = None
        self._hist = RunHistory()
        self._result = None
        self._trained = None
        self._whatif = None
        self._replay_p = None
        self._replay_u = None
        self._replay_U = None
        self._replay_costs = None
        self._replay_sc = None
        self._replay_sides = None
        self._replay_t = 0.0
        self._playing = False
        self._n_iter_done = 0
        self._diverged_note = ""
        self._run_seeds = ()
        self._run_note = ""
        self.event_times = {}
        self._progress = (1, 0, self._scenario.params.max_iter_phase1, 0.0)
        self._mpc_steps = (0, self._scenario.steps, 0.0)
        self._mpc_q = None

    def _add_pass(self, ev: IterationEvent) -> None:
        """(under _lock) One pass of the run: its drawn trajectory, the curves, the note on
        diverged seeds."""
        self._n_iter_done += 1
        # uniform thinning only: the view simplifies the passes it draws (renderer._simplified)
        q0 = draw.downsample(draw.drawable(np.asarray(ev.q)[:, 0, :]), MAX_TRAJ_POINTS, tol=0.0)
        self._traj.append((self._n_iter_done - 1, q0))
        del self._traj[:-max(self.keep, 50)]
        if ev.q_nominal is not None and (ev.iteration == 1 or self._nominal is None):
            # e_bar is fixed for the whole of phase 2: simplified once, not every pass
            self._nominal = draw.downsample(draw.drawable(np.asarray(ev.q_nominal)[:, 0, :]), 400)
        self._hist.add(ev)
        self._progress = (ev.phase, ev.iteration, ev.max_iterations, ev.elapsed_s)
        if np.any(ev.diverged):
            seeds = ev.seeds or tuple(range(len(ev.diverged)))
            bad = [str(seeds[j]) for j in np.flatnonzero(ev.diverged)]
            if len(bad) == len(seeds):
                who = "the seed" if len(bad) == 1 else "every seed"
                self._diverged_note = (f"Diverged: {who} (phase {ev.phase}, iteration {ev.iteration}). "
                                       "Try smaller learning rates (α_a, α_c, β_a, β_c) or a smaller "
                                       "'initial weights ±' (Parameters).")
            else:
                self._diverged_note = (f"Diverged: seed {', '.join(bad)} (phase {ev.phase}, "
                                       f"iteration {ev.iteration}); the others continue.")

    def _install_training(self, r, sc: Scenario, live: bool = False, source: str = "") -> list:
        """(under _lock) A finished training (``TrainResult`` on ``sc``) becomes the shown result:
        its weights documents, replay, kept result and deployed policy. Returns the documents."""
        from . import files

        variant = getattr(r, "variant", None)
        docs = [files.weights_document(sc, r.method, s, w, m, variant)
                for s, w, m in zip(r.seeds, r.weights, r.metrics or [{}] * len(r.seeds))]
        self._result = Evaluation("training", r.status, r.method, tuple(r.seeds),
                                  list(r.metrics), docs, r.rollout, source=source, scenario=sc, run=self._run_id,
                                  live=live)
        ok = [j for j, m in enumerate(r.metrics) if m.get("success")]
        j = ok[0] if ok else 0
        self._trained = (Trained.from_result(r.method, sc, r.weights[j], variant, self._preset or sc.name)
                         if r.weights else None)
        self._origin = tuple(range(len(sc.obstacles)))
        self._whatif = None
        # the replay shows seed 0's final run: its arrows need seed 0's weights
        self._set_replay(r.rollout, sc, Trained.from_result(r.method, sc, r.weights[0], variant)
                         if r.weights else None)
        if r.rollout is not None:
            self._keep_result(r.method, r.rollout, list(r.metrics), sc, "run")
        if r.status == "done" and docs:   # Train's run and Retrain on change's alike
            self._autosave_weights(docs[j])
        return docs

    def _on_event(self, rid: int, stop_flag: threading.Event, ev) -> None:
        """Trainer thread: copy what the view needs, then keep the pace."""
        t_event = time.time()
        with self._lock:
            if rid != self._run_id:
                return          # an old run (after Reset): ignore
            if isinstance(ev, IterationEvent):
                self.event_times[(ev.phase, ev.iteration)] = t_event
                self._add_pass(ev)
                self._dirty.update((Part.TRAJ, Part.GUI, Part.PLOTS))
            elif isinstance(ev, StepEvent):
                self._mpc_steps = (ev.step, ev.steps, ev.elapsed_s)
                self._mpc_q = ev.q
                self._dirty.update((Part.TRAJ, Part.GUI))
            elif isinstance(ev, MpcDoneEvent):
                sc = self._run_scenario or self._scenario
                self._mpc_steps = (ev.step, ev.steps, ev.elapsed_s)
                label = METHOD_LABELS[ev.method]
                if ev.rollout is not None:
                    self._result = Evaluation("mpc", ev.status, ev.method, (0,), list(ev.metrics), [],
                                              ev.rollout, scenario=sc, run=self._run_id)
                    self._set_replay(ev.rollout, sc)
                    self._mpc_q = draw.downsample(np.asarray(ev.rollout.p)[:, 0, :2], MAX_TRAJ_POINTS)
                    self._keep_result(ev.method, ev.rollout, list(ev.metrics), sc, "run")
                    m = ev.metrics[0]
                    if m.get("solver_failures"):
                        self._message = (f"{label}: {m['solver_failures']} of {m.get('solves', '?')} solves "
                                         "failed (each replaced by the fallback control).")
                        self._message_level = "warning"
                else:
                    self._message = f"{label} evaluation stopped at step {ev.step}/{ev.steps}: no result."
                self._state = "stopped" if ev.status == "stopped" else "done"
                self._dirty.update((Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.PLOTS,
                                    Part.OBSTACLES, Part.METRICS, Part.COMPARE))
            elif isinstance(ev, DoneEvent):
                r = ev.result
                sc = self._run_scenario or self._scenario
                self._install_training(r, sc)
                self._state = "stopped" if r.status == "stopped" else "done"
                if r.rollout is None:
                    self._message = "The run ended without a deployed-policy rollout."
                self._dirty.update((Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.PLOTS,
                                    Part.OBSTACLES, Part.METRICS, Part.COMPARE, Part.WHATIF))
            elif isinstance(ev, ErrorEvent):
                self._state = "error"
                self._message = ev.message
                self._message_level = "error"
                if ev.detail:
                    print(ev.detail, flush=True)
                self._dirty.update((Part.GUI, Part.OBSTACLES))
        self._wake.set()
        if isinstance(ev, IterationEvent):
            self._keep_pace(stop_flag)

    def _keep_result(self, method: str, rollout, metrics: list, sc: Scenario, source: str,
                     trained_on: str = "") -> None:
        """(under _lock) Keep this as the last result of ``method`` (first successful seed).
        ``trained_on``: an uploaded policy trained on another scene (the Compare row says so)."""
        if rollout is None or not metrics:
            return
        ok = [j for j, m in enumerate(metrics) if m.get("success")]
        j = ok[0] if ok else 0
        q = draw.downsample(np.asarray(rollout.p)[:, j, :2], 400)
        self._kept[method] = Kept(method, q, dict(metrics[j]), sc, source, self._run_id, trained_on=trained_on,
                                  seeds=len(metrics), seed=metrics[j].get("seed"), any_success=bool(ok))

    def set_overlay(self, method: str, shown: bool) -> None:
        """Overlay (or hide) the kept result of ``method`` in the scene."""
        if method not in METHOD_LABELS:
            raise ValueError(f"method must be one of {', '.join(METHOD_LABELS)}, got {method!r}")
        with self._lock:
            (self._overlay.add if shown else self._overlay.discard)(method)
        self.mark(Part.COMPARE, Part.GUI)

    def clear_kept(self) -> None:
        """Forget the kept results of every method."""
        with self._lock:
            self._kept = {}
        self.mark(Part.COMPARE, Part.GUI)

    def _keep_pace(self, stop_flag: threading.Event) -> None:
        rate = PACES.get(self._pace)
        if rate is None:
            self._last_release = time.perf_counter()
            return
        target = self._last_release + 1.0 / rate
        while not stop_flag.is_set():
            rest = target - time.perf_counter()
            rate2 = PACES.get(self._pace)
            if rate2 != rate:          # pace changed while waiting
                if rate2 is None:
                    break
                target += 1.0 / rate2 - 1.0 / rate
                rate = rate2
                continue
            if rest <= 0:
                break
            time.sleep(min(0.02, rest))
        self._last_release = time.perf_counter()

    # ------------------------------------------------------------- run control
    def pause(self) -> None:
        with self._lock:
            if self._state != "training" or self._trainer is None:
                raise LabBusy(f"nothing to pause (state: {self._state})")
            self._trainer.pause()
            self._state = "paused"
            self._clear_warning()
        self.mark(Part.GUI)

    def resume(self) -> None:
        with self._lock:
            if self._state != "paused" or self._trainer is None:
                raise LabBusy(f"nothing to resume (state: {self._state})")
            self._trainer.resume()
            self._state = "training"
            self._clear_warning()
        self.mark(Part.GUI)

    def _clear_warning(self) -> None:
        """A refusal message is about the last attempt; the next command clears it."""
        if self._message_level == "warning":
            self._message = ""
            self._message_level = "info"

    def toggle_pause(self) -> None:
        if self._state == "paused":
            self.resume()
        else:
            self.pause()

    def stop(self, timeout: float = 10.0) -> State:
        """Stop the run; waits (up to timeout) for the trainer to finish its result."""
        with self._lock:
            th = self._thread
            if self._state in BUSY and self._trainer is not None:
                self._stop_flag.set()
                self._trainer.stop()
        if th is not None and th is not threading.current_thread():
            th.join(timeout)
        self.mark(Part.GUI)
        return self._state

    def reset(self) -> None:
        """Stop any run and clear its trajectories, plots and results (the scenario stays)."""
        self.stop()
        self._cancel_live()
        with self._lock:
            self._run_id += 1
            self._clear_run()
            self._trainer = None
            self._thread = None
            self._run_scenario = None
            self._state = "idle"
            self._stale = False
            self._message = ""
        self.mark(Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.PLOTS, Part.OBSTACLES, Part.METRICS,
                  Part.WHATIF)

    def wait(self, states=("done", "stopped", "error"), timeout: float = 60.0) -> State:
        """Block until the state is one of ``states`` (tests, scripts)."""
        t_end = time.monotonic() + timeout
        while self.state not in states and time.monotonic() < t_end:
            time.sleep(0.01)
        return self.state

    def wait_iterations(self, n: int, timeout: float = 60.0) -> int:
        t_end = time.monotonic() + timeout
        while self._n_iter_done < n and time.monotonic() < t_end and self._state in BUSY:
            time.sleep(0.01)
        return self._n_iter_done

    # ------------------------------------------------------------- replay
    def _set_replay(self, rollout, sc: Scenario, trained: Optional[Trained] = None, policy=None) -> None:
        """(under _lock) Replay robot 0 of ``rollout`` (run on ``sc``): its poses, its cost term
        by term and, with its policy (or ``trained``'s on its own scene), the input's parts."""
        self._replay_u = None
        self._replay_costs = None
        self._replay_sides = None
        if rollout is None:
            self._replay_p = None
            self._replay_U = None               # (its input charts go with it)
            return
        p = np.asarray(rollout.p)
        self._replay_p = p[:, 0, :3].copy()
        self._replay_dt = float(sc.dh)
        self._replay_t = 0.0
        self._playing = False
        self._replay_U = np.asarray(rollout.u)[:, 0, :].copy()
        self._replay_sc = sc
        self._replay_sides = passing_sides(sc, self._replay_p[:, :2])
        try:
            self._replay_costs = cost_breakdown(sc, rollout, 0)
            if policy is None and trained is not None:
                policy = deploy(trained, trained.scenario)[0]
            if policy is not None:
                self._replay_u = policy.parts(rollout, 0)
        except Exception:          # arrows and costs are an aid: a replay without them is still a replay
            traceback.print_exc()

    def replay_play(self, play: bool | None = None) -> None:
        with self._lock:
            if self._replay_p is None:
                raise LabBusy("no replay yet: train (or upload weights) first")
            play = (not self._playing) if play is None else bool(play)
            T = (len(self._replay_p) - 1) * self._replay_dt
            if play and self._replay_t >= T - 1e-9:
                self._replay_t = 0.0
            self._playing = play
        self.mark(Part.REPLAY, Part.REPLAY_GUI, Part.GUI)

    def replay_seek(self, t: float) -> None:
        with self._lock:
            if self._replay_p is None:
                return
            T = (len(self._replay_p) - 1) * self._replay_dt
            self._replay_t = float(min(max(t, 0.0), T))
        self.mark(Part.REPLAY)
