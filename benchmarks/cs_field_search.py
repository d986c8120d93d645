"""The tuning search of CS-based RL with obstacle features (Variant.cs_features = "field").

usage: python benchmarks/cs_field_search.py [N_SEEDS] [PRESET]

Trains CS-based RL over a grid of the repulsive prior eta_prior, the eta_o rate scale
actor_rate_scale, the shaping weight mu and the actor rate alpha_a (Table I's axis), N_SEEDS
seeds per cell (20 by default) on PRESET (single-obstacle), and prints one line per cell.
docs/learner-findings.md quotes its output.
"""
import itertools
import sys

from _args import check
from phase2_sweep import run


def main() -> int:
    if (rc := check(sys.argv[1:], __doc__)) is not None:
        return rc
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    preset = sys.argv[2] if len(sys.argv) > 2 else "single-obstacle"
    for prior, scale, mu, aa in itertools.product((0.0, 8.0), (0.0025, 0.02, 0.1), (1.0, 2.0),
                                                  (0.05, 0.1, 0.2, 0.4)):
        var = {"cs_features": "field", "cs_warm": False, "cs_mu_ratio": False, "cs_rate_scale": None,
               "eta_prior": prior, "actor_rate_scale": scale}          # the one-phase (cold) learner
        out, _, _ = run(preset, n, var, {"mu": mu, "alpha_a": aa}, method="cs-rl")
        print(f"eta_prior {prior:3.0f} actor_rate_scale {scale:6.4f} mu {mu:3.0f} alpha_a {aa:4.2f}: "
              f"success {out['success']:3d}/{n} collided {out['collided']:3d} diverged {out['diverged']:3d} "
              f"final error < 0.1 m {out['final_err_ok']:3d} clearance median {out['min_clear_med']:7.3f} m "
              f"max |eta - eta(0)| median {out['eta_change_med']:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
