"""Success counts of P-DHP / CS-based RL over seeds, per preset and Variant.

usage: python benchmarks/phase2_sweep.py PRESET[@v_r] N 'VARIANT_JSON' ['PARAMS_JSON'] [--cs] [--literal]
                                          [--gamma1=G]

  PRESET@1.3  runs the preset at v_r = 1.3 m/s (dataclasses.replace(sc, v_r=1.3))
  VARIANT_JSON  Variant fields overriding the default (or Variant.literal() with --literal)
  PARAMS_JSON   Params overrides, e.g. '{"alpha_a": 0.05}'
  --gamma1=G    phase 1 trains with the discount G instead of Params.gamma (phase 2 keeps it):
                short for the Variant field phase1_gamma (docs/learner-findings.md, "D20")
Prints one JSON line with the counts and a few summary numbers.
"""
import json
import sys
import time
from dataclasses import replace

import numpy as np

from _args import check
from pdhp_lab.learn import Learner, Variant
from pdhp_lab.scenario_io import resolve_scenario


def scenario_at(preset: str):
    """PRESET or PRESET@v_r (the preset at another leader speed [m/s])."""
    name, _, vr = preset.partition("@")
    sc = resolve_scenario(name)
    return replace(sc, v_r=float(vr)) if vr else sc


def run(preset, N, var, params=None, method="pdhp", literal=False, seed0=0, gamma1=None):
    sc = scenario_at(preset)
    if params:
        sc = sc.with_params(**params)
    base = Variant.literal() if literal else Variant()
    V = replace(base, **var)
    if gamma1 is not None:
        V = replace(V, phase1_gamma=gamma1)
    t = time.time()
    L = Learner(sc, method, seeds=range(seed0, seed0 + N), variant=V)
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    ms = L.result().metrics
    out = {
        "preset": preset, "method": method, "N": N, "literal": literal, "variant": var, "params": params or {},
        "success": sum(m["success"] for m in ms), "collided": sum(m["collided"] for m in ms),
        "passed": sum(m["passed_all_obstacles"] for m in ms), "diverged": sum(m["diverged"] for m in ms),
        "final_err_ok": sum(m["final_tracking_error_m"] < 0.1 for m in ms),
        "min_clear_med": float(np.median([m["min_clearance_m"] for m in ms])),
        "min_clear_min": float(np.min([m["min_clearance_m"] for m in ms])),
        "it1_max": int(L.iters[1].max()), "it2_med": float(np.median(L.iters[2])),
        "J_e_med": float(np.median([m["J_e"] for m in ms])),
        "path_med": float(np.median([m["path_length_m"] for m in ms])),
        "u_abs_max": np.round(np.abs(L.result().rollout.u).max(axis=(0, 1)), 2).tolist(),
        "eta_change_med": float(np.median(np.abs(L.eta - L.eta_init).reshape(N, -1).max(1))) if L.n_obs else 0.0,
        "failed_seeds": [m["seed"] for m in ms if not m["success"]][:20],
        "train_s": round(time.time() - t, 1),
    }
    return out, L, ms


if __name__ == "__main__":
    if (rc := check(sys.argv[1:], __doc__, 2)) is not None:
        sys.exit(rc)
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    method = "cs-rl" if "--cs" in sys.argv else "pdhp"
    var = json.loads(args[2]) if len(args) > 2 else {}
    params = json.loads(args[3]) if len(args) > 3 else {}
    g1 = [float(a.split("=", 1)[1]) for a in sys.argv[1:] if a.startswith("--gamma1=")]
    out, _, _ = run(args[0], int(args[1]), var, params, method, "--literal" in sys.argv, gamma1=g1[0] if g1 else None)
    print(json.dumps(out), flush=True)
