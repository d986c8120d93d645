"""Live uPlot charts of the learning run: J_r1 / J_r2 (Fig. 4), the eta_o
entries (Fig. 6) and the clearance per iteration.

``RunHistory`` is plain data (filled from the trainer's events, or from a weights
file's record: ``history_from_metrics``; read by the view thread); ``Plots`` owns
the GUI handles, makes the charts with the first run and re-sends a series only
when it changed. With several seeds the curves are the mean over the seeds that
have not diverged (the clearance curve is their minimum).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["RunHistory", "Plots", "history_from_metrics", "nice_ceil", "CHART_PADDING"]

_SCALES = {"x": {"time": False}}
CHART_PADDING = (10, 24, 0, 0)   # [px] top, right, bottom, left: room for a tick label at the top edge
#                                 (viser's default top of 0 clipped it in half: "0.4" of the clearance)
_E0 = np.zeros(1)   # one placeholder point: a chart created empty never draws later data
_ETA_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728")


@dataclass
class RunHistory:
    """Per-iteration scalars of one run (appended by the event callback)."""

    it1: list = field(default_factory=list)      # phase-1 iteration numbers
    J1: list = field(default_factory=list)       # mean J_r1 over the seeds not diverged
    it2: list = field(default_factory=list)
    J2: list = field(default_factory=list)
    eta: list = field(default_factory=list)      # (4,) eta_1 entries, mean over the seeds (phase 2)
    it_all: list = field(default_factory=list)   # global iteration index 1..
    clearance: list = field(default_factory=list)  # min over the seeds [m] (nan: not plotted)
    version: int = 0
    phase1_blind: bool = False     # phase 1 learns the path without the obstacles (P-DHP, warm CS-RL)
    method: str = ""               # the run's method ("": none, or a file's record)
    empty_note: str = ""           # why there are no curves, when there are none ("": no run yet)

    @classmethod
    def for_run(cls, method: str, sc) -> "RunHistory":
        """The history of a run of ``method`` on ``sc``: phase 1's passes drive through the
        obstacles when it learns the path alone, so their clearance is not plotted."""
        from ..learn import Variant, phases

        p = sc.params
        return cls(phase1_blind=phases(method, len(sc.obstacles), Variant()) == [1, 2], method=method,
                   empty_note=MPC_NOTE if method.startswith("mpc") else
                   NO_PASSES_NOTE if p.max_iter_phase1 == 0 and p.max_iter_phase2 == 0 else "")

    def add(self, ev) -> None:
        """One pass; every curve is over the seeds that have not diverged."""
        live = ~np.asarray(ev.diverged, dtype=bool)
        J = ev.mean_J()
        if ev.phase == 1:
            self.it1.append(ev.iteration)
            self.J1.append(J)
        else:
            self.it2.append(ev.iteration)
            self.J2.append(J)
            if ev.eta is not None and np.size(ev.eta) >= 4:
                e = np.asarray(ev.eta, float)[live, 0]      # (live seeds, 2, 2) of obstacle 1
                self.eta.append(e.reshape(len(e), 4).mean(axis=0) if len(e) else np.full(4, math.nan))
        self.it_all.append(len(self.it_all) + 1)
        c = np.asarray(ev.clearance, float)[live]
        # (no obstacles: inf, nothing to plot; phase 1 without the obstacles: not plotted either)
        blind = ev.phase == 1 and self.phase1_blind
        self.clearance.append(float(c.min()) if c.size and np.all(np.isfinite(c)) and not blind else math.nan)
        self.version += 1


def nice_ceil(x: float) -> float:
    """The smallest of 1, 2, 2.5, 5 times a power of ten that is >= x > 0 (a tick uPlot labels);
    x itself when it is not a finite positive number."""
    if not (math.isfinite(x) and x > 0):
        return x
    k = 10.0 ** math.floor(math.log10(x))
    return next(m * k for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * k >= x * (1 - 1e-12))


def _note_for(h: RunHistory) -> str:
    """The line above the charts for ``h`` ("": none): why there are no curves, or that phase 2's
    come with phase 2."""
    if not (h.it1 or h.it2):
        return h.empty_note or FIRST_RUN_NOTE
    if not h.it2 and h.phase1_blind:
        return "J_r2, η and the clearance of phase 2 appear with phase 2."
    return ""


def _fit_ranges(chart, ys, x, include_zero: bool = False, floor: float = 0.0) -> None:
    """A fixed y range with room above the data: uPlot's own put the top tick's label on the
    chart's edge, where it was clipped ("1,200" of J_r2 while training). The x range is fixed
    too (the iterations ``x``): with a fixed y range, a chart whose first data was one point
    kept that point's x range in the browser while its data grew (measured: x -2.25 … 1 with
    14 iterations drawn off the chart)."""
    v = np.concatenate([np.asarray(y, dtype=float).ravel() for y in ys]) if ys else np.zeros(0)
    v = v[np.isfinite(v)]
    if not v.size or not len(x):
        return
    lo, hi = float(v.min()), float(v.max())
    if include_zero:
        lo, hi = min(0.0, lo), max(0.0, hi)
    span = max(hi - lo, floor, 1e-9 + 0.05 * max(abs(hi), abs(lo)))
    # ends on a round step (about a third of the span), so that two or more ticks fall inside
    # (634 … 6870 showed the one tick 5,000), and a quarter step of room above the top one
    step = nice_ceil(span / 3.0)
    y0, y1 = math.floor(lo / step) * step, (math.ceil(hi / step) + 0.25) * step
    x0, x1 = float(np.min(x)), float(np.max(x))
    scales = {"x": {"time": False, "auto": False, "range": (x0, max(x1, x0 + 1.0))},
              "y": {"auto": False, "range": (y0, y1)}}
    if chart.scales != scales:
        chart.scales = scales


def history_from_metrics(m: dict) -> RunHistory:
    """The curves of the training recorded in a weights file's ``metrics`` (``J_r1``, ``J_r2``,
    ``eta_per_iteration``, ``clearance_per_iteration``: one seed, as the learner wrote them);
    an empty history when the file holds none. Malformed entries are skipped, never raised."""
    h = RunHistory(method=str(m.get("method", "")) if isinstance(m, dict) else "")

    def floats(key):
        v = m.get(key) if isinstance(m, dict) else None
        try:
            a = np.asarray(v if isinstance(v, list) else [], dtype=float)
        except (TypeError, ValueError):
            return np.zeros(0)
        return a if a.ndim >= 1 else np.zeros(0)

    J1, J2, C = floats("J_r1"), floats("J_r2"), floats("clearance_per_iteration")
    E = floats("eta_per_iteration")
    h.empty_note = NO_RECORD_NOTE
    if J1.ndim != 1 or J2.ndim != 1:
        return h
    h.it1 = list(range(1, len(J1) + 1))
    h.J1 = J1.tolist()
    h.it2 = list(range(1, len(J2) + 1))
    h.J2 = J2.tolist()
    if E.ndim == 4 and E.shape[0] == len(J2) and E.shape[2:] == (2, 2):
        h.eta = [row for row in E[:, 0].reshape(len(E), 4)]          # obstacle 1
    h.it_all = list(range(1, len(J1) + len(J2) + 1))
    h.clearance = [math.nan] * len(J1) + (C.tolist() if C.ndim == 1 and len(C) == len(J2)
                                          else [math.nan] * len(J2))
    h.version = 1
    return h


X_LABEL_FONT = "12px system-ui, -apple-system, sans-serif"
CLR_TITLE = "min clearance per iteration (phase 2)"
CLR_TITLE_1 = "min clearance per iteration (phase 1)"
CLR_TITLE_ALL = "min clearance per pass (phase 1, then 2)"


def clearance_series(h: RunHistory) -> tuple[np.ndarray, np.ndarray, str]:
    """(x, clearance [m], title) of the passes whose clearance is plotted. Only those: the others
    (phase 1 learning the path alone, a pass without obstacles) have none, and a curve drawn
    through them showed phase 2's first value as a plateau over phase 1. When only phase 2's
    passes have one, x is phase 2's iteration, as on the J_r2 and η charts; when only phase 1's,
    phase 1's; otherwise the pass number over both phases."""
    n1 = len(h.it1)
    idx = [i for i, c in enumerate(h.clearance) if math.isfinite(c)]
    c = np.asarray([h.clearance[i] for i in idx], float)
    if all(i >= n1 for i in idx) and len(h.it2) >= len(h.clearance) - n1:
        return np.asarray([h.it2[i - n1] for i in idx], float), c, CLR_TITLE
    if all(i < n1 for i in idx):
        return np.asarray([h.it1[i] for i in idx], float), c, CLR_TITLE_1
    return np.asarray([h.it_all[i] for i in idx], float), c, CLR_TITLE_ALL


def _clean(y):
    """uPlot draws gaps for nulls, but NaN breaks its auto-range: replace by the
    nearest finite value (or 0)."""
    y = np.asarray(y, dtype=float)
    if y.size and not np.all(np.isfinite(y)):
        good = np.isfinite(y)
        if good.any():
            idx = np.where(good, np.arange(len(y)), 0)
            np.maximum.accumulate(idx, out=idx)
            y = y[idx]
            y[~np.isfinite(y)] = y[good][0]
        else:
            y = np.zeros_like(y)
    return y


FIRST_RUN_NOTE = "The charts (J_r1 and J_r2 of Fig. 4, η of Fig. 6, the clearance) appear with the first run."
MPC_NOTE = "No learning curves to show (a run of an MPC has none)."
NO_PASSES_NOTE = ("No learning curves to show: this run had 0 passes in both phases (Parameters tab), so "
                  "its policy is the initial one.")
NO_RECORD_NOTE = "No learning curves to show: the uploaded file holds no training record."
J2_TITLE = "J_r2 per iteration (phase 2, Fig. 4)"
CS_J2_TITLE = "J_r per iteration of CS-based RL's shaped phase (its cost includes μ B_o; phase 2)"


class Plots:
    """The four charts in a GUI folder. They are made with the first run that has something to
    show (each uPlot chart costs the page a canvas at load); until then a line says so."""

    def __init__(self, gui, folder):
        self._gui, self._folder = gui, folder
        with folder:
            self._note = gui.add_markdown(FIRST_RUN_NOTE)
        self._J1 = self._J2 = self._eta = self._clr = None
        self._visible = (True, True, True, True)    # which charts are shown
        self._shown = (None, -1)

    def _make(self) -> None:
        gui = self._gui
        # (uPlot's axis label, bold 14 px in 30 px, took a quarter of a 150 px chart)
        axes = ({"label": "iteration", "labelSize": 18, "labelGap": 0, "labelFont": X_LABEL_FONT}, {"label": ""})
        with self._folder:
            self._J1 = gui.add_uplot(
                (_E0, _E0), ({"label": "iteration"}, {"label": "J_r1", "stroke": "#1f77b4", "width": 2}),
                title="J_r1 per iteration (phase 1, Fig. 4)", scales=_SCALES, axes=axes,
                height=150, padding=CHART_PADDING)
            self._J2 = gui.add_uplot(
                (_E0, _E0), ({"label": "iteration"}, {"label": "J_r2", "stroke": "#d62728", "width": 2}),
                title=J2_TITLE, scales=_SCALES, axes=axes,
                height=150, padding=CHART_PADDING)
            eta_series = ({"label": "iteration"},) + tuple(
                {"label": f"eta({i},{j})", "stroke": c, "width": 2}
                for (i, j), c in zip(((1, 1), (1, 2), (2, 1), (2, 2)), _ETA_COLORS))
            self._eta = gui.add_uplot(
                tuple(_E0 for _ in range(5)), eta_series,
                title="eta_o entries, obstacle 1 (phase 2, Fig. 6)", scales=_SCALES, axes=axes, height=170, padding=CHART_PADDING)
            self._clr = gui.add_uplot(
                (_E0, _E0, _E0),
                ({"label": "iteration"}, {"label": "||q - q_o|| - r - r_o [m]", "stroke": "#2ca02c", "width": 2},
                 {"label": "safe bound", "stroke": "#d62728", "dash": (6, 4), "width": 1, "points": {"show": False}}),
                title=CLR_TITLE,
                scales=_SCALES, axes=axes, height=150, padding=CHART_PADDING)
        self._note.visible = False

    def update(self, h: RunHistory) -> None:
        """Re-send the series that changed (empty history: empty charts). A new run's history is
        a new object whose version may equal the last one shown: both are compared."""
        if self._shown[0] is h and self._shown[1] == h.version:
            return
        note = _note_for(h)
        if self._J1 is None:
            if not (h.it1 or h.it2):        # nothing to show yet: no charts, the line says why
                if self._note.content != note:
                    self._note.content = note
                return
            self._make()
        self._shown = (h, h.version)
        e = _E0
        x_eta = h.it2[-len(h.eta):] if h.eta else []
        x_clr, clr, clr_title = clearance_series(h)
        has_clr = clr.size > 0
        # (the scales before the data, in the order the browser applies them)
        for chart, ys, x in ((self._J1, [h.J1], h.it1), (self._J2, [h.J2], h.it2),
                             (self._eta, [np.ravel(h.eta)], x_eta)):
            _fit_ranges(chart, ys, x)
        self._J1.data = (np.asarray(h.it1, float), _clean(h.J1)) if h.it1 else (e, e)
        self._J2.data = (np.asarray(h.it2, float), _clean(h.J2)) if h.it2 else (e, e)
        if h.eta:
            E = np.asarray(h.eta, float)
            self._eta.data = (np.asarray(x_eta, float),) + tuple(_clean(E[:, k]) for k in range(4))
        else:
            self._eta.data = (e,) * 5
        if has_clr:
            if self._clr.title != clr_title:
                self._clr.title = clr_title
            _fit_ranges(self._clr, [clr], x_clr, include_zero=True, floor=0.1)
            self._clr.data = (x_clr, clr, np.zeros(len(x_clr)))
        else:
            self._clr.data = (e, e, e)
        # a chart without data is hidden (one point at 0 on a 0-100 axis read as a value), and
        # the line says why: before any run, an MPC's run, a file without a record, or phase 2 to come
        J2_title = (CS_J2_TITLE if h.method == "cs-rl" else J2_TITLE)
        if self._J2.title != J2_title:
            self._J2.title = J2_title
        shown = (bool(h.it1), bool(h.it2), bool(h.eta), has_clr)
        if shown != self._visible:
            self._visible = shown
            for c, on in zip((self._J1, self._J2, self._eta, self._clr), shown):
                c.visible = on
        if self._note.content != note and note:
            self._note.content = note
        self._note.visible = bool(note)
