"""The lab's logic through its Python API and viser's (no browser).

Every test runs a real viser server on a free port (port=0) and closes it;
the short scenario (16 m line, one obstacle, 4 + 4 passes of 320 steps)
keeps a full run around a second.
"""
from __future__ import annotations

import json
import math
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import viser

from pdhp_lab.app.files import WeightsFileError
from pdhp_lab.app.lab import MODES, Lab, LabBusy
from pdhp_lab.config import Params
from pdhp_lab.scenario_io import ScenarioError, loads_scenario, parse_scenario
from pdhp_lab.learn import TrainResult

ROOT = Path(__file__).resolve().parents[1]
# the CLI as the console script runs it (``python -m pdhp_lab.cli`` would load cli twice)
CLI = [sys.executable, "-c", "import sys; from pdhp_lab.cli import main; sys.exit(main())"]


def short_scenario(obstacles=((8.0, 0.0, 1.0),), it1=4, it2=4, length=16.0):
    return parse_scenario({
        "name": "short", "description": "test: 16 m line",
        "path": {"type": "line", "start": [0.0, 0.0], "heading_deg": 0.0, "length_m": length},
        "robot": {"radius": 1.0, "x": 0.0, "y": -1.0},
        "obstacles": [{"x": x, "y": y, "radius": r} for x, y, r in obstacles],
        "params": {"max_iter_phase1": it1, "max_iter_phase2": it2},
    })


def port_free(port: int) -> bool:
    """Can a new server listen on the port? (SO_REUSEADDR, as servers do: closed
    connections may linger in TIME_WAIT without holding the port.)"""
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
            s.listen()
        except OSError:
            return False
    return True


@pytest.fixture
def lab():
    lb = Lab(port=0, scenario=short_scenario(), pace="as fast as possible")
    port = lb.port
    yield lb
    lb.close()
    assert port_free(port), "the lab's port is still bound after close()"


def scene_nodes(lb: Lab) -> set[str]:
    lb.flush()
    return set(lb.server.scene._handle_from_node_name)


# ----------------------------------------------------------------- state machine
def test_state_machine_idle_training_paused_done(lab):
    assert lab.state == "idle"
    assert "Phase 1 · iteration 0/4" in lab.status_text()
    lab.set_pace("2 iterations/s")                    # slow enough to catch every state
    lab.train()
    assert lab.state == "training"
    assert lab.wait_iterations(1, timeout=30) >= 1
    lab.pause()
    assert lab.state == "paused"
    assert "Paused · Phase" in lab.status_text()
    time.sleep(0.7)                                   # the pass in flight may finish
    n = lab.iterations_done
    time.sleep(0.8)
    assert lab.iterations_done == n, "iterations advanced while paused"
    lab.resume()
    assert lab.state == "training"
    lab.set_pace("as fast as possible")
    assert lab.wait(timeout=60) == "done"
    res = lab.result
    assert res is not None and res.kind == "training" and len(res.metrics) == 1
    assert {"success", "min_clearance_m", "path_length_m", "J_e", "final_tracking_error_m",
            "step_time_us_median"} <= set(res.metrics[0])
    st = lab.status_text()
    assert re.match(r"Done · Phase 2( · iteration \d+/| converged at \d+/)\d+ · ", st) and "success" in st, st
    # the scene shows the passes, the nominal trajectory and the replay robot
    nodes = scene_nodes(lab)
    assert {"/train/trajectories", "/train/nominal", "/replay/robot"} <= nodes
    # the plots received one point per iteration
    h = lab.history
    assert len(h.it1) + len(h.it2) == lab.iterations_done
    assert len(h.eta) == len(h.it2) and h.it2


@pytest.mark.parametrize("it2, eps2, says", [(30, None, r"Done · Phase 2 converged at (1\d|2\d)/30 · "),
                                            (3, 0.0, r"Done · Phase 2 · iteration 3/3 · ")])
def test_the_done_status_says_whether_the_last_phase_converged_or_reached_its_cap(it2, eps2, says):
    """"Done · Phase 2 · iteration 28/30" beside a full progress bar read as two passes short.
    At the cap the count is full and says it."""
    from pdhp_lab.app.session import Session
    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario("single-obstacle")          # (seed 0 converges in phase 2 at its 28th pass here)
    sc = sc.with_params(max_iter_phase2=it2, **({} if eps2 is None else {"eps2": eps2}))
    s = Session(scenario=sc, pace="as fast as possible")
    try:
        s.train()
        assert s.wait(timeout=120) == "done"
        assert re.match(says, s.status_text()), s.status_text()
    finally:
        s.close_session()


def test_stop_is_prompt_even_at_a_slow_pace(lab):
    lab.set_pace("1 iteration/s")
    lab.train()
    assert lab.wait_iterations(1, timeout=30) >= 1
    t0 = time.perf_counter()
    assert lab.stop() == "stopped"
    assert time.perf_counter() - t0 < 3.0
    assert lab.result is not None and lab.result.status == "stopped"
    assert "Stopped · Phase" in lab.status_text()
    # and a fresh run can start afterwards
    lab.set_pace("as fast as possible")
    lab.train()
    assert lab.wait(timeout=60) == "done"


def test_reset_clears_the_run(lab):
    lab.train()
    assert lab.wait(timeout=60) == "done"
    assert "/train/trajectories" in scene_nodes(lab)
    lab.reset()
    assert lab.state == "idle" and lab.result is None and lab.iterations_done == 0
    nodes = scene_nodes(lab)
    assert "/train/trajectories" not in nodes and "/replay/robot" not in nodes
    assert lab.status_text() == "Ready · Phase 1 · iteration 0/4"
    # the panel forgets it too: no input chart with a dot at 0 and a replay slider of the last
    # run's length, and the charts' line is the first one, not an MPC's
    lab.flush()
    g = lab.gui
    assert not g.gui_av.visible and not g.gui_aw.visible
    assert g.gui_time.max == 1.0 and g.gui_time.value == 0.0 and g.gui_time.disabled
    assert not g.plots._J1.visible and "appear with the first run" in g.plots._note.content
    lab.train()                                   # and a run shows them again
    assert lab.wait(timeout=60) == "done"
    lab.flush()
    assert g.gui_av.visible and g.plots._J1.visible and g.gui_time.max > 1.0


def test_concurrent_train_clicks_start_one_run(lab):
    lab.set_pace("2 iterations/s")
    outcomes = []
    barrier = threading.Barrier(4)

    def click():
        barrier.wait()
        try:
            lab.train()
            outcomes.append("started")
        except LabBusy:
            outcomes.append("refused")

    ts = [threading.Thread(target=click) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert sorted(outcomes) == ["refused"] * 3 + ["started"]
    lab.stop()


def test_pause_resume_refused_when_idle(lab):
    with pytest.raises(LabBusy, match="nothing to pause"):
        lab.pause()
    with pytest.raises(LabBusy, match="nothing to resume"):
        lab.resume()


# ----------------------------------------------------------------- editing
def test_edits_refused_while_training_and_results_marked_stale(lab):
    before = lab.scenario
    lab.set_pace("1 iteration/s")
    lab.train()
    refused = [
        lambda: lab.add_obstacle(12.0, 4.0),
        lambda: lab.move_obstacle(0, 9.0, 1.0),
        lambda: lab.set_obstacle_radius(0, 1.5),
        lambda: lab.delete_obstacle(0),
        lambda: lab.delete_all_obstacles(),
        lambda: lab.set_path_type("arc"),
        lambda: lab.set_path_params(length_m=30.0),
        lambda: lab.set_robot(x=1.0),
        lambda: lab.set_v_r(1.3),
        lambda: lab.load_preset("no-obstacle"),
        lambda: lab.draw_add(3.0, 3.0),
    ]
    for fn in refused:
        with pytest.raises(LabBusy, match="training is running"):
            fn()
    # paused, the refusal says what the status line says ("training is running" read as a bug)
    lab.pause()
    for fn in refused[:3]:
        with pytest.raises(LabBusy, match="refused: training is paused — press Stop"):
            fn()
    with pytest.raises(LabBusy, match="^already training, paused: Resume, Stop or Reset first$"):
        lab.train()
    lab.resume()
    assert lab.scenario == before
    # a slider's number box typed into while training (the GUI handle fires
    # on_update even though the slider is disabled): refused and put back
    lab.gui.gui_rradius.value = 2.0
    lab.flush()
    lab.flush()
    assert lab.gui.gui_rradius.value == pytest.approx(before.robot.radius)
    assert lab.scenario.robot.radius == before.robot.radius
    assert "refused" in lab.message
    # learner parameters may change: they apply to the next run
    lab.set_params(alpha_a=0.3)
    assert lab.scenario.params.alpha_a == 0.3 and "next run" in lab.message
    lab.set_pace("as fast as possible")
    assert lab.wait(timeout=60) == "done"
    assert not lab.stale
    lab.add_obstacle(12.0, 4.0, 0.8)
    assert lab.stale and "stale" in lab.status_text()
    assert lab.selected == 1 and len(lab.scenario.obstacles) == 2


def test_obstacle_editing_and_validation(lab):
    i = lab.add_obstacle(12.0, 3.0, 1.2)
    assert lab.scenario.obstacles[i].radius == 1.2
    lab.move_obstacle(i, 13.0, -3.0)
    lab.set_obstacle_radius(i, 0.9)
    assert lab.scenario.obstacles[i] == type(lab.scenario.obstacles[i])(13.0, -3.0, 0.9)
    nodes = scene_nodes(lab)
    assert {f"/obstacles/{i}", f"/obstacles/{i}/body", f"/obstacles/{i}/safety",
            f"/obstacles/{i}/influence"} <= nodes
    with pytest.raises(ScenarioError, match="overlaps the robot's start"):
        lab.add_obstacle(0.5, -1.0)
    with pytest.raises(ScenarioError, match="radius: must be > 0"):
        lab.set_obstacle_radius(i, -1.0)
    lab.delete_obstacle(i)
    assert len(lab.scenario.obstacles) == 1 and lab.selected is None
    lab.delete_all_obstacles()
    assert lab.scenario.obstacles == ()
    assert not any(n.startswith("/obstacles/") for n in scene_nodes(lab))


def test_scene_click_adds_obstacle_where_the_ray_meets_the_ground(lab):
    class Ev:   # what viser passes to scene.on_click
        client = None
        ray_origin = (10.0, -10.0, 10.0)
        ray_direction = tuple(np.array([0.0, 10.0, -10.0]) / np.sqrt(200.0))

    lab.set_mode(MODES[1])
    lab._on_scene_click(Ev())
    o = lab.scenario.obstacles[-1]
    assert (o.x, o.y) == pytest.approx((10.0, 0.0))
    assert lab.selected == len(lab.scenario.obstacles) - 1
    # clicking inside an existing obstacle selects it instead of adding one
    lab.select_obstacle(None)
    lab._on_scene_click(Ev())
    assert len(lab.scenario.obstacles) == 2 and lab.selected == 1
    # a ray going up never reaches the ground
    Ev.ray_direction = (0.0, 0.0, 1.0)
    lab._on_scene_click(Ev())
    assert len(lab.scenario.obstacles) == 2


def test_draw_path_mode(lab):
    lab.set_mode(MODES[2])
    for x, y in ((0, 0), (10, 4), (20, 0), (30, -4)):
        lab.draw_add(x, y)
    lab.draw_undo()
    assert lab.draft == [(0, 0), (10, 4), (20, 0)]
    assert "/draft/preview" in scene_nodes(lab)
    lab.draw_finish()
    p = lab.scenario.path
    assert p.type == "spline" and p.waypoints == ((0, 0), (10, 4), (20, 0))
    assert lab.mode == MODES[0] and lab.draft == []
    # the robot was put 1 m to the right of the start, along the heading
    _, head, _ = p.sample(np.array([0.0]))
    assert lab.scenario.robot.theta == pytest.approx(head[0])
    assert not any(n.startswith("/draft/") for n in scene_nodes(lab))
    with pytest.raises(ScenarioError, match="at least 2 waypoints"):
        lab.draw_finish()


def test_path_types_and_parameters(lab):
    for kind in ("arc", "sine", "line"):
        lab.set_path_type(kind)
        assert lab.scenario.path.type == kind
    lab.set_path_params(length_m=24.0)
    assert lab.scenario.path.length == pytest.approx(24.0)
    with pytest.raises(ScenarioError, match="no parameter"):
        lab.set_path_params(amplitude=2.0)


def test_parameters_and_reset_to_paper_values(lab):
    lab.set_params(gamma=0.9, Q2=(0.01,) * 5, r_d=8.0)
    lab.set_run_options(method="cs-rl", n_seeds=3)
    lab.flush()
    assert lab.gui.gui_method.value == "CS-based RL"
    assert lab.gui._param_widgets["r_d"].value == 8.0
    lab.reset_params()
    p, paper = lab.scenario.params, Params()
    assert (p.gamma, p.Q2, p.r_d, p.mu_c, p.kappa_bar_o) == (paper.gamma, paper.Q2, paper.r_d,
                                                             paper.mu_c, paper.kappa_bar_o)
    assert lab.method == "pdhp" and lab.n_seeds == 1
    with pytest.raises(ScenarioError):
        lab.set_params(gamma=1.5)


def test_presets_load_and_frame(lab):
    lab.load_preset("three-obstacles")
    assert lab.scenario.name == "three-obstacles" and len(lab.scenario.obstacles) == 3
    lab.flush()
    assert lab.gui.gui_preset.value == "three-obstacles"
    pos = np.asarray(lab.server.initial_camera.position)
    look = np.asarray(lab.server.initial_camera.look_at)
    assert 25 < look[0] < 45 and pos[2] > 20          # the camera looks at the middle, from above
    with pytest.raises(ScenarioError, match="unknown preset"):
        lab.load_preset("nope")


def test_an_upload_that_is_neither_weights_nor_a_scenario_says_so(lab):
    with pytest.raises(ScenarioError, match=r"^notes\.txt: neither a weights file \(\.json, from Export weights\) "
                                            r"nor a scenario \(\.yaml\) the lab can read \(as a scenario: "):
        lab.load_file("notes.txt", b"just some notes")
    with pytest.raises(ScenarioError, match=r"^bad\.yaml: must be a mapping"):     # a .yaml: the scenario's own error
        lab.load_file("bad.yaml", b"just some notes")


def test_loading_a_preset_after_a_run_starts_afresh(lab):
    """The old run's passes were drawn on the old path and round the old obstacles: loading
    another scenario clears them (they stayed, stale, with a bump where no obstacle was)."""
    lab.train()
    assert lab.wait(timeout=60) == "done"
    lab.flush()
    run_nodes = ("/train/trajectories", "/train/nominal", "/replay/robot", "/sides/0")
    assert set(run_nodes) <= scene_nodes(lab)
    lab.load_preset("three-obstacles")
    lab.flush()
    assert lab.result is None and lab.state == "idle" and not lab.snapshot()["stale"]
    left = scene_nodes(lab)
    assert not left & set(run_nodes) and not any(n.startswith("/whatif/") or n.startswith("/compare/")
                                                 for n in left), sorted(left)
    assert lab.snapshot()["history"].it_all == [] and "No results yet" in lab.gui.gui_metrics.content


def test_a_train_started_while_a_preset_loads_is_not_orphaned(lab, monkeypatch):
    """Loading a scenario clears the run in the locked step that checks no run is busy: a Train
    from another callback just after it (a second tab, a quick click) stays the lab's run, and
    Stop stops it (it used to be detached and marked idle while its trainer ran on)."""
    orig = lab._after_edit

    def and_train(kind):
        orig(kind)
        if kind == "scene" and lab.state == "idle":
            lab.set_pace("1 iteration/s")
            lab.train()
    monkeypatch.setattr(lab, "_after_edit", and_train)
    lab.load_preset("single-obstacle")
    assert lab.state == "training"
    assert lab.stop() == "stopped"


def test_a_new_obstacle_radius_must_be_finite_and_positive(lab):
    for bad in (math.inf, math.nan, 0.0, -1.0):
        with pytest.raises(ValueError, match="new obstacle r_o: must be a finite number > 0"):
            lab.set_new_obstacle_radius(bad)


# ----------------------------------------------------------------- several seeds
def test_several_seeds_bundle_and_success_count(lab):
    lab.train(n_seeds=3)
    assert lab.wait(timeout=90) == "done"
    res = lab.result
    assert res.seeds == (0, 1, 2) and len(res.metrics) == 3
    ok = sum(m["success"] for m in res.metrics)
    # the count is the learner's own: the same three seeds trained outside the lab
    from pdhp_lab.learn import Learner
    L = Learner(lab.scenario, "pdhp", seeds=[0, 1, 2])
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    assert [m["success"] for m in res.metrics] == [m["success"] for m in L.result().metrics]
    assert f"success {ok}/3" in lab.status_text()
    assert "/train/bundle" in scene_nodes(lab)
    assert f"success **{ok}/3**" in lab.gui.gui_metrics.content
    # the Compare row is one seed's: the table says which, and what its step time covers
    j = next(k for k, m in enumerate(res.metrics) if m["success"]) if ok else 0
    which = f"seed {j}, the first successful of its 3 seeds" if ok else "seed 0: none of its 3 seeds succeeded"
    assert (f"P-DHP: {which} (the bundle shows all); its step is one step of all 3 robots together."
            ) in lab.gui.gui_compare.content
    # the bundle colours each seed by success: the run's own kept line is not drawn over it ...
    assert "pdhp" in lab.overlay and "/compare/pdhp" not in scene_nodes(lab)
    # ... until an edit makes it a result of another scene, drawn stale for comparison
    o = lab.scenario.obstacles[0]
    lab.move_obstacle(0, o.x, o.y + 0.5)
    assert "/compare/pdhp" in scene_nodes(lab)


# ----------------------------------------------------------------- files
def test_weights_export_import_round_trip(lab):
    lab.train()
    assert lab.wait(timeout=60) == "done"
    trained = lab.result.metrics[0]
    name, text = lab.export_weights()
    assert name.endswith(".json")
    doc = json.loads(text)
    assert doc["method"] == "pdhp" and doc["scenario"]["name"] == "short"
    msg = lab.load_file(name, text.encode())
    assert msg.startswith(f"Evaluated {name} (P-DHP) on 'short', the scene it was trained on: ")
    ev = lab.result
    assert ev.kind == "upload" and ev.source == name and ev.trained_on == ""
    lab.flush()
    assert "P-DHP <i>uploaded</i>" in lab.gui.gui_compare.content and "what-if" not in lab.gui.gui_compare.content
    # the passes the file records are the metrics table's iterations (they showed "–, –")
    assert (ev.metrics[0]["phase1_iterations"], ev.metrics[0]["phase2_iterations"]) == \
        (trained["phase1_iterations"], trained["phase2_iterations"])
    # the same deployed policy on the same scenario: the same rollout
    assert ev.metrics[0]["min_clearance_m"] == pytest.approx(trained["min_clearance_m"], rel=1e-9)
    assert ev.metrics[0]["path_length_m"] == pytest.approx(trained["path_length_m"], rel=1e-9)
    assert ev.metrics[0]["success"] == trained["success"]
    # the charts show the training the file records (Fig. 4, 6), and the status line says so
    h = lab.snapshot()["history"]
    assert h.J1 == trained["J_r1"] and h.J2 == trained["J_r2"] and len(h.J2) > 0
    assert [list(e) for e in h.eta] == [np.ravel(e[0]).tolist() for e in trained["eta_per_iteration"]]
    lab.flush()
    J2_chart = lab.gui.plots._J2.data
    assert np.asarray(J2_chart[1]).tolist() == trained["J_r2"]
    assert lab.status_text().startswith(
        f"Uploaded policy evaluated · trained in {len(h.J1)} + {len(h.J2)} passes (phase 1 + 2) · success ")
    # and it can be exported again
    assert json.loads(lab.export_weights()[1])["weights"] == doc["weights"]
    # on an edited scene: a what-if, and the status line, the message and the metrics say so
    o = lab.scenario.obstacles[0]
    lab.move_obstacle(0, o.x, o.y + 0.9)
    msg = lab.load_file(name, text.encode())
    assert msg.startswith(f"Evaluated {name} (P-DHP) as a what-if: trained on 'short', deployed on this "
                          "scene, which differs from it: ")
    assert lab.result.trained_on == "short"
    assert lab.status_text().startswith("Uploaded policy (trained on short) deployed on this scene · trained in ")
    lab.flush()
    assert f"**Uploaded {name}** (trained on short: a what-if on this scene) · P-DHP" in lab.gui.gui_metrics.content
    # ... and so does its Compare row, which is now this scene's P-DHP row: a foreign policy is not
    # passed off as a P-DHP trained here
    assert "P-DHP <i>what-if: trained on 'short'</i>" in lab.gui.gui_compare.content
    assert lab.kept["pdhp"].trained_on == "short"
    lab.move_obstacle(0, o.x, o.y)
    # a file without the record: said so, no charts
    lab.load_file("bare.json", json.dumps({**doc, "metrics": {}}).encode())
    assert "no training record in the file" in lab.status_text() and lab.snapshot()["history"].J1 == []


def test_export_before_training_is_refused(lab):
    with pytest.raises(LabBusy, match="no weights yet"):
        lab.export_weights()


def test_bad_uploads_have_clear_messages(lab):
    with pytest.raises(WeightsFileError, match=r"bad\.json: not valid JSON at line 1"):
        lab.load_file("bad.json", b"{not json")
    with pytest.raises(WeightsFileError, match="not a pdhp-lab weights file"):
        lab.load_file("other.json", b'{"a": 1}')
    with pytest.raises(ScenarioError, match="bad.yaml"):
        lab.load_file("bad.yaml", b"path: {type: zigzag}\n")
    with pytest.raises(ValueError, match="empty file"):
        lab.load_file("x", b"")
    assert lab.state == "idle"


def test_scenario_yaml_round_trip(lab):
    lab.add_obstacle(12.0, 3.0, 0.8)
    name, text = lab.scenario_yaml()
    assert name == "short.yaml"
    sc = loads_scenario(text.encode(), name)
    assert sc == lab.scenario
    lab.delete_all_obstacles()
    lab.load_file(name, text.encode())
    assert lab.scenario == sc


def test_snapshot_html_is_self_contained(lab):
    lab.train()
    assert lab.wait(timeout=60) == "done"
    ports_before = {t.name for t in threading.enumerate()}
    html = lab.snapshot_html()
    assert html.lstrip().lower().startswith("<!doctype html") and "__VISER_EMBED_DATA__" in html
    # nothing the page loads from elsewhere: every resource a tag names is inline (data:)
    tags = re.findall(r"<(?:script|link|img|iframe|source|embed|object)\b[^>]*>", html, re.I)
    assert tags
    for tag in tags:
        for url in re.findall(r"\s(?:src|href|data)\s*=\s*[\"']?([^\"'\s>]*)", tag, re.I):
            assert url.startswith("data:"), tag[:200]
    for style in re.findall(r"<style\b.*?</style>", html, re.I | re.S):
        assert not re.search(r"url\(\s*[\"']?(?:https?:)?//", style), style[:200]
        assert not re.search(r"@import\s+(?:url\()?\s*[\"']?(?:https?:)?//", style), style[:200]
    assert len(html) > 100_000
    time.sleep(0.2)
    assert {t.name for t in threading.enumerate()} - ports_before == set()


# ----------------------------------------------------------------- errors
class _BrokenLearner:
    def __init__(self, *a, **k):
        raise FloatingPointError("weights exploded")


class _DivergingLearner:
    """Two passes, seed 1 diverges in the second."""

    def __init__(self, sc, method="pdhp", seeds=(0,), keep=None):
        self.sc, self.method, self.seeds = sc, method, tuple(seeds)
        self.variant = None      # (the Trainer records the learner variant in the result)

    def phases(self):
        return [1]

    def max_iterations(self, phase):
        return 2

    def iterate(self, phase, poll):
        from pdhp_lab.learn import PassResult

        N, K = len(self.seeds), 10
        for it in (1, 2):
            poll()
            q = np.zeros((K + 1, N, 2))
            q[:, :, 0] = np.linspace(0, 16, K + 1)[:, None]
            yield it, PassResult(J=np.ones(N), q=q, q_nominal=None, eta=None,
                                 clearance=np.full(N, 3.0), diverged=np.array([False, it == 2]))

    def result(self, status):
        return TrainResult(status=status, method=self.method, seeds=self.seeds,
                           metrics=[{"success": False, "diverged": j == 1} for j in range(len(self.seeds))],
                           weights=[], rollout=None)


def test_training_error_is_shown_and_server_stays_usable(lab, monkeypatch):
    import pdhp_lab.learn.trainer as learner_mod

    monkeypatch.setattr(learner_mod, "Learner", _BrokenLearner)
    lab.train()
    assert lab.wait(timeout=10) == "error"
    assert "weights exploded" in lab.message
    assert lab.status_text().startswith("Error · Phase 1")
    lab.flush()
    assert "weights exploded" in lab.gui.gui_message.content and lab.gui.gui_message.visible
    monkeypatch.undo()
    lab.train()
    assert lab.wait(timeout=60) == "done"


def test_divergence_is_reported(lab, monkeypatch):
    import pdhp_lab.learn.trainer as learner_mod

    monkeypatch.setattr(learner_mod, "Learner", _DivergingLearner)
    lab.train(n_seeds=2)
    assert lab.wait(timeout=10) == "done"
    lab.flush()
    assert "Diverged: seed 1 (phase 1, iteration 2)" in lab.gui.gui_message.content
    assert "/replay/robot" not in scene_nodes(lab)      # no rollout: no replay, no crash


class _DivergingWildLearner(_DivergingLearner):
    """As _DivergingLearner, the diverged seed's J and clearance gone wild; both phases."""

    def phases(self):
        return [1, 2]

    def iterate(self, phase, poll):
        for it, pr in super().iterate(phase, poll):
            if pr.diverged[1]:
                pr.J[1], pr.clearance[1] = 1e12, -np.inf
            yield it, pr


def test_several_seeds_note_and_curves_over_the_seeds_not_diverged(lab, monkeypatch):
    import pdhp_lab.learn.trainer as learner_mod

    lab.flush()
    assert not lab.gui.gui_seeds_note.visible                      # nothing run yet
    monkeypatch.setattr(learner_mod, "Learner", _DivergingWildLearner)
    lab.train(n_seeds=2)
    assert lab.wait(timeout=10) == "done"
    lab.flush()
    h = lab.history
    assert h.J1 == [1.0, 1.0] and h.J2 == [1.0, 1.0]              # seed 1 left out once it diverged
    # (phase 1's clearance is not plotted: P-DHP's phase 1 learns the path without the obstacles)
    assert [c for c in h.clearance[2:]] == [3.0, 3.0] and all(math.isnan(c) for c in h.clearance[:2])
    note = lab.gui.gui_seeds_note
    assert note.visible and "2 seeds (0–1): the scene draws the passes of seed 0" in note.content
    lab.reset()
    lab.flush()
    assert not lab.gui.gui_seeds_note.visible


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_every_seed_diverging_is_explained_and_drawn_without_inf(lab):
    """The real learner with wild learning rates: a message that says what to change,
    no inf/NaN vertex sent to the browser (viser would warn on the float32 cast)."""
    lab.set_params(alpha_c=10.0, alpha_a=10.0, init_scale=5.0)
    lab.train(n_seeds=2)
    assert lab.wait(timeout=60) == "done"
    lab.flush()
    msg = lab.gui.gui_message.content
    assert "Diverged: every seed (phase 1, iteration 1)" in msg and "learning rates" in msg
    assert "the others continue" not in msg
    for name in ("/train/trajectories", "/train/bundle", "/replay/trace"):
        h = lab.server.scene._handle_from_node_name.get(name)
        if h is not None:
            assert np.all(np.isfinite(np.asarray(h.points)))
    lab.set_params(alpha_c=0.1, alpha_a=0.1, init_scale=0.1)
    lab.train()
    assert lab.wait(timeout=60) == "done"
    lab.flush()
    assert "Diverged" not in lab.gui.gui_message.content


def test_metrics_panel_with_more_seeds_than_columns_summarises_all_of_them():
    from pdhp_lab.app.gui import LabGui
    from pdhp_lab.app.lab import Evaluation

    ms = [{"success": j != 5, "collided": j == 5, "diverged": False, "min_clearance_m": 1.0 - 0.1 * j,
           "J_e": 2.0, "final_tracking_error_m": 0.01 * (j + 1), "path_length_m": 50.0} for j in range(6)]
    ms[4] = {"success": False, "collided": False, "diverged": True, "min_clearance_m": -9.0, "J_e": 0.0,
             "final_tracking_error_m": 20.0, "path_length_m": 0.0}
    md = LabGui._metrics_md(Evaluation("training", "done", "pdhp", tuple(range(10, 16)), ms, [], None), False)
    assert "seed 13 |" in md and "seed 14" not in md.split("\n\n")[1]       # four seed columns
    assert "compute / step (all 6 robots)" in md
    tail = md.split("\n")[-1]
    assert "The table shows seeds 10, 11, 12, 13 of 6" in tail
    assert "success 4/6, collisions 1, diverged 1" in tail
    # a diverged seed's rollout does not count in the clearance, J_e and error summaries
    assert "min clearance 0.5 m" in tail and "worst final error 0.06 m" in tail


# ----------------------------------------------------------------- clients
def _raw_client(url: str):
    """A minimal viser client: a websocket that reports a camera (viser counts a
    client as connected from its first camera message)."""
    import msgspec
    from viser import _messages
    from websockets.sync.client import connect

    c = connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
    cam = _messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 30.0), fov=0.9, near=0.01, far=1000.0,
        image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))
    c.send(msgspec.msgpack.encode(cam.as_serializable_dict()))
    return c


def test_several_clients_at_once(lab):
    url = lab.url.replace("http://", "ws://")
    conns = [_raw_client(url) for _ in range(3)]
    try:
        t_end = time.monotonic() + 5
        while len(lab.server.get_clients()) < 3 and time.monotonic() < t_end:
            time.sleep(0.02)
        assert len(lab.server.get_clients()) == 3
        # each gets the full initial state, then the live updates of one run
        got = [0, 0, 0]
        for k, c in enumerate(conns):
            while True:
                try:
                    got[k] += len(c.recv(timeout=0.3))
                except TimeoutError:
                    break
        assert min(got) > 10_000
        lab.train()
        assert lab.wait(timeout=60) == "done"
        for k, c in enumerate(conns):
            n = 0
            while True:
                try:
                    n += len(c.recv(timeout=0.3))
                except TimeoutError:
                    break
            assert n > 1000, f"client {k} received no run updates"
    finally:
        for c in conns:
            c.close()
    t_end = time.monotonic() + 5
    while lab.server.get_clients() and time.monotonic() < t_end:
        time.sleep(0.02)
    assert not lab.server.get_clients()
    lab.reset()
    assert lab.state == "idle"


# ----------------------------------------------------------------- serve()
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_serve(port: int, env=None) -> subprocess.Popen:
    """``pdhp-lab serve`` on ``port`` (no-obstacle preset); returns once it printed its URL."""
    proc = subprocess.Popen(CLI + ["serve", "--port", str(port), "--preset", "no-obstacle"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    line = ""
    t_end = time.monotonic() + 30
    while "lab running at" not in line and time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
    if f"http://127.0.0.1:{port}" not in line:
        proc.kill()
        proc.wait()
        raise AssertionError(f"serve did not print its URL; last line: {line!r}")
    return proc


def test_serve_prints_url_and_stops_cleanly_on_sigterm():
    port = _free_port()
    proc = start_serve(port)
    try:
        import urllib.request

        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(4000).lower()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert port_free(port)


def test_serve_refuses_a_busy_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(CLI + ["serve", "--port", str(port)],
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert f"port {port} on 127.0.0.1 is already in use" in r.stderr
    assert "Traceback" not in r.stderr


def test_train_while_the_kernels_compile_says_so_in_the_status_line(lab, monkeypatch):
    """`pdhp-lab serve` compiles (first start) or loads the kernels in a background thread; a Train
    pressed before that finishes says "compiling the learner (first start only)…", then the run
    goes on as usual."""
    import pdhp_lab.learn as learn
    import pdhp_lab.learn.trainer as trainer_mod

    release = threading.Event()

    class _Compiling(_DivergingLearner):
        def iterate(self, phase, poll):
            release.wait(10)            # the kernels are still compiling
            yield from super().iterate(phase, poll)

    warm = {"on": True}
    monkeypatch.setattr(learn, "warming", lambda: warm["on"])
    monkeypatch.setattr(trainer_mod, "Learner", _Compiling)
    lab.train(n_seeds=2)
    assert lab.status_text() == "Training · compiling the learner (first start only)…"
    lab.flush()
    assert "compiling the learner (first start only)" in lab.gui.gui_status.content
    warm["on"] = False
    release.set()
    assert lab.wait(timeout=10) == "done"
    assert "compiling" not in lab.status_text() and "Phase 1 · iteration 2/2" in lab.status_text()


def test_serve_starts_the_kernel_warm_up(monkeypatch):
    """serve() warms the kernels in a background thread before the lab opens."""
    import pdhp_lab.app as app
    import pdhp_lab.learn as learn
    from pdhp_lab.app import lab as lab_mod

    calls = []
    monkeypatch.setattr(learn, "warm_in_background", lambda: calls.append("warm"))

    class _Lab:
        def __init__(self, **kw):
            calls.append("lab")
            self.url = self.token_url = "http://127.0.0.1:0"

        def close(self):
            pass

    monkeypatch.setattr(lab_mod, "Lab", _Lab)
    stop = threading.Timer(0.3, lambda: signal.raise_signal(signal.SIGINT))
    stop.start()
    try:
        assert app.serve(port=0) == 0
    finally:
        stop.cancel()
    assert calls[:2] == ["warm", "lab"]


def test_a_refusal_leaves_the_message_line_once_the_user_acts_on_it(lab):
    """A refused command's message stayed up after the next command succeeded (a sweep refused for
    a log axis from 0, then run from 0.1: "Sweep done" under the old refusal). A command that
    succeeds now takes the refusal off; one that says something of its own keeps its message."""
    from types import SimpleNamespace

    from pdhp_lab.errors import LabBusy

    ev = SimpleNamespace(client=None)
    def refused():
        raise LabBusy("not now")
    lab.gui._call(ev, refused)
    assert (lab.message, lab.snapshot()["message_level"]) == ("not now", "warning")
    lab.gui._call(ev, refused)                    # refused again: still said
    assert lab.message == "not now"
    lab.gui._call(ev, lambda: None)
    assert lab.message == ""
    lab.gui._call(ev, refused)
    lab.gui._call(ev, lambda: lab.show_message("Loaded something."))
    assert lab.message == "Loaded something."
    lab.gui._call(ev, lambda: None)               # (no refusal left to take off)
    assert lab.message == "Loaded something."
    # an input that applies takes it off too
    lab.gui._call(ev, refused)
    lab.gui._input(SimpleNamespace(client=None, target=None), lambda: None)
    assert lab.message == ""


def test_a_run_of_no_passes_says_so_above_the_charts():
    """0 passes in both phases: the charts' line said they "appear with the first run" after that run."""
    from pdhp_lab.app.plots import FIRST_RUN_NOTE, NO_PASSES_NOTE, RunHistory, _note_for

    none = short_scenario(it1=0, it2=0)
    assert _note_for(RunHistory.for_run("pdhp", none)) == NO_PASSES_NOTE
    assert _note_for(RunHistory.for_run("pdhp", short_scenario(it1=0, it2=2))) == FIRST_RUN_NOTE
    assert _note_for(RunHistory()) == FIRST_RUN_NOTE


def test_a_diverged_trainings_weights_replay_without_overflow(tmp_path):
    """Its W_a is ~1e288 and the replay's input arrows were ~1e279 m long: cast to float32 for the
    page they overflowed to inf ("overflow encountered in cast"), and three.js failed on their
    bounding sphere (NaN). The arrows keep their direction at ARROW_MAX_M."""
    import warnings
    from dataclasses import replace

    from pdhp_lab import cli
    from pdhp_lab.scenario_io import save_scenario

    sc = short_scenario(it1=2, it2=2)
    far = replace(sc, robot=replace(sc.robot, x=-6.0))          # diverges in phase 1 (warned of)
    save_scenario(far, tmp_path / "far.yaml")
    assert cli.main(["train", str(tmp_path / "far.yaml"), "--out", str(tmp_path / "t"), "--quiet"]) == 0
    doc = json.loads((tmp_path / "t" / "weights" / "seed-0.json").read_text())
    assert doc["metrics"]["diverged"] and np.abs(np.array(doc["weights"]["W_a"])).max() > 1e100
    lb = Lab(port=0, scenario=far, pace="as fast as possible")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            msg = lb.load_file("seed-0.json", (tmp_path / "t" / "weights" / "seed-0.json").read_bytes())
            assert "the training of these weights diverged" in msg
            lb.flush()
            for t in (0.5, 1.0, 2.0):
                lb.replay_seek(t)
                lb.flush()
        assert lb.snapshot()["message_level"] != "error", lb.message
    finally:
        lb.close()
