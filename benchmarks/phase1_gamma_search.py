"""A random search of phase 2's readings around a longer phase-1 horizon (Variant.phase1_gamma).

usage: python benchmarks/phase1_gamma_search.py SEED CELLS [N_SEEDS]

Each cell draws phase1_gamma from {0.97, 0.98, 0.99, 0.995} and the readings that shape the
detour (ubar_fade, eta_prior, critic_margin, hold_margin, gate_hold, side_bias_deg,
feature_scale) from small sets around the defaults, trains N_SEEDS seeds (default 20) on
single-obstacle and on three-obstacles at 1.0 / 1.3 / 1.6 m/s (stopping at the first preset
with a failure), and prints one JSON line: "safe" (every seed succeeds, lowest clearance
>= 0.06 m), "gap" (the largest J_e above our MPC-lc's 1.117 / 1.185 / 1.250), the Variant
fields, and per preset [successes, lowest clearance, J_e median, path median].
docs/learner-findings.md, "MPC-lc with the learner's discount", has what it found.
"""
import json
import random
import sys

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _args import check  # noqa: E402
from phase2_sweep import run  # noqa: E402

PRESETS = ["single-obstacle", "three-obstacles", "three-obstacles@1.3", "three-obstacles@1.6"]
MPC_LC_J_E = {"three-obstacles": 1.117, "three-obstacles@1.3": 1.185, "three-obstacles@1.6": 1.250}
FEATURE_SCALES = [None, (1.5, 1.25, 1.5, 1.5, 2.0), (1.0, 1.0, 1.0, 1.0, 1.0), (1.5, 1.0, 1.25, 1.5, 2.0),
                  (2.0, 1.5, 2.0, 2.0, 2.0)]


def cell(rng: random.Random) -> dict:
    fs = rng.choice(FEATURE_SCALES)
    var = {"phase1_gamma": rng.choice([0.97, 0.98, 0.99, 0.995]),
           "ubar_fade": rng.choice([0.1, 0.2, 0.35, 0.5, 0.7]),
           "eta_prior": rng.choice([3, 4, 5, 6, 7, 8]),
           "critic_margin": rng.choice([1.0, 1.25, 1.5, 1.75, 2.0, 2.5]),
           "hold_margin": rng.choice([0.25, 0.35, 0.5]), "gate_hold": rng.choice([0.1, 0.2, 0.3]),
           "side_bias_deg": rng.choice([60, 70, 80])}
    if fs is not None:
        var["feature_scale"] = fs
    return var


def main(argv) -> int:
    if (rc := check(argv, __doc__, 2)) is not None:
        return rc
    rng = random.Random(int(argv[0]))
    n_cells = int(argv[1])
    N = int(argv[2]) if len(argv) > 2 else 20
    for _ in range(n_cells):
        var = cell(rng)
        res = {}
        for p in PRESETS:
            o, _, _ = run(p, N, var)
            res[p] = [o["success"], round(o["min_clear_min"], 3), round(o["J_e_med"], 3), round(o["path_med"], 2)]
            if o["success"] < N:
                break
        safe = len(res) == len(PRESETS) and all(r[0] == N and r[1] >= 0.06 for r in res.values())
        gap = max(res[p][2] - MPC_LC_J_E[p] for p in MPC_LC_J_E) if len(res) == len(PRESETS) else None
        print(json.dumps({"safe": safe, "gap": gap, "v": var, **res}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
