"""P-DHP with each passing side forced, per obstacle (D1): which sides cost what.

usage: python benchmarks/passing_sides.py PRESET[@v_r] N_SEEDS

Trains N seeds for each of the 2^n side combinations (+1: pass left of the obstacle, seen along
the path; -1: right) by replacing ``learn.setup.side_signs`` and prints one line per combination
with its successes, the lowest clearance and the median J_e and path length.
"""
import itertools
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _args import check  # noqa: E402
import phase2_sweep  # noqa: E402

import pdhp_lab.learn.setup as setup  # noqa: E402


def main(argv) -> int:
    if (rc := check(argv, __doc__, 2)) is not None:
        return rc
    preset, n = argv[0], int(argv[1])
    sc = phase2_sweep.scenario_at(preset)
    n_obs = len(sc.obstacles)
    chosen = setup.side_signs
    try:
        for combo in itertools.product((1.0, -1.0), repeat=n_obs):
            setup.side_signs = lambda sc, q_o, headon=None, c=combo: np.array(c)
            out, _, _ = phase2_sweep.run(preset, n, {})
            print(f"sides {combo}: success {out['success']}/{n}, lowest clearance {out['min_clear_min']:.3f} m, "
                  f"J_e {out['J_e_med']:.3f}, path {out['path_med']:.2f} m", flush=True)
    finally:
        setup.side_signs = chosen
    print("the default chooses", tuple(chosen(sc, np.array([[o.x, o.y] for o in sc.obstacles])).tolist()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
