"""The Scenario tab: presets, the mouse mode, obstacles, the path and the robot."""
from __future__ import annotations

import math

from ...scenario_io import preset_names, scenario_warnings
from ..state import MODES, Mode
from .base import NumberBox, exact_text, typed_decimals

_TYPED = "typed exactly (e.g. -0.5, 12.25 or 1e1), applied as you type"

__all__ = ["ScenarioPanel", "MODE_HINTS"]

MODE_HINTS = {
    Mode.ORBIT: "Drag to orbit. Click an obstacle to select it, then drag its arrows to move it "
                "(after a training, the deployed policy follows the obstacle while you drag).",
    Mode.ADD: "Click the ground to place an obstacle (radius below). To drag one by its arrows, "
              "choose Orbit / select.",
    Mode.DRAW: "Click the ground to add waypoints; **Finish path** makes them a smooth path.",
}


class ScenarioPanel:
    def _build_scenario_tab(self) -> None:
        gui, lab = self.gui, self.lab
        sc = lab.scenario
        names = preset_names()
        self._preset_names = names
        self.gui_preset = gui.add_dropdown("Preset", ("(custom)",) + tuple(names),
                                           initial_value=lab.preset if lab.preset in names else "(custom)",
                                           hint="Load one of the preset scenarios (the paper's Fig. 5 and Fig. 9 among them)")
        self._on_input(self.gui_preset, self._on_preset)
        self.gui_mode = gui.add_dropdown("Mouse", tuple(str(m) for m in MODES), initial_value=str(lab.mode),
                                         hint="What a click on the ground does")
        self._on_input(self.gui_mode, lambda ev: self._input(ev, lambda: lab.set_mode(self.gui_mode.value)))
        self.gui_hint = gui.add_markdown(MODE_HINTS[Mode(lab.mode)])
        with gui.add_folder("Obstacles"):
            self.gui_new_radius = gui.add_slider("New obstacle r_o [m]", 0.3, 5.0, 0.1, 1.0)
            self._on_input(self.gui_new_radius, self._on_new_radius)
            self.gui_sel = gui.add_dropdown("Selected", ("none",), initial_value="none")
            self._on_input(self.gui_sel, self._on_select)
            # the numbers typed here are text boxes read in Python (NumberBox: viser's number box
            # lost the sign of -0.5 and the e of 1e1, and appended keys to a value it put back)
            self.gui_ox = gui.add_text("x [m]", "0", disabled=True, hint=_TYPED)
            self.gui_oy = gui.add_text("y [m]", "0", disabled=True, hint=_TYPED)
            self.gui_or = gui.add_slider("r_o [m]", 0.3, 5.0, 0.05, 1.0, disabled=True)
            self._boxes = {key: NumberBox(self, h, lambda v, key=key: self._move_selected(key, v), f"obstacle {key}",
                                          live=True) for h, key in ((self.gui_ox, "x"), (self.gui_oy, "y"))}
            self._on_input(self.gui_or, self._on_obstacle_radius)
            self.gui_del = gui.add_button("Delete selected", disabled=True)
            self.gui_del_all = gui.add_button("Delete all obstacles")
            self.gui_del.on_click(lambda ev: self._call(ev, lab.delete_obstacle))
            self.gui_del_all.on_click(lambda ev: self._call(ev, lab.delete_all_obstacles))
            self._scenario_widgets += [self.gui_del_all]
        with gui.add_folder("Path"):
            self.gui_ptype = gui.add_dropdown("Type", ("line", "arc", "sine", "spline"),
                                              initial_value=sc.path.type)
            self._on_input(self.gui_ptype, lambda ev: self._input(
                ev, lambda: lab.set_path_type(self.gui_ptype.value), revert=True))
            self._path_fields = {}          # path field (start_x, start_y: the start's) -> its text box
            for key, label, v, lo, hi in (("start_x", "Path start x [m]", 0.0, None, None),
                                          ("start_y", "Path start y [m]", 0.0, None, None),
                                          ("heading_deg", "Heading [°]", 0.0, -360, 360),
                                          ("length_m", "Length [m]", 50.0, 2.0, 1000.0),
                                          ("radius", "Radius [m]", 15.0, 1.0, 500.0),
                                          ("angle_deg", "Turn [°] (+ left)", 180.0, -720, 720),
                                          ("amplitude", "Amplitude [m]", 3.0, -50, 50),
                                          ("wavelength", "Wavelength [m]", 40.0, 1.0, 1000)):
                h = gui.add_text(label, exact_text(v), hint=_TYPED)
                self._path_fields[key] = h
                self._boxes[key] = NumberBox(self, h, lambda x, key=key: self._set_path_field(key, x),
                                             "path " + label.split(" [")[0].lower().removeprefix("path "),
                                             live=True, lo=lo, hi=hi)
            self.gui_pwp = gui.add_markdown("")
            self.gui_draw_finish = gui.add_button("Finish path", visible=False,
                                                  hint="Make the waypoints a smooth spline path")
            self.gui_draw_undo = gui.add_button("Undo last waypoint", visible=False)
            self.gui_draw_clear = gui.add_button("Clear waypoints", visible=False)
            self.gui_draw_finish.on_click(lambda ev: self._call(ev, lab.draw_finish))
            self.gui_draw_undo.on_click(lambda ev: self._call(ev, lab.draw_undo))
            self.gui_draw_clear.on_click(lambda ev: self._call(ev, lab.draw_clear))
            self._scenario_widgets += [self.gui_ptype, *self._path_fields.values()]
        with gui.add_folder("Robot"):
            self.gui_rx = gui.add_text("Start x [m]", exact_text(sc.robot.x), hint=_TYPED)
            self.gui_ry = gui.add_text("Start y [m]", exact_text(sc.robot.y), hint=_TYPED)
            self.gui_rheading = gui.add_text("Start heading [°]", exact_text(round(math.degrees(sc.robot.theta), 6)),
                                             hint=_TYPED)
            self._boxes["robot_x"] = NumberBox(self, self.gui_rx, lambda v: lab.set_robot(x=v), "robot start x",
                                               live=True)
            self._boxes["robot_y"] = NumberBox(self, self.gui_ry, lambda v: lab.set_robot(y=v), "robot start y",
                                               live=True)
            self._boxes["robot_heading"] = NumberBox(self, self.gui_rheading,
                                                     lambda v: lab.set_robot(theta=math.radians(v)),
                                                     "robot start heading", live=True, lo=-360, hi=360)
            self.gui_rradius = gui.add_slider("Radius r [m]", 0.3, 3.0, 0.05, sc.robot.radius)
            self.gui_vr = gui.add_slider("Speed v_r [m/s]", 0.2, 3.0, 0.1, sc.v_r)
            self.gui_rstart = gui.add_button("Robot to path start")
            self._on_input(self.gui_rradius, lambda ev: self._input(
                ev, lambda: lab.set_robot(radius=self._in_range(self.gui_rradius, "robot radius r")), revert=True))
            self._on_input(self.gui_vr, lambda ev: self._input(
                ev, lambda: lab.set_v_r(self.gui_vr.value), revert=True))
            self.gui_rstart.on_click(lambda ev: self._call(ev, lab.robot_to_path_start))
            self._scenario_widgets += [self.gui_rx, self.gui_ry, self.gui_rheading, self.gui_rradius,
                                       self.gui_vr, self.gui_rstart]
        typed_decimals(self.gui_new_radius, self.gui_or, self.gui_rradius, self.gui_vr)

    # ------------------------------------------------------------ callbacks
    def _on_preset(self, ev) -> None:
        if self._syncing:
            return
        if self.gui_preset.value == "(custom)":      # nothing to load: show what the scene is again
            self.lab.mark("sync")
            return
        self._input(ev, lambda: self.lab.load_preset(self.gui_preset.value), revert=True)

    def _on_select(self, ev) -> None:
        if self._syncing:
            return
        v = self.gui_sel.value
        self.lab.select_obstacle(None if v == "none" else int(v) - 1)

    def _on_new_radius(self, ev) -> None:
        self._input(ev, lambda: self.lab.set_new_obstacle_radius(self._in_range(self.gui_new_radius, "new obstacle r_o")),
                    revert=True, put_back=lambda: self._set(self.gui_new_radius, "value", float(self.lab.new_radius)))

    def _on_obstacle_radius(self, ev) -> None:
        if self._syncing:
            return
        i = self.lab.selected
        if i is None:
            return
        self._input(ev, lambda: self.lab.set_obstacle_radius(i, self._in_range(self.gui_or, "r_o")), revert=True)

    def _move_selected(self, key: str, v: float) -> None:
        """The selected obstacle's x or y typed (NumberBox)."""
        i = self.lab.selected
        if i is None:
            raise ValueError("no obstacle is selected")
        o = self.lab.scenario.obstacles[i]
        self.lab.move_obstacle(i, v if key == "x" else o.x, v if key == "y" else o.y)

    def _set_path_field(self, key: str, v: float) -> None:
        """A path parameter typed (NumberBox); the start is typed as its x and its y."""
        if key in ("start_x", "start_y"):
            x, y = self.lab.scenario.path.start
            self.lab.set_path_params(start=(v, y) if key == "start_x" else (x, v))
        else:
            self.lab.set_path_params(**{key: v})

    # ------------------------------------------------------------ refresh (view thread)
    def _refresh_scenario(self, snap) -> None:
        sc = snap["scenario"]
        busy = snap["busy"]
        names = self._preset_names
        # an edited preset shows as "(custom)", so that choosing the preset again reloads it
        shown = snap["preset_unedited"]
        self._set(self.gui_preset, "value", shown if shown in names else "(custom)")
        mode = Mode(snap["mode"])
        self._set(self.gui_mode, "value", str(mode))
        self._set(self.gui_hint, "content", MODE_HINTS[mode])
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
            self._boxes["x"].show(float(o.x))
            self._boxes["y"].show(float(o.y))
            self._set(self.gui_or, "value", float(min(max(o.radius, 0.3), 5.0)))
        # path
        path = sc.path
        self._set(self.gui_ptype, "value", path.type)
        for key, h in self._path_fields.items():
            field = "start" if key.startswith("start_") else key
            there = hasattr(path, field)
            self._set(h, "visible", there)
            if there:
                v = getattr(path, field)
                self._boxes[key].show(float(v[0] if key == "start_x" else v[1] if key == "start_y" else v))
        drawing = mode == Mode.DRAW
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
        self._boxes["robot_x"].show(float(rb.x))
        self._boxes["robot_y"].show(float(rb.y))
        self._boxes["robot_heading"].show(round(math.degrees(rb.theta), 6))
        self._set(self.gui_rradius, "value", float(rb.radius))
        self._set(self.gui_vr, "value", float(sc.v_r))
