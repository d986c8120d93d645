"""Tests of pdhp_lab.mpc: the chance-constrained MPC baselines (MPC-lc, MPC-dc).

Default runs use a shortened world (20 m straight path, one obstacle on it at
10 m) so that a closed loop takes seconds; the full presets are marked slow.
Closed-loop checks go through evaluate.simulate / rollout_metrics, the same
simulator and metrics as every other method.
"""
from __future__ import annotations

import dataclasses
import functools
import math
from statistics import NormalDist

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from closed_loops import mpc_closed_loop
from pdhp_lab.config import Obstacle
from pdhp_lab.evaluate import rollout_metrics, simulate
from pdhp_lab.model import global_step
from pdhp_lab.mpc import (PAPER_BOX_SIDES, MPCConfig, MPCController, bench_mpc, box_half_sides,
                          mpc_backoff)
from pdhp_lab.paths import LinePath
from pdhp_lab.scenario_io import resolve_scenario

Z95 = 1.6448536269514722   # Phi^{-1}(0.95)


def _short(obstacles=((10.0, 0.0, 1.0),), length=20.0):
    sc = resolve_scenario("single-obstacle")
    return dataclasses.replace(sc, path=LinePath(length_m=length),
                               obstacles=tuple(Obstacle(x, y, r) for x, y, r in obstacles))


def _bounds_respected(ro, cfg):
    u = ro.u[:, 0]
    v = ro.p[1:, 0, 3]
    ok = (np.all(np.abs(u[:, 0]) <= cfg.a_v_max + 1e-9)
          and np.all(np.abs(u[:, 1]) <= cfg.a_omega_max + 1e-9))
    if cfg.v_min is not None:
        ok &= bool(np.all(v >= cfg.v_min - 1e-6))
    if cfg.v_max is not None:
        ok &= bool(np.all(v <= cfg.v_max + 1e-6))
    return ok


# ---------------------------------------------------------------------------
# back-off


def test_backoff_golden_value():
    Sigma = np.array([[0.04, 0.01], [0.01, 0.09]])
    a = np.array([0.6, 0.8])
    # a^T Sigma a = 0.04*0.36 + 2*0.01*0.48 + 0.09*0.64 = 0.0816
    assert mpc_backoff(a, Sigma, 0.05) == pytest.approx(Z95 * math.sqrt(0.0816), rel=1e-12)
    # default Sigma = 0.01 I, unit a: 0.1 m standard deviation
    assert mpc_backoff([1.0, 0.0], MPCConfig().Sigma, 0.05) == pytest.approx(0.1 * Z95, rel=1e-12)
    assert mpc_backoff(a, Sigma, 0.5) == pytest.approx(0.0, abs=1e-15)


@given(ax=st.floats(-3, 3), ay=st.floats(-3, 3), s1=st.floats(0.0, 0.5), s2=st.floats(0.0, 0.5),
       rho=st.floats(-0.95, 0.95), delta=st.floats(0.001, 0.45))
@settings(max_examples=60)
def test_backoff_is_the_gaussian_quantile(ax, ay, s1, s2, rho, delta):
    """P(a^T (q - qbar) > backoff) = delta for q ~ N(qbar, Sigma)."""
    a = np.array([ax, ay])
    Sigma = np.array([[s1 * s1, rho * s1 * s2], [rho * s1 * s2, s2 * s2]])
    sd = math.sqrt(float(a @ Sigma @ a))
    b = mpc_backoff(a, Sigma, delta)
    if sd < 1e-9:
        assert b == pytest.approx(0.0, abs=1e-8)
        return
    assert NormalDist(0.0, sd).cdf(b) == pytest.approx(1.0 - delta, abs=1e-9)
    # erfinv form of the brief: erfinv(1 - 2 delta) sqrt(2 a^T Sigma a), checked via erf
    assert math.erf(b / math.sqrt(2 * sd * sd)) == pytest.approx(1.0 - 2.0 * delta, abs=1e-9)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError):
        MPCConfig(delta=0.7)
    with pytest.raises(ValueError):
        MPCConfig(Sigma=((0.01, 0.02), (0.0, 0.01)))
    with pytest.raises(ValueError):
        MPCConfig(horizon=1)
    with pytest.raises(ValueError, match="discount"):
        MPCConfig(discount=0.0)
    with pytest.raises(ValueError, match="discount"):
        MPCConfig(discount=1.5)
    with pytest.raises(ValueError):
        MPCController(_short(), kind="xx")


def test_a_discounted_horizon_returns_to_the_path_more_slowly():
    """MPCConfig.discount weighs stage j by gamma^j: with the learner's gamma = 0.95 the MPC
    optimises a cost that looks about 1 s ahead, so from 2.3 m beside an empty line (robot
    parallel, at the leader's speed) it returns more slowly than the undiscounted MPC, and more
    slowly the smaller gamma (the diagnostic of docs/learner-findings.md, "D20")."""
    sc = _short(obstacles=(), length=6.0)
    sc = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, x=0.0, y=-2.3, v=sc.v_r))
    mean_e = {}
    for g in (1.0, 0.95, 0.9):
        ro = simulate(sc, MPCController(sc, "lc", MPCConfig(discount=g)), 1)
        mean_e[g] = float(np.linalg.norm(ro.e[:100, 0], axis=1).mean())
    assert mean_e[1.0] < mean_e[0.95] - 0.05, mean_e
    assert mean_e[0.95] < mean_e[0.9], mean_e


# ---------------------------------------------------------------------------
# geometry of the half-planes


@functools.lru_cache(maxsize=None)
def _offset_controller(kind):
    """A controller on the short world with the obstacle 0.3 m off the path (built once)."""
    return MPCController(_short(((10.0, 0.3, 1.0),)), kind)


def test_paper_boxes_are_inscribed_squares_of_the_collision_disc():
    """With r = 1.3 m, (r + r_o)/sqrt2 gives the paper's side lengths as a set."""
    sc = resolve_scenario("three-obstacles")
    h = box_half_sides(sc, "paper")
    assert sorted(h) == pytest.approx(sorted(PAPER_BOX_SIDES.values()), abs=1e-12)
    cover = box_half_sides(sc, "cover")
    assert cover == pytest.approx([sc.robot.radius + o.radius for o in sc.obstacles])


@given(px=st.floats(-8, 8), py=st.floats(-8, 8), side=st.sampled_from([-1.0, 1.0]),
       kind=st.sampled_from(["lc", "dc"]))
@settings(max_examples=80)
def test_every_half_plane_misses_the_obstacle(px, py, side, kind):
    """Whatever the linearisation point, an imposed half-plane a^T q >= c leaves the
    whole collision disc (lc) or box (dc) outside, with at least the back-off to spare."""
    ctrl = _offset_controller(kind)
    qbar = np.array([[10.0 + px, 0.3 + py]] * 3)
    if kind == "lc":
        a, c = ctrl._lc_halfplanes(0, qbar, side)
    else:
        a, c = ctrl._dc_halfplanes(0, qbar, side)
    assert np.allclose(np.linalg.norm(a, axis=1), 1.0)
    q_o = ctrl._q_o[0]
    # (the back-off of the configured Sigma and lc's delta: dc's, at delta/N, is larger)
    b = np.array([mpc_backoff(ai, ctrl.cfg.Sigma, ctrl.cfg.delta) for ai in a])
    assert b.min() > 0.1
    if kind == "lc":
        worst = a @ q_o + ctrl.sc.robot.radius + ctrl._r_o[0]            # max of a^T q on the disc
    else:
        t, n, h = ctrl._t[0], ctrl._n[0], ctrl._h[0]
        worst = a @ q_o + h * (np.abs(a @ t) + np.abs(a @ n))           # max of a^T q on the box
    assert np.all(c >= worst + b - 1e-9)


def test_lc_is_the_linearisation_away_from_head_on():
    ctrl = MPCController(_short(), "lc")
    qbar = np.array([[10.0, 3.0], [12.5, -2.5]])     # beside and behind: outside the tie-break cone
    a, c = ctrl._lc_halfplanes(0, qbar, 1.0)
    d = qbar - np.array([10.0, 0.0])
    a_ref = d / np.linalg.norm(d, axis=1, keepdims=True)
    assert a == pytest.approx(a_ref)
    assert c == pytest.approx(a_ref @ [10.0, 0.0] + 2.0 + 0.1 * Z95)


def test_reference_extends_the_leader_past_the_path_end():
    sc = _short(())
    ctrl = MPCController(sc, "lc")
    K = ctrl.lead.K
    Pr, Ur = ctrl._reference(K - 5)
    assert Pr[:6] == pytest.approx(ctrl.lead.p_r[K - 5:K + 1])
    for j in range(5, ctrl.cfg.horizon):
        assert Pr[j + 1] == pytest.approx(global_step(Pr[j], [0.0, 0.0], sc.dh))
    assert np.all(Ur[5:] == 0.0)


# ---------------------------------------------------------------------------
# closed loop


@pytest.mark.parametrize("kind", ["lc", "dc"])
def test_follows_the_path_without_obstacles(kind):
    sc = _short(())
    ctrl = MPCController(sc, kind)
    ro = simulate(sc, ctrl, 1)
    m = rollout_metrics(sc, ro)[0]
    assert m["final_tracking_error_m"] < 0.02
    assert m["success"]
    assert ctrl.failures == 0
    assert _bounds_respected(ro, ctrl.cfg)
    assert len(ctrl.solve_times_s) == sc.steps


def test_the_stage_cost_takes_q1_and_r1_from_the_scenario():
    """Stage cost (9) with the scenario's Q_1, R_1 (docs/baselines.md, "Which Q and R"): a heavier
    input weight returns from 1 m beside the path more gently, with less steering and more error."""
    runs = {}
    for R in (0.01, 1.0):
        sc = dataclasses.replace(_short(()), robot=dataclasses.replace(_short(()).robot, y=1.0)).with_params(
            R1=(R, R))
        ctrl = MPCController(sc, "lc")
        assert np.allclose(np.diag(ctrl._R), R) and np.allclose(np.diag(ctrl._Q), 1.0)
        ro = simulate(sc, ctrl, 1)
        runs[R] = (np.abs(ro.u[:, 0, 1]).max(), np.abs(ro.e[:100, 0, 1]).sum())
    (steer_light, err_light), (steer_heavy, err_heavy) = runs[0.01], runs[1.0]
    assert steer_heavy < 0.8 * steer_light, runs
    assert err_heavy > 1.1 * err_light, runs


@pytest.mark.parametrize("kind", ["lc", "dc"])
def test_avoids_an_obstacle_on_the_path(kind):
    sc = _short()
    ctrl = MPCController(sc, kind)
    ro = simulate(sc, ctrl, 1)
    m = rollout_metrics(sc, ro)[0]
    assert not m["collided"] and m["min_clearance_m"] >= 0.0
    assert m["passed_all_obstacles"]
    assert m["final_tracking_error_m"] < 0.1
    assert _bounds_respected(ro, ctrl.cfg)
    assert ctrl.failures == 0
    # the robot actually went round (not through) the obstacle
    assert np.abs(ro.p[:, 0, 1]).max() > 1.5


def test_two_robots_are_solved_independently():
    """Two robots from different starts, one controller: each gets, step by step (warm starts
    included), the inputs a controller of its own gives it."""
    from pdhp_lab.evaluate import leader_of
    from pdhp_lab.model import tracking_error

    sc = dataclasses.replace(_short(()), path=LinePath(length_m=3.0))
    lead = leader_of(sc)
    both, alone = MPCController(sc, "lc"), [MPCController(sc, "lc") for _ in range(2)]
    both.reset(2)
    for c in alone:
        c.reset(1)
    p = np.array([sc.robot.p0, sc.robot.p0], dtype=float)
    p[1, 1] += 0.6                                  # the second robot 0.6 m further left
    for k in range(8):
        e = tracking_error(lead.p_r[k], p)
        u = np.asarray(both(k, p, e)).reshape(2, 2)
        for j, c in enumerate(alone):
            assert u[j] == pytest.approx(np.asarray(c(k, p[j:j + 1], e[j:j + 1])).reshape(2), abs=1e-9)
        assert abs(u[0, 1] - u[1, 1]) > 1e-3, "different starts steer differently"
        p = global_step(p, u, sc.dh)
    assert len(both.solve_times_s) == 2 * 8


def test_forced_solver_failure_is_counted_and_handled():
    sc = dataclasses.replace(_short(), path=LinePath(length_m=5.0))
    cfg = MPCConfig(max_iter=1)
    ctrl = MPCController(sc, "dc", cfg)
    ro = simulate(sc, ctrl, 1)                       # must not raise
    assert ctrl.failures == sc.steps
    assert ctrl.statuses.get("Maximum_Iterations_Exceeded") == sc.steps
    assert np.all(np.isfinite(ro.u)) and _bounds_respected(ro, cfg)
    assert not ro.diverged.any()


def test_fallback_uses_the_shifted_previous_plan():
    sc = _short()
    ctrl = MPCController(sc, "lc")
    ctrl.reset(1)
    p = np.array([sc.robot.p0])
    ctrl(0, p, p)
    plan = ctrl._mem[0].U.copy()

    def broken(**kw):
        raise RuntimeError("solver exploded")

    ctrl._solver = broken
    u1 = ctrl(1, p, p)                                 # must not raise
    u2 = ctrl(2, p, p)
    assert ctrl.failures == 2 and "solver exploded" in ctrl.last_error
    assert u1[0] == pytest.approx(plan[:, 1])
    assert u2[0] == pytest.approx(plan[:, 2])
    # once the plan is used up: braking, u = clip(-[v, omega] / dh)
    N = ctrl.cfg.horizon
    moving = p.copy()
    moving[0, 3:] = (0.5, 0.1)
    for k in range(3, N + 1):
        u = ctrl(k, moving, moving)
    assert u[0] == pytest.approx([-ctrl.cfg.a_v_max, -0.1 / sc.dh])
    assert ctrl.failures == N


def test_bench_mpc_reports_both_methods():
    out = bench_mpc(steps=10, scenario="single-obstacle")
    for key in ("mpc_lc_step_ms", "mpc_dc_step_ms"):
        assert math.isfinite(out[key]) and out[key] > 0.0
    assert out["steps"] == 10


# ---------------------------------------------------------------------------
# full presets (minutes)


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["three-obstacles", "single-obstacle", "s-curve", "circle"])
@pytest.mark.parametrize("kind", ["lc", "dc"])
def test_presets_clear_of_obstacles(preset, kind):
    _sc, cfg, ro, m = mpc_closed_loop(preset, kind)
    assert m["min_clearance_m"] >= 0.0
    assert m["success"]
    assert _bounds_respected(ro, cfg)


@pytest.mark.slow
@pytest.mark.parametrize("v_r", [1.3, 1.6])
@pytest.mark.parametrize("kind", ["lc", "dc"])
def test_three_obstacles_at_table_ii_speeds(kind, v_r):
    sc, _cfg, _ro, m = mpc_closed_loop("three-obstacles", kind, v_r)
    assert sc.v_r == v_r
    assert m["min_clearance_m"] >= 0.0 and m["success"]


def test_a_large_tracking_weight_cannot_buy_a_way_through_the_obstacle():
    """The slacks' exact penalty is scaled with the largest weight of Q1 and R1 (when above 1):
    with the fixed 1e4, Q1 = 1e4 I took MPC-lc through single-obstacle's obstacle (clearance
    -1.69 m). At Q1 = I the scale is 1, the baseline as measured."""
    sc = _short(((7.0, 0.3, 1.0),), length=14.0).with_params(Q1=(1e4,) * 5)
    ctrl = MPCController(sc, "lc")
    m = rollout_metrics(sc, simulate(sc, ctrl))[0]
    assert not m["collided"] and m["min_clearance_m"] > 0.05, m
    assert ctrl.failures == 0 and max(ctrl.slack_max) < 1e-4
