"""CLI basics (``presets``, ``check``, every ``--help``) and the architecture rule
that the numerical core imports neither the UI (viser) nor YAML."""
from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import pdhp_lab
from pdhp_lab import cli
from pdhp_lab.scenario_io import preset_names, resolve_scenario, save_scenario


def run(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "pdhp_lab.cli", *args],
                          capture_output=True, text=True, timeout=timeout)


def _subcommands():
    ap = cli.build_parser()
    for action in ap._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            return sorted(action.choices)
    return []


def test_expected_subcommands():
    assert {"serve", "presets", "check", "train", "eval", "bench", "reproduce"} <= set(_subcommands())


def test_top_level_help():
    r = run("--help")
    assert r.returncode == 0 and r.stderr == ""
    assert "P-DHP" in r.stdout
    for sub in _subcommands():
        assert sub in r.stdout


@pytest.mark.parametrize("sub", _subcommands())
def test_subcommand_help(sub):
    r = run(sub, "--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"usage: pdhp-lab {sub}")
    assert "Traceback" not in r.stdout + r.stderr


def test_no_command_prints_help():
    r = run()
    assert r.returncode == 0 and "usage: pdhp-lab" in r.stdout


def test_unknown_command_is_a_usage_error():
    r = run("frobnicate")
    assert r.returncode == 2 and "invalid choice" in r.stderr and "Traceback" not in r.stderr


def test_version():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("pdhp-lab ")


def test_presets_lists_every_preset_with_description():
    r = run("presets")
    assert r.returncode == 0, r.stderr
    scenarios, sweeps = r.stdout.strip().split("\n\n")
    lines = scenarios.splitlines()
    assert [ln.split()[0] for ln in lines] == preset_names()
    for ln, name in zip(lines, preset_names()):
        assert resolve_scenario(name).description in ln
    # then the sweep presets, each a name `pdhp-lab sweep` finds
    from pdhp_lab.sweep import load_spec

    head, *rows = sweeps.splitlines()
    assert head == "sweep specs (pdhp-lab sweep NAME --out DIR):"
    names = [ln.split()[0] for ln in rows]
    assert names == sorted(p.stem for p in (Path(__file__).resolve().parents[1] / "presets" / "sweeps").glob("*.yaml"))
    for ln, name in zip(rows, names):
        assert load_spec(name).description.strip().splitlines()[0] in ln


@pytest.mark.parametrize("name", preset_names())
def test_check_preset(name):
    r = run("check", name)
    assert r.returncode == 0, r.stderr
    sc = resolve_scenario(name)
    assert f"{sc.path.type}, length {sc.path.length:.2f} m" in r.stdout
    assert f"K = {sc.steps}" in r.stdout
    assert f"obstacles  {len(sc.obstacles)}" in r.stdout
    assert r.stdout.strip().splitlines()[-1].startswith("ok")


def test_check_file_path_and_warning(tmp_path):
    from dataclasses import replace

    from pdhp_lab.config import Obstacle

    sc = resolve_scenario("single-obstacle")
    sc = replace(sc, obstacles=(Obstacle(20.0, 0.0, 1.0), Obstacle(27.0, 0.0, 1.0)))
    f = tmp_path / "two.yaml"
    save_scenario(sc, f)
    r = run("check", str(f))
    assert r.returncode == 0, r.stderr
    assert "warning: obstacles[0] and obstacles[1]" in r.stdout
    assert "ok, 1 warning(s)" in r.stdout


BAD = {
    "negative_radius.yaml": ("robot: {radius: -1}\n", "robot.radius"),
    "syntax.yaml": ("robot: {radius: 1\n", "invalid YAML"),
    "tag.yaml": ("robot: !!python/object/apply:os.system ['echo pwned']\n", "invalid YAML"),
    "unknown.yaml": ("speed: 3\n", "speed: unknown key"),
    "on_start.yaml": ("obstacles: [{x: 0, y: -1, radius: 1}]\n", "overlaps the robot's start"),
}


@pytest.mark.parametrize("fname", list(BAD))
def test_check_bad_file_exits_2_without_traceback(fname, tmp_path):
    text, what = BAD[fname]
    f = tmp_path / fname
    f.write_text(text)
    r = run("check", str(f))
    assert r.returncode == 2
    assert r.stdout == ""
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith("pdhp-lab check: error: ")
    assert str(f) in r.stderr and what in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "pwned" not in r.stdout + r.stderr


def test_check_missing_and_non_utf8(tmp_path):
    r = run("check", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    f = tmp_path / "bin.yaml"
    f.write_bytes(b"\xff\xfe\x00garbage")
    r = run("check", str(f))
    assert r.returncode == 2 and "UTF-8" in r.stderr and "Traceback" not in r.stderr
    r = run("check", "a" * 5000)
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_main_in_process(capsys, tmp_path):
    assert cli.main(["check", "single-obstacle"]) == 0
    assert "line, length 50.00 m" in capsys.readouterr().out
    f = tmp_path / "b.yaml"
    f.write_text("dh: 0\n")
    assert cli.main(["check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "b.yaml: dh: must be > 0" in err


def test_console_script_installed():
    exe = shutil.which("pdhp-lab")
    if exe is None:
        pytest.skip("pdhp-lab console script not on PATH")
    r = subprocess.run([exe, "presets"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "single-obstacle" in r.stdout


# ---------------------------------------------------------------------------
# architecture: the numerical core imports neither viser nor yaml

CORE = ["model", "paths", "fields", "config", "evaluate", "deploy", "atomic", "learn", "learn.variant",
        "learn.kernel", "learn.setup", "learn.learner", "learn.policy", "learn.trainer"]
# what the core may import besides the standard library and itself (numba: the compiled learner)
CORE_DEPENDENCIES = {"numpy", "numba"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_core_modules_import_only_the_standard_library_numpy_and_numba():
    """Read from the source: every import of a core module (also inside functions)."""
    root = Path(pdhp_lab.__file__).parent
    for m in CORE:
        path = root / (m.replace(".", "/") + ".py")
        if not path.exists():
            path = root / m.replace(".", "/") / "__init__.py"
        assert path.exists(), m
        third = {i for i in _imports(path) if i not in sys.stdlib_module_names and i != "pdhp_lab"}
        assert third <= CORE_DEPENDENCIES, (m, third - CORE_DEPENDENCIES)


def test_core_modules_work_with_viser_yaml_matplotlib_and_casadi_unimportable():
    """In a fresh interpreter where importing viser, yaml, matplotlib or casadi fails, every core
    module imports and a short training with its deployed rollout runs. (numba itself tries to
    import yaml for its own config file and copes without it, so sys.modules cannot be the test.)"""
    code = (
        "import sys\n"
        "for name in ('viser', 'yaml', 'matplotlib', 'casadi'):\n"
        "    sys.modules[name] = None\n"
        f"for m in {CORE!r}:\n"
        "    __import__('pdhp_lab.' + m)\n"
        "from pdhp_lab.config import Obstacle, Scenario\n"
        "from pdhp_lab.paths import LinePath\n"
        "from pdhp_lab.learn import Learner\n"
        "sc = Scenario(path=LinePath(length_m=2.0), obstacles=(Obstacle(1.5, 0.0, 0.2),)).with_params("
        "max_iter_phase1=1, max_iter_phase2=1)\n"
        "L = Learner(sc, seeds=[0])\n"
        "for ph in L.phases():\n"
        "    for _ in L.iterate(ph):\n"
        "        pass\n"
        "print(len(L.result().metrics))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "1"


def test_serve_says_what_binding_all_interfaces_means_and_passes_its_options(monkeypatch, capsys):
    import pdhp_lab.app as app
    from pdhp_lab import cli

    seen = {}
    monkeypatch.setattr(app, "serve", lambda **kw: seen.update(kw) or 0)
    assert cli.main(["serve", "--host", "0.0.0.0", "--port", "0", "--no-autosave"]) == 0
    assert "every connection needs the token" in capsys.readouterr().err
    assert seen["host"] == "0.0.0.0" and seen["autosave"] is False and seen["token"] is None
    assert cli.main(["serve", "--host", "0.0.0.0", "--port", "0", "--no-token"]) == 0
    assert "warning: --no-token on a non-loopback address" in capsys.readouterr().err
    assert seen["no_token"] is True
    assert cli.main(["serve", "--port", "0", "--allow-origin", "https://lab.example.org", "--allow-origin",
                     "http://localhost:9000", "--allow-host", "lab.internal", "--token", "abcdefgh"]) == 0
    assert capsys.readouterr().err == ""
    assert seen["host"] == "127.0.0.1" and seen["autosave"] is True and seen["token"] == "abcdefgh"
    assert seen["allow_origins"] == ["https://lab.example.org", "http://localhost:9000"]
    assert seen["allow_hosts"] == ["lab.internal"]


@pytest.mark.parametrize("args, says", [(["--token", "short"], "--token: use at least 8 characters"),
                                        (["--token", "abcdefgh", "--no-token"], "exclude each other")])
def test_serve_token_usage_errors(args, says, capsys):
    from pdhp_lab import cli

    assert cli.main(["serve", "--port", "0", *args]) == 2
    assert says in capsys.readouterr().err


@pytest.mark.parametrize("port, says", [("99999", "99999 is not a TCP port (0-65535)"),
                                        ("-1", "-1 is not a TCP port"), ("x", "not a port number: 'x'")])
def test_serve_bad_port_is_a_usage_error(port, says, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["serve", "--port", port])
    assert exc.value.code == 2
    assert says in capsys.readouterr().err


@pytest.mark.parametrize("host, says", [("no.such.host.invalid", "cannot resolve the host"),
                                        ("192.0.2.1", "192.0.2.1 is not an address of this machine")])
def test_serve_bad_host_exits_2_with_the_reason(host, says, capsys):
    """Before this, both were reported as a busy port (and --port 99999 as a traceback)."""
    assert cli.main(["serve", "--host", host, "--port", "8099", "--no-autosave"]) == 2
    err = capsys.readouterr().err
    assert says in err and "already in use" not in err and "Traceback" not in err


def test_a_closed_stdout_ends_quietly(monkeypatch, capsys):
    """``pdhp-lab train ... | head -1``: the reader went away; exit 141 as Unix tools do, no
    BrokenPipeError traceback."""
    from pdhp_lab import cli

    def gone(args):
        raise BrokenPipeError(32, "Broken pipe")
    monkeypatch.setattr(cli, "cmd_presets", gone)
    assert cli.main(["presets"]) == 141
    assert "Traceback" not in capsys.readouterr().err
