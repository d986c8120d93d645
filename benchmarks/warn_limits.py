"""Where the learner stops working on the presets: the limits `pdhp-lab check` warns beyond.

usage: python benchmarks/warn_limits.py [N_SEEDS]

Trains N seeds (default 10) of P-DHP on single-obstacle and three-obstacles with the robot
started d = 1.5 ... 3.5 m behind or beside the path's start, with Δh = 0.075 ... 0.2 s, and with
v_r = 2 ... 4 m/s, and prints one line per case ("behind": d m in -x of the path's start, along
which both paths start within 15°; "beside": d m in -y): divergences, collisions and successes.
scenario_io.START_WARN_M, DH_WARN_S and V_R_WARN are set from it (docs/scenario.md, "Warnings").

Measured 2026-12-24 (10 seeds; diverged / successes):
  start behind  2.0 m: 0/10, 8-10/10 (2 collide on three-obstacles)   2.5 m: 2/10, 6-8/10   3.0 m: 4-5/10, 5-6/10
  start beside  2.0 m: 0/10, 10/10     2.5 m: 1/10, 7-9/10   3.0 m: 6/10, 0-4/10
  Δh 0.075 s: 0/10, 10/10   0.1 s: 1/10, 9/10   0.15 s: 8/10, 0-2/10   0.2 s: 10/10, 0/10
  v_r 2.5 m/s: 10/10 on both   3 m/s: three-obstacles 7/10 collide   4 m/s: 10/10 collide there
"""
import sys
from dataclasses import replace

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _args import check  # noqa: E402

from pdhp_lab.learn import Learner  # noqa: E402
from pdhp_lab.scenario_io import resolve_scenario  # noqa: E402


def line(label: str, sc, n: int) -> str:
    m = Learner(sc, "pdhp", seeds=range(n)).train().metrics
    return (f"{sc.name} {label}: diverged {sum(q['diverged'] for q in m)}, collided {sum(q['collided'] for q in m)}, "
            f"success {sum(q['success'] for q in m)} of {n}")


def main(argv) -> int:
    if (rc := check(argv, __doc__)) is not None:
        return rc
    if argv and not argv[0].isdigit():
        print(f"N_SEEDS must be a whole number, got {argv[0]!r}\n(--help for more)", file=sys.stderr)
        return 2
    n = int(argv[0]) if argv else 10
    for preset in ("single-obstacle", "three-obstacles"):
        sc = resolve_scenario(preset)
        x0, y0 = (float(c) for c in sc.path.sample([0.0])[0][0])
        for d in (1.5, 2.0, 2.5, 3.0, 3.5):
            print(line(f"start {d} m behind", replace(sc, robot=replace(sc.robot, x=x0 - d, y=y0)), n), flush=True)
            print(line(f"start {d} m beside", replace(sc, robot=replace(sc.robot, x=x0, y=y0 - d)), n), flush=True)
        for dh in (0.075, 0.1, 0.15, 0.2):
            print(line(f"dh {dh} s", replace(sc, dh=dh), n), flush=True)
        for v_r in (2.0, 2.5, 3.0, 4.0):
            print(line(f"v_r {v_r} m/s", replace(sc, v_r=v_r), n), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
