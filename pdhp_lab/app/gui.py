"""The lab's control panel (viser GUI): the tabs of ``panel/`` composed into one ``LabGui``.

Callbacks stay thin: each one calls one public ``Lab`` method and, if the lab refuses
(training running, invalid value), shows the reason and puts the widget back to the
scenario's value. ``refresh`` is called by the lab's view thread only; it sets a widget
property only when its value changed. Handles are named ``gui_*``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from viser import theme

from . import scene as draw
from .panel.base import PanelBase, help_text, logo_data_uri
from .panel.files import FilesPanel
from .panel.parameters import DIAG_SPECS, PARAM_SPECS, ParametersPanel
from .panel.run import RunPanel
from .panel.scenario import ScenarioPanel
from .panel.sweep import SweepPanel
from .state import Part

if TYPE_CHECKING:
    from .lab import Lab

__all__ = ["LabGui", "PARAM_SPECS", "DIAG_SPECS"]


class LabGui(RunPanel, ScenarioPanel, ParametersPanel, FilesPanel, SweepPanel, PanelBase):
    def __init__(self, lab: "Lab"):
        self.lab = lab
        self._init_base()
        gui = lab.server.gui
        self.gui = gui
        logo = logo_data_uri()
        gui.configure_theme(
            titlebar_content=theme.TitlebarConfig(
                buttons=(),
                image=theme.TitlebarImage(image_url_light=logo, image_url_dark=None,
                                          image_alt="pdhp-lab", href=None) if logo else None),
            control_width="large", show_share_button=False, brand_color=(40, 100, 200))
        gui.main_panel.dock_right()       # the scene keeps the rest of the window
        self._scenario_widgets: list = []
        self._build_controls()
        tabs = gui.add_tab_group()
        with tabs.add_tab("Run"):
            self._build_run_tab()
        with tabs.add_tab("Scenario"):
            self._build_scenario_tab()
        with tabs.add_tab("Parameters"):
            self._build_parameters_tab()
        with tabs.add_tab("Sweep"):
            self._build_sweep_tab()
        with tabs.add_tab("Files"):
            self._build_files_tab()
        with tabs.add_tab("Help"):
            gui.add_markdown(help_text())
            gui.add_html(draw.legend_html())

    def refresh(self, dirty: set, part: str = "all") -> None:
        """part "status": the status line, progress bar and buttons only (sent first, in their
        own batch); "rest": everything else; "all": both."""
        snap = self.lab.snapshot()
        self._refresh_controls(snap)
        if part == "status":
            return
        busy = snap["busy"]
        for h in self._scenario_widgets:
            self._set(h, "disabled", busy)
        self._set(self.gui_preset, "disabled", busy)
        self._refresh_files(snap)
        self._refresh_run(snap, dirty)
        self._refresh_sweep(snap, dirty)
        # (not on every "gui" frame: during a run only the status line changes)
        if dirty & {Part.SCENARIO, Part.SYNC, Part.OBSTACLES, Part.DRAFT}:
            self._refresh_scenario(snap)
            self._refresh_parameters(snap)
