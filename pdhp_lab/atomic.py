"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Every file pdhp-lab writes (scenarios, weights, metrics, the autosave, a sweep's spec and
tables, the reproduction report) goes through ``write_atomic``; figures through
``save_figure``, which renders into memory first. This module imports the standard library only.
"""
from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

__all__ = ["write_atomic", "save_figure"]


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


def save_figure(fig, path: str | os.PathLike, **savefig_kw) -> Path:
    """A matplotlib figure written as ``write_atomic`` writes: rendered into memory in the
    format of the path's suffix, then written and renamed."""
    import io

    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **savefig_kw)
    return write_atomic(path, buf.getvalue())
