"""The lab's exact number box (panel.base.NumberBox) against the interleavings of a page's
keystrokes, its callbacks and the view thread's refresh, with a stand-in handle and panel."""
from __future__ import annotations

import time

from pdhp_lab.app.panel.base import NumberBox


class Handle:
    def __init__(self, value: str):
        self.value = value
        self.callbacks = []

    def on_update(self, cb):
        self.callbacks.append(cb)


class Panel:
    _syncing = False

    def __init__(self):
        self.applied, self.refused, self.marks = [], [], 0
        self.lab = self
        self._number_boxes = []

    def mark(self, *_):
        self.marks += 1

    def refuse(self, client, text):
        self.refused.append(text)

    def _input(self, ev, fn, revert=False, put_back=None):
        try:
            fn()
        except ValueError as exc:
            self.refuse(None, str(exc))
            (put_back or (lambda: None))()

    def _set(self, h, attr, value):
        setattr(h, attr, value)

    def _on_input(self, h, fn, commit=True):
        h.on_update(fn)


def box(value="1"):
    panel = Panel()
    h = Handle(value)
    nb = NumberBox(panel, h, panel.applied.append, "params.mu")
    nb.pause, nb.quiet = 0.05, 0.1
    nb.show(float(value))
    return panel, h, nb


def key(h, nb, text):
    """A keystroke: the page's text reaches the handle, then its callback runs."""
    h.value = text
    nb._typed(None)


def settle(nb):
    time.sleep(max(nb.pause, nb.quiet) * 3)


def test_a_refresh_between_a_keystroke_and_its_callback_keeps_the_text():
    panel, h, nb = box("1")
    h.value = "12"                   # the keystroke is on the handle, its callback not yet run
    nb.show(1.0)                     # the view thread refreshes (the lab's value has not changed)
    assert h.value == "12"
    nb._typed(None)
    settle(nb)
    assert panel.applied == [12.0] and not nb.typing


def test_a_refresh_while_typing_leaves_the_box_and_the_box_follows_the_lab_after():
    panel, h, nb = box("1")
    key(h, nb, "2")
    nb.show(1.0)                     # while typing: left alone
    key(h, nb, "25")
    settle(nb)
    assert panel.applied == [25.0] and not nb.typing and h.value == "25"
    nb.show(7.0)                     # the lab's value changed (a slider): the box shows it
    assert h.value == "7"


def test_a_text_that_is_no_number_is_refused_once_and_put_back():
    panel, h, nb = box("3")
    for t in ("t", "te", "ten"):
        key(h, nb, t)
    settle(nb)
    assert panel.refused == ["params.mu: 'ten' is not a number (type e.g. 0.001 or 1e-3)"]
    assert panel.applied == [] and panel.marks == 1
    nb.show(3.0)                     # the refresh that the refusal asked for puts the box back
    assert h.value == "3"


def test_commit_applies_a_waiting_value_at_once_and_only_once():
    """Another command comes before the box's pause is over (Train right after typing)."""
    panel, h, nb = box("1")
    key(h, nb, "5")
    assert panel.applied == []                 # (waiting for its pause)
    nb.commit()
    assert panel.applied == [5.0]
    settle(nb)
    assert panel.applied == [5.0] and not nb.typing
    nb.commit()                                # nothing waits any more
    assert panel.applied == [5.0]
