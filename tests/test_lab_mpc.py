"""The MPC baselines in the lab (issue 5, item 2) through its Python API:
Train runs a closed-loop evaluation in the background; Stop and Pause work;
the lab stays responsive; the last result of each method is kept, overlaid
and marked stale after an edit.
"""
from __future__ import annotations

import threading
import time
import urllib.request

import numpy as np
import pytest

from test_app import port_free, scene_nodes, short_scenario

from pdhp_lab.app.lab import Lab, LabBusy


@pytest.fixture
def lab():
    lb = Lab(port=0, scenario=short_scenario(length=10.0, obstacles=((5.0, 0.3, 1.0),)),
             pace="as fast as possible")
    port = lb.port
    yield lb
    lb.close()
    assert port_free(port)


def long_line(lab: Lab, length: float = 60.0) -> None:
    """A scenario whose MPC run lasts long enough to stop it (~10 s)."""
    lab.load_scenario(short_scenario(length=length, obstacles=((length / 3, 0.3, 1.0),
                                                               (2 * length / 3, -0.3, 1.0))))


def test_mpc_train_runs_a_closed_loop_evaluation(lab):
    lab.set_run_options(method="mpc-lc")
    assert lab.status_text() == f"Ready · MPC-lc · step 0/{lab.scenario.steps}"
    seen = []
    lab.train()
    assert lab.state == "training"
    t_end = time.monotonic() + 60
    while lab.state == "training" and time.monotonic() < t_end:
        seen.append(lab.status_text())
        time.sleep(0.05)
    assert lab.wait(timeout=60) == "done"
    assert any("Running · MPC-lc · step 50/200" in s for s in seen), seen[:5]
    st = lab.status_text()
    assert st.startswith("Done · MPC-lc · step 200/200") and "success 1/1" in st
    res = lab.result
    assert res.kind == "mpc" and res.method == "mpc-lc" and res.weights == []
    m = res.metrics[0]
    assert m["solver_failures"] == 0 and m["solves"] == 200
    assert 0 < m["solve_time_ms_median"] < 1000 and m["success"] and m["min_clearance_m"] > 0
    # trajectory, replay and overlay in the scene; metrics panel with the solver rows
    nodes = scene_nodes(lab)
    assert {"/train/mpc", "/compare/mpc-lc", "/replay/robot"} <= nodes
    assert "/train/trajectories" not in nodes
    md = lab.gui.gui_metrics.content
    assert "Closed-loop run" in md and "solver failures | 0 of 200" in md and "median solve time" in md
    assert lab.gui.gui_progress.value == 100.0
    lab.replay_play(True)
    with pytest.raises(LabBusy, match="MPC-lc has no weights"):
        lab.export_weights()


def test_mpc_dc_and_the_method_selector(lab):
    lab.flush()
    lab.gui.gui_method.value = "MPC-dc"       # as the dropdown does
    assert lab.method == "mpc-dc"
    lab.train()
    assert lab.wait(timeout=60) == "done"
    assert lab.result.method == "mpc-dc" and "solve_time_ms_median" in lab.result.metrics[0]
    assert "MPC-dc" in lab.status_text()
    # back to a learner: a normal run, with both kept. (A page shows the lab's state before a
    # pick; set from Python without the flush, the pick could meet a view refresh still drawing
    # a snapshot from before the run, and once found the dropdown already reading "P-DHP".)
    lab.flush()
    lab.gui.gui_method.value = "P-DHP"
    assert lab.method == "pdhp"
    lab.train()
    assert lab.wait(timeout=60) == "done"
    assert set(lab.kept) == {"mpc-dc", "pdhp"}
    assert lab.status_text().startswith("Done · Phase 2 · iteration")


def test_stop_aborts_an_mpc_run_promptly(lab):
    long_line(lab)
    lab.train(method="mpc-lc")
    t_end = time.monotonic() + 30
    while lab._mpc_steps[0] < 50 and time.monotonic() < t_end:
        time.sleep(0.02)
    assert lab._mpc_steps[0] >= 50 and lab.state == "training"
    t0 = time.perf_counter()
    assert lab.stop() == "stopped"
    assert time.perf_counter() - t0 < 1.0, "Stop must act before the next 50-step block"
    assert lab.result is None and "stopped at step" in lab.message
    lab.flush()
    assert lab.gui.gui_metrics.content.startswith("The last run was stopped before it had a result")
    assert lab.status_text().startswith("Stopped · MPC-lc · step")
    assert not [t for t in threading.enumerate() if t.name.startswith("pdhp-lab-trainer") and t.is_alive()]
    assert "mpc-lc" not in lab.kept
    # a new run starts afterwards; Reset during a run stops it too
    lab.train()
    time.sleep(0.3)
    lab.reset()
    assert lab.state == "idle" and lab.result is None


def test_pause_and_resume_an_mpc_run(lab):
    long_line(lab, 20.0)
    lab_started = time.perf_counter()
    lab.train(method="mpc-lc")
    t_end = time.monotonic() + 30
    while lab._mpc_steps[0] < 50 and time.monotonic() < t_end:
        time.sleep(0.02)
    lab.pause()
    assert lab.status_text().startswith("Paused · MPC-lc")
    time.sleep(1.0)             # the block in flight may finish
    k = lab._mpc_steps[0]
    time.sleep(1.0)
    assert lab._mpc_steps[0] == k, "steps advanced while paused"
    lab.resume()
    assert lab.wait(timeout=90) == "done"
    # the elapsed time leaves the time paused out (it counted it: "8.6 s" 2 s after a Resume at
    # 3.6 s); paused for sure: the last 1.0 s before the Resume, when no step advanced
    wall = time.perf_counter() - lab_started
    assert lab._mpc_steps[2] < wall - 1.0 + 0.3, (lab._mpc_steps[2], wall)
    # the replay's note and input charts are an MPC's: no ū or ηφ arrows to explain, its own
    # constraints as the bounds (they were its largest input), and a y range with round ticks
    # inside it (±1.6 × 3 m/s² had its ticks at ±5, outside: only "0" showed)
    lab.flush()
    assert lab.gui.gui_replay_note.content.startswith("The arrow on the robot: the applied input u (black")
    t, a_v, hi_v, lo_v = lab.gui.gui_av.data
    assert np.all(hi_v == 3.0) and np.all(lo_v == -3.0) and np.abs(a_v).max() <= 3.0 + 1e-6
    assert lab.gui.gui_av.scales["y"]["range"] == (-6.0, 6.0)        # 1.2 × 5
    assert np.all(lab.gui.gui_aw.data[2] == 6.0) and lab.gui.gui_aw.scales["y"]["range"] == (-12.0, 12.0)
    assert lab.result.metrics[0]["solves"] == lab.scenario.steps


def test_the_lab_stays_responsive_during_an_mpc_run(lab):
    long_line(lab)
    lab.train(method="mpc-lc")
    time.sleep(0.5)
    worst_http, worst_cmd = 0.0, 0.0
    for _ in range(10):
        t0 = time.perf_counter()
        with urllib.request.urlopen(lab.url + "/", timeout=10) as r:
            r.read(1000)
        worst_http = max(worst_http, time.perf_counter() - t0)
        t0 = time.perf_counter()
        lab.set_params(alpha_a=0.2 + 0.01 * _)     # a parameter change while running
        assert lab.flush(timeout=5)
        worst_cmd = max(worst_cmd, time.perf_counter() - t0)
        time.sleep(0.1)
    assert lab.state == "training"
    lab.stop()
    assert worst_http < 1.0 and worst_cmd < 1.0, (worst_http, worst_cmd)


def test_kept_results_overlay_stale_and_dropped(lab):
    lab.train(method="mpc-lc")
    assert lab.wait(timeout=60) == "done"
    lab.train(method="pdhp")
    assert lab.wait(timeout=60) == "done"
    assert set(lab.kept) == {"mpc-lc", "pdhp"}
    nodes = scene_nodes(lab)
    assert {"/compare/mpc-lc", "/compare/pdhp"} <= nodes
    # distinct colours per method
    cols = {m: tuple(np.asarray(lab.server.scene._handle_from_node_name[f"/compare/{m}"].colors)
                     .reshape(-1, 3)[0]) for m in ("mpc-lc", "pdhp")}
    assert cols["mpc-lc"] != cols["pdhp"]
    # the overlay checkboxes
    assert lab.gui.gui_overlay["pdhp"].value and not lab.gui.gui_overlay["cs-rl"].value
    assert lab.gui.gui_overlay["cs-rl"].disabled and not lab.gui.gui_overlay["mpc-lc"].disabled
    lab.gui.gui_overlay["pdhp"].value = False
    nodes = scene_nodes(lab)
    assert "/compare/pdhp" not in nodes and "/compare/mpc-lc" in nodes
    lab.set_overlay("pdhp", True)
    assert "/compare/pdhp" in scene_nodes(lab)
    html = lab.gui.gui_compare.content
    assert "P-DHP" in html and "MPC-lc" in html and "stale" not in html
    # a Reset keeps them (they are for comparing runs)
    lab.reset()
    assert set(lab.kept) == {"mpc-lc", "pdhp"}
    # an edit: stale, drawn dashed and pale, marked in the table
    lab.move_obstacle(0, 5.0, -0.4)
    assert lab.is_stale("pdhp") and lab.is_stale("mpc-lc")
    lab.flush()
    assert lab.gui.gui_compare.content.count("stale") == 2
    stale_col = tuple(np.asarray(lab.server.scene._handle_from_node_name["/compare/pdhp"].colors)
                      .reshape(-1, 3)[0])
    assert stale_col != cols["pdhp"]
    # undoing the edit makes them current again
    lab.move_obstacle(0, 5.0, 0.3)
    assert not lab.is_stale("pdhp")
    # a new run of one method replaces its entry only
    lab.move_obstacle(0, 5.0, -0.4)
    lab.train(method="mpc-lc")
    assert lab.wait(timeout=60) == "done"
    assert not lab.is_stale("mpc-lc") and lab.is_stale("pdhp")
    # loading another scenario drops the results of other scenarios
    lab.load_preset("no-obstacle")
    assert lab.kept == {}
    assert not any(n.startswith("/compare/") for n in scene_nodes(lab))
    lab.flush()
    assert lab.gui.gui_clear_kept.disabled


def test_mpc_error_is_shown_and_the_lab_stays_usable(lab, monkeypatch):
    import pdhp_lab.mpc as mpc_mod

    class Broken:
        def __init__(self, *a, **k):
            raise RuntimeError("casadi exploded")

    monkeypatch.setattr(mpc_mod, "MPCController", Broken)
    lab.train(method="mpc-dc")
    assert lab.wait(timeout=10) == "error"
    assert "mpc-dc evaluation failed" in lab.message and "casadi exploded" in lab.message
    monkeypatch.undo()
    lab.train(method="pdhp")
    assert lab.wait(timeout=60) == "done"


def test_snapshot_holds_the_mpc_run_and_the_overlay(lab, monkeypatch):
    from pdhp_lab.app import scene as draw

    lab.train(method="mpc-lc")
    assert lab.wait(timeout=60) == "done"
    lab.flush()
    drawn = {}
    for fn in ("draw_compare", "draw_mpc_run"):
        real = getattr(draw, fn)
        monkeypatch.setattr(draw, fn, lambda scene, *a, real=real, fn=fn: (
            drawn.setdefault(fn, set(scene._handle_from_node_name)), real(scene, *a),
            drawn.__setitem__(fn, set(scene._handle_from_node_name)))[1])
    html = lab.snapshot_html()
    assert html.lstrip().lower().startswith("<!doctype html")
    assert "/compare/mpc-lc" in drawn["draw_compare"] and "/train/mpc" in drawn["draw_mpc_run"]
