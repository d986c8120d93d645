"""Progress of long work on stderr: a tqdm bar on a terminal, plain lines otherwise.

    p = Progress()                      # quiet=True: nothing at all
    p.update(0.4, "phase 1 · iteration 12/30")
    p.close()

``train``, ``eval``, ``reproduce`` and ``sweep`` report through it. Not a terminal (a log, CI):
one line at most every 2 s, and the last one.
"""
from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    def __init__(self, stream=None, quiet: bool = False, unit: str = "%"):
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = 0.0
        self._bar = None
        if self.tty and not quiet:
            from tqdm import tqdm

            self._bar = tqdm(total=1000, file=self.stream, leave=True, dynamic_ncols=True,
                             bar_format="{l_bar}{bar}| {elapsed}<{remaining} {postfix}")

    def update(self, frac: float, text: str, force: bool = False) -> None:
        if self.quiet:
            return
        frac = min(max(float(frac), 0.0), 1.0)
        if self._bar is not None:
            self._bar.n = int(round(1000 * frac))
            self._bar.set_postfix_str(text[:120], refresh=False)
            self._bar.refresh()
            return
        now = time.monotonic()
        if not force and now - self._last < 2.0 and frac < 1.0:
            return
        self._last = now
        self.stream.write(f"[{100 * frac:5.1f}%] {text}\n")
        self.stream.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
