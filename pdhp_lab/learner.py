"""P-DHP (Section 3, Algorithm 1) and the CS-based RL baseline, batched over seeds.

Shapes (N seeds, n obstacles): e (N, 5), W_a (N, 5, 2), W_c (N, 5, 5),
eta (N, n, 2, 2), rho (N, n, 5, 2). Every seed is independent: its weights
are drawn from its own ``numpy.random.default_rng(seed)`` and no quantity
mixes seeds, so seed k of a batch equals seed k run alone.

Phase 1 (eqs. 13-17, 22-27), one iteration = one pass of K steps along the
path in the error model (6), weights updated online at every step and
carried over to the next pass (NOTES 10):
  critic-1  lam     = W_c^T h(e_bar)                                  (22)
  target    lam_d   = 2 Q1 e_bar + gamma grad_f^T lam(k+1)            (23)
  actor-1   u_bar   = W_a^T h(e_bar) + u_r          (feed-forward u_r, NOTES 4)   (25)
  target    u_d     = -1/2 gamma R1^-1 grad_g^T lam(k+1) + u_r        (26)
  updates   W -= alpha dE/dW with E = ||.||^2                         (24), (27)

Phase 1 uses normalised steps W -= 2 alpha h (.)^T / (1 + |h|^2) by default
(``Variant.phase1_nlms``; the literal step diverges for 4/20 seeds at
v_r = 1.3 and 11/20 at 1.6 on three-obstacles).

Phase 2 (eqs. 18-21, 28-35), W_a and W_c frozen, one sub-critic/sub-actor per
obstacle; the potential-field feature of obstacle o is
  phi_o = R(b_o) R(theta)^T grad B_bar_o(q)   (robot frame, NOTES 3; R(b_o) rotates
          towards the passing side chosen from the obstacle's offset to the path,
          left when head-on, |b_o| = side_bias_deg, NOTES 11)
switched off outside the detection sector (Assumption 1) and while B_bar_o
does not increase (Algorithm 1, lines 27-28, read per step on B_bar_o):
  sub-critic  lam_o = mu_c W_c^T h(e) + rho_o psi_o,  rho_o in R^{5x2}     (28), NOTES 2
              (psi_o = phi_o; NLMS step beta_c / (1 + |psi_o|^2))
  target      lam_o^d = 2 Q2 (e - e_bar) + mu (dq/de)^T grad B_o(q) + gamma grad_f^T lam_o(k+1)   (29)
              (B_o with support r + r_o + critic_margin, 2 m by default)
  policy      u = sat(W_a^T h(e) + u_r + sum_o eta_o phi_o)                  (31), (35)
  sub-actor   eps_o = 2 R2 eta_o phi_o,  eps_o^d = -gamma grad_g^T lam_o(k+1)  (32)-(34)
              (NLMS step in control units at beta_a * actor_rate_scale:
               eta_o -= beta_a c (eta_o phi_o - eps_d / 2 R2) phi_o^T / (1 + |phi_o|^2);
               eta_o(0) = -eta_prior I + U(-s, s); u clipped to u_max in phase 2 and deployment)

CS-based RL (Section 4.1.2): phase 1's structure on the world with
obstacles, mu B_o added to the stage cost (its costate term
mu (dq/de)^T grad B_o in the critic target), no field term in the policy.

A few seeds (N <= SCALAR_MAX_SEEDS) run the same passes in plain Python floats, seed after seed
(``_scalar``, ``Learner(fast=...)``), equal to the batched passes to rounding; the batched numpy
code is used for more seeds, for the few Variant values ``_scalar.unsupported`` names, and with
``fast=False``.

docs/algorithm.md and docs/learner-findings.md record every reading and its measured evidence.
This module imports numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional, Sequence

import numpy as np

from . import _scalar
from .config import Scenario
from .evaluate import leader_of, obstacle_arrays, rollout_metrics, simulate
from .fields import barrier_field, detected, effective_delta_o, expanded_field
from .model import dq_de, error_step, jac_f, jac_g, position_from_error, tracking_error

__all__ = ["Learner", "PassResult", "Variant", "PDHPPolicy", "init_weights", "W_MAX", "POLL_STEPS",
           "SCALAR_MAX_SEEDS"]

POLL_STEPS = 100       # the trainer's pause/stop is polled every this many steps
SCALAR_MAX_SEEDS = 6   # up to this many seeds train on the scalar path by default. Measured, single-obstacle,
#                        30 + 30 passes: 1 / 2 / 4 / 6 / 8 seeds 0.44 / 0.89 / 1.97 / 2.55 / 3.48 s scalar,
#                        3.5 / 3.7 / 4.8 / 3.8 / 3.7 s batched (the batched cost barely grows with N);
#                        three-obstacles, 10 + 10 passes: 6 seeds 1.79 s scalar vs 2.03 s batched,
#                        8 seeds 2.40 vs 2.11 s (benchmarks/seed_scaling.py, docs/algorithm.md "Speed")
W_MAX = 1e6            # |weight| beyond this counts as divergence
E_MAX = 1e3            # |e| beyond this counts as divergence


@dataclass(frozen=True)
class Variant:
    """Readings of the paper where it is ambiguous (docs/algorithm.md, docs/learner-findings.md).

    Every field's default is the chosen reading; ``Variant.literal()`` is the
    closest transcription of the printed equations.
    """

    literal_error_model: bool = False   # keep the printed "+ v(k)" of eq. (6) (NOTES 1)
    feedforward_ur: bool = True         # u = W_a^T h + u_r (NOTES 4)
    activation: str = "tanh"            # h_a = h_c element-wise: "tanh" or "linear" (NOTES 5)
    critic_field: str = "expanded"      # feature of rho_o in (28): "expanded" B_bar_o or "tight" B_o
    side: str = "offset"                # passing side: "offset" (away from the obstacle's offset to the
    #                                     path, left when head-on) or "none" (symmetric field, literal)
    side_bias_deg: float = 70.0         # rotate phi_o by this angle towards the passing side (0 = literal)
    switch_off: str = "step"            # Algorithm 1 l. 27-28: "step" (literal: off while B_bar_o does not
    #                                     increase), "latch" (stays off until B_bar_o = 0), "none" (never)
    normalized_phase2: bool = True      # normalised LMS step for rho_o (False: the literal gradient of E_c,o)
    actor_nlms: bool = True             # normalised LMS step for eta_o in control units (False: literal gradient of E_a,o)
    actor_rate_scale: float = 0.0025    # NLMS actor rate = beta_a * this (beta_a = 0.4 -> 0.001; 1.0 = NLMS at beta_a)
    actor_update: str = "online"        # "online": eta_o updated every step (34); "pass": one regularised
    #                                     least-squares step of (33) per pass (iteration i -> i+1 of (21))
    critic_margin: float = 2.0          # extra support [m] of B_o in r_2 / (29) (and CS-RL's cost); 0 = literal
    u_max: Optional[tuple] = (4.0, 8.0) # (|a_v|, |a_omega|) bounds [m/s^2, rad/s^2], see u_max_mode; None = literal
    u_max_mode: str = "total"           # what u_max bounds: "field" (sum_o eta_o phi_o) or "total" (the applied
    #                                     u in phase 2 and deployment; phase 1 and e_bar stay unbounded)
    full_target: bool = False           # add the policy's (du/de)^T terms to the DHP critic target (NOTES 6)
    eta_prior: float = 8.0              # eta_o(0) = -eta_prior I + U(-s, s) (0 = the paper's uniform init)
    cs_field: str = "tight"             # CS-based RL shaping cost mu B: "tight" B_o (+ critic_margin) or
    #                                     "expanded" B_bar_o (kappa_bar_o, r_d)
    cs_side: bool = True                # CS-based RL: rotate grad B in its critic target towards the passing
    #                                     side (side, side_bias_deg), the same symmetry break as P-DHP's phi_o
    stop_patience: int = 2              # a phase stops once |dJ_r| <= eps |J_r| on this many consecutive passes (1 = literal)
    phase1_nlms: bool = True            # phase 1 / CS-RL: steps (24), (27) divided by 1 + |h|^2 (False: literal)

    def __post_init__(self):
        if self.u_max is not None:
            object.__setattr__(self, "u_max", tuple(float(x) for x in self.u_max))

    @classmethod
    def literal(cls) -> "Variant":
        return cls(critic_field="tight", side="none", side_bias_deg=0.0, switch_off="step",
                   normalized_phase2=False, actor_nlms=False, actor_rate_scale=1.0, actor_update="online",
                   critic_margin=0.0,
                   u_max=None, full_target=False, eta_prior=0.0, phase1_nlms=False, stop_patience=1)


def _act(name: str):
    if name == "tanh":
        return np.tanh, lambda h: 1.0 - h * h
    if name == "linear":
        return (lambda x: x), (lambda h: np.ones_like(h))
    raise ValueError(f"unknown activation {name!r}")


def init_weights(seed: int, n_obs: int, scale: float) -> dict:
    """Uniform U(-scale, scale) initial weights of one seed (Section 4.1.1)."""
    rng = np.random.default_rng(seed)
    return {
        "W_a": rng.uniform(-scale, scale, (5, 2)),
        "W_c": rng.uniform(-scale, scale, (5, 5)),
        "eta": rng.uniform(-scale, scale, (n_obs, 2, 2)),
        "rho": rng.uniform(-scale, scale, (n_obs, 5, 2)),
    }


@dataclass
class PassResult:
    """One pass (iteration), per seed."""

    J: np.ndarray                       # (N,) J_r of the pass
    q: np.ndarray                       # (K+1, N, 2)
    q_nominal: Optional[np.ndarray]     # (K+1, N, 2) or None
    eta: Optional[np.ndarray]           # (N, n, 2, 2) or None
    clearance: np.ndarray               # (N,)
    diverged: np.ndarray                # (N,) bool


def _jac_template(N: int, dh: float, literal: bool) -> np.ndarray:
    """grad f (N, 5, 5) with its state-independent entries set; the loops fill the rest."""
    J = np.zeros((N, 5, 5))
    J[:, np.arange(5), np.arange(5)] = 1.0
    J[:, 0, 3] = dh
    J[:, 2, 4] = dh
    if literal:
        J[:, 1, 3] = -dh
    return J


def _model_step(e, u, vr: float, omr: float, ur, dh: float, literal: bool, J: np.ndarray) -> np.ndarray:
    """e(k+1) of the error model (6) for e (N, 5), u (N, 2), sharing the trigonometry with
    grad f, whose state-dependent entries are written into J (from ``_jac_template``).
    The same formulas as ``model.error_step`` / ``model.jac_f`` (checked by the FD tests)."""
    ex, ey, eth, ev, eom = e.T
    c, s = np.cos(eth), np.sin(eth)
    om = omr - eom
    rate = np.empty((len(e), 5))
    rate[:, 0] = om * ey + ev + (vr * c - vr)
    rate[:, 1] = vr * s - om * ex
    if literal:
        rate[:, 1] += vr - ev
    rate[:, 2] = eom
    rate[:, 3:] = ur - u
    dom = dh * om
    J[:, 0, 1] = dom
    J[:, 1, 0] = -dom
    J[:, 0, 2] = (-dh * vr) * s
    J[:, 1, 2] = (dh * vr) * c
    J[:, 0, 4] = -dh * ey
    J[:, 1, 4] = dh * ex
    return e + dh * rate


def _discounted_sum(r: np.ndarray, gamma: float) -> np.ndarray:
    """J_r = sum_k J(k) with J(k) = r(k) + gamma J(k+1), r (K, N) -> (N,).

    One seed: the same recursion in Python floats (the same IEEE operations, so the
    same bits, without numpy's per-call overhead on (1,) arrays)."""
    if r.ndim == 2 and r.shape[1] == 1:
        acc = total = 0.0
        for x in reversed(r[:, 0].tolist()):
            acc = x + gamma * acc
            total += acc
        return np.array([total])
    acc = np.zeros(r.shape[1:])
    total = np.zeros(r.shape[1:])
    for k in range(r.shape[0] - 1, -1, -1):
        acc = r[k] + gamma * acc
        total += acc
    return total


def _side_signs(sc: Scenario, q_o: np.ndarray, r_o: np.ndarray, r: float) -> np.ndarray:
    """Passing side per obstacle: +1 left, -1 right of the path direction.

    An obstacle whose centre lies left of the path (closest point) is passed on
    the right and vice versa; a head-on obstacle (offset below 1 mm) on the left.
    """
    if not len(q_o):
        return np.zeros(0)
    s, pt, _ = sc.path.closest(q_o)
    s = np.atleast_1d(s)
    pt = np.atleast_2d(pt)
    _, heading, _ = sc.path.sample(s)
    t = np.stack([np.cos(heading), np.sin(heading)], -1)
    off = t[:, 0] * (q_o[:, 1] - pt[:, 1]) - t[:, 1] * (q_o[:, 0] - pt[:, 0])   # > 0: obstacle left
    return np.where(off > 1e-3, -1.0, 1.0)


class _Fields:
    """Obstacle fields in one place, batched over seeds."""

    def __init__(self, sc: Scenario, variant: Variant):
        P = sc.params
        self.q_o, self.r_o = obstacle_arrays(sc)
        self.n = len(self.r_o)
        self.r = sc.robot.radius
        self.P = P
        self.half = np.deg2rad(P.detect_half_angle_deg)
        self.variant = variant
        # rotation of phi_o towards the passing side: passing left means the
        # obstacle must appear to the right, i.e. rotate phi_o clockwise
        sign = _side_signs(sc, self.q_o, self.r_o, self.r) if variant.side == "offset" else np.ones(self.n)
        self.side = sign
        b = -np.deg2rad(variant.side_bias_deg) * sign                       # (n,)
        self.rot = np.stack([np.stack([np.cos(b), -np.sin(b)], -1),
                             np.stack([np.sin(b), np.cos(b)], -1)], -2)      # (n, 2, 2)
        self.rotate = bool(variant.side_bias_deg) and self.n > 0
        self.margin = float(variant.critic_margin)
        self._cb, self._sb = np.cos(b), np.sin(b)
        self._eb = np.exp(1j * b)
        self._zo = self.q_o[:, 0] + 1j * self.q_o[:, 1]
        self._cos_half = np.cos(self.half)
        self._pc = None
        self._profile_consts()

    def policy_feature(self, p):
        """B_bar_o (N, n) and phi_o (N, n, 2): robot-frame grad of the expanded field,
        rotated towards the passing side, zero outside the detection sector."""
        P = self.P
        Bb, gBb = expanded_field(p[..., :2], self.q_o, P.r_d, P.kappa_bar_o, P.delta_bar_o)
        th = p[..., 2][..., None]
        c, s = np.cos(th), np.sin(th)
        phi = np.stack([c * gBb[..., 0] + s * gBb[..., 1], -s * gBb[..., 0] + c * gBb[..., 1]], -1)
        if self.rotate:
            phi = np.einsum("oij,...oj->...oi", self.rot, phi)
        seen = detected(p, self.q_o, P.r_d, self.half)
        return Bb, phi * seen[..., None]

    def gate(self, Bb, Bb_prev, off):
        """Algorithm 1, lines 27-28: the field term is on while B_bar_o increases.
        "latch": once it stops increasing it stays off until the robot leaves the
        field (B_bar_o = 0). Returns (on, off) masks (N, n)."""
        rising = Bb > Bb_prev
        if self.variant.switch_off == "step":
            return rising, off
        if self.variant.switch_off == "none":
            return Bb > 0, off
        off = (off | (~rising & (Bb_prev > 0))) & (Bb > 0)
        return rising & ~off, off

    def tight(self, q):
        """B_o^r (N, n) and its gradient (N, n, 2) (eqs. 11, 36), support r + r_o + margin."""
        P = self.P
        return barrier_field(q, self.q_o, self.r_o + self.margin, self.r, P.kappa_o, P.delta_o)

    def cs_cost(self, q):
        """CS-based RL: shaping cost sum_o B (N,) and the gradient used in its critic
        target (N, 2): sum_o grad B_o, rotated towards the passing side if ``cs_side``."""
        V, P = self.variant, self.P
        if V.cs_field == "expanded":
            B, gB = expanded_field(q, self.q_o, P.r_d, P.kappa_bar_o, P.delta_bar_o)
        else:
            B, gB = self.tight(q)
        if V.cs_side and self.rotate:
            gB = np.einsum("oij,noj->noi", self.rot, gB)
        return B.sum(-1), gB.sum(1)

    # -- specialised evaluation of both fields for the learner's inner loop -------
    def _profile_consts(self):
        """Stacked radial profiles [expanded (37) | tight (11)+margin] as (2n,) constants."""
        if getattr(self, "_pc", None) is not None:
            return self._pc
        P, n = self.P, self.n
        rho = np.concatenate([np.full(n, float(P.r_d)), self.r_o + self.r + self.margin])
        kap = np.concatenate([np.full(n, float(P.kappa_bar_o)), np.full(n, float(P.kappa_o))])
        dl = np.concatenate([np.full(n, float(P.delta_bar_o)),
                             np.broadcast_to(effective_delta_o(P.delta_o, self.r_o + self.margin, self.r), (n,))])
        live = dl < rho
        relax = (dl > 0) & live
        w = 1.0 / np.where(relax, dl, 1.0) - 1.0 / rho
        x = np.where(relax, dl, 1.0)
        s2 = np.where(relax, -kap * w / x ** 2, 0.0)
        s1 = np.where(relax, kap * (1.0 / x ** 4 + 2.0 * w / x ** 3), 0.0)
        # a relaxation radius outside the support leaves no field (fields.radial_barrier)
        kap = np.where(live | (dl <= 0), kap, 0.0)
        self._pc = (1.0 / rho, kap, np.where(relax, dl, 1e-12), np.where(relax, dl, 0.0), s1, s2)
        self._pc_policy = tuple(a[:n] for a in self._pc)
        return self._pc

    def fast(self, qx, qy, c, s):
        """Both fields at positions (qx, qy) (N,) with heading cos/sin (c, s) (N,).

        Returns Bb (N, n), phi (N, n, 2) (rotated, detection applied), Bt (N, n)
        and the robot-frame gradient of the tight field gt (N, n, 2). Same values
        as ``policy_feature`` / ``tight`` (up to rounding), a fraction of the calls.
        """
        n = self.n
        irho, kap, dmin, dl, s1, s2 = self._profile_consts()
        dx = qx[:, None] - self.q_o[:, 0]
        dy = qy[:, None] - self.q_o[:, 1]
        d = np.sqrt(dx * dx + dy * dy)
        inv = 1.0 / np.maximum(d, 1e-12)
        cc, ss = c[:, None], s[:, None]
        ux = (cc * dx + ss * dy) * inv              # robot-frame unit vector of q - q_o
        uy = (cc * dy - ss * dx) * inv
        D = np.concatenate([d, d], 1)
        dc = np.maximum(D, dmin)
        w = np.maximum(1.0 / dc - irho, 0.0)
        B = (0.5 * kap) * w * w
        dB = -kap * w / (dc * dc)
        x = np.minimum(D - dl, 0.0)
        B += x * (s2 + (0.5 * s1) * x)
        dB += s1 * x
        seen = (d <= self.P.r_d) & ((-ux >= self._cos_half) | (d == 0.0))
        dBb = dB[:, :n] * seen
        if self.rotate:
            phi = np.stack([dBb * (self._cb * ux - self._sb * uy), dBb * (self._sb * ux + self._cb * uy)], -1)
        else:
            phi = np.stack([dBb * ux, dBb * uy], -1)
        dBt = dB[:, n:]
        return B[:, :n], phi, B[:, n:], np.stack([dBt * ux, dBt * uy], -1)

    def fast_policy(self, p):
        """Gate quantity G = max(r_d - d, 0) (N, n) and phi_o (N, n, 2) at poses p (N, 5),
        the same values as ``policy_feature`` (up to rounding) with few numpy calls."""
        G, phi = self.fast_policy_c(p)
        return G, phi.view(np.float64).reshape(len(p), self.n, 2)

    def fast_policy_c(self, p):
        """As ``fast_policy`` with phi_o as complex numbers phi_x + i phi_y (N, n)."""
        irho, kap, dmin, dl, s1, s2 = self._pc_policy
        dz = np.ascontiguousarray(p[:, :2]).view(np.complex128) - self._zo    # q - q_o (N, n)
        fz = dz * np.exp(-1j * p[:, 2:3])                                     # robot frame
        d = np.abs(dz)
        dc = np.maximum(d, dmin)
        w = np.maximum(1.0 / dc - irho, 0.0)
        g = np.minimum(d - dl, 0.0)
        g *= s1
        g -= kap * w / (dc * dc)                    # dB/dd
        g /= np.maximum(d, 1e-12)
        g *= (-fz.real >= self._cos_half * d)       # Assumption 1 (|bearing| <= half angle)
        phi = g * fz
        if self.rotate:
            phi *= self._eb
        return np.maximum(self.P.r_d - d, 0.0), phi

    def fast_rf(self, fx, fy):
        """Both fields from the robot-frame vector f = R(theta)^T (q - q_o), components (N, n).

        Returns G (N, n) = max(r_d - d, 0), which rises exactly when B_bar_o does
        (the gate of Algorithm 1 l. 27-28 compares it instead of B_bar_o), phi (N, n, 2)
        (rotated towards the passing side, detection applied) and the robot-frame
        gradient of the tight field (gtx, gty), each (N, n).
        """
        n = self.n
        irho, kap, dmin, dl, s1, s2 = self._profile_consts()
        d = np.sqrt(fx * fx + fy * fy)
        D = np.concatenate([d, d], 1)
        dc = np.maximum(D, dmin)
        w = np.maximum(1.0 / dc - irho, 0.0)
        g = np.minimum(D - dl, 0.0)
        g *= s1
        g -= kap * w / (dc * dc)                    # dB/dd, [expanded | tight]
        g /= np.maximum(D, 1e-12)                   # dB/dd / d
        ge = g[:, :n] * (-fx >= self._cos_half * d)  # Assumption 1 (|bearing| <= half angle)
        gt = g[:, n:]
        phi = np.empty(d.shape + (2,))
        if self.rotate:
            phi[..., 0] = ge * (self._cb * fx - self._sb * fy)
            phi[..., 1] = ge * (self._sb * fx + self._cb * fy)
        else:
            phi[..., 0] = ge * fx
            phi[..., 1] = ge * fy
        return np.maximum(self.P.r_d - d, 0.0), phi, gt * fx, gt * fy

    def critic_feature(self, p, phi):
        if self.variant.critic_field == "expanded":
            return phi
        _, gB = self.tight(p[..., :2])
        th = p[..., 2][..., None]
        c, s = np.cos(th), np.sin(th)
        return np.stack([c * gB[..., 0] + s * gB[..., 1], -s * gB[..., 0] + c * gB[..., 1]], -1)


class Learner:
    """Trains N seeds at once; driven pass by pass by ``Trainer`` or ``train()``.

    ``fast``: None (default) trains up to ``SCALAR_MAX_SEEDS`` seeds on the scalar path of
    ``_scalar`` (plain Python floats, seed after seed, equal to the batched path to rounding)
    when it supports the variant (``_scalar.unsupported``), more seeds on the batched numpy
    path; False always the batched path; True always the scalar path (ValueError if the
    variant is not supported).
    """

    def __init__(self, sc: Scenario, method: str = "pdhp", seeds: Sequence[int] = (0,),
                 variant: Variant = Variant(), fast: Optional[bool] = None):
        if method not in ("pdhp", "cs-rl"):
            raise ValueError(f"method must be 'pdhp' or 'cs-rl', got {method!r}")
        self.sc = sc
        self.method = method
        self.seeds = tuple(int(s) for s in seeds)
        self.variant = variant
        self.lead = leader_of(sc)
        self.K = self.lead.K
        self.N = len(self.seeds)
        self.P = sc.params
        self.f = _Fields(sc, variant)
        self.h, _ = _act(variant.activation)
        ws = [init_weights(s, self.f.n, self.P.init_scale) for s in self.seeds]
        self.W_a = np.stack([w["W_a"] for w in ws])
        self.W_c = np.stack([w["W_c"] for w in ws])
        self.eta = np.stack([w["eta"] for w in ws])
        self.rho = np.stack([w["rho"] for w in ws])
        if variant.eta_prior and self.f.n:
            self.eta -= variant.eta_prior * np.eye(2)
        self._eta_init = self.eta.copy()
        self.e0 = tracking_error(self.lead.p_r[0], np.asarray(sc.robot.p0, dtype=float))
        self.diverged = np.zeros(self.N, dtype=bool)
        self.diverged_at: list[Optional[tuple[int, int]]] = [None] * self.N
        self.J_r1: list[list[float]] = [[] for _ in range(self.N)]
        self.J_r2: list[list[float]] = [[] for _ in range(self.N)]
        self.eta_hist: list[list] = [[] for _ in range(self.N)]
        self.clear_hist: list[list] = [[] for _ in range(self.N)]
        self.iters = {1: np.zeros(self.N, dtype=int), 2: np.zeros(self.N, dtype=int)}
        self.e_nominal: Optional[np.ndarray] = None
        Q1, R1, Q2, R2 = self.P.matrices()
        self.Q1d, self.R1d = np.diag(Q1), np.diag(R1)
        self.Q2d, self.R2d = np.diag(Q2), np.diag(R2)
        self.G = jac_g(sc.dh)
        why = _scalar.unsupported(method, variant, self.f.n)
        if fast and why:
            raise ValueError(f"fast=True: the scalar training path cannot run this learner: {why}")
        # passes run in _scalar, seed after seed
        self.scalar = why is None and (fast is True or (fast is None and self.N <= SCALAR_MAX_SEEDS))

    # -- schedule ---------------------------------------------------------------
    def phases(self) -> list[int]:
        if self.method == "cs-rl":
            return [1]
        return [1, 2] if self.f.n else [1]

    def max_iterations(self, phase: int) -> int:
        return self.P.max_iter_phase1 if phase == 1 else self.P.max_iter_phase2

    def iterate(self, phase: int, poll: Callable[[], None] = lambda: None) -> Iterator[tuple[int, PassResult]]:
        """Run passes of ``phase`` until every live seed converged or the maximum count."""
        eps = self.P.eps1 if phase == 1 else self.P.eps2
        hist = self.J_r1 if phase == 1 else self.J_r2
        active = ~self.diverged
        if phase == 2:
            self.e_nominal = self._nominal()
        for it in range(1, self.max_iterations(phase) + 1):
            if not active.any():
                break
            pr = self._pass(phase, active, poll)
            for j in np.flatnonzero(active):
                if self.diverged[j]:
                    if self.diverged_at[j] is None:
                        self.diverged_at[j] = (phase, it)
                    continue
                hist[j].append(float(pr.J[j]))
                self.iters[phase][j] = it
                if phase == 2:
                    self.eta_hist[j].append(self.eta[j].tolist())
                    self.clear_hist[j].append(float(pr.clearance[j]))
                m = self.variant.stop_patience
                if len(hist[j]) >= m + 1:
                    if all(abs(hist[j][-i] - hist[j][-i - 1]) <= eps * max(abs(hist[j][-i - 1]), 1e-12)
                           for i in range(1, m + 1)):
                        active[j] = False
            active &= ~self.diverged
            yield it, pr

    # -- one pass ---------------------------------------------------------------
    def _nominal(self) -> np.ndarray:
        """e_bar(k) under the frozen phase-1 policy, no obstacles: (K+1, N, 5)."""
        if self.scalar:
            return _scalar.nominal(self)
        L, dh = self.lead, self.sc.dh
        e = np.broadcast_to(self.e0, (self.N, 5)).copy()
        out = np.empty((self.K + 1, self.N, 5))
        out[0] = e
        ff = 1.0 if self.variant.feedforward_ur else 0.0
        with np.errstate(all="ignore"):
            for k in range(self.K):
                u = np.einsum("nij,ni->nj", self.W_a, self.h(e)) + ff * L.u_r[k]
                e = error_step(e, u, L.p_r[k], L.u_r[k], dh, self.variant.literal_error_model)
                out[k + 1] = e
        return out

    def _pass(self, phase: int, active: np.ndarray, poll) -> PassResult:
        if phase == 1:
            return self._pass1(active, poll)
        return self._pass2(active, poll)

    def _finish1(self, E: np.ndarray, U: np.ndarray, Bsum: Optional[np.ndarray], active: np.ndarray) -> PassResult:
        """End of a phase-1 pass: J_r1 from E (K+1, N, 5) and u (K, N, 2) with r_1 = |e|^2_Q1 + |u - u_r|^2_R1
        (+ mu sum_o B_o (K, N) for CS-based RL), then the divergence check."""
        L, K = self.lead, self.K
        with np.errstate(all="ignore"):
            du = U - L.u_r[:K, None, :]
            r = np.einsum("kni,i,kni->kn", E[:-1], self.Q1d, E[:-1]) + np.einsum("kni,i,kni->kn", du, self.R1d, du)
            if Bsum is not None:
                r += self.P.mu * Bsum
            Jr = _discounted_sum(r, self.P.gamma)
            q = position_from_error(E, L.p_r[:K + 1, None, :])   # a diverged seed's NaNs stay quiet
            clearance = self._clearance(q)
        self._check_divergence(E, active)
        return PassResult(J=Jr, q=q, q_nominal=None, eta=None, clearance=clearance,
                          diverged=self.diverged.copy())

    def _finish2(self, E: np.ndarray, DU: np.ndarray, active: np.ndarray) -> PassResult:
        """End of a phase-2 pass: J_r2 from E (K+1, N, 5) and the field input du (K, N, 2) with
        r_2 = n (|e - e_bar|^2_Q2 + |du|^2_R2) + mu sum_o B_o(q), then the divergence check."""
        L, K, Ed = self.lead, self.K, self.e_nominal
        with np.errstate(all="ignore"):
            dev = E[:-1] - Ed[:K]
            q = position_from_error(E, L.p_r[:K + 1, None, :])
            BS = self.f.tight(q[:-1])[0].sum(-1)                                     # (K, N) sum_o B_o(k)
            r = self.f.n * (np.einsum("kni,i,kni->kn", dev, self.Q2d, dev)
                            + np.einsum("kni,i,kni->kn", DU, self.R2d, DU)) + self.P.mu * BS
            Jr = _discounted_sum(r, self.P.gamma)
            q_nominal = position_from_error(Ed, L.p_r[:K + 1, None, :])
            clearance = self._clearance(q)
        self._check_divergence(E, active)
        return PassResult(J=Jr, q=q, q_nominal=q_nominal, eta=self.eta.copy(), clearance=clearance,
                          diverged=self.diverged.copy())

    def _pass2(self, active: np.ndarray, poll) -> PassResult:
        """Phase 2: eqs. (28)-(35) with W_a, W_c frozen, specialised for few numpy calls per step."""
        if self.scalar:
            return _scalar.pass2(self, active, poll)
        L, dh, P, V = self.lead, self.sc.dh, self.P, self.variant
        gam = P.gamma
        N, K, n = self.N, self.K, self.f.n
        f = self.f
        lit = V.literal_error_model
        umax = None if V.u_max is None else np.asarray(V.u_max)
        ff = 1.0 if V.feedforward_ur else 0.0
        W_a, W_c, eta, rho = self.W_a, self.W_c, self.eta, self.rho
        muWc = P.mu_c * W_c
        Ed = self.e_nominal
        act4 = active.astype(float)[:, None, None, None]
        q2 = 2.0 * self.Q2d
        kT = gam * dh / (2.0 * self.R2d)             # T_o = eps_d / (2 R2) = kT * lam_o(k+1)[3:]
        tight_critic = V.critic_field == "tight"
        gate = V.switch_off
        if V.normalized_phase2:
            cc = P.beta_c * act4
        else:
            cc = (2.0 * P.beta_c) * act4
        actor = "pass" if V.actor_update == "pass" else ("nlms" if V.actor_nlms else "literal")
        ca = (P.beta_a * V.actor_rate_scale) * act4 if actor == "nlms" else (2.0 * P.beta_a) * (2 * self.R2d) ** 2 * act4
        dphi = _act(V.activation)[1]
        vr_all, omr_all, thr_all = L.p_r[:, 3], L.p_r[:, 4], L.p_r[:, 2]
        ur_all, qr_all = L.u_r, L.p_r[:, :2]
        vr_l, omr_l = vr_all.tolist(), omr_all.tolist()
        mu = float(P.mu)
        total = V.u_max_mode == "total"
        lo = None if umax is None else -umax
        add_reduce, minimum, maximum = np.add.reduce, np.minimum, np.maximum
        E = np.empty((K + 1, N, 5))
        DU = np.empty((K, N, 2))
        e = np.broadcast_to(self.e0, (N, 5)).copy()
        E[0] = e
        J = _jac_template(N, dh, lit)
        tanh = self.h
        Gq = np.zeros((N, n, 2, 2))
        Hq = np.zeros((N, n, 2, 2))

        AX = (qr_all[:, 0:1] - f.q_o[:, 0])          # (K+1, n): q_r(k) - q_o
        AY = (qr_all[:, 1:2] - f.q_o[:, 1])

        def feats(e, k):
            # robot-frame q - q_o = R(theta)^T (q_r - q_o) - e_xy, theta = theta_r - e_theta
            th = thr_all[k] - e[:, 2:3]
            c, s = np.cos(th), np.sin(th)
            ax, ay = AX[k], AY[k]
            fx = c * ax + s * ay - e[:, 0:1]
            fy = c * ay - s * ax - e[:, 1:2]
            return f.fast_rf(fx, fy)

        with np.errstate(all="ignore"):
            h = tanh(e)[:, None, :]
            Bb, phi, gtx, gty = feats(e, 0)
            off = np.zeros((N, n), dtype=bool)
            on = None
            if gate != "none":
                on, off = f.gate(Bb, np.zeros((N, n)), off)
                phi = phi * on[..., None]

            def critic_psi(phi, gtx, gty, on):
                if not tight_critic:
                    return phi
                psi = np.stack([gtx, gty], -1)
                return psi if on is None else psi * on[..., None]

            psi = critic_psi(phi, gtx, gty, on)
            lam = np.matmul(h, muWc) + np.matmul(rho, psi[..., None])[..., 0]        # (N, n, 5)
            for k in range(K):
                if k % POLL_STEPS == 0:
                    poll()
                ur = ur_all[k]
                vr, omr = vr_l[k], omr_l[k]
                u_bar = np.matmul(h, W_a)[:, 0]                                       # (N, 2)
                if ff:
                    u_bar += ur
                du_o = np.matmul(eta, phi[..., None])[..., 0]                        # (N, n, 2)
                du = du_o[:, 0] if n == 1 else add_reduce(du_o, 1)
                if umax is not None:
                    if total:
                        du = minimum(maximum(u_bar + du, lo), umax) - u_bar
                    else:
                        du = minimum(maximum(du, lo), umax)                          # bounded avoidance input
                u = u_bar + du
                DU[k] = du
                e1 = _model_step(e, u, vr, omr, ur, dh, lit, J)
                h1 = tanh(e1)[:, None, :]
                Bb1, phi1, gtx1, gty1 = feats(e1, k + 1)
                on1 = None
                if gate != "none":
                    on1, off = f.gate(Bb1, Bb, off)
                    phi1 = phi1 * on1[..., None]
                psi1 = critic_psi(phi1, gtx1, gty1, on1)
                base1 = np.matmul(h1, muWc)                                           # (N, 1, 5)
                lam1 = base1 + np.matmul(rho, psi1[..., None])[..., 0]               # (N, n, 5) lam_o(k+1)
                # target (29): 2 Q2 (e - e_bar) + mu (dq/de)^T grad B_o + gamma grad_f^T lam_o(k+1)
                lam_d = np.matmul(lam1, J)
                lam_d *= gam
                lam_d += (q2 * (e - Ed[k]))[:, None, :]
                gx, gy = gtx, gty                                                    # robot-frame grad B_o
                lam_d[..., 0] -= mu * gx
                lam_d[..., 1] -= mu * gy
                lam_d[..., 2] += mu * (e[:, 0:1] * gy - e[:, 1:2] * gx)
                l1 = lam1[..., 3:]
                if V.full_target:
                    gl = -dh * l1
                    lam_d += gam * dphi(h) * np.matmul(gl, np.swapaxes(W_a, 1, 2))
                T = kT * l1                                                          # (N, n, 2)
                if umax is not None:
                    if total:
                        ub = u_bar[:, None, :]
                        T = minimum(maximum(ub + T, lo), umax) - ub
                    else:
                        T = minimum(maximum(T, lo), umax)
                lam -= lam_d
                if V.normalized_phase2:
                    lam /= (1.0 + add_reduce(psi * psi, -1))[..., None]
                rho -= cc * (lam[..., :, None] * psi[..., None, :])
                du_o -= T
                if actor == "pass":
                    Gq += act4 * (du_o[..., :, None] * phi[..., None, :])
                    Hq += act4 * (phi[..., :, None] * phi[..., None, :])
                else:
                    if actor == "nlms":
                        du_o /= (1.0 + add_reduce(phi * phi, -1))[..., None]
                    eta -= ca * (du_o[..., :, None] * phi[..., None, :])
                # lam_o(k+1) with the updated rho is the next step's lam_o(k)
                lam = base1 + np.matmul(rho, psi1[..., None])[..., 0]
                e, h = e1, h1
                Bb, phi, gtx, gty, psi = Bb1, phi1, gtx1, gty1, psi1
                E[k + 1] = e
            if actor == "pass":
                ridge = 1.0 + 1e-2 * np.trace(Hq, axis1=-2, axis2=-1)
                A = Hq + ridge[..., None, None] * np.eye(2)
                eta -= P.beta_a * np.swapaxes(np.linalg.solve(A, np.swapaxes(Gq, -1, -2)), -1, -2)
        return self._finish2(E, DU, active)

    def _pass1(self, active: np.ndarray, poll) -> PassResult:
        """Phase 1 (and CS-based RL): eqs. (22)-(27), specialised for few numpy calls per step."""
        if self.scalar:
            return _scalar.pass1(self, active, poll)
        L, dh, P, V = self.lead, self.sc.dh, self.P, self.variant
        gam = P.gamma
        N, K, n = self.N, self.K, self.f.n
        lit = V.literal_error_model
        cs = self.method == "cs-rl" and n > 0
        W_a, W_c = self.W_a, self.W_c
        f = self.f
        act = active.astype(float)[:, None, None]
        ca = (2 * P.alpha_a) * act                   # (N, 1, 1)
        cc = (2 * P.alpha_c) * act
        q1 = 2.0 * self.Q1d
        kd = 0.5 * gam * dh / self.R1d               # u_d = kd * lam(k+1)[3:] + u_r   (grad_g = -dh on e_v, e_omega)
        ff = 1.0 if V.feedforward_ur else 0.0
        vr_all, omr_all, thr_all = L.p_r[:, 3], L.p_r[:, 4], L.p_r[:, 2]
        ur_all = L.u_r
        qr_all = L.p_r[:, :2]
        vr_l, omr_l = vr_all.tolist(), omr_all.tolist()
        E = np.empty((K + 1, N, 5))
        U = np.empty((K, N, 2))
        Bsum = np.zeros((K, N)) if cs else None
        e = np.broadcast_to(self.e0, (N, 5)).copy()
        E[0] = e
        J = _jac_template(N, dh, lit)
        tanh = self.h
        with np.errstate(all="ignore"):
            h = tanh(e)[:, None, :]                                # (N, 1, 5)
            for k in range(K):
                if k % POLL_STEPS == 0:
                    poll()
                ur = ur_all[k]
                vr, omr = vr_l[k], omr_l[k]
                u_bar = np.matmul(h, W_a)                          # (N, 1, 2)
                if ff:
                    u_bar += ur
                u = u_bar
                U[k] = u[:, 0]
                e1 = _model_step(e, u[:, 0], vr, omr, ur, dh, lit, J)
                h1 = tanh(e1)[:, None, :]
                lam1 = np.matmul(h1, W_c)                          # (N, 1, 5)  lam(k+1)
                lam = np.matmul(h, W_c)
                lam_d = np.matmul(lam1, J)                         # (grad_f^T lam(k+1))^T
                lam_d *= gam
                lam_d += q1 * e[:, None, :]
                if cs:
                    ex, ey, eth = e[:, 0], e[:, 1], e[:, 2]
                    th = thr_all[k] - eth
                    ct, st = np.cos(th), np.sin(th)
                    qx = qr_all[k, 0] - (ct * ex - st * ey)
                    qy = qr_all[k, 1] - (st * ex + ct * ey)
                    Bsum[k], g = f.cs_cost(np.stack([qx, qy], -1))     # (N,), (N, 2)
                    gx, gy = g[:, 0], g[:, 1]
                    # mu (dq/de)^T grad B (model.dq_de)
                    extra = np.zeros((N, 5))
                    extra[:, 0] = -ct * gx - st * gy
                    extra[:, 1] = st * gx - ct * gy
                    extra[:, 2] = -(st * ex + ct * ey) * gx + (ct * ex - st * ey) * gy
                    lam_d += P.mu * extra[:, None, :]
                u_d = kd * lam1[..., 3:]
                u_d += ur
                hT = np.swapaxes(h, 1, 2)                          # (N, 5, 1)
                if V.phase1_nlms:
                    hT = hT / (1.0 + np.matmul(h, hT))
                lam -= lam_d
                W_c -= (cc * hT) * lam
                u_bar -= u_d
                W_a -= (ca * hT) * u_bar
                e, h = e1, h1
                E[k + 1] = e
        return self._finish1(E, U, Bsum, active)

    def _check_divergence(self, E: np.ndarray, active: np.ndarray) -> None:
        bad = ~np.all(np.isfinite(E) & (np.abs(E) < E_MAX), axis=(0, 2))
        for W in (self.W_a, self.W_c, self.eta, self.rho):
            flat = W.reshape(self.N, -1)
            if flat.shape[1]:
                bad |= ~np.all(np.isfinite(flat) & (np.abs(flat) < W_MAX), axis=1)
        newly = bad & active & ~self.diverged
        self.diverged |= newly
        for W in (self.W_a, self.W_c, self.eta, self.rho):   # keep arrays finite for the others
            W[newly] = np.nan_to_num(W[newly], nan=0.0, posinf=0.0, neginf=0.0)

    def _clearance(self, q: np.ndarray) -> np.ndarray:
        if not self.f.n:
            return np.full(self.N, np.inf)
        d = np.linalg.norm(q[:, :, None, :] - self.f.q_o, axis=-1) - (self.r_total())
        return np.nan_to_num(d.min(axis=(0, 2)), nan=-np.inf)

    def r_total(self) -> np.ndarray:
        return self.f.r + self.f.r_o

    # -- results ----------------------------------------------------------------
    def policy(self) -> "PDHPPolicy":
        return PDHPPolicy(self.sc, self.W_a, self.W_c if self.method == "cs-rl" else None,
                          self.eta if self.method == "pdhp" else None, self.method, self.variant,
                          learn_online=self.method == "cs-rl")

    def weights(self, j: int) -> dict:
        return {
            "W_a": self.W_a[j].tolist(), "W_c": self.W_c[j].tolist(),
            "eta": self.eta[j].tolist(), "rho": self.rho[j].tolist(),
        }

    def set_weights(self, j: int, w: dict) -> None:
        """Replace seed j's weights (the ``weights(j)`` format; missing keys are kept)."""
        for key, arr in (("W_a", self.W_a), ("W_c", self.W_c), ("eta", self.eta), ("rho", self.rho)):
            if key in w and w[key] is not None:
                v = np.asarray(w[key], dtype=float)
                if v.size != arr[j].size:
                    raise ValueError(f"{key}: expected {arr[j].shape}, got {v.shape}")
                arr[j] = v.reshape(arr[j].shape)
        self._eta_init[j] = self.eta[j]

    def seed_metrics(self, ro) -> list[dict]:
        ms = rollout_metrics(self.sc, ro, self.lead)
        out = []
        for j, m in enumerate(ms):
            div = bool(self.diverged[j] or m["diverged"])
            d = {
                "seed": self.seeds[j], "method": self.method, "diverged": div,
                "diverged_at": None if self.diverged_at[j] is None else
                {"phase": self.diverged_at[j][0], "iteration": self.diverged_at[j][1]},
                "phase1_iterations": int(self.iters[1][j]), "phase2_iterations": int(self.iters[2][j]),
                "J_r1": self.J_r1[j], "J_r2": self.J_r2[j],
                "eta_per_iteration": self.eta_hist[j], "clearance_per_iteration": self.clear_hist[j],
            }
            d.update(m)
            d["diverged"] = div
            d["success"] = bool(m["success"] and not div)
            out.append(d)
        return out

    def result(self, status: str = "done"):
        from .trainer import TrainResult

        ro = simulate(self.sc, self.policy(), n=self.N, lead=self.lead)
        metrics = self.seed_metrics(ro)
        weights = [self.weights(j) for j in range(self.N)]
        return TrainResult(status=status, method=self.method, seeds=self.seeds,
                           metrics=metrics, weights=weights, rollout=ro)


class PDHPPolicy:
    """The deployed policy (35): u = W_a^T h(e) + u_r + sum_o eta_o phi_o, batched.

    For CS-based RL (no field term) the actor-critic keeps learning online
    during deployment, exactly as in its training passes (Section 4.1.2).
    """

    def __init__(self, sc: Scenario, W_a, W_c=None, eta=None, method="pdhp",
                 variant: Variant = Variant(), learn_online: bool = False):
        self.sc = sc
        self.name = method
        self.variant = variant
        self.lead = leader_of(sc)
        self.f = _Fields(sc, variant)
        self.h, _ = _act(variant.activation)
        self.W_a0 = np.asarray(W_a, dtype=float).reshape(-1, 5, 2)
        self.W_c0 = None if W_c is None else np.asarray(W_c, dtype=float).reshape(-1, 5, 5)
        self.eta0 = None if eta is None or self.f.n == 0 else np.asarray(eta, dtype=float).reshape(-1, self.f.n, 2, 2)
        self.learn_online = learn_online
        self.ff = 1.0 if variant.feedforward_ur else 0.0

    def reset(self, n: int) -> None:
        m = len(self.W_a0)
        if m not in (1, n):
            raise ValueError(f"policy holds {m} weight sets, cannot roll out {n} robots")
        self.W_a = np.broadcast_to(self.W_a0, (n, 5, 2)).copy()
        self.W_c = None if self.W_c0 is None else np.broadcast_to(self.W_c0, (n, 5, 5)).copy()
        self.Bb_prev = np.zeros((n, self.f.n))
        self.off = np.zeros((n, self.f.n), dtype=bool)
        nn = self.f.n
        if self.eta0 is not None:
            eta = np.broadcast_to(self.eta0, (n, nn, 2, 2))
            # eta2[m, i, 2 o + j] = eta_o[i, j]: the field term is one matmul with phi flattened
            self._eta2 = np.ascontiguousarray(np.transpose(eta, (0, 2, 1, 3)).reshape(n, 2, 2 * nn))
        self._ffur = self.ff * self.lead.u_r
        self._umax = None if self.variant.u_max is None else np.asarray(self.variant.u_max)
        self._umin = None if self._umax is None else -self._umax
        # one robot (deployment): a scalar code path, ~4x fewer interpreter steps than
        # numpy's per-call overhead on (1, n) arrays; same formulas as fast_policy_c
        V = self.variant
        self._scalar = (n == 1 and V.activation == "tanh" and not self.learn_online
                        and V.switch_off in ("step", "none") and V.u_max_mode in ("total", "field"))
        if self._scalar:
            self._s_Wa = self.W_a[0].tolist()
            self._s_ur = self._ffur.tolist()
            self._s_G = [0.0] * nn
            if self.eta0 is not None:
                f = self.f
                irho, kap, dmin, dl, s1, s2 = (a.tolist() for a in f._pc_policy)
                self._s_obs = list(zip(f.q_o[:, 0].tolist(), f.q_o[:, 1].tolist(), irho, kap, dmin, dl, s1, s2,
                                       np.real(f._eb).tolist() if f.rotate else [1.0] * nn,
                                       np.imag(f._eb).tolist() if f.rotate else [0.0] * nn,
                                       eta[0].reshape(nn, 4).tolist() if nn else []))
                self._s_rd = float(self.sc.params.r_d)
                self._s_ch = float(f._cos_half)
            self._s_umax = None if self._umax is None else self._umax.tolist()

    def _call_scalar(self, k: int, p: np.ndarray, e: np.ndarray) -> np.ndarray:
        """__call__ for one robot in plain Python floats (the deployed robot's hot path)."""
        tanh = math.tanh
        e0, e1, e2, e3, e4 = e[0].tolist()
        h0, h1, h2, h3, h4 = tanh(e0), tanh(e1), tanh(e2), tanh(e3), tanh(e4)
        W = self._s_Wa
        ur = self._s_ur[k]
        u0 = h0 * W[0][0] + h1 * W[1][0] + h2 * W[2][0] + h3 * W[3][0] + h4 * W[4][0] + ur[0]
        u1 = h0 * W[0][1] + h1 * W[1][1] + h2 * W[2][1] + h3 * W[3][1] + h4 * W[4][1] + ur[1]
        if self.eta0 is not None:
            x, y, th = p[0].tolist()[:3]          # one conversion (three .item() calls cost 0.8 us)
            c, s = math.cos(th), math.sin(th)
            rd, ch, step = self._s_rd, self._s_ch, self.variant.switch_off == "step"
            G_prev = self._s_G
            d0 = d1 = 0.0
            for o, (qx, qy, irho, kap, dmin, dl, s1, s2, cb, sb, et) in enumerate(self._s_obs):
                dx, dy = x - qx, y - qy
                fx, fy = c * dx + s * dy, c * dy - s * dx            # R(theta)^T (q - q_o)
                d = math.hypot(dx, dy)
                G = rd - d if d < rd else 0.0
                rising = G > G_prev[o]
                G_prev[o] = G
                if (step and not rising) or -fx < ch * d:            # switched off / outside the sector
                    continue
                dc = d if d > dmin else dmin
                w = 1.0 / dc - irho
                if w < 0.0:
                    w = 0.0
                g = (d - dl if d < dl else 0.0) * s1 - kap * w / (dc * dc)
                g /= d if d > 1e-12 else 1e-12
                px, py = g * fx, g * fy
                px, py = cb * px - sb * py, sb * px + cb * py        # towards the passing side
                d0 += et[0] * px + et[1] * py
                d1 += et[2] * px + et[3] * py
            m = self._s_umax
            if m is not None and self.variant.u_max_mode == "field":
                d0, d1 = min(max(d0, -m[0]), m[0]), min(max(d1, -m[1]), m[1])
            u0 += d0
            u1 += d1
            if m is not None and self.variant.u_max_mode == "total":
                u0, u1 = min(max(u0, -m[0]), m[0]), min(max(u1, -m[1]), m[1])
        return np.array([[u0, u1]])

    def __call__(self, k: int, p: np.ndarray, e: np.ndarray) -> np.ndarray:
        if self._scalar:
            return self._call_scalar(k, p, e)
        h = self.h(e)
        u = np.matmul(h[:, None, :], self.W_a)[:, 0]
        u += self._ffur[k]
        if self.eta0 is not None:
            Bb, phi = self.f.fast_policy_c(p)
            so = self.variant.switch_off
            if so == "step":
                phi *= Bb > self.Bb_prev
                self.Bb_prev = Bb
            elif so != "none":
                on, self.off = self.f.gate(Bb, self.Bb_prev, self.off)
                self.Bb_prev = Bb
                phi *= on
            du = np.matmul(self._eta2, phi.view(np.float64)[..., None])[..., 0]
            if self._umax is not None and self.variant.u_max_mode == "field":
                du = np.minimum(np.maximum(du, self._umin), self._umax)
            u += du
            if self._umax is not None and self.variant.u_max_mode == "total":
                u = np.minimum(np.maximum(u, self._umin), self._umax)
        if self.learn_online and self.W_c is not None:
            self._online_update(k, e, h, u)
        return u

    def _online_update(self, k, e, h, u):
        """One CS-based RL step of (23)-(27) with mu B_o in the cost (learning continues online)."""
        P, L, dh, V = self.sc.params, self.lead, self.sc.dh, self.variant
        Q1, R1, _, _ = P.matrices()
        G = jac_g(dh)
        e1 = error_step(e, u, L.p_r[k], L.u_r[k], dh, V.literal_error_model)
        h1 = self.h(e1)
        lam1 = np.einsum("nij,ni->nj", self.W_c, h1)
        lam = np.einsum("nij,ni->nj", self.W_c, h)
        lam_d = 2 * e @ Q1 + P.gamma * np.einsum("nji,nj->ni", jac_f(e, L.p_r[k], dh, V.literal_error_model), lam1)
        if self.f.n:
            q = position_from_error(e, L.p_r[k])
            _, g = self.f.cs_cost(q)
            lam_d = lam_d + P.mu * np.einsum("nji,nj->ni", dq_de(e, L.p_r[k]), g)
        u_d = -0.5 * P.gamma * np.einsum("ij,nj->ni", np.linalg.inv(R1), np.einsum("ji,nj->ni", G, lam1)) \
            + L.u_r[k]
        u_bar = np.einsum("nij,ni->nj", self.W_a, h) + self.ff * L.u_r[k]
        hs = h / (1.0 + np.sum(h * h, -1, keepdims=True)) if V.phase1_nlms else h
        self.W_c -= 2 * P.alpha_c * np.einsum("ni,nj->nij", hs, lam - lam_d)
        self.W_a -= 2 * P.alpha_a * np.einsum("ni,nj->nij", hs, u_bar - u_d)
