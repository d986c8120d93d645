"""How fast Stop takes effect, and how responsive the lab stays while the kernel trains.

1. Stop on a long pass (K = 200 000 steps, a 10 km line with one obstacle, 1 and 10 seeds): the time of
   one pass of each phase, and the time from ``Trainer.stop()`` to the end of the training loop
   (``stop_to_loop_exit_ms``) and to the DoneEvent (``stop_to_done_ms``, which includes the
   deployed rollout of the stopped policy over the K steps). Measured with the pass split into
   chunks (``learner.CHUNK_SEED_STEPS``, the default) and as one kernel call per pass (no polling
   inside a pass), to show whether a long pass needs the chunks.
2. The lab's round trip during a 100-seed run: HTTP GETs of the page to a running lab every 20 ms
   (served by viser's event loop, in another thread than the trainer), idle and while 100 seeds
   train three-obstacles at the fastest pace; median, p90 and max [ms].

usage: python benchmarks/trainer_latency.py        (prints one JSON object)
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
import threading
import time
import urllib.request

import numpy as np

import pdhp_lab.learn.learner as learner_mod
from pdhp_lab.config import Obstacle, Scenario
from pdhp_lab.learn import DoneEvent, IterationEvent, Learner, Trainer, warm
from pdhp_lab.paths import LinePath


def long_scenario(K: int = 200_000) -> Scenario:
    length = K * 0.05 * 1.0                                   # v_r dh per step
    return Scenario(name="long", path=LinePath(length_m=length),
                    obstacles=(Obstacle(x=0.5 * length, y=0.0, radius=1.0),)).with_params(
        max_iter_phase1=3, max_iter_phase2=3, eps1=0.0, eps2=0.0)


def pass_times(sc) -> dict:
    L = Learner(sc, seeds=[0], keep=1)          # one seed
    out = {}
    for ph in (1, 2):
        t0 = time.perf_counter()
        for _ in L.iterate(ph):
            break
        out[f"phase{ph}_pass_ms"] = (time.perf_counter() - t0) * 1e3
    return out


def stop_latency(sc, phase: int, delay_s: float, n_seeds: int = 1) -> dict:
    """Stop ``delay_s`` into a pass of ``phase``: the second of phase 1, or the first of phase 2."""
    marks = {}
    started = threading.Event()
    last1 = sc.params.max_iter_phase1

    def on_event(ev):
        if isinstance(ev, IterationEvent) and ev.phase == 1 and ev.iteration == (1 if phase == 1 else last1):
            started.set()
        if isinstance(ev, DoneEvent):
            marks["done"] = time.perf_counter()

    tr = Trainer(sc, on_event=on_event, keep=1, n_seeds=n_seeds)
    loop_exit = {}
    real_result = Learner.result

    def timed_result(self, status="done"):
        loop_exit["t"] = time.perf_counter()
        return real_result(self, status)

    Learner.result = timed_result
    try:
        th = threading.Thread(target=tr.run)
        th.start()
        started.wait()
        time.sleep(delay_s)
        t0 = time.perf_counter()
        tr.stop()
        th.join()
    finally:
        Learner.result = real_result
    return {"stop_to_loop_exit_ms": (loop_exit["t"] - t0) * 1e3, "stop_to_done_ms": (marks["done"] - t0) * 1e3}


def lab_round_trip(n_seeds: int = 100) -> dict:
    from pdhp_lab.app.lab import Lab
    from pdhp_lab.scenario_io import resolve_scenario

    with contextlib.redirect_stdout(sys.stderr):          # viser's banner: the JSON goes to stdout
        lab = Lab(port=0, preset="three-obstacles", autosave=False)
    try:
        lab.set_pace("as fast as possible")
        sc = resolve_scenario("three-obstacles")

        def probe(seconds: float, until=None) -> list[float]:
            out = []
            t_end = time.perf_counter() + seconds
            while time.perf_counter() < t_end and (until is None or not until()):
                t0 = time.perf_counter()
                urllib.request.urlopen(lab.url, timeout=5).read()
                out.append((time.perf_counter() - t0) * 1e3)
                time.sleep(0.02)
            return out

        idle = probe(2.0)
        t0 = time.perf_counter()
        lab.train(method="pdhp", n_seeds=n_seeds)
        busy = probe(120.0, until=lambda: lab.state not in ("training", "paused"))
        lab.wait(timeout=300)
        train_s = time.perf_counter() - t0

        def stats(x):
            return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)), "max": float(np.max(x)),
                    "samples": len(x)}

        return {"idle": stats(idle), f"training_{n_seeds}_seeds": stats(busy), "training_s": train_s,
                "max_passes": sc.params.max_iter_phase1 + sc.params.max_iter_phase2}
    finally:
        with contextlib.redirect_stdout(sys.stderr):
            lab.close()


def main():
    warm()
    sc = long_scenario()
    out = {"K": sc.steps, "loadavg": os.getloadavg()}
    out.update(pass_times(sc))
    default = learner_mod.CHUNK_SEED_STEPS
    for label, chunk in (("chunked", default), ("one_call_per_pass", 10 ** 12)):
        learner_mod.CHUNK_SEED_STEPS = chunk
        out[f"stop_{label}"] = {f"{n}_seed{'s' if n > 1 else ''}_phase{ph}": stop_latency(sc, ph, 0.02, n)
                                for n in (1, 10) for ph in (1, 2)}
    learner_mod.CHUNK_SEED_STEPS = default
    out["lab_round_trip_ms"] = lab_round_trip()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
