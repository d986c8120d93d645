"""Numbers typed into the panel: reading a box's text as the number it means, and ``NumberBox``,
a text box that keeps what the user types and applies it when the typing allows."""
from __future__ import annotations

import math
import threading
from typing import Any, Callable

from ...errors import LabBusy
from ...scenario_io import ScenarioError
from ...sweep.spec import SpecError
from ..files import WeightsFileError

__all__ = ["NumberBox", "TYPING_QUIET_S", "REFUSALS", "parse_number", "read_number", "checked_number", "read_whole",
           "exact_text", "typed_decimals"]

# what a command may raise for the user to read (anything else is a bug and is printed)
REFUSALS = (LabBusy, ScenarioError, WeightsFileError, SpecError, ValueError)

TYPING_QUIET_S = 1.5     # s without a keystroke before a typed value is refused or its box rewritten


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


def checked_number(text, what: str, integer: bool = False, lo: float | None = None, hi: float | None = None,
                   note: str = "") -> float:
    """``read_number``, refused by name when it is not whole (``integer``; nan and inf are not) or
    outside lo..hi (``note``: said after the range). Otherwise non-finite values pass, for the
    field's own check to name."""
    v = read_number(text, what)
    if integer and not (math.isfinite(v) and float(v).is_integer()):
        raise ValueError(f"{what}: {str(text).strip()!r} is not a whole number")
    if math.isfinite(v) and ((lo is not None and v < lo) or (hi is not None and v > hi)):
        a = "-∞" if lo is None else f"{lo:g}"
        b = "∞" if hi is None else f"{hi:g}"
        raise ValueError(f"{what}: {v:g} is outside {a}–{b}, the range this box takes{note}")
    return int(v) if integer else v


def read_whole(text, what: str, lo: int, hi: int) -> int:
    """A whole number lo..hi typed into a box, refused by name otherwise (nan, inf: not whole)."""
    return checked_number(text, what, integer=True, lo=lo, hi=hi)


def exact_text(v: float) -> str:
    """The shortest text that reads back as exactly ``v`` (``100``, ``0.0037``, ``1e-06``)."""
    t = repr(float(v))
    return t[:-2] if t.endswith(".0") else t


class NumberBox:
    """A text box for a number typed exactly as it is meant.

    viser's number box is Mantine's NumberInput: it drops the ``e`` of ``1e4`` (the lab got
    14), every digit past its step's decimals (``0.000001`` became 0) and the sign of ``-0.5``
    (it shows ``-0`` as 0); and each keystroke reaches the lab, whose refusal or clamping put
    the box back while the user typed on, so that the next keys were appended (100 typed into a
    box of minimum 2 became 200). This box keeps the text and reads it in Python
    (``parse_number``):

    * ``live``: every keystroke that reads as an allowed number is applied at once (an obstacle
      follows the typed x); otherwise the value is applied ``pause`` s after the last keystroke.
    * A text that is no number, outside ``lo``..``hi``, not whole for an ``integer`` box, or
      that the lab refuses, is refused only once typing has paused for ``TYPING_QUIET_S``, and
      the box is put back then. Until then the box is the user's.
    * Any other command of the panel (a button, a pick, a slider) first applies a value still
      waiting for its ``pause`` (``commit``): μ typed and Train clicked at once trains with that μ.
    * The lab's refresh (``show``) rewrites the box only when the lab's value changed since it
      last did, or to put a refused text back; never while the user types."""

    pause = 0.5        # s after the last keystroke: a value applied (not live)
    quiet = TYPING_QUIET_S

    def __init__(self, panel: Any, handle, apply: Callable[[float], Any], what: str, *,
                 live: bool = False, integer: bool = False, lo: float | None = None, hi: float | None = None):
        self.panel, self.h, self.apply, self.what = panel, handle, apply, what
        self.live, self.integer, self.lo, self.hi = live, integer, lo, hi
        self._lock = threading.Lock()
        self._timers: tuple = ()
        self._seq = 0                    # bumped by every keystroke
        self._refused: dict[int, str] = {}      # keystroke number -> the lab's refusal of its value
        self.typing = False
        self._shown: Any = None          # the lab value the box was last made to show ("" blank)
        self._force = False              # put the box back at the next show (a refusal)
        self._due: tuple | None = None   # (ev, text, seq) waiting for its pause (not live)
        self._applying = threading.Lock()      # held while the waiting value is applied
        panel._on_input(handle, self._typed, commit=False)
        panel._number_boxes.append(self)

    def check(self, text) -> float:
        """The box's number, or ValueError naming the box: no number, outside its range, not whole."""
        return checked_number(text, self.what, self.integer, self.lo, self.hi,
                              " (a scenario file may set any value the field allows)")

    def _typed(self, ev) -> None:
        if self.panel._syncing:
            return
        text = self.h.value
        with self._lock:
            for t in self._timers:
                t.cancel()
            self._seq += 1
            seq = self._seq
            self.typing = True
            t_quiet = threading.Timer(self.quiet, lambda: self._settle(ev, text, seq))
            timers = [t_quiet]
            if not self.live:
                self._due = (ev, text, seq)
                timers.append(threading.Timer(self.pause, lambda: self.commit(seq=seq)))
            for t in timers:
                t.daemon = True
            self._timers = tuple(timers)
        if self.live:
            self._try(ev, text, seq)
        for t in timers:
            t.start()

    def commit(self, client_id=None, seq: int | None = None) -> None:
        """Apply now the typed value waiting for its pause: another command comes first (from
        the same page, ``client_id``: another tab's half-typed text is its own), or the pause is
        over (``seq``: only if it is still that keystroke's). A commit that finds the value being
        applied waits until it is."""
        with self._applying:
            with self._lock:
                due = self._due
                if due is None or (seq is not None and due[2] != seq):
                    return
                if client_id is not None and getattr(due[0], "client_id", None) != client_id:
                    return
                self._due = None
            self._try(*due)

    def _try(self, ev, text: str, seq: int) -> None:
        """Apply the text's value if it is one this box takes; a refusal waits for ``_settle``."""
        try:
            v = self.check(text)
        except ValueError:
            return
        try:
            self.apply(v)
        except (*REFUSALS, TypeError) as exc:
            with self._lock:
                self._refused[seq] = str(exc)
            return
        with self._lock:
            if seq == self._seq:         # the lab has the box's value: the box follows the lab again
                self.typing = False

    def _settle(self, ev, text: str, seq: int) -> None:
        """Typing has paused: refuse what is still not a value the lab took, and put the box back."""
        with self._lock:
            if seq != self._seq:             # a newer keystroke settles instead
                return
            self.typing = False
            self._timers = ()
            why = self._refused.pop(seq, None)
            self._refused.clear()
        if why is None:
            try:
                self.check(text)
            except ValueError as exc:
                why = str(exc)
        if why is not None:
            self._put_back()
            self.panel.refuse(getattr(ev, "client", None), why)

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
