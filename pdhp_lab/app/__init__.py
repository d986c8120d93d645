"""The browser lab (viser): ``pdhp-lab serve``.

``serve()`` starts a ``Lab`` (server, scene, GUI, trainer thread), prints the
URL and runs until Ctrl-C or SIGTERM, then stops the server and frees the
port. ``Lab`` is the Python API used by the tests.
"""
from __future__ import annotations

import signal
import socket
import sys
import threading

__all__ = ["serve", "Lab", "LabBusy"]


def __getattr__(name):
    if name in ("Lab", "LabBusy"):
        from . import lab

        return getattr(lab, name)
    raise AttributeError(name)


def _bind_problem(host: str, port: int) -> str | None:
    """Why the server could not listen on host:port, or None when it can. (SO_REUSEADDR,
    as the server itself binds: connections of a previous run lingering in TIME_WAIT do
    not count.)"""
    import errno

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host if host not in ("", "0.0.0.0") else "0.0.0.0", port))
        except socket.gaierror:
            return f"cannot resolve the host {host!r}; give an IPv4 address of this machine, e.g. 127.0.0.1"
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                return (f"port {port} on {host} is already in use; choose another with --port "
                        "(or --port 0 for any free port)")
            if exc.errno == errno.EADDRNOTAVAIL:
                return f"{host} is not an address of this machine; use 127.0.0.1 (or 0.0.0.0 for all)"
            if exc.errno == errno.EACCES:
                return f"no permission to listen on port {port} (ports below 1024 need root); choose another"
            return f"cannot listen on {host}:{port}: {exc.strerror or exc}"
    return None


def serve(host: str = "127.0.0.1", port: int = 8080, preset: str = "single-obstacle",
          open_browser: bool = False, autosave: bool = True, token: str | None = None,
          no_token: bool = False, allow_origins=(), allow_hosts=(), retrain_on_change: bool = True) -> int:
    """Run the lab until interrupted; returns the exit code (0). With autosave
    (the default) the scenario and the last trained weights are kept in the
    per-user data directory (``$PDHP_LAB_DATA``, see ``pdhp_lab.autosave``) and
    offered for restoring at the next start. ``retrain_on_change`` (the default): every edit
    trains afresh while a training takes under a second (``live``).

    Connections are checked (``security``): only the lab's own page, under one of its names.
    Bound to anything but loopback the lab also needs a token (a random one unless ``token``
    is given; ``no_token`` turns it off), and prints the URL that carries it."""
    from ..scenario_io import preset_names, resolve_scenario
    from . import security
    from .lab import Lab

    if token is None and not no_token and not security.is_loopback_host(host):
        token = security.new_token()
    if no_token:
        token = None

    scenario = resolve_scenario(preset)        # ScenarioError: the CLI prints it
    is_preset = preset in preset_names()
    problem = _bind_problem(host, port)
    if problem:
        from ..errors import UserError as CliError

        raise CliError(problem)
    from ..learn import warm_in_background

    warm_in_background()      # compile (first start) or load the learner's kernels while the page opens
    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    lab = None
    try:
        kw = dict(host=host, port=port, autosave=autosave, token=token, allow_origins=tuple(allow_origins),
                  allow_hosts=tuple(allow_hosts), retrain_on_change=retrain_on_change)
        lab = Lab(preset=preset, **kw) if is_preset else Lab(scenario=scenario, **kw)
        print(f"pdhp-lab lab running at {lab.token_url}  (scenario: {scenario.name}; Ctrl-C to stop)", flush=True)
        if token and host in ("0.0.0.0", "::", ""):
            name = socket.gethostname()
            print(f"  from another machine: http://{name}:{lab.port}/?token={token}", flush=True)
        if open_browser:
            import webbrowser

            webbrowser.open(lab.token_url)
        while not stop.wait(0.25):
            pass
        print("pdhp-lab: stopping ...", file=sys.stderr, flush=True)
    finally:
        if lab is not None:
            lab.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    return 0
