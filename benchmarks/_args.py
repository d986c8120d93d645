"""Shared by the benchmark scripts: ``-h``/``--help`` prints the script's docstring, and too few
arguments print its usage line, instead of a traceback."""
from __future__ import annotations

import sys


def check(argv: list[str], doc: str, required: int = 0) -> int | None:
    """None when ``argv`` has at least ``required`` positional arguments and asks for no help;
    otherwise the exit status after printing the help (0) or the usage line (2)."""
    if "-h" in argv or "--help" in argv:
        print(doc)
        return 0
    if len([a for a in argv if not a.startswith("--")]) < required:
        usage = next((ln for ln in doc.splitlines() if ln.startswith("usage:")), doc)
        print(f"{usage}\n(--help for more)", file=sys.stderr)
        return 2
    return None
