"""``pdhp-lab reproduce``: the paper's tables and figures, measured here.

Writes DIR/report.md (every measured number beside the paper's, and a plain
statement of agreement or disagreement), DIR/report.json (the same numbers,
machine-readable) and PNG figures. ``--quick`` runs fewer tests.

  Table I    single-obstacle, P-DHP (beta_a) vs CS-based RL (alpha_a) at 0.05/0.1/0.2/0.4
  Fig. 4     J_r1 and J_r2 per iteration (single-obstacle, seed 0)
  Fig. 5     phase-2 trajectory per iteration (single-obstacle, seed 0)
  Fig. 6     eta_o entries per iteration (single-obstacle, seed 0)
  Fig. 8     closest distance to the obstacle over the tests (box plot)
  Table II   three-obstacles at v_r = 1, 1.3, 1.6: path length and J_e, P-DHP / MPC-dc / MPC-lc
  Fig. 9     the three methods' trajectories at v_r = 1.6
  Table III  one-step compute time (path following, collision avoidance, total, each MPC)
  Targets    of the issue "Avoidance that wins", each met or not with the measured number:
             three-obstacles success and clearance, P-DHP against both MPCs, single-obstacle
             clearance / J_e / path, phase 2 stopped by eps_2 on every preset, Table I, and the
             random scenes of pdhp_lab.scenes (22 categories)
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .atomic import save_figure, write_atomic
from .config import Scenario
from .evaluate import J_E_READINGS, j_e_by_reading, obstacle_arrays, rollout_metrics, simulate
from .learn import Learner, PDHPPolicy
from .scenario_io import resolve_scenario
from .sweep.engine import kill_pool

__all__ = ["reproduce", "reproduce_command", "PAPER"]

LRS = (0.05, 0.1, 0.2, 0.4)
# Table I's learners: (row, method, its actor learning rate, Variant fields). The paper's CS-based RL
# (features tanh(e) only, the scenario's mu) and the warm-started one with obstacle features (D15).
CS_LITERAL = {"cs_features": "error", "cs_mu_ratio": False}
TABLE1_ROWS = (("pdhp", "pdhp", "beta_a", {}), ("cs-rl", "cs-rl", "alpha_a", {}),
               ("cs-rl-literal", "cs-rl", "alpha_a", CS_LITERAL))
TABLE1_LABELS = (("pdhp", "P-DHP", "β_a"), ("cs-rl", "CS-based RL, warm start (D15)", "α_a"),
                 ("cs-rl-literal", "CS-based RL as printed", "α_a"))
SPEEDS = (1.0, 1.3, 1.6)
CONVERGENCE_PRESETS = ("single-obstacle", "s-curve", "circle")   # (+ three-obstacles at each speed)
SCENES = {False: (46, 5), True: (2, 2)}       # random scenes per category, seeds (full, --quick)
PAPER = {
    "table1": {  # success counts of 100
        "pdhp": {0.05: 100, 0.1: 100, 0.2: 100, 0.4: 100},
        "cs-rl": {0.05: 100, 0.1: 98, 0.2: 95, 0.4: 90},
    },
    "table2": {  # path length [m], J_e
        1.0: {"pdhp": (72.739, 1.091), "mpc-dc": (74.795, 1.277), "mpc-lc": (76.766, 1.543)},
        1.3: {"pdhp": (72.793, 1.169), "mpc-dc": (74.494, 1.296), "mpc-lc": (75.892, 1.593)},
        1.6: {"pdhp": (73.026, 1.311), "mpc-dc": (75.823, 1.506), "mpc-lc": (76.133, 1.793)},
    },
    "table3_ms": {"path_following": 1.22, "collision_avoidance": 1.59, "total": 2.81,
                  "mpc-dc": 191.2, "mpc-lc": 272.9},
    "fig4_converges_within": 30,
}


def _train(sc: Scenario, method: str, seeds, capture: bool = False):
    L = Learner(sc, method, seeds=seeds)
    traj = {1: [], 2: []}
    for ph in L.phases():
        for it, pr in L.iterate(ph):
            if capture:
                traj[ph].append((pr.q[:, 0].copy(), None if pr.q_nominal is None else pr.q_nominal[:, 0].copy()))
    res = L.result()
    return L, res, traj


def _policy_timing(sc: Scenario, W_a, eta, repeats: int = 1) -> dict:
    """Median per-step time [ms] of the deployed policy's two parts, on a full rollout."""
    full = simulate(sc, PDHPPolicy(sc, W_a, None, eta, "pdhp"), n=1, compiled=False)
    pf = simulate(sc, PDHPPolicy(sc, W_a, None, None, "pdhp"), n=1, compiled=False)
    t_full = float(np.median(full.step_time_s) * 1e3)
    t_pf = float(np.median(pf.step_time_s) * 1e3)
    return {"path_following": t_pf, "collision_avoidance": max(t_full - t_pf, 0.0), "total": t_full}


def _mpc_run(sc_doc: dict, kind: str) -> dict:
    """One MPC closed loop (a worker process): metrics, solver failures, median solve time, the path."""
    from .mpc import MPCController
    from .scenario_io import parse_scenario

    sc = parse_scenario(sc_doc, "reproduce")
    ctrl = MPCController(sc, kind)
    ro = simulate(sc, ctrl, n=1)
    m = rollout_metrics(sc, ro)[0]
    return {"metrics": m, "solver_failures": int(ctrl.failures),
            "solve_ms": float(np.median(ctrl.solve_times_s) * 1e3), "q": ro.q[:, 0].copy(),
            "J_e_by_reading": {k: _nan_median(v) for k, v in j_e_by_reading(sc, ro).items()}}


def _mpc_pool(jobs: list[tuple[float, str, Scenario]], workers: int):
    """Start the MPC runs in worker processes (spawn: no fork of a process with numba's threads);
    returns {(v_r, kind): future}. With workers = 0 they run here, one after the other."""
    from concurrent.futures import Future

    from .scenario_io import scenario_to_dict

    if workers <= 0:
        out = {}
        for v, kind, sc in jobs:
            f = Future()
            f.set_result(_mpc_run(scenario_to_dict(sc), kind))
            out[(v, kind)] = f
        return None, out
    from .sweep.engine import start_pool, submit_quietly

    pool = start_pool(workers)
    return pool, {(v, kind): submit_quietly(pool, _mpc_run, scenario_to_dict(sc), kind) for v, kind, sc in jobs}


def reproduce(out: Path, quick: bool = False, progress=None, workers: int | None = None) -> dict:
    """Every experiment of the paper; the six MPC runs of Table II go to ``workers`` processes
    (default: the CPU count, at most 6) while this process trains the learners."""
    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    n_tests = 10 if quick else 100
    n_t2 = n_tests                       # the targets are medians over 100 seeds
    steps_total = len(LRS) * len(TABLE1_ROWS) + 1 + len(SPEEDS) * 4 + 1 + len(CONVERGENCE_PRESETS) + 1
    done = [0]

    def tick(text):
        done[0] += 1
        if progress:
            progress.update(done[0] / steps_total, text, force=True)

    three = resolve_scenario("three-obstacles")
    jobs = [(v, kind, replace(three, v_r=v)) for v in SPEEDS for kind in ("dc", "lc")]
    workers = min(os.cpu_count() or 1, len(jobs)) if workers is None else int(workers)
    pool = None
    try:
        pool, mpc = _mpc_pool(jobs, workers)
        return _reproduce(out, R_base={"quick": quick, "n_tests": n_tests, "n_seeds_table2": n_t2,
                                              "mpc_workers": workers,
                                              "detect_half_angle_deg": three.params.detect_half_angle_deg},
                          n_tests=n_tests, n_t2=n_t2, three=three, mpc=mpc, tick=tick, t_start=t_start)
    except KeyboardInterrupt:
        if pool is not None:
            kill_pool(pool)             # the MPC runs take a minute: do not wait for them
            pool = None
        raise
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)


def _reproduce(out: Path, R_base: dict, n_tests: int, n_t2: int, three: Scenario, mpc: dict, tick,
               t_start: float) -> dict:
    R: dict = dict(R_base)
    base = resolve_scenario("single-obstacle")
    # -- Table I (+ Fig. 8 from the default-parameter runs), through the sweep engine -----------
    from .sweep import parse_spec, run_sweep

    t1 = {row: {} for row, _, _, _ in TABLE1_ROWS}
    clear = {}
    for row, method, rate, variant in TABLE1_ROWS:
        spec = parse_spec({"name": f"table1-{row}", "base": "single-obstacle", "methods": [method],
                           "seeds": n_tests, "variant": variant, "axes": [{"name": rate, "values": list(LRS)}]})
        run = run_sweep(spec, None, on_cell=lambda cell, rows, m=row, r=rate: tick(
            f"Table I: {m} at actor learning rate {cell.value_dict()[r]}"))
        if run.interrupted:             # Ctrl-C: the sweep engine kept its finished cells; stop here,
            raise KeyboardInterrupt     # before any file of the output folder is touched
        for lr in LRS:
            ms = sorted((x for x in run.rows if x[rate] == lr), key=lambda x: x["seed"])
            bad = [x["error"] for x in ms if x.get("error")]
            if bad:
                raise RuntimeError(f"Table I, {row} at {rate} = {lr}: {bad[0]}")
            t1[row][lr] = {
                "success": sum(m["success"] for m in ms), "tests": len(ms),
                "collisions": sum(m["collided"] for m in ms), "diverged": sum(m["diverged"] for m in ms),
                "phase1_within_30": sum(0 < m["phase1_iterations"] <= 30 and not m["diverged"] for m in ms),
                "min_clearance_m": [m["min_clearance_m"] for m in ms],
            }
    # paper defaults: beta_a = 0.4 (P-DHP), alpha_a = 0.2 (both)
    clear["pdhp"] = t1["pdhp"][0.4]["min_clearance_m"]
    clear["cs-rl"] = t1["cs-rl"][0.2]["min_clearance_m"]
    clear["cs-rl-literal"] = t1["cs-rl-literal"][0.2]["min_clearance_m"]
    R["table1"] = t1
    # -- Figs. 4-6: seed 0 at the paper's parameters ----------------------------------------
    L0, res0, traj = _train(base, "pdhp", [0], capture=True)
    R["fig4"] = {"J_r1": L0.J_r1[0], "J_r2": L0.J_r2[0],
                 "phase1_iterations": int(L0.iters[1][0]), "phase2_iterations": int(L0.iters[2][0])}
    R["fig6"] = {"eta_per_iteration": L0.eta_hist[0]}
    R["fig5"] = {"iterations": len(traj[2]), "deployed": res0.metrics[0]}
    tick("Figs. 4-6: one seed at the paper's parameters")
    # -- Table II, Fig. 9, Table III -----------------------------------------------------------
    t2 = {}
    fig9 = {}
    timing = {}
    for v in SPEEDS:
        sc = replace(three, v_r=v)
        row = {}
        Lp, resp, _ = _train(sc, "pdhp", range(n_t2))
        row["pdhp"] = _learner_row(Lp, resp)
        Lc, resc, _ = _train(sc, "cs-rl", range(n_t2))      # the warm-started baseline (D15), not in the paper
        row["cs-rl"] = _learner_row(Lc, resc)
        best = int(np.argmax([m["success"] for m in resp.metrics]))
        if v == 1.0:
            timing["pdhp"] = _policy_timing(sc, Lp.W_a[best], Lp.eta[best])
        if v == SPEEDS[-1]:
            fig9["pdhp"] = resp.rollout.q[:, best].copy()
            fig9["cs-rl"] = resc.rollout.q[:, int(np.argmax([m["success"] for m in resc.metrics]))].copy()
        tick(f"Table II: P-DHP at v_r = {v}")
        tick(f"Table II: CS-based RL at v_r = {v}")
        t2[v] = row
    for v in SPEEDS:
        for kind in ("dc", "lc"):
            r = mpc[(v, kind)].result()
            m = r["metrics"]
            t2[v][f"mpc-{kind}"] = {"path_length_m": m["path_length_m"], "J_e": m["J_e"],
                                    "success": int(m["success"]), "seeds": 1,
                                    "min_clearance_m": m["min_clearance_m"],
                                    "solver_failures": r["solver_failures"],
                                    "J_e_by_reading": r["J_e_by_reading"]}
            if v == 1.0:
                timing[f"mpc-{kind}"] = r["solve_ms"]
            if v == SPEEDS[-1]:
                fig9[f"mpc-{kind}"] = r["q"]
            tick(f"Table II: MPC-{kind} at v_r = {v}")
    R["table2"] = t2
    R["table3_ms"] = {**timing["pdhp"], "mpc-dc": timing["mpc-dc"], "mpc-lc": timing["mpc-lc"]}
    R["table3_ms"]["speedup_vs_faster_mpc"] = min(timing["mpc-dc"], timing["mpc-lc"]) / max(timing["pdhp"]["total"], 1e-9)
    R["targets"] = _targets(R, n_tests, tick)
    figs = _figures(out, base, traj, L0, clear, three, fig9)
    R["figures"] = figs
    R["elapsed_s"] = time.perf_counter() - t_start
    tick("figures and report")
    _write(out, R)
    return R


def _learner_row(L, res) -> dict:
    """Table II's numbers for a trained learner: medians over its successful seeds (all if none)."""
    ok = [j for j, m in enumerate(res.metrics) if m["success"]]
    idx = ok or list(range(len(res.metrics)))
    pick = [res.metrics[j] for j in idx]
    readings = j_e_by_reading(L.sc, res.rollout)
    return {"path_length_m": float(np.median([m["path_length_m"] for m in pick])),
            "J_e": float(np.median([m["J_e"] for m in pick])),
            "success": len(ok), "seeds": len(res.metrics),
            "min_clearance_m": float(min(m["min_clearance_m"] for m in res.metrics)),
            "phase2_converged": int(L.converged[2].sum()),
            # J_e under the other readings of the interval K (evaluate.j_e_by_reading; not targets)
            "J_e_by_reading": {k: _nan_median(v[idx]) for k, v in readings.items()}}


def _readings_table(R: dict) -> list[str]:
    """Table II's J_e under the three readings of its interval K (not targets)."""
    names = {"r_d": "an obstacle within r_d (the J_e above)", "ahead": "within r_d and ahead (not yet passed)",
             "sector": "within r_d and in the ±{:g}° sector".format(R["detect_half_angle_deg"])}
    L = ["The paper's J_e averages over \"the time interval in obstacle avoidance\". The J_e above, and the "
         "targets, read that as every step with an obstacle within r_d; two other readings of the same runs "
         "(evaluate.j_e_by_reading; docs/algorithm.md, \"What the targets measure\"):", "",
         "| v_r | K: the steps with | pdhp | cs-rl | mpc-dc | mpc-lc |", "|---|---|---|---|---|---|"]
    for v in SPEEDS:
        row = R["table2"][v]
        for k in J_E_READINGS:
            L.append(f"| {v} | {names[k]} | " + " | ".join(
                _f(row[m]["J_e_by_reading"][k]) for m in ("pdhp", "cs-rl", "mpc-dc", "mpc-lc")) + " |")
    return L


def _nan_median(x) -> float | None:
    """The median of the finite entries of x; None if there is none (JSON has no NaN)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if len(x) else None


def _targets(R: dict, n_tests: int, tick) -> dict:
    """The measurements behind the issue "Avoidance that wins"'s targets (beyond Tables I and II):
    single-obstacle at the paper's parameters, phase 2's stopping on each preset, random scenes."""
    from .scenes import by_category, category_scenes, category_table, run_scenes, speed_table, summary

    T: dict = {"presets": {}}
    for name in CONVERGENCE_PRESETS:
        L, res, _ = _train(resolve_scenario(name), "pdhp", range(n_tests))
        ms = res.metrics
        ok = [m for m in ms if m["success"]] or ms
        T["presets"][name] = {
            "seeds": len(ms), "success": sum(m["success"] for m in ms),
            "phase2_converged": int(L.converged[2].sum()),
            "phase2_iterations_median": float(np.median(L.iters[2])),
            "min_clearance_m": float(min(m["min_clearance_m"] for m in ms)),
            "min_clearance_m_median": float(np.median([m["min_clearance_m"] for m in ms])),
            "J_e": float(np.median([m["J_e"] for m in ok])),
            "path_length_m": float(np.median([m["path_length_m"] for m in ok])),
        }
        tick(f"targets: {name}, {n_tests} seeds")
    per_cat, seeds = SCENES[R["quick"]]
    rows = run_scenes(category_scenes(per_cat, seed=2026), seeds)
    T["random_scenes"] = {"per_category": per_cat, "seeds": seeds, "scene_seed": 2026, **summary(rows),
                          "categories": by_category(rows), "table": category_table(rows),
                          "speed_table": speed_table(rows)}
    tick(f"targets: {len(rows)} random scenes x {seeds} seeds")
    return T


def target_rows(R: dict) -> list[tuple[str, str, str, bool]]:
    """(case, target, measured, met) of every target of the issue "Avoidance that wins"."""
    T, t2 = R["targets"], R["table2"]
    out = []
    for v in SPEEDS:
        p = t2[v]["pdhp"]
        out.append((f"three-obstacles at v_r = {v}: success, min clearance over all seeds",
                    "all seeds, ≥ 0.05 m", f"{p['success']}/{p['seeds']}, {_f(p['min_clearance_m'])} m",
                    p["success"] == p["seeds"] and p["min_clearance_m"] >= 0.05))
    for v in SPEEDS:
        row = t2[v]
        p = row["pdhp"]
        for key, lab in (("path_length_m", "path length [m]"), ("J_e", "J_e")):
            mp = min(row[m][key] for m in ("mpc-dc", "mpc-lc"))
            out.append((f"three-obstacles at v_r = {v}: {lab}, P-DHP median against the better MPC",
                        "below both MPCs", f"{_f(p[key])} against {_f(mp)}", p["success"] > 0 and p[key] < mp))
    s = T["presets"]["single-obstacle"]
    out.append(("single-obstacle: min clearance", "0.05–0.5 m (lowest ≥ 0.05, median ≤ 0.5)",
                f"median {_f(s['min_clearance_m_median'])} m, lowest {_f(s['min_clearance_m'])} m",
                0.05 <= s["min_clearance_m"] and s["min_clearance_m_median"] <= 0.5))
    out.append(("single-obstacle: J_e (median)", "≤ 1.2", _f(s["J_e"]), s["J_e"] <= 1.2))
    out.append(("single-obstacle: path length (median)", "≤ 51.4 m", f"{_f(s['path_length_m'])} m",
                s["path_length_m"] <= 51.4))
    conv = [(f"{name}", x["phase2_converged"], x["seeds"]) for name, x in T["presets"].items()]
    conv += [(f"three-obstacles at {v}", t2[v]["pdhp"]["phase2_converged"], t2[v]["pdhp"]["seeds"]) for v in SPEEDS]
    for name, k, n in conv:
        out.append((f"{name}: phase 2 stopped by ε₂ within 30 passes", "≥ 95 % of seeds",
                    f"{k}/{n} ({100 * k / n:.0f} %)", k >= 0.95 * n))
    for lr in LRS:
        t = R["table1"]["pdhp"][lr]
        out.append((f"Table I, P-DHP at β_a = {lr}", "all seeds", f"{t['success']}/{t['tests']}",
                    t["success"] == t["tests"]))
    rs = T["random_scenes"]
    out.append((f"random scenes ({rs['scenes']} scenes × {rs['seeds']} seeds, 22 categories): success",
                "≥ 99 %", f"{rs['success']}/{rs['runs']} ({100 * rs['success'] / rs['runs']:.1f} %)",
                rs["success"] >= 0.99 * rs["runs"]))
    out.append(("random scenes: collisions", "none", str(rs["collided"]), rs["collided"] == 0))
    return out


def _figures(out: Path, base, traj, L0, clear, three, fig9) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []

    def obstacles(ax, sc):
        q_o, r_o = obstacle_arrays(sc)
        for (x, y), ro in zip(q_o, r_o):
            ax.add_patch(plt.Circle((x, y), ro, color="tab:blue", alpha=0.6))
            ax.add_patch(plt.Circle((x, y), ro + sc.robot.radius, fill=False, ls="--", color="tab:red"))
            ax.add_patch(plt.Circle((x, y), sc.params.r_d, fill=False, ls=":", color="lightblue"))
        P = sc.path.polyline(400)
        ax.plot(P[:, 0], P[:, 1], "k-", lw=0.8, label="reference path")
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].plot(range(1, len(L0.J_r1[0]) + 1), L0.J_r1[0], "o-")
    ax[0].set_title("$J_{r,1}^i$ (phase 1)")
    ax[1].plot(range(1, len(L0.J_r2[0]) + 1), L0.J_r2[0], "o-", color="tab:orange")
    ax[1].set_title("$J_{r,2}^i$ (phase 2)")
    for a in ax:
        a.set_xlabel("iteration i")
    fig.tight_layout()
    save_figure(fig, out / "fig4_costs.png", dpi=90)
    names.append("fig4_costs.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 3.8))
    obstacles(ax, base)
    n = max(len(traj[2]), 1)
    for i, (q, qn) in enumerate(traj[2]):
        ax.plot(q[:, 0], q[:, 1], color=plt.cm.viridis(i / n), lw=0.9)
    if traj[2] and traj[2][0][1] is not None:
        ax.plot(traj[2][0][1][:, 0], traj[2][0][1][:, 1], "k--", lw=0.8, label="nominal $\\bar e$")
    ax.set_ylim(-8, 8)
    ax.set_title("Phase-2 trajectory per iteration (early = dark, late = yellow)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, out / "fig5_trajectories.png", dpi=90)
    names.append("fig5_trajectories.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    E = np.asarray(L0.eta_hist[0])
    if E.size:
        for i in range(2):
            for j in range(2):
                ax.plot(range(1, len(E) + 1), E[:, 0, i, j], "o-", ms=3, label=f"$\\eta_1({i + 1},{j + 1})$")
    ax.set_xlabel("iteration i")
    ax.legend(fontsize=8)
    ax.set_title("Actor-2 weights per iteration")
    fig.tight_layout()
    save_figure(fig, out / "fig6_eta.png", dpi=90)
    names.append("fig6_eta.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 4))
    data = [[c for c in clear[m] if c is not None] for m in ("pdhp", "cs-rl", "cs-rl-literal")]
    ax.boxplot(data, tick_labels=["P-DHP", "CS-RL, warm", "CS-RL as printed"])
    ax.axhline(0.0, color="red", label="safe bound")
    ax.set_ylabel("closest distance - (r + r_o) [m]")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out / "fig8_clearance.png", dpi=90)
    names.append("fig8_clearance.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(11, 4))
    obstacles(ax, replace(three, v_r=SPEEDS[-1]))
    for k, style in (("pdhp", "-"), ("cs-rl", "-."), ("mpc-dc", "--"), ("mpc-lc", ":")):
        if k in fig9:
            ax.plot(fig9[k][:, 0], fig9[k][:, 1], style, lw=1.4, label=k)
    ax.legend(fontsize=8)
    ax.set_title(f"three-obstacles at v_r = {SPEEDS[-1]} m/s")
    fig.tight_layout()
    save_figure(fig, out / "fig9_three_obstacles.png", dpi=90)
    names.append("fig9_three_obstacles.png")
    plt.close(fig)
    return names


def _f(x, nd=3):
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _write(out: Path, R: dict) -> None:
    from .weights import _clean

    write_atomic(out / "report.json", json.dumps(_clean(_jsonable(R)), indent=1))
    n = R["n_tests"]
    L = [f"# pdhp-lab reproduction report{' (quick)' if R['quick'] else ''}", "",
         f"Measured by `pdhp-lab reproduce{' --quick' if R['quick'] else ''}` in {R['elapsed_s']:.0f} s. "
         "Every number below was computed in this run (report.json holds them all); "
         "the paper's value stands beside it.", ""]
    L += ["## Table I — learning success on single-obstacle", "",
          f"Success = no divergence, no collision, obstacle passed, final position error < 0.1 m, "
          f"on the deployed policy's rollout; {n} tests per row (the paper: 100). CS-based RL as printed "
          "has the features tanh(e) only and cannot see the obstacle (docs/algorithm.md); the warm-started "
          "one learns path following as P-DHP's phase 1 does, then the obstacle terms of the law (35) under "
          "one critic of the shaped cost (D15). Both stand beside the paper's CS-based RL.", "",
          "| method | actor learning rate | measured success | paper | agrees |", "|---|---|---|---|---|"]
    for lr in LRS:
        for m, lab, sym in TABLE1_LABELS:
            t = R["table1"][m][lr]
            paper = PAPER["table1"]["pdhp" if m == "pdhp" else "cs-rl"][lr]
            rate, prate = t["success"] / t["tests"], paper / 100
            agree = "yes" if abs(rate - prate) <= 0.05 else "no"
            L.append(f"| {lab} | {sym} = {lr} | {100 * rate:.0f}% ({t['success']}/{t['tests']}; "
                     f"{t['collisions']} collisions, {t['diverged']} diverged) | {paper}% | {agree} |")
    L += ["", "## Fig. 4 — costs per iteration (seed 0)", "",
          f"Phase 1 stopped after {R['fig4']['phase1_iterations']} iterations, phase 2 after "
          f"{R['fig4']['phase2_iterations']} (paper: both converge within {PAPER['fig4_converges_within']}).",
          "", f"J_r1: {', '.join(_f(x, 1) for x in R['fig4']['J_r1'])}", "",
          f"J_r2: {', '.join(_f(x, 1) for x in R['fig4']['J_r2'])}", "", "![Fig. 4](fig4_costs.png)", "",
          "## Fig. 5 — trajectories per iteration", "",
          f"Deployed policy of seed 0: success {R['fig5']['deployed']['success']}, min clearance "
          f"{_f(R['fig5']['deployed']['min_clearance_m'])} m, final error "
          f"{_f(R['fig5']['deployed']['final_tracking_error_m'])} m.", "", "![Fig. 5](fig5_trajectories.png)", "",
          "## Fig. 6 — η_o entries per iteration", "", "![Fig. 6](fig6_eta.png)", "",
          "## Fig. 8 — closest distance over the tests", "",
          "P-DHP at the paper's parameters (β_a = 0.4) and both CS-based RLs at α_a = 0.2.", ""]
    for m in ("pdhp", "cs-rl", "cs-rl-literal"):
        c = [x for x in R["table1"][m][0.4 if m == "pdhp" else 0.2]["min_clearance_m"] if x is not None]
        L.append(f"- {m}: min {_f(min(c))} m, median {_f(float(np.median(c)))} m, "
                 f"below the safe bound in {sum(x < 0 for x in c)}/{len(c)} tests")
    L += ["", "![Fig. 8](fig8_clearance.png)", "",
          "## Table II — three-obstacles: path length and J_e", "",
          f"P-DHP and CS-based RL: median over the successful seeds of {R['n_seeds_table2']} (all seeds if none "
          "succeeded). MPCs: one closed-loop run each. The paper's Table II has no CS-based RL; ours is the "
          "warm-started one of Table I (D15).", "",
          "| v_r | method | path length [m] | paper | J_e | paper | success | min clearance [m] |",
          "|---|---|---|---|---|---|---|---|"]
    verdicts = []
    for v in SPEEDS:
        row = R["table2"][v]
        for m in ("pdhp", "cs-rl", "mpc-dc", "mpc-lc"):
            x = row[m]
            pl, pj = PAPER["table2"][v].get(m, ("—", "—"))
            L.append(f"| {v} | {m} | {_f(x['path_length_m'])} | {pl} | {_f(x['J_e'])} | {pj} | "
                     f"{x['success']}/{x['seeds']} | {_f(x['min_clearance_m'])} |")
        if row["pdhp"]["success"] == 0:
            verdicts.append(f"- v_r = {v}: P-DHP succeeded on no seed, so its path length and J_e are "
                            "not comparable (the paper reports P-DHP best on both).")
            continue
        for key, lab in (("path_length_m", "path length"), ("J_e", "J_e")):
            beaten = [m for m in ("mpc-dc", "mpc-lc") if row[m][key] < row["pdhp"][key]]
            if beaten:
                verdicts.append(f"- v_r = {v}: {', '.join(beaten)} beat{'s' if len(beaten) == 1 else ''} "
                                f"P-DHP on {lab} (the paper reports P-DHP best).")
            else:
                verdicts.append(f"- v_r = {v}: P-DHP has the smallest {lab}, as in the paper.")
        cs = row["cs-rl"]
        if cs["success"]:
            better = [lab for key, lab in (("path_length_m", "path length"), ("J_e", "J_e"))
                      if row["pdhp"][key] < cs[key]]
            verdicts.append(f"- v_r = {v}: against CS-based RL ({cs['success']}/{cs['seeds']}), P-DHP is better on "
                            f"{' and '.join(better) if better else 'neither path length nor J_e'}.")
    L += [""] + verdicts + [""] + _readings_table(R) + ["", "![Fig. 9](fig9_three_obstacles.png)", "",
                            "## Table III — one-step compute time at v_r = 1 (ms)", "",
                            "| part | measured | paper |", "|---|---|---|"]
    t3 = R["table3_ms"]
    for k, lab in (("path_following", "P-DHP path following"), ("collision_avoidance", "P-DHP collision avoidance"),
                   ("total", "P-DHP total"), ("mpc-dc", "MPC-dc"), ("mpc-lc", "MPC-lc")):
        L.append(f"| {lab} | {_f(t3[k], 4)} | {PAPER['table3_ms'][k]} |")
    L += ["", f"The deployed P-DHP step is {t3['speedup_vs_faster_mpc']:.0f}× faster than the faster MPC "
          f"here (paper: {PAPER['table3_ms']['mpc-dc'] / PAPER['table3_ms']['total']:.0f}×; issue target ≥ 1000×: "
          f"{'met' if t3['speedup_vs_faster_mpc'] >= 1000 else 'not met'}). The paper timed MATLAB; "
          "we time one call of the compiled P-DHP policy step from Python (the closed loop of "
          "evaluate.simulate, as an MPC is called) and CasADi/Ipopt solves (the MPCs). "
          + (f"The MPC runs went to {R['mpc_workers']} worker processes while the learners trained, so "
             "their solve times include that competition for the CPUs." if R.get("mpc_workers") else ""), ""]
    rows = target_rows(R)
    met = sum(r[3] for r in rows)
    rs = R["targets"]["random_scenes"]
    L += ["## Targets of the issue \"Avoidance that wins\"", "",
          f"{met} of {len(rows)} met. Medians over {n} seeds unless stated{'' if n == 100 else ' (the issue: 100)'}; the MPCs "
          "are one closed-loop run each (Table II). Phase 2 counts as stopped by ε₂ when the relative "
          "change of J_r2 stayed within ε₂ on the required consecutive passes before the 30-pass cap.", "",
          "| case | target | measured | met |", "|---|---|---|---|"]
    L += [f"| {c} | {t} | {m} | {'yes' if ok else '**no**'} |" for c, t, m, ok in rows]
    L += ["", f"Random scenes per category ({rs['per_category']} scenes each, {rs['seeds']} seeds, "
          f"scene seed {rs['scene_seed']}; `python benchmarks/random_scenes.py --categories "
          f"{rs['per_category']} {rs['seeds']}` prints the same tables):", "", rs["table"], "",
          "The same runs by the scene's speed:", "", rs["speed_table"], ""]
    write_atomic(out / "report.md", "\n".join(L) + "\n")


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return o


DEFAULT_OUT = "runs/reproduce"


def reproduce_command(args) -> int:
    from .outdirs import make_folder, out_folder, refuse_earlier
    from .progress import Progress

    out = out_folder(args.out, "report")
    earlier = [out / n for n in ("report.json", "report.md") if (out / n).is_file()]
    refuse_earlier(out, earlier, "report", args.out, DEFAULT_OUT, args.force)
    make_folder(out)
    R = reproduce(out, quick=args.quick, progress=Progress())
    print(f"wrote {out / 'report.md'} ({R['elapsed_s']:.0f} s)")
    return 0
