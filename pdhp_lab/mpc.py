"""Chance-constrained MPC baselines of Section 4.1.2: MPC-lc and MPC-dc.

Both solve, every Delta h, one nonlinear program with CasADi + Ipopt
(multiple shooting, forward Euler of eq. 1 at Delta h, horizon N):

  min  sum_{j=1}^{N-1} g^j ||e_j||^2_Q + g^N ||e_N||^2_{Q_f} + sum_{j=0}^{N-1} g^j ||u_j - u_r(k+j)||^2_R
       + rho * sum s_{o,j}                                               (stage cost = eq. 9)
  s.t. p_0 = p(k),  p_{j+1} = p_j + dh f(p_j, u_j)                      (eq. 1, Euler)
       |a_v| <= a_v_max, |a_omega| <= a_omega_max, v_min <= v <= v_max
       a_{o,j}^T q_j >= c_{o,j} - s_{o,j},  s >= 0       (one half-plane per obstacle and step)

with e_j = T(theta_j)(p_r(k+j) - p_j) (eqs. 3-4), Q = Q_1, R = R_1 (Params),
Q_f = terminal_weight * Q_1, g = MPCConfig.discount (1, undiscounted, by default), and the
heading error entering as 2 sin(e_theta / 2) (equal to e_theta to second order, 2 pi periodic).
The two methods differ only in how the half-plane (a, c) is chosen:

MPC-lc  (Zhu & Alonso-Mora, "Chance-constrained collision avoidance for MAVs in
        dynamic environments", IEEE RA-L 4(2), 2019): the collision constraint
        ||q - q_o|| >= r + r_o is linearised at the previous solution's predicted
        position qbar_j, a = (qbar_j - q_o)/||qbar_j - q_o||, and backed off for
        q ~ N(q_j, Sigma):  a^T (q_j - q_o) >= r + r_o + Phi^{-1}(1 - delta) sqrt(a^T Sigma a).
MPC-dc  (Blackmore, Ono & Williams, "Chance-constrained optimal path planning with
        obstacles", IEEE T-RO 27(6), 2011): each obstacle is a square box
        {|t^T(q - q_o)| <= h, |n^T(q - q_o)| <= h}; outside it means at least one face
        f satisfies a_f^T (q - q_o) >= h + Phi^{-1}(1 - delta_j) sqrt(a_f^T Sigma a_f).
        The disjunction is resolved by face selection from the previous solution
        (see ``_dc_halfplanes``); the risk delta of each obstacle is split uniformly
        over the N horizon steps (Boole's inequality), delta_j = delta / N.

Formulas, defaults and measured numbers: docs/baselines.md. The NLP is built
once per controller; each step only changes its parameter vector.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Literal

import numpy as np

from .config import Scenario
from .evaluate import leader_of, obstacle_arrays

__all__ = ["MPCConfig", "MPCController", "mpc_backoff", "box_half_sides",
           "PAPER_BOX_SIDES", "bench_mpc"]

# Section 4.1.2: "side lengths of the bounding boxes 2.3/sqrt2, 2/sqrt2, 2.6/sqrt2 m"
# for r_o = 0.7, 1.0, 1.3 m (in that order) with r = 1.3 m. As a set these are
# (r + r_o)/sqrt(2) = {2.0, 2.3, 2.6}/sqrt(2); see docs/baselines.md.
PAPER_BOX_SIDES = {0.7: 2.3 / math.sqrt(2), 1.0: 2.0 / math.sqrt(2), 1.3: 2.6 / math.sqrt(2)}


@dataclass(frozen=True)
class MPCConfig:
    """Settings of both MPC baselines; the defaults are the ones of docs/baselines.md."""

    horizon: int = 30
    """N, prediction steps of Delta h each (Section 4.1.2)."""
    Sigma: tuple[tuple[float, float], tuple[float, float]] = ((0.01, 0.0), (0.0, 0.01))
    """Sigma, covariance of the robot position q [m^2] (0.1 m standard deviation per axis)."""
    delta: float = 0.05
    """Risk bound: MPC-lc per obstacle and step; MPC-dc jointly over the horizon (per obstacle)."""
    dc_risk_allocation: Literal["uniform", "per-step"] = "uniform"
    """MPC-dc: "uniform" splits delta over the N steps (delta_j = delta / N, Blackmore et al.
    with a fixed uniform allocation); "per-step" uses delta at every step like MPC-lc."""
    a_v_max: float = 3.0
    """|a_v| bound [m/s^2]."""
    a_omega_max: float = 6.0
    """|a_omega| bound [rad/s^2]."""
    v_min: float | None = 0.0
    """Lower speed bound [m/s] (0: no reversing); None for none."""
    v_max: float | None = 3.0
    """Upper speed bound [m/s]; None for none."""
    omega_max: float | None = None
    """|omega| bound [rad/s]; None for none."""
    terminal_weight: float = 1.0
    """Q_f = terminal_weight * Q_1 on the last predicted error e_N."""
    discount: float = 1.0
    """gamma of the horizon's stage costs: u_j weighted gamma^j, e_{j+1} gamma^(j+1), as in the
    learner's return (8). 1 (undiscounted, as an MPC usually is) is the report's; 0.95 (the
    learner's gamma) is a diagnostic: the MPC then optimises the same discounted cost as P-DHP."""
    slack_weight: float | None = 1e4
    """rho of the L1 (exact) penalty on collision-constraint slacks [per metre], times the largest
    weight of Q1 (of terminal_weight Q1 when larger) and R1 when that is above 1; None makes them
    hard."""
    box_rule: Literal["cover", "paper"] = "cover"
    """MPC-dc box half-side h: "cover" h = r + r_o (smallest square containing the collision
    disc); "paper" h = (r + r_o)/sqrt(2), the paper's numbers (square inscribed in the disc)."""
    box_frame: Literal["path", "axis"] = "path"
    """MPC-dc box orientation: along the path tangent at the obstacle, or the global axes."""
    tie_break_deg: float = 45.0
    """phi [deg]: near a head-on approach the half-plane normal is turned at least phi from
    the head-on direction towards the pass side (both methods; 0 disables, see docs)."""
    sensing_range: float | None = None
    """Obstacles get constraints within this distance of the robot [m]; None: r_d + N dh v_cap."""
    max_iter: int = 100
    """Ipopt max_iter per solve."""
    tol: float = 1e-6
    """Ipopt tol."""
    max_cpu_time: float = 1.0
    """Ipopt max_cpu_time per solve [s]."""
    print_level: int = 0
    """Ipopt print_level."""
    warm_start_multipliers: bool = False
    """Pass the previous multipliers to Ipopt (warm_start_init_point); primal warm start always."""

    def __post_init__(self):
        if self.horizon < 2:
            raise ValueError(f"horizon must be >= 2, got {self.horizon}")
        if not 0.0 < self.delta < 0.5:
            raise ValueError(f"delta must be in (0, 0.5), got {self.delta}")
        S = np.asarray(self.Sigma, dtype=float)
        if S.shape != (2, 2) or not np.allclose(S, S.T) or np.any(np.linalg.eigvalsh(S) < 0):
            raise ValueError(f"Sigma must be a symmetric positive semi-definite 2x2, got {self.Sigma}")
        if self.a_v_max <= 0 or self.a_omega_max <= 0:
            raise ValueError("a_v_max and a_omega_max must be > 0")
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")


def mpc_backoff(a, Sigma, delta: float) -> float:
    """Chance-constraint back-off Phi^{-1}(1 - delta) sqrt(a^T Sigma a) [m].

    For q ~ N(qbar, Sigma), P(a^T q < b) <= delta  <=>  a^T qbar - b >= this value.
    Equal to erfinv(1 - 2 delta) sqrt(2 a^T Sigma a).
    """
    a = np.asarray(a, dtype=float)
    S = np.asarray(Sigma, dtype=float)
    if not 0.0 < delta < 1.0:
        raise ValueError(f"delta must be in (0, 1), got {delta}")
    return float(NormalDist().inv_cdf(1.0 - delta) * math.sqrt(max(float(a @ S @ a), 0.0)))


def box_half_sides(sc: Scenario, rule: str = "cover") -> np.ndarray:
    """MPC-dc box half-side h [m] per obstacle (robot radius r included).

    "cover": h = r + r_o, the box contains the collision disc ||q - q_o|| <= r + r_o.
    "paper": h = (r + r_o)/sqrt(2), the box inscribed in that disc (corners on it); with
    r = 1.3 m this gives the paper's 2.0/sqrt2, 2.3/sqrt2, 2.6/sqrt2 m.
    """
    _, r_o = obstacle_arrays(sc)
    R = sc.robot.radius + r_o
    if rule == "cover":
        return R.copy()
    if rule == "paper":
        return R / math.sqrt(2.0)
    raise ValueError(f"box rule must be 'cover' or 'paper', got {rule!r}")


@dataclass
class _Memory:
    """Receding-horizon state of one robot."""

    X: np.ndarray | None = None      # (5, N+1) last accepted predicted states
    U: np.ndarray | None = None      # (2, N) last accepted controls
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    stale: int = 0                   # failed solves since X, U were computed
    side: dict = field(default_factory=dict)   # obstacle index -> pass side (+1 left, -1 right)


class MPCController:
    """Receding-horizon MPC-lc / MPC-dc implementing ``evaluate.Controller``.

    Attributes after a run: ``solve_times_s`` (one entry per Ipopt solve [s]),
    ``failures`` (solves that did not succeed, each handled by a fallback),
    ``statuses`` (Ipopt return status -> count), ``iterations`` (per solve),
    ``slack_max`` (largest collision-constraint slack of each successful solve [m]).
    """

    def __init__(self, sc: Scenario, kind: Literal["lc", "dc"] = "lc", config: MPCConfig = MPCConfig()):
        if kind not in ("lc", "dc"):
            raise ValueError(f"kind must be 'lc' or 'dc', got {kind!r}")
        self.sc = sc
        self.kind = kind
        self.cfg = config
        self.name = f"mpc-{kind}"
        self.lead = leader_of(sc)
        Q1, R1, _, _ = sc.params.matrices()
        self._Q, self._R = Q1, R1
        self._q_o, self._r_o = obstacle_arrays(sc)
        self._M = len(self._r_o)
        self._Sigma = np.asarray(config.Sigma, dtype=float)
        self._z_lc = NormalDist().inv_cdf(1.0 - config.delta)
        d_dc = config.delta / config.horizon if config.dc_risk_allocation == "uniform" else config.delta
        self._z_dc = NormalDist().inv_cdf(1.0 - d_dc)
        self._box_geometry()
        self._build()
        self.reset(1)

    # -- set-up -------------------------------------------------------------
    def _box_geometry(self):
        """Per obstacle: the path frame (t along the path tangent at the closest path point,
        n to its left), the MPC-dc box frame, box half-sides, and the default pass side.

        ``_t``, ``_n`` is the frame a method's tie-break works in: the path frame for
        MPC-lc, the box frame for MPC-dc (the two coincide for ``box_frame="path"``).
        """
        M = self._M
        self._t = np.tile([1.0, 0.0], (M, 1))
        self._n = np.tile([0.0, 1.0], (M, 1))
        self._default_side = np.ones(M)
        self._h = np.zeros(0)
        if M == 0:
            return
        s, pt, _ = self.sc.path.closest(self._q_o)
        _, heading, _ = self.sc.path.sample(np.atleast_1d(s))
        heading = np.atleast_1d(heading)
        if self.kind == "lc" or self.cfg.box_frame == "path":
            self._t = np.column_stack([np.cos(heading), np.sin(heading)])
            self._n = np.column_stack([-np.sin(heading), np.cos(heading)])
        # pass on the side away from the obstacle's offset from the path; left if on it
        off = np.sum((self._q_o - np.atleast_2d(pt)) * self._n, axis=1)
        self._default_side = np.where(off > 0.01, -1.0, 1.0)
        self._h = box_half_sides(self.sc, self.cfg.box_rule)

    def _build(self):
        import casadi as ca

        N, M, dh = self.cfg.horizon, self._M, self.sc.dh
        X = ca.SX.sym("X", 5, N + 1)
        U = ca.SX.sym("U", 2, N)
        S = ca.SX.sym("S", max(M, 0), N)
        Pr = ca.SX.sym("Pr", 5, N + 1)     # leader states p_r(k .. k+N)
        Ur = ca.SX.sym("Ur", 2, N)         # leader controls u_r(k .. k+N-1)
        A = ca.SX.sym("A", 2 * M, N)       # half-plane normals for steps 1..N
        C = ca.SX.sym("C", max(M, 0), N)   # half-plane offsets
        Q = ca.DM(self._Q)
        R = ca.DM(self._R)
        Qf = self.cfg.terminal_weight * Q

        def err(p, pr):
            dx, dy = pr[0] - p[0], pr[1] - p[1]
            c, s = ca.cos(p[2]), ca.sin(p[2])
            return ca.vertcat(c * dx + s * dy, -s * dx + c * dy, 2 * ca.sin((pr[2] - p[2]) / 2),
                              pr[3] - p[3], pr[4] - p[4])

        J = 0
        g = []
        for j in range(N):
            x, u = X[:, j], U[:, j]
            nxt = ca.vertcat(x[0] + dh * x[3] * ca.cos(x[2]), x[1] + dh * x[3] * ca.sin(x[2]),
                             x[2] + dh * x[4], x[3] + dh * u[0], x[4] + dh * u[1])
            g.append(X[:, j + 1] - nxt)
            du = u - Ur[:, j]
            gj = self.cfg.discount ** j
            J += gj * ca.mtimes([du.T, R, du])
            e = err(X[:, j + 1], Pr[:, j + 1])
            J += gj * self.cfg.discount * ca.mtimes([e.T, Qf if j == N - 1 else Q, e])
        for j in range(N):
            for m in range(M):
                g.append(A[2 * m, j] * X[0, j + 1] + A[2 * m + 1, j] * X[1, j + 1] - C[m, j] + S[m, j])
        if M and self.cfg.slack_weight is not None:
            # (an exact penalty must outbid the cost it trades against: scaled with the largest
            # weight of Q1, R1 when above 1, so that a large Q1 cannot buy a way through an obstacle)
            scale = max(1.0, max(1.0, self.cfg.terminal_weight) * float(np.max(np.diag(self._Q))),
                        float(np.max(np.diag(self._R))))
            J += self.cfg.slack_weight * scale * ca.sum1(ca.sum2(S))
        w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S))
        P = ca.vertcat(ca.vec(Pr), ca.vec(Ur), ca.vec(A), ca.vec(C))
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt.print_level": int(self.cfg.print_level),
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(self.cfg.max_iter),
            "ipopt.tol": float(self.cfg.tol),
            "ipopt.max_cpu_time": float(self.cfg.max_cpu_time),
        }
        if self.cfg.warm_start_multipliers:
            opts.update({"ipopt.warm_start_init_point": "yes",
                         "ipopt.warm_start_bound_push": 1e-6,
                         "ipopt.warm_start_mult_bound_push": 1e-6})
        self._solver = ca.nlpsol(f"mpc_{self.kind}", "ipopt",
                                 {"x": w, "f": J, "g": ca.vertcat(*g), "p": P}, opts)
        nX, nU, nS = 5 * (N + 1), 2 * N, M * N
        self._nX, self._nU, self._nS = nX, nU, nS
        inf = np.inf
        lbx = np.full(nX + nU + nS, -inf)
        ubx = np.full(nX + nU + nS, inf)
        Xl = lbx[:nX].reshape(N + 1, 5)   # column-major vec of (5, N+1) = rows of (N+1, 5)
        Xu = ubx[:nX].reshape(N + 1, 5)
        c = self.cfg
        if c.v_min is not None:
            Xl[1:, 3] = c.v_min
        if c.v_max is not None:
            Xu[1:, 3] = c.v_max
        if c.omega_max is not None:
            Xl[1:, 4], Xu[1:, 4] = -c.omega_max, c.omega_max
        Ul = lbx[nX:nX + nU].reshape(N, 2)
        Uu = ubx[nX:nX + nU].reshape(N, 2)
        Ul[:, 0], Uu[:, 0] = -c.a_v_max, c.a_v_max
        Ul[:, 1], Uu[:, 1] = -c.a_omega_max, c.a_omega_max
        lbx[nX + nU:] = 0.0
        ubx[nX + nU:] = inf if c.slack_weight is not None else 0.0
        self._lbx, self._ubx = lbx, ubx
        self._lbg = np.concatenate([np.zeros(5 * N), np.zeros(M * N)])
        self._ubg = np.concatenate([np.zeros(5 * N), np.full(M * N, inf)])

    # -- Controller protocol -----------------------------------------------
    def reset(self, n: int) -> None:
        """Forget the warm starts and statistics; one receding-horizon memory per robot."""
        if n < 1:
            raise ValueError(f"need at least one robot, got n = {n}")
        self._mem = [_Memory() for _ in range(n)]
        self.solve_times_s: list[float] = []
        self.iterations: list[int] = []
        self.slack_max: list[float] = []
        self.failures = 0
        self.statuses: dict[str, int] = {}
        self.last_error: str | None = None

    def __call__(self, k: int, p: np.ndarray, e: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(p, dtype=float))
        if p.shape[0] != len(self._mem):
            self.reset(p.shape[0])
        out = np.zeros((p.shape[0], 2))
        for i in range(p.shape[0]):
            try:
                out[i] = self._step(int(k), p[i], self._mem[i])
            except Exception as exc:  # never raise into the simulator
                self.failures += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                self.statuses["exception"] = self.statuses.get("exception", 0) + 1
                out[i] = self._fallback(p[i], self._mem[i])
        return out

    # -- one solve -----------------------------------------------------------
    def _reference(self, k):
        """Leader p_r(k .. k+N), u_r(k .. k+N-1); past the path end the leader keeps its
        last v_r and omega_r (eq. 2 with u_r = 0), so the robot is not told to stop."""
        N, K, dh = self.cfg.horizon, self.lead.K, self.sc.dh
        idx = np.minimum(k + np.arange(N + 1), K)
        Pr = self.lead.p_r[idx].copy()
        Ur = self.lead.u_r[idx[:-1]].copy()
        j0 = K - k   # first horizon index at (or past) the end
        for j in range(max(j0, 0) + 1, N + 1):
            x, y, th, v, om = Pr[j - 1]
            Pr[j] = (x + dh * v * np.cos(th), y + dh * v * np.sin(th), th + dh * om, v, om)
        if j0 < N:
            Ur[max(j0, 0):] = 0.0
        return Pr, Ur

    def _sensing_range(self, v):
        c = self.cfg
        if c.sensing_range is not None:
            return c.sensing_range
        T = c.horizon * self.sc.dh
        v_cap = c.v_max if c.v_max is not None else max(abs(v), self.sc.v_r) + c.a_v_max * T
        return self.sc.params.r_d + T * v_cap

    def _lc_halfplanes(self, m, qbar, side):
        """Zhu & Alonso-Mora: linearise ||q - q_o|| >= r + r_o at qbar (N, 2).

        Any unit normal a gives a half-plane a^T (q - q_o) >= r + r_o that misses the
        collision disc, so the tie-break (normal turned at least phi from the head-on
        direction -t towards the pass side) keeps the constraint safe.
        """
        t, n = self._t[m], side * self._n[m]
        d = qbar - self._q_o[m]
        beta = np.arctan2(d @ n, -(d @ t))     # angle of d from -t, positive towards the pass side
        phi = math.radians(self.cfg.tie_break_deg)
        beta = np.where(np.abs(beta) < phi, phi, beta)
        a = np.outer(np.cos(beta), -t) + np.outer(np.sin(beta), n)
        b = self._z_lc * np.sqrt(np.einsum("ni,ij,nj->n", a, self._Sigma, a))
        c = a @ self._q_o[m] + self.sc.robot.radius + self._r_o[m] + b
        return a, c

    def _dc_halfplanes(self, m, qbar, side):
        """Blackmore et al. box disjunction, resolved by face selection at qbar (N, 2).

        Faces f in {front -t, rear +t, pass side s n, other side -s n}, each
        a_f^T (q - q_o) >= h + b_f. Per horizon step j, at the previous predicted
        position qbar_j:
          * outside the backed-off box beside or behind it (some margin of rear / side
            faces >= 0): the one of those faces with the largest margin;
          * in front of it (only the front face holds): instead of the front face, which
            would park the robot, the tie-break plane with normal
            a_T = cos(phi) (-t) + sin(phi) s n and offset h (cos phi + sin phi) + b_T,
            the support of the box in that direction, so it also misses the box;
          * inside (no face holds): the larger-margin one of the pass-side and rear faces.
        With phi = 0 the front face itself is used in front.
        """
        t, n = self._t[m], self._n[m]
        h = self._h[m]
        phi = math.radians(self.cfg.tie_break_deg)
        aT = math.cos(phi) * -t + math.sin(phi) * side * n
        normals = np.stack([-t, t, side * n, -side * n, aT])   # F, B, S, O, T
        support = h * np.array([1.0, 1.0, 1.0, 1.0, math.cos(phi) + math.sin(phi)])
        b = self._z_dc * np.sqrt(np.einsum("fi,ij,fj->f", normals, self._Sigma, normals))
        marg = (qbar - self._q_o[m]) @ normals.T - support - b      # (N, 5)
        f = 1 + np.argmax(marg[:, 1:4], axis=1)                     # B, S or O
        beside = marg[:, 1:4].max(axis=1) >= 0
        in_front = ~beside & (marg[:, 0] >= 0)
        inside = ~beside & ~in_front
        f[in_front] = 4
        f[inside] = np.where(marg[inside, 1] > marg[inside, 2], 1, 2)
        a = normals[f]
        c = a @ self._q_o[m] + support[f] + b[f]
        return a, c

    def _step(self, k, p, mem):
        N, M = self.cfg.horizon, self._M
        Pr, Ur = self._reference(k)
        # warm start: the previous solution shifted by one step, else the leader
        if mem.X is not None:
            Xg = np.concatenate([mem.X[:, 1:], mem.X[:, -1:]], axis=1)
            Ug = np.concatenate([mem.U[:, 1:], mem.U[:, -1:]], axis=1)
        else:
            Xg = Pr.T.copy()
            Ug = Ur.T.copy()
        Xg[:, 0] = p
        qbar = Xg[:2, 1:].T                                   # (N, 2) linearisation points
        A = np.zeros((2 * M, N))
        Cc = np.full((M, N), -1.0)                           # inactive: 0 >= -1
        q = p[:2]
        rng = self._sensing_range(p[3])
        for m in range(M):
            if np.linalg.norm(q - self._q_o[m]) > rng:
                mem.side.pop(m, None)
                continue
            if m not in mem.side:   # pass side: the robot's side if clearly off-centre
                eta = float((q - self._q_o[m]) @ self._n[m])
                mem.side[m] = math.copysign(1.0, eta) if abs(eta) > 0.1 else self._default_side[m]
            if self.kind == "lc":
                a, c = self._lc_halfplanes(m, qbar, mem.side[m])
            else:
                a, c = self._dc_halfplanes(m, qbar, mem.side[m])
            A[2 * m:2 * m + 2] = a.T
            Cc[m] = c
        # slacks: start at the violation of the warm start
        viol = np.maximum(Cc - (A[0::2] * qbar[:, 0] + A[1::2] * qbar[:, 1]), 0.0) if M else np.zeros((0, N))
        x0 = np.concatenate([Xg.T.ravel(), Ug.T.ravel(), viol.T.ravel()])
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        lbx[:5], ubx[:5] = p, p
        x0 = np.clip(x0, lbx, ubx)
        par = np.concatenate([Pr.ravel(), Ur.ravel(), A.T.ravel(), Cc.T.ravel()])
        args = dict(x0=x0, p=par, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg)
        if self.cfg.warm_start_multipliers and mem.lam_g is not None:
            args.update(lam_x0=mem.lam_x, lam_g0=mem.lam_g)
        t0 = time.perf_counter()
        sol = self._solver(**args)
        self.solve_times_s.append(time.perf_counter() - t0)
        st = self._solver.stats()
        status = str(st.get("return_status", "unknown"))
        self.statuses[status] = self.statuses.get(status, 0) + 1
        self.iterations.append(int(st.get("iter_count", -1)))
        w = np.asarray(sol["x"]).ravel()
        if not st.get("success", False) or not np.all(np.isfinite(w)):
            self.failures += 1
            self.last_error = status
            return self._fallback(p, mem)
        mem.stale = 0
        mem.X = w[:self._nX].reshape(N + 1, 5).T.copy()
        mem.U = w[self._nX:self._nX + self._nU].reshape(N, 2).T.copy()
        slack = w[self._nX + self._nU:]
        self.slack_max.append(float(slack.max()) if slack.size else 0.0)
        mem.lam_x = np.asarray(sol["lam_x"]).ravel()
        mem.lam_g = np.asarray(sol["lam_g"]).ravel()
        return self._clip(mem.U[:, 0])

    def _clip(self, u):
        return np.clip(u, [-self.cfg.a_v_max, -self.cfg.a_omega_max], [self.cfg.a_v_max, self.cfg.a_omega_max])

    def _fallback(self, p, mem):
        """After a failed solve: the shifted previous plan's next control; braking
        (u = -[v, omega]/dh, clipped) when there is no plan or it is used up."""
        if mem.U is not None and mem.stale < self.cfg.horizon - 1:
            mem.stale += 1
            mem.X = np.concatenate([mem.X[:, 1:], mem.X[:, -1:]], axis=1)
            mem.U = np.concatenate([mem.U[:, 1:], np.zeros((2, 1))], axis=1)
            mem.X[:, 0] = p
            mem.lam_x = mem.lam_g = None
            return self._clip(mem.U[:, 0])
        mem.X = mem.U = mem.lam_x = mem.lam_g = None
        dh = self.sc.dh
        return self._clip(np.array([-p[3] / dh, -p[4] / dh]))


def bench_mpc(steps: int = 200, scenario: str = "three-obstacles", config: MPCConfig = MPCConfig()) -> dict:
    """Median per-step Ipopt solve time [ms] of MPC-lc and MPC-dc over the first ``steps``
    closed-loop steps of ``scenario`` (one process, same simulator as everything else)."""
    from .evaluate import simulate
    from .paths import Leader
    from .scenario_io import resolve_scenario

    sc = resolve_scenario(scenario)
    lead = leader_of(sc)
    K = min(int(steps), lead.K)
    short = Leader(p_r=lead.p_r[:K + 1], u_r=lead.u_r[:K + 1], s=lead.s[:K + 1], dh=lead.dh)
    out = {}
    for kind in ("lc", "dc"):
        ctrl = MPCController(sc, kind, config)
        simulate(sc, ctrl, 1, lead=short)
        t = np.asarray(ctrl.solve_times_s)
        out[f"mpc_{kind}_step_ms"] = float(np.median(t) * 1e3) if len(t) else float("nan")
        out[f"mpc_{kind}_failures"] = int(ctrl.failures)
    out["steps"] = K
    out["scenario"] = scenario
    return out
