"""The Sweep tab: one or two axes of the scenario being edited, a heatmap (two axes) or a line
with its quartiles (one axis) filling in cell by cell, a button per cell to load it, CSV and
YAML export, and the paper's Table I in one click. The engine side is ``app.sweeps``."""
from __future__ import annotations

import math
from html import escape

import numpy as np

from ...methods import METHOD_LABELS
from ..plots import CHART_PADDING
from ..sweeps import LAB_MAX_SEEDS, SWEEP_AXES, axis_symbol
from .base import REFUSALS, exact_text, fmt, read_number, read_whole

__all__ = ["SweepPanel", "heatmap_html", "SWEEP_METRICS", "cell_labels"]

# label -> (summary column, quartile columns or None, fixed range or None, higher is better)
SWEEP_METRICS = {
    "success rate": ("success_rate", ("success_wilson_low", "success_wilson_high"), (0.0, 1.0), True),
    "min clearance, median [m]": ("min_clearance_m_median", ("min_clearance_m_q1", "min_clearance_m_q3"), None, True),
    "J_e, median": ("J_e_median", ("J_e_q1", "J_e_q3"), None, False),
    "path length, median [m]": ("path_length_m_median", ("path_length_m_q1", "path_length_m_q3"), None, False),
}
MAX_ROWS = 12          # rows of cell buttons (the second axis' values); more cells: load them from the CSV
_NONE = "(none)"
_E0 = np.zeros(1)
# viridis-like ramp (dark = low) for the cell colours
_RAMP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)


def _colour(t: float, good_high: bool) -> tuple[int, int, int]:
    t = min(max(t if good_high else 1.0 - t, 0.0), 1.0) * (len(_RAMP) - 1)
    i = min(int(t), len(_RAMP) - 2)
    c = _RAMP[i] + (t - i) * (_RAMP[i + 1] - _RAMP[i])
    return tuple(int(v) for v in c)


def cell_labels(values) -> tuple[str, ...]:
    """Unique short labels of an axis' values (for the cell buttons)."""
    labels = [f"{v:.3g}" for v in values]
    if len(set(labels)) < len(labels):
        labels = [f"{k + 1}: {lab}" for k, lab in enumerate(labels)]
    return tuple(labels)


WIDE_COLUMNS = 12      # a heatmap with more columns prints no values in its cells (they would not fit)
NOT_RUN = '<td style="background:#f4f4f4;color:#aaa;text-align:center" title="not run: the sweep ended before it (stopped, or an error)">·</td>'


def heatmap_html(spec, summary: list, metric: str, waiting: bool = True) -> str:
    """An HTML table of the grid: the first axis across, the second down (one row for one
    axis), each finished cell coloured by ``metric`` and printed; the others wait ("…"), or,
    once the sweep has ended (``waiting`` False: stopped), were not run ("·")."""
    key, _, rng, good_high = SWEEP_METRICS[metric]
    axes = spec.axes
    a1 = axes[0]
    a2 = axes[1] if len(axes) > 1 else None
    by = {}
    for s in summary:
        by[(s[a1.name], s[a2.name] if a2 else None)] = s
    vals = [s[key] for s in summary if isinstance(s.get(key), float) and math.isfinite(s[key])]
    lo, hi = rng if rng else ((min(vals), max(vals)) if vals else (0.0, 1.0))
    span = hi - lo if hi > lo else 1.0
    wide = len(a1.values) > WIDE_COLUMNS          # too narrow to print: colour only, value on hover
    step = math.ceil(len(a1.values) / 6) if wide else 1
    head = "".join(f'<th style="padding:1px 3px;font-weight:500">{v:.3g}</th>' if k % step == 0 else "<th></th>"
                   for k, v in enumerate(a1.values))
    rows = []
    for v2 in (a2.values if a2 else (None,)):
        tds = []
        for v1 in a1.values:
            at = f"{axis_symbol(a1.name)} = {v1:.3g}" + (f", {axis_symbol(a2.name)} = {v2:.3g}" if a2 else "")
            s = by.get((v1, v2))
            if s is None:
                tds.append(f'<td style="background:#eee;color:#888;text-align:center" title="{escape(at)}: waiting">…</td>'
                           if waiting else NOT_RUN)
                continue
            v = s.get(key)
            if not (isinstance(v, float) and math.isfinite(v)):
                why = (s.get("error", "")[:120] or ("every run diverged" if s.get("runs") and s.get("diverged") == s["runs"]
                                                    else "no finite value"))
                tds.append(f'<td style="background:#ddd;text-align:center" title="{escape(at + ": " + why)}">–</td>')
                continue
            c = _colour((v - lo) / span, good_high)
            ink = "#000" if sum(c) > 380 else "#fff"
            text = f"{s['successes']}/{s['runs']}" if key == "success_rate" else fmt(v, digits=3)
            tds.append(f'<td style="background:rgb{c};color:{ink};text-align:center;padding:2px 1px" '
                       f'title="{escape(at + ": " + text)}">{"&nbsp;" if wide else text}</td>')
        label = f"{v2:.3g}" if a2 else ""
        rows.append(f'<tr><th style="padding:1px 4px;font-weight:500;text-align:right">{label}</th>{"".join(tds)}</tr>')
    # the axes named above the table: in its first column (as narrow as the others) they wrapped
    # letter by letter
    axes_line = f"{axis_symbol(a1.name)} across →" + (f" · {axis_symbol(a2.name)} down ↓" if a2 else "")
    return (f'<div style="font-size:0.75em;font-weight:600;padding:0 4px 2px">{axes_line}</div>'
            # (100 % ran over the folder's right border, which has no padding on that side)
            '<table style="font-size:0.72em;border-collapse:collapse;width:calc(100% - 0.6em);table-layout:fixed">'
            '<colgroup><col style="width:3.4em"></colgroup>'
            f'<tr><th></th>{head}</tr>'
            f'{"".join(rows)}</table>'
            f'<div style="font-size:0.75em;opacity:0.75;padding:2px 4px">{metric}: colour from {fmt(lo)} to '
            f'{fmt(hi)} ({"brighter is better" if good_high else "brighter is lower"}).'
            f'{"" if waiting or len(by) == len(spec.cells_list()) else " · not run (the sweep ended early)."}'
            f'{" · too many columns to print: hover a cell for its value." if wide else ""}</div>')


def table1_html(view) -> str:
    """Table I as the paper prints it: successes of ``seeds`` per actor learning rate, with the
    paper's counts beside them."""
    from ...reproduce import LRS, PAPER

    got = {}
    for spec, rows in zip(view.specs, view.rows):
        m = spec.methods[0]
        rate = spec.axes[0].name
        for lr in LRS:
            rs = [r for r in rows if r.get(rate) == lr and not r.get("error")]
            got[(m, lr)] = (sum(bool(r.get("success")) for r in rs), len(rs))
    n = view.specs[0].seeds
    tr = []
    for lr in LRS:
        cells = []
        for m in ("pdhp", "cs-rl"):
            k, done = got.get((m, lr), (0, 0))
            paper = PAPER["table1"][m][lr]
            if done == n:
                ours = f"{k}/{done}"
            elif view.running:
                ours = f"{k}/{done} …" if done else "…"
            else:                                  # stopped: what ran, and no promise of more
                ours = f"{k}/{done} seeds" if done else "not run"
            cells.append(f'<td style="text-align:center">{ours}</td><td style="text-align:center;opacity:0.6">{paper}</td>')
        tr.append(f'<tr><th style="font-weight:500">{lr}</th>{"".join(cells)}</tr>')
    return ('<table style="font-size:0.8em;border-collapse:collapse;width:100%">'
            '<tr><th>rate</th><th colspan="2">P-DHP (β_a)</th><th colspan="2">CS-based RL (α_a)</th></tr>'
            '<tr><th></th><th>here</th><th>paper</th><th>here</th><th>paper</th></tr>'
            f'{"".join(tr)}</table><div style="font-size:0.75em;opacity:0.75">Successes of {n} seeds on '
            'single-obstacle (the paper: of 100).</div>')


class SweepPanel:
    def _build_sweep_tab(self) -> None:
        gui, lab = self.gui, self.lab
        gui.add_markdown("Sweep one or two quantities over the **current scenario** (as edited), "
                         "with several seeds per cell, on this machine. Cells fill in as they finish; "
                         "**Stop sweep** keeps the finished ones. A cell's button loads it and trains its seeds.")
        labels = tuple(SWEEP_AXES)
        with gui.add_folder("Set up the sweep"):
            self.gui_sw_method = gui.add_dropdown("Sweep method", tuple(METHOD_LABELS.values()),
                                                  initial_value=METHOD_LABELS["pdhp"],
                                                  hint="The method every cell runs (an MPC cell is one run)")
            self._axis_widgets = []
            for k, (name, lo, hi, n) in enumerate((("μ (weight of B_o)", 0.01, 100.0, 8),
                                                    ("β_a (sub-actor rate)", 0.01, 1.0, 8))):
                a = f"Axis {k + 1}"
                opts = labels if k == 0 else (_NONE,) + labels
                w = (gui.add_dropdown(a, opts, initial_value=name,
                                      hint="across the heatmap" if k == 0 else "down the heatmap; (none) for a sweep of one axis"),
                     gui.add_text(f"{a} from", exact_text(lo), hint="typed exactly (e.g. 0.001 or 1e-3)"),
                     gui.add_text(f"{a} to", exact_text(hi), hint="typed exactly (e.g. 0.001 or 1e-3)"),
                     gui.add_text(f"{a} cells", str(n), hint="a whole number 1-40"),
                     gui.add_checkbox(f"{a} log spacing", initial_value=True))
                self._axis_widgets.append(w)
            self.gui_sw_seeds = gui.add_text("Seeds per cell", "20", hint=f"a whole number 1-{LAB_MAX_SEEDS}")
        self.gui_sw_metric = gui.add_dropdown("Show", tuple(SWEEP_METRICS), initial_value="success rate")
        self._on_input(self.gui_sw_metric, lambda ev: self.lab.mark("sweep"))
        self.gui_sw_run = gui.add_button("Run sweep", color="green")
        self.gui_sw_stop = gui.add_button("Stop sweep", color="red", disabled=True)
        self.gui_sw_table1 = gui.add_button("Table I (100 seeds)",
                                            hint="The paper's Table I: P-DHP at β_a and CS-based RL at α_a = "
                                                 "0.05 … 0.4 on single-obstacle")
        self.gui_sw_run.on_click(lambda ev: self._call(ev, self._start_sweep))
        self.gui_sw_stop.on_click(lambda ev: self._call(ev, lab.stop_sweep))
        self.gui_sw_table1.on_click(lambda ev: self._call(ev, lab.start_table1))
        # (the bar and the Results folder appear with the first sweep: empty, they looked broken)
        self.gui_sw_progress = gui.add_progress_bar(0.0, animated=False, visible=False)
        self.gui_sw_status = gui.add_markdown("No sweep yet.")
        self._sw_results = gui.add_folder("Results", visible=False)
        with self._sw_results:
            self.gui_sw_map = gui.add_html("")
            self.gui_sw_cells_md = gui.add_markdown("", visible=False)
        self.gui_sw_line = None           # made with the first one-axis sweep (page load)
        self.gui_sw_cells: list = []      # rows of cell buttons, made as sweeps need them
        self._cell_rows: list = []        # per row: (part, [cell index per column], labels)
        self.gui_sw_csv = gui.add_button("Export results (CSV)", disabled=True)
        self.gui_sw_yaml = gui.add_button("Export spec (YAML)", disabled=True,
                                          hint="`pdhp-lab sweep FILE --out DIR` runs it from a terminal")
        self.gui_sw_csv.on_click(lambda ev: self._export(ev, lab.sweep_csv))
        self.gui_sw_yaml.on_click(lambda ev: self._export(ev, lab.sweep_yaml))
        self._sweep_shown = (None, -1, None)

    # ------------------------------------------------------------ callbacks
    def _axis_spec(self, k: int):
        q, lo, hi, n, log = self._axis_widgets[k]
        if q.value == _NONE:
            return None
        name = SWEEP_AXES[q.value]
        n = read_whole(n.value, f"Axis {k + 1} cells", 1, 40)
        start = read_number(lo.value, f"Axis {k + 1} from")
        if n == 1:
            return {"name": name, "values": [start]}
        return {"name": name, ("logspace" if log.value else "linspace"):
                {"start": start, "stop": read_number(hi.value, f"Axis {k + 1} to"), "num": n}}

    def _start_sweep(self) -> None:
        axes = [a for a in (self._axis_spec(0), self._axis_spec(1)) if a is not None]
        method = self._method_of.get(self.gui_sw_method.value, "pdhp")
        self.lab.start_sweep(axes, seeds=read_whole(self.gui_sw_seeds.value, "Seeds per cell", 1, LAB_MAX_SEEDS),
                             method=method)

    def _on_cell(self, ev, r: int) -> None:
        if r >= len(self._cell_rows):
            return
        part, cells, labels = self._cell_rows[r]
        v = self.gui_sw_cells[r].value
        if v not in labels:
            return
        self.lab.load_sweep_cell(cells[labels.index(v)], part)

    def _export(self, ev, fn) -> None:
        try:
            name, text = fn()
        except REFUSALS as exc:
            self.refuse(getattr(ev, "client", None), str(exc))
            return
        if self._download(ev, name, text.encode("utf-8")):
            view = self.lab.snapshot()["sweep"]
            # under the sweep's status line, which stays (it was replaced: "Sweep done" was lost)
            self._sw_downloaded = (view.started if view is not None else None, name)
            self._sweep_shown = None
            self.lab.mark("sweep")

    # ------------------------------------------------------------ refresh (view thread)
    def _refresh_sweep(self, snap, dirty) -> None:
        view = snap["sweep"]
        running = view is not None and view.running
        self._set(self.gui_sw_run, "disabled", running or snap["busy"])
        self._set(self.gui_sw_table1, "disabled", running or snap["busy"])
        self._set(self.gui_sw_stop, "disabled", not running)
        if view is None or not dirty & {"sweep", "gui"}:
            return
        self._set(self.gui_sw_progress, "visible", True)
        self._set(self._sw_results, "visible", True)
        self._set(self.gui_sw_metric, "disabled", view.kind == "table1")     # Table I shows successes only
        metric = self.gui_sw_metric.value
        if self._sweep_shown == (view.started, view.version, metric):
            return
        self._sweep_shown = (view.started, view.version, metric)
        done, total = view.cells_done, view.cells_total
        self._set(self.gui_sw_progress, "value", 100.0 * done / max(total, 1))
        state = ("running" if running else "stopped" if view.stopped else "error" if view.error else "done")
        rate = f" · {view.elapsed_s / done:.2f} s per cell" if done else ""
        status = f"**Sweep {state}** · {done}/{total} cells · {view.elapsed_s:.1f} s{rate}"
        if view.error:
            status += f"  \n✗ {view.error}"
        got = getattr(self, "_sw_downloaded", None)
        if got is not None and got[0] == view.started:        # (this sweep's; a new one clears it)
            status += f"  \nDownloaded `{got[1]}`."
        self._set(self.gui_sw_status, "content", status)
        self._set(self.gui_sw_csv, "disabled", done == 0)
        self._set(self.gui_sw_yaml, "disabled", False)
        if view.kind == "table1":
            self._set(self.gui_sw_map, "content", table1_html(view))
            if self.gui_sw_line is not None:
                self._set(self.gui_sw_line, "visible", False)
        else:
            from ...sweep import summarise_cells

            spec = view.specs[0]
            summary = summarise_cells(spec, view.rows[0])
            self._set(self.gui_sw_map, "content", heatmap_html(spec, summary, metric, waiting=view.running))
            one = len(spec.axes) == 1
            if one and self.gui_sw_line is None:
                self._line_chart()
            if self.gui_sw_line is not None:
                self._set(self.gui_sw_line, "visible", one)
            if one:
                self._update_line(spec, summary, metric)
        self._update_cell_buttons(view)

    def _line_chart(self) -> None:
        with self._sw_results:
            self.gui_sw_line = self.gui.add_uplot(
                (_E0,) * 4, ({"label": "x"}, {"label": "median", "stroke": "#1f77b4", "width": 2},
                             {"label": "q1 / low", "stroke": "#1f77b4", "dash": (4, 4), "width": 1},
                             {"label": "q3 / high", "stroke": "#1f77b4", "dash": (4, 4), "width": 1}),
                title="one axis: median with its quartiles (success: the 95 % Wilson interval)",
                bands=({"series": (3, 2), "fill": "rgba(31,119,180,0.15)"},), scales={"x": {"time": False}},
                axes=({"label": ""}, {"label": ""}), height=170, padding=CHART_PADDING)

    def _cell_row(self):
        with self._sw_results:
            h = self.gui.add_button_group(f"row {len(self.gui_sw_cells) + 1}", ("–",))
        r = len(self.gui_sw_cells)
        h.on_click(lambda ev, r=r: self._call(ev, lambda: self._on_cell(ev, r)))
        self.gui_sw_cells.append(h)
        return h

    def _update_line(self, spec, summary, metric) -> None:
        key, (klo, khi), _, _ = SWEEP_METRICS[metric]
        a = spec.axes[0]
        S = sorted((s for s in summary if isinstance(s.get(key), float) and math.isfinite(s[key])),
                   key=lambda s: s[a.name])
        if not S:
            self.gui_sw_line.data = (_E0,) * 4
            return
        x = np.array([s[a.name] for s in S], float)
        sym = axis_symbol(a.name)
        if a.kind == "logspace":
            x = np.log10(x)             # (a log axis is drawn as log10 of the value)
            sym = f"log₁₀ {sym}"
        cols = [np.array([s[k] for s in S], float) for k in (key, klo, khi)]
        self._set(self.gui_sw_line, "axes", ({"label": sym}, {"label": metric}))
        self.gui_sw_line.data = (x, *cols)

    def _update_cell_buttons(self, view) -> None:
        rows = []
        if view.kind == "table1":
            for part, spec in enumerate(view.specs):
                cells = spec.cells_list()
                rows.append((part, f"{METHOD_LABELS[spec.methods[0]]}, {axis_symbol(spec.axes[0].name)} =",
                             [c.index for c in cells], cell_labels(spec.axes[0].values)))
        else:
            spec = view.specs[0]
            cells = spec.cells_list()
            a1 = spec.axes[0]
            a2 = spec.axes[1] if len(spec.axes) > 1 else None
            labels = cell_labels(a1.values)
            idx = {tuple(v for _, v in c.values): c.index for c in cells}
            for v2 in (a2.values if a2 else (None,)):
                row = [idx[(v1, v2) if a2 else (v1,)] for v1 in a1.values]
                # (the row's value, then the column axis the buttons are values of: "β_a = 0.1, μ =")
                rows.append((0, f"{axis_symbol(a2.name)} = {v2:.3g}, {axis_symbol(a1.name)} =" if a2
                             else f"{axis_symbol(a1.name)} =", row, labels))
        self._cell_rows = [(p, r, lab) for p, _, r, lab in rows[:MAX_ROWS]]
        while len(self.gui_sw_cells) < min(len(rows), MAX_ROWS):
            self._cell_row()
        for k, h in enumerate(self.gui_sw_cells):
            if k < len(rows) and k < MAX_ROWS:
                _, label, _, labs = rows[k]
                self._set(h, "label", label)
                self._set(h, "options", labs)
                self._set(h, "visible", True)
            else:
                self._set(h, "visible", False)
        note = ("**Load a cell** (its scenario, method and seeds; its runs are trained at once): a row's "
                "label ends with the axis its buttons are values of.")
        if len(rows) > MAX_ROWS:
            note += f" The first {MAX_ROWS} rows have buttons; the CSV export holds every cell."
        self._set(self.gui_sw_cells_md, "content", note)
        self._set(self.gui_sw_cells_md, "visible", bool(rows))
