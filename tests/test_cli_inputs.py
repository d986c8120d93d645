"""A user's mistakes on the command line: each is one line naming what is wrong, exit 2, and no
folder or file is created or changed (found by running ~150 wrong commands; each case below was
a traceback, a hang, unbounded memory or a silent mix of results before)."""
from __future__ import annotations

import errno
import os
import socket
import threading

import pytest

from pdhp_lab import cli


def refused(capsys, *argv) -> str:
    """Run ``pdhp-lab argv`` in-process; it must exit 2 with one line of error and no traceback."""
    assert cli.main(list(argv)) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"pdhp-lab {argv[0]}: error: "), err
    return lines[0]


@pytest.fixture
def trained_run(tmp_path, capsys):
    out = tmp_path / "run1"
    assert cli.main(["train", "single-obstacle", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    return out


# ------------------------------------------------------------------ files that are no files
def test_a_device_is_refused_without_reading_it(capsys):
    """/dev/zero has size 0 on disk, so the 1 MB limit let it through: `check /dev/zero` read
    2.2 GB in 1.5 s."""
    assert "/dev/zero: not a file (a device or a socket)" in refused(capsys, "check", "/dev/zero")
    assert "not a file (a device" in refused(capsys, "eval", "single-obstacle", "--weights", "/dev/zero")


def test_a_scenario_through_a_pipe_is_read(tmp_path):
    """`cat x.yaml | pdhp-lab check /dev/stdin` and a named pipe with a writer: read to the end
    (the first refusal of devices refused these too). A named pipe nobody writes waits, as
    `cat` on it does."""
    import subprocess
    import sys

    from pdhp_lab.scenario_io import preset_path

    text = preset_path("s-curve").read_bytes()
    r = subprocess.run([sys.executable, "-m", "pdhp_lab.cli", "check", "/dev/stdin"], input=text,
                       capture_output=True, timeout=60)
    assert r.returncode == 0 and r.stdout.decode().startswith("scenario   s-curve"), r.stderr
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    p = subprocess.Popen([sys.executable, "-m", "pdhp_lab.cli", "check", str(fifo)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def write():
        with open(fifo, "wb") as f:        # (blocks until the command has opened its end)
            f.write(text)
    w = threading.Thread(target=write, daemon=True)
    w.start()
    out, err = p.communicate(timeout=60)
    if w.is_alive():                       # the command ended without reading: release the writer
        os.close(os.open(fifo, os.O_RDONLY | os.O_NONBLOCK))
    w.join(10)
    assert p.returncode == 0 and out.decode().startswith("scenario   s-curve"), err


def test_a_file_that_grows_past_the_limit_while_read_is_refused(tmp_path, monkeypatch):
    """The size is checked before reading and then the read stops at the limit."""
    from pdhp_lab import scenario_io

    p = tmp_path / "big.yaml"
    p.write_bytes(b"#" * 100)
    real_stat = os.stat

    class Small:               # the file as stat saw it a moment before it grew
        def __init__(self, st):
            self.st_mode, self.st_size = st.st_mode, 10

    monkeypatch.setattr(scenario_io.FsPath, "stat", lambda self: Small(real_stat(self)))
    with pytest.raises(scenario_io.ScenarioError, match="big.yaml: file is over 50 bytes"):
        scenario_io.read_bounded(p, 50, scenario_io.ScenarioError, too_large="{p}: file is {size} bytes",
                                 missing="", directory="")
    assert scenario_io.read_bounded(p, 100, scenario_io.ScenarioError, too_large="", missing="",
                                    directory="") == b"#" * 100


# ------------------------------------------------------------------ the wrong kind of file
def test_a_weights_file_given_as_a_scenario_or_a_spec_says_what_it_is(trained_run, tmp_path, capsys):
    w = str(trained_run / "weights" / "seed-0.json")
    for argv in (("check", w), ("train", w, "--out", str(tmp_path / "t"))):
        msg = refused(capsys, *argv)
        assert "a weights file, not a scenario" in msg and "pdhp-lab eval SCENARIO --weights FILE" in msg
    msg = refused(capsys, "sweep", w, "--out", str(tmp_path / "s"))
    assert "a weights file, not a sweep spec" in msg
    assert not (tmp_path / "t").exists() and not (tmp_path / "s").exists()


def test_a_weights_file_without_its_scenario_names_the_key(trained_run, tmp_path, capsys):
    import json

    w = json.loads((trained_run / "weights" / "seed-0.json").read_text())
    del w["scenario"]
    p = tmp_path / "w.json"
    p.write_text(json.dumps(w))
    msg = refused(capsys, "eval", "single-obstacle", "--weights", str(p))
    assert msg.endswith(f"{p}: scenario: missing (a weights file holds the scenario it was trained on)")


def test_an_empty_spec_and_an_unknown_sweep_name(tmp_path, capsys):
    (tmp_path / "empty.yaml").write_text("")
    msg = refused(capsys, "sweep", str(tmp_path / "empty.yaml"), "--out", str(tmp_path / "o"))
    assert "empty.yaml: empty file" in msg
    msg = refused(capsys, "sweep", "nosuch", "--out", str(tmp_path / "o"))
    assert "nosuch: no such file, nor a sweep preset (the presets: generalization, mu-beta_a" in msg
    assert "presets/sweeps" not in msg          # (it named the internal path it had looked at)
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ output folders
def test_an_empty_out_is_refused(tmp_path, capsys, monkeypatch):
    """`--out ''` wrote metrics.json and weights/ into the current folder."""
    monkeypatch.chdir(tmp_path)
    for cmd in (["train", "single-obstacle"], ["eval", "single-obstacle", "--method", "mpc-lc"],
                ["reproduce", "--quick"]):
        assert "--out: give a folder name" in refused(capsys, *cmd, "--out", "")
    assert list(tmp_path.iterdir()) == []


def test_a_folder_of_another_kind_is_refused_whatever_the_options(trained_run, tmp_path, capsys):
    """A sweep into a training's folder, a training into a sweep's, a report into either: each
    ran and mixed the two kinds of files."""
    sweep_dir = tmp_path / "sw"
    sweep_dir.mkdir()
    (sweep_dir / "results.csv").write_text("cell,seed\n")
    (sweep_dir / "spec.yaml").write_text("name: x\n")
    before = sorted(p.name for p in trained_run.rglob("*"))
    msg = refused(capsys, "sweep", "speed", "--out", str(trained_run))
    assert "holds a training or evaluation run (metrics.json), not a sweep" in msg
    msg = refused(capsys, "train", "single-obstacle", "--out", str(sweep_dir), "--force")
    assert "holds a sweep (results.csv, spec.yaml), not a training or evaluation run" in msg
    msg = refused(capsys, "reproduce", "--quick", "--out", str(trained_run), "--force")
    assert "holds a training or evaluation run (metrics.json), not a reproduction report" in msg
    assert sorted(p.name for p in trained_run.rglob("*")) == before
    assert sorted(p.name for p in sweep_dir.iterdir()) == ["results.csv", "spec.yaml"]


def test_a_file_named_like_another_kinds_result_alone_does_not_mark_a_folder(tmp_path, capsys):
    """Only all of a kind's markers make a folder that kind's: a notes file report.md or a
    results.csv of one's own does not stop a training there."""
    (tmp_path / "report.md").write_text("my notes\n")
    (tmp_path / "results.csv").write_text("a,b\n")
    assert cli.main(["train", "single-obstacle", "--out", str(tmp_path), "--quiet"]) == 0
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "report.md").read_text() == "my notes\n"


def test_reproduce_keeps_an_earlier_report_without_force(tmp_path, capsys):
    """A --quick run replaced a folder's full report without a word (train, eval and sweep asked
    for --force or --resume). tests/test_reproduce.py runs one with --force."""
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.json").write_text("{}")
    msg = refused(capsys, "reproduce", "--quick", "--out", str(out))
    assert "holds an earlier report (1 file(s): report.json): choose another --out, or add --force" in msg
    assert [p.name for p in out.iterdir()] == ["report.json"]


@pytest.mark.parametrize("argv, marker", [
    (["train", "single-obstacle"], "metrics.json"),
    (["eval", "single-obstacle", "--method", "mpc-lc"], "metrics.json"),
    (["sweep", "speed"], "results.csv"),
])
def test_a_result_file_that_is_a_folder_is_refused_before_the_work(argv, marker, tmp_path, capsys):
    """It trained (or ran the MPC) and then ended in an IsADirectoryError traceback; the sweep
    said that the folder held a sweep's results."""
    (tmp_path / "o" / marker).mkdir(parents=True)
    msg = refused(capsys, *argv, "--out", str(tmp_path / "o"))
    assert msg.endswith(f"{tmp_path / 'o' / marker}: is not a file, so the results cannot be written there: "
                        "choose another --out")


@pytest.mark.parametrize("cmd", [["train", "single-obstacle"], ["reproduce", "--quick"], ["sweep", "speed"]])
def test_an_out_under_a_file_names_the_folder_it_cannot_make(cmd, tmp_path, capsys):
    """`reproduce --out FILE/x` was a NotADirectoryError traceback."""
    (tmp_path / "f").write_text("")
    msg = refused(capsys, *cmd, "--out", str(tmp_path / "f" / "x"))
    assert f"{tmp_path / 'f' / 'x'}" in msg and "Not a directory" in msg


def test_a_bad_weights_file_leaves_no_output_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert refused(capsys, "eval", "single-obstacle", "--weights", "nope.json").endswith("nope.json: no such file")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ options
@pytest.mark.parametrize("argv, usage, says", [
    (["train", "single-obstacle", "--metod", "cs-rl"], "usage: pdhp-lab train",
     "pdhp-lab train: error: unrecognized arguments: --metod cs-rl (did you mean --method?)"),
    (["reproduce", "--quik"], "usage: pdhp-lab reproduce",
     "pdhp-lab reproduce: error: unrecognized arguments: --quik (did you mean --quick?)"),
    (["bench", "--fast"], "usage: pdhp-lab bench", "pdhp-lab bench: error: unrecognized arguments: --fast\n"),
])
def test_a_misspelt_option_is_named_by_its_subcommand(argv, usage, says, capsys):
    """It printed the top-level usage and `pdhp-lab: error:`, without the subcommand's options."""
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(usage) and err.endswith(says if says.endswith("\n") else says + "\n"), err


def test_an_unknown_option_before_the_subcommand_is_the_top_levels(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--bogus", "check", "s-curve"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: pdhp-lab [-h]") and err.endswith("pdhp-lab: error: unrecognized arguments: --bogus\n")


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address, says", [
    ("not an address", "--ray 'not an address': give HOST:PORT of a Ray head"),
    ("localhost:abc", "--ray 'localhost:abc': give HOST:PORT"),
    ("ray://", "--ray 'ray://': give HOST:PORT"),
    ("closed", "nothing answers at 127.0.0.1:{port} (Connection refused); is a Ray head running there"),
])
def test_a_ray_address_that_is_malformed_or_unreachable_is_one_line(address, says, tmp_path, capsys):
    """A malformed address was a ValueError traceback; an unreachable one retried for minutes."""
    port = _closed_port()
    if address == "closed":
        address = f"127.0.0.1:{port}"
    msg = refused(capsys, "sweep", "speed", "--out", str(tmp_path / "o"), "--ray", address)
    assert says.format(port=port) in msg
    assert not (tmp_path / "o").exists()


def test_a_ray_address_that_answers_passes_the_check():
    from pdhp_lab.sweep.engine import check_ray_address

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        check_ray_address(f"127.0.0.1:{s.getsockname()[1]}")
        check_ray_address(f"ray://127.0.0.1:{s.getsockname()[1]}")
        check_ray_address(f"RAY://127.0.0.1:{s.getsockname()[1]}/")
    for other in ("auto", "local", "anyscale://my-cluster"):
        check_ray_address(other)       # (left to ray.init, which says what is wrong with them)


@pytest.mark.parametrize("argv, says", [
    (["--host", ""], "--host: give an address"),
    (["--host", "  "], "--host: give an address"),
    (["--allow-host", "bad host/x"], "--allow-host 'bad host/x': give a host name"),
    (["--allow-host", "lab.example.com:8080"], "--allow-host 'lab.example.com:8080': give a host name"),
])
def test_serve_refuses_an_empty_host_and_a_malformed_allowed_name(argv, says, capsys, monkeypatch):
    """`--host ''` (an unset shell variable) bound every interface; a bad --allow-host was kept."""
    import pdhp_lab.app as app

    monkeypatch.setattr(app, "serve", lambda **kw: pytest.fail("served"))
    assert says in refused(capsys, "serve", "--port", "0", *argv)


@pytest.mark.parametrize("name", ["lab.internal", "LAB.example.com.", "10.0.0.5", "[::1]", "::1", "my-host",
                                  "pdhp_lab"])
def test_serve_takes_host_names_and_addresses(name, monkeypatch):
    import pdhp_lab.app as app

    seen = {}
    monkeypatch.setattr(app, "serve", lambda **kw: seen.update(kw) or 0)
    assert cli.main(["serve", "--port", "0", "--no-autosave", "--allow-host", name]) == 0
    assert seen["allow_hosts"] == [name]


def test_an_unforeseen_file_error_is_one_line_naming_the_file(monkeypatch, capsys):
    """A disk full or a folder removed while a command runs: no traceback."""
    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device", "runs/latest/metrics.json")
    monkeypatch.setattr(cli, "cmd_presets", full)
    assert cli.main(["presets"]) == 1
    assert capsys.readouterr().err == "pdhp-lab presets: error: runs/latest/metrics.json: No space left on device\n"
