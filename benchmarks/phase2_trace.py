"""Per-iteration J_r2, clearance and eta of phase 2 for a few seeds (default Variant).

usage: python benchmarks/phase2_trace.py PRESET[@v_r] SEED [SEED ...]
"""
import sys
from dataclasses import replace

import numpy as np

from _args import check
from pdhp_lab.learn import Learner
from pdhp_lab.scenario_io import resolve_scenario

if (rc := check(sys.argv[1:], __doc__, 1)) is not None:
    sys.exit(rc)
name, _, vr = sys.argv[1].partition("@")
sc = resolve_scenario(name)
if vr:
    sc = replace(sc, v_r=float(vr))
seeds = [int(s) for s in sys.argv[2:]] or [0]
L = Learner(sc, "pdhp", seeds=seeds)
for ph in L.phases():
    for _ in L.iterate(ph):
        pass
ms = L.result().metrics
pick = [0, 4, 9, 19, 29]
for j, s in enumerate(seeds):
    J = L.J_r2[j]
    c = L.clear_hist[j]
    print(f"seed {s}: J_r1 {L.J_r1[j][0]:.0f} -> {L.J_r1[j][-1]:.0f} ({len(L.J_r1[j])} it); "
          f"J_r2 at it {[i + 1 for i in pick if i < len(J)]}: {[round(J[i], 1) for i in pick if i < len(J)]}; "
          f"clearance {[round(c[i], 2) for i in pick if i < len(c)]}; eta_1 final {np.round(L.eta[j, 0], 2).tolist()}; "
          f"deployed: success {ms[j]['success']}, min clearance {ms[j]['min_clearance_m']:.2f} m, J_e {ms[j]['J_e']:.2f}")
