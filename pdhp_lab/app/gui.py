"""The lab's control panel (viser GUI), bound to ``Lab`` methods.

Callbacks stay thin: each one calls one ``Lab`` method and, if the lab
refuses (training running, invalid value), shows the reason and puts the
widget back to the scenario's value. ``refresh`` is called by the lab's view
thread only; it sets a widget property only when its value changed.
Handles are named ``gui_*``.
"""
from __future__ import annotations

import base64
import math
import threading
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
from viser import theme

from ..scenario_io import ScenarioError, data_dir, preset_names, scenario_warnings
from . import scene as draw
from .files import MAX_UPLOAD_BYTES, WeightsFileError, display_name
from .plots import Plots

if TYPE_CHECKING:
    from .lab import Lab

__all__ = ["LabGui", "PARAM_SPECS"]

# (field, label, widget, min, max, step, hint) for scalar learner parameters
PARAM_SPECS = {
    "Phase 1 · path following": [
        ("gamma", "γ (discount)", "slider", 0.5, 0.999, 0.001, "discount factor γ"),
        ("alpha_a", "α_a (actor-1 rate)", "slider", 0.0, 1.0, 0.01, "actor-1 learning rate, eq. (27)"),
        ("alpha_c", "α_c (critic-1 rate)", "slider", 0.0, 1.0, 0.01, "critic-1 learning rate, eq. (24)"),
    ],
    "Phase 2 · obstacle avoidance": [
        ("mu", "μ (weight of B_o)", "number", 0.0, 100.0, 0.01, "weight of the barrier B_o in r_2"),
        ("mu_c", "μ_c (sub-critic W_c)", "number", 0.0, 1.0, 0.0001, "weight of W_c in the sub-critic, eq. (28)"),
        ("beta_a", "β_a (sub-actor rate)", "slider", 0.0, 1.0, 0.01, "sub-actor learning rate, eq. (34)"),
        ("beta_c", "β_c (sub-critic rate)", "slider", 0.0, 1.0, 0.01, "sub-critic learning rate, eq. (30)"),
    ],
    "Potential fields": [
        ("kappa_o", "κ_o (gain of B_o)", "number", 0.01, 1000.0, 0.1, "gain of B_o, eq. (11)"),
        ("kappa_bar_o", "κ̄_o (gain of B̄_o)", "number", 0.1, 100000.0, 1.0, "gain of the expanded field, eq. (37)"),
        ("delta_o", "δ_o [m]", "slider", 0.05, 3.0, 0.05, "relaxation distance of B_o, eq. (36); below r + r_o"),
        ("delta_bar_o", "δ̄_o [m]", "slider", 0.1, 20.0, 0.1, "relaxation distance of B̄_o; below r_d"),
        ("r_d", "r_d (detection) [m]", "slider", 1.0, 20.0, 0.5, "detection radius, Assumption 1"),
        ("detect_half_angle_deg", "sector half-angle [°]", "slider", 10.0, 180.0, 5.0,
         "half-angle of the detection sector"),
    ],
    "Iterations": [
        ("max_iter_phase1", "iterations, phase 1", "int", 0, 500, 1, "maximum passes of phase 1"),
        ("max_iter_phase2", "iterations, phase 2", "int", 0, 500, 1, "maximum passes of phase 2 (0: phase 1 only)"),
        ("eps1", "tolerance ε_1", "number", 0.0, 1.0, 0.0001, "stop phase 1 when |ΔJ_r1| ≤ ε_1 |J_r1|"),
        ("eps2", "tolerance ε_2", "number", 0.0, 1.0, 0.0001, "stop phase 2 when |ΔJ_r2| ≤ ε_2 |J_r2|"),
        ("init_scale", "initial weights ±", "number", 0.0, 10.0, 0.01, "weights ~ U(−s, s)"),
    ],
}
# diagonal matrices: (field, label, n, step, group)
DIAG_SPECS = [
    ("Q1", "Q₁", 5, 0.01, "Phase 1 · path following"),
    ("R1", "R₁", 2, 0.001, "Phase 1 · path following"),
    ("Q2", "Q₂", 5, 0.0001, "Phase 2 · obstacle avoidance"),
    ("R2", "R₂", 2, 0.0001, "Phase 2 · obstacle avoidance"),
]
_E = ("e_x", "e_y", "e_θ", "e_v", "e_ω")
_U = ("a_v", "a_ω")

PARAM_NOTE = ("Changes apply to the **next run**: a running training keeps the values it "
              "started with (press Stop, then Train). Scenario edits (path, obstacles, robot, "
              "v_r) are locked while training runs.")


def _logo_data_uri() -> str:
    try:
        svg = (data_dir("static") / "logo.svg").read_bytes()
    except Exception:
        return ""
    return "data:image/svg+xml;base64," + base64.b64encode(svg).decode("ascii")


def _help_text() -> str:
    try:
        return (data_dir("static") / "help.md").read_text(encoding="utf-8")
    except Exception:
        return "Help text not found (static/help.md)."


def _fmt(v, unit="", digits=3):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "∞" if f > 0 else "–"
    return f"{f:.{digits}g}{unit}"


def _could_not_load(name: str, text: str) -> str:
    """The Files tab's message about a refused file (its name once)."""
    if text.startswith(name + ": "):
        text = text[len(name) + 2:]
    return f"**Could not load `{name}`:** {text}"


def _fmt_us(us) -> str:
    """A compute time given in µs, shown in ms from 1 ms on."""
    try:
        us = float(us)
    except (TypeError, ValueError):
        return "–"
    return _fmt(us / 1e3, " ms") if us >= 1000 else _fmt(us, " µs")


class LabGui:
    def __init__(self, lab: "Lab"):
        self.lab = lab
        self._local = threading.local()     # .syncing: setting values from Python
        gui = lab.server.gui
        self.gui = gui
        sc = lab.scenario
        logo = _logo_data_uri()
        gui.configure_theme(
            titlebar_content=theme.TitlebarConfig(
                buttons=(),
                image=theme.TitlebarImage(image_url_light=logo, image_url_dark=None,
                                          image_alt="pdhp-lab", href=None) if logo else None),
            control_width="large", show_share_button=False, brand_color=(40, 100, 200))
        gui.main_panel.dock_right()       # the scene keeps the rest of the window
        self._scenario_widgets: list = []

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
        from .lab import METHOD_LABELS
        self._method_of = {v: k for k, v in METHOD_LABELS.items()}
        self.gui_method = gui.add_dropdown(
            "Method", tuple(METHOD_LABELS.values()), initial_value=METHOD_LABELS[lab.method],
            hint="P-DHP (two phases) or CS-based RL: Train learns. MPC-lc / MPC-dc: Train runs one "
                 "closed-loop evaluation (10-60 s). Applies to the next run.")
        self.gui_method.on_update(lambda ev: self._input(
            ev, lambda: lab.set_run_options(method=self._method_of.get(self.gui_method.value, "")),
            revert=True))
        self.gui_train = gui.add_button("Train", color="green", icon=None,
                                        hint="Start a fresh run on the current scenario")
        self.gui_pause = gui.add_button("Pause", disabled=True, hint="Pause / resume the run")
        self.gui_stop = gui.add_button("Stop", color="red", disabled=True,
                                       hint="End the run; the deployed policy is then evaluated")
        self.gui_reset = gui.add_button("Reset", hint="Stop and clear trajectories, plots and results")
        from .lab import PACES  # noqa: WPS433
        self.gui_pace = gui.add_dropdown("Pace", tuple(PACES), initial_value=lab.pace,
                                         hint="How fast iterations are shown; applies at once")
        self.gui_message = gui.add_markdown("", visible=False)
        self.gui_train.on_click(lambda ev: self._call(ev, lab.train))
        self.gui_pause.on_click(lambda ev: self._call(ev, lab.toggle_pause))
        self.gui_stop.on_click(lambda ev: self._call(ev, lab.stop))
        self.gui_reset.on_click(lambda ev: self._call(ev, lab.reset))
        self.gui_pace.on_update(lambda ev: self._input(ev, lambda: lab.set_pace(self.gui_pace.value)))

        tabs = gui.add_tab_group()
        # --- Run tab ------------------------------------------------------------
        with tabs.add_tab("Run"):
            self.gui_keep = gui.add_slider("Passes kept", 1, 30, 1, lab.keep,
                                           hint="How many of the latest trajectories stay drawn")
            self.gui_keep.on_update(lambda ev: self._input(ev, lambda: lab.set_keep(self.gui_keep.value)))
            self.gui_seeds_note = gui.add_markdown("", visible=False)
            with gui.add_folder("Plots"):
                self.plots = Plots(gui)
            with gui.add_folder("Replay of the deployed policy"):
                self.gui_play = gui.add_button("Play replay", disabled=True,
                                               hint="Play / pause the deployed policy (35), seed shown first")
                self.gui_time = gui.add_slider("Replay time [s]", 0.0, 1.0, 0.05, 0.0, disabled=True)
                self.gui_play.on_click(lambda ev: self._call(ev, lab.replay_play))
                self.gui_time.on_update(self._on_time)
            with gui.add_folder("Metrics"):
                self.gui_metrics = gui.add_markdown("No results yet: press **Train**.")
            with gui.add_folder("Compare methods"):
                gui.add_markdown("The last result of each method on this scenario. Tick a method to "
                                 "overlay its trajectory; after an edit results turn *stale* (dashed, pale).")
                self.gui_overlay = {}
                for m, label in METHOD_LABELS.items():
                    h = gui.add_checkbox(label, initial_value=m in lab.overlay, disabled=True,
                                         hint=f"Overlay the last {label} result in the scene")
                    h.on_update(lambda ev, m=m, h=h: self._input(ev, lambda: lab.set_overlay(m, h.value)))
                    self.gui_overlay[m] = h
                self.gui_compare = gui.add_html(self._compare_html({}, set(), lab.scenario))
                self.gui_clear_kept = gui.add_button("Clear kept results", disabled=True)
                self.gui_clear_kept.on_click(lambda ev: self._call(ev, lab.clear_kept))
            with gui.add_folder("Legend"):
                gui.add_html(draw.legend_html())

        # --- Scenario tab ---------------------------------------------------------
        with tabs.add_tab("Scenario"):
            names = preset_names()
            self._preset_names = names
            self.gui_preset = gui.add_dropdown("Preset", ("(custom)",) + tuple(names),
                                               initial_value=lab.preset if lab.preset in names else "(custom)",
                                               hint="Load a scenario from presets/")
            self.gui_preset.on_update(self._on_preset)
            from .lab import MODES
            self.gui_mode = gui.add_dropdown("Mouse", MODES, initial_value=lab.mode,
                                             hint="What a click on the ground does")
            self.gui_mode.on_update(lambda ev: self._input(ev, lambda: lab.set_mode(self.gui_mode.value)))
            self.gui_hint = gui.add_markdown(self._mode_hint(lab.mode))
            with gui.add_folder("Obstacles"):
                self.gui_new_radius = gui.add_slider("New obstacle r_o [m]", 0.3, 5.0, 0.1, 1.0)
                self.gui_new_radius.on_update(
                    lambda ev: lab.set_new_obstacle_radius(self.gui_new_radius.value))
                self.gui_sel = gui.add_dropdown("Selected", ("none",), initial_value="none")
                self.gui_sel.on_update(self._on_select)
                self.gui_ox = gui.add_number("x [m]", 0.0, step=0.1, disabled=True)
                self.gui_oy = gui.add_number("y [m]", 0.0, step=0.1, disabled=True)
                self.gui_or = gui.add_slider("r_o [m]", 0.3, 5.0, 0.05, 1.0, disabled=True)
                for h, key in ((self.gui_ox, "x"), (self.gui_oy, "y"), (self.gui_or, "r")):
                    h.on_update(lambda ev, key=key: self._on_obstacle_field(ev, key))
                self.gui_del = gui.add_button("Delete selected", disabled=True)
                self.gui_del_all = gui.add_button("Delete all obstacles")
                self.gui_del.on_click(lambda ev: self._call(ev, lab.delete_obstacle))
                self.gui_del_all.on_click(lambda ev: self._call(ev, lab.delete_all_obstacles))
                self._scenario_widgets += [self.gui_del_all]
            with gui.add_folder("Path"):
                self.gui_ptype = gui.add_dropdown("Type", ("line", "arc", "sine", "spline"),
                                                  initial_value=sc.path.type)
                self.gui_ptype.on_update(lambda ev: self._input(
                    ev, lambda: lab.set_path_type(self.gui_ptype.value), revert=True))
                self.gui_pstart = gui.add_vector2("Start [m]", (0.0, 0.0), step=0.1)
                self.gui_pheading = gui.add_number("Heading [°]", 0.0, min=-360, max=360, step=1.0)
                self.gui_plength = gui.add_number("Length [m]", 50.0, min=2.0, max=1000.0, step=1.0)
                self.gui_pradius = gui.add_number("Radius [m]", 15.0, min=1.0, max=500.0, step=0.5)
                self.gui_pangle = gui.add_number("Turn [°] (+ left)", 180.0, min=-720, max=720, step=5.0)
                self.gui_pamp = gui.add_number("Amplitude [m]", 3.0, min=-50, max=50, step=0.1)
                self.gui_pwave = gui.add_number("Wavelength [m]", 40.0, min=1.0, max=1000, step=1.0)
                self.gui_pwp = gui.add_markdown("")
                self._path_fields = {
                    "start": self.gui_pstart, "heading_deg": self.gui_pheading, "length_m": self.gui_plength,
                    "radius": self.gui_pradius, "angle_deg": self.gui_pangle, "amplitude": self.gui_pamp,
                    "wavelength": self.gui_pwave,
                }
                for key, h in self._path_fields.items():
                    h.on_update(lambda ev, key=key, h=h: self._input(
                        ev, lambda: lab.set_path_params(**{key: h.value}), revert=True))
                self.gui_draw_finish = gui.add_button("Finish path", visible=False,
                                                      hint="Make the waypoints a smooth spline path")
                self.gui_draw_undo = gui.add_button("Undo last waypoint", visible=False)
                self.gui_draw_clear = gui.add_button("Clear waypoints", visible=False)
                self.gui_draw_finish.on_click(lambda ev: self._call(ev, lab.draw_finish))
                self.gui_draw_undo.on_click(lambda ev: self._call(ev, lab.draw_undo))
                self.gui_draw_clear.on_click(lambda ev: self._call(ev, lab.draw_clear))
                self._scenario_widgets += [self.gui_ptype, *self._path_fields.values()]
            with gui.add_folder("Robot"):
                self.gui_rpos = gui.add_vector2("Start [m]", (sc.robot.x, sc.robot.y), step=0.1)
                self.gui_rheading = gui.add_number("Start heading [°]", math.degrees(sc.robot.theta),
                                                   min=-360, max=360, step=1.0)
                self.gui_rradius = gui.add_slider("Radius r [m]", 0.3, 3.0, 0.05, sc.robot.radius)
                self.gui_vr = gui.add_slider("Speed v_r [m/s]", 0.2, 3.0, 0.1, sc.v_r)
                self.gui_rstart = gui.add_button("Robot to path start")
                self.gui_rpos.on_update(lambda ev: self._input(
                    ev, lambda: lab.set_robot(x=self.gui_rpos.value[0], y=self.gui_rpos.value[1]), revert=True))
                self.gui_rheading.on_update(lambda ev: self._input(
                    ev, lambda: lab.set_robot(theta=math.radians(self.gui_rheading.value)), revert=True))
                self.gui_rradius.on_update(lambda ev: self._input(
                    ev, lambda: lab.set_robot(radius=self.gui_rradius.value), revert=True))
                self.gui_vr.on_update(lambda ev: self._input(
                    ev, lambda: lab.set_v_r(self.gui_vr.value), revert=True))
                self.gui_rstart.on_click(lambda ev: self._call(ev, lab.robot_to_path_start))
                self._scenario_widgets += [self.gui_rpos, self.gui_rheading, self.gui_rradius,
                                           self.gui_vr, self.gui_rstart]

        # --- Parameters tab ---------------------------------------------------------
        with tabs.add_tab("Parameters"):
            gui.add_markdown(PARAM_NOTE)
            self.gui_reset_params = gui.add_button("Reset to paper values",
                                                   hint="Section 4.1.1 of the paper (keeps the seed)")
            self.gui_reset_params.on_click(lambda ev: self._call(ev, lab.reset_params))
            self._param_widgets: dict[str, Any] = {}
            self._diag_widgets: dict[str, tuple] = {}
            p = sc.params
            with gui.add_folder("Run"):
                gui.add_markdown("The method is chosen above **Train**. The MPCs use Q₁, R₁ as their "
                                 "stage cost and ignore the seeds (one deterministic run).")
                self.gui_nseeds = gui.add_number("Number of seeds", lab.n_seeds, min=1, max=100, step=1,
                                                 hint="Random initialisations trained at once (Fig. 8)")
                self.gui_seed = gui.add_number("Seed", int(p.seed), min=0, max=2**31 - 1, step=1)
                self.gui_nseeds.on_update(lambda ev: self._input(
                    ev, lambda: lab.set_run_options(n_seeds=int(self.gui_nseeds.value)), revert=True))
                self.gui_seed.on_update(lambda ev: self._input(
                    ev, lambda: lab.set_params(seed=int(self.gui_seed.value)), revert=True))
            for group, specs in PARAM_SPECS.items():
                with gui.add_folder(group, expand_by_default=group.startswith("Phase")):
                    for name, label, kind, lo, hi, step, hint in specs:
                        v = getattr(p, name)
                        if kind == "slider":
                            h = gui.add_slider(label, lo, hi, step, float(min(max(v, lo), hi)), hint=hint)
                        else:
                            v = min(max(v, lo), hi)      # a YAML file may hold any value (shown clamped)
                            h = gui.add_number(label, int(v) if kind == "int" else float(v),
                                               min=lo, max=hi, step=step, hint=hint)
                        h.on_update(lambda ev, name=name, h=h, kind=kind: self._input(
                            ev, lambda: lab.set_params(**{name: int(h.value) if kind == "int" else float(h.value)}),
                            revert=True))
                        self._param_widgets[name] = h
                    for name, label, n, step, g in DIAG_SPECS:
                        if g != group:
                            continue
                        names = _E if n == 5 else _U
                        vals = getattr(p, name)
                        scal = gui.add_number(f"{label} = s·I, s", float(vals[0]), min=0.0, step=step,
                                              hint=f"set every diagonal entry of {label}")
                        with gui.add_folder(f"{label} diagonal", expand_by_default=False):
                            entries = tuple(gui.add_number(f"{label}[{names[k]}]", float(vals[k]), min=0.0,
                                                           step=step) for k in range(n))
                        scal.on_update(lambda ev, name=name, scal=scal, n=n: self._input(
                            ev, lambda: lab.set_params(**{name: (float(scal.value),) * n}), revert=True))
                        for k, eh in enumerate(entries):
                            eh.on_update(lambda ev, name=name, k=k, eh=eh: self._input(
                                ev, lambda: lab.set_params(**{name: self._diag_with(name, k, eh.value)}),
                                revert=True))
                        self._diag_widgets[name] = (scal, entries)

        # --- Files tab ---------------------------------------------------------------
        with tabs.add_tab("Files"):
            self.gui_export = gui.add_button("Export weights", disabled=True,
                                             hint="Download the trained weights as JSON (scenario included)")
            self.gui_upload = gui.add_upload_button("Upload weights or scenario", mime_type="*/*",
                                                    hint="A weights .json (replayed and evaluated on the current "
                                                         "scenario) or a scenario .yaml")
            self.gui_save = gui.add_button("Save scenario", hint="Download the scenario as YAML "
                                                                 "(accepted by `pdhp-lab train`)")
            self.gui_snapshot = gui.add_button("Export snapshot",
                                               hint="Download a self-contained HTML replay of the scene")
            self.gui_export.on_click(self._on_export)
            self.gui_upload.on_upload(self._on_upload)
            self._limit_uploads()
            self.gui_save.on_click(self._on_save)
            self.gui_snapshot.on_click(self._on_snapshot)
            self.gui_files_msg = gui.add_markdown("")

        with tabs.add_tab("Help"):
            gui.add_markdown(_help_text())
            gui.add_html(draw.legend_html())

    # ------------------------------------------------------------ helpers
    @property
    def _syncing(self) -> bool:
        return getattr(self._local, "syncing", False)

    def _diag_with(self, name: str, k: int, v: float) -> tuple:
        cur = list(getattr(self.lab.scenario.params, name))
        cur[k] = float(v)
        return tuple(cur)

    def refuse(self, client, text: str) -> None:
        """Show why something was refused (to the client that asked, and in the panel)."""
        self.lab._set_message(text, "warning")
        if client is not None:
            try:
                client.add_notification("Refused", text, color="yellow", auto_close_seconds=5.0)
            except Exception:
                pass

    def _call(self, ev, fn: Callable[[], Any]) -> None:
        """A button: run one lab command; report refusals."""
        from .lab import LabBusy
        try:
            fn()
        except (LabBusy, ScenarioError, WeightsFileError, ValueError) as exc:
            self.refuse(getattr(ev, "client", None), str(exc))

    def _input(self, ev, fn: Callable[[], Any], revert: bool = False) -> None:
        """An input widget changed: apply it; on refusal put every widget back."""
        if self._syncing:
            return
        from .lab import LabBusy
        try:
            fn()
        except (LabBusy, ScenarioError, ValueError, TypeError) as exc:
            self.refuse(getattr(ev, "client", None), str(exc))
            if revert:
                self.lab._mark("sync")

    def _set(self, h, attr: str, value) -> None:
        """Set a widget property only if it differs from the widget's current one
        (which follows the browser), so unchanged values cost no traffic. Numbers
        are clamped to the widget's range (a YAML file may hold any value)."""
        if attr == "value" and isinstance(value, (int, float)) and not isinstance(value, bool):
            lo, hi = getattr(h, "min", None), getattr(h, "max", None)
            if isinstance(lo, (int, float)) and value < lo:
                value = type(value)(lo)
            if isinstance(hi, (int, float)) and value > hi:
                value = type(value)(hi)
        try:
            cur = getattr(h, attr)
            same = bool(np.all(np.asarray(cur) == np.asarray(value))) if attr in ("value", "options") \
                else cur == value
        except Exception:
            same = False
        if same and not (attr == "options" and len(tuple(cur)) != len(tuple(value))):
            return
        if attr == "value":
            self._local.syncing = True
            try:
                h.value = value
            finally:
                self._local.syncing = False
        else:
            setattr(h, attr, value)

    @staticmethod
    def _mode_hint(mode: str) -> str:
        from .lab import MODES
        return {
            MODES[0]: "Drag to orbit. Click an obstacle to select it, then drag its arrows to move it.",
            MODES[1]: "Click the ground to place an obstacle (radius below).",
            MODES[2]: "Click the ground to add waypoints; **Finish path** makes them a smooth path.",
        }[mode]

    def _limit_uploads(self) -> None:
        """Refuse an upload larger than MAX_UPLOAD_BYTES when it is announced,
        before its parts are buffered (viser itself would keep any size in
        memory). Runs after viser's own handler of the announcement."""
        from viser import _messages

        def on_start(client_id, msg) -> None:
            if msg.source_component_uuid != self.gui_upload._impl.uuid or msg.size_bytes <= MAX_UPLOAD_BYTES:
                return
            self.gui._current_file_upload_states.pop(msg.transfer_uuid, None)   # later parts are dropped
            # a final acknowledgement ends the page's "uploading" state (the button stays usable)
            self.gui._websock_interface.queue_message(_messages.FileTransferPartAck(
                source_component_uuid=msg.source_component_uuid, transfer_uuid=msg.transfer_uuid,
                transferred_bytes=msg.size_bytes, total_bytes=msg.size_bytes))
            name = display_name(msg.filename)
            text = (f"{name}: {msg.size_bytes / 1e6:.1f} MB is too large (uploads are limited to "
                    f"{MAX_UPLOAD_BYTES / 1e6:.0f} MB); refused without reading it.")
            self.lab._set_message(text, "warning")
            self._set(self.gui_files_msg, "content", _could_not_load(name, text))
            client = self.lab.server.get_clients().get(client_id)
            if client is not None:
                # turn the page's own upload notification ("upload-<transfer>", which the
                # acknowledgement just marked successful) into the refusal, once it is shown
                note = _messages.NotificationUpdateMessage("upload-" + msg.transfer_uuid, _messages.NotificationProps(
                    title="Upload refused", body=text, loading=False, with_close_button=True,
                    auto_close_seconds=10.0, color="yellow"))
                def send(note=note):
                    import warnings
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")       # the tab may be gone by now
                        client._websock_connection.queue_message(note)
                t = threading.Timer(0.4, send)
                t.daemon = True
                t.start()

        self.lab.server._websock_server.register_handler(_messages.FileTransferStartUpload, on_start)

    # ------------------------------------------------------------ callbacks
    def _on_preset(self, ev) -> None:
        if self._syncing or self.gui_preset.value == "(custom)":
            return
        self._input(ev, lambda: self.lab.load_preset(self.gui_preset.value), revert=True)

    def _on_select(self, ev) -> None:
        if self._syncing:
            return
        v = self.gui_sel.value
        self.lab.select_obstacle(None if v == "none" else int(v) - 1)

    def _on_obstacle_field(self, ev, key: str) -> None:
        if self._syncing:
            return
        i = self.lab.selected
        if i is None:
            return
        if key == "r":
            fn = lambda: self.lab.set_obstacle_radius(i, self.gui_or.value)  # noqa: E731
        else:
            o = self.lab.scenario.obstacles[i]
            x = self.gui_ox.value if key == "x" else o.x
            y = self.gui_oy.value if key == "y" else o.y
            fn = lambda: self.lab.move_obstacle(i, x, y)  # noqa: E731
        self._input(ev, fn, revert=True)

    def _on_time(self, ev) -> None:
        if self._syncing:
            return
        self.lab.replay_play(False) if self.lab.snapshot()["playing"] else None
        self.lab.replay_seek(float(self.gui_time.value))

    def _on_export(self, ev) -> None:
        from .lab import LabBusy
        try:
            name, text = self.lab.export_weights()
        except LabBusy as exc:
            self.refuse(ev.client, str(exc))
            return
        if self._download(ev, name, text.encode("utf-8")):
            self._set(self.gui_files_msg, "content", f"Downloaded `{name}`.")

    def _on_save(self, ev) -> None:
        name, text = self.lab.scenario_yaml()
        if self._download(ev, name, text.encode("utf-8")):
            self._set(self.gui_files_msg, "content", f"Downloaded `{name}`.")

    def _on_snapshot(self, ev) -> None:
        try:
            html = self.lab.snapshot_html()
        except Exception as exc:  # must not kill the server
            self.refuse(ev.client, f"snapshot failed: {type(exc).__name__}: {exc}")
            return
        name = display_name(f"snapshot-{self.lab.scenario.name}.html")
        if self._download(ev, name, html.encode("utf-8")):
            self._set(self.gui_files_msg, "content", f"Downloaded `{name}` ({len(html) // 1024} KiB, opens offline).")

    @staticmethod
    def _download(ev, name: str, data: bytes) -> bool:
        """Send a file to the client that asked (in 256 KiB parts). A client gone
        meanwhile (tab closed mid-download) just does not get it."""
        import warnings

        client = getattr(ev, "client", None)
        if client is None:
            return False
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")       # "queued on a closed connection"
                client.send_file_download(name, data, chunk_size=256 * 1024, save_immediately=True)
        except Exception:
            return False
        return True

    def _on_upload(self, ev) -> None:
        from .lab import LabBusy
        f = self.gui_upload.value
        name = display_name(f.name)
        try:
            msg = self.lab.load_file(name, f.content)
        except (LabBusy, ScenarioError, WeightsFileError, ValueError) as exc:
            self.refuse(ev.client, str(exc))
            self._set(self.gui_files_msg, "content", _could_not_load(name, str(exc)))
            return
        except Exception as exc:  # an unexpected failure must not kill the server
            text = f"{name}: {type(exc).__name__}: {exc}"
            self.refuse(ev.client, text)
            self._set(self.gui_files_msg, "content", _could_not_load(name, text))
            return
        self._set(self.gui_files_msg, "content", msg)

    # ------------------------------------------------------------ refresh (view thread)
    def refresh(self, dirty: set[str], part: str = "all") -> None:
        """part "status": the status line, progress bar and buttons only (sent
        first, in their own batch); "rest": everything else; "all": both."""
        snap = self.lab.snapshot()
        busy = snap["busy"]
        st = snap["state"]
        self._set(self.gui_status, "content", f"**{snap['status']}**")
        self._set(self.gui_progress, "value", float(snap["pct"]))
        # (no striped animation: a CSS animation repaints the page continuously)
        self._set(self.gui_train, "disabled", busy)
        self._set(self.gui_pause, "disabled", not busy)
        self._set(self.gui_pause, "label", "Resume" if st == "paused" else "Pause")
        self._set(self.gui_stop, "disabled", not busy)
        res = snap["result"]
        self._set(self.gui_export, "disabled", res is None or not res.weights)
        msg = " ".join(m for m in (snap["diverged"], snap["message"]) if m)
        icon = {"error": "❌ ", "warning": "⚠️ "}.get(snap["message_level"], "")
        self._set(self.gui_message, "content", icon + msg if msg else "")
        self._set(self.gui_message, "visible", bool(msg))
        self._set(self.gui_pace, "value", self.lab.pace)
        offer = snap["restore"]
        for h in (self.gui_restore_md, self.gui_restore, self.gui_fresh):
            self._set(h, "visible", offer is not None)
        if offer is not None:
            self._set(self.gui_restore_md, "content", self._restore_md(offer))
            self._set(self.gui_restore, "disabled", busy)
        if part == "status":
            return
        from .lab import METHOD_LABELS
        self._set(self.gui_method, "value", METHOD_LABELS[snap["method"]])
        for h in self._scenario_widgets:
            self._set(h, "disabled", busy)
        self._set(self.gui_preset, "disabled", busy)
        self._set(self.gui_upload, "disabled", busy)
        if dirty & {"plots", "traj"}:
            self.plots.update(snap["history"])
        seeds = snap["run_seeds"]
        self._set(self.gui_seeds_note, "visible", len(seeds) > 1)
        if len(seeds) > 1:
            self._set(self.gui_seeds_note, "content", self._seeds_note(seeds))
        # replay
        has_replay = snap["replay_T"] > 0
        self._set(self.gui_play, "disabled", not has_replay)
        self._set(self.gui_play, "label", "Pause replay" if snap["playing"] else "Play replay")
        self._set(self.gui_time, "disabled", not has_replay)
        if has_replay:
            self._set(self.gui_time, "max", float(round(snap["replay_T"], 2)))
            self._set(self.gui_time, "value", float(round(min(snap["replay_t"], snap["replay_T"]), 2)))
        if dirty & {"metrics", "scenario"}:
            self._set(self.gui_metrics, "content", self._metrics_md(res, snap["stale"]))
        if dirty & {"compare", "scenario"}:
            kept = snap["kept"]
            for m, h in self.gui_overlay.items():
                self._set(h, "disabled", m not in kept)
                self._set(h, "value", m in snap["overlay"] and m in kept)   # no tick without a result
            self._set(self.gui_compare, "content", self._compare_html(kept, snap["overlay"], snap["scenario"]))
            self._set(self.gui_clear_kept, "disabled", not kept)
        # (not on every "gui" frame: during a run only the status line changes)
        if dirty & {"scenario", "sync", "obstacles", "draft"}:
            self._sync_scenario(snap)

    def _sync_scenario(self, snap) -> None:
        sc = snap["scenario"]
        busy = snap["busy"]
        lab = self.lab
        names = self._preset_names
        self._set(self.gui_preset, "value", lab.preset if lab.preset in names else "(custom)")
        mode = snap["mode"]
        self._set(self.gui_mode, "value", mode)
        self._set(self.gui_hint, "content", self._mode_hint(mode))
        # obstacles
        n = len(sc.obstacles)
        opts = ("none",) + tuple(str(i + 1) for i in range(n))
        self._set(self.gui_sel, "options", opts)
        sel = snap["selected"]
        self._set(self.gui_sel, "value", "none" if sel is None else str(sel + 1))
        has = sel is not None
        for h in (self.gui_ox, self.gui_oy, self.gui_or, self.gui_del):
            self._set(h, "disabled", busy or not has)
        if has:
            o = sc.obstacles[sel]
            self._set(self.gui_ox, "value", round(o.x, 3))
            self._set(self.gui_oy, "value", round(o.y, 3))
            self._set(self.gui_or, "value", float(min(max(o.radius, 0.3), 5.0)))
        # path
        path = sc.path
        self._set(self.gui_ptype, "value", path.type)
        present = {f for f in self._path_fields if hasattr(path, f)}
        for key, h in self._path_fields.items():
            self._set(h, "visible", key in present)
            if key in present:
                v = getattr(path, key)
                self._set(h, "value", tuple(float(c) for c in v) if key == "start" else float(v))
        drawing = mode == "Draw path"
        for h in (self.gui_draw_finish, self.gui_draw_undo, self.gui_draw_clear):
            self._set(h, "visible", drawing)
            self._set(h, "disabled", busy)
        wp = snap["draft"]
        info = f"{path.type} path, length {path.length:.1f} m, K = {sc.steps} steps per pass"
        if path.type == "spline":
            info += f", {len(path.waypoints)} waypoints"
        if drawing:
            info += f"  \nDrawing: {len(wp)} waypoint(s)"
        try:
            warns = scenario_warnings(sc)
        except Exception:
            warns = []
        info += "".join(f"  \n⚠️ {w}" for w in warns)
        self._set(self.gui_pwp, "content", info)
        # robot
        rb = sc.robot
        self._set(self.gui_rpos, "value", (round(rb.x, 3), round(rb.y, 3)))
        self._set(self.gui_rheading, "value", round(math.degrees(rb.theta), 2))
        self._set(self.gui_rradius, "value", float(rb.radius))
        self._set(self.gui_vr, "value", float(sc.v_r))
        # parameters
        p = sc.params
        for name, h in self._param_widgets.items():
            v = getattr(p, name)
            self._set(h, "value", int(v) if isinstance(v, int) and not isinstance(v, bool) else float(v))
        for name, (scal, entries) in self._diag_widgets.items():
            vals = getattr(p, name)
            self._set(scal, "value", float(vals[0]))
            for eh, v in zip(entries, vals):
                self._set(eh, "value", float(v))
        from .lab import METHOD_LABELS
        self._set(self.gui_method, "value", METHOD_LABELS[lab.method])
        self._set(self.gui_nseeds, "value", int(lab.n_seeds))
        self._set(self.gui_seed, "value", int(p.seed))

    @staticmethod
    def _restore_md(offer) -> str:
        if offer is None:
            return ""
        parts = []
        if offer.scenario is not None:
            parts.append(f"scenario **{offer.scenario.name}**")
        if offer.weights is not None:
            from .lab import METHOD_LABELS
            w = offer.weights
            parts.append(f"weights ({METHOD_LABELS.get(w.get('method'), w.get('method'))}, seed {w.get('seed', 0)})")
        return (f"**Last session found** (saved {offer.saved_at}): {' and '.join(parts)}. "
                "Restore it, or start fresh with the current scenario?")

    @staticmethod
    def _compare_html(kept: dict, overlay: set, sc) -> str:
        """A table of the kept results, one row per method, with its colour."""
        from .lab import METHOD_LABELS
        if not kept:
            return ('<div style="font-size:0.85em;opacity:0.75;padding:2px 4px">No results yet: train '
                    'P-DHP or CS-based RL, or run an MPC, on this scenario.</div>')
        th = "".join(f'<th style="text-align:{a};padding:2px 4px;font-weight:600">{h}</th>' for h, a in (
            ("method", "left"), ("success", "center"), ("clearance", "right"), ("length", "right"),
            ("J_e", "right"), ("step", "right")))
        rows = []
        for m, label in METHOD_LABELS.items():
            k = kept.get(m)
            if k is None:
                continue
            stale = k.scenario != sc
            col = draw.METHOD_COLORS[m]
            if stale:
                col = draw.stale_color(col)
            mt = k.metrics
            step = _fmt_us(mt.get("step_time_us_median"))
            style = "border-top:3px dashed" if stale else "border-top:3px solid"
            sw = (f'<span style="display:inline-block;width:16px;{style} rgb{tuple(col)};'
                  f'margin-right:5px;vertical-align:middle"></span>')
            name = label + (" <i>stale</i>" if stale else "") + ("" if m in overlay else " <i>hidden</i>")
            cells = [sw + name, "✔" if mt.get("success") else "✘", _fmt(mt.get("min_clearance_m"), " m"),
                     _fmt(mt.get("path_length_m"), " m", 4), _fmt(mt.get("J_e")), step]
            tds = "".join(f'<td style="padding:2px 4px;text-align:{a};white-space:{w}">{c}</td>'
                          for c, a, w in zip(cells, ("left", "center", "right", "right", "right", "right"),
                                             ("normal",) + ("nowrap",) * 5))
            rows.append(f'<tr style="{"opacity:0.6" if stale else ""}">{tds}</tr>')
        return ('<table style="font-size:0.8em;border-collapse:collapse;width:100%">'
                f'<tr style="border-bottom:1px solid #ccc">{th}</tr>{"".join(rows)}</table>')

    @staticmethod
    def _seeds_note(seeds) -> str:
        return (f"*{len(seeds)} seeds ({seeds[0]}–{seeds[-1]}): the scene draws the passes of seed "
                f"{seeds[0]}; the curves are means over the seeds that have not diverged (the clearance "
                "is the minimum). When training ends, the final runs of all seeds appear as a bundle.*")

    @staticmethod
    def _metrics_md(res, stale: bool) -> str:
        if res is None:
            return "No results yet: press **Train**."
        ms = res.metrics
        ok = sum(bool(m.get("success")) for m in ms)
        from .lab import METHOD_LABELS
        label = METHOD_LABELS.get(res.method, res.method)
        what = {"upload": f"Uploaded {res.source}", "mpc": "Closed-loop run"}.get(res.kind, "Run")
        head = f"**{what}** · {label} · success **{ok}/{len(ms)}**"
        if stale:
            head = "⚠️ *stale: the scenario changed since this run*  \n" + head
        cols = ms[:4]
        if res.kind == "mpc":
            hdr = f"| metric | {label} |"
        else:
            hdr = "| metric | " + " | ".join(f"seed {res.seeds[j] if j < len(res.seeds) else j}"
                                             for j in range(len(cols))) + " |"
        sep = "|---|" + "---|" * len(cols)
        rows = [
            ("success", lambda m: _fmt(m.get("success"))),
            ("collided", lambda m: _fmt(m.get("collided"))),
            ("min clearance", lambda m: _fmt(m.get("min_clearance_m"), " m")),
            ("path length", lambda m: _fmt(m.get("path_length_m"), " m", 4)),
            ("J_e", lambda m: _fmt(m.get("J_e"))),
            ("final tracking error", lambda m: _fmt(m.get("final_tracking_error_m"), " m")),
            # several seeds are rolled out together: one step computes every robot's input
            ("compute / step" if len(ms) == 1 else f"compute / step (all {len(ms)} robots)",
             lambda m: _fmt_us(m.get("step_time_us_median"))),
        ]
        if res.kind == "mpc":
            rows += [
                ("solver failures", lambda m: f"{m.get('solver_failures', '–')} of {m.get('solves', '–')}"),
                ("median solve time", lambda m: _fmt(m.get("solve_time_ms_median"), " ms")),
                ("max solve time", lambda m: _fmt(m.get("solve_time_ms_max"), " ms")),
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
                         f"{_fmt(over('min_clearance_m', min), ' m')}, mean J_e {_fmt(over('J_e', np.mean))}, "
                         f"worst final error {_fmt(over('final_tracking_error_m', max), ' m')}. The scene "
                         "shows all final runs (green success, red failure).")
        return "\n".join(lines)
