"""Command line: ``pdhp-lab serve | presets | check | train | eval | bench | sweep | reproduce``.

A thin layer: it parses arguments, calls the package, and turns every
expected failure (bad scenario, bad weights file, busy port, ...) into one
clear line on stderr and a non-zero exit code, never a traceback.
"""
from __future__ import annotations

import argparse
import os
import sys

from . import __version__
from .errors import UserError

EXIT_BAD_INPUT = 2


CliError = UserError           # (the name the commands raise; errors.py is the leaf that defines it)


def _scenario(arg: str):
    from .scenario_io import resolve_scenario

    return resolve_scenario(arg)


def cmd_presets(args) -> int:
    from .scenario_io import preset_names, resolve_scenario

    for name in preset_names():
        sc = resolve_scenario(name)
        print(f"{name:18s} {sc.description}")
    sweeps = sweep_preset_names()
    if sweeps:
        print("\nsweep specs (pdhp-lab sweep NAME --out DIR):")
        for name, text in sweeps:
            print(f"{name:18s} {text}")
    return 0


def sweep_preset_names() -> list[tuple[str, str]]:
    """The sweep presets (presets/sweeps/*.yaml): (name, their description's first line)."""
    from .scenario_io import _presets_dir, safe_load

    out = []
    for p in sorted((_presets_dir() / "sweeps").glob("*.yaml")):
        try:
            d = safe_load(p.read_text(encoding="utf-8")) or {}
            text = str(d.get("description", "")).strip().splitlines()[0] if d.get("description") else ""
        except Exception:
            text = ""
        out.append((p.stem, text))
    return out


def cmd_check(args) -> int:
    from .scenario_io import scenario_warnings

    sc = _scenario(args.scenario)
    print(f"scenario   {sc.name}: {sc.description}")
    print(f"path       {sc.path.type}, length {sc.path.length:.2f} m")
    print(f"steps      K = {sc.steps} per pass (v_r = {sc.v_r:g} m/s, dh = {sc.dh:g} s)")
    print(f"robot      r = {sc.robot.radius:g} m, start ({sc.robot.x:g}, {sc.robot.y:g}) m, "
          f"heading {sc.robot.theta:g} rad")
    print(f"obstacles  {len(sc.obstacles)}" + "".join(
        f"\n  [{i}] at ({o.x:g}, {o.y:g}) m, r_o = {o.radius:g} m" for i, o in enumerate(sc.obstacles)))
    warns = scenario_warnings(sc)
    for w in warns:
        print(f"warning: {w}")
    print("ok" if not warns else f"ok, {len(warns)} warning(s)")
    return 0


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a TCP port (0-65535)")
    return port


_LABEL = r"[a-z0-9_](?:[a-z0-9_-]{0,61}[a-z0-9_])?"    # (underscores: compose-style service names)


def _host_name(text: str) -> bool:
    """Is ``text`` a DNS name or an IP address (IPv6 with or without brackets)?"""
    import ipaddress
    import re

    h = text.strip().lower()
    h = h[1:-1] if h.startswith("[") and h.endswith("]") else h
    try:
        ipaddress.ip_address(h)
        return True
    except ValueError:
        return len(h) <= 253 and re.fullmatch(rf"{_LABEL}(?:\.{_LABEL})*\.?", h) is not None


def cmd_serve(args) -> int:
    from .app import serve
    from .app.security import _origin, is_loopback_host

    for url in args.allow_origin:
        try:
            _origin(url)
        except ValueError:
            raise CliError(f"--allow-origin {url!r}: give a URL like http://localhost:9000 or "
                           "https://lab.example.com") from None
    if not args.host.strip():
        raise CliError("--host: give an address (127.0.0.1, the default, keeps the lab on this machine; "
                       "0.0.0.0 binds every interface)")
    for name in args.allow_host:
        if not _host_name(name):
            raise CliError(f"--allow-host {name!r}: give a host name (lab.example.com) or an address, "
                           "without a port or a path")
    if args.token is not None and args.no_token:
        raise CliError("--token and --no-token exclude each other")
    if args.token is not None and len(args.token) < 8:
        raise CliError("--token: use at least 8 characters")
    exposed = not is_loopback_host(args.host)
    if exposed and args.no_token:
        print("pdhp-lab serve: warning: --no-token on a non-loopback address: anyone who can reach this "
              "machine and names it as the lab's host can use the lab", file=sys.stderr)
    elif args.host in ("0.0.0.0", "::", ""):
        print("pdhp-lab serve: binding all interfaces; every connection needs the token in the URL "
              "printed below", file=sys.stderr)
    return serve(host=args.host, port=args.port, preset=args.preset, open_browser=False,
                 autosave=not args.no_autosave, token=args.token, no_token=args.no_token,
                 allow_origins=args.allow_origin, allow_hosts=args.allow_host,
                 retrain_on_change=not args.no_retrain_on_change)


def cmd_train(args) -> int:
    from .runs import train_command

    return train_command(args)


def cmd_eval(args) -> int:
    from .runs import eval_command

    return eval_command(args)


def cmd_bench(args) -> int:
    from .bench import bench_command

    return bench_command(args)


def cmd_sweep(args) -> int:
    from .sweep.command import sweep_command

    return sweep_command(args)


def cmd_reproduce(args) -> int:
    from .reproduce import reproduce_command

    return reproduce_command(args)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="pdhp-lab",
        description="Interactive lab for potential-field dual heuristic programming (P-DHP): "
                    "path following with obstacle avoidance of a wheeled mobile robot.",
        epilog="SCENARIO is a preset name (see 'pdhp-lab presets') or a path to a YAML file.",
    )
    ap.add_argument("--version", action="version", version=f"pdhp-lab {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("serve", help="start the browser lab (viser)",
                       description="Start the lab and print its URL; open it in a browser. "
                                   "Ctrl-C stops it.")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1; any other address exposes the lab, which then "
                        "needs a token: see --token)")
    p.add_argument("--port", type=_port, default=8080, help="TCP port (default 8080; 0: any free port)")
    p.add_argument("--preset", default="single-obstacle", metavar="NAME|PATH",
                   help="scenario to open (default single-obstacle)")
    p.add_argument("--allow-origin", action="append", default=[], metavar="URL",
                   help="also accept pages from this origin, e.g. the URL of a reverse proxy (repeatable; "
                        "the lab's own URLs, also through an SSH tunnel, need nothing)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="also accept this name in the Host header (repeatable; a DNS name of this machine)")
    p.add_argument("--token", default=None, metavar="T",
                   help="require this token (at least 8 characters) on every connection (default: a random "
                        "one when --host is not loopback, none on loopback)")
    p.add_argument("--no-token", action="store_true",
                   help="no token even when exposed (warns: anyone reaching the lab can use it)")
    p.add_argument("--no-autosave", action="store_true",
                   help="do not save the scenario and weights to the per-user data folder "
                        "($PDHP_LAB_DATA, else $XDG_DATA_HOME/pdhp-lab, else ~/.local/share/pdhp-lab) nor offer to restore them")
    p.add_argument("--no-retrain-on-change", action="store_true",
                   help="start with 'Retrain on change' off (edits then only re-run the trained policy; "
                        "the checkbox turns it on)")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("presets", help="list the preset scenarios and sweep specs",
                       description="List the preset scenarios, then the preset sweep specs, with a one-line "
                                   "description each.")
    p.set_defaults(func=cmd_presets)

    p = sub.add_parser("check", help="validate a scenario and summarise it",
                       description="Validate SCENARIO and print its path, steps, obstacles and warnings. "
                                   "Exits 2 with a message naming the field on bad input.")
    p.add_argument("scenario", metavar="SCENARIO")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("train", help="train P-DHP or the CS-based RL baseline",
                       description="Train on SCENARIO; writes DIR/metrics.json and DIR/weights/seed-<k>.json.")
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--method", choices=["pdhp", "cs-rl"], default="pdhp")
    p.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="random initialisations trained at once, 1-1000 (default 1)")
    p.add_argument("--seed", type=int, default=None, help="first seed (default: the scenario's params.seed)")
    p.add_argument("--out", default="runs/latest", metavar="DIR",
                   help="output folder (default runs/latest, which each run replaces; another folder that "
                        "holds a run is refused without --force)")
    p.add_argument("--force", action="store_true", help="replace the run an --out folder holds")
    p.add_argument("--literal", action="store_true",
                   help="the paper's equations as printed (Variant.literal(); docs/algorithm.md) instead of the chosen reading")
    p.add_argument("--variant", default=None, metavar="MAPPING",
                   help="readings to change, as a JSON/YAML mapping of Variant fields, e.g. "
                        "'{phase1_excite: null, critic_margin: 1.0}' (docs/algorithm.md D1-D22)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="roll a saved policy or an MPC baseline out",
                       description="Roll a saved policy (--weights) or an MPC baseline (--method mpc-lc|mpc-dc) "
                                   "out on SCENARIO and write DIR/metrics.json.")
    p.add_argument("scenario", metavar="SCENARIO")
    p.add_argument("--weights", metavar="FILE", help="weights JSON written by 'pdhp-lab train' or the lab")
    p.add_argument("--method", choices=["mpc-lc", "mpc-dc"], default=None)
    p.add_argument("--out", default="runs/eval", metavar="DIR",
                   help="output folder (default runs/eval, which each run replaces; another folder that "
                        "holds a run is refused without --force)")
    p.add_argument("--force", action="store_true",
                   help="replace the metrics.json an --out folder holds (its weights files stay)")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("bench", help="speed benchmarks (prints one JSON object)",
                       description="Measure the compiled learner (training of 1 / 100 / 1000 seeds, cost per "
                                   "seed-step, compile times), the deployed policy step and rollout, a plain "
                                   "numpy pass for comparison and the MPC solve times; print JSON.")
    p.add_argument("--quick", action="store_true", help="fewer repetitions and seeds")
    p.add_argument("--no-compile", action="store_true",
                   help="skip the cold/cached compile timings (two fresh processes, ~20 s)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("sweep", help="a robustness study over 1-3 axes (docs/sweeps.md)",
                       description="Run every cell of SPEC (a YAML file, or the name of one in presets/sweeps/) "
                                   "and write DIR/results.csv (one row per cell and seed, as cells finish), "
                                   "DIR/summary.csv, DIR/figures/ and DIR/spec.yaml.")
    p.add_argument("spec", metavar="SPEC")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (local) or CPUs of a local Ray (default: the CPU count)")
    p.add_argument("--resume", action="store_true", help="continue a sweep in DIR: run only the cells missing")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="run the cells as Ray tasks: a local Ray, or the cluster at ADDRESS "
                        "(pip install 'pdhp-lab[cluster]')")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("reproduce", help="reproduce the paper's tables and figures",
                       description="Run the paper's experiments and write DIR/report.md with PNG figures.")
    p.add_argument("--quick", action="store_true", help="10 tests per row instead of 100 (under a minute here; "
                                                        "the full run takes about two)")
    p.add_argument("--out", default="runs/reproduce", metavar="DIR",
                   help="output folder (default runs/reproduce, which each run replaces; another folder that "
                        "holds a report is refused without --force)")
    p.add_argument("--force", action="store_true", help="replace the report an --out folder holds")
    p.set_defaults(func=cmd_reproduce)
    for p in sub.choices.values():
        p.set_defaults(parser=p)        # main() reports unknown arguments with the subcommand's usage
    return ap


def _did_you_mean(parser: argparse.ArgumentParser, extra: list[str]) -> str:
    """" (did you mean --method?)" for the first unknown option close to one of ``parser``'s."""
    import difflib

    known = [o for a in parser._actions for o in a.option_strings if o.startswith("--")]
    for word in extra:
        if word.startswith("--"):
            close = difflib.get_close_matches(word.split("=")[0], known, n=1, cutoff=0.6)
            if close:
                return f" (did you mean {close[0]}?)"
    return ""


def main(argv: list[str] | None = None) -> int:
    from .scenario_io import ScenarioError

    ap = build_parser()
    args, extra = ap.parse_known_args(argv)
    if extra:            # said by the subcommand's parser, with its usage line and a close match
        words = sys.argv[1:] if argv is None else list(argv)
        cmd_at = words.index(args.command) if getattr(args, "command", None) in words else len(words)
        before = any(w in words[:cmd_at] for w in extra)       # (pdhp-lab --bogus train ...)
        sub = ap if before else getattr(args, "parser", ap)
        sub.error(f"unrecognized arguments: {' '.join(extra)}{_did_you_mean(sub, extra)}")
    if not getattr(args, "func", None):
        ap.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, CliError) as exc:
        print(f"pdhp-lab {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"pdhp-lab {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (``pdhp-lab train ... | head -1``): stop quietly, as
        # Unix tools do, and keep Python from reporting the pipe again at exit
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    except OSError as exc:
        # a file the command reads or writes failed in a way no check foresaw (a disk full, a
        # folder removed meanwhile): one line naming the file, not a traceback
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"pdhp-lab {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    # run as ``python -m pdhp_lab.cli``: use the package module, so that CliError
    # raised by other modules is the class main() catches
    from pdhp_lab.cli import main as _main

    sys.exit(_main())
