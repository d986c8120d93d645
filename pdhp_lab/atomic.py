"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Every file pdhp-lab writes (scenarios, weights, metrics, the autosave, a sweep's spec and
tables) goes through ``write_atomic``. This module imports the standard library only.
"""
from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

__all__ = ["write_atomic"]


def write_atomic(path: str | os.PathLike, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path``: into a temporary file beside it, unique to
    this process and thread, flushed to disk, then renamed over ``path``. On any failure the
    temporary file is removed and ``path`` is left as it was. Returns the path."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    try:
        with open(tmp, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path
