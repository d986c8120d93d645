"""Potential fields of Definition 1 (eq. 11), the relaxed field (36), the
expanded field (37), and the detection rule of Assumption 1.

Radial profile, with d = ||q - q_o||_2 [m] and support radius rho:

  B(d)   = 1/2 kappa (1/d - 1/rho)^2   for d <= rho, 0 beyond        (11), (37)
  B^r(d) = B(d)                        for d >= delta                 (36)
         = 1/2 s1 (d - delta)^2 + s2 (d - delta) + s3  for d < delta
           s1 = B''(delta), s2 = B'(delta), s3 = B(delta)

Eq. (11): rho = r + r_o, kappa = kappa_o, relaxed by delta_o.
Eq. (37): rho = r_d,     kappa = kappa_bar_o, relaxed by delta_bar_o.
The relaxed field is C1 at delta (C2 in fact: s1 matches B'').

Gradients are w.r.t. the robot position q; grad B points from the robot
towards the obstacle (B decreases with distance). Shapes: q (..., 2),
obstacle centres q_o (n, 2), radii (n,). Values (..., n), gradients (..., n, 2).
This module imports numpy only.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "radial_barrier", "field", "barrier_field", "effective_delta_o", "DELTA_FRACTION", "expanded_field",
    "detected", "heading_meets", "overlapping_pairs",
]


def radial_barrier(d, kappa, rho, delta=0.0):
    """Relaxed radial profile: returns (B, dB/dd, d2B/dd2) with the shape of d.

    ``delta <= 0`` gives the unrelaxed eq. (11) profile (singular at d = 0).
    """
    d = np.asarray(d, dtype=float)
    kappa, rho, delta = (np.asarray(a, dtype=float) for a in (kappa, rho, delta))

    def prof(x):
        x = np.maximum(x, 1e-12)
        w = 1.0 / x - 1.0 / rho
        return 0.5 * kappa * w * w, -kappa * w / x**2, kappa * (1.0 / x**4 + 2.0 * w / x**3)

    inside = d <= rho
    b, db, ddb = prof(d)
    if np.any(delta > 0):
        dl = np.broadcast_to(delta, d.shape)
        s3, s2, s1 = prof(dl)
        # a relaxation radius outside the support has nothing to relax
        live = dl < rho
        s1, s2, s3 = (np.where(live, s, 0.0) for s in (s1, s2, s3))
        low = (d < dl) & (dl > 0)
        x = d - dl
        b = np.where(low, 0.5 * s1 * x * x + s2 * x + s3, b)
        db = np.where(low, s1 * x + s2, db)
        ddb = np.where(low, s1, ddb)
    zero = ~inside
    return np.where(zero, 0.0, b), np.where(zero, 0.0, db), np.where(zero, 0.0, ddb)


def field(q, q_o, kappa, rho, delta=0.0):
    """Field value (..., n) and gradient w.r.t. q (..., n, 2) for n obstacles."""
    q = np.asarray(q, dtype=float)
    q_o = np.asarray(q_o, dtype=float).reshape(-1, 2)
    diff = q[..., None, :] - q_o          # (..., n, 2)
    d = np.linalg.norm(diff, axis=-1)     # (..., n)
    b, db, _ = radial_barrier(d, kappa, rho, delta)
    unit = diff / np.maximum(d, 1e-12)[..., None]
    return b, db[..., None] * unit


DELTA_FRACTION = 0.75   # delta_o is capped at this fraction of r + r_o (paper: 1.5 of 2.0)


def effective_delta_o(delta_o, r_o, r):
    """The relaxation distance used per obstacle: min(delta_o, 0.75 (r + r_o)).

    Eq. (36) needs 0 < delta_o < r + r_o; the paper's delta_o = 1.5 m with
    r + r_o = 2 m. A smaller obstacle (r + r_o <= delta_o) would have nothing
    left to relax, so its delta_o is capped at the paper's ratio instead of
    the scenario being refused (``scenario_warnings`` says so)."""
    rho = np.asarray(r_o, dtype=float) + r
    return np.minimum(float(delta_o), DELTA_FRACTION * rho)


def barrier_field(q, q_o, r_o, r, kappa_o, delta_o):
    """B_o^r of eqs. (11) and (36): support r + r_o [m], relaxed below
    ``effective_delta_o(delta_o, r_o, r)``."""
    return field(q, q_o, kappa_o, np.asarray(r_o, dtype=float) + r, effective_delta_o(delta_o, r_o, r))


def expanded_field(q, q_o, r_d, kappa_bar_o, delta_bar_o):
    """B-bar_o^r of eq. (37) relaxed by delta-bar_o: support r_d [m]."""
    q_o = np.asarray(q_o, dtype=float).reshape(-1, 2)
    return field(q, q_o, kappa_bar_o, np.full(len(q_o), float(r_d)), delta_bar_o)


def detected(p, q_o, r_d, half_angle):
    """Assumption 1: obstacle centres within r_d [m] and within +-half_angle [rad]
    of the robot heading p[..., 2]. Returns a bool mask (..., n)."""
    p = np.asarray(p, dtype=float)
    q_o = np.asarray(q_o, dtype=float).reshape(-1, 2)
    diff = q_o - p[..., None, :2]
    d = np.linalg.norm(diff, axis=-1)
    bearing = np.arctan2(diff[..., 1], diff[..., 0]) - p[..., None, 2]
    bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
    # a centre at the robot's own position has no bearing: it is perceived
    return (d <= r_d) & ((np.abs(bearing) <= half_angle) | (d == 0.0))


def heading_meets(p, q_o, radius):
    """The collision cone (D22): the robot's heading ray, from q = p[..., :2] along the heading
    p[..., 2], meets the circle of ``radius`` [m] (scalar or per obstacle) round each obstacle
    centre, or q lies inside that circle. Returns a bool mask (..., n)."""
    p = np.asarray(p, dtype=float)
    q_o = np.asarray(q_o, dtype=float).reshape(-1, 2)
    diff = q_o - p[..., None, :2]
    c, s = np.cos(p[..., None, 2]), np.sin(p[..., None, 2])
    ahead = c * diff[..., 0] + s * diff[..., 1]           # along the heading [m]
    lateral = c * diff[..., 1] - s * diff[..., 0]         # left of it [m]
    d = np.linalg.norm(diff, axis=-1)
    return (d < radius) | ((ahead > 0.0) & (np.abs(lateral) < radius))


def overlapping_pairs(q_o, reach):
    """Index pairs (i, j), i < j, of obstacles whose influence discs of radius
    ``reach`` (scalar or per obstacle) overlap."""
    q_o = np.asarray(q_o, dtype=float).reshape(-1, 2)
    reach = np.broadcast_to(np.asarray(reach, dtype=float), (len(q_o),))
    out = []
    for i in range(len(q_o)):
        for j in range(i + 1, len(q_o)):
            if np.linalg.norm(q_o[i] - q_o[j]) < reach[i] + reach[j]:
                out.append((i, j))
    return out
