"""The compiled learner (``pdhp_lab.learn.kernel``): equal to the two training paths it replaced
(golden files), to an independent reference built from model.py and fields.py, to itself for
every thread count, chunking and batch; divergence, stop and inactive seeds; the compiled
closed loop against the step-by-step one and its in-loop metrics against the array-based ones."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import pytest

import pdhp_lab.learn.learner as learner_mod
from pdhp_lab.evaluate import rollout_metrics, simulate
from pdhp_lab.learn import Learner, Variant
from pdhp_lab.scenario_io import resolve_scenario

from reference import SCENE_START, Reference, pass_csf
from scenarios import small

QUIET = pytest.mark.filterwarnings("error::RuntimeWarning")
GOLDEN = json.loads((Path(__file__).parent / "data" / "golden_learner.json").read_text())
# 1e-9 relative, as the issue asks. Quantities that are zero in exact arithmetic (a y-position of
# the straight path, a final error of a few micrometres) get an absolute floor: 1e-12 for weights
# and costs, 1e-9 m for positions and metrics in metres (the two old paths themselves differed by
# up to 2e-8 relative on such near-zero positions: "old_paths_max_rel_diff" in the golden file).
RTOL, ATOL_W, ATOL_M = 1e-9, 1e-12, 1e-9


# Variant fields added after the golden results were recorded take the values that reproduce the
# old paths, which had neither: phase 1 from the scene's start (D12), one sub-actor rate at every
# speed (D13). Weights files that predate them load the same way (weights.LATER_FIELDS).
from pdhp_lab.weights import LATER_FIELDS  # noqa: E402


def _variant(fields: dict) -> Variant:
    vf = {**LATER_FIELDS, **{k: v for k, v in fields.items() if k != "actor_update"}}
    assert fields.get("actor_update", "online") == "online"
    if vf.get("u_max") is not None:
        vf["u_max"] = tuple(vf["u_max"])
    return Variant(**vf)


def _scenario(case: dict):
    # the golden results were recorded with the detection sector of the time, 90 deg (75 since D16)
    sc = resolve_scenario(case["preset"]).with_params(detect_half_angle_deg=90.0)
    if case.get("v_r"):
        sc = replace(sc, v_r=case["v_r"])
    if case["passes"]:
        sc = sc.with_params(max_iter_phase1=case["passes"], max_iter_phase2=case["passes"])
    return sc


def train(sc, method="pdhp", variant=Variant(), seeds=(1,), keep=None):
    L = Learner(sc, method, seeds=seeds, variant=variant, keep=keep)
    passes = [(ph, it, pr) for ph in L.phases() for it, pr in L.iterate(ph)]
    return L, passes


def test_golden_file_covers_the_cases_the_issue_names():
    names = [c["name"] for c in GOLDEN["cases"]]
    assert len(names) == 18 and len(set(names)) == 18
    assert "three-obstacles@1.6-seeds-0-1-2" in names and "literal-model-diverges" in names
    assert sum(c["method"] == "cs-rl" for c in GOLDEN["cases"]) == 5


@pytest.mark.parametrize("case", GOLDEN["cases"], ids=[c["name"] for c in GOLDEN["cases"]])
def test_kernel_equals_the_golden_results_of_the_old_paths(case):
    sc = _scenario(case)
    L, passes = train(sc, case["method"], _variant(case["variant_fields"]), case["seeds"])
    g = case["result"]
    assert L.diverged.tolist() == g["diverged"]
    assert [None if d is None else list(d) for d in L.diverged_at] == g["diverged_at"]
    assert L.iters[1].tolist() == g["iters"]["1"] and L.iters[2].tolist() == g["iters"]["2"]
    assert [(ph, it) for ph, it, _ in passes] == [(p["phase"], p["iteration"]) for p in g["passes"]]
    for key in ("J_r1", "J_r2", "eta_hist", "clear_hist"):
        got, want = getattr(L, key), g[key]
        assert [len(a) for a in got] == [len(a) for a in want], key
        for a, b in zip(got, want):
            np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=RTOL, atol=ATOL_W, err_msg=key)
    for (_, _, pr), gp in zip(passes, g["passes"]):
        assert pr.diverged.tolist() == gp["diverged"]
        live = ~np.asarray(gp["diverged"])
        np.testing.assert_allclose(pr.J[live], np.asarray(gp["J"])[live], rtol=RTOL)
        clear = np.array([np.inf if c is None else c for c in gp["clearance"]])
        np.testing.assert_allclose(pr.clearance[live], clear[live], rtol=RTOL, atol=ATOL_M)
    if any(g["diverged"]):
        return
    for key in ("W_a", "W_c", "eta", "rho"):
        np.testing.assert_allclose(getattr(L, key), np.asarray(g["weights"][key]).reshape(getattr(L, key).shape),
                                   rtol=RTOL, atol=ATOL_W, err_msg=key)
    res = L.result()
    np.testing.assert_allclose(res.rollout.p[::50], g["rollout_p_every_50"], rtol=RTOL, atol=ATOL_M)
    np.testing.assert_allclose(res.rollout.u[::50], g["rollout_u_every_50"], rtol=RTOL, atol=ATOL_M)
    for m, gm in zip(res.metrics, g["metrics"]):
        for k in ("success", "collided", "diverged", "passed_all_obstacles", "phase1_iterations", "phase2_iterations"):
            assert m[k] == gm[k], k
        for k in ("min_clearance_m", "path_length_m", "J_e", "final_tracking_error_m"):
            if gm[k] is None:
                assert m[k] is None
            else:
                np.testing.assert_allclose(m[k], gm[k], rtol=RTOL, atol=ATOL_M, err_msg=k)


# -- the independent reference --------------------------------------------------------------
REFERENCE_CASES = [     # (method, Variant fields, seed, Params): every case trains without divergence
    ("pdhp", {}, 4, {}),
    ("cs-rl", {}, 4, {}),
    ("pdhp", dict(switch_off="latch", u_max_mode="field", critic_field="tight"), 4, {}),
    # the literal steps (D6, D8) are unstable (docs/algorithm.md): seed 6 is one that survives here,
    # from the scene's own start (0.5 m off the path; from D12's and D14's start its phase 1
    # diverges). Of seeds 0-7 only 4 and 6 survive, and 4 amplifies round-off to 4e-9 by the end
    # (before D16, with the 90 deg sector, seed 3 survived). With D17's prior (6) and give-way no
    # seed of 0-11 survives, so the case keeps the prior 8, no give-way, the 2 m critic margin and the
    # plain tanh features of D16 (with D19's it diverges too), and the constant phase-2 rates of the
    # literal reading (D21's gain of 1.5 makes the literal steps diverge here)
    ("pdhp", dict(normalized_phase2=False, actor_nlms=False, phase1_nlms=False, u_max=None, eta_prior=8.0,
                  ubar_fade=0.0, critic_margin=2.0, feature_scale=(1.0, 1.0, 1.0, 1.0, 1.0), phase2_gain=1.0,
                  phase2_decay=1.0, **SCENE_START), 6, {}),
    # D21's decay within the two passes of this scene: gain 1.5, decaying from the second pass
    ("pdhp", dict(phase2_decay_from=1, phase2_decay=0.5), 4, {}),
    ("pdhp", dict(full_target=True, side="none", feedforward_ur=False), 4, {}),
    # CS-RL with the expanded field (kappa_bar = 600) diverges at mu = 1 in this small scene; with
    # the literal phase-1 step it diverges from D14's start too
    ("cs-rl", dict(cs_features="error", cs_field="expanded", cs_side=False, phase1_nlms=False, cs_mu_ratio=False,
                   **SCENE_START), 4, {"mu": 0.01}),
    ("pdhp", dict(switch_off="none", critic_field="tight", activation="linear", u_max=None), 4, {}),
    ("pdhp", dict(side_fade=1.5), 4, {}),
    # path following gives way near obstacles (D17): the default is a_omega at 0.35; both inputs, off
    ("pdhp", dict(ubar_fade=0.7, ubar_fade_inputs="both"), 4, {}),
    ("pdhp", dict(ubar_fade=0.0), 4, {}),
    # scaled features h_i = s_i tanh(e_i / s_i) (Variant.feature_scale), and with the (du/de)^T
    # terms of the full target, which take dh/de
    ("pdhp", dict(feature_scale=(3.0, 1.0, 1.0, 3.0, 1.0)), 4, {}),
    ("pdhp", dict(full_target=True, feature_scale=(2.0, 1.0, 1.5, 2.0, 1.25)), 4, {}),
    ("cs-rl", dict(feature_scale=(3.0, 1.0, 1.0, 3.0, 1.0)), 4, {}),
    ("pdhp", {}, 4, {"v_r": 1.6}),                       # the sub-actor rate per metre (D13), the hold per speed (D22)
    ("pdhp", dict(hold_speed=False), 4, {"v_r": 1.6}),
    # phase 1 with its own discount (Variant.phase1_gamma); phase 2 keeps Params.gamma
    ("pdhp", dict(phase1_gamma=0.99), 4, {}),
    ("cs-rl", dict(phase1_gamma=0.9), 4, {}),
    ("cs-rl", dict(cs_features="error", cs_field="expanded", cs_side=False, cs_mu_ratio=False, phase1_gamma=0.9,
                   **SCENE_START), 4, {"mu": 0.01}),
    # the field term held on near an obstacle while the sector (D16) or the gate (D20) says off;
    # 1.5 / 1 m, so that the holds engage in this small scene (at 0.35 / 0.2 m the robot never
    # comes that close); the gate's hold alone; D16's one hold for both
    ("pdhp", dict(hold_margin=1.5, gate_hold=1.0), 4, {"detect_half_angle_deg": 45.0}),
    ("pdhp", dict(hold_margin=1.5, gate_hold=1.0, switch_off="latch"), 4, {}),
    ("pdhp", dict(hold_margin=None, gate_hold=1.0), 4, {}),
    ("pdhp", dict(hold_margin=1.5, gate_hold=None), 4, {}),
    # the collision cone (D22): off (the sector alone, D16-D21); wide and without the hold, so that
    # it alone switches the field term in this small scene
    ("pdhp", dict(cone_margin=None), 4, {}),
    ("pdhp", dict(cone_margin=1.0, hold_margin=None), 4, {}),
    ("cs-rl", dict(cone_margin=1.0, hold_margin=None), 4, {}),
    # CS-RL with obstacle features learns everything at once from random weights: at the paper's
    # rates its first pass in this small scene is unstable (1e-16 differences grow to 1e-6 within
    # 200 steps), so the comparison runs at lower rates
    # (and with the scenario's mu: at mu = 1000, D15, they diverge)
    ("cs-rl", dict(cs_features="field", cs_warm=False, cs_mu_ratio=False), 4, {"alpha_a": 0.02, "alpha_c": 0.05}),
    ("cs-rl", dict(cs_features="field", cs_warm=False, cs_mu_ratio=False, cs_eta_prior=0.0, switch_off="latch",
                   phase1_nlms=False, u_max=None), 4, {"alpha_a": 0.01, "alpha_c": 0.02}),
    # warm-started (the default, D15) with the scenario's mu and P-DHP's sub-actor rate scale
    ("cs-rl", dict(cs_mu_ratio=False, cs_rate_scale=None), 4, {}),
]


@pytest.mark.parametrize("method, vkw, seed, params", REFERENCE_CASES,
                         ids=[m + "-" + ("-".join(f"{k}={v}" for k, v in {**kw, **pa}.items()) or "default")
                              for m, kw, _, pa in REFERENCE_CASES])
def test_kernel_equals_an_independent_reference_built_from_model_and_fields(method, vkw, seed, params):
    """Two passes of each phase on a 12 m path with two obstacles."""
    from pdhp_lab.config import Obstacle

    params = dict(params)
    sc = replace(small(iters=2), obstacles=(Obstacle(x=5.0, y=0.3, radius=0.5), Obstacle(x=9.0, y=-0.4, radius=0.4)),
                 v_r=params.pop("v_r", 1.0))
    sc = sc.with_params(**params)
    V = Variant(**vkw)
    L = Learner(sc, method, seeds=[seed], variant=V)
    R = Reference(sc, method, V, seed)
    csf = method == "cs-rl" and V.cs_features == "field"
    warm = csf and V.cs_warm                 # P-DHP's phase 1, then the shaped pass (D15)
    n_pass = 0
    for ph in L.phases():
        for _, pr in L.iterate(ph):
            if ph == 1:
                J, q = pass_csf(R) if csf and not warm else R.pass1()
            else:
                J, q = pass_csf(R) if warm else R.pass2()
            assert np.isfinite(J) and not pr.diverged[0]
            np.testing.assert_allclose(pr.J[0], J, rtol=1e-9)
            np.testing.assert_allclose(pr.q[:, 0], q, rtol=1e-9, atol=1e-9)
            n_pass += 1
    assert n_pass == (2 if method == "cs-rl" and not warm else 4)
    for key in ("W_a", "W_c", "eta", "rho"):
        # an entry that is a small difference of large terms carries their round-off: the absolute
        # tolerance is 1e-12 of the array's largest entry (CS-RL's rho with the scaled features
        # has entries of 355 and of 0.02, which differ by 1.5e-10 between two orders of summation)
        atol = 1e-12 * max(1.0, float(np.abs(R.W[key]).max()))
        np.testing.assert_allclose(getattr(L, key)[0], R.W[key], rtol=1e-9, atol=atol, err_msg=key)
    if method == "pdhp" or csf:
        assert np.abs(L.eta[0] - L.eta_init[0]).max() > 1e-6, "the field weights must have learned something"


def test_the_reference_can_tell_a_wrong_kernel(monkeypatch):
    """The comparison above is not vacuous: a kernel with the sub-critic's learning rate halved
    (a plausible transcription slip) is caught by it."""
    from pdhp_lab.learn import setup

    real = setup.consts

    def slipped(*a, **k):
        c = real(*a, **k)
        return c._replace(cc2=0.5 * c.cc2)

    sc = small(iters=2)
    R = Reference(sc, "pdhp", Variant(), 4)
    monkeypatch.setattr(learner_mod, "consts", slipped)
    L = Learner(sc, "pdhp", seeds=[4])
    for ph in L.phases():
        for _ in L.iterate(ph):
            (R.pass1 if ph == 1 else R.pass2)()
    assert np.abs(L.rho[0] - R.W["rho"]).max() > 1e-6


# -- determinism ------------------------------------------------------------------------------
def _fingerprint(L, passes):
    return ([pr.J.tobytes() for _, _, pr in passes] + [pr.q.tobytes() for _, _, pr in passes]
            + [getattr(L, k).tobytes() for k in ("W_a", "W_c", "eta", "rho")])


METHODS = [("pdhp", Variant()), ("cs-rl", Variant()), ("cs-rl", Variant(cs_features="error")),
           ("cs-rl", Variant(cs_warm=False))]
METHOD_IDS = ["pdhp", "cs-rl", "cs-rl-error", "cs-rl-cold"]


@pytest.mark.parametrize("method, variant", METHODS, ids=METHOD_IDS)
def test_one_thread_and_two_threads_give_identical_bits(method, variant):
    if numba.config.NUMBA_NUM_THREADS < 2:       # (CI has two cores; a skip says so, a pass would not)
        pytest.skip("numba has one thread here (one core, or NUMBA_NUM_THREADS=1): nothing to compare")
    sc = resolve_scenario("three-obstacles").with_params(max_iter_phase1=3, max_iter_phase2=3)
    prints = []
    before = numba.get_num_threads()
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            prints.append(_fingerprint(*train(sc, method, variant, seeds=range(6))))
    finally:
        numba.set_num_threads(before)
    assert prints[0] == prints[1]


def test_seed_k_of_a_batch_equals_seed_k_alone_bit_for_bit():
    batch, pb = train(small(), seeds=[0, 1, 2])
    alone, pa = train(small(), seeds=[1])
    assert batch.weights(1) == alone.weights(0)
    assert batch.J_r1[1] == alone.J_r1[0] and batch.J_r2[1] == alone.J_r2[0]
    assert batch.eta_hist[1] == alone.eta_hist[0]
    for (_, _, rb), (_, _, ra) in zip(pb, pa):
        assert np.array_equal(rb.q[:, 1], ra.q[:, 0])


@pytest.mark.parametrize("method, variant", METHODS, ids=METHOD_IDS)
def test_a_pass_split_into_chunks_gives_the_same_bits(method, variant, monkeypatch):
    """Everything a pass carries from step to step lives in the state row: 7-step chunks (with
    several obstacles, the gate state and the sub-critics' lam_o crossing the boundaries) equal
    one call per pass."""
    sc = resolve_scenario("three-obstacles").with_params(max_iter_phase1=2, max_iter_phase2=2)
    whole = _fingerprint(*train(sc, method, variant, seeds=[0, 3]))
    monkeypatch.setattr(learner_mod, "CHUNK_SEED_STEPS", 14)
    calls = []
    L = Learner(sc, method, seeds=[0, 3], variant=variant)
    passes = [(ph, it, pr) for ph in L.phases() for it, pr in L.iterate(ph, lambda: calls.append(1))]
    assert len(calls) == len(passes) * -(-L.K // 7)     # before each pass and between its chunks
    assert _fingerprint(L, passes) == whole


# -- divergence, stop, inactive seeds ---------------------------------------------------------
@QUIET
def test_divergence_is_flagged_per_seed_frozen_and_the_others_go_on():
    sc = small(obstacle=False, iters=4).with_params(alpha_c=10.0, alpha_a=10.0, init_scale=5.0)
    L, passes = train(sc, seeds=range(3))
    assert L.diverged.all() and L.diverged_at == [(1, 1)] * 3
    for W in (L.W_a, L.W_c):
        assert np.all(np.isfinite(W))
    assert len(passes) == 1 and np.isnan(passes[0][2].J).all()
    m = L.result().metrics
    assert all(x["diverged"] and not x["success"] and x["diverged_at"] == {"phase": 1, "iteration": 1} for x in m)


@QUIET
@pytest.mark.parametrize("phase", [1, 2])
def test_an_infinite_state_ends_the_pass_as_divergence(phase):
    """e_theta(0) = inf: the seed's pass stops at once (its J is nan, the rest of its trajectory
    nan, its clearance -inf), it is marked diverged, its weights stay finite and nothing raises.
    (e(0) is shared by the seeds; one seed diverging among healthy ones is the next test.)"""
    L = Learner(small(iters=2), seeds=[1, 2])
    if phase == 2:
        for _ in L.iterate(1):
            pass
        assert not L.diverged.any()
    L.e0 = L.e0.copy()                         # the start of phase 2 ...
    L.e0[2] = np.inf
    L.e0_phase1 = L.e0.copy()                  # ... and of phase 1
    prs = [pr for _, pr in L.iterate(phase)]
    assert prs[0].diverged.tolist() == [True, True]       # both start from the same e(0)
    assert np.isnan(prs[0].J).all() and np.isnan(prs[0].q[1:]).all() and (prs[0].clearance == -np.inf).all()
    for W in (L.W_a, L.W_c, L.eta, L.rho):
        assert np.all(np.isfinite(W))
    assert L.diverged_at == [(phase, 1), (phase, 1)]


@QUIET
def test_one_seed_diverging_leaves_the_others_bit_equal_to_training_alone():
    """Seed 2's critic starts 10^4 times too large: it alone diverges in phase 1's first pass, is
    frozen with finite weights, and seed 1 trains exactly as it does on its own."""
    sc = small(iters=3)
    L = Learner(sc, seeds=[1, 2])
    w = L.weights(1)
    L.set_weights(1, {"W_c": (np.asarray(w["W_c"]) * 1e4).tolist()})
    passes = [(ph, it, pr) for ph in L.phases() for it, pr in L.iterate(ph)]
    assert L.diverged.tolist() == [False, True] and L.diverged_at == [None, (1, 1)]
    ref, _ = train(sc, seeds=[1])
    for a, b in ((L.W_a, ref.W_a), (L.W_c, ref.W_c), (L.eta, ref.eta), (L.rho, ref.rho)):
        assert np.array_equal(a[0], b[0])
        assert np.all(np.isfinite(a[1]))
    assert L.J_r1[0] == ref.J_r1[0] and L.J_r2[0] == ref.J_r2[0] and len(ref.J_r2[0]) > 0
    assert L.J_r1[1] == [] and passes[0][2].diverged.tolist() == [False, True]
    m = L.result().metrics
    assert (m[0]["diverged"], m[1]["diverged"], m[1]["success"]) == (False, True, False)


class _Stop(Exception):
    pass


@pytest.mark.parametrize("phase", [1, 2])
def test_a_stop_between_chunks_keeps_the_weights_learned_so_far(phase, monkeypatch):
    sc = resolve_scenario("single-obstacle").with_params(max_iter_phase1=3, max_iter_phase2=3)
    L = Learner(sc, seeds=[1])
    if phase == 2:
        for _ in L.iterate(1):
            pass
    monkeypatch.setattr(learner_mod, "CHUNK_SEED_STEPS", 600)     # the obstacle's field starts near k = 400
    arrays = (L.W_a, L.W_c, L.eta, L.rho)
    before = [a.copy() for a in arrays]
    calls = []

    def poll():
        calls.append(1)
        if len(calls) == 2:          # before the pass, then after its first 600 steps
            raise _Stop

    with pytest.raises(_Stop):
        for _ in L.iterate(phase, poll):
            pass
    assert all(a is b for a, b in zip(arrays, (L.W_a, L.W_c, L.eta, L.rho))), "weights updated in place"
    moved = [not np.array_equal(a, b) for a, b in zip(before, arrays)]
    assert moved == ([True, True, False, False] if phase == 1 else [False, False, True, True])
    assert L.iters[phase][0] == 0          # the interrupted pass is not recorded


@pytest.mark.parametrize("phase", [1, 2])
def test_an_inactive_seed_is_rolled_out_but_does_not_learn(phase):
    L = Learner(resolve_scenario("single-obstacle"), seeds=[1])
    for _ in L.iterate(1):
        break
    before = [a.copy() for a in (L.W_a, L.W_c, L.eta, L.rho)]
    pr = L._pass(phase, np.array([False]))
    for a, b in zip(before, (L.W_a, L.W_c, L.eta, L.rho)):
        assert np.array_equal(a, b)
    assert np.isfinite(pr.J[0]) and np.isfinite(pr.q).all()


def test_keep_bounds_the_stored_trajectories_not_the_metrics():
    sc = small(iters=2)
    L, passes = train(sc, seeds=range(5), keep=2)
    full, fpasses = train(sc, seeds=range(5))
    assert all(pr.q.shape == (sc.steps + 1, 2, 2) for _, _, pr in passes)
    assert passes[-1][2].q_nominal.shape == (sc.steps + 1, 2, 2)
    for (_, _, a), (_, _, b) in zip(passes, fpasses):
        assert np.array_equal(a.q, b.q[:, :2]) and np.array_equal(a.J, b.J)
    res, fres = L.result(), full.result()
    assert res.rollout.p.shape == (sc.steps + 1, 2, 5) and len(res.metrics) == 5
    assert [m["J_e"] for m in res.metrics] == [m["J_e"] for m in fres.metrics]


# -- the compiled closed loop ---------------------------------------------------------------
@pytest.mark.parametrize("method, preset", [("pdhp", "three-obstacles"), ("cs-rl", "single-obstacle"),
                                            ("pdhp", "no-obstacle")])
def test_compiled_rollout_equals_the_step_by_step_loop_and_its_metrics(method, preset):
    """policy.rollout (one compiled call) against evaluate.simulate calling the same policy step
    by step from Python (the MPC's loop); the in-loop metrics against the array-based ones."""
    sc = resolve_scenario(preset).with_params(max_iter_phase1=4, max_iter_phase2=4)
    L, _ = train(sc, method, seeds=range(3))
    pol = L.policy()
    fast = simulate(sc, pol, n=3)
    slow = simulate(sc, pol, n=3, compiled=False)
    assert fast.stats is not None and slow.stats is None
    np.testing.assert_allclose(fast.p, slow.p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fast.u, slow.u, rtol=1e-12, atol=1e-12)
    assert np.array_equal(fast.diverged, slow.diverged)
    for a, b, c in zip(rollout_metrics(sc, fast), rollout_metrics(sc, slow),
                       rollout_metrics(sc, replace(fast, stats=None, q_end=None))):
        for key in a:
            if key == "step_time_us_median":
                continue
            if isinstance(a[key], float):
                np.testing.assert_allclose(a[key], b[key], rtol=1e-9, err_msg=key)
                np.testing.assert_allclose(a[key], c[key], rtol=1e-12, err_msg=key)
            else:
                assert a[key] == b[key] == c[key], key


def test_a_diverging_rollout_is_frozen_and_flagged_in_both_loops():
    """Weights that blow the robot away: |e| >= 1e3 freezes it (p(k+1) = p(k)) in the compiled loop
    exactly as in evaluate.simulate."""
    sc = small(obstacle=False)
    from pdhp_lab.learn import PDHPPolicy

    pol = PDHPPolicy(sc, np.full((5, 2), 1e4))
    fast, slow = simulate(sc, pol, n=1), simulate(sc, pol, n=1, compiled=False)
    assert fast.diverged[0] and slow.diverged[0]
    np.testing.assert_allclose(fast.p, slow.p, rtol=1e-12)
    assert np.all(np.isfinite(fast.p)) and np.array_equal(fast.p[-1], fast.p[-2])


# -- the same code as plain Python ------------------------------------------------------------
def test_the_kernel_runs_as_plain_python_with_numba_disabled():
    """NUMBA_DISABLE_JIT=1: the very same kernel functions run as Python (what coverage and
    tracebacks see); one pass of each phase and a rollout equal the compiled results."""
    code = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
from scenarios import small
from pdhp_lab.learn import Learner, kernel
assert not hasattr(kernel.pass1, "py_func"), "numba is not disabled"
L = Learner(small(iters=1), seeds=[2])
out = [pr.J.tolist() for ph in L.phases() for _, pr in L.iterate(ph)]
print(json.dumps({"J": out, "W": [L.W_a.tolist(), L.eta.tolist()], "q": L.result().rollout.p[-1].tolist()}))
"""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    py = json.loads(r.stdout)
    L = Learner(small(iters=1), seeds=[2])
    J = [pr.J.tolist() for ph in L.phases() for _, pr in L.iterate(ph)]
    np.testing.assert_allclose(py["J"], J, rtol=1e-12)
    np.testing.assert_allclose(py["W"][0], L.W_a, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(py["W"][1], L.eta, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(py["q"], L.result().rollout.p[-1], rtol=1e-12)


@pytest.mark.parametrize("user_set", [False, True], ids=["default", "user-set"])
def test_an_unwritable_package_folder_caches_the_kernels_per_user(tmp_path, user_set):
    """A site-packages install of another user (or the Docker image's user): the kernels cache to
    $XDG_CACHE_HOME/pdhp-lab/numba; a NUMBA_CACHE_DIR the user set is left alone. (As root every
    folder is writable, so the check of the package folder is what is replaced here.)"""
    code = r"""
import os, sys
real = os.access
os.access = lambda p, m: False if "pdhp_lab" in str(p) else real(p, m)
import pdhp_lab.learn, numba
print(os.environ["NUMBA_CACHE_DIR"], numba.config.CACHE_DIR)
"""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    if user_set:
        env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    want = str(tmp_path / "mine") if user_set else str(tmp_path / "cache" / "pdhp-lab" / "numba")
    assert r.stdout.split() == [want, want]


def test_phase1_excite_trains_phase1_from_a_raised_lateral_error_only():
    """Variant.phase1_excite: phase 1 starts its passes |e_y| >= the excitation off the path (a
    robot that starts on it gives phase 1 nothing to learn from); phase 2 and the deployed
    rollout start where the scene says."""
    from pdhp_lab.config import Robot

    sc = replace(small(iters=2), robot=Robot(radius=0.5, x=0.0, y=0.0))      # on the path
    lateral = Variant(phase1_excite=1.2, phase1_excite_x=None, phase1_e_v=None)
    L, passes = train(sc, variant=lateral, seeds=[0])
    assert L.e0[1] == 0.0 and L.e0_phase1[1] == 1.2
    assert np.array_equal(np.delete(L.e0_phase1, 1), np.delete(L.e0, 1))
    q1 = [pr.q[0, 0] for ph, _, pr in passes if ph == 1]
    q2 = [pr.q[0, 0] for ph, _, pr in passes if ph == 2]
    assert q1 and q2
    assert all(np.allclose(q, [0.0, -1.2]) for q in q1)             # 1.2 m right of the path
    assert all(np.allclose(q, [0.0, 0.0]) for q in q2)
    assert np.allclose(L.result().rollout.p[0, 0, :2], [0.0, 0.0])
    # a start already further off than the excitation is left alone
    L2 = Learner(replace(sc, robot=Robot(radius=0.5, x=0.0, y=-1.5)), "pdhp", seeds=[0], variant=lateral)
    assert np.array_equal(L2.e0_phase1, L2.e0)
    with pytest.raises(ValueError, match="phase1_excite"):
        Variant(phase1_excite=0.0)


def test_phase1_also_starts_behind_and_faster_than_the_leader():
    """D14: phase 1 starts e_x >= phase1_excite_x behind the leader (also from ahead of it) and with
    e_v = phase1_e_v (the robot faster than the leader, not at rest); phase 2 and the deployed
    rollout start where the scene says. The default is 1 m behind, 1.5 m off, 0.5 m/s faster."""
    from pdhp_lab.config import Robot

    sc = replace(small(iters=2), robot=Robot(radius=0.5, x=0.0, y=-1.0))      # 1 m right, at rest
    V = Variant(phase1_excite=1.2, phase1_excite_x=0.8, phase1_e_v=-0.5)
    L, passes = train(sc, variant=V, seeds=[0])
    v_r = float(sc.v_r)
    assert np.allclose(L.e0[[0, 1, 3]], [0.0, 1.0, v_r])
    assert np.allclose(L.e0_phase1, [0.8, 1.2, L.e0[2], -0.5, L.e0[4]])
    q1 = [pr.q[0, 0] for ph, _, pr in passes if ph == 1]
    q2 = [pr.q[0, 0] for ph, _, pr in passes if ph == 2]
    assert q1 and q2
    assert all(np.allclose(q, [-0.8, -1.2]) for q in q1)            # 0.8 m behind, 1.2 m right
    assert all(np.allclose(q, [0.0, -1.0]) for q in q2)
    # phase 1's first step: the robot moves at v_r + 0.5 (e_v = -0.5), not from rest
    K1 = Learner(sc, "pdhp", seeds=[0], variant=V)
    q = next(K1.iterate(1))[1].q[:, 0]
    assert np.linalg.norm(q[1] - q[0]) == pytest.approx((v_r + 0.5) * sc.dh, rel=1e-6)
    # a robot ahead of the leader trains phase 1 from behind it (ahead and faster, it would run
    # away from the leader); one further behind than the excitation keeps its e_x
    ahead = Learner(replace(sc, robot=Robot(radius=0.5, x=0.3, y=-1.0)), "pdhp", seeds=[0], variant=V)
    assert ahead.e0[0] == pytest.approx(-0.3) and ahead.e0_phase1[0] == 0.8
    behind = Learner(replace(sc, robot=Robot(radius=0.5, x=-1.5, y=-1.0)), "pdhp", seeds=[0], variant=V)
    assert behind.e0_phase1[0] == pytest.approx(1.5) == behind.e0[0]
    d = Variant()
    assert (d.phase1_excite, d.phase1_excite_x, d.phase1_e_v) == (1.5, 1.0, -0.5)
    lit = Variant.literal()
    assert (lit.phase1_excite, lit.phase1_excite_x, lit.phase1_e_v) == (None, None, None)
    # phase1_e_theta (0 by default, D16) sets the heading error of phase 1's start alone
    tilted = replace(sc, robot=Robot(radius=0.5, x=0.0, y=-1.0, theta=0.3))
    L3 = Learner(tilted, "pdhp", seeds=[0], variant=V)
    assert L3.e0[2] == pytest.approx(-0.3) and L3.e0_phase1[2] == 0.0
    assert np.allclose(np.delete(L3.e0_phase1, 2), [0.8, 1.2, -0.5, L3.e0[4]])
    keep = Learner(tilted, "pdhp", seeds=[0], variant=replace(V, phase1_e_theta=None))
    assert keep.e0_phase1[2] == pytest.approx(-0.3)
    assert Variant().phase1_e_theta == 0.0 and Variant.literal().phase1_e_theta is None
    with pytest.raises(ValueError, match="phase1_excite_x"):
        Variant(phase1_excite_x=-1.0)
    with pytest.raises(ValueError, match="phase1_e_v"):
        Variant(phase1_e_v=float("nan"))


def test_the_gate_hold_reaches_the_kernel_and_is_checked():
    """D20: the switch-off of Algorithm 1 is overridden within r + r_o + gate_hold (0.15 m since
    D22), the sector and the cone within r + r_o + hold_margin (0.8 m); gate_hold None is D16's one
    hold for both, and the literal reading has neither."""
    from pdhp_lab.learn.setup import consts
    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario("single-obstacle")
    c = consts(sc, Variant(), "pdhp")
    assert (c.hold, c.hold_g) == (0.8, 0.15)
    c = consts(sc, Variant(gate_hold=None), "pdhp")
    assert (c.hold, c.hold_g) == (0.8, 0.8)
    c = consts(sc, Variant(hold_margin=None), "pdhp")
    assert (c.hold, c.hold_g) == (-1.0, 0.15)
    # D22: the sector's hold grows with the leader's speed above 1 m/s, the gate's does not
    for v_r, want in ((0.5, 0.8), (1.0, 0.8), (1.6, 0.8 * 1.6), (2.0, 1.6)):
        c = consts(replace(sc, v_r=v_r), Variant(), "pdhp")
        assert (c.hold, c.hold_g) == (pytest.approx(want, rel=1e-12), 0.15)
        assert consts(replace(sc, v_r=v_r), Variant(hold_speed=False), "pdhp").hold == 0.8
    assert consts(replace(sc, v_r=2.0), Variant(gate_hold=None), "pdhp").hold_g == 0.8
    lit = Variant.literal()
    assert (lit.hold_margin, lit.gate_hold, lit.hold_speed) == (None, None, False)
    c = consts(sc, lit, "pdhp")
    assert (c.hold, c.hold_g) == (-1.0, -1.0)
    with pytest.raises(ValueError, match="gate_hold"):
        Variant(gate_hold=-0.1)
    with pytest.raises(ValueError, match="gate_hold"):
        Variant(gate_hold="0.2")


def test_the_collision_cone_gates_the_field_term():
    """D22: phi_o acts while the robot's heading ray meets the circle r + r_o + cone_margin round
    the obstacle, not once the robot heads past it (the sector alone would keep it on), and within
    r + r_o + hold_margin whatever the heading. The kernel's test is fields.heading_meets; the
    cone reaches the training; the literal reading and cone_margin None have none."""
    from pdhp_lab.fields import heading_meets
    from pdhp_lab.learn import kernel as K
    from pdhp_lab.learn.setup import consts, obstacle_table
    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario("single-obstacle")
    V = Variant()
    c, obs = consts(sc, V, "pdhp"), obstacle_table(sc, V)
    assert c.cone == 0.3 and consts(sc, Variant(cone_margin=None), "pdhp").cone < 0
    assert Variant.literal().cone_margin is None
    rs = sc.robot.radius + sc.obstacles[0].radius
    R = rs + 0.3

    def phi(fx, fy, cc=c):
        _, px, py = K.policy_feature(fx, fy, math.hypot(fx, fy), obs, 0, cc)
        return px, py

    # the obstacle 3 m ahead (f = R(theta)^T (q - q_o): f_x < 0), its centre R -+ 0.05 m off the heading
    assert phi(-3.0, R - 0.05) != (0.0, 0.0) and phi(-3.0, -(R - 0.05)) != (0.0, 0.0)
    assert phi(-3.0, R + 0.05) == (0.0, 0.0) and phi(-3.0, -(R + 0.05)) == (0.0, 0.0)
    assert phi(-3.0, R + 0.05, c._replace(cone=-1.0)) != (0.0, 0.0)        # the sector alone: on
    # abeam, within the hold: on whatever the heading; just outside it: off
    assert phi(0.0, rs + 0.75) != (0.0, 0.0) and phi(0.0, rs + 0.85) == (0.0, 0.0)
    # the kernel's cone is fields.heading_meets, in the robot frame
    rng = np.random.default_rng(3)
    for _ in range(300):
        q, qo, th, rad = rng.uniform(-4, 4, 2), rng.uniform(-4, 4, 2), rng.uniform(-4, 4), rng.uniform(0.2, 3)
        ct, st = math.cos(th), math.sin(th)
        dx, dy = q - qo
        fx, fy = ct * dx + st * dy, ct * dy - st * dx
        want = bool(heading_meets(np.array([q[0], q[1], th, 0.0, 0.0]), qo[None], rad)[0])
        assert K.heading_meets(fx, fy, math.hypot(fx, fy), rad) == want
    # it reaches the training: without it phase 2 learns other field weights on the small scene
    small_sc = small(iters=2)
    Ls = []
    for v in (V, Variant(cone_margin=None)):
        L = Learner(small_sc, "pdhp", seeds=[0], variant=v)
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        Ls.append(L)
    assert np.abs(Ls[0].eta - Ls[1].eta).max() > 1e-6
    for bad in (-0.1, "0.3", float("nan")):
        with pytest.raises(ValueError, match="cone_margin"):
            Variant(cone_margin=bad)


def test_the_phase2_schedule_scales_both_rates_of_each_pass():
    """D21: pass i of P-DHP's phase 2 learns at phase2_gain (i <= phase2_decay_from) or
    phase2_gain * phase2_decay^(i - decay_from) times the base rates of (30) and (34). A gain of 2
    equals doubled rates (actor_rate_scale, beta_c), and a decayed pass equals a pass at the
    reduced rates, bit for bit."""
    from pdhp_lab.learn.setup import pack

    V = Variant()
    assert [V.phase2_rate(i) for i in (1, 18, 19, 20)] == [1.5, 1.5, 1.5 * 0.55, 1.5 * 0.55 ** 2]
    lit = Variant.literal()
    assert {lit.phase2_rate(i) for i in range(1, 31)} == {1.0}
    sc = small(iters=2)
    const = dict(phase2_gain=1.0, phase2_decay=1.0)

    def phase2(L):
        for _ in L.iterate(1):
            pass
        return [pr.eta for _, pr in L.iterate(2)]

    doubled = phase2(Learner(sc, "pdhp", seeds=[0, 1], variant=replace(V, phase2_gain=2.0, phase2_decay=1.0)))
    by_rates = phase2(Learner(sc.with_params(beta_c=2 * sc.params.beta_c), "pdhp", seeds=[0, 1],
                              variant=replace(V, actor_rate_scale=2 * V.actor_rate_scale, **const)))
    plain = phase2(Learner(sc, "pdhp", seeds=[0, 1], variant=replace(V, **const)))
    assert len(doubled) == 2
    for a, b, c in zip(doubled, by_rates, plain):
        np.testing.assert_array_equal(a, b)
        assert np.abs(a - c).max() > 1e-6            # the gain reaches the kernel
    # decay from the second pass on: pass 2 at half the rates
    decayed = Learner(sc, "pdhp", seeds=[0, 1], variant=replace(V, phase2_gain=1.0, phase2_decay_from=1,
                                                                  phase2_decay=0.5))
    got = phase2(decayed)
    by_hand = Learner(sc, "pdhp", seeds=[0, 1], variant=replace(V, **const))
    for _ in by_hand.iterate(1):
        pass
    active = np.ones(2, dtype=bool)
    first = by_hand._pass(2, active).eta
    c = by_hand.c
    by_hand.cv = pack(c._replace(ca2=tuple(0.5 * x for x in c.ca2), cc2=0.5 * c.cc2))
    second = by_hand._pass(2, active).eta
    np.testing.assert_array_equal(got[0], first)
    np.testing.assert_array_equal(got[1], second)
    assert np.abs(got[1] - plain[1]).max() > 1e-6


def test_the_phase2_schedule_is_checked():
    for bad in (dict(phase2_gain=0.0), dict(phase2_decay=0.0), dict(phase2_decay=1.5),
                dict(phase2_decay_from=-1), dict(phase2_decay_from=2.5), dict(phase2_decay_from=True)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            Variant(**bad)
    # a patience of 2.9 passes ran as 2 (int() in the stopping rule), recorded as 2.9
    for bad in (0, 2.9, 1.5):
        with pytest.raises(ValueError, match=r"Variant\.stop_patience must be a whole number >= 1"):
            Variant(stop_patience=bad)
    assert Variant(stop_patience=3.0).stop_patience == 3.0
    assert Variant(stop_patience=np.int64(3), phase2_decay_from=np.int64(2)).stop_patience == 3   # numpy's too


def test_phase1_gamma_is_phase_1s_discount_alone():
    """Variant.phase1_gamma replaces Params.gamma in phase 1 only: at Params.gamma it is the default
    bit for bit; at 0.99 phase 1 equals a training whose Params.gamma is 0.99, and phase 2 does not
    (it keeps 0.95). Out-of-range values are refused, naming the field."""
    sc = small()
    done = {}
    for key, scn, V in (("default", sc, Variant()), ("same", sc, Variant(phase1_gamma=sc.params.gamma)),
                        ("g1", sc, Variant(phase1_gamma=0.99)), ("all", sc.with_params(gamma=0.99), Variant())):
        L = Learner(scn, "pdhp", seeds=[0], variant=V)
        for _ in L.iterate(1):
            pass
        W_a1 = L.W_a.copy()
        for _ in L.iterate(2):
            pass
        done[key] = (W_a1, L.eta.copy())
    np.testing.assert_array_equal(done["same"][0], done["default"][0])
    np.testing.assert_array_equal(done["same"][1], done["default"][1])
    np.testing.assert_array_equal(done["g1"][0], done["all"][0])
    assert np.abs(done["g1"][0] - done["default"][0]).max() > 1e-3
    assert np.abs(done["g1"][1] - done["all"][1]).max() > 1e-6
    for bad in (0.0, 1.5, -0.5, True):
        with pytest.raises(ValueError, match="phase1_gamma"):
            Variant(phase1_gamma=bad)
