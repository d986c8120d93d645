"""Tests of pdhp_lab.paths: path geometry and the virtual leader of eq. (2)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pdhp_lab import paths
from pdhp_lab.model import wrap_angle

LINE = paths.LinePath(start=(1.0, -2.0), heading_deg=30.0, length_m=40.0)
ARC_L = paths.ArcPath(start=(0.0, 0.0), heading_deg=10.0, radius=7.5, angle_deg=200.0)
ARC_R = paths.ArcPath(start=(2.0, 1.0), heading_deg=-45.0, radius=12.0, angle_deg=-120.0)
CIRCLE = paths.ArcPath(start=(0.0, 0.0), heading_deg=0.0, radius=15.0, angle_deg=360.0)
SINE = paths.SinePath(start=(0.0, 0.0), heading_deg=15.0, length_m=60.0, amplitude=3.0, wavelength=40.0)
SPLINE = paths.SplinePath(waypoints=((0.0, 0.0), (12.0, 2.0), (24.0, 0.0), (36.0, -2.0),
                                     (48.0, 0.0), (60.0, 2.0), (71.0, 0.5)))
ALL = {"line": LINE, "arc_left": ARC_L, "arc_right": ARC_R, "circle": CIRCLE,
       "sine": SINE, "spline": SPLINE}


def _dense_length(pts):
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


# ---------------------------------------------------------------------------
# lengths, computed independently


def test_line_length():
    assert LINE.length == 40.0
    xy, th, kappa = LINE.sample(np.array([0.0, 40.0]))
    np.testing.assert_allclose(xy[0], (1.0, -2.0), atol=1e-12)
    np.testing.assert_allclose(xy[1], (1.0 + 40 * np.cos(np.pi / 6), -2.0 + 40 * np.sin(np.pi / 6)), atol=1e-9)
    np.testing.assert_allclose(th, np.pi / 6, atol=1e-12)
    np.testing.assert_allclose(kappa, 0.0, atol=1e-12)


@pytest.mark.parametrize("arc", [ARC_L, ARC_R, CIRCLE])
def test_arc_length_is_radius_times_angle(arc):
    assert arc.length == pytest.approx(arc.radius * np.deg2rad(abs(arc.angle_deg)), rel=1e-12)
    # the arc-length table agrees with the closed form
    assert arc._table()[1][-1] == pytest.approx(arc.length, rel=1e-9)


def test_sine_length_against_quadrature():
    # y = A sin(k x), x in [0, L]: length = int sqrt(1 + (A k cos k x)^2) dx (Simpson)
    A, lam, L = SINE.amplitude, SINE.wavelength, SINE.length_m
    k = 2 * np.pi / lam
    x = np.linspace(0.0, L, 200_001)
    f = np.sqrt(1 + (A * k * np.cos(k * x)) ** 2)
    h = x[1] - x[0]
    simpson = h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())
    assert SINE.length == pytest.approx(simpson, rel=1e-6)


def test_spline_length_against_dense_polyline():
    t = np.linspace(0.0, 1.0, 400_001)
    dense = _dense_length(SPLINE._c(t))
    assert SPLINE.length == pytest.approx(dense, rel=1e-6)
    # longer than the chord polygon through the waypoints, not by much
    chord = _dense_length(np.asarray(SPLINE.waypoints))
    assert chord < SPLINE.length < 1.05 * chord


def test_spline_through_collinear_points_is_the_line():
    sp = paths.SplinePath(waypoints=((0.0, 0.0), (3.0, 4.0), (6.0, 8.0), (9.0, 12.0)))
    assert sp.length == pytest.approx(15.0, rel=1e-9)
    _, th, kappa = sp.sample(np.linspace(0, 15, 50))
    np.testing.assert_allclose(th, np.arctan2(4, 3), atol=1e-9)
    np.testing.assert_allclose(kappa, 0.0, atol=1e-9)


def test_spline_passes_through_its_waypoints():
    P = np.asarray(SPLINE.waypoints)
    tk = SPLINE._coef[0]
    np.testing.assert_allclose(SPLINE._c(tk), P, atol=1e-12)
    xy, _, _ = SPLINE.sample(np.array([0.0, SPLINE.length]))
    np.testing.assert_allclose(xy, P[[0, -1]], atol=1e-9)
    _, _, dist = SPLINE.closest(P)
    np.testing.assert_array_less(dist, 1e-3)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=8))
def test_random_spline_through_waypoints(pts):
    P = np.asarray(pts, dtype=float)
    if np.any(np.linalg.norm(np.diff(P, axis=0), axis=1) < 0.5):
        return   # scenario_io rejects repeated waypoints
    sp = paths.SplinePath(waypoints=tuple(map(tuple, P)))
    np.testing.assert_allclose(sp._c(sp._coef[0]), P, atol=1e-8)
    assert sp.length >= _dense_length(P) * (1 - 1e-6)   # trapezoid table: tiny deficit at cusps


def test_spline_is_c2_curvature_continuous():
    lead = paths.leader(SPLINE, 1.0, 0.05)
    kappa = lead.p_r[:, 4]
    # (a 5 cm step changes kappa by at most 1.9e-4 here, against a peak of 0.042 1/m; a curve that
    # is C1 only jumps at its knots by a good part of its curvature)
    assert np.max(np.abs(np.diff(kappa))) < 1e-3 < 0.05 * np.max(np.abs(kappa))


# ---------------------------------------------------------------------------
# sampling at constant speed along arc length


@pytest.mark.parametrize("name", list(ALL))
def test_sample_is_parametrised_by_arc_length(name):
    path = ALL[name]
    s = np.linspace(0.0, path.length, 3001)
    xy, _, _ = path.sample(s)
    ds = s[1] - s[0]
    chords = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    np.testing.assert_allclose(chords, ds, rtol=2e-4)
    assert _dense_length(xy) == pytest.approx(path.length, rel=1e-4)


# ---------------------------------------------------------------------------
# the virtual leader


@pytest.mark.parametrize("arc", [ARC_L, ARC_R, CIRCLE])
@pytest.mark.parametrize("v_r", [0.5, 1.0, 1.6])
def test_arc_leader_curvature_and_turn_rate(arc, v_r):
    sgn = np.sign(arc.angle_deg)
    _, _, kappa = arc.sample(np.linspace(0, arc.length, 101))
    np.testing.assert_allclose(kappa, sgn / arc.radius, rtol=1e-9)
    lead = paths.leader(arc, v_r, 0.05)
    np.testing.assert_allclose(lead.p_r[:, 4], sgn * v_r / arc.radius, rtol=1e-9)
    np.testing.assert_allclose(lead.p_r[:, 3], v_r)
    np.testing.assert_allclose(lead.u_r, 0.0, atol=1e-9)
    # every sample lies on the circle
    sgn_, centre, _, _ = arc._geom()
    np.testing.assert_allclose(np.linalg.norm(lead.p_r[:, :2] - centre, axis=1), arc.radius, rtol=1e-9)
    # consecutive samples: chord of an arc of length v_r*dh
    step = v_r * 0.05
    chord = 2 * arc.radius * np.sin(step / (2 * arc.radius))
    np.testing.assert_allclose(np.linalg.norm(np.diff(lead.p_r[:, :2], axis=0), axis=1), chord, rtol=1e-6)


@pytest.mark.parametrize("name", list(ALL))
@pytest.mark.parametrize("dh", [0.05, 0.1])
def test_leader_consistency(name, dh):
    path = ALL[name]
    v_r = 1.3
    lead = paths.leader(path, v_r, dh)
    K = lead.K
    assert K == int(np.floor(path.length / (v_r * dh) + 1e-9))
    assert lead.p_r.shape == (K + 1, 5) and lead.u_r.shape == (K + 1, 2) and lead.s.shape == (K + 1,)
    np.testing.assert_allclose(lead.s, v_r * dh * np.arange(K + 1))
    # constant speed v_r, both as the state and as distance between samples
    np.testing.assert_array_equal(lead.p_r[:, 3], v_r)
    step = np.linalg.norm(np.diff(lead.p_r[:, :2], axis=0), axis=1)
    np.testing.assert_allclose(step, v_r * dh, rtol=2e-3)
    # u_r by forward differences: eq. (2) Euler holds exactly
    np.testing.assert_allclose(lead.p_r[1:, 4], lead.p_r[:-1, 4] + dh * lead.u_r[:-1, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(lead.p_r[1:, 3], lead.p_r[:-1, 3] + dh * lead.u_r[:-1, 0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(lead.u_r[-1], 0.0)
    # heading: continuous (unwrapped), tangent to the motion, and theta_r' = omega_r
    th = lead.p_r[:, 2]
    dth = np.diff(th)
    assert np.max(np.abs(dth)) < 0.1
    np.testing.assert_allclose(dth, dh * 0.5 * (lead.p_r[1:, 4] + lead.p_r[:-1, 4]), atol=5e-5)
    motion = np.diff(lead.p_r[:, :2], axis=0)
    mid = 0.5 * (th[1:] + th[:-1])
    np.testing.assert_allclose(wrap_angle(np.arctan2(motion[:, 1], motion[:, 0]) - mid), 0.0, atol=2e-3)
    # read-only arrays: nobody mutates a shared leader by accident
    with pytest.raises(ValueError):
        lead.p_r[0, 0] = 1.0


def test_circle_leader_closes_and_heading_unwraps():
    lead = paths.leader(CIRCLE, 1.0, 0.05)
    assert lead.p_r[-1, 2] - lead.p_r[0, 2] == pytest.approx(2 * np.pi, abs=0.01)
    assert np.linalg.norm(lead.p_r[-1, :2] - lead.p_r[0, :2]) < 0.1


def test_leader_too_short_raises():
    with pytest.raises(ValueError, match="too short"):
        paths.leader(paths.LinePath(length_m=0.04), 1.0, 0.05)
    assert paths.leader(paths.LinePath(length_m=0.05), 1.0, 0.05).K == 1


# ---------------------------------------------------------------------------
# closest point and progress


def test_closest_on_line():
    rng = np.random.default_rng(3)
    q = rng.uniform(-10, 50, size=(200, 2))
    s, point, dist = LINE.closest(q)
    a = np.array(LINE.start)
    t = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6)])
    s_exp = np.clip((q - a) @ t, 0.0, 40.0)
    p_exp = a + s_exp[:, None] * t
    np.testing.assert_allclose(s, s_exp, atol=1e-9)
    np.testing.assert_allclose(point, p_exp, atol=1e-9)
    np.testing.assert_allclose(dist, np.linalg.norm(q - p_exp, axis=1), atol=1e-9)


def test_closest_on_circle():
    rng = np.random.default_rng(4)
    _, centre, _, _ = CIRCLE._geom()
    ang = rng.uniform(0, 2 * np.pi, 100)
    rad = rng.uniform(5.0, 25.0, 100)
    q = centre + rad[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    _, point, dist = CIRCLE.closest(q)
    np.testing.assert_allclose(dist, np.abs(rad - CIRCLE.radius), atol=2e-4)
    np.testing.assert_allclose(np.linalg.norm(point - centre, axis=1), CIRCLE.radius, atol=2e-4)


@pytest.mark.parametrize("name", ["line", "arc_left", "sine", "spline"])
def test_progress_along_leader(name):
    path = ALL[name]
    lead = paths.leader(path, 1.0, 0.05)
    prog = path.progress(lead.p_r[::20, :2])
    assert prog[0] == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.diff(prog) > 0)
    np.testing.assert_allclose(prog * path.length, lead.s[::20], atol=2e-3)
    s, _, dist = path.closest(lead.p_r[::20, :2])
    np.testing.assert_array_less(dist, 1e-3)
    # a single point gives scalars
    s0, p0, d0 = path.closest(np.array(lead.p_r[-1, :2]))
    assert np.ndim(s0) == 0 and p0.shape == (2,)
    assert float(path.progress(lead.p_r[-1, :2])) == pytest.approx(lead.s[-1] / path.length, abs=1e-4)


def test_polyline_and_to_dict():
    pts = SINE.polyline(50)
    assert pts.shape == (50, 2)
    d = SPLINE.to_dict()
    assert d["type"] == "spline" and d["waypoints"][1] == [12.0, 2.0]
    assert ARC_R.to_dict() == {"type": "arc", "start": [2.0, 1.0], "heading_deg": -45.0,
                               "radius": 12.0, "angle_deg": -120.0}
    assert set(paths.PATH_TYPES) == {"line", "arc", "sine", "spline"}


def test_long_wiggly_path_keeps_constant_leader_speed():
    """A 1000 m sine with 5 m wavelength (2670 m of curve): the arc-length table
    is refined, so samples stay v_r*dh apart (a fixed 4001-entry table gave
    0.039-0.060 m instead of 0.05 m) and the length matches quadrature."""
    sp = paths.SinePath(length_m=1000.0, amplitude=3.0, wavelength=5.0)
    k = 2 * np.pi / 5.0
    x = np.linspace(0.0, 1000.0, 2_000_001)
    f = np.sqrt(1 + (3.0 * k * np.cos(k * x)) ** 2)
    ref = float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(x)))
    assert sp.length == pytest.approx(ref, rel=1e-6)
    lead = paths.leader(sp, 1.0, 0.05)
    step = np.linalg.norm(np.diff(lead.p_r[:, :2], axis=0), axis=1)
    np.testing.assert_allclose(step, 0.05, rtol=5e-3)


@pytest.mark.parametrize("name", ["three-obstacles", "s-curve", "circle", "single-obstacle"])
def test_presets_use_the_base_table(name):
    """Short presets keep the 4001-entry table (results unchanged by the refinement)."""
    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario(name)
    assert len(sc.path._table()[0]) == 4001
