"""benchmarks/bench_lab.py runs end to end (both browser configurations) and prints its JSON.

The numbers of a smoke run mean little; the benchmark itself is run by hand
(docs/lab-performance.md). This test keeps it from rotting and checks that the
gpu-compositing flags work with the system Chromium.
"""
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]


def test_bench_lab_smoke_run_prints_every_section():
    if not Path("/usr/bin/chromium").exists():
        pytest.skip("no /usr/bin/chromium")
    pytest.importorskip("playwright.sync_api")
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_lab.py"), "--smoke"],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout)
    for mode in ("gpu-compositing", "software-compositing"):
        assert out["page_load_s"][mode]["median"] > 0
        lat = out["latency_ms"][mode]
        d = lat["by_pace"][lat["default_pace"]]
        assert d["n_events"] == 6 and d["n_seen"] >= 1, d
        thr = out["throughput"][mode]
        assert thr["headless_it_per_s"][0] > 0 and thr["lab_one_browser_it_per_s"][0] > 0
    assert out["mpc_in_lab"]["steps"] >= 20
    for mode in ("gpu-compositing", "software-compositing"):
        assert set(out["targets"][mode]) == {"page_load_s", "latency_ms", "throughput"}
    for mode in ("gpu-compositing", "software-compositing"):   # issue 13's section
        r = out["issue13"][mode]
        for k in ("whatif_ms", "whatif_isolated_ms"):
            assert r[k]["runs"] == 3 and r[k]["median_ms"] > 0 and r[k]["server_sent_median_ms"] > 0, r[k]
        assert set(r["retrain_s"]) == {"single-obstacle", "three-obstacles"}
        assert r["page_load_s"]["median"] > 0
        assert len(r["page_load_bare_viser_s"]["runs"]) == 2 and r["page_load_bare_viser_s"]["median"] > 0
        assert set(out["targets_issue13"][mode]) == {
            "whatif_ms", "whatif_isolated_ms", "retrain_s single-obstacle", "retrain_s three-obstacles",
            "sweep", "page_load_s"}
