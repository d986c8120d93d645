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


def _port_busy(host: str, port: int) -> bool:
    """Is something listening there? (SO_REUSEADDR, as the server itself binds:
    connections of a previous run lingering in TIME_WAIT do not count.)"""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host if host not in ("", "0.0.0.0") else "0.0.0.0", port))
        except OSError:
            return True
    return False


def serve(host: str = "127.0.0.1", port: int = 8080, preset: str = "single-obstacle",
          open_browser: bool = False, autosave: bool = True) -> int:
    """Run the lab until interrupted; returns the exit code (0). With autosave
    (the default) the scenario and the last trained weights are kept in the
    per-user data directory (``$PDHP_LAB_DATA``, see ``pdhp_lab.autosave``) and
    offered for restoring at the next start."""
    from ..scenario_io import preset_names, resolve_scenario
    from .lab import Lab

    scenario = resolve_scenario(preset)        # ScenarioError: the CLI prints it
    is_preset = preset in preset_names()
    if port and _port_busy(host, port):
        from ..cli import CliError

        raise CliError(f"port {port} on {host} is already in use; choose another with --port "
                       "(or --port 0 for any free port)")
    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    lab = None
    try:
        lab = Lab(host=host, port=port, preset=preset, autosave=autosave) if is_preset else \
            Lab(host=host, port=port, scenario=scenario, autosave=autosave)
        print(f"pdhp-lab lab running at {lab.url}  (scenario: {scenario.name}; Ctrl-C to stop)", flush=True)
        if open_browser:
            import webbrowser

            webbrowser.open(lab.url)
        while not stop.wait(0.25):
            pass
        print("pdhp-lab: stopping ...", file=sys.stderr, flush=True)
    finally:
        if lab is not None:
            lab.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    return 0
