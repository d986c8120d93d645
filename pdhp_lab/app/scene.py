"""Drawing the scenario and the learning run into a viser scene.

Pure drawing: every function takes a scene API (``server.scene``, or the
scene of a throw-away server used for the offline snapshot) plus immutable
data, and adds or replaces nodes named like paths:

  /grid                       ground grid, z = 0
  /path/line, /path/start, /path/end
  /obstacles/<i>              transform controls (the drag gizmo, XY only)
  /obstacles/<i>/body         solid cylinder of radius r_o
  /obstacles/<i>/safety       ring r + r_o (collision boundary)
  /obstacles/<i>/influence    dashed ring r_d (expanded field, Fig. 9)
  /robot                      start pose; /robot/body, /robot/heading, /robot/sector
  /train/trajectories         last N passes, coloured early -> late, older fading (Fig. 5)
  /train/nominal              nominal trajectory e-bar of phase 2
  /train/bundle               final trajectories of all seeds (Fig. 8 in the scene)
  /train/mpc                  the closed-loop trajectory of an MPC run (live, then final)
  /compare/<method>           kept results overlaid for comparison (stale: dashed, pale)
  /replay/robot               the deployed policy (35) replayed
  /draft/...                  draw-path preview and waypoints

Units are metres; the ground is z = 0 and +z is up. No learning code here.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..config import Scenario
from ..methods import METHOD_LABELS

__all__ = ["COLORS", "draw_static", "draw_obstacles", "draw_robot", "draw_path",
           "trajectory_segments", "draw_trajectories", "draw_nominal", "draw_bundle",
           "draw_replay_robot", "draw_draft", "camera_pose", "iteration_color",
           "legend_html", "polyline_segments", "downsample", "simplify", "METHOD_COLORS",
           "draw_mpc_run", "draw_compare", "stale_color"]

# Colours (RGB 0-255): readable on the light default background.
COLORS = {
    "path": (40, 40, 48),
    "start": (30, 160, 70),
    "end": (200, 40, 40),
    "obstacle": (40, 100, 200),        # filled blue, as in Fig. 9
    "obstacle_selected": (80, 150, 255),
    "safety": (220, 60, 50),           # r + r_o: collision boundary
    "influence": (110, 170, 230),      # r_d: light blue dashed, as in Fig. 9
    "robot": (245, 150, 30),
    "heading": (30, 30, 30),
    "sector": (245, 170, 60),
    "nominal": (200, 0, 160),
    "success": (20, 150, 60),
    "failure": (210, 40, 40),
    "draft": (150, 60, 200),
    "stale": (170, 170, 170),
    "replay": (230, 90, 20),
    "whatif": (0, 150, 200),           # the deployed policy on the edited scene
    "side": (90, 90, 100),             # passing-side marks
    "u_bar": (40, 90, 220),            # replay arrows: actor-1's input u_bar
    "u_field": (235, 120, 0),          #   the field term eta phi
    "u_total": (25, 25, 25),           #   the applied input u
}
# one colour per method for the comparison overlay (Okabe-Ito, colour-blind safe)
METHOD_COLORS = {
    "pdhp": (0, 158, 115),        # bluish green
    "cs-rl": (0, 114, 178),       # blue
    "mpc-lc": (120, 60, 200),     # violet (the nominal e-bar is magenta)
    "mpc-dc": (180, 115, 0),      # ochre
}

# early -> late iteration colour ramp (viridis, clipped before the pale yellow end)
_RAMP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [190, 200, 40]], float)
_FADE_TO = np.array([235, 235, 240], float)
Z_LINE = 0.03   # lines drawn just above the ground [m]
CAMERA_FOV_DEG = 50.0   # vertical field of view of the lab camera [deg]


def iteration_color(frac: float) -> np.ndarray:
    """Colour (3,) float 0-255 for a position 0 (first iteration) .. 1 (last)."""
    frac = float(np.clip(frac, 0.0, 1.0)) * (len(_RAMP) - 1)
    i = min(int(frac), len(_RAMP) - 2)
    t = frac - i
    return (1 - t) * _RAMP[i] + t * _RAMP[i + 1]


SIMPLIFY_TOL_M = 0.02   # drawn polylines may deviate this much from the data [m] (sub-pixel at
                        # the default framing); every drawn segment costs the browser render time


def simplify(q: np.ndarray, tol: float = SIMPLIFY_TOL_M) -> np.ndarray:
    """Ramer-Douglas-Peucker: the fewest points of polyline q (n, 2) such that
    every dropped point is within ``tol`` [m] of the kept polyline. Keeps the
    first and last point; non-finite points are kept as they are."""
    q = np.asarray(q, dtype=float)
    n = len(q)
    if n <= 2 or not np.isfinite(q).all():
        return q
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = q[i], q[j]
        d = b - a
        L = math.hypot(d[0], d[1])
        w = q[i + 1:j] - a
        if L > 1e-12:
            dist = np.abs(d[0] * w[:, 1] - d[1] * w[:, 0]) / L      # distance to the chord's line
            t = (w @ d) / (L * L)
            out = (t < 0) | (t > 1)                                 # beyond an end: distance to it
            if out.any():
                dist[out] = np.minimum(np.hypot(*w[out].T), np.hypot(*(q[i + 1:j][out] - b).T))
        else:
            dist = np.hypot(w[:, 0], w[:, 1])
        k = int(np.argmax(dist))
        if dist[k] > tol:
            m = i + 1 + k
            keep[m] = True
            stack.append((i, m))
            stack.append((m, j))
    return q[keep]


def downsample(q: np.ndarray, max_points: int = 300, tol: float = SIMPLIFY_TOL_M) -> np.ndarray:
    """A polyline (n, 2) for drawing: every k-th point (keeping the last) down to
    ``max_points``, then ``simplify`` to ``tol`` [m] (0: no simplification)."""
    q = np.asarray(q, dtype=float)
    if len(q) > max_points:
        q = q[np.linspace(0, len(q) - 1, max_points).round().astype(int)]
    return simplify(q, tol) if tol > 0 else q


DRAW_BOUND_M = 1e4      # points beyond this [m] (or non-finite) are not drawn


def drawable(q: np.ndarray, bound: float = DRAW_BOUND_M) -> np.ndarray:
    """The leading rows of q (n, 2) that are finite and within +-bound [m]: a diverged
    pass is drawn up to where it leaves any scene, never with inf or NaN vertices.
    (The lab applies it once to every training pass it keeps; deployed rollouts are
    finite already: ``evaluate.simulate`` freezes a robot that diverges.)"""
    q = np.asarray(q, dtype=float)
    with np.errstate(invalid="ignore"):
        bad = ~np.all(np.isfinite(q) & (np.abs(q) <= bound), axis=-1)
    return q[:int(np.argmax(bad))] if bad.any() else q


FLOAT32_SAFE_M = 1e20    # the page draws in float32: beyond this (a diverged policy's 1e279) is inf there


def polyline_segments(q: np.ndarray, z: float = Z_LINE) -> np.ndarray:
    """(n, 2) polyline -> (n-1, 2, 3) segments at height z, up to its first point that is not finite
    or would overflow float32 (three.js then fails on the bounding sphere of the whole drawing)."""
    q = drawable(q, FLOAT32_SAFE_M)
    if len(q) < 2:
        return np.zeros((0, 2, 3))
    p3 = np.column_stack([q[:, :2], np.full(len(q), z)])
    return np.stack([p3[:-1], p3[1:]], axis=1)


def _circle(cx: float, cy: float, r: float, n: int = 96, z: float = Z_LINE,
            dashed: bool = False) -> np.ndarray:
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    pts = np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])
    seg = polyline_segments(pts, z)
    return seg[::2] if dashed else seg


def grid_geometry(sc: Scenario) -> tuple[float, float, float, float]:
    """(width, height, centre x, centre y) [m] of the ground grid of ``sc``."""
    (x0, y0), (x1, y1) = scenario_bounds(sc)
    # on a 5 m raster, so that moving an obstacle a little does not resize the grid
    cx, cy = 5.0 * round((x0 + x1) / 10), 5.0 * round((y0 + y1) / 10)
    w = max(20.0, math.ceil((2 * max(x1 - cx, cx - x0) + 20) / 10) * 10)
    h = max(20.0, math.ceil((2 * max(y1 - cy, cy - y0) + 20) / 10) * 10)
    return w, h, float(cx), float(cy)


def draw_static(scene, sc: Scenario) -> None:
    """Grid sized to the scenario."""
    w, h, cx, cy = grid_geometry(sc)
    scene.add_grid("/grid", width=w, height=h, plane="xy", cell_size=1.0, section_size=5.0,
                   cell_color=(225, 225, 230), section_color=(185, 185, 195),
                   position=(cx, cy, 0.0), shadow_opacity=0.0)


def draw_path(scene, sc: Scenario) -> None:
    pts = sc.path.polyline(max(50, min(800, int(sc.path.length * 4))))
    scene.add_line_segments("/path/line", polyline_segments(simplify(pts, 0.01)), COLORS["path"],
                            thickness=3.0, thickness_units="screen")
    for name, p, col in (("start", pts[0], COLORS["start"]), ("end", pts[-1], COLORS["end"])):
        scene.add_cylinder(f"/path/{name}", radius=0.35, height=0.06, color=col,
                           position=(float(p[0]), float(p[1]), 0.03), cast_shadow=False,
                           receive_shadow=False)
        scene.add_label(f"/path/{name}/label", name, position=(0.0, 0.0, 0.6),
                        anchor="bottom-center", font_screen_scale=0.8)


def gizmo_scale(r_o: float) -> float:
    """Length of the drag gizmo's arrows [m]: they reach well outside the body."""
    return 2.0 * r_o + 2.5


def draw_obstacles(scene, sc: Scenario, selected: int | None, locked: bool,
                   on_click=None, on_drag=None) -> list:
    """Obstacles with their rings, each under a drag gizmo limited to XY.
    Returns the gizmo handles (index = obstacle index)."""
    scene.remove_by_name("/obstacles")
    r = sc.robot.radius
    handles = []
    for i, o in enumerate(sc.obstacles):
        sel = (i == selected) and not locked
        g = scene.add_transform_controls(
            f"/obstacles/{i}", scale=gizmo_scale(o.radius),
            active_axes=(True, True, False), disable_rotations=True,
            disable_axes=not sel, disable_sliders=not sel,
            translation_limits=((-1000.0, 1000.0), (-1000.0, 1000.0), (0.0, 0.0)),
            depth_test=False, position=(o.x, o.y, 0.0))
        body = scene.add_cylinder(
            f"/obstacles/{i}/body", radius=o.radius, height=1.0,
            color=COLORS["obstacle_selected"] if i == selected else COLORS["obstacle"],
            position=(0.0, 0.0, 0.5), cast_shadow=False)
        scene.add_line_segments(f"/obstacles/{i}/safety", _circle(0, 0, r + o.radius),
                                COLORS["safety"], thickness=2.0, thickness_units="screen")
        scene.add_line_segments(f"/obstacles/{i}/influence",
                                _circle(0, 0, sc.params.r_d, n=72, dashed=True),
                                COLORS["influence"], thickness=2.0, thickness_units="screen")
        # (on the ground below the influence ring r_d, outside what the robot drives round: above
        # the body, seen from the top, it hid the body, the safety ring and the detour; just
        # below the safety ring it sat on a detour that passes below)
        scene.add_label(f"/obstacles/{i}/label", f"obstacle {i + 1}",
                        position=(0.0, -max(r + o.radius, sc.params.r_d) - 0.1, 0.0), anchor="top-center",
                        font_screen_scale=0.7)
        if on_click is not None:
            body.on_click(lambda ev, i=i: on_click(i, ev))
        if on_drag is not None:
            g.on_update(lambda ev, i=i: on_drag(i, ev))
        handles.append(g)
    return handles


def _robot_parts(scene, prefix: str, radius: float, color, sector_r: float | None,
                 half_angle_deg: float, opacity: float | None = 0.9) -> None:
    scene.add_cylinder(f"{prefix}/body", radius=radius, height=0.4, color=color,
                       opacity=opacity, position=(0.0, 0.0, 0.2), cast_shadow=False)
    # heading marker: a shaft and an arrow head pointing along the robot's x axis
    L = radius * 1.5
    z = 0.45
    hd = np.array([[[0, 0, z], [L, 0, z]],
                   [[L, 0, z], [L - 0.35 * radius, 0.25 * radius, z]],
                   [[L, 0, z], [L - 0.35 * radius, -0.25 * radius, z]]])
    scene.add_line_segments(f"{prefix}/heading", hd, COLORS["heading"], thickness=3.0,
                            thickness_units="screen")
    if sector_r is not None:
        h = math.radians(half_angle_deg)
        a = np.linspace(-h, h, 49)
        arc = np.column_stack([sector_r * np.cos(a), sector_r * np.sin(a)])
        pts = np.vstack([[0.0, 0.0], arc, [0.0, 0.0]])
        scene.add_line_segments(f"{prefix}/sector", polyline_segments(pts, 0.02), COLORS["sector"],
                                thickness=1.5, thickness_units="screen")


def _wxyz_z(theta: float) -> tuple[float, float, float, float]:
    return (math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))


def draw_robot(scene, sc: Scenario) -> None:
    rb = sc.robot
    scene.add_frame("/robot", show_axes=False, position=(rb.x, rb.y, 0.0), wxyz=_wxyz_z(rb.theta))
    _robot_parts(scene, "/robot", rb.radius, COLORS["robot"], sc.params.r_d,
                 sc.params.detect_half_angle_deg)


def draw_replay_robot(scene, sc: Scenario, pose: Sequence[float] | None):
    """The replayed robot at pose (x, y, theta); None removes it."""
    if pose is None:
        scene.remove_by_name("/replay")
        return None
    x, y, th = (float(v) for v in pose[:3])
    f = scene.add_frame("/replay/robot", show_axes=False, position=(x, y, 0.0), wxyz=_wxyz_z(th))
    _robot_parts(scene, "/replay/robot", sc.robot.radius, COLORS["replay"], sc.params.r_d,
                 sc.params.detect_half_angle_deg, opacity=0.95)
    return f


def set_pose(handle, pose) -> None:
    x, y, th = (float(v) for v in pose[:3])
    handle.position = (x, y, 0.0)
    handle.wxyz = _wxyz_z(th)


def trajectory_segments(history: Sequence[tuple[int, np.ndarray]], total: int, keep: int,
                        stale: bool = False):
    """Segments and per-vertex colours of the last ``keep`` passes.

    history: (global iteration index 0.., positions (n, 2)); colour by
    index / total (early -> late); older passes fade toward the background."""
    hist = list(history)[-keep:]
    if not hist:
        return None, None
    segs, cols = [], []
    n = len(hist)
    for age_rank, (it, q) in enumerate(hist):
        if len(q) < 2:          # a pass that diverged at once: nothing to draw
            continue
        s = polyline_segments(q, Z_LINE + 0.001 * age_rank)
        if stale:
            c = np.array(COLORS["stale"], float)
        else:
            base = iteration_color(it / max(1, total - 1))
            age = (n - 1 - age_rank) / max(1, keep)      # 0 = newest
            fade = 0.8 * age
            c = (1 - fade) * base + fade * _FADE_TO
        segs.append(s)
        cols.append(np.broadcast_to(c, s.shape).copy())
    if not segs:
        return None, None
    return np.concatenate(segs), np.concatenate(cols).astype(np.uint8)


def draw_trajectories(scene, history, total: int, keep: int, stale: bool = False):
    segs, cols = trajectory_segments(history, total, keep, stale)
    if segs is None:
        scene.remove_by_name("/train/trajectories")
        return None
    return scene.add_line_segments("/train/trajectories", segs, cols, thickness=2.5,
                                   thickness_units="screen")


def draw_nominal(scene, q_nominal: np.ndarray | None):
    if q_nominal is None:
        scene.remove_by_name("/train/nominal")
        return None
    seg = polyline_segments(downsample(q_nominal, 400), Z_LINE + 0.05)
    if not len(seg):            # (the lab keeps only the drawable part of e_bar: maybe one point)
        scene.remove_by_name("/train/nominal")
        return None
    return scene.add_line_segments("/train/nominal", seg[::2], COLORS["nominal"], thickness=1.5,
                                   thickness_units="screen")


def draw_bundle(scene, qs: np.ndarray | None, success: Sequence[bool] | None):
    """Final trajectories of all seeds: qs (K+1, N, 2); green = success, red = failure."""
    if qs is None or qs.shape[1] < 2:
        scene.remove_by_name("/train/bundle")
        return None
    segs, cols = [], []
    for j in range(qs.shape[1]):
        s = polyline_segments(downsample(qs[:, j], 200), Z_LINE + 0.08)
        ok = True if success is None else bool(success[j])
        segs.append(s)
        cols.append(np.broadcast_to(np.array(COLORS["success" if ok else "failure"]), s.shape))
    return scene.add_line_segments("/train/bundle", np.concatenate(segs),
                                   np.concatenate(cols).astype(np.uint8), thickness=1.2,
                                   thickness_units="screen")


def stale_color(col) -> tuple[int, int, int]:
    """A method's colour washed out toward grey (a result of another scenario)."""
    c = 0.4 * np.asarray(col, float) + 0.6 * np.asarray(COLORS["stale"], float)
    return tuple(int(v) for v in c)


def draw_mpc_run(scene, q: np.ndarray | None, method: str, stale: bool = False):
    """The trajectory of an MPC run so far (n, 2); None removes it."""
    if q is None or len(q) < 2:
        scene.remove_by_name("/train/mpc")
        return None
    col = METHOD_COLORS.get(method, COLORS["path"])
    return scene.add_line_segments("/train/mpc", polyline_segments(q, Z_LINE + 0.02),
                                   COLORS["stale"] if stale else col, thickness=3.0,
                                   thickness_units="screen")


def draw_compare(scene, kept: Sequence[tuple[object, bool]]) -> None:
    """Kept results (objects with .method and .q (n, 2)), each with its stale flag:
    solid in the method's colour, or dashed and pale when stale."""
    shown = set()
    for k, stale in kept:
        col = METHOD_COLORS.get(k.method, COLORS["path"])
        seg = polyline_segments(np.asarray(k.q), Z_LINE + 0.06)
        if stale:
            seg, col = seg[::2], stale_color(col)
        name = f"/compare/{k.method}"
        scene.add_line_segments(name, seg, col, thickness=2.5 if stale else 3.5,
                                thickness_units="screen")
        shown.add(k.method)
    for m in METHOD_COLORS:
        if m not in shown:
            scene.remove_by_name(f"/compare/{m}")


def draw_draft(scene, waypoints: Sequence[tuple[float, float]], preview: np.ndarray | None) -> None:
    scene.remove_by_name("/draft")
    for k, (x, y) in enumerate(waypoints):
        scene.add_icosphere(f"/draft/wp/{k}", radius=0.3, color=COLORS["draft"],
                            position=(float(x), float(y), 0.3), cast_shadow=False)
    if preview is not None and len(preview) >= 2:
        scene.add_line_segments("/draft/preview", polyline_segments(preview, Z_LINE + 0.1),
                                COLORS["draft"], thickness=3.0, thickness_units="screen")


def scenario_bounds(sc: Scenario):
    pts = [sc.path.polyline(200), np.array([[sc.robot.x, sc.robot.y]])]
    for o in sc.obstacles:
        pts.append(np.array([[o.x - o.radius, o.y - o.radius], [o.x + o.radius, o.y + o.radius]]))
    P = np.vstack(pts)
    return P.min(axis=0), P.max(axis=0)


def camera_pose(sc: Scenario, aspect: float = 16 / 9, fov_deg: float = 50.0):
    """(position, look_at) framing the whole scenario from the south, tilted ~55 deg."""
    lo, hi = scenario_bounds(sc)
    lo = lo - 3.0
    hi = hi + 3.0
    c = (lo + hi) / 2
    wx, wy = hi - lo
    t = math.tan(math.radians(fov_deg) / 2)
    tilt = math.radians(62.0)        # elevation of the view direction
    # distance d to the centre so that the near edge, wy/2 closer to the camera (depth
    # d - wy/2 cos(tilt)), fits: its height wy/2 sin(tilt) within the vertical field of view,
    # and its width wx within the horizontal one
    near = wy / 2 * math.cos(tilt)
    d = max(wx / 2 / (t * aspect) + near, wy / 2 * math.sin(tilt) / t + near, 8.0) * 1.05
    look = np.array([c[0], c[1], 0.0])
    pos = look + d * np.array([0.0, -math.cos(tilt), math.sin(tilt)])
    return pos, look


def legend_html() -> str:
    def sw(col, kind="line"):
        r, g, b = col
        if kind == "disc":
            return (f'<span style="display:inline-block;width:12px;height:12px;border-radius:6px;'
                    f'background:rgb({r},{g},{b});margin-right:6px;vertical-align:middle"></span>')
        style = "dashed" if kind == "dashed" else "solid"
        return (f'<span style="display:inline-block;width:18px;border-top:3px {style} rgb({r},{g},{b});'
                f'margin-right:6px;vertical-align:middle"></span>')

    ramp = "".join(f'<span style="display:inline-block;width:6px;height:4px;background:rgb'
                   f'{tuple(int(v) for v in iteration_color(k / 5))}"></span>' for k in range(6))
    rows = [
        (sw(COLORS["path"]), "reference path"),
        (sw(COLORS["start"], "disc") + sw(COLORS["end"], "disc"), "start / end"),
        (sw(COLORS["obstacle"], "disc"), "obstacle r<sub>o</sub>"),
        (sw(COLORS["safety"]), "safety ring r + r<sub>o</sub>"),
        (sw(COLORS["influence"], "dashed"), "influence ring r<sub>d</sub>"),
        (sw(COLORS["robot"], "disc"), "robot r, heading, detection sector"),
        (f'<span style="margin-right:6px">{ramp}</span>', "passes, early → late (older fade)"),
        (sw(COLORS["nominal"], "dashed"), "nominal trajectory ē (phase 2)"),
        (sw(COLORS["success"]) + sw(COLORS["failure"]), "final runs of all seeds: success / fail"),
        (sw(COLORS["replay"], "disc"), "replay of the deployed policy"),
    ]
    rows += [
        (sw(COLORS["whatif"]), "deployed on the edited scene (what-if)"),
        (sw(COLORS["side"]), "passing side: an arc on the side the robot goes round the obstacle, its arrow along the travel (left of the path: ↻, right: ↺)"),
        (sw(COLORS["u_bar"]) + sw(COLORS["u_field"]) + sw(COLORS["u_total"]),
         "replay input: ū, field term ηφ, total u (forward a<sub>v</sub>, sideways a<sub>ω</sub>·r)"),
    ]
    rows += [(sw(METHOD_COLORS[m]), f"kept result: {METHOD_LABELS[m]}") for m in METHOD_COLORS]
    rows.append((sw(stale_color(METHOD_COLORS["pdhp"]), "dashed"), "kept result, stale (scenario changed)"))
    body = "".join(f'<div style="font-size:0.8em;line-height:1.5">{a}{b}</div>' for a, b in rows)
    # (right padding: the panel's html runs to the folder's right edge, under its scroll bar)
    return f'<div style="padding:2px 0.9em 2px 0.45em">{body}</div>'

