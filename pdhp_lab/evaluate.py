"""One closed-loop simulator and one set of metrics for every method.

All methods (P-DHP, CS-based RL, MPC-lc, MPC-dc) are rolled out here, in the
global frame of eq. (1) with forward Euler at Delta h, against the sampled
virtual leader; the tracking error is e = T(p_r - p) (eq. 3) of the
simulated state. Metrics follow Section 4.1.2 and issue #3:

  collided            some step has ||q - q_o|| < r + r_o
  min_clearance_m     min over steps and obstacles of ||q - q_o|| - r - r_o [m]
  passed_all_obstacles final progress along the path beyond every obstacle (for one whose
                      closest path point is the end: to within 0.1 m of the leader's end)
  final_tracking_error_m  ||(e_x, e_y)|| at the last step [m]
  path_length_m       length of the driven trajectory [m]
  J_e                 mean ||e(k)||_2 over the steps with an obstacle within r_d
  success             not diverged, no collision, all passed, final error < 0.1 m

A controller that brings its own compiled closed loop (``rollout(n, lead)``, the deployed
P-DHP policy) is rolled out by it; its metrics are then computed inside the loop
(``Rollout.stats``, the same definitions, tested against the array-based ones).
This module imports numpy only.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Optional, Protocol

import numpy as np

from .config import Scenario
from .fields import barrier_field
from .model import global_step, tracking_error
from .paths import Leader, closed_path, leader

__all__ = ["Controller", "Rollout", "simulate", "rollout_metrics", "leader_of",
           "obstacle_arrays", "cost_breakdown", "passing_sides", "j_e_by_reading", "J_E_READINGS",
           "SUCCESS_TOL_M", "DIVERGED_STATE", "failure_reasons"]

SUCCESS_TOL_M = 0.1      # back on the path: final position error below this [m]
DIVERGED_STATE = 1e3     # an |e| component beyond this means the rollout diverged


class Controller(Protocol):
    """u(k) = controller(k, p(k), e(k)) for a batch of N robots: (N, 5), (N, 5) -> (N, 2)."""

    name: str

    def reset(self, n: int) -> None: ...

    def __call__(self, k: int, p: np.ndarray, e: np.ndarray) -> np.ndarray: ...


@dataclass
class Rollout:
    """A closed-loop run of N robots over K steps (arrays indexed [k, n, ...])."""

    p: np.ndarray = field(repr=False)       # (K+1, N, 5) robot states
    e: np.ndarray = field(repr=False)       # (K+1, N, 5) tracking errors
    u: np.ndarray = field(repr=False)       # (K, N, 2) controls
    step_time_s: np.ndarray = field(repr=False)   # (K,) wall time of the controller per step [s]
    diverged: np.ndarray = field(repr=False)      # (N,) bool
    stats: Optional[np.ndarray] = field(default=None, repr=False)   # (N, 6) in-loop metrics of a compiled
    #                                       rollout (learn.kernel R_* columns); None: from the arrays
    q_end: Optional[np.ndarray] = field(default=None, repr=False)   # (N, 2) final positions (with stats)

    @property
    def q(self) -> np.ndarray:
        return self.p[..., :2]

    @property
    def n_robots(self) -> int:
        return len(self.diverged)


def leader_of(sc: Scenario) -> Leader:
    return leader(sc.path, sc.v_r, sc.dh)


def obstacle_arrays(sc: Scenario):
    """Obstacle centres (n, 2) and radii (n,)."""
    if not sc.obstacles:
        return np.zeros((0, 2)), np.zeros(0)
    return (np.array([[o.x, o.y] for o in sc.obstacles], dtype=float),
            np.array([o.radius for o in sc.obstacles], dtype=float))


def simulate(sc: Scenario, controller: Controller, n: int = 1, lead: Leader | None = None,
             on_step=None, compiled: bool = True) -> Rollout:
    """Roll ``controller`` out on ``sc`` for n robots starting at the robot's p(0).
    ``on_step(k)``, if given, is called every 50 steps (progress display). A controller with
    its own compiled ``rollout`` runs the whole loop at once (about a millisecond) unless
    ``compiled=False``, which calls it step by step from this loop, as an MPC is (Table III
    compares the two per call)."""
    lead = lead or leader_of(sc)
    if compiled and callable(getattr(controller, "rollout", None)):
        return controller.rollout(n, lead=lead)
    K = lead.K
    p = np.empty((K + 1, n, 5))
    e = np.empty((K + 1, n, 5))
    u = np.zeros((K, n, 2))
    dt = np.zeros(K)
    p[0] = np.asarray(sc.robot.p0, dtype=float)
    e[0] = tracking_error(lead.p_r[0], p[0])
    controller.reset(n)
    diverged = np.zeros(n, dtype=bool)
    for k in range(K):
        if on_step is not None and k % 50 == 0:
            on_step(k)
        t0 = time.perf_counter()
        uk = np.asarray(controller(k, p[k], e[k]), dtype=float).reshape(n, 2)
        dt[k] = time.perf_counter() - t0
        bad = ~np.all(np.isfinite(uk), axis=1)
        uk = np.where(bad[:, None], 0.0, uk)
        diverged |= bad
        u[k] = uk
        p[k + 1] = global_step(p[k], uk, sc.dh)
        e[k + 1] = tracking_error(lead.p_r[k + 1], p[k + 1])
        blown = ~np.all(np.abs(e[k + 1]) < DIVERGED_STATE, axis=1)
        if blown.any():
            diverged |= blown
            # freeze diverged robots so the arrays stay finite
            p[k + 1][blown] = p[k][blown]
            e[k + 1][blown] = e[k][blown]
    return Rollout(p=p, e=e, u=u, step_time_s=dt, diverged=diverged)


def _stats_from_arrays(sc: Scenario, ro: Rollout) -> tuple[np.ndarray, ...]:
    """Per robot: min clearance, path length, final position error, J_e, final position."""
    q = ro.q                                   # (K+1, N, 2)
    K1, N = q.shape[:2]
    q_o, r_o = obstacle_arrays(sc)
    seg = np.linalg.norm(np.diff(q, axis=0), axis=-1).sum(axis=0)   # (N,)
    final_err = np.linalg.norm(ro.e[-1, :, :2], axis=-1)
    e_norm = np.linalg.norm(ro.e, axis=-1)    # (K+1, N)
    if len(q_o):
        dist = np.linalg.norm(q[:, :, None, :] - q_o, axis=-1)     # (K+1, N, n)
        min_clear = (dist - (sc.robot.radius + r_o)).min(axis=(0, 2))
        near = (dist <= sc.params.r_d).any(axis=2)                  # (K+1, N)
    else:
        min_clear = np.full(N, np.inf)
        near = np.zeros((K1, N), dtype=bool)
    J_e = np.array([e_norm[near[:, j], j].mean() if near[:, j].any() else 0.0 for j in range(N)])
    return min_clear, seg, final_err, J_e, q[-1]


def _stats_from_loop(ro: Rollout) -> tuple[np.ndarray, ...]:
    """The same, from a compiled rollout's in-loop sums (learn.kernel R_* columns)."""
    S = ro.stats
    n = S[:, 5]
    J_e = np.divide(S[:, 4], n, out=np.zeros(len(S)), where=n > 0)
    return S[:, 1], S[:, 2], S[:, 3], J_e, ro.q_end


def rollout_metrics(sc: Scenario, ro: Rollout, lead: Leader | None = None) -> list[dict]:
    """Per-robot metrics of a rollout (list of N dicts, JSON-ready)."""
    min_clear, seg, final_err, J_e, q_end = _stats_from_loop(ro) if ro.stats is not None else \
        _stats_from_arrays(sc, ro)
    q_o, _ = obstacle_arrays(sc)
    N = len(final_err)
    if len(q_o):
        s_obs = np.atleast_1d(sc.path.closest(q_o)[0])               # (n,)
        s_end = np.atleast_1d(sc.path.closest(q_end)[0])             # (N,)
        L = sc.path.length
        if closed_path(sc.path):
            # (its end is its start: a robot back there after driving more than half of it is at
            # the end, s = L, not at s = 0)
            s_end = np.where((s_end < 0.5 * L) & (seg > 0.5 * L), s_end + L, s_end)
        # an obstacle whose closest path point is the end (beside it, or beyond it) is passed by
        # reaching the end, to within the success tolerance of where the leader stops (up to a
        # step short of it): no robot on the path gets beyond it
        s_lead = float((lead or leader_of(sc)).s[-1])
        s_pass = np.where(s_obs >= L - 1e-6, max(s_lead - SUCCESS_TOL_M, 0.0), s_obs + 1e-6)
        passed = np.all(s_end[:, None] > s_pass[None, :], axis=1)
    else:
        passed = np.ones(N, dtype=bool)
    step_us = float(np.median(ro.step_time_s) * 1e6) if len(ro.step_time_s) else 0.0
    out = []
    for j in range(N):
        collided = bool(min_clear[j] < 0.0)
        div = bool(ro.diverged[j])
        out.append({
            "diverged": div,
            "collided": collided,
            "min_clearance_m": float(min_clear[j]) if np.isfinite(min_clear[j]) else None,
            "passed_all_obstacles": bool(passed[j]),
            "final_tracking_error_m": float(final_err[j]),
            "path_length_m": float(seg[j]),
            "J_e": float(J_e[j]),
            "step_time_us_median": step_us,
            "success": bool((not div) and (not collided) and passed[j] and final_err[j] < SUCCESS_TOL_M),
        })
    return out


def failure_reasons(m: dict) -> list[str]:
    """Why a rollout's metrics (``rollout_metrics``) are not a success, in words; [] for a
    success. The order is that of the test in ``rollout_metrics``."""
    if m.get("success"):
        return []
    out = []
    if m.get("diverged"):
        out.append("diverged")
    if m.get("collided"):
        out.append("collided")
    if not m.get("passed_all_obstacles", True):
        out.append("did not pass every obstacle")
    err = m.get("final_tracking_error_m")
    if err is not None and not err < SUCCESS_TOL_M:
        out.append(f"final position error {err:.3g} m (success needs < {SUCCESS_TOL_M:g} m)")
    return out


J_E_READINGS = ("r_d", "ahead", "sector")


def j_e_by_reading(sc: Scenario, ro: Rollout) -> dict:
    """J_e per robot, {reading: (N,)}, under three readings of the paper's interval K ("the time
    interval in obstacle avoidance", Section 4.1.2), on the rollout's arrays (p, e):
      "r_d"     some obstacle's centre within r_d of the robot: the J_e of rollout_metrics, and the
                reading the targets use
      "ahead"   some obstacle within r_d with its centre in front of the robot (bearing < 90 deg),
                that is an obstacle still to be passed
      "sector"  some obstacle within r_d and within the detection sector of Assumption 1
                (Params.detect_half_angle_deg)
    NaN where K is empty (no obstacle, or never in the sector)."""
    q_o, _ = obstacle_arrays(sc)
    N = ro.p.shape[1]
    if not len(q_o):
        return {k: np.full(N, np.nan) for k in J_E_READINGS}
    d = q_o[None, None] - ro.p[:, :, None, :2]                         # robot -> obstacle (K+1, N, n, 2)
    dist = np.linalg.norm(d, axis=-1)
    th = ro.p[:, :, 2][..., None]
    fwd = d[..., 0] * np.cos(th) + d[..., 1] * np.sin(th)              # along the heading [m]
    within = dist <= sc.params.r_d
    cos_half = math.cos(math.radians(sc.params.detect_half_angle_deg))
    K = {"r_d": within.any(2), "ahead": (within & (fwd > 0)).any(2),
         "sector": (within & (fwd >= cos_half * dist)).any(2)}
    n = np.linalg.norm(ro.e, axis=-1)                                   # (K+1, N)
    out = {}
    for k, m in K.items():
        cnt = m.sum(0)
        out[k] = np.divide((n * m).sum(0), cnt, out=np.full(N, np.nan), where=cnt > 0)
    return out


def cost_breakdown(sc: Scenario, ro: Rollout, j: int = 0, lead: Leader | None = None) -> dict:
    """The stage cost r = ||e||^2_Q1 + ||u - u_r||^2_R1 + mu B_o (9) summed over robot j's
    rollout, term by term: "tracking", "input", "barrier" (B_o of eq. (11) with support r + r_o,
    relaxed by (36)), and their "total". Undiscounted sums over the K steps."""
    lead = lead or leader_of(sc)
    P = sc.params
    Q, R = np.asarray(P.Q1, dtype=float), np.asarray(P.R1, dtype=float)
    e = np.asarray(ro.e)[:-1, j, :]
    du = np.asarray(ro.u)[:, j, :] - lead.u_r[: len(e)]
    tracking = float(np.sum(e * e * Q))
    inputs = float(np.sum(du * du * R))
    q_o, r_o = obstacle_arrays(sc)
    barrier = 0.0
    if len(q_o):
        B, _ = barrier_field(np.asarray(ro.q)[:-1, j, :], q_o, r_o, sc.robot.radius, P.kappa_o, P.delta_o)
        barrier = float(P.mu * np.sum(B))
    return {"tracking": tracking, "input": inputs, "barrier": barrier,
            "total": tracking + inputs + barrier}


def passing_sides(sc: Scenario, q: np.ndarray) -> np.ndarray:
    """The side a driven trajectory q (n, 2) [m] passes each obstacle on: +1 left, -1 right of
    the path direction at the obstacle (the sign of t x (q - q_o) at the closest approach); 0 for
    an obstacle whose centre it never came within r_d of (a run that stopped, or diverged)."""
    q_o, _ = obstacle_arrays(sc)
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    if not len(q_o) or not len(q):
        return np.zeros(len(q_o))
    s = np.atleast_1d(sc.path.closest(q_o)[0])
    _, heading, _ = sc.path.sample(s)
    out = np.empty(len(q_o))
    for i in range(len(q_o)):
        dist = np.linalg.norm(q - q_o[i], axis=1)
        k = int(np.nanargmin(dist)) if np.isfinite(dist).any() else 0
        d = q[k] - q_o[i]
        if not dist[k] <= sc.params.r_d:
            out[i] = 0.0
            continue
        out[i] = 1.0 if np.cos(heading[i]) * d[1] - np.sin(heading[i]) * d[0] >= 0 else -1.0
    return out

