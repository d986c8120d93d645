"""The lab as a what-if instrument, without a browser: the deployed policy on an edited scene
(deploy.py, the session's what-if), retrain on change (coalescing, cancelling, the 1 s rule),
the log-scale sliders, the sweep tab's engine side, the insight helpers, and the session's
independence from viser."""
from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
import yaml

from pdhp_lab.app.lab import Lab, LabBusy
from pdhp_lab.app.session import Session
from pdhp_lab.app.state import Part
from pdhp_lab.deploy import Trained, map_obstacles, what_if
from pdhp_lab.evaluate import Rollout, cost_breakdown, leader_of, passing_sides
from pdhp_lab.learn import Learner
from pdhp_lab.scenario_io import resolve_scenario
from reference import features

from test_app import scene_nodes, short_scenario
from test_lab_faults import wait_until


def wait_for(cond, timeout=30.0, what="condition"):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def trained_on(sc, method="pdhp", seed=0):
    L = Learner(sc, method, seeds=[seed])
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    r = L.result("done")
    return Trained.from_result(method, sc, r.weights[0], r.variant), r


@pytest.fixture(scope="module")
def single():
    sc = resolve_scenario("single-obstacle")
    t, r = trained_on(sc)
    return sc, t, r


@pytest.fixture
def session():
    s = Session(scenario=short_scenario(obstacles=((8.0, 0.3, 1.0),), it1=6, it2=6), pace="as fast as possible")
    yield s
    s.close_session()


# ----------------------------------------------------------------- deploy.py
def test_the_deployed_policy_on_its_own_scene_is_the_trained_rollout(single):
    """what_if on the unchanged scene reproduces the learner's own deployed rollout exactly."""
    sc, t, r = single
    w = what_if(t, sc, (0,))
    m0 = r.metrics[0]
    for k in ("success", "collided", "min_clearance_m", "path_length_m", "J_e", "final_tracking_error_m"):
        assert w.metrics[k] == m0[k], k
    assert np.array_equal(np.asarray(w.rollout.p)[:, 0], np.asarray(r.rollout.p)[:, 0])


def test_the_what_if_keeps_the_weights_and_follows_the_geometry(single):
    sc, t, _ = single
    o = sc.obstacles[0]
    moved = replace(sc, obstacles=(replace(o, y=o.y + 2.0),))      # on the path -> 2 m to its left
    w = what_if(t, moved, (0,))
    assert w.mapping == (0,) and w.note == ""
    assert w.scenario.params == t.scenario.params and w.scenario.obstacles == moved.obstacles
    q = np.asarray(w.rollout.p)[:, 0, :2]
    assert not np.allclose(q, np.asarray(what_if(t, sc, (0,)).rollout.p)[:, 0, :2])
    # the passing side's rotation of phi_o (D1) is the edited scene's: a head-on obstacle is passed
    # on the left, one left of the path on the right
    from pdhp_lab.evaluate import obstacle_arrays
    from pdhp_lab.learn import side_signs
    assert side_signs(sc, obstacle_arrays(sc)[0])[0] == 1.0 and side_signs(moved, obstacle_arrays(moved)[0])[0] == -1.0
    assert passing_sides(moved, q)[0] == -1.0           # and the deployed policy does pass it on the right
    # the same policy by hand: the weights, the edited scene's obstacle table, the trained parameters
    from pdhp_lab.learn import PDHPPolicy
    pol = PDHPPolicy(replace(moved, params=sc.params), t.W_a, None, t.eta, "pdhp", t.variant)
    assert np.array_equal(np.asarray(pol.rollout(1).p), np.asarray(w.rollout.p))


def test_a_grown_obstacle_moves_its_field_out_and_is_still_avoided(single):
    """deploy.RESIZE_GAIN: an obstacle 1.6 times the trained radius on the path, which the field
    of the centre distance (resize_gain 0, the trained field) runs into, is passed once its field
    moves out by 2.5 times the growth of r + r_o (docs/algorithm.md, "Deployed on an edited scene":
    20 of 20 seeds against 0 of 20 measured); the note names the shift. A shrunk one keeps the
    trained field."""
    from pdhp_lab.deploy import RESIZE_GAIN, growths

    sc, t, _ = single
    o = sc.obstacles[0]
    big = replace(sc, obstacles=(replace(o, radius=1.6 * o.radius),))
    assert growths(sc, big, (0,)) == pytest.approx([0.6 * o.radius])
    as_trained = what_if(t, big, (0,), resize_gain=0.0)
    assert as_trained.metrics["collided"] and as_trained.note == ""
    moved = what_if(t, big, (0,))
    assert moved.metrics["success"] and moved.metrics["min_clearance_m"] >= 0.05, moved.metrics
    assert RESIZE_GAIN == 2.5
    assert moved.note == "field of the grown obstacle moved out (obstacle 1's by 1.50 m: 2.5 × how much its r + r_o grew)"
    # a smaller one keeps the trained field: its detour keeps its shape round the centre
    small = replace(sc, obstacles=(replace(o, radius=0.5 * o.radius),))
    w_small, w_small0 = what_if(t, small, (0,)), what_if(t, small, (0,), resize_gain=0.0)
    assert w_small.note == "" and np.array_equal(np.asarray(w_small.rollout.p), np.asarray(w_small0.rollout.p))
    # a smaller robot beside a bigger obstacle, the same ring r + r_o: nothing moves, and the
    # rollout is the trained one
    same = replace(big, robot=replace(sc.robot, radius=sc.robot.radius - 0.6 * o.radius))
    w, w0 = what_if(t, same, (0,)), what_if(t, sc, (0,))
    assert w.note == "" and np.array_equal(np.asarray(w.rollout.p), np.asarray(w0.rollout.p))


def test_obstacle_mapping_by_origin_then_nearest(single):
    sc, t, _ = single
    o = sc.obstacles[0]
    two = replace(sc, obstacles=(o, replace(o, x=o.x + 12.0)))
    assert map_obstacles(sc, two, (0, None)) == ((0, 0), "obstacle 2 uses the η of trained obstacle 1 (the nearest)")
    three = resolve_scenario("three-obstacles")
    # origins kept through a deletion: the second and third keep their own eta
    mapping, note = map_obstacles(three, replace(three, obstacles=three.obstacles[1:]), (1, 2))
    assert mapping == (1, 2) and note == ""
    # nothing known: nearest centre
    far = replace(three, obstacles=(replace(three.obstacles[2], x=three.obstacles[2].x + 0.5),))
    assert map_obstacles(three, far, None)[0] == (2,)
    # a phase-1-only policy has no field term, and says so
    none = replace(sc, obstacles=())
    mapping, note = map_obstacles(none, sc, None)
    assert mapping == () and "no field term" in note


def test_policy_parts_add_up_and_match_actor_one(single):
    sc, t, _ = single
    w = what_if(t, sc, (0,))
    ubar, field, u = w.policy.parts(w.rollout)
    # the applied input is their sum within the bounds of D7 ("total": the applied u is bounded)
    umax = np.asarray(t.variant.u_max)
    assert np.allclose(np.clip(ubar + field, -umax, umax), u, atol=1e-12)
    assert np.abs(ubar).max() > umax[0], "the start saturates: the bound is exercised here"
    # u_bar = W_a^T h(e) + u_r (eq. 25 with the feed-forward; h = s tanh(e / s), D19), its a_omega feedback given way
    # near the obstacle by w^ubar_fade, w = clip((d - r - r_o) / (r_d - r - r_o), 0, 1) (D17), from numpy
    e = np.asarray(w.rollout.e)[:-1, 0]
    lead = leader_of(w.scenario)
    fb = features(e, t.variant) @ t.W_a
    q = np.asarray(w.rollout.p)[:-1, 0, :2]
    o = w.scenario.obstacles[0]
    rs = w.scenario.robot.radius + o.radius
    d = np.linalg.norm(q - [o.x, o.y], axis=1)
    g = np.clip((d - rs) / (w.scenario.params.r_d - rs), 0.0, 1.0) ** t.variant.ubar_fade
    # exercised: w^0.2 (D19) falls to 0.56 on this rollout, so a wrong gain cannot hide in the 1e-10 below
    assert t.variant.ubar_fade > 0 and g.min() < 0.7, "the give-way is exercised"
    fb[:, 1] *= g
    ref = fb + lead.u_r[: len(e)]
    assert np.allclose(ubar, ref, atol=1e-10)
    # the field term is zero far from the obstacle (start and end of the path) and not near it
    q = np.asarray(w.rollout.p)[:-1, 0, :2]
    d = np.linalg.norm(q - [sc.obstacles[0].x, sc.obstacles[0].y], axis=1)
    assert np.all(field[d > sc.params.r_d + 0.5] == 0.0)
    assert np.abs(field[d < sc.params.r_d]).max() > 0.1


def test_cost_breakdown_against_the_arrays():
    sc = short_scenario()
    K = sc.steps
    rng = np.random.default_rng(1)
    p = np.zeros((K + 1, 1, 5))
    p[:, 0, 0] = np.linspace(0, 16, K + 1)
    p[:, 0, 1] = -0.5
    e = rng.normal(size=(K + 1, 1, 5))
    u = rng.normal(size=(K, 1, 2))
    ro = Rollout(p=p, e=e, u=u, step_time_s=np.zeros(K), diverged=np.zeros(1, bool))
    c = cost_breakdown(sc, ro)
    P = sc.params
    lead = leader_of(sc)
    assert math.isclose(c["tracking"], float(sum(e[k, 0] @ np.diag(P.Q1) @ e[k, 0] for k in range(K))), rel_tol=1e-12)
    du = u[:, 0] - lead.u_r[:K]
    assert math.isclose(c["input"], float(sum(d @ np.diag(P.R1) @ d for d in du)), rel_tol=1e-12)
    # the robot (r = 1) passes 0.8 m beside an obstacle of r_o = 1 centred on y = 0.3: inside r + r_o
    assert c["barrier"] > 0 and math.isclose(c["total"], c["tracking"] + c["input"] + c["barrier"])
    far = replace(sc, obstacles=(replace(sc.obstacles[0], y=30.0),))
    assert cost_breakdown(far, ro)["barrier"] == 0.0


def test_passing_sides_of_a_synthetic_trajectory():
    sc = short_scenario(obstacles=((8.0, 0.0, 1.0), (12.0, 0.0, 1.0)))
    x = np.linspace(0, 16, 200)
    y = np.where(x < 10, 2.5 * np.exp(-((x - 8) / 2) ** 2), -2.5 * np.exp(-((x - 12) / 2) ** 2))
    assert list(passing_sides(sc, np.stack([x, y], 1))) == [1.0, -1.0]
    # a run that never came within r_d of an obstacle (it stopped, or diverged) passed no side of it
    assert sc.params.r_d == 6.0
    assert list(passing_sides(sc, np.tile([[-20.0, 0.0]], (50, 1)))) == [0.0, 0.0]
    assert list(passing_sides(sc, np.tile([[4.0, 0.0]], (50, 1)))) == [1.0, 0.0]      # 4 m and 8 m off


def test_what_a_diverged_run_leaves_is_drawn_and_shown_as_nothing():
    """A diverged run's robot is frozen where it blew up (W_a of 1e279, an input of 1e279 m/s^2):
    the page draws in float32, so such points are left out of a polyline and an input arrow keeps
    its direction at 8 m; the panel shows "–" for its rollout's metrics (not a clearance of where it
    stopped, 0 m driven and a perfect J_e), and "–" for a J_e of no step near an obstacle."""
    from pdhp_lab.app import scene as draw
    from pdhp_lab.app.overlays import ARROW_MAX_M, input_arrows
    from pdhp_lab.app.panel.run import rollout_text

    q = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1e279], [3.0, 0.0]])
    assert draw.polyline_segments(q).shape == (1, 2, 3)
    assert draw.polyline_segments(np.array([[0.0, 0.0], [np.inf, 0.0]])).shape == (0, 2, 3)
    huge = np.array([[1e279, 0.0]])
    arrows = input_arrows((0.0, 0.0, 0.0), (huge, huge, huge), 0, radius=1.0)
    for seg in arrows.values():
        assert np.all(np.isfinite(seg.astype(np.float32)))
        assert np.linalg.norm(seg[0, 1] - seg[0, 0]) == pytest.approx(ARROW_MAX_M)
    m = {"diverged": True, "collided": False, "min_clearance_m": 237.0, "path_length_m": 0.0, "J_e": 0.0,
         "final_tracking_error_m": 37.1}
    assert [rollout_text(m, k) for k in ("collided", "min_clearance_m", "path_length_m", "J_e",
                                         "final_tracking_error_m")] == ["–"] * 5
    m = dict(m, diverged=False)
    assert (rollout_text(m, "min_clearance_m", " m"), rollout_text(m, "J_e")) == ("237 m", "–")
    assert rollout_text(dict(m, J_e=1.25), "J_e") == "1.25"


# ----------------------------------------------------------------- the session, headless
def test_the_session_imports_no_viser():
    code = ("import sys, pdhp_lab.app.session, pdhp_lab.app.state, pdhp_lab.deploy; "
            "assert 'viser' not in sys.modules, sorted(m for m in sys.modules if 'viser' in m)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_typo_in_a_dirty_part_raises(session):
    session.mark(Part.TRAJ, "plots")
    with pytest.raises(ValueError):
        session.mark("trajectories")
    with pytest.raises(ValueError, match="mode must be one of"):
        session.set_mode("Draw  path")


def test_edits_after_a_run_show_the_deployed_policy_on_the_edited_scene(session):
    session.train()
    assert session.wait(timeout=60) == "done"
    res = session.result
    assert session.snapshot()["whatif"] is None
    o = session.scenario.obstacles[0]
    session.move_obstacle(0, o.x + 1.0, o.y - 1.5)
    w = wait_for(lambda: session.snapshot()["whatif"], what="what-if")
    assert w.committed and w.scenario == session.scenario and w.mapping == (0,)
    assert session.result is res and session.stale           # the run itself is kept, stale
    # (this tiny run's policy misses the path's end on the moved scene, without a collision)
    assert (w.metrics["success"], w.metrics["collided"]) == (False, False)
    assert session.status_text().endswith(" · stale · what-if: no success")
    # the replay is the what-if run, with its arrows and costs
    snap = session.snapshot()
    assert np.array_equal(session._replay_p, w.p) and snap["replay_costs"]["total"] > 0
    # added obstacle: the nearest trained one's eta, said in the note
    n = session.whatif_times and len(session.whatif_times)
    session.add_obstacle(13.0, -0.5, 0.6)
    w2 = wait_for(lambda: session.snapshot()["whatif"] if len(session.whatif_times) > n else None, what="what-if 2")
    assert w2.mapping == (0, 0) and "obstacle 2 uses the η of trained obstacle 1" in w2.note and w2.number == w.number + 1
    # dragging: a preview, the scenario unchanged
    before = session.scenario
    session.preview_obstacle(1, 13.0, 0.8)
    w3 = wait_for(lambda: (session.snapshot()["whatif"] if not session.snapshot()["whatif"].committed else None),
                  what="preview what-if")
    assert session.scenario == before and w3.scenario.obstacles[1].y == 0.8
    # deleting the trained obstacle: the added one keeps the eta it had (origin None: nearest)
    session.delete_obstacle(0)
    assert session._origin == (None,)
    # a new Train drops the what-if
    session.train()
    assert session.snapshot()["whatif"] is None
    assert session.wait(timeout=60) == "done"


def test_no_what_if_without_a_trained_policy(session):
    session.move_obstacle(0, 8.0, 1.5)
    time.sleep(0.2)
    assert session.snapshot()["whatif"] is None and session.whatif_times == []


def test_retrain_on_change_coalesces_and_cancels(session):
    session.set_retrain_on_change(True)         # trains the current scene at once
    wait_for(lambda: session.retrain_runs == 1 and not session.snapshot()["live"]["running"], what="first retrain")
    assert session.state == "done" and session.result.kind == "training"
    runs = session.retrain_runs
    session.show_message("MPC-dc evaluation stopped at step 500/1413: no result.")   # of an earlier run
    # a burst of edits 20 ms apart (a slider being dragged): one training, of the last value
    for mu in (0.2, 0.3, 0.4, 0.5, 0.6):
        session.set_params(mu=mu)
        time.sleep(0.02)
    wait_for(lambda: not session.snapshot()["live"]["running"], what="retrain after the burst")
    assert session.retrain_runs == runs + 1
    assert session.message == "", "a new result replaces what was said about the one before"
    assert session.result.scenario.params.mu == 0.6 and not session.stale
    assert session.history.it_all, "the curves of the retrained run are shown"
    # a newer edit cancels a running training: make trainings long enough to be caught running
    session.set_params(max_iter_phase1=400, max_iter_phase2=0, eps1=0.0)
    wait_for(lambda: session.snapshot()["live"]["running"] and session._retraining, what="long retrain running")
    session.set_params(mu=0.7)
    wait_for(lambda: not session.snapshot()["live"]["running"], timeout=60, what="the newer retrain")
    assert session.result.scenario.params.mu == 0.7
    # a scene edit also retrains (and the what-if of the old policy comes first)
    session.set_params(max_iter_phase1=6, max_iter_phase2=6, eps1=1e-3)
    wait_for(lambda: not session.snapshot()["live"]["running"], what="retrain")
    session.move_obstacle(0, 8.0, -0.5)
    wait_for(lambda: not session.snapshot()["live"]["running"] and session.result.scenario == session.scenario,
             what="retrain of the moved obstacle")
    assert session.state == "done" and not session.stale


def test_retrain_on_change_turns_off_for_long_trainings(session):
    session.set_run_options(n_seeds=100)
    session.load_scenario(resolve_scenario("three-obstacles"))
    session.set_retrain_on_change(True)
    assert not session.retrain_on_change
    assert "Retrain on change is off" in session.message and "100 seed(s)" in session.message
    assert session.retrain_runs == 0


def test_retrain_on_change_turns_off_after_two_slow_trainings_in_a_row(session, monkeypatch):
    """One slow training (the kernels' first load, a busy machine) does not turn it off; a
    second one in a row does, and says how long both took."""
    from pdhp_lab.app import live

    monkeypatch.setattr(live, "RETRAIN_MAX_S", 0.0)         # every training counts as slow,
    monkeypatch.setattr(live, "SEED_STEP_S", 0.0)           # and none is estimated to be
    session.set_retrain_on_change(True)
    # (_live_last is written in the same locked step as the decision to turn it off)
    first = wait_for(lambda: session.retrain_runs == 1 and session._live_last, what="retrain 1 decided")
    assert session.retrain_on_change and "is off" not in session.message
    session.set_params(mu=0.6)
    wait_for(lambda: session.retrain_runs == 2 and session._live_last is not first, what="retrain 2 decided")
    assert not session.retrain_on_change
    assert re.search(r"Retrain on change is off: the last two trainings took \d+\.\d and \d+\.\d s",
                     session.message), session.message


def test_train_cancels_a_pending_retrain(session):
    session.set_retrain_on_change(True)
    session.train()                               # within the 150 ms debounce
    assert session.wait(timeout=60) == "done"
    time.sleep(0.3)
    assert session.retrain_runs == 0 and session.result.kind == "training"


# ----------------------------------------------------------------- sweeps in the lab
def test_a_sweep_of_the_edited_scene_fills_in_and_exports(session):
    session.move_obstacle(0, 8.0, 0.6)              # the sweep runs on the scene as edited
    seen = []
    n = session.start_sweep([{"name": "mu", "values": [0.1, 1.0]}, {"name": "beta_a", "values": [0.1, 0.4]}],
                            seeds=3)
    assert n == 4
    while not session.wait_sweep(0.05):
        seen.append(session.sweep.cells_done)
    v = session.sweep
    assert v.cells_done == 4 and not v.running and not v.stopped and v.error == ""
    assert len(v.rows[0]) == 12 and {r["seed"] for r in v.rows[0]} == {0, 1, 2}
    assert v.specs[0].base_scenario() == session.scenario
    # the exported spec runs from a terminal as it is, on the same cells
    from pdhp_lab.sweep import parse_spec
    name, text = session.sweep_yaml()
    spec2 = parse_spec(yaml.safe_load(text), name)
    assert spec2.cells_list() == v.specs[0].cells_list() and spec2.base_scenario() == session.scenario
    name, csv_text = session.sweep_csv()
    assert csv_text.splitlines()[0].startswith("cell,method,mu,beta_a,seed,success") and len(csv_text.splitlines()) == 13
    # a cell loads its scenario, method and seeds, and trains them
    session.load_sweep_cell(3)
    wait_for(lambda: session.result is not None and len(session.result.metrics) == 3 and
             not session.snapshot()["live"]["running"], what="the cell's runs")
    assert session.scenario.params.mu == 1.0 and session.scenario.params.beta_a == 0.4 and session.n_seeds == 3
    # the result and the message name the cell (not "Retrained"), and no message of before stays
    label = "sweep cell 4 (P-DHP, μ = 1, β_a = 0.4)"
    assert session.result.source == label and session.status_text().startswith(f"Trained {label} · Phase 2")
    assert session.message == "Sweep cell 4 (P-DHP, μ = 1, β_a = 0.4): its 3 seeds trained."


def test_stopping_a_sweep_keeps_the_finished_cells(session):
    session.start_sweep([{"name": "mu", "logspace": {"start": 0.01, "stop": 10, "num": 12}}], seeds=2)
    with pytest.raises(LabBusy, match="a sweep is running"):
        session.start_sweep([{"name": "mu", "values": [1.0]}])
    wait_for(lambda: session.sweep.cells_done >= 1, what="a first cell")
    session.stop_sweep()
    v = session.sweep
    assert not v.running and v.stopped and 1 <= v.cells_done < 12
    assert len(v.rows[0]) == 2 * v.cells_done
    # the heatmap no longer promises the cells that will not run ("…" is "waiting")
    from pdhp_lab.app.panel.sweep import heatmap_html
    from pdhp_lab.sweep import summarise_cells
    html = heatmap_html(v.specs[0], summarise_cells(v.specs[0], v.rows[0]), "success rate", waiting=v.running)
    assert "…" not in html and html.count("not run: the sweep ended before it") == 12 - v.cells_done
    assert "not run (the sweep ended early)." in html and html.count(">2/2<") + html.count(">1/2<") + html.count(">0/2<") == v.cells_done
    running = heatmap_html(v.specs[0], summarise_cells(v.specs[0], v.rows[0]), "success rate")
    assert running.count(">…<") == 12 - v.cells_done and "not run" not in running


@pytest.fixture
def gated_sweep(monkeypatch):
    """The lab's sweeps hold after their first cell until ``gate`` is set or the sweep is
    stopped, so that a test does not race a sweep that a fast machine finishes early."""
    import threading

    import pdhp_lab.sweep as sweep_pkg

    gate = threading.Event()
    real = sweep_pkg.run_sweep

    def run_sweep(spec, out=None, *, on_cell=None, stop=None, **kw):
        def held(cell, rows):
            on_cell(cell, rows)
            while not (gate.is_set() or stop.is_set()):
                time.sleep(0.01)
        return real(spec, out, on_cell=held, stop=stop, **kw)

    monkeypatch.setattr(sweep_pkg, "run_sweep", run_sweep)
    return gate


def test_a_sweep_and_a_training_do_not_share_the_cores(session, gated_sweep):
    """Both ways: a sweep refuses to start while training runs (before), and Train, or an edit's
    retrain, waits while a sweep runs (it ran beside it, and the sweep's cells took 2.5 times as
    long). An edit's retrain is done once the sweep has ended; a cell the user loads trains at once."""
    session.start_sweep([{"name": "mu", "values": [1.0]}], seeds=1)
    # (Train is disabled while it runs, and Reset leaves it be: the status line says why)
    assert session.status_text().endswith(" · a sweep runs (Sweep tab): Train waits")
    session.reset()
    assert session.sweep.running and session.status_text().endswith(" · a sweep runs (Sweep tab): Train waits")
    gated_sweep.set()
    assert session.wait_sweep(120) and "a sweep runs" not in session.status_text()
    gated_sweep.clear()
    session.set_retrain_on_change(True)
    wait_for(lambda: session.retrain_runs == 1 and not session.snapshot()["live"]["running"], what="first retrain")
    session.start_sweep([{"name": "mu", "logspace": {"start": 0.01, "stop": 10, "num": 12}}], seeds=2)
    with pytest.raises(LabBusy, match=r"^a sweep is running: Stop it before training \(both would share the cores\)$"):
        session.train()
    session.set_params(mu=2.0)                          # an edit during the sweep: its retrain is held
    time.sleep(0.3)
    assert session.retrain_runs == 1 and not session.snapshot()["live"]["running"]
    assert "retrain on change waits for the sweep" in session.status_text()
    with pytest.raises(LabBusy, match="a sweep is running"):
        session.train()                                 # a refused Train keeps the held retrain
    assert "retrain on change waits for the sweep" in session.status_text()
    wait_for(lambda: session.sweep.cells_done >= 1, what="a first cell")
    msg = session.load_sweep_cell(0)                   # the user asked for this one: it trains now
    assert msg.endswith("training its 2 seeds beside the running sweep (which it slows).")
    wait_for(lambda: session.retrain_runs == 2 and not session.snapshot()["live"]["running"], what="the cell's seeds")
    # the cell's training is of the scene loaded: nothing is held for it, and nothing is redone
    assert "waits for the sweep" not in session.status_text()
    session.set_params(mu=3.0)
    time.sleep(0.3)
    assert session.retrain_runs == 2 and "waits for the sweep" in session.status_text()
    assert session.sweep.running
    gated_sweep.set()
    assert session.wait_sweep(120)
    wait_for(lambda: session.retrain_runs == 3 and not session.snapshot()["live"]["running"], what="the held retrain")
    assert session.result.scenario.params.mu == 3.0 and "waits for the sweep" not in session.status_text()


def test_a_held_retrain_after_a_cell_is_not_run_twice(session, gated_sweep):
    session.set_retrain_on_change(True)
    wait_for(lambda: session.retrain_runs == 1 and not session.snapshot()["live"]["running"], what="first retrain")
    session.start_sweep([{"name": "mu", "values": [0.5, 1.0, 2.0]}], seeds=2)
    wait_for(lambda: session.sweep.cells_done >= 1, what="a first cell")
    session.load_sweep_cell(0)
    wait_for(lambda: session.retrain_runs == 2 and not session.snapshot()["live"]["running"], what="the cell")
    said = session.message
    assert said.startswith("Sweep cell 1 (P-DHP, μ = 0.5): its 2 seeds trained")
    gated_sweep.set()
    assert session.wait_sweep(120)
    time.sleep(0.5)
    assert session.retrain_runs == 2 and session.message == said     # (it was trained again, and said nothing)
    # an edit held, then the method turned to an MPC: nothing waits any more
    session.start_sweep([{"name": "mu", "values": [0.5, 1.0]}], seeds=2)
    session.set_params(mu=4.0)
    assert "waits for the sweep" in session.status_text()
    session.set_run_options(method="mpc-lc")
    assert "waits for the sweep" not in session.status_text()
    session.stop_sweep()


def test_a_snapshot_holds_the_sweep_as_it_was(session):
    # The panel renders the sweep from a snapshot. Were that the live view, a refresh could read
    # `running` before the sweep ends and `version` after it, and show "running" for good (seen
    # once in CI: the page never said "done").
    session.start_sweep([{"name": "mu", "values": [0.1, 1.0, 10.0]}], seeds=2)
    early = session.snapshot()["sweep"]
    assert early.running and early.cells_done == 0
    assert session.wait_sweep(120)
    late = session.snapshot()["sweep"]
    assert early.running and early.cells_done == 0 and early.rows == [[]]     # unchanged
    assert not late.running and late.cells_done == 3 and late.version > early.version
    assert late.started == early.started and len(late.rows[0]) == 6


def test_a_bad_sweep_axis_is_refused_naming_the_field(session):
    from pdhp_lab.sweep import SpecError
    with pytest.raises(SpecError, match=r"sweep.axes\[0\].logspace: start and stop must be > 0"):
        session.start_sweep([{"name": "mu", "logspace": {"start": 0.0, "stop": 1, "num": 3}}])
    with pytest.raises(ValueError, match="seeds per cell must be 1..100"):
        session.start_sweep([{"name": "mu", "values": [1]}], seeds=500)


def test_table_one_runs_both_halves(session):
    n = session.start_table1(seeds=2)
    assert n == 8
    assert session.wait_sweep(120)
    v = session.sweep
    assert v.kind == "table1" and v.cells_done == 8
    assert [s.methods for s in v.specs] == [("pdhp",), ("cs-rl",)]
    assert {r["beta_a"] for r in v.rows[0]} == {0.05, 0.1, 0.2, 0.4}
    assert {r["alpha_a"] for r in v.rows[1]} == {0.05, 0.1, 0.2, 0.4}
    from dataclasses import replace

    from pdhp_lab.app.panel.sweep import table1_html
    html = table1_html(v)
    assert "…" not in html and "not run" not in html and html.count(">2/2<") + html.count(">1/2<") + \
        html.count(">0/2<") == 8
    # stopped after the P-DHP half's first rate: what ran, and no "…" that promises more
    part = replace(v, rows=[[r for r in v.rows[0] if r["beta_a"] == 0.05][:1], []], running=False, stopped=True)
    html = table1_html(part)
    assert "…" not in html and html.count("not run") == 7 and html.count("/1 seeds<") == 1
    assert "…" in table1_html(replace(part, running=True, stopped=False))


# ----------------------------------------------------------------- the panel's helpers
def _summaries(spec, key="success_rate"):
    out = []
    for c in spec.cells_list():
        d = dict(c.values)
        out.append({"cell": c.index, "method": c.method, **d, "runs": 2, "successes": c.index % 3 // 2 * 2,
                    key: float(c.index % 3 // 2)})
    return out


def test_a_wide_heatmap_colours_its_cells_and_gives_values_on_hover():
    from pdhp_lab.app.panel.sweep import WIDE_COLUMNS, heatmap_html
    from pdhp_lab.sweep import parse_spec

    def spec(n):
        return parse_spec({"base": "single-obstacle", "seeds": 2, "axes": [
            {"name": "mu", "logspace": {"start": 0.01, "stop": 100, "num": n}}, {"name": "beta_a", "values": [0.1, 0.4]}]})
    narrow = spec(WIDE_COLUMNS)
    html = heatmap_html(narrow, _summaries(narrow), "success rate")
    assert html.count(">2/2<") + html.count(">0/2<") == 2 * WIDE_COLUMNS and "hover" not in html
    assert 'title="μ = 0.01, β_a = 0.1: 0/2"' in html
    wide = spec(30)
    html = heatmap_html(wide, _summaries(wide), "success rate")
    assert ">2/2<" not in html and ">0/2<" not in html and html.count(">&nbsp;</td>") == 60
    assert 'title="μ = 100, β_a = 0.4: 2/2"' in html and "hover a cell for its value" in html
    assert html.count('<th style="padding:1px 3px;font-weight:500">') == 6       # every fifth column labelled
    # an error's text cannot break the table: quotes and angle brackets are escaped
    rows = _summaries(wide)
    rows[0] = {**rows[0], "success_rate": math.nan, "error": 'bad "cell" <b>'}
    html = heatmap_html(wide, rows, "success rate")
    assert 'bad &quot;cell&quot; &lt;b&gt;' in html and "<b>" not in html


def test_log_slider_positions_and_values():
    from pdhp_lab.app.panel.parameters import log_position, log_value
    assert log_position(0.01, 1e-3, 1e3) == -2.0
    assert log_position(0.0, 1e-3, 1e3) == -3.0 and log_position(1e9, 1e-3, 1e3) == 3.0
    assert log_value(-1.5) == 0.0316 and log_value(0.0) == 1.0
    for v in (0.0037, 12.5, 4e-5):
        assert math.isclose(log_value(math.log10(v)), float(f"{v:.3g}"))


def test_every_params_field_has_a_widget():
    import dataclasses

    from pdhp_lab.app.panel.parameters import DIAG_SPECS, PARAM_SPECS
    from pdhp_lab.config import Params
    shown = {f for g in PARAM_SPECS.values() for f, *_ in g} | {d[0] for d in DIAG_SPECS} | {"seed"}
    assert shown == {f.name for f in dataclasses.fields(Params)}


@pytest.fixture
def lab():
    lb = Lab(port=0, scenario=short_scenario(obstacles=((8.0, 0.3, 1.0),), it1=6, it2=6), pace="as fast as possible")
    yield lb
    lb.close()


def test_a_typed_value_is_kept_exactly_and_the_slider_follows(lab):
    g = lab.gui
    box = g._param_widgets["mu"]
    for text in ("3", "3.", "3.7", "3.7e", "3.7e-", "3.7e-3"):    # typed key by key
        box.h.value = text
    wait_until(lambda: lab.scenario.params.mu == 0.0037, what="the typed value applied")
    lab.flush()
    assert lab.message == ""                         # the half-typed '3.7e' was never refused
    assert box.h.value == "3.7e-3"                   # the user's spelling stays in the box
    assert g._log_sliders["mu"][0].value == round(math.log10(0.0037), 2)
    g._log_sliders["mu"][0].value = 1.5              # the log slider: 10^1.5, three digits
    lab.flush()
    assert lab.scenario.params.mu == 31.6 and box.h.value == "31.6"
    g._log_sliders["Q2"][0].value = -2.0
    lab.flush()
    assert lab.scenario.params.Q2 == (0.01,) * 5 and g._diag_widgets["Q2"][0].h.value == "0.01"
    # values viser's number box could not take: below its step's decimals, and over 7 digits
    eps_box, (q_s, q_entries) = g._param_widgets["eps1"], g._diag_widgets["Q2"]
    eps_box.h.value = "1e-6"
    q_entries[1].h.value = "2.5E-5"
    wait_until(lambda: lab.scenario.params.eps1 == 1e-6 and lab.scenario.params.Q2[1] == 2.5e-5,
               what="ε₁ and Q₂[e_y] applied")
    lab.flush()
    assert lab.scenario.params.Q2 == (0.01, 2.5e-5, 0.01, 0.01, 0.01)
    assert q_s.h.value == ""                         # no s with Q₂ = s·I now: the box is empty
    q_s.h.value = "0.000123456789"
    wait_until(lambda: lab.scenario.params.Q2 == (0.000123456789,) * 5, what="s·I applied")
    lab.flush()
    assert [e.h.value for e in q_entries] == ["0.000123456789"] * 5


def test_the_panel_shows_the_what_if_and_the_costs(lab):
    lab.train()
    assert lab.wait(timeout=60) == "done"
    lab.move_obstacle(0, 8.0, -1.2)
    wait_for(lambda: lab.snapshot()["whatif"], what="what-if")
    lab.flush()
    g = lab.gui
    assert g.gui_whatif.visible and "trained on **short**, deployed on the edited scene" in g.gui_whatif.content
    assert ("✓ **success**" in g.gui_whatif.content) == bool(lab.snapshot()["whatif"].metrics["success"])
    assert g.gui_costs.visible and "| tracking | input | barrier | total |" in g.gui_costs.content
    names = set(scene_nodes(lab))
    assert {"/whatif/trajectory", "/whatif/end"} <= names
    assert any(n.startswith("/sides/") for n in names)
    # the input chart holds the what-if run's a_v, with the bounds of D7
    t, a_v, hi, lo = g.gui_av.data
    assert len(t) > 100 and np.all(hi == 4.0) and np.all(lo == -4.0) and np.all(np.abs(a_v) <= 4.0 + 1e-9)


def test_the_sweep_ranges_are_read_as_typed(lab):
    """The Sweep tab's ranges are text boxes read as numbers: 1e-5 is 1e-5 (viser's number box,
    with its step 0.01, could not hold it), and a text that is no number is refused by name."""
    g = lab.gui
    q, lo, hi, n, log = g._axis_widgets[0]
    q.value, lo.value, hi.value, n.value = "μ_c (sub-critic W_c)", "1e-5", " 2.5E-3 ", 3
    g._axis_widgets[1][0].value = "(none)"
    assert g._axis_spec(0) == {"name": "mu_c", "logspace": {"start": 1e-5, "stop": 2.5e-3, "num": 3}}
    n.value = 1
    assert g._axis_spec(0) == {"name": "mu_c", "values": [1e-5]}
    n.value, hi.value = 3, "1e-3x"
    with pytest.raises(ValueError, match=r"^Axis 1 to: '1e-3x' is not a number"):
        g._axis_spec(0)


def test_the_sweep_tab_draws_a_one_axis_sweep_as_a_line_and_a_grid_as_a_heatmap(lab):
    g = lab.gui
    # before any sweep: no empty bar and no empty Results folder (they looked broken)
    assert not g.gui_sw_progress.visible and not g._sw_results.visible
    lab.start_sweep([{"name": "mu", "logspace": {"start": 0.1, "stop": 10, "num": 3}}], seeds=2)
    assert lab.wait_sweep(120)
    lab.flush()
    assert g.gui_sw_line.visible and g.gui_sw_progress.visible and g._sw_results.visible
    x, med, lo, hi = g.gui_sw_line.data
    assert np.allclose(x, [-1.0, 0.0, 1.0]) and np.all(lo <= med) and np.all(med <= hi)   # log10 of the values
    assert [a["label"] for a in g.gui_sw_line.axes] == ["log₁₀ μ", "success rate"]      # (it said "x")
    assert "Sweep done** · 3/3 cells" in g.gui_sw_status.content
    assert g.gui_sw_cells[0].visible and tuple(g.gui_sw_cells[0].options) == ("0.1", "1", "10")
    assert g.gui_sw_cells[0].label == "μ ="               # the row ends with the buttons' axis
    lab.start_sweep([{"name": "mu", "values": [0.5, 2.0]}, {"name": "beta_a", "values": [0.1, 0.4]}], seeds=2)
    assert lab.wait_sweep(120)
    lab.flush()
    assert not g.gui_sw_line.visible and g.gui_sw_map.content.count("/2</td>") == 4
    assert [h.visible for h in g.gui_sw_cells] == [True, True]      # one row per beta_a value
    assert [h.label for h in g.gui_sw_cells] == ["β_a = 0.1, μ =", "β_a = 0.4, μ ="]
    g.gui_sw_metric.value = "J_e, median"
    lab.flush()
    assert "J_e, median: colour from" in g.gui_sw_map.content
    lab.start_sweep([{"name": "mu", "values": [0.5, 2.0]}], seeds=1)    # back to one axis
    assert lab.wait_sweep(120)
    lab.flush()
    assert g.gui_sw_line.visible and [h.visible for h in g.gui_sw_cells] == [True, False]



def test_train_says_where_phase1_starts_when_it_is_not_where_the_robot_is():
    """D12, D14, D16: phase 1 trains from at least 1 m behind the leader and 1.5 m off the path,
    parallel to it, 0.5 m/s faster than the leader; the Run tab's note says so from Train on, with
    where the robot starts, and the message line above the tabs stays empty (a line there moved the
    tabs down at every Train). Reset clears the note. With the paper's start (Variant.literal) there
    is nothing to say."""
    from dataclasses import replace as dc_replace

    from pdhp_lab.app.run import phase1_note
    from pdhp_lab.learn import Variant

    sc = short_scenario(obstacles=((8.0, 0.3, 1.0),), it1=2, it2=2)
    v_r = float(sc.v_r)
    for y in (0.0, -0.4, -1.0, -2.0):
        s = Session(scenario=dc_replace(sc, robot=dc_replace(sc.robot, y=y)), pace="as fast as possible")
        try:
            s.train()
            snap = s.snapshot()
            msg = snap["run_note"]
            assert snap["message"] == ""
            assert s.wait(timeout=60) == "done"
            assert s.snapshot()["run_note"] == msg          # it stays with the run it describes
            off = max(abs(y), 1.5)
            assert msg.startswith(f"Phase 1 trains from 1.00 m behind the leader, {off:.2f} m off the path, "
                                  f"parallel, at {v_r + 0.5:.2f} m/s (D12, D14, D16); "), msg
            assert msg.endswith(f"from the robot: {abs(y):.2f} m off, parallel, at 0.00 m/s."), msg
            s.reset()
            assert s.snapshot()["run_note"] == ""
        finally:
            s.close_session()
    # a robot turned 0.3 rad (17 deg) from the path: phase 1 still trains parallel to it (D16)
    tilted = dc_replace(sc, robot=dc_replace(sc.robot, y=-1.0, theta=0.3))
    msg = phase1_note(tilted)
    assert "1.50 m off the path, parallel, at" in msg, msg
    # (e_y is the robot-frame lateral error: 1 m * cos 0.3 = 0.96 m)
    assert msg.endswith("the robot: 0.96 m off, 17° to the path, at 0.00 m/s."), msg
    assert phase1_note(sc, Variant.literal()) == ""
    assert phase1_note(sc, Variant(phase1_e_v=None, phase1_excite_x=None, phase1_excite=1.0)) == ""   # 1 m off


def test_the_passing_side_arc_and_its_legend_agree():
    """An obstacle passed on the left of a path along +x: the arc lies above it and its arrow
    points along the travel, which goes round the obstacle clockwise, as the legend's ↻ for
    'left' says (it once said ↺, the other way round)."""
    from pdhp_lab.app.overlays import draw_sides
    from pdhp_lab.app.scene import legend_html

    class Scene:
        def __init__(self):
            self.segs = {}

        def remove_by_name(self, name):
            pass

        def add_line_segments(self, name, segs, *a, **k):
            self.segs[name] = np.asarray(segs)

    sc = short_scenario(obstacles=((8.0, 0.0, 1.0), (14.0, 0.0, 1.0)))
    scene = Scene()
    draw_sides(scene, sc, [1.0, -1.0])
    for i, sign in ((0, 1.0), (1, -1.0)):
        o = sc.obstacles[i]
        pts = scene.segs[f"/sides/{i}"][:-2, 0, :2]         # the arc (the last two: the arrow head)
        assert np.all(sign * (pts[:, 1] - o.y) > 0)          # on the side passed
        a, b = pts[0] - (o.x, o.y), pts[-1] - (o.x, o.y)
        turn = a[0] * b[1] - a[1] * b[0]                     # > 0: anticlockwise round the obstacle
        assert pts[-1, 0] > pts[0, 0] and np.sign(turn) == -sign
    assert "left of the path: ↻, right: ↺" in legend_html()


def test_the_clearance_chart_leaves_out_phase_1_of_p_dhp(lab):
    """P-DHP's phase 1 learns the path without the obstacles and drives through them: its
    passes' clearance (about -2 m, under the safe bound) is not plotted, phase 2's is."""
    lab.train()
    assert lab.wait(timeout=60) == "done"
    h = lab.snapshot()["history"]
    n1 = len(h.it1)
    assert n1 > 0 and len(h.it2) > 0 and h.phase1_blind
    assert all(math.isnan(c) for c in h.clearance[:n1])
    assert all(math.isfinite(c) for c in h.clearance[n1:])


def test_an_export_keeps_the_sweeps_status_line(lab):
    """'Downloaded lab-sweep.yaml.' replaced 'Sweep done · 3/3 cells' for good."""
    class Client:
        def __init__(self):
            self.files = []

        def send_file_download(self, name, data, **kw):
            self.files.append((name, data))

    class Ev:
        client = Client()

    lab.start_sweep([{"name": "mu", "values": [0.5, 1.0, 2.0]}], seeds=1)
    assert lab.wait_sweep(120)
    lab.flush()
    assert lab.gui.gui_sw_status.content.startswith("**Sweep done** · 3/3 cells")
    lab.gui._export(Ev, lab.sweep_yaml)
    lab.flush()
    text = lab.gui.gui_sw_status.content
    assert text.startswith("**Sweep done** · 3/3 cells") and text.endswith("Downloaded `lab-sweep.yaml`.")
    assert [n for n, _ in Ev.client.files] == ["lab-sweep.yaml"]
    lab.start_sweep([{"name": "mu", "values": [0.5]}], seeds=1)      # a new sweep: the line is its own
    assert lab.wait_sweep(120)
    lab.flush()
    assert "Downloaded" not in lab.gui.gui_sw_status.content


def test_train_is_disabled_while_a_sweep_runs(lab):
    lab.start_sweep([{"name": "mu", "logspace": {"start": 0.01, "stop": 10, "num": 12}},
                     {"name": "beta_a", "linspace": {"start": 0.1, "stop": 0.4, "num": 20}}], seeds=2)
    lab.flush()
    assert lab.sweep.running and lab.gui.gui_train.disabled
    lab.stop_sweep()
    lab.flush()
    assert not lab.gui.gui_train.disabled


def test_the_compare_note_says_when_no_seed_succeeded():
    from pdhp_lab.app.panel.run import RunPanel
    from pdhp_lab.app.state import Kept

    sc = short_scenario()
    k = Kept("pdhp", np.zeros((2, 2)), {"success": False, "min_clearance_m": -0.1, "path_length_m": 20.0,
                                        "J_e": 1.0, "step_time_us_median": 3.0}, sc, "run", seeds=3, seed=0,
             any_success=False)
    html = RunPanel._compare_html({"pdhp": k}, {"pdhp"}, sc)
    assert "P-DHP: seed 0: none of its 3 seeds succeeded (the bundle shows all)" in html
    assert "first successful" not in html
    html = RunPanel._compare_html({"pdhp": replace(k, any_success=True, seed=2)}, {"pdhp"}, sc)
    assert "P-DHP: seed 2, the first successful of its 3 seeds (the bundle shows all)" in html


def test_a_heatmap_cell_whose_runs_all_diverged_says_so():
    """Its rollout medians are empty (sweep.report leaves diverged runs out): the cell is grey, and
    its tooltip says why, not only that there is no number."""
    from pdhp_lab.app.panel.sweep import heatmap_html
    from pdhp_lab.sweep import parse_spec, summarise_cells

    spec = parse_spec({"name": "t", "base": "single-obstacle", "seeds": 2,
                       "axes": [{"name": "mu", "values": [1.0, 2.0]}]})
    rows = [{"cell": c, "method": "pdhp", "mu": 1.0 + c, "seed": s, "success": c == 0, "diverged": c == 1,
             "collided": False, "min_clearance_m": 0.3 if c == 0 else 23.0, "J_e": 1.0, "path_length_m": 50.0,
             "final_tracking_error_m": 0.0, "phase1_iterations": 5, "phase2_iterations": 5, "error": ""}
            for c in (0, 1) for s in (0, 1)]
    html = heatmap_html(spec, summarise_cells(spec, rows), "min clearance, median [m]", waiting=False)
    assert html.count("every run diverged") == 1 and ">0.3<" in html
