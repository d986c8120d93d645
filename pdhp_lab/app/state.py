"""The lab's vocabulary: its states, mouse modes, the parts of the view that can be dirty,
pacing and timing constants, and the immutable records it shows (no viser, no threads).

``Part`` and ``Mode`` are string enums: ``Part("traj")`` raises on a typo (``Session.mark``
converts every name it gets), and a member compares equal to its string, so tests and
older callers that say ``"traj"`` or ``"Draw path"`` keep working.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Literal, Optional

import numpy as np

from ..config import Scenario
from ..learn import Status
from ..scenario_io import parse_scenario, scenario_to_dict

__all__ = ["State", "BUSY", "Mode", "MODES", "Part", "PACES", "DEFAULT_PACE", "Evaluation", "Kept",
           "RestoreOffer", "WhatIf", "validated", "ground_hit"]

State = Status                 # the lab's run states are the trainer's
BUSY: tuple[str, ...] = ("training", "paused")


def busy_reason(state: str) -> str:
    """Why an action is refused in a BUSY state, as the status line shows it."""
    return "training is paused" if state == "paused" else "training is running"


class Mode(StrEnum):
    """What a click on the ground does."""

    ORBIT = "Orbit / select"
    ADD = "Add obstacle"
    DRAW = "Draw path"


MODES = tuple(Mode)


class Part(StrEnum):
    """A part of the view to redraw (``Session.mark``); the renderer and the panel read them."""

    SCENARIO = "scenario"      # path, robot, obstacles, detection sector (and the panel's fields)
    OBSTACLES = "obstacles"    # the obstacles' nodes (selection, lock)
    FRAME = "frame"            # re-frame the camera on the scenario
    TRAJ = "traj"              # passes of the run, nominal e_bar, the MPC's live trajectory
    BUNDLE = "bundle"          # final runs of every seed
    REPLAY = "replay"          # the replayed robot and its trace
    REPLAY_GUI = "replay_gui"  # the replay slider
    DRAFT = "draft"            # the draw-path preview
    GUI = "gui"                # status line, buttons, message
    SYNC = "sync"              # put every input widget back to the scenario's values
    PLOTS = "plots"            # the live curves
    METRICS = "metrics"        # the metrics table
    COMPARE = "compare"        # the kept results of each method
    WHATIF = "whatif"          # the deployed policy on the edited scene
    SWEEP = "sweep"            # the sweep tab (heatmap, cells)


# Parts drawn at most every SCENE_MIN_S while training (renderer)
THROTTLED = frozenset((Part.TRAJ, Part.PLOTS))

PACES = {                     # iterations per second (None: as fast as possible)
    "1 iteration/s": 1.0,
    "2 iterations/s": 2.0,
    "4 iterations/s": 4.0,
    "10 iterations/s": 10.0,
    "as fast as possible": None,
}
DEFAULT_PACE = "4 iterations/s"
AUTOSAVE_DEBOUNCE_S = 0.2     # the autosave thread coalesces changes this close together
MAX_TRAJ_POINTS = 300         # each kept pass is drawn with at most this many points


@dataclass(frozen=True)
class Evaluation:
    """A result shown in the lab: a training run, an uploaded policy or an MPC run."""

    kind: Literal["training", "upload", "mpc"]
    status: str
    method: str
    seeds: tuple
    metrics: list          # per seed dicts (evaluate.rollout_metrics + learner extras)
    weights: list          # per seed weights documents (files.weights_document)
    rollout: object        # evaluate.Rollout or None
    source: str = ""       # file name for uploads
    scenario: Optional[Scenario] = None    # what it was trained / evaluated on
    run: int = 0           # the lab's run number (shown in the metrics panel)
    live: bool = False     # trained by "retrain on change" (unpaced), not by Train
    trained_on: str = ""   # an upload deployed on a scene other than its own: the name of its own


@dataclass(frozen=True)
class Kept:
    """The last result of one method, kept for comparison in the scene."""

    method: str
    q: np.ndarray          # (n, 2) positions of the shown run [m] (downsampled)
    metrics: dict          # its evaluate.rollout_metrics (+ solver statistics for an MPC)
    scenario: Scenario     # what it ran on: stale once the lab's scenario differs
    source: str            # "run" or the uploaded file's name
    run: int = 0           # the lab's run number of the result it was kept from
    trained_on: str = ""   # an upload trained on another scene: that scene's name ("": this one)
    seeds: int = 1         # seeds of the run; the row is the first successful one's (``seed``)
    seed: Optional[int] = None   # (the first seed's when none succeeded: ``any_success`` False)
    any_success: bool = True


@dataclass(frozen=True)
class WhatIf:
    """The deployed policy of the shown result, re-simulated on the edited scene."""

    scenario: Scenario     # the edited scene it ran on
    trained_on: str        # what the policy was trained on ("single-obstacle", "weights.json", ...)
    metrics: dict          # evaluate.rollout_metrics of the rollout
    p: np.ndarray          # (K+1, 3) poses x, y, theta [m, m, rad]
    mapping: tuple         # per obstacle of the edited scene: index of the trained obstacle whose eta it uses
    note: str              # one line on how the obstacles were mapped
    seconds: float         # compute time of the rollout [s]
    committed: bool        # an applied edit (False: a preview while an obstacle is dragged)
    number: int = 0        # counts the what-ifs of the lab (shown in the panel)
    requested_at: float = 0.0   # time.perf_counter() of the edit it answers


@dataclass(frozen=True)
class RestoreOffer:
    """An autosave found at start, waiting for the user's choice."""

    scenario: Optional[Scenario]
    weights: Optional[dict]        # load_weights' dict
    saved_at: str                  # local time of the newest autosaved file


def ground_hit(origin, direction) -> Optional[tuple[float, float]]:
    """Intersection of a click ray with the ground plane z = 0."""
    o = np.asarray(origin, float)
    d = np.asarray(direction, float)
    if d[2] >= -1e-9:
        return None
    t = -o[2] / d[2]
    if t <= 0:
        return None
    p = o + t * d
    return float(p[0]), float(p[1])


def validated(sc: Scenario) -> Scenario:
    """Run the same checks as a YAML file gets (raises ScenarioError)."""
    return parse_scenario(scenario_to_dict(sc), "scenario")
