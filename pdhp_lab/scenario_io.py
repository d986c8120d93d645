"""Scenario files: YAML <-> frozen dataclasses, with clear errors.

Only ``yaml.safe_load``'s loader is used (``safe_load``: it, refusing duplicate keys). Every
problem is reported as one ``ScenarioError`` whose message names the file, the field and the problem,
for example ``my.yaml: obstacles[1].radius: must be > 0, got -1``.
"""
from __future__ import annotations

import math
import os
import re
import stat
from dataclasses import MISSING, fields
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import yaml

from .atomic import write_atomic
from .config import Obstacle, Params, Robot, Scenario
from .fields import DELTA_FRACTION, overlapping_pairs
from .paths import PATH_TYPES, closed_path

__all__ = [
    "ScenarioError", "read_bounded", "load_scenario", "loads_scenario", "parse_scenario",
    "scenario_to_dict", "dumps_scenario", "save_scenario", "preset_names",
    "preset_path", "resolve_scenario", "scenario_warnings", "check_scenario", "default_scenario",
    "safe_load", "safe_dump",
    "MAX_FILE_BYTES",
]

MAX_FILE_BYTES = 1_000_000   # a scenario is a few hundred bytes; refuse anything huge
MAX_ABS = 1e6                # no coordinate, gain or rate beyond this is meaningful
MAX_WAYPOINTS = 2000


class ScenarioError(ValueError):
    """A scenario file or dictionary that cannot be used, with a readable message."""


# (lower, upper, lower_inclusive) per field; None = unbounded
_BOUNDS: dict[str, tuple[float | None, float | None, bool]] = {
    "dh": (0.0, 1.0, False), "v_r": (0.0, 20.0, False),
    "radius": (0.0, 1e3, False), "length_m": (0.0, 1e5, False),
    "wavelength": (0.0, 1e5, False),
    "gamma": (0.0, 1.0, False), "mu": (0.0, None, True), "mu_c": (0.0, None, True),
    "alpha_a": (0.0, 10.0, True), "alpha_c": (0.0, 10.0, True),
    "beta_a": (0.0, 10.0, True), "beta_c": (0.0, 10.0, True),
    "kappa_o": (0.0, None, False), "kappa_bar_o": (0.0, None, False),
    "delta_o": (0.0, None, False), "delta_bar_o": (0.0, None, False),
    "r_d": (0.0, 1e3, False), "detect_half_angle_deg": (0.0, 180.0, False),
    "max_iter_phase1": (0.0, 100000, True), "max_iter_phase2": (0.0, 100000, True),
    "eps1": (0.0, None, True), "eps2": (0.0, None, True), "init_scale": (0.0, 100.0, True),
    "seed": (0, 2**32 - 1, True),
}
_DIAG_LEN = {"Q1": 5, "Q2": 5, "R1": 2, "R2": 2}
_POSITIVE_DIAG = {"Q1", "R1", "R2"}   # Q2 may have zero entries, R must stay invertible


def _where(src: str | None, path: str) -> str:
    return f"{src}: {path}" if src else path


# PyYAML (YAML 1.1) reads "1e-3" or "5E+2" as text: its float form needs a dot
# and a signed exponent. Accept the YAML 1.2 / Python spelling for numbers.
_SCI = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+")


def quote_hint(v: Any) -> str:
    """What to add to "must be text" when YAML read the text as a number (``name: 1e3``)."""
    return " (YAML reads it as a number: put it in quotes)" if isinstance(v, (int, float)) else ""


def _number(v: Any, where: str, integer: bool = False) -> float | int:
    if isinstance(v, str) and len(v) < 40 and _SCI.fullmatch(v.strip()):
        v = float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        kind = "an integer" if integer else "a number"
        raise ScenarioError(f"{where}: must be {kind}, got {type(v).__name__} {v!r}"[:300])
    if integer and isinstance(v, float):
        if not v.is_integer():
            raise ScenarioError(f"{where}: must be an integer, got {v!r}")
        v = int(v)
    try:
        fv = float(v)
    except OverflowError:   # an integer with hundreds of digits
        raise ScenarioError(f"{where}: magnitude {str(v)[:20]}... is beyond any meaningful value") from None
    if not math.isfinite(fv):
        raise ScenarioError(f"{where}: must be finite, got {v!r}")
    if abs(fv) > (2**32 if integer else MAX_ABS):   # integers: seeds up to 2^32 - 1
        raise ScenarioError(f"{where}: magnitude {fv:g} is beyond any meaningful value")
    return int(v) if integer else float(v)


def _bounded(name: str, v: float, where: str) -> float:
    lo, hi, lo_inc = _BOUNDS.get(name, (None, None, True))
    def show(x):            # integers whole (a seed 4294967296 is not "4.29497e+09")
        return str(x) if isinstance(x, int) else f"{x:g}"
    if lo is not None and (v < lo or (v == lo and not lo_inc)):
        raise ScenarioError(f"{where}: must be {'>=' if lo_inc else '>'} {show(lo)}, got {show(v)}")
    if hi is not None and v > hi:
        raise ScenarioError(f"{where}: must be <= {show(hi)}, got {show(v)}")
    return v


def _mapping(d: Any, where: str) -> dict:
    if not isinstance(d, dict):
        got = "nothing (leave the key out for its defaults)" if d is None else type(d).__name__
        raise ScenarioError(f"{where}: must be a mapping (key: value), got {got}")
    for k in d:
        if not isinstance(k, str):
            raise ScenarioError(f"{where}: keys must be text, got {k!r}")
    return d


def _key(where: str, name: str) -> str:
    """``where`` + field: ``f.yaml: robot`` -> ``f.yaml: robot.radius``; a bare
    source ending in ':' (top level) -> ``f.yaml: dh``."""
    return f"{where} {name}" if where.endswith(":") else f"{where}.{name}"


def _fill(cls, d: Any, where: str, extra: dict | None = None):
    """Build dataclass ``cls`` from mapping ``d``: unknown keys rejected, types checked."""
    d = _mapping(d, where.rstrip(":"))
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise ScenarioError(
            f"{_key(where, unknown[0])}: unknown key (allowed: {', '.join(sorted(known))})")
    kw = dict(extra or {})
    for name, f in known.items():
        if name not in d:
            if f.default is MISSING and f.default_factory is MISSING and name not in kw:
                raise ScenarioError(f"{_key(where, name)}: missing")
            continue
        w = _key(where, name)
        v = d[name]
        if name in _DIAG_LEN:
            n = _DIAG_LEN[name]
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                v = [v] * n     # a scalar means scalar * I
            if not isinstance(v, list) or len(v) != n:
                raise ScenarioError(f"{w}: must be a number or a list of {n} numbers (the diagonal)")
            vals = tuple(_number(x, f"{w}[{i}]") for i, x in enumerate(v))
            for i, x in enumerate(vals):
                if x < 0 or (name in _POSITIVE_DIAG and x == 0):
                    raise ScenarioError(f"{w}[{i}]: must be {'> 0' if name in _POSITIVE_DIAG else '>= 0'}, got {x:g}")
            kw[name] = vals
        elif name == "start":
            if not isinstance(v, list) or len(v) != 2:
                raise ScenarioError(f"{w}: must be a list [x, y] of two numbers")
            kw[name] = tuple(_number(x, f"{w}[{i}]") for i, x in enumerate(v))
        elif name == "waypoints":
            if not isinstance(v, list) or not 2 <= len(v) <= MAX_WAYPOINTS:
                raise ScenarioError(f"{w}: must be a list of 2 to {MAX_WAYPOINTS} points [x, y]")
            pts = []
            for i, pt in enumerate(v):
                if not isinstance(pt, list) or len(pt) != 2:
                    raise ScenarioError(f"{w}[{i}]: must be a point [x, y]")
                pts.append(tuple(_number(x, f"{w}[{i}][{j}]") for j, x in enumerate(pt)))
            kw[name] = tuple(pts)
        elif name in ("name", "description"):
            if not isinstance(v, str):
                raise ScenarioError(f"{w}: must be text, got {type(v).__name__}" + quote_hint(v))
            kw[name] = v[:2000]
        else:
            integer = f.type in ("int", int)
            kw[name] = _bounded(name, _number(v, w, integer), w)
    return cls(**kw)


def _path(d: Any, where: str):
    d = _mapping(d, where)
    t = d.get("type")
    if "type" not in d:
        raise ScenarioError(f"{where}.type: missing (one of {', '.join(PATH_TYPES)})")
    if not isinstance(t, str) or t not in PATH_TYPES:
        raise ScenarioError(f"{where}.type: must be one of {', '.join(PATH_TYPES)}, got {t!r}")
    rest = {k: v for k, v in d.items() if k != "type"}
    path = _fill(PATH_TYPES[t], rest, where)
    if t == "spline":
        P = np.asarray(path.waypoints)
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        if np.any(seg < 1e-6):
            i = int(np.argmax(seg < 1e-6))
            raise ScenarioError(f"{where}.waypoints[{i + 1}]: repeats the previous waypoint")
    if t == "arc" and path.angle_deg == 0:
        raise ScenarioError(f"{where}.angle_deg: must not be 0")
    if not math.isfinite(path.length) or path.length <= 0:
        raise ScenarioError(f"{where}: has zero length")
    return path


def parse_scenario(d: Any, source: str | None = None) -> Scenario:
    """Validate a mapping (from YAML or the GUI) into a ``Scenario``."""
    top = _where(source, "scenario") if source is None else source
    d = _mapping(d, top)
    allowed = {f.name for f in fields(Scenario)}
    unknown = sorted(set(d) - allowed)
    if d.get("format") == "pdhp-lab-weights":    # (weights.FORMAT; weights imports this module)
        raise ScenarioError(f"{top}: a weights file, not a scenario: roll it out on a scenario with "
                            "`pdhp-lab eval SCENARIO --weights FILE`, or upload it in the lab (docs/files.md)")
    if {"base", "axes"} <= set(d):           # (the lab's own "Export spec" among them)
        raise ScenarioError(f"{top}: a sweep spec, not a scenario (it has 'base' and 'axes'): run it with "
                            f"`pdhp-lab sweep FILE --out DIR` (docs/sweeps.md)")
    if unknown:
        raise ScenarioError(f"{_where(source, unknown[0])}: unknown key (allowed: {', '.join(sorted(allowed))})")
    base = {k: v for k, v in d.items() if k in ("name", "description", "dh", "v_r")}
    kw = {}
    if base:
        tmp = _fill(Scenario, base, f"{source}:" if source else "scenario")
        kw = {k: getattr(tmp, k) for k in base}
    if "robot" in d:
        kw["robot"] = _fill(Robot, d["robot"], _where(source, "robot"))
    if "path" in d:
        kw["path"] = _path(d["path"], _where(source, "path"))
    if "obstacles" in d:
        obs = d["obstacles"]
        if obs is None:
            obs = []
        if not isinstance(obs, list):
            raise ScenarioError(f"{_where(source, 'obstacles')}: must be a list")
        if len(obs) > 50:
            raise ScenarioError(f"{_where(source, 'obstacles')}: at most 50 obstacles, got {len(obs)}")
        kw["obstacles"] = tuple(_fill(Obstacle, o, _where(source, f"obstacles[{i}]"))
                                for i, o in enumerate(obs))
    if "params" in d:
        kw["params"] = _fill(Params, d["params"], _where(source, "params"))
    sc = Scenario(**kw)
    _check_semantics(sc, source)
    return sc


def _check_semantics(sc: Scenario, source: str | None) -> None:
    if sc.steps < 1:
        raise ScenarioError(
            f"{_where(source, 'path')}: too short for one step: length {sc.path.length:.3g} m "
            f"< v_r * dh = {sc.v_r * sc.dh:.3g} m")
    if sc.steps > 200_000:
        raise ScenarioError(f"{_where(source, 'path')}: {sc.steps} steps per pass is too many (max 200000)")
    r = sc.robot.radius
    for i, o in enumerate(sc.obstacles):
        d = math.hypot(o.x - sc.robot.x, o.y - sc.robot.y)
        if d <= r + o.radius:
            raise ScenarioError(
                f"{_where(source, f'obstacles[{i}]')}: overlaps the robot's start "
                f"(centre distance {d:.3g} m <= r + r_o = {r + o.radius:.3g} m)")
        if sc.params.r_d <= r + o.radius:
            raise ScenarioError(
                f"{_where(source, 'params.r_d')}: the influence radius must exceed r + r_o = "
                f"{r + o.radius:.3g} m of obstacles[{i}], got {sc.params.r_d:g} (raise r_d, or make the "
                "obstacle or the robot smaller)")
    if sc.params.delta_bar_o >= sc.params.r_d:
        raise ScenarioError(f"{_where(source, 'params.delta_bar_o')}: must be below r_d = {sc.params.r_d:g}, got "
                            f"{sc.params.delta_bar_o:g} (set both: δ̄_o, the expanded field's reach, lies within "
                            "the detection radius r_d)")


# beyond these the learner was measured to fail on the presets (benchmarks/warn_limits.py)
START_WARN_M = 2.0      # a start farther than this from the path's start [m]: 1-2 of 10 seeds diverge at 2.5 m
DH_WARN_S = 0.075       # a step Delta h above this [s]: 1 of 10 seeds diverges at 0.1 s, 8 at 0.15 s
V_R_WARN = 2.5          # a speed above this [m/s]: 7 of 10 seeds collide on three-obstacles at 3 m/s


WARN_REPEATS = 3        # warnings of one kind listed one by one; more are counted in one line


def _at_most(lines: list[str], what: str, how: str) -> list[str]:
    """The first WARN_REPEATS of ``lines``, and one line that counts the rest (50 obstacles can
    make hundreds of pairs)."""
    if len(lines) <= WARN_REPEATS + 1:         # (a count line in place of one line saves nothing)
        return lines
    return lines[:WARN_REPEATS] + [f"{what}: {len(lines) - WARN_REPEATS} more {how} ({len(lines)} in all)"]


def scenario_warnings(sc: Scenario) -> list[str]:
    """Problems that do not stop a run but that a user should know about."""
    out = []
    q = [(o.x, o.y) for o in sc.obstacles]
    relaxed = []
    for i, o in enumerate(sc.obstacles):
        rho = sc.robot.radius + o.radius
        if sc.params.delta_o > DELTA_FRACTION * rho:
            relaxed.append(f"obstacles[{i}]: delta_o = {sc.params.delta_o:g} m is not below r + r_o = {rho:.3g} m "
                           f"by the paper's margin; B_o is relaxed below {DELTA_FRACTION * rho:.3g} m "
                           f"(= {DELTA_FRACTION:g} (r + r_o)) for this obstacle")
    out += _at_most(relaxed, "obstacles", "with delta_o not below r + r_o by the paper's margin")
    pairs = [f"obstacles[{i}] and obstacles[{j}]: influence regions (r_d = {sc.params.r_d:g} m) "
             "overlap; the paper assumes they do not" for i, j in overlapping_pairs(q, sc.params.r_d)]
    out += _at_most(pairs, "pairs of obstacles", "whose influence regions overlap")
    # the sharpest turn of the path: a drawn path that doubles back has a cusp (curvature -> inf)
    L = sc.path.length
    s_k = np.linspace(0.0, L, max(2, min(200_000, int(L / 0.02) + 1)))        # every 2 cm
    pts, heading, kappa = sc.path.sample(s_k)
    # (where a spline doubles back its speed vanishes and the sampled curvature can miss the cusp;
    # the heading's turn from one sample to the next does not)
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading)))) / np.maximum(np.diff(s_k), 1e-12)
    kappa = np.maximum(np.abs(kappa), np.concatenate([turn, [0.0]]))
    k = int(np.argmax(kappa))
    if k < len(turn) and turn[k] * (s_k[k + 1] - s_k[k]) > 0.9 * math.pi:     # turns back within a sample
        out.append(f"path: doubles back at ({pts[k, 0]:.1f}, {pts[k, 1]:.1f}) (s = {s_k[k]:.1f} m): a cusp, "
                   "where the leader turns on the spot and the robot cannot follow (a drawn path that "
                   "returns along itself has one)")
    elif abs(kappa[k]) * sc.robot.radius > 1.0:
        out.append(f"path: turns with a radius of {1.0 / abs(kappa[k]):.2g} m at ({pts[k, 0]:.1f}, {pts[k, 1]:.1f}) "
                   f"(s = {s_k[k]:.1f} m), tighter than the robot's radius r = {sc.robot.radius:g} m "
                   f"(a drawn path that doubles back has a cusp there); the leader turns at "
                   f"{abs(sc.v_r * kappa[k]):.3g} rad/s there and the robot may not follow")
    p0, _, _ = sc.path.sample(np.array([0.0]))
    d0 = float(np.hypot(sc.robot.x - p0[0, 0], sc.robot.y - p0[0, 1]))
    if d0 > START_WARN_M:
        out.append(f"robot: starts {d0:.3g} m from the path's start ({p0[0, 0]:.3g}, {p0[0, 1]:.3g}), where the "
                   f"leader is at t = 0; from more than {START_WARN_M:g} m some seeds of the learner diverge "
                   "(set robot.x, robot.y near it; in the lab: 'Robot to path start')")
    if sc.dh > DH_WARN_S:
        out.append(f"dh: {sc.dh:g} s is a long step; above {DH_WARN_S:g} s seeds of the learner diverge "
                   "(1 of 10 at 0.1 s, 8 of 10 at 0.15 s on the presets)")
    if sc.v_r > V_R_WARN:
        out.append(f"v_r: {sc.v_r:g} m/s is fast; above {V_R_WARN:g} m/s the learned detours collide on "
                   "three-obstacles (7 of 10 seeds at 3 m/s)")
    step = sc.v_r * sc.dh                  # [m] the leader's travel per step
    rings = [sc.robot.radius + o.radius for o in sc.obstacles]
    if rings and step > 0.5 * min(rings):
        out.append(f"dh, v_r: a step covers {step:.3g} m at v_r, more than half the smallest r + r_o "
                   f"({min(rings):.3g} m); collisions are checked at the steps, so one between two of "
                   "them can go unseen")
    if sc.obstacles:
        s, _, dist = sc.path.closest(np.asarray(q))
        ends, late = [], []
        loop = closed_path(sc.path)              # (its start is its end: no end to be beside)
        for i, (si, di) in enumerate(zip(np.atleast_1d(s), np.atleast_1d(dist))):
            end = "" if loop else "end" if si >= sc.path.length - 1e-6 else "start" if si <= 1e-6 else ""
            if end and di < sc.params.r_d:
                ends.append(f"obstacles[{i}]: beside or beyond the path's {end} ({di:.3g} m from it, within "
                            f"r_d = {sc.params.r_d:g} m)" + (": passed by reaching the end clear of it" if end == "end" else ""))
            if sc.path.length - si < sc.params.r_d and di < sc.params.r_d:
                late.append(f"obstacles[{i}]: less than r_d before the end of the path; the robot may not get "
                            "back on the path")
        out += _at_most(ends, "obstacles", "beside or beyond an end of the path")
        out += _at_most(late, "obstacles", "less than r_d before the end of the path")
    return out


def check_scenario(sc: Scenario) -> list[str]:
    """Validate a scenario built in Python as a scenario file is validated (``pdhp-lab check``):
    raises ScenarioError naming the field (``my-scene: obstacles[0].radius: must be > 0, got
    -1``); returns the warnings."""
    if not isinstance(sc, Scenario):
        raise ScenarioError(f"expected a Scenario, got {type(sc).__name__}")
    try:
        d = scenario_to_dict(sc)
    except (AttributeError, TypeError, ValueError) as exc:     # a field of the wrong type
        raise ScenarioError(f"{sc.name}: cannot be read as a scenario ({exc})") from None
    parse_scenario(d, source=str(sc.name))
    return scenario_warnings(sc)


def scenario_to_dict(sc: Scenario) -> dict:
    p = sc.params
    pd = {}
    for f in fields(Params):
        v = getattr(p, f.name)
        pd[f.name] = list(v) if isinstance(v, tuple) else v
    return {
        "name": sc.name,
        "description": sc.description,
        "dh": sc.dh,
        "v_r": sc.v_r,
        "robot": {f.name: getattr(sc.robot, f.name) for f in fields(Robot)},
        "path": sc.path.to_dict(),
        "obstacles": [{"x": o.x, "y": o.y, "radius": o.radius} for o in sc.obstacles],
        "params": pd,
    }


def dumps_scenario(sc: Scenario) -> str:
    head = ("# pdhp-lab scenario (schema: docs/scenario.md)\n")
    return head + safe_dump(scenario_to_dict(sc), sort_keys=False, default_flow_style=None)


def save_scenario(sc: Scenario, path: str | os.PathLike) -> None:
    """Write atomically (temporary file, then rename)."""
    write_atomic(path, dumps_scenario(sc))


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` (the same safe tags), refusing a key given twice in one mapping:
    PyYAML keeps the last one, so that ``v_r: 1`` then ``v_r: 2`` read as 2 without a word."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    twice = key in seen
                except TypeError:           # an unhashable key: SafeLoader says so
                    break
                if twice:
                    raise yaml.constructor.ConstructorError(
                        "while reading a mapping", node.start_mark, f"duplicate key {key!r}", key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


class _Dumper(yaml.SafeDumper):
    """``yaml.SafeDumper`` that quotes the text ``safe_load`` would read as a number ("1e3")."""


# Numbers as YAML 1.2 and Python write them: PyYAML's float needs a dot and a signed exponent
# ("1.0e-3"), so "1e-3", "5E+2" or "2.5e4" would be read as text wherever they stand (a scalar
# Q1, a sweep's logspace, a --variant mapping). ``_SCI`` is such a number: the loader reads it
# as one, and the dumper quotes text that looks like it.
for _cls in (_UniqueKeyLoader, _Dumper):
    _cls.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(_SCI.pattern + "$"), list("-+0123456789."))


def safe_dump(data, **kw) -> str:
    """``yaml.safe_dump`` whose text ``safe_load`` reads back as it was: a name "1e3" is quoted
    (the plain dumper wrote it bare, and the loader read it as the number 1000)."""
    return yaml.dump(data, Dumper=_Dumper, **kw)


def yaml_problem(exc: Exception) -> str:
    """A YAML error in one line: "invalid YAML at line 4, column 1: duplicate key 'v_r'"."""
    mark = getattr(exc, "problem_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return f"invalid YAML{where}: {problem}"


def safe_load(text):
    """``yaml.safe_load`` that refuses duplicate keys (``_UniqueKeyLoader``)."""
    return yaml.load(text, Loader=_UniqueKeyLoader)


def loads_scenario(text: str | bytes, source: str = "<text>") -> Scenario:
    if isinstance(text, bytes):
        if len(text) > MAX_FILE_BYTES:
            raise ScenarioError(f"{source}: file is {len(text)} bytes; a scenario is at most {MAX_FILE_BYTES}")
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"{source}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    if len(text) > MAX_FILE_BYTES:
        raise ScenarioError(f"{source}: file is {len(text)} characters; a scenario is at most {MAX_FILE_BYTES}")
    try:
        data = safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{source}: {yaml_problem(exc)}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: invalid YAML: nesting too deep") from None
    except (ValueError, OverflowError) as exc:
        # e.g. an integer of more than 4300 digits (Python's int-string limit)
        raise ScenarioError(f"{source}: invalid YAML: {str(exc)[:120]}") from None
    if data is None:
        raise ScenarioError(f"{source}: empty file")
    try:
        return parse_scenario(data, source)
    except RecursionError:
        raise ScenarioError(f"{source}: nesting too deep") from None


def read_bounded(path: str | os.PathLike, max_bytes: int, error: type[ValueError], *,
                 too_large: str, missing: str, directory: str) -> bytes:
    """The bytes of a user's file, or one ``error`` naming the file: over ``max_bytes``
    (checked before reading, and again while reading: the file may grow, a pipe has no size),
    missing, a directory, a device or a socket (/dev/zero has no end), unreadable. A pipe
    (``<(cat x.yaml)``, ``/dev/stdin`` of ``cat x.yaml | pdhp-lab check /dev/stdin``, a named
    pipe) is read to its end, at most ``max_bytes``; a named pipe waits for its writer, as
    ``cat`` does (Ctrl-C stops the wait). Message templates take ``{p}`` (the path), ``{size}``
    and ``{max}``."""
    p = FsPath(path)
    try:
        st = p.stat()
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISFIFO(st.st_mode)):
            raise error(f"{p}: not a file (a device or a socket); give a file or a pipe")
        if st.st_size > max_bytes:
            raise error(too_large.format(p=p, size=st.st_size, max=max_bytes))
        with open(p, "rb") as f:
            data = f.read(max_bytes + 1)
        if len(data) > max_bytes:
            raise error(too_large.format(p=p, size=f"over {max_bytes}", max=max_bytes))
        return data
    except FileNotFoundError:
        raise error(missing.format(p=p)) from None
    except IsADirectoryError:
        raise error(directory.format(p=p)) from None
    except PermissionError:
        raise error(f"{p}: permission denied") from None
    except OSError as exc:   # name too long, I/O error, ...
        raise error(f"{str(p)[:200]}: cannot read ({exc.strerror or exc})") from None


def load_scenario(path: str | os.PathLike) -> Scenario:
    raw = read_bounded(
        path, MAX_FILE_BYTES, ScenarioError,
        too_large="{p}: file is {size} bytes; a scenario is at most {max}",
        missing="{p}: no such file (and not a preset name: "
                + ", ".join(preset_names()).replace("{", "{{").replace("}", "}}") + ")",
        directory="{p}: is a directory, not a scenario file")
    return loads_scenario(raw, str(FsPath(path)))


def data_dir(name: str) -> FsPath:
    """``presets`` or ``static``: inside the installed package (wheel), or at the
    top of a source checkout (editable install, tests)."""
    here = FsPath(__file__).resolve().parent
    for cand in (here / name, here.parent / name):
        if cand.is_dir():
            return cand
    raise ScenarioError(f"cannot find the {name}/ folder of pdhp-lab (looked in {here} and {here.parent})")


def _presets_dir() -> FsPath:
    return data_dir("presets")


def preset_names() -> list[str]:
    return sorted(f.name[:-5] for f in _presets_dir().iterdir() if f.name.endswith(".yaml"))


def preset_path(name: str):
    return _presets_dir().joinpath(f"{name}.yaml")


def resolve_scenario(name_or_path: str) -> Scenario:
    """A preset name (``single-obstacle``) or a path to a YAML file."""
    if name_or_path in preset_names():
        ref = preset_path(name_or_path)
        return loads_scenario(ref.read_bytes(), f"preset {name_or_path}")
    return load_scenario(name_or_path)


def default_scenario() -> Scenario:
    """The default preset (``single-obstacle``, Fig. 5)."""
    return resolve_scenario("single-obstacle")
