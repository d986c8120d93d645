"""Sweeps in the lab (part of ``Session``): the sweep engine (``pdhp_lab.sweep``) in-process,
on the scenario being edited, in a background thread.

``start_sweep`` builds a spec whose base is the current scenario, inline, and runs it with
``run_sweep`` (the kernel's seed parallelism inside a cell, a process pool for MPC cells); the
rows arrive cell by cell and the view redraws the heatmap (``Part.SWEEP``). ``stop_sweep``
ends it after the cells running now; the finished cells stay. ``start_table1`` runs the two
one-axis sweeps of the paper's Table I. ``load_sweep_cell`` puts a cell's scenario, method and
seeds into the lab and trains them at once (unpaced), so the scene shows the cell's bundle.
No viser here.
"""
from __future__ import annotations

import dataclasses
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Optional

from ..errors import LabBusy
from ..methods import METHOD_LABELS
from ..scenario_io import safe_dump, scenario_to_dict
from .state import BUSY, Part, busy_reason

__all__ = ["SweepMixin", "SweepView", "SWEEP_AXES", "LAB_MAX_SEEDS", "axis_symbol"]

LAB_MAX_SEEDS = 100          # seeds per cell a sweep of the lab may use (the lab trains up to 100)
# the axes the lab offers (label -> spec axis name); every axis of docs/sweeps.md works in a spec file
SWEEP_AXES = {
    "μ (weight of B_o)": "mu", "μ_c (sub-critic W_c)": "mu_c", "β_a (sub-actor rate)": "beta_a",
    "β_c (sub-critic rate)": "beta_c", "α_a (actor-1 rate)": "alpha_a", "α_c (critic-1 rate)": "alpha_c",
    "Q₁ (s·I)": "Q1", "R₁ (s·I)": "R1", "Q₂ (s·I)": "Q2", "R₂ (s·I)": "R2", "κ_o": "kappa_o",
    "κ̄_o": "kappa_bar_o", "r_d [m]": "r_d", "v_r [m/s]": "v_r", "robot radius r [m]": "robot.radius",
    "obstacle 1 offset [m]": "obstacles[0].offset", "obstacle 1 radius [m]": "obstacles[0].radius",
    "obstacle 1 x [m]": "obstacles[0].x", "obstacle 1 y [m]": "obstacles[0].y",
}



def axis_symbol(name: str) -> str:
    """How the panel writes a spec axis: the paper's symbol of the lab's label ("beta_a" -> "β_a",
    "Q2" -> "Q₂"); an axis the lab does not offer keeps its spec name."""
    for label, key in SWEEP_AXES.items():
        if key == name:
            return label.split(" (")[0]
    return name


@dataclass
class SweepView:
    """A sweep of the lab: its specs (one, or two for Table I), rows so far and progress."""

    kind: str                                  # "grid" or "table1"
    specs: list                                # SweepSpec per part
    rows: list = field(default_factory=list)   # per part: rows so far
    cells_total: int = 0
    cells_done: int = 0
    running: bool = True
    stopped: bool = False
    error: str = ""
    started: float = field(default_factory=time.perf_counter)
    elapsed_s: float = 0.0
    version: int = 0


class SweepMixin:
    """The sweep tab's engine side (state lives in ``Session``)."""

    def _init_sweeps(self) -> None:
        self._sweep: Optional[SweepView] = None
        self._sweep_stop = threading.Event()
        self._sweep_thread: Optional[threading.Thread] = None

    @property
    def sweep(self) -> Optional[SweepView]:
        return self._sweep

    def _sweep_copy(self) -> Optional[SweepView]:
        """(under _lock) A copy of the sweep's view for a snapshot: its progress, state and version
        read together. (The live view changes under a reader: a refresh that read ``running``
        before the sweep ended and ``version`` after it showed "running" for good.)"""
        v = self._sweep
        return None if v is None else dataclasses.replace(v, rows=list(v.rows))

    def sweep_spec_dict(self, axes: list[dict], seeds: int = 20, method: str = "pdhp", name: str = "lab-sweep") -> dict:
        """The spec (a mapping, as in a spec file) of a sweep of the current scenario: ``axes`` as
        in docs/sweeps.md, e.g. [{"name": "mu", "logspace": {"start": 0.01, "stop": 100, "num": 8}}]."""
        with self._lock:
            base = scenario_to_dict(self._scenario)
        return {"name": name, "description": f"a sweep of '{base.get('name', 'scenario')}' from the lab",
                "base": base, "methods": [method], "seeds": int(seeds), "axes": list(axes)}

    def start_sweep(self, axes: list[dict], seeds: int = 20, method: str = "pdhp") -> int:
        """Run a 1- or 2-axis sweep of the current scenario in the background; returns its cell count.
        Raises SpecError (naming the field) for a spec that cannot run, LabBusy while one runs."""
        from ..sweep import parse_spec

        if not 1 <= int(seeds) <= LAB_MAX_SEEDS:
            raise ValueError(f"seeds per cell must be 1..{LAB_MAX_SEEDS}, got {seeds}")
        if not 1 <= len(axes) <= 2:
            raise ValueError("the lab sweeps one or two axes (a spec file may have three: pdhp-lab sweep)")
        spec = parse_spec(self.sweep_spec_dict(axes, seeds, method), "sweep")
        return self._start([spec], "grid")

    def start_table1(self, seeds: int = 100) -> int:
        """The paper's Table I on single-obstacle: P-DHP at β_a and CS-based RL at α_a = 0.05, 0.1,
        0.2, 0.4, ``seeds`` seeds each (as ``pdhp-lab reproduce`` computes it)."""
        from ..reproduce import LRS
        from ..sweep import parse_spec

        specs = [parse_spec({"name": f"table1-{m}", "base": "single-obstacle", "methods": [m], "seeds": int(seeds),
                             "axes": [{"name": rate, "values": list(LRS)}]}, "Table I")
                 for m, rate in (("pdhp", "beta_a"), ("cs-rl", "alpha_a"))]
        return self._start(specs, "table1")

    def _start(self, specs: list, kind: str) -> int:
        with self._lock:
            if self._sweep is not None and self._sweep.running:
                raise LabBusy("a sweep is running: Stop it first")
            if self._state in BUSY:
                raise LabBusy(f"{busy_reason(self._state)}: Stop it before a sweep (both would share the cores)")
            n = sum(len(s.cells_list()) for s in specs)
            view = SweepView(kind, specs, [[] for _ in specs], cells_total=n)
            self._sweep = view
            self._sweep_stop = threading.Event()
            stop = self._sweep_stop
        self._cancel_live()
        th = threading.Thread(target=self._sweep_loop, args=(view, stop), name="pdhp-lab-sweep", daemon=True)
        self._sweep_thread = th
        th.start()
        self.mark(Part.SWEEP, Part.GUI)
        return n

    def stop_sweep(self, timeout: float = 30.0) -> None:
        """End the sweep after the cells running now (the finished cells stay)."""
        self._sweep_stop.set()
        th = self._sweep_thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout)
        self.mark(Part.SWEEP, Part.GUI)

    def wait_sweep(self, timeout: float = 120.0) -> bool:
        th = self._sweep_thread
        if th is not None:
            th.join(timeout)
        return th is None or not th.is_alive()

    def _sweep_loop(self, view: SweepView, stop: threading.Event) -> None:
        from ..sweep import run_sweep

        try:
            for part, spec in enumerate(view.specs):
                if stop.is_set():
                    break

                def on_cell(cell, rows, part=part):
                    with self._lock:
                        view.rows[part] = view.rows[part] + list(rows)
                        view.cells_done += 1
                        view.elapsed_s = time.perf_counter() - view.started
                        view.version += 1
                    self.mark(Part.SWEEP)

                run_sweep(spec, None, on_cell=on_cell, stop=stop, figures=False)
        except Exception as exc:
            traceback.print_exc()
            with self._lock:
                view.error = f"{type(exc).__name__}: {exc}"
        finally:
            with self._lock:
                view.running = False
                view.stopped = stop.is_set() and view.cells_done < view.cells_total
                view.elapsed_s = time.perf_counter() - view.started
                view.version += 1
                held, self._retrain_held = self._retrain_held, False
                retrain = held and self.retrain_on_change and self._state not in BUSY
            self.mark(Part.SWEEP, Part.GUI)
            if retrain:                      # the edits made while the sweep had the cores
                self._after_edit("params")

    def load_sweep_cell(self, index: int, part: int = 0) -> str:
        """Load cell ``index`` of the sweep (part ``part`` for Table I): its scenario, method and
        seeds; then train it at once (unpaced) so the scene shows the bundle of its runs."""
        from ..sweep.spec import cell_scenario

        with self._lock:
            view = self._sweep
            if view is None:
                raise LabBusy("no sweep yet: run one first")
            if not 0 <= part < len(view.specs):
                raise ValueError(f"no sweep part {part}")
            spec = view.specs[part]
            cells = spec.cells_list()
            if not 0 <= index < len(cells):
                raise ValueError(f"no cell {index} (the sweep has {len(cells)})")
            if self._state in BUSY:
                raise LabBusy(f"loading a cell refused: {busy_reason(self._state)} — press Stop first")
        cell = cells[index]
        sc = cell_scenario(spec, cell.values, where=f"cell {index}")
        self.load_scenario(sc, frame=False)
        self.set_run_options(method=cell.method, n_seeds=min(spec.seeds, LAB_MAX_SEEDS))
        vals = ", ".join(f"{axis_symbol(k)} = {v:.4g}" for k, v in cell.values)
        label = f"sweep cell {index + 1} ({METHOD_LABELS.get(cell.method, cell.method)}, {vals})"
        if cell.method in METHOD_LABELS and not cell.method.startswith("mpc"):
            self._schedule_retrain(force=True, source=label)
            self._retrain_held = False           # (loading the cell was an edit: it is this training)
            what = f"training its {min(spec.seeds, LAB_MAX_SEEDS)} seeds"
            if view.running:
                what += " beside the running sweep (which it slows)"
        else:
            what = "press Train to run it" + (" once the sweep has ended" if view.running else "")
        msg = f"Loaded {label}: {what}."
        self.show_message(msg)
        return msg

    def sweep_csv(self) -> tuple[str, str]:
        """(file name, CSV text) of the sweep's rows so far (results.csv's columns)."""
        from ..sweep.engine import _rows_csv, result_columns

        with self._lock:
            view = self._sweep
            if view is None or not any(view.rows):
                raise LabBusy("no sweep results yet: run a sweep first")
            parts = [(s, list(r)) for s, r in zip(view.specs, view.rows)]
        text = b"".join(_rows_csv(result_columns(s), rows, header=True) for s, rows in parts).decode("utf-8")
        return f"{parts[0][0].name}-results.csv", text

    def sweep_yaml(self) -> tuple[str, str]:
        """(file name, YAML text) of the sweep's spec (``pdhp-lab sweep`` runs it as it is)."""
        from .. import __version__

        with self._lock:
            view = self._sweep
            if view is None:
                raise LabBusy("no sweep yet: run one first")
            specs = list(view.specs)
        docs = [s.to_dict() for s in specs]                # plain lists and mappings (SweepSpec.to_dict)
        head = f"# exported by pdhp-lab {__version__}: pdhp-lab sweep THIS_FILE --out DIR\n"
        text = head + safe_dump(docs[0], sort_keys=False, allow_unicode=True)
        for d in docs[1:]:          # Table I: the CS-based RL half is a second spec (one axis each)
            text += "\n# the other half (save it as a file of its own):\n" + "".join(
                "# " + line + "\n" for line in safe_dump(d, sort_keys=False, allow_unicode=True).splitlines())
        return f"{specs[0].name}.yaml", text
