"""Polyline simplification for drawing (scene.simplify / scene.downsample)."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pdhp_lab.app.scene import downsample, simplify


def _dist_to_polyline(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point p (n, 2) to the polyline poly (m, 2)."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    L2 = np.maximum((d * d).sum(-1), 1e-300)
    w = p[:, None, :] - a[None]
    t = np.clip((w * d[None]).sum(-1) / L2, 0.0, 1.0)
    c = a[None] + t[..., None] * d[None]
    return np.sqrt(((p[:, None, :] - c) ** 2).sum(-1)).min(1)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 400), tol=st.sampled_from([0.005, 0.02, 0.1]))
def test_every_dropped_point_is_within_tol_of_the_kept_polyline(seed, n, tol):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 40, n)
    q = np.column_stack([s, np.cumsum(rng.normal(0, 0.05, n))])    # a wiggly, forward-moving trace
    if seed % 3 == 0:
        q = np.cumsum(rng.normal(0, 0.3, (n, 2)), 0)               # a random walk that doubles back
    out = simplify(q, tol)
    assert np.array_equal(out[0], q[0]) and np.array_equal(out[-1], q[-1])
    assert len(out) <= len(q)
    assert _dist_to_polyline(q, out).max() <= tol + 1e-9
    # the kept points are a subsequence of the input, in order
    idx = [int(np.flatnonzero((q == p).all(1))[0]) for p in out]
    assert idx == sorted(idx)


def test_a_straight_line_keeps_its_two_ends_and_a_smooth_pass_few_points():
    q = np.column_stack([np.linspace(0, 40, 1001), np.zeros(1001)])
    assert len(simplify(q)) == 2
    x = np.linspace(0, 40, 1001)
    detour = np.column_stack([x, 1.5 * np.exp(-((x - 20) / 3) ** 2)])
    out = downsample(detour, 300)
    assert 5 <= len(out) <= 60                  # was 300 points before simplification
    assert _dist_to_polyline(detour, out).max() < 0.05   # 0.02 m on the thinned trace + thinning


def test_non_finite_and_tiny_inputs_are_returned_unchanged():
    q = np.array([[0.0, 0.0], [1.0, np.nan], [2.0, 0.0]])
    assert np.array_equal(simplify(q), q, equal_nan=True)
    for n in (0, 1, 2):
        q = np.arange(2 * n, dtype=float).reshape(n, 2)
        assert np.array_equal(simplify(q), q)


def test_a_closed_loop_is_not_collapsed():
    a = np.linspace(0, 2 * np.pi, 200)
    q = np.column_stack([5 * np.cos(a), 5 * np.sin(a)])      # first point == last point
    out = simplify(q, 0.02)
    assert len(out) > 20
    assert _dist_to_polyline(q, out).max() <= 0.02 + 1e-9


@pytest.mark.parametrize("tol", [0.0, 0.02])
def test_downsample_respects_max_points(tol):
    q = np.cumsum(np.random.default_rng(1).normal(0, 1, (5000, 2)), 0)
    assert len(downsample(q, 300, tol)) <= 300
