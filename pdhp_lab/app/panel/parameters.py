"""The Parameters tab: every learner parameter of Section 4.1.1.

Positive scale parameters (μ, μ_c, κ_o, κ̄_o, the tolerances, the initial-weight scale and the
diagonal weights Q₁, R₁, Q₂, R₂ as s·I) get a slider on a log scale (its position is log₁₀ of
the value, marked at the powers of ten) with a text box under it (``NumberBox``): the slider
sets the value rounded to three significant digits, a typed value (``0.00025``, ``1e-6``) is
kept exactly. viser's own number box would not do that: it drops the ``e`` of ``1e4`` and the
digits past its step. Rates and distances keep linear sliders; iteration counts are integer
boxes.
"""
from __future__ import annotations

import math
from typing import Any

from .base import NumberBox, exact_text, typed_decimals

__all__ = ["ParametersPanel", "PARAM_SPECS", "DIAG_SPECS", "PARAM_NOTE", "log_position", "log_value"]

# (field, label, widget, min, max, step, hint); widget "log": min/max are the slider's value range,
# its text box takes any value the parameter allows; "int": a text box of whole numbers min..max.
# The step is the linear sliders' (unused by the text boxes)
PARAM_SPECS = {
    "Phase 1 · path following": [
        ("gamma", "γ (discount)", "slider", 0.5, 0.999, 0.001, "discount factor γ"),
        ("alpha_a", "α_a (actor-1 rate)", "slider", 0.0, 1.0, 0.01, "actor-1 learning rate, eq. (27)"),
        ("alpha_c", "α_c (critic-1 rate)", "slider", 0.0, 1.0, 0.01, "critic-1 learning rate, eq. (24)"),
    ],
    "Phase 2 · obstacle avoidance": [
        ("mu", "μ (weight of B_o)", "log", 1e-3, 1e3, 0.01, "weight of the barrier B_o in r_2"),
        ("mu_c", "μ_c (sub-critic W_c)", "log", 1e-5, 1.0, 0.0001, "weight of W_c in the sub-critic, eq. (28)"),
        ("beta_a", "β_a (sub-actor rate)", "slider", 0.0, 1.0, 0.01, "sub-actor learning rate, eq. (34)"),
        ("beta_c", "β_c (sub-critic rate)", "slider", 0.0, 1.0, 0.01, "sub-critic learning rate, eq. (30)"),
    ],
    "Potential fields": [
        ("kappa_o", "κ_o (gain of B_o)", "log", 0.01, 1000.0, 0.1, "gain of B_o, eq. (11)"),
        ("kappa_bar_o", "κ̄_o (gain of B̄_o)", "log", 0.1, 100000.0, 1.0, "gain of the expanded field, eq. (37)"),
        ("delta_o", "δ_o [m]", "slider", 0.05, 3.0, 0.05, "relaxation distance of B_o, eq. (36); below r + r_o"),
        ("delta_bar_o", "δ̄_o [m]", "slider", 0.1, 20.0, 0.1, "relaxation distance of B̄_o; below r_d"),
        ("r_d", "r_d (detection) [m]", "slider", 1.0, 20.0, 0.5, "detection radius, Assumption 1"),
        ("detect_half_angle_deg", "sector half-angle [°]", "slider", 10.0, 180.0, 5.0,
         "half-angle of the detection sector"),
    ],
    "Iterations": [
        ("max_iter_phase1", "phase 1 passes", "int", 0, 500, 1, "the most passes phase 1 runs (it stops earlier on ε₁)"),
        ("max_iter_phase2", "phase 2 passes", "int", 0, 500, 1, "the most passes phase 2 runs (it stops earlier on ε₂; 0: phase 1 only)"),
        ("eps1", "ε₁ (tolerance)", "log", 1e-6, 0.1, 0.0001, "stop phase 1 when |ΔJ_r1| ≤ ε₁ |J_r1|"),
        ("eps2", "ε₂ (tolerance)", "log", 1e-6, 0.1, 0.0001, "stop phase 2 when |ΔJ_r2| ≤ ε₂ |J_r2|"),
        ("init_scale", "initial weights ±", "log", 1e-3, 10.0, 0.01, "weights ~ U(−s, s)"),
    ],
}
# diagonal matrices: (field, label, n, group, slider range of s)
DIAG_SPECS = [
    ("Q1", "Q₁", 5, "Phase 1 · path following", (1e-4, 1e2)),
    ("R1", "R₁", 2, "Phase 1 · path following", (1e-5, 1e1)),
    ("Q2", "Q₂", 5, "Phase 2 · obstacle avoidance", (1e-6, 1e1)),
    ("R2", "R₂", 2, "Phase 2 · obstacle avoidance", (1e-6, 1e1)),
]
_E = ("e_x", "e_y", "e_θ", "e_v", "e_ω")
_U = ("a_v", "a_ω")

PARAM_NOTE = ("Changes apply to the **next run**: a running training keeps the values it "
              "started with (press Stop, then Train). With **Retrain on change** ticked, every change "
              "trains afresh at once. Scenario edits (path, obstacles, robot, v_r) are locked while "
              "Train runs. A *log₁₀* slider moves its value by factors of ten (the marks are the values); the box under it "
              "takes any value exactly as typed (0.00025, 1e-6), applied half a second after the last keystroke.")


def log_position(v: float, lo: float, hi: float) -> float:
    """The slider position of value v: log10(v), clamped to [log10 lo, log10 hi]."""
    a, b = math.log10(lo), math.log10(hi)
    if not (isinstance(v, (int, float)) and math.isfinite(v)) or v <= 0:
        return a
    return float(min(max(math.log10(v), a), b))


def log_value(x: float) -> float:
    """The value of slider position x: 10^x with three significant digits."""
    v = 10.0 ** float(x)
    return float(f"{v:.3g}")


def _marks(lo: float, hi: float) -> tuple:
    a, b = math.ceil(math.log10(lo) - 1e-9), math.floor(math.log10(hi) + 1e-9)
    step = 1 if b - a <= 4 else 2
    return tuple((float(e), f"1e{e}" if e not in (0, 1, 2) else ("1", "10", "100")[e]) for e in range(a, b + 1, step))


class ParametersPanel:
    def _build_parameters_tab(self) -> None:
        gui, lab = self.gui, self.lab
        gui.add_markdown(PARAM_NOTE)
        self.gui_reset_params = gui.add_button("Reset to paper values",
                                               hint="Section 4.1.1 of the paper (keeps the seed)")
        self.gui_reset_params.on_click(lambda ev: self._call(ev, lab.reset_params))
        self._param_widgets: dict[str, Any] = {}        # field -> its number box (or linear slider)
        self._log_sliders: dict[str, tuple] = {}        # field -> (slider, lo, hi)
        self._diag_widgets: dict[str, tuple] = {}       # field -> (number box of s, entries)
        p = lab.scenario.params
        with gui.add_folder("Run"):
            gui.add_markdown("The method is chosen above **Train**. The MPCs use Q₁, R₁ as their "
                             "stage cost and ignore the seeds (one deterministic run).")
            self.gui_nseeds = gui.add_text("Number of seeds", str(lab.n_seeds),
                                           hint="Random initialisations trained at once (Fig. 8), 1-100")
            self.gui_seed = gui.add_text("Seed", str(int(p.seed)), hint="the first seed, 0 to 2³² - 1")
            self._nseeds_box = NumberBox(self, self.gui_nseeds, lambda v: lab.set_run_options(n_seeds=v),
                                         "number of seeds", integer=True, lo=1, hi=100)
            self._seed_box = NumberBox(self, self.gui_seed, lambda v: lab.set_params(seed=v), "params.seed",
                                       integer=True)
        for group, specs in PARAM_SPECS.items():
            with gui.add_folder(group, expand_by_default=group.startswith("Phase")):
                for name, label, kind, lo, hi, step, hint in specs:
                    self._param_widget(name, label, kind, lo, hi, step, hint, getattr(p, name))
                for name, label, n, g, rng in DIAG_SPECS:
                    if g == group:
                        self._diag_widget(name, label, n, rng, getattr(p, name))

    def _param_widget(self, name, label, kind, lo, hi, step, hint, v) -> None:
        gui, lab = self.gui, self.lab
        if kind == "slider":
            h = gui.add_slider(label, lo, hi, step, float(min(max(v, lo), hi)), hint=hint)
            typed_decimals(h, digits=6)          # 0.125 typed stays 0.125 (the drag keeps the step)
            self._on_input(h, lambda ev: self._input(
                ev, lambda: lab.set_params(**{name: self._in_range(h, f"params.{name}")}), revert=True))
            self._param_widgets[name] = h
            return
        if kind == "log":
            s = gui.add_slider(f"log₁₀ {label.split(' (')[0]}", math.log10(lo), math.log10(hi), 0.01,
                               log_position(v, lo, hi), marks=_marks(lo, hi), hint=f"{hint} (log scale)")
            self._on_input(s, lambda ev: self._input(
                ev, lambda: lab.set_params(**{name: log_value(s.value)}), revert=True))
            self._log_sliders[name] = (s, lo, hi)
            h = gui.add_text(label, exact_text(v), hint=f"{hint}; typed exactly (e.g. 0.001 or 1e-3), "
                             "applied when you stop typing")
            whole = {}
        else:                            # an iteration count: a whole number, typed exactly
            h = gui.add_text(label, exact_text(v), hint=f"{hint}; a whole number {lo}-{hi}")
            whole = {"integer": True, "lo": lo, "hi": hi}
        self._param_widgets[name] = NumberBox(self, h, lambda x: lab.set_params(**{name: x}), f"params.{name}",
                                              **whole)

    def _diag_widget(self, name, label, n, rng, vals) -> None:
        gui, lab = self.gui, self.lab
        names = _E if n == 5 else _U
        lo, hi = rng
        s = gui.add_slider(f"log₁₀ s of {label}", math.log10(lo), math.log10(hi), 0.01, log_position(vals[0], lo, hi),
                           marks=_marks(lo, hi), hint=f"{label} = s·I: s on a log scale")
        scal = gui.add_text(f"{label} = s·I, s", exact_text(vals[0]),
                            hint=f"set every diagonal entry of {label} (typed exactly, e.g. 1e-3)")
        with gui.add_folder(f"{label} diagonal", expand_by_default=False):
            entries = tuple(gui.add_text(f"{label}[{names[k]}]", exact_text(vals[k]),
                                         hint="typed exactly (e.g. 0.001 or 1e-3)")
                            for k in range(n))
        self._on_input(s, lambda ev: self._input(
            ev, lambda: lab.set_params(**{name: (log_value(s.value),) * n}), revert=True))
        scal_box = NumberBox(self, scal, lambda x: lab.set_params(**{name: (x,) * n}), f"params.{name}")
        entry_boxes = tuple(
            NumberBox(self, eh, lambda x, k=k: lab.set_params(**{name: self._diag_with(name, k, x)}),
                      f"params.{name}[{k}]")
            for k, eh in enumerate(entries))
        self._diag_widgets[name] = (scal_box, entry_boxes)
        self._log_sliders[name] = (s, lo, hi)

    def _diag_with(self, name: str, k: int, v: float) -> tuple:
        cur = list(getattr(self.lab.scenario.params, name))
        cur[k] = float(v)
        return tuple(cur)

    # ------------------------------------------------------------ refresh (view thread)
    def _refresh_parameters(self, snap) -> None:
        p = snap["scenario"].params
        for name, h in self._param_widgets.items():
            v = getattr(p, name)
            if isinstance(h, NumberBox):
                h.show(float(v))
            else:                        # a linear slider (a float parameter)
                self._set(h, "value", float(v))
        for name, (scal, entries) in self._diag_widgets.items():
            vals = getattr(p, name)
            if len(set(vals)) == 1:
                scal.show(float(vals[0]))
            else:                           # no single s: the diagonal below says what Q is
                scal.blank()
            for eh, v in zip(entries, vals):
                eh.show(float(v))
        for name, (s, lo, hi) in self._log_sliders.items():
            v = getattr(p, name)
            v = v[0] if isinstance(v, tuple) else v
            self._set(s, "value", round(log_position(float(v), lo, hi), 2))
        self._nseeds_box.show(float(snap["n_seeds"]))
        self._seed_box.show(float(p.seed))

