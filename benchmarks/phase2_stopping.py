"""Why phase 2 rarely stops on its eps_2 tolerance: the pass-to-pass change of J_r2.

usage: python benchmarks/phase2_stopping.py PRESET[@v_r] [N_SEEDS]

Trains N seeds (default 10) four ways and prints, per way, the share of seeds stopped by eps_2
(Learner.converged), the successes, the median J_e, the lowest clearance and the median over
seeds of |J_r2(i) - J_r2(i-1)| / J_r2(i-1) at the last five passes:
  default          the learner as it is
  frozen actor     the sub-actor rate set to 0 (only the sub-critic learns)
  frozen critic    the sub-critic rate set to 0 (only the sub-actor learns)
  decayed steps    both phase-2 rates times 1 / (1 + (i - 1) / 2) in pass i (a prototype of a
                   step-size schedule; not a Variant option)
"""
import sys
import warnings

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _args import check  # noqa: E402
from phase2_sweep import scenario_at  # noqa: E402

from pdhp_lab.learn import Learner  # noqa: E402
from pdhp_lab.learn.setup import pack  # noqa: E402


class Scaled(Learner):
    """The learner with its phase-2 rates scaled per pass: (actor, critic) = rates(i)."""

    rates = staticmethod(lambda i: (1.0, 1.0))

    def _pass(self, phase, active, poll=lambda: None):
        if phase == 2:
            i = getattr(self, "_pass2_index", 0) + 1
            self._pass2_index = i
            fa, fc = self.rates(i)
            c0 = getattr(self, "_c0", self.c)
            self._c0 = c0
            self.cv = pack(c0._replace(ca2=tuple(x * fa for x in c0.ca2), cc2=c0.cc2 * fc))
        return super()._pass(phase, active, poll)


def run(sc, n, rates):
    L = type("L", (Scaled,), {"rates": staticmethod(rates)})(sc, "pdhp", seeds=range(n))
    for ph in L.phases():
        for _ in L.iterate(ph):
            pass
    rel = np.full((n, 5), np.nan)              # a seed that stopped early has fewer changes (nan)
    for j, J in enumerate(L.J_r2):
        J = np.asarray(J)
        r = (np.abs(np.diff(J)) / np.abs(J[:-1]))[-5:]
        rel[j, 5 - len(r):] = r
    ms = L.result().metrics
    ok = sum(m["success"] for m in ms)
    je = float(np.median([m["J_e"] for m in ms]))
    with warnings.catch_warnings():            # a column of nan only: all seeds stopped early
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(rel, axis=0)
    return float(np.mean(L.converged[2])), med, ok, je, min(m["min_clearance_m"] for m in ms)


def main(argv) -> int:
    if (rc := check(argv, __doc__, 1)) is not None:
        return rc
    sc = scenario_at(argv[0])
    n = int(argv[1]) if len(argv) > 1 else 10
    print(f"eps_2 = {sc.params.eps2:g}; relative changes of J_r2 at the last five passes, median over {n} seeds")
    for label, rates in (("default", lambda i: (1.0, 1.0)), ("frozen actor", lambda i: (0.0, 1.0)),
                         ("frozen critic", lambda i: (1.0, 0.0)),
                         ("decayed steps", lambda i: (1.0 / (1.0 + (i - 1) / 2.0),) * 2)):
        conv, rel, ok, je, cl = run(sc, n, rates)
        print(f"{label:14s} stopped by eps_2 {100 * conv:3.0f} %, success {ok}/{n}, J_e {je:.2f}, lowest clearance "
              f"{cl:.2f} m, last changes "
              + " ".join(f"{x:.2e}" for x in rel if np.isfinite(x)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
