"""Random scenes by category (the issue "Avoidance that wins"): scenes nobody tuned for.

Every combination of a path (line, arc, sine, spline), an obstacle layout (blocking: 1-4
obstacles offset <= 1.5 m, >= 13 m apart; slalom: 3-4 obstacles alternately 0.5-1.0 m left and
right of the path, 9-12 m apart; inside-curve: 1-3 obstacles 0.5-1.5 m inside the path's
sharpest bends) and a start (on the path, heading along it; or 0.5-1.5 m off it with a heading
error of up to 0.3 rad), robot r 0.5-1.5 m, obstacle radius 0.5-1.3 m, v_r 0.5-2.0 m/s. A line
has no bends, so it has no inside-curve layout: 22 categories.

``category_scenes(n, seed)`` builds them, reproducibly; ``run_scenes`` trains P-DHP on each and
``category_table`` prints the result per category. ``benchmarks/random_scenes.py --categories``
and ``pdhp-lab reproduce`` use them. numpy only.
"""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from .config import Obstacle, Robot, Scenario
from .paths import ArcPath, LinePath, SinePath, SplinePath

__all__ = ["PATHS", "LAYOUTS", "STARTS", "categories", "random_path", "obstacle_layout", "category_scene",
           "category_scenes", "run_scenes", "summary", "by_category", "category_table", "speed_table", "RUN_KEYS",
           "SPEED_BINS"]

PATHS = ("line", "arc", "sine", "spline")
LAYOUTS = ("blocking", "slalom", "inside-curve")
STARTS = ("on", "off")


def categories() -> list[tuple[str, str, str]]:
    """(path, layout, start) of every category (a line has no inside-curve layout)."""
    return [(p, lay, st) for p in PATHS for lay in LAYOUTS for st in STARTS
            if not (p == "line" and lay == "inside-curve")]


def random_path(rng, kind: str):
    if kind == "line":
        return LinePath(length_m=float(rng.uniform(45, 70)))
    if kind == "arc":
        r = float(rng.uniform(15, 30))
        ang = float(rng.uniform(100, 180)) * float(rng.choice([-1.0, 1.0]))
        return ArcPath(radius=r, angle_deg=ang)
    if kind == "sine":
        return SinePath(length_m=float(rng.uniform(50, 70)), amplitude=float(rng.uniform(1.5, 4.0)),
                        wavelength=float(rng.uniform(25, 40)))
    xs = np.linspace(0, float(rng.uniform(50, 70)), 6)
    ys = np.concatenate([[0.0], rng.uniform(-3, 3, 5)])
    return SplinePath(waypoints=tuple((float(x), float(y)) for x, y in zip(xs, ys)))


def _beside(path, s: float, offset: float, radius: float) -> Obstacle:
    """An obstacle ``offset`` metres left of the path (right when negative) at arc length s."""
    p, h, _ = path.sample(np.array([s]))
    return Obstacle(x=float(p[0, 0] - offset * np.sin(h[0])), y=float(p[0, 1] + offset * np.cos(h[0])),
                    radius=radius)


def obstacle_layout(rng, path, layout: str) -> tuple[list[float], list[float]]:
    """Arc lengths s and signed lateral offsets (left > 0) [m] of the layout's obstacles."""
    L = path.length
    lo, hi = 12.0, L - 12.0
    if layout == "blocking":
        n = int(rng.integers(1, 5))
        s = np.sort(rng.uniform(lo, hi, n))
        s = list(s[np.concatenate([[True], np.diff(s) >= 13])])
        return s, [float(rng.uniform(-1.5, 1.5)) for _ in s]
    if layout == "slalom":
        n = int(rng.integers(3, 5))
        gap = float(rng.uniform(9, 12))
        while n > 1 and (n - 1) * gap > hi - lo:
            n -= 1
        s0 = float(rng.uniform(lo, hi - (n - 1) * gap))
        sign = float(rng.choice([-1.0, 1.0]))
        return ([s0 + k * gap for k in range(n)],
                [sign * (-1.0) ** k * float(rng.uniform(0.5, 1.0)) for k in range(n)])
    # inside-curve: the sharpest bends, >= 13 m apart, each obstacle on the bend's inner side
    grid = np.linspace(lo, hi, 400)
    _, _, kappa = path.sample(grid)
    order = np.argsort(-np.abs(kappa))
    n = int(rng.integers(1, 4))
    s, off = [], []
    for i in order:
        if len(s) == n or abs(kappa[i]) < 1e-3:
            break
        if all(abs(grid[i] - t) >= 13 for t in s):
            s.append(float(grid[i]))
            off.append(float(np.sign(kappa[i]) * rng.uniform(0.5, 1.5)))
    return s, off


def category_scene(rng, path_kind: str, layout: str, start: str, name: str) -> Scenario:
    path = random_path(rng, path_kind)
    s, off = obstacle_layout(rng, path, layout)
    obs = tuple(_beside(path, si, oi, float(rng.uniform(0.5, 1.3))) for si, oi in zip(s, off))
    r = float(rng.uniform(0.5, 1.5))
    p0, h0, _ = path.sample(np.array([0.0]))
    x, y, th = float(p0[0, 0]), float(p0[0, 1]), float(h0[0])
    if start == "off":
        d = float(rng.uniform(0.5, 1.5)) * float(rng.choice([-1.0, 1.0]))
        x, y = x - d * np.sin(th), y + d * np.cos(th)
        th += float(rng.uniform(-0.3, 0.3))
    return Scenario(name=name, path=path, obstacles=obs, robot=Robot(radius=r, x=x, y=y, theta=th),
                    v_r=float(rng.uniform(0.5, 2.0)))


def category_scenes(per_category: int, seed: int = 2026):
    """(category, scene) pairs, ``per_category`` of each category, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for cat in categories():
        for k in range(per_category):
            out.append((cat, category_scene(rng, *cat, name=f"{'/'.join(cat)}-{k}")))
    return out


RUN_KEYS = ("seed", "success", "collided", "diverged", "J_e", "min_clearance_m", "final_tracking_error_m")


def run_scenes(scenes, n_seeds: int, variant=None, on_scene: Optional[Callable[[int, dict], None]] = None) -> list[dict]:
    """Train P-DHP with ``n_seeds`` seeds on each (category, scene) pair; one row per scene with
    its category, a summary of the scene and the runs' metrics (``RUN_KEYS``).
    ``on_scene(i, row)`` after each scene (progress, a JSON-lines file)."""
    from .learn import Learner, Variant

    V = Variant() if variant is None else variant
    rows = []
    for i, (cat, sc) in enumerate(scenes):
        L = Learner(sc, "pdhp", seeds=range(n_seeds), variant=V)
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        ms = L.result().metrics
        row = {"scene": i, "category": "/".join(cat), "name": sc.name, "length": round(sc.path.length, 1),
               "v_r": round(sc.v_r, 2), "r": round(sc.robot.radius, 2),
               "obstacles": [[round(o.x, 2), round(o.y, 2), round(o.radius, 2)] for o in sc.obstacles],
               "runs": [{k: m[k] for k in RUN_KEYS} for m in ms]}
        rows.append(row)
        if on_scene is not None:
            on_scene(i, row)
    return rows


def summary(rows: list[dict]) -> dict:
    """Counts of a group of scene rows: scenes, runs (trainings), success, collided, diverged,
    final_error (runs ending >= 0.1 m from the path's end), J_e_median of the successful runs
    (None without one) and min_clearance_median of all."""
    runs = [m for r in rows for m in r["runs"]]
    ok = [m["J_e"] for m in runs if m["success"]]
    return {"scenes": len(rows), "runs": len(runs), "success": len(ok),
            "collided": sum(bool(m["collided"]) for m in runs), "diverged": sum(bool(m["diverged"]) for m in runs),
            "final_error": sum(m["final_tracking_error_m"] >= 0.1 for m in runs),
            "J_e_median": float(np.median(ok)) if ok else None,
            "min_clearance_median": float(np.median([m["min_clearance_m"] for m in runs])) if runs else None}


def by_category(rows: list[dict]) -> dict[str, dict]:
    """``summary`` per category (in ``categories()`` order) of the rows that have one."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["category"], []).append(r)
    return {c: summary(by[c]) for c in ("/".join(k) for k in categories()) if c in by}


def category_table(rows: list[dict]) -> str:
    """A markdown table per category: scenes, trainings, successes, collisions, divergences, runs
    ending >= 0.1 m from the path's end, the median J_e of the successful runs and the median
    minimum clearance of all."""
    lines = ["| category (path / layout / start) | scenes | trainings | success | collided | diverged "
             "| final error ≥ 0.1 m | J_e median (successes) | min clearance median [m] |",
             "|---|---|---|---|---|---|---|---|---|"]

    def line(name, c):
        je = f"{c['J_e_median']:.2f}" if c["J_e_median"] is not None else "—"
        return (f"| {name} | {c['scenes']} | {c['runs']} | {c['success']} ({100 * c['success'] / c['runs']:.1f} %) | "
                f"{c['collided']} | {c['diverged']} | {c['final_error']} | {je} | {c['min_clearance_median']:.2f} |")
    lines += [line(cat, c) for cat, c in by_category(rows).items()]
    lines.append(line("**all**", summary(rows)))
    return "\n".join(lines)


SPEED_BINS = (0.5, 0.8, 1.1, 1.4, 1.7, 2.0)     # [m/s] edges of speed_table's rows (v_r is 0.5-2.0)


def speed_table(rows: list[dict]) -> str:
    """A markdown table of the same runs by the scene's v_r: trainings, successes, collisions and
    runs ending >= 0.1 m from the path's end, per speed band."""
    lines = ["| v_r [m/s] | trainings | success | collided | final error ≥ 0.1 m |", "|---|---|---|---|---|"]
    edges = SPEED_BINS
    for k, (lo, hi) in enumerate(zip(edges, edges[1:])):
        last = k == len(edges) - 2
        runs = [m for r in rows if lo <= r["v_r"] < hi or (last and r["v_r"] == hi) for m in r["runs"]]
        if not runs:
            continue
        ok = sum(m["success"] for m in runs)
        lines.append(f"| {lo:.1f}–{hi:.1f} | {len(runs)} | {ok} ({100 * ok / len(runs):.1f} %) | "
                     f"{sum(m['collided'] for m in runs)} | {sum(m['final_tracking_error_m'] >= 0.1 for m in runs)} |")
    return "\n".join(lines)

