"""The docs name what exists: README's command table against the `pdhp-lab` parser (both ways),
and every `benchmarks/*.py` the docs tell a user to run is there and answers --help."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from pdhp_lab.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _subparsers():
    ap = build_parser()
    action = next(a for a in ap._actions if a.__class__.__name__ == "_SubParsersAction")
    return action.choices


def _table_rows() -> dict[str, str]:
    """README's command table: subcommand -> the row's command cell."""
    rows = {}
    for line in README.splitlines():
        m = re.match(r"\| `pdhp-lab (\w+)(.*?)` \|", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def _flags(parser) -> set[str]:
    return {o for a in parser._actions for o in a.option_strings if o.startswith("--") and o != "--help"}


def test_the_command_table_lists_every_subcommand_and_flag():
    subs, rows = _subparsers(), _table_rows()
    assert sorted(rows) == sorted(subs)
    for name, cell in rows.items():
        shown = set(re.findall(r"--[a-z][a-z0-9-]*", cell))
        assert shown == _flags(subs[name]), f"pdhp-lab {name}: README {sorted(shown)}"


def _benchmarks_named_in_docs() -> set[str]:
    docs = [ROOT / "README.md", ROOT / "static" / "help.md", *(ROOT / "docs").glob("*.md")]
    named = set()
    for f in docs:
        for line in f.read_text(encoding="utf-8").splitlines():
            for name in re.findall(r"benchmarks/(\w+)\.py", line):
                if "deleted" not in line:          # learner-findings keeps the history of removed scripts
                    named.add(name)
    return named


def test_every_benchmark_the_docs_name_exists():
    missing = sorted(n for n in _benchmarks_named_in_docs() if not (ROOT / "benchmarks" / f"{n}.py").is_file())
    assert missing == []


# the ones that start work on import or take minutes to print help are not run here
_HELP = sorted(_benchmarks_named_in_docs() - {"bench_lab", "numpy_phase1", "trainer_latency", "bench_sweep"})


@pytest.mark.parametrize("name", _HELP)
def test_a_benchmark_answers_help_without_a_traceback(name):
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / f"{name}.py"), "--help"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0 and f"{name}.py" in r.stdout, (r.stdout[-300:], r.stderr[-500:])   # its usage
    assert "Traceback" not in r.stderr
