"""The numpy side of the kernel: constants of a pass, the obstacle table, initial weights.

Everything here runs once per learner or policy, never per step. The kernel
(``kernel.py``) reads what these functions build. This module imports numpy only.
"""
from __future__ import annotations

import threading

import numpy as np

from ..config import Scenario
from ..evaluate import obstacle_arrays
from ..fields import effective_delta_o
from . import kernel as K
from .variant import Variant

__all__ = ["consts", "pack", "obstacle_table", "side_signs", "variant_sides", "init_weights", "leader_array",
           "LAUNCH_LOCK"]

# One kernel launch at a time: numba's fallback threading layer ("workqueue", used when neither
# OpenMP nor TBB is installed) must not be entered from two threads at once, and two parallel
# kernels would only share the same cores anyway. The lock is released between chunks.
LAUNCH_LOCK = threading.Lock()


def init_weights(seed: int, n_obs: int, scale: float) -> dict:
    """Uniform U(-scale, scale) initial weights of one seed (Section 4.1.1), from its own
    ``numpy.random.default_rng(seed)``: seed k of a batch is seed k alone."""
    rng = np.random.default_rng(seed)
    return {
        "W_a": rng.uniform(-scale, scale, (5, 2)),
        "W_c": rng.uniform(-scale, scale, (5, 5)),
        "eta": rng.uniform(-scale, scale, (n_obs, 2, 2)),
        "rho": rng.uniform(-scale, scale, (n_obs, 5, 2)),
    }


def side_signs(sc: Scenario, q_o: np.ndarray, headon: float | None = None) -> np.ndarray:
    """Passing side per obstacle (D1): +1 left, -1 right of the path direction.

    An obstacle whose centre lies left of the path (closest point) is passed on
    the right and vice versa; a head-on obstacle (offset below 1 mm) on the left.
    With ``headon`` [m] (``Variant.side = "curve"``, the default since D18) an obstacle within that
    distance of the path is passed on the inside of the path's bend there (the
    sign of its curvature, where |curvature| > 1e-3 1/m).
    """
    if not len(q_o):
        return np.zeros(0)
    s, pt, _ = sc.path.closest(q_o)
    s = np.atleast_1d(s)
    pt = np.atleast_2d(pt)
    _, heading, kappa = sc.path.sample(s)
    t = np.stack([np.cos(heading), np.sin(heading)], -1)
    off = t[:, 0] * (q_o[:, 1] - pt[:, 1]) - t[:, 1] * (q_o[:, 0] - pt[:, 0])   # > 0: obstacle left
    sign = np.where(off > 1e-3, -1.0, 1.0)
    if headon is None:
        return sign
    kappa = np.atleast_1d(kappa)
    inside = np.where(kappa > 1e-3, 1.0, np.where(kappa < -1e-3, -1.0, sign))
    return np.where(np.abs(off) < headon, inside, sign)


def variant_sides(sc: Scenario, q_o: np.ndarray, variant: Variant) -> np.ndarray:
    """The passing sides ``variant.side`` chooses (D1; "curve": near-head-on obstacles on the inside
    of the bend); +1 for every obstacle with "none"."""
    if variant.side == "none":
        return np.ones(len(q_o))
    return side_signs(sc, q_o, variant.side_headon if variant.side == "curve" else None)


def _profile(rho, kappa, delta) -> np.ndarray:
    """(n, 6) constants of ``kernel.radial``: 1/rho, kappa, d_min, delta, s1 = B''(delta),
    s2 = B'(delta) of the radial profile with support rho [m] relaxed below delta (36)
    (fields.radial_barrier: a relaxation radius outside the support leaves no field)."""
    rho, kap, dl = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(rho, kappa, delta))
    live = dl < rho
    relax = (dl > 0) & live
    x = np.where(relax, dl, 1.0)
    w = 1.0 / x - 1.0 / rho
    s2 = np.where(relax, -kap * w / x ** 2, 0.0)
    s1 = np.where(relax, kap * (1.0 / x ** 4 + 2.0 * w / x ** 3), 0.0)
    kap = np.where(live | (dl <= 0), kap, 0.0)
    return np.stack([1.0 / rho, kap, np.where(relax, dl, 1e-12), np.where(relax, dl, 0.0), s1, s2], -1)


def obstacle_table(sc: Scenario, variant: Variant) -> np.ndarray:
    """The kernel's obstacle table (n, OBS_COLS): centre, r + r_o, the passing-side rotation of
    phi_o (D1), the expanded (37), tight (11) + critic_margin (D3) and CS-RL profiles."""
    q_o, r_o = obstacle_arrays(sc)
    n = len(r_o)
    P, r = sc.params, sc.robot.radius
    margin = float(variant.critic_margin)
    obs = np.zeros((n, K.OBS_COLS))
    if not n:
        return obs
    obs[:, K.O_X], obs[:, K.O_Y] = q_o[:, 0], q_o[:, 1]
    obs[:, K.O_RSUM] = r + r_o
    # passing left means the obstacle must appear to the right: rotate phi_o clockwise
    sign = variant_sides(sc, q_o, variant)
    rotate = bool(variant.side_bias_deg)
    b = -np.deg2rad(variant.side_bias_deg) * sign if rotate else np.zeros(n)
    obs[:, K.O_CB], obs[:, K.O_SB] = np.cos(b), np.sin(b)
    expanded = _profile(float(P.r_d), float(P.kappa_bar_o), float(P.delta_bar_o))
    tight = _profile(r_o + r + margin, float(P.kappa_o), effective_delta_o(P.delta_o, r_o + margin, r))
    obs[:, K.O_EXP:K.O_EXP + 6] = expanded
    obs[:, K.O_TIGHT:K.O_TIGHT + 6] = tight
    obs[:, K.O_CS:K.O_CS + 6] = expanded if variant.cs_field == "expanded" else tight
    cs_rot = variant.cs_side and rotate
    obs[:, K.O_CS_CB] = np.cos(b) if cs_rot else 1.0
    obs[:, K.O_CS_SB] = np.sin(b) if cs_rot else 0.0
    return obs


def consts(sc: Scenario, variant: Variant, method: str) -> K.Consts:
    """The kernel's constants for ``method`` ("pdhp" or "cs-rl") on ``sc`` under ``variant``."""
    P, V, dh = sc.params, variant, float(sc.dh)
    Q1, R1, Q2, R2 = (np.asarray(v, dtype=float) for v in (P.Q1, P.R1, P.Q2, P.R2))
    if V.actor_nlms:                # D6; D13: per metre of path (v_r in m/s over 1 m/s)
        ca2 = np.full(2, P.beta_a * V.actor_rate_scale * (float(sc.v_r) if V.actor_rate_speed else 1.0))
    else:                          # the literal gradient of E_a,o = |2 R2 (eta phi) - eps_d|^2, row i
        ca2 = (2.0 * P.beta_a) * (2.0 * R2) ** 2
    umode = 0 if V.u_max is None else (2 if V.u_max_mode == "total" else 1)
    mu = float(P.mu)
    if method == "cs-rl" and V.cs_mu_ratio and np.mean(Q2) > 0:   # D15: barrier against tracking as in r_2
        mu *= float(np.mean(Q1) / np.mean(Q2))
    gate_hold = V.hold_margin if V.gate_hold is None else V.gate_hold   # D20 (None: D16's one hold)
    cs_scale = V.actor_rate_scale if V.cs_rate_scale is None else V.cs_rate_scale
    vec = lambda a: tuple(float(x) for x in np.asarray(a, dtype=float))   # noqa: E731
    return K.Consts(
        gamma=float(P.gamma), dh=dh, literal=bool(V.literal_error_model), linear=V.activation == "linear",
        ff=bool(V.feedforward_ur), mu=mu,
        q1=vec(2.0 * Q1), Q1=vec(Q1), R1=vec(R1), kd=vec(0.5 * P.gamma * dh / R1),
        ca1=2.0 * P.alpha_a, cc1=2.0 * P.alpha_c, nlms1=bool(V.phase1_nlms),
        cs=method == "cs-rl" and len(sc.obstacles) > 0,
        mu_c=float(P.mu_c), q2=vec(2.0 * Q2), Q2=vec(Q2), R2=vec(R2), kT=vec(P.gamma * dh / (2.0 * R2)),
        cc2=float(P.beta_c if V.normalized_phase2 else 2.0 * P.beta_c), nlms_c=bool(V.normalized_phase2),
        ca2=vec(ca2), nlms_a=bool(V.actor_nlms),
        umode=umode, umax=(0.0, 0.0) if V.u_max is None else vec(V.u_max),
        gate={"step": 0, "latch": 1, "none": 2}[V.switch_off], tight_critic=V.critic_field == "tight",
        full_target=bool(V.full_target), r_d=float(P.r_d),
        cos_half=float(np.cos(np.deg2rad(P.detect_half_angle_deg))),
        hold=-1.0 if V.hold_margin is None else V.hold_at(float(sc.v_r)),
        ubar_p=V.give_way(method), ubar_both=V.ubar_fade_inputs == "both", fade=float(V.side_fade),
        csf=method == "cs-rl" and V.cs_features == "field" and len(sc.obstacles) > 0,
        csf_a=float(P.alpha_a * cs_scale), csf_c=float(P.alpha_c),
        hs=vec(V.feature_scale),
        hold_g=-1.0 if gate_hold is None else float(gate_hold),
        cone=-1.0 if V.cone_margin is None else float(V.cone_margin))


def leader_array(lead) -> np.ndarray:
    """The kernel's leader (K+1, 9): p_r = [x_r, y_r, theta_r, v_r, omega_r], cos theta_r,
    sin theta_r, u_r = [a_v_r, a_omega_r] (kernel.L_*), a writable C array (one kernel signature
    whatever flags the caller's arrays carry)."""
    th = lead.p_r[:, 2]
    return np.ascontiguousarray(np.column_stack([lead.p_r, np.cos(th), np.sin(th), lead.u_r]), dtype=float)


def pack(c: K.Consts) -> np.ndarray:
    """The constants as the one float vector the kernels take (``kernel.unpack`` reads it back)."""
    parts = [np.atleast_1d(np.asarray(v, dtype=float)).ravel() for v in c]
    cv = np.concatenate(parts)
    if len(cv) != K.CONSTS_LEN:
        raise RuntimeError(f"kernel.unpack reads {K.CONSTS_LEN} constants, Consts has {len(cv)}")
    return cv
