"""The one-seed scalar training path (``pdhp_lab._scalar``, ``Learner(fast=...)``) against the
batched numpy path: same J_r histories, iteration counts, eta history, weights and divergence
flags to rounding; bit-for-bit determinism; divergence without exceptions; the support rule."""
from __future__ import annotations

import numpy as np
import pytest

from pdhp_lab import _scalar
from pdhp_lab.learner import SCALAR_MAX_SEEDS, POLL_STEPS, Learner, Variant
from pdhp_lab.scenario_io import resolve_scenario
from pdhp_lab.trainer import Trainer

from test_trainer_weights import small

# a diverging seed is reported in the results, not as numpy RuntimeWarnings on the console
QUIET = pytest.mark.filterwarnings("error::RuntimeWarning")


RTOL, ATOL = 1e-9, 1e-12     # measured: max relative difference 3e-11 over these cases
SEED = 1


def preset(name: str, passes: int = 3):
    return resolve_scenario(name).with_params(max_iter_phase1=passes, max_iter_phase2=passes)


def train(sc, method="pdhp", variant=Variant(), fast=None, seed=SEED):
    L = Learner(sc, method, seeds=[seed], variant=variant, fast=fast)
    passes = []
    for ph in L.phases():
        for it, pr in L.iterate(ph):
            passes.append((ph, it, pr))
    return L, passes


def assert_same_training(A, pa, B, pb):
    """A (scalar) and B (numpy) trained the same seed: equal to rounding."""
    assert A.scalar and not B.scalar
    np.testing.assert_array_equal(A.diverged, B.diverged)
    assert A.diverged_at == B.diverged_at
    for ph in (1, 2):
        np.testing.assert_array_equal(A.iters[ph], B.iters[ph])
    for a, b in ((A.J_r1, B.J_r1), (A.J_r2, B.J_r2), (A.eta_hist, B.eta_hist), (A.clear_hist, B.clear_hist)):
        assert len(a[0]) == len(b[0])
        np.testing.assert_allclose(a[0], b[0], rtol=RTOL, atol=ATOL)
    if not B.diverged[0]:
        for key in ("W_a", "W_c", "eta", "rho"):
            np.testing.assert_allclose(getattr(A, key), getattr(B, key), rtol=RTOL, atol=ATOL, err_msg=key)
    assert [(ph, it) for ph, it, _ in pa] == [(ph, it) for ph, it, _ in pb]
    for (_, _, ra), (_, _, rb) in zip(pa, pb):
        np.testing.assert_array_equal(ra.diverged, rb.diverged)
        if not rb.diverged[0]:
            np.testing.assert_allclose(ra.J, rb.J, rtol=RTOL)
            np.testing.assert_allclose(ra.q, rb.q, rtol=0, atol=1e-9)
            np.testing.assert_allclose(ra.clearance, rb.clearance, rtol=RTOL, atol=ATOL)


CASES = [
    ("single-obstacle", "pdhp", {}),
    ("three-obstacles", "pdhp", {}),
    ("s-curve", "pdhp", {}),
    ("circle", "pdhp", {}),
    ("no-obstacle", "pdhp", {}),
    ("single-obstacle", "cs-rl", {}),
    ("three-obstacles", "cs-rl", {}),
    ("circle", "cs-rl", {}),
    ("no-obstacle", "cs-rl", {}),
    ("three-obstacles", "pdhp", dict(switch_off="latch", u_max_mode="field", critic_field="tight")),
    ("three-obstacles", "pdhp", dict(switch_off="none", u_max=None, side_bias_deg=0.0)),
    ("three-obstacles", "pdhp", dict(normalized_phase2=False, actor_nlms=False, phase1_nlms=False,
                                     critic_margin=0.0)),
    ("single-obstacle", "pdhp", dict(feedforward_ur=False, side="none", u_max=(2.0, 3.0))),
    ("three-obstacles", "cs-rl", dict(cs_field="expanded", cs_side=False, phase1_nlms=False)),
]


@pytest.mark.parametrize("name, method, vkw", CASES,
                         ids=[f"{n}-{m}-" + ("-".join(f"{k}={v}" for k, v in kw.items()) or "default")
                              for n, m, kw in CASES])
def test_scalar_path_equals_the_batched_path(name, method, vkw):
    sc = preset(name)
    V = Variant(**vkw)
    A, pa = train(sc, method, V, fast=True)
    B, pb = train(sc, method, V, fast=False)
    assert not B.diverged.any(), "these cases train without divergence"
    assert_same_training(A, pa, B, pb)


@QUIET
def test_diverging_literal_model_on_both_paths():
    """The printed "+ v(k)" of eq. (6) diverges in phase 1: both paths flag it in the same pass."""
    A, pa = train(preset("three-obstacles"), variant=Variant(literal_error_model=True), fast=True)
    B, pb = train(preset("three-obstacles"), variant=Variant(literal_error_model=True), fast=False)
    assert A.diverged[0] and A.diverged_at == [(1, 1)]
    assert_same_training(A, pa, B, pb)


@pytest.mark.parametrize("method", ["pdhp", "cs-rl"])
def test_scalar_path_is_deterministic_bit_for_bit(method):
    sc = preset("three-obstacles", 2)
    (A, pa), (B, pb) = train(sc, method, fast=True), train(sc, method, fast=True)
    for key in ("W_a", "W_c", "eta", "rho"):
        assert np.array_equal(getattr(A, key), getattr(B, key)), key
    assert A.J_r1 == B.J_r1 and A.J_r2 == B.J_r2 and A.eta_hist == B.eta_hist
    for (_, _, ra), (_, _, rb) in zip(pa, pb):
        assert np.array_equal(ra.q, rb.q) and np.array_equal(ra.J, rb.J)


def test_default_learner_of_a_few_seeds_takes_the_scalar_path():
    sc = small()
    assert Learner(sc, seeds=[0]).scalar
    assert Learner(sc, "cs-rl", seeds=[0]).scalar
    assert Learner(sc, seeds=range(SCALAR_MAX_SEEDS)).scalar
    assert not Learner(sc, seeds=range(SCALAR_MAX_SEEDS + 1)).scalar
    assert Learner(sc, seeds=range(SCALAR_MAX_SEEDS + 1), fast=True).scalar
    assert not Learner(sc, seeds=[0], fast=False).scalar
    assert not Learner(sc, seeds=[0], variant=Variant(activation="linear")).scalar   # falls back


@pytest.mark.parametrize("field, value", [("activation", "linear"), ("actor_update", "pass"),
                                          ("full_target", True)])
def test_fast_true_with_an_unsupported_variant_names_the_field(field, value):
    V = Variant(**{field: value})
    with pytest.raises(ValueError, match=field):
        Learner(small(), "pdhp", seeds=[0], variant=V, fast=True)
    L, _ = train(small(iters=1), "pdhp", V)            # auto: the batched path trains it
    assert not L.scalar and L.iters[1][0] == 1


@pytest.mark.parametrize("method", ["pdhp", "cs-rl"])
def test_several_seeds_on_the_scalar_path_equal_the_batched_path(method):
    """Seed after seed in plain floats against one batched numpy pass; with a seed that
    converges early in phase 1 (rolled out without learning while the others go on)."""
    sc = resolve_scenario("three-obstacles").with_params(max_iter_phase1=20, max_iter_phase2=3)
    seeds = [0, 5, 9]          # measured: P-DHP's phase 1 stops after 11 / 17 / 17 passes
    res = {}
    for fast in (True, False):
        L = Learner(sc, method, seeds=seeds, fast=fast)
        assert L.scalar == fast
        out = [(ph, it, pr) for ph in L.phases() for it, pr in L.iterate(ph)]
        res[fast] = (L, out)
    (A, pa), (B, pb) = res[True], res[False]
    assert [(ph, it) for ph, it, _ in pa] == [(ph, it) for ph, it, _ in pb]
    for (_, _, ra), (_, _, rb) in zip(pa, pb):
        np.testing.assert_allclose(ra.J, rb.J, rtol=RTOL)
        np.testing.assert_allclose(ra.q, rb.q, rtol=RTOL, atol=1e-9)
    for key in ("W_a", "W_c", "eta", "rho"):
        np.testing.assert_allclose(getattr(A, key), getattr(B, key), rtol=RTOL, atol=ATOL, err_msg=key)
    for j in range(len(seeds)):
        assert A.iters[1][j] == B.iters[1][j] and A.iters[2][j] == B.iters[2][j]
    assert len(set(A.iters[1].tolist())) > 1           # some seed stopped learning before the others


def test_phase2_only_fields_do_not_matter_without_phase2():
    """actor_update / full_target act in phase 2 only: CS-based RL and obstacle-free P-DHP keep the scalar path."""
    V = Variant(actor_update="pass", full_target=True)
    assert _scalar.unsupported("cs-rl", V, 3) is None
    assert _scalar.unsupported("pdhp", V, 0) is None
    assert _scalar.unsupported("pdhp", V, 1) == "actor_update='pass'"
    assert Learner(small(), "cs-rl", seeds=[0], variant=V, fast=True).scalar


class _Stop(Exception):
    pass


def _stopping_poll(at: int):
    calls = []

    def poll():
        calls.append(1)
        if len(calls) == at:
            raise _Stop
    return poll, calls


@pytest.mark.parametrize("phase", [1, 2])
def test_poll_every_POLL_STEPS_and_a_stop_keeps_the_weights_learned_so_far(phase):
    """poll() at k = 0, 100, ...; a stop raised by poll mid-pass leaves the weights updated
    up to that step in the learner's arrays (the Trainer's result uses them), on both paths."""
    sc = preset("single-obstacle")
    out = {}
    for fast in (True, False):
        L = Learner(sc, seeds=[SEED], fast=fast)
        arrays = (L.W_a, L.W_c, L.eta, L.rho)
        if phase == 2:
            for _ in L.iterate(1):
                break
        poll, calls = _stopping_poll(10 ** 9)
        before = [a.copy() for a in arrays]
        for _ in L.iterate(phase, poll):
            break
        assert len(calls) == -(-L.K // POLL_STEPS)
        poll, calls = _stopping_poll(4)                    # stop at k = 300 of the next pass
        with pytest.raises(_Stop):
            for _ in L.iterate(phase, poll):
                pass
        assert all(a is b for a, b in zip(arrays, (L.W_a, L.W_c, L.eta, L.rho))), "weights updated in place"
        moved = [not np.array_equal(a, b) for a, b in zip(before, arrays)]
        assert moved == ([True, True, False, False] if phase == 1 else [False, False, True, True])
        out[fast] = [a.copy() for a in arrays]
    for a, b in zip(out[True], out[False]):
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("phase", [1, 2])
def test_an_inactive_seed_is_rolled_out_but_does_not_learn(phase):
    sc = preset("single-obstacle")
    res = {}
    for fast in (True, False):
        L = Learner(sc, seeds=[SEED], fast=fast)
        for _ in L.iterate(1):
            break
        if phase == 2:
            L.e_nominal = L._nominal()
        before = [a.copy() for a in (L.W_a, L.W_c, L.eta, L.rho)]
        pr = L._pass(phase, np.array([False]), lambda: None)
        for a, b in zip(before, (L.W_a, L.W_c, L.eta, L.rho)):
            assert np.array_equal(a, b)
        res[fast] = pr
    np.testing.assert_allclose(res[True].J, res[False].J, rtol=RTOL)
    np.testing.assert_allclose(res[True].q, res[False].q, rtol=0, atol=1e-9)


@QUIET
def test_diverging_seeds_on_the_scalar_path_are_marked_and_nothing_raises():
    """As test_divergence_is_detected_per_seed_and_others_go_on, one seed at a time (scalar)."""
    sc = small(obstacle=False, iters=5).with_params(alpha_c=10.0, alpha_a=10.0, init_scale=5.0)
    for seed in range(3):
        A, pa = train(sc, fast=True, seed=seed)
        B, pb = train(sc, fast=False, seed=seed)
        assert A.diverged[0] and A.diverged_at == [(1, 1)]
        assert_same_training(A, pa, B, pb)
        for key in ("W_a", "W_c", "eta", "rho"):
            assert np.all(np.isfinite(getattr(A, key)))
    events = []
    tr = Trainer(sc, on_event=events.append)          # one seed: the scalar path
    res = tr.run()
    assert tr.status == "done"
    m = res.metrics[0]
    assert m["diverged"] and m["diverged_at"]["phase"] == 1 and m["success"] is False
    assert np.all(np.isfinite(np.asarray(res.weights[0]["W_a"])))


@QUIET
@pytest.mark.parametrize("phase", [1, 2])
def test_an_infinite_state_ends_the_scalar_pass_as_divergence(phase):
    """math.cos(inf) raises ValueError (numpy gives nan): the scalar pass stops there, the rest of
    E is nan, the seed is marked diverged, nothing raises; the batched path flags the same pass."""
    sc = small(iters=2)
    flags = {}
    for fast in (True, False):
        L = Learner(sc, seeds=[SEED], fast=fast)
        if phase == 2:
            for _ in L.iterate(1):
                pass
            assert not L.diverged[0]
        L.e0 = L.e0.copy()
        L.e0[2] = np.inf                              # e_theta(0) = inf
        prs = [pr for _, pr in L.iterate(phase)]
        assert len(prs) == 1 and prs[0].diverged[0]
        assert np.isnan(prs[0].q[1:]).all()
        flags[fast] = (L.diverged.copy(), L.diverged_at, L.iters[phase].copy())
        for W in (L.W_a, L.W_c, L.eta, L.rho):
            assert np.all(np.isfinite(W))
    assert flags[True][1] == flags[False][1] == [(phase, 1)]
    np.testing.assert_array_equal(flags[True][0], flags[False][0])
