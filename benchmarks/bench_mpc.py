"""MPC-lc / MPC-dc: per-step Ipopt solve time and closed-loop metrics, as JSON.

usage: python benchmarks/bench_mpc.py [--steps 200] [--presets] [--box-rule cover|paper]
                                     [--discount G] [--only PRESET[@V],...] [--params JSON]

Without --presets: median per-step solve time of both MPCs over the first
STEPS closed-loop steps of the three-obstacles preset (``mpc.bench_mpc``),
the numbers ``pdhp-lab bench`` reports as mpc_lc_step_ms / mpc_dc_step_ms.

With --presets: also full closed-loop rollouts (evaluate.simulate, the shared
simulator) on every preset with obstacles and on three-obstacles at the
Table II speeds v_r = 1.3 and 1.6 m/s: clearance, path length, J_e, success,
solver failures and solve-time statistics, one JSON object per line.
Runs one rollout at a time in this process (solve times are wall clock and
depend on the machine's load).

--params JSON overrides fields of every preset's Params before the MPCs are built, for instance
'{"R1": [1, 1]}': the stage cost (9) then weighs the input as Q_2 : R_2 do (1 : 1) instead of
Q_1 : R_1 (100 : 1); docs/baselines.md, "Which Q and R".
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from pdhp_lab.evaluate import rollout_metrics, simulate
from pdhp_lab.mpc import MPCConfig, MPCController, bench_mpc
from pdhp_lab.scenario_io import resolve_scenario

PRESETS = [("three-obstacles", None), ("three-obstacles", 1.3), ("three-obstacles", 1.6),
           ("single-obstacle", None), ("s-curve", None), ("circle", None)]


def rollout_row(preset: str, v_r: float | None, kind: str, cfg: MPCConfig,
                params: dict | None = None) -> dict:
    sc = resolve_scenario(preset)
    if v_r is not None:
        sc = dataclasses.replace(sc, v_r=v_r)
    if params:
        sc = sc.with_params(**{k: tuple(v) if isinstance(v, list) else v for k, v in params.items()})
    ctrl = MPCController(sc, kind, cfg)
    t0 = time.perf_counter()
    ro = simulate(sc, ctrl, 1)
    wall = time.perf_counter() - t0
    m = rollout_metrics(sc, ro)[0]
    st = np.asarray(ctrl.solve_times_s) * 1e3
    return {
        "preset": preset, "v_r": sc.v_r, "method": ctrl.name, "box_rule": cfg.box_rule,
        "min_clearance_m": m["min_clearance_m"], "collided": m["collided"],
        "path_length_m": m["path_length_m"], "J_e": m["J_e"],
        "final_tracking_error_m": m["final_tracking_error_m"], "success": m["success"],
        "failures": ctrl.failures, "steps": int(len(st)),
        "slack_max_m": float(max(ctrl.slack_max, default=0.0)),
        "solve_ms_median": float(np.median(st)), "solve_ms_mean": float(st.mean()),
        "solve_ms_p95": float(np.percentile(st, 95)), "solve_ms_max": float(st.max()),
        "max_abs_u": np.abs(ro.u).max(axis=(0, 1)).tolist(), "wall_s": wall,
        "final_position_m": ro.q[-1, 0].tolist(), "params": params or {},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="steps of the solve-time benchmark (default 200)")
    ap.add_argument("--presets", action="store_true", help="also full rollouts on the presets")
    ap.add_argument("--box-rule", choices=["cover", "paper"], default="cover", help="MPC-dc boxes")
    ap.add_argument("--discount", type=float, default=1.0,
                    help="gamma of the horizon's stage costs (default 1; 0.95 is the learner's, a diagnostic)")
    ap.add_argument("--only", default=None, help="with --presets: comma-separated preset[@v_r] rows only")
    ap.add_argument("--params", default=None, help="with --presets: JSON of Params fields to override")
    args = ap.parse_args()
    cfg = MPCConfig(box_rule=args.box_rule, discount=args.discount)
    params = json.loads(args.params) if args.params else None
    print(json.dumps(bench_mpc(args.steps, config=cfg)), flush=True)
    if args.presets:
        rows = PRESETS
        if args.only:
            rows = [(a.split("@")[0], float(a.split("@")[1]) if "@" in a else None)
                    for a in args.only.split(",")]
        for preset, v_r in rows:
            for kind in ("lc", "dc"):
                print(json.dumps(rollout_row(preset, v_r, kind, cfg, params)), flush=True)


if __name__ == "__main__":
    main()
