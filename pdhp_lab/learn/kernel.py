"""The compiled learner: one implementation of every training pass and of the deployed policy.

numba ``@njit(cache=True, nogil=True)`` functions over plain arrays; the drivers run the seeds
(or robots) in parallel with ``prange`` and the same code serves one seed and ten thousand.
``NUMBA_DISABLE_JIT=1`` runs the very same functions as plain Python (slowly).

One small helper per equation of the paper (``pdhp_lab/model.py`` and ``pdhp_lab/fields.py``
are the numpy reference of the same formulas, tested against finite differences):

  error_step        e(k+1) = f(e(k)) + g(u(k)) and the state-dependent entries of grad f   (6), (7)
  position          q(e, lead): the robot position from the tracking error                    inverse of (3)
  radial            B^r(d) and dB/dd of the relaxed radial profile                           (11), (36), (37)
  policy_feature    per obstacle: G = max(r_d - d, 0) and phi_o                              (31), (37), Ass. 1
  heading_meets     the collision cone that gates phi_o (D22)
  barrier_feature   per obstacle: grad B_o and B_o (support r + r_o + critic_margin)          (11), (36)
  gate              Algorithm 1, lines 27-28: the field term is on while B_bar_o rises
  actor_near        actor-1's u_bar (25), its feedback given way near obstacles (D17, ubar_gain)
  phase1_update     actor-1 / critic-1 online step (22)-(27) (+ mu B_o of CS-based RL)
  pass1 / pass2     one training pass of K steps (phase 1 / CS-RL, phase 2 (28)-(35)), seeds in parallel
  pass_csf          one pass of CS-based RL with obstacle features (Variant.cs_features = "field")
  policy_u          the deployed policy (35)
  rollout           the closed loop in the global frame of eq. (1), with the metrics of evaluate.py
  policy_step       one step of (35) for N robots, called from Python

Passes run in chunks of steps [k0, k1): everything a pass carries from one step to the next
lives in the per-seed state row ``st`` (layout below), so a pass split into chunks gives the
same bits as one call, and the trainer can pause or stop a long pass between chunks.

Symbols and units: e = [e_x, e_y, e_theta, e_v, e_omega] [m, m, rad, m/s, rad/s],
u = [a_v, a_omega] [m/s^2, rad/s^2], p = [x, y, theta, v, omega], Delta h = ``c.dh`` [s].
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

__all__ = ["Consts", "OBS_COLS", "pass1", "pass2", "rollout", "policy_step", "state_width", "robot_width",
           "E_MAX", "ROLL_COLS", "unpack", "pass_csf"]

JIT = dict(cache=True, nogil=True)
PAR = dict(cache=True, nogil=True, parallel=True)

E_MAX = 1e3          # |e| beyond this counts as divergence (learner and simulator)


class Consts(NamedTuple):
    """Everything constant during a pass; the learner's numpy setup fills it in."""

    gamma: float              # discount factor
    dh: float                 # Delta h [s]
    literal: bool             # the printed "+ v(k)" of eq. (6)
    linear: bool              # h = identity (else element-wise tanh)
    ff: bool                  # feed-forward u_r in the actor (NOTES 4)
    mu: float                 # weight of B_o in r_2 (and of CS-RL's shaping cost)
    q1: tuple                 # (5,) 2 Q_1 (diagonal): the target (23)
    Q1: tuple                 # (5,) Q_1 (diagonal): the cost r_1 (13)
    R1: tuple                 # (2,) R_1 (diagonal)
    kd: tuple                 # (2,) 1/2 gamma dh R_1^-1: u_d = u_r + kd lam(k+1)[3:]  (26)
    ca1: float                # actor-1 step 2 alpha_a   (27)
    cc1: float                # critic-1 step 2 alpha_c  (24)
    nlms1: bool               # phase-1 steps divided by 1 + |h|^2 (D8)
    cs: bool                  # CS-based RL: mu B_o of the CS profile in the cost (23)
    mu_c: float               # weight of W_c in the sub-critic (28)
    q2: tuple                 # (5,) 2 Q_2: the target (29)
    Q2: tuple                 # (5,) Q_2: the cost r_2 (20)
    R2: tuple                 # (2,) R_2
    kT: tuple                 # (2,) gamma dh / (2 R_2): T_o = eps_o^d / 2R_2 = kT lam_o(k+1)[3:]  (32)
    cc2: float                # sub-critic step (30): beta_c (NLMS) or 2 beta_c (literal)
    nlms_c: bool              # sub-critic NLMS (D6)
    ca2: tuple              # (2,) sub-actor step (34) per output row
    nlms_a: bool              # sub-actor NLMS (D6)
    umode: int                # 0 unbounded, 1 bound the field term, 2 bound the applied u (D7)
    umax: tuple             # (2,) |a_v|, |a_omega| bounds
    gate: int                 # Algorithm 1 l. 27-28: 0 "step", 1 "latch", 2 "none"
    tight_critic: bool        # psi_o = grad B_o (else phi_o)  (28)
    full_target: bool         # (du/de)^T terms in (29) (NOTES 6)
    r_d: float                # detection radius [m]
    cos_half: float           # cos of the detection half-angle (Assumption 1)
    hold: float               # the field term stays on within r + r_o + hold of an obstacle [m] (< 0: never)
    ubar_p: float             # D17: actor-1's feedback scaled by prod_o w_o^ubar_p near obstacles (0: off)
    ubar_both: bool           # D17 on both inputs (else a_omega only)
    fade: float               # the side rotation b_o scaled by max(cos bearing, 0)^fade (0: fixed b_o)
    csf: bool                 # CS-based RL with obstacle features (pass_csf)
    csf_a: float              # its eta_o step: alpha_a * actor_rate_scale (NLMS along phi_o, as D6)
    csf_c: float              # its rho_o step: alpha_c (NLMS along phi_o)
    hs: tuple                 # (5,) feature scales s: h_i = s_i tanh(e_i / s_i)
    hold_g: float             # on despite Algorithm 1's switch-off within r + r_o + hold_g [m] (< 0: never, D20)
    cone: float               # D22: phi_o only while the heading meets the circle r + r_o + cone [m] (< 0: off)


CONSTS_LEN = 66            # floats in the constants vector cv (setup.pack writes it, unpack reads it)


@njit(cache=True, nogil=True)
def unpack(cv):
    """Consts from the vector ``setup.pack`` wrote, the fields in order. One float vector crosses
    from Python into a kernel instead of a 30-field tuple, whose unboxing alone would cost ~3 us
    per call of the deployed policy; the vectors of Consts are tuples, plain values without
    reference counts in the inner loops."""
    return Consts(cv[0], cv[1], cv[2] != 0.0, cv[3] != 0.0, cv[4] != 0.0, cv[5],
                  (cv[6], cv[7], cv[8], cv[9], cv[10]), (cv[11], cv[12], cv[13], cv[14], cv[15]),
                  (cv[16], cv[17]), (cv[18], cv[19]), cv[20], cv[21], cv[22] != 0.0, cv[23] != 0.0, cv[24],
                  (cv[25], cv[26], cv[27], cv[28], cv[29]), (cv[30], cv[31], cv[32], cv[33], cv[34]),
                  (cv[35], cv[36]), (cv[37], cv[38]), cv[39], cv[40] != 0.0, (cv[41], cv[42]), cv[43] != 0.0, int(cv[44]),
                  (cv[45], cv[46]), int(cv[47]), cv[48] != 0.0, cv[49] != 0.0, cv[50], cv[51], cv[52], cv[53], cv[54] != 0.0,
                  cv[55], cv[56] != 0.0, cv[57], cv[58], (cv[59], cv[60], cv[61], cv[62], cv[63]), cv[64], cv[65])


# -- the leader lead (K+1, 9): p_r = [x_r, y_r, theta_r, v_r, omega_r] (2), cos theta_r, sin theta_r,
#    u_r = [a_v_r, a_omega_r] ---------------------------------------------------------------------
L_X, L_Y, L_TH, L_V, L_OM, L_C, L_S, L_AV, L_AW = range(9)
LEAD_COLS = 9

# -- the obstacle table obs (n, OBS_COLS): one row per obstacle ---------------------------
O_X, O_Y = 0, 1            # centre q_o [m]
O_RSUM = 2                 # r + r_o [m]: the collision boundary
O_CB, O_SB = 3, 4          # cos, sin of the rotation b_o of phi_o towards the passing side (D1)
O_EXP = 5                  # expanded profile (37): 1/rho, kappa, d_min, delta, s1, s2 (6 columns)
O_TIGHT = 11               # tight profile (11) with support r + r_o + critic_margin (6 columns)
O_CS = 17                  # CS-RL's shaping profile (6 columns)
O_CS_CB, O_CS_SB = 23, 24  # rotation of CS-RL's grad B (identity unless cs_side)
O_SHIFT = 25               # phi_o and G taken at d - shift [m]: deploy.RESIZE_GAIN x the growth of a
#                            grown obstacle's r + r_o over the trained one's (0 in training)
OBS_COLS = 26

# -- the per-seed state row st ---------------------------------------------------------
S_E = 0                    # e(k) (5)
S_EBAR = 5                 # e_bar(k) (5), phase 2: the nominal error without obstacles
S_JSUM = 10                # running J_r = sum_k c_k r(k), c_k = 1 + gamma c_{k-1}
S_CK = 11                  # c_{k-1}
S_CLEAR = 12               # running min ||q - q_o|| - r - r_o [m]
S_BAD = 13                 # 1: |e| >= E_MAX or non-finite; 2: non-finite (the pass stopped)
S_OBS = 14                 # phase 2, per obstacle o at S_OBS + 14 o: G, phi (2), psi (2), grad B_o (2),
P_W = 14                   #   B_o, off, lam_o (5) at step k
P_G, P_PHI, P_PSI, P_GT, P_BT, P_OFF, P_LAM = 0, 1, 3, 5, 7, 8, 9


def state_width(n_obs: int) -> int:
    """Columns of the state row of a pass with n_obs obstacles."""
    return S_OBS + P_W * n_obs


# ======================================================================================
# one helper per equation
# ======================================================================================

@njit(**JIT)
def act(x, linear, s):
    """h(x) element-wise: s tanh(x / s) (NOTES 5; s = 1: tanh) or the identity."""
    return x if linear else s * math.tanh(x / s)    # s = 1: x / 1 and 1 * tanh are exact


@njit(**JIT)
def dact(h, linear, s):
    """dh/dx as a function of h."""
    return 1.0 if linear else 1.0 - (h / s) * (h / s)


@njit(**JIT)
def h_of(e, c):
    """The features h(e) of actor-1 and critic-1 (22), (25): element-wise (scaled) tanh (NOTES 5)."""
    lin, s = c.linear, c.hs
    return (act(e[0], lin, s[0]), act(e[1], lin, s[1]), act(e[2], lin, s[2]), act(e[3], lin, s[3]),
            act(e[4], lin, s[4]))


@njit(**JIT)
def actor(k, h, W_a, lead, ff):
    """Actor-1 (25): u_bar = W_a^T h (+ u_r(k) with the feed-forward of NOTES 4)."""
    u0 = h[0] * W_a[0, 0] + h[1] * W_a[1, 0] + h[2] * W_a[2, 0] + h[3] * W_a[3, 0] + h[4] * W_a[4, 0]
    u1 = h[0] * W_a[0, 1] + h[1] * W_a[1, 1] + h[2] * W_a[2, 1] + h[3] * W_a[3, 1] + h[4] * W_a[4, 1]
    if ff:
        u0 += lead[k, L_AV]
        u1 += lead[k, L_AW]
    return u0, u1


@njit(**JIT)
def ubar_gain(d, obs, o, c):
    """D17: w_o^p with w_o = clip((d - r - r_o) / (r_d - r - r_o), 0, 1) at the distance d [m]
    from obstacle o (1 at and beyond r_d, 0 at the collision boundary); 1 when D17 is off."""
    rs = obs[o, O_RSUM]
    if c.ubar_p <= 0.0 or d >= c.r_d or c.r_d <= rs:
        return 1.0
    w = (d - rs) / (c.r_d - rs)
    return w ** c.ubar_p if w > 0.0 else 0.0


@njit(**JIT)
def give_way(k, v0, v1, s, lead, c):
    """D17: actor-1's input (v0, v1) with its feedback part W_a^T h scaled by s on a_omega (and
    on a_v with ubar_both); the feed-forward u_r is kept."""
    if s == 1.0:
        return v0, v1
    f0 = lead[k, L_AV] if c.ff else 0.0
    f1 = lead[k, L_AW] if c.ff else 0.0
    if c.ubar_both:
        v0 = f0 + s * (v0 - f0)
    return v0, f1 + s * (v1 - f1)


@njit(**JIT)
def actor_near(k, h, W_a, lead, c, F, obs):
    """Actor-1's input in phase 2 (and CS-based RL's shaped phase) with D17, from the distances
    in the feature rows F[o, 0] = max(r_d - d_o, 0)."""
    v0, v1 = actor(k, h, W_a, lead, c.ff)
    if c.ubar_p > 0.0:
        s = 1.0
        for o in range(obs.shape[0]):
            s *= ubar_gain(c.r_d - F[o, 0], obs, o, c)
        v0, v1 = give_way(k, v0, v1, s, lead, c)
    return v0, v1


TINY = 1e-150   # a state component below this is 0 (see flush)


@njit(**JIT)
def flush(x):
    """x, or 0 when |x| < TINY. The errors of a converged robot decay geometrically; on a long pass
    they, and the squares and products made of them, fall into subnormal floats (< 2.2e-308), on
    which x86 arithmetic is ~100x slower (K = 80 000: 3 us per step instead of 0.2). 1e-150 m or
    rad is no physical difference, and squares of what remains stay normal floats."""
    return x if abs(x) >= TINY else 0.0


@njit(**JIT)
def error_step(e0, e1, e2, e3, e4, c, s, u0, u1, vr, omr, ur0, ur1, dh, literal):
    """Eq. (6) (without the printed "+ v(k)" unless ``literal``, NOTES 1) with c, s = cos e_theta,
    sin e_theta: e(k+1), and the state-dependent entries J01, J02, J12, J04, J14 of grad f
    (J10 = -J01; J03 = J24 = dh; J13 = -dh with the literal model; the diagonal is 1)."""
    om = omr - e4                                  # robot turn rate [rad/s]
    r1 = vr * s - om * e0
    if literal:
        r1 += vr - e3
    return (flush(e0 + dh * (om * e1 + e3 + (vr * c - vr))), flush(e1 + dh * r1), flush(e2 + dh * e4),
            flush(e3 + dh * (ur0 - u0)), flush(e4 + dh * (ur1 - u1)),
            dh * om, (-dh * vr) * s, (dh * vr) * c, -dh * e1, dh * e0)


@njit(**JIT)
def costate_f(l0, l1, l2, l3, l4, J01, J02, J12, J04, J14, dh, literal):
    """grad f^T lam for the grad f of ``error_step``."""
    t3 = (l0 * dh - l1 * dh if literal else l0 * dh) + l3
    return (l0 - l1 * J01, l0 * J01 + l1, l0 * J02 + l1 * J12 + l2, t3, l0 * J04 + l1 * J14 + l2 * dh + l4)


@njit(**JIT)
def position(k, e0, e1, ce, se, lead):
    """q = q_r - R(theta) [e_x, e_y] with theta = theta_r - e_theta (model.position_from_error),
    from ce, se = cos e_theta, sin e_theta and the leader's cos theta_r, sin theta_r (columns
    L_C, L_S of lead); also returns cos theta, sin theta."""
    cr, sr = lead[k, L_C], lead[k, L_S]
    c, s = cr * ce + sr * se, sr * ce - cr * se
    return lead[k, L_X] - (c * e0 - s * e1), lead[k, L_Y] - (s * e0 + c * e1), c, s


@njit(**JIT)
def radial(d, prof):
    """B^r(d) and dB/dd of the relaxed profile (11)/(37) relaxed by (36), with the constants
    prof = [1/rho, kappa, d_min, delta, s1 = B''(delta), s2 = B'(delta)] (a row slice of the
    obstacle table; fields.radial_barrier; zero beyond the support rho)."""
    irho, kap, dmin, dl, s1, s2 = prof[0], prof[1], prof[2], prof[3], prof[4], prof[5]
    dc = d if d > dmin else dmin
    w = 1.0 / dc - irho
    if w < 0.0:
        w = 0.0
    x = d - dl
    if x > 0.0:
        x = 0.0
    return (0.5 * kap) * w * w + x * (s2 + (0.5 * s1) * x), x * s1 - kap * w / (dc * dc)


@njit(**JIT)
def heading_meets(fx, fy, d, R):
    """The collision cone (D22): the robot's heading ray meets the circle of radius R [m] round the
    obstacle, or the robot is inside it; f = R(theta)^T (q - q_o) [m], d = |f| (fields.heading_meets)."""
    return d < R or (fx < 0.0 and abs(fy) < R)


@njit(**JIT)
def policy_feature(fx, fy, d, obs, o, c):
    """Obstacle o seen from the robot-frame vector f = R(theta)^T (q - q_o) [m] at distance d:
    G = max(r_d - d, 0) (rises exactly when B_bar_o does) and phi_o = R(b_o) grad B_bar_o in
    the robot frame, zero outside the detection sector (Assumption 1) (31), (37) and, with
    c.cone >= 0, while the heading clears the circle r + r_o + cone (D22), except within
    r + r_o + hold of the obstacle (an obstacle beside or just behind the robot is still known).
    With c.fade > 0 the rotation is b_o max(cos bearing, 0)^fade (Variant.side_fade). The field and
    G are taken at d - obs[o, O_SHIFT] (the deployed law on a grown obstacle; 0 in training)."""
    dd = d - obs[o, O_SHIFT]
    G = c.r_d - dd
    if G < 0.0:
        G = 0.0
    px = py = 0.0
    seen = -fx >= c.cos_half * d and (c.cone < 0.0 or heading_meets(fx, fy, d, obs[o, O_RSUM] + c.cone))
    if seen or (c.hold >= 0.0 and d < obs[o, O_RSUM] + c.hold):
        g = radial(dd, obs[o, O_EXP:O_EXP + 6])[1] / (d if d > 1e-12 else 1e-12)
        cb, sb = obs[o, O_CB], obs[o, O_SB]
        if c.fade > 0.0:
            # the rotation fades from b_o (obstacle dead ahead) to 0 (abeam): the push turns from
            # sideways-and-braking to purely sideways as the robot comes alongside
            cbear = -fx / (d if d > 1e-12 else 1e-12)
            w = cbear ** c.fade if cbear > 0.0 else 0.0
            b = w * math.atan2(sb, cb)
            cb, sb = math.cos(b), math.sin(b)
        px, py = g * (cb * fx - sb * fy), g * (sb * fx + cb * fy)
    return G, px, py


@njit(**JIT)
def barrier_feature(fx, fy, d, obs, o):
    """The robot-frame grad B_o and B_o (11), (36) of support r + r_o + critic_margin (D3)."""
    Bt, dB = radial(d, obs[o, O_TIGHT:O_TIGHT + 6])
    g = dB / (d if d > 1e-12 else 1e-12)
    return g * fx, g * fy, Bt


@njit(**JIT)
def gate(G1, G, off, mode, G_hold):
    """Algorithm 1, lines 27-28 (D10): (on, off) at step k+1 from G(k+1), G(k). "step": on while
    B_bar_o rises; "latch": once it stopped rising, off until the robot leaves the field; "none".
    Whatever the rule, on while G1 > G_hold (the robot within r + r_o + hold_g of the obstacle)."""
    if mode == 2:
        return G1 > 0.0, off
    on = G1 > G
    if mode == 1:
        off = (off or (not on and G > 0.0)) and G1 > 0.0
        on = on and not off
    return on or G1 > G_hold, off


@njit(**JIT)
def hold_level(obs, o, c):
    """G = max(r_d - (d - shift), 0) at d = r + r_o + hold_g: above it the field term is held on whatever
    Algorithm 1's switch-off says (inf: never; D20: a smaller margin than the sector's hold)."""
    if c.hold_g < 0.0:
        return np.inf
    return c.r_d - (obs[o, O_RSUM] + c.hold_g) + obs[o, O_SHIFT]


@njit(**JIT)
def bound(x, y, v0, v1, c):
    """D7: the field input (x, y) bounded ("field": the input itself; "total": v + input, the
    applied u with the nominal part v)."""
    if c.umode == 0:
        return x, y
    if c.umode == 2:
        x, y = v0 + x, v1 + y
    lo0, lo1, hi0, hi1 = -c.umax[0], -c.umax[1], c.umax[0], c.umax[1]
    x = lo0 if x < lo0 else x
    y = lo1 if y < lo1 else y
    x = hi0 if x > hi0 else x
    y = hi1 if y > hi1 else y
    if c.umode == 2:
        return x - v0, y - v1
    return x, y


@njit(**JIT)
def cs_cost(qx, qy, obs, n):
    """CS-based RL: sum_o B (its shaping profile) at the global position q, and sum_o grad B
    rotated towards the passing side when cs_side (the identity rotation otherwise)."""
    B = gx = gy = 0.0
    for o in range(n):
        dx, dy = qx - obs[o, O_X], qy - obs[o, O_Y]
        d = math.sqrt(dx * dx + dy * dy)
        Bo, dB = radial(d, obs[o, O_CS:O_CS + 6])
        g = dB / (d if d > 1e-12 else 1e-12)
        bx, by = g * dx, g * dy
        cb, sb = obs[o, O_CS_CB], obs[o, O_CS_SB]
        B += Bo
        gx += cb * bx - sb * by
        gy += sb * bx + cb * by
    return B, gx, gy


@njit(**JIT)
def stage_cost_1(e, u0, u1, ur0, ur1, c):
    """r_1(k) = |e|^2_Q1 + |u - u_r|^2_R1  (13)."""
    return (c.Q1[0] * e[0] * e[0] + c.Q1[1] * e[1] * e[1] + c.Q1[2] * e[2] * e[2] + c.Q1[3] * e[3] * e[3]
            + c.Q1[4] * e[4] * e[4] + c.R1[0] * (u0 - ur0) * (u0 - ur0) + c.R1[1] * (u1 - ur1) * (u1 - ur1))


@njit(**JIT)
def _field_input(eta, phi, du_o, v0, v1, c):
    """The field term of (31), (35): du_o[o] = eta_o phi_o, and their sum bounded for the
    actor's input (v0, v1) (D7)."""
    du0 = du1 = 0.0
    for o in range(phi.shape[0]):
        du_o[o, 0] = eta[o, 0, 0] * phi[o, 0] + eta[o, 0, 1] * phi[o, 1]
        du_o[o, 1] = eta[o, 1, 0] * phi[o, 0] + eta[o, 1, 1] * phi[o, 1]
        du0 += du_o[o, 0]
        du1 += du_o[o, 1]
    return bound(du0, du1, v0, v1, c)


@njit(**JIT)
def phase1_update(k, e, ce, se, h, W_a, W_c, lead, c, obs, learn):
    """Actor-1 / critic-1 at step k (22)-(27) for the error e (ce, se = cos, sin e_theta) and the
    features h = h(e) (tuples):
    u = W_a^T h + u_r (25), e(k+1) of the model (6), lam = W_c^T h (22), the target
    lam_d = 2 Q1 e + gamma grad_f^T lam(k+1) (23) (+ mu (dq/de)^T grad B for CS-based RL),
    u_d = u_r + 1/2 gamma dh R1^-1 lam(k+1)[3:] (26), then W -= 2 alpha h (.)^T (24), (27)
    (divided by 1 + |h|^2 with nlms1) when ``learn``. Returns u, e(k+1), h(e(k+1)), r_1(k)."""
    e0, e1, e2, e3, e4 = e
    h0, h1, h2, h3, h4 = h
    ur0, ur1 = lead[k, L_AV], lead[k, L_AW]
    u0, u1 = actor(k, h, W_a, lead, c.ff)
    n0, n1, n2, n3, n4, J01, J02, J12, J04, J14 = error_step(e0, e1, e2, e3, e4, ce, se, u0, u1, lead[k, L_V],
                                                             lead[k, L_OM], ur0, ur1, c.dh, c.literal)
    g = h_of((n0, n1, n2, n3, n4), c)
    r = stage_cost_1(e, u0, u1, ur0, ur1, c)
    if not learn and not c.cs:
        return u0, u1, (n0, n1, n2, n3, n4), g, r
    g0, g1, g2, g3, g4 = g
    # lam(k+1) = W_c^T h(e(k+1)) (22)
    l0 = g0 * W_c[0, 0] + g1 * W_c[1, 0] + g2 * W_c[2, 0] + g3 * W_c[3, 0] + g4 * W_c[4, 0]
    l1 = g0 * W_c[0, 1] + g1 * W_c[1, 1] + g2 * W_c[2, 1] + g3 * W_c[3, 1] + g4 * W_c[4, 1]
    l2 = g0 * W_c[0, 2] + g1 * W_c[1, 2] + g2 * W_c[2, 2] + g3 * W_c[3, 2] + g4 * W_c[4, 2]
    l3 = g0 * W_c[0, 3] + g1 * W_c[1, 3] + g2 * W_c[2, 3] + g3 * W_c[3, 3] + g4 * W_c[4, 3]
    l4 = g0 * W_c[0, 4] + g1 * W_c[1, 4] + g2 * W_c[2, 4] + g3 * W_c[3, 4] + g4 * W_c[4, 4]
    # target (23): lam_d = 2 Q1 e + gamma grad_f^T lam(k+1)
    t0, t1, t2, t3, t4 = costate_f(l0, l1, l2, l3, l4, J01, J02, J12, J04, J14, c.dh, c.literal)
    gam = c.gamma
    d0 = t0 * gam + c.q1[0] * e0
    d1 = t1 * gam + c.q1[1] * e1
    d2 = t2 * gam + c.q1[2] * e2
    d3 = t3 * gam + c.q1[3] * e3
    d4 = t4 * gam + c.q1[4] * e4
    if c.cs:
        qx, qy, ct, st = position(k, e0, e1, ce, se, lead)
        B, gx, gy = cs_cost(qx, qy, obs, obs.shape[0])
        r += c.mu * B
        mu = c.mu                                  # mu (dq/de)^T grad B  (model.dq_de)
        d0 += mu * (-ct * gx - st * gy)
        d1 += mu * (st * gx - ct * gy)
        d2 += mu * (-(st * e0 + ct * e1) * gx + (ct * e0 - st * e1) * gy)
    if learn:
        # lam(k) = W_c^T h(e(k)), the critic's output before its step
        m0 = h0 * W_c[0, 0] + h1 * W_c[1, 0] + h2 * W_c[2, 0] + h3 * W_c[3, 0] + h4 * W_c[4, 0]
        m1 = h0 * W_c[0, 1] + h1 * W_c[1, 1] + h2 * W_c[2, 1] + h3 * W_c[3, 1] + h4 * W_c[4, 1]
        m2 = h0 * W_c[0, 2] + h1 * W_c[1, 2] + h2 * W_c[2, 2] + h3 * W_c[3, 2] + h4 * W_c[4, 2]
        m3 = h0 * W_c[0, 3] + h1 * W_c[1, 3] + h2 * W_c[2, 3] + h3 * W_c[3, 3] + h4 * W_c[4, 3]
        m4 = h0 * W_c[0, 4] + h1 * W_c[1, 4] + h2 * W_c[2, 4] + h3 * W_c[3, 4] + h4 * W_c[4, 4]
        if c.nlms1:
            hn = 1.0 + (h0 * h0 + h1 * h1 + h2 * h2 + h3 * h3 + h4 * h4)
            h0, h1, h2, h3, h4 = h0 / hn, h1 / hn, h2 / hn, h3 / hn, h4 / hn
        hs = (h0, h1, h2, h3, h4)
        d0, d1, d2, d3, d4 = m0 - d0, m1 - d1, m2 - d2, m3 - d3, m4 - d4     # lam - lam_d
        v0 = u0 - (c.kd[0] * l3 + ur0)            # u - u_d  (26)
        v1 = u1 - (c.kd[1] * l4 + ur1)
        for i in range(5):
            b = c.cc1 * hs[i]
            W_c[i, 0] = W_c[i, 0] - b * d0
            W_c[i, 1] = W_c[i, 1] - b * d1
            W_c[i, 2] = W_c[i, 2] - b * d2
            W_c[i, 3] = W_c[i, 3] - b * d3
            W_c[i, 4] = W_c[i, 4] - b * d4
            b = c.ca1 * hs[i]
            W_a[i, 0] = W_a[i, 0] - b * v0
            W_a[i, 1] = W_a[i, 1] - b * v1
    return u0, u1, (n0, n1, n2, n3, n4), g, r


@njit(**JIT)
def _finite5(e):
    return (math.isfinite(e[0]) and math.isfinite(e[1]) and math.isfinite(e[2]) and math.isfinite(e[3])
            and math.isfinite(e[4]))


@njit(**JIT)
def _within(e):
    return (abs(e[0]) < E_MAX and abs(e[1]) < E_MAX and abs(e[2]) < E_MAX and abs(e[3]) < E_MAX
            and abs(e[4]) < E_MAX)


@njit(**JIT)
def _clearance(qx, qy, obs, n, best):
    for o in range(n):
        dx, dy = qx - obs[o, O_X], qy - obs[o, O_Y]
        cl = math.sqrt(dx * dx + dy * dy) - obs[o, O_RSUM]
        if cl < best or cl != cl:
            best = cl
    return best


@njit(**JIT)
def _record(k, e, ce, se, lead, obs, st, q_out, m):
    """Position q(k) into q_out[k, m] (m < 0: not kept) and the running clearance."""
    n = obs.shape[0]
    if m < 0 and n == 0:
        return
    qx, qy, _, _ = position(k, e[0], e[1], ce, se, lead)
    if m >= 0:
        q_out[k, m, 0] = qx
        q_out[k, m, 1] = qy
    if n:
        cl = _clearance(qx, qy, obs, n, st[S_CLEAR])
        st[S_CLEAR] = -np.inf if cl != cl else cl


@njit(**JIT)
def _accumulate(st, r, gamma):
    """J_r = sum_k J(k), J(k) = r(k) + gamma J(k+1) (Section 4.1.1), summed forward:
    J_r = sum_k c_k r(k) with c_k = 1 + gamma c_{k-1}."""
    ck = 1.0 + gamma * st[S_CK]
    st[S_CK] = ck
    st[S_JSUM] += ck * r


@njit(**JIT)
def _start(st, e0):
    for i in range(5):
        st[S_E + i] = e0[i]
        st[S_EBAR + i] = e0[i]
    st[S_JSUM] = 0.0
    st[S_CK] = 0.0
    st[S_CLEAR] = np.inf
    st[S_BAD] = 0.0


@njit(**JIT)
def _begin(k0, st, e_init):
    """Start a seed's pass at k0 = 0 from e_init, or resume it from its state row: (live, e(k0),
    cos e_theta, sin e_theta); live is False once the seed stopped on a non-finite state."""
    if k0 == 0:
        _start(st, e_init)
    e = (st[0], st[1], st[2], st[3], st[4])
    return st[S_BAD] < 2.0, e, math.cos(e[2]), math.sin(e[2])


@njit(**JIT)
def _stop_nonfinite(k, k1, K, st, q_out, m):
    """A non-finite state ends the seed's pass: J_r and the rest of its trajectory are nan."""
    st[S_BAD] = 2.0
    st[S_JSUM] = np.nan
    st[S_CLEAR] = -np.inf
    if m >= 0:
        for kk in range(k + 1, K + 1):
            q_out[kk, m, 0] = np.nan
            q_out[kk, m, 1] = np.nan


# ======================================================================================
# phase 1 (and CS-based RL): eqs. (22)-(27), seeds in parallel
# ======================================================================================

@njit(**JIT)
def _pass1_seed(k0, k1, lead, cv, obs, e_init, st, W_a, W_c, learn, q_out, m):
    c = unpack(cv)
    K = lead.shape[0] - 1
    live, e, ce, se = _begin(k0, st, e_init)
    if not live:
        return
    if k0 == 0:
        _record(k0, e, ce, se, lead, obs, st, q_out, m)
    h = h_of(e, c)
    for k in range(k0, k1):
        _, _, e, h, r = phase1_update(k, e, ce, se, h, W_a, W_c, lead, c, obs, learn)
        _accumulate(st, r, c.gamma)
        if not _finite5(e):
            _stop_nonfinite(k, k1, K, st, q_out, m)
            return
        if not _within(e):
            st[S_BAD] = 1.0
        ce, se = math.cos(e[2]), math.sin(e[2])
        _record(k + 1, e, ce, se, lead, obs, st, q_out, m)
    for i in range(5):
        st[S_E + i] = e[i]


@njit(**PAR)
def pass1(k0, k1, lead, cv, obs, e_init, st, W_a, W_c, active, q_out):
    """Steps [k0, k1) of a phase-1 pass (or a CS-based RL pass) of every seed j: weights
    W_a (N, 5, 2), W_c (N, 5, 5) updated in place where active[j]; state rows st (N, S);
    positions of seeds j < q_out.shape[1] into q_out (K+1, M, 2)."""
    N = st.shape[0]
    M = q_out.shape[1]
    for j in prange(N):
        _pass1_seed(k0, k1, lead, cv, obs, e_init, st[j], W_a[j], W_c[j], active[j], q_out,
                    np.int64(j) if j < M else np.int64(-1))


# ======================================================================================
# phase 2: eqs. (28)-(35) with W_a, W_c frozen, seeds in parallel
# ======================================================================================

@njit(**JIT)
def _feats_at(k, e, ce, se, lead, obs, c, out):
    """Every obstacle at step k from e(k): out[o] = G, phi_o (2), grad B_o (2), B_o (the features)."""
    cr, sr = lead[k, L_C], lead[k, L_S]
    cth, sth = cr * ce + sr * se, sr * ce - cr * se          # theta = theta_r - e_theta
    for o in range(obs.shape[0]):
        ax, ay = lead[k, L_X] - obs[o, O_X], lead[k, L_Y] - obs[o, O_Y]
        fx = cth * ax + sth * ay - e[0]            # R(theta)^T (q - q_o) = R(theta)^T (q_r - q_o) - e_xy
        fy = cth * ay - sth * ax - e[1]
        d = math.sqrt(fx * fx + fy * fy)
        G, px, py = policy_feature(fx, fy, d, obs, o, c)
        gx, gy, Bt = barrier_feature(fx, fy, d, obs, o)
        out[o, 0], out[o, 1], out[o, 2], out[o, 3], out[o, 4], out[o, 5] = G, px, py, gx, gy, Bt


@njit(**JIT)
def _advance(k, e, ce, se, u0, u1, lead, obs, c, F1):
    """e(k+1) from e(k) under u(k) by the error model (6), and the features at k + 1 into F1 (both
    passes with obstacles): (finite, e(k+1), cos and sin of its e_theta, h(e(k+1)), the
    state-dependent entries J01, J02, J12, J04, J14 of grad f). Not finite: the rest is not computed."""
    n0, n1, n2, n3, n4, J01, J02, J12, J04, J14 = error_step(e[0], e[1], e[2], e[3], e[4], ce, se, u0, u1,
                                                             lead[k, L_V], lead[k, L_OM], lead[k, L_AV],
                                                             lead[k, L_AW], c.dh, c.literal)
    e1 = (n0, n1, n2, n3, n4)
    if not _finite5(e1):
        return False, e1, 1.0, 0.0, e1, J01, J02, J12, J04, J14
    ce1, se1 = math.cos(n2), math.sin(n2)
    _feats_at(k + 1, e1, ce1, se1, lead, obs, c, F1)
    return True, e1, ce1, se1, h_of(e1, c), J01, J02, J12, J04, J14


@njit(**JIT)
def _nominal_step(k, eb, ceb, seb, W_a, lead, c):
    """e_bar(k+1) under the frozen phase-1 policy without obstacles (the nominal error of (20))."""
    u0, u1 = actor(k, h_of(eb, c), W_a, lead, c.ff)
    r = error_step(eb[0], eb[1], eb[2], eb[3], eb[4], ceb, seb, u0, u1, lead[k, L_V], lead[k, L_OM], lead[k, L_AV],
                   lead[k, L_AW], c.dh, c.literal)
    return (r[0], r[1], r[2], r[3], r[4])


@njit(**JIT)
def _critic_base(h, W_c, mu_c):
    """mu_c W_c^T h: the phase-1 critic's share of every sub-critic (28)."""
    return ((h[0] * (mu_c * W_c[0, 0]) + h[1] * (mu_c * W_c[1, 0]) + h[2] * (mu_c * W_c[2, 0])
             + h[3] * (mu_c * W_c[3, 0]) + h[4] * (mu_c * W_c[4, 0])),
            (h[0] * (mu_c * W_c[0, 1]) + h[1] * (mu_c * W_c[1, 1]) + h[2] * (mu_c * W_c[2, 1])
             + h[3] * (mu_c * W_c[3, 1]) + h[4] * (mu_c * W_c[4, 1])),
            (h[0] * (mu_c * W_c[0, 2]) + h[1] * (mu_c * W_c[1, 2]) + h[2] * (mu_c * W_c[2, 2])
             + h[3] * (mu_c * W_c[3, 2]) + h[4] * (mu_c * W_c[4, 2])),
            (h[0] * (mu_c * W_c[0, 3]) + h[1] * (mu_c * W_c[1, 3]) + h[2] * (mu_c * W_c[2, 3])
             + h[3] * (mu_c * W_c[3, 3]) + h[4] * (mu_c * W_c[4, 3])),
            (h[0] * (mu_c * W_c[0, 4]) + h[1] * (mu_c * W_c[1, 4]) + h[2] * (mu_c * W_c[2, 4])
             + h[3] * (mu_c * W_c[3, 4]) + h[4] * (mu_c * W_c[4, 4])))


@njit(**JIT)
def _pass2_seed(k0, k1, lead, cv, obs, e_init, st, W_a, W_c, eta, rho, learn, q_out, qn_out, m):
    c = unpack(cv)
    K = lead.shape[0] - 1
    n = obs.shape[0]
    gam, dh, mu = c.gamma, c.dh, c.mu
    F = np.empty((n, 6))                           # features at k: G, phi, grad B_o, B_o
    F1 = np.empty((n, 6))                          # ... at k + 1
    phi = np.empty((n, 2))                         # phi_o(k) after the gate (31)
    psi = np.empty((n, 2))                         # psi_o(k), the sub-critic's feature (28)
    lam = np.empty((n, 5))                         # lam_o(k) (28)
    off = np.zeros(n, dtype=np.bool_)
    du_o = np.empty((n, 2))                        # eta_o phi_o
    live, e, ce, se = _begin(k0, st, e_init)
    if not live:
        return
    eb = (st[5], st[6], st[7], st[8], st[9])
    ceb, seb = math.cos(eb[2]), math.sin(eb[2])
    h = h_of(e, c)
    if k0 == 0:
        if m >= 0:
            qx, qy, _, _ = position(k0, eb[0], eb[1], ceb, seb, lead)
            qn_out[k0, m, 0], qn_out[k0, m, 1] = qx, qy
        _record(k0, e, ce, se, lead, obs, st, q_out, m)
        _feats_at(k0, e, ce, se, lead, obs, c, F)
        for o in range(n):
            on = True
            if c.gate != 2:                        # B_bar_o(-1) = 0: on if B_bar_o(0) > 0
                on = F[o, 0] > 0.0
            phi[o, 0], phi[o, 1] = (F[o, 1], F[o, 2]) if on else (0.0, 0.0)
            if c.tight_critic:
                psi[o, 0], psi[o, 1] = (F[o, 3], F[o, 4]) if on else (0.0, 0.0)
            else:
                psi[o, 0], psi[o, 1] = phi[o, 0], phi[o, 1]
        b = _critic_base(h, W_c, c.mu_c)           # lam_o(0) = mu_c W_c^T h(e) + rho_o psi_o
        for o in range(n):
            for i in range(5):
                lam[o, i] = b[i] + (rho[o, i, 0] * psi[o, 0] + rho[o, i, 1] * psi[o, 1])
    else:                                          # resume: everything carried in the state row
        for o in range(n):
            s = S_OBS + P_W * o
            F[o, 0] = st[s + P_G]
            phi[o, 0], phi[o, 1] = st[s + P_PHI], st[s + P_PHI + 1]
            psi[o, 0], psi[o, 1] = st[s + P_PSI], st[s + P_PSI + 1]
            F[o, 3], F[o, 4] = st[s + P_GT], st[s + P_GT + 1]
            F[o, 5] = st[s + P_BT]
            off[o] = st[s + P_OFF] > 0.0
            for i in range(5):
                lam[o, i] = st[s + P_LAM + i]
    for k in range(k0, k1):
        # policy (31), (35): u = sat(W_a^T h(e) + u_r + sum_o eta_o phi_o)
        v0, v1 = actor_near(k, h, W_a, lead, c, F, obs)
        du0, du1 = _field_input(eta, phi, du_o, v0, v1, c)
        u0, u1 = v0 + du0, v1 + du1
        # stage cost r_2(k) = n (|e - e_bar|^2_Q2 + |du|^2_R2) + mu sum_o B_o(q)   (20)
        r = 0.0
        for i in range(5):
            r += c.Q2[i] * ((e[i] - eb[i]) * (e[i] - eb[i]))
        r = n * (r + c.R2[0] * du0 * du0 + c.R2[1] * du1 * du1)
        bs = 0.0
        for o in range(n):
            bs += F[o, 5]
        r += mu * bs
        _accumulate(st, r, gam)
        # the error model (6) and the state-dependent entries of grad f
        ok, e1, ce1, se1, g, J01, J02, J12, J04, J14 = _advance(k, e, ce, se, u0, u1, lead, obs, c, F1)
        if not ok:
            _stop_nonfinite(k, k1, K, st, q_out, m)
            return
        z = (c.q2[0] * (e[0] - eb[0]), c.q2[1] * (e[1] - eb[1]), c.q2[2] * (e[2] - eb[2]),
             c.q2[3] * (e[3] - eb[3]), c.q2[4] * (e[4] - eb[4]))
        b = _critic_base(g, W_c, c.mu_c)           # mu_c W_c^T h(e(k+1))
        for o in range(n):
            # Algorithm 1, l. 27-28: the field term at k + 1 is on while B_bar_o increases
            px, py = F1[o, 1], F1[o, 2]
            on, off[o] = gate(F1[o, 0], F[o, 0], off[o], c.gate, hold_level(obs, o, c))
            if not on:
                px = py = 0.0
            if c.tight_critic:                     # ("none": never switched off)
                p0, p1 = (F1[o, 3], F1[o, 4]) if on or c.gate == 2 else (0.0, 0.0)
            else:
                p0, p1 = px, py
            # sub-critic (28) at k + 1: lam_o = mu_c W_c^T h(e) + rho_o psi_o
            l0 = b[0] + (rho[o, 0, 0] * p0 + rho[o, 0, 1] * p1)
            l1 = b[1] + (rho[o, 1, 0] * p0 + rho[o, 1, 1] * p1)
            l2 = b[2] + (rho[o, 2, 0] * p0 + rho[o, 2, 1] * p1)
            l3 = b[3] + (rho[o, 3, 0] * p0 + rho[o, 3, 1] * p1)
            l4 = b[4] + (rho[o, 4, 0] * p0 + rho[o, 4, 1] * p1)
            if learn:
                # target (29): 2 Q2 (e - e_bar) + mu (dq/de)^T grad B_o(q) + gamma grad_f^T lam_o(k+1)
                gx, gy = F[o, 3], F[o, 4]              # robot-frame grad B_o at k
                t = costate_f(l0, l1, l2, l3, l4, J01, J02, J12, J04, J14, dh, c.literal)
                d0 = t[0] * gam + z[0] - mu * gx
                d1 = t[1] * gam + z[1] - mu * gy
                d2 = t[2] * gam + z[2] + mu * (e[0] * gy - e[1] * gx)
                d3 = t[3] * gam + z[3]
                d4 = t[4] * gam + z[4]
                if c.full_target:                  # + gamma (du/de)^T grad_g^T lam_o(k+1)  (NOTES 6)
                    gl0, gl1 = -dh * l3, -dh * l4
                    d0 += (gam * dact(h[0], c.linear, c.hs[0])) * (gl0 * W_a[0, 0] + gl1 * W_a[0, 1])
                    d1 += (gam * dact(h[1], c.linear, c.hs[1])) * (gl0 * W_a[1, 0] + gl1 * W_a[1, 1])
                    d2 += (gam * dact(h[2], c.linear, c.hs[2])) * (gl0 * W_a[2, 0] + gl1 * W_a[2, 1])
                    d3 += (gam * dact(h[3], c.linear, c.hs[3])) * (gl0 * W_a[3, 0] + gl1 * W_a[3, 1])
                    d4 += (gam * dact(h[4], c.linear, c.hs[4])) * (gl0 * W_a[4, 0] + gl1 * W_a[4, 1])
                # sub-actor target T_o = eps_o^d / 2R_2 (32), bounded like u
                T0, T1 = bound(c.kT[0] * l3, c.kT[1] * l4, v0, v1, c)
                # sub-critic step (30): rho_o -= beta_c (lam_o - lam_o^d) psi_o^T (/ (1 + |psi_o|^2))
                q0, q1 = psi[o, 0], psi[o, 1]
                d0, d1, d2, d3, d4 = lam[o, 0] - d0, lam[o, 1] - d1, lam[o, 2] - d2, lam[o, 3] - d3, lam[o, 4] - d4
                if c.nlms_c:
                    nq = 1.0 + (q0 * q0 + q1 * q1)
                    d0, d1, d2, d3, d4 = d0 / nq, d1 / nq, d2 / nq, d3 / nq, d4 / nq
                cc = c.cc2
                rho[o, 0, 0] -= cc * (d0 * q0)
                rho[o, 0, 1] -= cc * (d0 * q1)
                rho[o, 1, 0] -= cc * (d1 * q0)
                rho[o, 1, 1] -= cc * (d1 * q1)
                rho[o, 2, 0] -= cc * (d2 * q0)
                rho[o, 2, 1] -= cc * (d2 * q1)
                rho[o, 3, 0] -= cc * (d3 * q0)
                rho[o, 3, 1] -= cc * (d3 * q1)
                rho[o, 4, 0] -= cc * (d4 * q0)
                rho[o, 4, 1] -= cc * (d4 * q1)
                # sub-actor step (34): eta_o -= beta_a (eta_o phi_o - T_o) phi_o^T (/ (1 + |phi_o|^2))
                x, y = du_o[o, 0] - T0, du_o[o, 1] - T1
                q0, q1 = phi[o, 0], phi[o, 1]
                if c.nlms_a:
                    nq = 1.0 + (q0 * q0 + q1 * q1)
                    x, y = x / nq, y / nq
                eta[o, 0, 0] -= c.ca2[0] * (x * q0)
                eta[o, 0, 1] -= c.ca2[0] * (x * q1)
                eta[o, 1, 0] -= c.ca2[1] * (y * q0)
                eta[o, 1, 1] -= c.ca2[1] * (y * q1)
                # lam_o(k+1) with the updated rho_o is the next step's lam_o(k)
                l0 = b[0] + (rho[o, 0, 0] * p0 + rho[o, 0, 1] * p1)
                l1 = b[1] + (rho[o, 1, 0] * p0 + rho[o, 1, 1] * p1)
                l2 = b[2] + (rho[o, 2, 0] * p0 + rho[o, 2, 1] * p1)
                l3 = b[3] + (rho[o, 3, 0] * p0 + rho[o, 3, 1] * p1)
                l4 = b[4] + (rho[o, 4, 0] * p0 + rho[o, 4, 1] * p1)
            lam[o, 0], lam[o, 1], lam[o, 2], lam[o, 3], lam[o, 4] = l0, l1, l2, l3, l4
            phi[o, 0], phi[o, 1] = px, py
            psi[o, 0], psi[o, 1] = p0, p1
        F, F1 = F1, F
        e, h, ce, se = e1, g, ce1, se1
        eb = _nominal_step(k, eb, ceb, seb, W_a, lead, c)
        ceb, seb = math.cos(eb[2]), math.sin(eb[2])
        if not _within(e):
            st[S_BAD] = 1.0
        _record(k + 1, e, ce, se, lead, obs, st, q_out, m)
        if m >= 0:
            qx, qy, _, _ = position(k + 1, eb[0], eb[1], ceb, seb, lead)
            qn_out[k + 1, m, 0], qn_out[k + 1, m, 1] = qx, qy
    for i in range(5):
        st[S_E + i] = e[i]
        st[S_EBAR + i] = eb[i]
    for o in range(n):
        s = S_OBS + P_W * o
        st[s + P_G] = F[o, 0]
        st[s + P_PHI], st[s + P_PHI + 1] = phi[o, 0], phi[o, 1]
        st[s + P_PSI], st[s + P_PSI + 1] = psi[o, 0], psi[o, 1]
        st[s + P_GT], st[s + P_GT + 1] = F[o, 3], F[o, 4]
        st[s + P_BT] = F[o, 5]
        st[s + P_OFF] = 1.0 if off[o] else 0.0
        for i in range(5):
            st[s + P_LAM + i] = lam[o, i]


@njit(**PAR)
def pass2(k0, k1, lead, cv, obs, e_init, st, W_a, W_c, eta, rho, active, q_out, qn_out):
    """Steps [k0, k1) of a phase-2 pass of every seed j: eta (N, n, 2, 2) and rho (N, n, 5, 2)
    updated in place where active[j], W_a and W_c frozen; the nominal e_bar is propagated
    alongside (no (K+1, N, 5) array); positions of seeds j < M into q_out and qn_out (K+1, M, 2)."""
    N = st.shape[0]
    M = q_out.shape[1]
    for j in prange(N):
        _pass2_seed(k0, k1, lead, cv, obs, e_init, st[j], W_a[j], W_c[j], eta[j], rho[j], active[j],
                    q_out, qn_out, np.int64(j) if j < M else np.int64(-1))


# ======================================================================================
# CS-based RL with obstacle features (Variant.cs_features = "field"): one actor-critic pass
# ======================================================================================

@njit(**JIT)
def _csf_seed(k0, k1, lead, cv, obs, e_init, st, W_a, W_c, eta, rho, learn, q_out, m):
    """One pass of the obstacle-aware CS-based RL: the phase-1 actor-critic (22)-(27) on the world
    with obstacles, its features h = [tanh(e); phi_o] (phi_o gated as in the deployed law):
      u = sat(W_a^T tanh(e) + u_r + sum_o eta_o phi_o)                           (the law (35))
      lam = W_c^T tanh(e) + sum_o rho_o phi_o
      lam_d = 2 Q1 e + gamma grad_f^T lam(k+1) + mu sum_o (dq/de)^T grad B_o    (23) + the barrier
      u_d = u_r + 1/2 gamma dh R1^-1 lam(k+1)[3:]                                 (26)
    with r = r_1 + mu sum_o B_o (B_o with the critic margin, D3); W_a, W_c are stepped by the
    phase-1 rule (24), (27) (D8) and eta_o, rho_o by P-DHP's sub-actor and sub-critic rules (30), (34)
    (D6) along phi_o, at the rates alpha_a * actor_rate_scale and alpha_c."""
    c = unpack(cv)
    K = lead.shape[0] - 1
    n = obs.shape[0]
    gam, dh, mu = c.gamma, c.dh, c.mu
    F = np.empty((n, 6))                           # features at k: G, phi, grad B_o, B_o
    F1 = np.empty((n, 6))                          # ... at k + 1
    phi = np.empty((n, 2))                         # phi_o(k) after the gate
    phi1 = np.empty((n, 2))                        # phi_o(k+1) after the gate
    lam1 = np.empty(5)                             # lam(k+1) and lam(k) of the critic
    lam0 = np.empty(5)
    du_o = np.empty((n, 2))                        # eta_o phi_o
    off = np.zeros(n, dtype=np.bool_)
    live, e, ce, se = _begin(k0, st, e_init)
    if not live:
        return
    h = h_of(e, c)
    _feats_at(k0, e, ce, se, lead, obs, c, F)
    if k0 == 0:
        _record(k0, e, ce, se, lead, obs, st, q_out, m)
        for o in range(n):
            on = True if c.gate == 2 else F[o, 0] > 0.0     # B_bar_o(-1) = 0: on if B_bar_o(0) > 0
            phi[o, 0], phi[o, 1] = (F[o, 1], F[o, 2]) if on else (0.0, 0.0)
    else:                                          # resume: the gate state from the state row
        for o in range(n):
            s = S_OBS + P_W * o
            phi[o, 0], phi[o, 1] = st[s + P_PHI], st[s + P_PHI + 1]
            off[o] = st[s + P_OFF] > 0.0
    for k in range(k0, k1):
        ur0, ur1 = lead[k, L_AV], lead[k, L_AW]
        v0, v1 = actor_near(k, h, W_a, lead, c, F, obs)
        du0, du1 = _field_input(eta, phi, du_o, v0, v1, c)
        u0, u1 = v0 + du0, v1 + du1
        r = stage_cost_1(e, u0, u1, ur0, ur1, c)
        for o in range(n):
            r += mu * F[o, 5]
        _accumulate(st, r, gam)
        ok, e1, ce1, se1, g, J01, J02, J12, J04, J14 = _advance(k, e, ce, se, u0, u1, lead, obs, c, F1)
        if not ok:
            _stop_nonfinite(k, k1, K, st, q_out, m)
            return
        for o in range(n):
            on, off[o] = gate(F1[o, 0], F[o, 0], off[o], c.gate, hold_level(obs, o, c))
            phi1[o, 0], phi1[o, 1] = (F1[o, 1], F1[o, 2]) if on else (0.0, 0.0)
        if learn:
            for i in range(5):
                lam1[i] = lam0[i] = 0.0
            for i in range(5):
                for j in range(5):
                    lam1[i] += W_c[j, i] * g[j]
                    lam0[i] += W_c[j, i] * h[j]
                for o in range(n):
                    lam1[i] += rho[o, i, 0] * phi1[o, 0] + rho[o, i, 1] * phi1[o, 1]
                    lam0[i] += rho[o, i, 0] * phi[o, 0] + rho[o, i, 1] * phi[o, 1]
            t = costate_f(lam1[0], lam1[1], lam1[2], lam1[3], lam1[4], J01, J02, J12, J04, J14, dh, c.literal)
            d0 = t[0] * gam + c.q1[0] * e[0]
            d1 = t[1] * gam + c.q1[1] * e[1]
            d2 = t[2] * gam + c.q1[2] * e[2]
            d3 = t[3] * gam + c.q1[3] * e[3]
            d4 = t[4] * gam + c.q1[4] * e[4]
            for o in range(n):                     # + mu (dq/de)^T grad B_o, robot frame (as in (29))
                gx, gy = F[o, 3], F[o, 4]
                d0 -= mu * gx
                d1 -= mu * gy
                d2 += mu * (e[0] * gy - e[1] * gx)
            dl = (lam0[0] - d0, lam0[1] - d1, lam0[2] - d2, lam0[3] - d3, lam0[4] - d4)     # lam - lam_d
            x0 = u0 - (c.kd[0] * lam1[3] + ur0)    # u - u_d  (26)
            x1 = u1 - (c.kd[1] * lam1[4] + ur1)
            nh = 1.0
            if c.nlms1:
                nh += h[0] * h[0] + h[1] * h[1] + h[2] * h[2] + h[3] * h[3] + h[4] * h[4]
            bc, ba = c.cc1 / nh, c.ca1 / nh
            for i in range(5):
                for j in range(5):
                    W_c[i, j] -= bc * h[i] * dl[j]
                W_a[i, 0] -= ba * h[i] * x0
                W_a[i, 1] -= ba * h[i] * x1
            for o in range(n):                     # the obstacle weights: P-DHP's sub-critic and
                q0, q1 = phi[o, 0], phi[o, 1]      # sub-actor steps (30), (34) with D6, at CS rates
                nq = 1.0 + (q0 * q0 + q1 * q1)
                bq, aq = c.csf_c / nq, c.csf_a / nq
                for i in range(5):
                    rho[o, i, 0] -= bq * dl[i] * q0
                    rho[o, i, 1] -= bq * dl[i] * q1
                eta[o, 0, 0] -= aq * x0 * q0
                eta[o, 0, 1] -= aq * x0 * q1
                eta[o, 1, 0] -= aq * x1 * q0
                eta[o, 1, 1] -= aq * x1 * q1
        for o in range(n):
            phi[o, 0], phi[o, 1] = phi1[o, 0], phi1[o, 1]
        F, F1 = F1, F
        e, h, ce, se = e1, g, ce1, se1
        if not _within(e):
            st[S_BAD] = 1.0
        _record(k + 1, e, ce, se, lead, obs, st, q_out, m)
    for i in range(5):
        st[S_E + i] = e[i]
    for o in range(n):
        s = S_OBS + P_W * o
        st[s + P_PHI], st[s + P_PHI + 1] = phi[o, 0], phi[o, 1]
        st[s + P_OFF] = 1.0 if off[o] else 0.0


@njit(**PAR)
def pass_csf(k0, k1, lead, cv, obs, e_init, st, W_a, W_c, eta, rho, active, q_out):
    """Steps [k0, k1) of an obstacle-aware CS-based RL pass of every seed j: W_a, W_c, eta, rho
    updated in place where active[j]; positions of seeds j < q_out.shape[1] into q_out."""
    N = st.shape[0]
    M = q_out.shape[1]
    for j in prange(N):
        _csf_seed(k0, k1, lead, cv, obs, e_init, st[j], W_a[j], W_c[j], eta[j], rho[j], active[j], q_out,
                  np.int64(j) if j < M else np.int64(-1))


# ======================================================================================
# the deployed policy (35) and the closed loop in the global frame
# ======================================================================================

@njit(**JIT)
def policy_u(k, x, y, cth, sth, e, W_a, eta, lead, c, obs, use_field, G_prev, off):
    """u(k) = sat(W_a^T h(e) + u_r + sum_o eta_o phi_o) (35), W_a^T h given way near obstacles (D17),
    at the position (x, y) with heading cos, sin (cth, sth); phi_o switched off per Algorithm 1 l. 27-28 (the gate state
    G_prev (n,) and off (n,) (1.0: off) is updated in place) and outside the detection sector.
    Without ``use_field`` (CS-based RL, no obstacles): unbounded W_a^T h(e) + u_r."""
    u0, u1 = actor(k, h_of(e, c), W_a, lead, c.ff)
    if not use_field:
        return u0, u1
    d0, d1, s = field_term(x, y, cth, sth, eta, c, obs, G_prev, off)
    u0, u1 = give_way(k, u0, u1, s, lead, c)
    d0, d1 = bound(d0, d1, u0, u1, c)
    return u0 + d0, u1 + d1


@njit(**JIT)
def field_term(x, y, cth, sth, eta, c, obs, G_prev, off):
    """sum_o eta_o phi_o at (x, y) with heading cos, sin (cth, sth), before the bound of D7;
    phi_o gated per Algorithm 1 l. 27-28 (G_prev, off updated in place) and by the sector; with
    D17's gain s = prod_o w_o^ubar_p on actor-1's feedback at the same distances: (d0, d1, s)."""
    d0 = d1 = 0.0
    s = 1.0
    for o in range(obs.shape[0]):
        dx, dy = x - obs[o, O_X], y - obs[o, O_Y]
        fx, fy = cth * dx + sth * dy, cth * dy - sth * dx      # R(theta)^T (q - q_o)
        d = math.sqrt(fx * fx + fy * fy)
        G, px, py = policy_feature(fx, fy, d, obs, o, c)
        on, is_off = gate(G, G_prev[o], off[o] > 0.0, c.gate, hold_level(obs, o, c))
        off[o] = 1.0 if is_off else 0.0
        G_prev[o] = G
        if not on:
            px = py = 0.0
        d0 += eta[o, 0, 0] * px + eta[o, 0, 1] * py
        d1 += eta[o, 1, 0] * px + eta[o, 1, 1] * py
        if c.ubar_p > 0.0:
            s *= ubar_gain(d, obs, o, c)
    return d0, d1, s


@njit(**JIT)
def input_parts(lead, cv, obs, W_a, eta, use_field, P, E, ubar_out, field_out):
    """The deployed input's parts along a recorded rollout of one robot (P, E (K+1, 5) states
    and errors): actor-1's u_bar = W_a^T h(e) (+ u_r) (25), given way near obstacles (D17), and the
    field term sum_o eta_o phi_o before its bound (the gate replayed along the recorded positions), each (K, 2). The applied
    u is bound(u_bar + field) (D7): where the bound is active it differs from their sum."""
    c = unpack(cv)
    n = obs.shape[0]
    G_prev = np.zeros(n)
    off = np.zeros(n)
    for k in range(ubar_out.shape[0]):
        u0, u1 = actor(k, h_of(E[k], c), W_a, lead, c.ff)
        if use_field:
            th = P[k, 2]
            d0, d1, s = field_term(P[k, 0], P[k, 1], math.cos(th), math.sin(th), eta, c, obs, G_prev, off)
            u0, u1 = give_way(k, u0, u1, s, lead, c)
            field_out[k, 0], field_out[k, 1] = d0, d1
        else:
            field_out[k, 0] = field_out[k, 1] = 0.0
        ubar_out[k, 0], ubar_out[k, 1] = u0, u1


@njit(**JIT)
def tracking_error(pr, x, y, c, s, th, v, om):
    """e = T(lead - p) of eqs. (3)-(4) with c, s = cos theta, sin theta, e_theta wrapped to
    [-pi, pi) (model.tracking_error)."""
    dx, dy = pr[L_X] - x, pr[L_Y] - y
    dth = (pr[L_TH] - th + np.pi) % (2.0 * np.pi) - np.pi
    return (c * dx + s * dy, -s * dx + c * dy, dth, pr[L_V] - v, pr[L_OM] - om)


# metrics of a rollout, per robot (the columns of ``rollout``'s ``met``; evaluate.rollout_metrics)
R_DIVERGED, R_CLEAR, R_PATH, R_FINAL, R_JE_SUM, R_JE_N = 0, 1, 2, 3, 4, 5
ROLL_COLS = 6


@njit(**JIT)
def _rollout_one(p0, lead, cv, obs, W_a, W_c, eta, use_field, learn_online, P_out, E_out, U_out, m, met):
    c = unpack(cv)
    K = lead.shape[0] - 1
    n = obs.shape[0]
    G_prev = np.zeros(n)
    off = np.zeros(n)
    x, y, th, v, om = p0[0], p0[1], p0[2], p0[3], p0[4]
    cth, sth = math.cos(th), math.sin(th)
    e = tracking_error(lead[0], x, y, cth, sth, th, v, om)
    diverged = False
    clear = np.inf
    path = 0.0
    je, jn = 0.0, 0
    dh = c.dh
    for k in range(K + 1):
        if m >= 0:
            P_out[k, m, 0], P_out[k, m, 1], P_out[k, m, 2], P_out[k, m, 3], P_out[k, m, 4] = x, y, th, v, om
            for i in range(5):
                E_out[k, m, i] = e[i]
        near = False
        for o in range(n):
            dx, dy = x - obs[o, O_X], y - obs[o, O_Y]
            d = math.sqrt(dx * dx + dy * dy)
            if d - obs[o, O_RSUM] < clear:
                clear = d - obs[o, O_RSUM]
            if d <= c.r_d:
                near = True
        if near:
            je += math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3] + e[4] * e[4])
            jn += 1
        if k == K:
            break
        u0, u1 = policy_u(k, x, y, cth, sth, e, W_a, eta, lead, c, obs, use_field, G_prev, off)
        if learn_online:                       # CS-based RL keeps learning online (Section 4.1.2)
            h = h_of(e, c)
            phase1_update(k, e, math.cos(e[2]), math.sin(e[2]), h, W_a, W_c, lead, c, obs, learn_online)
        if not (math.isfinite(u0) and math.isfinite(u1)):
            u0 = u1 = 0.0
            diverged = True
        if m >= 0:
            U_out[k, m, 0], U_out[k, m, 1] = u0, u1
        x1, y1 = x + dh * v * cth, y + dh * v * sth        # forward Euler of eq. (1) (flush: as error_step)
        th1, v1, om1 = flush(th + dh * om), flush(v + dh * u0), flush(om + dh * u1)
        cth1, sth1 = math.cos(th1), math.sin(th1)
        e1 = tracking_error(lead[k + 1], x1, y1, cth1, sth1, th1, v1, om1)
        e1 = (flush(e1[0]), flush(e1[1]), flush(e1[2]), flush(e1[3]), flush(e1[4]))
        if not _within(e1):                    # diverged: frozen, so the arrays stay finite
            diverged = True
            x1, y1, th1, v1, om1, e1, cth1, sth1 = x, y, th, v, om, e, cth, sth
        path += math.sqrt((x1 - x) * (x1 - x) + (y1 - y) * (y1 - y))
        x, y, th, v, om, e, cth, sth = x1, y1, th1, v1, om1, e1, cth1, sth1
    met[R_DIVERGED] = 1.0 if diverged else 0.0
    met[R_CLEAR] = clear
    met[R_PATH] = path
    met[R_FINAL] = math.sqrt(e[0] * e[0] + e[1] * e[1])
    met[R_JE_SUM] = je
    met[R_JE_N] = jn
    return x, y


@njit(**PAR)
def rollout(p0, lead, cv, obs, W_a, W_c, eta, use_field, learn_online, P_out, E_out, U_out, met, q_end):
    """The deployed policy of robot j (weights W_a[j] or W_a[0] when one set is given) in closed loop
    with eq. (1) (forward Euler, frozen once |e| >= E_MAX, u = 0 where non-finite), as
    evaluate.simulate. Robots j < P_out.shape[1] are stored in P_out, E_out (K+1, M, 5) and U_out
    (K, M, 2); every robot's metrics go to met (N, ROLL_COLS) and its final position to q_end (N, 2).
    With learn_online the weights are copied per robot and keep learning (CS-based RL)."""
    N = met.shape[0]
    M = P_out.shape[1]
    for j in prange(N):
        w = np.int64(j) if W_a.shape[0] > 1 else np.int64(0)
        Wa = W_a[w].copy() if learn_online else W_a[w]
        Wc = W_c[w].copy() if learn_online else W_c[w]
        q_end[j, 0], q_end[j, 1] = _rollout_one(p0, lead, cv, obs, Wa, Wc, eta[w], use_field, learn_online,
                                                P_out, E_out, U_out, np.int64(j) if j < M else np.int64(-1), met[j])


def robot_width(n_obs: int) -> int:
    """Columns of a robot's row R[j] of ``policy_step``: W_a (10), W_c (25), eta (4 n), G_prev (n), off (n)."""
    return 35 + 6 * n_obs


@njit(**JIT)
def robot_views(r, n):
    """W_a (5, 2), W_c (5, 5), eta (n, 2, 2), G_prev (n,), off (n,) as views of a robot's row r."""
    return (r[0:10].reshape((5, 2)), r[10:35].reshape((5, 5)), r[35:35 + 4 * n].reshape((n, 2, 2)),
            r[35 + 4 * n:35 + 5 * n], r[35 + 5 * n:35 + 6 * n])


@njit(**JIT)
def policy_step(k, p, e, R, lead, cv, obs, mode, u_out):
    """One step of (35) for N robots (p, e (N, 5)) from Python, into u_out (N, 2). R (N, robot_width)
    holds each robot's W_a, W_c, eta and gate state (``robot_views``), updated in place; mode bit 1:
    the field term is used, bit 2: the weights keep learning online (CS-based RL). (Few arguments:
    each one costs ~0.1-0.2 us of dispatch on every call.)"""
    c = unpack(cv)
    n = obs.shape[0]
    use_field, learn_online = (mode & 1) != 0, (mode & 2) != 0
    for j in range(p.shape[0]):
        W_a, W_c, eta, G_prev, off = robot_views(R[j], n)
        ej = (e[j, 0], e[j, 1], e[j, 2], e[j, 3], e[j, 4])
        u0, u1 = policy_u(k, p[j, 0], p[j, 1], math.cos(p[j, 2]), math.sin(p[j, 2]), ej, W_a, eta, lead, c,
                          obs, use_field, G_prev, off)
        if learn_online:
            phase1_update(k, ej, math.cos(ej[2]), math.sin(ej[2]), h_of(ej, c), W_a, W_c, lead, c, obs,
                          learn_online)
        u_out[j, 0], u_out[j, 1] = u0, u1
    return u_out
