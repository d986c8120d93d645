"""No Docker engine runs here: replay the Dockerfile's install steps in a fresh
virtual environment, start the server the way its CMD does, and run its HEALTHCHECK."""
from __future__ import annotations

import json
import os
import shlex
import shutil
import socket
import subprocess
import time
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def parse_dockerfile(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, argument) pairs with line continuations joined and comments dropped."""
    out, buf = [], ""
    for line in text.splitlines():
        s = line.strip()
        if not buf and (not s or s.startswith("#")):
            continue
        if s.endswith("\\"):
            buf += s[:-1] + " "
            continue
        s = buf + s
        buf = ""
        ins, _, arg = s.partition(" ")
        out.append((ins.upper(), arg.strip()))
    return out


def test_dockerfile_has_the_required_shape():
    steps = parse_dockerfile((ROOT / "Dockerfile").read_text())
    ins = [i for i, _ in steps]
    assert ins[0] == "FROM" and "slim" in steps[0][1]
    # dependencies are installed before the code is copied
    first_code_copy = next(i for i, (k, a) in enumerate(steps) if k == "COPY" and a.startswith("pdhp_lab"))
    dep_run = next(i for i, (k, a) in enumerate(steps) if k == "RUN" and "dependencies" in a)
    assert dep_run < first_code_copy
    user = [a for k, a in steps if k == "USER"]
    assert user and user[-1] not in ("root", "0")
    assert ("EXPOSE", "8080") in steps
    assert any(k == "HEALTHCHECK" for k, _ in steps)
    cmd = json.loads(next(a for k, a in steps if k == "CMD"))
    assert cmd == ["pdhp-lab", "serve", "--host", "0.0.0.0", "--port", "8080"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_dockerfile_install_steps_in_a_fresh_venv_then_serve(tmp_path):
    steps = parse_dockerfile((ROOT / "Dockerfile").read_text())
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    app = tmp_path / "app"
    app.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PATH"] = f"{env_dir / 'bin'}:{env['PATH']}"
    env["VIRTUAL_ENV"] = str(env_dir)
    env["PDHP_LAB_DATA"] = str(tmp_path / "data")
    workdir = app
    health = None
    for ins, arg in steps:
        if ins == "WORKDIR":
            workdir = app
        elif ins == "ENV":
            parts = shlex.split(arg)
            for p in parts:
                k, _, v = p.partition("=")
                if k != "PDHP_LAB_DATA":
                    env[k] = v
        elif ins == "COPY":
            *srcs, dest = arg.split()
            target = (workdir / dest).resolve()
            for src in srcs:
                s = ROOT / src
                if s.is_dir():
                    shutil.copytree(s, target, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
                else:
                    target.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(s, target / s.name)
        elif ins == "RUN":
            if "useradd" in arg:
                continue   # the test runs as the current user
            cmd = arg.replace("python ", f"{py} ", 1) if arg.startswith("python ") else arg
            r = subprocess.run(cmd, shell=True, cwd=workdir, env=env, capture_output=True, text=True, timeout=900)
            assert r.returncode == 0, f"RUN {arg[:80]} failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        elif ins == "HEALTHCHECK":
            health = arg.split(" CMD ", 1)[1]
    # the image's CMD (all interfaces, so with a token), on a free port for the test
    port = _free_port()
    exe = env_dir / "bin" / "pdhp-lab"
    proc = subprocess.Popen([str(exe), "serve", "--host", "0.0.0.0", "--port", str(port)], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        hc = health.replace("8080", str(port)).replace("python ", f"{py} ", 1)
        ok = False
        for _ in range(120):
            if proc.poll() is not None:
                break
            if subprocess.run(hc, shell=True, env=env, capture_output=True).returncode == 0:
                ok = True
                break
            time.sleep(0.5)
        assert ok, f"HEALTHCHECK never passed; server output:\n{proc.stdout.read() if proc.poll() is not None else ''}"
        # what `docker logs` shows: the URL with the token
        line = proc.stdout.readline()
        while "running at" not in line and line:
            line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/?token=" in line, line
    finally:
        proc.terminate()          # docker stop sends SIGTERM: the lab shuts down cleanly
        try:
            code = proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = "killed after 15 s"
    assert code == 0, f"the server did not exit cleanly on SIGTERM: {code}"
