"""A sweep spec: a base scenario, the methods, seeds per cell and 1-3 axes (docs/sweeps.md).

Frozen dataclasses, filled in from YAML (or a dict) by ``parse_spec``, which rejects unknown
keys and names the field of every error, like ``scenario_io`` does for scenarios. A spec turns
into cells (``SweepSpec.cells()``): the grid of the axes' values, or N random samples; each
cell's scenario is the base scenario with the cell's edits, validated like a scenario file
(``cell_scenario``).

Axis names:
  a learner parameter   mu, beta_a, Q2, ... (every ``Params`` field; Q1/R1/Q2/R2 take one
                        number: that times the identity)
  a reading             variant.<field> (every ``Variant`` field that takes a number)
  a scenario edit       v_r, dh, robot.radius, robot.x, robot.y, robot.theta,
                        obstacles[i].x, obstacles[i].y, obstacles[i].radius,
                        obstacles[i].offset (lateral offset of obstacle i from the path [m],
                        positive to the left), path.length, path.amplitude
"""
from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Optional

import numpy as np

from ..config import METHODS, Params, Scenario
from ..learn.variant import Variant
from ..scenario_io import ScenarioError, parse_scenario, quote_hint, resolve_scenario, scenario_to_dict

__all__ = ["Axis", "Sampling", "SweepSpec", "Cell", "SpecError", "parse_spec", "load_spec", "cell_scenario",
           "AXIS_HELP", "MAX_CELLS"]

MAX_CELLS = 1_000_000
_SCENARIO_AXES = ("v_r", "dh", "robot.radius", "robot.x", "robot.y", "robot.theta", "path.length",
                  "path.amplitude")
_OBSTACLE_AXIS = re.compile(r"obstacles\[(\d+)\]\.(x|y|radius|offset)$")
_NUMERIC_VARIANT = tuple(f.name for f in fields(Variant) if f.type in ("float", "int", "Optional[float]"))
AXIS_HELP = ("a Params field (" + ", ".join(f.name for f in fields(Params) if f.name != "seed") + "), variant.<"
             + "|".join(_NUMERIC_VARIANT) + ">, " + ", ".join(_SCENARIO_AXES)
             + ", obstacles[i].x|y|radius|offset")


class SpecError(ValueError):
    """A sweep spec that cannot be used, with a readable message naming the field."""


@dataclass(frozen=True)
class Axis:
    """One swept quantity and its values (for random cells: the range to draw from)."""

    name: str                           # see AXIS_HELP
    values: tuple[float, ...]           # the grid values
    kind: str = "values"                # how they were given: "values", "linspace" or "logspace"
    low: float = math.nan               # linspace/logspace: the range random cells are drawn from
    high: float = math.nan


@dataclass(frozen=True)
class Sampling:
    """``grid``: every combination of the axes' values; ``random``: ``n`` samples, drawn with
    ``seed`` (uniformly from a linspace's range, log-uniformly from a logspace's, one of the
    listed values otherwise)."""

    mode: str = "grid"
    n: int = 0
    seed: int = 0


@dataclass(frozen=True)
class Cell:
    index: int                          # 0-based, in the spec's order
    method: str
    values: tuple[tuple[str, float], ...]   # (axis name, value) per axis

    def value_dict(self) -> dict:
        return dict(self.values)


@dataclass(frozen=True)
class SweepSpec:
    name: str = "sweep"
    description: str = ""
    base: Any = "single-obstacle"            # preset name, scenario file, or the scenario as a mapping
    methods: tuple[str, ...] = ("pdhp",)
    seeds: int = 10                          # per cell (the MPCs are deterministic: one run per cell)
    first_seed: int = 0
    variant: tuple[tuple[str, Any], ...] = ()   # Variant fields for every cell
    axes: tuple[Axis, ...] = ()
    cells: Sampling = field(default_factory=Sampling)
    deploy: bool = False                     # train each seed once on the base, deploy it on every cell
    resize_gain: Optional[float] = None      # deploy: how far a resized obstacle's field moves out
    #                                          (deploy.RESIZE_GAIN if None; 0: the trained field)

    def base_scenario(self) -> Scenario:
        """The base scenario (a preset, a file, or inline)."""
        if isinstance(self.base, dict):
            return parse_scenario(self.base, "spec.base")
        return resolve_scenario(self.base)

    @property
    def base_name(self) -> str:
        return self.base if isinstance(self.base, str) else str(self.base.get("name", "inline scenario"))

    def variant_obj(self) -> Variant:
        return Variant(**dict(self.variant))

    def seed_list(self, method: str) -> list[int]:
        return [self.first_seed] if method.startswith("mpc") else list(range(self.first_seed,
                                                                             self.first_seed + self.seeds))

    def points(self) -> list[tuple[float, ...]]:
        """The axes' values of every cell (before methods are crossed in)."""
        if self.cells.mode == "grid":
            return [tuple(float(v) for v in p) for p in np.array(np.meshgrid(*[a.values for a in self.axes],
                                                                              indexing="ij")).reshape(
                len(self.axes), -1).T] if self.axes else [()]
        rng = np.random.default_rng(self.cells.seed)
        out = []
        for _ in range(self.cells.n):
            p = []
            for a in self.axes:
                if a.kind == "linspace":
                    p.append(float(rng.uniform(a.low, a.high)))
                elif a.kind == "logspace":
                    p.append(float(np.exp(rng.uniform(math.log(a.low), math.log(a.high)))))
                else:
                    p.append(float(a.values[rng.integers(len(a.values))]))
            out.append(tuple(p))
        return out

    def cells_list(self) -> list[Cell]:
        names = [a.name for a in self.axes]
        cells = []
        for p in self.points():
            for m in self.methods:
                cells.append(Cell(index=len(cells), method=m, values=tuple(zip(names, p))))
        return cells

    def to_dict(self) -> dict:
        d = {"name": self.name, "description": self.description, "base": self.base, "methods": list(self.methods),
             "seeds": self.seeds, "first_seed": self.first_seed,
             # tuple-valued fields (u_max, feature_scale) as lists, as YAML reads them back (--resume)
             "variant": {k: list(v) if isinstance(v, tuple) else v for k, v in self.variant}, "axes": []}
        for a in self.axes:
            if a.kind == "values":
                d["axes"].append({"name": a.name, "values": list(a.values)})
            else:
                d["axes"].append({"name": a.name, a.kind: {"start": a.low, "stop": a.high, "num": len(a.values)}})
        d["cells"] = "grid" if self.cells.mode == "grid" else {"random": self.cells.n, "seed": self.cells.seed}
        if self.deploy:
            d["deploy"] = True
        if self.resize_gain is not None:
            d["resize_gain"] = self.resize_gain
        return d


# -- parsing ---------------------------------------------------------------------------------
def _num(v, where: str, integer: bool = False):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise SpecError(f"{where}: must be {'an integer' if integer else 'a finite number'}, got {v!r}"[:200])
    if integer:
        if float(v) != int(v):
            raise SpecError(f"{where}: must be an integer, got {v!r}")
        return int(v)
    return float(v)


def _keys(d, where: str, allowed: set, required: set = frozenset()) -> dict:
    if not isinstance(d, dict):
        raise SpecError(f"{where}: must be a mapping (key: value), got {type(d).__name__}")
    unknown = sorted(str(k) for k in set(d) - allowed)
    if unknown:
        raise SpecError(f"{where}.{unknown[0]}: unknown key (allowed: {', '.join(sorted(allowed))})")
    for k in sorted(required - set(d)):
        raise SpecError(f"{where}.{k}: missing")
    return d


def _check_axis_name(name: Any, where: str, base: Scenario) -> str:
    if not isinstance(name, str):
        raise SpecError(f"{where}: must be text, got {name!r}")
    if name == "seed":     # every cell trains the seeds first_seed, first_seed + 1, ...: an axis would not
        raise SpecError(f"{where}: 'seed' cannot be an axis: every cell trains the seeds given by the spec's "
                        "'seeds' and 'first_seed' (results.csv has a row per seed)")
    if name in {f.name for f in fields(Params)} or name in _SCENARIO_AXES:
        return name
    if name.startswith("variant."):
        if name[8:] in _NUMERIC_VARIANT:
            return name
        raise SpecError(f"{where}: {name!r}: not a numeric Variant field (one of {', '.join(_NUMERIC_VARIANT)})")
    m = _OBSTACLE_AXIS.match(name)
    if m:
        i = int(m.group(1))
        if i >= len(base.obstacles):
            raise SpecError(f"{where}: {name!r}: the base scenario has {len(base.obstacles)} obstacle(s)")
        return name
    raise SpecError(f"{where}: unknown axis {name!r} (use {AXIS_HELP})")


def _axis(d, where: str, base: Scenario) -> Axis:
    d = _keys(d, where, {"name", "values", "linspace", "logspace"}, {"name"})
    name = _check_axis_name(d["name"], f"{where}.name", base)
    given = [k for k in ("values", "linspace", "logspace") if k in d]
    if len(given) != 1:
        raise SpecError(f"{where}: give exactly one of values, linspace, logspace")
    kind = given[0]
    if kind == "values":
        vals = d["values"]
        if not isinstance(vals, list) or not vals:
            raise SpecError(f"{where}.values: must be a non-empty list of numbers")
        vs = tuple(_num(v, f"{where}.values[{i}]") for i, v in enumerate(vals))
        for i, v in enumerate(vs):
            if v in vs[:i]:
                raise SpecError(f"{where}.values: {v:g} appears twice (items {vs.index(v)} and {i}); "
                                "each value of an axis is one cell")
        return Axis(name=name, values=vs, kind="values", low=min(vs), high=max(vs))
    r = _keys(d[kind], f"{where}.{kind}", {"start", "stop", "num"}, {"start", "stop", "num"})
    lo, hi = _num(r["start"], f"{where}.{kind}.start"), _num(r["stop"], f"{where}.{kind}.stop")
    num = _num(r["num"], f"{where}.{kind}.num", integer=True)
    if not 1 <= num <= 10_000:
        raise SpecError(f"{where}.{kind}.num: must be 1..10000, got {num}")
    if kind == "logspace":
        if lo <= 0 or hi <= 0:
            raise SpecError(f"{where}.logspace: start and stop must be > 0 (they are values, spaced "
                            f"geometrically), got {lo:g}, {hi:g}")
        vs = np.geomspace(lo, hi, num)
    else:
        vs = np.linspace(lo, hi, num)
    if num > 1 and len(set(float(v) for v in vs)) < num:
        raise SpecError(f"{where}.{kind}: start and stop are equal ({lo:g}), so its {num} values are one "
                        "value: give num 1, or a range")
    return Axis(name=name, values=tuple(float(v) for v in vs), kind=kind, low=lo, high=hi)


def parse_spec(d: Any, source: str = "spec", root: Optional[Path] = None) -> SweepSpec:
    """Validate a mapping (from YAML) into a ``SweepSpec``; every error names the field.
    ``root``: the spec file's folder, where a relative base file is looked for first."""
    if isinstance(d, dict) and d.get("format") == "pdhp-lab-weights":
        raise SpecError(f"{source}: a weights file, not a sweep spec (a spec has 'base: <scenario>' and 'axes'; "
                        "docs/sweeps.md): roll it out with `pdhp-lab eval SCENARIO --weights FILE`")
    if isinstance(d, dict) and "axes" not in d and {"path", "robot", "obstacles", "params"} & set(d):
        raise SpecError(f"{source}: a scenario, not a sweep spec (a spec has 'base: <scenario>' and 'axes'; "
                        "docs/sweeps.md)")
    d = _keys(d, source, {"name", "description", "base", "methods", "seeds", "first_seed", "variant", "axes",
                          "cells", "deploy", "resize_gain"}, {"base", "axes"})
    name = d.get("name", "sweep")
    if not isinstance(name, str) or not re.fullmatch(r"[\w.-]{1,80}", name):
        raise SpecError(f"{source}.name: letters, digits, '.', '-' and '_' only (1-80), got {name!r}"
                        + quote_hint(name))
    desc = d.get("description", "")
    if not isinstance(desc, str):
        raise SpecError(f"{source}.description: must be text")
    if isinstance(d["base"], dict):              # the scenario itself, inline (the lab exports so)
        try:
            base = parse_scenario(d["base"], f"{source}.base")
        except ScenarioError as exc:
            raise SpecError(str(exc)) from None
        base_value = scenario_to_dict(base)
    elif isinstance(d["base"], str):
        b = Path(d["base"])
        if root is not None and not b.is_absolute() and b.suffix in (".yaml", ".yml") and (root / b).is_file():
            d = {**d, "base": str(root / b)}     # next to the spec file (else: the current folder)
        try:
            base = resolve_scenario(d["base"])
        except ScenarioError as exc:
            raise SpecError(f"{source}.base: {exc}") from None
        base_value = d["base"]
    else:
        raise SpecError(f"{source}.base: a preset name, a scenario file or a scenario mapping, got {d['base']!r}"[:200])
    methods = d.get("methods", ["pdhp"])
    if isinstance(methods, str):
        methods = [methods]
    if not isinstance(methods, list) or not methods:
        raise SpecError(f"{source}.methods: a list of {', '.join(METHODS)}")
    for i, m in enumerate(methods):
        if m not in METHODS:
            raise SpecError(f"{source}.methods[{i}]: {m!r} is not one of {', '.join(METHODS)}")
    if len(set(methods)) != len(methods):
        raise SpecError(f"{source}.methods: listed twice")
    seeds = _num(d.get("seeds", 10), f"{source}.seeds", integer=True)
    if not 1 <= seeds <= 10_000:
        raise SpecError(f"{source}.seeds: must be 1..10000, got {seeds}")
    first = _num(d.get("first_seed", 0), f"{source}.first_seed", integer=True)
    if not 0 <= first <= 2**32 - 1 - seeds:
        raise SpecError(f"{source}.first_seed: must be 0..{2**32 - 1 - seeds}, got {first}")
    vd = d.get("variant", {}) or {}
    vd = _keys(vd, f"{source}.variant", {f.name for f in fields(Variant)})
    try:
        variant = Variant.from_mapping(vd)
    except ValueError as exc:
        raise SpecError(f"{source}.variant: {exc}") from None
    axes_d = d["axes"]
    if not isinstance(axes_d, list) or not 1 <= len(axes_d) <= 3:
        raise SpecError(f"{source}.axes: a list of 1 to 3 axes")
    axes = tuple(_axis(a, f"{source}.axes[{i}]", base) for i, a in enumerate(axes_d))
    names = [a.name for a in axes]
    if len(set(names)) != len(names):
        raise SpecError(f"{source}.axes: {sorted(n for n in names if names.count(n) > 1)[0]!r} appears twice")
    c = d.get("cells", "grid")
    if c == "grid":
        sampling = Sampling("grid")
    else:
        c = _keys(c, f"{source}.cells", {"random", "seed"}, {"random"})
        n = _num(c["random"], f"{source}.cells.random", integer=True)
        if not 1 <= n <= MAX_CELLS:
            raise SpecError(f"{source}.cells.random: must be 1..{MAX_CELLS}, got {n}")
        sampling = Sampling("random", n, _num(c.get("seed", 0), f"{source}.cells.seed", integer=True))
    deploy = d.get("deploy", False)
    if not isinstance(deploy, bool):
        raise SpecError(f"{source}.deploy: true or false, got {deploy!r}")
    if deploy:
        bad = [m for m in methods if m not in ("pdhp", "cs-rl")]
        if bad:
            raise SpecError(f"{source}.deploy: only a trained policy can be deployed (pdhp, cs-rl), not {bad[0]}")
        for i, a in enumerate(axes):
            if not (a.name in _SCENARIO_AXES or _OBSTACLE_AXIS.match(a.name)) or a.name == "dh":
                raise SpecError(f"{source}.axes[{i}].name: {a.name!r}: with deploy, the axes are scenario edits "
                                f"(the policy is trained once, on the base): {', '.join(_SCENARIO_AXES[:1] + _SCENARIO_AXES[2:])}, "
                                "obstacles[i].x|y|radius|offset")
    gain = d.get("resize_gain")
    if gain is not None:
        if not deploy:
            raise SpecError(f"{source}.resize_gain: only with deploy: true (it is how a deployed policy "
                            "treats a resized obstacle)")
        gain = _num(gain, f"{source}.resize_gain")
        if not 0.0 <= gain <= 10.0:
            raise SpecError(f"{source}.resize_gain: must be within 0..10, got {gain}")
    spec = SweepSpec(name=name, description=desc, base=base_value, methods=tuple(methods), seeds=seeds,
                     first_seed=first, variant=tuple(sorted((k, v) for k, v in asdict(variant).items()
                                                          if v != getattr(Variant(), k))),
                     axes=axes, cells=sampling, deploy=deploy, resize_gain=gain)
    n_cells = (int(np.prod([len(a.values) for a in axes])) if sampling.mode == "grid" else sampling.n) * len(methods)
    if n_cells > MAX_CELLS:
        raise SpecError(f"{source}: {n_cells} cells is too many (max {MAX_CELLS})")
    # every cell's scenario must be valid: check the corners of the grid now, not hours later
    for corner in _corners(spec):
        cell_scenario(spec, corner, base, where=f"{source}: the cell {dict(corner)}")
    return spec


def _corners(spec: SweepSpec):
    lows = [(a.name, min(a.values)) for a in spec.axes]
    highs = [(a.name, max(a.values)) for a in spec.axes]
    return (tuple(lows), tuple(highs))


def load_spec(path_or_name: str) -> SweepSpec:
    """A spec file, or the name of one in presets/sweeps/."""
    import yaml

    from ..scenario_io import read_bounded, safe_load, yaml_problem

    from ..scenario_io import _presets_dir

    p = Path(path_or_name)
    if not p.suffix and not p.exists():
        presets = sorted(f.stem for f in (_presets_dir() / "sweeps").glob("*.yaml"))
        if path_or_name not in presets:
            raise SpecError(f"{path_or_name}: no such file, nor a sweep preset (the presets: "
                            f"{', '.join(presets)}; 'pdhp-lab presets' describes them)")
        p = _presets_dir() / "sweeps" / f"{path_or_name}.yaml"
    raw = read_bounded(p, 1_000_000, SpecError, too_large="{p}: {size} bytes is too large for a sweep spec",
                       missing="{p}: no such file", directory="{p}: is a directory, not a sweep spec")
    try:
        d = safe_load(raw)
    except yaml.YAMLError as exc:
        raise SpecError(f"{p}: {yaml_problem(exc)}") from None
    if d is None:
        raise SpecError(f"{p}: empty file (a sweep spec has 'base: <scenario>' and 'axes'; docs/sweeps.md)")
    return parse_spec(d, f"{p}: spec", root=p.parent)


# -- a cell's scenario ----------------------------------------------------------------------
def cell_scenario(spec: SweepSpec, values, base: Optional[Scenario] = None, where: str = "cell") -> Scenario:
    """The base scenario with the cell's edits (``values``: (axis, value) pairs), validated."""
    base = base if base is not None else spec.base_scenario()
    d = scenario_to_dict(base)
    for name, v in values:
        if name.startswith("variant."):
            continue
        if name in ("v_r", "dh"):
            d[name] = v
        elif name.startswith("robot."):
            d["robot"][name[6:]] = v
        elif name == "path.length":
            t = d["path"]["type"]
            if t in ("line", "sine"):
                d["path"]["length_m"] = v
            elif t == "arc":
                d["path"]["angle_deg"] = math.copysign(math.degrees(v / d["path"]["radius"]), d["path"]["angle_deg"])
            else:
                raise SpecError(f"{where}: path.length: a {t} path has no length to set")
        elif name == "path.amplitude":
            if d["path"]["type"] != "sine":
                raise SpecError(f"{where}: path.amplitude: only a sine path has an amplitude")
            d["path"]["amplitude"] = v
        elif name.startswith("obstacles["):
            m = _OBSTACLE_AXIS.match(name)
            i, key = int(m.group(1)), m.group(2)
            if key == "offset":
                o = base.obstacles[i]
                s, _, _ = base.path.closest(np.array([[o.x, o.y]]))
                pt, heading, _ = base.path.sample(np.atleast_1d(s))
                pt, h = np.atleast_2d(pt)[0], float(np.atleast_1d(heading)[0])
                d["obstacles"][i]["x"] = float(pt[0] - v * math.sin(h))
                d["obstacles"][i]["y"] = float(pt[1] + v * math.cos(h))
            else:
                d["obstacles"][i][key] = v
        else:                                              # a Params field
            d["params"][name] = v
    try:
        return parse_scenario(d, where)
    except ScenarioError as exc:
        raise SpecError(str(exc)) from None


def cell_variant(spec: SweepSpec, values) -> Variant:
    from dataclasses import replace

    V = spec.variant_obj()
    edits = {n[8:]: v for n, v in values if n.startswith("variant.")}
    if not edits:
        return V
    kinds = {f.name: f.type for f in fields(Variant)}
    try:
        # (a whole-number field takes 3.0 as 3, and leaves 2.5 to Variant to refuse)
        return replace(V, **{k: int(v) if kinds[k] == "int" and float(v).is_integer() else float(v)
                             for k, v in edits.items()})
    except ValueError as exc:
        raise SpecError(f"variant: {exc}") from None
