"""End to end in headless Chromium (Playwright, sync API).

Run with ``pytest -m browser``. Chromium is the system one (/usr/bin/chromium);
``playwright install`` is never needed. Screenshots of the key states go to
test-artifacts/ (gitignored).
"""
from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

playwright_sync = pytest.importorskip("playwright.sync_api")

from pdhp_lab.app.lab import Lab  # noqa: E402
from pdhp_lab.weights import load_weights  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
ART = Path(__file__).resolve().parents[1] / "test-artifacts"
VIEWPORT = {"width": 1400, "height": 900}


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip("no /usr/bin/chromium")
    with playwright_sync.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def lab():
    lb = Lab(port=0, preset="no-obstacle", pace="4 iterations/s")
    yield lb
    lb.close()


def open_lab(browser, lab: Lab, accept_downloads: bool = False):
    ctx = browser.new_context(viewport=VIEWPORT, accept_downloads=accept_downloads)
    page = ctx.new_page()
    page.goto(lab.url)
    page.get_by_role("button", name="Train").wait_for(state="visible", timeout=30_000)
    dismiss_notifications(page)
    return ctx, page


def shot(page, name: str, settle: float = 0.6) -> None:
    ART.mkdir(exist_ok=True)
    time.sleep(settle)
    page.screenshot(path=str(ART / f"{name}.png"))


def dismiss_notifications(page) -> None:
    """Close viser's "software WebGL" notice so that it does not cover the scene."""
    note = page.locator("#webgl-software-rendering")
    try:
        note.wait_for(state="visible", timeout=4000)
        note.locator("button").first.click(timeout=2000)
        note.wait_for(state="detached", timeout=3000)
    except Exception:
        pass        # a GPU browser shows no such notice


# the status line's phase and pass: "Phase 1 · iteration 7/30"; a finished run whose last phase
# stopped before its cap: "Phase 2 converged at 28/30"
STATUS_RE = r"Phase (\d)(?: · iteration | converged at )(\d+)/(\d+)"


def status(page) -> str:
    txt = page.get_by_text(re.compile(STATUS_RE)).first.inner_text()
    return txt.strip()


def iteration_of(text: str) -> int:
    m = re.search(STATUS_RE, text)
    assert m, text
    return int(m.group(2))


def wait_until(cond, timeout=30.0, interval=0.05, what="condition"):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = cond()
        if v:
            return v
        time.sleep(interval)
    raise AssertionError(f"timed out waiting for {what}")


def scene_names(page) -> list[str]:
    return page.evaluate("Object.keys(window.__viserSceneTree.getState())")


def choose(page, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).first.click()
    page.get_by_role("option", name=option, exact=True).click()


def text_box(page, label: str):
    """The input of viser's text box labelled ``label`` (its label has no ``for`` that
    points at the input, unlike a number box's, so ``get_by_label`` does not find it), or of a
    slider's number box."""
    el = page.locator("label", has_text=re.compile("^" + re.escape(label) + "$")).first
    return el.locator("xpath=ancestor::div[.//input][1]").locator("input:not([type=hidden])").first


def client_of(lab: Lab):
    clients = list(lab.server.get_clients().values())
    assert clients, "no client connected"
    return clients[-1]


def project(lab: Lab, page, xyz) -> tuple[float, float]:
    """World point -> page pixel, from the client's camera (OpenCV convention)."""
    import viser.transforms as tf

    cam = client_of(lab).camera
    R = tf.SO3(np.asarray(cam.wxyz)).as_matrix()
    pc = R.T @ (np.asarray(xyz, float) - np.asarray(cam.position))
    box = page.evaluate("""() => {
        let best = null, area = 0;
        for (const c of document.querySelectorAll('canvas')) {
            const r = c.getBoundingClientRect();
            if (r.width * r.height > area) { area = r.width * r.height; best = r; }
        }
        return {x: best.x, y: best.y, w: best.width, h: best.height};
    }""")
    f = (box["h"] / 2) / math.tan(cam.fov / 2)
    return box["x"] + box["w"] / 2 + f * pc[0] / pc[2], box["y"] + box["h"] / 2 + f * pc[1] / pc[2]


def test_train_pause_stop_export_upload_edit(browser, lab, tmp_path):
    ctx, page = open_lab(browser, lab, accept_downloads=True)
    try:
        assert status(page).startswith("Ready · Phase 1 · iteration 0/")
        # no run yet: no empty charts, a line says when they come
        assert page.locator(".u-title").count() == 0
        assert page.get_by_text("appear with the first run").is_visible()
        # --- choose a preset
        page.get_by_role("tab", name="Scenario").click()
        choose(page, "Preset", "single-obstacle")
        wait_until(lambda: lab.scenario.name == "single-obstacle", what="preset loaded")
        wait_until(lambda: "/obstacles/0/body" in scene_names(page), what="obstacle drawn")
        shot(page, "01-preset-single-obstacle", settle=1.2)

        # --- no early stop on convergence, so that the run lasts (Parameters tab)
        page.get_by_role("tab", name="Parameters").click()
        page.get_by_text("Iterations", exact=True).click()      # open the folder
        for label in ("ε₁ (tolerance)", "ε₂ (tolerance)"):
            box = text_box(page, label)
            box.fill("0")
            box.press("Enter")
        wait_until(lambda: lab.scenario.params.eps1 == 0 and lab.scenario.params.eps2 == 0,
                   what="tolerances set from the GUI")

        # --- train, watch at least three iterations arrive
        page.get_by_role("tab", name="Run").click()
        page.get_by_role("button", name="Train").click()
        wait_until(lambda: iteration_of(status(page)) >= 3 and status(page).startswith("Training"),
                   timeout=60, what="3 iterations in the browser")
        wait_until(lambda: "/train/trajectories" in scene_names(page), timeout=10, what="trajectories drawn")
        titles = page.locator(".u-title")
        wait_until(lambda: titles.count() == 4, timeout=10, what="the four charts made")
        assert titles.first.inner_text() == "J_r1 per iteration (phase 1, Fig. 4)"
        assert not page.get_by_text("appear with the first run").is_visible()
        assert page.get_by_role("button", name="Train").is_disabled()
        shot(page, "02-training")
        # the rest of the run at 1 iteration/s (the pace applies from the next pass): the 60
        # passes at 4 it/s took 15 s, about what the steps below take on a loaded machine, and
        # the run ended once before Pause could be pressed
        choose(page, "Pace", "1 iteration/s")
        wait_until(lambda: lab.pace == "1 iteration/s", what="pace set from the GUI")

        # --- edits are refused while training, also typed into a slider's number box
        page.get_by_role("tab", name="Scenario").click()
        row = page.locator('xpath=//label[normalize-space()="Radius r [m]"]'
                           '/ancestor::div[contains(@class,"mantine-Flex-root")][1]')
        box = row.locator('xpath=.//input[not(@type="hidden")]').first
        r0 = lab.scenario.robot.radius
        # viser 1.1.1 locks a disabled slider's track but not its number box, so the box takes
        # typing: the lab refuses the value and puts the box back
        thumb = row.locator('[role="slider"]')
        wait_until(lambda: thumb.count() == 1 and thumb.get_attribute("aria-disabled") == "true",
                   timeout=10, what="the radius slider locked while training")
        assert box.is_enabled()
        box.fill("2.5")
        box.press("Enter")
        wait_until(lambda: "refused" in lab.message, timeout=10, what="refusal message")
        wait_until(lambda: float(box.input_value() or "nan") == r0, timeout=10, what="number box put back")
        assert lab.scenario.robot.radius == r0
        page.get_by_role("tab", name="Run").click()

        # --- pause / resume
        page.get_by_role("button", name="Pause").click()
        page.get_by_role("button", name="Resume").wait_for(timeout=5000)
        wait_until(lambda: status(page).startswith("Paused"), what="paused status")
        time.sleep(0.6)          # a pass in flight may still land
        it_paused = iteration_of(status(page))
        time.sleep(1.0)
        assert iteration_of(status(page)) == it_paused and lab.state == "paused"
        shot(page, "03-paused", settle=0.1)
        page.get_by_role("button", name="Resume").click()
        wait_until(lambda: iteration_of(status(page)) > it_paused, timeout=30, what="resumed progress")
        assert page.get_by_role("button", name="Pause").is_visible()

        # --- stop
        page.get_by_role("button", name="Stop").click()
        wait_until(lambda: status(page).startswith("Stopped"), timeout=30, what="stopped status")
        assert lab.state == "stopped"
        shot(page, "04-stopped", settle=1.0)

        # --- export weights: a real download whose JSON loads back
        page.get_by_role("tab", name="Files").click()
        with page.expect_download(timeout=15_000) as dl:
            page.get_by_role("button", name="Export weights").click()
        path = tmp_path / dl.value.suggested_filename
        dl.value.save_as(path)
        doc = json.loads(path.read_text())
        assert doc["format"] == "pdhp-lab-weights" and doc["scenario"]["name"] == "single-obstacle"
        loaded = load_weights(path.read_bytes(), str(path))
        assert loaded["weights"]["W_a"].shape == (5, 2)

        # --- upload it again: replayed and evaluated on the current scenario
        with page.expect_file_chooser(timeout=10_000) as fc:
            page.get_by_role("button", name="Upload weights or scenario").click()
        fc.value.set_files(str(path))
        wait_until(lambda: lab.result is not None and lab.result.kind == "upload", timeout=30,
                   what="uploaded weights evaluated")
        page.get_by_text(re.compile(r"Evaluated .*\.json")).first.wait_for(timeout=10_000)
        wait_until(lambda: "/replay/robot" in scene_names(page), timeout=10, what="replay robot drawn")
        page.get_by_role("tab", name="Run").click()
        shot(page, "05-uploaded-replay", settle=1.5)

        # --- export an offline HTML snapshot and open it with the network cut off
        page.get_by_role("tab", name="Files").click()
        with page.expect_download(timeout=60_000) as dl:
            page.get_by_role("button", name="Export snapshot").click()
        snap = tmp_path / dl.value.suggested_filename
        dl.value.save_as(snap)
        assert snap.suffix == ".html" and snap.stat().st_size > 100_000
        octx = browser.new_context(viewport=VIEWPORT)
        octx.route(re.compile(r"^(http|https|ws|wss)://"), lambda route: route.abort())
        try:
            op = octx.new_page()
            op.goto(snap.as_uri())
            wait_until(lambda: "/replay/robot" in op.evaluate(
                "window.__viserSceneTree ? Object.keys(window.__viserSceneTree.getState()) : []"),
                timeout=30, what="snapshot scene loaded offline")
            names = scene_names(op)
            assert {"/path/line", "/obstacles/0/body", "/replay/robot", "/replay/trace"} <= set(names)
            dismiss_notifications(op)
            shot(op, "09-snapshot-offline", settle=2.5)
        finally:
            octx.close()

        # --- add an obstacle with a canvas click, then drag it with its gizmo
        page.get_by_role("tab", name="Scenario").click()
        choose(page, "Mouse", "Add obstacle")
        wait_until(lambda: lab.mode == "Add obstacle", what="add-obstacle mode")
        n0 = len(lab.scenario.obstacles)
        x, y = project(lab, page, (12.0, 5.0, 0.0))
        page.mouse.click(x, y)
        wait_until(lambda: len(lab.scenario.obstacles) == n0 + 1, timeout=10, what="obstacle added by click")
        o = lab.scenario.obstacles[-1]
        assert abs(o.x - 12.0) < 1.0 and abs(o.y - 5.0) < 1.0, o
        i = len(lab.scenario.obstacles) - 1
        wait_until(lambda: f"/obstacles/{i}/body" in scene_names(page), what="new obstacle drawn")
        shot(page, "06-obstacle-added", settle=1.0)
        choose(page, "Mouse", "Orbit / select")
        # the new obstacle is selected: its gizmo shows X/Y arrows; drag the X arrow
        from pdhp_lab.app.scene import gizmo_scale
        scale = gizmo_scale(o.radius)
        x0, y0 = project(lab, page, (o.x + 0.7 * scale, o.y, 0.0))
        x1, y1 = project(lab, page, (o.x + 0.7 * scale + 4.0, o.y, 0.0))
        page.mouse.move(x0, y0)
        page.mouse.down()
        for k in range(1, 11):
            page.mouse.move(x0 + (x1 - x0) * k / 10, y0 + (y1 - y0) * k / 10)
            time.sleep(0.06)
        page.mouse.up()
        wait_until(lambda: lab.scenario.obstacles[i].x > o.x + 1.5, timeout=10, what="obstacle dragged")
        moved = lab.scenario.obstacles[i]
        assert abs(moved.y - o.y) < 0.5, "the drag should follow the X arrow"
        assert lab.stale
        shot(page, "07-obstacle-dragged", settle=1.0)
    finally:
        ctx.close()


def test_two_tabs_share_the_lab(browser, lab):
    ctx1, p1 = open_lab(browser, lab)
    ctx2, p2 = open_lab(browser, lab)
    try:
        wait_until(lambda: len(lab.server.get_clients()) == 2, what="two clients")
        lab.set_pace("as fast as possible")
        p1.get_by_role("button", name="Train").click()
        wait_until(lambda: lab.state == "done", timeout=60, what="run done")
        lab.flush()
        wait_until(lambda: status(p2).startswith("Done · Phase 1"), timeout=10, what="second tab updated")
        # the lab sends the status line in a batch of its own, before the scene geometry
        wait_until(lambda: "/train/trajectories" in scene_names(p2), timeout=10,
                   what="trajectories in the second tab")
        shot(p2, "08-second-tab-done", settle=1.0)
    finally:
        ctx1.close()
        ctx2.close()


def test_obstacles_placed_in_a_row_take_every_click(browser, lab):
    """Each obstacle placed is selected, and a selected obstacle's X arrow reaches 2 r_o + 2.5 m
    along x: the next obstacle of a row along x was clicked onto that arrow, which took the click
    (every other one was lost, without a word). The arrows show only in Orbit / select."""
    from pdhp_lab.app.scene import gizmo_scale

    ctx, page = open_lab(browser, lab)
    try:
        page.get_by_role("tab", name="Scenario").click()
        choose(page, "Mouse", "Add obstacle")
        wait_until(lambda: lab.mode == "Add obstacle", what="add-obstacle mode")
        n0 = len(lab.scenario.obstacles)
        step = 0.7 * gizmo_scale(lab.new_radius)        # each click on the last one's X arrow
        row = [(6.0 + step * k, -6.0) for k in range(5)]
        for k, (wx, wy) in enumerate(row):
            page.mouse.click(*project(lab, page, (wx, wy, 0.0)))
            wait_until(lambda: len(lab.scenario.obstacles) == n0 + k + 1, timeout=10,
                       what=f"obstacle {k + 1} of the row placed (got {len(lab.scenario.obstacles) - n0})")
            lab.flush()
            time.sleep(0.4)          # (the page has drawn it, selected, before the next click)
        assert lab.selected == n0 + 4
        got = [(o.x, o.y) for o in lab.scenario.obstacles[n0:]]
        assert all(math.hypot(a - c, b - d) < 0.5 for (a, b), (c, d) in zip(got, row)), got
        # Draw path: a waypoint on the selected obstacle's arrow is a waypoint
        choose(page, "Mouse", "Draw path")
        wait_until(lambda: lab.mode == "Draw path", what="draw mode")
        last = lab.scenario.obstacles[-1]
        page.mouse.click(*project(lab, page, (last.x + step, last.y, 0.0)))
        wait_until(lambda: len(lab.draft) == 1, timeout=10, what="the waypoint on the arrow")
        assert abs(lab.draft[0][0] - (last.x + step)) < 0.5
    finally:
        ctx.close()


def test_draw_path_by_clicks_and_panels(browser, lab):
    ctx, page = open_lab(browser, lab)
    try:
        page.get_by_role("tab", name="Scenario").click()
        choose(page, "Mouse", "Draw path")
        wait_until(lambda: lab.mode == "Draw path", what="draw mode")
        for wx, wy in ((5.0, 0.0), (15.0, 6.0), (25.0, 0.0), (35.0, -6.0)):
            page.mouse.click(*project(lab, page, (wx, wy, 0.0)))
            time.sleep(0.15)
        wait_until(lambda: len(lab.draft) == 4, timeout=10, what="4 waypoints")
        wait_until(lambda: "/draft/preview" in scene_names(page), what="live preview")
        assert all(abs(a - b) < 1.0 for p, q in zip(lab.draft, ((5, 0), (15, 6), (25, 0), (35, -6)))
                   for a, b in zip(p, q)), lab.draft
        shot(page, "10-draw-path-preview", settle=1.0)
        page.get_by_role("button", name="Undo last waypoint").click()
        wait_until(lambda: len(lab.draft) == 3, what="undo")
        page.get_by_role("button", name="Finish path").click()
        wait_until(lambda: lab.scenario.path.type == "spline", what="spline path")
        assert len(lab.scenario.path.waypoints) == 3
        page.get_by_role("tab", name="Parameters").click()
        shot(page, "11-parameters-tab", settle=0.5)
        page.get_by_role("tab", name="Help").click()
        page.get_by_text("The method.").wait_for(timeout=5000)
        shot(page, "12-help-tab", settle=0.5)
    finally:
        ctx.close()
