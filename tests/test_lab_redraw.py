"""The lab re-sends a 3D drawing only when what it shows changed (renderer._already_drawn).

Every 3D update makes the browser render for 250 ms, which a software-rendered
browser pays in CPU the trainer then lacks (docs/lab-performance.md).
"""
from __future__ import annotations

import pytest

from pdhp_lab.app import scene as draw
from pdhp_lab.app.lab import Lab

from test_app import short_scenario


@pytest.fixture
def counted(monkeypatch):
    calls = {"obstacles": 0, "static": 0, "path": 0, "robot": 0, "traj": 0}

    def wrap(name, key):
        f = getattr(draw, name)

        def g(*a, **k):
            calls[key] += 1
            return f(*a, **k)
        monkeypatch.setattr(draw, name, g)      # (the renderer calls draw.<name> at run time)
    wrap("draw_obstacles", "obstacles")
    wrap("draw_static", "static")            # the ground grid
    wrap("draw_path", "path")
    wrap("draw_robot", "robot")
    wrap("draw_trajectories", "traj")
    lab = Lab(port=0, scenario=short_scenario(), pace="as fast as possible")
    lab.flush()
    yield lab, calls
    lab.close()


def test_train_and_reset_do_not_resend_unchanged_obstacles(counted):
    lab, calls = counted
    assert calls["obstacles"] == 1 and calls["static"] == 1
    lab.train()
    assert lab.wait(timeout=60) == "done"
    lab.flush()
    lab.reset()
    lab.flush()
    assert calls["obstacles"] == 1            # nothing selected: locking changes nothing drawn
    assert calls["traj"] >= 2                 # the passes were drawn, then removed by Reset
    n = calls["traj"]
    lab.reset()
    lab.flush()
    assert calls["traj"] == n                 # already empty: not re-sent


def test_a_selected_obstacle_is_redrawn_locked_and_a_move_only_moves_its_gizmo(counted):
    lab, calls = counted
    lab.select_obstacle(0)
    lab.flush()
    k = calls["obstacles"]
    lab.set_pace("2 iterations/s")
    lab.train()
    lab.wait_iterations(1, timeout=30)
    lab.flush()
    assert calls["obstacles"] == k + 1        # its gizmo is locked while training
    lab.stop()
    lab.flush()
    assert calls["obstacles"] == k + 2        # and unlocked again
    drawn = {n: calls[n] for n in ("static", "path", "robot")}
    lab.move_obstacle(0, 9.0, 0.5)
    lab.flush()
    # a move re-sends nothing but the gizmo's position: no obstacle, grid, path or robot redraw
    assert calls["obstacles"] == k + 2
    assert {n: calls[n] for n in ("static", "path", "robot")} == drawn
    assert tuple(lab._obstacle_handles[0].position) == (9.0, 0.5, 0.0)
    lab.set_obstacle_radius(0, 1.7)           # a new radius changes the rings: redrawn
    lab.flush()
    assert calls["obstacles"] == k + 3


def test_a_parameter_change_does_not_redraw_the_ground_path_and_robot(counted):
    lab, calls = counted
    assert (calls["static"], calls["path"], calls["robot"], calls["obstacles"]) == (1, 1, 1, 1)
    lab.set_params(alpha_a=0.3, mu=2.0)
    lab.flush()
    assert (calls["static"], calls["path"], calls["robot"], calls["obstacles"]) == (1, 1, 1, 1)
    lab.set_params(r_d=7.5)                    # the detection sector and influence rings change
    lab.flush()
    assert (calls["static"], calls["path"], calls["robot"], calls["obstacles"]) == (1, 1, 2, 2)
    lab.set_robot(theta=0.2)                   # only the robot's drawing changes
    lab.flush()
    assert (calls["static"], calls["path"], calls["robot"], calls["obstacles"]) == (1, 1, 3, 2)


def test_the_charts_come_with_the_first_run_and_follow_a_new_run_of_the_same_version():
    """A short run may finish between two frames of the view, so its history can reach the
    version the charts last showed of the previous run: the new data must still be drawn."""
    from contextlib import nullcontext
    from types import SimpleNamespace

    from pdhp_lab.app.plots import Plots, RunHistory

    made = []

    class FakeGui:
        def add_uplot(self, data, series, **kw):
            made.append(kw["title"])
            return SimpleNamespace(data=data, visible=True, title=kw["title"], scales=kw.get("scales"))

        def add_markdown(self, content, **kw):
            return SimpleNamespace(content=content, visible=True)

    plots = Plots(FakeGui(), nullcontext())
    plots.update(RunHistory())              # no run yet: no charts, the note says they come
    assert made == [] and plots._note.visible
    a, b = RunHistory(it1=[1, 2], J1=[5.0, 4.0], version=2), RunHistory(it1=[1, 2], J1=[9.0, 7.0], version=2)
    plots.update(a)
    assert len(made) == 4 and not plots._note.visible
    assert plots._J1.data[1].tolist() == [5.0, 4.0]
    # a y range with room above the data (uPlot's own clipped the top tick's label), its ends on a
    # round step of about a third of the span (0.5 here), a quarter step above the top one
    lo, hi = plots._J1.scales["y"]["range"]
    assert lo == pytest.approx(4.0) and hi == pytest.approx(5.125) and plots._J1.scales["y"]["auto"] is False
    from pdhp_lab.app.plots import nice_ceil
    assert [nice_ceil(v) for v in (0.333, 2079.0, 3.0, 6.0, 0.0)] == [0.5, 2500.0, 5.0, 10.0, 0.0]
    plots.update(b)
    assert plots._J1.data[1].tolist() == [9.0, 7.0]
    plots._J1.data = None
    plots.update(b)                      # unchanged: nothing re-sent
    assert plots._J1.data is None
    # a history with phase 1 only (stopped in phase 1): the phase-2 charts are hidden, not one dot
    # at 0 on a 0-100 axis, and the line says when they come
    assert [c.visible for c in (plots._J1, plots._J2, plots._eta, plots._clr)] == [True, False, False, False]
    plots.update(RunHistory(it1=[1], J1=[3.0], phase1_blind=True, method="pdhp", version=1))
    assert [c.visible for c in (plots._J1, plots._J2, plots._eta, plots._clr)] == [True, False, False, False]
    assert plots._note.visible and plots._note.content == "J_r2, η and the clearance of phase 2 appear with phase 2."
    plots.update(RunHistory())           # a Reset: the charts hide, and the line is the first one again
    assert len(made) == 4 and plots._J1.data[1].tolist() == [0.0]
    assert not plots._J1.visible and plots._note.visible and "appear with the first run" in plots._note.content
    plots.update(RunHistory(method="mpc-lc", empty_note="No learning curves to show (a run of an MPC has none)."))
    assert not plots._J1.visible and plots._note.content.startswith("No learning curves to show (a run of an MPC")
    plots.update(a)                      # a run again: shown again
    assert plots._J1.visible and not plots._note.visible and plots._J1.data[1].tolist() == [5.0, 4.0]
    # CS-based RL's shaped phase has another cost than P-DHP's J_r2: its chart says so
    plots.update(RunHistory(it1=[1], J1=[3.0], it2=[1], J2=[1.2e5], method="cs-rl", version=1))
    assert plots._J2.visible and plots._J2.title.startswith("J_r per iteration of CS-based RL's shaped phase")
    plots.update(a)
    assert plots._J2.title == "J_r2 per iteration (phase 2, Fig. 4)"


def test_the_clearance_is_drawn_only_for_the_passes_that_have_one():
    """Phase 1 learning the path alone has no clearance (nan); the curve used to be drawn through
    those passes with phase 2's first value, a plateau nobody measured. It now starts with phase
    2, on phase 2's iterations as J_r2 and η do; a run whose phase 1 sees the obstacles keeps
    every pass, numbered over both phases."""
    import math

    from types import SimpleNamespace

    import numpy as np

    from pdhp_lab.app.plots import CLR_TITLE, CLR_TITLE_1, CLR_TITLE_ALL, RunHistory, clearance_series

    def run(blind, phases, clearance):          # the history RunHistory.add makes of these passes
        h = RunHistory(phase1_blind=blind)
        counts = {1: 0, 2: 0}
        for ph, c in zip(phases, clearance):
            counts[ph] += 1
            h.add(SimpleNamespace(phase=ph, iteration=counts[ph], diverged=np.zeros(1, bool), mean_J=lambda: 1.0,
                                  eta=None, clearance=np.array([c])))
        return h

    # P-DHP: phase 1 learns the path alone, its passes drive through the obstacles
    h = run(True, [1, 1, 1, 2, 2], [-0.5, -0.5, -0.5, 0.45, 0.3])
    assert [math.isnan(c) for c in h.clearance] == [True, True, True, False, False]
    x, c, title = clearance_series(h)
    assert x.tolist() == [1.0, 2.0] and c.tolist() == [0.45, 0.3] and title == CLR_TITLE
    # a phase 1 among the obstacles, then phase 2 with one pass of no clearance
    h = run(False, [1, 1, 2, 2, 2], [0.9, 0.8, math.inf, 0.45, 0.3])
    x, c, title = clearance_series(h)
    assert x.tolist() == [1.0, 2.0, 4.0, 5.0] and c.tolist() == [0.9, 0.8, 0.45, 0.3] and title == CLR_TITLE_ALL
    # one phase among the obstacles, no phase 2 (it said "phase 1, then 2")
    h = run(False, [1, 1, 1], [0.9, 0.8, 0.7])
    x, c, title = clearance_series(h)
    assert x.tolist() == [1.0, 2.0, 3.0] and c.tolist() == [0.9, 0.8, 0.7] and title == CLR_TITLE_1


@pytest.mark.parametrize("metrics, n1, n2", [
    (None, 0, 0), ({}, 0, 0), ({"J_r1": "x"}, 0, 0), ({"J_r1": [[1, 2], [3]]}, 0, 0),
    ({"J_r1": [3.0, 2.0], "J_r2": [5.0], "eta_per_iteration": [[[1, 2]]]}, 2, 1),   # eta malformed
    ({"J_r1": [3.0, 2.0], "J_r2": [5.0], "clearance_per_iteration": [0.1, 0.2]}, 2, 1),
])
def test_a_weights_files_training_record_is_read_without_raising(metrics, n1, n2):
    """history_from_metrics takes what a file records and skips what it cannot read."""
    import math

    from pdhp_lab.app.plots import history_from_metrics

    h = history_from_metrics(metrics)
    assert (len(h.J1), len(h.J2), len(h.it_all)) == (n1, n2, n1 + n2)
    assert h.eta == [] and all(math.isnan(c) for c in h.clearance)


@pytest.mark.parametrize("preset", ["circle", "single-obstacle", "three-obstacles", "s-curve", "no-obstacle"])
@pytest.mark.parametrize("aspect", [1.0, 16 / 9, 2.6])
def test_the_camera_frames_the_whole_scene_with_its_robot(preset, aspect):
    """Every corner of the scene's bounds, 3 m out (the robot's disc at its start included), lies
    inside the view: the near edge is closer to the camera, so it is the one that limits."""
    import math

    import numpy as np

    from pdhp_lab.scenario_io import resolve_scenario

    sc = resolve_scenario(preset)
    pos, look = draw.camera_pose(sc, aspect=aspect, fov_deg=draw.CAMERA_FOV_DEG)
    f = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    t = math.tan(math.radians(draw.CAMERA_FOV_DEG) / 2)
    lo, hi = draw.scenario_bounds(sc)
    lo, hi = lo - 3.0, hi + 3.0
    for x in (lo[0], hi[0]):
        for y in (lo[1], hi[1]):
            v = np.array([x, y, 0.0]) - pos
            z = v @ f
            assert z > 0 and abs(v @ right) / (z * t * aspect) <= 1.0 and abs(v @ up) / (z * t) <= 1.0, (x, y)
