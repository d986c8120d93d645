"""A trained policy deployed on another scene: the lab's what-if and the generalization study.

The deployed law (35) is u = sat(W_a^T h(e) + u_r + sum_o eta_o phi_o). Actor-1's W_a does not
depend on the obstacles; eta_o is one 2x2 matrix per *trained* obstacle. On an edited scene
each obstacle needs an eta_o, chosen so:

* an obstacle that comes from a trained one (moved, resized) keeps that obstacle's eta_o
  (``origin[i]`` = its index in the trained scene);
* any other obstacle (added, or a scene loaded later) uses the eta_o of the trained obstacle
  whose centre is nearest to it;
* a policy trained without obstacles (phase 1 only) has no field term, so it drives straight
  through them: the note says so;
* an obstacle grown (or a bigger robot) keeps its eta_o, but its field phi_o moves out by
  RESIZE_GAIN times the growth of the collision ring r + r_o, so that the detour starts early
  enough for the bigger ring; the note says so. A smaller ring keeps the trained field.

Everything that depends on the geometry follows the edited scene: the passing side of phi_o
(D1), the gate of Algorithm 1 l. 27-28, the detection sector, the leader of the (edited) path at
the (edited) v_r. The learner parameters stay the trained ones: the policy is what was trained.
This module imports numpy only.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Optional, Sequence

import numpy as np

from .config import Scenario
from .evaluate import Rollout, obstacle_arrays, rollout_metrics
from .learn import PDHPPolicy, Variant, deployed, uses_field

__all__ = ["Trained", "WhatIfRun", "RESIZE_GAIN", "growths", "paired", "map_obstacles", "deploy", "what_if"]


@dataclass(frozen=True)
class Trained:
    """One seed's trained policy and the scene it was trained on."""

    method: str             # "pdhp" or "cs-rl"
    scenario: Scenario      # what it was trained on
    W_a: np.ndarray         # (5, 2) actor-1
    W_c: np.ndarray         # (5, 5) critic-1 (CS-based RL keeps learning online with it)
    eta: np.ndarray         # (n_trained, 2, 2) sub-actor weights (P-DHP; zeros for CS-based RL)
    variant: Variant
    label: str = ""         # how the lab names it: the preset, or the uploaded file

    @classmethod
    def from_weights(cls, w: dict, label: str = "") -> "Trained":
        """From ``weights.load_weights``' dict (arrays, ``scenario_obj``, ``variant_obj``)."""
        W = w["weights"]
        sc = w["scenario_obj"]
        return cls(w["method"], sc, np.asarray(W["W_a"], float).reshape(5, 2),
                   np.asarray(W["W_c"], float).reshape(5, 5),
                   np.asarray(W["eta"], float).reshape(len(sc.obstacles), 2, 2), w["variant_obj"],
                   label or sc.name)

    @classmethod
    def from_result(cls, method: str, sc: Scenario, w: dict, variant: Optional[Variant],
                    label: str = "") -> "Trained":
        """From one seed's weights of a ``TrainResult`` (``Learner.weights``)."""
        return cls(method, sc, np.asarray(w["W_a"], float).reshape(5, 2), np.asarray(w["W_c"], float).reshape(5, 5),
                   np.asarray(w["eta"], float).reshape(len(sc.obstacles), 2, 2),
                   Variant() if variant is None else variant, label or sc.name)


@dataclass(frozen=True)
class WhatIfRun:
    """The deployed policy on a scene: its rollout and what went into it."""

    scenario: Scenario      # the scene it ran on (the trained parameters)
    rollout: Rollout
    metrics: dict           # evaluate.rollout_metrics of the robot
    mapping: tuple          # per obstacle of the scene: the trained obstacle whose eta_o it uses
    note: str               # one line on how the obstacles were mapped
    seconds: float          # compute time of the rollout [s]
    policy: PDHPPolicy


def paired(trained: Scenario, sc: Scenario) -> Optional[tuple[int, ...]]:
    """The ``origin`` of a scene loaded or swept against a trained one: with as many obstacles,
    obstacle i is trained obstacle i (0, 1, ...); otherwise None (each takes the nearest)."""
    n = len(trained.obstacles)
    return tuple(range(n)) if len(sc.obstacles) == n else None


def map_obstacles(trained: Scenario, sc: Scenario,
                  origin: Optional[Sequence[Optional[int]]] = None) -> tuple[tuple[int, ...], str]:
    """(mapping, note): for each obstacle of ``sc`` the index of the trained obstacle whose
    eta_o it uses; ``origin[i]``, when given and valid, is obstacle i's own trained index."""
    q_t, _ = obstacle_arrays(trained)
    q, _ = obstacle_arrays(sc)
    n_t = len(q_t)
    if not len(q):
        return (), ""
    if n_t == 0:
        return (), "trained without obstacles: the policy has no field term (it does not avoid them)"
    origin = list(origin or ())
    out, borrowed = [], []
    for i in range(len(q)):
        o = origin[i] if i < len(origin) else None
        if o is None or not 0 <= o < n_t:
            o = int(np.argmin(np.linalg.norm(q_t - q[i], axis=1)))
            borrowed.append((i + 1, o + 1))
        out.append(int(o))
    note = ""
    if borrowed:
        note = "; ".join(f"obstacle {i} uses the η of trained obstacle {o}" for i, o in borrowed) + \
            (" (the nearest)" if len(borrowed) == 1 else " (each the nearest)")
    return tuple(out), note


RESIZE_GAIN = 2.5
"""A grown obstacle's field moves out by this many times the growth of its collision ring
r + r_o over the trained one's; a shrunk one keeps the trained field (docs/algorithm.md,
"Deployed on an edited scene")."""


def growths(trained: Scenario, sc: Scenario, mapping: Sequence[int]) -> np.ndarray:
    """Per obstacle of ``sc``: its r + r_o minus that of the trained obstacle whose eta_o it uses
    (``mapping``) [m]; a robot of another radius changes every obstacle's."""
    _, r_t = obstacle_arrays(trained)
    _, r_o = obstacle_arrays(sc)
    if not len(r_o) or not len(r_t):
        return np.zeros(len(r_o))
    return (sc.robot.radius + r_o) - (trained.robot.radius + r_t[list(mapping)])


def _resize_note(grow: np.ndarray, gain: float) -> str:
    moved = [(i, g) for i, g in enumerate(grow) if g > 1e-9]
    if not moved or gain == 0.0:
        return ""
    what = "; ".join(f"obstacle {i + 1}'s by {gain * g:.2f} m" for i, g in moved)
    return ("field of the grown obstacle " if len(moved) == 1 else "fields of the grown obstacles ") + \
        f"moved out ({what}: {gain:g} × how much its r + r_o grew)"


def deploy(t: Trained, sc: Scenario, origin: Optional[Sequence[Optional[int]]] = None,
           resize_gain: float = RESIZE_GAIN) -> tuple[PDHPPolicy, Scenario, tuple, str]:
    """(policy, scene, mapping, note): ``t``'s deployed policy on ``sc`` with the trained
    parameters (module docstring). An obstacle whose collision ring r + r_o is g > 0 larger than
    the trained one's whose eta_o it uses (a bigger obstacle, or a bigger robot) has its field
    phi_o taken resize_gain * g closer to its centre (``PDHPPolicy``'s ``field_shift``): the
    trained detour starts that much earlier. A smaller ring keeps the field of the centre
    distance, as trained (and so more clearance); resize_gain 0: every obstacle as trained."""
    run = replace(sc, params=t.scenario.params)
    mapping, note = map_obstacles(t.scenario, run, origin)
    eta = shift = None
    if uses_field(t.method, t.variant) and run.obstacles and len(t.eta):
        eta = np.asarray(t.eta)[list(mapping)].reshape(1, len(mapping), 2, 2)
        grow = growths(t.scenario, run, mapping)
        shift = float(resize_gain) * np.maximum(grow, 0.0)
        note = "; ".join(x for x in (note, _resize_note(grow, float(resize_gain))) if x)
    if sc.dh != t.scenario.dh:           # (the gains act per step: W_a, eta were learned at their dh)
        note = "; ".join(x for x in (note, f"trained at Δh = {t.scenario.dh:g} s, run at Δh = {sc.dh:g} s: "
                                     "the learned gains act per step of the trained Δh") if x)
    pol = deployed(run, t.method, t.variant, t.W_a.reshape(1, 5, 2), t.W_c.reshape(1, 5, 5), eta,
                   field_shift=shift)
    return pol, run, mapping, note


def what_if(t: Trained, sc: Scenario, origin: Optional[Sequence[Optional[int]]] = None,
            resize_gain: float = RESIZE_GAIN) -> WhatIfRun:
    """Roll ``t``'s deployed policy out on ``sc`` (one robot from the scene's start pose)."""
    t0 = time.perf_counter()
    pol, run, mapping, note = deploy(t, sc, origin, resize_gain)
    ro = pol.rollout(1)
    m = rollout_metrics(run, ro)[0]
    return WhatIfRun(run, ro, m, mapping, note, time.perf_counter() - t0, pol)
