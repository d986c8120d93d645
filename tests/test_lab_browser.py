"""End to end in headless Chromium: the MPC baselines in the method selector,
the comparison overlay, the restore offer of an autosave and bad input typed
into the page. Screenshots go to test-artifacts/ (look at them).
"""
from __future__ import annotations

import re
import time

import pytest

from test_app import short_scenario
from test_browser import browser, choose, open_lab, scene_names, shot, text_box, wait_until  # noqa: F401

from pdhp_lab import autosave
from pdhp_lab.app.lab import Lab
from pdhp_lab.app.panel.base import PanelBase

pytestmark = pytest.mark.browser


def status_line(page) -> str:
    return page.get_by_text(re.compile(r"(Phase \d · iteration|MPC-(lc|dc) · step) \d+/\d+")).first.inner_text()


def choose_method(page, label: str) -> None:
    page.get_by_label("Method", exact=True).first.click()
    page.get_by_role("option", name=label, exact=True).click()


@pytest.fixture
def mpc_lab(tmp_path, monkeypatch):
    monkeypatch.setenv("PDHP_LAB_DATA", str(tmp_path / "data"))
    lb = Lab(port=0, scenario=short_scenario(length=12.0, obstacles=((6.0, 0.3, 1.0),)),
             pace="as fast as possible")
    yield lb
    lb.close()


def test_mpc_in_the_method_selector_and_overlay(browser, mpc_lab):  # noqa: F811
    lab = mpc_lab
    ctx, page = open_lab(browser, lab)
    try:
        choose_method(page, "MPC-lc")
        wait_until(lambda: lab.method == "mpc-lc", what="MPC-lc chosen in the page")
        wait_until(lambda: status_line(page).startswith("Ready · MPC-lc · step 0/"), what="MPC status line")
        page.get_by_role("button", name="Train").click()
        wait_until(lambda: "Running · MPC-lc · step" in status_line(page) or lab.state == "done",
                   timeout=20, what="MPC running in the page")
        wait_until(lambda: lab.state == "done", timeout=60, what="MPC run done")
        wait_until(lambda: status_line(page).startswith("Done · MPC-lc"), timeout=10, what="done in the page")
        page.get_by_text("solver failures").first.wait_for(timeout=10_000)
        names = scene_names(page)
        assert "/train/mpc" in names and "/compare/mpc-lc" in names
        assert page.get_by_role("button", name="Play replay").is_enabled()
        # an MPC learns nothing: no learning curves (the replay's a_v, a_ω charts are there)
        assert page.locator(".u-title", has_text="J_r1 per iteration").count() == 0

        choose_method(page, "P-DHP")
        wait_until(lambda: lab.method == "pdhp", what="P-DHP chosen")
        page.get_by_role("button", name="Train").click()
        wait_until(lambda: lab.state == "training" or lab.state == "done", timeout=10, what="training")
        wait_until(lambda: lab.state == "done", timeout=60, what="P-DHP run done")
        wait_until(lambda: page.locator(".u-title", has_text="J_r1 per iteration").is_visible(), timeout=10,
                   what="the learning curves of the P-DHP run")
        wait_until(lambda: {"/compare/pdhp", "/compare/mpc-lc"} <= set(scene_names(page)), timeout=10,
                   what="both results overlaid")
        shot(page, "20-method-selector-top", settle=1.5)
        page.get_by_text("Compare methods", exact=True).scroll_into_view_if_needed()
        shot(page, "20-method-selector-and-overlay", settle=0.5)

        # untick P-DHP: its overlay goes, MPC-lc stays
        page.get_by_label("P-DHP", exact=True).uncheck()
        wait_until(lambda: "pdhp" not in lab.overlay, what="overlay unticked")
        wait_until(lambda: "/compare/pdhp" not in scene_names(page), what="overlay removed")
        assert "/compare/mpc-lc" in scene_names(page)
        page.get_by_label("P-DHP", exact=True).check()
        wait_until(lambda: "/compare/pdhp" in scene_names(page), what="overlay back")

        # an edit makes the kept results stale (dashed, pale, marked in the table)
        lab.move_obstacle(0, 6.0, -0.6)
        wait_until(lambda: page.get_by_text("stale", exact=True).count() >= 2, timeout=10, what="stale rows")
        shot(page, "21-overlay-stale", settle=1.2)
    finally:
        ctx.close()


def test_restore_offer_in_the_page(browser, tmp_path, monkeypatch):  # noqa: F811
    monkeypatch.setenv("PDHP_LAB_DATA", str(tmp_path / "data"))
    saved = short_scenario(obstacles=((9.0, 1.0, 1.3),))
    autosave.save_scenario_autosave(saved)
    lab = Lab(port=0, preset="no-obstacle", autosave=True)
    try:
        ctx, page = open_lab(browser, lab)
        try:
            page.get_by_text("Last session found").wait_for(timeout=10_000)
            assert lab.scenario.name == "no-obstacle", "an autosave must not be restored silently"
            shot(page, "22-restore-offer", settle=1.0)
            page.get_by_role("button", name="Restore last session").click()
            wait_until(lambda: lab.scenario == saved, timeout=10, what="session restored")
            page.get_by_role("button", name="Restore last session").wait_for(state="hidden", timeout=10_000)
            wait_until(lambda: "/obstacles/0/body" in scene_names(page), what="restored obstacle drawn")
        finally:
            ctx.close()
    finally:
        lab.close()


def test_out_of_range_typed_into_a_number_box_is_refused(browser, mpc_lab):  # noqa: F811
    lab = mpc_lab
    ctx, page = open_lab(browser, lab)
    try:
        before = lab.scenario
        page.get_by_role("tab", name="Parameters").click()
        page.get_by_text("Potential fields", exact=True).click()      # open the folder
        box = text_box(page, "κ_o (gain of B_o)")
        box.fill("-5")
        box.press("Enter")
        # the box has no minimum of its own: the lab refuses the value and puts the box back
        wait_until(lambda: "params.kappa_o: must be > 0, got -5" in lab.message, timeout=10, what="refusal")
        wait_until(lambda: box.input_value() == f"{before.params.kappa_o:g}", timeout=10, what="box put back")
        assert lab.scenario.params.kappa_o == before.params.kappa_o
        page.get_by_role("tab", name="Scenario").click()
        page.get_by_text("Robot", exact=True).first.scroll_into_view_if_needed()
        # an obstacle on the robot's start, typed into the selected obstacle's x, y
        lab.select_obstacle(0)
        xb = text_box(page, "x [m]")
        wait_until(lambda: xb.is_enabled(), what="obstacle fields enabled")
        xb.fill(str(before.robot.x))          # (x = 0, y = 0.3): within r + r_o of the start
        xb.press("Enter")
        wait_until(lambda: "robot's start" in lab.message, timeout=10, what="refusal message")
        page.get_by_text(re.compile("overlaps the robot's start")).first.wait_for(timeout=10_000)
        assert lab.scenario.obstacles == before.obstacles
        wait_until(lambda: float(xb.input_value()) == before.obstacles[0].x, timeout=10, what="x put back")
        shot(page, "23-obstacle-on-start-refused", settle=0.5)
    finally:
        ctx.close()


def test_a_typed_parameter_is_kept_exactly_in_the_page(browser, mpc_lab):  # noqa: F811
    """The log-scale fields' boxes take what a researcher types: viser's number box turned
    1e4 into 14 and 0.000001 into 0 (it drops the e and the digits past its step)."""
    lab = mpc_lab
    ctx, page = open_lab(browser, lab)
    try:
        page.get_by_role("tab", name="Parameters").click()
        page.get_by_text("Iterations", exact=True).click()         # open the folder
        page.get_by_text("Q₂ diagonal", exact=True).click()
        p = lab.scenario.params
        for label, text, now in (("μ (weight of B_o)", "1e4", lambda p: p.mu == 1e4),
                                 ("ε₁ (tolerance)", "0.000001", lambda p: p.eps1 == 1e-6),
                                 ("μ_c (sub-critic W_c)", "2.5E-5", lambda p: p.mu_c == 2.5e-5),
                                 ("Q₂[e_y]", "0.00003", lambda p: p.Q2 == (p.Q2[0], 3e-5) + p.Q2[2:]),
                                 # a linear slider's own box: decimals past its step 0.01 are kept
                                 ("α_a (actor-1 rate)", "0.125", lambda p: p.alpha_a == 0.125),
                                 ("β_a (sub-actor rate)", "0.005", lambda p: p.beta_a == 0.005),
                                 # its first key, 0, is below the slider's 0.5: not refused while typing
                                 ("γ (discount)", "0.9", lambda p: p.gamma == 0.9)):
            box = text_box(page, label)
            box.scroll_into_view_if_needed()
            box.fill("")
            box.type(text, delay=40)                # key by key: '1', '1e', '1e4'
            wait_until(lambda: now(lab.scenario.params), timeout=10, what=f"{label} = {text} in the lab")
            assert box.input_value() == text        # the box keeps what was typed
        time.sleep(PanelBase.refusal_pause + 0.3)   # a refusal of γ's first key, 0, would have come by now
        assert lab.message == "", lab.message       # no half-typed text was refused
        assert lab.scenario.params.Q2[0] == p.Q2[0]
        shot(page, "24-typed-exactly", settle=0.5)
        page.get_by_role("tab", name="Scenario").click()
        # slider boxes of the scene, key by key: '0' (below the range: 0.3 / 0.2) then '0.', '0.55'.
        # Refusing the '0' at once put the box back, and the keys after it made 0.55 into 1.55.
        choose(page, "Selected", "1")
        wait_until(lambda: lab.selected == 0, what="obstacle selected")
        for label, text, now in (("r_o [m]", "0.55", lambda: lab.scenario.obstacles[0].radius == 0.55),
                                 ("Speed v_r [m/s]", "0.55", lambda: lab.scenario.v_r == 0.55),
                                 ("Speed v_r [m/s]", "1.25", lambda: lab.scenario.v_r == 1.25)):
            box = text_box(page, label)
            box.scroll_into_view_if_needed()
            wait_until(lambda: box.is_enabled(), what=f"{label} enabled")
            box.fill("")
            box.type(text, delay=40)
            wait_until(now, timeout=10, what=f"{label} = {text} in the lab")
            time.sleep(PanelBase.refusal_pause + 0.3)       # no refusal comes after the typing
            assert box.input_value() == text and now()
        assert lab.message == "", lab.message
        page.get_by_role("tab", name="Parameters").click()
        # a text that is no number: refused once the typing pauses, and the box put back
        box = text_box(page, "μ (weight of B_o)")
        box.fill("ten")
        wait_until(lambda: "params.mu: 'ten' is not a number" in lab.message, timeout=10, what="refusal")
        wait_until(lambda: box.input_value() == "10000", timeout=10, what="the box put back")
        assert lab.scenario.params.mu == 1e4
    finally:
        ctx.close()


def test_numbers_typed_as_people_type_them_in_the_scenario_tab(browser, mpc_lab):  # noqa: F811
    """What viser's number boxes did with real typing (a tester found each): 100 typed into
    Length (minimum 2) became 200 (the 1 was clamped to 2 in the box, then 0, 0 appended);
    x typed 4, a pause, .5 became 254.5 (the 4 was refused and put back, then .5 appended);
    -0.5 became 0.5 (the box shows -0 as 0); 2.5 iterations became 25."""
    lab = mpc_lab
    ctx, page = open_lab(browser, lab)
    try:
        page.get_by_role("tab", name="Scenario").click()
        choose(page, "Selected", "1")
        wait_until(lambda: lab.selected == 0, what="obstacle selected")

        def typed(label, *parts, pause=0.0):
            box = text_box(page, label)
            box.scroll_into_view_if_needed()
            wait_until(lambda: box.is_enabled(), what=f"{label} enabled")
            box.fill("")
            for k, part in enumerate(parts):
                if k:
                    time.sleep(pause)
                box.type(part, delay=60)
            return box
        b = typed("Length [m]", "100")
        wait_until(lambda: lab.scenario.path.length == 100.0, timeout=10, what="length 100")
        b = typed("x [m]", "4", ".5", pause=1.0)            # a slow typist: 1 s between the keys
        wait_until(lambda: lab.scenario.obstacles[0].x == 4.5, timeout=10, what="x 4.5")
        b2 = typed("Start y [m]", "-0.5")
        wait_until(lambda: lab.scenario.robot.y == -0.5, timeout=10, what="robot y -0.5")
        b3 = typed("y [m]", "1e0")
        wait_until(lambda: lab.scenario.obstacles[0].y == 1.0, timeout=10, what="obstacle y 1e0")
        time.sleep(PanelBase.refusal_pause + 0.5)           # no refusal comes after the typing
        assert (b.input_value(), b2.input_value(), b3.input_value()) == ("4.5", "-0.5", "1e0")
        assert lab.scenario.path.length == 100.0 and lab.scenario.obstacles[0].x == 4.5
        assert lab.scenario.robot.y == -0.5 and lab.message == "", lab.message
        # a value the box does not take: refused by name once the typing pauses, and put back
        page.get_by_role("tab", name="Parameters").click()
        page.get_by_text("Iterations", exact=True).click()
        it0 = lab.scenario.params.max_iter_phase1
        b = typed("phase 1 passes", "2.5")
        wait_until(lambda: "params.max_iter_phase1: '2.5' is not a whole number" in lab.message, timeout=10,
                   what="the refusal")
        wait_until(lambda: b.input_value() == str(it0), timeout=10, what="the box put back")
        b = typed("phase 1 passes", "1e1")
        wait_until(lambda: lab.scenario.params.max_iter_phase1 == 10, timeout=10, what="10 iterations")
        shot(page, "25-typed-as-people-type", settle=0.5)
    finally:
        ctx.close()


def test_a_50_mb_upload_is_refused_in_the_page(browser, mpc_lab, tmp_path):  # noqa: F811
    lab = mpc_lab
    big = tmp_path / "big-weights.json"
    with open(big, "wb") as fh:
        fh.write(b"{")
        fh.truncate(50 * 1024 * 1024)
    before = lab.scenario
    ctx, page = open_lab(browser, lab)
    try:
        page.get_by_role("tab", name="Files").click()
        button = page.get_by_role("button", name="Upload weights or scenario")
        with page.expect_file_chooser(timeout=10_000) as fc:
            button.click()
        fc.value.set_files(str(big))
        page.get_by_text(re.compile(r"big-weights\.json: 52\.4 MB is too large")).first.wait_for(timeout=30_000)
        assert lab.scenario == before
        wait_until(lambda: button.is_enabled(), timeout=10, what="upload button usable again")
        shot(page, "24-upload-too-large", settle=0.5)
        # and a normal upload still works afterwards
        name, text = lab.scenario_yaml()
        small = tmp_path / name
        small.write_text(text)
        with page.expect_file_chooser(timeout=10_000) as fc:
            button.click()
        fc.value.set_files(str(small))
        page.get_by_text(re.compile(r"Loaded scenario 'short'")).first.wait_for(timeout=15_000)
    finally:
        ctx.close()
    assert not lab.server.gui._current_file_upload_states


def test_cs_rl_trains_both_of_its_phases_in_the_page(browser, mpc_lab):  # noqa: F811
    """D15: CS-based RL learns path following (phase 1), then its obstacle terms (phase 2); the
    Run tab says where phase 1 starts (D12, D14)."""
    lab = mpc_lab
    ctx, page = open_lab(browser, lab)
    try:
        choose_method(page, "CS-based RL")
        wait_until(lambda: lab.method == "cs-rl", what="CS-based RL chosen in the page")
        page.get_by_role("button", name="Train").click()
        note = page.get_by_text(re.compile(r"Phase 1 trains from 1\.00 m behind the leader, 1\.50 m off the path"))
        note.first.wait_for(timeout=20_000)
        # once, in the Run tab below its tab bar (on the message line above the tabs it moved them
        # down at every Train)
        assert note.count() == 1
        assert note.first.bounding_box()["y"] > page.get_by_role("tab", name="Run").bounding_box()["y"]
        wait_until(lambda: lab.state == "done", timeout=60, what="CS-based RL run done")
        wait_until(lambda: re.match(r"Done · Phase 2( · iteration | converged at )\d+/\d+", status_line(page)), timeout=10,
                   what="phase 2 in the status line")
        assert "/compare/cs-rl" in scene_names(page)
        shot(page, "22-cs-rl-two-phases", settle=1.5)
    finally:
        ctx.close()
