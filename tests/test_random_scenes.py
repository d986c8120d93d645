"""pdhp_lab.scenes (and benchmarks/random_scenes.py): the category suite builds the scenes it says it builds.

The whole suite (1000+ scenes) runs in `pdhp-lab reproduce` and by hand (docs/algorithm.md
quotes it); these tests pin the generator's contract and run a smoke of the benchmark's table.
"""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from pdhp_lab import scenes

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("random_scenes", ROOT / "benchmarks" / "random_scenes.py")
rs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rs)


TOL = 0.02    # [m] the precision of path.closest (a 5 cm polyline) on a curve


def _offsets(sc):
    """Arc length and signed lateral offset (left > 0) of each obstacle from the path."""
    out = []
    for o in sc.obstacles:
        s, p, d = sc.path.closest(np.array([o.x, o.y]))
        _, h, _ = sc.path.sample(np.array([s]))
        left = -np.sin(h[0]) * (o.x - p[0]) + np.cos(h[0]) * (o.y - p[1])
        out.append((float(s), float(np.sign(left) * d)))
    return out


def test_every_category_once_and_reproducible():
    cats = scenes.categories()
    assert len(cats) == 22 and len(set(cats)) == 22
    assert ("line", "inside-curve", "on") not in cats and ("arc", "inside-curve", "off") in cats
    a, b = scenes.category_scenes(2, seed=7), scenes.category_scenes(2, seed=7)
    assert [c for c, _ in a] == [c for c in cats for _ in range(2)]
    assert all(x == y for (_, x), (_, y) in zip(a, b))


@pytest.mark.parametrize("k", range(6))
def test_layouts_and_starts_are_what_they_say(k):
    for (path, layout, start), sc in scenes.category_scenes(1, seed=100 + k):
        assert sc.path.type == path and 0.5 <= sc.robot.radius <= 1.5 and 0.5 <= sc.v_r <= 2.0
        assert sc.obstacles and all(0.5 <= o.radius <= 1.3 for o in sc.obstacles)
        offs = _offsets(sc)
        s = [x for x, _ in offs]
        assert all(12 - TOL <= x <= sc.path.length - 12 + TOL for x in s)
        if layout == "blocking":
            assert len(offs) <= 4 and all(abs(o) <= 1.5 + TOL for _, o in offs)
            assert all(b - a >= 13 - TOL for a, b in zip(s, s[1:]))
        elif layout == "slalom":
            assert 2 <= len(offs) <= 4
            assert all(0.5 - TOL <= abs(o) <= 1.0 + TOL for _, o in offs)
            assert all(o1 * o2 < 0 for (_, o1), (_, o2) in zip(offs, offs[1:]))      # alternating sides
            assert all(9 - TOL <= b - a <= 12 + TOL for a, b in zip(s, s[1:]))
        else:                                          # inside the bend: on the centre's side
            for x, o in offs:
                _, _, kappa = sc.path.sample(np.array([x]))
                assert np.sign(o) == np.sign(kappa[0]) and 0.5 - TOL <= abs(o) <= 1.5 + TOL
        _, p0, d0 = sc.path.closest(np.array([sc.robot.x, sc.robot.y]))
        if start == "on":
            assert d0 < 1e-6
        else:
            assert 0.5 - TOL <= d0 <= 1.5 + TOL


def test_the_category_table_counts_every_run(tmp_path, capsys):
    out = tmp_path / "scenes.jsonl"
    assert rs.main(["--categories", "1", "1", "--seed", "3", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    rows = out.read_text().splitlines()
    assert len(rows) == 22
    by_cat, by_speed = table.split("\n\n")[:2]
    assert by_cat.count("\n| ") == 23 and "| **all** | 22 | 22 |" in by_cat      # 22 categories + all
    speed_rows = [line.split(" | ") for line in by_speed.splitlines()[2:]]
    assert sum(int(r[1]) for r in speed_rows) == 22                      # every run in one speed band
    scenes_v = [json.loads(line)["v_r"] for line in rows]
    for r in speed_rows:
        lo, hi = (float(x) for x in r[0].strip("| ").split("–"))
        assert int(r[1]) == sum(lo <= v < hi or (hi == 2.0 and v == hi) for v in scenes_v)
