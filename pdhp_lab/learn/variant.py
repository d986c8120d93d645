"""Readings of the paper where it is ambiguous: one frozen dataclass, a docstring per field.

``Variant()`` is the chosen reading; ``Variant.literal()`` the closest transcription of the
printed equations. docs/algorithm.md (D1-D22) and docs/learner-findings.md give the measured
effect of each field. This module imports nothing but the standard library.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace
from typing import Optional

import numpy as np

__all__ = ["Variant", "ACTIVATIONS", "SWITCH_OFF", "U_MAX_MODES"]

ACTIVATIONS = ("tanh", "linear")
SWITCH_OFF = ("step", "latch", "none")
U_MAX_MODES = ("total", "field")


def _whole(x) -> bool:
    """A whole number (2, 2.0, numpy's 2; not True, 2.5, inf or nan)."""
    return isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_)) and float(x).is_integer()


@dataclass(frozen=True)
class Variant:
    """How the learner reads the paper where the printed text is ambiguous or does not work."""

    literal_error_model: bool = False
    """Keep the printed "+ v(k)" in the e_y row of eq. (6) (NOTES 1; wrong, for comparison)."""

    feedforward_ur: bool = True
    """Actor output u = W_a^T h + u_r (NOTES 4); False: u = W_a^T h as printed in (25)."""

    activation: str = "tanh"
    """h_a = h_c element-wise: "tanh" (NOTES 5) or "linear" (the linear-quadratic check)."""

    feature_scale: tuple = (1.5, 1.25, 1.5, 1.5, 2.0)
    """With "tanh": h_i = s_i tanh(e_i / s_i) for e = [e_x, e_y, e_theta, e_v, e_omega], the same
    slope at e = 0 and saturating at s_i [m, m, rad, m/s, rad/s] instead of 1 (NOTES 5 does not
    name h; D19: the way back from an obstacle starts where tanh saturates). All 1: the
    element-wise tanh (literal)."""

    critic_field: str = "expanded"
    """Feature psi_o of rho_o in (28): "expanded" (the policy's phi_o of B_bar_o) or "tight" (B_o)."""

    side: str = "curve"
    """Passing side (D1): "offset" (away from the obstacle's offset to the path, left when
    head-on), "curve" (as "offset", but an obstacle within side_headon of the path where it bends
    is passed on the inside of the bend, D18) or "none" (the symmetric field, literal)."""

    side_headon: float = 0.25
    """With side "curve": an obstacle whose centre is within this [m] of the path counts as head-on
    and is passed on the inside of the path's bend there (|curvature| > 1e-3 1/m; else "offset")."""

    side_bias_deg: float = 75.0
    """Rotate phi_o by this angle [deg] towards the passing side (0 = literal; 70 until D22)."""

    side_fade: float = 0.0
    """The rotation of phi_o fades with the obstacle's bearing: b_o max(cos bearing, 0)^side_fade
    (full dead ahead, none abeam); 0 = the fixed rotation."""

    ubar_fade: float = 0.2
    """Path following gives way near an obstacle (D17): in phase 2 and the deployed law (35),
    actor-1's feedback W_a^T h(e) (not u_r) is scaled by prod_o w_o^ubar_fade,
    w_o = clip((d_o - r - r_o) / (r_d - r - r_o), 0, 1) (1 at the detection radius, 0 at the
    collision boundary); on the inputs ``ubar_fade_inputs`` names. 0 = off (literal)."""

    ubar_fade_inputs: str = "steer"
    """Which of actor-1's inputs give way (``ubar_fade``): "steer" (a_omega only; a_v keeps the
    robot level with the leader) or "both"."""

    switch_off: str = "step"
    """Algorithm 1 l. 27-28: "step" (literal: off while B_bar_o does not increase), "latch"
    (stays off until B_bar_o = 0), "none" (never off)."""

    normalized_phase2: bool = True
    """Normalised LMS step for rho_o (D6); False: the literal gradient of E_c,o."""

    actor_nlms: bool = True
    """Normalised LMS step for eta_o in control units (D6); False: the literal gradient of E_a,o."""

    actor_rate_scale: float = 0.0025
    """NLMS sub-actor rate = beta_a * this (beta_a = 0.4 -> 0.001; 1.0 = NLMS at beta_a)."""

    actor_rate_speed: bool = True
    """The NLMS sub-actor rate also scales with v_r / (1 m/s) (D13): the same learning per metre of
    path at every speed (a slow robot makes more steps, so more updates, per obstacle it passes).
    Unchanged at v_r = 1 m/s. False: the same rate per step at every speed."""

    critic_margin: float = 1.5
    """Extra support [m] of B_o in r_2 / (29) and in CS-RL's cost (D3; 2 m until D19); 0 = literal."""

    u_max: Optional[tuple] = (4.0, 8.0)
    """(|a_v|, |a_omega|) bounds [m/s^2, rad/s^2] (D7); None = literal (unbounded)."""

    u_max_mode: str = "total"
    """What u_max bounds: "total" (the applied u in phase 2 and deployment; phase 1 and e_bar
    stay unbounded) or "field" (sum_o eta_o phi_o only)."""

    full_target: bool = False
    """Add the policy's (du/de)^T terms to the phase-2 critic target (29) (NOTES 6, D9)."""

    eta_prior: float = 3.5
    """eta_o(0) = -eta_prior I + U(-s, s) (D4; 8 until D17, 6 until D19, 5 until D22); 0 = the paper's
    uniform initialisation."""

    cs_field: str = "tight"
    """CS-based RL shaping cost mu B: "tight" B_o (+ critic_margin) or "expanded" B_bar_o."""

    cs_side: bool = True
    """CS-based RL: rotate grad B in its critic target towards the passing side (side,
    side_bias_deg), the same symmetry break as P-DHP's phi_o."""

    cs_features: str = "field"
    """CS-based RL's features: "error" (h = tanh(e) only, the paper's structure: blind to the
    obstacle, 0/100; its deployed policy keeps learning online) or "field" (h = [tanh(e); phi_o]:
    per obstacle the gated field feature of the deployed law, with weights eta_o in the actor and
    rho_o in the critic; deployed by (35) with frozen weights)."""

    cs_warm: bool = True
    """CS-based RL with "field" features learns path following first: phase 1 is P-DHP's (no
    obstacles), then one shaped phase on the world with obstacles trains eta_o and rho_o from the
    robot's start, with W_a, W_c kept (D15). False: everything at once from random weights, in one
    phase (0/100). Ignored with "error" features."""

    cs_mu_ratio: bool = True
    """CS-based RL's shaping weight is mu * mean(diag Q1) / mean(diag Q2) (1000 with the paper's
    Q1 = I, Q2 = 0.001 I): its cost r_1 + mu_CS B weighs the barrier against tracking as P-DHP's r_2
    does (D15; with Q2 = 0 the scenario's mu). False: the scenario's mu, as P-DHP's (the paper gives
    one mu)."""

    cs_rate_scale: Optional[float] = 0.0005
    """CS-based RL's eta_o rate = alpha_a * this (D15; tuned, docs/learner-findings.md: 0.001 with
    the 90 deg sector, 0.0005 since D16's 75 deg one, where 0.001 stalls or collides on
    three-obstacles at 1.3-1.6 m/s). None: the P-DHP sub-actor's actor_rate_scale."""

    cs_eta_prior: Optional[float] = 5.0
    """CS-based RL's repulsive prior eta_o(0) = -cs_eta_prior I + U(-s, s) (D15, D17: searched
    with the give-way, docs/algorithm.md; 8 until D22, when it was searched again with the
    collision cone). None: eta_prior."""

    cs_ubar_fade: Optional[float] = 0.2
    """CS-based RL's give-way of actor-1 near obstacles (P-DHP's ubar_fade, D17), searched with its
    prior: 0.2 (0.25 until D22; before it, at 0.35 one seed of 100 collided on three-obstacles at
    1.6 m/s). None: ubar_fade."""

    hold_margin: Optional[float] = 0.8
    """The field term stays on while the robot is within r + r_o + hold_margin [m] of the obstacle,
    whatever Algorithm 1 l. 27-28, the detection sector and the collision cone say (D16; 0.35 until
    D22; above 1 m/s times v_r with hold_speed): an obstacle beside or just behind the robot is
    still known, so the narrow sector (Params.detect_half_angle_deg, 75 deg) cannot let the robot
    turn back into it. None: the paper's rule alone."""

    gate_hold: Optional[float] = 0.15
    """Within r + r_o + gate_hold [m] of the obstacle the field term also stays on where Algorithm 1
    l. 27-28 would switch it off (B_bar_o not rising: the robot moving away) (D20); ``hold_margin``
    is then the sector's override only. Between the two the robot may turn back towards the path
    as soon as it is past the closest approach, while the field still comes back on the moment it
    closes in again. 0.2 until D22. None: hold_margin for both (D16-D19)."""

    hold_speed: bool = True
    """D22: hold_margin grows with the leader's speed, hold_margin * max(1, v_r / (1 m/s)), so that a
    fast robot is held off the obstacle over the distance it covers while it turns away; the gate's
    hold (gate_hold) is kept. False: hold_margin at every speed (D16-D21)."""

    cone_margin: Optional[float] = 0.3
    """The collision cone (D22): the field term acts only while the robot's heading ray meets the
    circle of radius r + r_o + cone_margin [m] round the obstacle (or the robot is inside it), on
    top of the detection sector; within hold_margin it stays on. Once the robot heads past that
    circle, actor-1 alone steers it back, so that it leaves the obstacle on a tangent instead of
    parallel to the path. None: the sector alone (D16-D21)."""

    phase1_excite: Optional[float] = 1.5
    """Phase 1 (and CS-based RL) trains from the scene's e(0) with its lateral error e_y raised to
    at least this [m] (same sign; + when e_y = 0): a robot that starts on the path gives phase 1
    nothing to learn from (D12; 1.5 m since D14). Phase 2 and the deployed rollout start from the
    scene's own e(0). None: the paper's (train from the scene's start)."""

    phase1_excite_x: Optional[float] = 1.0
    """Phase 1's start also has its along-track error e_x raised to at least this [m]: the robot
    at least this far behind the leader, also where the scene puts it ahead (D14; ahead and
    faster, phase 1 diverges at 2 m/s). None: the scene's e_x."""

    phase1_e_v: Optional[float] = -0.5
    """Phase 1's start has the speed error e_v = v_r - v set to this [m/s] (-0.5: the robot 0.5 m/s
    faster than the leader, closing in) instead of the scene's (a robot at rest: e_v = v_r) (D14).
    Without along-track excitation phase 1 barely learns the a_v loop, and a fast robot is still
    0.1-0.4 m behind at the end of the path after a late detour. None: the scene's e_v."""

    phase1_e_theta: Optional[float] = 0.0
    """Phase 1's start has the heading error e_theta set to this [rad] (0: the robot parallel to the
    path, D16). From the scene's heading, a robot heading away from a curving path makes phase 1
    diverge in its first pass (14 of 5 060 random-scene runs). None: the scene's e_theta."""

    phase1_gamma: Optional[float] = None
    """The discount of phase 1's passes, in (0, 1]: the costate target (23), u_d of (26) and J_r1
    (P-DHP's phase 1, CS-based RL's warm start, and the only phase of CS-based RL as printed).
    Phase 2 keeps Params.gamma. None: Params.gamma, the paper's one gamma for both phases. Not a
    departure: a switch for the finding that the paper's gamma = 0.95 makes actor-1 return to the
    path slowly (docs/learner-findings.md, "D20" and "MPC-lc with the learner's discount")."""

    phase2_gain: float = 1.5
    """P-DHP's phase-2 rates, sub-critic (30) and sub-actor (34), are this times their base values
    for the first ``phase2_decay_from`` passes, then decay by ``phase2_decay`` per pass (D21): the
    detour tightens in fewer passes, and then the weights settle, so that phase 2 stops on eps_2
    within its 30 passes. 1 (and phase2_decay 1): constant rates (literal). CS-based RL keeps its
    own rates."""

    phase2_decay_from: int = 18
    """Passes of phase 2 at ``phase2_gain`` times the base rates before they decay (D21)."""

    phase2_decay: float = 0.55
    """Per-pass factor of phase 2's rates after ``phase2_decay_from`` passes, in (0, 1]: pass i
    learns at gain * decay^(i - decay_from) (D21). 1: no decay."""

    stop_patience: int = 2
    """A phase stops once |dJ_r| <= eps |J_r| on this many consecutive passes (D11; 1 = literal)."""

    phase1_nlms: bool = True
    """Phase 1 / CS-RL: steps (24), (27) divided by 1 + |h|^2 (D8); False: literal."""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type == "bool" and not isinstance(v, bool):
                raise ValueError(f"Variant.{f.name} must be true or false, got {v!r}")
            if f.type in ("float", "int") or (f.type == "Optional[float]" and v is not None):
                if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                    raise ValueError(f"Variant.{f.name} must be a finite number, got {v!r}")
        for name in ("critic_margin", "actor_rate_scale", "eta_prior", "side_headon", "ubar_fade", "side_fade"):
            if getattr(self, name) < 0:
                raise ValueError(f"Variant.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("cs_rate_scale", "cs_eta_prior", "cs_ubar_fade", "hold_margin", "gate_hold", "cone_margin"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ValueError(f"Variant.{name} must be >= 0 or None, got {getattr(self, name)!r}")
        if self.u_max is not None:
            try:
                object.__setattr__(self, "u_max", tuple(float(x) for x in self.u_max))
            except (TypeError, ValueError):
                raise ValueError(f"Variant.u_max must be two positive bounds (a_v, a_ω) or None, "
                                 f"got {self.u_max!r}") from None
        for name, allowed in (("activation", ACTIVATIONS), ("switch_off", SWITCH_OFF),
                              ("u_max_mode", U_MAX_MODES), ("critic_field", ("expanded", "tight")),
                              ("side", ("offset", "curve", "none")), ("ubar_fade_inputs", ("steer", "both")),
                              ("cs_field", ("tight", "expanded")), ("cs_features", ("error", "field"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"Variant.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.u_max is not None and (len(self.u_max) != 2 or min(self.u_max) <= 0):
            raise ValueError(f"Variant.u_max must be two positive bounds or None, got {self.u_max!r}")
        fs = self.feature_scale
        if (not isinstance(fs, (tuple, list)) or len(fs) != 5
                or not all(isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x) and x > 0
                           for x in fs)):
            raise ValueError(f"Variant.feature_scale must be five positive numbers, got {fs!r}")
        object.__setattr__(self, "feature_scale", tuple(float(x) for x in fs))
        for name in ("phase1_excite", "phase1_excite_x"):
            if getattr(self, name) is not None and not float(getattr(self, name)) > 0.0:
                raise ValueError(f"Variant.{name} must be > 0 or None, got {getattr(self, name)!r}")
        if self.phase1_gamma is not None and not 0.0 < self.phase1_gamma <= 1.0:
            raise ValueError(f"Variant.phase1_gamma must be in (0, 1] or None, got {self.phase1_gamma!r}")
        if not self.phase2_gain > 0.0:
            raise ValueError(f"Variant.phase2_gain must be > 0, got {self.phase2_gain!r}")
        if not 0.0 < self.phase2_decay <= 1.0:
            raise ValueError(f"Variant.phase2_decay must be in (0, 1], got {self.phase2_decay!r}")
        for name, least in (("phase2_decay_from", 0), ("stop_patience", 1)):
            x = getattr(self, name)
            if not (_whole(x) and x >= least):
                raise ValueError(f"Variant.{name} must be a whole number >= {least}, got {x!r}")

    def phase2_rate(self, i: int) -> float:
        """The factor of P-DHP's phase-2 rates in pass i (1, 2, ...) (D21)."""
        n = int(self.phase2_decay_from)
        return float(self.phase2_gain) * (1.0 if i <= n else float(self.phase2_decay) ** (i - n))

    def hold_at(self, v_r: float) -> float:
        """The sector's hold [m] at the leader speed v_r [m/s] (D16, D22; hold_margin not None)."""
        return float(self.hold_margin) * (max(1.0, float(v_r)) if self.hold_speed else 1.0)

    def prior(self, method: str) -> float:
        """The repulsive prior of ``method``'s field weights eta_o(0) (D4; CS-based RL's, D15)."""
        if method == "cs-rl" and self.cs_eta_prior is not None:
            return float(self.cs_eta_prior)
        return float(self.eta_prior)

    def give_way(self, method: str) -> float:
        """The exponent of D17's give-way for ``method`` (0: off)."""
        if method == "cs-rl" and self.cs_ubar_fade is not None:
            return float(self.cs_ubar_fade)
        return float(self.ubar_fade)

    @classmethod
    def from_mapping(cls, d: dict, base: Optional["Variant"] = None) -> "Variant":
        """``base`` (default: the chosen reading) with the fields of the mapping ``d`` (from YAML or
        JSON: lists become tuples); ValueError naming the field for an unknown or invalid one."""
        names = [f.name for f in fields(cls)]
        for k in d:
            if k not in names:
                raise ValueError(f"unknown field {k!r} (one of {', '.join(names)})")
        try:
            return replace(cls() if base is None else base,
                           **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
        except TypeError as exc:
            raise ValueError(str(exc)) from None

    @classmethod
    def literal(cls) -> "Variant":
        return cls(critic_field="tight", side="none", side_bias_deg=0.0, switch_off="step",
                   normalized_phase2=False, actor_nlms=False, actor_rate_scale=1.0, critic_margin=0.0,
                   u_max=None, full_target=False, eta_prior=0.0, phase1_nlms=False, stop_patience=1,
                   phase2_gain=1.0, phase2_decay=1.0,
                   phase1_excite=None, phase1_excite_x=None, phase1_e_v=None, phase1_e_theta=None,
                   hold_margin=None, gate_hold=None, cone_margin=None, hold_speed=False, ubar_fade=0.0, feature_scale=(1.0, 1.0, 1.0, 1.0, 1.0), actor_rate_speed=False,
                   cs_features="error", cs_warm=False, cs_mu_ratio=False,
                   cs_rate_scale=None, cs_eta_prior=None, cs_ubar_fade=None)
