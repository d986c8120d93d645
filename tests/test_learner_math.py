"""The learner's updates against finite differences of their errors, and the
linear-quadratic case where critic-1 approaches the Riccati costate."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pdhp_lab.config import Obstacle, Robot, Scenario
from pdhp_lab.evaluate import leader_of
from pdhp_lab.learner import Learner, Variant
from pdhp_lab.model import error_step, jac_f, jac_g, tracking_error
from pdhp_lab.paths import LinePath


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
    L = Learner(sc, "pdhp", seeds=[seed], variant=Variant(phase1_nlms=nlms))
    W0 = {k: np.array(v) for k, v in L.weights(0).items()}
    run_one_pass(L, 1)
    W1 = {k: np.array(v) for k, v in L.weights(0).items()}
    lead = leader_of(sc)
    Q1, R1, _, _ = P.matrices()
    e = tracking_error(lead.p_r[0], np.array(sc.robot.p0))
    h = np.tanh(e)
    u = W0["W_a"].T @ h + lead.u_r[0]
    e1 = error_step(e, u, lead.p_r[0], lead.u_r[0], sc.dh)
    lam1 = W0["W_c"].T @ np.tanh(e1)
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
    # the printed reading: support r + r_o, no passing-side rotation, literal step
    L = Learner(sc, "cs-rl", seeds=[3], variant=Variant(phase1_nlms=False, critic_margin=0.0, cs_side=False))
    W0 = {k: np.array(v) for k, v in L.weights(0).items()}
    run_one_pass(L, 1)
    W1 = {k: np.array(v) for k, v in L.weights(0).items()}
    lead = leader_of(sc)
    Q1, _, _, _ = P.matrices()
    e = tracking_error(lead.p_r[0], np.array(sc.robot.p0))
    h = np.tanh(e)
    u = W0["W_a"].T @ h + lead.u_r[0]
    e1 = error_step(e, u, lead.p_r[0], lead.u_r[0], sc.dh)
    lam1 = W0["W_c"].T @ np.tanh(e1)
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
    V = Variant(activation="linear")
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
