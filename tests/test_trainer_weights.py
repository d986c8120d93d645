"""Trainer thread API, determinism, seed independence, weights files, train/eval CLI."""
from __future__ import annotations

import json
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from pdhp_lab import cli
from pdhp_lab.evaluate import simulate
from pdhp_lab.learn import DoneEvent, ErrorEvent, IterationEvent, Learner, Trainer
from pdhp_lab.scenario_io import save_scenario
from scenarios import small
from pdhp_lab.weights import (WeightsError, load_weights, make_weights, policy_from_weights,
                              weights_to_json)

REQUIRED_SEED_KEYS = {
    "seed", "method", "diverged", "phase1_iterations", "phase2_iterations", "J_r1", "J_r2",
    "collided", "min_clearance_m", "passed_all_obstacles", "final_tracking_error_m",
    "path_length_m", "J_e", "success",
}

# a diverging seed is reported in the results, not as numpy RuntimeWarnings on the console
QUIET = pytest.mark.filterwarnings("error::RuntimeWarning")


def run_collect(sc, **kw):
    events = []
    tr = Trainer(sc, on_event=events.append, **kw)
    res = tr.run()
    return tr, res, events


def test_trainer_emits_iterations_then_done():
    tr, res, events = run_collect(small())
    its = [e for e in events if isinstance(e, IterationEvent)]
    assert isinstance(events[-1], DoneEvent) and tr.status == "done"
    assert [e.phase for e in its][:1] == [1] and its[-1].phase == 2
    first = its[0]
    K = small().steps
    assert first.q.shape == (K + 1, 1, 2) and first.J.shape == (1,)
    p2 = [e for e in its if e.phase == 2]
    assert p2[0].q_nominal.shape == (K + 1, 1, 2) and p2[0].eta.shape == (1, 1, 2, 2)
    assert all(e.iteration <= e.max_iterations for e in its)
    assert res.metrics[0].keys() >= REQUIRED_SEED_KEYS
    assert res.rollout.p.shape == (K + 1, 1, 5)


def test_pause_resume_stop_from_another_thread():
    sc = small(iters=200).with_params(eps1=0.0, eps2=0.0)
    events = []
    tr = Trainer(sc, on_event=events.append)
    th = threading.Thread(target=tr.run, daemon=True)
    th.start()
    while not events:
        time.sleep(0.01)
    tr.pause()
    assert tr.status == "paused"
    time.sleep(0.3)
    n = len(events)
    time.sleep(0.3)
    assert len(events) == n, "no iteration may finish while paused"
    t_resume = time.perf_counter()
    tr.resume()
    assert tr.status == "training"
    while len(events) < n + 2:
        time.sleep(0.01)
    # the 0.6 s paused are not in elapsed_s (the status line showed 15.7 s for a run of 8.5 s)
    gap = events[n].elapsed_s - events[n - 1].elapsed_s
    assert gap < 0.35 and gap < time.perf_counter() - t_resume + 0.05, gap
    t0 = time.perf_counter()
    tr.stop()
    th.join(5.0)
    assert not th.is_alive()
    assert time.perf_counter() - t0 < 2.0   # the 50 ms target is measured in benchmarks
    assert tr.status == "stopped" and isinstance(events[-1], DoneEvent)
    assert events[-1].result.status == "stopped"


def test_stop_while_paused():
    events = []
    tr = Trainer(small(iters=100).with_params(eps1=0.0), on_event=events.append)
    tr.pause()   # before start: starts paused
    th = threading.Thread(target=tr.run, daemon=True)
    th.start()
    time.sleep(0.2)
    assert tr.status == "paused" and not [e for e in events if isinstance(e, IterationEvent)]
    tr.stop()
    th.join(5.0)
    assert not th.is_alive() and tr.status == "stopped"


def test_resume_before_start_cancels_an_early_pause():
    tr = Trainer(small(iters=2))
    tr.pause()
    tr.resume()
    assert tr.run() is not None and tr.status == "done"


def test_errors_never_raise_out_of_the_trainer(monkeypatch):
    def boom(*a, **k):
        raise FloatingPointError("synthetic failure")

    monkeypatch.setattr(Learner, "iterate", boom)
    tr, res, events = run_collect(small())
    assert res is None and tr.status == "error"
    assert isinstance(events[-1], ErrorEvent) and "synthetic failure" in events[-1].message


def test_determinism_same_seed_same_weights():
    a = Learner(small(), seeds=[3])
    b = Learner(small(), seeds=[3])
    for L in (a, b):
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
    assert a.weights(0) == b.weights(0)
    assert a.J_r1 == b.J_r1 and a.J_r2 == b.J_r2


@QUIET
def test_divergence_is_detected_per_seed_and_others_go_on():
    """At α_a = α_c = 1 some of six seeds blow up and some do not (seeds 2 and 5 on this machine);
    the run ends "done", and every healthy seed's weights are those it gets trained alone."""
    sc = small(obstacle=False, iters=5).with_params(alpha_c=1.0, alpha_a=1.0, init_scale=1.0)
    tr, res, events = run_collect(sc, n_seeds=6)
    assert tr.status == "done"
    div = [m["diverged"] for m in res.metrics]
    assert 0 < sum(div) < 6, div
    for seed, m, w in zip(res.seeds, res.metrics, res.weights):
        assert np.all(np.isfinite(np.asarray(w["W_a"])))
        if m["diverged"]:
            assert m["diverged_at"]["phase"] == 1 and m["success"] is False
        else:
            _, alone, _ = run_collect(sc, seeds=[seed])
            assert alone.weights[0] == w, f"seed {seed}"


def test_weights_round_trip_reproduces_the_deployed_rollout():
    sc = small()
    tr, res, _ = run_collect(sc)
    w = make_weights(sc, "pdhp", res.seeds[0], res.weights[0], res.metrics[0])
    loaded = load_weights(weights_to_json(w), "test")
    ro = simulate(sc, policy_from_weights(loaded), n=1)
    assert np.array_equal(ro.p, res.rollout.p)
    assert loaded["scenario_obj"] == sc


def test_an_obstacle_aware_cs_rl_weights_file_deploys_with_its_field_term():
    """A file records the Variant that trained it: CS-based RL with obstacle features (warm, D15, or
    in one phase) deploys by (35) with its eta (frozen), the paper's CS-based RL with W_c, learning
    online."""
    from pdhp_lab.learn import Learner, Variant

    sc = small()
    for V, field in ((Variant(), True), (Variant(cs_warm=False), True), (Variant(cs_features="error"), False)):
        L = Learner(sc, "cs-rl", seeds=[0], variant=V)
        for ph in L.phases():
            for _ in L.iterate(ph):
                pass
        res = L.result()
        w = make_weights(sc, "cs-rl", 0, res.weights[0], res.metrics[0], res.variant)
        loaded = load_weights(weights_to_json(w), "test")
        pol = policy_from_weights(loaded)
        assert loaded["variant_obj"] == V
        assert (pol.use_field, pol.learn_online) == (field, not field)
        ro = simulate(sc, pol, n=1)
        assert np.array_equal(ro.p, res.rollout.p)
        # the field runs learned eta (warm: in phase 2); the paper's CS-based RL never touches it
        assert (np.abs(L.eta - L.eta_init).max() > 1e-6) == field


def _good_weights_text():
    sc = small()
    L = Learner(sc, seeds=[0])
    return weights_to_json(make_weights(sc, "pdhp", 0, L.weights(0)))


def _with_W_a(text: str, i: int, v) -> str:
    d = json.loads(text)
    d["weights"]["W_a"][i][0] = v
    return json.dumps(d)


@pytest.mark.parametrize("mutate, needle", [
    (lambda t: t[: len(t) // 2], "not valid JSON"),
    (lambda t: "hello", "not valid JSON"),
    (lambda t: t.replace('"version": 1', '"version": 99'), "version 99"),
    (lambda t: t.replace('"format": "pdhp-lab-weights"', '"format": "other"'), "not a pdhp-lab weights file"),
    (lambda t: json.dumps({**json.loads(t), "weights": {**json.loads(t)["weights"], "W_a": [[1, 2, 3]]}}), "weights.W_a: shape"),
    (lambda t: json.dumps({**json.loads(t), "weights": {**json.loads(t)["weights"], "W_c": "x"}}), "weights.W_c"),
    (lambda t: json.dumps(json.loads(t)).replace("[[", "[[NaN, ", 1), "non-finite"),
    (lambda t: " " * 10_000_001, "too large"),
    (lambda t: json.dumps({**json.loads(t), "method": "magic"}), "method"),
    (lambda t: json.dumps({**json.loads(t), "scenario": {"robot": {"radius": -1}}}), "robot.radius"),
    # (these were "variant: unknown keys []", "weights: missing", and true / "1.0" read as numbers)
    (lambda t: json.dumps({**json.loads(t), "variant": []}), "variant: must be a mapping of Variant fields, got list"),
    (lambda t: json.dumps({**json.loads(t), "weights": []}), "weights: must be a mapping of W_a, W_c, eta, rho, got list"),
    (lambda t: json.dumps({k: v for k, v in json.loads(t).items() if k != "weights"}), "weights: missing"),
    (lambda t: _with_W_a(t, 0, True), "weights.W_a: must be a nested list of numbers of shape (5, 2) (no true/false"),
    (lambda t: _with_W_a(t, 0, "1.0"), "weights.W_a: must be a nested list of numbers"),
])
def test_bad_weights_files_give_clear_errors(mutate, needle):
    with pytest.raises(WeightsError) as ei:
        load_weights(mutate(_good_weights_text()), "w.json")
    assert needle in str(ei.value)
    assert str(ei.value).startswith("w.json: "), str(ei.value)


def test_weights_on_another_scenario_follow_the_labs_rules():
    """policy_from_weights / deploy_weights (pdhp-lab eval) deploy as the lab's what-if does
    (deploy.what_if): the trained parameters, the obstacles paired in order or mapped to the
    nearest trained one, a grown obstacle's field moved out; the note says so."""
    from pdhp_lab.deploy import Trained, what_if
    from pdhp_lab.weights import deploy_weights

    w = load_weights(_good_weights_text(), "w.json")
    t = Trained.from_weights(w)
    o = w["scenario_obj"].obstacles[0]
    other = small().with_params(r_d=5.0)                    # the scenario's own parameters are not the policy's
    cases = [(small(obstacle=False), ""),                   # no obstacle: no field term to apply
             (replace(other, obstacles=(replace(o, x=o.x + 1.0, y=o.y + 0.3),)), ""),
             (replace(other, obstacles=(replace(o, radius=2.0 * o.radius),)),
              f"field of the grown obstacle moved out (obstacle 1's by {2.5 * o.radius:.2f} m: 2.5 × how much its r + r_o grew)"),
             (replace(other, obstacles=(o, replace(o, x=o.x + 4.0))),
              "obstacle 1 uses the η of trained obstacle 1; obstacle 2 uses the η of trained obstacle 1 (each the nearest)")]
    for sc, says in cases:
        pol, run, note = deploy_weights(w, sc)
        assert note == says and run.params == w["scenario_obj"].params
        n = len(t.scenario.obstacles)
        ref = what_if(t, sc, tuple(range(n)) if len(sc.obstacles) == n else None)
        ro = simulate(run, policy_from_weights(w, sc), n=1)
        assert np.array_equal(ro.p, ref.rollout.p) and np.all(np.isfinite(ro.p))


def test_train_and_eval_cli_write_metrics(tmp_path, capsys):
    f = tmp_path / "small.yaml"
    save_scenario(small(iters=2), f)
    out = tmp_path / "run"
    assert cli.main(["train", str(f), "--seeds", "2", "--out", str(out), "--quiet"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["summary"]["seeds"] == 2 and "success_rate" in doc["summary"]
    assert len(doc["seeds"]) == 2 and doc["seeds"][0].keys() >= REQUIRED_SEED_KEYS
    wfile = out / "weights" / "seed-0.json"
    assert wfile.exists() and (out / "weights" / "seed-1.json").exists()
    ev = tmp_path / "ev"
    assert cli.main(["eval", str(f), "--weights", str(wfile), "--out", str(ev)]) == 0
    doc2 = json.loads((ev / "metrics.json").read_text())
    assert doc2["seeds"][0].keys() >= REQUIRED_SEED_KEYS
    # the deployed rollout of eval equals the one train evaluated (train rolled 2 seeds out
    # as one batch, eval one robot: equal up to the summation order of the batched products)
    for k in ("path_length_m", "min_clearance_m", "final_tracking_error_m", "J_e"):
        assert doc2["seeds"][0][k] == pytest.approx(doc["seeds"][0][k], rel=1e-9, abs=1e-12)


def test_train_and_eval_do_not_mix_or_lose_runs_in_their_output_folder(tmp_path, capsys, monkeypatch):
    """A folder that holds a run is refused (its files untouched) unless --force, which replaces
    the whole run (no seed-1.json of a 2-seed run left beside a 1-seed one); the default folder
    is replaced by each run; a failed run keeps the earlier one."""
    f = tmp_path / "small.yaml"
    save_scenario(small(iters=2), f)
    out = tmp_path / "run"
    assert cli.main(["train", str(f), "--seeds", "2", "--out", str(out), "--quiet"]) == 0
    before = {p.name: p.read_bytes() for p in (out / "metrics.json", out / "weights" / "seed-1.json")}
    capsys.readouterr()
    assert cli.main(["train", str(f), "--seeds", "1", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{out} holds an earlier run (3 file(s): metrics.json, weights/seed-0.json, weights/seed-1.json)" in err
    assert "--force" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in (out / "metrics.json", out / "weights" / "seed-1.json")} == before
    # eval into a training's folder: refused the same way (it would replace the training's metrics);
    # with --force it replaces metrics.json only: the weights, the file it evaluates among them, stay
    assert cli.main(["eval", str(f), "--weights", str(out / "weights" / "seed-0.json"), "--out", str(out)]) == 2
    assert "holds an earlier run (1 file(s): metrics.json)" in capsys.readouterr().err
    assert cli.main(["eval", str(f), "--weights", str(out / "weights" / "seed-0.json"), "--out", str(out),
                     "--force"]) == 0
    assert sorted(p.name for p in (out / "weights").iterdir()) == ["seed-0.json", "seed-1.json"]
    assert json.loads((out / "metrics.json").read_text())["summary"]["seeds"] == 1
    assert cli.main(["train", str(f), "--seeds", "1", "--out", str(out), "--quiet", "--force"]) == 0
    assert sorted(p.name for p in (out / "weights").iterdir()) == ["seed-0.json"]
    assert json.loads((out / "metrics.json").read_text())["summary"]["seeds"] == 1
    # a run that fails keeps the earlier one
    wild = tmp_path / "wild.yaml"
    save_scenario(small(iters=2), wild)
    monkeypatch.setattr("pdhp_lab.runs.train", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("boom")))
    assert cli.main(["train", str(wild), "--out", str(out), "--quiet", "--force"]) == 2
    assert sorted(p.name for p in (out / "weights").iterdir()) == ["seed-0.json"]
    monkeypatch.undo()
    # the default folder: each run replaces it; eval writes no weights folder
    monkeypatch.chdir(tmp_path)
    for n, out_arg in ((2, []), (1, ["--out", "./runs/latest/"])):      # the default, however spelled
        assert cli.main(["train", str(f), "--seeds", str(n), "--quiet", *out_arg]) == 0
    assert sorted(p.name for p in (tmp_path / "runs" / "latest" / "weights").iterdir()) == ["seed-0.json"]
    assert cli.main(["eval", str(f), "--weights", "runs/latest/weights/seed-0.json"]) == 0
    assert sorted(p.name for p in (tmp_path / "runs" / "eval").iterdir()) == ["metrics.json"]
    # a file where the folder (or its weights folder) should be
    (tmp_path / "wf").mkdir()
    (tmp_path / "wf" / "weights").write_text("")
    capsys.readouterr()
    assert cli.main(["train", str(f), "--out", str(tmp_path / "wf"), "--quiet"]) == 2
    assert f"{tmp_path / 'wf' / 'weights'} is a file: --out needs a folder there" in capsys.readouterr().err
    doc = json.loads((tmp_path / "runs" / "latest" / "metrics.json").read_text())["summary"]
    assert doc["kernel_load_s"] >= 0 and doc["train_time_s"] > 0


def test_train_and_eval_print_the_warnings_and_why_a_seed_failed(tmp_path, capsys):
    """What `pdhp-lab check` warns of is said before a run, and a failure says why (it was only
    in metrics.json: "success 0/1" and nothing else); eval of a diverged training's weights says
    that their training diverged."""
    far = replace(small(iters=2), robot=replace(small().robot, x=-4.0))       # 4.03 m from the start
    f = tmp_path / "far.yaml"
    save_scenario(far, f)
    assert cli.main(["train", str(f), "--out", str(tmp_path / "t"), "--quiet"]) == 0
    got = capsys.readouterr()
    assert "warning: robot: starts 4.03 m from the path's start (0, 0)" in got.err
    assert "success 0/1 (0%)" in got.out
    assert "  seed 0: diverged; did not pass every obstacle; final position error 16 m" in got.out
    assert cli.main(["eval", str(f), "--weights", str(tmp_path / "t" / "weights" / "seed-0.json"),
                     "--out", str(tmp_path / "e")]) == 0
    got = capsys.readouterr()
    assert "warning: robot: starts 4.03 m from the path's start (0, 0)" in got.err
    assert "small: the training of these weights diverged in phase 1, pass 1 (its metrics say so)" in got.err
    assert "  seed 0: did not pass every obstacle; final position error 16 m" in got.out
    assert "learner parameters it was trained with" not in got.err
    g = tmp_path / "other-params.yaml"                        # the scenario's parameters are not the policy's
    save_scenario(far.with_params(kappa_bar_o=far.params.kappa_bar_o * 2), g)
    assert cli.main(["eval", str(g), "--weights", str(tmp_path / "t" / "weights" / "seed-0.json"),
                     "--out", str(tmp_path / "e"), "--force"]) == 0
    assert "the policy runs with the learner parameters it was trained with" in capsys.readouterr().err
    # the lab says it too, when the file is loaded
    from pdhp_lab.app.session import Session
    lab = Session(scenario=far, pace="as fast as possible")
    try:
        msg = lab.load_file("seed-0.json", (tmp_path / "t" / "weights" / "seed-0.json").read_bytes())
        assert "the training of these weights diverged in phase 1, pass 1 (its metrics say so)" in msg, msg
    finally:
        lab.close_session()
    h = tmp_path / "other-dh.yaml"                            # a policy's gains act per step of its dh
    save_scenario(replace(far, dh=0.04), h)
    assert cli.main(["eval", str(h), "--weights", str(tmp_path / "t" / "weights" / "seed-0.json"),
                     "--out", str(tmp_path / "e"), "--force"]) == 0
    assert "trained at Δh = 0.05 s, run at Δh = 0.04 s: the learned gains act per step" in capsys.readouterr().out


def test_eval_cli_on_a_grown_obstacle_deploys_as_the_lab_does(tmp_path, capsys):
    """pdhp-lab eval --weights on a scenario whose obstacle grew: the what-if's metrics, and the
    console names the field shift."""
    from pdhp_lab.deploy import Trained, what_if

    f = tmp_path / "small.yaml"
    save_scenario(small(iters=2), f)
    assert cli.main(["train", str(f), "--seeds", "1", "--out", str(tmp_path / "t"), "--quiet"]) == 0
    wfile = tmp_path / "t" / "weights" / "seed-0.json"
    o = small().obstacles[0]
    big = replace(small(iters=2), obstacles=(replace(o, radius=1.5 * o.radius),))
    g = tmp_path / "big.yaml"
    save_scenario(big, g)
    capsys.readouterr()
    assert cli.main(["eval", str(g), "--weights", str(wfile), "--out", str(tmp_path / "e")]) == 0
    assert "field of the grown obstacle moved out" in capsys.readouterr().out
    got = json.loads((tmp_path / "e" / "metrics.json").read_text())["seeds"][0]
    ref = what_if(Trained.from_weights(load_weights(wfile.read_text(), "w")), big, (0,)).metrics
    for k in ("success", "min_clearance_m", "path_length_m", "J_e"):
        assert got[k] == ref[k], k


@QUIET
def test_train_cli_when_every_seed_diverges(tmp_path, capsys):
    """The progress line says so (no "mean J nan"), no numpy warning reaches the console,
    and the metrics still record each seed as diverged."""
    f = tmp_path / "wild.yaml"
    save_scenario(small(obstacle=True, iters=3).with_params(alpha_c=10.0, alpha_a=10.0, init_scale=5.0), f)
    out = tmp_path / "run"
    assert cli.main(["train", str(f), "--seeds", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "every seed diverged" in err and "nan" not in err
    doc = json.loads((out / "metrics.json").read_text())
    assert [s["diverged"] for s in doc["seeds"]] == [True, True]
    assert doc["summary"]["success_count"] == 0 and doc["summary"]["diverged"] == 2
    assert doc["summary"]["path_length_m_mean"] is None and doc["summary"]["J_e_mean"] is None
    assert doc["summary"]["min_clearance_m_min"] is None


def test_docs_files_md_lists_every_metrics_key(tmp_path):
    """docs/files.md documents every key train and eval write to metrics.json and a weights file."""
    import re
    from pathlib import Path

    doc_text = (Path(__file__).resolve().parents[1] / "docs" / "files.md").read_text(encoding="utf-8")
    documented = set(re.findall(r"`([A-Za-z_0-9]+)`", doc_text))
    f = tmp_path / "small.yaml"
    save_scenario(small(iters=2), f)
    assert cli.main(["train", str(f), "--seeds", "1", "--out", str(tmp_path / "t"), "--quiet"]) == 0
    assert cli.main(["eval", str(f), "--weights", str(tmp_path / "t" / "weights" / "seed-0.json"),
                     "--out", str(tmp_path / "e")]) == 0
    keys = set()
    for d in ("t", "e"):
        doc = json.loads((tmp_path / d / "metrics.json").read_text())
        keys |= set(doc["summary"]) | set(doc["seeds"][0])
    w = json.loads((tmp_path / "t" / "weights" / "seed-0.json").read_text())
    keys |= set(w) | set(w["weights"])
    assert keys - documented == set()


def test_eval_cli_bad_weights_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{truncated")
    assert cli.main(["eval", "single-obstacle", "--weights", str(bad), "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "Traceback" not in err
    assert cli.main(["eval", "single-obstacle", "--weights", str(tmp_path / "missing.json"),
                     "--out", str(tmp_path / "e")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_a_loaded_weights_file_re_serialises_and_keeps_its_variant():
    from pdhp_lab.learn import Variant

    sc = small()
    tr, res, _ = run_collect(sc)
    assert res.variant == Variant()
    w = make_weights(sc, "pdhp", 0, res.weights[0], res.metrics[0], res.variant)
    loaded = load_weights(weights_to_json(w), "a")
    again = load_weights(weights_to_json(loaded), "b")     # arrays and *_obj handled
    assert again["variant_obj"] == res.variant
    assert np.array_equal(again["weights"]["eta"], loaded["weights"]["eta"])


def test_a_file_from_before_phase1_excite_loads_as_trained_from_the_scene_start():
    """A file that does not record a Variant field added since the format (weights.LATER_FIELDS)
    was trained without it, whatever today's default; a file that records one keeps its value.
    The history: before D12 no phase1_excite, actor_rate_speed, phase1_excite_x, phase1_e_v; with
    D12 and D13 (before D14) phase1_excite and actor_rate_speed but not the D14 fields; before D16
    neither phase1_e_theta nor hold_margin; before D17 no ubar_fade (actor-1 never gave way); before
    D19 no feature_scale (the plain tanh); before D20 no gate_hold (one hold for sector and gate);
    before D21 no phase-2 schedule (constant rates); before D22 no cone_margin (no collision cone)
    and no hold_speed (one hold at every speed)."""
    from pdhp_lab.learn import Variant

    doc = json.loads(_good_weights_text())
    today = Variant()
    assert (today.phase1_excite, today.phase1_excite_x, today.phase1_e_v, today.actor_rate_speed) == (1.5, 1.0, -0.5,
                                                                                                    True)
    assert load_weights(json.dumps(doc), "today")["variant_obj"] == today
    # before D22: no collision cone (the sector alone gated the field term), one hold at every speed
    assert (today.cone_margin, today.hold_speed) == (0.3, True)
    before_d22 = {k: v for k, v in doc["variant"].items() if k not in ("cone_margin", "hold_speed")}
    got = load_weights(json.dumps(dict(doc, variant=before_d22)), "d21")["variant_obj"]
    assert got == Variant(cone_margin=None, hold_speed=False)
    # before D21: constant phase-2 rates
    assert (today.phase2_gain, today.phase2_decay_from, today.phase2_decay) == (1.5, 18, 0.55)
    d20 = dict(phase2_gain=1.0, phase2_decay_from=0, phase2_decay=1.0)
    before_d21 = {k: v for k, v in doc["variant"].items() if k not in d20}
    got = load_weights(json.dumps(dict(doc, variant=before_d21)), "d20")["variant_obj"]
    assert got == Variant(**d20)
    # before D20: no gate_hold (the gate held on as far out as the sector, hold_margin)
    assert (today.gate_hold, today.hold_margin) == (0.15, 0.8)
    before_d20 = dict(before_d21)
    del before_d20["gate_hold"]
    got = load_weights(json.dumps(dict(doc, variant=before_d20)), "d19")["variant_obj"]
    assert got == Variant(gate_hold=None, **d20)
    # before D19: no feature_scale (the file's features are the plain tanh, whatever today's scales)
    assert today.feature_scale == (1.5, 1.25, 1.5, 1.5, 2.0)
    before_d19 = dict(before_d20)
    del before_d19["feature_scale"]
    got = load_weights(json.dumps(dict(doc, variant=before_d19)), "d18")["variant_obj"]
    assert got == Variant(gate_hold=None, feature_scale=(1.0, 1.0, 1.0, 1.0, 1.0), **d20)
    # before D17: no ubar_fade (the file's policy must not give way when it is deployed today)
    assert today.ubar_fade == 0.2
    before_d17 = dict(before_d20)
    del before_d17["ubar_fade"]
    got = load_weights(json.dumps(dict(doc, variant=before_d17)), "d16")["variant_obj"]
    assert got == Variant(gate_hold=None, ubar_fade=0.0, **d20)
    # before D16: no phase1_e_theta (parallel start) and no hold_margin (the field held on)
    assert (today.phase1_e_theta, today.hold_margin) == (0.0, 0.8)
    before_d16 = dict(before_d20)
    del before_d16["phase1_e_theta"], before_d16["hold_margin"], before_d16["ubar_fade"]
    got = load_weights(json.dumps(dict(doc, variant=before_d16)), "d15")["variant_obj"]
    assert got == Variant(phase1_e_theta=None, hold_margin=None, gate_hold=None, ubar_fade=0.0, **d20)
    before_d14 = dict(before_d20, phase1_excite=1.0)
    del before_d14["phase1_excite_x"], before_d14["phase1_e_v"]
    got = load_weights(json.dumps(dict(doc, variant=before_d14)), "d12")["variant_obj"]
    assert got == Variant(phase1_excite=1.0, phase1_excite_x=None, phase1_e_v=None, gate_hold=None, **d20)
    before_d12 = dict(before_d14)
    del before_d12["phase1_excite"], before_d12["actor_rate_speed"]
    got = load_weights(json.dumps(dict(doc, variant=before_d12)), "old")["variant_obj"]
    assert got == Variant(phase1_excite=None, phase1_excite_x=None, phase1_e_v=None, actor_rate_speed=False,
                          gate_hold=None, **d20)
    # a recorded value is kept, also one that is not today's default
    got = load_weights(json.dumps(dict(doc, variant=dict(before_d12, phase1_excite=1.25))), "x")["variant_obj"]
    assert got.phase1_excite == 1.25 and got.phase1_e_v is None


def test_eval_cli_unreadable_weights_path_exit_2(tmp_path, capsys):
    """A path the OS refuses (name too long) is a clear message, like a scenario path."""
    long_name = str(tmp_path / ("w" * 300 + ".json"))
    assert cli.main(["eval", "single-obstacle", "--weights", long_name, "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "cannot read" in err and "Traceback" not in err


def test_bench_quick_prints_one_json_object_with_the_issue_keys(capsys):
    """`pdhp-lab bench` (the targets of the issue "One compiled learner"); the timings themselves
    are not judged here (benchmarks are, on a quiet machine)."""
    assert cli.main(["bench", "--quick", "--no-compile"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("policy_step_us", "rollout_1000_steps_ms", "train_one_seed_s", "train_100_seeds_s",
                "phase1_seed_step_us", "phase2_seed_step_us", "numpy_phase1_pass_s", "kernel_phase1_pass_s",
                "kernel_speedup_over_numpy", "mpc_lc_step_ms", "mpc_dc_step_ms", "mpc_over_policy_step"):
        assert isinstance(out[key], float) and out[key] > 0, key
    assert out["numpy_vs_kernel_J_rel_diff"] < 1e-9       # the baseline computes the same pass
    assert {"python", "numpy", "numba", "cpus"} <= set(out["machine"])
    assert set(out["targets_met"]) <= set(out["targets"]) and "train_one_seed_s" in out["targets_met"]


@pytest.mark.slow
def test_bench_measures_the_cold_and_the_cached_compile():
    from pdhp_lab.bench import compile_seconds

    t = compile_seconds()
    assert 0 < t["compile_cached_s"] < t["compile_cold_s"]


def test_train_cli_literal_and_variant_are_recorded_in_the_weights(tmp_path, capsys):
    """`pdhp-lab train --literal` trains Variant.literal(); `--variant MAPPING` changes fields of
    the chosen reading (or of the literal one); each weights file records what trained it."""
    from dataclasses import replace as dc_replace

    from pdhp_lab.learn import Variant

    f = tmp_path / "small.yaml"
    save_scenario(small(iters=2), f)
    for argv, want in ((["--literal"], Variant.literal()),
                       (["--variant", "{phase1_excite: null, critic_margin: 1.5}"],
                        Variant(phase1_excite=None, critic_margin=1.5)),
                       (["--literal", "--variant", '{"u_max": [2, 3]}'], dc_replace(Variant.literal(), u_max=(2.0, 3.0))),
                       (["--variant", "{feature_scale: [3, 1, 1, 3, 1]}"], Variant(feature_scale=(3, 1, 1, 3, 1)))):
        out = tmp_path / "run"
        assert cli.main(["train", str(f), "--out", str(out), "--quiet", "--force", *argv]) == 0
        assert load_weights((out / "weights" / "seed-0.json").read_text(), "w")["variant_obj"] == want
        assert "readings changed from the default" in capsys.readouterr().out
    assert cli.main(["train", str(f), "--out", str(tmp_path / "d"), "--quiet"]) == 0
    assert "readings changed" not in capsys.readouterr().out


@pytest.mark.parametrize("text, needle", [
    ("{bogus: 1}", "--variant: unknown field 'bogus'"),
    ("{critic_margin: -1}", "Variant.critic_margin must be >= 0"),
    ("{eta_prior: lots}", "Variant.eta_prior must be a finite number"),
    ("{full_target: 1}", "Variant.full_target must be true or false"),
    ("{side: sideways}", "Variant.side must be one of"),
    ("{feature_scale: [1, 1, 1]}", "Variant.feature_scale must be five positive numbers"),
    ("{feature_scale: [1, 1, 0, 1, 1]}", "Variant.feature_scale must be five positive numbers"),
    ("{feature_scale: [1, 1, true, 1, 1]}", "Variant.feature_scale must be five positive numbers"),
    ("[1, 2]", "--variant: must be a mapping"),
    ("{a: [", "--variant: not a YAML/JSON mapping"),
])
def test_train_cli_refuses_a_bad_variant_naming_the_field(tmp_path, capsys, text, needle):
    out = tmp_path / "run"
    assert cli.main(["train", "single-obstacle", "--variant", text, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not out.exists()                          # refused before anything ran or was written
