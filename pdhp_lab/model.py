"""Robot model and tracking-error model of Section 2.1 (eqs. 1-7).

Every function takes arrays with an optional leading batch axis: a state
``p`` of shape ``(5,)`` or ``(N, 5)``, a control ``u`` of shape ``(2,)`` or
``(N, 2)``. The same code path serves one robot and N robots (or seeds).

Symbols (units):
  p   = [x, y, theta, v, omega]       robot state        [m, m, rad, m/s, rad/s]
  u   = [a_v, a_omega]                robot control      [m/s^2, rad/s^2]
  p_r = [x_r, y_r, theta_r, v_r, omega_r]  virtual leader (eq. 2)
  u_r = [a_v_r, a_omega_r]            leader control
  e   = [e_x, e_y, e_theta, e_v, e_omega] = T(p_r - p)   (eqs. 3-4)
  dh  = sampling interval Delta h     [s]

Erratum (NOTES 1, docs/algorithm.md): differentiating eq. (3) gives
  d e_y / dt = -omega e_x + v_r sin(e_theta)
without the "+ v(k)" printed in eq. (6). ``error_step(..., literal=True)``
keeps the printed term for comparison only.

This module imports numpy only.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "wrap_angle",
    "global_step",
    "tracking_error",
    "error_f",
    "error_g",
    "error_step",
    "jac_f",
    "jac_g",
    "position_from_error",
    "dq_de",
    "pose_from_error",
]


def wrap_angle(a):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def global_step(p, u, dh):
    """Forward-Euler step of eq. (1) in the global frame: p(k+1)."""
    p = np.asarray(p, dtype=float)
    u = np.asarray(u, dtype=float)
    x, y, th, v, om = np.moveaxis(p, -1, 0)
    a_v, a_om = np.moveaxis(u, -1, 0)
    return np.stack(
        [x + dh * v * np.cos(th), y + dh * v * np.sin(th), th + dh * om,
         v + dh * a_v, om + dh * a_om],
        axis=-1,
    )


def tracking_error(p_r, p):
    """e = T(p_r - p) of eqs. (3)-(4); e_theta wrapped to [-pi, pi)."""
    p_r = np.asarray(p_r, dtype=float)
    p = np.asarray(p, dtype=float)
    d = p_r - p
    th = p[..., 2]
    c, s = np.cos(th), np.sin(th)
    e_x = c * d[..., 0] + s * d[..., 1]
    e_y = -s * d[..., 0] + c * d[..., 1]
    return np.stack([e_x, e_y, wrap_angle(d[..., 2]), d[..., 3], d[..., 4]], axis=-1)


def error_f(e, p_r, u_r, dh, literal=False):
    """Drift f(e) of eq. (7): e(k+1) = f(e(k)) + g(u(k)), leader terms included.

    ``p_r`` supplies v_r, omega_r and ``u_r`` supplies a_v_r, a_omega_r at step k.
    """
    e = np.asarray(e, dtype=float)
    p_r = np.asarray(p_r, dtype=float)
    u_r = np.asarray(u_r, dtype=float)
    e_x, e_y, e_th, e_v, e_om = np.moveaxis(e, -1, 0)
    v_r, om_r = p_r[..., 3], p_r[..., 4]
    v = v_r - e_v          # robot speed [m/s]
    om = om_r - e_om       # robot turn rate [rad/s]
    de_y = -om * e_x + v_r * np.sin(e_th)
    if literal:
        de_y = de_y + v    # the "+ v(k)" printed in eq. (6); wrong, see NOTES 1
    return np.stack(
        [
            e_x + dh * (om * e_y - v + v_r * np.cos(e_th)),
            e_y + dh * de_y,
            e_th + dh * (om_r - om),
            e_v + dh * u_r[..., 0],
            e_om + dh * u_r[..., 1],
        ],
        axis=-1,
    )


def error_g(u, dh):
    """Input map g(u) of eq. (7): only e_v and e_omega see the control."""
    u = np.asarray(u, dtype=float)
    z = np.zeros(u.shape[:-1] + (3,))
    return np.concatenate([z, -dh * u], axis=-1)


def error_step(e, u, p_r, u_r, dh, literal=False):
    """Eq. (6): e(k+1) = f(e(k)) + g(u(k))."""
    return error_f(e, p_r, u_r, dh, literal) + error_g(u, dh)


def jac_f(e, p_r, dh, literal=False):
    """nabla f = df/de, shape (..., 5, 5)."""
    e = np.asarray(e, dtype=float)
    p_r = np.asarray(p_r, dtype=float)
    e_x, e_y, e_th, e_v, e_om = np.moveaxis(e, -1, 0)
    v_r, om_r = p_r[..., 3], p_r[..., 4]
    om = om_r - e_om
    J = np.zeros(e.shape[:-1] + (5, 5))
    J[..., np.arange(5), np.arange(5)] = 1.0
    # row e_x: e_x + dh (om e_y - (v_r - e_v) + v_r cos e_th)
    J[..., 0, 1] = dh * om
    J[..., 0, 2] = -dh * v_r * np.sin(e_th)
    J[..., 0, 3] = dh
    J[..., 0, 4] = -dh * e_y
    # row e_y: e_y + dh (-om e_x + v_r sin e_th)
    J[..., 1, 0] = -dh * om
    J[..., 1, 2] = dh * v_r * np.cos(e_th)
    J[..., 1, 4] = dh * e_x
    if literal:
        J[..., 1, 3] = -dh
    # row e_theta: e_th + dh e_om
    J[..., 2, 4] = dh
    return J


def jac_g(dh, batch_shape=()):
    """nabla g = dg/du, shape (..., 5, 2) (constant)."""
    G = np.zeros(tuple(batch_shape) + (5, 2))
    G[..., 3, 0] = -dh
    G[..., 4, 1] = -dh
    return G


def pose_from_error(e, p_r):
    """Invert eq. (3): the robot state p from e and p_r."""
    e = np.asarray(e, dtype=float)
    p_r = np.asarray(p_r, dtype=float)
    th = p_r[..., 2] - e[..., 2]
    c, s = np.cos(th), np.sin(th)
    x = p_r[..., 0] - (c * e[..., 0] - s * e[..., 1])
    y = p_r[..., 1] - (s * e[..., 0] + c * e[..., 1])
    return np.stack([x, y, th, p_r[..., 3] - e[..., 3], p_r[..., 4] - e[..., 4]], axis=-1)


def position_from_error(e, p_r):
    """q(e, p_r) = [x, y]: q = q_r - R(theta) e_xy with theta = theta_r - e_theta."""
    return pose_from_error(e, p_r)[..., :2]


def dq_de(e, p_r):
    """dq/de, shape (..., 2, 5)."""
    e = np.asarray(e, dtype=float)
    p_r = np.asarray(p_r, dtype=float)
    th = p_r[..., 2] - e[..., 2]
    c, s = np.cos(th), np.sin(th)
    e_x, e_y = e[..., 0], e[..., 1]
    D = np.zeros(e.shape[:-1] + (2, 5))
    D[..., 0, 0] = -c
    D[..., 0, 1] = s
    D[..., 1, 0] = -s
    D[..., 1, 1] = -c
    # d/d e_theta, with d theta / d e_theta = -1
    D[..., 0, 2] = -(s * e_x + c * e_y)
    D[..., 1, 2] = c * e_x - s * e_y
    return D
