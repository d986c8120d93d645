"""The MPC closed loops that several test modules check, each simulated once per test run.

An MPC closed loop of a full preset takes 5-12 s (one solve per step). tests/test_mpc.py checks
that each one is safe and inside its bounds, and tests/test_cs_rl.py compares P-DHP's paths with
the same three-obstacles loops at the speeds of Table II: both ask for the loop here, which
simulates it the first time and hands out the same result after that.
"""
from __future__ import annotations

import dataclasses
import functools

from pdhp_lab.evaluate import rollout_metrics, simulate
from pdhp_lab.mpc import MPCController
from pdhp_lab.scenario_io import resolve_scenario


def mpc_closed_loop(preset: str, kind: str, v_r: float | None = None):
    """(scenario, the controller's MPCConfig, rollout, metrics of robot 0) of MPC-``kind`` on
    ``preset`` at its own speed or at ``v_r`` [m/s]. Callers must not modify the arrays."""
    return _closed_loop(preset, kind, float(resolve_scenario(preset).v_r if v_r is None else v_r))


@functools.lru_cache(maxsize=None)
def _closed_loop(preset: str, kind: str, v_r: float):
    sc = resolve_scenario(preset)
    if v_r != sc.v_r:
        sc = dataclasses.replace(sc, v_r=v_r)
    ctrl = MPCController(sc, kind)
    ro = simulate(sc, ctrl, 1)
    return sc, ctrl.cfg, ro, rollout_metrics(sc, ro)[0]
