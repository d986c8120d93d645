"""benchmarks/bench_lab.py runs end to end and prints its JSON.

The numbers of a smoke run mean little; the benchmark itself is run by hand
(docs/lab-performance.md). This test keeps it from rotting and checks that the
gpu-compositing flags work with the system Chromium. It runs that configuration
only: the other one, software compositing (``--disable-gpu``), launches Chromium
with the flags of every other browser test (tests/test_browser.py's ARGS, the same
list as the benchmark's), and the benchmark's code is the same for both.
"""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODE = "gpu-compositing"


@pytest.mark.browser
@pytest.mark.slow
def test_bench_lab_smoke_run_prints_every_section():
    if not Path("/usr/bin/chromium").exists():
        pytest.skip("no /usr/bin/chromium")
    pytest.importorskip("playwright.sync_api")
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_lab.py"), "--smoke",
                        "--mode", MODE],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout)
    assert set(out["page_load_s"]) == set(out["issue13"]) == {MODE}
    assert out["page_load_s"][MODE]["median"] > 0
    lat = out["latency_ms"][MODE]
    d = lat["by_pace"][lat["default_pace"]]
    assert d["n_events"] == 6 and d["n_seen"] >= 1, d
    thr = out["throughput"][MODE]
    assert thr["headless_it_per_s"][0] > 0 and thr["lab_one_browser_it_per_s"][0] > 0
    assert out["mpc_in_lab"]["steps"] >= 20
    assert set(out["targets"][MODE]) == {"page_load_s", "latency_ms", "throughput"}
    r = out["issue13"][MODE]          # issue 13's section
    for k in ("whatif_ms", "whatif_isolated_ms"):
        assert r[k]["runs"] == 3 and r[k]["median_ms"] > 0 and r[k]["server_sent_median_ms"] > 0, r[k]
    assert set(r["retrain_s"]) == {"single-obstacle", "three-obstacles"}
    assert r["page_load_s"]["median"] > 0
    assert len(r["page_load_bare_viser_s"]["runs"]) == 2 and r["page_load_bare_viser_s"]["median"] > 0
    assert set(out["targets_issue13"][MODE]) == {
        "whatif_ms", "whatif_isolated_ms", "retrain_s single-obstacle", "retrain_s three-obstacles",
        "sweep", "page_load_s"}


def test_the_other_configuration_is_the_browser_tests_own():
    """What the smoke run leaves out is covered: the benchmark's software compositing launches
    Chromium exactly as every browser test does."""
    import importlib.util

    from test_browser import ARGS

    spec = importlib.util.spec_from_file_location("bench_lab", ROOT / "benchmarks" / "bench_lab.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert set(bench.BROWSER_MODES) == {MODE, "software-compositing"}
    assert bench.BROWSER_MODES["software-compositing"] == ARGS
