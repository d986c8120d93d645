"""Autosave: the current scenario and the last trained weights, per user.

Files live in ``$PDHP_LAB_DATA`` if set, else ``$XDG_DATA_HOME/pdhp-lab``, else
``~/.local/share/pdhp-lab``:

    scenario.yaml      the scenario as last edited (the YAML schema of docs/scenario.md)
    weights.json       the weights of the last finished training (weights.py format)

Every write goes to a temporary file in the same folder and is renamed over
the old one (atomic on POSIX), so a crash never leaves half a file. Loading
never raises: a damaged autosave is reported and ignored.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

from .atomic import write_atomic
from .config import Scenario
from .scenario_io import ScenarioError, dumps_scenario, loads_scenario

__all__ = ["data_dir", "save_scenario_autosave", "save_weights_autosave", "load_autosave", "clear_autosave"]

SCENARIO_FILE = "scenario.yaml"
WEIGHTS_FILE = "weights.json"


def data_dir() -> Path:
    env = os.environ.get("PDHP_LAB_DATA")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_DATA_HOME")
    return (Path(xdg) if xdg else Path.home() / ".local" / "share") / "pdhp-lab"


def _atomic_write(name: str, text: str) -> Path:
    d = data_dir()
    d.mkdir(parents=True, exist_ok=True)
    return write_atomic(d / name, text)


def save_scenario_autosave(sc: Scenario) -> Path:
    return _atomic_write(SCENARIO_FILE, dumps_scenario(sc))


def save_weights_autosave(weights: dict) -> Path:
    from .weights import weights_to_json

    return _atomic_write(WEIGHTS_FILE, weights_to_json(weights))


def load_autosave() -> tuple[Optional[Scenario], Optional[dict], list[str]]:
    """(scenario or None, loaded weights dict or None, messages about damaged files)."""
    from .weights import WeightsError, load_weights_file

    d = data_dir()
    msgs: list[str] = []
    sc = w = None
    f = d / SCENARIO_FILE
    if f.is_file():
        try:
            sc = loads_scenario(f.read_bytes(), str(f))
        except (ScenarioError, OSError) as exc:
            msgs.append(f"autosaved scenario ignored: {exc}")
    f = d / WEIGHTS_FILE
    if f.is_file():
        try:
            w = load_weights_file(f)
        except (WeightsError, OSError) as exc:
            msgs.append(f"autosaved weights ignored: {exc}")
    return sc, w, msgs


def clear_autosave() -> None:
    for name in (SCENARIO_FILE, WEIGHTS_FILE):
        try:
            (data_dir() / name).unlink()
        except FileNotFoundError:
            pass
