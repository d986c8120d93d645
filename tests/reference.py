"""A slow, test-only reference of the learner's passes, built from ``model.py`` and ``fields.py``.

Each step is written as the paper's equations in matrix form (numpy on 5-vectors), with the
numpy reference functions of the core: ``model.error_step`` / ``jac_f`` / ``jac_g`` / ``dq_de`` /
``pose_from_error`` and ``fields.barrier_field`` / ``expanded_field`` / ``detected``. The field
term is switched by B_bar_o itself (Algorithm 1, lines 27-28, as printed), not by the kernel's
equivalent G = max(r_d - d, 0). It shares no code with the kernel, so agreement between the two
checks the kernel's transcription, not only its past (the golden files do that). The passing
sides are found here too (``passing_sides``, from the path sampled every millimetre, not
``learn.setup.side_signs``). One input comes from the code under test: each seed's initial
weights (``learn.setup.init_weights``, U(-s, s) of Section 4.1.1; their draws are pinned by the
golden files).
"""
from __future__ import annotations

import numpy as np

from pdhp_lab.evaluate import leader_of, obstacle_arrays
from pdhp_lab.fields import barrier_field, detected, expanded_field, heading_meets
from pdhp_lab.learn.setup import init_weights
from pdhp_lab.model import dq_de, error_step, jac_f, jac_g, pose_from_error, tracking_error

# Variant fields for a phase 1 that starts from the scene's own e(0) (no D12 / D14 / D16 start)
SCENE_START = dict(phase1_excite=None, phase1_excite_x=None, phase1_e_v=None, phase1_e_theta=None)


def features(e, V):
    """h(e) = s tanh(e / s) element-wise (Variant.feature_scale s, NOTES 5), or e with "linear"."""
    s = np.asarray(V.feature_scale)
    return e if V.activation == "linear" else s * np.tanh(e / s)


def passing_sides(sc, q_o, V) -> np.ndarray:
    """D1, +1 left / -1 right of the path direction: an obstacle is passed on the side away from
    its offset from the path's closest point (head-on, within 1 mm: on the left); with
    ``V.side == "curve"`` one within ``V.side_headon`` of the path on the inside of the path's
    bend there (where |curvature| > 1e-3 1/m); +1 for all with "none"."""
    if V.side == "none" or not len(q_o):
        return np.ones(len(q_o))
    L = sc.path.length
    xy, hd, kap = sc.path.sample(np.linspace(0.0, L, int(L / 0.001) + 1))
    sides = []
    for q in np.asarray(q_o, dtype=float):
        j = int(np.argmin(np.sum((xy - q) ** 2, axis=1)))
        off = np.cos(hd[j]) * (q[1] - xy[j, 1]) - np.sin(hd[j]) * (q[0] - xy[j, 0])   # > 0: left [m]
        side = -1.0 if off > 1e-3 else 1.0
        if V.side == "curve" and abs(off) < V.side_headon and abs(kap[j]) > 1e-3:
            side = float(np.sign(kap[j]))
        sides.append(side)
    return np.array(sides)


def rot(b):
    return np.array([[np.cos(b), -np.sin(b)], [np.sin(b), np.cos(b)]])


class Reference:
    """One seed; ``W`` holds W_a (5, 2), W_c (5, 5), eta (n, 2, 2), rho (n, 5, 2)."""

    def __init__(self, sc, method, variant, seed):
        self.sc, self.method, self.V = sc, method, variant
        self.P = sc.params
        self.lead = leader_of(sc)
        self.q_o, self.r_o = obstacle_arrays(sc)
        self.n = len(self.r_o)
        w = init_weights(seed, self.n, self.P.init_scale)
        prior = variant.prior(method)                    # D4; CS-based RL's own when set (D15)
        if prior and self.n:
            w["eta"] = w["eta"] - prior * np.eye(2)
        self.W = w
        self.e0 = tracking_error(self.lead.p_r[0], np.asarray(sc.robot.p0, dtype=float))
        # phase 1 (and CS-based RL) start |e_y| >= phase1_excite off the path (D12), e_x >=
        # phase1_excite_x behind the leader and with the speed error e_v = phase1_e_v (D14)
        self.e0_1 = self.e0.copy()
        x = variant.phase1_excite
        if x is not None and abs(self.e0[1]) < x:
            self.e0_1[1] = x if self.e0[1] >= 0 else -x
        x = variant.phase1_excite_x
        if x is not None:
            self.e0_1[0] = max(self.e0[0], x)
        if variant.phase1_e_v is not None:
            self.e0_1[3] = variant.phase1_e_v
        if variant.phase1_e_theta is not None:         # heading error e_theta (D16)
            self.e0_1[2] = variant.phase1_e_theta
        sign = passing_sides(sc, self.q_o, variant)      # D1
        b = -np.deg2rad(variant.side_bias_deg) * sign
        self.b_side = b
        self.R_side = [rot(bo) for bo in b]              # rotation towards the passing side (D1)
        self.Q1, self.R1, self.Q2, self.R2 = self.P.matrices()
        # CS-based RL's shaping weight: mu * mean(Q1) / mean(Q2) with cs_mu_ratio (D15)
        q1, q2 = np.mean(np.diag(self.Q1)), np.mean(np.diag(self.Q2))
        self.mu_cs = self.P.mu * q1 / q2 if (variant.cs_mu_ratio and q2 > 0) else self.P.mu
        self.G = jac_g(sc.dh)

    def h(self, e):
        return features(e, self.V)

    def dh(self, e):
        """dh/de element-wise: sech^2(e / s), or 1."""
        return np.ones(5) if self.V.activation == "linear" else 1.0 / np.cosh(e / np.asarray(self.V.feature_scale)) ** 2

    # -- fields -------------------------------------------------------------------------
    def tight(self, q):
        """B_o (n,) and grad B_o (n, 2) w.r.t. q, support r + r_o + margin (D3)."""
        m = self.V.critic_margin
        return barrier_field(q, self.q_o, self.r_o + m, self.sc.robot.radius, self.P.kappa_o, self.P.delta_o)

    def expanded(self, p):
        """B_bar_o (n,) and phi_o (n, 2): R(b_o) R(theta)^T grad B_bar_o, zero outside the sector."""
        P = self.P
        Bb, gB = expanded_field(p[:2], self.q_o, P.r_d, P.kappa_bar_o, P.delta_bar_o)
        Rt = rot(p[2]).T
        seen = detected(p, self.q_o, P.r_d, np.deg2rad(P.detect_half_angle_deg))
        if self.V.cone_margin is not None:               # D22: the heading ray meets the circle
            seen &= heading_meets(p, self.q_o, self.r_o + self.sc.robot.radius + self.V.cone_margin)
        seen |= self.held(p)
        phi = np.array([self.side(o, p, Rt) @ Rt @ gB[o] for o in range(self.n)]).reshape(self.n, 2)
        return Bb, phi * seen[:, None]

    def held(self, p, gate=False):
        """(n,) bool: the robot within r + r_o + hold_margin of obstacle o, where the field term
        stays on whatever the detection sector says (none without a hold); with ``gate``, within
        r + r_o + gate_hold (hold_margin when None, D20), where it stays on whatever the switch-off
        rule says."""
        m = self.V.hold_margin
        if m is not None and self.V.hold_speed and not gate:
            m = m * max(1.0, float(self.sc.v_r))         # D22: the sector's hold grows with v_r
        if gate and self.V.gate_hold is not None:
            m = self.V.gate_hold
        if m is None:
            return np.zeros(self.n, dtype=bool)
        d = np.linalg.norm(p[:2] - self.q_o, axis=-1)
        return d < self.r_o + self.sc.robot.radius + m

    def give_way(self, k, u_bar, p):
        """D17: u_bar with its feedback part W_a^T h scaled by prod_o w_o^ubar_fade,
        w_o = clip((d_o - r - r_o) / (r_d - r - r_o), 0, 1), on a_omega (and a_v with "both")."""
        V = self.V
        p_fade = V.give_way(self.method)                 # CS-based RL's own when set (D15)
        if not p_fade or not self.n:
            return u_bar
        rs = self.r_o + self.sc.robot.radius
        d = np.linalg.norm(p[:2] - self.q_o, axis=-1)
        w = np.clip((d - rs) / (self.P.r_d - rs), 0.0, 1.0)
        s = float(np.prod(w ** p_fade))
        ff = self.lead.u_r[k] if V.feedforward_ur else np.zeros(2)
        scale = np.array([s if V.ubar_fade_inputs == "both" else 1.0, s])
        return ff + scale * (u_bar - ff)

    def side(self, o, p, Rt):
        """R(b_o), or with side_fade R(b_o cos(bearing)^fade): full rotation with the obstacle dead
        ahead, none once it is abeam (the bearing of q_o from the robot's heading)."""
        if not self.V.side_fade:
            return self.R_side[o]
        f = Rt @ (self.q_o[o] - p[:2])
        cb = f[0] / np.linalg.norm(f)
        return rot(self.b_side[o] * (cb ** self.V.side_fade if cb > 0 else 0.0))

    def gated(self, p, Bb_prev, off):
        """B_bar_o, phi_o switched per Algorithm 1, l. 27-28, on, off (the latch state)."""
        V, n = self.V, self.n
        Bb, phi = self.expanded(p)
        rising = Bb > Bb_prev
        if V.switch_off == "step":
            on = rising
        elif V.switch_off == "none":
            on = np.ones(n, dtype=bool)
        else:
            off = (off | (~rising & (Bb_prev > 0))) & (Bb > 0)
            on = rising & ~off
        on = on | self.held(p, gate=True)
        return Bb, phi * on[:, None], on, off

    def cs_field(self, q):
        P, V = self.P, self.V
        if V.cs_field == "expanded":
            B, gB = expanded_field(q, self.q_o, P.r_d, P.kappa_bar_o, P.delta_bar_o)
        else:
            B, gB = self.tight(q)
        if V.cs_side and V.side_bias_deg:
            gB = np.array([self.R_side[o] @ gB[o] for o in range(self.n)]).reshape(self.n, 2)
        return B.sum(), gB.sum(0)

    def bound(self, x, nominal):
        V = self.V
        if V.u_max is None:
            return x
        lim = np.asarray(V.u_max)
        if V.u_max_mode == "total":
            return np.clip(nominal + x, -lim, lim) - nominal
        return np.clip(x, -lim, lim)

    # -- passes ----------------------------------------------------------------------
    def pass1(self):
        """Phase 1 (or CS-based RL): eqs. (22)-(27); returns J_r1 and the positions q (K+1, 2)."""
        L, P, dh, V = self.lead, self.P, self.sc.dh, self.V
        W_a, W_c = self.W["W_a"], self.W["W_c"]
        cs = self.method == "cs-rl" and self.n > 0 and V.cs_features == "error"   # warm "field": P-DHP's phase 1
        gamma = P.gamma if V.phase1_gamma is None else V.phase1_gamma              # phase 1's own discount
        e = self.e0_1.copy()
        rs, qs = [], [pose_from_error(e, L.p_r[0])[:2]]
        for k in range(L.K):
            h = self.h(e)
            u = W_a.T @ h + (L.u_r[k] if V.feedforward_ur else 0.0)                   # (25)
            e1 = error_step(e, u, L.p_r[k], L.u_r[k], dh, V.literal_error_model)      # (6)
            lam1 = W_c.T @ self.h(e1)                                                 # (22) at k+1
            lam_d = 2 * self.Q1 @ e + gamma * jac_f(e, L.p_r[k], dh, V.literal_error_model).T @ lam1  # (23)
            r = e @ self.Q1 @ e + (u - L.u_r[k]) @ self.R1 @ (u - L.u_r[k])
            if cs:
                q = pose_from_error(e, L.p_r[k])[:2]
                B, gB = self.cs_field(q)
                lam_d = lam_d + self.mu_cs * dq_de(e, L.p_r[k]).T @ gB
                r += self.mu_cs * B
            u_d = -0.5 * gamma * np.linalg.solve(self.R1, self.G.T @ lam1) + L.u_r[k]  # (26)
            step = 1.0 / (1.0 + h @ h) if V.phase1_nlms else 1.0
            W_c -= 2 * P.alpha_c * step * np.outer(h, W_c.T @ h - lam_d)               # (24)
            W_a -= 2 * P.alpha_a * step * np.outer(h, u - u_d)                         # (27)
            rs.append(r)
            e = e1
            qs.append(pose_from_error(e, L.p_r[k + 1])[:2])
        return discounted(rs, gamma), np.array(qs)

    def nominal(self):
        L, dh, V = self.lead, self.sc.dh, self.V
        e = self.e0.copy()
        out = [e]
        for k in range(L.K):
            u = self.W["W_a"].T @ self.h(e) + (L.u_r[k] if V.feedforward_ur else 0.0)
            e = error_step(e, u, L.p_r[k], L.u_r[k], dh, V.literal_error_model)
            out.append(e)
        return np.array(out)

    def pass2(self):
        """Phase 2: eqs. (28)-(35), W_a and W_c frozen; returns J_r2 and the positions q (K+1, 2)."""
        L, P, dh, V, n = self.lead, self.P, self.sc.dh, self.V, self.n
        W_a, W_c, eta, rho = self.W["W_a"], self.W["W_c"], self.W["eta"], self.W["rho"]
        E_bar = self.nominal()
        lit = V.literal_error_model
        beta_a = P.beta_a * V.actor_rate_scale if V.actor_nlms else P.beta_a
        if V.actor_nlms and V.actor_rate_speed:
            beta_a = beta_a * self.sc.v_r / 1.0              # D13: per metre at v_r [m/s] / (1 m/s)
        # D21: pass i at phase2_gain, after phase2_decay_from passes times phase2_decay^(i - from)
        self.i2 = getattr(self, "i2", 0) + 1
        extra = max(0, self.i2 - V.phase2_decay_from)
        rate = V.phase2_gain * V.phase2_decay ** extra
        beta_a, beta_c = rate * beta_a, rate * P.beta_c

        gated = self.gated

        def psi_of(p, phi, on):
            if V.critic_field == "expanded":
                return phi
            _, gB = self.tight(p[:2])
            gr = (rot(p[2]).T @ gB.T).T                             # robot frame
            return gr * (on[:, None] if V.switch_off != "none" else 1.0)

        e = self.e0.copy()
        p = pose_from_error(e, L.p_r[0])
        Bb, phi, on, off = gated(p, np.zeros(n), np.zeros(n, dtype=bool))
        psi = psi_of(p, phi, on)
        rs, qs = [], [p[:2]]
        for k in range(L.K):
            h = self.h(e)
            u_bar = self.give_way(k, W_a.T @ h + (L.u_r[k] if V.feedforward_ur else 0.0), p)   # (25), D17
            du_o = np.array([eta[o] @ phi[o] for o in range(n)])
            du = self.bound(du_o.sum(0), u_bar)
            u = u_bar + du                                                           # (31), (35)
            e1 = error_step(e, u, L.p_r[k], L.u_r[k], dh, lit)
            p1 = pose_from_error(e1, L.p_r[k + 1])
            Bb1, phi1, on1, off = gated(p1, Bb, off)
            psi1 = psi_of(p1, phi1, on1)
            B, gB = self.tight(p[:2])
            dev = e - E_bar[k]
            rs.append(n * (dev @ self.Q2 @ dev + du @ self.R2 @ du) + P.mu * B.sum())   # (20)
            base1 = P.mu_c * W_c.T @ self.h(e1)
            for o in range(n):
                lam = P.mu_c * W_c.T @ h + rho[o] @ psi[o]                          # (28) at k
                lam1 = base1 + rho[o] @ psi1[o]                                      # (28) at k+1
                lam_d = (2 * self.Q2 @ dev + P.mu * dq_de(e, L.p_r[k]).T @ gB[o]
                         + P.gamma * jac_f(e, L.p_r[k], dh, lit).T @ lam1)          # (29)
                if V.full_target:
                    dphi = self.dh(e)
                    lam_d = lam_d + P.gamma * dphi * (W_a @ (self.G.T @ lam1))
                eps_d = -P.gamma * self.G.T @ lam1                                   # (32)
                T = self.bound(np.linalg.solve(2 * self.R2, eps_d), u_bar)
                cstep = 1.0 / (1.0 + psi[o] @ psi[o]) if V.normalized_phase2 else 2.0
                rho[o] -= beta_c * cstep * np.outer(lam - lam_d, psi[o])             # (30)
                if V.actor_nlms:
                    eta[o] -= beta_a / (1.0 + phi[o] @ phi[o]) * np.outer(du_o[o] - T, phi[o])   # (34), D6
                else:      # the gradient of E_a,o = |2 R2 (eta phi - T)|^2, T = eps_d / 2 R2 bounded like u
                    eta[o] -= beta_a * 2 * np.outer((2 * self.R2) @ (2 * self.R2) @ (du_o[o] - T), phi[o])
            e, p, Bb, phi, psi = e1, p1, Bb1, phi1, psi1
            qs.append(p[:2])
        return discounted(rs, P.gamma), np.array(qs)


def pass_csf(R):
    """CS-based RL with obstacle features (Variant.cs_features = "field"): one pass of the
    phase-1 actor-critic with h = [tanh(e); phi_o], the barrier mu_CS B_o (critic margin) in the
    cost and its costate in the target; W_a, W_c by (24), (27) (D8), eta_o, rho_o by the NLMS rules
    of (30), (34) at alpha_a * (cs_rate_scale or actor_rate_scale) and alpha_c. Warm (cs_warm, D15):
    from the robot's e(0) with W_a, W_c kept; else from phase 1's start with every weight learning.
    Returns J and the positions q (K+1, 2)."""
    L, P, dh, V, n = R.lead, R.P, R.sc.dh, R.V, R.n
    W_a, W_c, eta, rho = R.W["W_a"], R.W["W_c"], R.W["eta"], R.W["rho"]
    lit = V.literal_error_model
    warm = V.cs_warm
    mu = R.mu_cs
    eta_rate = P.alpha_a * (V.actor_rate_scale if V.cs_rate_scale is None else V.cs_rate_scale)
    e = (R.e0 if warm else R.e0_1).copy()
    p = pose_from_error(e, L.p_r[0])
    Bb, phi, _, off = R.gated(p, np.zeros(n), np.zeros(n, dtype=bool))
    rs, qs = [], [p[:2]]
    for k in range(L.K):
        h = R.h(e)
        u_bar = R.give_way(k, W_a.T @ h + (L.u_r[k] if V.feedforward_ur else 0.0), p)    # (25), D17
        u = u_bar + R.bound(sum(eta[o] @ phi[o] for o in range(n)), u_bar)           # (35)
        B, gB = R.tight(p[:2])
        du_r = u - L.u_r[k]
        rs.append(e @ R.Q1 @ e + du_r @ R.R1 @ du_r + mu * B.sum())
        e1 = error_step(e, u, L.p_r[k], L.u_r[k], dh, lit)
        p1 = pose_from_error(e1, L.p_r[k + 1])
        Bb1, phi1, _, off = R.gated(p1, Bb, off)
        lam = W_c.T @ h + sum(rho[o] @ phi[o] for o in range(n))
        lam1 = W_c.T @ R.h(e1) + sum(rho[o] @ phi1[o] for o in range(n))
        lam_d = (2 * R.Q1 @ e + P.gamma * jac_f(e, L.p_r[k], dh, lit).T @ lam1
                 + mu * dq_de(e, L.p_r[k]).T @ gB.sum(0))
        u_d = -0.5 * P.gamma * np.linalg.solve(R.R1, R.G.T @ lam1) + L.u_r[k]        # (26)
        step = 1.0 / (1.0 + h @ h) if V.phase1_nlms else 1.0
        dl, du = lam - lam_d, u - u_d
        if not warm:
            W_c -= 2 * P.alpha_c * step * np.outer(h, dl)
            W_a -= 2 * P.alpha_a * step * np.outer(h, du)
        for o in range(n):
            nq = 1.0 + phi[o] @ phi[o]
            rho[o] -= P.alpha_c / nq * np.outer(dl, phi[o])
            eta[o] -= eta_rate / nq * np.outer(du, phi[o])
        e, p, Bb, phi = e1, p1, Bb1, phi1
        qs.append(p[:2])
    return discounted(rs, P.gamma), np.array(qs)


def discounted(r, gamma):
    """J_r = sum_k J(k), J(k) = r(k) + gamma J(k+1) (Section 4.1.1)."""
    J = total = 0.0
    for x in reversed(r):
        J = x + gamma * J
        total += J
    return total
