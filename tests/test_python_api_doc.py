"""docs/python-api.md: every script on the page runs as it stands and prints what the page says.

The page's scripts are its users' starting points; when the code changes what they print, this
test names the script and shows both outputs, and the page is updated with the measured text.
"""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pdhp_lab.scenario_io import ScenarioError, check_scenario, resolve_scenario

DOC = Path(__file__).resolve().parents[1] / "docs" / "python-api.md"
BLOCK = re.compile(r"```python\n(.*?)```\s*\n\s*Prints[^\n]*:\s*\n\s*```text\n(.*?)```", re.S)


def scripts() -> list[tuple[str, str]]:
    text = DOC.read_text(encoding="utf-8")
    found = BLOCK.findall(text)
    assert len(found) == text.count("```python"), "every python block is followed by its 'Prints:' block"
    return found


def test_the_page_has_its_scripts():
    found = scripts()
    assert len(found) == 4
    for code, printed in found:
        assert code.startswith('"""'), "each script opens with a docstring saying what it does"
        assert printed.strip(), "each script's output is on the page"


@pytest.mark.parametrize("i", range(4))
def test_script_prints_what_the_page_says(i, tmp_path):
    code, printed = scripts()[i]
    (tmp_path / "script.py").write_text(code, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "script.py"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=600, env=env)
    title = code.splitlines()[0]
    assert out.returncode == 0, f"{title}\n{out.stderr[-3000:]}"
    assert same_output(out.stdout, printed), f"{title}: the page says\n{printed}\nthe script printed\n{out.stdout}"


NUMBER = re.compile(r"[-+]?\d+\.\d+(?:e[-+]?\d+)?")


def same_output(got: str, page: str) -> bool:
    """The text alike, and every decimal number alike to the last digit the page prints (one
    unit of it: another CPU's libm may round a last digit the other way); whole numbers (seed
    counts, passes) exactly."""
    g, p = NUMBER.split(got), NUMBER.split(page)
    if g != p:
        return False
    for a, b in zip(NUMBER.findall(got), NUMBER.findall(page)):
        digits = len(b.split(".")[1].split("e")[0])
        if abs(float(a) - float(b)) > 1.01 * 10.0 ** -digits * (10.0 ** int(b.split("e")[1]) if "e" in b else 1):
            return False
    return True


def test_same_output_is_strict_but_for_a_last_digit():
    page = "20/20 succeed, median J_e 1.060, lowest clearance 0.16 m\n"
    assert same_output(page, page)
    assert same_output(page.replace("1.060", "1.061"), page)          # one unit of the last digit
    assert not same_output(page.replace("1.060", "1.062"), page)
    assert not same_output(page.replace("20/20", "19/20"), page)       # whole numbers exactly
    assert not same_output(page.replace("succeed", "collide"), page)
    assert not same_output(page + "more\n", page)


def test_check_scenario_names_the_field():
    from dataclasses import replace

    sc = resolve_scenario("single-obstacle")
    assert check_scenario(sc) == []
    o = sc.obstacles[0]
    with pytest.raises(ScenarioError, match=r"^single-obstacle: obstacles\[0\]\.radius: must be > 0, got -1$"):
        check_scenario(replace(sc, obstacles=(replace(o, radius=-1.0),)))
    with pytest.raises(ScenarioError, match=r"^single-obstacle: obstacles\[0\]: overlaps the robot's start"):
        check_scenario(replace(sc, obstacles=(replace(o, x=sc.robot.x, y=sc.robot.y),)))
    with pytest.raises(ScenarioError, match=r"^single-obstacle: params\.gamma: must be <= 1, got 2$"):
        check_scenario(sc.with_params(gamma=2.0))
    with pytest.raises(ScenarioError, match="expected a Scenario, got dict"):
        check_scenario({"name": "x"})
    far = replace(sc, robot=replace(sc.robot, x=-30.0))
    (w,) = check_scenario(far)
    assert w.startswith("robot: starts 30 m from the path's start")


def test_a_sweep_script_without_the_main_guard_is_told_so(tmp_path):
    """docs/python-api.md: without ``if __name__ == "__main__":`` the spawned workers die on import;
    the cells' rows say why, instead of a bare BrokenProcessPool. (MPC cells always run in the
    pool, whatever the number of cores.)"""
    (tmp_path / "noguard.py").write_text(
        "from pdhp_lab.sweep import parse_spec, run_sweep\n"
        "spec = parse_spec({'base': 'single-obstacle', 'methods': ['mpc-lc'], 'axes': [{'name': 'mu', 'values': [1, 2]}]})\n"
        "run = run_sweep(spec, out=None, workers=2)\n"
        "print(len(run.rows), run.cells_failed)\n"
        "for r in run.rows:\n"
        "    print(r['error'])\n", encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, "noguard.py"], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    head, *errors = out.stdout.splitlines()
    assert head == "2 2"
    assert len(errors) == 2
    for e in errors:
        assert e.startswith("worker failed: BrokenProcessPool")
        assert 'keep its work under `if __name__ == "__main__":`' in e
