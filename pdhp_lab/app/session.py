"""The lab's session: the scenario being edited, the state machine, the run and its results.
No viser: ``Session`` runs headless (tests drive it without a server), and the lab's view
(``renderer``) and panel (``gui``) read it through ``snapshot()``.

Threads and who may touch what:

* Callers (the panel's callbacks on viser's thread pool, tests) call the public methods.
  Those take ``_lock`` briefly, check the state machine, replace the (immutable) scenario or
  post a command to the trainer, and ``mark`` parts of the view dirty. They never draw.
* The trainer thread (``Trainer.run`` or ``MpcRun.run``) alone owns the learning state. Its
  event callback (``_on_event``) copies what the view needs under ``_lock`` and sleeps to the
  chosen pace (in small slices, so Stop stays responsive).
* The live thread (``live.LiveMixin``) answers edits: the deployed policy on the edited scene
  (what-if) and, when asked, a fresh training after every change.
* The view thread (``renderer``) alone draws.

State machine (``state``)::

    idle --train--> training <--pause/resume--> paused
    training|paused --stop--> stopped      training --(end)--> done
    any --error--> error                    any --reset--> idle
    idle|done|stopped|error --train--> training   (a fresh run)

Scenario edits are refused (``LabBusy``) while training or paused and mark the passes of an
earlier run as stale. Learner parameters may change at any time: they apply to the next run.
"""
from __future__ import annotations

import threading
from typing import Optional

import numpy as np

from ..config import Scenario
from ..deploy import Trained
from ..methods import METHOD_LABELS, MPCS
from ..scenario_io import resolve_scenario
from .. import learn
from .edits import EditsMixin
from .live import LiveMixin
from .plots import RunHistory
from .run import RunMixin
from .state import (BUSY, DEFAULT_PACE, MODES, PACES, Evaluation, Kept, Part, RestoreOffer, State)
from .storage import StorageMixin
from .sweeps import SweepMixin

__all__ = ["Session"]


class Session(RunMixin, EditsMixin, StorageMixin, LiveMixin, SweepMixin):
    """Scenario, run, results and the state machine; thread-safe public methods."""

    def __init__(self, preset: str = "single-obstacle", *, scenario: Scenario | None = None,
                 pace: str = DEFAULT_PACE, keep: int = 10, autosave: bool = False):
        self._lock = threading.RLock()
        self._scenario: Scenario = scenario if scenario is not None else resolve_scenario(preset)
        self._preset = preset if scenario is None else ""
        self._preset_cache: tuple = (None, None)      # (name, its Scenario) for _preset_scenario
        self._state: State = "idle"
        self._stale = False
        self._message = ""
        self._message_level = "info"
        self._mode = MODES[0]
        self._selected: Optional[int] = None
        self._draft: list[tuple[float, float]] = []
        self._new_radius = 1.0
        self.method = "pdhp"
        self.n_seeds = 1
        self.seed: Optional[int] = None     # None: the scenario's params.seed
        self._pace = pace if pace in PACES else DEFAULT_PACE
        self.keep = int(keep)
        # run
        self._run_id = 0
        self._run_method = self.method
        self._trainer = None          # Trainer or MpcRun of the current run (pause/resume/stop)
        self._thread: Optional[threading.Thread] = None
        self._stop_flag = threading.Event()
        self._run_scenario: Optional[Scenario] = None
        self._last_release = 0.0
        self._traj: list[tuple[int, np.ndarray]] = []
        self._nominal: Optional[np.ndarray] = None
        self._hist = RunHistory()
        self._progress = (1, 0, self._scenario.params.max_iter_phase1, 0.0)
        self._n_iter_done = 0
        self._diverged_note = ""
        self._run_seeds: tuple[int, ...] = ()     # the seeds of the current / last training run
        self._run_note = ""                       # where its phase 1 started (run.phase1_note), or ""
        self._result: Optional[Evaluation] = None
        self._trained: Optional[Trained] = None   # the shown result's deployed policy (what-if)
        # per obstacle of the scenario: its index in the trained scene (None: added since)
        self._origin: tuple = tuple(range(len(self._scenario.obstacles)))
        self._replay_p: Optional[np.ndarray] = None
        self._replay_u: Optional[tuple] = None    # (u_bar, field, u) (K, 2) each, for the replay arrows
        self._replay_U: Optional[np.ndarray] = None   # (K, 2) the replayed run's input a_v, a_omega
        self._replay_costs: Optional[dict] = None  # evaluate.cost_breakdown of the replayed run
        self._replay_sc: Optional[Scenario] = None     # the scene the replayed run drove on
        self._replay_sides: Optional[np.ndarray] = None   # its passing side per obstacle (+1 left)
        self._replay_dt = self._scenario.dh
        self._replay_t = 0.0
        self._playing = False
        self._mpc_steps = (0, self._scenario.steps, 0.0)     # (k, K, elapsed_s) of an MPC run
        self._mpc_q: Optional[np.ndarray] = None             # its positions so far (n, 2)
        # comparison: the last result of each method, and which are overlaid
        self._kept: dict[str, Kept] = {}
        self._overlay: set[str] = set(METHOD_LABELS)
        # instrumentation for tests and benchmarks
        self.event_times: dict[tuple[int, int], float] = {}   # (phase, iteration) -> time.time() at the event
        # view plumbing: the renderer waits on _wake and takes _dirty
        self._dirty: set[Part] = set()
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._init_storage(autosave)
        self._init_live()
        self._init_sweeps()

    # ------------------------------------------------------------------ props
    @property
    def state(self) -> State:
        # under the lock: the trainer's event handler changes the state and what goes with it
        # (result, replay, the autosave of the weights) in one locked block
        with self._lock:
            return self._state

    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def stale(self) -> bool:
        return self._stale

    @property
    def result(self) -> Optional[Evaluation]:
        return self._result

    @property
    def message(self) -> str:
        return self._message

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def closed(self) -> bool:
        """``close`` has begun: the server and its widgets are going."""
        return self._closed.is_set()

    @property
    def selected(self) -> Optional[int]:
        return self._selected

    @property
    def draft(self) -> list[tuple[float, float]]:
        return list(self._draft)

    @property
    def pace(self) -> str:
        return self._pace

    def _preset_scenario(self):
        """(under _lock) The preset ``_preset`` as its file defines it (cached), or None."""
        name = self._preset
        if self._preset_cache[0] != name:
            try:
                self._preset_cache = (name, resolve_scenario(name))
            except Exception:
                self._preset_cache = (name, None)
        return self._preset_cache[1]

    @property
    def new_radius(self) -> float:
        """r_o [m] of the next obstacle added with a click."""
        return self._new_radius

    @property
    def preset(self) -> str:
        return self._preset

    @property
    def progress(self):
        """(phase, iteration, max_iterations, elapsed_s) of the last event."""
        return self._progress

    @property
    def iterations_done(self) -> int:
        return self._n_iter_done

    @property
    def history(self) -> RunHistory:
        return self._hist

    @property
    def kept(self) -> dict[str, Kept]:
        """method -> its last result (for comparison)."""
        with self._lock:
            return dict(self._kept)

    @property
    def overlay(self) -> set[str]:
        return set(self._overlay)

    @property
    def restore_offer(self) -> Optional[RestoreOffer]:
        return self._restore

    def is_stale(self, method: str) -> bool:
        """Did the kept result of ``method`` run on another scenario than the current one?"""
        with self._lock:
            k = self._kept.get(method)
            return k is not None and k.scenario != self._scenario

    # ------------------------------------------------------------ view plumbing
    def mark(self, *parts: str) -> None:
        """Ask the view to redraw ``parts`` (``state.Part`` names; a typo raises ValueError)."""
        ps = [Part(p) for p in parts]
        with self._lock:
            self._dirty.update(ps)
        self._wake.set()

    def show_message(self, text: str, level: str = "info") -> None:
        """The panel's message line (level "info", "warning" or "error")."""
        with self._lock:
            self._message = text
            self._message_level = level
        self.mark(Part.GUI)

    _set_message = show_message       # (the name older tests use)

    def clear_message(self, text: str) -> None:
        """Clear the message line if it still says ``text`` (a refusal the user has since acted on)."""
        with self._lock:
            if self._message != text:
                return
            self._message, self._message_level = "", "info"
        self.mark(Part.GUI)

    def _shows_mpc(self) -> bool:
        """The status line speaks of MPC steps (a run of an MPC, or one selected)."""
        if self._state == "idle" and self._result is None:
            return self.method in MPCS
        return self._run_method in MPCS and (self._result is None or self._result.kind == "mpc")

    def status_text(self) -> str:
        """One line that names the phase and the iteration (for an MPC: the step; for uploaded
        weights: the passes the file records)."""
        with self._lock:
            ph, it, mx, el = self._progress
            st = self._state
            mpc = self._shows_mpc()
            head = {"idle": "Ready", "training": "Running" if mpc else "Training", "paused": "Paused",
                    "done": "Done", "stopped": "Stopped", "error": "Error"}[st]
            upload = self._result is not None and self._result.kind == "upload" and st not in BUSY
            if upload:
                head = (f"Uploaded policy (trained on {self._result.trained_on}) deployed on this scene"
                        if self._result.trained_on else "Uploaded policy evaluated")
            elif self._result is not None and self._result.live and st == "done":
                head = f"Trained {self._result.source}" if self._result.source else "Retrained"
            if mpc:
                k, K, el = self._mpc_steps
                if st == "idle":
                    k, K = 0, self._scenario.steps
                m = self.method if st == "idle" else self._run_method
                s = f"{head} · {METHOD_LABELS[m]} · step {k}/{K}"
            elif st == "training" and it == 0 and self._run_method not in MPCS and learn.warming():
                s = f"{head} · compiling the learner (first start only)…"
            elif upload:                                    # no run here: what the file recorded
                h = self._hist
                s = (f"{head} · trained in {len(h.it1)} + {len(h.it2)} passes (phase 1 + 2)"
                     if h.it1 or h.it2 else f"{head} · no training record in the file")
            else:
                if st == "idle":        # (the cap as it is now: set since the last run, or loaded)
                    mx = self._scenario.params.max_iter_phase1 if ph == 1 else self._scenario.params.max_iter_phase2
                s = f"{head} · Phase {ph} · iteration {it}/{mx}"
                res = self._result
                if (st == "done" and res is not None and res.kind == "training" and 0 < it < mx
                        and not any(m.get("diverged") for m in res.metrics)):
                    # ("iteration 28/30" beside a full bar read as two passes short; short, so that
                    # the line still fits the panel)
                    s = f"{head} · Phase {ph} converged at {it}/{mx}"
            if st != "idle" and el:
                s += f" · {el:.1f} s"
            if self._result is not None and st in ("done", "stopped"):
                ms = self._result.metrics
                ok = sum(bool(m.get("success")) for m in ms)
                s += f" · success {ok}/{len(ms)}"
            live = self._live_status()
            if self._stale and not live.startswith("retraining"):
                s += " · stale"
            if live:
                s += f" · {live}"
            elif st not in BUSY and self._sweep is not None and self._sweep.running:
                # (Train is disabled meanwhile, and Reset leaves the sweep alone: say why, and where)
                s += " · a sweep runs (Sweep tab): Train waits"
            return s

    def _total_iterations(self) -> int:
        sc = self._run_scenario or self._scenario
        p = sc.params
        method = self._run_method if self._state != "idle" else self.method
        return p.max_iter_phase1 if method in MPCS else learn.max_passes(sc, method)

    def _progress_pct(self) -> float:
        if self._state == "done":
            return 100.0
        if self._shows_mpc():
            k, K, _ = self._mpc_steps
            return 0.0 if self._state == "idle" else min(100.0, 100.0 * k / max(1, K))
        return min(100.0, 100.0 * self._n_iter_done / max(1, self._total_iterations()))

    def snapshot(self) -> dict:
        """Copy of the view data (for the panel, the renderer and tests)."""
        with self._lock:
            return {
                "state": self._state, "status": self.status_text(), "message": self._message,
                "message_level": self._message_level, "stale": self._stale,
                "busy": self._state in BUSY, "progress": self._progress,
                "n_iter": self._n_iter_done, "total": self._total_iterations(),
                "result": self._result, "history": self._hist, "playing": self._playing,
                "replay_t": self._replay_t,
                "replay_T": 0.0 if self._replay_p is None else (len(self._replay_p) - 1) * self._replay_dt,
                "replay_parts": self._replay_u is not None,
                "scenario": self._scenario, "selected": self._selected, "mode": self._mode,
                "draft": list(self._draft), "diverged": self._diverged_note,
                "pct": self._progress_pct(), "kept": dict(self._kept), "overlay": set(self._overlay),
                "restore": self._restore, "method": self.method, "run_method": self._run_method,
                "run_seeds": self._run_seeds, "run_note": self._run_note, "preset": self._preset, "pace": self._pace,
                # the preset as loaded, or "" once the scene or a parameter was edited
                "preset_unedited": self._preset if self._preset and self._scenario == self._preset_scenario() else "",
                "n_seeds": self.n_seeds, "whatif": self._whatif, "live": self._live_snapshot(),
                "trained": self._trained, "replay_costs": self._replay_costs, "replay_U": self._replay_U,
                "replay_bounds": self._input_bounds(), "sweep": self._sweep_copy(),
            }

    def _input_bounds(self):
        """(under _lock) The bounds (|a_v|, |a_omega|) of the replayed run's input (D7; an MPC's
        constraints), or None."""
        res = self._result
        if res is not None and res.method in MPCS and self._replay_p is not None:
            from ..mpc import MPCConfig          # (casadi is imported by the MPC itself, not here)

            cfg = MPCConfig()
            return (float(cfg.a_v_max), float(cfg.a_omega_max))
        t = self._trained
        if (t is None or not learn.uses_field(t.method, t.variant) or t.variant.u_max is None
                or t.variant.u_max_mode != "total"):
            return None
        return tuple(float(b) for b in t.variant.u_max)

    def close_session(self) -> None:
        """Stop the run and the live and autosave threads (the lab's ``close`` calls it)."""
        try:
            self.stop(timeout=5.0)
            self.stop_sweep(timeout=10.0)
        finally:
            self._cancel_live()
            self._closed.set()
            self._wake.set()
            self._close_live()
            self._close_storage()
