"""Files and autosave of the lab (part of ``Session``): export and upload of weights and
scenarios, and the autosave thread.

Autosave (``Lab(autosave=True)``, as ``pdhp-lab serve`` runs it): the scenario after every
change and the weights after every finished training go to ``pdhp_lab.autosave``'s data
directory, written by one autosave thread; an autosave found at start is offered for
restoring, never restored silently.
"""
from __future__ import annotations

import threading
import time
from typing import Optional

from ..deploy import Trained, paired, what_if
from ..errors import LabBusy
from ..methods import METHOD_LABELS
from ..scenario_io import ScenarioError, dumps_scenario, loads_scenario
from ..weights import diverged_note
from . import files
from .plots import history_from_metrics
from .state import AUTOSAVE_DEBOUNCE_S, BUSY, Evaluation, Part, RestoreOffer, busy_reason

__all__ = ["StorageMixin"]


class StorageMixin:
    """Weights and scenario files, the autosave (state lives in ``Session``)."""

    def _init_storage(self, autosave: bool) -> None:
        self._autosave = bool(autosave)
        self._restore: Optional[RestoreOffer] = None
        self._save_pending: dict[str, object] = {}
        self._save_wake = threading.Event()
        self._save_cv = threading.Condition()
        self._save_seq = [0, 0]       # (requested, written)
        self._autosave_error = ""
        self._saver: Optional[threading.Thread] = None
        if self._autosave:
            self._find_autosave()
            self._saver = threading.Thread(target=self._autosave_loop, name="pdhp-lab-autosave", daemon=True)
            self._saver.start()

    def _close_storage(self) -> None:
        if self._saver is not None:          # write what is pending, then end
            self._save_wake.set()
            self._saver.join(5.0)

    # ------------------------------------------------------------- files
    def _export_evaluation(self) -> tuple[Evaluation, int]:
        with self._lock:
            res = self._result
        if res is not None and res.kind == "mpc":
            raise LabBusy(f"{METHOD_LABELS[res.method]} has no weights to export: it solves an optimal "
                          "control problem at every step (train P-DHP or CS-based RL for weights)")
        if res is None or not res.weights:
            raise LabBusy("no weights yet: train (or upload weights) first")
        ok = [j for j, m in enumerate(res.metrics) if m.get("success")]
        return res, (ok[0] if ok else 0)

    def export_weights(self) -> tuple[str, str]:
        """(file name, JSON text) of the weights of the run (first successful seed)."""
        res, j = self._export_evaluation()
        doc = res.weights[j]
        seed = res.seeds[j] if j < len(res.seeds) else j
        sc_name = (doc.get("scenario") or {}).get("name", "scenario") if isinstance(doc, dict) else "scenario"
        return f"weights-{sc_name}-{res.method}-seed{seed}.json", files.weights_json(doc)

    def scenario_yaml(self) -> tuple[str, str]:
        sc = self._scenario
        name = "".join(c if c.isalnum() or c in "-_" else "-" for c in sc.name) or "scenario"
        return f"{name}.yaml", dumps_scenario(sc)

    def load_file(self, name: str, content: bytes) -> str:
        """An uploaded weights JSON (evaluated on the current scenario) or a
        scenario YAML (loaded). Returns a one-line description; raises
        ScenarioError / files.WeightsFileError / LabBusy / ValueError."""
        name = files.display_name(name)      # only ever shown: never opened
        kind = files.sniff_upload(name, content)
        if kind == "scenario":
            with self._lock:
                if self._state in BUSY:
                    raise LabBusy(f"loading a scenario refused: {busy_reason(self._state)} — press Stop first")
            try:
                sc = loads_scenario(content, name)
            except ScenarioError as exc:
                if name.lower().endswith((".yaml", ".yml")):
                    raise
                why = str(exc)[len(name) + 2:] if str(exc).startswith(name + ": ") else str(exc)
                raise ScenarioError(f"{name}: neither a weights file (.json, from Export weights) nor a scenario "
                                    f"(.yaml) the lab can read (as a scenario: {why})") from None
            self.load_scenario(sc)
            with self._lock:
                self._preset = ""
            return f"Loaded scenario '{sc.name}' from {name}."
        with self._lock:
            if self._state in BUSY:
                raise LabBusy(f"loading weights refused: {busy_reason(self._state)} — press Stop first")
        doc = files.parse_weights(content, name)
        return self._evaluate_weights(doc, name)

    def _evaluate_weights(self, doc: dict, name: str) -> str:
        """Replay and evaluate loaded weights on the current scenario (the result replaces the
        shown one only once the evaluation succeeded). The file's obstacles map onto the
        scenario's by index when both have as many, else by nearest centre (``deploy``)."""
        self._cancel_live()
        with self._lock:
            sc = self._scenario
        trained = Trained.from_weights(doc, name)
        origin = paired(trained.scenario, sc)
        run = what_if(trained, sc, origin)
        rec = doc.get("metrics") if isinstance(doc, dict) and isinstance(doc.get("metrics"), dict) else {}
        ms = [{**run.metrics, **{k: rec[k] for k in ("phase1_iterations", "phase2_iterations")
                                 if isinstance(rec.get(k), int) and not isinstance(rec.get(k), bool)}}]
        t = trained.scenario          # the scene it was trained on (the deployed law keeps its params)
        other = (t.dh, t.v_r, t.robot, t.path, t.obstacles) != (sc.dh, sc.v_r, sc.robot, sc.path, sc.obstacles)
        method = trained.method if trained.method in METHOD_LABELS else "pdhp"
        seed = doc.get("seed", 0) if isinstance(doc, dict) else 0
        with self._lock:
            if self._state in BUSY:
                raise LabBusy(f"loading weights refused: {busy_reason(self._state)} — press Stop first")
            self._run_id += 1      # detach any finished run
            self._clear_run()
            self._result = Evaluation("upload", "evaluated", method, (seed,), ms, [files.exportable(doc)],
                                      run.rollout, source=name, scenario=trained.scenario, run=self._run_id,
                                      trained_on=t.name if other else "")
            self._hist = history_from_metrics(doc.get("metrics") if isinstance(doc, dict) else None)
            self._trained = trained
            self._origin = tuple(range(len(sc.obstacles))) if origin is not None else (None,) * len(sc.obstacles)
            self._set_replay(run.rollout, run.scenario, policy=run.policy)
            self._stale = False
            self._state = self._state if self._state in ("idle", "error") else "done"
            if self._state == "error":
                self._state = "idle"
            note = "; ".join(x for x in (run.note, diverged_note(rec)) if x)
            note = f" ({note})" if note else ""
            where = (f"as a what-if: trained on '{t.name}', deployed on this scene, which differs from it"
                     if other else f"on '{sc.name}', the scene it was trained on")
            self._message = (f"Evaluated {name} ({METHOD_LABELS.get(method, method)}) {where}: "
                             + ("success" if ms[0]["success"] else "no success") + note)
            self._message_level = "info"
            self._playing = True
            self._keep_result(method, run.rollout, ms, sc, name, trained_on=t.name if other else "")
        self.mark(Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.PLOTS, Part.METRICS, Part.COMPARE,
                  Part.WHATIF)
        return self._message

    # ------------------------------------------------------------- autosave
    def _find_autosave(self) -> None:
        """(init) Look for an autosave; keep it as an offer, report damaged files."""
        from .. import autosave

        sc, w, msgs = autosave.load_autosave()
        if msgs:
            self._message = "Autosave: " + "; ".join(msgs)
            self._message_level = "warning"
        if sc is None and w is None:
            return
        times = []
        for name in (autosave.SCENARIO_FILE, autosave.WEIGHTS_FILE):
            try:
                times.append((autosave.data_dir() / name).stat().st_mtime)
            except OSError:
                pass
        saved = time.strftime("%Y-%m-%d %H:%M", time.localtime(max(times))) if times else "earlier"
        self._restore = RestoreOffer(sc, w, saved)

    def restore_session(self) -> str:
        """Load the autosaved scenario and evaluate the autosaved weights on it."""
        with self._lock:
            offer = self._restore
            if offer is None:
                raise LabBusy("no autosaved session to restore")
            if self._state in BUSY:
                raise LabBusy(f"restoring refused: {busy_reason(self._state)} — press Stop first")
        done = []
        if offer.scenario is not None:
            self.load_scenario(offer.scenario)
            with self._lock:
                self._preset = ""
            done.append(f"scenario '{offer.scenario.name}'")
        with self._lock:
            self._restore = None
        if offer.weights is not None:
            try:
                self._evaluate_weights(offer.weights, "autosaved weights")
                done.append("weights (evaluated on it)")
            except Exception as exc:       # weights of another scenario's shape, ...
                self.show_message(f"Restored {' and '.join(done) or 'nothing'}; the autosaved weights "
                                  f"could not be evaluated: {exc}", "warning")
                return self._message
            if offer.scenario is None:
                self._autosave_scenario(self._scenario)
            self._autosave_weights(files.exportable(offer.weights))
        self.show_message(f"Restored the last session: {' and '.join(done)}.")
        return self._message

    def dismiss_restore(self) -> None:
        """Start fresh: forget the offer (the files are replaced by the next change)."""
        with self._lock:
            self._restore = None
            if self._message.startswith("Autosave:"):
                self._message = ""
        self.mark(Part.GUI)

    def _autosave_scenario(self, sc) -> None:
        if self._autosave:
            self._queue_save("scenario", sc)

    def _autosave_weights(self, doc: dict) -> None:
        if self._autosave:
            self._queue_save("weights", doc)

    def _queue_save(self, what: str, obj) -> None:
        with self._save_cv:
            self._save_pending[what] = obj
            self._save_seq[0] += 1
        self._save_wake.set()

    def autosave_flush(self, timeout: float = 5.0) -> bool:
        """Block until everything queued for autosave so far is on disk."""
        if not self._autosave:
            return True
        with self._save_cv:
            target = self._save_seq[0]
            return self._save_cv.wait_for(lambda: self._save_seq[1] >= target or self._closed.is_set(),
                                          timeout)

    def _autosave_loop(self) -> None:
        """The autosave thread: writes the newest pending scenario / weights
        (atomically, by pdhp_lab.autosave); a failure is reported, never raised."""
        from .. import autosave

        while True:
            self._save_wake.wait()
            if not self._closed.is_set():
                time.sleep(AUTOSAVE_DEBOUNCE_S)    # coalesce a burst of edits (typing, dragging)
            self._save_wake.clear()
            with self._save_cv:
                pending, self._save_pending = self._save_pending, {}
                target = self._save_seq[0]
            err = ""
            for what, obj in pending.items():
                try:
                    if what == "scenario":
                        autosave.save_scenario_autosave(obj)
                    else:
                        autosave.save_weights_autosave(obj)
                except Exception as exc:
                    err = f"Autosave failed ({what}): {type(exc).__name__}: {exc}"
            if err and err != self._autosave_error:
                self.show_message(err, "warning")
            self._autosave_error = err
            with self._save_cv:
                self._save_seq[1] = max(self._save_seq[1], target)
                self._save_cv.notify_all()
            if self._closed.is_set():
                with self._save_cv:
                    if not self._save_pending:
                        return
