"""``pdhp-lab train`` and ``pdhp-lab eval``: run, show progress, write results.

    DIR/metrics.json            {"summary": {...}, "seeds": [...]}
    DIR/weights/seed-<k>.json   one weights file per seed (weights.py format)
"""
from __future__ import annotations

import json
import math
import sys
import threading
import time
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from .config import Scenario
from .errors import UserError as CliError
from .outdirs import make_folder, out_folder, refuse_earlier
from .progress import Progress
from .evaluate import rollout_metrics, simulate
from .scenario_io import resolve_scenario

__all__ = ["train", "summarise", "write_metrics", "train_command", "eval_command", "parse_variant"]


def summarise(sc: Scenario, method: str, seeds: list[dict]) -> dict:
    n = len(seeds)
    ok = sum(1 for s in seeds if s["success"])
    live = [s for s in seeds if not s["diverged"]]    # a diverged seed's rollout says nothing of the method
    clear = [s["min_clearance_m"] for s in live if s.get("min_clearance_m") is not None]
    return {
        "scenario": sc.name,
        "method": method,
        "seeds": n,
        "success_count": ok,
        "success_rate": ok / n if n else 0.0,
        "collisions": sum(1 for s in seeds if s["collided"]),
        "diverged": sum(1 for s in seeds if s["diverged"]),
        # over the seeds that did not diverge (None if every seed diverged)
        "min_clearance_m_min": min(clear) if clear else None,
        "path_length_m_mean": float(np.mean([s["path_length_m"] for s in live])) if live else None,
        "J_e_mean": float(np.mean([s["J_e"] for s in live])) if live else None,
    }


def write_metrics(out: Path, sc: Scenario, method: str, seeds: list[dict], extra: dict | None = None) -> dict:
    from .weights import _clean

    doc = {"summary": summarise(sc, method, seeds), "seeds": seeds}
    if extra:
        doc["summary"].update(extra)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "metrics.json", json.dumps(_clean(doc), indent=1, allow_nan=False))
    return doc


def parse_variant(text: str | None, literal: bool = False):
    """The Variant of ``--literal`` / ``--variant MAPPING`` (YAML or JSON: Variant fields), or a
    CliError that names the field."""
    import yaml

    from .learn import Variant
    from .scenario_io import safe_load, yaml_problem

    base = Variant.literal() if literal else Variant()
    if text is None:
        return base
    try:
        d = safe_load(text)
    except yaml.YAMLError as exc:
        raise CliError(f"--variant: not a YAML/JSON mapping ({yaml_problem(exc)})") from None
    if not isinstance(d, dict):
        raise CliError(f"--variant: must be a mapping of Variant fields, e.g. '{{critic_margin: 1.0}}', got {text!r}")
    try:
        return Variant.from_mapping(d, base)
    except ValueError as exc:
        raise CliError(f"--variant: {exc}") from None


def variant_changes(variant) -> str:
    """The fields where ``variant`` differs from the default, as "name = value, ..." ("" if none)."""
    import dataclasses

    from .learn import Variant

    d0 = dataclasses.asdict(Variant())
    return ", ".join(f"{k} = {v!r}" for k, v in dataclasses.asdict(variant).items() if d0[k] != v)


def train(sc: Scenario, method: str = "pdhp", n_seeds: int = 1, seed: int | None = None,
          progress: Progress | None = None, variant=None):
    """Train in this thread with a progress display; returns the TrainResult."""
    from .learn import DoneEvent, ErrorEvent, IterationEvent, Trainer, Variant, max_passes
    from .learn import phases as phases_of

    box = {}
    V = Variant() if variant is None else variant
    phases = phases_of(method, len(sc.obstacles), V)
    maxes = {1: sc.params.max_iter_phase1, 2: sc.params.max_iter_phase2}
    total = max_passes(sc, method, V) or 1

    def on_event(ev):
        if isinstance(ev, IterationEvent) and progress:
            done = sum(maxes[p] for p in phases if p < ev.phase) + ev.iteration
            J = ev.mean_J()
            n_div = int(np.count_nonzero(ev.diverged))
            div = f" · {n_div} diverged" if n_div else ""
            J = f"mean J_r{ev.phase} {J:.4g}{div}" if math.isfinite(J) else "every seed diverged"
            progress.update(done / total, f"phase {ev.phase} · iteration {ev.iteration}/{ev.max_iterations}"
                            f" · {J} · {ev.elapsed_s:.1f} s")
        elif isinstance(ev, ErrorEvent):
            box["error"] = ev.message
        elif isinstance(ev, DoneEvent):
            box["result"] = ev.result

    # no pass trajectories are drawn here: keep one seed's (bounded memory with many seeds)
    Trainer(sc, method=method, n_seeds=n_seeds, seed=seed, on_event=on_event, keep=1, variant=variant).run()
    if progress:
        progress.update(1.0, "evaluating the deployed policy", force=True)
        progress.close()
    if "error" in box:
        raise RuntimeError(box["error"])
    return box["result"]


DEFAULT_OUT = {"train": "runs/latest", "eval": "runs/eval"}


def _earlier_run(out: Path, weights: bool) -> list[Path]:
    """The files of a run that ``out`` holds already and this run replaces: metrics.json, and
    for a training weights/seed-<k>.json (an evaluation leaves a folder's weights alone: they
    may be the very file it evaluates)."""
    files = [out / "metrics.json"] if (out / "metrics.json").is_file() else []
    if weights and (out / "weights").is_dir():
        files += sorted((out / "weights").glob("seed-*.json"))
    return files


def _out_dir(args, weights: bool) -> tuple[Path, list[Path]]:
    """The output folder, checked before the run: (folder, the earlier run's files to replace).
    The default folder is replaced by each run; another folder that holds a run is refused
    unless --force, so that no run is lost to a typo or mixed with another (a folder of a
    4-seed training then a 1-seed one kept seed-1..3.json of the first)."""
    out = out_folder(args.out, "run")
    if weights and (out / "weights").exists() and not (out / "weights").is_dir():
        raise CliError(f"{out / 'weights'} is a file: --out needs a folder there (the weights go into {out / 'weights'}/)")
    earlier = _earlier_run(out, weights)
    refuse_earlier(out, earlier, "run", args.out, DEFAULT_OUT[args.command], getattr(args, "force", False))
    make_folder(out / "weights" if weights else out)
    return out, earlier


def _replace(earlier: list[Path]) -> None:
    """Remove the earlier run's files, once this run has its results (a failed run keeps them)."""
    for p in earlier:
        try:
            p.unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise CliError(f"cannot replace {p}: {exc.strerror}") from None


def warm_kernels(quiet: bool = False) -> float:
    """Compile the kernels (first run after an install: 15-25 s) or load them from the cache
    (~0.2 s), so that train_time_s is the training's own time. Returns the seconds it took."""
    from .learn import warm

    t0 = time.perf_counter()
    slow = threading.Timer(1.0, lambda: None if quiet else print(
        "compiling the learner's kernels (once after an install; about 20 s) ...", file=sys.stderr, flush=True))
    slow.daemon = True
    slow.start()
    try:
        warm()
    finally:
        slow.cancel()
    return time.perf_counter() - t0


def warn(sc: Scenario) -> None:
    """The scenario's warnings (those of ``pdhp-lab check``), on stderr before a run."""
    from .scenario_io import scenario_warnings

    for w in scenario_warnings(sc):
        print(f"warning: {w}", file=sys.stderr)


def failures(seeds: list[dict], most: int = 3) -> list[str]:
    """Why the seeds that failed did (evaluate.failure_reasons), a line per seed, at most ``most``."""
    from .evaluate import failure_reasons

    bad = [(s.get("seed"), failure_reasons(s)) for s in seeds if not s["success"]]
    lines = [f"  {'seed ' + str(k) if k is not None else 'the run'}: {'; '.join(r)}" for k, r in bad[:most]]
    if len(bad) > most:
        lines.append(f"  … and {len(bad) - most} more (metrics.json has every seed)")
    return lines


def train_command(args) -> int:
    from .weights import make_weights, save_weights

    sc = resolve_scenario(args.scenario)
    warn(sc)
    if not 1 <= args.seeds <= 1000:
        raise CliError(f"--seeds must be between 1 and 1000, got {args.seeds}")
    first = sc.params.seed if args.seed is None else args.seed
    if not 0 <= first <= 2**32 - args.seeds:      # the seeds are first, first + 1, ... (numpy: 0 .. 2^32 - 1)
        raise CliError(f"--seed must be 0..{2**32 - args.seeds} with --seeds {args.seeds} (the seeds are "
                       f"{first}, {first} + 1, …, each at most 2^32 - 1), got {first}")
    variant = parse_variant(args.variant, args.literal)
    out, earlier = _out_dir(args, weights=True)
    t_load = warm_kernels(args.quiet)
    t0 = time.perf_counter()
    try:
        res = train(sc, args.method, args.seeds, args.seed, Progress(quiet=args.quiet), variant)
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    train_s = time.perf_counter() - t0
    _replace(earlier)
    seeds = res.metrics
    for m, W in zip(seeds, res.weights):
        save_weights(make_weights(sc, args.method, m["seed"], W, m, res.variant), out / "weights" / f"seed-{m['seed']}.json")
    doc = write_metrics(out, sc, args.method, seeds, {"train_time_s": train_s, "kernel_load_s": t_load})
    s = doc["summary"]
    print(f"{sc.name} · {args.method}: success {s['success_count']}/{s['seeds']} "
          f"({100 * s['success_rate']:.0f}%), collisions {s['collisions']}, diverged {s['diverged']}")
    for line in failures(seeds):
        print(line)
    changed = variant_changes(variant)
    if changed:
        print(f"readings changed from the default (docs/algorithm.md): {changed}")
    print(f"wrote {out / 'metrics.json'} and {len(seeds)} weights file(s) in {out / 'weights'}")
    return 0


def eval_command(args) -> int:
    from .weights import WeightsError, deploy_weights, diverged_note, load_weights_file

    sc = resolve_scenario(args.scenario)
    warn(sc)
    if bool(args.weights) == bool(args.method):
        raise CliError("give exactly one of --weights FILE or --method mpc-lc|mpc-dc")
    if args.weights:
        try:
            w = load_weights_file(args.weights)
        except WeightsError as exc:
            raise CliError(str(exc)) from None
    out, earlier = _out_dir(args, weights=False)
    prog = Progress()
    if args.weights:
        # the lab's what-if rules: the trained parameters, the obstacles mapped, a grown one's
        # field moved out (docs/algorithm.md, "Deployed on an edited scene")
        given = sc
        ctrl, sc, note = deploy_weights(w, sc)
        if note:
            print(f"{sc.name}: {note}")
        if sc.params != given.params:
            print(f"{sc.name}: the policy runs with the learner parameters it was trained with (the weights "
                  "file's; docs/files.md), not the scenario's", file=sys.stderr)
        method, seed, train_m = w["method"], w["seed"], w.get("metrics") or {}
        if dn := diverged_note(train_m):
            print(f"{sc.name}: {dn}, and the rollout below is theirs", file=sys.stderr)
    else:
        from .mpc import MPCController

        ctrl = MPCController(sc, kind=args.method.split("-")[1])
        method, seed, train_m = args.method, None, {}
    K = sc.steps
    ro = simulate(sc, ctrl, n=1, on_step=lambda k: prog.update(k / K, f"{method} step {k}/{K}"))
    prog.update(1.0, "done", force=True)
    prog.close()
    m = rollout_metrics(sc, ro)[0]
    entry = {"seed": seed, "method": method,
             "phase1_iterations": train_m.get("phase1_iterations", 0),
             "phase2_iterations": train_m.get("phase2_iterations", 0),
             "J_r1": train_m.get("J_r1", []), "J_r2": train_m.get("J_r2", [])}
    entry.update(m)
    if hasattr(ctrl, "failures"):
        entry["solver_failures"] = int(ctrl.failures)
    _replace(earlier)
    doc = write_metrics(out, sc, method, [entry])
    s = doc["seeds"][0]
    clr = "n/a" if s["min_clearance_m"] is None else f"{s['min_clearance_m']:.3f} m"
    print(f"{sc.name} · {method}: {'success' if s['success'] else 'failure'} · min clearance {clr} · path "
          f"{s['path_length_m']:.2f} m · J_e {s['J_e']:.3f} · final error {s['final_tracking_error_m']:.3f} m")
    for line in failures([s]):
        print(line)
    print(f"wrote {out / 'metrics.json'}")
    return 0
