"""Weights files: a documented, versioned JSON format (no pickle).

    {
      "format": "pdhp-lab-weights",
      "version": 1,
      "method": "pdhp" | "cs-rl",
      "seed": 0,
      "variant": {...learner.Variant fields...},
      "scenario": {...the scenario YAML schema as JSON...},
      "weights": {
        "W_a": 5x2, "W_c": 5x5,                 # actor-1 / critic-1 (eqs. 22, 25)
        "eta": n x 2 x 2, "rho": n x 5 x 2      # sub-actors / sub-critics per obstacle (eqs. 28, 31)
      },
      "metrics": {...the seed's metrics.json entry...},
      "pdhp_lab_version": "0.1.0"
    }

Floats are written with Python's shortest round-trip repr, so loading a file
reproduces the deployed rollout bit for bit. ``load_weights`` turns every
problem (not JSON, truncated, wrong format or version, wrong shapes,
non-finite numbers, too large) into one ``WeightsError`` with a clear message.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .atomic import write_atomic
from .config import Scenario
from .deploy import Trained, deploy, paired
from .learn import PDHPPolicy, Variant
from .scenario_io import ScenarioError, parse_scenario, read_bounded, scenario_to_dict

__all__ = ["WeightsError", "FORMAT", "VERSION", "MAX_BYTES", "make_weights", "weights_to_json",
           "save_weights", "load_weights", "load_weights_file", "policy_from_weights", "deploy_weights"]

FORMAT = "pdhp-lab-weights"
VERSION = 1
MAX_BYTES = 10_000_000
# Variant fields newer than the format, with the value a file that lacks them was trained with
LATER_FIELDS = {"phase1_excite": None, "actor_rate_speed": False, "phase1_excite_x": None, "phase1_e_v": None,
                "cs_features": "error", "cs_warm": False, "cs_mu_ratio": False, "cs_rate_scale": None,
                "phase1_e_theta": None, "hold_margin": None, "gate_hold": None, "ubar_fade": 0.0,
                "cs_eta_prior": None, "cs_ubar_fade": 0.0, "feature_scale": (1.0, 1.0, 1.0, 1.0, 1.0),
                "phase2_gain": 1.0, "phase2_decay_from": 0, "phase2_decay": 1.0, "phase1_gamma": None,
                "cone_margin": None, "hold_speed": False}


class WeightsError(ValueError):
    """A weights file that cannot be used, with a readable message."""


def make_weights(sc: Scenario, method: str, seed: int, W: dict, metrics: dict | None = None,
                 variant: Variant | None = None) -> dict:
    variant = Variant() if variant is None else variant
    return {
        "format": FORMAT,
        "version": VERSION,
        "method": method,
        "seed": int(seed),
        "variant": asdict(variant),
        "scenario": scenario_to_dict(sc),
        "weights": {k: np.asarray(W[k], dtype=float).tolist() for k in ("W_a", "W_c", "eta", "rho")},
        "metrics": metrics or {},
        "pdhp_lab_version": __version__,
    }


def _clean(o: Any):
    """JSON-ready copy: numpy arrays to lists, non-finite floats to null, and the
    ``*_obj`` entries that ``load_weights`` adds dropped (a loaded file re-serialises)."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items() if not (isinstance(k, str) and k.endswith("_obj"))}
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.generic):
        return _clean(o.item())
    return o


def weights_to_json(w: dict) -> str:
    return json.dumps(_clean(w), indent=1, allow_nan=False)


def save_weights(w: dict, path: str | os.PathLike) -> None:
    """Write atomically (temporary file, then rename)."""
    write_atomic(path, weights_to_json(w))


def _numbers_only(v: Any) -> bool:
    """Nested lists of ints and floats only (numpy would read true as 1 and "1.0" as 1.0)."""
    if isinstance(v, list):
        return all(_numbers_only(x) for x in v)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _array(v: Any, shape: tuple, where: str) -> np.ndarray:
    if not _numbers_only(v):
        raise WeightsError(f"{where}: must be a nested list of numbers of shape {shape} (no true/false, no text)")
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise WeightsError(f"{where}: must be a nested list of numbers of shape {shape}") from None
    if a.shape != shape:
        raise WeightsError(f"{where}: shape {a.shape}, expected {shape}")
    if not np.all(np.isfinite(a)):
        raise WeightsError(f"{where}: contains non-finite numbers")
    return a


def load_weights(data: str | bytes, source: str = "<weights>") -> dict:
    """Parse and validate a weights file; returns a dict with numpy arrays under
    "weights", a ``Scenario`` under "scenario_obj" and a ``Variant`` under "variant_obj"."""
    if len(data) > MAX_BYTES:
        raise WeightsError(f"{source}: {len(data)} bytes is too large for a weights file (max {MAX_BYTES})")
    if isinstance(data, bytes):
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError:
            raise WeightsError(f"{source}: not a text (UTF-8) file") from None
    try:
        w = json.loads(data, parse_constant=lambda c: (_ for _ in ()).throw(
            WeightsError(f"{source}: non-finite number {c} in file")))
    except WeightsError:
        raise
    except json.JSONDecodeError as exc:
        hint = " (truncated?)" if exc.pos >= len(data.rstrip()) - 1 else ""
        raise WeightsError(f"{source}: not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}{hint}") from None
    except RecursionError:
        raise WeightsError(f"{source}: JSON nested too deeply") from None
    if not isinstance(w, dict) or w.get("format") != FORMAT:
        raise WeightsError(f"{source}: not a pdhp-lab weights file (missing \"format\": \"{FORMAT}\")")
    if w.get("version") != VERSION:
        raise WeightsError(f"{source}: weights format version {w.get('version')!r} is not supported "
                           f"(this pdhp-lab reads version {VERSION})")
    method = w.get("method")
    if method not in ("pdhp", "cs-rl"):
        raise WeightsError(f"{source}: method: must be 'pdhp' or 'cs-rl', got {method!r}")
    seed = w.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise WeightsError(f"{source}: seed: must be an integer")
    if w.get("scenario") is None:
        raise WeightsError(f"{source}: scenario: missing (a weights file holds the scenario it was trained on)")
    try:
        sc = parse_scenario(w.get("scenario"), f"{source}: scenario")
    except ScenarioError as exc:
        raise WeightsError(str(exc)) from None
    vd = w.get("variant", {})
    if isinstance(vd, dict) and "actor_update" in vd:
        # files of pdhp-lab 0.1 record actor_update, which was always "online" in training
        # (the per-pass least-squares step "pass" was removed with the compiled learner)
        if vd["actor_update"] != "online":
            raise WeightsError(f"{source}: variant.actor_update: {vd['actor_update']!r} is no longer supported "
                               "(only the online sub-actor step of eq. (34) is)")
        vd = {k: v for k, v in vd.items() if k != "actor_update"}
    if isinstance(vd, dict):
        # a field a file does not record predates it: the file trained as before the field existed
        # (phase 1 from the scene's own start, D12; one sub-actor rate at every speed, D13)
        vd = {**{k: v for k, v in LATER_FIELDS.items() if k not in vd}, **vd}
    names = {f.name for f in fields(Variant)}
    if not isinstance(vd, dict):
        raise WeightsError(f"{source}: variant: must be a mapping of Variant fields, got {type(vd).__name__}")
    if set(vd) - names:
        raise WeightsError(f"{source}: variant: unknown keys {sorted(set(vd) - names)}")
    try:
        variant = Variant.from_mapping(vd)
    except ValueError as exc:
        raise WeightsError(f"{source}: variant: {exc}") from None
    W = w.get("weights")
    if W is None:
        raise WeightsError(f"{source}: weights: missing")
    if not isinstance(W, dict):
        raise WeightsError(f"{source}: weights: must be a mapping of W_a, W_c, eta, rho, got {type(W).__name__}")
    n = len(sc.obstacles)
    shapes = {"W_a": (5, 2), "W_c": (5, 5), "eta": (n, 2, 2), "rho": (n, 5, 2)}
    arrays = {}
    for k, shp in shapes.items():
        if k not in W:
            raise WeightsError(f"{source}: weights.{k}: missing")
        v = W[k]
        if n == 0 and k in ("eta", "rho") and v == []:
            arrays[k] = np.zeros(shp)
            continue
        arrays[k] = _array(v, shp, f"{source}: weights.{k}")
    out = dict(w)
    out["weights"] = arrays
    out["scenario_obj"] = sc
    out["variant_obj"] = variant
    return out


def load_weights_file(path: str | os.PathLike) -> dict:
    raw = read_bounded(path, MAX_BYTES, WeightsError,
                       too_large="{p}: {size} bytes is too large for a weights file (max {max})",
                       missing="{p}: no such file", directory="{p}: is a directory")
    return load_weights(raw, str(Path(path)))


def diverged_note(metrics) -> str:
    """What a weights file's own metrics say of a training that diverged, or "" (it did not, or
    the file has no metrics): its weights are those it had when it diverged."""
    if not (isinstance(metrics, dict) and metrics.get("diverged") is True):
        return ""
    at = metrics.get("diverged_at")
    at = at if isinstance(at, dict) else {}
    where = f" in phase {at['phase']}, pass {at['iteration']}" if {"phase", "iteration"} <= set(at) else ""
    return f"the training of these weights diverged{where} (its metrics say so); they are the weights it had then"


def policy_from_weights(w: dict, sc: Scenario | None = None) -> PDHPPolicy:
    """The deployed policy of a loaded weights file, on its own scenario or on ``sc``, by the
    lab's rules (``deploy.deploy``): the trained parameters; the file's obstacles paired with the
    scenario's in order when both have as many, else each scenario obstacle takes the eta_o of the
    nearest trained one; a grown obstacle's field moved out (``deploy.RESIZE_GAIN``)."""
    return deploy_weights(w, sc)[0]


def deploy_weights(w: dict, sc: Scenario | None = None) -> tuple[PDHPPolicy, Scenario, str]:
    """(policy, the scene it runs on, note) of ``policy_from_weights``; the scene has the trained
    parameters, and the note says how the obstacles were mapped or shifted (empty if as trained)."""
    t = Trained.from_weights(w)
    target = sc or t.scenario
    policy, run, _, note = deploy(t, target, paired(t.scenario, target))
    return policy, run, note
