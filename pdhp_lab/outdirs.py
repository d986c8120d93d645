"""The commands' output folders: checked before any work starts, so that a run never ends in a
traceback because of its folder, and no command mixes its files with another command's.

Each command writes one kind of result, known by its marker files (all of them present):
``train`` and ``eval`` a run (metrics.json), ``sweep`` a sweep (results.csv and spec.yaml),
``reproduce`` a report (report.json). A folder that holds another kind is refused, whatever the
options; whether a folder of the same kind is replaced (``--force``, the default folders) or
continued (``sweep --resume``) is each command's rule.
"""
from __future__ import annotations

import os
from pathlib import Path

from .errors import UserError

__all__ = ["KINDS", "out_folder", "refuse_earlier", "make_folder"]

KINDS = {
    "run": ("a training or evaluation run", ("metrics.json",)),
    "sweep": ("a sweep", ("results.csv", "spec.yaml")),
    "report": ("a reproduction report", ("report.json",)),
}


def out_folder(text: str, kind: str, option: str = "--out") -> Path:
    """The folder ``text`` names, for results of ``kind`` (a key of KINDS), or a UserError: an
    empty name (it would be the current folder), a file, a folder that holds another kind of
    result, or one whose marker file of this kind is not a file (writing it would fail after
    the work)."""
    if not str(text).strip():
        raise UserError(f"{option}: give a folder name (an empty one would write into the current folder)")
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise UserError(f"{option} {out}: is a file, not a folder")
    if not out.is_dir():
        return out
    for other, (what, markers) in KINDS.items():
        if other != kind and all((out / name).exists() for name in markers):
            raise UserError(f"{option} {out}: holds {what} ({', '.join(markers)}), not {KINDS[kind][0]}: "
                            "choose another folder")
    for name in KINDS[kind][1]:
        p = out / name
        if p.exists() and not p.is_file():
            raise UserError(f"{p}: is not a file, so the results cannot be written there: choose another {option}")
    return out


def refuse_earlier(out: Path, earlier: list[Path], what: str, text: str, default: str, force: bool) -> None:
    """A folder that holds an earlier ``what`` (its files ``earlier``) is replaced with --force or
    when it is the command's default folder (``text`` the --out as given), refused otherwise:
    no result is lost to a typo."""
    if earlier and not (force or os.path.normpath(text) == os.path.normpath(default)):    # (runs/latest/ too)
        shown = ", ".join(str(p.relative_to(out)) for p in earlier[:3]) + (", …" if len(earlier) > 3 else "")
        raise UserError(f"{out} holds an earlier {what} ({len(earlier)} file(s): {shown}): choose another --out, "
                        "or add --force to replace it")


def make_folder(path: Path, option: str = "--out") -> Path:
    """``mkdir -p`` with the failing folder named in a UserError."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option}: cannot create the folder {exc.filename or path}: {exc.strerror}") from None
    return path
