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

Phase 2 (eqs. 18-21, 28-35), W_a and W_c frozen, one sub-critic/sub-actor per
obstacle; the potential-field feature of obstacle o is
  phi_o = R(theta)^T grad B_bar_o(q)     (robot frame, NOTES 3)
switched off outside the detection sector (Assumption 1) and once B_bar_o
stops increasing (Algorithm 1, lines 27-28):
  sub-critic  lam_o = mu_c W_c^T h(e) + rho_o phi_o,  rho_o in R^{5x2}     (28), NOTES 2
  target      lam_o^d = 2 Q2 (e - e_bar) + mu (dq/de)^T grad B_o(q) + gamma grad_f^T lam_o(k+1)   (29)
  policy      u = W_a^T h(e) + u_r + sum_o eta_o phi_o                       (31), (35)
  sub-actor   eps_o = 2 R2 eta_o phi_o,  eps_o^d = -gamma grad_g^T lam_o(k+1)  (32)-(34)

CS-based RL (Section 4.1.2): phase 1's structure on the world with
obstacles, mu B_o added to the stage cost (its costate term
mu (dq/de)^T grad B_o in the critic target), no field term in the policy.

docs/algorithm.md records every reading and its measured evidence.
This module imports numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional, Sequence

import numpy as np

from .config import Scenario
from .evaluate import leader_of, obstacle_arrays, rollout_metrics, simulate
from .fields import barrier_field, detected, expanded_field
from .model import dq_de, error_step, jac_f, jac_g, position_from_error, tracking_error

__all__ = ["Learner", "PassResult", "Variant", "PDHPPolicy", "init_weights", "W_MAX", "POLL_STEPS"]

POLL_STEPS = 100       # the trainer's pause/stop is polled every this many steps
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
    side_bias_deg: float = 0.0          # rotate phi_o by this angle towards the passing side (0 = literal)
    switch_off: str = "latch"           # Algorithm 1 l. 27-28: "step" (literal, per step) or "latch" (stays off)
    normalized_phase2: bool = True      # normalised LMS step for rho_o (False: the literal gradient of E_c,o)
    actor_nlms: bool = True             # normalised LMS step for eta_o in control units (False: literal gradient of E_a,o)
    critic_margin: float = 0.0          # extra support [m] of B_o in r_2 / (29) (and CS-RL's cost); 0 = literal
    u_max: Optional[tuple] = None       # (|a_v|, |a_omega|) bounds [m/s^2, rad/s^2] of the applied input; None = literal
    full_target: bool = False           # add the policy's (du/de)^T terms to the DHP critic target (NOTES 6)
    eta_prior: float = 0.0              # eta_o(0) = -eta_prior I + U(-s, s) (0 = the paper's uniform init)

    def __post_init__(self):
        if self.u_max is not None:
            object.__setattr__(self, "u_max", tuple(float(x) for x in self.u_max))

    @classmethod
    def literal(cls) -> "Variant":
        return cls(critic_field="tight", side="none", side_bias_deg=0.0, switch_off="step",
                   normalized_phase2=False, actor_nlms=False, critic_margin=0.0, u_max=None, full_target=False, eta_prior=0.0)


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


def _discounted_sum(r: np.ndarray, gamma: float) -> np.ndarray:
    """J_r = sum_k J(k) with J(k) = r(k) + gamma J(k+1), r (K, N) -> (N,)."""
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

    def critic_feature(self, p, phi):
        if self.variant.critic_field == "expanded":
            return phi
        _, gB = self.tight(p[..., :2])
        th = p[..., 2][..., None]
        c, s = np.cos(th), np.sin(th)
        return np.stack([c * gB[..., 0] + s * gB[..., 1], -s * gB[..., 0] + c * gB[..., 1]], -1)


def _saturate(u, u_max):
    if u_max is None:
        return u
    return np.clip(u, -np.asarray(u_max), np.asarray(u_max))


class Learner:
    """Trains N seeds at once; driven pass by pass by ``Trainer`` or ``train()``."""

    def __init__(self, sc: Scenario, method: str = "pdhp", seeds: Sequence[int] = (0,),
                 variant: Variant = Variant()):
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
                if len(hist[j]) >= 2:
                    a, b = hist[j][-2], hist[j][-1]
                    if abs(b - a) <= eps * max(abs(a), 1e-12):
                        active[j] = False
            active &= ~self.diverged
            yield it, pr

    # -- one pass ---------------------------------------------------------------
    def _nominal(self) -> np.ndarray:
        """e_bar(k) under the frozen phase-1 policy, no obstacles: (K+1, N, 5)."""
        L, dh = self.lead, self.sc.dh
        e = np.broadcast_to(self.e0, (self.N, 5)).copy()
        out = np.empty((self.K + 1, self.N, 5))
        out[0] = e
        ff = 1.0 if self.variant.feedforward_ur else 0.0
        with np.errstate(all="ignore"):
            for k in range(self.K):
                u = _saturate(np.einsum("nij,ni->nj", self.W_a, self.h(e)) + ff * L.u_r[k], self.variant.u_max)
                e = error_step(e, u, L.p_r[k], L.u_r[k], dh, self.variant.literal_error_model)
                out[k + 1] = e
        return out

    def _pass(self, phase: int, active: np.ndarray, poll) -> PassResult:
        L, dh, P, V = self.lead, self.sc.dh, self.P, self.variant
        gam = P.gamma
        N, K, n = self.N, self.K, self.f.n
        lit = V.literal_error_model
        ff = 1.0 if V.feedforward_ur else 0.0
        umax = V.u_max
        act = active[:, None].astype(float)          # (N, 1) learning mask
        e = np.broadcast_to(self.e0, (N, 5)).copy()
        E = np.empty((K + 1, N, 5))
        E[0] = e
        r = np.zeros((K, N))
        pdhp2 = phase == 2
        cs = self.method == "cs-rl"
        W_a, W_c, eta, rho = self.W_a, self.W_c, self.eta, self.rho
        R1i = 1.0 / self.R1d
        Ed = self.e_nominal
        dphi = _act(V.activation)[1]
        with np.errstate(all="ignore"):
            h = self.h(e)
            if pdhp2:
                p = _pose(e, L.p_r[0])
                Bb, phi = self.f.policy_feature(p)
                off = np.zeros((N, n), dtype=bool)
                on, off = self.f.gate(Bb, np.zeros((N, n)), off)
                phi = phi * on[..., None]
                psi = self.f.critic_feature(p, phi) * on[..., None]
                lam = (P.mu_c * np.einsum("nij,ni->nj", W_c, h))[:, None, :] + \
                    np.einsum("noij,noj->noi", rho, psi)
            for k in range(K):
                if k % POLL_STEPS == 0:
                    poll()
                pr_k, ur_k = L.p_r[k], L.u_r[k]
                u_bar = np.einsum("nij,ni->nj", W_a, h) + ff * ur_k
                if pdhp2:
                    du_o = np.einsum("noij,noj->noi", eta, phi)                   # (N, n, 2)
                    u = _saturate(u_bar + du_o.sum(1), umax)
                    du = u - u_bar
                else:
                    u = _saturate(u_bar, umax)
                e1 = error_step(e, u, pr_k, ur_k, dh, lit)
                h1 = self.h(e1)
                Jf = jac_f(e, pr_k, dh, lit)
                if pdhp2:
                    p1 = _pose(e1, L.p_r[k + 1])
                    Bb1, phi1 = self.f.policy_feature(p1)
                    on1, off = self.f.gate(Bb1, Bb, off)
                    phi1 = phi1 * on1[..., None]
                    psi1 = self.f.critic_feature(p1, phi1) * on1[..., None]
                    base1 = P.mu_c * np.einsum("nij,ni->nj", W_c, h1)            # (N, 5)
                    lam1 = base1[:, None, :] + np.einsum("noij,noj->noi", rho, psi1)   # (N, n, 5)
                    B, gB = self.f.tight(p[..., :2])                              # (N, n), (N, n, 2)
                    Dq = dq_de(e, pr_k)                                           # (N, 2, 5)
                    dev = e - Ed[k]
                    lam_d = (2 * self.Q2d * dev)[:, None, :] + P.mu * np.einsum("nji,noj->noi", Dq, gB) \
                        + gam * np.einsum("nji,noj->noi", Jf, lam1)
                    gl = -dh * lam1[..., 3:]                                      # grad_g^T lam_o(k+1), (N, n, 2)
                    if V.full_target:
                        # (du/de)^T grad_g^T lam(k+1) with du/de = d u_bar/de = W_a^T diag(h'(e))
                        # (zero where the input saturates); the field's own de-dependence is left out
                        sat = 1.0 if umax is None else (np.abs(u) < np.asarray(umax)).astype(float)
                        lam_d = lam_d + gam * dphi(h)[:, None, :] * np.einsum("nij,noj->noi", W_a, gl * sat[:, None, :])
                    # sub-actor target in control units: eps_d / (2 R2) = -gamma grad_g^T lam / (2 R2)
                    T = -gam * gl / (2 * self.R2d)                                 # (N, n, 2)
                    if umax is not None:
                        T = _saturate(u_bar[:, None, :] + T, umax) - u_bar[:, None, :]
                    if V.normalized_phase2:
                        npsi = 1.0 / (1.0 + np.einsum("noj,noj->no", psi, psi))[..., None, None]
                        rho -= P.beta_c * act[:, :, None, None] * npsi * \
                            np.einsum("noi,noj->noij", lam - lam_d, psi)
                    else:
                        # literal gradient of E_c,o
                        rho -= (P.beta_c * 2) * act[:, :, None, None] * \
                            np.einsum("noi,noj->noij", lam - lam_d, psi)
                    if V.actor_nlms:
                        nphi = 1.0 / (1.0 + np.einsum("noj,noj->no", phi, phi))[..., None, None]
                        eta -= P.beta_a * act[:, :, None, None] * nphi * \
                            np.einsum("noi,noj->noij", du_o - T, phi)
                    else:
                        # literal gradient of E_a,o = ||2 R2 (eta phi) - eps_d||^2
                        eta -= (P.beta_a * 2) * act[:, :, None, None] * \
                            np.einsum("noi,noj->noij", (2 * self.R2d) ** 2 * (du_o - T), phi)
                    r[k] = n * np.einsum("ni,i,ni->n", dev, self.Q2d, dev) \
                        + n * np.einsum("ni,i,ni->n", du, self.R2d, du) + P.mu * B.sum(-1)
                    p, Bb, phi, psi = p1, Bb1, phi1, psi1
                    # lam_o(k+1) with the updated rho is lam_o of the next step
                    lam = base1[:, None, :] + np.einsum("noij,noj->noi", rho, psi)
                else:
                    lam1 = np.einsum("nij,ni->nj", W_c, h1)
                    lam = np.einsum("nij,ni->nj", W_c, h)
                    lam_d = 2 * self.Q1d * e + gam * np.einsum("nji,nj->ni", Jf, lam1)
                    du = u - ur_k
                    r[k] = np.einsum("ni,i,ni->n", e, self.Q1d, e) + np.einsum("ni,i,ni->n", du, self.R1d, du)
                    if cs and n:
                        q = position_from_error(e, pr_k)
                        B, gB = self.f.tight(q)
                        lam_d = lam_d + P.mu * np.einsum("nji,nj->ni", dq_de(e, pr_k), gB.sum(1))
                        r[k] += P.mu * B.sum(-1)
                    u_d = _saturate(-0.5 * gam * R1i * np.einsum("ji,nj->ni", self.G, lam1) + ur_k, umax)
                    W_c -= (P.alpha_c * 2) * act[:, :, None] * np.einsum("ni,nj->nij", h, lam - lam_d)
                    W_a -= (P.alpha_a * 2) * act[:, :, None] * np.einsum("ni,nj->nij", h, u_bar - u_d)
                e, h = e1, h1
                E[k + 1] = e
            J = _discounted_sum(r, gam)
        self._check_divergence(E, active)
        q = position_from_error(E, L.p_r[:, None, :])
        clearance = self._clearance(q)
        return PassResult(J=J, q=q, q_nominal=None if not pdhp2 else position_from_error(Ed, L.p_r[:, None, :]),
                          eta=self.eta.copy() if pdhp2 else None, clearance=clearance,
                          diverged=self.diverged.copy())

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


def _pose(e, p_r):
    from .model import pose_from_error

    return pose_from_error(e, p_r)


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

    def __call__(self, k: int, p: np.ndarray, e: np.ndarray) -> np.ndarray:
        L = self.lead
        h = self.h(e)
        u = np.einsum("nij,ni->nj", self.W_a, h) + self.ff * L.u_r[k]
        if self.eta0 is not None:
            Bb, phi = self.f.policy_feature(p)
            on, self.off = self.f.gate(Bb, self.Bb_prev, self.off)
            self.Bb_prev = Bb
            u = u + np.einsum("noij,noj->ni", np.broadcast_to(self.eta0, (len(p),) + self.eta0.shape[1:]),
                              phi * on[..., None])
        u = _saturate(u, self.variant.u_max)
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
            _, gB = self.f.tight(q)
            lam_d = lam_d + P.mu * np.einsum("nji,nj->ni", dq_de(e, L.p_r[k]), gB.sum(1))
        u_d = -0.5 * P.gamma * np.einsum("ij,nj->ni", np.linalg.inv(R1), np.einsum("ji,nj->ni", G, lam1)) \
            + L.u_r[k]
        u_d = _saturate(u_d, V.u_max)
        u_bar = np.einsum("nij,ni->nj", self.W_a, h) + self.ff * L.u_r[k]
        self.W_c -= 2 * P.alpha_c * np.einsum("ni,nj->nij", h, lam - lam_d)
        self.W_a -= 2 * P.alpha_a * np.einsum("ni,nj->nij", h, u_bar - u_d)
