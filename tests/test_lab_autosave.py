"""Autosave in the lab (issue 6, item 4): the scenario after every change, the
weights after every finished training, an offer to restore at the next start
(never a silent restore). PDHP_LAB_DATA points to a temporary folder.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from test_app import port_free, short_scenario

from pdhp_lab import autosave
from pdhp_lab.app.lab import Lab, LabBusy
from pdhp_lab.scenario_io import loads_scenario


@pytest.fixture
def data(tmp_path, monkeypatch) -> Path:
    d = tmp_path / "data"
    monkeypatch.setenv("PDHP_LAB_DATA", str(d))
    return d


def make_lab(**kw) -> Lab:
    kw.setdefault("scenario", short_scenario())
    return Lab(port=0, pace="as fast as possible", autosave=True, **kw)


def saved_scenario(d: Path):
    return loads_scenario((d / autosave.SCENARIO_FILE).read_bytes(), "autosave")


def test_every_change_and_every_finished_training_is_saved(data):
    lab = make_lab()
    try:
        assert lab.restore_offer is None and not lab.gui.gui_restore.visible
        assert not (data / autosave.SCENARIO_FILE).exists(), "nothing is written before a change"
        lab.add_obstacle(12.0, 3.0, 0.8)
        assert lab.autosave_flush()
        assert saved_scenario(data) == lab.scenario
        lab.set_params(alpha_a=0.3)
        lab.set_robot(theta=0.1)
        assert lab.autosave_flush()
        assert saved_scenario(data) == lab.scenario
        assert not (data / autosave.WEIGHTS_FILE).exists()
        lab.train()
        assert lab.wait(timeout=60) == "done"
        assert lab.autosave_flush()
        w = json.loads((data / autosave.WEIGHTS_FILE).read_text())
        assert w["weights"] == json.loads(lab.export_weights()[1])["weights"]
        # written atomically: no temporary files left behind
        assert sorted(p.name for p in data.iterdir()) == [autosave.SCENARIO_FILE, autosave.WEIGHTS_FILE]
        # a stopped run does not replace the weights of the finished one
        before = (data / autosave.WEIGHTS_FILE).read_bytes()
        lab.set_pace("1 iteration/s")
        lab.train()
        lab.wait_iterations(1, timeout=30)
        assert lab.stop() == "stopped"
        assert lab.autosave_flush()
        assert (data / autosave.WEIGHTS_FILE).read_bytes() == before
    finally:
        lab.close()


def test_a_retrained_result_is_saved_too(data):
    """Retrain on change (on by default in pdhp-lab serve) installs its training as the shown
    run: its weights are saved like a Train's, so that a restart offers them."""
    lab = make_lab()
    try:
        lab.set_retrain_on_change(True)
        lab.set_params(mu=2.0)
        wait_for = __import__("test_lab_faults").wait_until
        wait_for(lambda: lab.retrain_runs >= 1 and lab.result is not None and lab.result.live, timeout=60,
                 what="the retrained result")
        assert lab.autosave_flush()
        w = json.loads((data / autosave.WEIGHTS_FILE).read_text())
        assert w["weights"] == json.loads(lab.export_weights()[1])["weights"]
        assert w["scenario"]["params"]["mu"] == 2.0
    finally:
        lab.close()


def test_a_restarted_lab_offers_to_restore_and_restores_on_request(data):
    lab = make_lab()
    try:
        lab.add_obstacle(12.0, 3.0, 0.8)
        lab.train()
        assert lab.wait(timeout=60) == "done"
        edited, trained = lab.scenario, lab.result.metrics[0]
        weights = json.loads(lab.export_weights()[1])["weights"]
    finally:
        lab.close()
    lab = make_lab(scenario=None, preset="no-obstacle")
    port = lab.port
    try:
        offer = lab.restore_offer
        assert offer is not None and offer.scenario == edited and offer.weights is not None
        assert lab.scenario.name == "no-obstacle", "never restored silently"
        lab.flush()
        g = lab.gui
        assert g.gui_restore.visible and g.gui_fresh.visible and g.gui_restore_md.visible
        assert "Last session found" in g.gui_restore_md.content and "short" in g.gui_restore_md.content
        # refused while training
        lab.train()
        with pytest.raises(LabBusy, match="training is running"):
            lab.restore_session()
        lab.stop()
        g._call(type("Ev", (), {"client": None})(), lab.restore_session)     # the button
        assert lab.restore_offer is None
        assert lab.scenario == edited
        res = lab.result
        assert res is not None and res.kind == "upload"
        assert res.metrics[0]["path_length_m"] == pytest.approx(trained["path_length_m"], rel=1e-9)
        assert json.loads(lab.export_weights()[1])["weights"] == weights
        assert "Restored the last session" in lab.message
        lab.flush()
        assert not g.gui_restore.visible and not g.gui_fresh.visible
    finally:
        lab.close()
    assert port_free(port)


def test_start_fresh_keeps_the_current_scenario(data):
    autosave.save_scenario_autosave(short_scenario(obstacles=((9.0, 2.0, 1.5),)))
    lab = make_lab(scenario=None, preset="no-obstacle")
    try:
        assert lab.restore_offer is not None
        lab.dismiss_restore()
        assert lab.restore_offer is None and lab.scenario.name == "no-obstacle"
        with pytest.raises(LabBusy, match="no autosaved session"):
            lab.restore_session()
        lab.flush()
        assert not lab.gui.gui_restore.visible
        # the next change replaces the autosave
        lab.set_v_r(1.3)
        assert lab.autosave_flush()
        assert saved_scenario(data).name == "no-obstacle"
    finally:
        lab.close()


def test_a_damaged_autosave_is_reported_and_ignored(data):
    data.mkdir(parents=True)
    (data / autosave.SCENARIO_FILE).write_bytes(b"path: {type: zigzag")
    (data / autosave.WEIGHTS_FILE).write_bytes(b'{"format": "pdhp-lab-weights", "version": 1')
    lab = make_lab()
    try:
        assert lab.restore_offer is None
        assert "autosaved scenario ignored" in lab.message and "autosaved weights ignored" in lab.message
        lab.flush()
        assert "Autosave" in lab.gui.gui_message.content
        lab.train()
        assert lab.wait(timeout=60) == "done"
    finally:
        lab.close()


def test_an_unwritable_data_dir_gives_a_warning_not_a_crash(tmp_path, monkeypatch):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the data folder should be")
    monkeypatch.setenv("PDHP_LAB_DATA", str(blocker))
    lab = make_lab()
    try:
        lab.add_obstacle(12.0, 3.0, 0.8)
        assert lab.autosave_flush()
        assert "Autosave failed" in lab.message
        lab.train()
        assert lab.wait(timeout=60) == "done"
        assert lab.result.kind == "training"
    finally:
        lab.close()


def test_a_weights_only_autosave_is_evaluated_on_the_current_scenario(data):
    lab = make_lab()
    try:
        lab.train()
        assert lab.wait(timeout=60) == "done"
        assert lab.autosave_flush()
    finally:
        lab.close()
    assert not (data / autosave.SCENARIO_FILE).exists()      # no edit, so no scenario autosaved
    lab = make_lab()
    try:
        assert lab.restore_offer is not None and lab.restore_offer.scenario is None
        lab.restore_session()
        assert lab.result.kind == "upload" and lab.result.source == "autosaved weights"
    finally:
        lab.close()


def test_the_default_lab_writes_nothing(data):
    lab = Lab(port=0, scenario=short_scenario())
    try:
        lab.add_obstacle(12.0, 3.0, 0.8)
        assert lab.autosave_flush()
    finally:
        lab.close()
    assert not data.exists()
