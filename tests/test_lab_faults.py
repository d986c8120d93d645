"""Bad input, load and faults through the lab's GUI (issue 6, items 2, 3, 5).

Clients here are raw websockets speaking viser's protocol (what a browser tab
sends: GUI updates, button clicks, file uploads), so each case goes through
the same server code path as the page. Every case checks that the server keeps
running and that the scenario and the trained weights survive.
"""
from __future__ import annotations

import builtins
import json
import dataclasses
import math
import os
import signal
import threading
import time
import uuid

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from viser import _messages

from test_app import _free_port, port_free, short_scenario, start_serve

from pdhp_lab.app import files
from pdhp_lab.app.lab import Lab
from pdhp_lab.app.panel.base import NumberBox, exact_text


# ----------------------------------------------------------------- a raw client
class RawClient:
    """A websocket viser client that decodes what it receives and keeps the
    latest props of every GUI component (by uuid), like a page would."""

    def __init__(self, url: str, close_on: str | None = None):
        from websockets.sync.client import connect

        self.ws = connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        self.props: dict[str, dict] = {}
        self.n_bytes = 0
        self.n_updates = 0
        self.closed = threading.Event()
        self.close_on = close_on          # drop the connection on receiving this message type
        self.seen: set[str] = set()
        self._lock = threading.Lock()
        self._zd = zstandard.ZstdDecompressor()
        cam = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 30.0), fov=0.9, near=0.01, far=1000.0,
            image_height=600, image_width=800, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))
        self.send(cam)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def send(self, msg) -> None:
        self.ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))

    def _read(self) -> None:
        try:
            while True:
                raw = self.ws.recv()
                self.n_bytes += len(raw)
                n_inner = int.from_bytes(raw[:8], "little")
                n_comp = int.from_bytes(raw[8:16], "little")
                inner = msgspec.msgpack.decode(self._zd.decompress(raw[16:16 + n_comp], max_output_size=n_inner))
                with self._lock:
                    for m in inner["messages"]:
                        self.seen.add(m.get("type"))
                        if m.get("type") == self.close_on:
                            self.ws.socket.close()          # gone without a goodbye
                            raise ConnectionError(self.close_on)
                        u = m.get("uuid")
                        if not isinstance(u, str):
                            continue
                        d = self.props.setdefault(u, {})
                        if isinstance(m.get("props"), dict):
                            d.update(m["props"])
                        if isinstance(m.get("updates"), dict):
                            d.update(m["updates"])
                            self.n_updates += 1
        except Exception:
            self.closed.set()

    def prop(self, handle, name: str):
        with self._lock:
            return self.props.get(handle._impl.uuid, {}).get(name)

    def set_value(self, handle, value) -> None:
        """What a page sends when the user types into / picks in a widget."""
        self.send(_messages.GuiUpdateMessage(handle._impl.uuid, {"value": value}))

    def click(self, handle) -> None:
        self.send(_messages.GuiUpdateMessage(handle._impl.uuid, {"value": True}))

    def upload(self, handle, name: str, content: bytes, declared: int | None = None,
               chunk: int = 512 * 1024) -> None:
        """The browser's upload protocol: announce, then the parts."""
        tid = str(uuid.uuid4())
        parts = [content[i:i + chunk] for i in range(0, len(content), chunk)]
        self.send(_messages.FileTransferStartUpload(
            source_component_uuid=handle._impl.uuid, transfer_uuid=tid, filename=name,
            mime_type="application/octet-stream", part_count=len(parts),
            size_bytes=len(content) if declared is None else declared))
        for i, p in enumerate(parts):
            self.send(_messages.FileTransferPart(source_component_uuid=handle._impl.uuid,
                                                 transfer_uuid=tid, part_index=i, content=p))

    def close(self) -> None:
        try:
            self.ws.close()
        except Exception:
            pass


def wait_until(cond, timeout=15.0, what="condition"):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(autouse=True)
def _short_typing_pause(monkeypatch, request):
    """A typed value is applied 0.5 s after the last key (NumberBox.pause) and refused, its box
    put back, once the typing has paused for TYPING_QUIET_S (1.5 s, a person's pause between
    keys). A raw client sends one value and no more keys, so here they are 0.1 and 0.2 s: the
    same order of events, 1.3 s less per case. Their real lengths are tested by typing in a
    page (tests/test_lab_browser.py)."""
    from pdhp_lab.app.panel import base

    if request.node.get_closest_marker("real_typing_pause"):    # a test that looks inside the pause
        return
    monkeypatch.setattr(base, "TYPING_QUIET_S", 0.2)
    monkeypatch.setattr(base.NumberBox, "pause", 0.1)
    monkeypatch.setattr(base.NumberBox, "quiet", 0.2)
    monkeypatch.setattr(base.PanelBase, "refusal_pause", 0.2)


@pytest.fixture
def lab(tmp_path, monkeypatch):
    monkeypatch.setenv("PDHP_LAB_DATA", str(tmp_path / "data"))
    lb = Lab(port=0, scenario=short_scenario(), pace="as fast as possible", autosave=True)
    port = lb.port
    yield lb
    lb.close()
    assert port_free(port)


@pytest.fixture
def client(lab):
    c = RawClient(lab.url.replace("http://", "ws://"))
    wait_until(lambda: len(lab.server.get_clients()) >= 1, what="client connected")
    yield c
    c.close()


@pytest.fixture
def trained(lab):
    lab.train()
    assert lab.wait(timeout=60) == "done"
    return lab.result


def assert_alive(lab: Lab) -> None:
    """The server still answers HTTP and the lab still takes commands."""
    import urllib.request

    with urllib.request.urlopen(lab.url + "/", timeout=10) as r:
        assert r.status == 200
    assert lab.flush(timeout=10)


# ----------------------------------------------------------------- out-of-range values
@pytest.mark.parametrize("field,value", [
    ("gamma", 5.0), ("gamma", -1.0), ("kappa_o", -3.0), ("r_d", 1e308), ("alpha_a", math.nan),
    ("max_iter_phase1", 10**9), ("delta_o", math.inf),
])
def test_out_of_range_values_typed_into_the_gui_are_refused(lab, client, trained, field, value):
    before = lab.scenario
    h = lab.gui._param_widgets[field]
    if isinstance(h, NumberBox):          # a log-scale field's text box: the page sends the text
        h, value = h.h, repr(value)
    shown = h.value
    client.set_value(h, value)
    wait_until(lambda: f"params.{field}:" in lab.message, what=f"the refusal naming params.{field}")
    lab.flush()
    lab.flush()
    p = lab.scenario.params
    v = getattr(p, field)
    assert math.isfinite(v) and v == getattr(before.params, field), f"{field} took {v}"
    assert h.value == shown, "the widget is put back to the scenario's value"
    assert "⚠️" in lab.gui.gui_message.content and lab.gui.gui_message.visible
    assert lab.result is trained and lab.scenario == before
    assert_alive(lab)


@pytest.mark.parametrize("text,says", [
    ("1e", "params.mu: '1e' is not a number (type e.g. 0.001 or 1e-3)"),
    ("", "params.mu: '' is not a number"),
    ("1,5", "params.mu: '1,5' is not a number"),
    ("1_000", "params.mu: '1_000' is not a number"),
    ("nan", "params.mu: must be finite, got nan"),
    ("-1e-3", "params.mu: must be >= 0, got -0.001"),
    ("1e400", "params.mu: must be finite, got inf"),
])
def test_a_text_that_is_no_number_is_refused_and_the_box_put_back(lab, client, text, says):
    """The log-scale fields' text boxes (NumberBox): a text that is not a number, or one the
    parameter does not allow, is refused once the typing pauses, and the box shows the lab's
    value again."""
    before = lab.scenario
    box = lab.gui._param_widgets["mu"]
    client.set_value(box.h, text)
    wait_until(lambda: says in lab.message, what=f"the refusal {says!r} (got {lab.message!r})")
    lab.flush()
    wait_until(lambda: box.h.value == exact_text(before.params.mu), what="the box put back")
    assert lab.scenario == before
    assert_alive(lab)


def test_diagonal_and_vector_inputs_refuse_bad_values(lab, client, monkeypatch):
    before = lab.scenario
    messages = []
    show = lab.show_message
    monkeypatch.setattr(lab, "show_message", lambda text, level="info": (messages.append(text), show(text, level)))
    scal, entries = lab.gui._diag_widgets["Q1"]
    client.set_value(entries[0].h, "-1")
    client.set_value(lab.gui.gui_rx, "nan")
    client.set_value(lab.gui.gui_nseeds, "0")
    client.set_value(lab.gui.gui_seed, "2.5")
    for says in ("params.Q1[0]: must be > 0", "robot.x: must be finite", "number of seeds: 0 is outside 1–100",
                 "params.seed: '2.5' is not a whole number"):
        wait_until(lambda: says in " | ".join(messages), what=f"the refusal {says!r} (got {messages})")
    lab.flush()
    lab.flush()
    assert lab.scenario == before
    wait_until(lambda: lab.gui.gui_nseeds.value == "1" and lab.gui.gui_rx.value == exact_text(before.robot.x),
               what="the boxes put back")
    assert lab.n_seeds == 1
    assert_alive(lab)


def test_a_hostile_dropdown_value_is_refused(lab, client):
    """A client may send any string for a dropdown: no preset path, no method outside the list."""
    before = lab.scenario
    for h, v, says in ((lab.gui.gui_preset, "../../../etc/passwd", "unknown preset"),
                       (lab.gui.gui_preset, "/etc/hostname", "unknown preset"),
                       (lab.gui.gui_method, "rm -rf", "method must be one of"),
                       (lab.gui.gui_pace, "warp speed", "pace must be one of")):
        lab._set_message("")
        client.set_value(h, v)
        wait_until(lambda: says in lab.message, what=f"refusal of {v!r}")
    lab.flush()
    lab.flush()
    assert lab.scenario == before and lab.method == "pdhp"
    assert lab.gui.gui_method.value == "P-DHP"
    assert_alive(lab)


def test_a_pick_survives_a_refresh_that_comes_before_its_callback(lab, client, monkeypatch):
    """viser sets a widget's value when the page's update arrives and runs the lab's callback
    later, on a worker thread. A refresh of the view in between (a message, a training pass)
    wrote the lab's value back, and the callback read that: the pick was lost without a word.
    Here the callback is held until a refresh has run; the pick must still be read and refused."""
    gui = lab.gui
    started, go = threading.Event(), threading.Event()
    real_input = gui._input

    def held_input(ev, fn, *args, **kwargs):
        if getattr(ev, "client", None) is not None:
            started.set()
            go.wait(10)
        return real_input(ev, fn, *args, **kwargs)
    monkeypatch.setattr(gui, "_input", held_input)
    lab.flush()
    client.set_value(gui.gui_pace, "warp speed")
    assert started.wait(10), "the pick's callback did not start"
    lab.mark("sync")
    lab.flush()                                   # the view has refreshed, the callback waits
    assert gui.gui_pace.value == "warp speed"     # (the refresh left the page's value alone)
    go.set()
    wait_until(lambda: "pace must be one of" in lab.message, what="the refusal of the pick")
    wait_until(lambda: gui.gui_pace.value == lab.pace, what="the pace shown again")
    assert lab.pace == "as fast as possible"


@pytest.mark.real_typing_pause        # (the typed value must still be waiting when Train comes)
def test_a_value_typed_just_before_train_is_the_runs(lab, client):
    """A box applies a typed value half a second after the last key. Train clicked within that
    half second trained with the old μ and one seed (and said the new μ was kept for the next
    run); any other command now applies the waiting values first."""
    mu0 = lab.scenario.params.mu
    mu_box = lab.gui._param_widgets["mu"]
    assert mu0 != 5.0 and NumberBox.pause >= 0.5
    client.set_value(mu_box.h, "5")
    client.set_value(lab.gui.gui_nseeds, "3")
    time.sleep(0.1)                  # (a person's click, well inside the 0.5 s pause)
    client.click(lab.gui.gui_train)
    assert lab.wait(timeout=60) == "done"
    assert lab.result.scenario.params.mu == 5.0 and len(lab.result.metrics) == 3
    assert lab.scenario.params.mu == 5.0 and lab.n_seeds == 3
    assert "next run" not in lab.message


@pytest.mark.real_typing_pause
def test_a_click_in_another_tab_leaves_this_tabs_half_typed_value_alone(lab, client):
    """Only the values typed on the page that clicks are applied first: another tab's text may be
    half typed ("1" on the way to "10")."""
    other = RawClient(lab.url.replace("http://", "ws://"))
    try:
        wait_until(lambda: len(lab.server.get_clients()) >= 2, what="the second tab connected")
        mu0 = lab.scenario.params.mu
        client.set_value(lab.gui._param_widgets["mu"].h, "5")
        time.sleep(0.1)
        other.click(lab.gui.gui_train)
        wait_until(lambda: lab.state != "idle", what="the run started")
        assert lab.wait(timeout=60) == "done"
        assert lab.result.scenario.params.mu == mu0
        wait_until(lambda: lab.scenario.params.mu == 5.0, what="the typed value applied after its pause")
    finally:
        other.close()


@pytest.mark.real_typing_pause
def test_a_value_typed_just_before_a_preset_is_picked_does_not_land_on_the_preset(lab, client):
    lab.load_preset("single-obstacle")
    mu_paper = lab.scenario.params.mu
    lab.flush()
    client.set_value(lab.gui._param_widgets["mu"].h, "5")
    time.sleep(0.1)
    client.set_value(lab.gui.gui_preset, "three-obstacles")
    wait_until(lambda: lab.scenario.name == "three-obstacles", what="the preset loaded")
    time.sleep(NumberBox.pause + 0.3)              # (when the typed value would have landed)
    lab.flush()
    assert lab.scenario.params.mu == mu_paper
    wait_until(lambda: lab.gui.gui_preset.value == "three-obstacles", what="the preset shown (unedited)")


def test_a_double_click_on_train_shows_no_refusal(lab, client):
    lab.set_pace("1 iteration/s")                 # (a run that lasts)
    lab.flush()
    client.seen.discard("NotificationShowMessage")
    client.click(lab.gui.gui_train)
    client.click(lab.gui.gui_train)
    wait_until(lambda: lab.state == "training", what="the run started")
    time.sleep(0.8)
    assert lab.message == "" and "NotificationShowMessage" not in client.seen
    # a click that is not the second of a double click is refused as before
    client.click(lab.gui.gui_train)
    wait_until(lambda: "already training" in lab.message, what="the refusal of a later click")
    lab.stop()
    assert lab.wait(timeout=30) == "stopped"


def test_picking_custom_for_an_unedited_preset_shows_the_preset_again(lab, client):
    lab.load_preset("single-obstacle")
    lab.flush()
    before = lab.scenario
    client.set_value(lab.gui.gui_preset, "(custom)")
    wait_until(lambda: lab.gui.gui_preset.value == "single-obstacle", what="the preset shown again")
    assert lab.scenario == before


def test_the_selected_obstacles_arrows_show_only_in_orbit_select(lab, monkeypatch):
    """In Add obstacle and Draw path the arrows took the click meant for the ground; every way
    back to Orbit / select shows them again, Finish path too (it changes the mode itself)."""
    lab.load_preset("single-obstacle")
    lab.select_obstacle(0)
    arrows = lambda: not lab._obstacle_handles[0].disable_axes     # noqa: E731
    for mode, shown in (("Orbit / select", True), ("Add obstacle", False), ("Orbit / select", True),
                        ("Draw path", False)):
        lab.set_mode(mode)
        lab.flush()
        assert arrows() is shown, mode
    lab.draw_add(5.0, 1.0)
    lab.draw_add(30.0, 1.0)
    set_path = lab.set_path

    def set_path_then_draw(path):       # the view draws the new path before the mode is back
        set_path(path)
        lab.flush()
    monkeypatch.setattr(lab, "set_path", set_path_then_draw)
    lab.draw_finish()
    lab.flush()
    assert lab.mode == "Orbit / select" and lab.selected == 0 and arrows()


def test_a_put_back_after_close_writes_nothing(lab):
    """A refusal's put-back timer may fire after close, when viser's loop is gone: the write is
    skipped (it raised 'Event loop is closed' in the timer's thread)."""
    lab.close()
    lab.gui._set(lab.gui.gui_new_radius, "value", 2.5)
    lab.gui._set(lab.gui.gui_pace, "value", "1 iteration/s")


# ----------------------------------------------------------------- the scene
@pytest.mark.real_typing_pause        # (it checks that no refusal has come yet, inside the pause)
def test_obstacle_on_the_robots_start_by_click_and_by_fields(lab):
    class Ev:
        client = None
        ray_origin = (lab.scenario.robot.x, lab.scenario.robot.y - 5.0, 5.0)
        ray_direction = tuple(np.array([0.0, 5.0, -5.0]) / math.sqrt(50.0))

    before = lab.scenario
    lab.set_mode("Add obstacle")
    lab._on_scene_click(Ev())                 # a click right on the robot
    assert lab.scenario == before
    assert "overlaps the robot's start" in lab.message
    lab.flush()
    assert "overlaps the robot's start" in lab.gui.gui_message.content
    # typed into the selected obstacle's x / y (text boxes: the text a page sends)
    lab.select_obstacle(0)
    lab.flush()
    o0 = before.obstacles[0]
    ex = exact_text
    assert lab.gui.gui_ox.value == ex(o0.x) != ex(before.robot.x)
    lab.show_message("")                           # (the click's refusal said the same)
    lab.gui.gui_ox.value = ex(before.robot.x)      # (robot.x, o0.y): on the robot's start -> refused
    # a typed value is refused once typing pauses (the next key may make it one the lab takes)
    assert lab.gui.gui_ox.value == ex(before.robot.x) and lab.message == ""
    wait_until(lambda: "overlaps the robot's start" in lab.message, what="the refusal")
    lab.flush()
    lab.flush()                                    # (the refusal puts the box back)
    assert lab.scenario.obstacles == before.obstacles and lab.gui.gui_ox.value == ex(o0.x)
    lab.gui.gui_oy.value = ex(before.robot.y)      # (o0.x, robot.y): far from the start -> accepted
    lab.flush()
    assert lab.scenario.obstacles[0] == dataclasses.replace(o0, y=before.robot.y)
    assert math.hypot(o0.x - before.robot.x, 0.0) > o0.radius + before.robot.radius
    # and the robot moved onto an obstacle
    lab.show_message("")
    lab.gui.gui_rx.value = ex(before.obstacles[0].x)
    wait_until(lambda: "overlap" in lab.message, what=f"the refusal (got {lab.message!r})")
    lab.flush()
    lab.flush()
    assert (lab.scenario.robot.x, lab.scenario.robot.y) == (before.robot.x, before.robot.y)
    assert lab.gui.gui_rx.value == ex(before.robot.x)
    assert_alive(lab)


@pytest.mark.parametrize("clicks", [[(5.0, 5.0)], [(5.0, 5.0), (5.05, 5.05)], [(5.0, 5.0), (5.0, 5.0), (5.1, 5.0)]])
def test_a_drawn_path_with_one_waypoint_or_zero_length_is_refused(lab, clicks):
    before = lab.scenario
    lab.set_mode("Draw path")
    for x, y in clicks:
        lab.draw_add(x, y)
    lab.gui._call(type("Ev", (), {"client": None})(), lab.draw_finish)      # the Finish button
    assert lab.scenario == before
    # (points closer than 0.2 m to the last one are not added: each case leaves one waypoint)
    assert len(lab.draft) == 1 and "at least 2 waypoints" in lab.message
    assert lab.mode == "Draw path", "the drawing stays open so that the user can add points"
    assert_alive(lab)


def test_a_very_short_drawn_path_is_a_valid_scenario(lab):
    """Two waypoints 0.3 m apart (the 0.2 m spacing allows it) make a spline of 6 steps at
    v_r = 1 m/s and Δh = 0.05 s, which the lab accepts and can train on."""
    lab.set_mode("Draw path")
    lab.draw_add(5.0, 5.0)
    lab.draw_add(5.3, 5.0)
    lab.gui._call(type("Ev", (), {"client": None})(), lab.draw_finish)
    path = lab.scenario.path
    assert path.type == "spline" and [tuple(w) for w in path.waypoints] == [(5.0, 5.0), (5.3, 5.0)]
    assert lab.scenario.steps == 6, lab.message
    assert_alive(lab)


# ----------------------------------------------------------------- uploads
HOSTILE_YAML = {
    "syntax.yaml": b"path: {type: line\nrobot: [",
    "python-tag.yaml": b"!!python/object/apply:os.system ['touch /tmp/pwned-by-pdhp']\n",
    "nan.yaml": b"path: {type: line, start: [0, 0], heading_deg: 0, length_m: .nan}\n",
    "huge.yaml": b"path: {type: line, start: [0, 0], heading_deg: 0, length_m: 1e300}\n",
    "deep.yaml": b"a: " + b"[" * 5000 + b"]" * 5000 + b"\n",
    "billion.yaml": b"a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
                    b"c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\n"
                    b"e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: [*e, *e, *e, *e, *e, *e, *e, *e, *e]\n",
    "binary.yaml": bytes(range(256)) * 8,
    "obstacle-on-start.yaml": b"path: {type: line, start: [0, 0], heading_deg: 0, length_m: 16}\n"
                              b"robot: {x: 0, y: -1, radius: 1}\nobstacles: [{x: 0, y: -1, radius: 1}]\n",
}


def _bad_weights(good: str) -> dict[str, bytes]:
    doc = json.loads(good)
    wrong_version = dict(doc, version=99)
    wrong_shape = json.loads(good)
    wrong_shape["weights"]["W_a"] = [[1.0, 2.0]]
    nonfinite = good.replace(str(doc["weights"]["W_a"][0][0]), "NaN", 1)
    return {
        "truncated.json": good[: len(good) // 2].encode(),
        "wrong-version.json": json.dumps(wrong_version).encode(),
        "wrong-shape.json": json.dumps(wrong_shape).encode(),
        "nonfinite.json": nonfinite.encode(),
        "not-json.json": b"\x89PNG\r\n\x1a\n" + bytes(200),
        "list.json": b"[1, 2, 3]",
    }


def test_hostile_and_malformed_uploads_through_the_gui(lab, client, trained):
    _, good = lab.export_weights()
    before = lab.scenario
    cases = dict(HOSTILE_YAML, **_bad_weights(good))
    for name, content in cases.items():
        lab._set_message("")
        lab.gui._set(lab.gui.gui_files_msg, "content", "")
        client.upload(lab.gui.gui_upload, name, content)
        wait_until(lambda: "Could not load" in lab.gui.gui_files_msg.content, timeout=20,
                   what=f"a message about {name}")
        text = lab.gui.gui_files_msg.content
        assert name in text, text
        assert "Traceback" not in text and len(text) < 2000, text
        assert lab.scenario == before, f"{name} changed the scenario"
        assert lab.result is trained, f"{name} replaced the trained weights"
    assert not os.path.exists("/tmp/pwned-by-pdhp")
    # the trained weights are still exportable and the server still usable
    assert json.loads(lab.export_weights()[1])["weights"] == json.loads(good)["weights"]
    assert_alive(lab)


def test_a_50_mb_upload_is_refused_by_size_without_buffering_it(lab, client, trained):
    before = lab.scenario
    buffered = []
    states = lab.server.gui._current_file_upload_states
    big = b"{" + b" " * (50 * 1024 * 1024 - 2) + b"}"
    t = threading.Thread(target=lambda: client.upload(lab.gui.gui_upload, "big.json", big))
    t.start()
    while t.is_alive():
        buffered.append(sum(len(p) for s in list(states.values()) for p in list(s["parts"].values())))
        time.sleep(0.01)
    t.join()
    wait_until(lambda: "too large" in lab.gui.gui_files_msg.content, what="size refusal")
    assert "big.json" in lab.gui.gui_files_msg.content and "10 MB" in lab.gui.gui_files_msg.content
    assert max(buffered, default=0) == 0, "parts of the refused upload were buffered"
    assert not states
    assert lab.scenario == before and lab.result is trained
    # a size lie (declared small, sent big) is dropped by viser; the lab's own check
    # refuses anything larger than the limit that still arrives
    with pytest.raises(ValueError, match="too large"):
        lab.load_file("big.json", big)
    assert lab.result is trained
    assert_alive(lab)


def test_no_path_sent_by_a_client_is_opened(lab, client, monkeypatch, tmp_path):
    secret = tmp_path / "secret.yaml"
    secret.write_text("path: {type: arc, start: [0, 0], heading_deg: 0, radius: 9, angle_deg: 90}\n")
    opened = []
    real_open = builtins.open

    def spy(file, *a, **k):
        opened.append(str(file))
        return real_open(file, *a, **k)

    monkeypatch.setattr(builtins, "open", spy)
    before = lab.scenario
    for name in (str(secret), "../../" + secret.name, "file://" + str(secret), "C:\\x\\..\\secret.yaml"):
        lab.gui._set(lab.gui.gui_files_msg, "content", "")
        client.upload(lab.gui.gui_upload, name, b"not: [a scenario")
        wait_until(lambda: "Could not load" in lab.gui.gui_files_msg.content, what="refusal")
        assert "/" not in lab.gui.gui_files_msg.content.split("`")[1], "only the base name is shown"
    client.set_value(lab.gui.gui_preset, str(secret))
    time.sleep(0.3)
    lab.flush()
    monkeypatch.undo()
    assert not [f for f in opened if secret.name in f], opened
    assert lab.scenario == before
    assert files.display_name("/etc/passwd") == "passwd"
    assert files.display_name("..\\..\\x`<b>.json") == "xb.json"


# ----------------------------------------------------------------- load and faults
def test_five_clients_while_training_see_the_stream_and_consistent_controls(lab):
    url = lab.url.replace("http://", "ws://")
    lab.set_params(max_iter_phase1=12, max_iter_phase2=12, eps1=0.0, eps2=0.0)
    lab.set_pace("10 iterations/s")
    clients = [RawClient(url) for _ in range(5)]
    try:
        wait_until(lambda: len(lab.server.get_clients()) == 5, what="five clients")
        g = lab.gui
        wait_until(lambda: all(c.prop(g.gui_train, "disabled") is False for c in clients), what="initial state")
        clients[0].click(g.gui_train)
        wait_until(lambda: lab.state == "training", what="training started by client 0")
        # everyone sees the run: Train disabled, Stop enabled, the status advancing
        wait_until(lambda: all(c.prop(g.gui_train, "disabled") is True and c.prop(g.gui_stop, "disabled") is False
                               for c in clients), what="controls consistent while training")
        n0 = [c.n_updates for c in clients]
        assert lab.wait_iterations(5, timeout=30) >= 5
        wait_until(lambda: all(c.n_updates > n + 5 for c, n in zip(clients, n0)), what="all see the stream")
        # concurrent commands from different tabs: Train again (refused), Pause, Stop
        clients[1].click(g.gui_train)
        clients[2].click(g.gui_pause)
        wait_until(lambda: lab.state == "paused", what="paused by client 2")
        wait_until(lambda: all(c.prop(g.gui_pause, "label") == "Resume" for c in clients), what="Resume everywhere")
        clients[3].click(g.gui_stop)
        clients[4].click(g.gui_stop)
        wait_until(lambda: lab.state == "stopped", timeout=20, what="stopped by client 3/4")
        lab.flush()
        status = g.gui_status.content
        wait_until(lambda: all(c.prop(g.gui_status, "_markdown") == status for c in clients),
                   what="the same status line in every tab")
        assert status.startswith("**Stopped · Phase")
        for h in (g.gui_train, g.gui_pause, g.gui_stop, g.gui_export):
            vals = {c.prop(h, "disabled") for c in clients}
            assert vals == {h.disabled}, (h.label, vals)
        assert all(not c.closed.is_set() for c in clients)
    finally:
        for c in clients:
            c.close()
    wait_until(lambda: not lab.server.get_clients(), what="clients gone")
    assert_alive(lab)


def test_a_client_disconnecting_mid_download(lab, trained):
    url = lab.url.replace("http://", "ws://")
    other = RawClient(url)
    try:
        # the snapshot (~0.8 MB) goes in 256 KiB parts: the client drops the
        # connection when the first part arrives, i.e. mid-download
        c = RawClient(url, close_on="FileTransferPart")
        wait_until(lambda: len(lab.server.get_clients()) >= 2, what="clients")
        c.click(lab.gui.gui_snapshot)
        wait_until(c.closed.is_set, timeout=30, what="the client dropped mid-download")
        assert "FileTransferStartDownload" in c.seen
        for button in (lab.gui.gui_export, lab.gui.gui_save):    # and just before the download
            c = RawClient(url)
            wait_until(lambda: len(lab.server.get_clients()) >= 2, what="clients")
            c.click(button)
            c.ws.socket.close()
            c.close()
        wait_until(lambda: len(lab.server.get_clients()) == 1, timeout=20, what="dead clients dropped")
        # the other client and the lab carry on
        n = other.n_updates
        lab.set_params(alpha_a=0.25)
        wait_until(lambda: other.n_updates > n, what="the remaining client still served")
        assert lab.result is trained
        name, text = lab.export_weights()
        assert json.loads(text)["method"] == "pdhp"
    finally:
        other.close()
    assert_alive(lab)


@pytest.mark.parametrize("sig", [signal.SIGINT])
def test_serve_stops_cleanly_on_sigint_and_frees_the_port(tmp_path, sig):
    port = _free_port()
    env = dict(os.environ, PDHP_LAB_DATA=str(tmp_path / "data"))
    proc = start_serve(port, env)
    try:
        c = RawClient(f"ws://127.0.0.1:{port}")       # a connected client does not hold it up
        time.sleep(0.3)
        proc.send_signal(sig)
        assert proc.wait(timeout=15) == 0
        rest = proc.stdout.read()
        assert "Traceback" not in rest and "KeyboardInterrupt" not in rest, rest
        c.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert port_free(port)


@pytest.mark.parametrize("widget, value, read", [
    ("gui_or", 0.1, lambda lab: lab.scenario.obstacles[0].radius),          # below the slider's 0.3
    ("gui_rradius", 4.0, lambda lab: lab.scenario.robot.radius),             # above its 3
    ("gui_new_radius", 9.0, lambda lab: lab.new_radius),
    ("gamma", 0.9995, lambda lab: lab.scenario.params.gamma),               # above its 0.999
    ("beta_a", 1.5, lambda lab: lab.scenario.params.beta_a),                # above its 1
])
def test_a_value_typed_outside_its_slider_is_refused_and_the_box_put_back(lab, client, widget, value, read):
    """A slider's box takes any number, but the slider can only show its range: a value the box
    and the scene would disagree on is refused with the range, and the box shows the real one."""
    lab.select_obstacle(0)
    lab.flush()
    h = getattr(lab.gui, widget, None) or lab.gui._param_widgets[widget]    # a parameter's slider
    before = read(lab)
    client.set_value(h, value)
    wait_until(lambda: "outside this slider's range" in lab.message, what="the refusal")
    lab.flush()
    assert read(lab) == before and h.value == before
    assert f"{value:g} is outside this slider's range {h.min:g}–{h.max:g}" in lab.message
    assert_alive(lab)


def test_choosing_the_preset_again_after_an_edit_reloads_it(lab, client):
    """An edited preset shows as "(custom)" in the Preset box, so that picking the preset again
    is a change the page sends, and it reloads the preset as its file defines it."""
    lab.load_preset("circle")
    lab.flush()
    h = lab.gui.gui_preset
    assert h.value == "circle"
    o = lab.scenario.obstacles[0]
    lab.move_obstacle(0, o.x + 1.0, o.y)
    lab.flush()
    assert h.value == "(custom)" and lab.snapshot()["preset_unedited"] == ""
    client.set_value(h, "circle")
    wait_until(lambda: lab.scenario.obstacles[0].x == o.x, what="the preset reloaded")
    lab.flush()
    assert h.value == "circle"
    lab.set_params(mu=2.0)                    # a parameter is an edit of the preset too
    lab.flush()
    assert h.value == "(custom)"
    assert_alive(lab)
