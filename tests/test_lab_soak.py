"""Issue #6 item 3 through the lab's Python API: 100 rapid Train/Stop/Reset cycles
(no deadlock, no leaked threads) and 500 training iterations with bounded memory
(the scene keeps the last N trajectories)."""
from __future__ import annotations

import gc
import threading
import time
import tracemalloc

import numpy as np

from test_app import port_free, scene_nodes, short_scenario

from pdhp_lab.app.lab import Lab


def test_hundred_rapid_train_stop_reset_cycles():
    # eps = 0 and 10^5 passes each: a run only ends by Stop
    long_run = short_scenario(it1=100000, it2=100000).with_params(eps1=0.0, eps2=0.0)
    lb = Lab(port=0, scenario=long_run, pace="as fast as possible")
    port = lb.port
    try:
        base = threading.active_count()
        for i in range(100):
            lb.train()
            if i % 4 == 1:
                lb.pause()
            if i % 4 == 2:
                lb.pause()
                lb.resume()
            st = lb.stop(timeout=10.0)
            assert st == "stopped", f"cycle {i}: state {st} ({lb.message})"
            lb.reset()
            assert lb.state == "idle", f"cycle {i}: state after Reset {lb.state}"
        lb.flush()
        gc.collect()
        time.sleep(0.3)
        assert threading.active_count() <= base + 1, "trainer threads leaked"
        lb.set_params(max_iter_phase1=4, max_iter_phase2=4)
        lb.train()                                   # still usable afterwards
        assert lb.wait(timeout=120) == "done", f"the last run: {lb.state} ({lb.message})"
    finally:
        lb.close()
    assert port_free(port)


def test_five_hundred_iterations_keep_memory_and_scene_bounded():
    sc = short_scenario(obstacles=(), it1=500, it2=0, length=2.0).with_params(eps1=0.0)
    lb = Lab(port=0, scenario=sc, pace="as fast as possible")
    try:
        lb.set_keep(10)
        tracemalloc.start()
        lb.train()
        mid = None
        t_end = time.monotonic() + 300
        while lb.state in ("training", "paused") and time.monotonic() < t_end:
            time.sleep(0.05)
            if mid is None and lb.iterations_done >= 100:
                lb.flush()
                mid = tracemalloc.get_traced_memory()[0]
        assert lb.wait(timeout=60) == "done"
        assert lb.iterations_done == 500
        lb.flush()
        gc.collect()
        end = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        assert mid is not None
        assert end - mid < 5_000_000, f"memory grew by {end - mid} bytes from iteration 100 to 500"
        # the passes are drawn as one line-segments node, each pass at its own height (its age)
        assert "/train/trajectories" in scene_nodes(lb)
        drawn = lb.server.scene._handle_from_node_name["/train/trajectories"]
        heights = np.unique(np.round(np.asarray(drawn.points)[..., 2], 6))
        assert len(heights) == 10, f"{len(heights)} passes drawn for 'keep 10'"
        assert len(lb._traj) <= 50, f"{len(lb._traj)} passes held for 'keep 10'"
    finally:
        lb.close()


def test_scenario_values_outside_the_gui_ranges_open_without_error():
    """A valid YAML may hold values beyond a widget's range (e.g. 1000 passes, 0 passes):
    the lab opens it, shows the value clamped, and keeps the scenario's own value."""
    sc = short_scenario().with_params(max_iter_phase1=1000, max_iter_phase2=0, kappa_bar_o=1e6 * 0.5)
    lb = Lab(port=0, scenario=sc, pace="as fast as possible")
    try:
        assert lb.scenario.params.max_iter_phase1 == 1000
        assert lb.scenario.params.max_iter_phase2 == 0
        lb.load_scenario(sc.with_params(max_iter_phase1=2000))
        assert lb.scenario.params.max_iter_phase1 == 2000
    finally:
        lb.close()
