"""Benchmarks of the lab against issue 4's targets; prints one JSON object.

    python benchmarks/bench_lab.py [--quick] [--preset single-obstacle]

Each measurement runs in two headless-Chromium configurations (this machine
has no GPU, so WebGL is SwiftShader's software rasteriser in both):

  gpu-compositing       the page is composited the way a desktop browser with
                        a GPU does it (ANGLE on SwiftShader): a 3D frame renders
                        in the GPU process, beside the page, but every
                        compositor frame (each page update) is also drawn by
                        SwiftShader, ~0.2 s of CPU per update here: the worst
                        case for throughput
  software-compositing  --disable-gpu (what the browser tests use): the WebGL
                        canvas is read back into a software bitmap for every
                        frame, and the page's main thread waits for each
                        software-rendered frame (70-150 ms here): the worst
                        case for latency

Both emulate a GPU's work on this machine's two cores, which the trainer
shares; "targets" says which are met in which configuration.

Targets:
  latency_ms       a finished iteration reaches the browser within 100 ms of
                   the trainer's event (event time in the trainer callback ->
                   the status line showing that iteration in the page's DOM,
                   both on this machine's wall clock), at the default pace
  throughput       training with one browser connected >= 80 % of headless
                   (iterations per second, pace "as fast as possible";
                   headless = the bare Trainer in a thread, no server; runs
                   are interleaved to even out the machine's load)
  page_load_s      page load to interactive (the Train button visible)
                   <= 3 s in headless Chromium
  mpc_in_lab       (issue 5, item 2) an MPC-lc closed-loop run in the lab with a
                   browser open: steps per second against the bare simulator,
                   the round trip of a GUI command during the run (stays
                   responsive: max < 0.5 s) and how long Stop takes (< 1 s)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import threading
import time

import numpy as np

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
BROWSER_MODES = {
    "gpu-compositing": [a for a in ARGS if a != "--disable-gpu"]
    + ["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    "software-compositing": ARGS,
}

OBSERVER_JS = r"""
() => {
  window.__seen = {};
  const re = /(Training|Paused|Done|Stopped) · Phase (\d) · iteration (\d+)\//;
  const look = (node) => {
    const t = node && node.textContent;
    if (!t || t.length > 400) return;
    const m = re.exec(t);
    if (m) { const k = m[2] + ":" + m[3]; if (!(k in window.__seen)) window.__seen[k] = Date.now(); }
  };
  new MutationObserver((muts) => {
    for (const m of muts) { look(m.target); for (const n of m.addedNodes) look(n); }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
}
"""


def _pct(a, q):
    return float(np.percentile(np.asarray(a, float), q)) if len(a) else None


def scenario(preset: str, it1: int, it2: int):
    from pdhp_lab.scenario_io import resolve_scenario

    return resolve_scenario(preset).with_params(max_iter_phase1=it1, max_iter_phase2=it2, eps1=0.0, eps2=0.0)


def headless_rate(sc, n_seeds: int = 1) -> float:
    from pdhp_lab.learn import IterationEvent, Trainer

    n = [0]

    def cb(ev):
        if isinstance(ev, IterationEvent):
            n[0] += 1

    tr = Trainer(sc, n_seeds=n_seeds, on_event=cb)
    t0 = time.perf_counter()
    th = threading.Thread(target=tr.run, daemon=True)
    th.start()
    th.join()
    return n[0] / (time.perf_counter() - t0)


def lab_rate(lab, sc, n_seeds: int = 1) -> float:
    lab.set_run_options(n_seeds=n_seeds)
    if lab.scenario != sc:
        lab.load_scenario(sc)
        lab.flush()
        time.sleep(1.5)               # the browser renders the new scene: not training time
    lab.set_pace("as fast as possible")
    t0 = time.perf_counter()
    lab.train()
    lab.wait(timeout=600)
    return lab.iterations_done / (time.perf_counter() - t0)


def _mpc_steps_headless(sc, n_steps: int) -> float:
    """Steps per second of MPC-lc in the bare simulator over the first n_steps."""
    from pdhp_lab.evaluate import simulate
    from pdhp_lab.mpc import MPCController

    class Enough(Exception):
        pass

    def on_step(k):
        if k >= n_steps:
            raise Enough

    t0 = time.perf_counter()          # (the controller's construction counts, as in the lab)
    ctrl = MPCController(sc, kind="lc")
    try:
        simulate(sc, ctrl, n=1, on_step=on_step)
    except Enough:
        pass
    return n_steps / (time.perf_counter() - t0)


def mpc_in_lab(lab, sc, n_steps: int) -> dict:
    """Run MPC-lc in the lab until n_steps, poking it with commands, then Stop."""
    lab.load_scenario(sc)
    lab.set_run_options(method="mpc-lc")
    t0 = time.perf_counter()
    lab.train()
    rtt = []
    while lab._mpc_steps[0] < n_steps and lab.state == "training":
        t = time.perf_counter()
        lab.set_pace("4 iterations/s" if len(rtt) % 2 else "2 iterations/s")
        lab.flush(timeout=10)
        rtt.append(time.perf_counter() - t)
        time.sleep(0.2)
    k = lab._mpc_steps[0]
    rate = k / (time.perf_counter() - t0)
    t = time.perf_counter()
    lab.stop()
    stop_s = time.perf_counter() - t
    lab.set_run_options(method="pdhp")
    lab.reset()
    return {"steps": k, "lab_steps_per_s": round(rate, 1),
            "command_round_trip_ms_median": round(1e3 * statistics.median(rtt), 1) if rtt else None,
            "command_round_trip_ms_max": round(1e3 * max(rtt), 1) if rtt else None,
            "stop_s": round(stop_s, 3),
            "ok": bool(rtt) and max(rtt) < 0.5 and stop_s < 1.0}


def _open(browser, lab):
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    page = ctx.new_page()
    page.goto(lab.url)
    page.get_by_role("button", name="Train").wait_for(state="visible", timeout=60_000)
    return ctx, page


def page_load(browser, lab, reps: int) -> dict:
    loads = []
    for _ in range(reps + 1):
        t0 = time.perf_counter()
        ctx, _page = _open(browser, lab)
        loads.append(time.perf_counter() - t0)
        ctx.close()
    return {"runs": [round(v, 3) for v in loads], "median": round(statistics.median(loads), 3),
            "max": round(max(loads), 3), "target_max": 3.0, "ok": statistics.median(loads) <= 3.0}


def latency(browser, lab, preset: str, it: int) -> dict:
    """Trainer event -> status line in the DOM, per pace (the default pace first)."""
    from pdhp_lab.app.lab import DEFAULT_PACE

    ctx, page = _open(browser, lab)
    time.sleep(1.0)
    lat = {}
    for pace in dict.fromkeys((DEFAULT_PACE, "4 iterations/s", "as fast as possible")):
        page.evaluate(OBSERVER_JS)
        lab.load_scenario(scenario(preset, it, it))
        lab.set_pace(pace)
        lab.train()
        lab.wait(timeout=600)
        time.sleep(0.5)
        seen = page.evaluate("window.__seen")
        ms, py = [], []
        sent = {}
        for key, t_r in lab.render_times:
            sent.setdefault(tuple(key), t_r)
        for (ph, i), t_ev in lab.event_times.items():
            t_b = seen.get(f"{ph}:{i}")
            if t_b is not None:
                ms.append(t_b - t_ev * 1000.0)
            if (ph, i) in sent:
                py.append((sent[(ph, i)] - t_ev) * 1000.0)
        lat[pace] = {"n_events": len(lab.event_times), "n_seen": len(ms),
                     "median_ms": round(statistics.median(ms), 1) if ms else None,
                     "p90_ms": round(_pct(ms, 90), 1) if ms else None,
                     "max_ms": round(max(ms), 1) if ms else None,
                     "server_side_median_ms": round(statistics.median(py), 1) if py else None,
                     "server_side_max_ms": round(max(py), 1) if py else None}
        lab.reset()
    ctx.close()
    d = lat[DEFAULT_PACE]
    return {"by_pace": lat, "default_pace": DEFAULT_PACE, "target_ms": 100.0,
            "ok": d["p90_ms"] is not None and d["p90_ms"] <= 100.0,
            "note": "at 'as fast as possible' several iterations may share one "
                    "frame (the view draws at most 4 times/s); the last one "
                    "of each frame is shown, earlier ones are never displayed"}


def throughput(browser, lab, sc, reps: int, n_seeds: int) -> dict:
    """Interleave headless, lab + browser, lab alone (iterations per second)."""
    h, wb, nb = [], [], []
    lab.load_scenario(sc)
    for _ in range(reps):
        h.append(headless_rate(sc, n_seeds))
        ctx, _page = _open(browser, lab)
        time.sleep(1.5)               # the page's first render and fade-in
        wb.append(lab_rate(lab, sc, n_seeds))
        lab.reset()
        ctx.close()
        time.sleep(0.5)
        nb.append(lab_rate(lab, sc, n_seeds))
        lab.reset()
        time.sleep(0.3)
    hm, wm, nm = statistics.median(h), statistics.median(wb), statistics.median(nb)
    return {
        "preset": sc.name, "seeds": n_seeds,
        "iterations_per_run": sc.params.max_iter_phase1 + sc.params.max_iter_phase2,
        "headless_it_per_s": [round(v, 2) for v in h],
        "lab_one_browser_it_per_s": [round(v, 2) for v in wb],
        "lab_no_browser_it_per_s": [round(v, 2) for v in nb],
        "ratio_browser_vs_headless": round(wm / hm, 3),
        "ratio_lab_no_browser_vs_headless": round(nm / hm, 3),
        "target_ratio": 0.8, "ok": wm / hm >= 0.8,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--smoke", action="store_true",
                    help="the smallest run that exercises every section (for the test suite; its numbers mean little)")
    ap.add_argument("--preset", default="single-obstacle")
    ap.add_argument("--mpc-preset", default="three-obstacles")
    ap.add_argument("--throughput-preset", default="three-obstacles",
                    help="the throughput runs' scenario (three obstacles: ~1.5 s per run; one obstacle "
                         "trains 60 passes in ~0.6 s, too short to time on a noisy machine)")
    ap.add_argument("--throughput-seeds", type=int, default=100,
                    help="seeds of the throughput runs (100: ~1.5 s per run with the compiled learner; one "
                         "seed trains 60 passes of three-obstacles in ~0.06 s, less than the lab's fixed costs)")
    ap.add_argument("--mode", choices=("both", *BROWSER_MODES), default="both",
                    help="browser configuration(s) to measure")
    args = ap.parse_args()
    reps = 1 if args.smoke else 2 if args.quick else 5
    it = 3 if args.smoke else 8 if args.quick else 15           # passes per phase in the latency runs
    it_thr = 3 if args.smoke else 15 if args.quick else 30      # passes per phase in the throughput runs
    modes = list(BROWSER_MODES) if args.mode == "both" else [args.mode]

    from contextlib import redirect_stdout
    from io import StringIO

    from playwright.sync_api import sync_playwright

    from pdhp_lab.app.lab import Lab

    out: dict = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                             "load_avg_1min": os.getloadavg()[0]},
                 "page_load_s": {}, "latency_ms": {}, "throughput": {}}
    sc = scenario(args.throughput_preset, it_thr, it_thr)
    with redirect_stdout(StringIO()):
        lab = Lab(port=0, scenario=sc)
    try:
        with sync_playwright() as p:
            for mode in modes:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True,
                                            args=BROWSER_MODES[mode])
                out["page_load_s"][mode] = page_load(browser, lab, reps)
                out["latency_ms"][mode] = latency(browser, lab, args.preset, it)
                out["throughput"][mode] = throughput(browser, lab, sc, 1 if args.smoke else 2 * reps - 1,
                                                     3 if args.smoke else args.throughput_seeds)
                if mode == modes[0]:
                    # -- an MPC run in the lab, with a browser open ------------------
                    from pdhp_lab.scenario_io import resolve_scenario

                    msc = resolve_scenario(args.mpc_preset)
                    n_steps = 20 if args.smoke else 200 if args.quick else 600
                    ctx, _page = _open(browser, lab)
                    m = mpc_in_lab(lab, msc, n_steps)
                    m["headless_steps_per_s"] = round(_mpc_steps_headless(msc, n_steps), 1)
                    m["ratio_lab_vs_headless"] = round(m["lab_steps_per_s"] / m["headless_steps_per_s"], 3)
                    m["preset"] = args.mpc_preset
                    m["browser_mode"] = mode
                    out["mpc_in_lab"] = m
                    ctx.close()
                browser.close()
    finally:
        with redirect_stdout(StringIO()):
            lab.close()
    out["machine"]["load_avg_1min_end"] = os.getloadavg()[0]
    out["targets"] = {m: {k: out[k][m]["ok"] for k in ("page_load_s", "latency_ms", "throughput")}
                      for m in modes}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
