"""The controls above the tabs (status, method, Train/Pause/Stop/Reset, retrain on change,
pace) and the Run tab: plots, the replay with its input chart, the metrics with the what-if and
the cost breakdown, the comparison of methods and the legend."""
from __future__ import annotations

from html import escape

import numpy as np

from ...evaluate import failure_reasons
from ...methods import METHOD_LABELS
from .. import scene as draw
from ..plots import CHART_PADDING, Plots, nice_ceil
from ..state import PACES
from .base import fmt, fmt_us

# the metrics of a run's rollout, which say nothing once the run diverged (its robot is frozen
# where it blew up: 0 m driven, J_e 0, a clearance of wherever it stopped)
ROLLOUT_KEYS = ("collided", "min_clearance_m", "path_length_m", "J_e", "final_tracking_error_m")


def rollout_text(m: dict, key: str, unit: str = "", digits: int = 3) -> str:
    """A rollout metric as the panel shows it: "–" for a diverged run, and for a J_e of no step
    (no obstacle was ever within r_d: 0 by its definition, not a perfect score)."""
    if key in ROLLOUT_KEYS and m.get("diverged"):
        return "–"
    if key == "J_e" and m.get(key) == 0.0:
        return "–"
    return fmt(m.get(key), unit, digits)

__all__ = ["RunPanel"]

_E0 = np.zeros(1)   # uPlot needs a placeholder point (a chart created empty never draws later data)


REPLAY_NOTE_PARTS = ("Arrows on the robot: actor-1's input ū (blue), the field term ηφ (orange) and the applied "
                     "u (black); forward = a_v, sideways = a_ω·r. The grey arcs mark the side it passes each "
                     "obstacle on.")
REPLAY_NOTE_U = ("The arrow on the robot: the applied input u (black; an MPC's has no parts); forward = a_v, "
                 "sideways = a_ω·r. The grey arcs mark the side it passes each obstacle on.")


class RunPanel:
    """Widgets ``gui_status`` … ``gui_compare`` (see ``LabGui``)."""

    def _build_controls(self) -> None:
        gui, lab = self.gui, self.lab
        # --- an autosave found at start: offered, never restored silently ---------
        offer = lab.restore_offer
        self.gui_restore_md = gui.add_markdown(self._restore_md(offer), visible=offer is not None)
        self.gui_restore = gui.add_button("Restore last session", color="blue", visible=offer is not None,
                                          hint="Load the autosaved scenario and weights")
        self.gui_fresh = gui.add_button("Start fresh", color="gray", visible=offer is not None,
                                        hint="Keep the current scenario (the autosave is replaced by the next change)")
        self.gui_restore.on_click(lambda ev: self._call(ev, lab.restore_session))
        self.gui_fresh.on_click(lambda ev: self._call(ev, lab.dismiss_restore))

        # --- always visible: status and training controls -----------------
        self.gui_status = gui.add_markdown(f"**{lab.status_text()}**")
        self.gui_progress = gui.add_progress_bar(0.0, animated=False)
        self._method_of = {v: k for k, v in METHOD_LABELS.items()}
        self.gui_method = gui.add_dropdown(
            "Method", tuple(METHOD_LABELS.values()), initial_value=METHOD_LABELS[lab.method],
            hint="P-DHP (two phases) or CS-based RL: Train learns. MPC-lc / MPC-dc: Train runs one "
                 "closed-loop evaluation (an Ipopt solve per step; 5-10 s on the presets). Applies to the next run.")
        self._on_input(self.gui_method, lambda ev: self._input(
            ev, lambda: lab.set_run_options(method=self._method_of.get(self.gui_method.value, "")),
            revert=True))
        self.gui_train = gui.add_button("Train", color="green", icon=None,
                                        hint="Start a fresh run on the current scenario, shown pass by pass (Fig. 5)")
        self.gui_pause = gui.add_button("Pause", disabled=True, hint="Pause / resume the run")
        self.gui_stop = gui.add_button("Stop", color="red", disabled=True,
                                       hint="End the run; the deployed policy is then evaluated")
        self.gui_reset = gui.add_button("Reset", hint="Stop the run and clear trajectories, plots and results "
                                                      "(a sweep goes on: stop it in the Sweep tab)")
        self.gui_retrain = gui.add_checkbox(
            "Retrain on change", initial_value=lab.retrain_on_change,
            hint="Train afresh (unpaced) after every edit or parameter change, and show the converged "
                 "result. Turns itself off when a training takes more than 1 s.")
        self._on_input(self.gui_retrain, lambda ev: self._input(
            ev, lambda: lab.set_retrain_on_change(self.gui_retrain.value), revert=True))
        self.gui_pace = gui.add_dropdown("Pace", tuple(PACES), initial_value=lab.pace,
                                         hint="How fast Train shows its iterations; applies at once")
        self.gui_message = gui.add_markdown("", visible=False)
        self.gui_train.on_click(lambda ev: self._call(ev, lab.train))
        self.gui_pause.on_click(lambda ev: self._call(ev, lab.toggle_pause))
        self.gui_stop.on_click(lambda ev: self._call(ev, lab.stop))
        self.gui_reset.on_click(lambda ev: self._call(ev, lab.reset))
        self._on_input(self.gui_pace, lambda ev: self._input(ev, lambda: lab.set_pace(self.gui_pace.value)))

    def _build_run_tab(self) -> None:
        gui, lab = self.gui, self.lab
        self.gui_keep = gui.add_slider("Passes kept", 1, 30, 1, lab.keep,
                                       hint="How many of the latest trajectories stay drawn")
        self._on_input(self.gui_keep, lambda ev: self._input(ev, lambda: lab.set_keep(self.gui_keep.value)))
        self.gui_seeds_note = gui.add_markdown("", visible=False)
        self.gui_run_note = gui.add_markdown("", visible=False)      # where phase 1 started (run.phase1_note)
        self.plots = Plots(gui, gui.add_folder("Plots"))
        self._replay_folder = gui.add_folder("Replay of the deployed policy")
        with self._replay_folder:
            self.gui_play = gui.add_button("Play replay", disabled=True,
                                           hint="Play / pause the deployed policy (35), seed shown first")
            self.gui_time = gui.add_slider("Replay time [s]", 0.0, 1.0, 0.05, 0.0, disabled=True)
            self.gui_play.on_click(lambda ev: self._call(ev, lab.replay_play))
            self._on_input(self.gui_time, self._on_time)
            self.gui_replay_note = gui.add_markdown(REPLAY_NOTE_PARTS)
        self.gui_av = self.gui_aw = None      # the input charts: made with the first replay (page load)
        self._inputs_shown = None
        with gui.add_folder("Metrics"):
            self.gui_whatif = gui.add_markdown("", visible=False)
            self.gui_metrics = gui.add_markdown("No results yet: press **Train**.")
            self.gui_costs = gui.add_markdown("", visible=False)
        with gui.add_folder("Compare methods"):
            gui.add_markdown("The last result of each method on this scenario. Tick a method to "
                             "overlay its trajectory; after an edit results turn *stale* (dashed, pale).")
            self.gui_overlay = {}
            for m, label in METHOD_LABELS.items():
                h = gui.add_checkbox(label, initial_value=m in lab.overlay, disabled=True,
                                     hint=f"Overlay the last {label} result in the scene")
                self._on_input(h, lambda ev, m=m, h=h: self._input(ev, lambda: lab.set_overlay(m, h.value)))
                self.gui_overlay[m] = h
            self.gui_compare = gui.add_html(self._compare_html({}, set(), lab.scenario))
            self.gui_clear_kept = gui.add_button("Clear kept results", disabled=True)
            self.gui_clear_kept.on_click(lambda ev: self._call(ev, lab.clear_kept))
        with gui.add_folder("Legend"):
            gui.add_html(draw.legend_html())

    # ------------------------------------------------------------ callbacks
    def _on_time(self, ev) -> None:
        if self._syncing:
            return
        if self.lab.snapshot()["playing"]:
            self.lab.replay_play(False)
        self.lab.replay_seek(float(self.gui_time.value))

    # ------------------------------------------------------------ refresh (view thread)
    def _refresh_controls(self, snap) -> None:
        busy = snap["busy"]
        st = snap["state"]
        self._set(self.gui_status, "content", f"**{snap['status']}**")
        self._set(self.gui_progress, "value", float(snap["pct"]))
        # (no striped animation: a CSS animation repaints the page continuously)
        sweeping = snap["sweep"] is not None and snap["sweep"].running     # (it has the cores)
        self._set(self.gui_train, "disabled", busy or sweeping)
        self._set(self.gui_pause, "disabled", not busy)
        self._set(self.gui_pause, "label", "Resume" if st == "paused" else "Pause")
        self._set(self.gui_stop, "disabled", not busy)
        res = snap["result"]
        self._set(self.gui_export, "disabled", res is None or not res.weights)
        msg = " ".join(m for m in (snap["diverged"], snap["message"]) if m)
        icon = {"error": "✗ ", "warning": "⚠️ "}.get(snap["message_level"], "")
        self._set(self.gui_message, "content", icon + msg if msg else "")
        self._set(self.gui_message, "visible", bool(msg))
        self._set(self.gui_pace, "value", snap["pace"])
        self._set(self.gui_retrain, "value", bool(snap["live"]["on"]))
        offer = snap["restore"]
        for h in (self.gui_restore_md, self.gui_restore, self.gui_fresh):
            self._set(h, "visible", offer is not None)
        if offer is not None:
            self._set(self.gui_restore_md, "content", self._restore_md(offer))
            self._set(self.gui_restore, "disabled", busy)

    def _refresh_run(self, snap, dirty) -> None:
        res = snap["result"]
        self._set(self.gui_method, "value", METHOD_LABELS[snap["method"]])
        if dirty & {"plots", "traj"}:
            self.plots.update(snap["history"])
        seeds = snap["run_seeds"]
        self._set(self.gui_seeds_note, "visible", len(seeds) > 1)
        if len(seeds) > 1:
            self._set(self.gui_seeds_note, "content", self._seeds_note(seeds))
        note = snap["run_note"]
        self._set(self.gui_run_note, "visible", bool(note))
        if note:
            self._set(self.gui_run_note, "content", f"*{note}*")
        # replay
        has_replay = snap["replay_T"] > 0
        self._set(self.gui_play, "disabled", not has_replay)
        self._set(self.gui_play, "label", "Pause replay" if snap["playing"] else "Play replay")
        self._set(self.gui_time, "disabled", not has_replay)
        if has_replay:
            self._set(self.gui_time, "max", float(round(snap["replay_T"], 2)))
            self._set(self.gui_time, "value", float(round(min(snap["replay_t"], snap["replay_T"]), 2)))
        else:                                    # (Reset: not the last run's 0-72 s)
            self._set(self.gui_time, "value", 0.0)
            self._set(self.gui_time, "max", 1.0)
        self._set(self.gui_replay_note, "content", REPLAY_NOTE_PARTS if snap["replay_parts"] or not has_replay
                  else REPLAY_NOTE_U)
        if dirty & {"replay", "whatif", "metrics", "plots"}:
            self._update_inputs(snap)
        if dirty & {"metrics", "scenario", "whatif"}:
            self._set(self.gui_metrics, "content", self._metrics_md(res, snap["stale"], snap["state"]))
            w = None if snap["busy"] else snap["whatif"]
            self._set(self.gui_whatif, "visible", w is not None)
            if w is not None:
                self._set(self.gui_whatif, "content", self._whatif_md(w, snap["scenario"]))
            costs = snap["replay_costs"]
            self._set(self.gui_costs, "visible", costs is not None)
            if costs is not None:
                self._set(self.gui_costs, "content", self._costs_md(costs, w is not None))
        if dirty & {"compare", "scenario"}:
            kept = snap["kept"]
            for m, h in self.gui_overlay.items():
                self._set(h, "disabled", m not in kept)
                self._set(h, "value", m in snap["overlay"] and m in kept)   # no tick without a result
            self._set(self.gui_compare, "content", self._compare_html(kept, snap["overlay"], snap["scenario"]))
            self._set(self.gui_clear_kept, "disabled", not kept)

    def _input_charts(self) -> None:
        gui = self.gui
        series = ({"label": "t [s]"}, {"label": "", "stroke": "#1f77b4", "width": 2},
                  {"label": "bound", "stroke": "#d62728", "dash": (6, 4), "width": 1, "points": {"show": False}},
                  {"label": "−bound", "stroke": "#d62728", "dash": (6, 4), "width": 1, "points": {"show": False}})
        axes = ({"label": "t [s]"}, {"label": ""})
        with self._replay_folder:
            self.gui_av = gui.add_uplot((_E0,) * 4, (series[0], {**series[1], "label": "a_v [m/s²]"}, *series[2:]),
                                        title="a_v of the replayed run against its bound (D7)",
                                        scales={"x": {"time": False}}, axes=axes, height=170, padding=CHART_PADDING)
            self.gui_aw = gui.add_uplot((_E0,) * 4, (series[0], {**series[1], "label": "a_ω [rad/s²]",
                                                                 "stroke": "#9467bd"}, *series[2:]),
                                        title="a_ω of the replayed run against its bound (D7)",
                                        scales={"x": {"time": False}}, axes=axes, height=170, padding=CHART_PADDING)

    def _update_inputs(self, snap) -> None:
        """The a_v and a_omega charts of the replayed run, with the bounds of D7."""
        U = snap["replay_U"]
        if U is self._inputs_shown:
            return
        self._inputs_shown = U
        if self.gui_av is None:
            if U is None:
                return
            self._input_charts()
        shown = U is not None and len(U) > 0
        self._set(self.gui_av, "visible", shown)       # (no run: no chart, not a dot at 0)
        self._set(self.gui_aw, "visible", shown)
        if not shown:
            return
        sc = snap["scenario"]
        t = np.arange(len(U)) * sc.dh
        stride = max(1, len(U) // 600)               # at most ~600 points per chart
        t, U = t[::stride], np.asarray(U)[::stride]
        b = snap["replay_bounds"]
        for h, j in ((self.gui_av, 0), (self.gui_aw, 1)):
            u = np.nan_to_num(U[:, j], nan=0.0, posinf=0.0, neginf=0.0)
            if b is None:
                lim = np.full(len(t), float(np.abs(u).max()) if len(u) else 0.0)
            else:
                lim = np.full(len(t), b[j])
            # a fixed y range a fifth beyond a round number above the bound and the data: uPlot's own
            # range (and one just past the bound) put a tick label on the top edge, where it was
            # clipped; ±1.6 × the bound (±4.8 for a_v) had its ticks at ±5, outside, so only "0" showed
            top = 1.2 * nice_ceil(max(float(np.abs(u).max()) if len(u) else 0.0,
                                      float(lim[0]) if len(lim) else 0.0, 1e-6))
            self._set(h, "scales", {"x": {"time": False}, "y": {"auto": False, "range": (-top, top)}})
            h.data = (t, u, lim, -lim)

    # ------------------------------------------------------------ texts
    @staticmethod
    def _restore_md(offer) -> str:
        if offer is None:
            return ""
        parts = []
        if offer.scenario is not None:
            parts.append(f"scenario **{offer.scenario.name}**")
        if offer.weights is not None:
            w = offer.weights
            parts.append(f"weights ({METHOD_LABELS.get(w.get('method'), w.get('method'))}, seed {w.get('seed', 0)})")
        return (f"**Last session found** (saved {offer.saved_at}): {' and '.join(parts)}. "
                "Restore it, or start fresh with the current scenario?")

    @staticmethod
    def _whatif_md(w, sc) -> str:
        m = w.metrics
        badge = "✓ **success**" if m.get("success") else ("✗ **collision**" if m.get("collided") else
                                                          "⚠️ **no success** (" + "; ".join(failure_reasons(m)) + ")")
        head = (f"**What-if** · trained on **{w.trained_on}**, deployed on the edited scene: {badge} · "
                f"clearance {rollout_text(m, 'min_clearance_m', ' m')} · path {rollout_text(m, 'path_length_m', ' m', 4)} · "
                f"J_e {rollout_text(m, 'J_e')} · final error {rollout_text(m, 'final_tracking_error_m', ' m')} · "
                f"{fmt(w.seconds * 1e3, ' ms', 2)} (what-if {w.number})")
        lines = [head]
        if not w.committed:
            lines.append("*Dragging: the move applies when you release the obstacle.*")
        if w.note:
            lines.append(f"*{w.note}.*")
        lines.append("*The trained weights are kept (also the learner parameters); the passing side, "
                     "the gate and the path follow the edited scene. Train for a policy of this scene.*")
        return "  \n".join(lines)

    @staticmethod
    def _costs_md(c: dict, whatif: bool) -> str:
        what = "what-if run" if whatif else "replayed run"
        return (f"**Cost of the {what}**, r = ‖e‖²_Q₁ + ‖u − u_r‖²_R₁ + μB_o summed over its steps:\n\n"
                "| tracking | input | barrier | total |\n|---:|---:|---:|---:|\n"
                f"| {fmt(c['tracking'])} | {fmt(c['input'])} | {fmt(c['barrier'])} | {fmt(c['total'])} |")

    @staticmethod
    def _compare_html(kept: dict, overlay: set, sc) -> str:
        """A table of the kept results, one row per method, with its colour."""
        if not kept:
            return ('<div style="font-size:0.85em;opacity:0.75;padding:2px 4px">No results yet: train '
                    'P-DHP or CS-based RL, or run an MPC, on this scenario.</div>')
        th = "".join(f'<th style="text-align:{a};padding:2px 4px;font-weight:600">{h}</th>' for h, a in (
            ("method", "left"), ("success", "center"), ("clearance", "right"), ("length", "right"),
            ("J_e", "right"), ("step", "right")))
        rows, notes = [], []
        for m, label in METHOD_LABELS.items():
            k = kept.get(m)
            if k is None:
                continue
            stale = k.scenario != sc
            col = draw.METHOD_COLORS[m]
            if stale:
                col = draw.stale_color(col)
            mt = k.metrics
            step = fmt_us(mt.get("step_time_us_median"))
            style = "border-top:3px dashed" if stale else "border-top:3px solid"
            sw = (f'<span style="display:inline-block;width:16px;{style} rgb{tuple(col)};'
                  f'margin-right:5px;vertical-align:middle"></span>')
            origin = (f" <i>what-if: trained on '{escape(k.trained_on)}'</i>" if k.trained_on else
                      " <i>uploaded</i>" if k.source != "run" else "")
            name = label + origin + (" <i>stale</i>" if stale else "") + ("" if m in overlay else " <i>hidden</i>")
            if k.seeds > 1:
                which = (f"seed {k.seed}, the first successful of its {k.seeds} seeds" if k.any_success else
                         f"seed {k.seed}: none of its {k.seeds} seeds succeeded")
                notes.append(f"{label}: {which} (the bundle shows all); its step is one step of all {k.seeds} "
                             "robots together.")
            cells = [sw + name, "✔" if mt.get("success") else "✘", rollout_text(mt, "min_clearance_m", " m"),
                     rollout_text(mt, "path_length_m", " m", 4), rollout_text(mt, "J_e"), step]
            tds = "".join(f'<td style="padding:2px 4px;text-align:{a};white-space:{w}">{c}</td>'
                          for c, a, w in zip(cells, ("left", "center", "right", "right", "right", "right"),
                                             ("normal",) + ("nowrap",) * 5))
            rows.append(f'<tr style="{"opacity:0.6" if stale else ""}">{tds}</tr>')
        foot = "".join(f'<div style="font-size:0.75em;opacity:0.75;padding:2px 4px">{n}</div>' for n in notes)
        return ('<table style="font-size:0.8em;border-collapse:collapse;width:100%">'
                f'<tr style="border-bottom:1px solid #ccc">{th}</tr>{"".join(rows)}</table>{foot}')

    @staticmethod
    def _seeds_note(seeds) -> str:
        return (f"*{len(seeds)} seeds ({seeds[0]}–{seeds[-1]}): the scene draws the passes of seed "
                f"{seeds[0]}; the curves are means over the seeds that have not diverged (the clearance "
                "is the minimum). When training ends, the final runs of all seeds appear as a bundle.*")

    @staticmethod
    def _metrics_md(res, stale: bool, state: str = "idle") -> str:
        if res is None:
            if state == "stopped":
                return ("The last run was stopped before it had a result: press **Train** again "
                        "(*Compare methods* keeps the results of earlier runs).")
            return "No results yet: press **Train**."
        ms = res.metrics
        ok = sum(bool(m.get("success")) for m in ms)
        label = METHOD_LABELS.get(res.method, res.method)
        what = {"upload": f"Uploaded {res.source}", "mpc": "Closed-loop run"}.get(res.kind, "Run")
        if res.live:
            what = f"Trained {res.source}" if res.source else "Retrained on change"
        if res.kind == "training" and not (res.live and res.source):
            what += f" {res.run}"            # (numbered: a new result is told apart from the last)
        other = (f" (trained on {res.trained_on}: a what-if on this scene)"
                 if res.kind == "upload" and res.trained_on else "")
        head = f"**{what}**{other} · {label} · success **{ok}/{len(ms)}**"
        if stale:
            head = "⚠️ *stale: the scenario changed since this run*  \n" + head
        cols = ms[:4]
        if res.kind == "mpc":
            hdr = f"| metric | {label} |"
        else:
            hdr = "| metric | " + " | ".join(f"seed {res.seeds[j] if j < len(res.seeds) else j}"
                                             for j in range(len(cols))) + " |"
        sep = "|:---|" + ":---|" * len(cols)          # (explicit: viser centres headers over left-aligned cells)
        rows = [
            ("success", lambda m: fmt(m.get("success")) if m.get("success") else
             "no: " + "; ".join(failure_reasons(m) or ["–"])),
            ("collided", lambda m: rollout_text(m, "collided")),
            ("min clearance", lambda m: rollout_text(m, "min_clearance_m", " m")),
            ("path length", lambda m: rollout_text(m, "path_length_m", " m", 4)),
            ("J_e", lambda m: rollout_text(m, "J_e")),
            ("final tracking error", lambda m: rollout_text(m, "final_tracking_error_m", " m")),
            # several seeds are rolled out together: one step computes every robot's input
            ("compute / step" if len(ms) == 1 else f"compute / step (all {len(ms)} robots)",
             lambda m: fmt_us(m.get("step_time_us_median"))),
        ]
        if res.kind == "mpc":
            rows += [
                ("solver failures", lambda m: f"{m.get('solver_failures', '–')} of {m.get('solves', '–')}"),
                ("median solve time", lambda m: fmt(m.get("solve_time_ms_median"), " ms")),
                ("max solve time", lambda m: fmt(m.get("solve_time_ms_max"), " ms")),
            ]
        else:
            rows.append(("iterations (ph. 1, 2)", lambda m: (f"{m.get('phase1_iterations', '–')}, "
                                                             f"{m.get('phase2_iterations', '–')}")))
        lines = [head, "", hdr, sep] + [f"| {name} | " + " | ".join(f(m) for m in cols) + " |"
                                        for name, f in rows]
        if len(ms) > len(cols):
            def over(key, fn):
                v = [m[key] for m in ms if m.get(key) is not None and not m.get("diverged")]
                return fn(v) if v else None

            shown = ", ".join(str(res.seeds[j]) if j < len(res.seeds) else str(j) for j in range(len(cols)))
            lines.append("")
            lines.append(f"The table shows seeds {shown} of {len(ms)}. Over all {len(ms)} seeds: success "
                         f"{ok}/{len(ms)}, collisions {sum(bool(m.get('collided')) for m in ms)}, "
                         f"diverged {sum(bool(m.get('diverged')) for m in ms)}, min clearance "
                         f"{fmt(over('min_clearance_m', min), ' m')}, mean J_e {fmt(over('J_e', np.mean))}, "
                         f"worst final error {fmt(over('final_tracking_error_m', max), ' m')}. The scene "
                         "shows all final runs (green success, red failure).")
        return "\n".join(lines)
