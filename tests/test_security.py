"""The lab answers only its own page (pdhp_lab/app/security.py, docs/security.md): raw HTTP and
websocket clients against a real `pdhp-lab serve`, the token in a real browser, and the viser
and websockets internals the guard relies on."""
from __future__ import annotations

import http.client
import inspect
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import viser
import websockets.asyncio.server
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from pdhp_lab.app import security

PROTOCOL = f"viser-v{viser.__version__}"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Serve:
    """`pdhp-lab serve` in a subprocess, its stdout and stderr kept."""

    def __init__(self, tmp_path, *args: str, host: str = "127.0.0.1"):
        self.port = _free_port()
        self.out = tmp_path / "serve.out"
        self.err = tmp_path / "serve.err"
        env = dict(os.environ, PDHP_LAB_DATA=str(tmp_path / "data"))
        with open(self.out, "w") as o, open(self.err, "w") as e:
            self.proc = subprocess.Popen([sys.executable, "-m", "pdhp_lab.cli", "serve", "--host", host, "--port",
                                          str(self.port), "--no-autosave", *args], stdout=o, stderr=e, env=env)
        t_end = time.monotonic() + 60
        while "running at" not in self.out.read_text():
            assert self.proc.poll() is None, self.err.read_text()
            assert time.monotonic() < t_end, "the lab did not start"
            time.sleep(0.1)

    @property
    def stdout(self) -> str:
        return self.out.read_text()

    @property
    def stderr(self) -> str:
        return self.err.read_text()

    def close(self):
        self.proc.terminate()
        self.proc.wait(15)


@pytest.fixture
def lab(tmp_path):
    s = Serve(tmp_path)
    yield s
    s.close()


def get(port: int, host: str | None = None, path: str = "/", headers: dict | None = None):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    h = {"Host": host or f"127.0.0.1:{port}", **(headers or {})}
    c.request("GET", path, headers=h)
    r = c.getresponse()
    return r.status, dict(r.getheaders()), r.read()


def ws(port: int, host: str | None = None, origin: str | None = None, headers: dict | None = None):
    """Open the lab's websocket as a page of ``origin`` would, under the Host ``host``; return the
    first message (the scene) or raise InvalidStatus."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    uri = f"ws://{host or f'127.0.0.1:{port}'}/"
    with connect(uri, sock=sock, origin=origin, subprotocols=[PROTOCOL], additional_headers=headers,
                 open_timeout=10) as c:
        return c.recv(timeout=10)


def refused(exc_info) -> tuple[int, str]:
    r = exc_info.value.response
    return r.status_code, r.body.decode()


# -- Origin ---------------------------------------------------------------------------------
def test_the_reported_hijack_is_refused_with_403_and_one_log_line(lab):
    """The issue's reproduction: Origin http://evil.example and Host evil.example:PORT."""
    with pytest.raises(InvalidStatus) as e:
        ws(lab.port, host=f"evil.example:{lab.port}", origin="http://evil.example")
    status, body = refused(e)
    assert status == 403 and body.startswith("pdhp-lab: refused: ") and body.count("\n") == 1
    with pytest.raises(InvalidStatus) as e:          # a foreign page on the lab's own Host
        ws(lab.port, origin="http://evil.example")
    status, body = refused(e)
    assert status == 403 and "Origin http://evil.example is not this lab's page" in body
    time.sleep(0.2)
    lines = [ln for ln in lab.stderr.splitlines() if "refused a connection" in ln]
    assert len(lines) == 2 and "evil.example" in lines[0] and "Origin http://evil.example" in lines[1]
    assert "Traceback" not in lab.stderr


@pytest.mark.parametrize("name", ["127.0.0.1", "localhost"])
def test_the_labs_own_origin_is_accepted_and_gets_the_scene(lab, name):
    msg = ws(lab.port, host=f"{name}:{lab.port}", origin=f"http://{name}:{lab.port}")
    assert isinstance(msg, bytes) and len(msg) > 1000


def test_the_ipv6_loopback_name_is_one_of_the_labs_origins(lab):
    """http://[::1]:PORT (the lab binds IPv4 only; a browser or a forwarder may still name it so)."""
    assert len(ws(lab.port, host=f"[::1]:{lab.port}", origin=f"http://[::1]:{lab.port}")) > 1000


def test_a_tunnel_to_another_local_port_needs_no_flag(lab):
    """ssh -L 9000:127.0.0.1:PORT: the browser's page and Host are localhost:9000 (same origin)."""
    assert len(ws(lab.port, host="localhost:9000", origin="http://localhost:9000")) > 1000
    with pytest.raises(InvalidStatus):                # but a page on another local port is refused
        ws(lab.port, origin="http://localhost:9000")


def test_a_script_without_origin_is_accepted_from_this_machine(lab):
    assert len(ws(lab.port)) > 1000
    p = security.Policy(port=1)
    assert p.check({"Host": "127.0.0.1:1", "Upgrade": "websocket"}, "/", "10.1.2.3")[0].startswith(
        "a websocket without an Origin header is accepted only from this machine")
    assert p.check({"Host": "127.0.0.1:1", "Upgrade": "websocket"}, "/", "::ffff:127.0.0.1")[0] is None


# -- Host -------------------------------------------------------------------------------------
def test_a_foreign_host_is_refused_on_http_and_the_own_host_served(lab):
    status, _, body = get(lab.port)
    assert status == 200 and b"<html" in body[:2000].lower()
    status, _, body = get(lab.port, host=f"evil.example:{lab.port}")
    assert status == 403 and b"Host evil.example" in body and b"--allow-host evil.example" in body


def test_allow_host_and_allow_origin(tmp_path):
    s = Serve(tmp_path, "--allow-host", "lab.internal", "--allow-origin", "https://proxy.example.org")
    try:
        assert get(s.port, host=f"lab.internal:{s.port}")[0] == 200
        assert len(ws(s.port, host=f"lab.internal:{s.port}", origin=f"http://lab.internal:{s.port}")) > 1000
        # a reverse proxy that keeps the public Host, and one that rewrites it to the lab's address
        assert len(ws(s.port, host="proxy.example.org", origin="https://proxy.example.org")) > 1000
        assert len(ws(s.port, origin="https://proxy.example.org")) > 1000
        with pytest.raises(InvalidStatus):
            ws(s.port, origin="https://other.example.org")
    finally:
        s.close()


def test_a_bad_allow_origin_is_a_usage_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pdhp_lab.cli", "serve", "--port", "0", "--allow-origin", "lab.example"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--allow-origin 'lab.example'" in r.stderr and "Traceback" not in r.stderr


# -- token --------------------------------------------------------------------------------------
def test_token_missing_wrong_and_right(tmp_path):
    s = Serve(tmp_path, "--token", "s3cret-t0ken")
    try:
        assert s.stdout.split("running at ")[1].split()[0] == f"http://127.0.0.1:{s.port}/?token=s3cret-t0ken"
        status, _, body = get(s.port)
        assert status == 403 and b"needs its token" in body
        assert get(s.port, path="/?token=wrong")[0] == 403
        status, headers, _ = get(s.port, path="/?token=s3cret-t0ken&darkMode")
        assert status == 302 and headers["Location"] == "/?darkMode="
        cookie = headers["Set-Cookie"].split(";")[0]
        assert cookie == f"pdhp-lab-token-{s.port}=s3cret-t0ken" and "HttpOnly" in headers["Set-Cookie"]
        assert "SameSite=Strict" in headers["Set-Cookie"]
        assert get(s.port, headers={"Cookie": cookie})[0] == 200
        origin = f"http://127.0.0.1:{s.port}"
        with pytest.raises(InvalidStatus) as e:
            ws(s.port, origin=origin)
        assert "needs its token" in refused(e)[1]
        with pytest.raises(InvalidStatus) as e:
            ws(s.port, origin=origin, headers={"Cookie": f"pdhp-lab-token-{s.port}=nope"})
        assert "wrong token" in refused(e)[1]
        assert len(ws(s.port, origin=origin, headers={"Cookie": cookie})) > 1000
        assert len(ws(s.port, headers={"Authorization": "token s3cret-t0ken"})) > 1000
    finally:
        s.close()


def test_exposed_lab_prints_its_token_url_and_refuses_without_it(tmp_path):
    s = Serve(tmp_path, host="0.0.0.0")
    try:
        m = re.search(r"running at (http://127\.0\.0\.1:\d+/\?token=([\w-]+))", s.stdout)
        assert m, s.stdout
        token = m.group(2)
        assert len(token) >= 24
        assert f"/?token={token}" in s.stdout.split("from another machine:")[1]
        assert get(s.port)[0] == 403
        status, headers, _ = get(s.port, path=f"/?token={token}")
        assert status == 302
        assert len(ws(s.port, origin=f"http://127.0.0.1:{s.port}",
                      headers={"Cookie": headers["Set-Cookie"].split(";")[0]})) > 1000
    finally:
        s.close()


def test_no_token_when_exposed_warns(tmp_path):
    s = Serve(tmp_path, "--no-token", host="0.0.0.0")
    try:
        assert "warning: --no-token on a non-loopback address" in s.stderr
        assert "?token=" not in s.stdout
        assert get(s.port)[0] == 200
        assert get(s.port, host=f"evil.example:{s.port}")[0] == 403     # the Host check stays
    finally:
        s.close()


def test_the_page_opened_with_its_token_url_works_in_a_browser(tmp_path):
    pytest.importorskip("playwright")
    if not Path("/usr/bin/chromium").exists():
        pytest.skip("no /usr/bin/chromium")
    from test_browser import ARGS
    from playwright.sync_api import sync_playwright

    from pdhp_lab.app.lab import Lab
    from test_app import short_scenario

    lab = Lab(port=0, scenario=short_scenario(), token="browser-t0ken")
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True, args=ARGS)
            page = b.new_page()
            page.goto(lab.url, wait_until="domcontentloaded")
            assert "needs its token" in page.content()
            page.goto(lab.token_url, wait_until="domcontentloaded")
            assert page.url == lab.url + "/"                     # the token went into a cookie
            page.get_by_role("button", name="Train").wait_for(timeout=30000)
            page.screenshot(path=str(tmp_path / "token.png"))
            b.close()
    finally:
        lab.close()


# -- what the guard relies on, pinned ------------------------------------------------------
def test_viser_serves_through_websockets_serve_with_process_request():
    """viser 1.1.1 builds its server as websockets.asyncio.server.serve(..., process_request=...),
    looked up on the module when the server thread starts, and answers plain HTTP in that same
    process_request. If an upgrade changes either, this fails (and a lab refuses to start)."""
    import viser.infra._infra as infra

    src = inspect.getsource(infra)
    assert "websockets.asyncio.server.serve(" in src and "process_request=" in src
    assert "process_request" in inspect.signature(websockets.asyncio.server.serve.__init__).parameters
    security.install()
    assert getattr(websockets.asyncio.server.serve, "_pdhp_lab_guard", False)


def test_a_lab_whose_guard_is_not_in_place_refuses_to_start(monkeypatch):
    import websockets.asyncio.server as ws_server

    from pdhp_lab.app.lab import Lab

    security.install()
    guarded = ws_server.serve
    monkeypatch.setattr(ws_server, "serve", guarded.__mro__[1])      # as if viser bypassed the hook
    monkeypatch.setattr(security, "install", lambda: None)
    with pytest.raises(security.GuardError, match="connection guard is not active"):
        Lab(port=0)
