"""One registry of the methods the lab, the CLI and the sweeps know (Section 4.1.2)."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Method", "METHODS", "METHOD_LABELS", "LEARNERS", "MPCS", "label"]


@dataclass(frozen=True)
class Method:
    key: str
    label: str
    learns: bool            # trained (P-DHP, CS-based RL) or solved at every step (the MPCs)
    description: str


METHODS = {m.key: m for m in (
    Method("pdhp", "P-DHP", True, "potential-field DHP: phase 1 path following, phase 2 the field terms"),
    Method("cs-rl", "CS-based RL", True, "P-DHP's phase 1, then the obstacle terms under one critic of "
                                             "the shaped cost (D15)"),
    Method("mpc-lc", "MPC-lc", False, "chance-constrained MPC, linearised collision constraint"),
    Method("mpc-dc", "MPC-dc", False, "chance-constrained MPC, disjunctive box constraints"),
)}
METHOD_LABELS = {k: m.label for k, m in METHODS.items()}
LEARNERS = tuple(k for k, m in METHODS.items() if m.learns)
MPCS = tuple(k for k, m in METHODS.items() if not m.learns)


def label(key: str) -> str:
    return METHOD_LABELS.get(key, key)
