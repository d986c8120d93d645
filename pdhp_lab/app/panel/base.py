"""The plumbing every tab shares: callbacks that call one lab command and report a refusal,
and ``_set``, which changes a widget only when its value differs (no traffic otherwise)."""
from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable

import numpy as np

from ...errors import LabBusy
from ...scenario_io import data_dir
from .numbers import (REFUSALS, TYPING_QUIET_S, NumberBox, checked_number, exact_text, parse_number, read_number,
                      read_whole, typed_decimals)

__all__ = ["PanelBase", "NumberBox", "TYPING_QUIET_S", "parse_number", "read_number", "checked_number", "read_whole", "exact_text",
           "typed_decimals", "fmt", "fmt_us", "could_not_load", "logo_data_uri", "help_text", "REFUSALS"]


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


DOUBLE_CLICK_S = 0.6     # s: a button's second click this soon after its first is a double click


class PanelBase:
    """Callbacks and quiet setters (``self.lab``, ``self.gui`` are set by ``LabGui``)."""

    lab: Any
    gui: Any

    refusal_pause = TYPING_QUIET_S      # s: a refused typed value waits this long for the next key

    def _init_base(self) -> None:
        self._local = threading.local()     # .syncing: setting values from Python
        self._pending: dict[int, threading.Timer] = {}     # id(handle) -> its deferred refusal
        self._pending_lock = threading.Lock()
        self._typed_at: dict[int, float] = {}               # id(handle) -> its last keystroke (monotonic)
        self._resync: threading.Timer | None = None
        self._number_boxes: list[NumberBox] = []       # every NumberBox of the panel (``commit`` before a command)
        self._clicked_at: dict[tuple, float] = {}  # (client id, id(button)) -> its last click (monotonic s)
        self._arrived: dict[int, int] = {}      # id(handle) -> a page's updates whose callback has not run
        self._held: set[int] = set()            # id(handle): a refresh skipped while one had not

    def _on_input(self, h, fn: Callable[[Any], Any], commit: bool = True) -> None:
        """``h.on_update(fn)``, with the page's value kept until ``fn`` has read it.

        viser sets the widget's value when a page's update arrives, on its event loop, and runs
        ``fn`` later on a worker thread. A refresh of the view thread in between (the lab's
        message changed, a training pass was drawn) wrote the lab's value back into the widget,
        and ``fn`` then read that value: the pick was lost without a word (a refused pick put back
        while the next pick arrived; a dropdown changed during a training). So an update from a
        page is counted on the event loop (an async callback, which viser awaits there before it
        hands ``fn`` to a worker) and ``_set`` leaves the widget's value alone until ``fn`` has
        run; the refresh it skipped follows then. Updates from Python (``h.value = ...``: the
        lab's own refresh, a test) have no client and are not counted. A page's update first
        applies the values typed on that page that wait for their pause (``commit``; not for a
        box's own keystrokes).

        This narrows the race to the few bytecodes between viser's setting the value and its
        awaiting ``arrived``, from the whole wait for a worker; a view write that lands exactly
        there still wins."""
        key = id(h)

        async def arrived(ev) -> None:
            if ev.client is not None:
                with self._pending_lock:
                    self._arrived[key] = self._arrived.get(key, 0) + 1

        def run(ev) -> None:
            if ev.client is None:
                fn(ev)
                return
            self._local.handling = key
            try:
                if commit:
                    self._commit_typed(ev)
                fn(ev)
            finally:
                self._local.handling = None
                with self._pending_lock:
                    left = self._arrived.get(key, 1) - 1
                    if left > 0:
                        self._arrived[key] = left
                    else:
                        self._arrived.pop(key, None)
                    held = left <= 0 and key in self._held
                    if held:
                        self._held.discard(key)
                if held:
                    self.lab.mark("sync")
        h.on_update(arrived)
        h.on_update(run)

    def _hold_if_unread(self, h) -> bool:
        """A page's update of ``h`` has arrived that its callback has not read yet (the callback's
        own thread counts its own update as read: its put-back is written). If so, the write
        asked for is held: the callback's wrapper in ``_on_input`` asks for a refresh once it has run."""
        key = id(h)
        with self._pending_lock:
            n = self._arrived.get(key, 0) - (getattr(self._local, "handling", None) == key)
            if n > 0:
                self._held.add(key)
            return n > 0

    @property
    def _syncing(self) -> bool:
        return getattr(self._local, "syncing", False)

    def refuse(self, client, text: str) -> None:
        """Show why something was refused (to the client that asked, and in the panel)."""
        self._last_refusal = text
        self.lab.show_message(text, "warning")
        if client is not None:
            try:
                client.add_notification("Refused", text, color="yellow", auto_close_seconds=5.0)
            except Exception:
                pass

    def _commit_typed(self, ev=None) -> None:
        """Apply the values typed on ``ev``'s page that still wait for their pause, before its
        other command: μ typed and Train clicked 0.2 s later trained with the old μ (and said the
        new one was saved for the next run); a preset picked, Reset to paper values or a slider
        moved at once was undone by the typed value landing after it."""
        cid = getattr(ev, "client_id", None)
        for box in tuple(self._number_boxes):
            box.commit(client_id=cid)

    def _call(self, ev, fn: Callable[[], Any]) -> None:
        """A button: run one lab command; report refusals. A command that succeeds takes the last
        refusal off the message line (the user has acted on it), unless it said something since.
        The second click of a double click, refused as busy by the run the first one started, is
        not reported."""
        self._commit_typed(ev)
        h = getattr(ev, "target", None)
        now = time.monotonic()
        key = (getattr(ev, "client_id", None), id(h))        # (a click in another tab is its own)
        last = self._clicked_at.get(key, -math.inf) if h is not None else -math.inf
        if h is not None:
            self._clicked_at[key] = now          # (before fn: both clicks may run at once)
        try:
            fn()
        except REFUSALS as exc:
            if isinstance(exc, LabBusy) and now - last < DOUBLE_CLICK_S:
                return
            self.refuse(getattr(ev, "client", None), str(exc))
            return
        self._acted()

    def _acted(self) -> None:
        text, self._last_refusal = getattr(self, "_last_refusal", None), None
        if text:
            self.lab.clear_message(text)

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
            if getattr(ev, "client", None) is not None:      # (a page's keystroke, not Python's)
                self._typed_at[id(h)] = time.monotonic()
        try:
            fn()
        except (*REFUSALS, TypeError) as exc:
            base = put_back or (lambda: self.lab.mark("sync"))

            def back():
                self._typed_at.pop(id(h), None)             # a deliberate put-back: write the box
                base()
            if typed and not isinstance(exc, LabBusy):     # (busy: no next key can make it pass)
                self._refuse_later(ev, h, str(exc), back)
                return
            self.refuse(getattr(ev, "client", None), str(exc))
            if revert:
                back()
            return
        self._acted()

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

    def _resync_later(self) -> None:
        with self._pending_lock:
            if self._resync is not None and self._resync.is_alive():
                return
            t = threading.Timer(TYPING_QUIET_S + 0.05, lambda: self.lab.mark("sync"))
            t.daemon = True
            self._resync = t
        t.start()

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
        if attr == "value" and self._hold_if_unread(h):            # a page's value its callback has yet to read
            return
        if attr == "value" and self.lab.closed:            # (viser's loop is gone: no value to send)
            return
        if attr == "value" and time.monotonic() - self._typed_at.get(id(h), -math.inf) < TYPING_QUIET_S:
            # the user is typing in this box: writing it now (a clamped value, a refresh) would put
            # the next keystrokes after the written text; it is written once the typing pauses
            self._resync_later()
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
