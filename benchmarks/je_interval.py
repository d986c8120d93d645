"""How J_e depends on the reading of its interval K (Section 4.1.2: "K is the time interval in
obstacle avoidance"), for P-DHP and both MPCs on the same closed loops.

usage: python benchmarks/je_interval.py [N_SEEDS] [PRESET[@v_r] ...]

J_e = mean ||e(k)|| over k in K, with K read three ways:
  r_d     some obstacle's centre within r_d of the robot (evaluate.rollout_metrics; the report's
          J_e and the issue's targets)
  ahead   some obstacle within r_d whose centre is in front of the robot (bearing under 90 deg):
          an obstacle still to be passed
  sector  some obstacle detected as Assumption 1 says, within r_d and within the detection
          sector (Params.detect_half_angle_deg, our 75 deg: D16; the paper gives no angle)
One MPC-lc and one MPC-dc closed loop, and the median over P-DHP seeds 0 .. N-1 (default 100),
per preset (default: three-obstacles at 1.0 / 1.3 / 1.6 m/s and single-obstacle). Prints one
JSON line per preset (evaluate.j_e_by_reading). Only the r_d reading is a target; the others
show how much the comparison hangs on the reading (docs/algorithm.md, "What the targets
measure").
"""
import json
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _args import check  # noqa: E402
from phase2_sweep import scenario_at  # noqa: E402

from pdhp_lab.evaluate import J_E_READINGS, j_e_by_reading, simulate  # noqa: E402
from pdhp_lab.learn import Learner  # noqa: E402
from pdhp_lab.mpc import MPCController  # noqa: E402


def main(argv) -> int:
    if (rc := check(argv, __doc__, 0)) is not None:
        return rc
    n = int(argv[0]) if argv else 100
    presets = argv[1:] or ["three-obstacles", "three-obstacles@1.3", "three-obstacles@1.6", "single-obstacle"]
    for pre in presets:
        sc = scenario_at(pre)
        out = {"preset": pre}
        for kind in ("lc", "dc"):
            ro = simulate(sc, MPCController(sc, kind), compiled=False)
            out[f"mpc-{kind}"] = {k: round(float(v[0]), 3) for k, v in j_e_by_reading(sc, ro).items()}
        L = Learner(sc, "pdhp", seeds=range(n))
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        ro = L.result().rollout
        J = j_e_by_reading(sc, ro)
        out["pdhp (median)"] = {k: round(float(np.nanmedian(J[k])), 3) for k in J_E_READINGS}
        print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
