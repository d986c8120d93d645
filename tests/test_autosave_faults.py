"""Autosave files, rapid start/stop cycles, bounded memory on long runs, huge files."""
from __future__ import annotations

import gc
import threading
import time
import tracemalloc

import pytest

from pdhp_lab import autosave, cli
from pdhp_lab.config import Obstacle, Robot, Scenario
from pdhp_lab.learn import DoneEvent, Learner, Trainer
from pdhp_lab.paths import LinePath
from pdhp_lab.scenario_io import resolve_scenario
from pdhp_lab.weights import make_weights


@pytest.fixture
def data(tmp_path, monkeypatch):
    monkeypatch.setenv("PDHP_LAB_DATA", str(tmp_path / "data"))
    return tmp_path / "data"


def tiny(iters=3, length=2.0):
    sc = Scenario(name="tiny", path=LinePath(length_m=length), robot=Robot(radius=0.3, y=-0.2),
                  obstacles=(Obstacle(x=1.2, y=0.0, radius=0.2),))
    return sc.with_params(max_iter_phase1=iters, max_iter_phase2=iters, r_d=1.0, delta_bar_o=0.8,
                          delta_o=0.3, eps1=0.0, eps2=0.0)


def test_autosave_round_trip_and_atomic(data):
    sc = resolve_scenario("three-obstacles")
    assert autosave.load_autosave() == (None, None, [])
    autosave.save_scenario_autosave(sc)
    L = Learner(sc, seeds=[0])
    w = make_weights(sc, "pdhp", 0, L.weights(0))
    autosave.save_weights_autosave(w)
    sc2, w2, msgs = autosave.load_autosave()
    assert msgs == [] and sc2 == sc
    assert w2["weights"]["W_a"].tolist() == w["weights"]["W_a"]
    assert sorted(p.name for p in data.iterdir()) == ["scenario.yaml", "weights.json"]   # no temp files left


def test_damaged_autosave_is_reported_not_raised(data):
    data.mkdir(parents=True)
    (data / "scenario.yaml").write_text("robot: {radius: [")
    (data / "weights.json").write_text('{"format": "pdhp-lab-weights", "vers')
    sc, w, msgs = autosave.load_autosave()
    assert sc is None and w is None and len(msgs) == 2
    assert "scenario.yaml" in msgs[0] and "weights.json" in msgs[1]


def test_hundred_rapid_train_stop_cycles_leak_no_threads():
    before = threading.active_count()
    for i in range(100):
        tr = Trainer(tiny(iters=100000, length=20.0))    # ~200 000 passes: only Stop ends it
        th = threading.Thread(target=tr.run, daemon=True)
        th.start()
        if i % 3 == 0:
            tr.pause()
        if i % 5 == 0:
            tr.resume()
        tr.stop()
        th.join(10.0)
        assert not th.is_alive(), f"cycle {i}: trainer thread did not stop"
        assert tr.status == "stopped", f"cycle {i}: {tr.status}"
    gc.collect()
    assert threading.active_count() <= before


def test_five_hundred_iterations_with_bounded_memory():
    """Everything the learner keeps per iteration is a few numbers; trajectories go out in events."""
    sc = tiny(iters=500, length=1.0)
    sc = sc.with_params(max_iter_phase2=0)
    seen = []

    def on_event(ev):
        if not isinstance(ev, DoneEvent):
            seen.append(ev.iteration)   # the listener keeps nothing heavy

    tr = Trainer(sc, on_event=on_event)
    tracemalloc.start()
    t = threading.Thread(target=tr.run)
    t.start()
    mid = None
    while t.is_alive():
        time.sleep(0.05)
        if mid is None and len(seen) >= 100:
            mid = tracemalloc.get_traced_memory()[0]
    t.join()
    end = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert len(seen) == 500
    assert mid is not None
    assert end - mid < 2_000_000, f"memory grew by {end - mid} bytes over 400 iterations"


def test_fifty_megabyte_weights_file_is_refused_quickly(tmp_path, capsys):
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.seek(50 * 1024 * 1024)
        fh.write(b"0")
    t0 = time.perf_counter()
    assert cli.main(["eval", "single-obstacle", "--weights", str(big), "--out", str(tmp_path / "e")]) == 2
    assert time.perf_counter() - t0 < 5
    assert "too large" in capsys.readouterr().err


def test_write_atomic_leaves_the_old_file_whole_when_the_rename_fails(tmp_path, monkeypatch):
    """atomic.write_atomic (every file pdhp-lab writes): a failure before the rename leaves the old
    content and no temporary file; a success replaces the content, text as UTF-8."""
    import os

    from pdhp_lab import atomic

    f = tmp_path / "w.json"
    atomic.write_atomic(f, "alt ✓")
    assert f.read_bytes() == "alt ✓".encode("utf-8")

    def broken(src, dst):
        raise OSError("disk full")

    real = os.replace
    monkeypatch.setattr(atomic.os, "replace", broken)
    with pytest.raises(OSError, match="disk full"):
        atomic.write_atomic(f, b"new")
    assert f.read_bytes() == "alt ✓".encode("utf-8")
    assert [p.name for p in tmp_path.iterdir()] == ["w.json"]
    monkeypatch.setattr(atomic.os, "replace", real)
    assert atomic.write_atomic(f, b"new") == f and f.read_bytes() == b"new"
