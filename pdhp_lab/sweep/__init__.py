"""Sweeps for robustness studies: ``pdhp-lab sweep SPEC --out DIR`` (docs/sweeps.md).

    spec.py     the spec (YAML, validated into frozen dataclasses) and each cell's scenario
    engine.py   run_cell (a pure function of a plain dict), the local and the Ray engines, results.csv
    report.py   summary.csv (Wilson intervals, quartiles) and the figures
    command.py  the command line
"""
from .engine import SweepError, SweepRun, read_results, run_cell, run_sweep
from .report import summarise_cells, wilson
from .spec import Axis, Cell, Sampling, SpecError, SweepSpec, load_spec, parse_spec

__all__ = ["SweepSpec", "Axis", "Sampling", "Cell", "SpecError", "SweepError", "SweepRun", "parse_spec", "load_spec",
           "run_sweep", "run_cell", "read_results", "summarise_cells", "wilson"]
