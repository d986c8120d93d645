"""Tests of pdhp_lab.scenario_io: YAML round trip and every bad-input path (issue 2, item 5).

Every failure must be one ``ScenarioError`` whose message names the file and
the field; nothing else may escape.
"""
from __future__ import annotations

import copy
import math

import numpy as np

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pdhp_lab import config, paths
from pdhp_lab.scenario_io import (
    MAX_FILE_BYTES, ScenarioError, default_scenario, dumps_scenario, load_scenario,
    loads_scenario, parse_scenario, preset_names, resolve_scenario, save_scenario,
    scenario_to_dict, scenario_warnings,
)

PRESETS = preset_names()


def test_expected_presets_exist():
    assert {"single-obstacle", "three-obstacles", "no-obstacle", "s-curve", "circle"} <= set(PRESETS)
    for name in PRESETS:
        assert resolve_scenario(name).description


def test_default_scenario_is_fig5():
    sc = default_scenario()
    assert sc.name == "single-obstacle"
    assert sc.robot.radius == 1.0 and [o.radius for o in sc.obstacles] == [1.0]
    assert sc.path.type == "line" and sc.steps == 1000     # K_1 = 1000 of Section 4.1.1
    assert sc.params == config.Params()                       # the paper's values


def test_params_defaults_are_section_4_1_1():
    p = config.Params()
    assert (p.gamma, p.mu, p.mu_c, p.alpha_a, p.alpha_c, p.beta_a, p.beta_c) == (0.95, 1, 0.001, 0.2, 0.4, 0.4, 0.4)
    assert (p.delta_o, p.delta_bar_o, p.kappa_o, p.kappa_bar_o, p.r_d) == (1.5, 5, 5.5, 600, 6)
    assert p.Q1 == (1.0,) * 5 and p.R1 == (0.01,) * 2 and p.Q2 == (0.001,) * 5 and p.R2 == (0.001,) * 2
    assert config.Scenario().dh == 0.05


def test_three_obstacles_preset_matches_fig9():
    sc = resolve_scenario("three-obstacles")
    assert sc.robot.radius == 1.3
    assert sorted(o.radius for o in sc.obstacles) == [0.7, 1.0, 1.3]
    assert 70.0 <= sc.path.length <= 78.0
    assert sc.v_r == 1.0


# ---------------------------------------------------------------------------
# round trip


@pytest.mark.parametrize("name", PRESETS)
def test_preset_round_trip(name, tmp_path):
    sc = resolve_scenario(name)
    text = dumps_scenario(sc)
    assert loads_scenario(text, "x.yaml") == sc
    f = tmp_path / f"{name}.yaml"
    save_scenario(sc, f)
    assert load_scenario(f) == sc
    assert [p.name for p in tmp_path.iterdir()] == [f"{name}.yaml"]      # no temporary file left
    # saving is deterministic
    save_scenario(load_scenario(f), tmp_path / "again.yaml")
    assert (tmp_path / "again.yaml").read_text() == f.read_text()


finite = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)
xy = st.tuples(finite(-100, 100), finite(-100, 100))

path_strategy = st.one_of(
    st.builds(paths.LinePath, start=xy, heading_deg=finite(-360, 360), length_m=finite(1, 500)),
    st.builds(paths.ArcPath, start=xy, heading_deg=finite(-360, 360), radius=finite(1, 100),
              angle_deg=st.one_of(finite(10, 360), finite(-360, -10))),
    st.builds(paths.SinePath, start=xy, heading_deg=finite(-360, 360), length_m=finite(5, 200),
              amplitude=finite(-5, 5), wavelength=finite(5, 100)),
    st.lists(xy, min_size=2, max_size=6).map(lambda w: paths.SplinePath(waypoints=tuple(w))),
)


@st.composite
def scenarios(draw):
    r = draw(finite(0.2, 2.0))
    robot = config.Robot(radius=r, x=draw(finite(-50, 50)), y=draw(finite(-50, 50)),
                         theta=draw(finite(-7, 7)), v=draw(finite(-2, 2)), omega=draw(finite(-1, 1)))
    obstacles = tuple(
        config.Obstacle(x=draw(finite(-100, 100)), y=draw(finite(-100, 100)), radius=draw(finite(0.6, 2.0)))
        for _ in range(draw(st.integers(0, 4))))
    r_d = draw(finite(5.0, 20.0))
    params = config.Params(
        gamma=draw(finite(0.01, 1.0)), Q1=tuple(draw(st.lists(finite(0.01, 10), min_size=5, max_size=5))),
        R1=tuple(draw(st.lists(finite(1e-4, 1), min_size=2, max_size=2))),
        Q2=tuple(draw(st.lists(finite(0, 1), min_size=5, max_size=5))),
        mu=draw(finite(0, 10)), alpha_a=draw(finite(0, 1)), beta_c=draw(finite(0, 1)),
        kappa_o=draw(finite(0.1, 100)), delta_o=draw(finite(0.05, 0.75)),
        r_d=r_d, delta_bar_o=draw(finite(0.1, 0.9)) * r_d,
        detect_half_angle_deg=draw(finite(1, 180)), max_iter_phase1=draw(st.integers(0, 500)),
        eps1=draw(finite(0, 1)), seed=draw(st.integers(0, 2**32 - 1)))
    return config.Scenario(
        name=draw(st.text(max_size=30)), description=draw(st.text(max_size=60)),
        dh=draw(finite(0.01, 0.2)), v_r=draw(finite(0.2, 3.0)), robot=robot,
        path=draw(path_strategy), obstacles=obstacles, params=params)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_random_scenario_round_trip(sc):
    try:
        parse_scenario(scenario_to_dict(sc), "gen")
    except ScenarioError as exc:
        # the generator does not avoid these cross-field constraints; anything else is a bug
        expected = ("overlaps the robot's start", "repeats the previous waypoint",
                    "params.delta_o: must be below", "too many")
        assert any(e in str(exc) for e in expected), str(exc)
        assume(False)
    assert loads_scenario(dumps_scenario(sc), "gen.yaml") == sc


def test_dumped_file_is_plain_safe_yaml():
    text = dumps_scenario(resolve_scenario("three-obstacles"))
    assert "!!" not in text and "&" not in text
    d = yaml.safe_load(text)
    assert d["path"]["type"] == "spline" and len(d["obstacles"]) == 3


def test_scientific_notation_without_dot_is_a_number():
    """PyYAML reads 1e-3 as text (YAML 1.1); people write it anyway."""
    sc = loads_scenario("params: {eps1: 1e-3, eps2: 2E-4}\n", "f.yaml")
    assert sc.params.eps1 == 0.001 and sc.params.eps2 == 0.0002
    # everywhere a number stands: a scalar diagonal (it was tested as a number before it was
    # read, so "1e-3" was refused there), a list's entries, a robot's pose
    sc = loads_scenario("params: {R2: 1e-3, Q1: 2E0, Q2: [1e-3, 1e-3, 1e-3, 1e-3, 1e-2]}\n"
                        "robot: {x: -1e0, y: -1e0}\n", "f.yaml")
    assert sc.params.R2 == (0.001, 0.001) and sc.params.Q1 == (2.0,) * 5 and sc.params.Q2[4] == 0.01
    assert sc.robot.x == -1.0
    # text that merely looks like it stays text
    from pdhp_lab.scenario_io import safe_load
    assert safe_load("a: '1e3'\nb: 1e3x\nc: e3\nd: 1e3") == {"a": "1e3", "b": "1e3x", "c": "e3", "d": 1000.0}
    # and what is written is read back as it was: a name "1e3" is quoted, a number stays one
    from dataclasses import replace

    from pdhp_lab.scenario_io import dumps_scenario, safe_dump
    sc = replace(resolve_scenario("single-obstacle"), name="1e3", description="5E+2")
    text = dumps_scenario(sc)
    assert "name: '1e3'" in text and loads_scenario(text, "f.yaml") == sc
    assert safe_load(safe_dump({"a": 1e-5, "b": "2.5e4", "c": [1e3]})) == {"a": 1e-5, "b": "2.5e4", "c": [1000.0]}


def test_a_sweep_spec_read_as_a_scenario_says_what_it_is():
    """The lab's own "Export spec (YAML)" uploaded back got "axes: unknown key (allowed: …)"."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "presets" / "sweeps" / "mu-beta_a.yaml").read_text(encoding="utf-8")
    with pytest.raises(ScenarioError, match=r"^spec\.yaml: a sweep spec, not a scenario \(it has 'base' and "
                                            r"'axes'\): run it with `pdhp-lab sweep FILE --out DIR`"):
        loads_scenario(text, "spec.yaml")


def test_params_given_one_number_for_a_diagonal_in_python():
    """``with_params(R2=1e-3)`` means 1e-3 I, as in a file: it trained with a 0-d array before
    (check_scenario passed it: it checks the file the scenario would be written as)."""
    import numpy as np

    from pdhp_lab.config import Params
    from pdhp_lab.scenario_io import check_scenario

    assert Params(R2=1e-3).R2 == (0.001, 0.001) and Params(Q1=3).Q1 == (3.0,) * 5
    assert Params(R1=[1, 2]).R1 == (1, 2) and Params(Q2=np.full(5, 0.5)).Q2 == (0.5,) * 5
    for v in (np.float32(0.5), np.int64(2), np.array(0.5)):          # numpy scalars and 0-d arrays
        assert Params(Q1=v).Q1 == (float(v),) * 5
    with pytest.raises(ValueError, match=r"^Params\.R1: one number or a list of 2 numbers"):
        Params(R1=np.eye(2))
    assert hash(Params(R1=[1, 2])) == hash(Params(R1=(1, 2)))
    sc = resolve_scenario("single-obstacle").with_params(R2=1e-3)
    assert check_scenario(sc) == [] and sc.params.matrices()[3].shape == (2, 2)


def test_seed_accepts_the_full_32_bit_range():
    assert loads_scenario("params: {seed: 4294967295}\n", "f.yaml").params.seed == 2**32 - 1
    with pytest.raises(ScenarioError, match="params.seed"):
        loads_scenario("params: {seed: 4294967296}\n", "f.yaml")


def test_scalar_diagonal_means_scalar_identity():
    sc = loads_scenario("params: {Q1: 2, R1: 0.5}\n", "f.yaml")
    assert sc.params.Q1 == (2.0,) * 5 and sc.params.R1 == (0.5, 0.5)


# ---------------------------------------------------------------------------
# bad inputs: every one names the file and the field

GOOD = scenario_to_dict(resolve_scenario("single-obstacle"))


def _with(**changes):
    """GOOD with dotted-path changes, e.g. _with(**{"robot.radius": 0})."""
    d = copy.deepcopy(GOOD)
    for key, val in changes.items():
        *head, last = key.split(".")
        node = d
        for h in head:
            node = node[int(h)] if isinstance(node, list) else node[h]
        if isinstance(node, list):
            node[int(last)] = val
        else:
            node[last] = val
    return d


BAD_DICTS = {
    # id: (document, text the message must contain as the field)
    "unknown_top_key": ({**GOOD, "speed": 1.0}, "speed"),
    "unknown_robot_key": (_with(**{"robot.radiuss": 1.0}), "robot.radiuss"),
    "unknown_param_key": (_with(**{"params.alpha": 0.1}), "params.alpha"),
    "unknown_path_key": (_with(**{"path.radius": 3.0}), "path.radius"),
    "unknown_obstacle_key": (_with(**{"obstacles.0.r": 1.0}), "obstacles[0].r"),
    "missing_obstacle_field": ({**GOOD, "obstacles": [{"x": 25.0, "y": 0.0}]}, "obstacles[0].radius"),
    "dh_text": (_with(dh="fast"), "dh"),
    "v_r_bool": (_with(v_r=True), "v_r"),
    "radius_list": (_with(**{"robot.radius": [1.0]}), "robot.radius"),
    "robot_not_mapping": (_with(robot=5), "robot"),
    "obstacles_mapping": (_with(obstacles={"x": 1}), "obstacles"),
    "obstacle_not_mapping": (_with(obstacles=[[25, 0, 1]]), "obstacles[0]"),
    "path_text": (_with(path="line"), "path"),
    "path_type_unknown": (_with(**{"path.type": "zigzag"}), "path.type"),
    "path_type_missing": ({**GOOD, "path": {"length_m": 50.0}}, "path.type: missing"),
    "start_one_number": (_with(**{"path.start": [0.0]}), "path.start"),
    "Q1_text": (_with(**{"params.Q1": "abc"}), "params.Q1"),
    "Q1_short": (_with(**{"params.Q1": [1, 1, 1]}), "params.Q1"),
    "R1_zero_entry": (_with(**{"params.R1": [0.01, 0.0]}), "params.R1[1]"),
    "Q2_negative": (_with(**{"params.Q2": [0.001, -1, 0, 0, 0]}), "params.Q2[1]"),
    "name_number": (_with(name=5), "name"),
    "seed_fraction": (_with(**{"params.seed": 1.5}), "params.seed"),
    "max_iter_text": (_with(**{"params.max_iter_phase1": "30"}), "params.max_iter_phase1"),
    "robot_radius_zero": (_with(**{"robot.radius": 0}), "robot.radius"),
    "robot_radius_negative": (_with(**{"robot.radius": -1.0}), "robot.radius"),
    "obstacle_radius_zero": (_with(**{"obstacles.0.radius": 0.0}), "obstacles[0].radius"),
    "obstacle_radius_negative": (_with(**{"obstacles.0.radius": -1}), "obstacles[0].radius"),
    "arc_radius_negative": (_with(path={"type": "arc", "radius": -5.0, "angle_deg": 90.0}), "path.radius"),
    "arc_angle_zero": (_with(path={"type": "arc", "radius": 5.0, "angle_deg": 0.0}), "path.angle_deg"),
    "line_length_negative": (_with(**{"path.length_m": -3.0}), "path.length_m"),
    "dh_nan": (_with(dh=float("nan")), "dh"),
    "x_inf": (_with(**{"obstacles.0.x": float("inf")}), "obstacles[0].x"),
    "theta_minus_inf": (_with(**{"robot.theta": float("-inf")}), "robot.theta"),
    "waypoint_nan": (_with(path={"type": "spline", "waypoints": [[0, 0], [float("nan"), 1], [9, 9]]}),
                     "path.waypoints[1][0]"),
    "huge_number": (_with(**{"robot.x": 1e300}), "robot.x"),
    "huge_integer": (_with(**{"robot.x": 10**400}), "robot.x"),
    "obstacle_on_start": (_with(**{"obstacles.0.x": 0.5, "obstacles.0.y": -0.5}), "obstacles[0]"),
    "obstacle_touching_start": (_with(**{"obstacles.0.x": 0.0, "obstacles.0.y": 1.0}), "obstacles[0]"),
    "path_too_short": (_with(**{"path.length_m": 0.04}), "path"),
    "spline_one_waypoint": (_with(path={"type": "spline", "waypoints": [[0, 0]]}), "path.waypoints"),
    "spline_repeated_waypoint": (_with(path={"type": "spline", "waypoints": [[0, 0], [5, 0], [5, 0]]}),
                                 "path.waypoints[2]"),
    "spline_point_three_numbers": (_with(path={"type": "spline", "waypoints": [[0, 0, 0], [5, 0]]}),
                                   "path.waypoints[0]"),
    "gamma_zero": (_with(**{"params.gamma": 0.0}), "params.gamma"),
    "gamma_above_one": (_with(**{"params.gamma": 1.5}), "params.gamma"),
    "dh_zero": (_with(dh=0), "dh"),
    "v_r_negative": (_with(v_r=-1.0), "v_r"),
    "r_d_inside_collision": (_with(**{"params.r_d": 1.9, "params.delta_bar_o": 1.0}), "params.r_d"),
    "delta_bar_beyond_r_d": (_with(**{"params.delta_bar_o": 6.0}), "params.delta_bar_o"),
    "half_angle_zero": (_with(**{"params.detect_half_angle_deg": 0}), "params.detect_half_angle_deg"),
    "too_many_obstacles": (_with(obstacles=[{"x": 10.0 + 20 * i, "y": 0.0, "radius": 1.0} for i in range(51)]),
                           "obstacles"),
    "top_level_list": ([1, 2, 3], ""),
    "key_not_text": ({**GOOD, 3: 4}, ""),
}


def _assert_clear(exc_info, source, field):
    msg = str(exc_info.value)
    assert type(exc_info.value) is ScenarioError
    assert msg.startswith(str(source)), msg
    assert field in msg, (field, msg)
    assert "\n" not in msg and len(msg) < 400, msg
    assert "Traceback" not in msg


@pytest.mark.parametrize("case", list(BAD_DICTS))
def test_bad_document_names_file_and_field(case, tmp_path):
    doc, field = BAD_DICTS[case]
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(f)
    _assert_clear(ei, f, field)


BAD_TEXTS = {
    "unclosed_flow": ("robot: {radius: 1\n", "line"),
    "bad_indentation": ("robot:\n  radius: 1\n x: 2\n", "line"),
    "tab_indent": ("robot:\n\tradius: 1\n", "line"),
    "mapping_in_scalar": ("name: a: b\n", "line"),
    "python_object_tag": ("robot: !!python/object:pdhp_lab.config.Robot {radius: 1}\n", "python/object"),
    "python_apply_tag": ("!!python/object/apply:os.system ['echo hi']\n", "python/object/apply"),
    "python_name_tag": ("dh: !!python/name:os.system\n", "python/name"),
    "custom_tag": ("dh: !shell rm -rf /\n", "line"),
    "binary_for_text": ("name: !!binary aGVsbG8=\n", "name"),
    "date_for_text": ("name: 2020-01-01\n", "name"),
    "deep_flow_nesting": ("name: " + "[" * 20000 + "]" * 20000 + "\n", "nesting"),
    "deep_block_nesting": ("".join(" " * i + f"k{i}:\n" for i in range(1200)), "nesting"),
    "giant_int_literal": ("dh: " + "9" * 5000 + "\n", "invalid YAML"),
    "nan_literal": ("dh: .nan\n", "dh"),
    "inf_literal": ("v_r: .inf\n", "v_r"),
    "empty": ("", "empty"),
    "only_comment": ("# nothing\n", "empty"),
    "scalar_document": ("42\n", "mapping"),
    "two_documents": ("dh: 0.05\n---\ndh: 0.1\n", "line"),
    "alias_bomb": ("a: &a [1, 2]\nb: &b [*a, *a]\nobstacles: [*b, *b, *b]\n", "unknown key"),
    # a key given twice: PyYAML alone keeps the last one without a word
    "null_section": ("params:\n", "params: must be a mapping (key: value), got nothing (leave the key out"),
    "duplicate_top_key": ("v_r: 1\nv_r: 2\n", "line 2, column 1: duplicate key 'v_r'"),
    "duplicate_nested_key": ("obstacles:\n  - {x: 25, y: 0, radius: 1, radius: 3}\n",
                             "line 2, column 30: duplicate key 'radius'"),
}


@pytest.mark.parametrize("case", list(BAD_TEXTS))
def test_bad_yaml_text_names_file_and_problem(case, tmp_path):
    text, what = BAD_TEXTS[case]
    f = tmp_path / f"{case}.yaml"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(f)
    _assert_clear(ei, f, what)


def test_huge_file(tmp_path):
    f = tmp_path / "huge.yaml"
    f.write_text("# " + "x" * (MAX_FILE_BYTES + 10) + "\n", encoding="utf-8")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(f)
    _assert_clear(ei, f, "bytes")
    with pytest.raises(ScenarioError) as ei:
        loads_scenario("#" * (MAX_FILE_BYTES + 1), "big.yaml")
    _assert_clear(ei, "big.yaml", "at most")


def test_non_utf8(tmp_path):
    f = tmp_path / "latin1.yaml"
    f.write_bytes("name: caf\xe9\n".encode("latin-1"))
    with pytest.raises(ScenarioError) as ei:
        load_scenario(f)
    _assert_clear(ei, f, "UTF-8")


def test_missing_file_directory_and_long_name(tmp_path):
    with pytest.raises(ScenarioError) as ei:
        load_scenario(tmp_path / "nope.yaml")
    _assert_clear(ei, tmp_path / "nope.yaml", "no such file")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(tmp_path)
    _assert_clear(ei, tmp_path, "directory")
    with pytest.raises(ScenarioError) as ei:
        resolve_scenario("a" * 5000)
    assert "cannot read" in str(ei.value)


def test_error_of_top_level_field_reads_file_colon_field(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("dh: -1\n")
    with pytest.raises(ScenarioError, match=r"s\.yaml: dh: must be > 0, got -1$"):
        load_scenario(f)
    with pytest.raises(ScenarioError, match=r"s\.yaml: obstacles\[0\]\.radius: must be > 0"):
        loads_scenario("obstacles: [{x: 9, y: 0, radius: -1}]\n", str(f))


# ---------------------------------------------------------------------------
# fuzz: nothing but ScenarioError ever escapes

json_like = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda ch: st.lists(ch, max_size=4) | st.dictionaries(st.text(max_size=8), ch, max_size=4),
    max_leaves=20)


def _leaf_paths(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaf_paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaf_paths(v, prefix + (i,))
    yield prefix


ALL_PATHS = [p for p in _leaf_paths(scenario_to_dict(resolve_scenario("three-obstacles"))) if p]


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(ALL_PATHS), json_like)
def test_fuzz_replaced_field_raises_only_scenario_error(where, junk):
    d = scenario_to_dict(resolve_scenario("three-obstacles"))
    node = d
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = junk
    try:
        sc = parse_scenario(d, "fuzz.yaml")
    except ScenarioError as exc:
        assert str(exc).startswith("fuzz.yaml")
    else:
        assert isinstance(sc, config.Scenario)
        assert math.isfinite(sc.path.length)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300) | st.text(max_size=300))
def test_fuzz_arbitrary_text_raises_only_scenario_error(blob):
    try:
        loads_scenario(blob, "blob.yaml")
    except ScenarioError as exc:
        assert str(exc).startswith("blob.yaml")


# ---------------------------------------------------------------------------
# warnings


def test_overlapping_influence_regions_warn():
    d = _with(obstacles=[{"x": 20.0, "y": 0.0, "radius": 1.0}, {"x": 28.0, "y": 0.0, "radius": 1.0}])
    ws = scenario_warnings(parse_scenario(d, "w.yaml"))
    assert any("obstacles[0] and obstacles[1]" in w and "overlap" in w for w in ws)


def test_a_start_far_from_the_path_warns_and_a_near_one_does_not():
    far = scenario_warnings(parse_scenario(_with(robot={"x": 500.0, "y": 500.0}), "w.yaml"))
    assert [w for w in far if w.startswith("robot: starts 707 m from the path's start (0, 0)")]
    near = scenario_warnings(parse_scenario(_with(robot={"x": -1.2, "y": 1.5}), "w.yaml"))      # 1.92 m
    assert not [w for w in near if w.startswith("robot:")]
    # (from 2.5 m some seeds diverge on the presets: benchmarks/warn_limits.py)
    off = scenario_warnings(parse_scenario(_with(robot={"x": 0.0, "y": -2.5}), "w.yaml"))
    assert [w for w in off if w.startswith("robot: starts 2.5 m from the path's start (0, 0)")], off


def test_a_long_step_and_a_fast_leader_warn_where_the_learner_was_measured_to_fail():
    from pdhp_lab.scenario_io import DH_WARN_S, V_R_WARN

    assert (DH_WARN_S, V_R_WARN) == (0.075, 2.5)
    def kinds(**kw):
        return [w.split(":")[0] for w in scenario_warnings(parse_scenario(_with(**kw), "w.yaml"))]
    assert kinds() == []
    assert kinds(dh=0.075, v_r=2.5) == []
    assert kinds(dh=0.1) == ["dh"]
    assert kinds(v_r=3.0) == ["v_r"]
    # one step longer than half the smallest r + r_o: a collision between two steps can go unseen
    assert kinds(dh=0.5, v_r=2.5, obstacles=[{"x": 20.0, "y": 3.0, "radius": 1.2}]) == ["dh", "dh, v_r"]
    assert kinds(dh=0.4, v_r=2.5, obstacles=[{"x": 20.0, "y": 3.0, "radius": 1.2}]) == ["dh"]     # 1 m < 1.1 m


def test_many_obstacles_give_a_few_warnings_of_each_kind():
    """50 obstacles in a row make hundreds of overlapping pairs: the first three of a kind are
    listed, and one line counts the rest."""
    obs = [{"x": 1.0 + 0.9 * i, "y": 3.0, "radius": 0.2} for i in range(50)]
    ws = scenario_warnings(parse_scenario(_with(obstacles=obs), "w.yaml"))
    pairs = [w for w in ws if "overlap" in w]
    assert len(pairs) == 4, pairs
    n = sum(1 for i in range(50) for j in range(i + 1, 50) if 0.9 * (j - i) < 2 * 6.0)
    assert pairs[3] == f"pairs of obstacles: {n - 3} more whose influence regions overlap ({n} in all)"
    assert len(ws) <= 12, ws
    # four of a kind are all listed: a count line in place of the fourth would save nothing
    four = scenario_warnings(parse_scenario(_with(obstacles=obs[:4]), "w.yaml"))
    assert [w for w in four if "delta_o" in w or "more with" in w] == [w for w in four if "delta_o" in w]
    assert len([w for w in four if "delta_o" in w]) == 4


def test_an_obstacle_beside_an_end_of_the_path_warns_within_r_d():
    ends = [{"x": -2.0, "y": 2.0, "radius": 0.5}, {"x": 53.0, "y": 3.0, "radius": 0.5},
            {"x": 50.0, "y": 20.0, "radius": 0.5}]                   # the last: 20 m off, beyond r_d
    ws = [w for w in scenario_warnings(parse_scenario(_with(obstacles=ends), "w.yaml")) if "beside" in w]
    assert ws == ["obstacles[0]: beside or beyond the path's start (2.83 m from it, within r_d = 6 m)",
                  "obstacles[1]: beside or beyond the path's end (4.24 m from it, within r_d = 6 m): passed "
                  "by reaching the end clear of it"]
    # a closed path has no end to be beside: its start is its end
    loop = _with(path={"type": "arc", "radius": 8.0, "angle_deg": 360.0}, obstacles=[{"x": -2.0, "y": 2.0, "radius": 0.5}])
    assert not [w for w in scenario_warnings(parse_scenario(loop, "w.yaml")) if "beside" in w]


def test_a_spline_that_doubles_back_warns_of_its_cusp():
    """Where a drawn spline turns back on itself its speed vanishes, and the sampled curvature can
    miss the cusp (0 on a back-and-forth line); the heading's turn between samples does not."""
    for pts in ([[0, 0], [20, 0], [10, 0.0001]], [[0, 0], [50, 0], [0, 0], [50, 0]]):
        d = _with(path={"type": "spline", "waypoints": pts})
        ws = [w for w in scenario_warnings(parse_scenario(d, "w.yaml")) if w.startswith("path:")]
        assert len(ws) == 1 and ws[0].startswith("path: doubles back at (") and "a cusp" in ws[0], (pts, ws)
    tight = _with(path={"type": "arc", "radius": 0.8, "angle_deg": 90.0})      # r = 1 m: tighter, no cusp
    ws = [w for w in scenario_warnings(parse_scenario(tight, "w.yaml")) if w.startswith("path:")]
    assert len(ws) == 1 and ws[0].startswith("path: turns with a radius of 0.8 m"), ws
    smooth = _with(path={"type": "spline", "waypoints": [[0, 0], [20, 5], [40, 0]]})
    assert not [w for w in scenario_warnings(parse_scenario(smooth, "w.yaml")) if w.startswith("path:")]


@pytest.mark.parametrize("name", PRESETS)
def test_presets_have_no_overlap_warning(name):
    assert not any("overlap" in w for w in scenario_warnings(resolve_scenario(name)))


def test_docs_example_loads_and_schema_lists_every_field():
    """docs/scenario.md stays in step with config.py."""
    import re
    from dataclasses import fields
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenario.md").read_text(encoding="utf-8")
    example = re.search(r"```yaml\n(.*?)```", doc, re.S).group(1)
    sc = loads_scenario(example, "docs/scenario.md")
    assert sc.params.beta_a == 0.1 and sc.params.eps1 == 1e-4 and sc.params.Q1 == (1.0,) * 5
    for cls in (config.Scenario, config.Robot, config.Obstacle, config.Params,
                paths.LinePath, paths.ArcPath, paths.SinePath, paths.SplinePath):
        for f in fields(cls):
            assert f"`{f.name}`" in doc, (cls.__name__, f.name)
    for obj in (config.Params(), config.Robot(), paths.LinePath(), paths.ArcPath(), paths.SinePath()):
        for name, value in vars(obj).items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                assert re.search(rf"\| `{name}` \|[^|]*\|[^|]*\| `{value!r}`", doc), (obj, name)


def test_delta_o_beyond_a_small_obstacle_is_capped_with_a_warning():
    """A small obstacle (r + r_o <= delta_o) is accepted: its delta_o is capped at
    0.75 (r + r_o) (fields.effective_delta_o) and the user is told."""
    from pdhp_lab.fields import barrier_field, effective_delta_o
    from pdhp_lab.scenario_io import parse_scenario, scenario_warnings

    sc = parse_scenario(_with(**{"params.delta_o": 2.5}), "f.yaml")
    warns = scenario_warnings(sc)
    assert any("delta_o" in w and "obstacles[0]" in w for w in warns)
    o = sc.obstacles[0]
    d_eff = effective_delta_o(2.5, o.radius, sc.robot.radius)
    assert d_eff == pytest.approx(0.75 * (o.radius + sc.robot.radius))
    # the field is still positive and growing inside the relaxed region
    q_o = np.array([[o.x, o.y]])
    vals = [barrier_field(np.array([o.x + d, o.y]), q_o, [o.radius], sc.robot.radius, 5.5, 2.5)[0][0]
            for d in (0.1, 0.5, d_eff, 0.9 * (o.radius + sc.robot.radius))]
    assert all(a > b > 0 for a, b in zip(vals, vals[1:]))


def test_a_path_that_doubles_back_warns_with_where():
    d = _with(path={"type": "spline", "waypoints": [[0, 0], [10, 0], [5, 0.5]]}, obstacles=[])
    ws = scenario_warnings(parse_scenario(d, "w.yaml"))
    hits = [w for w in ws if w.startswith("path: turns with a radius")]
    assert len(hits) == 1 and "(10.1, -0.1)" in hits[0] and "doubles back" in hits[0], ws


@pytest.mark.parametrize("name", PRESETS)
def test_presets_have_no_sharp_turn_warning(name):
    assert not any(w.startswith("path:") for w in scenario_warnings(resolve_scenario(name)))


def test_a_u_turn_wider_than_the_robot_does_not_warn():
    d = _with(path={"type": "spline", "waypoints": [[0, 0], [10, 0], [10.5, 3], [0, 3]]}, obstacles=[])
    assert not any(w.startswith("path:") for w in scenario_warnings(parse_scenario(d, "w.yaml")))


def test_a_name_that_yaml_reads_as_a_number_says_to_quote_it():
    with pytest.raises(ScenarioError, match=r"^f\.yaml: name: must be text, got float \(YAML reads it as a number: "
                                            r"put it in quotes\)$"):
        loads_scenario("name: 1e3\n", "f.yaml")
    assert loads_scenario("name: '1e3'\n", "f.yaml").name == "1e3"
