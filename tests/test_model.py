"""Tests of pdhp_lab.model: eqs. (1)-(7), their Jacobians, q(e) and dq/de.

The central test propagates the discrete error model of eq. (6) against the
global-frame simulation of eq. (1) under the same controls: the corrected
e_y row (NOTES erratum 1) agrees to O(dh^2) per step, the printed "+ v(k)"
row does not.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pdhp_lab import model, paths

# ---------------------------------------------------------------------------
# helpers


def _random_e(rng, n=None):
    shape = (5,) if n is None else (n, 5)
    return rng.uniform([-2, -2, -np.pi, -1, -1], [2, 2, np.pi, 1, 1], size=shape)


def _random_pr(rng, n=None):
    shape = (5,) if n is None else (n, 5)
    return rng.uniform([-10, -10, -np.pi, 0.2, -0.8], [10, 10, np.pi, 2.0, 0.8], size=shape)


def _random_u(rng, n=None):
    shape = (2,) if n is None else (n, 2)
    return rng.uniform(-1, 1, size=shape)


# ---------------------------------------------------------------------------
# wrap_angle


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_idempotent(a):
    w = float(model.wrap_angle(a))
    assert -np.pi <= w < np.pi
    assert float(model.wrap_angle(w)) == pytest.approx(w, abs=1e-12)
    # same angle: differs by a multiple of 2 pi
    k = (a - w) / (2 * np.pi)
    assert k == pytest.approx(round(k), abs=1e-9)


# ---------------------------------------------------------------------------
# eq. (1) and eq. (3)


def test_global_step_is_forward_euler_of_eq1():
    p = np.array([1.0, 2.0, 0.3, 1.5, -0.2])
    u = np.array([0.4, -0.1])
    dh = 0.05
    x, y, th, v, om = p
    expected = [x + dh * v * np.cos(th), y + dh * v * np.sin(th), th + dh * om,
                v + dh * u[0], om + dh * u[1]]
    np.testing.assert_allclose(model.global_step(p, u, dh), expected, rtol=0, atol=1e-15)


def test_tracking_error_is_T_times_difference(rng):
    for _ in range(20):
        p = _random_pr(rng)
        p_r = p + rng.normal(size=5)
        th = p[2]
        T = np.eye(5)
        T[:2, :2] = [[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]]
        e_expected = T @ (p_r - p)
        e_expected[2] = model.wrap_angle(e_expected[2])
        np.testing.assert_allclose(model.tracking_error(p_r, p), e_expected, atol=1e-12)


def test_tracking_error_wraps_heading():
    p = np.array([0.0, 0.0, -3.0, 1.0, 0.0])
    p_r = np.array([0.0, 0.0, 3.0, 1.0, 0.0])   # 6 rad apart = -0.283 rad
    e = model.tracking_error(p_r, p)
    assert e[2] == pytest.approx(6.0 - 2 * np.pi)


def test_pose_from_error_inverts_tracking_error(rng):
    P = _random_pr(rng, 50)
    P_r = P + rng.normal(size=(50, 5))
    E = model.tracking_error(P_r, P)
    back = model.pose_from_error(E, P_r)
    np.testing.assert_allclose(back[:, [0, 1, 3, 4]], P[:, [0, 1, 3, 4]], atol=1e-12)
    np.testing.assert_allclose(model.wrap_angle(back[:, 2] - P[:, 2]), 0.0, atol=1e-12)
    np.testing.assert_allclose(model.position_from_error(E, P_r), P[:, :2], atol=1e-12)
    # and the other way round
    np.testing.assert_allclose(model.tracking_error(P_r, model.pose_from_error(E, P_r)), E, atol=1e-12)


# ---------------------------------------------------------------------------
# eq. (6)/(7): structure


def test_zero_error_stays_zero_with_leader_control():
    """With e = 0 and u = u_r the corrected model keeps e = 0; the printed one
    makes e_y grow by dh*v per step (NOTES erratum 1)."""
    p_r = np.array([3.0, 1.0, 0.4, 1.2, 0.3])
    u_r = np.array([0.1, -0.05])
    e = np.zeros(5)
    dh = 0.05
    np.testing.assert_allclose(model.error_step(e, u_r, p_r, u_r, dh), 0.0, atol=1e-15)
    lit = model.error_step(e, u_r, p_r, u_r, dh, literal=True)
    assert lit[1] == pytest.approx(dh * p_r[3])


def test_error_g_only_moves_e_v_and_e_omega(rng):
    u = _random_u(rng)
    g = model.error_g(u, 0.05)
    np.testing.assert_array_equal(g[:3], 0.0)
    np.testing.assert_allclose(g[3:], -0.05 * u)


def test_error_step_is_eq6_written_out(rng):
    """Eq. (6) with eq. (5)'s v = v_r - e_v, omega = omega_r - e_omega, one sample at a time in
    scalars: e(k+1) = f(e(k)) + g(u(k)), the "+ v(k)" of e_y printed in (6) only in the literal
    reading (NOTES 1)."""
    e, p_r, u, u_r = _random_e(rng, 7), _random_pr(rng, 7), _random_u(rng, 7), _random_u(rng, 7)
    dh = 0.05
    for lit in (False, True):
        got = model.error_step(e, u, p_r, u_r, dh, lit)
        for k in range(7):
            e_x, e_y, e_th, e_v, e_om = (float(x) for x in e[k])
            v_r, om_r = float(p_r[k, 3]), float(p_r[k, 4])
            v, om = v_r - e_v, om_r - e_om           # robot speed [m/s], turn rate [rad/s]
            want = [e_x + dh * (om * e_y - v + v_r * math.cos(e_th)),
                    e_y + dh * (-om * e_x + v_r * math.sin(e_th) + (v if lit else 0.0)),
                    e_th + dh * (om_r - om),
                    e_v + dh * (float(u_r[k, 0]) - float(u[k, 0])),
                    e_om + dh * (float(u_r[k, 1]) - float(u[k, 1]))]
            np.testing.assert_allclose(got[k], want, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------
# Jacobians against central finite differences


@pytest.mark.parametrize("literal", [False, True])
def test_jac_f_single_matches_finite_differences(rng, fd, literal):
    dh = 0.05
    for _ in range(25):
        e, p_r, u_r = _random_e(rng), _random_pr(rng), _random_u(rng)
        num = fd.jacobian(lambda x: model.error_f(x, p_r, u_r, dh, literal), e)
        np.testing.assert_allclose(model.jac_f(e, p_r, dh, literal), num, atol=1e-8)


@pytest.mark.parametrize("literal", [False, True])
def test_jac_f_batched_matches_finite_differences(rng, fd, literal):
    dh = 0.1
    E, P_r, U_r = _random_e(rng, 40), _random_pr(rng, 40), _random_u(rng, 40)
    num = fd.jacobian_batched(lambda X: model.error_f(X, P_r, U_r, dh, literal), E)
    J = model.jac_f(E, P_r, dh, literal)
    assert J.shape == (40, 5, 5)
    np.testing.assert_allclose(J, num, atol=1e-8)


def test_jac_g_matches_finite_differences(rng, fd):
    dh = 0.05
    u = _random_u(rng)
    num = fd.jacobian(lambda x: model.error_g(x, dh), u)
    np.testing.assert_allclose(model.jac_g(dh), num, atol=1e-10)
    U = _random_u(rng, 9)
    numb = fd.jacobian_batched(lambda X: model.error_g(X, dh), U)
    G = model.jac_g(dh, batch_shape=(9,))
    assert G.shape == (9, 5, 2)
    np.testing.assert_allclose(G, numb, atol=1e-10)
    # and of the full step w.r.t. u
    e, p_r, u_r = _random_e(rng), _random_pr(rng), _random_u(rng)
    num = fd.jacobian(lambda x: model.error_step(e, x, p_r, u_r, dh), u)
    np.testing.assert_allclose(model.jac_g(dh), num, atol=1e-10)


def test_dq_de_matches_finite_differences(rng, fd):
    for _ in range(25):
        e, p_r = _random_e(rng), _random_pr(rng)
        num = fd.jacobian(lambda x: model.position_from_error(x, p_r), e)
        np.testing.assert_allclose(model.dq_de(e, p_r), num, atol=1e-8)
    E, P_r = _random_e(rng, 30), _random_pr(rng, 30)
    numb = fd.jacobian_batched(lambda X: model.position_from_error(X, P_r), E)
    D = model.dq_de(E, P_r)
    assert D.shape == (30, 2, 5)
    np.testing.assert_allclose(D, numb, atol=1e-8)


# ---------------------------------------------------------------------------
# batched == loop of singles, for every function


def test_batched_equals_loop_of_singles(rng):
    n, dh = 13, 0.05
    P, U, E, P_r, U_r = (_random_pr(rng, n), _random_u(rng, n), _random_e(rng, n),
                         _random_pr(rng, n), _random_u(rng, n))
    cases = {
        "global_step": (lambda i: model.global_step(P[i], U[i], dh), model.global_step(P, U, dh)),
        "tracking_error": (lambda i: model.tracking_error(P_r[i], P[i]), model.tracking_error(P_r, P)),
        "error_f": (lambda i: model.error_f(E[i], P_r[i], U_r[i], dh), model.error_f(E, P_r, U_r, dh)),
        "error_f_literal": (lambda i: model.error_f(E[i], P_r[i], U_r[i], dh, True),
                            model.error_f(E, P_r, U_r, dh, True)),
        "error_g": (lambda i: model.error_g(U[i], dh), model.error_g(U, dh)),
        "error_step": (lambda i: model.error_step(E[i], U[i], P_r[i], U_r[i], dh),
                       model.error_step(E, U, P_r, U_r, dh)),
        "jac_f": (lambda i: model.jac_f(E[i], P_r[i], dh), model.jac_f(E, P_r, dh)),
        "jac_f_literal": (lambda i: model.jac_f(E[i], P_r[i], dh, True), model.jac_f(E, P_r, dh, True)),
        "jac_g": (lambda i: model.jac_g(dh), model.jac_g(dh, (n,))),
        "pose_from_error": (lambda i: model.pose_from_error(E[i], P_r[i]), model.pose_from_error(E, P_r)),
        "position_from_error": (lambda i: model.position_from_error(E[i], P_r[i]),
                                model.position_from_error(E, P_r)),
        "dq_de": (lambda i: model.dq_de(E[i], P_r[i]), model.dq_de(E, P_r)),
        "wrap_angle": (lambda i: model.wrap_angle(E[i, 2] * 7), model.wrap_angle(E[:, 2] * 7)),
    }
    for name, (single, batched) in cases.items():
        loop = np.stack([single(i) for i in range(n)])
        assert batched.shape == loop.shape, name
        np.testing.assert_array_equal(batched, loop, err_msg=name)


def test_two_batch_axes_and_leader_broadcast(rng):
    """(A, B, 5) works, and one leader state broadcasts against many robots."""
    E = _random_e(rng, 12).reshape(3, 4, 5)
    p_r = _random_pr(rng)
    u_r = _random_u(rng)
    U = _random_u(rng, 12).reshape(3, 4, 2)
    out = model.error_step(E, U, p_r, u_r, 0.05)
    assert out.shape == (3, 4, 5)
    np.testing.assert_allclose(out[1, 2], model.error_step(E[1, 2], U[1, 2], p_r, u_r, 0.05))
    assert model.jac_f(E, p_r, 0.05).shape == (3, 4, 5, 5)
    assert model.dq_de(E, p_r).shape == (3, 4, 2, 5)


# ---------------------------------------------------------------------------
# eq. (6) against the global-frame simulation of eq. (1)

LEADER_PATHS = {
    "line": paths.LinePath(start=(0.0, 0.0), heading_deg=20.0, length_m=20.0),
    "arc": paths.ArcPath(start=(0.0, 0.0), heading_deg=0.0, radius=5.0, angle_deg=180.0),
    "sine": paths.SinePath(length_m=30.0, amplitude=2.0, wavelength=10.0),
}


def _controls(seed):
    """u(t): a fixed random smooth signal, the same for every dh."""
    rng = np.random.default_rng(seed)
    A = rng.uniform(-1, 1, (2, 3))
    W = rng.uniform(0.5, 3.0, (2, 3))
    P = rng.uniform(0, 2 * np.pi, (2, 3))
    return lambda t: (A * np.sin(W * t + P)).sum(axis=1)


def one_step_discrepancy(path, dh, literal, T=4.0, seed=0, v_r=1.0):
    """max over k of |e_pred(k+1) - e_true(k+1)| where e_pred is eq. (6) applied to
    e_true(k), and e_true comes from simulating eq. (1) and applying eq. (3).

    Returns the max over all components and the max of the e_y row alone.
    """
    u_of_t = _controls(seed)
    lead = paths.leader(path, v_r, dh)
    K = int(round(T / dh))
    assert lead.K >= K
    p = lead.p_r[0] + np.array([0.3, -0.4, 0.2, -0.3, 0.1])
    worst = np.zeros(5)
    for k in range(K):
        u = u_of_t(k * dh)
        e = model.tracking_error(lead.p_r[k], p)
        pred = model.error_step(e, u, lead.p_r[k], lead.u_r[k], dh, literal=literal)
        p = model.global_step(p, u, dh)
        true = model.tracking_error(lead.p_r[k + 1], p)
        d = pred - true
        d[2] = model.wrap_angle(d[2])
        worst = np.maximum(worst, np.abs(d))
    return float(worst.max()), float(worst[1])


def propagated_gap(path, dh, literal, T=3.0, seed=1):
    """Propagate eq. (6) from e(0) alone for T seconds and compare with e from
    the global simulation of eq. (1): max-norm of the difference at t = T."""
    u_of_t = _controls(seed)
    lead = paths.leader(path, 1.0, dh)
    p = lead.p_r[0] + np.array([0.3, -0.4, 0.2, -0.3, 0.1])
    e = model.tracking_error(lead.p_r[0], p)
    K = int(round(T / dh))
    for k in range(K):
        u = u_of_t(k * dh)
        e = model.error_step(e, u, lead.p_r[k], lead.u_r[k], dh, literal=literal)
        p = model.global_step(p, u, dh)
    d = e - model.tracking_error(lead.p_r[K], p)
    d[2] = model.wrap_angle(d[2])
    return float(np.abs(d).max())


C_BOUND = 8.0   # per-step discrepancy <= C_BOUND * dh^2 (measured constant ~2.7-4.1)


@pytest.mark.parametrize("name", ["line", "arc", "sine"])
def test_eq6_matches_global_simulation_to_second_order(name):
    path = LEADER_PATHS[name]
    d1, _ = one_step_discrepancy(path, 0.05, literal=False)
    d2, _ = one_step_discrepancy(path, 0.025, literal=False)
    assert d1 <= C_BOUND * 0.05**2, d1
    assert d2 <= C_BOUND * 0.025**2, d2
    assert 3.0 < d1 / d2 < 5.0, d1 / d2       # halving dh divides it by ~4: O(dh^2)


@pytest.mark.parametrize("name", ["line", "arc", "sine"])
def test_printed_eq6_fails_the_second_order_bound(name):
    """The literal "+ v(k)" e_y row (NOTES erratum 1) is only first order: the
    same test as above fails for it."""
    path = LEADER_PATHS[name]
    d1, y1 = one_step_discrepancy(path, 0.05, literal=True)
    d2, y2 = one_step_discrepancy(path, 0.025, literal=True)
    assert not d1 <= C_BOUND * 0.05**2
    assert not d2 <= C_BOUND * 0.025**2
    assert not 3.0 < d1 / d2 < 5.0
    assert 1.7 < y1 / y2 < 2.3          # O(dh): dh * v per step, in the e_y row
    assert y1 == pytest.approx(d1)      # and the e_y row is where it goes wrong


@pytest.mark.parametrize("name", ["line", "arc"])
def test_eq6_propagated_alone_converges_to_global_simulation(name):
    """Propagate eq. (6) from e(0) alone for 3 s: the corrected model converges
    (error O(dh)), the printed one does not (error ~ v * T whatever dh)."""
    path = LEADER_PATHS[name]
    final_gap = lambda dh, literal: propagated_gap(path, dh, literal)
    g1, g2 = final_gap(0.05, False), final_gap(0.025, False)
    assert g1 < 0.2 and 1.6 < g1 / g2 < 2.4
    l1, l2 = final_gap(0.05, True), final_gap(0.025, True)
    assert l1 > 1.0 and l2 > 1.0 and l1 / l2 < 1.3


@settings(max_examples=30, deadline=None)
@given(st.floats(0.2, 2.0), st.floats(3.0, 30.0), st.integers(0, 10_000))
def test_eq6_second_order_for_random_arcs(v_r, radius, seed):
    path = paths.ArcPath(radius=radius, angle_deg=300.0)
    d, _ = one_step_discrepancy(path, 0.05, literal=False, T=2.0, seed=seed, v_r=v_r)
    # constant grows with the speeds involved; v_r <= 2, |u| <= 3
    assert d <= 40.0 * 0.05**2


def _report():
    """``python tests/test_model.py``: the numbers quoted in docs/algorithm.md."""
    print("one-step discrepancy max_k |eq6(e(k)) - T(p_r(k+1) - p(k+1))|_inf, T = 4 s, seed 0")
    print(f"{'leader':6s} {'model':9s} {'dh=0.05':>10s} {'dh=0.025':>10s} {'ratio':>6s} {'/dh^2 @0.05':>11s}")
    for name, path in LEADER_PATHS.items():
        for lit in (False, True):
            d1, _ = one_step_discrepancy(path, 0.05, lit)
            d2, _ = one_step_discrepancy(path, 0.025, lit)
            print(f"{name:6s} {'printed' if lit else 'corrected':9s} {d1:10.3e} {d2:10.3e} "
                  f"{d1 / d2:6.2f} {d1 / 0.05**2:11.2f}")
    print("\neq. (6) propagated alone for 3 s vs the global simulation, |gap at t = 3 s|_inf, seed 1")
    for name in ("line", "arc"):
        for lit in (False, True):
            g = [propagated_gap(LEADER_PATHS[name], dh, lit) for dh in (0.05, 0.025)]
            print(f"{name:6s} {'printed' if lit else 'corrected':9s} {g[0]:10.3e} {g[1]:10.3e} {g[0] / g[1]:6.2f}")


if __name__ == "__main__":
    _report()
