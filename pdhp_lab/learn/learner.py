"""P-DHP (Section 3, Algorithm 1) and the CS-based RL baseline: weights, schedule, results.

The passes themselves are the compiled kernel (``kernel.pass1`` / ``kernel.pass2``); this class
holds the weights of N seeds (W_a (N, 5, 2), W_c (N, 5, 5), eta (N, n, 2, 2), rho (N, n, 5, 2)),
runs the passes of each phase until every seed has converged, records the histories, detects
divergence and builds the result. Every seed is independent: its weights come from its own
``numpy.random.default_rng(seed)`` and no quantity mixes seeds, so seed k of a batch equals seed
k run alone, bit for bit, for every thread count.

Phase 1 (eqs. 13-17, 22-27): one iteration = one pass of K steps along the path in the error
model (6), weights updated online at every step and carried over to the next pass (NOTES 10).
Phase 2 (eqs. 18-21, 28-35): W_a and W_c frozen, one sub-critic rho_o and sub-actor eta_o per
obstacle. CS-based RL (Section 4.1.2): phase 1's structure on the world with obstacles, mu B_o
in the stage cost, no field term in the policy. docs/algorithm.md maps each equation to the
kernel's helpers and records every reading (``Variant``) with its measured evidence.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterator, Optional, Sequence

import numpy as np

from ..config import Scenario
from ..evaluate import leader_of
from ..model import tracking_error
from . import kernel as K
from .policy import PDHPPolicy, deployed
from .setup import LAUNCH_LOCK, consts, init_weights, leader_array, obstacle_table, pack
from .variant import Variant

__all__ = ["Learner", "PassResult", "TrainResult", "W_MAX", "CHUNK_SEED_STEPS", "phase1_start", "phases",
           "max_passes"]

W_MAX = 1e6               # |weight| beyond this counts as divergence
CHUNK_SEED_STEPS = 40_000  # a pass runs in kernel calls of about this many seed-steps (10-20 ms), so
#                            pause and stop take effect within a chunk even on a long pass (K = 200 000:
#                            docs/algorithm.md, "Speed"); a K = 1000 pass of up to 40 seeds is one call


def phase1_start(e0: np.ndarray, variant: Variant) -> np.ndarray:
    """e(0) of phase 1's passes (and CS-based RL's): the scene's e0 with |e_y| raised to at least
    ``variant.phase1_excite`` [m], same sign, + when e_y = 0 (also -0.0) (D12); e_x raised to at
    least ``phase1_excite_x`` [m] (the robot behind the leader) and e_v set to ``phase1_e_v``
    [m/s] (D14), e_theta to ``phase1_e_theta`` [rad]. None keeps the scene's component."""
    e = np.array(e0, dtype=float)
    y = variant.phase1_excite
    if y is not None and abs(e[1]) < y:
        e[1] = float(y) if e[1] >= 0.0 else -float(y)
    if variant.phase1_excite_x is not None:
        e[0] = max(e[0], float(variant.phase1_excite_x))
    if variant.phase1_e_v is not None:
        e[3] = float(variant.phase1_e_v)
    if variant.phase1_e_theta is not None:
        e[2] = float(variant.phase1_e_theta)
    return e


def cs_warm(method: str, n_obs: int, variant: Variant) -> bool:
    """CS-based RL warm-started (D15): P-DHP's phase 1 without obstacles, then its shaped phase
    with the obstacle features (only where it has obstacles and sees them)."""
    return method == "cs-rl" and n_obs > 0 and variant.cs_features == "field" and variant.cs_warm


def phases(method: str, n_obs: int, variant: Variant) -> list[int]:
    """The phases a training runs: P-DHP 1 and 2 (1 alone without obstacles); CS-based RL one
    phase, or P-DHP's phase 1 then its shaped phase 2 when warm-started (D15)."""
    if not n_obs:
        return [1]
    if method == "cs-rl":
        return [1, 2] if cs_warm(method, n_obs, variant) else [1]
    return [1, 2]


def max_passes(sc: Scenario, method: str, variant: Variant = Variant()) -> int:
    """The most passes a training of ``method`` on ``sc`` runs: the caps of its phases."""
    P = sc.params
    return sum(P.max_iter_phase1 if ph == 1 else P.max_iter_phase2 for ph in phases(method, len(sc.obstacles), variant))


@dataclass
class PassResult:
    """One pass (iteration), per seed."""

    J: np.ndarray                       # (N,) J_r of the pass
    q: np.ndarray                       # (K+1, M, 2) positions of the first M seeds [m]
    q_nominal: Optional[np.ndarray]     # (K+1, M, 2) the nominal e_bar's positions (phase 2) or None
    eta: Optional[np.ndarray]           # (N, n, 2, 2) after the pass (phase 2) or None
    clearance: np.ndarray               # (N,) min ||q - q_o|| - r - r_o over the pass [m] (inf: no obstacles)
    diverged: np.ndarray                # (N,) bool


@dataclass(frozen=True)
class TrainResult:
    status: str                       # "done" or "stopped"
    method: str
    seeds: tuple[int, ...]
    metrics: list = field(default_factory=list)   # per seed dict (metrics.json "seeds" entries)
    weights: list = field(default_factory=list)   # per seed weights dict (weights.py format)
    rollout: object = None            # evaluate.Rollout of the deployed policy (the first M seeds stored)
    variant: object = None            # Variant the run used (recorded in weights files)


class Learner:
    """Trains N seeds at once; driven pass by pass by ``Trainer`` or a plain loop:

        L = Learner(scenario, "pdhp", seeds=range(100))
        for phase in L.phases():
            for iteration, pass_result in L.iterate(phase):
                ...
        result = L.result()          # or, without the loop: result = L.train()

    ``keep``: how many seeds' trajectories each pass and the final rollout store (the first
    ``keep`` seeds; None = all). Metrics, J and clearance always cover every seed.
    """

    def __init__(self, sc: Scenario, method: str = "pdhp", seeds: Sequence[int] = (0,),
                 variant: Variant = Variant(), keep: Optional[int] = None):
        if method not in ("pdhp", "cs-rl"):
            raise ValueError(f"method must be 'pdhp' or 'cs-rl', got {method!r}")
        self.sc = sc
        self.method = method
        self.seeds = tuple(int(s) for s in seeds)
        if not self.seeds:
            raise ValueError("at least one seed is needed")
        self.variant = variant
        self.lead = leader_of(sc)
        self.K = self.lead.K
        self.N = len(self.seeds)
        self.keep = self.N if keep is None else max(0, min(int(keep), self.N))
        self.P = sc.params
        self.n_obs = len(sc.obstacles)
        self.obs = obstacle_table(sc, variant)
        self.c = consts(sc, variant, method)
        self.cv = pack(self.c)
        self.cv1 = self.cv                                # phase 1's constants
        self.cs_warm = cs_warm(method, self.n_obs, variant)   # P-DHP's phase 1, then the shaped phase
        sc1 = sc if variant.phase1_gamma is None else sc.with_params(gamma=variant.phase1_gamma)
        if self.cs_warm:
            self.cv1 = pack(consts(sc1, variant, "pdhp"))                 # phase 1 without obstacles
            self.cv = pack(self.c._replace(ca1=0.0, cc1=0.0))             # W_a, W_c kept in phase 2
        elif sc1 is not sc:
            self.cv1 = pack(consts(sc1, variant, method))                 # phase 1's own discount
        self.lead_k = leader_array(self.lead)
        n = self.n_obs
        ws = [init_weights(s, n, self.P.init_scale) for s in self.seeds]
        self.W_a = np.stack([w["W_a"] for w in ws])
        self.W_c = np.stack([w["W_c"] for w in ws])
        self.eta = np.stack([w["eta"] for w in ws])
        self.rho = np.stack([w["rho"] for w in ws])
        if variant.prior(method) and n:
            self.eta -= variant.prior(method) * np.eye(2)
        self.eta_init = self.eta.copy()
        self.e0 = tracking_error(self.lead.p_r[0], np.asarray(sc.robot.p0, dtype=float))
        self.e0_phase1 = phase1_start(self.e0, variant)     # phase 1 (and CS-RL) from here
        self.diverged = np.zeros(self.N, dtype=bool)
        self.diverged_at: list[Optional[tuple[int, int]]] = [None] * self.N
        self.iters = {1: np.zeros(self.N, dtype=int), 2: np.zeros(self.N, dtype=int)}
        # per phase and seed: stopped by the eps criterion (not by the pass cap or a divergence)
        self.converged = {1: np.zeros(self.N, dtype=bool), 2: np.zeros(self.N, dtype=bool)}
        self._J = {ph: np.full((self.N, self.max_iterations(ph)), np.nan) for ph in (1, 2)}
        self._eta_hist = np.zeros((self.N, self.max_iterations(2), n, 2, 2))
        self._clear_hist = np.zeros((self.N, self.max_iterations(2)))

    # -- histories (lists per seed, as in metrics.json) ----------------------------
    def _hist(self, a: np.ndarray, phase: int) -> list:
        return [a[j, :self.iters[phase][j]].tolist() for j in range(self.N)]

    @property
    def J_r1(self) -> list[list[float]]:
        return self._hist(self._J[1], 1)

    @property
    def J_r2(self) -> list[list[float]]:
        return self._hist(self._J[2], 2)

    @property
    def eta_hist(self) -> list[list]:
        return self._hist(self._eta_hist, 2)

    @property
    def clear_hist(self) -> list[list[float]]:
        return self._hist(self._clear_hist, 2)

    # -- schedule ---------------------------------------------------------------
    def phases(self) -> list[int]:
        return phases(self.method, self.n_obs, self.variant)

    def max_iterations(self, phase: int) -> int:
        return self.P.max_iter_phase1 if phase == 1 else self.P.max_iter_phase2

    def iterate(self, phase: int, poll: Callable[[], None] = lambda: None) -> Iterator[tuple[int, PassResult]]:
        """Run passes of ``phase`` until every live seed converged (Algorithm 1 l. 12, 25: the
        relative change of J_r is <= eps on ``stop_patience`` consecutive passes) or the maximum
        count. ``poll()`` is called between passes and between the chunks of a long pass (the
        trainer's pause and stop)."""
        eps = self.P.eps1 if phase == 1 else self.P.eps2
        J = self._J[phase]
        m = int(self.variant.stop_patience)
        active = ~self.diverged
        for it in range(1, self.max_iterations(phase) + 1):
            if not active.any():
                break
            poll()
            was = self.diverged.copy()
            if phase == 2 and self.method == "pdhp":
                self.cv = self._phase2_cv(it)
            pr = self._pass(phase, active, poll)
            for j in np.flatnonzero(self.diverged & ~was):
                self.diverged_at[j] = (phase, it)
            live = active & ~self.diverged
            J[live, it - 1] = pr.J[live]
            self.iters[phase][live] = it
            if phase == 2:
                self._eta_hist[live, it - 1] = self.eta[live]
                self._clear_hist[live, it - 1] = pr.clearance[live]
            if it >= m + 1:
                done = np.ones(self.N, dtype=bool)
                for i in range(1, m + 1):
                    a, b = J[:, it - i], J[:, it - i - 1]
                    done &= np.abs(a - b) <= eps * np.maximum(np.abs(b), 1e-12)
                self.converged[phase][live & done] = True
                live &= ~done
            active = live
            yield it, pr

    def train(self) -> TrainResult:
        """Every phase to its end (convergence, the pass cap or divergence), then ``result()``:
        the plain loop of the class docstring, for a script."""
        for phase in self.phases():
            for _ in self.iterate(phase):
                pass
        return self.result()

    def _phase2_cv(self, it: int) -> np.ndarray:
        """Phase 2's constants for pass ``it``: its rates scaled by D21's schedule."""
        f = self.variant.phase2_rate(it)
        return pack(self.c._replace(ca2=tuple(f * x for x in self.c.ca2), cc2=f * self.c.cc2))

    # -- one pass ---------------------------------------------------------------
    def _pass(self, phase: int, active: np.ndarray, poll: Callable[[], None] = lambda: None) -> PassResult:
        """One pass of ``phase`` for every seed (inactive seeds are rolled out without learning),
        in kernel calls of about CHUNK_SEED_STEPS seed-steps; ``poll()`` between the calls."""
        N, Kp, M = self.N, self.K, self.keep
        active = np.ascontiguousarray(active, dtype=np.bool_)
        # CS-based RL with obstacle features: its own pass, in its one phase or, warm, in phase 2
        csf = self.c.csf and (phase == 2 or not self.cs_warm)
        st = np.zeros((N, K.state_width(self.n_obs if phase == 2 or csf else 0)))
        q = np.empty((Kp + 1, M, 2))
        qn = np.empty((Kp + 1, M, 2)) if phase == 2 and not csf else None
        e_csf = self.e0 if self.cs_warm else self.e0_phase1
        chunk = max(1, CHUNK_SEED_STEPS // N)
        k0 = 0
        while k0 < Kp:
            k1 = min(Kp, k0 + chunk)
            with LAUNCH_LOCK:
                if csf:
                    K.pass_csf(k0, k1, self.lead_k, self.cv, self.obs, e_csf, st, self.W_a, self.W_c,
                               self.eta, self.rho, active, q)
                elif phase == 1:
                    K.pass1(k0, k1, self.lead_k, self.cv1, self.obs, self.e0_phase1, st, self.W_a, self.W_c,
                            active, q)
                else:
                    K.pass2(k0, k1, self.lead_k, self.cv, self.obs, self.e0, st, self.W_a, self.W_c,
                            self.eta, self.rho, active, q, qn)
            k0 = k1
            if k0 < Kp:
                poll()
        self._check_divergence(st[:, K.S_BAD] > 0, active)
        return PassResult(J=st[:, K.S_JSUM].copy(), q=q, q_nominal=qn,
                          eta=self.eta.copy() if phase == 2 else None,
                          clearance=st[:, K.S_CLEAR].copy(), diverged=self.diverged.copy())

    def _check_divergence(self, bad: np.ndarray, active: np.ndarray) -> None:
        """Stability (docs/algorithm.md): a seed whose errors or weights are non-finite or beyond
        |e| < E_MAX, |W| < W_MAX is marked diverged; its non-finite weights are zeroed and it is
        frozen (it no longer learns), the others go on."""
        bad = bad.copy()
        for W in (self.W_a, self.W_c, self.eta, self.rho):
            flat = W.reshape(self.N, -1)
            if flat.shape[1]:
                bad |= ~np.all(np.isfinite(flat) & (np.abs(flat) < W_MAX), axis=1)
        newly = bad & active & ~self.diverged
        self.diverged |= newly
        for W in (self.W_a, self.W_c, self.eta, self.rho):
            W[newly] = np.nan_to_num(W[newly], nan=0.0, posinf=0.0, neginf=0.0)

    # -- results ----------------------------------------------------------------
    def policy(self) -> PDHPPolicy:
        return deployed(self.sc, self.method, self.variant, self.W_a, self.W_c, self.eta, lead=self.lead)

    def weights(self, j: int) -> dict:
        return {"W_a": self.W_a[j].tolist(), "W_c": self.W_c[j].tolist(),
                "eta": self.eta[j].tolist(), "rho": self.rho[j].tolist()}

    def set_weights(self, j: int, w: dict) -> None:
        """Replace seed j's weights (the ``weights(j)`` format; missing keys are kept)."""
        for key, arr in (("W_a", self.W_a), ("W_c", self.W_c), ("eta", self.eta), ("rho", self.rho)):
            if key in w and w[key] is not None:
                v = np.asarray(w[key], dtype=float)
                if v.size != arr[j].size:
                    raise ValueError(f"{key}: expected {arr[j].shape}, got {v.shape}")
                arr[j] = v.reshape(arr[j].shape)
        self.eta_init[j] = self.eta[j]

    def seed_metrics(self, ro) -> list[dict]:
        from ..evaluate import rollout_metrics

        ms = rollout_metrics(self.sc, ro, self.lead)
        J1, J2, eh, ch = self.J_r1, self.J_r2, self.eta_hist, self.clear_hist
        out = []
        for j, m in enumerate(ms):
            div = bool(self.diverged[j] or m["diverged"])
            d = {
                "seed": self.seeds[j], "method": self.method, "diverged": div,
                "diverged_at": None if self.diverged_at[j] is None else
                {"phase": self.diverged_at[j][0], "iteration": self.diverged_at[j][1]},
                "phase1_iterations": int(self.iters[1][j]), "phase2_iterations": int(self.iters[2][j]),
                "J_r1": J1[j], "J_r2": J2[j], "eta_per_iteration": eh[j], "clearance_per_iteration": ch[j],
            }
            d.update(m)
            d["diverged"] = div
            d["success"] = bool(m["success"] and not div)
            out.append(d)
        return out

    def result(self, status: str = "done") -> TrainResult:
        ro = self.policy().rollout(self.N, keep=self.keep)
        return TrainResult(status=status, method=self.method, seeds=self.seeds,
                           metrics=self.seed_metrics(ro), weights=[self.weights(j) for j in range(self.N)],
                           rollout=ro, variant=self.variant)
