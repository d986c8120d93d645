"""The lab's view thread: the only code that draws (part of ``Lab``).

It wakes when something is marked dirty, at most every ``MIN_FRAME_S``, takes a snapshot under
the session's lock and sends the updates grouped in ``server.atomic()``: first the status line
(its own batch, so that it reaches the page quickly), then the scene and the rest of the panel.
While training, trajectories and plots are sent at most every ``SCENE_MIN_S``
(``SCENE_MIN_FAST_S`` at "as fast as possible"): with software WebGL every 3D update costs the
browser a burst of rendering. A part whose content did not change is not re-sent
(``_already_drawn``). ``snapshot_html`` draws the same scene into a throw-away server.
"""
from __future__ import annotations

import contextlib
import io
import math
import threading
import time
import traceback

import numpy as np
import viser

from ..config import Scenario
from ..paths import SplinePath
from . import overlays
from . import scene as draw
from .state import BUSY, PACES, THROTTLED, Evaluation, Mode, Part, WhatIf

__all__ = ["RendererMixin", "MIN_FRAME_S"]

MIN_FRAME_S = 0.05            # the view thread draws at most 20 times a second (status, progress)
MIN_FRAME_EDIT_S = 0.015     # between runs (edits, what-ifs, a drag's previews at the browser's 50 ms): ~60 Hz
MIN_FRAME_FAST_S = 0.25       # 4 times a second at "as fast as possible": each page update costs a
                              # browser without a GPU ~0.2 s of CPU (docs/lab-performance.md)
SCENE_MIN_S = 0.2             # trajectories and plots at most 5 times a second while training,
SCENE_MIN_FAST_S = 2.0        # and every 2 s at "as fast as possible": each 3D update makes the
                              # browser render continuously for 0.25 s, which costs ~0.35 s of CPU
                              # with software WebGL (measured: an empty scene poked at 2 Hz keeps
                              # Chromium at 0.7 CPU) -- CPU the trainer then lacks
GUI_FIRST_S = 0.03            # the status batch gets this head start over the trajectories


_BY_IDENTITY = (np.ndarray, Evaluation, WhatIf)     # compared by identity in _already_drawn


def _geometry(sc: Scenario | None) -> tuple:
    return () if sc is None else (sc.path, sc.obstacles, sc.robot.radius)


class RendererMixin:
    """The view thread and its redraw cache (needs ``self.server`` and ``self.gui``)."""

    def _init_renderer(self) -> None:
        self.render_count = 0
        self.render_times: list[tuple[tuple[int, int], float]] = []   # ((phase, iteration) shown, time.time())
        self.whatif_shown: list[tuple[float, float]] = []   # (t_request, t_drawn) perf_counter of what-ifs
        self._render_cv = threading.Condition()
        self._requested = 0
        self._rendered = 0
        self._obstacle_handles: list = []
        self._drawn: dict[str, tuple] = {}                 # part -> what its nodes show (_already_drawn)
        self._simple_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}   # pass -> (q, simplified q)
        self._replay_node = None      # (key, frame handle) of the drawn replay robot
        self._framed: dict[int, float] = {}   # client id -> aspect ratio it was framed for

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

    def _view_loop(self) -> None:
        last = 0.0
        last_scene = 0.0
        timeout = 0.5
        while not self._closed.is_set():
            self._wake.wait(timeout=MIN_FRAME_S if self._playing else timeout)
            if self._closed.is_set():
                break
            frame = MIN_FRAME_S if PACES.get(self._pace) is not None else MIN_FRAME_FAST_S
            if self._state not in BUSY and not self._playing:
                frame = MIN_FRAME_EDIT_S        # an edit (a what-if) is drawn at once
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
                    self._dirty.update((Part.REPLAY, Part.REPLAY_GUI))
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
                        busy = self._state in BUSY
                    if busy:
                        # while training, the status line first, in its own batch: the browser
                        # applies a batch in order, and rebuilding trajectory geometry (software
                        # WebGL) would otherwise delay the status line
                        with self.server.atomic():
                            self.gui.refresh(dirty, part="status")
                        self.server.flush()
                        if dirty & THROTTLED:
                            time.sleep(GUI_FIRST_S)
                        with self.server.atomic():
                            self._render(dirty)
                    else:
                        # an edit and its what-if: one batch, so that the browser draws them in
                        # one frame (a frame of software WebGL takes 70-150 ms)
                        with self.server.atomic():
                            self.gui.refresh(dirty, part="status")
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
                        self._dirty.add(Part.GUI)
            with self._render_cv:
                self._rendered = max(self._rendered, target)
                self._render_cv.notify_all()

    def _render(self, dirty: set) -> None:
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
            replay_u, replay_sc, sides = self._replay_u, self._replay_sc, self._replay_sides
            draft = list(self._draft)
            mode = self._mode
            mpc_q, run_method = self._mpc_q, self._run_method
            compare = self._compare_list(sc)
            whatif = self._whatif
        # every edit marks the scenario dirty; a parameter change leaves these drawings as they are
        if Part.SCENARIO in dirty:
            # each drawing only when what it shows changed (moving an obstacle redraws neither
            # the path nor the robot, and the grid only when the bounds change)
            if not self._already_drawn("grid", draw.grid_geometry(sc)):
                draw.draw_static(scene, sc)
            if not self._already_drawn("path", (sc.path,)):
                draw.draw_path(scene, sc)
            if not self._already_drawn("robot", (sc.robot, sc.params.r_d, sc.params.detect_half_angle_deg)):
                draw.draw_robot(scene, sc)
            dirty.add(Part.OBSTACLES)
        # (Train, Stop and Reset mark the obstacles dirty; locking only changes a selected one)
        # the selected obstacle's arrows only in Orbit / select: in Add obstacle and Draw path
        # they took the click meant for the ground (obstacles placed in a row along x lost every
        # other click to the arrow of the one placed before). Any change of mode redraws them
        # (set_mode, Finish path), whatever else was marked with it.
        if self._drawn.get("mode") != mode:
            self._drawn["mode"] = mode
            dirty.add(Part.OBSTACLES)
        if Part.OBSTACLES in dirty:
            self._render_obstacles(scene, sc, selected, busy or mode != Mode.ORBIT)
        if Part.FRAME in dirty:
            self._set_initial_camera(self.server, sc)
            for client in self.server.get_clients().values():
                self._frame_client(client, sc)
        if Part.TRAJ in dirty:
            key = (total, self.keep, stale, run_method, nominal, mpc_q, *(x for p in traj for x in p))
            if not self._already_drawn("traj", key):
                draw.draw_trajectories(scene, self._simplified(traj), total, self.keep, stale)
                draw.draw_nominal(scene, None if stale else nominal)
                draw.draw_mpc_run(scene, mpc_q, run_method, stale)
        if Part.COMPARE in dirty:
            draw.draw_compare(scene, compare)
        if Part.BUNDLE in dirty and not self._already_drawn("bundle", (res, stale)):
            if res is not None and res.rollout is not None and len(res.metrics) > 1:
                succ = [bool(m.get("success")) for m in res.metrics]
                qs = np.asarray(res.rollout.p)[..., :2]
                if stale:
                    succ = None
                draw.draw_bundle(scene, qs, succ)
            else:
                draw.draw_bundle(scene, None, None)
        if dirty & {Part.WHATIF, Part.SCENARIO, Part.REPLAY}:
            self._render_whatif(scene, sc, busy, whatif, replay_p, replay_sc, sides)
        if Part.REPLAY in dirty or Part.SCENARIO in dirty:
            self._render_replay(scene, sc, replay_p, replay_t, dt, replay_u)
        if (Part.DRAFT in dirty or Part.SCENARIO in dirty) and not self._already_drawn(
                "draft", (mode == Mode.DRAW, *draft)):
            preview = None
            if mode == Mode.DRAW and len(draft) >= 2:
                try:
                    preview = SplinePath(tuple(draft)).polyline(200)
                except Exception:
                    preview = np.asarray(draft)
            draw.draw_draft(scene, draft if mode == Mode.DRAW else [], preview)
        self.gui.refresh(dirty, part="rest")

    def _render_obstacles(self, scene, sc, selected, locked) -> None:
        """Redraw the obstacles when they changed; when only their centres moved (a drag, a
        typed position), move their gizmos instead (nothing else is re-sent). ``locked``: no
        arrows on the selected one (a run, or a mouse mode in which a click places something)."""
        look = (tuple(o.radius for o in sc.obstacles), sc.robot.radius, sc.params.r_d, selected,
                locked and selected is not None)
        where = tuple((o.x, o.y) for o in sc.obstacles)
        if self._already_drawn("obstacles", look + (where,)):
            return
        old = self._drawn.get("obstacle_look")
        self._drawn["obstacle_look"] = look
        if old == look and len(self._obstacle_handles) == len(where):
            for h, (x, y) in zip(self._obstacle_handles, where):
                if tuple(h.position[:2]) != (x, y):
                    h.position = (x, y, 0.0)
            return
        self._obstacle_handles = draw.draw_obstacles(
            scene, sc, selected, locked=locked, on_click=self._on_obstacle_click, on_drag=self._on_obstacle_drag)

    def _render_whatif(self, scene, sc, busy, whatif, replay_p, replay_sc, sides) -> None:
        """The deployed policy on the edited scene, and the passing sides of the replayed run
        (drawn while the replayed run drove on the scene as it is now, or on the dragged one)."""
        w = None if busy else whatif
        if not self._already_drawn("whatif", (w,)):
            overlays.draw_whatif(scene, None if w is None else w.p, None if w is None else bool(w.metrics.get("success")))
            if w is not None:
                self.whatif_shown.append((w.requested_at, time.perf_counter()))
                del self.whatif_shown[:-1000]
        shown_sc = w.scenario if w is not None else (replay_sc if replay_sc is not None else None)
        ok = (replay_p is not None and sides is not None and shown_sc is not None and
              (w is not None or _geometry(shown_sc) == _geometry(sc)))
        key = (ok, None if sides is None else tuple(sides), _geometry(shown_sc))
        if not self._already_drawn("sides", key):
            overlays.draw_sides(scene, shown_sc, sides if ok else None)

    def _render_replay(self, scene, sc, replay_p, replay_t, dt, replay_u) -> None:
        if replay_p is None:
            if not self._already_drawn("replay", (None,)):
                draw.draw_replay_robot(scene, sc, None)
            self._replay_node = None
            return
        self._drawn.pop("replay", None)
        k = int(min(len(replay_p) - 1, max(0, round(replay_t / dt))))
        key = (sc.robot.radius, sc.params.r_d, sc.params.detect_half_angle_deg)   # (a new replay moves it)
        node = self._replay_node
        if node is not None and node[0] == key:
            draw.set_pose(node[1], replay_p[k])       # playing: move it, do not redraw it
        else:
            self._replay_node = (key, draw.draw_replay_robot(scene, sc, replay_p[k]))
        overlays.draw_input_arrows(scene, replay_p[k], replay_u, k, sc.robot.radius)
        trace = replay_p[: k + 1, :2]
        if len(trace) >= 2:
            scene.add_line_segments("/replay/trace", draw.polyline_segments(
                draw.downsample(trace, 400), draw.Z_LINE + 0.12), draw.COLORS["replay"],
                thickness=3.0, thickness_units="screen")
        else:
            scene.remove_by_name("/replay/trace")

    def _compare_list(self, sc: Scenario) -> list:
        """(under _lock) The kept results to overlay, each with its stale flag. The shown run's
        own kept line is not drawn over its bundle: the bundle colours every seed by success,
        and one line in the method's colour on top hid the failures."""
        res = self._result
        bundled = res is not None and len(res.metrics) > 1
        return [(k, k.scenario != sc) for m, k in self._kept.items() if m in self._overlay
                and not (bundled and k.run == res.run and k.scenario == sc)]

    def _already_drawn(self, part: str, key: tuple) -> bool:
        """(view thread) True if ``part`` already shows ``key``; else remember ``key`` as drawn.

        Keys hold the drawn objects themselves (arrays, results), compared by identity
        (they are replaced, never mutated), other values by ==. An unchanged part is not
        re-sent: every 3D update makes the browser render for a while, CPU the trainer
        then lacks."""
        old = self._drawn.get(part)
        same = old is not None and len(old) == len(key) and all(
            a is b or (not isinstance(a, _BY_IDENTITY) and not isinstance(b, _BY_IDENTITY) and a == b)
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
            compare = self._compare_list(sc)
            whatif = self._whatif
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
            if whatif is not None:
                overlays.draw_whatif(s, whatif.p, bool(whatif.metrics.get("success")))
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
