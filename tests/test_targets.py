"""Issue #3 targets: success of the deployed P-DHP policy on every preset.

The default suite runs a few seeds per preset; the full 100-seed counts are
marked slow (``.ci/run`` runs them too). Success is evaluate.rollout_metrics'
definition: not diverged, no collision, every obstacle passed, final position
error < 0.1 m.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pdhp_lab.learn import Learner
from pdhp_lab.scenario_io import resolve_scenario

CASES = [("single-obstacle", None, 100), ("three-obstacles", 1.0, 100), ("three-obstacles", 1.3, 100),
         ("three-obstacles", 1.6, 100), ("s-curve", None, 95), ("circle", None, 95)]


def train(preset, v_r, seeds):
    sc = resolve_scenario(preset)
    if v_r is not None:
        sc = replace(sc, v_r=v_r)
    L = Learner(sc, "pdhp", seeds=seeds)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    return L, L.result().metrics


@pytest.mark.parametrize("preset, v_r, need", CASES, ids=[f"{p}@{v or 1.0}" for p, v, _ in CASES])
def test_pdhp_succeeds_on_a_few_seeds(preset, v_r, need):
    L, ms = train(preset, v_r, range(3))
    assert [m["success"] for m in ms] == [True] * 3, [
        (m["seed"], m["collided"], m["min_clearance_m"], m["final_tracking_error_m"]) for m in ms]
    # D21: phase 2 settles and stops on eps_2 within its 30 passes (100 of 100 seeds measured)
    assert L.converged[2].all(), (L.iters[2].tolist(), L.converged[2].tolist())


@pytest.mark.slow
@pytest.mark.parametrize("preset, v_r, need", CASES, ids=[f"{p}@{v or 1.0}" for p, v, _ in CASES])
def test_pdhp_success_over_100_seeds(preset, v_r, need):
    L, ms = train(preset, v_r, range(100))
    ok = sum(m["success"] for m in ms)
    failed = [(m["seed"], m["collided"], round(m["min_clearance_m"], 3), round(m["final_tracking_error_m"], 3))
              for m in ms if not m["success"]]
    assert ok >= need, f"{ok}/100 succeeded; failures (seed, collided, clearance, final error): {failed[:10]}"
    # the issue "Avoidance that wins", met since D21 (100 % measured on every preset): phase 2
    # stopped by its eps_2 criterion, not by the 30-pass cap, for at least 95 % of the seeds
    stopped = int(L.converged[2].sum())
    assert L.P.max_iter_phase2 == 30
    assert stopped >= 95, f"phase 2 stopped on eps_2 for {stopped}/100 seeds; passes {L.iters[2].tolist()}"
    if preset == "three-obstacles":
        # the issue "Avoidance that wins": at least 0.05 m from every obstacle over all seeds
        low = min(m["min_clearance_m"] for m in ms)
        assert low >= 0.05, f"lowest clearance {low:.3f} m"
    if preset == "single-obstacle":
        # the issue "Avoidance that wins", met since D16 (D22: 0.159 m / 0.185 m / 51.25 m measured):
        # clearance 0.05-0.5 m (lowest >= 0.05, median <= 0.5) and a path of at most 51.4 m
        clear = [m["min_clearance_m"] for m in ms]
        assert min(clear) >= 0.05 and np.median(clear) <= 0.5, (min(clear), np.median(clear))
        path = float(np.median([m["path_length_m"] for m in ms]))
        assert path <= 51.4, f"path median {path:.3f} m"
        # ... and J_e at most 1.2, met since D20 (D22: 1.059 on these seeds, 1.056 on seeds 100-199;
        # D21 had 1.197 here and 1.2005 on seeds 200-299)
        J_e = float(np.median([m["J_e"] for m in ms]))
        assert J_e <= 1.2, f"J_e median {J_e:.4f}"
        # "converged within 30": stopped by its tolerance before the cap of 30 passes
        within = sum(0 < m["phase1_iterations"] < L.P.max_iter_phase1 and not m["diverged"] for m in ms)
        assert L.P.max_iter_phase1 == 30
        assert within >= 99, f"phase 1 stopped on its tolerance before 30 iterations for {within}/100 seeds"


def test_phase2_learns_rather_than_only_replaying_its_initial_eta():
    """J_r2 decreases and eta moves over phase 2 (single-obstacle, seed 0)."""
    L, ms = train("single-obstacle", None, [0])
    J = L.J_r2[0]
    assert len(J) >= 10 and J[-1] < J[0]
    eta = np.asarray(L.eta_hist[0])
    assert np.abs(eta[-1] - eta[0]).max() > 0.5


@pytest.mark.parametrize("preset, v_r", [("single-obstacle", None), ("three-obstacles", 1.6)])
def test_converged_flags_say_which_seeds_the_eps_criterion_stopped(preset, v_r):
    """Learner.converged[phase][j]: the relative change of J_r stayed within eps on the last
    stop_patience passes (the reproduction report counts these against the issue's >= 95 %);
    a seed without the flag ran to the cap (or diverged)."""
    L, ms = train(preset, v_r, range(8))
    m = int(L.variant.stop_patience)
    for phase, J, eps, cap in ((1, L.J_r1, L.P.eps1, L.P.max_iter_phase1), (2, L.J_r2, L.P.eps2, L.P.max_iter_phase2)):
        for j in range(L.N):
            h = np.asarray(J[j])
            rel = np.abs(np.diff(h)) / np.maximum(np.abs(h[:-1]), 1e-12)
            within = len(h) > m and bool(np.all(rel[-m:] <= eps))
            assert bool(L.converged[phase][j]) == within, (phase, j, rel[-m:])
            if not within and not L.diverged[j]:
                assert len(h) == cap
    assert L.converged[1].all()          # phase 1 stops on its tolerance for these seeds


@pytest.mark.slow
def test_random_scenes_meet_the_issue_targets():
    """The 1 012 category scenes x 5 seeds (pdhp_lab.scenes, as `pdhp-lab reproduce` runs them):
    with D12-D22, 5 060 successes of 5 060 and no collision were measured (docs/algorithm.md; also
    on scene seeds 7, 11 and 12). The issue's targets are held: >= 99 % success (5 010 runs) and
    no collision."""
    from pdhp_lab.scenes import category_scenes, run_scenes, summary

    c = summary(run_scenes(category_scenes(46, seed=2026), 5))
    assert c["runs"] == 5060
    assert c["success"] >= 5010 and c["collided"] == 0, c

