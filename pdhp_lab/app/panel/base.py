"""The plumbing every tab shares: callbacks that call one lab command and report a refusal,
and ``_set``, which changes a widget only when its value differs (no traffic otherwise)."""
from __future__ import annotations

import math
import threading
from typing import Any, Callable

import numpy as np

from ...errors import LabBusy
from ...scenario_io import ScenarioError, data_dir
from ...sweep.spec import SpecError
from ..files import WeightsFileError

__all__ = ["PanelBase", "fmt", "fmt_us", "could_not_load", "logo_data_uri", "help_text", "REFUSALS"]

# what a command may raise for the user to read (anything else is a bug and is printed)
REFUSALS = (LabBusy, ScenarioError, WeightsFileError, SpecError, ValueError)


def logo_data_uri() -> str:
    import base64

    try:
        svg = (data_dir("static") / "logo.svg").read_bytes()
    except Exception:
        return ""
    return "data:image/svg+xml;base64," + base64.b64encode(svg).decode("ascii")


def help_text() -> str:
    try:
        return (data_dir("static") / "help.md").read_text(encoding="utf-8")
    except Exception:
        return "Help text not found (static/help.md)."


def fmt(v, unit="", digits=3):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(f):
        return "∞" if f > 0 else "–"
    return f"{f:.{digits}g}{unit}"


def fmt_us(us) -> str:
    """A compute time given in µs, shown in ms from 1 ms on."""
    try:
        us = float(us)
    except (TypeError, ValueError):
        return "–"
    return fmt(us / 1e3, " ms") if us >= 1000 else fmt(us, " µs")


def could_not_load(name: str, text: str) -> str:
    """The Files tab's message about a refused file (its name once)."""
    if text.startswith(name + ": "):
        text = text[len(name) + 2:]
    return f"**Could not load `{name}`:** {text}"


class PanelBase:
    """Callbacks and quiet setters (``self.lab``, ``self.gui`` are set by ``LabGui``)."""

    lab: Any
    gui: Any

    def _init_base(self) -> None:
        self._local = threading.local()     # .syncing: setting values from Python

    @property
    def _syncing(self) -> bool:
        return getattr(self._local, "syncing", False)

    def refuse(self, client, text: str) -> None:
        """Show why something was refused (to the client that asked, and in the panel)."""
        self.lab.show_message(text, "warning")
        if client is not None:
            try:
                client.add_notification("Refused", text, color="yellow", auto_close_seconds=5.0)
            except Exception:
                pass

    def _call(self, ev, fn: Callable[[], Any]) -> None:
        """A button: run one lab command; report refusals."""
        try:
            fn()
        except REFUSALS as exc:
            self.refuse(getattr(ev, "client", None), str(exc))

    def _input(self, ev, fn: Callable[[], Any], revert: bool = False) -> None:
        """An input widget changed: apply it; on refusal put every widget back."""
        if self._syncing:
            return
        try:
            fn()
        except (*REFUSALS, TypeError) as exc:
            self.refuse(getattr(ev, "client", None), str(exc))
            if revert:
                self.lab.mark("sync")

    @staticmethod
    def _in_range(h, what: str) -> float:
        """A slider's value, refused when typed into its box outside the slider's range: the
        slider could only show it clamped, and the box would then disagree with the scene."""
        v, lo, hi = float(h.value), float(h.min), float(h.max)
        if not lo <= v <= hi:
            raise ValueError(f"{what}: {v:g} is outside this slider's range {lo:g}–{hi:g} "
                             "(a scenario file may set any value > 0)")
        return v

    def _set(self, h, attr: str, value) -> None:
        """Set a widget property only if it differs from the widget's current one
        (which follows the browser), so unchanged values cost no traffic. Numbers
        are clamped to the widget's range (a YAML file may hold any value)."""
        if attr == "value" and isinstance(value, (int, float)) and not isinstance(value, bool):
            lo, hi = getattr(h, "min", None), getattr(h, "max", None)
            if isinstance(lo, (int, float)) and value < lo:
                value = type(value)(lo)
            if isinstance(hi, (int, float)) and value > hi:
                value = type(value)(hi)
        try:
            cur = getattr(h, attr)
            same = bool(np.all(np.asarray(cur) == np.asarray(value))) if attr in ("value", "options") \
                else cur == value
        except Exception:
            same = False
        if same and not (attr == "options" and len(tuple(cur)) != len(tuple(value))):
            return
        if attr == "value":
            self._local.syncing = True
            try:
                h.value = value
            finally:
                self._local.syncing = False
        else:
            setattr(h, attr, value)

    @staticmethod
    def _download(ev, name: str, data: bytes) -> bool:
        """Send a file to the client that asked (in 256 KiB parts). A client gone
        meanwhile (tab closed mid-download) just does not get it."""
        import warnings

        client = getattr(ev, "client", None)
        if client is None:
            return False
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")       # "queued on a closed connection"
                client.send_file_download(name, data, chunk_size=256 * 1024, save_immediately=True)
        except Exception:
            return False
        return True
