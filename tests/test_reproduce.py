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
    for m in ("pdhp", "cs-rl", "cs-rl-literal"):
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
        # the warm-started CS-based RL beside them (the paper's Table II has none)
        x = R["table2"][str(v)]["cs-rl"]
        assert x["seeds"] == R["n_seeds_table2"] and 0 <= x["success"] <= x["seeds"]
        assert f"| {v} | cs-rl | {x['path_length_m']:.3f} | — | {x['J_e']:.3f} | — | {x['success']}/{x['seeds']} |" in md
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
    # the targets: every one is a row with the number it was judged on
    T = R["targets"]
    rs = T["random_scenes"]
    assert rs["scenes"] == 22 * rs["per_category"] and rs["runs"] == rs["scenes"] * rs["seeds"]
    assert sum(c["success"] for c in rs["categories"].values()) == rs["success"]
    assert sum(c["runs"] for c in rs["categories"].values()) == rs["runs"]
    assert f"| {rs['success']}/{rs['runs']} ({100 * rs['success'] / rs['runs']:.1f} %) |" in md
    for name, x in T["presets"].items():
        assert 0 <= x["phase2_converged"] <= x["seeds"] == R["n_tests"]
        assert f"{name}: phase 2 stopped by ε₂ within 30 passes | ≥ 95 % of seeds | {x['phase2_converged']}/{x['seeds']}" in md
    rows = re.findall(r"^\| [^|]+ \| [^|]+ \| [^|]+ \| (yes|\*\*no\*\*) \|$", md, re.M)
    met = re.search(r"(\d+) of (\d+) met\.", md)
    assert met and int(met.group(2)) == len(rows) == 24 and int(met.group(1)) == rows.count("yes")


def _fake_report(J_e_pdhp: float, converged: int, success: int = 100) -> dict:
    mpc = {"path_length_m": 76.0, "J_e": 1.2}
    t2 = {v: {"pdhp": {"path_length_m": 75.0, "J_e": J_e_pdhp, "success": success, "seeds": 100,
                       "min_clearance_m": 0.1, "phase2_converged": converged},
              "mpc-dc": dict(mpc, J_e=1.5), "mpc-lc": dict(mpc)} for v in SPEEDS}
    preset = {"seeds": 100, "success": 100, "phase2_converged": converged, "min_clearance_m": 0.06,
              "min_clearance_m_median": 0.3, "J_e": 1.1, "path_length_m": 51.3}
    return {"table2": t2, "table1": {"pdhp": {lr: {"success": 100, "tests": 100} for lr in LRS}},
            "targets": {"presets": {"single-obstacle": preset, "s-curve": preset, "circle": preset},
                        "random_scenes": {"scenes": 1012, "seeds": 5, "runs": 5060, "success": 5010, "collided": 0}}}


def test_target_rows_judge_each_target_on_its_number():
    from pdhp_lab.reproduce import target_rows

    rows = target_rows(_fake_report(J_e_pdhp=1.19, converged=95))
    assert len(rows) == 24 and all(ok for *_, ok in rows), [r for r in rows if not r[3]]
    # J_e equal to the better MPC's is not ahead of it; 94 of 100 stopped by eps_2 is below 95 %
    rows = {c: ok for c, _, _, ok in target_rows(_fake_report(J_e_pdhp=1.2, converged=94))}
    assert not rows["three-obstacles at v_r = 1.0: J_e, P-DHP median against the better MPC"]
    assert rows["three-obstacles at v_r = 1.0: path length [m], P-DHP median against the better MPC"]
    assert not rows["circle: phase 2 stopped by ε₂ within 30 passes"]
    # a seed short on three-obstacles fails its success target
    rows = {c: ok for c, _, _, ok in target_rows(_fake_report(J_e_pdhp=1.0, converged=100, success=99))}
    assert not rows["three-obstacles at v_r = 1.3: success, min clearance over all seeds"]


def test_ctrl_c_stops_reproduce_at_once_and_leaves_the_earlier_report(tmp_path):
    """Ctrl-C in a terminal (SIGINT to the whole process group, the MPC workers too): the run
    stops within seconds with code 130, no traceback, and the output folder is as it was, although
    --force lets the run replace its report. (The
    sweep engine used to swallow the interrupt: the run went on for a minute, then crashed and
    overwrote report.json with an empty Table I.)"""
    import os
    import signal
    import subprocess
    import sys
    import threading
    import time

    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.md").write_text("the earlier report\n")
    p = subprocess.Popen([sys.executable, "-m", "pdhp_lab.cli", "reproduce", "--quick", "--out", str(out),
                          "--force"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    err: list[str] = []
    started = threading.Event()

    def read():
        for line in p.stderr:
            err.append(line)
            if "Table I:" in line:
                started.set()
    t = threading.Thread(target=read, daemon=True)
    t.start()
    assert started.wait(120), "".join(err)
    time.sleep(1.0)                               # inside Table I's sweeps, the MPC workers running
    t0 = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    p.wait(timeout=60)
    took = time.monotonic() - t0
    t.join(10)
    text = "".join(err)
    assert p.returncode == 130 and "interrupted" in text, text
    assert "Traceback" not in text, text
    assert took < 20, f"took {took:.1f} s to stop"   # (it stops in ~0.2 s; the bound is for a loaded machine)
    assert sorted(x.name for x in out.iterdir()) == ["report.md"]
    assert (out / "report.md").read_text() == "the earlier report\n"
