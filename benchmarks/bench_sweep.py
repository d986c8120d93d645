"""The sweep engine's targets (issue "Sweeps"), as one JSON object.

  local_10k_s            10 000 P-DHP trainings (single-obstacle, at most 30 + 30 passes: 250 cells
                         of 40 seeds over mu), the local engine, results.csv, summary and figures
  bare_10k_s             the same trainings as plain Learner calls (no engine, no files); the two
                         interleaved three times, the best of each
  engine_overhead        local_10k_s / bare_10k_s - 1
  ray_local_s / local_s  a 4000-training sweep (200 cells of 20 seeds) on a local 2-CPU Ray (its start,
                         ~3 s, included) and on the local engine; ray_over_local their ratio
  per_training_ms        local_10k_s / 10 000 on this machine's cores
  million_node_hours     a 10^6-training sweep on nodes like this one: per_training_ms * 10^6 / 3.6e6

usage: python benchmarks/bench_sweep.py [--quick]
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

from pdhp_lab.learn import Learner, warm
from pdhp_lab.sweep import parse_spec, run_sweep
from pdhp_lab.sweep.spec import cell_scenario


def spec(cells: int, seeds: int) -> dict:
    return {"name": f"bench-{cells}x{seeds}", "base": "single-obstacle", "methods": ["pdhp"], "seeds": seeds,
            "axes": [{"name": "mu", "linspace": {"start": 0.5, "stop": 2.0, "num": cells}}]}


def bare(s) -> float:
    t0 = time.perf_counter()
    for c in s.cells_list():
        L = Learner(cell_scenario(s, c.values), "pdhp", seeds=s.seed_list("pdhp"), keep=0)
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        L.result()
    return time.perf_counter() - t0


def main() -> None:
    quick = "--quick" in sys.argv
    warm()
    out = {"cpus": os.cpu_count(), "loadavg": os.getloadavg()}
    cells, seeds = (25, 40) if quick else (250, 40)
    big = parse_spec(spec(cells, seeds))
    reps = 1 if quick else 3
    local, plain = [], []
    for _ in range(reps):                       # interleaved: the machine's speed drifts by 30 % and more
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            run = run_sweep(big, Path(tmp) / "local")
            local.append(time.perf_counter() - t0)
            assert run.cells_done == cells and not run.cells_failed
        plain.append(bare(big))
    out["trainings"] = cells * seeds
    out["local_10k_s_runs"], out["bare_10k_s_runs"] = local, plain
    out["local_10k_s"], out["bare_10k_s"] = min(local), min(plain)
    out["engine_overhead"] = out["local_10k_s"] / out["bare_10k_s"] - 1
    out["per_training_ms"] = 1e3 * out["local_10k_s"] / (cells * seeds)
    out["million_node_hours"] = out["per_training_ms"] * 1e6 / 3.6e6
    small = parse_spec(spec(10 if quick else 200, 20))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_sweep(small, Path(tmp) / "l", figures=False)
        out["local_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        r = run_sweep(small, Path(tmp) / "r", ray="", workers=2, figures=False)
        out["ray_local_s"] = time.perf_counter() - t0
        assert r.cells_done == len(small.cells_list()) and not r.cells_failed
    out["ray_over_local"] = out["ray_local_s"] / out["local_s"]
    out["targets"] = {"local_10k_s <= 300": out["local_10k_s"] <= 300 or quick,
                      "engine_overhead <= 0.15": out["engine_overhead"] <= 0.15,
                      "ray_over_local <= 1.3": out["ray_over_local"] <= 1.3}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
