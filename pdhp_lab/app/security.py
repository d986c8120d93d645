"""The lab answers only its own page: Origin, Host and token checks on every request.

Without these, any web page the user has open could open a websocket to the lab (cross-site
WebSocket hijacking) or reach it under a foreign host name (DNS rebinding), receive the scene,
press Train, upload files. The rules (docs/security.md):

- **Host.** Every request's ``Host`` must name the lab: a loopback name (localhost, 127.0.0.1,
  [::1]), the ``--host`` it was started with and that host's resolved names and addresses
  (for 0.0.0.0: this machine's name and addresses), a name given with ``--allow-host``, or the
  host of an ``--allow-origin`` URL. Any port: a tunnel or a published container port changes
  the port the browser sees.
- **Origin** (on the websocket handshake, the only request that changes state, and on any
  HTTP request that carries one): the page's origin is the origin the request came to (scheme,
  host and port equal to ``Host``, Jupyter's rule), or one given with ``--allow-origin``. A
  handshake without an Origin (a script, not a browser) is accepted only from a loopback peer.
- **Token** (when the lab is exposed, ``--host`` not loopback, or ``--token`` is given): each
  request carries the token, as ``?token=`` (the URL ``pdhp-lab serve`` prints: answered with
  a redirect that stores it in a cookie for this host and port), as that cookie (the page's
  own requests and its websocket), or as ``Authorization: token <T>`` (scripts).

A refused request gets HTTP 403 with a one-line reason, and the server prints one line to
stderr (never a traceback).

How it hooks into viser 1.1.1, which has no option for this: viser serves HTTP and the
websocket with ``websockets.asyncio.server.serve(..., process_request=...)``, looked up on the
module when its server thread starts. ``install()`` replaces that class with a subclass whose
``process_request`` runs these checks first, then viser's own. ``Lab`` installs it before it
builds its server, registers its ``Policy`` under its port, and then sends itself a request with
a foreign Host: if that is not refused, the guard is not in place (an upgrade of viser or
websockets changed what it relies on) and the lab refuses to start. ``tests/test_security.py``
pins the same facts.
"""
from __future__ import annotations

import http
import ipaddress
import secrets
import socket
import sys
import threading
import urllib.parse
import urllib.request
from dataclasses import dataclass, field
from typing import Optional

__all__ = ["Policy", "make_policy", "install", "register", "unregister", "self_test", "is_loopback_host",
           "new_token", "GuardError"]

LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
COOKIE = "pdhp-lab-token-{port}"


class GuardError(RuntimeError):
    """The connection guard could not be put in place: the lab must not serve."""


def new_token() -> str:
    return secrets.token_urlsafe(24)


def is_loopback_host(host: str) -> bool:
    """Does binding ``host`` keep the lab on this machine?"""
    h = host.strip("[]").lower()
    if h in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def _hostname(netloc: str) -> str:
    """The host of ``host[:port]`` (IPv6 in brackets), lower case, without brackets."""
    netloc = netloc.strip().lower()
    if netloc.startswith("["):
        return netloc[1:netloc.find("]")] if "]" in netloc else netloc[1:]
    return netloc.rsplit(":", 1)[0] if netloc.count(":") == 1 else netloc


def _origin(url: str) -> str:
    """scheme://host[:port], normalised (lower case, default ports dropped)."""
    u = urllib.parse.urlsplit(url.strip())
    if u.scheme not in ("http", "https") or not u.hostname:
        raise ValueError(f"not an http(s) origin: {url!r}")
    host = f"[{u.hostname}]" if ":" in u.hostname else u.hostname
    port = u.port
    if port is None or (u.scheme, port) in (("http", 80), ("https", 443)):
        return f"{u.scheme}://{host}"
    return f"{u.scheme}://{host}:{port}"


def _names_of(host: str) -> set[str]:
    """The names and addresses a bound host answers to (lower case; best effort, no DNS wait)."""
    names = {host.strip("[]").lower()}
    if host in ("0.0.0.0", "::", ""):
        names.discard(host)
        for n in (socket.gethostname(), socket.getfqdn()):
            if n:
                names.add(n.lower())
        lookups = list(names)
    else:
        lookups = [host.strip("[]")]
    for n in lookups:
        try:
            for info in socket.getaddrinfo(n, None):
                names.add(str(info[4][0]).lower())
        except OSError:
            pass
    return names


@dataclass(frozen=True)
class Policy:
    """What one lab accepts. ``names``: allowed Host names; ``origins``: origins allowed besides
    the same-origin rule; ``token``: required on every request when set."""

    port: int
    names: frozenset = field(default_factory=lambda: LOOPBACK_NAMES)
    origins: frozenset = frozenset()
    token: Optional[str] = None

    @property
    def cookie(self) -> str:
        return COOKIE.format(port=self.port)

    def check(self, headers, path: str, peer: str) -> tuple[Optional[str], bool]:
        """(refusal reason or None, whether the request carried a token in its URL)."""
        host = headers.get("Host")
        if not host:
            return "the request has no Host header", False
        if _hostname(host) not in self.names:
            return (f"Host {host} is not one of this lab's names (if you reached the lab under this "
                    f"name on purpose, start it with --allow-host {_hostname(host)})"), False
        origin = headers.get("Origin")
        websocket = (headers.get("Upgrade") or "").lower() == "websocket"
        if origin is not None:
            try:
                o = _origin(origin)
            except ValueError:
                return f"Origin {origin} is not a web page's origin", False
            same = {_origin(f"{scheme}://{host}") for scheme in ("http", "https")}
            if o not in same and o not in self.origins:
                return (f"Origin {origin} is not this lab's page (a tunnel or proxy in front of the lab: "
                        f"start it with --allow-origin {o})"), False
        elif websocket and not _peer_is_loopback(peer):
            return f"a websocket without an Origin header is accepted only from this machine, not {peer}", False
        in_url = False
        if self.token is not None:
            given = _token_of(headers, path, self.cookie)
            if given is None:
                return "this lab needs its token: open the URL with ?token=... that pdhp-lab serve printed", False
            value, in_url = given
            if not secrets.compare_digest(value.encode(), self.token.encode()):
                return "wrong token: open the URL with ?token=... that pdhp-lab serve printed", False
        return None, in_url


def _peer_is_loopback(peer: str) -> bool:
    try:
        ip = ipaddress.ip_address(peer)
    except ValueError:
        return False
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def _token_of(headers, path: str, cookie: str) -> Optional[tuple[str, bool]]:
    """The token a request carries: (value, given in the URL), or None."""
    query = urllib.parse.parse_qs(urllib.parse.urlsplit(path).query)
    if query.get("token"):
        return query["token"][0], True
    auth = headers.get("Authorization") or ""
    if auth.lower().startswith("token "):
        return auth[6:].strip(), False
    for part in (headers.get("Cookie") or "").split(";"):
        k, _, v = part.strip().partition("=")
        if k == cookie:
            return urllib.parse.unquote(v), False
    return None


def make_policy(host: str, port: int, allow_origins=(), allow_hosts=(), token: Optional[str] = None) -> Policy:
    """The policy of a lab bound to host:port (``token``: None for none)."""
    origins = set()
    for url in allow_origins:
        origins.add(_origin(url))
    names = set(LOOPBACK_NAMES) | _names_of(host) | {h.strip("[]").lower() for h in allow_hosts}
    names |= {_hostname(urllib.parse.urlsplit(o).netloc) for o in origins}
    return Policy(port=int(port), names=frozenset(names), origins=frozenset(origins), token=token)


# -- the hook in websockets' server -----------------------------------------------------------
_POLICIES: dict[int, Policy] = {}
_LOCK = threading.Lock()
_installed = False


def register(policy: Policy) -> None:
    with _LOCK:
        _POLICIES[policy.port] = policy


def unregister(port: int) -> None:
    with _LOCK:
        _POLICIES.pop(int(port), None)


def _policy_for(local_port: int) -> Policy:
    """The registered policy of the port, else the strictest one (loopback only, until a lab
    registers: the moment between its server's start and its registration)."""
    with _LOCK:
        p = _POLICIES.get(local_port)
    return p if p is not None else Policy(port=local_port)


def _log(text: str) -> None:
    print(f"pdhp-lab: refused a connection: {text}", file=sys.stderr, flush=True)


def _guard(inner):
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    def process_request(connection, request):
        try:
            local_port = int(connection.local_address[1])
            peer = str(connection.remote_address[0])
        except Exception:          # no address: refuse
            local_port, peer = -1, "?"
        policy = _policy_for(local_port)
        reason, token_in_url = policy.check(request.headers, request.path, peer)
        if reason is not None:
            if request.headers.get("X-Pdhp-Lab-Self-Test") != "1":
                _log(f"{reason} (from {peer}, {request.path[:80]})")
            return connection.respond(http.HTTPStatus.FORBIDDEN, f"pdhp-lab: refused: {reason}\n")
        if token_in_url and (request.headers.get("Upgrade") or "").lower() != "websocket":
            # keep the token in a cookie of this host and port, and drop it from the URL
            u = urllib.parse.urlsplit(request.path)
            q = [(k, v) for k, v in urllib.parse.parse_qsl(u.query, keep_blank_values=True) if k != "token"]
            location = urllib.parse.urlunsplit(("", "", u.path or "/", urllib.parse.urlencode(q), ""))
            cookie = (f"{policy.cookie}={urllib.parse.quote(policy.token)}; Path=/; HttpOnly; "
                      "SameSite=Strict")
            return Response(http.HTTPStatus.FOUND, "Found",
                            Headers([("Location", location), ("Set-Cookie", cookie), ("Content-Length", "0")]), b"")
        return inner(connection, request) if inner is not None else None

    return process_request


def install() -> None:
    """Put the guard into websockets' ``serve`` (idempotent; before a ViserServer is built)."""
    global _installed
    import websockets.asyncio.server as ws_server

    with _LOCK:
        if _installed and getattr(ws_server.serve, "_pdhp_lab_guard", False):
            return
        base = ws_server.serve

        class GuardedServe(base):
            _pdhp_lab_guard = True

            def __init__(self, *args, process_request=None, **kwargs):
                super().__init__(*args, process_request=_guard(process_request), **kwargs)

        ws_server.serve = GuardedServe
        _installed = True


def self_test(port: int, connect_host: str = "127.0.0.1") -> None:
    """Send the running lab a request with a foreign Host: it must be refused (403). Raises
    GuardError otherwise: then the guard is not in the request path and the lab must not serve."""
    host = connect_host if connect_host not in ("0.0.0.0", "::", "") else "127.0.0.1"
    netloc = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    req = urllib.request.Request(f"http://{netloc}/", headers={"Host": "pdhp-lab-self-test.invalid",
                                                             "X-Pdhp-Lab-Self-Test": "1"})
    direct = urllib.request.build_opener(urllib.request.ProxyHandler({}))     # never through a proxy
    try:
        with direct.open(req, timeout=5) as r:
            status = r.status
    except urllib.error.HTTPError as exc:
        status = exc.code
    except OSError as exc:
        raise GuardError(f"could not reach the lab's own server on {netloc} to check its connection guard: "
                         f"{exc}") from None
    if status != http.HTTPStatus.FORBIDDEN:
        raise GuardError("the lab's connection guard is not active (a request with a foreign Host got HTTP "
                         f"{status}, not 403): the installed viser or websockets serves connections in a way "
                         "pdhp-lab does not know (docs/security.md); refusing to serve")
