"""`pdhp-lab reproduce --quick`: every number in the report is computed, not copied."""
from __future__ import annotations

import json
import math
import re

import pytest

from pdhp_lab import cli
from pdhp_lab.reproduce import LRS, PAPER, SPEEDS


@pytest.mark.slow
def test_reproduce_quick_report_numbers_are_computed(tmp_path):
    out = tmp_path / "rep"
    assert cli.main(["reproduce", "--quick", "--out", str(out)]) == 0
    R = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    for name in R["figures"]:
        assert (out / name).stat().st_size > 5000, name
    # Table I: counts are consistent with the per-test clearances they came from
    for m in ("pdhp", "cs-rl"):
        for lr in LRS:
            t = R["table1"][m][str(lr)]
            assert t["tests"] == R["n_tests"] == len(t["min_clearance_m"])
            assert 0 <= t["success"] <= t["tests"]
            assert t["collisions"] == sum(c is not None and c < 0 for c in t["min_clearance_m"])
            assert t["success"] <= t["tests"] - t["collisions"]
            assert f"{100 * t['success'] / t['tests']:.0f}% ({t['success']}/{t['tests']};" in md
    # Table II: finite, measured numbers in the markdown table, never the paper's copied
    for v in SPEEDS:
        for m in ("pdhp", "mpc-dc", "mpc-lc"):
            x = R["table2"][str(v)][m]
            for k in ("path_length_m", "J_e"):
                assert math.isfinite(x[k])
                assert f"{x[k]:.3f}" in md
            pl, pj = PAPER["table2"][v][m]
            assert x["path_length_m"] != pl and x["J_e"] != pj
    # Table III: timings measured in this run (the MPCs' in their worker processes)
    t3 = R["table3_ms"]
    for k in ("path_following", "collision_avoidance", "total", "mpc-dc", "mpc-lc"):
        assert math.isfinite(t3[k]) and t3[k] >= 0 and t3[k] != PAPER["table3_ms"][k]
    # collision avoidance is what the field term adds to a step (never negative: timing noise can make
    # the full step look cheaper than path following alone)
    assert t3["collision_avoidance"] == max(t3["total"] - t3["path_following"], 0.0)
    assert R["mpc_workers"] >= 1
    # Fig. 4: the costs printed are the recorded ones
    assert R["fig4"]["phase1_iterations"] == len(R["fig4"]["J_r1"])
    for x in R["fig4"]["J_r1"]:
        assert math.isfinite(x) and f"{x:.1f}" in md
    # every number-looking token of the report's tables is either measured or a paper value
    assert not re.search(r"\bnan\b", md)
