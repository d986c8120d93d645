"""Record golden learner results from the two pre-kernel training paths (issue "One compiled learner").

Kept as the record of how tests/data/golden_learner.json was made: it ran on commit 64837ec, the
last one with ``pdhp_lab.learner`` and ``pdhp_lab._scalar``, and cannot run on later commits.

Run once, on the commit that still has ``learner._pass1/_pass2/_nominal`` and ``_scalar``:

    python tests/data/record_golden.py

It writes tests/data/golden_learner.json: for each case the J_r1/J_r2 histories, eta and
clearance histories, final weights, iteration counts, divergence flags, the per-pass J and
clearance, and the deployed rollout's metrics and states every 50 steps. Each case is trained on
both old paths (the plain-float one and the batched numpy one) where both exist; the file keeps
the scalar result and the largest relative difference between the two, so the tolerance the
kernel is held to can be read against the agreement of the old paths themselves.
"""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from pdhp_lab import _scalar
from pdhp_lab.learner import Learner, Variant
from pdhp_lab.scenario_io import resolve_scenario

OUT = Path(__file__).with_name("golden_learner.json")

# the 14 scenario/method/variant cases of the old tests/test_learner_scalar.py (3 + 3 passes, seed 1)
CASES = [
    ("single-obstacle", "pdhp", {}),
    ("three-obstacles", "pdhp", {}),
    ("s-curve", "pdhp", {}),
    ("circle", "pdhp", {}),
    ("no-obstacle", "pdhp", {}),
    ("single-obstacle", "cs-rl", {}),
    ("three-obstacles", "cs-rl", {}),
    ("circle", "cs-rl", {}),
    ("no-obstacle", "cs-rl", {}),
    ("three-obstacles", "pdhp", dict(switch_off="latch", u_max_mode="field", critic_field="tight")),
    ("three-obstacles", "pdhp", dict(switch_off="none", u_max=None, side_bias_deg=0.0)),
    ("three-obstacles", "pdhp", dict(normalized_phase2=False, actor_nlms=False, phase1_nlms=False,
                                     critic_margin=0.0)),
    ("single-obstacle", "pdhp", dict(feedforward_ur=False, side="none", u_max=(2.0, 3.0))),
    ("three-obstacles", "cs-rl", dict(cs_field="expanded", cs_side=False, phase1_nlms=False)),
]
EXTRA = [
    # the printed "+ v(k)" of eq. (6): diverges in phase 1 (flags and iteration of divergence)
    dict(name="literal-model-diverges", preset="three-obstacles", method="pdhp", variant=dict(literal_error_model=True),
         seeds=[1], passes=3),
    # the literal transcription as a whole (Variant.literal()), single-obstacle
    dict(name="variant-literal", preset="single-obstacle", method="pdhp", variant="literal", seeds=[1], passes=3),
    # the (du/de)^T terms of NOTES 6 in (29): batched path only
    dict(name="full-target", preset="three-obstacles", method="pdhp", variant=dict(full_target=True), seeds=[1],
         passes=3, batched_only=True),
    # three seeds of three-obstacles at v_r = 1.6, full default training (30 + 30 passes at most)
    dict(name="three-obstacles@1.6-seeds-0-1-2", preset="three-obstacles", v_r=1.6, method="pdhp", variant={},
         seeds=[0, 1, 2], passes=None),
]


def variant_of(v):
    if v == "literal":
        return Variant.literal()
    return Variant(**v)


def train(sc, method, V, seeds, fast):
    L = Learner(sc, method, seeds=seeds, variant=V, fast=fast)
    passes = []
    for ph in L.phases():
        for it, pr in L.iterate(ph):
            passes.append({"phase": ph, "iteration": it, "J": pr.J.tolist(),
                           "clearance": [None if not np.isfinite(c) else float(c) for c in pr.clearance],
                           "diverged": pr.diverged.tolist(),
                           "q_end": np.nan_to_num(pr.q[-1], nan=1e300).tolist()})
    res = L.result()
    ro = res.rollout
    metrics = []
    for m in res.metrics:
        m = {k: v for k, v in m.items() if k != "step_time_us_median"}
        metrics.append(m)
    out = {
        "seeds": list(seeds),
        "diverged": L.diverged.tolist(),
        "diverged_at": [None if d is None else list(d) for d in L.diverged_at],
        "iters": {"1": L.iters[1].tolist(), "2": L.iters[2].tolist()},
        "J_r1": L.J_r1, "J_r2": L.J_r2, "eta_hist": L.eta_hist, "clear_hist": L.clear_hist,
        "weights": {k: getattr(L, k).tolist() for k in ("W_a", "W_c", "eta", "rho")},
        "passes": passes,
        "metrics": metrics,
        "rollout_p_every_50": ro.p[::50].tolist(),
        "rollout_p_last": ro.p[-1].tolist(),
        "rollout_u_every_50": ro.u[::50].tolist(),
    }
    return out


def flat(x):
    if isinstance(x, dict):
        return [v for k in sorted(x) for v in flat(x[k])]
    if isinstance(x, (list, tuple)):
        return [v for y in x for v in flat(y)]
    if isinstance(x, (bool, str)) or x is None:
        return []
    return [float(x)]


def max_rel(a, b):
    fa, fb = np.array(flat(a)), np.array(flat(b))
    if fa.shape != fb.shape:
        return float("inf")
    ok = np.isfinite(fa) & np.isfinite(fb) & (np.abs(fa) < 1e299)
    if not ok.any():
        return 0.0
    d = np.abs(fa[ok] - fb[ok]) / np.maximum(np.abs(fb[ok]), 1e-12)
    return float(d.max())


def main():
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    cases = [dict(name=f"{p}-{m}-" + ("-".join(f"{k}={v}" for k, v in kw.items()) or "default"),
                  preset=p, method=m, variant=kw, seeds=[1], passes=3) for p, m, kw in CASES] + EXTRA
    doc = {"recorded_from_commit": commit, "script": "tests/data/record_golden.py",
           "note": "scalar = the plain-float path (_scalar), batched = the numpy path; 'result' is the scalar "
                   "one where it exists. 'old_paths_max_rel_diff' compares the comparable numbers of the two.",
           "cases": []}
    for c in cases:
        sc = resolve_scenario(c["preset"])
        if c.get("v_r"):
            sc = replace(sc, v_r=c["v_r"])
        if c["passes"]:
            sc = sc.with_params(max_iter_phase1=c["passes"], max_iter_phase2=c["passes"])
        V = variant_of(c["variant"])
        batched = train(sc, c["method"], V, c["seeds"], fast=False)
        entry = {k: v for k, v in c.items() if k != "batched_only"}
        entry["variant_fields"] = asdict(V)
        if c.get("batched_only") or _scalar.unsupported(c["method"], V, len(sc.obstacles)):
            entry["result"], entry["path"] = batched, "batched"
            entry["old_paths_max_rel_diff"] = None
        else:
            scalar = train(sc, c["method"], V, c["seeds"], fast=True)
            entry["result"], entry["path"] = scalar, "scalar"
            keys = ["J_r1", "J_r2", "eta_hist", "clear_hist"]
            if not any(batched["diverged"]):
                keys += ["weights", "metrics", "rollout_p_every_50"]
            entry["old_paths_max_rel_diff"] = {k: max_rel(scalar[k], batched[k]) for k in keys}
        doc["cases"].append(entry)
        print(c["name"], entry["path"], entry["old_paths_max_rel_diff"], file=sys.stderr)
    OUT.write_text(json.dumps(doc, separators=(",", ":"), allow_nan=True), encoding="utf-8")
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)", file=sys.stderr)


if __name__ == "__main__":
    main()
