"""Training time against the number of seeds, on the scalar path (seed after seed) and the
batched numpy path: the measurement behind ``learner.SCALAR_MAX_SEEDS``.

single-obstacle, 30 + 30 passes (eps = 0 forces every pass); each time is the best of REPEATS.

usage: python benchmarks/seed_scaling.py [SEEDS=1,2,4,6,8,12] [REPEATS=2]
"""
import json
import sys

from pdhp_lab.bench import train_seconds

counts = [int(x) for x in (sys.argv[1] if len(sys.argv) > 1 else "1,2,4,6,8,12").split(",")]
repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 2
train_seconds(1, 2)                                   # warm up imports and caches
rows = []
for n in counts:
    scalar = min(train_seconds(n, 30, fast=True) for _ in range(repeats))
    batched = min(train_seconds(n, 30, fast=False) for _ in range(repeats))
    rows.append({"seeds": n, "scalar_s": round(scalar, 2), "batched_s": round(batched, 2)})
    print(json.dumps(rows[-1]), flush=True)
print(json.dumps({"loadavg": open("/proc/loadavg").read().split()[:3]}))
