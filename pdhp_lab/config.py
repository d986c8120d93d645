"""Scenario and learner configuration as frozen dataclasses.

The world (robot, path, obstacles, speed, sampling) is kept apart from the
learner's hyperparameters (``Params``, Section 4.1.1). Defaults are the
paper's values. YAML only fills these in (see ``scenario_io``); this module
imports no YAML and no UI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from .paths import LinePath, Path

__all__ = ["Robot", "Obstacle", "Params", "Scenario", "METHODS", "replace"]

METHODS = ("pdhp", "cs-rl", "mpc-lc", "mpc-dc")   # learners, then the MPC baselines (methods.METHODS has
#                                                   their labels; the same keys)


@dataclass(frozen=True)
class Robot:
    """The wheeled robot: radius of its enclosing circle and initial state p(0)."""

    radius: float = 1.0   # r [m]
    x: float = 0.0        # [m]
    y: float = -1.0       # [m]
    theta: float = 0.0    # heading [rad]
    v: float = 0.0        # linear speed [m/s]
    omega: float = 0.0    # turn rate [rad/s]

    @property
    def p0(self) -> tuple[float, float, float, float, float]:
        return (self.x, self.y, self.theta, self.v, self.omega)


@dataclass(frozen=True)
class Obstacle:
    """A circular obstacle: centre q_o and radius r_o."""

    x: float        # [m]
    y: float        # [m]
    radius: float   # r_o [m]


@dataclass(frozen=True)
class Params:
    """Learner hyperparameters; defaults are Section 4.1.1 of the paper."""

    gamma: float = 0.95                                   # discount factor
    Q1: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)     # diag of Q_1 (phase-1 state weight)
    R1: tuple[float, ...] = (0.01, 0.01)                  # diag of R_1 (phase-1 input weight)
    Q2: tuple[float, ...] = (0.001,) * 5                  # diag of Q_2 (deviation from nominal)
    R2: tuple[float, ...] = (0.001, 0.001)                # diag of R_2 (avoidance input)
    mu: float = 1.0                                       # weight of B_o in r_2
    mu_c: float = 0.001                                   # weight of W_c in the sub-critic (28)
    alpha_a: float = 0.2                                  # actor-1 learning rate (27)
    alpha_c: float = 0.4                                  # critic-1 learning rate (24)
    beta_a: float = 0.4                                   # sub-actor learning rate (34)
    beta_c: float = 0.4                                   # sub-critic learning rate (30)
    kappa_o: float = 5.5                                  # gain of B_o (11)
    kappa_bar_o: float = 600.0                            # gain of expanded B-bar_o (37)
    delta_o: float = 1.5                                  # relaxation distance of B_o (36) [m]
    delta_bar_o: float = 5.0                              # relaxation distance of B-bar_o [m]
    r_d: float = 6.0                                      # detection radius (Assumption 1) [m]
    detect_half_angle_deg: float = 75.0                   # half-angle of the detection sector [deg] (D16)
    max_iter_phase1: int = 30                             # maximum phase-1 iterations (passes)
    max_iter_phase2: int = 30                             # maximum phase-2 iterations (passes)
    eps1: float = 1e-3                                    # relative-change tolerance on J_r1
    eps2: float = 1e-3                                    # relative-change tolerance on J_r2
    init_scale: float = 0.1                               # weights ~ U(-init_scale, init_scale)
    seed: int = 0                                         # seed of the first random initialisation

    def __post_init__(self):
        # Q1 ... R2 given as one number mean that number times the identity (as in a scenario
        # file); a list or an array becomes a tuple (the dataclass stays hashable and comparable)
        for name, n in (("Q1", 5), ("R1", 2), ("Q2", 5), ("R2", 2)):
            v = getattr(self, name)
            if hasattr(v, "tolist"):                   # numpy: a scalar, a 0-d or a 1-d array
                v = v.tolist()
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                object.__setattr__(self, name, (float(v),) * n)
            elif isinstance(v, list):
                if any(isinstance(x, (list, tuple)) for x in v):
                    raise ValueError(f"Params.{name}: one number or a list of {n} numbers (the diagonal), "
                                     f"got a nested list")
                object.__setattr__(self, name, tuple(v))

    def matrices(self):
        """Q1, R1, Q2, R2 as diagonal numpy matrices."""
        import numpy as np

        return tuple(np.diag(np.asarray(v, dtype=float)) for v in (self.Q1, self.R1, self.Q2, self.R2))


@dataclass(frozen=True)
class Scenario:
    """A world to learn in, plus the learner parameters used on it."""

    name: str = "untitled"
    description: str = ""
    dh: float = 0.05                    # sampling interval Delta h [s]
    v_r: float = 1.0                    # leader speed [m/s]
    robot: Robot = field(default_factory=Robot)
    path: Path = field(default_factory=LinePath)
    obstacles: tuple[Obstacle, ...] = ()
    params: Params = field(default_factory=Params)

    @property
    def steps(self) -> int:
        """K: leader steps along the whole path."""
        return int(math.floor(self.path.length / (self.v_r * self.dh) + 1e-9))

    def with_params(self, **changes) -> "Scenario":
        return replace(self, params=replace(self.params, **changes))


def field_names(cls) -> list[str]:
    return [f.name for f in fields(cls)]
