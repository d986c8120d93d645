"""CS-based RL, warm-started (D15): P-DHP's phase 1, then one shaped phase that learns the obstacle
terms of the law (35) under one critic of the cost r_1 + mu_CS B_o, with W_a, W_c kept.

The literal CS-based RL (features tanh(e) only) stays available as Variant(cs_features="error"),
the one-phase obstacle-aware learner as Variant(cs_warm=False); docs/algorithm.md has the numbers.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pdhp_lab.learn import Learner, Variant, max_passes, phases
from pdhp_lab.learn.setup import consts
from pdhp_lab.scenario_io import resolve_scenario

LRS = (0.05, 0.1, 0.2, 0.4)


def trained(sc, method, seeds, variant=Variant()):
    L = Learner(sc, method, seeds=seeds, variant=variant)
    passes = []
    for ph in L.phases():
        for it, pr in L.iterate(ph):
            passes.append((ph, it, pr))
    return L, passes


def test_phase1_is_pdhps_and_phase2_learns_only_the_obstacle_terms():
    sc = resolve_scenario("single-obstacle").with_params(max_iter_phase1=4, max_iter_phase2=3, eps1=0.0, eps2=0.0)
    cs, cs_passes = trained(sc, "cs-rl", [0, 1])
    pd = Learner(sc, "pdhp", seeds=[0, 1])
    for _ in pd.iterate(1):
        pass
    assert cs.phases() == [1, 2] == phases("cs-rl", 1, Variant())
    assert max_passes(sc, "cs-rl") == 7
    # phase 1 is P-DHP's phase 1 bit for bit: same passes, same weights after it
    ph1 = [pr for ph, _, pr in cs_passes if ph == 1]
    assert len(ph1) == 4
    np.testing.assert_array_equal(cs.W_a, pd.W_a)
    np.testing.assert_array_equal(cs.W_c, pd.W_c)
    # phase 2 starts where the robot is (not phase 1's start), keeps W_a, W_c and learns eta, rho
    ph2 = [pr for ph, _, pr in cs_passes if ph == 2]
    assert len(ph2) == 3
    assert all(np.allclose(pr.q[0, 0], sc.robot.p0[:2]) for pr in ph2)
    assert all(pr.q_nominal is None and pr.eta is not None for pr in ph2)     # no nominal e_bar in CS
    assert not np.allclose(ph1[0].q[0, 0], sc.robot.p0[:2])
    assert np.abs(cs.eta - cs.eta_init).max() > 1e-3
    rho_init = Learner(sc, "cs-rl", seeds=[0, 1]).rho        # (phase 1 does not touch rho)
    assert np.abs(cs.rho - rho_init).max() > 1e-3
    # the deployed policy is (35) with the learned eta and frozen weights
    pol = cs.policy()
    assert pol.use_field and not pol.learn_online
    np.testing.assert_array_equal(pol.eta0, cs.eta)


def test_the_shaping_weight_weighs_the_barrier_as_pdhp_does():
    """mu_CS = mu mean(Q1) / mean(Q2): 1000 with the paper's Q1 = I, Q2 = 0.001 I (D15)."""
    sc = resolve_scenario("single-obstacle")
    assert consts(sc, Variant(), "cs-rl").mu == pytest.approx(1000.0)
    assert consts(sc, Variant(), "pdhp").mu == 1.0
    assert consts(sc, Variant(cs_mu_ratio=False), "cs-rl").mu == 1.0
    sc2 = sc.with_params(mu=2.0, Q1=(2.0,) * 5, Q2=(0.0, 0.0, 0.0, 0.0, 0.004))
    assert consts(sc2, Variant(), "cs-rl").mu == pytest.approx(2.0 * 2.0 / 0.0008)
    assert consts(sc.with_params(Q2=(0.0,) * 5), Variant(), "cs-rl").mu == 1.0     # no ratio to take
    assert consts(sc, Variant(), "cs-rl").csf_a == pytest.approx(0.2 * 0.0005)
    assert consts(sc, Variant(cs_rate_scale=None), "cs-rl").csf_a == pytest.approx(0.2 * 0.0025)


def test_the_literal_and_the_one_phase_learners_keep_their_one_phase():
    sc = resolve_scenario("single-obstacle").with_params(max_iter_phase1=2)
    for V in (Variant(cs_features="error"), Variant(cs_warm=False), Variant.literal()):
        L, passes = trained(sc, "cs-rl", [0], V)
        assert L.phases() == [1] and {ph for ph, _, _ in passes} == {1}, V
    assert Variant.literal().cs_features == "error" and not Variant.literal().cs_warm


@pytest.mark.parametrize("alpha_a", LRS)
def test_cs_rl_succeeds_on_a_few_seeds_of_table1(alpha_a):
    """Table I's CS-based RL row, 4 seeds per rate (100 in the slow test below)."""
    sc = resolve_scenario("single-obstacle").with_params(alpha_a=alpha_a)
    L, _ = trained(sc, "cs-rl", range(4))
    ms = L.result().metrics
    assert [m["success"] for m in ms] == [True] * 4, [(m["seed"], m["collided"], m["diverged"]) for m in ms]


@pytest.mark.slow
@pytest.mark.parametrize("alpha_a", LRS)
def test_cs_rl_table1_over_100_seeds(alpha_a):
    """Measured 100/100 at every alpha_a (docs/algorithm.md D15; the paper: 100 / 98 / 95 / 90 %).
    The literal CS-based RL succeeds 0/100 (docs/algorithm.md)."""
    sc = resolve_scenario("single-obstacle").with_params(alpha_a=alpha_a)
    L, _ = trained(sc, "cs-rl", range(100))
    ms = L.result().metrics
    assert sum(m["success"] for m in ms) == 100, [m["seed"] for m in ms if not m["success"]]
    lit, _ = trained(sc, "cs-rl", range(20), Variant(cs_features="error", cs_mu_ratio=False))
    assert sum(m["success"] for m in lit.result().metrics) == 0


@pytest.mark.slow
@pytest.mark.parametrize("v_r", (1.0, 1.3, 1.6))
def test_cs_rl_is_safe_on_three_obstacles_and_pdhp_beats_it(v_r):
    """Table II for the baseline: 100/100, and P-DHP ahead on J_e and path at every speed (measured
    with D22: J_e 1.603 / 1.754 / 1.937 against P-DHP's 1.266 / 1.352 / 1.423, path 76.64 / 76.86 /
    76.78 m against 75.72 / 75.73 / 75.62 m; docs/algorithm.md D15, D18-D22)."""
    sc = replace(resolve_scenario("three-obstacles"), v_r=v_r)
    cs, _ = trained(sc, "cs-rl", range(100))
    pd, _ = trained(sc, "pdhp", range(100))
    mc, mp = cs.result().metrics, pd.result().metrics
    assert sum(m["success"] for m in mc) == 100
    assert np.median([m["J_e"] for m in mp]) < np.median([m["J_e"] for m in mc])
    assert np.median([m["path_length_m"] for m in mp]) < np.median([m["path_length_m"] for m in mc])


@pytest.mark.slow
@pytest.mark.parametrize("v_r", (1.0, 1.3, 1.6))
def test_pdhp_paths_on_three_obstacles_are_shorter_than_both_mpcs(v_r):
    """Table II, the issue "Avoidance that wins": the median P-DHP path of 100 seeds is shorter than
    the closed loops of MPC-lc and MPC-dc at every speed (measured with D22: 75.72 / 75.73 / 75.62 m
    against MPC-lc's 76.47 / 76.22 / 75.96 m). Its J_e is not below MPC-lc's (docs/algorithm.md)."""
    from closed_loops import mpc_closed_loop

    sc = replace(resolve_scenario("three-obstacles"), v_r=v_r)
    pd, _ = trained(sc, "pdhp", range(100))
    path = np.median([m["path_length_m"] for m in pd.result().metrics])
    for kind in ("lc", "dc"):
        msc, _cfg, _ro, m = mpc_closed_loop("three-obstacles", kind, v_r)
        assert msc == sc
        assert m["success"], kind
        assert path < m["path_length_m"], (kind, path, m["path_length_m"])
