"""The lab: one viser server, the scenario being edited, and a training run.

Threads and who may touch what:

* GUI / scene callbacks (viser's thread pool, concurrent) call the public
  methods below. Those take ``_lock`` briefly, check the state machine,
  replace the (immutable) scenario or post a command to the trainer, and
  mark parts of the view dirty. They never draw.
* The trainer thread (``Trainer.run``) alone owns the learning state. Its
  event callback copies what the view needs under ``_lock`` and sleeps to
  the chosen pace (in small slices, so Stop stays responsive).
* The view thread alone draws: it wakes when something is dirty, at most
  every ``MIN_FRAME_S``, takes a snapshot under ``_lock`` and sends the
  updates grouped in ``server.atomic()``: first the status line (its own
  batch, so that it reaches the page quickly), then the scene and the rest of
  the GUI. While training, trajectories and plots are sent at most every
  ``SCENE_MIN_S`` (``SCENE_MIN_FAST_S`` at "as fast as possible"): with
  software WebGL every 3D update costs the browser a burst of rendering.

State machine (``Lab.state``)::

    idle --train--> training <--pause/resume--> paused
    training|paused --stop--> stopped      training --(end)--> done
    any --error--> error                    any --reset--> idle
    idle|done|stopped|error --train--> training   (a fresh run)

Scenario edits are refused (``LabBusy``) while training or paused and mark
the results of an earlier run as stale. Learner parameters may change at any
time: they apply to the next run.

Methods: P-DHP and CS-based RL learn (``trainer.Trainer``); for MPC-lc and
MPC-dc, Train runs one closed-loop evaluation (``baselines.MpcRun``) in the
same kind of background thread, with the same state machine. The last result
of each method is kept (``kept``) and can be overlaid in the scene; it turns
stale (drawn dashed and pale) when the scenario differs from the one it ran on.

Autosave (``Lab(autosave=True)``, as ``pdhp-lab serve`` runs it): the
scenario after every change and the weights after every finished training go
to ``pdhp_lab.autosave``'s data directory, written by one autosave thread; an
autosave found at start is offered for restoring, never restored silently.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import math
import threading
import time
import traceback
from dataclasses import dataclass, replace
from typing import Literal, Optional

import numpy as np
import viser

from ..config import Obstacle, Params, Scenario
from ..evaluate import rollout_metrics, simulate
from ..paths import ArcPath, LinePath, SinePath, SplinePath
from ..scenario_io import (ScenarioError, dumps_scenario, loads_scenario, parse_scenario,
                           preset_names, resolve_scenario, scenario_to_dict)
from .. import learn
from ..learn import DoneEvent, ErrorEvent, IterationEvent, Trainer
from . import files
from . import security
from . import scene as draw
from .baselines import MPC_METHODS, MpcDoneEvent, MpcRun, StepEvent
from .plots import RunHistory

__all__ = ["Lab", "LabBusy", "State", "PACES", "MODES", "METHOD_LABELS", "Kept"]

State = Literal["idle", "training", "paused", "done", "stopped", "error"]
BUSY: tuple[str, ...] = ("training", "paused")
MIN_FRAME_S = 0.05            # the view thread draws at most 20 times a second (status, progress)
MIN_FRAME_FAST_S = 0.25       # 4 times a second at "as fast as possible": each page update costs a
                              # browser without a GPU ~0.2 s of CPU (docs/lab-performance.md)
SCENE_MIN_S = 0.2             # trajectories and plots at most 5 times a second while training,
SCENE_MIN_FAST_S = 2.0        # and every 2 s at "as fast as possible": each 3D update makes the
                              # browser render continuously for 0.25 s, which costs ~0.35 s of CPU
                              # with software WebGL (measured: an empty scene poked at 2 Hz keeps
                              # Chromium at 0.7 CPU) -- CPU the trainer then lacks
THROTTLED = frozenset(("traj", "plots"))
GUI_FIRST_S = 0.03            # the status batch gets this head start over the trajectories
MAX_TRAJ_POINTS = 300         # each kept pass is drawn with at most this many points
PACES = {                     # iterations per second (None: as fast as possible)
    "1 iteration/s": 1.0,
    "2 iterations/s": 2.0,
    "4 iterations/s": 4.0,
    "10 iterations/s": 10.0,
    "as fast as possible": None,
}
DEFAULT_PACE = "4 iterations/s"
MODES = ("Orbit / select", "Add obstacle", "Draw path")
METHOD_LABELS = {"pdhp": "P-DHP", "cs-rl": "CS-based RL", "mpc-lc": "MPC-lc", "mpc-dc": "MPC-dc"}
AUTOSAVE_DEBOUNCE_S = 0.2         # the autosave thread coalesces changes this close together


class LabBusy(RuntimeError):
    """An edit or command refused in the current state (the message says why)."""


@dataclass(frozen=True)
class Evaluation:
    """A result shown in the lab: a training run or an uploaded policy."""

    kind: Literal["training", "upload", "mpc"]
    status: str
    method: str
    seeds: tuple
    metrics: list          # per seed dicts (evaluate.rollout_metrics + learner extras)
    weights: list          # per seed weights documents (files.weights_document)
    rollout: object        # evaluate.Rollout or None
    source: str = ""       # file name for uploads


@dataclass(frozen=True)
class Kept:
    """The last result of one method, kept for comparison in the scene."""

    method: str
    q: np.ndarray          # (n, 2) positions of the shown run [m] (downsampled)
    metrics: dict          # its evaluate.rollout_metrics (+ solver statistics for an MPC)
    scenario: Scenario     # what it ran on: stale once the lab's scenario differs
    source: str            # "run" or the uploaded file's name


@dataclass(frozen=True)
class RestoreOffer:
    """An autosave found at start, waiting for the user's choice."""

    scenario: Optional[Scenario]
    weights: Optional[dict]        # load_weights' dict
    saved_at: str                  # local time of the newest autosaved file


def _ground_hit(origin, direction) -> Optional[tuple[float, float]]:
    """Intersection of a click ray with the ground plane z = 0."""
    o = np.asarray(origin, float)
    d = np.asarray(direction, float)
    if d[2] >= -1e-9:
        return None
    t = -o[2] / d[2]
    if t <= 0:
        return None
    p = o + t * d
    return float(p[0]), float(p[1])


def _validated(sc: Scenario) -> Scenario:
    """Run the same checks as a YAML file gets (raises ScenarioError)."""
    return parse_scenario(scenario_to_dict(sc), "scenario")


class Lab:
    """The lab's server, scenario, run and view. Thread-safe public methods."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, preset: str = "single-obstacle",
                 *, scenario: Scenario | None = None, pace: str = DEFAULT_PACE, keep: int = 10,
                 verbose: bool = False, autosave: bool = False, token: str | None = None,
                 allow_origins: tuple = (), allow_hosts: tuple = ()):
        """``token``: required on every request when set (``security``); ``allow_origins``,
        ``allow_hosts``: origins and Host names accepted besides the lab's own (a tunnel, a proxy)."""
        self._lock = threading.RLock()
        self._scenario: Scenario = scenario if scenario is not None else resolve_scenario(preset)
        self._preset = preset if scenario is None else ""
        self._state: State = "idle"
        self._stale = False
        self._message = ""
        self._message_level = "info"
        self._mode = MODES[0]
        self._selected: Optional[int] = None
        self._draft: list[tuple[float, float]] = []
        self._new_radius = 1.0
        self.method = "pdhp"
        self.n_seeds = 1
        self.seed: Optional[int] = None     # None: the scenario's params.seed
        self._pace = pace if pace in PACES else DEFAULT_PACE
        self.keep = int(keep)
        # run
        self._run_id = 0
        self._run_method = self.method
        self._trainer = None          # Trainer or MpcRun of the current run (pause/resume/stop)
        self._thread: Optional[threading.Thread] = None
        self._stop_flag = threading.Event()
        self._run_scenario: Optional[Scenario] = None
        self._traj: list[tuple[int, np.ndarray]] = []
        self._simple_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}   # pass -> (q, simplified q)
        self._nominal: Optional[np.ndarray] = None
        self._hist = RunHistory()
        self._progress = (1, 0, self._scenario.params.max_iter_phase1, 0.0)
        self._n_iter_done = 0
        self._diverged_note = ""
        self._run_seeds: tuple[int, ...] = ()     # the seeds of the current / last training run
        self._result: Optional[Evaluation] = None
        self._replay_p: Optional[np.ndarray] = None
        self._replay_dt = self._scenario.dh
        self._replay_t = 0.0
        self._playing = False
        self._mpc_steps = (0, self._scenario.steps, 0.0)     # (k, K, elapsed_s) of an MPC run
        self._mpc_q: Optional[np.ndarray] = None             # its positions so far (n, 2)
        # comparison: the last result of each method, and which are overlaid
        self._kept: dict[str, Kept] = {}
        self._overlay: set[str] = set(METHOD_LABELS)
        # autosave
        self._autosave = bool(autosave)
        self._restore: Optional[RestoreOffer] = None
        self._save_pending: dict[str, object] = {}
        self._save_wake = threading.Event()
        self._save_cv = threading.Condition()
        self._save_seq = [0, 0]       # (requested, written)
        self._autosave_error = ""
        if self._autosave:
            self._find_autosave()
        # instrumentation for tests and benchmarks
        self.event_times: dict[tuple[int, int], float] = {}   # (phase, iteration) -> time.time() at the event
        self.render_count = 0
        self.render_times: list[tuple[tuple[int, int], float]] = []   # ((phase, iteration) shown, time.time())
        # view bookkeeping
        self._dirty: set[str] = set()
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._render_cv = threading.Condition()
        self._requested = 0
        self._rendered = 0
        self._obstacle_handles: list = []
        self._drawn: dict[str, tuple] = {}                 # part -> what its nodes show (_already_drawn)
        self._replay_node = None      # (key, frame handle) of the drawn replay robot
        self._framed: dict[int, float] = {}   # client id -> aspect ratio it was framed for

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
            raise
        self._configure_rendering(self.server)
        from .gui import LabGui   # the GUI module binds widgets to the methods below

        self.gui = LabGui(self)
        self.server.on_client_connect(self._on_connect)
        self.server.scene.on_click()(self._on_scene_click)
        self._mark("scenario", "frame", "traj", "bundle", "replay", "gui", "compare")
        self._view = threading.Thread(target=self._view_loop, name="pdhp-lab-view", daemon=True)
        self._view.start()
        self._saver = None
        if self._autosave:
            self._saver = threading.Thread(target=self._autosave_loop, name="pdhp-lab-autosave", daemon=True)
            self._saver.start()
        self.flush()

    # ------------------------------------------------------------------ props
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

    @property
    def state(self) -> State:
        # under the lock: the trainer's event handler changes the state and what goes with it
        # (result, replay, the autosave of the weights) in one locked block
        with self._lock:
            return self._state

    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def stale(self) -> bool:
        return self._stale

    @property
    def result(self) -> Optional[Evaluation]:
        return self._result

    @property
    def message(self) -> str:
        return self._message

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def selected(self) -> Optional[int]:
        return self._selected

    @property
    def draft(self) -> list[tuple[float, float]]:
        return list(self._draft)

    @property
    def pace(self) -> str:
        return self._pace

    @property
    def progress(self):
        """(phase, iteration, max_iterations, elapsed_s) of the last event."""
        return self._progress

    @property
    def iterations_done(self) -> int:
        return self._n_iter_done

    @property
    def history(self) -> RunHistory:
        return self._hist

    @property
    def kept(self) -> dict[str, Kept]:
        """method -> its last result (for comparison)."""
        with self._lock:
            return dict(self._kept)

    @property
    def overlay(self) -> set[str]:
        return set(self._overlay)

    @property
    def restore_offer(self) -> Optional[RestoreOffer]:
        return self._restore

    def is_stale(self, method: str) -> bool:
        """Did the kept result of ``method`` run on another scenario than the current one?"""
        with self._lock:
            k = self._kept.get(method)
            return k is not None and k.scenario != self._scenario

    def _shows_mpc(self) -> bool:
        """The status line speaks of MPC steps (a run of an MPC, or one selected)."""
        if self._state == "idle" and self._result is None:
            return self.method in MPC_METHODS
        return self._run_method in MPC_METHODS and (self._result is None or self._result.kind == "mpc")

    def status_text(self) -> str:
        """One line that always names the phase and the iteration (for an MPC: the step)."""
        with self._lock:
            ph, it, mx, el = self._progress
            st = self._state
            mpc = self._shows_mpc()
            head = {"idle": "Ready", "training": "Running" if mpc else "Training", "paused": "Paused",
                    "done": "Done", "stopped": "Stopped", "error": "Error"}[st]
            if self._result is not None and self._result.kind == "upload" and st not in BUSY:
                head = "Uploaded policy evaluated"
            if mpc:
                k, K, el = self._mpc_steps
                if st == "idle":
                    k, K = 0, self._scenario.steps
                m = self.method if st == "idle" else self._run_method
                s = f"{head} · {METHOD_LABELS[m]} · step {k}/{K}"
            elif st == "training" and it == 0 and self._run_method not in MPC_METHODS and learn.warming():
                s = f"{head} · compiling the learner (first start only)…"
            else:
                s = f"{head} · Phase {ph} · iteration {it}/{mx}"
            if st != "idle" and el:
                s += f" · {el:.1f} s"
            if self._result is not None and st in ("done", "stopped"):
                ms = self._result.metrics
                ok = sum(bool(m.get("success")) for m in ms)
                s += f" · success {ok}/{len(ms)}"
            if self._stale:
                s += " · stale (scenario changed)"
            return s

    # ------------------------------------------------------------ view plumbing
    def _mark(self, *parts: str) -> None:
        with self._lock:
            self._dirty.update(parts)
        self._wake.set()

    def flush(self, timeout: float = 5.0) -> bool:
        """Block until everything marked dirty so far has been drawn."""
        if threading.current_thread() is self._view:
            return True
        with self._render_cv:
            self._requested += 1
            target = self._requested
        self._wake.set()
        with self._render_cv:
            return self._render_cv.wait_for(lambda: self._rendered >= target or self._closed.is_set(),
                                            timeout)

    def _set_message(self, text: str, level: str = "info") -> None:
        with self._lock:
            self._message = text
            self._message_level = level
        self._mark("gui")

    def _view_loop(self) -> None:
        last = 0.0
        last_scene = 0.0
        timeout = 0.5
        while not self._closed.is_set():
            self._wake.wait(timeout=MIN_FRAME_S if self._playing else timeout)
            if self._closed.is_set():
                break
            frame = MIN_FRAME_S if PACES.get(self._pace) is not None else MIN_FRAME_FAST_S
            wait = last + frame - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            self._wake.clear()
            with self._render_cv:
                target = self._requested
                flushing = self._requested > self._rendered
            now = time.perf_counter()
            timeout = 0.5
            with self._lock:
                if self._playing and self._replay_p is not None:
                    T = (len(self._replay_p) - 1) * self._replay_dt
                    self._replay_t = min(T, self._replay_t + (now - last if last else 0.0))
                    if self._replay_t >= T:
                        self._playing = False
                    self._dirty.update(("replay", "replay_gui"))
                dirty, self._dirty = self._dirty, set()
                # while training, trajectories and plots wait for their slot
                gap = SCENE_MIN_FAST_S if PACES.get(self._pace) is None else SCENE_MIN_S
                if (dirty & THROTTLED and self._state in BUSY and not flushing
                        and now - last_scene < gap):
                    self._dirty |= dirty & THROTTLED
                    dirty -= THROTTLED
                    timeout = max(0.0, last_scene + gap - now)
            if dirty & THROTTLED:
                last_scene = now
            last = now
            if dirty:
                try:
                    with self._lock:
                        shown = self._progress[:2]
                    # the status line first, in its own batch: the browser applies a
                    # batch in order, and rebuilding trajectory geometry (software
                    # WebGL) would otherwise delay the status line
                    with self.server.atomic():
                        self.gui.refresh(dirty, part="status")
                    self.server.flush()
                    if dirty & THROTTLED:
                        time.sleep(GUI_FIRST_S)
                    with self.server.atomic():
                        self._render(dirty)
                    self.render_count += 1
                    self.render_times.append((shown, time.time()))
                    del self.render_times[:-1000]
                except Exception as exc:  # never let the view thread die
                    if self._closed.is_set():
                        break
                    traceback.print_exc()
                    with self._lock:
                        self._message = f"display error: {type(exc).__name__}: {exc}"
                        self._message_level = "error"
                        self._dirty.add("gui")
            with self._render_cv:
                self._rendered = max(self._rendered, target)
                self._render_cv.notify_all()

    def _render(self, dirty: set[str]) -> None:
        scene = self.server.scene
        with self._lock:
            sc = self._scenario
            busy = self._state in BUSY
            selected = self._selected
            traj = list(self._traj[-self.keep:])
            total = max(2, self._total_iterations())
            nominal = self._nominal
            stale = self._stale
            res = self._result
            replay_p, replay_t, dt = self._replay_p, self._replay_t, self._replay_dt
            draft = list(self._draft)
            mode = self._mode
            mpc_q, run_method = self._mpc_q, self._run_method
            compare = [(k, k.scenario != sc) for m, k in self._kept.items() if m in self._overlay]
        # every edit marks the scenario dirty; a parameter change leaves these drawings as they are
        if "scenario" in dirty and not self._already_drawn(
                "scenario", (sc.path, sc.robot, sc.obstacles, sc.params.r_d, sc.params.detect_half_angle_deg)):
            draw.draw_static(scene, sc)
            draw.draw_path(scene, sc)
            draw.draw_robot(scene, sc)
        if "scenario" in dirty:
            dirty.add("obstacles")
        # (Train, Stop and Reset mark the obstacles dirty; locking only changes a selected one)
        if "obstacles" in dirty and not self._already_drawn(
                "obstacles", (sc.obstacles, sc.robot.radius, sc.params.r_d, selected, busy and selected is not None)):
            self._obstacle_handles = draw.draw_obstacles(
                scene, sc, selected, locked=busy, on_click=self._on_obstacle_click,
                on_drag=self._on_obstacle_drag)
        if "frame" in dirty:
            self._set_initial_camera(self.server, sc)
            for client in self.server.get_clients().values():
                self._frame_client(client, sc)
        if "traj" in dirty:
            key = (total, self.keep, stale, run_method, nominal, mpc_q, *(x for p in traj for x in p))
            if not self._already_drawn("traj", key):
                draw.draw_trajectories(scene, self._simplified(traj), total, self.keep, stale)
                draw.draw_nominal(scene, None if stale else nominal)
                draw.draw_mpc_run(scene, mpc_q, run_method, stale)
        if "compare" in dirty:
            draw.draw_compare(scene, compare)
        if "bundle" in dirty and not self._already_drawn("bundle", (res, stale)):
            if res is not None and res.rollout is not None and len(res.metrics) > 1:
                succ = [bool(m.get("success")) for m in res.metrics]
                qs = np.asarray(res.rollout.p)[..., :2]
                if stale:
                    succ = None
                draw.draw_bundle(scene, qs, succ)
            else:
                draw.draw_bundle(scene, None, None)
        if "replay" in dirty or "scenario" in dirty:
            if replay_p is None:
                if not self._already_drawn("replay", (None,)):
                    draw.draw_replay_robot(scene, sc, None)
                self._replay_node = None
            else:
                self._drawn.pop("replay", None)
                k = int(min(len(replay_p) - 1, max(0, round(replay_t / dt))))
                key = (id(replay_p), sc.robot.radius, sc.params.r_d, sc.params.detect_half_angle_deg)
                node = self._replay_node
                if node is not None and node[0] == key:
                    draw.set_pose(node[1], replay_p[k])       # playing: move it, do not redraw it
                else:
                    self._replay_node = (key, draw.draw_replay_robot(scene, sc, replay_p[k]))
                trace = replay_p[: k + 1, :2]
                if len(trace) >= 2:
                    scene.add_line_segments("/replay/trace", draw.polyline_segments(
                        draw.downsample(trace, 400), draw.Z_LINE + 0.12), draw.COLORS["replay"],
                        thickness=3.0, thickness_units="screen")
                else:
                    scene.remove_by_name("/replay/trace")
        if ("draft" in dirty or "scenario" in dirty) and not self._already_drawn(
                "draft", (mode == MODES[2], *draft)):
            preview = None
            if mode == MODES[2] and len(draft) >= 2:
                try:
                    preview = SplinePath(tuple(draft)).polyline(200)
                except Exception:
                    preview = np.asarray(draft)
            draw.draw_draft(scene, draft if mode == MODES[2] else [], preview)
        self.gui.refresh(dirty, part="rest")

    def _already_drawn(self, part: str, key: tuple) -> bool:
        """(view thread) True if ``part`` already shows ``key``; else remember ``key`` as drawn.

        Keys hold the drawn objects themselves (arrays, results), compared by identity
        (they are replaced, never mutated), other values by ==. An unchanged part is not
        re-sent: every 3D update makes the browser render for a while, CPU the trainer
        then lacks."""
        old = self._drawn.get(part)
        same = old is not None and len(old) == len(key) and all(
            a is b or (not isinstance(a, (np.ndarray, Evaluation)) and not isinstance(b, (np.ndarray, Evaluation))
                       and a == b)
            for a, b in zip(old, key))
        if not same:
            self._drawn[part] = key
        return same

    def _simplified(self, traj: list) -> list:
        """The passes (index, q) with q simplified for drawing (``scene.simplify``), each
        pass once: at "as fast as possible" most passes are never drawn, so the
        simplification is done here, lazily, not in the trainer's event callback."""
        cache = self._simple_cache
        out = []
        for i, q in traj:
            hit = cache.get(i)
            if hit is None or hit[0] is not q:          # (a new run reuses the indices)
                hit = (q, draw.simplify(q))
                cache[i] = hit
            out.append((i, hit[1]))
        if len(cache) > 2 * max(self.keep, 50):
            live = {i for i, _ in traj}
            for i in [k for k in list(cache) if k not in live]:
                cache.pop(i, None)
        return out

    @staticmethod
    def _configure_rendering(server) -> None:
        """+z up; plain lights without the HDRI environment map and shadows: with
        software WebGL (no GPU) the environment map made every frame cost
        ~0.5 s of CPU, which the browser then took from the trainer."""
        server.scene.set_up_direction("+z")
        server.scene.configure_environment_map(None)
        server.scene.configure_default_lights(enabled=False, cast_shadow=False)
        server.scene.add_light_ambient("/lights/ambient", intensity=1.6)
        server.scene.add_light_directional("/lights/sun", intensity=2.2, position=(-15.0, -30.0, 60.0))

    @staticmethod
    def _set_initial_camera(server, sc: Scenario) -> None:
        """Camera of clients that connect later (and of "Reset view")."""
        pos, look = draw.camera_pose(sc, fov_deg=draw.CAMERA_FOV_DEG)
        cam = server.initial_camera
        cam.fov = math.radians(draw.CAMERA_FOV_DEG)
        cam.look_at = tuple(look)
        cam.position = tuple(pos)
        cam.look_at = tuple(look)

    def _frame_client(self, client, sc: Scenario) -> None:
        """Frame the scenario in a connected client's view."""
        try:
            w, h = client.camera.image_width, client.camera.image_height
            aspect = w / h if w and h else 16 / 9
        except Exception:       # the client has not reported its camera yet
            return
        pos, look = draw.camera_pose(sc, aspect=aspect, fov_deg=draw.CAMERA_FOV_DEG)
        try:
            client.camera.fov = math.radians(draw.CAMERA_FOV_DEG)
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = tuple(pos)   # (moves look_at along)
            client.camera.look_at = tuple(look)
        except Exception:
            pass

    def _on_connect(self, client) -> None:
        # the initial camera frames the scenario; once the client reports its
        # viewport, frame it again for its aspect ratio
        t_connect = time.monotonic()

        def once(cam):
            # frame on the first report, and again while the page settles
            # (docking the panel changes the canvas size) during the first seconds
            try:
                aspect = cam.image_width / max(1, cam.image_height)
            except Exception:
                return
            last = self._framed.get(client.client_id)
            if last is None or (abs(aspect - last) > 0.05 and time.monotonic() - t_connect < 5.0):
                self._framed[client.client_id] = aspect
                self._frame_client(client, self._scenario)
        try:
            client.camera.on_update(once)
        except Exception:
            pass

    def _total_iterations(self) -> int:
        sc = self._run_scenario or self._scenario
        p = sc.params
        method = self._run_method if self._state != "idle" else self.method
        return p.max_iter_phase1 + (p.max_iter_phase2 if (sc.obstacles and method == "pdhp") else 0)

    def _progress_pct(self) -> float:
        if self._state == "done":
            return 100.0
        if self._shows_mpc():
            k, K, _ = self._mpc_steps
            return 0.0 if self._state == "idle" else min(100.0, 100.0 * k / max(1, K))
        return min(100.0, 100.0 * self._n_iter_done / max(1, self._total_iterations()))

    # ------------------------------------------------------------ snapshot API
    def snapshot(self) -> dict:
        """Copy of the view data (for the GUI and tests)."""
        with self._lock:
            return {
                "state": self._state, "status": self.status_text(), "message": self._message,
                "message_level": self._message_level, "stale": self._stale,
                "busy": self._state in BUSY, "progress": self._progress,
                "n_iter": self._n_iter_done, "total": self._total_iterations(),
                "result": self._result, "history": self._hist, "playing": self._playing,
                "replay_t": self._replay_t,
                "replay_T": 0.0 if self._replay_p is None else (len(self._replay_p) - 1) * self._replay_dt,
                "scenario": self._scenario, "selected": self._selected, "mode": self._mode,
                "draft": list(self._draft), "diverged": self._diverged_note,
                "pct": self._progress_pct(), "kept": dict(self._kept), "overlay": set(self._overlay),
                "restore": self._restore, "method": self.method, "run_method": self._run_method,
                "run_seeds": self._run_seeds,
            }

    # --------------------------------------------------------------- editing
    def _edit(self, fn, what: str = "edit") -> Scenario:
        """Apply fn(scenario) -> scenario if allowed; validates; marks results stale."""
        with self._lock:
            if self._state in BUSY:
                raise LabBusy(f"{what} refused: training is running — press Stop (or wait for it to end) to edit the scenario")
            new = _validated(fn(self._scenario))
            self._scenario = new
            if self._result is not None or self._traj:
                self._stale = True
                self._playing = False
            if self._selected is not None and self._selected >= len(new.obstacles):
                self._selected = None
            self._message = ""
        self._mark("scenario", "traj", "bundle", "gui", "compare")
        self._autosave_scenario(new)
        return new

    def load_scenario(self, sc: Scenario, frame: bool = True) -> None:
        """Replace the scenario; kept results of other scenarios are dropped."""
        new = self._edit(lambda _: sc, "loading a scenario")
        with self._lock:
            self._selected = None
            self._draft = []
            self._kept = {m: k for m, k in self._kept.items() if k.scenario == new}
        if frame:
            self._mark("frame", "draft")

    def load_preset(self, name: str) -> None:
        if name not in preset_names():
            raise ScenarioError(f"unknown preset {name!r} (presets: {', '.join(preset_names())})")
        sc = resolve_scenario(name)
        self.load_scenario(sc)
        with self._lock:
            self._preset = name

    @property
    def preset(self) -> str:
        return self._preset

    def add_obstacle(self, x: float, y: float, radius: float | None = None) -> int:
        r = float(self._new_radius if radius is None else radius)
        sc = self._edit(lambda s: replace(s, obstacles=s.obstacles + (Obstacle(float(x), float(y), r),)),
                        "adding an obstacle")
        i = len(sc.obstacles) - 1
        self.select_obstacle(i)
        return i

    def _replace_obstacle(self, i: int, what: str, **kw) -> None:
        def fn(s):
            if not 0 <= i < len(s.obstacles):
                raise ScenarioError(f"no obstacle {i + 1} (there are {len(s.obstacles)})")
            obs = list(s.obstacles)
            obs[i] = replace(obs[i], **kw)
            return replace(s, obstacles=tuple(obs))
        self._edit(fn, what)

    def move_obstacle(self, i: int, x: float, y: float) -> None:
        self._replace_obstacle(i, "moving an obstacle", x=float(x), y=float(y))

    def set_obstacle_radius(self, i: int, radius: float) -> None:
        self._replace_obstacle(i, "changing an obstacle's radius", radius=float(radius))

    def delete_obstacle(self, i: int | None = None) -> None:
        i = self._selected if i is None else i
        if i is None:
            raise ScenarioError("no obstacle selected: click one in the scene first")

        def fn(s):
            if not 0 <= i < len(s.obstacles):
                raise ScenarioError(f"no obstacle {i + 1} (there are {len(s.obstacles)})")
            return replace(s, obstacles=s.obstacles[:i] + s.obstacles[i + 1:])
        self._edit(fn, "deleting an obstacle")
        with self._lock:
            self._selected = None
        self._mark("obstacles", "gui")

    def delete_all_obstacles(self) -> None:
        self._edit(lambda s: replace(s, obstacles=()), "deleting the obstacles")
        with self._lock:
            self._selected = None
        self._mark("obstacles", "gui")

    def select_obstacle(self, i: Optional[int]) -> None:
        with self._lock:
            if i is not None and not 0 <= i < len(self._scenario.obstacles):
                i = None
            self._selected = i
        self._mark("obstacles", "gui")

    def set_new_obstacle_radius(self, r: float) -> None:
        self._new_radius = float(r)

    def set_robot(self, **kw) -> None:
        """Change the robot (x, y, theta [rad], radius [m], v, omega)."""
        self._edit(lambda s: replace(s, robot=replace(s.robot, **{k: float(v) for k, v in kw.items()})),
                   "changing the robot")

    def robot_to_path_start(self) -> None:
        """Place the robot 1 m to the right of the path's start, along its heading
        (as in the presets)."""
        def fn(s):
            p, h, _ = s.path.sample(np.array([0.0]))
            th = float(h[0])
            x, y = p[0]
            return replace(s, robot=replace(s.robot, x=float(x + math.sin(th)), y=float(y - math.cos(th)),
                                            theta=th, v=0.0, omega=0.0))
        self._edit(fn, "moving the robot")

    def set_v_r(self, v_r: float) -> None:
        self._edit(lambda s: replace(s, v_r=float(v_r)), "changing v_r")

    def set_path(self, path, move_robot: bool = True) -> None:
        self._edit(lambda s: replace(s, path=path), "changing the path")
        if move_robot:
            self.robot_to_path_start()
        self._mark("frame")

    def set_path_type(self, kind: str) -> None:
        """Switch the path type, keeping its start and heading."""
        cur = self._scenario.path
        start = tuple(getattr(cur, "start", None) or cur.polyline(2)[0])
        heading = float(getattr(cur, "heading_deg", 0.0))
        if kind == "line":
            path = LinePath(start=start, heading_deg=heading, length_m=50.0)
        elif kind == "arc":
            path = ArcPath(start=start, heading_deg=heading, radius=15.0, angle_deg=180.0)
        elif kind == "sine":
            path = SinePath(start=start, heading_deg=heading, length_m=60.0, amplitude=3.0, wavelength=40.0)
        elif kind == "spline":
            path = cur if isinstance(cur, SplinePath) else SplinePath(
                tuple(tuple(map(float, p)) for p in cur.polyline(5)))
        else:
            raise ScenarioError(f"unknown path type {kind!r} (line, arc, sine, spline)")
        if path == cur:
            return
        self.set_path(path)

    def set_path_params(self, **kw) -> None:
        """Change parameters of the current path (fields of its dataclass)."""
        cur = self._scenario.path
        names = {f.name for f in dataclasses.fields(cur)}
        bad = sorted(set(kw) - names)
        if bad:
            raise ScenarioError(f"a {cur.type} path has no parameter {bad[0]!r} (has: {', '.join(sorted(names))})")
        if "start" in kw:
            kw["start"] = tuple(float(v) for v in kw["start"])
        self.set_path(replace(cur, **kw), move_robot="start" in kw or "heading_deg" in kw)

    # draw-path mode ------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}")
        with self._lock:
            self._mode = mode
            if mode != MODES[2]:
                self._draft = []
        self._mark("draft", "gui")

    def draw_add(self, x: float, y: float) -> None:
        with self._lock:
            if self._state in BUSY:
                raise LabBusy("drawing a path refused: training is running — press Stop first")
            if self._draft and math.hypot(x - self._draft[-1][0], y - self._draft[-1][1]) < 0.2:
                return
            self._draft.append((float(x), float(y)))
        self._mark("draft", "gui")

    def draw_undo(self) -> None:
        with self._lock:
            if self._draft:
                self._draft.pop()
        self._mark("draft", "gui")

    def draw_clear(self) -> None:
        with self._lock:
            self._draft = []
        self._mark("draft", "gui")

    def draw_finish(self) -> None:
        with self._lock:
            wp = tuple(self._draft)
        if len(wp) < 2:
            raise ScenarioError("a drawn path needs at least 2 waypoints: click the ground to add them")
        self.set_path(SplinePath(wp))
        with self._lock:
            self._draft = []
            self._mode = MODES[0]
        self._mark("draft", "gui")

    # parameters -------------------------------------------------------------------
    def set_params(self, **changes) -> None:
        """Learner parameters (config.Params fields). Allowed while training:
        they apply to the next run."""
        with self._lock:
            new = _validated(self._scenario.with_params(**changes))
            self._scenario = new
            if self._state in BUSY:
                self._message = "Parameter change saved: it applies to the next run (the running one keeps its values)."
                self._message_level = "info"
            elif self._result is not None or self._traj:
                self._stale = True
        # r_d and the detection sector are drawn
        self._mark("scenario", "traj", "gui", "compare")
        self._autosave_scenario(new)

    def reset_params(self) -> None:
        """The paper's values (Section 4.1.1), keeping the seed."""
        self.set_params(**{f.name: getattr(Params(), f.name) for f in dataclasses.fields(Params)
                           if f.name != "seed"})
        with self._lock:
            self.method = "pdhp"
            self.n_seeds = 1
        self._mark("gui", "sync")

    def set_run_options(self, method: str | None = None, n_seeds: int | None = None,
                        seed: int | None = None) -> None:
        with self._lock:
            if method is not None:
                if method not in METHOD_LABELS:
                    raise ValueError(f"method must be one of {', '.join(METHOD_LABELS)}, got {method!r}")
                self.method = method
            if n_seeds is not None:
                if not 1 <= int(n_seeds) <= 100:
                    raise ValueError("number of seeds must be 1..100")
                self.n_seeds = int(n_seeds)
        if seed is not None:
            self.set_params(seed=int(seed))
        self._mark("gui", "sync")

    def set_pace(self, pace: str) -> None:
        if pace not in PACES:
            raise ValueError(f"pace must be one of {list(PACES)}")
        self._pace = pace
        self._mark("gui")

    def set_keep(self, n: int) -> None:
        self.keep = max(1, int(n))
        self._mark("traj")

    # ------------------------------------------------------------- training
    def train(self, method: str | None = None, n_seeds: int | None = None, seed: int | None = None) -> None:
        """Start a fresh run in a background thread: training (P-DHP, CS-based RL)
        or a closed-loop evaluation (MPC-lc, MPC-dc)."""
        with self._lock:
            if self._state in BUSY:
                raise LabBusy("already training: Pause, Stop or Reset first")
            if method is not None or n_seeds is not None:
                self.set_run_options(method=method, n_seeds=n_seeds)
            sc = _validated(self._scenario)
            self._run_id += 1
            rid = self._run_id
            self._run_method = self.method
            self._clear_run()
            self._run_scenario = sc
            stop_flag = threading.Event()
            self._stop_flag = stop_flag
            on_event = lambda ev: self._on_event(rid, stop_flag, ev)  # noqa: E731
            if self.method in MPC_METHODS:
                trainer = MpcRun(sc, self.method, on_event=on_event)
                self._mpc_steps = (0, sc.steps, 0.0)
            else:
                trainer = Trainer(sc, method=self.method, n_seeds=self.n_seeds,
                                  seed=sc.params.seed if seed is None else int(seed), on_event=on_event)
            self._trainer = trainer
            self._run_seeds = tuple(getattr(trainer, "seeds", ()))
            self._progress = (1, 0, sc.params.max_iter_phase1, 0.0)
            self._state = "training"
            self._stale = False
            self._message = ""
            self._last_release = 0.0
            th = threading.Thread(target=self._run_trainer, args=(trainer, rid),
                                  name=f"pdhp-lab-trainer-{rid}", daemon=True)
            self._thread = th
            th.start()
        self._mark("obstacles", "traj", "bundle", "replay", "gui")

    def _run_trainer(self, trainer, rid: int) -> None:
        try:
            trainer.run()
        except Exception as exc:  # Trainer.run does not raise; belt and braces
            self._on_event(rid, self._stop_flag, ErrorEvent(f"training failed: {exc}", traceback.format_exc()))

    def _clear_run(self) -> None:
        self._traj = []
        self._nominal = None
        self._hist = RunHistory()
        self._result = None
        self._replay_p = None
        self._replay_t = 0.0
        self._playing = False
        self._n_iter_done = 0
        self._diverged_note = ""
        self._run_seeds = ()
        self.event_times = {}
        self.render_times = []
        self._progress = (1, 0, self._scenario.params.max_iter_phase1, 0.0)
        self._mpc_steps = (0, self._scenario.steps, 0.0)
        self._mpc_q = None

    def _on_event(self, rid: int, stop_flag: threading.Event, ev) -> None:
        """Trainer thread: copy what the view needs, then keep the pace."""
        t_event = time.time()
        with self._lock:
            if rid != self._run_id:
                return          # an old run (after Reset): ignore
            if isinstance(ev, IterationEvent):
                self.event_times[(ev.phase, ev.iteration)] = t_event
                self._n_iter_done += 1
                # uniform thinning only: the view simplifies the passes it draws (_simplified)
                q0 = draw.downsample(draw.drawable(np.asarray(ev.q)[:, 0, :]), MAX_TRAJ_POINTS, tol=0.0)
                self._traj.append((self._n_iter_done - 1, q0))
                del self._traj[:-max(self.keep, 50)]
                if ev.q_nominal is not None and (ev.iteration == 1 or self._nominal is None):
                    # e_bar is fixed for the whole of phase 2: simplified once, not every pass
                    self._nominal = draw.downsample(draw.drawable(np.asarray(ev.q_nominal)[:, 0, :]), 400)
                self._hist.add(ev)
                self._progress = (ev.phase, ev.iteration, ev.max_iterations, ev.elapsed_s)
                if np.any(ev.diverged):
                    seeds = ev.seeds or tuple(range(len(ev.diverged)))
                    bad = [str(seeds[j]) for j in np.flatnonzero(ev.diverged)]
                    if len(bad) == len(seeds):
                        who = "the seed" if len(bad) == 1 else "every seed"
                        self._diverged_note = (f"Diverged: {who} (phase {ev.phase}, iteration {ev.iteration}). "
                                               "Try smaller learning rates (α_a, α_c, β_a, β_c) or a smaller "
                                               "'initial weights ±' (Parameters).")
                    else:
                        self._diverged_note = (f"Diverged: seed {', '.join(bad)} (phase {ev.phase}, "
                                               f"iteration {ev.iteration}); the others continue.")
                self._dirty.update(("traj", "gui", "plots"))
            elif isinstance(ev, StepEvent):
                self._mpc_steps = (ev.step, ev.steps, ev.elapsed_s)
                self._mpc_q = ev.q
                self._dirty.update(("traj", "gui"))
            elif isinstance(ev, MpcDoneEvent):
                sc = self._run_scenario or self._scenario
                self._mpc_steps = (ev.step, ev.steps, ev.elapsed_s)
                label = METHOD_LABELS[ev.method]
                if ev.rollout is not None:
                    self._result = Evaluation("mpc", ev.status, ev.method, (0,), list(ev.metrics), [],
                                              ev.rollout)
                    self._set_replay(ev.rollout, sc.dh)
                    self._mpc_q = draw.downsample(np.asarray(ev.rollout.p)[:, 0, :2], MAX_TRAJ_POINTS)
                    self._keep_result(ev.method, ev.rollout, list(ev.metrics), sc, "run")
                    m = ev.metrics[0]
                    if m.get("solver_failures"):
                        self._message = (f"{label}: {m['solver_failures']} of {m.get('solves', '?')} solves "
                                         "failed (each replaced by the fallback control).")
                        self._message_level = "warning"
                else:
                    self._message = f"{label} evaluation stopped at step {ev.step}/{ev.steps}: no result."
                self._state = "stopped" if ev.status == "stopped" else "done"
                self._dirty.update(("traj", "bundle", "replay", "gui", "plots", "obstacles", "metrics",
                                    "compare"))
            elif isinstance(ev, DoneEvent):
                r = ev.result
                sc = self._run_scenario or self._scenario
                variant = getattr(r, "variant", None)
                docs = [files.weights_document(sc, r.method, s, w, m, variant)
                        for s, w, m in zip(r.seeds, r.weights, r.metrics or [{}] * len(r.seeds))]
                self._result = Evaluation("training", r.status, r.method, tuple(r.seeds),
                                          list(r.metrics), docs, r.rollout)
                self._set_replay(r.rollout, sc.dh)
                self._state = "stopped" if r.status == "stopped" else "done"
                if r.rollout is None:
                    self._message = "The run ended without a deployed-policy rollout."
                else:
                    self._keep_result(r.method, r.rollout, list(r.metrics), sc, "run")
                if r.status == "done" and docs:
                    ok = [j for j, m in enumerate(r.metrics) if m.get("success")]
                    self._autosave_weights(docs[ok[0] if ok else 0])
                self._dirty.update(("traj", "bundle", "replay", "gui", "plots", "obstacles", "metrics",
                                    "compare"))
            elif isinstance(ev, ErrorEvent):
                self._state = "error"
                self._message = ev.message
                self._message_level = "error"
                if ev.detail:
                    print(ev.detail, flush=True)
                self._dirty.update(("gui", "obstacles"))
        self._wake.set()
        if isinstance(ev, IterationEvent):
            self._keep_pace(stop_flag)

    def _keep_result(self, method: str, rollout, metrics: list, sc: Scenario, source: str) -> None:
        """(under _lock) Keep this as the last result of ``method`` (first successful seed)."""
        if rollout is None or not metrics:
            return
        ok = [j for j, m in enumerate(metrics) if m.get("success")]
        j = ok[0] if ok else 0
        q = draw.downsample(np.asarray(rollout.p)[:, j, :2], 400)
        self._kept[method] = Kept(method, q, dict(metrics[j]), sc, source)

    def set_overlay(self, method: str, shown: bool) -> None:
        """Overlay (or hide) the kept result of ``method`` in the scene."""
        if method not in METHOD_LABELS:
            raise ValueError(f"method must be one of {', '.join(METHOD_LABELS)}, got {method!r}")
        with self._lock:
            (self._overlay.add if shown else self._overlay.discard)(method)
        self._mark("compare", "gui")

    def clear_kept(self) -> None:
        """Forget the kept results of every method."""
        with self._lock:
            self._kept = {}
        self._mark("compare", "gui")

    def _keep_pace(self, stop_flag: threading.Event) -> None:
        rate = PACES.get(self._pace)
        if rate is None:
            self._last_release = time.perf_counter()
            return
        target = getattr(self, "_last_release", 0.0) + 1.0 / rate
        while not stop_flag.is_set():
            rest = target - time.perf_counter()
            rate2 = PACES.get(self._pace)
            if rate2 != rate:          # pace changed while waiting
                if rate2 is None:
                    break
                target += 1.0 / rate2 - 1.0 / rate
                rate = rate2
                continue
            if rest <= 0:
                break
            time.sleep(min(0.02, rest))
        self._last_release = time.perf_counter()

    def _set_replay(self, rollout, dh: float) -> None:
        if rollout is None:
            self._replay_p = None
            return
        p = np.asarray(rollout.p)
        self._replay_p = p[:, 0, :3].copy()
        self._replay_dt = float(dh)
        self._replay_t = 0.0
        self._playing = False

    def pause(self) -> None:
        with self._lock:
            if self._state != "training" or self._trainer is None:
                raise LabBusy(f"nothing to pause (state: {self._state})")
            self._trainer.pause()
            self._state = "paused"
            self._clear_warning()
        self._mark("gui")

    def resume(self) -> None:
        with self._lock:
            if self._state != "paused" or self._trainer is None:
                raise LabBusy(f"nothing to resume (state: {self._state})")
            self._trainer.resume()
            self._state = "training"
            self._clear_warning()
        self._mark("gui")

    def _clear_warning(self) -> None:
        """A refusal message is about the last attempt; the next command clears it."""
        if self._message_level == "warning":
            self._message = ""
            self._message_level = "info"

    def toggle_pause(self) -> None:
        if self._state == "paused":
            self.resume()
        else:
            self.pause()

    def stop(self, timeout: float = 10.0) -> State:
        """Stop the run; waits (up to timeout) for the trainer to finish its result."""
        with self._lock:
            th = self._thread
            if self._state in BUSY and self._trainer is not None:
                self._stop_flag.set()
                self._trainer.stop()
        if th is not None and th is not threading.current_thread():
            th.join(timeout)
        self._mark("gui")
        return self._state

    def reset(self) -> None:
        """Stop any run and clear its trajectories, plots and results (the scenario stays)."""
        self.stop()
        with self._lock:
            self._run_id += 1
            self._clear_run()
            self._trainer = None
            self._thread = None
            self._run_scenario = None
            self._state = "idle"
            self._stale = False
            self._message = ""
        self._mark("traj", "bundle", "replay", "gui", "plots", "obstacles", "metrics")

    def wait(self, states=("done", "stopped", "error"), timeout: float = 60.0) -> State:
        """Block until the state is one of ``states`` (tests, scripts)."""
        t_end = time.monotonic() + timeout
        while self.state not in states and time.monotonic() < t_end:
            time.sleep(0.01)
        return self.state

    def wait_iterations(self, n: int, timeout: float = 60.0) -> int:
        t_end = time.monotonic() + timeout
        while self._n_iter_done < n and time.monotonic() < t_end and self._state in BUSY:
            time.sleep(0.01)
        return self._n_iter_done

    # ------------------------------------------------------------- replay
    def replay_play(self, play: bool | None = None) -> None:
        with self._lock:
            if self._replay_p is None:
                raise LabBusy("no replay yet: train (or upload weights) first")
            play = (not self._playing) if play is None else bool(play)
            T = (len(self._replay_p) - 1) * self._replay_dt
            if play and self._replay_t >= T - 1e-9:
                self._replay_t = 0.0
            self._playing = play
        self._mark("replay", "replay_gui", "gui")

    def replay_seek(self, t: float) -> None:
        with self._lock:
            if self._replay_p is None:
                return
            T = (len(self._replay_p) - 1) * self._replay_dt
            self._replay_t = float(min(max(t, 0.0), T))
        self._mark("replay")

    # ------------------------------------------------------------- files
    def _export_evaluation(self) -> tuple[Evaluation, int]:
        with self._lock:
            res = self._result
        if res is not None and res.kind == "mpc":
            raise LabBusy(f"{METHOD_LABELS[res.method]} has no weights to export: it solves an optimal "
                          "control problem at every step (train P-DHP or CS-based RL for weights)")
        if res is None or not res.weights:
            raise LabBusy("no weights yet: train (or upload weights) first")
        ok = [j for j, m in enumerate(res.metrics) if m.get("success")]
        return res, (ok[0] if ok else 0)

    def export_weights(self) -> tuple[str, str]:
        """(file name, JSON text) of the weights of the run (first successful seed)."""
        res, j = self._export_evaluation()
        doc = res.weights[j]
        seed = res.seeds[j] if j < len(res.seeds) else j
        sc_name = (doc.get("scenario") or {}).get("name", "scenario") if isinstance(doc, dict) else "scenario"
        return f"weights-{sc_name}-{res.method}-seed{seed}.json", files.weights_json(doc)

    def scenario_yaml(self) -> tuple[str, str]:
        sc = self._scenario
        name = "".join(c if c.isalnum() or c in "-_" else "-" for c in sc.name) or "scenario"
        return f"{name}.yaml", dumps_scenario(sc)

    def load_file(self, name: str, content: bytes) -> str:
        """An uploaded weights JSON (evaluated on the current scenario) or a
        scenario YAML (loaded). Returns a one-line description; raises
        ScenarioError / files.WeightsFileError / LabBusy / ValueError."""
        name = files.display_name(name)      # only ever shown: never opened
        kind = files.sniff_upload(name, content)
        if kind == "scenario":
            with self._lock:
                if self._state in BUSY:
                    raise LabBusy("loading a scenario refused: training is running — press Stop first")
            sc = loads_scenario(content, name)
            self.load_scenario(sc)
            with self._lock:
                self._preset = ""
            return f"Loaded scenario '{sc.name}' from {name}."
        with self._lock:
            if self._state in BUSY:
                raise LabBusy("loading weights refused: training is running — press Stop first")
        doc = files.parse_weights(content, name)
        return self._evaluate_weights(doc, name)

    def _evaluate_weights(self, doc: dict, name: str) -> str:
        """Replay and evaluate loaded weights on the current scenario (the result
        replaces the shown one only once the evaluation succeeded)."""
        with self._lock:
            sc = self._scenario
        ctrl = files.controller_for(doc, sc)
        ro = simulate(sc, ctrl, n=1)
        ms = rollout_metrics(sc, ro)
        method = doc.get("method", "pdhp") if isinstance(doc, dict) else "pdhp"
        method = method if method in METHOD_LABELS else "pdhp"
        seed = doc.get("seed", 0) if isinstance(doc, dict) else 0
        with self._lock:
            if self._state in BUSY:
                raise LabBusy("loading weights refused: training is running — press Stop first")
            self._run_id += 1      # detach any finished run
            self._clear_run()
            self._result = Evaluation("upload", "evaluated", method, (seed,), ms, [files.exportable(doc)],
                                      ro, source=name)
            self._set_replay(ro, sc.dh)
            self._stale = False
            self._state = self._state if self._state in ("idle", "error") else "done"
            if self._state == "error":
                self._state = "idle"
            self._message = (f"Evaluated {name} ({METHOD_LABELS.get(method, method)}) on '{sc.name}': "
                             + ("success" if ms[0]["success"] else "no success"))
            self._message_level = "info"
            self._playing = True
            self._keep_result(method, ro, ms, sc, name)
        self._mark("traj", "bundle", "replay", "gui", "plots", "metrics", "compare")
        return self._message

    def snapshot_html(self) -> str:
        """A self-contained HTML replay of the run (scene only, viewable offline)."""
        with self._lock:
            sc = self._scenario
            traj = list(self._traj[-self.keep:])
            total = max(2, self._total_iterations())
            res = self._result
            replay_p, dt = self._replay_p, self._replay_dt
            stale = self._stale
            mpc_q, run_method = self._mpc_q, self._run_method
            compare = [(k, k.scenario != sc) for m, k in self._kept.items() if m in self._overlay]
        with contextlib.redirect_stdout(io.StringIO()):   # no banner for the throw-away server
            srv = viser.ViserServer(host="127.0.0.1", port=0, label="pdhp-lab snapshot", verbose=False)
        try:
            s = srv.scene
            self._configure_rendering(srv)
            draw.draw_static(s, sc)
            draw.draw_path(s, sc)
            draw.draw_obstacles(s, sc, None, locked=True)
            draw.draw_robot(s, sc)
            draw.draw_trajectories(s, self._simplified(traj), total, self.keep, stale)
            draw.draw_mpc_run(s, mpc_q, run_method, stale)
            draw.draw_compare(s, compare)
            if res is not None and res.rollout is not None and len(res.metrics) > 1:
                draw.draw_bundle(s, np.asarray(res.rollout.p)[..., :2],
                                 [bool(m.get("success")) for m in res.metrics])
            self._set_initial_camera(srv, sc)
            ser = srv.get_scene_serializer()
            if replay_p is not None:
                s.add_line_segments("/replay/trace", draw.polyline_segments(
                    draw.downsample(replay_p[:, :2], 400), draw.Z_LINE + 0.12), draw.COLORS["replay"],
                    thickness=3.0, thickness_units="screen")
                h = draw.draw_replay_robot(s, sc, replay_p[0])
                stride = max(1, int(round(0.1 / dt)))        # 10 frames per second of replay
                for k in range(stride, len(replay_p), stride):
                    ser.insert_sleep(stride * dt)
                    draw.set_pose(h, replay_p[k])
                ser.insert_sleep(1.0)
            return ser.as_html()
        finally:
            with contextlib.redirect_stdout(io.StringIO()):
                srv.stop()

    # ------------------------------------------------------------- autosave
    def _find_autosave(self) -> None:
        """(init) Look for an autosave; keep it as an offer, report damaged files."""
        from .. import autosave

        sc, w, msgs = autosave.load_autosave()
        if msgs:
            self._message = "Autosave: " + "; ".join(msgs)
            self._message_level = "warning"
        if sc is None and w is None:
            return
        times = []
        for name in (autosave.SCENARIO_FILE, autosave.WEIGHTS_FILE):
            try:
                times.append((autosave.data_dir() / name).stat().st_mtime)
            except OSError:
                pass
        saved = time.strftime("%Y-%m-%d %H:%M", time.localtime(max(times))) if times else "earlier"
        self._restore = RestoreOffer(sc, w, saved)

    def restore_session(self) -> str:
        """Load the autosaved scenario and evaluate the autosaved weights on it."""
        with self._lock:
            offer = self._restore
            if offer is None:
                raise LabBusy("no autosaved session to restore")
            if self._state in BUSY:
                raise LabBusy("restoring refused: training is running — press Stop first")
        done = []
        if offer.scenario is not None:
            self.load_scenario(offer.scenario)
            with self._lock:
                self._preset = ""
            done.append(f"scenario '{offer.scenario.name}'")
        with self._lock:
            self._restore = None
        if offer.weights is not None:
            try:
                self._evaluate_weights(offer.weights, "autosaved weights")
                done.append("weights (evaluated on it)")
            except Exception as exc:       # weights of another scenario's shape, ...
                self._set_message(f"Restored {' and '.join(done) or 'nothing'}; the autosaved weights "
                                  f"could not be evaluated: {exc}", "warning")
                return self._message
            if offer.scenario is None:
                self._autosave_scenario(self._scenario)
            self._autosave_weights(files.exportable(offer.weights))
        self._set_message(f"Restored the last session: {' and '.join(done)}.")
        return self._message

    def dismiss_restore(self) -> None:
        """Start fresh: forget the offer (the files are replaced by the next change)."""
        with self._lock:
            self._restore = None
            if self._message.startswith("Autosave:"):
                self._message = ""
        self._mark("gui")

    def _autosave_scenario(self, sc: Scenario) -> None:
        if self._autosave:
            self._queue_save("scenario", sc)

    def _autosave_weights(self, doc: dict) -> None:
        if self._autosave:
            self._queue_save("weights", doc)

    def _queue_save(self, what: str, obj) -> None:
        with self._save_cv:
            self._save_pending[what] = obj
            self._save_seq[0] += 1
        self._save_wake.set()

    def autosave_flush(self, timeout: float = 5.0) -> bool:
        """Block until everything queued for autosave so far is on disk."""
        if not self._autosave:
            return True
        with self._save_cv:
            target = self._save_seq[0]
            return self._save_cv.wait_for(lambda: self._save_seq[1] >= target or self._closed.is_set(),
                                          timeout)

    def _autosave_loop(self) -> None:
        """The autosave thread: writes the newest pending scenario / weights
        (atomically, by pdhp_lab.autosave); a failure is reported, never raised."""
        from .. import autosave

        while True:
            self._save_wake.wait()
            if not self._closed.is_set():
                time.sleep(AUTOSAVE_DEBOUNCE_S)    # coalesce a burst of edits (typing, dragging)
            self._save_wake.clear()
            with self._save_cv:
                pending, self._save_pending = self._save_pending, {}
                target = self._save_seq[0]
            err = ""
            for what, obj in pending.items():
                try:
                    if what == "scenario":
                        autosave.save_scenario_autosave(obj)
                    else:
                        autosave.save_weights_autosave(obj)
                except Exception as exc:
                    err = f"Autosave failed ({what}): {type(exc).__name__}: {exc}"
            if err and err != self._autosave_error:
                self._set_message(err, "warning")
            self._autosave_error = err
            with self._save_cv:
                self._save_seq[1] = max(self._save_seq[1], target)
                self._save_cv.notify_all()
            if self._closed.is_set():
                with self._save_cv:
                    if not self._save_pending:
                        return

    # ------------------------------------------------------------- clicks
    def _obstacle_at(self, x: float, y: float) -> Optional[int]:
        for i, o in enumerate(self._scenario.obstacles):
            if math.hypot(x - o.x, y - o.y) <= o.radius:
                return i
        return None

    def _on_scene_click(self, ev) -> None:
        hit = _ground_hit(ev.ray_origin, ev.ray_direction)
        if hit is None:
            return
        x, y = hit
        try:
            mode = self._mode
            under = self._obstacle_at(x, y)
            if mode == MODES[1]:
                if under is not None:
                    self.select_obstacle(under)
                else:
                    self.add_obstacle(x, y)
            elif mode == MODES[2]:
                self.draw_add(x, y)
            elif under is not None:
                self.select_obstacle(under)
        except (LabBusy, ScenarioError, ValueError) as exc:
            self.gui.refuse(ev.client, str(exc))

    def _on_obstacle_click(self, i: int, ev) -> None:
        if self._mode != MODES[2]:
            self.select_obstacle(i)

    def _on_obstacle_drag(self, i: int, ev) -> None:
        if ev.phase != "end":
            return
        x, y = float(ev.target.position[0]), float(ev.target.position[1])
        try:
            self.move_obstacle(i, x, y)
        except (LabBusy, ScenarioError) as exc:
            self._mark("obstacles")      # put it back where the scenario has it
            self.gui.refuse(ev.client, str(exc))

    # ------------------------------------------------------------- shutdown
    def close(self) -> None:
        """Stop the run, the view thread and the server (frees the port)."""
        if self._closed.is_set():
            return
        try:
            self.stop(timeout=5.0)
        finally:
            self._closed.set()
            self._wake.set()
            with self._render_cv:
                self._render_cv.notify_all()
            if self._view.is_alive() and self._view is not threading.current_thread():
                self._view.join(5.0)
            if self._saver is not None:          # write what is pending, then end
                self._save_wake.set()
                self._saver.join(5.0)
            self.server.stop()
            security.unregister(self._policy.port)

    def __enter__(self) -> "Lab":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
