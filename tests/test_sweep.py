"""`pdhp-lab sweep`: the spec and its errors, cells and their scenarios, the local and the Ray
engines, results.csv written as cells finish, resume after a stop or Ctrl-C, summary and figures."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pdhp_lab.learn import Learner, Variant
from pdhp_lab.scenario_io import load_scenario, save_scenario, scenario_to_dict
from pdhp_lab.sweep import SpecError, SweepError, load_spec, parse_spec, read_results, run_cell, run_sweep, wilson
from pdhp_lab.sweep.engine import TIMING_COLUMNS, WORKER_DIED, cell_docs
from pdhp_lab.sweep.spec import cell_scenario, cell_variant

from scenarios import small

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def base(tmp_path) -> str:
    """A 12 m scenario file (240 steps, one obstacle): quick cells."""
    p = tmp_path / "small.yaml"
    save_scenario(small(iters=3), p)
    return str(p)


def spec_of(base_file: str, **kw) -> dict:
    d = {"name": "t", "base": base_file, "methods": ["pdhp"], "seeds": 3,
         "axes": [{"name": "mu", "values": [0.5, 2.0]}, {"name": "beta_a", "values": [0.1, 0.4]}]}
    d.update(kw)
    return d


def comparable(rows):
    return sorted(({k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows),
                  key=lambda r: (r["cell"], -1 if r["seed"] is None else r["seed"]))


# -- the spec -----------------------------------------------------------------------------------
@pytest.mark.parametrize("edit, says", [
    ({"colour": 1}, "spec.colour: unknown key"),
    ({"axes": [{"name": "muu", "values": [1]}]}, "spec.axes[0].name: unknown axis 'muu'"),
    ({"axes": [{"name": "obstacles[3].x", "values": [1]}]}, "the base scenario has 1 obstacle(s)"),
    ({"axes": [{"name": "mu", "logspace": {"start": 0, "stop": 1, "num": 3}}]}, "spec.axes[0].logspace: start and stop must be > 0"),
    ({"axes": [{"name": "mu", "values": [1], "linspace": {"start": 0, "stop": 1, "num": 2}}]}, "exactly one of values"),
    ({"axes": [{"name": "mu", "linspace": {"start": 0, "stop": 1}}]}, "spec.axes[0].linspace.num: missing"),
    ({"axes": []}, "spec.axes: a list of 1 to 3 axes"),
    ({"axes": [{"name": "mu", "values": [1]}, {"name": "mu", "values": [2]}]}, "'mu' appears twice"),
    ({"methods": ["pdhp", "dqn"]}, "spec.methods[1]: 'dqn' is not one of"),
    ({"name": 1000.0}, "spec.name: letters, digits, '.', '-' and '_' only (1-80), got 1000.0 (YAML reads it as "
                       "a number: put it in quotes)"),
    ({"seeds": 0}, "spec.seeds: must be 1..10000"),
    ({"seeds": 2.5}, "spec.seeds: must be an integer"),
    ({"variant": {"side_bias": 3}}, "spec.variant.side_bias: unknown key"),
    ({"variant": {"switch_off": "sometimes"}}, "Variant.switch_off must be one of"),
    ({"axes": [{"name": "variant.side", "values": [1]}]}, "not a numeric Variant field"),
    ({"axes": [{"name": "v_r", "values": [0.0, 1.0]}]}, "the cell {'v_r': 0.0}"),
    ({"axes": [{"name": "path.amplitude", "values": [1.0]}]}, "only a sine path has an amplitude"),
    ({"cells": {"random": 0}}, "spec.cells.random: must be 1.."),
    ({"axes": [{"name": "mu", "linspace": {"start": 0, "stop": 1, "num": 10000}},
               {"name": "beta_a", "linspace": {"start": 0, "stop": 1, "num": 10000}}]}, "cells is too many"),
    ({"base": "no-such-preset"}, "spec.base:"),
    ({"base": {"name": "x", "path": {"type": "line"}, "colour": 1}}, "spec.base: colour: unknown key"),
    ({"deploy": "yes"}, "spec.deploy: true or false"),
    ({"deploy": True}, "spec.axes[0].name: 'mu': with deploy, the axes are scenario edits"),
    ({"deploy": True, "methods": ["mpc-lc"], "axes": [{"name": "v_r", "values": [1.0]}]},
     "spec.deploy: only a trained policy can be deployed (pdhp, cs-rl), not mpc-lc"),
    ({"resize_gain": 1.0}, "spec.resize_gain: only with deploy: true"),
    ({"axes": [{"name": "seed", "values": [0, 10]}]}, "spec.axes[0].name: 'seed' cannot be an axis"),
    # (the heatmap has one cell per value: a repeated value would be drawn once, the others blank)
    ({"axes": [{"name": "mu", "values": [0.4, 1.0, 0.4]}]}, "spec.axes[0].values: 0.4 appears twice (items 0 and 2)"),
    ({"axes": [{"name": "mu", "linspace": {"start": 1, "stop": 1, "num": 3}}]},
     "spec.axes[0].linspace: start and stop are equal (1), so its 3 values are one value"),
    ({"axes": [{"name": "mu", "logspace": {"start": 2, "stop": 2, "num": 2}}]},
     "spec.axes[0].logspace: start and stop are equal (2)"),
    ({"deploy": True, "resize_gain": -1, "axes": [{"name": "v_r", "values": [1.0]}]},
     "spec.resize_gain: must be within 0..10, got -1.0"),
])
def test_a_bad_spec_is_refused_naming_the_field(base, edit, says):
    with pytest.raises(SpecError) as e:
        parse_spec(spec_of(base, **edit))
    assert says in str(e.value), str(e.value)


def test_the_preset_specs_parse_and_a_name_finds_them():
    names = sorted(p.stem for p in (ROOT / "presets" / "sweeps").glob("*.yaml"))
    assert {"mu-beta_a", "obstacle-offset", "speed"} <= set(names)
    for n in names:
        spec = load_spec(n)
        assert spec.name == n and spec.cells_list()
    s = load_spec("mu-beta_a")
    assert len(s.cells_list()) == 64 and s.seeds == 20 and s.axes[0].kind == "logspace"
    np.testing.assert_allclose((s.axes[0].values[0], s.axes[0].values[-1]), (0.01, 100.0))
    with pytest.raises(SpecError, match="no such file"):
        load_spec("not-a-sweep")


def test_a_spec_file_and_a_variant_take_numbers_written_1e_2(tmp_path):
    """PyYAML reads 1e-2 as text (YAML 1.1); a spec's logspace and values, its variant, and
    ``--variant`` are read by the same loader as a scenario, which takes it as a number."""
    from pdhp_lab.runs import parse_variant

    f = tmp_path / "s.yaml"
    f.write_text("base: single-obstacle\nseeds: 2\nvariant: {critic_margin: 15e-1}\naxes:\n"
                 "  - {name: mu, logspace: {start: 1e-2, stop: 1E2, num: 3}}\n"
                 "  - {name: eps2, values: [1e-4, 1e-3]}\n", encoding="utf-8")
    spec = load_spec(str(f))
    np.testing.assert_allclose(spec.axes[0].values, (0.01, 1.0, 100.0))
    assert spec.axes[1].values == (1e-4, 1e-3) and spec.variant_obj().critic_margin == 1.5
    assert parse_variant("{critic_margin: 1e-1, phase1_gamma: 97e-2}").critic_margin == 0.1


def test_grid_and_random_cells(base):
    s = parse_spec(spec_of(base, methods=["pdhp", "cs-rl"]))
    cells = s.cells_list()
    assert len(cells) == 8 and [c.index for c in cells] == list(range(8))
    assert {c.value_dict()["mu"] for c in cells} == {0.5, 2.0} and {c.method for c in cells} == {"pdhp", "cs-rl"}
    r = parse_spec(spec_of(base, axes=[{"name": "mu", "logspace": {"start": 0.01, "stop": 100, "num": 3}},
                                       {"name": "beta_a", "values": [0.1, 0.2]}], cells={"random": 400, "seed": 3}))
    pts = r.points()
    assert len(pts) == 400 and pts == r.points()                     # reproducible from the seed
    mu = np.array([p[0] for p in pts])
    assert mu.min() >= 0.01 and mu.max() <= 100 and set(p[1] for p in pts) == {0.1, 0.2}
    assert 0.4 < np.mean(np.log10(mu) < 0) < 0.6                       # log-uniform: half below 1
    assert r.to_dict()["cells"] == {"random": 400, "seed": 3}
    assert parse_spec(r.to_dict()) == r                                # a spec round-trips through its dict


def test_cell_scenarios_apply_every_kind_of_edit(base):
    from pdhp_lab.scenario_io import resolve_scenario

    s = parse_spec(spec_of(base, axes=[{"name": "v_r", "values": [1.3]}, {"name": "obstacles[0].offset",
                                                                          "values": [0.7]},
                                       {"name": "variant.critic_margin", "values": [1.0]}]))
    c = s.cells_list()[0]
    sc = cell_scenario(s, c.values)
    assert sc.v_r == 1.3 and abs(sc.obstacles[0].y - 0.7) < 1e-12 and abs(sc.obstacles[0].x - 6.0) < 1e-9
    assert cell_variant(s, c.values) == Variant(critic_margin=1.0)
    curved = resolve_scenario("s-curve")
    s2 = parse_spec({"base": "s-curve", "axes": [{"name": "obstacles[0].offset", "values": [-1.0]}]})
    o = cell_scenario(s2, s2.cells_list()[0].values).obstacles[0]
    d, pt, _ = curved.path.closest(np.array([[o.x, o.y]]))
    assert abs(np.hypot(o.x - np.atleast_2d(pt)[0, 0], o.y - np.atleast_2d(pt)[0, 1]) - 1.0) < 0.02
    s3 = parse_spec({"base": "circle", "axes": [{"name": "path.length", "values": [20.0]},
                                                {"name": "Q2", "values": [0.01]}]})
    sc3 = cell_scenario(s3, s3.cells_list()[0].values)
    assert abs(sc3.path.length - 20.0) < 1e-6 and sc3.params.Q2 == (0.01,) * 5


# -- running ---------------------------------------------------------------------------------
def test_a_cell_equals_a_direct_training_and_a_bad_cell_is_a_row_with_its_error(base):
    # the corners of an axis are checked when the spec is read, the cells between them when they run
    s = parse_spec(spec_of(base, axes=[{"name": "obstacles[0].x", "values": [6.0, 0.1, -3.0]}]))
    docs = cell_docs(s, s.cells_list())
    rows = run_cell(docs[0])
    L = Learner(cell_scenario(s, s.cells_list()[0].values), "pdhp", seeds=[0, 1, 2])
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    ms = L.result().metrics
    assert [r["seed"] for r in rows] == [0, 1, 2] and all(r["error"] == "" for r in rows)
    for r, m in zip(rows, ms):
        for k in ("success", "min_clearance_m", "J_e", "path_length_m", "J_r1", "eta_per_iteration"):
            assert r[k] == m[k], k
    bad = run_cell(docs[1])                       # the obstacle at x = 0.1 overlaps the robot's start
    assert len(bad) == 1 and "overlaps the robot's start" in bad[0]["error"] and bad[0]["seed"] is None


def test_local_sweep_writes_results_summary_figures_and_spec(base, tmp_path):
    s = parse_spec(spec_of(base))
    out = tmp_path / "out"
    run = run_sweep(s, out)
    assert run.cells_done == 4 and not run.interrupted and run.cells_failed == 0
    cols, rows = read_results(out / "results.csv")
    assert cols[:5] == ["cell", "method", "mu", "beta_a", "seed"] and len(rows) == 12
    assert comparable(rows) == comparable(run.rows)
    summary = list(__import__("csv").DictReader(open(out / "summary.csv")))
    assert len(summary) == 4 and {"success_wilson_low", "J_e_median", "min_clearance_m_q3"} <= set(summary[0])
    for srow in summary:
        cell_rows = [r for r in rows if r["cell"] == int(srow["cell"])]
        assert int(srow["successes"]) == sum(r["success"] for r in cell_rows)
        assert float(srow["J_e_median"]) == pytest.approx(np.median([r["J_e"] for r in cell_rows]))
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figs == ["pdhp_J_e_median.png", "pdhp_min_clearance_m_median.png", "pdhp_path_length_m_median.png",
                    "pdhp_success_rate.png"]
    doc = yaml.safe_load((out / "spec.yaml").read_text())
    assert doc.pop("pdhp_lab_version") == __import__("pdhp_lab").__version__
    assert doc.pop("base_scenario") == yaml.safe_load(yaml.safe_dump(scenario_to_dict(load_scenario(base))))
    assert doc == s.to_dict()


@pytest.mark.parametrize("axes, cells", [
    ([{"name": "mu", "values": [0.5, 2.0, 8.0]}], "grid"),
    ([{"name": "mu", "values": [0.5, 2.0]}, {"name": "beta_a", "values": [0.1, 0.4]},
      {"name": "v_r", "values": [0.8, 1.0, 1.2]}], "grid"),
    ([{"name": "mu", "logspace": {"start": 0.1, "stop": 10, "num": 2}},
      {"name": "beta_a", "linspace": {"start": 0.1, "stop": 0.4, "num": 2}}], {"random": 5, "seed": 1}),
], ids=["one-axis-lines", "three-axes-small-multiples", "random-scatter"])
def test_figures_for_one_three_axes_and_random_cells(base, tmp_path, axes, cells):
    s = parse_spec(spec_of(base, seeds=1, axes=axes, cells=cells))
    out = tmp_path / "o"
    run_sweep(s, out, workers=1)
    figs = list((out / "figures").glob("*.png"))
    assert len(figs) == 4 and all(p.stat().st_size > 5000 for p in figs)


def test_wilson_interval_known_values():
    assert wilson(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-5)
    assert wilson(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-5)
    assert wilson(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-5)
    assert wilson(0, 0) == (0.0, 1.0)
    assert wilson(0, 3)[0] == 0.0 and wilson(3, 3)[1] == 1.0      # exactly (was 5.55e-17 at 0/3)


def test_a_stopped_sweep_resumes_to_the_same_results_as_an_uninterrupted_one(base, tmp_path):
    s = parse_spec(spec_of(base, seeds=2, axes=[{"name": "mu", "values": [0.5, 1.0, 2.0, 4.0, 8.0]}]))
    whole = run_sweep(s, tmp_path / "whole", figures=False)
    stop = threading.Event()
    seen = []

    def on_cell(cell, rows):
        seen.append(cell.index)
        if len(seen) == 2:
            stop.set()

    out = tmp_path / "part"
    part = run_sweep(s, out, stop=stop, on_cell=on_cell, figures=False)
    assert part.interrupted and part.cells_done == 2
    with open(out / "results.csv", "ab") as f:          # a write cut short by a crash
        f.write(b"3,pdhp,4.0,0,True,Fal")
    with pytest.raises(SweepError, match="--resume continues it"):
        run_sweep(s, out)
    rest = run_sweep(s, out, resume=True, figures=False)
    assert rest.resumed == 2 and rest.cells_done == 5 and not rest.interrupted
    _, rows = read_results(out / "results.csv")
    assert comparable(rows) == comparable(whole.rows)    # no cell lost or repeated
    other = parse_spec(spec_of(base, seeds=2, axes=[{"name": "mu", "values": [0.5]}]))
    with pytest.raises(SweepError, match="another spec"):
        run_sweep(other, out, resume=True)


def test_resume_refuses_a_folder_it_cannot_tell_is_the_same_sweep(base, tmp_path):
    """--resume appends to results.csv only when spec.yaml says they are this spec's, with the
    same base scenario: without it (or unreadable), or after the base file was edited, the
    earlier results would be mixed with, or replaced by, another sweep's."""
    s = parse_spec(spec_of(base, seeds=1, axes=[{"name": "mu", "values": [0.5, 2.0]}]))
    out = tmp_path / "out"
    run_sweep(s, out, figures=False)
    results = (out / "results.csv").read_bytes()
    spec_yaml = (out / "spec.yaml").read_bytes()
    (out / "spec.yaml").unlink()
    with pytest.raises(SweepError, match="has results but no spec.yaml"):
        run_sweep(s, out, resume=True, figures=False)
    (out / "spec.yaml").write_text("not: [valid")
    with pytest.raises(SweepError, match=r"spec.yaml: not the spec a sweep wrote \(while parsing"):
        run_sweep(s, out, resume=True, figures=False)
    (out / "spec.yaml").write_bytes(spec_yaml)
    sc = load_scenario(base)                                 # the base file edited since
    save_scenario(sc.with_params(mu=sc.params.mu * 2), base)
    with pytest.raises(SweepError, match="the base scenario .* has changed since"):
        run_sweep(parse_spec(spec_of(base, seeds=1, axes=[{"name": "mu", "values": [0.5, 2.0]}])), out,
                  resume=True, figures=False)
    assert (out / "results.csv").read_bytes() == results     # nothing lost on any refusal


def test_resume_runs_a_cell_again_whose_worker_died(base, tmp_path):
    """A worker process killed (Ctrl-C reaches it too, or out of memory) leaves its cell as an
    error row; --resume runs that cell again instead of keeping the error as its result."""
    s = parse_spec(spec_of(base, seeds=1, axes=[{"name": "mu", "values": [0.5, 2.0]}]))
    whole = run_sweep(s, tmp_path / "whole", figures=False)
    out = tmp_path / "out"
    run_sweep(s, out, figures=False)
    text = (out / "results.csv").read_text().splitlines()
    cols = text[0].split(",")
    died = {c: "" for c in cols} | {"cell": "1", "method": "pdhp", "mu": "2.0",
                                     "error": f"{WORKER_DIED}: BrokenProcessPool: a child process terminated"}
    kept = [ln for ln in text[1:] if not ln.startswith("1,")]
    (out / "results.csv").write_text("\n".join([text[0], *kept, ",".join(died[c] for c in cols)]) + "\n")
    rest = run_sweep(s, out, resume=True, figures=False)
    assert rest.resumed == 1 and rest.cells_done == 2 and rest.cells_failed == 0
    _, rows = read_results(out / "results.csv")
    assert comparable(rows) == comparable(whole.rows)


def test_a_relative_base_file_is_found_next_to_the_spec(tmp_path, monkeypatch):
    d = tmp_path / "study"
    d.mkdir()
    save_scenario(small(iters=3), d / "base.yaml")
    (d / "spec.yaml").write_text(yaml.safe_dump(spec_of("base.yaml", seeds=1)))
    monkeypatch.chdir(tmp_path)                               # not the spec's folder
    s = load_spec(str(d / "spec.yaml"))
    assert s.base == str(d / "base.yaml") and s.base_scenario() == load_scenario(d / "base.yaml")
    # resumed from the spec's own folder: the base's path reads differently, the spec is the same
    out = tmp_path / "out"
    stop = threading.Event()
    part = run_sweep(s, out, stop=stop, on_cell=lambda cell, rows: stop.set(), figures=False, workers=1)
    assert part.interrupted and 0 < part.cells_done < part.cells_total
    monkeypatch.chdir(d)
    s2 = load_spec("spec.yaml")
    assert s2.base != s.base
    rest = run_sweep(s2, out, resume=True, figures=False, workers=1)
    assert rest.resumed == part.cells_done and rest.cells_done == rest.cells_total


def test_a_sweep_whose_variant_has_tuple_fields_resumes(base, tmp_path):
    """u_max and feature_scale are tuples in a Variant and lists in spec.yaml: --resume must see
    the same spec (it once refused it as "another spec")."""
    s = parse_spec(spec_of(base, seeds=1, axes=[{"name": "mu", "values": [1.0]}],
                           variant={"feature_scale": [1, 1, 1, 1, 1], "u_max": [3, 6]}))
    out = tmp_path / "tuples"
    run_sweep(s, out, figures=False)
    assert yaml.safe_load((out / "spec.yaml").read_text())["variant"] == {
        "feature_scale": [1.0, 1.0, 1.0, 1.0, 1.0], "u_max": [3.0, 6.0]}
    again = run_sweep(s, out, resume=True, figures=False)
    assert again.resumed == 1 and again.cells_done == 1


def test_ctrl_c_then_resume_on_the_command_line(base, tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(spec_of(base, seeds=2, axes=[{"name": "mu", "linspace": {"start": 0.2, "stop": 5.0,
                                                                                           "num": 24}}])))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "pdhp_lab.cli", "sweep", str(spec), "--out", str(out), "--workers", "1"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end:
        if (out / "results.csv").exists() and len((out / "results.csv").read_text().splitlines()) > 5:
            break
        time.sleep(0.05)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "--resume" in err and "Traceback" not in err
    _, partial = read_results(out / "results.csv")
    assert 0 < len({r["cell"] for r in partial}) < 24
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "from an earlier run" in r.stdout
    whole = run_sweep(load_spec(str(spec)), tmp_path / "whole", figures=False)
    _, rows = read_results(out / "results.csv")
    assert comparable(rows) == comparable(whole.rows)


def test_ctrl_c_of_the_process_group_with_worker_processes_then_resume(base, tmp_path):
    """One seed per cell: the cells run in worker processes, which a terminal's Ctrl-C reaches
    too. No worker prints a traceback, and --resume gives the uninterrupted run's results (a
    worker that died runs its cell again)."""
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(spec_of(base, seeds=1, axes=[{"name": "mu", "linspace": {"start": 0.2, "stop": 5.0,
                                                                                           "num": 60}}])))
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "pdhp_lab.cli", "sweep", str(spec), "--out", str(out), "--workers", "2"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end:
        if (out / "results.csv").exists() and len((out / "results.csv").read_text().splitlines()) > 3:
            break
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "--resume" in err and "Traceback" not in err, err
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    whole = run_sweep(load_spec(str(spec)), tmp_path / "whole", figures=False)
    _, rows = read_results(out / "results.csv")
    assert comparable(rows) == comparable(whole.rows)


def test_the_command_line_refuses_a_bad_spec_in_one_line(tmp_path):
    bad = tmp_path / "b.yaml"
    bad.write_text("base: single-obstacle\naxes: [{name: speed, values: [1]}]\n")
    r = subprocess.run([sys.executable, "-m", "pdhp_lab.cli", "sweep", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "unknown axis 'speed'" in r.stderr and "Traceback" not in r.stderr
    assert f"{bad}: spec.axes[0].name: unknown axis 'speed'" in r.stderr     # file, then the field


def test_a_scenario_file_given_as_a_spec_is_named_so(tmp_path):
    with pytest.raises(SpecError, match=r"single-obstacle.yaml: spec: a scenario, not a sweep spec"):
        load_spec(str(ROOT / "presets" / "single-obstacle.yaml"))


def test_mpc_cells_run_in_the_process_pool(base, tmp_path):
    s = parse_spec(spec_of(base, methods=["pdhp", "mpc-lc"], seeds=2, axes=[{"name": "v_r", "values": [1.0, 1.2]}]))
    run = run_sweep(s, tmp_path / "o", workers=2, figures=False)
    mpc = [r for r in run.rows if r["method"] == "mpc-lc"]
    assert len(mpc) == 2 and all(r["seed"] is None and r["error"] == "" for r in mpc)
    assert all(isinstance(r["solver_failures"], int) for r in mpc)
    assert len([r for r in run.rows if r["method"] == "pdhp"]) == 4


def test_small_cells_run_in_worker_processes_and_equal_the_in_process_results(base, tmp_path, monkeypatch):
    """One seed per cell: parallel across cells (worker processes, one kernel thread each); the
    rows are the same as run here."""
    from pdhp_lab.sweep import engine

    s = parse_spec(spec_of(base, seeds=1))
    here = run_sweep(s, None, workers=1)
    submitted, real_pool = [], engine.start_pool

    def counting_pool(workers):
        pool = real_pool(workers)
        submit = pool.submit
        pool.submit = lambda fn, doc: (submitted.append(doc["cell"]), submit(fn, doc))[1]
        return pool

    monkeypatch.setattr(engine, "start_pool", counting_pool)
    pool = run_sweep(s, None, workers=2)
    assert sorted(submitted) == sorted({r["cell"] for r in here.rows}) and len(submitted) == 4
    assert comparable(pool.rows) == comparable(here.rows)


# -- Ray (the test command installs the cluster extra: these fail, not skip, without it) --------
def test_ray_engine_equals_the_local_engine(base, tmp_path):
    s = parse_spec(spec_of(base, seeds=2))
    local = run_sweep(s, None, workers=1)
    r = run_sweep(s, tmp_path / "ray", ray="", workers=2, figures=False)
    assert r.engine == "ray" and r.cells_done == 4 and r.cells_failed == 0
    assert comparable(r.rows) == comparable(local.rows)


def test_a_ray_worker_killed_mid_sweep_loses_no_cell(base, tmp_path):
    """SIGKILL one Ray worker while it runs a cell: Ray retries the task, every cell is written."""
    s = parse_spec(spec_of(base, seeds=2, axes=[{"name": "mu", "values": [0.25 * 2 ** i for i in range(10)]}]))
    killed = []

    def killer():
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and not killed:
            for pid in os.listdir("/proc"):
                if not pid.isdigit():
                    continue
                try:
                    cmd = open(f"/proc/{pid}/cmdline", "rb").read().decode(errors="replace")
                except OSError:
                    continue
                if "_run_cell_one_thread" in cmd:
                    os.kill(int(pid), signal.SIGKILL)
                    killed.append(int(pid))
                    return
            time.sleep(0.02)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    run = run_sweep(s, tmp_path / "ray", ray="", workers=2, figures=False)
    th.join(5)
    assert killed, "no Ray worker was found running a cell"
    assert run.cells_done == 10 and run.cells_failed == 0
    assert sorted({r["cell"] for r in run.rows}) == list(range(10)) and len(run.rows) == 20


# -- deployed policies and inline bases ------------------------------------------------------
def test_deploy_trains_once_on_the_base_and_rolls_out_on_each_cell(base):
    """deploy: a cell at the base scenario's own values is the trained policy's own rollout; the
    others are the same weights on the edited scene (deploy.what_if)."""
    from pdhp_lab.deploy import Trained, what_if
    from pdhp_lab.scenario_io import load_scenario

    sc = load_scenario(base)
    o = sc.obstacles[0]
    spec = parse_spec(spec_of(base, deploy=True, seeds=2, axes=[
        {"name": "obstacles[0].y", "values": [o.y, o.y + 1.0]}, {"name": "obstacles[0].radius", "values": [o.radius]}]))
    run = run_sweep(spec, None, workers=1)
    rows = {(r["cell"], r["seed"]): r for r in run.rows}
    assert len(rows) == 4 and not any(r["error"] for r in run.rows)
    L = Learner(sc, "pdhp", seeds=[0, 1])
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    res = L.result()
    for j, seed in enumerate((0, 1)):
        m = res.metrics[j]
        mine = rows[(0, seed)]
        for k in ("success", "min_clearance_m", "path_length_m", "J_e", "phase1_iterations", "phase2_iterations"):
            assert mine[k] == m[k], (seed, k)
        t = Trained.from_result("pdhp", sc, res.weights[j], res.variant)
        moved = cell_scenario(spec, spec.cells_list()[1].values)
        assert rows[(1, seed)]["min_clearance_m"] == what_if(t, moved, (0,)).metrics["min_clearance_m"]


def test_deploy_resize_gain_reaches_the_deployed_policy(base):
    """resize_gain: a grown obstacle's cells are deploy.what_if's with that gain (0: the trained
    field of the centre distance), and the spec keeps it through YAML (--resume)."""
    from pdhp_lab.deploy import Trained, what_if
    from pdhp_lab.scenario_io import load_scenario

    sc = load_scenario(base)
    o = sc.obstacles[0]
    axes = [{"name": "obstacles[0].radius", "values": [1.5 * o.radius]}]
    spec = parse_spec(spec_of(base, deploy=True, seeds=1, resize_gain=0, axes=axes))
    assert spec.resize_gain == 0.0 and parse_spec(yaml.safe_load(yaml.safe_dump(spec.to_dict()))) == spec
    runs = {g: run_sweep(s, None, workers=1).rows[0]
            for g, s in ((0.0, spec), (None, parse_spec(spec_of(base, deploy=True, seeds=1, axes=axes))))}
    L = Learner(sc, "pdhp", seeds=[0])
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    res = L.result()
    t = Trained.from_result("pdhp", sc, res.weights[0], res.variant)
    grown = cell_scenario(spec, spec.cells_list()[0].values)
    assert runs[0.0]["min_clearance_m"] == what_if(t, grown, (0,), resize_gain=0.0).metrics["min_clearance_m"]
    assert runs[None]["min_clearance_m"] == what_if(t, grown, (0,)).metrics["min_clearance_m"]
    # the gain changes the run (which way depends on the scene: test_lab_whatif has the preset's)
    assert runs[None]["min_clearance_m"] != runs[0.0]["min_clearance_m"]


def test_an_inline_base_runs_like_its_file(base):
    from pdhp_lab.scenario_io import load_scenario, scenario_to_dict

    inline = parse_spec(spec_of(scenario_to_dict(load_scenario(base)), seeds=2))
    by_file = parse_spec(spec_of(base, seeds=2))
    assert inline.base_scenario() == by_file.base_scenario() and inline.base_name == "small"
    a, b = run_sweep(inline, None, workers=1), run_sweep(by_file, None, workers=1)
    assert comparable(a.rows) == comparable(b.rows)
    assert yaml.safe_load(yaml.safe_dump(json.loads(json.dumps(inline.to_dict()))))["base"]["name"] == "small"



def test_docs_list_every_numeric_variant_axis():
    """docs/sweeps.md names exactly the Variant fields a sweep axis accepts."""
    import re
    from pathlib import Path

    from pdhp_lab.sweep.spec import _NUMERIC_VARIANT

    doc = (Path(__file__).resolve().parents[1] / "docs" / "sweeps.md").read_text(encoding="utf-8")
    row = next(line for line in doc.splitlines() if line.startswith("| `variant.<field>`"))
    assert re.findall(r"`(\w+)`", row.split("|")[1]) == list(_NUMERIC_VARIANT)


def test_a_spec_with_a_key_given_twice_is_refused(base, tmp_path):
    f = tmp_path / "twice.yaml"
    f.write_text(f"name: t\nbase: {base}\nseeds: 2\nseeds: 3\naxes: [{{name: mu, values: [1]}}]\n")
    with pytest.raises(SpecError, match=r"twice.yaml: invalid YAML at line 4, column 1: duplicate key 'seeds'"):
        load_spec(str(f))


def test_the_summary_leaves_diverged_rollouts_out_of_the_rollout_medians_and_writes_no_nan(tmp_path):
    """As metrics.json (runs.summarise): a diverged robot is frozen where it blew up, so its
    clearance, J_e, path and final error say nothing of the method; its iteration counts are
    kept. A field with no number is empty in summary.csv, as in results.csv."""
    import csv

    from pdhp_lab.sweep.report import _csv, summarise_cells

    spec = parse_spec(spec_of("single-obstacle", axes=[{"name": "mu", "values": [1.0, 2.0]}]))
    def row(cell, div, clear, it1):
        return {"cell": cell, "method": "pdhp", "mu": 1.0 + cell, "seed": 0, "success": not div, "diverged": div,
                "collided": False, "min_clearance_m": clear, "J_e": 1.0, "path_length_m": 50.0 if not div else 0.0,
                "final_tracking_error_m": 0.0, "phase1_iterations": it1, "phase2_iterations": 3, "error": ""}
    rows = [row(0, False, 0.2, 10), row(0, False, 0.4, 12), row(0, True, 23.0, 1),
            row(1, True, 23.0, 1), row(1, True, 23.0, 3)]
    s0, s1 = summarise_cells(spec, rows)
    assert (s0["runs"], s0["diverged"]) == (3, 1)
    assert s0["min_clearance_m_median"] == pytest.approx(0.3)           # 0.2 and 0.4, not 23
    assert s0["path_length_m_median"] == 50.0
    assert s0["phase1_iterations_median"] == 10.0                      # 1, 10, 12: every run
    assert np.isnan(s1["min_clearance_m_median"]) and s1["phase1_iterations_median"] == 2.0
    (tmp_path / "s.csv").write_bytes(_csv([s0, s1]))
    text = (tmp_path / "s.csv").read_text()
    assert "nan" not in text.lower()
    back = list(csv.DictReader(open(tmp_path / "s.csv")))
    assert back[1]["min_clearance_m_median"] == "" and back[1]["phase1_iterations_median"] == "2.0"
