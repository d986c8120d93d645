"""Tests of pdhp_lab.fields: eqs. (11), (36), (37), detection (Assumption 1), overlap."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pdhp_lab import fields

# paper values (Section 4.1.1): B_o with r = r_o = 1 (Fig. 5), B-bar_o with r_d = 6
KAPPA, RHO, DELTA = 5.5, 2.0, 1.5
KAPPA_BAR, R_D, DELTA_BAR = 600.0, 6.0, 5.0

kappas = st.floats(0.1, 1000.0)
rhos = st.floats(0.5, 10.0)
fracs = st.floats(0.05, 0.95)


def _profile(d, kappa, rho):
    """eq. (11) written out independently."""
    return np.where(d <= rho, 0.5 * kappa * (1.0 / d - 1.0 / rho) ** 2, 0.0)


# ---------------------------------------------------------------------------
# the radial profile


def test_golden_values_paper_parameters():
    b, db, ddb = fields.radial_barrier(np.array([1.5, 1.8, 2.0, 2.5]), KAPPA, RHO, DELTA)
    np.testing.assert_allclose(b, [0.5 * 5.5 * (1 / 1.5 - 0.5) ** 2, 0.5 * 5.5 * (1 / 1.8 - 0.5) ** 2, 0, 0])
    assert db[0] == pytest.approx(-5.5 * (1 / 1.5 - 0.5) / 1.5**2)
    assert ddb[0] == pytest.approx(5.5 * (1 / 1.5**4 + 2 * (1 / 1.5 - 0.5) / 1.5**3))
    # the Taylor extension at d = 0 (eq. 36): s3 - s2 delta + s1 delta^2 / 2
    s3, s2, s1 = b[0], db[0], ddb[0]
    b0, db0, _ = fields.radial_barrier(np.array([0.0]), KAPPA, RHO, DELTA)
    assert b0[0] == pytest.approx(s3 - s2 * 1.5 + 0.5 * s1 * 1.5**2)
    assert db0[0] == pytest.approx(s2 - s1 * 1.5)
    assert np.isfinite(b0[0]) and b0[0] < 10.0


@settings(max_examples=200)
@given(kappas, rhos, fracs, st.floats(0.0, 30.0))
def test_profile_nonnegative_zero_outside_and_matches_eq11(kappa, rho, frac, d):
    delta = frac * rho
    b, db, ddb = fields.radial_barrier(np.array(d), kappa, rho, delta)
    assert b >= 0.0
    if d > rho:
        assert b == 0.0 and db == 0.0 and ddb == 0.0
    if delta <= d <= rho:
        assert b == pytest.approx(float(_profile(np.array(d), kappa, rho)), rel=1e-12, abs=1e-300)


@settings(max_examples=200)
@given(kappas, rhos, fracs)
def test_profile_monotone_decreasing_in_distance(kappa, rho, frac):
    delta = frac * rho
    d = np.linspace(0.0, 1.5 * rho, 4001)
    b, db, _ = fields.radial_barrier(d, kappa, rho, delta)
    assert np.all(np.diff(b) <= 1e-12 * b.max())
    assert np.all(db <= 0.0)


@settings(max_examples=100, deadline=None)
@given(kappas, rhos, fracs, st.floats(0.0, 1.0))
def test_profile_derivatives_match_finite_differences(kappa, rho, frac, where):
    delta = frac * rho
    d = where * 1.2 * rho
    h = 1e-6 * rho
    # stay clear of the kinks of the second derivative at rho
    assume(abs(d - rho) > 10 * h and d > 10 * h)
    f = lambda x: fields.radial_barrier(np.array(x), kappa, rho, delta)
    b, db, ddb = f(d)
    (bp, dbp, _), (bm, dbm, _) = f(d + h), f(d - h)
    scale = max(1.0, abs(float(db)), abs(float(ddb)))
    assert float(db) == pytest.approx((bp - bm) / (2 * h), abs=1e-5 * scale)
    assert float(ddb) == pytest.approx((dbp - dbm) / (2 * h), abs=1e-5 * scale)


@settings(max_examples=200)
@given(kappas, rhos, fracs)
def test_profile_C1_at_delta_and_at_the_support_edge(kappa, rho, frac):
    """Jumps across delta (of B and B') and the values just inside the support edge
    vanish as the gap shrinks: a discontinuity would not shrink. Scale-free."""
    delta = frac * rho

    def jumps(eps):
        x = np.array([delta - eps, delta + eps, rho - eps, rho + eps])
        b, db, ddb = fields.radial_barrier(x, kappa, rho, delta)
        return (abs(b[0] - b[1]), abs(db[0] - db[1]), abs(ddb[0] - ddb[1]),
                b[2], abs(db[2]), b[3], db[3])

    big, small = jumps(1e-3 * delta), jumps(1e-5 * delta)
    b_d, db_d, _ = fields.radial_barrier(np.array(delta), kappa, rho, delta)
    tiny = 1e-11 * max(1.0, float(b_d), abs(float(db_d)))
    # at delta: value, first (and second: s1 = B'') derivative continuous
    for k in range(3):
        assert small[k] <= 0.02 * big[k] + tiny, (k, small[k], big[k])
    # at the support edge: B and B' go to 0 from inside ...
    assert small[3] <= 0.02 * big[3] + tiny and small[4] <= 0.02 * big[4] + tiny
    # ... and are exactly 0 beyond
    assert big[5] == 0.0 and big[6] == 0.0 and small[5] == 0.0 and small[6] == 0.0
    b, db, _ = fields.radial_barrier(np.array(rho), kappa, rho, delta)
    assert b == 0.0 and db == 0.0


def test_unrelaxed_profile_is_eq11():
    d = np.linspace(0.05, 3.0, 300)
    b, _, _ = fields.radial_barrier(d, KAPPA, RHO)
    np.testing.assert_allclose(b, _profile(d, KAPPA, RHO), rtol=1e-12)


def test_profile_shapes_and_broadcast():
    d = np.random.default_rng(0).uniform(0, 8, size=(4, 3))
    b, db, ddb = fields.radial_barrier(d, KAPPA, np.array([2.0, 2.3, 2.6]), DELTA)
    assert b.shape == db.shape == ddb.shape == (4, 3)


# ---------------------------------------------------------------------------
# fields over obstacles and a batch

obstacle_xy = st.tuples(st.floats(-20, 20), st.floats(-20, 20))


def _fd_grad(fun, q, h=1e-6):
    g = []
    for i in range(2):
        dq = np.zeros_like(q)
        dq[..., i] = h
        g.append((fun(q + dq) - fun(q - dq)) / (2 * h))
    return np.stack(g, axis=-1)


@pytest.mark.parametrize("which", ["barrier", "expanded"])
def test_field_gradient_matches_finite_differences_batched(which):
    rng = np.random.default_rng(11)
    q_o = np.array([[0.0, 0.0], [5.0, 1.0], [-3.0, 4.0]])
    r_o = np.array([1.0, 0.7, 1.3])
    if which == "barrier":
        fun = lambda q: fields.barrier_field(q, q_o, r_o, 1.0, KAPPA, DELTA)
    else:
        fun = lambda q: fields.expanded_field(q, q_o, R_D, KAPPA_BAR, DELTA_BAR)
    Q = rng.uniform(-8, 10, size=(2000, 2))
    b, g = fun(Q)
    assert b.shape == (2000, 3) and g.shape == (2000, 3, 2)
    num = _fd_grad(lambda x: fun(x)[0], Q)
    # skip the few points within 1e-4 of a kink (the support edge) or the centre
    d = np.linalg.norm(Q[:, None, :] - q_o, axis=-1)
    rho = (r_o + 1.0) if which == "barrier" else np.full(3, R_D)
    ok = (np.abs(d - rho) > 1e-4) & (d > 1e-4)
    scale = max(1.0, np.abs(g).max())
    np.testing.assert_allclose(g[ok], num[ok], atol=1e-6 * scale)
    # single == batched row
    b0, g0 = fun(Q[17])
    np.testing.assert_array_equal(b0, b[17])
    np.testing.assert_array_equal(g0, g[17])
    # two batch axes
    b2, g2 = fun(Q[:12].reshape(3, 4, 2))
    np.testing.assert_array_equal(b2.reshape(12, 3), b[:12])
    np.testing.assert_array_equal(g2.reshape(12, 3, 2), g[:12])


@settings(max_examples=200)
@given(obstacle_xy, st.floats(0.3, 2.0), st.floats(0.0, 2 * np.pi), st.floats(0.01, 8.0))
def test_gradient_points_towards_the_obstacle(centre, r_o, ang, dist):
    q_o = np.array([centre])
    q = q_o[0] + dist * np.array([np.cos(ang), np.sin(ang)])
    for b, g in (fields.barrier_field(q, q_o, [r_o], 1.0, KAPPA, min(DELTA, 0.9 * (1 + r_o))),
                 fields.expanded_field(q, q_o, R_D, KAPPA_BAR, DELTA_BAR)):
        to_obs = q_o[0] - q
        g = g[0]
        assert b[0] >= 0.0
        assert g @ to_obs >= 0.0                                       # towards the obstacle
        assert abs(g[0] * to_obs[1] - g[1] * to_obs[0]) <= 1e-9 * (1 + np.linalg.norm(g) * dist)  # radial
        if b[0] == 0.0:
            assert np.all(g == 0.0)


@settings(max_examples=200)
@given(obstacle_xy, st.floats(0.3, 2.0), st.floats(0.0, 2 * np.pi), st.floats(0.0, 1.0))
def test_field_zero_exactly_outside_its_support(centre, r_o, ang, extra):
    q_o = np.array([centre])
    u = np.array([np.cos(ang), np.sin(ang)])
    r = 1.0
    q = q_o[0] + (r + r_o + 1e-9 + extra) * u
    b, g = fields.barrier_field(q, q_o, [r_o], r, KAPPA, 0.5 * (r + r_o))
    assert b[0] == 0.0 and np.all(g == 0.0)
    q = q_o[0] + (R_D + 1e-9 + extra) * u
    b, g = fields.expanded_field(q, q_o, R_D, KAPPA_BAR, DELTA_BAR)
    assert b[0] == 0.0 and np.all(g == 0.0)
    q = q_o[0] + (R_D - 0.01) * u
    b, _ = fields.expanded_field(q, q_o, R_D, KAPPA_BAR, DELTA_BAR)
    assert b[0] > 0.0


def test_supports_of_paper_parameters():
    """NOTES 8: B_o is non-zero only inside r + r_o; B-bar_o up to r_d."""
    q_o = np.array([[25.0, 0.0]])
    q = np.array([[25.0 - x, 0.0] for x in (1.9, 2.0, 2.1, 5.9, 6.0, 6.1)])
    b, _ = fields.barrier_field(q, q_o, [1.0], 1.0, KAPPA, DELTA)
    bb, _ = fields.expanded_field(q, q_o, R_D, KAPPA_BAR, DELTA_BAR)
    assert b[0, 0] > 0 and np.all(b[1:, 0] == 0)
    assert np.all(bb[:4, 0] > 0) and np.all(bb[4:, 0] == 0)


# ---------------------------------------------------------------------------
# detection sector (Assumption 1)


def test_detection_sector_cases():
    q_o = np.array([[5.0, 0.0], [-5.0, 0.0], [0.0, 5.0], [6.5, 0.0], [4.0, 4.0]])
    p = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    np.testing.assert_array_equal(fields.detected(p, q_o, 6.0, np.pi / 2),
                                  [True, False, True, False, True])
    np.testing.assert_array_equal(fields.detected(p, q_o, 6.0, np.pi / 6),
                                  [True, False, False, False, False])
    # heading pi: the one behind is now ahead
    p2 = np.array([0.0, 0.0, np.pi, 1.0, 0.0])
    np.testing.assert_array_equal(fields.detected(p2, q_o, 6.0, np.pi / 6),
                                  [False, True, False, False, False])
    # batch of robots
    P = np.stack([p, p2])
    m = fields.detected(P, q_o, 6.0, np.pi / 6)
    assert m.shape == (2, 5)
    np.testing.assert_array_equal(m[1], fields.detected(p2, q_o, 6.0, np.pi / 6))
    # a centre exactly at the robot has no bearing: perceived whatever the heading
    assert fields.detected(p2, np.zeros((1, 2)), 6.0, 0.1).tolist() == [True]
    # full circle
    assert fields.detected(p, q_o, 6.0, np.pi).tolist() == [True, True, True, False, True]


@settings(max_examples=300)
@given(obstacle_xy, obstacle_xy, st.floats(-10, 10), st.floats(0.1, 3.1), st.floats(1.0, 15.0))
def test_detection_matches_robot_frame_computation(q, qo, theta, half, r_d):
    q, qo = np.array(q), np.array(qo)
    p = np.array([q[0], q[1], theta, 0.0, 0.0])
    rel = qo - q
    c, s = np.cos(theta), np.sin(theta)
    local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
    dist, bearing = np.linalg.norm(local), np.arctan2(local[1], local[0])
    assume(abs(dist - r_d) > 1e-9 and abs(abs(bearing) - half) > 1e-9)
    expect = dist <= r_d and (abs(bearing) <= half or dist == 0.0)
    assert bool(fields.detected(p, qo[None], r_d, half)[0]) == expect


def test_heading_meets_cases():
    """D22's collision cone by hand: the robot at the origin heading along +x, a circle of 2 m."""
    q_o = np.array([[5.0, 1.9], [5.0, 2.1], [5.0, -1.9], [-5.0, 0.0], [-0.5, 1.0], [30.0, 0.0], [0.0, 2.5]])
    p = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    assert fields.heading_meets(p, q_o, 2.0).tolist() == [True, False, True, False, True, True, False]
    # heading along +y: the lateral offset is now x
    p2 = np.array([0.0, 0.0, np.pi / 2, 1.0, 0.0])
    q2 = np.array([[1.9, 5.0], [2.1, 5.0], [0.0, -5.0]])
    assert fields.heading_meets(p2, q2, 2.0).tolist() == [True, False, False]
    # a radius per obstacle, and a batch of robots
    assert fields.heading_meets(p, q_o[:2], np.array([1.8, 2.2])).tolist() == [False, True]
    assert fields.heading_meets(np.stack([p, p2]), q_o, 2.0).shape == (2, 7)


@settings(max_examples=300)
@given(obstacle_xy, obstacle_xy, st.floats(-10, 10), st.floats(0.1, 5.0))
def test_heading_meets_is_the_rays_distance_to_the_centre(q, qo, theta, radius):
    """The heading ray q + t (cos theta, sin theta), t >= 0, comes closer than ``radius`` to the
    centre: sampled along the ray, independent of the robot-frame formula."""
    q, qo = np.array(q), np.array(qo)
    t = np.linspace(0.0, 60.0, 120001)
    ray = q + t[:, None] * np.array([np.cos(theta), np.sin(theta)])
    closest = np.linalg.norm(ray - qo, axis=1).min()
    assume(abs(closest - radius) > 1e-3)
    p = np.array([q[0], q[1], theta, 0.0, 0.0])
    assert bool(fields.heading_meets(p, qo[None], radius)[0]) == (closest < radius)


# ---------------------------------------------------------------------------
# overlap of influence regions


@settings(max_examples=100)
@given(st.lists(obstacle_xy, min_size=0, max_size=7), st.floats(0.5, 10.0))
def test_overlapping_pairs_against_brute_force(pts, reach):
    q = np.array(pts, dtype=float).reshape(-1, 2)
    got = fields.overlapping_pairs(q, reach)
    exp = [(i, j) for i in range(len(q)) for j in range(i + 1, len(q))
           if np.hypot(*(q[i] - q[j])) < 2 * reach]
    assert got == exp


def test_overlapping_pairs_per_obstacle_reach():
    q = np.array([[0.0, 0.0], [10.0, 0.0], [30.0, 0.0]])
    assert fields.overlapping_pairs(q, [6.0, 4.1, 1.0]) == [(0, 1)]
    assert fields.overlapping_pairs(q, [6.0, 3.9, 1.0]) == []
    assert fields.overlapping_pairs(np.zeros((0, 2)), 6.0) == []
