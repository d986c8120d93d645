"""The deployed policy (35) through the kernel: a step from Python and a compiled closed loop.

    u = sat(W_a^T h(e) + u_r + sum_o eta_o phi_o)

with phi_o the robot-frame gradient of the expanded field rotated towards the passing side,
switched off while B_bar_o does not rise (Algorithm 1 l. 27-28) and outside the detection
sector; sat = the input bounds of D7. For CS-based RL (no field term) the actor-critic keeps
learning online during deployment, exactly as in its training passes (Section 4.1.2).

``PDHPPolicy`` is an ``evaluate.Controller`` (``reset(n)``, ``policy(k, p, e)``) and also offers
``rollout(n)``: the whole closed loop of ``evaluate.simulate`` in one compiled call, which
``simulate`` uses when it is handed this policy. This module imports numpy only.
"""
from __future__ import annotations

import time
from typing import Optional

import numpy as np

from ..config import Scenario
from ..evaluate import Rollout, leader_of
from ..paths import Leader
from . import kernel as K
from .setup import LAUNCH_LOCK, consts, leader_array, obstacle_table, pack
from .variant import Variant

__all__ = ["PDHPPolicy", "deployed"]


def uses_field(method: str, variant: Variant) -> bool:
    """Whether ``method`` deploys with the field term sum_o eta_o phi_o of (35): P-DHP, and
    CS-based RL with obstacle features (Variant.cs_features = "field")."""
    return method == "pdhp" or (method == "cs-rl" and variant.cs_features == "field")


def deployed(sc: Scenario, method: str, variant: Variant, W_a, W_c, eta,
             lead: Optional[Leader] = None, field_shift=None) -> "PDHPPolicy":
    """The deployed policy of ``method`` from its weights: P-DHP and the obstacle-aware CS-based
    RL by (35) with eta and frozen weights; the paper's CS-based RL (features tanh(e) only) with
    W_c, learning online as it drives. ``field_shift``: ``PDHPPolicy``'s."""
    field = uses_field(method, variant)
    online = method == "cs-rl" and not field
    return PDHPPolicy(sc, W_a, W_c if online else None, eta if field else None, method, variant,
                      learn_online=online, lead=lead, field_shift=field_shift)


class PDHPPolicy:
    """The deployed policy (35) for one robot or a batch (weights (M, ...) with M = 1 or n)."""

    def __init__(self, sc: Scenario, W_a, W_c=None, eta=None, method: str = "pdhp",
                 variant: Variant = Variant(), learn_online: bool = False, lead: Optional[Leader] = None,
                 field_shift=None):
        """``lead``: the scenario's sampled leader, if the caller has it already (``leader_of(sc)``).
        ``field_shift`` (n_obs,) [m]: per obstacle, how much closer to its centre phi_o and G are
        taken (``deploy``: resize_gain times the growth of a grown obstacle's r + r_o; None: 0,
        the field of the centre distance, as in training)."""
        self.sc = sc
        self.name = method
        self.variant = variant
        self.lead = leader_of(sc) if lead is None else lead
        self.n_obs = len(sc.obstacles)
        self.obs = obstacle_table(sc, variant)
        if field_shift is not None:
            shift = np.asarray(field_shift, dtype=float).reshape(-1)
            if len(shift) != self.n_obs or not np.all(np.isfinite(shift)):
                raise ValueError(f"field_shift needs {self.n_obs} finite values, got {shift.tolist()}")
            self.obs[:, K.O_SHIFT] = shift
        self.cv = pack(consts(sc, variant, method))
        self.lead_k = leader_array(self.lead)
        self.W_a0 = np.array(W_a, dtype=float).reshape(-1, 5, 2)
        m = len(self.W_a0)
        self.learn_online = bool(learn_online and W_c is not None)
        self.W_c0 = (np.zeros((m, 5, 5)) if W_c is None
                     else np.array(W_c, dtype=float).reshape(-1, 5, 5))
        self.use_field = eta is not None and self.n_obs > 0
        self.eta0 = (np.array(eta, dtype=float).reshape(-1, self.n_obs, 2, 2) if self.use_field
                     else np.zeros((m, self.n_obs, 2, 2)))
        for name, a in (("W_c", self.W_c0), ("eta", self.eta0)):
            if len(a) != m:
                raise ValueError(f"W_a holds {m} weight sets but {name} holds {len(a)}")

    def _per_robot(self, a: np.ndarray, n: int) -> np.ndarray:
        if len(a) not in (1, n):
            raise ValueError(f"policy holds {len(a)} weight sets, cannot roll out {n} robots")
        return np.array(np.broadcast_to(a, (n,) + a.shape[1:]), order="C")

    # -- evaluate.Controller ------------------------------------------------------
    def reset(self, n: int) -> None:
        """n robots from p(0): their weights (the policy's, one copy each: CS-based RL learns online)
        and the gate state of Algorithm 1 l. 27-28, one row of ``kernel.robot_views`` per robot."""
        nn = self.n_obs
        self._R = np.zeros((n, K.robot_width(nn)))
        self._R[:, :10] = self._per_robot(self.W_a0, n).reshape(n, 10)
        self._R[:, 10:35] = self._per_robot(self.W_c0, n).reshape(n, 25)
        self._R[:, 35:35 + 4 * nn] = self._per_robot(self.eta0, n).reshape(n, 4 * nn)
        self._mode = (1 if self.use_field else 0) | (2 if self.learn_online else 0)

    @property
    def W_a(self) -> np.ndarray:
        """The robots' current W_a (n, 5, 2) (a view: CS-based RL changes it online)."""
        return self._R[:, :10].reshape(-1, 5, 2)

    @property
    def W_c(self) -> np.ndarray:
        return self._R[:, 10:35].reshape(-1, 5, 5)

    def __call__(self, k: int, p: np.ndarray, e: np.ndarray) -> np.ndarray:
        """u(k) (n, 2) for the states p and errors e (n, 5) after ``reset(n)``."""
        return K.policy_step(k, np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(e, dtype=float),
                             self._R, self.lead_k, self.cv, self.obs, self._mode, np.empty((len(p), 2)))

    # -- the compiled closed loop ------------------------------------------------
    def rollout(self, n: int = 1, lead: Optional[Leader] = None, keep: Optional[int] = None) -> Rollout:
        """``evaluate.simulate(sc, self, n)`` in one compiled call: n robots from the robot's p(0),
        the first ``keep`` of them (None: all) stored in the arrays; the metrics of every robot
        are computed in the loop (``Rollout.stats``, read by ``evaluate.rollout_metrics``)."""
        lead_k = self.lead_k if lead is None or lead is self.lead else leader_array(lead)
        Kp = len(lead_k) - 1
        M = n if keep is None else max(0, min(int(keep), n))
        W_a, W_c, eta = self.W_a0, self.W_c0, self.eta0
        if len(W_a) not in (1, n):
            raise ValueError(f"policy holds {len(W_a)} weight sets, cannot roll out {n} robots")
        P = np.empty((Kp + 1, M, 5))
        E = np.empty((Kp + 1, M, 5))
        U = np.zeros((Kp, M, 2))
        met = np.empty((n, K.ROLL_COLS))
        q_end = np.empty((n, 2))
        p0 = np.asarray(self.sc.robot.p0, dtype=float)
        with LAUNCH_LOCK:
            t0 = time.perf_counter()
            K.rollout(p0, lead_k, self.cv, self.obs, W_a, W_c, eta, self.use_field, self.learn_online,
                      P, E, U, met, q_end)
            dt = time.perf_counter() - t0
        return Rollout(p=P, e=E, u=U, step_time_s=np.full(Kp, dt / max(Kp, 1)),
                       diverged=met[:, K.R_DIVERGED] > 0, stats=met, q_end=q_end)

    def parts(self, ro: Rollout, j: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u_bar, field, u) of robot j of a rollout of this policy, each (K, 2) [m/s^2, rad/s^2]:
        actor-1's input W_a^T h(e) + u_r (25), the field term sum_o eta_o phi_o before its bound,
        and the applied input (35), which is their sum bounded by D7. CS-based RL (it learns
        online) and a policy without a field term: u_bar = u, no field term."""
        U = np.asarray(ro.u)[:, j, :]
        if self.learn_online or not self.use_field:
            return np.array(U), np.zeros_like(U), np.array(U)
        P = np.ascontiguousarray(np.asarray(ro.p)[:, j, :], dtype=float)
        E = np.ascontiguousarray(np.asarray(ro.e)[:, j, :], dtype=float)
        m = 0 if len(self.W_a0) == 1 else j
        ubar, field = np.empty((len(U), 2)), np.empty((len(U), 2))
        K.input_parts(self.lead_k, self.cv, self.obs, np.ascontiguousarray(self.W_a0[m]),
                      np.ascontiguousarray(self.eta0[m]), True, P, E, ubar, field)
        return ubar, field, np.array(U)
