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

Issue 13 ("the lab as a what-if instrument"), in the software-compositing browser:
  whatif_ms        an obstacle's y typed into the page (the input event) -> the first
                   animation frame that draws the new what-if trajectory (its scene
                   node replaced in the page's scene tree), page clock: median
                   <= 100 ms, p90 <= 200 ms
  retrain_s        the log10 mu slider dragged and released in the page, with
                   "Retrain on change" ticked -> the retrained result in the page
                   (its "Retrained on change N" in the DOM), 1 seed: median <= 0.5 s
                   on single-obstacle, <= 1 s on three-obstacles
  sweep            the Sweep tab's default sweep (mu x beta_a, 8 x 8 cells, 20
                   seeds each) on single-obstacle, started from the page: <= 60 s;
                   meanwhile page round trips (a GUI change in the page -> the
                   server's answer in the DOM) <= 100 ms
  page_load_s      as above, for issue 13's "page interactive <= 2 s"
  page_load_bare_viser_s  the same for a viser server with only a "Train" button (viser's floor)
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


def _box(page, label: str):
    """The input of the lab's text box labelled ``label`` (viser's text input has no ``for``
    link from its label, so ``get_by_label`` does not find it)."""
    import re

    el = page.locator("label", has_text=re.compile("^" + re.escape(label) + "$")).first
    return el.locator("xpath=ancestor::div[.//input][1]").locator("input:not([type=hidden])").first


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


class BareViser:
    """A viser server with nothing but a "Train" button: what viser's own page costs to load
    (the floor under the lab's page_load_s)."""

    def __init__(self):
        import viser

        self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.server.gui.add_button("Train")
        self.url = f"http://127.0.0.1:{self.server.get_port()}"

    def close(self):
        self.server.stop()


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


WHATIF_JS = r"""
() => {
  window.__marks = {};
  const res = [/what-if (\d+)\)/g, /Retrained on change (\d+)\*?/g, /(J_e, median|success rate): colour from/g];
  const look = (node) => {
    const t = node && node.textContent;
    if (!t || t.length > 20000) return;
    for (const re of res) {
      re.lastIndex = 0;
      let m;
      while ((m = re.exec(t)) !== null) {
        const k = re.source.slice(0, 6) + ":" + m[1];
        if (!(k in window.__marks)) window.__marks[k] = Date.now();
      }
    }
  };
  new MutationObserver((muts) => {
    for (const m of muts) { look(m.target); for (const n of m.addedNodes) look(n); }
  }).observe(document.body, {subtree: true, childList: true, characterData: true});
}
"""


TIMED_JS = r"""
(el, a) => new Promise((resolve) => {
  // page clock: from this action to the first DOM change that shows `a.want`
  const t0 = performance.now();
  if (a.node) {                         // watch a scene node: the first animation frame that draws its new version
    const tree = window.__viserSceneTree;
    const before = tree.getState()[a.node];
    const tick = () => {
      const now = tree.getState()[a.node];
      if (now && now !== before) { resolve(performance.now() - t0); return; }
      if (performance.now() - t0 > 10000) { resolve(null); return; }
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }
  const seen = (n) => n && n.textContent && n.textContent.length < 20000 && n.textContent.includes(a.want);
  const obs = new MutationObserver((muts) => {
    if (a.node) return;
    for (const m of muts) {
      if (seen(m.target) || [...m.addedNodes].some(seen)) { obs.disconnect(); resolve(performance.now() - t0); return; }
    }
  });
  obs.observe(document.body, {subtree: true, childList: true, characterData: true});
  setTimeout(() => { obs.disconnect(); resolve(null); }, 10000);
  if (a.value !== undefined) {          // type a value as the keyboard would (React's own setter), then Enter
    const set = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;
    set.call(el, a.value);
    el.dispatchEvent(new Event("input", {bubbles: true}));
    el.dispatchEvent(new KeyboardEvent("keydown", {key: "Enter", bubbles: true}));
  } else {
    el.click();
  }
})
"""


def _mark(page, kind: str, n) -> float | None:
    key = {"whatif": "what-i", "retrain": "Retrai", "metric": "(J_e, "}[kind] + ":" + str(n)
    return page.evaluate(f"window.__marks[{json.dumps(key)}] || null")


def _wait(cond, timeout: float = 30.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(0.005)
    return None


def whatif_latency(browser, reps: int, gap_s: float = 0.2) -> dict:
    """Typed obstacle position -> the what-if rollout shown in the page (page clock), edits
    ``gap_s`` apart; with the server's part of it (edit received -> what-if computed -> its
    batch sent, perf_counter in the lab's process)."""
    from pdhp_lab.app.lab import Lab

    lab = Lab(port=0, preset="single-obstacle", pace="as fast as possible")
    try:
        lab.train()
        lab.wait(timeout=300)
        ctx, page = _open(browser, lab)
        page.evaluate(WHATIF_JS)
        page.get_by_role("tab", name="Scenario").click()
        lab.select_obstacle(0)
        box = _box(page, "y [m]")
        _wait(box.is_enabled)
        y0 = lab.scenario.obstacles[0].y
        ms = []
        n0, s0 = len(lab.whatif_times), len(lab.whatif_shown)
        for k in range(reps):
            v = box.evaluate(TIMED_JS, {"value": f"{y0 + (0.5 if k % 2 == 0 else -0.5) + 0.01 * k:.2f}",
                                        "want": "", "node": "/whatif/trajectory"})
            if v is not None:
                ms.append(v)
            time.sleep(gap_s)
        computed = [1e3 * (b - a) for a, b in lab.whatif_times[n0:]]
        sent = [1e3 * (b - a) for a, b in lab.whatif_shown[s0:]]
        ctx.close()
    finally:
        lab.close()
    med = (lambda v: round(statistics.median(v), 1) if v else None)
    return {"runs": len(ms), "gap_s": gap_s, "median_ms": med(ms),
            "p90_ms": round(_pct(ms, 90), 1) if ms else None, "max_ms": round(max(ms), 1) if ms else None,
            "server_computed_median_ms": med(computed), "server_sent_median_ms": med(sent),
            "target": "median <= 100 ms, p90 <= 200 ms",
            "ok": bool(ms) and statistics.median(ms) <= 100 and _pct(ms, 90) <= 200}


def retrain_latency(browser, preset: str, reps: int, target_s: float) -> dict:
    """The log10 mu slider released in the page -> the retrained result in the page (1 seed)."""
    import re

    from pdhp_lab.app.lab import Lab

    lab = Lab(port=0, preset=preset, pace="as fast as possible", retrain_on_change=True)
    try:
        ctx, page = _open(browser, lab)
        page.evaluate(WHATIF_JS)
        page.get_by_role("tab", name="Parameters").click()
        lab_el = page.locator("label", has_text=re.compile("^log₁₀ μ$")).first
        thumb = page.locator(f"[id='{lab_el.get_attribute('for')}']").locator("[role=slider]").first
        thumb.scroll_into_view_if_needed()
        time.sleep(0.5)
        s = []
        train_s = []
        for k in range(reps):
            box = thumb.bounding_box()
            x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            before = lab.snapshot()["result"]
            page.mouse.move(x, y)
            page.mouse.down()
            page.mouse.move(x + (25 if k % 2 == 0 else -25), y, steps=5)
            t0 = page.evaluate("Date.now()")
            page.mouse.up()
            res = _wait(lambda: (lab.result if lab.result is not before and lab.result is not None
                                 and lab.result.live and not lab.snapshot()["live"]["running"] else None), 30)
            if res is None:
                continue
            t1 = _wait(lambda: _mark(page, "retrain", res.run), 10)
            if t1:
                s.append((t1 - t0) / 1e3)
                train_s.append(lab.snapshot()["live"]["last"].get("seconds", float("nan")))
            time.sleep(0.3)
        ctx.close()
    finally:
        lab.close()
    return {"preset": preset, "runs": len(s), "median_s": round(statistics.median(s), 3) if s else None,
            "max_s": round(max(s), 3) if s else None,
            "training_s_median": round(statistics.median(train_s), 3) if train_s else None,
            "target_median_s": target_s, "ok": bool(s) and statistics.median(s) <= target_s}


def sweep_in_lab(browser, smoke: bool) -> dict:
    """The Sweep tab's default sweep started in the page, with page round trips meanwhile."""
    from pdhp_lab.app.lab import Lab

    lab = Lab(port=0, preset="single-obstacle", pace="as fast as possible")
    try:
        ctx, page = _open(browser, lab)
        page.evaluate(WHATIF_JS)
        page.get_by_role("tab", name="Sweep").click()
        if smoke:
            for label, v in (("Axis 1 cells", "2"), ("Axis 2 cells", "2"), ("Seeds per cell", "2")):
                b = _box(page, label)
                b.fill(v)
                b.press("Enter")
            time.sleep(0.3)
        t0 = time.perf_counter()
        page.get_by_role("button", name="Run sweep").click()
        _wait(lambda: lab.sweep is not None, 10)
        rtt = []
        k = 0
        show = page.get_by_label("Show", exact=True)
        while lab.sweep.running and time.perf_counter() - t0 < 600:
            # a page round trip: choose another metric; the server redraws the heatmap's legend
            target = "J_e, median" if k % 2 == 0 else "success rate"
            show.click()
            opt = page.get_by_role("option", name=target, exact=True)
            opt.wait_for(timeout=5000)
            v = opt.evaluate(TIMED_JS, {"want": target + ": colour from"})
            if v is not None:
                rtt.append(v)
            k += 1
            time.sleep(0.3)
        lab.wait_sweep(600)
        elapsed = time.perf_counter() - t0
        v = lab.sweep
        ctx.close()
    finally:
        lab.close()
    return {"cells": v.cells_total, "seeds_per_cell": v.specs[0].seeds, "trainings": len(v.rows[0]),
            "elapsed_s": round(elapsed, 1), "round_trips": len(rtt),
            "round_trip_ms_median": round(statistics.median(rtt), 1) if rtt else None,
            "round_trip_ms_p90": round(_pct(rtt, 90), 1) if rtt else None,
            "round_trip_ms_max": round(max(rtt), 1) if rtt else None,
            "target": "<= 60 s, round trips <= 100 ms",
            "ok": elapsed <= 60 and bool(rtt) and _pct(rtt, 90) <= 100}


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
    ap.add_argument("--only-whatif", action="store_true",
                    help="only issue 13's measurements (what-if, retrain, sweep, page load)")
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
    out["issue13"] = {}
    out["targets_issue13"] = {}
    with sync_playwright() as p:
        for mode in modes:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=BROWSER_MODES[mode])
            r: dict = {}
            with redirect_stdout(StringIO()):
                r["whatif_ms"] = whatif_latency(browser, 3 if args.smoke else 20)
                # the same edits a second apart: the page's canvas idle when each arrives
                r["whatif_isolated_ms"] = whatif_latency(browser, 3 if args.smoke else 20, gap_s=1.0)
                r["retrain_s"] = {pre: retrain_latency(browser, pre, 2 if args.smoke else 8, t)
                                  for pre, t in (("single-obstacle", 0.5), ("three-obstacles", 1.0))}
                r["sweep"] = sweep_in_lab(browser, args.smoke)
                lab = Lab(port=0, preset="single-obstacle")
                pl = page_load(browser, lab, reps)
                lab.close()
                bare = BareViser()
                r["page_load_bare_viser_s"] = {k: v for k, v in page_load(browser, bare, reps).items()
                                               if k not in ("target_max", "ok")}
                bare.close()
            browser.close()
            r["page_load_s"] = dict(pl, target_max=2.0, ok=pl["median"] <= 2.0)
            out["issue13"][mode] = r
            out["targets_issue13"][mode] = {"whatif_ms": r["whatif_ms"]["ok"],
                                            "whatif_isolated_ms": r["whatif_isolated_ms"]["ok"],
                                            **{f"retrain_s {k}": v["ok"] for k, v in r["retrain_s"].items()},
                                            "sweep": r["sweep"]["ok"], "page_load_s": r["page_load_s"]["ok"]}
    if args.only_whatif:
        print(json.dumps(out, indent=1))
        return 0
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
