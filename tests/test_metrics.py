"""evaluate.j_e_by_reading: J_e under the three readings of the paper's interval K, checked on a
hand-made pass by an obstacle whose intervals follow from the geometry in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pdhp_lab.config import Obstacle, Scenario
from pdhp_lab.evaluate import Rollout, j_e_by_reading, rollout_metrics
from pdhp_lab.paths import LinePath


def _straight_pass(obstacles):
    """Robot on y = 0, heading +x, x = 0 .. 20 m in 0.05 m steps; ||e|| = x (e_x = x)."""
    x = np.arange(401) * 0.05
    p = np.zeros((401, 1, 5))
    p[:, 0, 0] = x
    e = np.zeros((401, 1, 5))
    e[:, 0, 0] = x
    sc = Scenario(path=LinePath(length_m=20.0), obstacles=obstacles)
    ro = Rollout(p=p, e=e, u=np.zeros((400, 1, 2)), step_time_s=np.zeros(400), diverged=np.zeros(1, bool))
    return sc, ro, x


def test_the_three_intervals_follow_the_geometry():
    # obstacle 3 m beside the line at x = 10: within r_d = 6 m while |x - 10| <= sqrt(27); ahead
    # while x < 10; in the +-75 deg sector while 10 - x >= 3 / tan(75 deg)
    sc, ro, x = _straight_pass((Obstacle(10.0, 3.0, 0.5),))
    P = sc.params
    assert (P.r_d, P.detect_half_angle_deg) == (6.0, 75.0)
    half = math.sqrt(P.r_d ** 2 - 9.0)
    near = np.abs(x - 10.0) <= half
    expected = {"r_d": x[near].mean(), "ahead": x[near & (x < 10.0)].mean(),
                "sector": x[near & (10.0 - x >= 3.0 / math.tan(math.radians(75.0)))].mean()}
    got = j_e_by_reading(sc, ro)
    for k, v in expected.items():
        assert got[k].shape == (1,)
        assert abs(got[k][0] - v) < 1e-12, (k, got[k], v)
    # the three are different intervals here: ahead and sector end before the obstacle is abeam
    assert got["sector"][0] < got["ahead"][0] < got["r_d"][0]
    # "r_d" is the J_e of rollout_metrics (the report's and the targets')
    assert abs(rollout_metrics(sc, ro)[0]["J_e"] - got["r_d"][0]) < 1e-12


def test_an_empty_interval_is_nan():
    sc, ro, _ = _straight_pass(())
    assert all(np.isnan(v[0]) for v in j_e_by_reading(sc, ro).values())
    # an obstacle beyond r_d of the whole run: every interval empty
    sc, ro, _ = _straight_pass((Obstacle(10.0, 9.0, 0.5),))
    assert all(np.isnan(v[0]) for v in j_e_by_reading(sc, ro).values())


def test_failure_reasons_name_what_the_success_test_found():
    """A robot that never moves (a zero input) on a scene with an obstacle: it neither passes the
    obstacle nor ends near the leader, and the reasons say both; a success has none."""
    import numpy as np

    from pdhp_lab.evaluate import failure_reasons, rollout_metrics, simulate
    from pdhp_lab.scenario_io import resolve_scenario

    class Still:
        def reset(self, n):
            pass

        def __call__(self, k, p, e):
            return np.zeros((len(p), 2))

    sc = resolve_scenario("single-obstacle")
    m = rollout_metrics(sc, simulate(sc, Still(), 1))[0]
    assert m["success"] is False and m["collided"] is False
    why = failure_reasons(m)
    assert why[0] == "did not pass every obstacle"
    assert why[1].startswith(f"final position error {m['final_tracking_error_m']:.3g} m (success needs < 0.1 m)")
    assert len(why) == 2
    assert failure_reasons({**m, "success": True}) == []
    assert failure_reasons({**m, "collided": True, "diverged": True})[:2] == ["diverged", "collided"]


def _drive_to(x_end, obstacles):
    """The robot of _straight_pass stopped at x_end on the 20 m line, with no error left."""
    n = int(round(x_end / 0.05)) + 1
    x = np.arange(n) * 0.05
    p = np.zeros((n, 1, 5))
    p[:, 0, 0] = x
    sc = Scenario(path=LinePath(length_m=20.0), obstacles=obstacles)
    return sc, Rollout(p=p, e=np.zeros((n, 1, 5)), u=np.zeros((n - 1, 1, 2)), step_time_s=np.zeros(n - 1),
                       diverged=np.zeros(1, bool))


def test_an_obstacle_beside_the_end_is_passed_by_reaching_the_end():
    """Its closest path point is the end, which no robot on the path gets beyond: reaching the
    end (within the success tolerance, 0.1 m) passes it. One beside the path before the end is
    passed only beyond it, as before."""
    beside_end = (Obstacle(22.0, 4.0, 0.5),)          # 4.5 m from the end (20, 0), outside the robot's way
    for x_end, passed in ((20.0, True), (19.95, True), (19.85, False), (12.0, False)):
        sc, ro = _drive_to(x_end, beside_end)
        m = rollout_metrics(sc, ro)[0]
        assert m["passed_all_obstacles"] is passed, (x_end, m)
        assert m["success"] is passed, (x_end, m)
    before_end = (Obstacle(19.9, 4.0, 0.5),)          # closest point x = 19.9, not the end
    for x_end, passed in ((20.0, True), (19.85, False)):
        sc, ro = _drive_to(x_end, before_end)
        assert rollout_metrics(sc, ro)[0]["passed_all_obstacles"] is passed, x_end


def test_beside_the_end_means_where_the_leader_stops_up_to_a_step_short_of_the_path_end():
    """The leader stops at K v_r dh, up to one step short of L (here 20.24 m at 0.15 m a step: at
    20.10 m). A robot that tracks it to its last point passes an obstacle beside the path end;
    one short of it by more than the tolerance does not. (A review found the path end used
    here, which no tracker reaches.)"""
    from dataclasses import replace as dc_replace

    from pdhp_lab.evaluate import leader_of

    sc = Scenario(path=LinePath(length_m=20.24), obstacles=(Obstacle(22.24, 4.0, 0.5),), v_r=2.0, dh=0.075)
    lead = leader_of(sc)
    assert lead.s[-1] == pytest.approx(20.10)
    for x_end, passed in ((20.10, True), (20.05, True), (19.95, False)):
        p = np.zeros((2, 1, 5))
        p[:, 0, 0] = (0.0, x_end)
        ro = Rollout(p=p, e=np.zeros((2, 1, 5)), u=np.zeros((1, 1, 2)), step_time_s=np.zeros(1),
                     diverged=np.zeros(1, bool))
        assert rollout_metrics(sc, ro, lead)[0]["passed_all_obstacles"] is passed, x_end
    # a path shorter than the tolerance: a robot that never moves has passed nothing
    short = dc_replace(sc, path=LinePath(length_m=0.16), obstacles=(Obstacle(0.12, 3.0, 0.5),))
    ro = Rollout(p=np.zeros((3, 1, 5)), e=np.zeros((3, 1, 5)), u=np.zeros((2, 1, 2)), step_time_s=np.zeros(2),
                 diverged=np.zeros(1, bool))
    assert rollout_metrics(short, ro)[0]["passed_all_obstacles"] is False


def test_on_a_closed_path_a_robot_back_at_the_start_after_the_loop_is_at_its_end():
    """A full circle ends where it starts: the closest path point of the robot that drove the loop
    is s = 0 as much as s = L. After more than half the loop it is the end; an obstacle beside
    the path halfway round has been passed, and a robot that never moved has passed nothing."""
    from pdhp_lab.paths import ArcPath, closed_path

    R = 10.0 / math.pi                                  # a 20 m circle around (0, R), from (0, 0)
    path = ArcPath(radius=R, angle_deg=360.0)
    assert closed_path(path) and not closed_path(LinePath(length_m=20.0))
    sc = Scenario(path=path, obstacles=(Obstacle(0.0, 2 * R + 3.0, 0.5),))        # 3 m outside, halfway
    t = np.linspace(0.0, 2 * math.pi + 0.03 / R, 401)           # 3 cm past the start: s = 0.03 there
    p = np.zeros((401, 1, 5))
    p[:, 0, 0], p[:, 0, 1] = R * np.sin(t), R - R * np.cos(t)
    ro = Rollout(p=p, e=np.zeros((401, 1, 5)), u=np.zeros((400, 1, 2)), step_time_s=np.zeros(400),
                 diverged=np.zeros(1, bool))
    m = rollout_metrics(sc, ro)[0]
    assert m["path_length_m"] == pytest.approx(20.03, rel=1e-3) and m["passed_all_obstacles"] is True, m
    still = Rollout(p=np.zeros((401, 1, 5)), e=np.zeros((401, 1, 5)), u=np.zeros((400, 1, 2)),
                    step_time_s=np.zeros(400), diverged=np.zeros(1, bool))
    assert rollout_metrics(sc, still)[0]["passed_all_obstacles"] is False
