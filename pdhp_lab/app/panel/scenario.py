"""The Scenario tab: presets, the mouse mode, obstacles, the path and the robot."""
from __future__ import annotations

import math

from ...scenario_io import preset_names, scenario_warnings
from ..state import MODES, Mode
from .base import typed_decimals

__all__ = ["ScenarioPanel", "MODE_HINTS"]

MODE_HINTS = {
    Mode.ORBIT: "Drag to orbit. Click an obstacle to select it, then drag its arrows to move it "
                "(after a training, the deployed policy follows the obstacle while you drag).",
    Mode.ADD: "Click the ground to place an obstacle (radius below).",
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
                                           hint="Load a scenario from presets/")
        self.gui_preset.on_update(self._on_preset)
        self.gui_mode = gui.add_dropdown("Mouse", tuple(str(m) for m in MODES), initial_value=str(lab.mode),
                                         hint="What a click on the ground does")
        self.gui_mode.on_update(lambda ev: self._input(ev, lambda: lab.set_mode(self.gui_mode.value)))
        self.gui_hint = gui.add_markdown(MODE_HINTS[Mode(lab.mode)])
        with gui.add_folder("Obstacles"):
            self.gui_new_radius = gui.add_slider("New obstacle r_o [m]", 0.3, 5.0, 0.1, 1.0)
            self.gui_new_radius.on_update(self._on_new_radius)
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
            self.gui_pstart = gui.add_vector2("Start x, y [m]", (0.0, 0.0), step=0.1)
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
            self.gui_rpos = gui.add_vector2("Start x, y [m]", (sc.robot.x, sc.robot.y), step=0.1)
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
                ev, lambda: lab.set_robot(radius=self._in_range(self.gui_rradius, "robot radius r")), revert=True))
            self.gui_vr.on_update(lambda ev: self._input(
                ev, lambda: lab.set_v_r(self.gui_vr.value), revert=True))
            self.gui_rstart.on_click(lambda ev: self._call(ev, lab.robot_to_path_start))
            self._scenario_widgets += [self.gui_rpos, self.gui_rheading, self.gui_rradius,
                                       self.gui_vr, self.gui_rstart]
        typed_decimals(self.gui_new_radius, self.gui_ox, self.gui_oy, self.gui_or, *self._path_fields.values(),
                       self.gui_rpos, self.gui_rheading, self.gui_rradius, self.gui_vr)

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

    def _on_new_radius(self, ev) -> None:
        self._input(ev, lambda: self.lab.set_new_obstacle_radius(self._in_range(self.gui_new_radius, "new obstacle r_o")),
                    revert=True, put_back=lambda: self._set(self.gui_new_radius, "value", float(self.lab.new_radius)))

    def _on_obstacle_field(self, ev, key: str) -> None:
        if self._syncing:
            return
        i = self.lab.selected
        if i is None:
            return
        if key == "r":
            fn = lambda: self.lab.set_obstacle_radius(i, self._in_range(self.gui_or, "r_o"))  # noqa: E731
        else:
            o = self.lab.scenario.obstacles[i]
            x = self.gui_ox.value if key == "x" else o.x
            y = self.gui_oy.value if key == "y" else o.y
            fn = lambda: self.lab.move_obstacle(i, x, y)  # noqa: E731
        self._input(ev, fn, revert=True)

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
        self._set(self.gui_rpos, "value", (round(rb.x, 3), round(rb.y, 3)))
        self._set(self.gui_rheading, "value", round(math.degrees(rb.theta), 2))
        self._set(self.gui_rradius, "value", float(rb.radius))
        self._set(self.gui_vr, "value", float(sc.v_r))
