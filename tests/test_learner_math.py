"""The learner's updates against finite differences of their errors, and the
linear-quadratic case where critic-1 approaches the Riccati costate."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pdhp_lab.config import Obstacle, Robot, Scenario
from pdhp_lab.evaluate import leader_of
from pdhp_lab.learn import Learner, Variant
from pdhp_lab.model import error_step, jac_f, jac_g, tracking_error
from pdhp_lab.paths import LinePath
from reference import SCENE_START, features, passing_sides


def fd_grad(E, W, h=1e-6):
    g = np.zeros_like(W)
    for idx in np.ndindex(W.shape):
        Wp, Wm = W.copy(), W.copy()
        Wp[idx] += h
        Wm[idx] -= h
        g[idx] = (E(Wp) - E(Wm)) / (2 * h)
    return g


def one_step(obstacles=(), robot=Robot(x=0.0, y=-0.4, theta=0.2, v=0.3, omega=0.1)):
    """A path of one step (K = 1): one pass = one online update."""
    return Scenario(name="one-step", path=LinePath(length_m=0.05), robot=robot, obstacles=obstacles)


def run_one_pass(L, phase):
    for _ in L.iterate(phase):
        break


@pytest.mark.parametrize("seed", [0, 7])
@pytest.mark.parametrize("nlms", [False, True], ids=["literal-step", "normalised-step"])
def test_phase1_updates_are_gradient_steps_of_E_c_and_E_a(seed, nlms):
    """(24), (27): W -= alpha dE/dW; the default divides the step by 1 + ||h||^2 (NLMS)."""
    sc = one_step()
    P = sc.params
    # from the scene's own start (SCENE_START: the test follows e(0) of p0)
    V = Variant(phase1_nlms=nlms, **SCENE_START)
    L = Learner(sc, "pdhp", seeds=[seed], variant=V)
    W0 = {k: np.array(v) for k, v in L.weights(0).items()}
    run_one_pass(L, 1)
    W1 = {k: np.array(v) for k, v in L.weights(0).items()}
    lead = leader_of(sc)
    Q1, R1, _, _ = P.matrices()
    e = tracking_error(lead.p_r[0], np.array(sc.robot.p0))
    h = features(e, V)
    u = W0["W_a"].T @ h + lead.u_r[0]
    e1 = error_step(e, u, lead.p_r[0], lead.u_r[0], sc.dh)
    lam1 = W0["W_c"].T @ features(e1, V)
    lam_d = 2 * Q1 @ e + P.gamma * jac_f(e, lead.p_r[0], sc.dh).T @ lam1          # eq. (23)
    u_d = -0.5 * P.gamma * np.linalg.inv(R1) @ jac_g(sc.dh).T @ lam1 + lead.u_r[0]  # eq. (26)
    E_c = lambda W: float(np.sum((W.T @ h - lam_d) ** 2))                           # E_c(k)
    E_a = lambda W: float(np.sum((W.T @ h + lead.u_r[0] - u_d) ** 2))               # E_a(k)
    step = 1.0 / (1.0 + h @ h) if nlms else 1.0
    np.testing.assert_allclose(W1["W_c"], W0["W_c"] - step * P.alpha_c * fd_grad(E_c, W0["W_c"]), rtol=1e-6, atol=1e-9)  # (24)
    np.testing.assert_allclose(W1["W_a"], W0["W_a"] - step * P.alpha_a * fd_grad(E_a, W0["W_a"]), rtol=1e-6, atol=1e-9)  # (27)


def test_cs_rl_critic_target_includes_the_barrier_costate():
    """CS-based RL: mu B_o in the stage cost adds mu (dq/de)^T grad B_o to the target (23)."""
    from pdhp_lab.fields import barrier_field
    from pdhp_lab.model import dq_de, position_from_error

    # start inside the collision boundary so B_o > 0 (built directly: no validation)
    sc = one_step(obstacles=(Obstacle(x=0.8, y=-0.4, radius=0.5),), robot=Robot(radius=0.5, x=0.0, y=-0.4))
    P = sc.params
    # the printed reading: features tanh(e), the scenario's mu, support r + r_o, no passing-side
    # rotation, literal step
    V = Variant(phase1_nlms=False, critic_margin=0.0, cs_side=False, cs_features="error", cs_mu_ratio=False,
                feature_scale=(1.0, 1.0, 1.0, 1.0, 1.0), **SCENE_START)
    L = Learner(sc, "cs-rl", seeds=[3], variant=V)
    W0 = {k: np.array(v) for k, v in L.weights(0).items()}
    run_one_pass(L, 1)
    W1 = {k: np.array(v) for k, v in L.weights(0).items()}
    lead = leader_of(sc)
    Q1, _, _, _ = P.matrices()
    e = tracking_error(lead.p_r[0], np.array(sc.robot.p0))
    h = features(e, V)
    u = W0["W_a"].T @ h + lead.u_r[0]
    e1 = error_step(e, u, lead.p_r[0], lead.u_r[0], sc.dh)
    lam1 = W0["W_c"].T @ features(e1, V)
    q = position_from_error(e, lead.p_r[0])
    B, gB = barrier_field(q, np.array([[0.8, -0.4]]), [0.5], 0.5, P.kappa_o, P.delta_o)
    assert B[0] > 0
    lam_d = 2 * Q1 @ e + P.mu * dq_de(e, lead.p_r[0]).T @ gB[0] + P.gamma * jac_f(e, lead.p_r[0], sc.dh).T @ lam1
    E_c = lambda W: float(np.sum((W.T @ h - lam_d) ** 2))
    np.testing.assert_allclose(W1["W_c"], W0["W_c"] - P.alpha_c * fd_grad(E_c, W0["W_c"]), rtol=1e-6, atol=1e-9)


def riccati(A, B, Q, R, gamma):
    P = np.zeros_like(Q)
    for _ in range(100000):
        K = np.linalg.solve(R + gamma * B.T @ P @ B, gamma * B.T @ P @ A)
        Pn = Q + gamma * A.T @ P @ A - gamma * A.T @ P @ B @ K
        if np.abs(Pn - P).max() < 1e-12:
            return Pn, K
        P = Pn
    raise AssertionError("Riccati iteration did not converge")


def test_linear_quadratic_critic_approaches_the_riccati_costate():
    """Linear features h(e) = e, small errors around a straight path (the error model is then
    linear with A = grad f(0), B = grad g): critic-1 must approach lambda = 2 P e (discounted
    Riccati), and actor-1 the LQR gain, from many random initial errors (persistent excitation)."""
    rng = np.random.default_rng(0)
    base = Scenario(name="lq", path=LinePath(length_m=2.0), obstacles=())
    base = base.with_params(max_iter_phase1=1, init_scale=0.5)
    V = Variant(activation="linear", **SCENE_START)      # the random starts are the excitation
    lead = leader_of(base)
    A = jac_f(np.zeros(5), lead.p_r[0], base.dh)
    Bm = jac_g(base.dh)
    Q1, R1, _, _ = base.params.matrices()
    P, K = riccati(A, Bm, Q1, R1, base.params.gamma)
    W = None
    errs = []
    for episode in range(300):
        x, y, th, v, om = rng.uniform(-0.3, 0.3, 5)
        sc = replace(base, robot=Robot(x=x, y=y, theta=th, v=1.0 + v, omega=om))
        L = Learner(sc, "pdhp", seeds=[0], variant=V)
        if W is not None:
            L.set_weights(0, W)
        run_one_pass(L, 1)
        W = L.weights(0)
        errs.append(np.linalg.norm(np.array(W["W_c"]).T - 2 * P) / np.linalg.norm(2 * P))
    assert errs[-1] < 0.05, f"critic relative error {errs[-1]:.3f} (first {errs[0]:.3f})"
    gain_err = np.linalg.norm(-np.array(W["W_a"]).T - K) / np.linalg.norm(K)
    assert gain_err < 0.05, f"actor gain relative error {gain_err:.3f}"


def _phase2_expected(sc, V, W):
    """E_c,o(rho) and E_a,o(eta) of one phase-2 step at k = 0, computed from the model and
    fields modules (eqs. 28-34), for the weights W = {W_a, W_c, eta, rho} before the step."""
    from pdhp_lab.fields import barrier_field, expanded_field
    from pdhp_lab.model import dq_de, pose_from_error

    P = sc.params
    lead = leader_of(sc)
    _, _, Q2, R2 = P.matrices()
    q_o = np.array([[o.x, o.y] for o in sc.obstacles])
    r_o = np.array([o.radius for o in sc.obstacles])
    r = sc.robot.radius

    def phi_at(e, k):
        p = pose_from_error(e, lead.p_r[k])
        Bb, gBb = expanded_field(p[:2], q_o, P.r_d, P.kappa_bar_o, P.delta_bar_o)
        c, s = np.cos(p[2]), np.sin(p[2])
        return Bb[0], np.array([c * gBb[0, 0] + s * gBb[0, 1], -s * gBb[0, 0] + c * gBb[0, 1]])

    e = tracking_error(lead.p_r[0], np.array(sc.robot.p0))     # e_bar(0) = e(0)
    h = features(e, V)
    Bb, phi = phi_at(e, 0)
    assert Bb > 0                                                # the field term is on (B_bar rises from 0)
    fb = W["W_a"].T @ h                                          # actor-1's feedback, given way (D17)
    if V.ubar_fade:
        p0 = pose_from_error(e, lead.p_r[0])
        w = np.clip((np.linalg.norm(p0[:2] - q_o[0]) - r - r_o[0]) / (P.r_d - r - r_o[0]), 0.0, 1.0)
        fb = fb * np.array([w ** V.ubar_fade if V.ubar_fade_inputs == "both" else 1.0, w ** V.ubar_fade])
        assert w < 1.0                                           # the give-way is exercised
    u = fb + lead.u_r[0] + W["eta"][0] @ phi                     # (31)
    e1 = error_step(e, u, lead.p_r[0], lead.u_r[0], sc.dh)
    Bb1, phi1 = phi_at(e1, 1)
    assert Bb1 > Bb                                              # still approaching: on at k + 1
    lam1 = P.mu_c * W["W_c"].T @ features(e1, V) + W["rho"][0] @ phi1                      # (28) at k + 1
    q = pose_from_error(e, lead.p_r[0])[:2]
    _, gB = barrier_field(q, q_o, r_o + V.critic_margin, r, P.kappa_o, P.delta_o)
    lam_d = 2 * Q2 @ (e - e) + P.mu * dq_de(e, lead.p_r[0]).T @ gB[0] \
        + P.gamma * jac_f(e, lead.p_r[0], sc.dh).T @ lam1                                # (29)
    base = P.mu_c * W["W_c"].T @ h
    E_c = lambda rho: float(np.sum((base + rho[0] @ phi - lam_d) ** 2))                  # E_c,o
    eps_d = -P.gamma * jac_g(sc.dh).T @ lam1                                              # (32)
    E_a = lambda eta: float(np.sum((2 * R2 @ eta[0] @ phi - eps_d) ** 2))                 # (33)
    return E_c, E_a, phi


@pytest.mark.parametrize("literal_steps", [True, False], ids=["literal-steps", "normalised-steps"])
def test_phase2_updates_follow_the_gradients_of_E_co_and_E_ao(literal_steps):
    """(30), (34): rho_o -= beta_c dE_c,o/drho_o and eta_o -= beta_a dE_a,o/deta_o (literal steps);
    the default normalised steps point along the same gradients (positive multiples)."""
    sc = one_step(obstacles=(Obstacle(x=3.0, y=0.0, radius=0.5),))
    P = sc.params
    # the literal steps at the printed rates: D21's gain (1.5 in the first pass) off with them
    V = Variant(side="none", side_bias_deg=0.0, u_max=None, critic_margin=2.5,
                normalized_phase2=not literal_steps, actor_nlms=not literal_steps,
                phase2_gain=1.0 if literal_steps else Variant().phase2_gain)
    L = Learner(sc, "pdhp", seeds=[5], variant=V)
    run_one_pass(L, 1)                                  # phase 1 (one step), then frozen
    W0 = {k: np.array(v) for k, v in L.weights(0).items()}
    run_one_pass(L, 2)
    W1 = {k: np.array(v) for k, v in L.weights(0).items()}
    np.testing.assert_array_equal(W1["W_a"], W0["W_a"])  # phase 1 frozen in phase 2
    np.testing.assert_array_equal(W1["W_c"], W0["W_c"])
    E_c, E_a, phi = _phase2_expected(sc, V, W0)
    g_rho = fd_grad(E_c, W0["rho"])
    g_eta = fd_grad(E_a, W0["eta"], h=1e-4)
    d_rho, d_eta = W1["rho"] - W0["rho"], W1["eta"] - W0["eta"]
    assert np.abs(g_rho).max() > 1e-6 and np.abs(g_eta).max() > 1e-12
    if literal_steps:
        np.testing.assert_allclose(d_rho, -P.beta_c * g_rho, rtol=1e-5, atol=1e-10)
        np.testing.assert_allclose(d_eta, -P.beta_a * g_eta, rtol=1e-4, atol=1e-14)
    else:
        for d, g in ((d_rho, g_rho), (d_eta, g_eta)):
            c = -np.sum(d * g) / np.sum(g * g)
            assert c > 0
            np.testing.assert_allclose(d, -c * g, rtol=1e-4, atol=1e-12 * np.abs(d).max())


@pytest.mark.parametrize("N", [64, 1], ids=["batched", "one-robot-scalar-path"])
@pytest.mark.parametrize("variant, shift", [
    (Variant(side="none", side_bias_deg=0.0, u_max=None), None), (Variant(), None),
    (Variant(switch_off="none", u_max_mode="field"), None),
    (Variant(ubar_fade=0.7, ubar_fade_inputs="both"), None), (Variant(ubar_fade=0.0), None),
    (Variant(gate_hold=None), None), (Variant(hold_margin=1.0, gate_hold=0.6), None),
    (Variant(cone_margin=None), None), (Variant(cone_margin=1.0, hold_margin=0.2, gate_hold=0.1), None),
    (Variant(), (1.2, -0.8, 2.0))],
    ids=["unrotated-unbounded", "default", "never-off-field-bounds", "give-way-both", "no-give-way",
         "one-hold-D16", "wide-holds", "no-cone-D21", "wide-cone-narrow-holds", "resized-field-shift"])
def test_deployed_policy_35_matches_an_independent_computation(variant, shift, N):
    """u = sat(W_a^T h(e) + u_r + sum_o eta_o phi_o) with phi_o the (rotated) robot-frame grad B_bar_o,
    on while B_bar_o rises (Algorithm 1, l. 27-28) and while the heading meets the circle of D22's
    collision cone, for a batch of poses near three obstacles; W_a^T h(e) given way near the
    obstacles (D17). With a field shift s_o (deploy.py, a grown obstacle): B_bar_o and its
    gradient's magnitude at d_o - s_o, the holds and the cone at the obstacle's own ring."""
    from pdhp_lab.fields import detected, heading_meets, radial_barrier
    from pdhp_lab.learn import PDHPPolicy
    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario("three-obstacles")
    P = sc.params
    rng = np.random.default_rng(1)
    n = len(sc.obstacles)
    W_a = rng.normal(size=(5, 2))
    eta = rng.normal(size=(n, 2, 2))
    pol = PDHPPolicy(sc, W_a, None, eta, "pdhp", variant, field_shift=shift)
    pol.reset(N)
    s_o = np.zeros(n) if shift is None else np.asarray(shift)
    lead = leader_of(sc)
    q_o = np.array([[o.x, o.y] for o in sc.obstacles])
    sides = passing_sides(sc, q_o, variant)                    # (not the policy's own rule)
    # passing left (side +1) means the obstacle must appear to the right: rotate clockwise
    b = -np.deg2rad(variant.side_bias_deg) * (sides if variant.side != "none" else 0 * sides)
    prev = np.zeros((N, n))
    active = n_held = n_given = n_gate_held = n_coned = 0
    r_sum = sc.robot.radius + np.array([o.radius for o in sc.obstacles])
    for k in (300, 301):
        p = np.column_stack([rng.uniform(8, 40, N), rng.uniform(-3, 3, N), rng.uniform(-0.5, 0.5, N),
                             np.ones(N), np.zeros(N)])
        p[0, :3] = (12.0, 1.0, 0.1)      # the first robot always sees obstacle 0 ahead
        if k == 301:
            p[:, :2] = p_prev[:, :2] + 0.05 * np.column_stack([np.cos(p_prev[:, 2]), np.sin(p_prev[:, 2])])
            p[:, 2] = p_prev[:, 2]
        e = tracking_error(lead.p_r[k], p)
        u = pol(k, p, e)
        diff = p[:, None, :2] - q_o[None]
        dist = np.linalg.norm(diff, axis=-1)
        Bb, dB, _ = radial_barrier(dist - s_o, P.kappa_bar_o, P.r_d, P.delta_bar_o)
        gB = dB[..., None] * diff / dist[..., None]
        c, s = np.cos(p[:, 2])[:, None], np.sin(p[:, 2])[:, None]
        fx = c * gB[..., 0] + s * gB[..., 1]
        fy = -s * gB[..., 0] + c * gB[..., 1]
        cb, sb = np.cos(b), np.sin(b)
        phi = np.stack([cb * fx - sb * fy, sb * fx + cb * fy], -1)
        seen = detected(p, q_o, P.r_d + s_o, np.deg2rad(P.detect_half_angle_deg))   # the support moves too
        d_o = np.linalg.norm(p[:, None, :2] - q_o[None], axis=-1)
        r_o = np.array([o.radius for o in sc.obstacles])
        g_m = variant.hold_margin if variant.gate_hold is None else variant.gate_hold
        if variant.cone_margin is not None:   # D22: only while the heading ray meets the circle
            cone = heading_meets(p, q_o, sc.robot.radius + r_o + variant.cone_margin)
            n_coned += int((seen & ~cone).sum())
            seen = seen & cone
        if variant.hold_margin is not None:   # seen near the obstacle, whatever the sector says (D16)
            held = d_o < sc.robot.radius + r_o + variant.hold_margin
            n_held += int((held & ~seen).sum())
            seen = seen | held
        on = seen.copy()
        if variant.switch_off == "step":      # on while B_bar_o rises, or near it whatever that says (D20)
            g_held = np.zeros_like(on) if g_m is None else d_o < sc.robot.radius + r_o + g_m
            on &= (Bb > prev) | g_held
            n_gate_held += int((seen & g_held & ~(Bb > prev)).sum()) if k == 301 else 0
        du = np.einsum("oij,noj->ni", eta, phi * on[..., None])
        fb = features(e, variant) @ W_a       # actor-1's feedback, given way near obstacles (D17)
        if variant.ubar_fade:
            d = np.linalg.norm(p[:, None, :2] - q_o[None], axis=-1)
            w = np.clip((d - r_sum) / (P.r_d - r_sum), 0.0, 1.0)
            g = np.prod(w ** variant.ubar_fade, axis=1)
            fb[:, 1] *= g
            if variant.ubar_fade_inputs == "both":
                fb[:, 0] *= g
            n_given += int((g < 0.99).sum())
        want = fb + lead.u_r[k]
        if variant.u_max is not None and variant.u_max_mode == "field":
            du = np.clip(du, -np.asarray(variant.u_max), np.asarray(variant.u_max))
        want = want + du
        if variant.u_max is not None and variant.u_max_mode == "total":
            want = np.clip(want, -np.asarray(variant.u_max), np.asarray(variant.u_max))
        np.testing.assert_allclose(u, want, rtol=1e-9, atol=1e-9)
        active += int(on[0].any())
        prev, p_prev = Bb, p
    assert active == 2, "the field term must be exercised at both steps"
    if variant.hold_margin is not None and N > 1:
        assert n_held > 0, "the hold must be exercised where the sector alone says off"
    if variant.switch_off == "step" and N > 1:
        assert n_gate_held > 0, "the gate's hold must be exercised where B_bar_o does not rise"
    if variant.ubar_fade:
        assert n_given > 0, "the give-way must be exercised"
    if variant.cone_margin is not None and N > 1:
        assert n_coned > 0, "the cone must be exercised where the sector alone says on"


def test_the_curve_side_rule_passes_near_head_on_obstacles_on_the_inside_of_the_bend():
    """Variant(side="curve") (the default since D18, docs/algorithm.md): an obstacle within
    side_headon of the path is passed on the inside of the path's bend there; others as D1."""
    from pdhp_lab.evaluate import obstacle_arrays
    from pdhp_lab.learn.setup import side_signs, variant_sides
    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario("three-obstacles")
    q_o = obstacle_arrays(sc)[0]
    # obstacles 1 and 3 lie 0.10 and 0.06 m right of the path where it bends right, 2 on the
    # path where it bends left: D1 passes all three on the left, the curve rule right, left, right
    assert list(variant_sides(sc, q_o, Variant(side="offset"))) == [1.0, 1.0, 1.0]
    assert list(variant_sides(sc, q_o, Variant(side="curve"))) == [-1.0, 1.0, -1.0]
    assert Variant().side == "curve"                               # the default since D18
    # (the tests' reference finds the same sides its own way: tests/reference.py)
    assert list(passing_sides(sc, q_o, Variant())) == [-1.0, 1.0, -1.0]
    assert list(passing_sides(sc, q_o, Variant(side="offset"))) == [1.0, 1.0, 1.0]
    # ... and the kernel's obstacle table rotates phi_o accordingly (b_o = -70 deg * side)
    from pdhp_lab.learn import kernel as K
    from pdhp_lab.learn.setup import obstacle_table
    assert list(-np.sign(obstacle_table(sc, Variant(side="curve"))[:, K.O_SB])) == [-1.0, 1.0, -1.0]
    assert list(side_signs(sc, q_o, 0.08)) == [1.0, 1.0, -1.0]    # within 8 cm: obstacles 2 and 3, not 1
    assert list(variant_sides(sc, q_o, Variant(side="none"))) == [1.0, 1.0, 1.0]
    # farther off the path than side_headon: away from the offset, as D1, whatever the bend
    far = replace(sc, obstacles=(Obstacle(x=16.0, y=1.0, radius=0.7),))
    assert side_signs(far, obstacle_arrays(far)[0], 0.25)[0] == side_signs(far, obstacle_arrays(far)[0])[0] == 1.0
    # no bend (single-obstacle's straight line): head-on stays on the left
    line = resolve_scenario("single-obstacle")
    assert variant_sides(line, obstacle_arrays(line)[0], Variant(side="curve"))[0] == 1.0
    with pytest.raises(ValueError, match="side_headon"):
        Variant(side_headon=-0.1)
    with pytest.raises(ValueError, match="side"):
        Variant(side="inside")
