"""Reference paths and the virtual leader of eq. (2).

A path is a frozen dataclass describing a planar curve c(t), t in [0, 1],
with analytic first and second derivatives. ``leader(path, v_r, dh)`` samples
it every Delta h at constant speed v_r along arc length and returns the
leader state p_r(k) = [x_r, y_r, theta_r, v_r, omega_r] with
omega_r = v_r * curvature, and u_r(k) = [a_v_r, a_omega_r] by forward
differences, so that v_r(k+1) = v_r(k) + dh a_v_r(k) and
omega_r(k+1) = omega_r(k) + dh a_omega_r(k) hold exactly (eq. 2, Euler).

Units: metres, radians (``heading_deg`` / ``angle_deg`` fields are degrees,
for people writing YAML). This module imports numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import ClassVar, Union

import numpy as np

__all__ = [
    "LinePath", "ArcPath", "SinePath", "SplinePath", "Path", "PATH_TYPES",
    "Leader", "leader", "closed_path",
]

_N_TABLE = 4001          # samples of the arc-length table (at least)
_N_TABLE_MAX = 1_000_001  # ... at most
_TABLE_DS = 0.02          # longer or wigglier paths get a table no coarser than this [m]


class _PathBase:
    """Shared geometry: arc-length table, sampling, closest point."""

    type: ClassVar[str] = ""

    # subclasses implement _c(t) -> (..., 2), _dc(t), _ddc(t)
    def _c(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def _dc(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def _ddc(self, t):  # pragma: no cover - abstract
        raise NotImplementedError

    # -- arc length ---------------------------------------------------------
    def _table(self):
        cache = self.__dict__.get("_table_cache")
        if cache is None:
            n = _N_TABLE
            while True:
                t = np.linspace(0.0, 1.0, n)
                speed = np.linalg.norm(self._dc(t), axis=-1)
                ds = 0.5 * (speed[1:] + speed[:-1]) * np.diff(t)
                s = np.concatenate([[0.0], np.cumsum(ds)])
                # s(t) is interpolated linearly between table entries: a fixed
                # 4001-entry table made the leader's speed along long or wiggly
                # paths vary by tens of percent; refine to _TABLE_DS spacing.
                need = int(min(_N_TABLE_MAX, s[-1] / _TABLE_DS + 1)) if np.isfinite(s[-1]) else n
                if need <= n:
                    break
                n = need
            cache = (t, s)
            object.__setattr__(self, "_table_cache", cache)
        return cache

    @property
    def length(self) -> float:
        """Arc length [m]."""
        return float(self._table()[1][-1])

    def t_of_s(self, s):
        t, stab = self._table()
        s = np.clip(np.asarray(s, dtype=float), 0.0, stab[-1])
        t0 = np.interp(s, stab, t)
        # one Newton refinement on s(t) = s using |c'(t)|
        speed = np.linalg.norm(self._dc(t0), axis=-1)
        s_t0 = np.interp(t0, t, stab)
        return np.clip(t0 + (s - s_t0) / np.maximum(speed, 1e-12), 0.0, 1.0)

    def sample(self, s):
        """Position (..., 2), heading (...) [rad] and curvature (...) [1/m] at arc length s."""
        t = self.t_of_s(s)
        d1 = self._dc(t)
        d2 = self._ddc(t)
        heading = np.arctan2(d1[..., 1], d1[..., 0])
        sp = np.linalg.norm(d1, axis=-1)
        kappa = (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / np.maximum(sp, 1e-12) ** 3
        return self._c(t), heading, kappa

    def polyline(self, n: int = 400):
        """Points (n, 2) equally spaced along arc length, for drawing."""
        pts, _, _ = self.sample(np.linspace(0.0, self.length, n))
        return pts

    def closest(self, q):
        """Closest point on the path to q (..., 2): returns (s [m], point (..., 2), distance [m])."""
        q = np.asarray(q, dtype=float)
        n = max(200, min(20000, int(self.length / 0.05) + 1))
        s_grid = np.linspace(0.0, self.length, n)
        pts = self.polyline(n)
        a, b = pts[:-1], pts[1:]
        ab = b - a
        L2 = np.maximum(np.sum(ab * ab, axis=-1), 1e-18)
        qe = q[..., None, :]
        lam = np.clip(np.sum((qe - a) * ab, axis=-1) / L2, 0.0, 1.0)
        proj = a + lam[..., None] * ab
        dist = np.linalg.norm(qe - proj, axis=-1)
        i = np.argmin(dist, axis=-1)
        idx = np.expand_dims(i, -1)
        s = np.take_along_axis(s_grid[:-1] + lam * np.diff(s_grid), idx, -1)[..., 0]
        point = np.take_along_axis(proj, idx[..., None], -2)[..., 0, :]
        return s, point, np.take_along_axis(dist, idx, -1)[..., 0]

    def progress(self, q):
        """Fraction of the path [0, 1] covered up to the closest point to q."""
        return self.closest(q)[0] / self.length

    def to_dict(self) -> dict:
        from dataclasses import asdict

        d = {"type": self.type}
        for k, v in asdict(self).items():
            d[k] = [list(map(float, w)) for w in v] if k == "waypoints" else (
                list(map(float, v)) if isinstance(v, tuple) else float(v))
        return d


def _rot(heading_deg):
    a = np.deg2rad(heading_deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


@dataclass(frozen=True, eq=True)
class LinePath(_PathBase):
    """Straight segment from ``start`` along ``heading_deg`` of ``length`` metres."""

    start: tuple[float, float] = (0.0, 0.0)  # [m]
    heading_deg: float = 0.0                 # [deg]
    length_m: float = 50.0                   # [m]
    type: ClassVar[str] = "line"

    def _c(self, t):
        t = np.asarray(t, dtype=float)[..., None]
        return np.asarray(self.start) + t * self.length_m * _rot(self.heading_deg)[:, 0]

    def _dc(self, t):
        t = np.asarray(t, dtype=float)
        return np.broadcast_to(self.length_m * _rot(self.heading_deg)[:, 0], t.shape + (2,)).copy()

    def _ddc(self, t):
        return np.zeros(np.shape(t) + (2,))

    @property
    def length(self) -> float:
        return float(self.length_m)


@dataclass(frozen=True, eq=True)
class ArcPath(_PathBase):
    """Circular arc: starts at ``start`` heading ``heading_deg``, turns ``angle_deg``
    (positive = counter-clockwise/left) on a circle of ``radius`` metres. 360 is a circle."""

    start: tuple[float, float] = (0.0, 0.0)  # [m]
    heading_deg: float = 0.0                 # [deg]
    radius: float = 10.0                     # [m]
    angle_deg: float = 180.0                 # [deg], signed
    type: ClassVar[str] = "arc"

    def _geom(self):
        sgn = 1.0 if self.angle_deg >= 0 else -1.0
        h = np.deg2rad(self.heading_deg)
        normal = np.array([-np.sin(h), np.cos(h)]) * sgn
        centre = np.asarray(self.start) + self.radius * normal
        phi0 = h - sgn * np.pi / 2  # angle of start as seen from the centre
        return sgn, centre, phi0, np.deg2rad(abs(self.angle_deg))

    def _c(self, t):
        sgn, c, phi0, A = self._geom()
        phi = phi0 + sgn * A * np.asarray(t, dtype=float)
        return c + self.radius * np.stack([np.cos(phi), np.sin(phi)], -1)

    def _dc(self, t):
        sgn, c, phi0, A = self._geom()
        phi = phi0 + sgn * A * np.asarray(t, dtype=float)
        return self.radius * sgn * A * np.stack([-np.sin(phi), np.cos(phi)], -1)

    def _ddc(self, t):
        sgn, c, phi0, A = self._geom()
        phi = phi0 + sgn * A * np.asarray(t, dtype=float)
        return -self.radius * A * A * np.stack([np.cos(phi), np.sin(phi)], -1)

    @property
    def length(self) -> float:
        return float(self.radius * np.deg2rad(abs(self.angle_deg)))


@dataclass(frozen=True, eq=True)
class SinePath(_PathBase):
    """y' = amplitude sin(2 pi x' / wavelength) along a local x' axis of ``length_m``
    metres, starting at ``start`` with the axis along ``heading_deg``."""

    start: tuple[float, float] = (0.0, 0.0)  # [m]
    heading_deg: float = 0.0                 # [deg]
    length_m: float = 60.0                   # [m], along the axis
    amplitude: float = 3.0                   # [m]
    wavelength: float = 30.0                 # [m]
    type: ClassVar[str] = "sine"

    def _local(self, t, order):
        X = self.length_m
        k = 2 * np.pi / self.wavelength
        x = X * np.asarray(t, dtype=float)
        if order == 0:
            loc = np.stack([x, self.amplitude * np.sin(k * x)], -1)
            return np.asarray(self.start) + loc @ _rot(self.heading_deg).T
        if order == 1:
            loc = np.stack([np.full_like(x, X), self.amplitude * k * X * np.cos(k * x)], -1)
        else:
            loc = np.stack([np.zeros_like(x), -self.amplitude * (k * X) ** 2 * np.sin(k * x)], -1)
        return loc @ _rot(self.heading_deg).T

    def _c(self, t):
        return self._local(t, 0)

    def _dc(self, t):
        return self._local(t, 1)

    def _ddc(self, t):
        return self._local(t, 2)


@dataclass(frozen=True, eq=True)
class SplinePath(_PathBase):
    """Natural cubic spline (C2: continuous curvature) through ``waypoints``,
    parametrised by cumulative chord length. This is what "draw a path" makes."""

    waypoints: tuple[tuple[float, float], ...] = ((0.0, 0.0), (20.0, 5.0), (40.0, 0.0))
    type: ClassVar[str] = "spline"

    @cached_property
    def _coef(self):
        P = np.asarray(self.waypoints, dtype=float)
        h = np.linalg.norm(np.diff(P, axis=0), axis=1)
        n = len(P)
        tk = np.concatenate([[0.0], np.cumsum(h)]) / np.sum(h)
        hk = np.diff(tk)
        # natural spline second derivatives M (n, 2)
        A = np.zeros((n, n))
        B = np.zeros((n, 2))
        A[0, 0] = A[-1, -1] = 1.0
        for i in range(1, n - 1):
            A[i, i - 1] = hk[i - 1]
            A[i, i] = 2 * (hk[i - 1] + hk[i])
            A[i, i + 1] = hk[i]
            B[i] = 6 * ((P[i + 1] - P[i]) / hk[i] - (P[i] - P[i - 1]) / hk[i - 1])
        M = np.linalg.solve(A, B)
        return tk, hk, P, M

    def _seg(self, t):
        tk, hk, P, M = self._coef
        t = np.clip(np.asarray(t, dtype=float), 0.0, 1.0)
        i = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(hk) - 1)
        h = hk[i][..., None]
        a = (tk[i + 1][..., None] - t[..., None]) / h
        b = (t[..., None] - tk[i][..., None]) / h
        return i, h, a, b, P, M

    def _c(self, t):
        i, h, a, b, P, M = self._seg(t)
        return a * P[i] + b * P[i + 1] + ((a**3 - a) * M[i] + (b**3 - b) * M[i + 1]) * h**2 / 6

    def _dc(self, t):
        i, h, a, b, P, M = self._seg(t)
        return (P[i + 1] - P[i]) / h + ((1 - 3 * a**2) * M[i] + (3 * b**2 - 1) * M[i + 1]) * h / 6

    def _ddc(self, t):
        i, h, a, b, P, M = self._seg(t)
        return a * M[i] + b * M[i + 1]


Path = Union[LinePath, ArcPath, SinePath, SplinePath]
PATH_TYPES = {cls.type: cls for cls in (LinePath, ArcPath, SinePath, SplinePath)}


@dataclass(frozen=True)
class Leader:
    """The sampled virtual leader: K steps, K + 1 states.

    p_r: (K+1, 5) [x_r, y_r, theta_r (unwrapped), v_r, omega_r]
    u_r: (K+1, 2) [a_v_r, a_omega_r]; the last row repeats zeros
    s:   (K+1,)   arc length [m]
    """

    p_r: np.ndarray = field(repr=False)
    u_r: np.ndarray = field(repr=False)
    s: np.ndarray = field(repr=False)
    dh: float = 0.05

    @property
    def K(self) -> int:
        return len(self.s) - 1


def closed_path(path: Path) -> bool:
    """The path ends where it starts (a full circle, a drawn loop): 1 mm or closer."""
    ends = path.sample(np.array([0.0, path.length]))[0]
    return bool(np.hypot(*(ends[1] - ends[0])) < 1e-3)


def leader(path: Path, v_r: float, dh: float) -> Leader:
    """Sample ``path`` every ``dh`` seconds at constant speed ``v_r`` [m/s]. The last few leaders
    are kept (paths are frozen and the arrays read-only): the lab's what-if asks for the same
    one after every obstacle edit."""
    return _leader(path, float(v_r), float(dh))


@lru_cache(maxsize=16)
def _leader(path: Path, v_r: float, dh: float) -> Leader:
    K = int(np.floor(path.length / (v_r * dh) + 1e-9))
    if K < 1:
        raise ValueError(
            f"path of length {path.length:.3g} m is too short for one step of "
            f"v_r*dh = {v_r * dh:.3g} m")
    s = v_r * dh * np.arange(K + 1)
    xy, th, kappa = path.sample(s)
    th = np.unwrap(th)
    om_r = v_r * kappa
    p_r = np.column_stack([xy, th, np.full(K + 1, float(v_r)), om_r])
    u_r = np.zeros((K + 1, 2))
    u_r[:-1, 1] = np.diff(om_r) / dh
    for a in (p_r, u_r, s):
        a.setflags(write=False)
    return Leader(p_r=p_r, u_r=u_r, s=s, dh=float(dh))
