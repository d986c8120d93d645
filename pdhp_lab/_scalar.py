"""Training passes in plain Python floats, seed after seed (``Learner(..., fast=None/True)``).

For a few seeds the batched passes of ``learner.Learner`` spend their time in numpy's
per-call overhead on (N, 5) arrays. ``pass1`` and ``pass2`` run the same
equations, step for step and in the same order, on Python floats, one seed's
whole pass after the other's (``learner.SCALAR_MAX_SEEDS``: the default up to which
this is faster):

  phase 1 / CS-based RL  eqs. (22)-(27), (23) with mu (dq/de)^T grad B_o for CS-RL
  phase 2                eqs. (28)-(35), W_a and W_c frozen

grad f is the identity plus six state-dependent entries and three constant ones
(``learner._jac_template``), so grad_f^T lam is written out entry by entry. The
fields are the stacked radial profiles of ``_Fields.fast_rf`` (phase 2) and
``fields.radial_barrier`` (CS-RL's cost), evaluated per obstacle. What follows
the inner loop (J_r from E and U / DU, positions, clearance, divergence) is the
learner's own vectorised code (``Learner._finish1`` / ``_finish2``).

A seed's weights live in local lists during its pass and are written back into its
row j of ``W_a`` (N, 5, 2), ``W_c`` (N, 5, 5), ``eta`` (N, n, 2, 2), ``rho`` (N, n, 5, 2)
when the pass ends, also when ``poll()`` raises (stop: the seeds after j keep the
weights of the previous pass) or the arithmetic does. The seeds share nothing, so
seed k of a batch equals seed k alone bit for bit.
Results equal the batched path to rounding (tests/test_learner_scalar.py), not
bit for bit: numpy's matmul sums in its own order.

Non-finite values: Python's float arithmetic gives inf / nan like numpy under
``np.errstate(all="ignore")``, but ``math.cos(inf)`` raises ValueError (and a
division by zero would raise ZeroDivisionError). Such an error ends the pass;
the remaining rows of E are nan, so ``Learner._check_divergence`` marks the
seed diverged and nothing raises.
This module imports numpy only.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

__all__ = ["unsupported", "pass1", "pass2", "nominal"]

_ARITH = (OverflowError, ValueError, ZeroDivisionError)


def unsupported(method: str, variant, n_obs: int) -> Optional[str]:
    """Why the scalar path cannot train ``variant``: ``"field=value"`` of the first
    Variant field it does not implement, or None when it can.

    Phase 1 and CS-based RL support every Variant value except ``activation``
    other than "tanh" (the scalar code uses math.tanh and 1 - h^2). Phase 2
    (P-DHP with obstacles) also needs ``actor_update="online"`` (the per-pass
    least-squares step of (33) is batched-only) and ``full_target=False``.
    """
    if variant.activation != "tanh":
        return f"activation={variant.activation!r}"
    if method == "pdhp" and n_obs > 0:
        if variant.actor_update == "pass":
            return f"actor_update={variant.actor_update!r}"
        if variant.full_target:
            return f"full_target={variant.full_target!r}"
    return None


def _cs_constants(L) -> list:
    """Per obstacle, the radial profile of CS-based RL's shaping cost mu B (``fields.radial_barrier``):
    (q_o x, q_o y [m], 1/rho, kappa/2, kappa, delta, s1/2, s1, s2, s3, rho [m], R(b_o) as 2x2 lists or None
    when grad B is not rotated towards the passing side)."""
    from .fields import effective_delta_o

    f, P, V = L.f, L.P, L.variant
    n = f.n
    if V.cs_field == "expanded":
        rho = np.full(n, float(P.r_d))
        kap = np.full(n, float(P.kappa_bar_o))
        dl = np.full(n, float(P.delta_bar_o))
    else:                                           # tight B_o, support r + r_o + critic_margin
        rho = f.r_o + f.margin + f.r
        kap = np.full(n, float(P.kappa_o))
        dl = np.broadcast_to(effective_delta_o(P.delta_o, f.r_o + f.margin, f.r), (n,))
    rot = V.cs_side and f.rotate
    out = []
    for o in range(n):
        r, k, d = float(rho[o]), float(kap[o]), float(dl[o])
        ir = 1.0 / r
        if d > 0:                                   # s3, s2, s1 = B, B', B'' at delta (36)
            x = max(d, 1e-12)
            w = 1.0 / x - ir
            s3, s2, s1 = 0.5 * k * w * w, -k * w / (x * x), k * (1.0 / x ** 4 + 2.0 * w / x ** 3)
            if not d < r:                           # a relaxation radius outside the support
                s3 = s2 = s1 = 0.0
        else:
            s3 = s2 = s1 = 0.0
        R = f.rot[o].tolist() if rot else None
        out.append((float(f.q_o[o, 0]), float(f.q_o[o, 1]), ir, 0.5 * k, k, d, 0.5 * s1, s1, s2, s3, r, R))
    return out


def _model_step(e0, e1, e2, e3, e4, u0, u1, vr, omr, ur0, ur1, dh, lit):
    """e(k+1) of the error model (6) and the six state-dependent entries of grad f
    (J01, J02, J12, J04, J14; J10 = -J01), as ``learner._model_step`` for one robot."""
    c, s = math.cos(e2), math.sin(e2)
    om = omr - e4
    r1 = vr * s - om * e0
    if lit:
        r1 += vr - e3
    return (e0 + dh * (om * e1 + e3 + (vr * c - vr)), e1 + dh * r1, e2 + dh * e4,
            e3 + dh * (ur0 - u0), e4 + dh * (ur1 - u1),
            dh * om, (-dh * vr) * s, (dh * vr) * c, -dh * e1, dh * e0)


def pass1(L, active: np.ndarray, poll):
    """Phase 1 (and CS-based RL): eqs. (22)-(27), as ``Learner._pass1``, seed after seed;
    returns the ``PassResult`` of all seeds."""
    rows = [_pass1_seed(L, j, bool(active[j]), poll) for j in range(L.N)]
    E, U = _arrays([r[0] for r in rows], [r[1] for r in rows], L.K, 2)
    Bsum = None
    if L.method == "cs-rl" and L.f.n > 0:
        Bsum = np.full((L.K, L.N), np.nan)
        for j, r in enumerate(rows):
            Bsum[:len(r[2]), j] = r[2]
    return L._finish1(E, U, Bsum, active)


def _pass1_seed(L, j: int, active: bool, poll):
    """One phase-1 pass of seed j; its weights are updated in place. Returns the rows
    it produced: e (up to K+1), u (up to K) and CS-RL's sum_o B_o (up to K)."""
    from .learner import POLL_STEPS

    lead, dh, P, V = L.lead, float(L.sc.dh), L.P, L.variant     # dh [s]
    K = L.K
    gam = float(P.gamma)
    lit = V.literal_error_model
    cs = L.method == "cs-rl" and L.f.n > 0
    a = 1.0 if active else 0.0                     # an inactive seed is rolled out, its steps are 0
    ca, cc = (2 * P.alpha_a) * a, (2 * P.alpha_c) * a
    nlms = V.phase1_nlms
    q10, q11, q12, q13, q14 = (2.0 * L.Q1d).tolist()
    kd0, kd1 = (0.5 * gam * dh / L.R1d).tolist()   # u_d = kd lam(k+1)[3:] + u_r
    ff = bool(V.feedforward_ur)
    vr_l, omr_l = lead.p_r[:, 3].tolist(), lead.p_r[:, 4].tolist()
    thr_l, qr_l = lead.p_r[:, 2].tolist(), lead.p_r[:, :2].tolist()
    ur_l = lead.u_r.tolist()
    mu = float(P.mu)
    obs = _cs_constants(L) if cs else []
    W_a = L.W_a[j].tolist()                        # rows i: [W_a[i, 0], W_a[i, 1]]
    W_c = L.W_c[j].tolist()
    Es, Us, Bs = [], [], []
    sqrt, cos, sin, tanh = math.sqrt, math.cos, math.sin, math.tanh
    step = _model_step
    e0, e1, e2, e3, e4 = L.e0.tolist()
    Es.append((e0, e1, e2, e3, e4))
    h0, h1, h2, h3, h4 = tanh(e0), tanh(e1), tanh(e2), tanh(e3), tanh(e4)
    try:
        for k in range(K):
            if k % POLL_STEPS == 0:
                poll()
            vr, omr = vr_l[k], omr_l[k]
            ur0, ur1 = ur_l[k]
            A0, A1, A2, A3, A4 = W_a
            C0, C1, C2, C3, C4 = W_c
            # actor-1 (25): u = W_a^T h(e) + u_r
            u0 = h0 * A0[0] + h1 * A1[0] + h2 * A2[0] + h3 * A3[0] + h4 * A4[0]
            u1 = h0 * A0[1] + h1 * A1[1] + h2 * A2[1] + h3 * A3[1] + h4 * A4[1]
            if ff:
                u0 += ur0
                u1 += ur1
            Us.append((u0, u1))
            # error model (6) and the state-dependent entries of grad f
            n0, n1, n2, n3, n4, J01, J02, J12, J04, J14 = step(e0, e1, e2, e3, e4, u0, u1, vr, omr,
                                                               ur0, ur1, dh, lit)
            g0, g1, g2, g3, g4 = tanh(n0), tanh(n1), tanh(n2), tanh(n3), tanh(n4)
            # critic-1 (22) at k + 1 and k
            l0 = g0 * C0[0] + g1 * C1[0] + g2 * C2[0] + g3 * C3[0] + g4 * C4[0]
            l1 = g0 * C0[1] + g1 * C1[1] + g2 * C2[1] + g3 * C3[1] + g4 * C4[1]
            l2 = g0 * C0[2] + g1 * C1[2] + g2 * C2[2] + g3 * C3[2] + g4 * C4[2]
            l3 = g0 * C0[3] + g1 * C1[3] + g2 * C2[3] + g3 * C3[3] + g4 * C4[3]
            l4 = g0 * C0[4] + g1 * C1[4] + g2 * C2[4] + g3 * C3[4] + g4 * C4[4]
            m0 = h0 * C0[0] + h1 * C1[0] + h2 * C2[0] + h3 * C3[0] + h4 * C4[0]
            m1 = h0 * C0[1] + h1 * C1[1] + h2 * C2[1] + h3 * C3[1] + h4 * C4[1]
            m2 = h0 * C0[2] + h1 * C1[2] + h2 * C2[2] + h3 * C3[2] + h4 * C4[2]
            m3 = h0 * C0[3] + h1 * C1[3] + h2 * C2[3] + h3 * C3[3] + h4 * C4[3]
            m4 = h0 * C0[4] + h1 * C1[4] + h2 * C2[4] + h3 * C3[4] + h4 * C4[4]
            # target (23): lam_d = 2 Q1 e + gamma grad_f^T lam(k+1)
            t3 = (l0 * dh - l1 * dh if lit else l0 * dh) + l3     # grad f[1, 3] = -dh (literal model)
            d0 = (l0 - l1 * J01) * gam + q10 * e0
            d1 = (l0 * J01 + l1) * gam + q11 * e1
            d2 = (l0 * J02 + l1 * J12 + l2) * gam + q12 * e2
            d3 = t3 * gam + q13 * e3
            d4 = (l0 * J04 + l1 * J14 + l2 * dh + l4) * gam + q14 * e4
            if cs:
                # mu B_o in the cost: its costate mu (dq/de)^T grad B_o (model.dq_de)
                th = thr_l[k] - e2
                ct, st = cos(th), sin(th)
                qr = qr_l[k]
                qx = qr[0] - (ct * e0 - st * e1)
                qy = qr[1] - (st * e0 + ct * e1)
                B = gx = gy = 0.0
                for ox, oy, ir, hk, kap, dl, hs1, s1, s2, s3, rho, R in obs:
                    dx, dy = qx - ox, qy - oy
                    d = sqrt(dx * dx + dy * dy)
                    if d > rho:
                        continue
                    x = d if d > 1e-12 else 1e-12
                    if d < dl:
                        z = d - dl
                        B += hs1 * z * z + s2 * z + s3
                        db = s1 * z + s2
                    else:
                        w = 1.0 / x - ir
                        B += hk * w * w
                        db = -kap * w / (x * x)
                    bx, by = db * (dx / x), db * (dy / x)
                    if R is not None:
                        bx, by = R[0][0] * bx + R[0][1] * by, R[1][0] * bx + R[1][1] * by
                    gx += bx
                    gy += by
                Bs.append(B)
                d0 += mu * (-ct * gx - st * gy)
                d1 += mu * (st * gx - ct * gy)
                d2 += mu * (-(st * e0 + ct * e1) * gx + (ct * e0 - st * e1) * gy)
            # (24), (27): W -= 2 alpha h (.)^T (/ (1 + |h|^2) with phase1_nlms)
            if nlms:
                hn = 1.0 + (h0 * h0 + h1 * h1 + h2 * h2 + h3 * h3 + h4 * h4)
                h0, h1, h2, h3, h4 = h0 / hn, h1 / hn, h2 / hn, h3 / hn, h4 / hn
            d0, d1, d2, d3, d4 = m0 - d0, m1 - d1, m2 - d2, m3 - d3, m4 - d4
            W_c = [[r[0] - b * d0, r[1] - b * d1, r[2] - b * d2, r[3] - b * d3, r[4] - b * d4]
                   for r, b in ((C0, cc * h0), (C1, cc * h1), (C2, cc * h2), (C3, cc * h3), (C4, cc * h4))]
            v0 = u0 - (kd0 * l3 + ur0)                # u - u_d (26)
            v1 = u1 - (kd1 * l4 + ur1)
            W_a = [[r[0] - b * v0, r[1] - b * v1]
                   for r, b in ((A0, ca * h0), (A1, ca * h1), (A2, ca * h2), (A3, ca * h3), (A4, ca * h4))]
            e0, e1, e2, e3, e4 = n0, n1, n2, n3, n4
            h0, h1, h2, h3, h4 = g0, g1, g2, g3, g4
            Es.append((e0, e1, e2, e3, e4))
    except _ARITH:
        pass                                       # non-finite state: the rest of E stays nan
    finally:
        L.W_a[j] = W_a
        L.W_c[j] = W_c
    return Es, Us, Bs


def pass2(L, active: np.ndarray, poll):
    """Phase 2: eqs. (28)-(35), W_a and W_c frozen, as ``Learner._pass2``, seed after seed;
    returns the ``PassResult`` of all seeds."""
    rows = [_pass2_seed(L, j, bool(active[j]), poll) for j in range(L.N)]
    E, DU = _arrays([r[0] for r in rows], [r[1] for r in rows], L.K, 2)
    return L._finish2(E, DU, active)


def _pass2_seed(L, j: int, active: bool, poll):
    """One phase-2 pass of seed j; its eta and rho are updated in place. Returns the rows
    it produced: e (up to K+1) and the field input du (up to K)."""
    from .learner import POLL_STEPS

    lead, dh, P, V = L.lead, float(L.sc.dh), L.P, L.variant
    K, f = L.K, L.f
    n = f.n
    gam = float(P.gamma)
    lit = V.literal_error_model
    a = 1.0 if active else 0.0
    nlms_c = V.normalized_phase2
    cc = (P.beta_c if nlms_c else 2.0 * P.beta_c) * a
    nlms_a = V.actor_nlms
    if nlms_a:
        ca0 = ca1 = (P.beta_a * V.actor_rate_scale) * a
    else:                                          # literal gradient of E_a,o in eta units
        ca0, ca1 = ((2.0 * P.beta_a) * (2 * L.R2d) ** 2 * a).tolist()
    q2 = (2.0 * L.Q2d).tolist()
    kT0, kT1 = (gam * dh / (2.0 * L.R2d)).tolist()   # T_o = eps_d / (2 R2) = kT lam_o(k+1)[3:]
    ff = bool(V.feedforward_ur)
    umax = V.u_max
    total = V.u_max_mode == "total"
    if umax is not None:
        hi0, hi1 = float(umax[0]), float(umax[1])
        lo0, lo1 = -hi0, -hi1
    gate = V.switch_off
    step_gate, no_gate = gate == "step", gate == "none"
    tight_critic = V.critic_field == "tight"
    mu = float(P.mu)
    vr_l, omr_l, thr_l = lead.p_r[:, 3].tolist(), lead.p_r[:, 4].tolist(), lead.p_r[:, 2].tolist()
    ur_l = lead.u_r.tolist()
    Ed = L.e_nominal[:, j].tolist()
    AX = (lead.p_r[:, 0:1] - f.q_o[:, 0]).tolist()   # (K+1, n): q_r(k) - q_o
    AY = (lead.p_r[:, 1:2] - f.q_o[:, 1]).tolist()
    irho, kap, dmin, dl, s1, _ = (v.tolist() for v in f._profile_consts())
    cb = f._cb.tolist() if f.rotate else [1.0] * n
    sb = f._sb.tolist() if f.rotate else [0.0] * n
    rot = f.rotate
    # per obstacle: rotation, expanded profile (37), tight profile (11) + margin
    prof = [(cb[o], sb[o], irho[o], kap[o], dmin[o], dl[o], s1[o],
             irho[n + o], kap[n + o], dmin[n + o], dl[n + o], s1[n + o]) for o in range(n)]
    ch, rd = float(f._cos_half), float(P.r_d)
    (a00, a01), (a10, a11), (a20, a21), (a30, a31), (a40, a41) = L.W_a[j].tolist()
    M0, M1, M2, M3, M4 = (P.mu_c * L.W_c[j]).tolist()
    eta = L.eta[j].reshape(n, 4).tolist()          # eta_o = [[eta[0], eta[1]], [eta[2], eta[3]]]
    rho = L.rho[j].reshape(n, 10).tolist()         # rho_o[i, j] = rho[2 i + j]
    sqrt, cos, sin, tanh = math.sqrt, math.cos, math.sin, math.tanh
    step = _model_step

    def feats(k, e0, e1, e2):
        """Per obstacle (G, phi_x, phi_y, grad_x B_o, grad_y B_o) at step k (``_Fields.fast_rf``)."""
        th = thr_l[k] - e2
        c, s = cos(th), sin(th)
        out = []
        for (cbo, sbo, ie, ke, me, le, s1e, it, kt, mt, lt, s1t), ax, ay in zip(prof, AX[k], AY[k]):
            fx = c * ax + s * ay - e0              # R(theta)^T (q - q_o)
            fy = c * ay - s * ax - e1
            d = sqrt(fx * fx + fy * fy)
            dd = d if d > 1e-12 else 1e-12
            G = rd - d
            if G < 0.0:
                G = 0.0
            if -fx >= ch * d:                      # Assumption 1: phi_o of B_bar_o (37)
                dc = d if d > me else me
                w = 1.0 / dc - ie
                if w < 0.0:
                    w = 0.0
                x = d - le
                g = ((x if x < 0.0 else 0.0) * s1e - ke * w / (dc * dc)) / dd
                if rot:
                    px, py = g * (cbo * fx - sbo * fy), g * (sbo * fx + cbo * fy)
                else:
                    px, py = g * fx, g * fy
            else:
                px = py = 0.0
            dc = d if d > mt else mt               # grad B_o, support r + r_o + margin
            w = 1.0 / dc - it
            if w < 0.0:
                w = 0.0
            x = d - lt
            g = ((x if x < 0.0 else 0.0) * s1t - kt * w / (dc * dc)) / dd
            out.append((G, px, py, g * fx, g * fy))
        return out

    Es, DUs = [], []
    e0, e1, e2, e3, e4 = L.e0.tolist()
    Es.append((e0, e1, e2, e3, e4))
    h0, h1, h2, h3, h4 = tanh(e0), tanh(e1), tanh(e2), tanh(e3), tanh(e4)
    try:
        F = feats(0, e0, e1, e2)
        off = [False] * n
        phi, psi = [], []                          # per obstacle phi_o (31) and psi_o (28)
        for o, (G, px, py, gx, gy) in enumerate(F):
            if not no_gate:                        # B_bar_o(-1) = 0: on if B_bar_o(0) > 0 ("latch" too)
                on = G > 0.0
                if not on:
                    px = py = 0.0
            phi.append((px, py))
            if tight_critic:
                psi.append((gx, gy) if no_gate or on else (0.0, 0.0))
            else:
                psi.append((px, py))
        b0 = h0 * M0[0] + h1 * M1[0] + h2 * M2[0] + h3 * M3[0] + h4 * M4[0]
        b1 = h0 * M0[1] + h1 * M1[1] + h2 * M2[1] + h3 * M3[1] + h4 * M4[1]
        b2 = h0 * M0[2] + h1 * M1[2] + h2 * M2[2] + h3 * M3[2] + h4 * M4[2]
        b3 = h0 * M0[3] + h1 * M1[3] + h2 * M2[3] + h3 * M3[3] + h4 * M4[3]
        b4 = h0 * M0[4] + h1 * M1[4] + h2 * M2[4] + h3 * M3[4] + h4 * M4[4]
        lam = [(b0 + (r[0] * p0 + r[1] * p1), b1 + (r[2] * p0 + r[3] * p1), b2 + (r[4] * p0 + r[5] * p1),
                b3 + (r[6] * p0 + r[7] * p1), b4 + (r[8] * p0 + r[9] * p1)) for r, (p0, p1) in zip(rho, psi)]
        for k in range(K):
            if k % POLL_STEPS == 0:
                poll()
            vr, omr = vr_l[k], omr_l[k]
            ur0, ur1 = ur_l[k]
            # policy (31), (35): u = sat(W_a^T h(e) + u_r + sum_o eta_o phi_o)
            v0 = h0 * a00 + h1 * a10 + h2 * a20 + h3 * a30 + h4 * a40
            v1 = h0 * a01 + h1 * a11 + h2 * a21 + h3 * a31 + h4 * a41
            if ff:
                v0 += ur0
                v1 += ur1
            du_o = [(et[0] * p0 + et[1] * p1, et[2] * p0 + et[3] * p1) for et, (p0, p1) in zip(eta, phi)]
            du0 = du1 = 0.0
            for x, y in du_o:
                du0 += x
                du1 += y
            if umax is not None:                   # min(max(x, -u_max), u_max), as the batched path
                if total:
                    x, y = v0 + du0, v1 + du1
                else:                              # bounded avoidance input
                    x, y = du0, du1
                x = lo0 if x < lo0 else x
                y = lo1 if y < lo1 else y
                x = hi0 if x > hi0 else x
                y = hi1 if y > hi1 else y
                du0, du1 = (x - v0, y - v1) if total else (x, y)
            u0, u1 = v0 + du0, v1 + du1
            DUs.append((du0, du1))
            # error model (6) and the state-dependent entries of grad f
            n0, n1, n2, n3, n4, J01, J02, J12, J04, J14 = step(e0, e1, e2, e3, e4, u0, u1, vr, omr,
                                                               ur0, ur1, dh, lit)
            g0, g1, g2, g3, g4 = tanh(n0), tanh(n1), tanh(n2), tanh(n3), tanh(n4)
            F1 = feats(k + 1, n0, n1, n2)
            # 2 Q2 (e - e_bar) of the target (29)
            ed = Ed[k]
            z0, z1, z2 = q2[0] * (e0 - ed[0]), q2[1] * (e1 - ed[1]), q2[2] * (e2 - ed[2])
            z3, z4 = q2[3] * (e3 - ed[3]), q2[4] * (e4 - ed[4])
            b0 = g0 * M0[0] + g1 * M1[0] + g2 * M2[0] + g3 * M3[0] + g4 * M4[0]
            b1 = g0 * M0[1] + g1 * M1[1] + g2 * M2[1] + g3 * M3[1] + g4 * M4[1]
            b2 = g0 * M0[2] + g1 * M1[2] + g2 * M2[2] + g3 * M3[2] + g4 * M4[2]
            b3 = g0 * M0[3] + g1 * M1[3] + g2 * M2[3] + g3 * M3[3] + g4 * M4[3]
            b4 = g0 * M0[4] + g1 * M1[4] + g2 * M2[4] + g3 * M3[4] + g4 * M4[4]
            phi1, psi1, lam1 = [], [], []
            for o in range(n):
                G1, px, py, gx1, gy1 = F1[o]
                # Algorithm 1, l. 27-28: the field term is on while B_bar_o increases
                if not no_gate:
                    G = F[o][0]
                    on = G1 > G
                    if not step_gate:              # "latch": off until B_bar_o = 0
                        off[o] = (off[o] or (not on and G > 0.0)) and G1 > 0.0
                        on = on and not off[o]
                    if not on:
                        px = py = 0.0
                phi1.append((px, py))
                if tight_critic:
                    p0, p1 = (gx1, gy1) if no_gate or on else (0.0, 0.0)
                else:
                    p0, p1 = px, py
                psi1.append((p0, p1))
                # sub-critic (28) at k + 1: lam_o = mu_c W_c^T h(e) + rho_o psi_o
                r = rho[o]
                l0 = b0 + (r[0] * p0 + r[1] * p1)
                l1 = b1 + (r[2] * p0 + r[3] * p1)
                l2 = b2 + (r[4] * p0 + r[5] * p1)
                l3 = b3 + (r[6] * p0 + r[7] * p1)
                l4 = b4 + (r[8] * p0 + r[9] * p1)
                lam1.append((l0, l1, l2, l3, l4))
                # target (29): 2 Q2 (e - e_bar) + mu (dq/de)^T grad B_o(q) + gamma grad_f^T lam_o(k+1)
                _, _, _, gx, gy = F[o]
                t3 = (l0 * dh - l1 * dh if lit else l0 * dh) + l3
                d0 = (l0 - l1 * J01) * gam + z0 - mu * gx
                d1 = (l0 * J01 + l1) * gam + z1 - mu * gy
                d2 = (l0 * J02 + l1 * J12 + l2) * gam + z2 + mu * (e0 * gy - e1 * gx)
                d3 = t3 * gam + z3
                d4 = (l0 * J04 + l1 * J14 + l2 * dh + l4) * gam + z4
                # sub-actor target T_o = eps_d / (2 R2) (32), bounded like u
                T0, T1 = kT0 * l3, kT1 * l4
                if umax is not None:
                    x, y = (v0 + T0, v1 + T1) if total else (T0, T1)
                    x = lo0 if x < lo0 else x
                    y = lo1 if y < lo1 else y
                    x = hi0 if x > hi0 else x
                    y = hi1 if y > hi1 else y
                    T0, T1 = (x - v0, y - v1) if total else (x, y)
                # sub-critic step (30): rho_o -= beta_c (lam_o - lam_o^d) psi_o^T (/ (1 + |psi_o|^2))
                m = lam[o]
                d0, d1, d2, d3, d4 = m[0] - d0, m[1] - d1, m[2] - d2, m[3] - d3, m[4] - d4
                q0, q1 = psi[o]
                if nlms_c:
                    nq = 1.0 + (q0 * q0 + q1 * q1)
                    d0, d1, d2, d3, d4 = d0 / nq, d1 / nq, d2 / nq, d3 / nq, d4 / nq
                r = rho[o] = [r[0] - cc * (d0 * q0), r[1] - cc * (d0 * q1), r[2] - cc * (d1 * q0),
                              r[3] - cc * (d1 * q1), r[4] - cc * (d2 * q0), r[5] - cc * (d2 * q1),
                              r[6] - cc * (d3 * q0), r[7] - cc * (d3 * q1), r[8] - cc * (d4 * q0),
                              r[9] - cc * (d4 * q1)]
                # sub-actor step (34): eta_o -= beta_a (eta_o phi_o - T_o) phi_o^T (/ (1 + |phi_o|^2))
                x, y = du_o[o]
                x, y = x - T0, y - T1
                q0, q1 = phi[o]
                if nlms_a:
                    nq = 1.0 + (q0 * q0 + q1 * q1)
                    x, y = x / nq, y / nq
                et = eta[o]
                eta[o] = [et[0] - ca0 * (x * q0), et[1] - ca1 * (x * q1),
                          et[2] - ca0 * (y * q0), et[3] - ca1 * (y * q1)]
                # lam_o(k+1) with the updated rho_o is the next step's lam_o(k)
                lam[o] = (b0 + (r[0] * p0 + r[1] * p1), b1 + (r[2] * p0 + r[3] * p1),
                          b2 + (r[4] * p0 + r[5] * p1), b3 + (r[6] * p0 + r[7] * p1),
                          b4 + (r[8] * p0 + r[9] * p1))
            e0, e1, e2, e3, e4 = n0, n1, n2, n3, n4
            h0, h1, h2, h3, h4 = g0, g1, g2, g3, g4
            F, phi, psi = F1, phi1, psi1
            Es.append((e0, e1, e2, e3, e4))
    except _ARITH:
        pass                                       # non-finite state: the rest of E stays nan
    finally:
        if n:
            L.eta[j] = np.reshape(eta, (n, 2, 2))
            L.rho[j] = np.reshape(rho, (n, 5, 2))
    return Es, DUs


def nominal(L) -> np.ndarray:
    """e_bar(k) (K+1, N, 5) under the frozen phase-1 policy, no obstacles, as ``Learner._nominal``
    (the error model (6) of ``_model_step``); nan from a non-finite state on."""
    return _arrays([_nominal_seed(L, j) for j in range(L.N)], [], L.K, 2)[0]


def _nominal_seed(L, j: int) -> list:
    """The rows e_bar(0), e_bar(1), ... of seed j, up to K+1."""
    lead, dh, V = L.lead, float(L.sc.dh), L.variant
    K = L.K
    lit, ff = V.literal_error_model, bool(V.feedforward_ur)
    vr_l, omr_l, ur_l = lead.p_r[:, 3].tolist(), lead.p_r[:, 4].tolist(), lead.u_r.tolist()
    (a00, a01), (a10, a11), (a20, a21), (a30, a31), (a40, a41) = L.W_a[j].tolist()
    tanh = math.tanh
    e0, e1, e2, e3, e4 = L.e0.tolist()
    Es = [(e0, e1, e2, e3, e4)]
    try:
        for k in range(K):
            vr, omr = vr_l[k], omr_l[k]
            ur0, ur1 = ur_l[k]
            h0, h1, h2, h3, h4 = tanh(e0), tanh(e1), tanh(e2), tanh(e3), tanh(e4)
            u0 = h0 * a00 + h1 * a10 + h2 * a20 + h3 * a30 + h4 * a40
            u1 = h0 * a01 + h1 * a11 + h2 * a21 + h3 * a31 + h4 * a41
            if ff:
                u0 += ur0
                u1 += ur1
            e0, e1, e2, e3, e4 = _model_step(e0, e1, e2, e3, e4, u0, u1, vr, omr, ur0, ur1, dh, lit)[:5]
            Es.append((e0, e1, e2, e3, e4))
    except _ARITH:
        pass
    return Es


def _arrays(Es: list, Us: list, K: int, m: int):
    """E (K+1, N, 5) and U (K, N, m) from the rows each seed's pass produced (Es[j], Us[j]);
    rows a pass did not reach are nan."""
    N = len(Es)
    E = np.full((K + 1, N, 5), np.nan)
    U = np.full((K, N, m), np.nan)
    for j in range(N):
        if Es[j]:
            E[:len(Es[j]), j] = Es[j]
        if j < len(Us) and Us[j]:
            U[:len(Us[j]), j] = Us[j]
    return E, U
