"""The what-if lab in headless Chromium: the deployed rollout follows a typed position and a
gizmo drag, a slider retrains live, a sweep fills in cell by cell, a cell's button loads it.
Screenshots go to test-artifacts/ (look at them)."""
from __future__ import annotations

import re
import time

import pytest

from test_browser import (browser, choose, open_lab, project,  # noqa: F401
                          scene_names, shot, text_box, wait_until)

from pdhp_lab.app.lab import Lab
from pdhp_lab.app.scene import gizmo_scale

pytestmark = pytest.mark.browser


@pytest.fixture
def lab():
    lb = Lab(port=0, preset="single-obstacle", pace="as fast as possible")
    yield lb
    lb.close()


def page_text(page) -> str:
    return page.evaluate("document.body.innerText")


def whatif_number(page) -> int:
    m = re.findall(r"what-if (\d+)\)", page_text(page))
    return int(m[-1]) if m else 0


def slider_thumb(page, label: str):
    """The thumb of the viser slider labelled ``label`` (its label points at the slider)."""
    lab_el = page.locator("label", has_text=re.compile("^" + re.escape(label) + "$")).first
    fid = lab_el.get_attribute("for")
    return page.locator(f"[id='{fid}']").locator("[role=slider]").first


def test_the_deployed_rollout_follows_a_typed_position_and_a_drag(browser, lab):  # noqa: F811
    lab.train()
    assert lab.wait(timeout=120) == "done"
    ctx, page = open_lab(browser, lab)
    try:
        o = lab.scenario.obstacles[0]
        y_trained = o.y
        # --- typed: the selected obstacle's y in the Scenario tab
        page.get_by_role("tab", name="Scenario").click()
        choose(page, "Selected", "1")
        wait_until(lambda: lab.selected == 0, what="obstacle selected")
        yb = text_box(page, "y [m]")
        wait_until(lambda: yb.is_enabled(), what="obstacle fields enabled")
        yb.fill(str(o.y + 1.5))
        yb.press("Enter")
        wait_until(lambda: lab.scenario.obstacles[0].y == o.y + 1.5, what="obstacle moved by typing")
        wait_until(lambda: "/whatif/trajectory" in scene_names(page), what="what-if drawn in the page")
        page.get_by_role("tab", name="Run").click()
        wait_until(lambda: whatif_number(page) >= 1, what="what-if in the metrics panel")
        w = lab.snapshot()["whatif"]
        assert w.committed and w.scenario.obstacles[0].y == o.y + 1.5
        assert "deployed on the edited scene" in page_text(page)
        assert "trained on single-obstacle, deployed on the edited scene" in page_text(page)
        shot(page, "30-whatif-typed", settle=1.2)
        # --- dragged with its gizmo: previews while the mouse moves, the move on release
        page.get_by_role("tab", name="Scenario").click()
        choose(page, "Mouse", "Orbit / select")
        o = lab.scenario.obstacles[0]
        n0 = len(lab.whatif_times)
        before = lab.scenario
        scale = gizmo_scale(o.radius)
        x0, y0 = project(lab, page, (o.x, o.y + 0.7 * scale, 0.0))        # the Y arrow
        x1, y1 = project(lab, page, (o.x, o.y + 0.7 * scale - 3.0, 0.0))
        page.mouse.move(x0, y0)
        page.mouse.down()
        previews = 0
        for k in range(1, 13):
            page.mouse.move(x0 + (x1 - x0) * k / 12, y0 + (y1 - y0) * k / 12)
            time.sleep(0.08)
            w = lab.snapshot()["whatif"]
            if w is not None and not w.committed:
                previews += 1
                assert lab.scenario == before, "a preview does not change the scenario"
        page.mouse.up()
        wait_until(lambda: lab.scenario.obstacles[0].y < o.y - 1.5, timeout=10, what="obstacle dragged")
        wait_until(lambda: lab.snapshot()["whatif"].committed and
                   lab.snapshot()["whatif"].scenario == lab.scenario, what="what-if of the release")
        assert previews >= 2, f"{previews} previews while dragging"
        assert len(lab.whatif_times) - n0 >= 3
        page.get_by_role("tab", name="Run").click()
        shot(page, "31-whatif-dragged", settle=1.2)
        # --- resized in the r_o slider's number box: 1.6 times the trained radius back on the path;
        # its field moves out by 2.5 times the growth (deploy.RESIZE_GAIN), and the panel says so
        page.get_by_role("tab", name="Scenario").click()
        yb.fill(str(y_trained))
        yb.press("Enter")
        wait_until(lambda: lab.scenario.obstacles[0].y == y_trained, what="obstacle back on the path")
        rb = page.locator('xpath=//label[normalize-space()="r_o [m]"]'
                          '/ancestor::div[contains(@class,"mantine-Flex-root")][1]//input[not(@type="hidden")]').first
        rb.fill(str(1.6 * o.radius))
        rb.press("Enter")
        wait_until(lambda: abs(lab.scenario.obstacles[0].radius - 1.6 * o.radius) < 1e-9, what="obstacle resized")
        wait_until(lambda: (lab.snapshot()["whatif"].committed
                            and lab.snapshot()["whatif"].scenario == lab.scenario), what="what-if of the resize")
        w = lab.snapshot()["whatif"]
        assert w.metrics["success"], w.metrics
        page.get_by_role("tab", name="Run").click()
        wait_until(lambda: "field of the grown obstacle moved out (obstacle 1's by 1.50 m" in page_text(page),
                   what="the field shift named in the page")
        shot(page, "31b-whatif-resized", settle=1.2)
    finally:
        ctx.close()


def test_a_slider_retrains_live(browser, lab):  # noqa: F811
    ctx, page = open_lab(browser, lab)
    try:
        page.get_by_label("Retrain on change", exact=True).check()
        wait_until(lambda: lab.retrain_on_change, what="retrain on change ticked")
        wait_until(lambda: lab.state == "done" and not lab.snapshot()["live"]["running"], timeout=60,
                   what="the scene trained at once")
        assert lab.retrain_runs == 1
        page.get_by_role("tab", name="Parameters").click()
        thumb = slider_thumb(page, "log₁₀ μ")
        thumb.scroll_into_view_if_needed()
        time.sleep(0.3)
        box = thumb.bounding_box()
        mu0 = lab.scenario.params.mu
        page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        page.mouse.down()
        page.mouse.move(box["x"] + box["width"] / 2 + 40, box["y"] + box["height"] / 2, steps=8)
        page.mouse.up()
        t_release = time.perf_counter()
        wait_until(lambda: lab.scenario.params.mu > mu0 * 1.5, what="μ moved by the slider")
        mu = wait_until(lambda: (lab.result.scenario.params.mu if not lab.snapshot()["live"]["running"]
                                 and lab.result is not None else None), timeout=30, what="retrained result")
        assert mu == lab.scenario.params.mu
        page.get_by_role("tab", name="Run").click()
        wait_until(lambda: re.search(r"Retrained · Phase 2 (· iteration |converged at )\d+/30 .*success 1/1", page_text(page)),
                   timeout=10, what="the retrained result in the page")
        took = time.perf_counter() - t_release
        # the number box shows the value, to three digits (what the log slider sets)
        page.get_by_role("tab", name="Parameters").click()
        assert float(text_box(page, "μ (weight of B_o)").input_value()) == mu
        assert lab.retrain_runs >= 2
        shot(page, "32-slider-retrained", settle=0.8)
        print(f"slider released -> retrained result in the page: {took:.2f} s")
    finally:
        ctx.close()


def test_a_sweep_fills_in_and_a_cell_loads(browser, lab):  # noqa: F811
    ctx, page = open_lab(browser, lab)
    try:
        page.get_by_role("tab", name="Sweep").click()
        # one box at a time, each value in the lab before the next is typed: viser's client sends
        # the panel's input updates through one 50 ms throttle that keeps only the latest message,
        # so a box typed within 50 ms of the one before loses its update (the page shows the typed
        # value, the lab keeps the old one: the sweep then ran 3 x 8 cells and never showed "/9").
        # A person takes longer than 50 ms from one box to the next.
        for label, value, held in (("Axis 1 cells", 3, lambda: lab.gui._axis_widgets[0][3].value),
                                   ("Axis 2 cells", 3, lambda: lab.gui._axis_widgets[1][3].value),
                                   ("Seeds per cell", 4, lambda: lab.gui.gui_sw_seeds.value)):
            box = text_box(page, label)
            box.fill(str(value))
            box.press("Enter")
            wait_until(lambda: int(held()) == value, what=f"{label} = {value} in the lab")
        page.get_by_role("button", name="Run sweep").click()
        seen = set()

        def progress():
            m = re.search(r"Sweep (running|done) · (\d+)/9 cells", page_text(page))
            if m:
                seen.add(int(m.group(2)))
            return m and m.group(1) == "done"
        wait_until(progress, timeout=120, interval=0.02, what="sweep done in the page")
        assert len(seen) >= 3, f"the page saw the cells fill in: {sorted(seen)}"
        assert lab.sweep.cells_done == 9 and len(lab.sweep.rows[0]) == 36
        # the heatmap: every cell printed as successes of 4
        cells = re.findall(r"\b([0-4])/4\b", page_text(page))
        assert len(cells) >= 9, cells
        page.get_by_text("Load a cell", exact=False).first.scroll_into_view_if_needed()
        shot(page, "33-sweep-done", settle=0.8)
        # click the last cell of the second row: β_a = 0.1, μ = 100
        spec = lab.sweep.specs[0]
        row = page.get_by_text(re.compile(r"^β_a = 0\.1, μ =$")).first
        assert row.count() == 1
        group = page.locator("div", has=row).filter(has=page.get_by_role("button", name="100", exact=True)).last
        group.get_by_role("button", name="100", exact=True).click()
        wait_until(lambda: lab.scenario.params.mu == 100.0 and lab.scenario.params.beta_a == 0.1,
                   what="the cell's parameters loaded")
        wait_until(lambda: lab.result is not None and len(lab.result.metrics) == 4 and
                   not lab.snapshot()["live"]["running"], timeout=60, what="the cell's seeds trained")
        assert lab.n_seeds == 4 and spec.seeds == 4
        wait_until(lambda: "/train/bundle" in scene_names(page), what="the cell's bundle drawn")
        # the result says which cell it is, not "Retrained"
        wait_until(lambda: re.search(r"Trained sweep cell \d+ \(P-DHP, μ = 100, β_a = 0\.1\) · Phase 2",
                                     page_text(page)), what="the cell named in the status line")
        page.get_by_role("tab", name="Run").click()
        shot(page, "34-sweep-cell-loaded", settle=1.0)
    finally:
        ctx.close()
