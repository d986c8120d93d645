"""Editing the scenario, the learner parameters and the run options (part of ``Session``).

Every scene edit goes through ``_edit``: refused while a run is training or paused, validated
as a YAML file would be, then the passes of an earlier run turn stale and the live thread is
told (``LiveMixin._after_edit``): the deployed policy follows the edit (what-if) and, with
"retrain on change", a fresh training starts. Obstacles keep their identity across moves and
radius changes (``_origin``: the trained obstacle each one comes from), which decides the
eta_o the deployed policy uses for it (``deploy.map_obstacles``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import replace
from typing import Callable, Optional

import numpy as np

from ..config import Obstacle, Params, Scenario
from ..errors import LabBusy
from ..methods import METHOD_LABELS
from ..paths import ArcPath, LinePath, SinePath, SplinePath
from ..scenario_io import ScenarioError, preset_names, resolve_scenario
from .state import BUSY, MODES, PACES, Mode, Part, busy_reason, validated

__all__ = ["EditsMixin"]


class EditsMixin:
    """Scenario edits, parameters and run options (state lives in ``Session``)."""

    def _edit(self, fn: Callable[[Scenario], Scenario], what: str = "edit",
              origin: Optional[Callable[[tuple], tuple]] = None, clear_run: bool = False) -> Scenario:
        """Apply fn(scenario) -> scenario if allowed; validates; marks results stale.
        ``origin`` maps the obstacles' origins along (added: None; deleted: dropped).
        ``clear_run``: a new scenario; the shown run goes, in the same locked step as the check
        that no run is busy (a Train from another callback cannot start in between)."""
        with self._lock:
            if self._state in BUSY:
                raise LabBusy(f"{what} refused: {busy_reason(self._state)} — press Stop (or wait for it to end) "
                              "to edit the scenario")
            new = validated(fn(self._scenario))
            if new == self._scenario and origin is None:
                return new                  # nothing changed (a value sent twice: typed, then Enter)
            if clear_run:
                self._run_id += 1                  # (detach the run: its events are ignored)
                self._clear_run()
                self._run_scenario = None
                self._state = "idle"
                self._stale = False
            self._scenario = new
            if origin is not None:
                self._origin = tuple(origin(self._origin))
            if len(self._origin) != len(new.obstacles):       # (belt and braces)
                self._origin = tuple(self._origin[:len(new.obstacles)]) + \
                    (None,) * max(0, len(new.obstacles) - len(self._origin))
            if self._result is not None or self._traj:
                self._stale = True
                self._playing = False
            if self._selected is not None and self._selected >= len(new.obstacles):
                self._selected = None
            self._message = ""
        self._after_edit("scene")
        self.mark(Part.SCENARIO, Part.TRAJ, Part.BUNDLE, Part.GUI, Part.COMPARE)
        self._autosave_scenario(new)
        return new

    def load_scenario(self, sc: Scenario, frame: bool = True) -> None:
        """Replace the scenario: a new experiment. The shown run goes (its passes were drawn on
        the old path and round the old obstacles), and kept results of other scenarios are
        dropped; a policy is deployed on another scene by uploading its weights."""
        new = self._edit(lambda _: sc, "loading a scenario", origin=lambda o: (None,) * len(sc.obstacles),
                         clear_run=True)
        with self._lock:
            self._selected = None
            self._draft = []
            self._kept = {m: k for m, k in self._kept.items() if k.scenario == new}
        self.mark(Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.PLOTS, Part.OBSTACLES, Part.METRICS,
                  Part.WHATIF)
        if frame:
            self.mark(Part.FRAME, Part.DRAFT)

    def load_preset(self, name: str) -> None:
        if name not in preset_names():
            raise ScenarioError(f"unknown preset {name!r} (presets: {', '.join(preset_names())})")
        sc = resolve_scenario(name)
        self.load_scenario(sc)
        with self._lock:
            self._preset = name

    # obstacles ------------------------------------------------------------------
    def add_obstacle(self, x: float, y: float, radius: float | None = None) -> int:
        r = float(self._new_radius if radius is None else radius)
        sc = self._edit(lambda s: replace(s, obstacles=s.obstacles + (Obstacle(float(x), float(y), r),)),
                        "adding an obstacle", origin=lambda o: o + (None,))
        i = len(sc.obstacles) - 1
        self.select_obstacle(i)
        return i

    def _replace_obstacle(self, i: int, what: str, **kw) -> None:
        def fn(s):
            if not 0 <= i < len(s.obstacles):
                raise ScenarioError(f"no obstacle {i + 1} (there are {len(s.obstacles)})")
            obs = list(s.obstacles)
            obs[i] = replace(obs[i], **kw)
            return replace(s, obstacles=tuple(obs))
        self._edit(fn, what)

    def move_obstacle(self, i: int, x: float, y: float) -> None:
        self._replace_obstacle(i, "moving an obstacle", x=float(x), y=float(y))

    def set_obstacle_radius(self, i: int, radius: float) -> None:
        self._replace_obstacle(i, "changing an obstacle's radius", radius=float(radius))

    def delete_obstacle(self, i: int | None = None) -> None:
        i = self._selected if i is None else i
        if i is None:
            raise ScenarioError("no obstacle selected: click one in the scene first")

        def fn(s):
            if not 0 <= i < len(s.obstacles):
                raise ScenarioError(f"no obstacle {i + 1} (there are {len(s.obstacles)})")
            return replace(s, obstacles=s.obstacles[:i] + s.obstacles[i + 1:])
        self._edit(fn, "deleting an obstacle", origin=lambda o: o[:i] + o[i + 1:])
        with self._lock:
            self._selected = None
        self.mark(Part.OBSTACLES, Part.GUI)

    def delete_all_obstacles(self) -> None:
        self._edit(lambda s: replace(s, obstacles=()), "deleting the obstacles", origin=lambda o: ())
        with self._lock:
            self._selected = None
        self.mark(Part.OBSTACLES, Part.GUI)

    def select_obstacle(self, i: Optional[int]) -> None:
        with self._lock:
            if i is not None and not 0 <= i < len(self._scenario.obstacles):
                i = None
            self._selected = i
        self.mark(Part.OBSTACLES, Part.GUI)

    def set_new_obstacle_radius(self, r: float) -> None:
        r = float(r)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"new obstacle r_o: must be a finite number > 0, got {r:g}")
        self._new_radius = r

    # robot, speed, path ------------------------------------------------------------
    def set_robot(self, **kw) -> None:
        """Change the robot (x, y, theta [rad], radius [m], v, omega)."""
        self._edit(lambda s: replace(s, robot=replace(s.robot, **{k: float(v) for k, v in kw.items()})),
                   "changing the robot")

    def robot_to_path_start(self) -> None:
        """Place the robot 1 m to the right of the path's start, along its heading
        (as in the presets)."""
        def fn(s):
            p, h, _ = s.path.sample(np.array([0.0]))
            th = float(h[0])
            x, y = p[0]
            return replace(s, robot=replace(s.robot, x=float(x + math.sin(th)), y=float(y - math.cos(th)),
                                            theta=th, v=0.0, omega=0.0))
        self._edit(fn, "moving the robot")

    def set_v_r(self, v_r: float) -> None:
        self._edit(lambda s: replace(s, v_r=float(v_r)), "changing v_r")

    def set_path(self, path, move_robot: bool = True) -> None:
        self._edit(lambda s: replace(s, path=path), "changing the path")
        if move_robot:
            self.robot_to_path_start()
        self.mark(Part.FRAME)

    def set_path_type(self, kind: str) -> None:
        """Switch the path type, keeping its start and heading."""
        cur = self._scenario.path
        start = tuple(getattr(cur, "start", None) or cur.polyline(2)[0])
        heading = float(getattr(cur, "heading_deg", 0.0))
        if kind == "line":
            path = LinePath(start=start, heading_deg=heading, length_m=50.0)
        elif kind == "arc":
            path = ArcPath(start=start, heading_deg=heading, radius=15.0, angle_deg=180.0)
        elif kind == "sine":
            path = SinePath(start=start, heading_deg=heading, length_m=60.0, amplitude=3.0, wavelength=40.0)
        elif kind == "spline":
            path = cur if isinstance(cur, SplinePath) else SplinePath(
                tuple(tuple(map(float, p)) for p in cur.polyline(5)))
        else:
            raise ScenarioError(f"unknown path type {kind!r} (line, arc, sine, spline)")
        if path == cur:
            return
        self.set_path(path)

    def set_path_params(self, **kw) -> None:
        """Change parameters of the current path (fields of its dataclass)."""
        cur = self._scenario.path
        names = {f.name for f in dataclasses.fields(cur)}
        bad = sorted(set(kw) - names)
        if bad:
            raise ScenarioError(f"a {cur.type} path has no parameter {bad[0]!r} (has: {', '.join(sorted(names))})")
        if "start" in kw:
            kw["start"] = tuple(float(v) for v in kw["start"])
        self.set_path(replace(cur, **kw), move_robot="start" in kw or "heading_deg" in kw)

    # draw-path mode ------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        try:
            mode = Mode(mode)
        except ValueError:
            raise ValueError(f"mode must be one of {tuple(str(m) for m in MODES)}") from None
        with self._lock:
            self._mode = mode
            if mode != Mode.DRAW:
                self._draft = []
        self.mark(Part.DRAFT, Part.GUI)

    def draw_add(self, x: float, y: float) -> None:
        with self._lock:
            if self._state in BUSY:
                raise LabBusy(f"drawing a path refused: {busy_reason(self._state)} — press Stop first")
            if self._draft and math.hypot(x - self._draft[-1][0], y - self._draft[-1][1]) < 0.2:
                return
            self._draft.append((float(x), float(y)))
        self.mark(Part.DRAFT, Part.GUI)

    def draw_undo(self) -> None:
        with self._lock:
            if self._draft:
                self._draft.pop()
        self.mark(Part.DRAFT, Part.GUI)

    def draw_clear(self) -> None:
        with self._lock:
            self._draft = []
        self.mark(Part.DRAFT, Part.GUI)

    def draw_finish(self) -> None:
        with self._lock:
            wp = tuple(self._draft)
        if len(wp) < 2:
            raise ScenarioError("a drawn path needs at least 2 waypoints: click the ground to add them")
        self.set_path(SplinePath(wp))
        with self._lock:
            self._draft = []
            self._mode = Mode.ORBIT
        self.mark(Part.DRAFT, Part.GUI)

    # parameters -------------------------------------------------------------------
    def set_params(self, **changes) -> None:
        """Learner parameters (config.Params fields). Allowed while training:
        they apply to the next run."""
        with self._lock:
            new = validated(self._scenario.with_params(**changes))
            if new == self._scenario:
                return
            self._scenario = new
            busy = self._state in BUSY
            if busy:
                self._message = "Parameter change saved: it applies to the next run (the running one keeps its values)."
                self._message_level = "info"
            elif self._result is not None or self._traj:
                self._stale = True
        # r_d and the detection sector are drawn
        self.mark(Part.SCENARIO, Part.TRAJ, Part.GUI, Part.COMPARE)
        self._autosave_scenario(new)
        if not busy:
            self._after_edit("params")

    def reset_params(self) -> None:
        """The paper's values (Section 4.1.1), keeping the seed."""
        self.set_params(**{f.name: getattr(Params(), f.name) for f in dataclasses.fields(Params)
                           if f.name != "seed"})
        with self._lock:
            self.method = "pdhp"
            self.n_seeds = 1
        self.mark(Part.GUI, Part.SYNC)

    def set_run_options(self, method: str | None = None, n_seeds: int | None = None,
                        seed: int | None = None) -> None:
        with self._lock:
            before = (self.method, self.n_seeds)
            if method is not None:
                if method not in METHOD_LABELS:
                    raise ValueError(f"method must be one of {', '.join(METHOD_LABELS)}, got {method!r}")
                self.method = method
            if n_seeds is not None:
                if not 1 <= int(n_seeds) <= 100:
                    raise ValueError("number of seeds must be 1..100")
                self.n_seeds = int(n_seeds)
            changed = (self.method, self.n_seeds) != before and self._state not in BUSY
        if seed is not None:
            self.set_params(seed=int(seed))
        self.mark(Part.GUI, Part.SYNC)
        if changed:
            self._after_edit("params")

    def set_pace(self, pace: str) -> None:
        if pace not in PACES:
            raise ValueError(f"pace must be one of {list(PACES)}")
        self._pace = pace
        self.mark(Part.GUI)

    def set_keep(self, n: int) -> None:
        self.keep = max(1, int(n))
        self.mark(Part.TRAJ)
