"""The project's user-facing errors, in a leaf module (it imports nothing of the project), so
that raising one never creates an import cycle.

  UserError   a failure the user can fix, shown as one line (the CLI exits 2)
  LabBusy     a lab command refused in the lab's current state (the message says why)

``ScenarioError`` (scenario_io), ``WeightsError`` (weights) and ``SpecError`` (sweep.spec) are
ValueErrors of their own modules; the CLI turns each into one line.
"""
from __future__ import annotations

__all__ = ["UserError", "LabBusy"]


class UserError(Exception):
    """A user-facing failure: printed as one line, exit code 2."""


class LabBusy(RuntimeError):
    """An edit or command refused in the current state (the message says why)."""
