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

__all__ = ["PanelBase", "NumberBox", "parse_number", "read_number", "exact_text", "typed_decimals", "fmt", "fmt_us", "could_not_load",
           "logo_data_uri", "help_text", "REFUSALS"]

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


def parse_number(text) -> float | None:
    """The number a box's text reads as (``1e-4``, ``2.5E3``, ``−3``, `` 0.25 ``), or None when
    the text is not one (yet: ``1e``, ``-``, empty). Non-finite values (``inf``, ``nan``) are
    returned, for the lab's checks to refuse with the field's name."""
    t = str(text).strip().replace("\u2212", "-")
    if not t or "_" in t:
        return None
    try:
        return float(t)
    except ValueError:
        return None


def read_number(text, what: str) -> float:
    """``parse_number``, refused with a message that names the box ``what`` when the text is no number."""
    v = parse_number(text)
    if v is None:
        raise ValueError(f"{what}: {str(text).strip()!r} is not a number (type e.g. 0.001 or 1e-3)")
    return v


def typed_decimals(*handles, digits: int = 4) -> None:
    """Let viser's number boxes (and a slider's box) take ``digits`` decimals as typed. viser
    limits a box's typed decimals to those of its step, so that 0.125 typed into a slider of
    step 0.01 became 0.12 and 0.005 became 0; the step still sets the arrows and the drag."""
    for h in handles:
        h.precision = max(int(h.precision), digits)


def exact_text(v: float) -> str:
    """The shortest text that reads back as exactly ``v`` (``100``, ``0.0037``, ``1e-06``)."""
    t = repr(float(v))
    return t[:-2] if t.endswith(".0") else t


class NumberBox:
    """A text box for a number typed exactly as it is meant.

    viser's number box is Mantine's NumberInput: it drops the ``e`` of ``1e4`` (the lab got
    14) and every digit past its step's decimals (``0.000001`` became 0). This box keeps the
    text and reads it in Python (``parse_number``). The value is applied ``pause`` seconds
    after the last keystroke, so a half-typed ``1e`` or ``0.`` is neither applied nor refused;
    a text that is not a number then is refused, and the box put back, like any refusal.
    The lab's refresh (``show``) rewrites the box only when the lab's value changed since it
    last did, or to put a refused text back: never while the user types, nor in the moment
    between a keystroke reaching the handle and its callback."""

    pause = 0.5        # s after the last keystroke

    def __init__(self, panel: "PanelBase", handle, apply: Callable[[float], Any], what: str):
        self.panel, self.h, self.apply, self.what = panel, handle, apply, what
        self._lock = threading.Lock()
        self._timer: threading.Timer | None = None
        self.typing = False
        self._shown: Any = None          # the lab value the box was last made to show ("" blank)
        self._force = False              # put the box back at the next show (a refusal)
        handle.on_update(self._typed)

    def _typed(self, ev) -> None:
        if self.panel._syncing:
            return
        text = self.h.value
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self.typing = True
            timer = threading.Timer(self.pause, lambda: self._commit(ev, text, timer))
            timer.daemon = True
            self._timer = timer
            timer.start()

    def _commit(self, ev, text: str, timer) -> None:
        with self._lock:
            if self._timer is not timer:      # a newer keystroke's timer commits instead
                return
            self._timer = None
            self.typing = False
        try:
            v = read_number(text, self.what)
        except ValueError as exc:
            self.panel.refuse(getattr(ev, "client", None), str(exc))
            self._put_back()
            return
        self.panel._input(ev, lambda: self.apply(v), revert=True, put_back=self._put_back)

    def _put_back(self) -> None:
        with self._lock:
            self._force = True
        self.panel.lab.mark("sync")

    def show(self, v: float) -> None:
        """Show the lab's value ``v`` (view thread), unless the user is typing, the box already
        reads as it (the user's own spelling is kept: ``1e4`` stays), or ``v`` is the value
        shown last (the box then holds text the user is about to commit: leave it)."""
        with self._lock:
            if self.typing:
                return
            cur = parse_number(self.h.value)
            if cur is not None and (cur == v or (math.isnan(cur) and math.isnan(v))):
                self._shown, self._force = v, False
                return
            if not self._force and self._shown is not None and self._shown == v:
                return
            self._shown, self._force = v, False
        self.panel._set(self.h, "value", exact_text(v))

    def blank(self) -> None:
        """Show no value (s of s·I when the diagonal's entries differ), unless the user types."""
        with self._lock:
            if self.typing or (self._shown == "" and not self._force):
                return
            self._shown, self._force = "", False
        self.panel._set(self.h, "value", "")


class PanelBase:
    """Callbacks and quiet setters (``self.lab``, ``self.gui`` are set by ``LabGui``)."""

    lab: Any
    gui: Any

    refusal_pause = 0.5                 # s: a refused typed value waits this long for the next key

    def _init_base(self) -> None:
        self._local = threading.local()     # .syncing: setting values from Python
        self._pending: dict[int, threading.Timer] = {}     # id(handle) -> its deferred refusal
        self._pending_lock = threading.Lock()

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

    def _input(self, ev, fn: Callable[[], Any], revert: bool = False,
               put_back: Callable[[], Any] | None = None) -> None:
        """An input widget changed: apply it; on refusal put every widget back (``put_back``:
        this widget's own way, default a full refresh).

        A number typed into a box (a number box, a slider's box) reaches the lab key by key:
        typing 0.5 into a box of range 0.3-5 sends 0 first. Refusing that 0 at once put the box
        back to its old value, the next keys were typed into it, and 0.5 became 1.5 without a
        word. So a typed value the lab refuses is left in the box for ``refusal_pause`` s; the
        next key cancels the refusal, and only a value still refused when typing pauses is
        refused and put back. While it waits, the lab's refresh leaves the box alone (``_set``)."""
        if self._syncing:
            return
        h = getattr(ev, "target", None)
        typed = revert and h is not None and hasattr(h, "step")        # number, slider, vector boxes
        if typed:
            self._cancel_pending(h)
        try:
            fn()
        except (*REFUSALS, TypeError) as exc:
            back = put_back or (lambda: self.lab.mark("sync"))
            if typed and not isinstance(exc, LabBusy):     # (busy: no next key can make it pass)
                self._refuse_later(ev, h, str(exc), back)
                return
            self.refuse(getattr(ev, "client", None), str(exc))
            if revert:
                back()

    def _cancel_pending(self, h) -> None:
        with self._pending_lock:
            t = self._pending.pop(id(h), None)
        if t is not None:
            t.cancel()

    def _refuse_later(self, ev, h, text: str, back: Callable[[], Any]) -> None:
        def fire():
            with self._pending_lock:
                if self._pending.get(id(h)) is not timer:     # a newer key came: not this one's
                    return
                del self._pending[id(h)]
            back()                       # put back first: the refusal's message then follows
            self.refuse(getattr(ev, "client", None), text)
        timer = threading.Timer(self.refusal_pause, fire)
        timer.daemon = True
        with self._pending_lock:
            old = self._pending.pop(id(h), None)
            self._pending[id(h)] = timer
        if old is not None:
            old.cancel()
        timer.start()

    @staticmethod
    def _in_range(h, what: str) -> float:
        """A slider's value, refused when typed into its box outside the slider's range: the
        slider could only show it clamped, and the box would then disagree with the scene."""
        v, lo, hi = float(h.value), float(h.min), float(h.max)
        if math.isfinite(v) and not lo <= v <= hi:      # nan, inf: the field's own check names them
            raise ValueError(f"{what}: {v:g} is outside this slider's range {lo:g}–{hi:g} "
                             "(a scenario file may set any value the field allows)")
        return v

    def _set(self, h, attr: str, value) -> None:
        """Set a widget property only if it differs from the widget's current one
        (which follows the browser), so unchanged values cost no traffic. Numbers
        are clamped to the widget's range (a YAML file may hold any value)."""
        if attr == "value" and id(h) in self._pending:      # the user is typing a refused value
            return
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
