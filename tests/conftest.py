"""Shared helpers for the core tests: central finite differences and seeded RNGs."""
from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

# Property tests: no per-example deadline (CI machines are slower and noisier);
# under CI (CI=true) the examples are derandomized so a run is reproducible.
settings.register_profile("dev", deadline=None)
settings.register_profile("ci", deadline=None, derandomize=True, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


def central_jacobian(fun, x, h=1e-6):
    """d fun / d x by central differences for a single point x (n,) -> (m, n)."""
    x = np.asarray(x, dtype=float)
    f0 = np.asarray(fun(x))
    J = np.zeros(f0.shape + x.shape)
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx.flat[i] = h
        J[..., i] = (np.asarray(fun(x + dx)) - np.asarray(fun(x - dx))) / (2 * h)
    return J


def central_jacobian_batched(fun, X, h=1e-6):
    """Batched version: X (N, n), fun maps (N, n) -> (N, m); returns (N, m, n)."""
    X = np.asarray(X, dtype=float)
    f0 = np.asarray(fun(X))
    J = np.zeros(f0.shape + (X.shape[-1],))
    for i in range(X.shape[-1]):
        dX = np.zeros_like(X)
        dX[..., i] = h
        J[..., i] = (np.asarray(fun(X + dX)) - np.asarray(fun(X - dX))) / (2 * h)
    return J


@pytest.fixture
def rng():
    return np.random.default_rng(20240611)


class _FD:
    jacobian = staticmethod(central_jacobian)
    jacobian_batched = staticmethod(central_jacobian_batched)


@pytest.fixture
def fd():
    """Finite-difference helpers: ``fd.jacobian(fun, x)``, ``fd.jacobian_batched(fun, X)``."""
    return _FD


@pytest.fixture(autouse=True)
def _private_data_dir(tmp_path, monkeypatch):
    """Every test: autosave (and anything else using the per-user data directory)
    goes to a temporary folder, never to the real home; subprocesses inherit it."""
    monkeypatch.setenv("PDHP_LAB_DATA", str(tmp_path / "pdhp-lab-data"))
