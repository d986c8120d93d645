"""The lab: one viser server wired to a session, its view thread and its panel.

    Session    (session.py, with run.py, edits.py, live.py, storage.py)  the scenario, the
               state machine, the runs, the what-if and the files; no viser
    Renderer   (renderer.py)  the view thread, the only code that draws
    LabGui     (gui.py, with panel/)  the control panel, one module per tab
    Lab        (here)  the facade: builds the server with its security guard, the panel and
               the threads, and routes clicks and drags in the scene to the session

``Lab`` is the Python API of the lab (tests, benchmarks, ``pdhp-lab serve``); its public
methods are thread-safe. Names the tests and older code import from here (``LabBusy``,
``MODES``, ``PACES``, ...) are re-exported.
"""
from __future__ import annotations

import math
import threading
from typing import Optional

import viser

from ..config import Scenario
from ..errors import LabBusy
from ..methods import METHOD_LABELS
from ..scenario_io import ScenarioError
from . import security
from .renderer import RendererMixin
from .session import Session
from .state import (BUSY, DEFAULT_PACE, MODES, PACES, Evaluation, Kept, Mode, Part, RestoreOffer, State,
                    ground_hit)

__all__ = ["Lab", "LabBusy", "State", "PACES", "DEFAULT_PACE", "MODES", "METHOD_LABELS", "Kept", "Evaluation",
           "RestoreOffer", "BUSY"]


class Lab(RendererMixin, Session):
    """The lab's server, scenario, run and view. Thread-safe public methods."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, preset: str = "single-obstacle",
                 *, scenario: Scenario | None = None, pace: str = DEFAULT_PACE, keep: int = 10,
                 verbose: bool = False, autosave: bool = False, token: str | None = None,
                 allow_origins: tuple = (), allow_hosts: tuple = (), retrain_on_change: bool = False):
        """``token``: required on every request when set (``security``); ``allow_origins``,
        ``allow_hosts``: origins and Host names accepted besides the lab's own (a tunnel, a proxy);
        ``retrain_on_change``: train afresh after every edit (``live``; ``pdhp-lab serve`` turns it
        on, the Python API leaves it off so that a script's edits do what they say)."""
        Session.__init__(self, preset, scenario=scenario, pace=pace, keep=keep, autosave=autosave)
        self.retrain_on_change = bool(retrain_on_change)
        self._init_renderer()
        security.install()            # before the server is built: Origin, Host and token checks
        self.server = viser.ViserServer(host=host, port=port, label="pdhp-lab", verbose=verbose)
        self.token = token
        self._policy = security.make_policy(host, self.server.get_port(), allow_origins, allow_hosts, token)
        security.register(self._policy)
        try:
            security.self_test(self.server.get_port(), host)
        except security.GuardError:
            security.unregister(self._policy.port)
            self.server.stop()
            self.close_session()
            raise
        self._configure_rendering(self.server)
        from .gui import LabGui   # the panel binds widgets to the session's public methods

        self.gui = LabGui(self)
        self.server.on_client_connect(self._on_connect)
        self.server.scene.on_click()(self._on_scene_click)
        self.mark(Part.SCENARIO, Part.FRAME, Part.TRAJ, Part.BUNDLE, Part.REPLAY, Part.GUI, Part.COMPARE)
        self._view = threading.Thread(target=self._view_loop, name="pdhp-lab-view", daemon=True)
        self._view.start()
        self.flush()

    # ------------------------------------------------------------------ server
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.port}"

    @property
    def token_url(self) -> str:
        """The URL to open: with ``?token=`` when the lab has a token (it then keeps it in a cookie)."""
        return self.url + (f"/?token={self.token}" if self.token else "")

    # ------------------------------------------------------------- clicks and drags
    def _obstacle_at(self, x: float, y: float) -> Optional[int]:
        for i, o in enumerate(self._scenario.obstacles):
            if math.hypot(x - o.x, y - o.y) <= o.radius:
                return i
        return None

    def _on_scene_click(self, ev) -> None:
        hit = ground_hit(ev.ray_origin, ev.ray_direction)
        if hit is None:
            return
        x, y = hit
        try:
            mode = self._mode
            under = self._obstacle_at(x, y)
            if mode == Mode.ADD:
                if under is not None:
                    self.select_obstacle(under)
                else:
                    self.add_obstacle(x, y)
            elif mode == Mode.DRAW:
                self.draw_add(x, y)
            elif under is not None:
                self.select_obstacle(under)
        except (LabBusy, ScenarioError, ValueError) as exc:
            self.gui.refuse(ev.client, str(exc))

    def _on_obstacle_click(self, i: int, ev) -> None:
        if self._mode != Mode.DRAW:
            self.select_obstacle(i)

    def _on_obstacle_drag(self, i: int, ev) -> None:
        """While dragging: the what-if at the dragged position (the edit is not applied);
        on release: the move."""
        x, y = float(ev.target.position[0]), float(ev.target.position[1])
        if ev.phase != "end":
            self.preview_obstacle(i, x, y)
            return
        try:
            self.move_obstacle(i, x, y)
        except (LabBusy, ScenarioError) as exc:
            self.mark(Part.OBSTACLES)      # put it back where the scenario has it
            self.gui.refuse(ev.client, str(exc))

    # ------------------------------------------------------------- shutdown
    def close(self) -> None:
        """Stop the run, the threads and the server (frees the port)."""
        if self._closed.is_set():
            return
        try:
            self.close_session()
        finally:
            self._closed.set()
            self._wake.set()
            with self._render_cv:
                self._render_cv.notify_all()
            if self._view.is_alive() and self._view is not threading.current_thread():
                self._view.join(5.0)
            self.server.stop()
            security.unregister(self._policy.port)

    def __enter__(self) -> "Lab":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
