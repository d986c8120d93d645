"""What the lab draws to explain a run (issue "The lab as a what-if instrument"): the deployed
policy on the edited scene, the side it passes each obstacle on, and the parts of its input
on the replayed robot. Pure drawing, like ``scene``: a scene API plus immutable data.

  /whatif/trajectory, /whatif/end   the what-if run and its end (green success, red not)
  /sides/<i>                        an arc round obstacle i on the side it is passed, arrow along travel
  /replay/arrows/u_bar|u_field|u_total   the input's parts at the replayed step
"""
from __future__ import annotations

import math

import numpy as np

from ..config import Scenario
from .scene import COLORS, Z_LINE, downsample, drawable, polyline_segments

__all__ = ["draw_whatif", "draw_sides", "input_arrows", "draw_input_arrows"]



def draw_whatif(scene, q: np.ndarray | None, success: bool | None = None):
    """The deployed policy's trajectory on the edited scene (n, 2), with its end marked green
    (success) or red; None removes it."""
    if q is None or len(q) < 2:
        scene.remove_by_name("/whatif")
        return None
    q = downsample(drawable(np.asarray(q)[:, :2]), 400)
    if len(q) < 2:
        scene.remove_by_name("/whatif")
        return None
    h = scene.add_line_segments("/whatif/trajectory", polyline_segments(q, Z_LINE + 0.14), COLORS["whatif"],
                                thickness=4.0, thickness_units="screen")
    if success is not None:
        scene.add_icosphere("/whatif/end", radius=0.35, color=COLORS["success" if success else "failure"],
                            position=(float(q[-1, 0]), float(q[-1, 1]), 0.35), cast_shadow=False)
    else:
        scene.remove_by_name("/whatif/end")
    return h


def draw_sides(scene, sc: Scenario, signs) -> None:
    """The chosen passing side per obstacle (D1): an arc on the side the robot goes round,
    just outside the safety ring, with an arrow head in the direction of travel. ``signs``:
    +1 pass on the left of the path direction (the obstacle to the robot's right), -1 right."""
    scene.remove_by_name("/sides")
    if signs is None:
        return
    r = sc.robot.radius
    for i, (o, s) in enumerate(zip(sc.obstacles, signs)):
        if s == 0:                       # (not passed: the run never came within r_d of it)
            continue
        sp = np.atleast_1d(sc.path.closest(np.array([[o.x, o.y]]))[0])
        _, head, _ = sc.path.sample(sp)
        th = float(np.atleast_1d(head)[0])
        # the side the robot passes: left of the path direction for s > 0
        mid = th + (math.pi / 2 if s > 0 else -math.pi / 2)
        R = r + o.radius + 0.6
        a = np.linspace(mid - 0.6, mid + 0.6, 24)
        # the arrow points along the path direction (the way the robot goes round)
        pts = np.stack([o.x + R * np.cos(a), o.y + R * np.sin(a)], -1)
        if np.dot(pts[-1] - pts[0], (math.cos(th), math.sin(th))) < 0:
            pts = pts[::-1]
        d = pts[-1] - pts[-2]
        d = d / max(np.linalg.norm(d), 1e-9)
        n = np.array([-d[1], d[0]])
        tip = pts[-1]
        head = np.array([[tip, tip - 0.5 * d + 0.3 * n], [tip, tip - 0.5 * d - 0.3 * n]])
        segs = np.concatenate([polyline_segments(pts, Z_LINE + 0.16),
                               np.concatenate([head, np.full((2, 2, 1), Z_LINE + 0.16)], -1)])
        scene.add_line_segments(f"/sides/{i}", segs, COLORS["side"], thickness=3.0, thickness_units="screen")


ARROW_MAX_M = 8.0       # the longest replay arrow [m] (13 m/s^2 at the default scale)


def input_arrows(pose, parts, k: int, radius: float, scale: float = 0.6):
    """Segments of the three replay arrows at step k: (u_bar, field, u) each drawn from the
    robot's centre in its frame, forward = a_v, sideways (left) = a_omega * r, times ``scale``
    [m per m/s^2]. Returns {name: (2, 2, 3) segments (shaft, none) or None}."""
    x, y, th = (float(v) for v in pose[:3])
    c, s = math.cos(th), math.sin(th)
    out = {}
    for name, u in zip(("u_bar", "u_field", "u_total"), parts):
        k1 = min(max(int(k), 0), len(u) - 1)
        a_v, a_w = float(u[k1, 0]), float(u[k1, 1])
        fx, fy = scale * a_v, scale * a_w * radius
        if not (math.isfinite(fx) and math.isfinite(fy)) or math.hypot(fx, fy) < 1e-3:
            out[name] = None
            continue
        if math.hypot(fx, fy) > ARROW_MAX_M:       # (a diverged policy's 1e279: its direction, capped)
            f = ARROW_MAX_M / math.hypot(fx, fy)
            fx, fy = fx * f, fy * f
        dx, dy = c * fx - s * fy, s * fx + c * fy
        z = 0.45
        tip = np.array([x + dx, y + dy, z])
        base = np.array([x, y, z])
        L = math.hypot(dx, dy)
        ux, uy = dx / L, dy / L
        hl = min(0.4, 0.4 * L)
        left = tip - hl * np.array([ux, uy, 0.0]) + 0.5 * hl * np.array([-uy, ux, 0.0])
        right = tip - hl * np.array([ux, uy, 0.0]) - 0.5 * hl * np.array([-uy, ux, 0.0])
        out[name] = np.array([[base, tip], [tip, left], [tip, right]])
    return out


def draw_input_arrows(scene, pose, parts, k: int, radius: float) -> None:
    """The replay arrows (``input_arrows``) at step k; parts None removes them."""
    if parts is None or pose is None:
        scene.remove_by_name("/replay/arrows")
        return
    for name, seg in input_arrows(pose, parts, k, radius).items():
        if seg is None:
            scene.remove_by_name(f"/replay/arrows/{name}")
        else:
            scene.add_line_segments(f"/replay/arrows/{name}", seg, COLORS[name],
                                    thickness=4.0 if name == "u_total" else 3.0, thickness_units="screen")

