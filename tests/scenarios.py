"""Small scenarios shared by the learner and trainer tests."""
from __future__ import annotations

from pdhp_lab.config import Obstacle, Robot, Scenario
from pdhp_lab.paths import LinePath


def small(obstacle: bool = True, iters: int = 3) -> Scenario:
    """A 12 m straight path (240 steps) with one obstacle on it: quick to train."""
    obs = (Obstacle(x=6.0, y=0.0, radius=0.5),) if obstacle else ()
    sc = Scenario(name="small", path=LinePath(length_m=12.0), robot=Robot(radius=0.5, y=-0.5),
                  obstacles=obs)
    return sc.with_params(max_iter_phase1=iters, max_iter_phase2=iters, r_d=3.0, delta_bar_o=2.5,
                          delta_o=0.8)
