"""The tuning search of CS-based RL with obstacle features: cold, joint and warm starts (D15).

usage: python benchmarks/cs_warm_start.py [N_SEEDS] [PRESET[@v_r]]

N_SEEDS seeds (20 by default) per cell on PRESET (single-obstacle), one line per cell, over the
shaping weight mu_CS (the weight of B_o in CS-based RL's cost, set directly: cs_mu_ratio off) and
the eta_o rate scale cs_rate_scale (eta_o's rate = alpha_a * this), for three schedules:

  cold   one phase from random weights, every weight learning (Variant(cs_warm=False))
  joint  P-DHP's phase 1 first, then the shaped phase with every weight learning, W_a and W_c
         too (not a Variant: the learner's phase-2 constants with the W rates put back)
  warm   P-DHP's phase 1 first, then the shaped phase with W_a, W_c kept (the default, D15)

docs/learner-findings.md quotes the output.
"""
import itertools
import sys
from dataclasses import replace

import numpy as np

from _args import check
from phase2_sweep import scenario_at
from pdhp_lab.learn import Learner, Variant
from pdhp_lab.learn.setup import pack


def run(preset: str, n: int, mode: str, mu: float, scale: float) -> dict:
    sc = scenario_at(preset).with_params(mu=mu)
    V = replace(Variant(), cs_warm=mode != "cold", cs_mu_ratio=False, cs_rate_scale=scale)
    L = Learner(sc, "cs-rl", seeds=range(n), variant=V)
    if mode == "joint":
        L.cv = pack(L.c)                  # phase 2 with the W_a, W_c rates of phase 1
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    ms = L.result().metrics
    ok = [m for m in ms if m["success"]]
    return {"success": len(ok), "collided": sum(m["collided"] for m in ms),
            "diverged": sum(m["diverged"] for m in ms),
            "clearance_med": float(np.median([m["min_clearance_m"] for m in ms])),
            "J_e_med": float(np.median([m["J_e"] for m in ok])) if ok else float("nan")}


def main() -> int:
    if (rc := check(sys.argv[1:], __doc__)) is not None:
        return rc
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    preset = sys.argv[2] if len(sys.argv) > 2 else "single-obstacle"
    for mode, mu, scale in itertools.product(("cold", "joint", "warm"), (1.0, 10.0, 100.0, 300.0, 1000.0, 3000.0),
                                             (0.001, 0.0025, 0.005)):
        r = run(preset, n, mode, mu, scale)
        print(f"{mode:5s} mu_CS {mu:6.0f} cs_rate_scale {scale:6.4f}: success {r['success']:3d}/{n} "
              f"collided {r['collided']:3d} diverged {r['diverged']:3d} clearance median "
              f"{r['clearance_med']:7.3f} m J_e median (successes) {r['J_e_med']:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
