"""Scenario files: the shipped ones say what the paper says, and the loader is strict.

Bad files are written to pytest's tmp_path. Every failure must be a ScenarioError
whose message names what was wrong, where, and the file.
"""

import dataclasses
import itertools
import typing
from pathlib import Path

import numpy as np
import pytest

from scenarios import Scenario, ScenarioError, list_scenarios, load_scenario, scenario_path
from swarm_core import (
    Box,
    Cylinder,
    GainParams,
    Goal,
    ObstacleParams,
    ParameterError,
    PotentialParams,
    SafetyParams,
    SaturationParams,
    SensingParams,
    Sphere,
    SwarmParams,
    swarm_command,
)

SHIPPED = [
    "case1",
    "case2",
    "case2_comm20",
    "case2_fixed_gains",
    "case3",
    "case4",
    "case4_normal",
    "case5",
    "case5_detection",
]
MINIMAL = """\
[run]
duration_s = 10.0

[agents]
positions_enu_m = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]
"""


def write(tmp_path: Path, text: str, name: str = "scn.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_error(tmp_path: Path, text: str, name: str = "scn.toml") -> ScenarioError:
    path = write(tmp_path, text, name)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert path.name in str(info.value)
    return info.value


def pairwise(pos: np.ndarray) -> list[float]:
    return [float(np.linalg.norm(p - q)) for p, q in itertools.combinations(pos, 2)]


# --- the shipped files -------------------------------------------------------------


def test_list_scenarios_returns_every_shipped_file_sorted():
    assert list_scenarios() == SHIPPED
    assert {p.stem for p in scenario_path("case1").parent.glob("*.toml")} == set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_loads_with_paper_constants(name):
    s = load_scenario(name)
    assert isinstance(s, Scenario)
    assert s.name == name
    assert s.source == scenario_path(name)
    assert s.description
    assert "ENU" in s.source.read_text(encoding="utf-8").split("\n\n")[0]  # header says frame
    pot = s.params.potential
    assert (pot.a, pot.b, pot.c) == (0.03, 1.0, 25.0)
    assert pot.delta_m == pytest.approx(9.3629, abs=1e-3)
    assert s.params.obstacle.epsilon_d == 0.98
    assert s.params.saturation.mode == "per_axis"
    assert s.duration_s > 0
    assert 0 < s.dt_s <= s.duration_s
    assert s.state.n == 3
    assert s.state.ids.tolist() == [1, 2, 3]
    assert not s.state.vel_enu_mps.any()
    assert s.state.valid.all()


def test_outer_limit_is_the_papers_six_except_where_lifted():
    for name in SHIPPED:
        limit = load_scenario(name).params.saturation.outer_max_mps
        assert limit == (1000.0 if name == "case5" else 6.0), name


def test_case1_is_pure_aggregation_from_altitude_zero():
    s = load_scenario("case1")
    g = s.params.gains
    assert (g.k_x_max, g.k_y_max, g.k_z) == (0.0, 0.0, 0.0)
    assert not s.state.pos_enu_m[:, 2].any()
    assert all(15.0 <= d <= 25.0 for d in pairwise(s.state.pos_enu_m))
    assert s.duration_s == 120.0
    cmd = swarm_command(s.state, s.goal, s.params)
    assert not cmd.outer_enu_mps.any()  # only r_pot acts, unscaled (eq. 5)
    assert cmd.k_pot.tolist() == [1.0, 1.0, 1.0]


def test_case2_agents_are_free_and_the_goal_far_at_their_altitude():
    s = load_scenario("case2")
    assert all(d > s.params.potential.delta_m for d in pairwise(s.state.pos_enu_m))
    np.testing.assert_array_equal(s.goal.position_enu_m, [150.0, -30.0, 10.0])
    assert np.all(s.state.pos_enu_m[:, 2] == s.goal.position_enu_m[2])
    assert np.linalg.norm(s.state.pos_enu_m.mean(axis=0) - s.goal.position_enu_m) > 100.0
    assert s.params.gains.variable
    assert s.params.sensing == SensingParams()  # unlimited ranges


@pytest.mark.parametrize("variant", ["case2_fixed_gains", "case2_comm20"])
def test_case2_variants_share_start_and_goal(variant):
    base, s = load_scenario("case2"), load_scenario(variant)
    np.testing.assert_array_equal(s.state.pos_enu_m, base.state.pos_enu_m)
    np.testing.assert_array_equal(s.goal.position_enu_m, base.goal.position_enu_m)


def test_case2_fixed_gains_uses_k_pot_two():
    g = load_scenario("case2_fixed_gains").params.gains
    assert not g.variable
    assert g.k_pot_fixed == 2.0


def test_case2_comm20_range_splits_the_start():
    s = load_scenario("case2_comm20")
    assert s.params.sensing.comm_range_m == 20.0
    d = pairwise(s.state.pos_enu_m)
    assert any(x > 20.0 for x in d)
    assert any(x <= 20.0 for x in d)


def test_case3_same_horizontal_start_new_heights_and_paper_goal():
    base, s = load_scenario("case2"), load_scenario("case3")
    np.testing.assert_array_equal(s.goal.position_enu_m, [150.0, -30.0, 50.0])
    np.testing.assert_array_equal(s.state.pos_enu_m[:, :2], base.state.pos_enu_m[:, :2])
    assert len(set(s.state.pos_enu_m[:, 2].tolist())) == 3


@pytest.mark.parametrize(("name", "normal"), [("case4", False), ("case4_normal", True)])
def test_case4_two_small_threats_near_the_path(name, normal):
    s = load_scenario(name)
    assert s.params.obstacle.normal_enabled is normal
    assert (s.params.gains.k_x_max, s.params.gains.k_y_max) == (0.3, 0.3)
    assert len(s.obstacles) == 2
    start = s.state.pos_enu_m.mean(axis=0)
    path = s.goal.position_enu_m - start
    length = np.linalg.norm(path)
    for shape in s.obstacles.shapes:
        assert isinstance(shape, Sphere)
        assert 0.0 < shape.radius_m < 5.0  # small, but with a surface to stay out of
        rel = shape.centre_enu_m - start
        along = rel @ path / length
        assert 0.0 < along < length  # between start and goal
        assert np.linalg.norm(rel - along * path / length) < s.params.potential.delta_m
    # The push at its peak can hold off the strongest single-axis goal command.
    assert s.params.obstacle.peak_speed_mps >= s.params.saturation.outer_max_mps


def test_case4_variants_differ_only_in_the_normal_term():
    a, b = load_scenario("case4"), load_scenario("case4_normal")
    for sa, sb in zip(a.obstacles.shapes, b.obstacles.shapes, strict=True):
        np.testing.assert_array_equal(sa.centre_enu_m, sb.centre_enu_m)
    assert dataclasses.replace(a.params.obstacle, normal_enabled=True) == b.params.obstacle
    assert a.params.gains == b.params.gains


def test_case5_third_agent_starts_out_of_range_the_first_two_within():
    s = load_scenario("case5")
    rng = s.params.sensing.comm_range_m
    assert rng == 40.0
    assert (s.params.gains.k_x_max, s.params.gains.k_y_max) == (0.3, 0.3)
    p = s.state.pos_enu_m
    assert np.linalg.norm(p[0] - p[1]) <= rng
    assert np.linalg.norm(p[2] - p[0]) > rng
    assert np.linalg.norm(p[2] - p[1]) > rng
    cmd = swarm_command(s.state, s.goal, s.params)
    assert cmd.n_neighbours.tolist() == [1, 1, 0]
    # Lifted limit: the outer loop asks for more than the usual 6 m/s and stays linear.
    outer = np.abs(cmd.outer_enu_mps).max()
    assert 6.0 < outer < 0.05 * s.params.saturation.outer_max_mps


def test_case5_detection_one_threat_about_50_m_ahead_seen_from_20_m():
    s = load_scenario("case5_detection")
    assert s.params.sensing.detection_range_m == 20.0
    assert s.params.sensing.comm_range_m is None
    (threat,) = s.obstacles.shapes
    start = s.state.pos_enu_m.mean(axis=0)
    rel = threat.centre_enu_m - start
    assert np.linalg.norm(rel) == pytest.approx(50.0, abs=5.0)
    to_goal = s.goal.position_enu_m - start
    assert rel @ to_goal / (np.linalg.norm(rel) * np.linalg.norm(to_goal)) > 0.9  # ahead
    assert np.all(np.linalg.norm(s.state.pos_enu_m - threat.centre_enu_m, axis=1) > 20.0)
    assert s.params.obstacle.peak_speed_mps >= s.params.saturation.outer_max_mps


# --- resolution ---------------------------------------------------------------------


def test_name_str_path_and_path_object_load_the_same_file(tmp_path):
    by_name = load_scenario("case2")
    by_str = load_scenario(str(scenario_path("case2")))
    copy = write(tmp_path, scenario_path("case2").read_text(encoding="utf-8"), "copy.toml")
    by_path = load_scenario(copy)
    assert by_str.source == by_name.source
    assert by_path.source == copy.resolve()
    for s in (by_str, by_path):
        assert s.params == by_name.params
        np.testing.assert_array_equal(s.state.pos_enu_m, by_name.state.pos_enu_m)


def test_unknown_shipped_name_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="case9"):
        scenario_path("case9")
    with pytest.raises(ScenarioError, match="case9"):
        load_scenario("case9")


def test_missing_file_is_a_scenario_error(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(ScenarioError, match=r"absent\.toml"):
        load_scenario(path)


# --- defaults and keys derived from the dataclasses -----------------------------------


def test_minimal_file_takes_every_default(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL, "tiny.toml"))
    assert s.name == "tiny"
    assert s.description == ""
    assert s.dt_s == 0.05
    assert s.params == SwarmParams()
    np.testing.assert_array_equal(s.goal.position_enu_m, np.zeros(3))
    assert len(s.obstacles) == 0
    assert s.state.ids.tolist() == [1, 2]


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, np.ndarray | list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in np.asarray(value).tolist()) + "]"
    return repr(value)


@pytest.mark.parametrize(
    ("table", "cls"),
    [
        ("potential", PotentialParams),
        ("obstacle", ObstacleParams),
        ("sensing", SensingParams),
        ("gains", GainParams),
        ("saturation", SaturationParams),
        ("safety", SafetyParams),
        ("goal", Goal),
    ],
)
def test_every_dataclass_field_is_a_key(tmp_path, table, cls):
    """Each field, set to a valid value other than its default, arrives in the dataclass."""
    values = {}
    for f in dataclasses.fields(cls):
        default = getattr(cls(), f.name)
        if isinstance(default, bool):
            values[f.name] = not default
        elif isinstance(default, str):
            options = typing.get_args(typing.get_type_hints(cls)[f.name])
            values[f.name] = next(m for m in options if m != default)
        elif isinstance(default, np.ndarray):
            values[f.name] = [1.0, 2.0, 3.0]
        elif default is None:
            values[f.name] = 2 if f.name == "k_nearest" else 5.0
        elif f.name == "lattice_range":
            values[f.name] = 1.2  # must stay above 1
        else:
            values[f.name] = 0.5 * default  # keeps b > a and epsilon_d in (-1, 1)
        assert not np.array_equal(values[f.name], default)
    body = "\n".join(f"{k} = {_toml_value(v)}" for k, v in values.items())
    s = load_scenario(write(tmp_path, f"{MINIMAL}\n[{table}]\n{body}\n"))
    loaded = s.goal if cls is Goal else getattr(s.params, table)
    for key, value in values.items():
        np.testing.assert_array_equal(getattr(loaded, key), value)


def test_each_shape_builds_its_class(tmp_path):
    text = (
        MINIMAL
        + """
[[obstacles]]
shape = "sphere"
centre_enu_m = [1.0, 2.0, 3.0]

[[obstacles]]
shape = "cylinder"
centre_en_m = [5.0, 6.0]
radius_m = 2.0
z_max_m = 30.0

[[obstacles]]
shape = "box"
min_enu_m = [0.0, 0.0, 0.0]
max_enu_m = [1.0, 2.0, 3.0]
"""
    )
    sphere, cyl, box = load_scenario(write(tmp_path, text)).obstacles.shapes
    assert isinstance(sphere, Sphere)
    assert sphere.radius_m == 0.0  # omitted: the dataclass default, a point threat
    assert isinstance(cyl, Cylinder)
    assert (cyl.centre_en_m, cyl.radius_m, cyl.z_min_m, cyl.z_max_m) == ((5.0, 6.0), 2.0, 0.0, 30.0)
    assert isinstance(box, Box)
    np.testing.assert_array_equal(box.max_enu_m, [1.0, 2.0, 3.0])


# --- strictness -------------------------------------------------------------------------


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_unknown_top_level_key(tmp_path):
    err = load_error(tmp_path, 'nmae = "x"\n' + MINIMAL, "top.toml")
    assert "'nmae'" in str(err)
    assert "top level" in str(err)
    assert "did you mean 'name'" in str(err)


@pytest.mark.parametrize(
    ("table", "key"),
    [("gains", "k_xmax"), ("run", "dt"), ("agents", "position_enu_m"), ("goal", "pos")],
)
def test_unknown_key_in_a_table(tmp_path, table, key):
    text = f"[{table}]\n{key} = 1.0\n"
    if table in ("run", "agents"):  # merge into the existing table: TOML forbids a second one
        text = MINIMAL.replace(f"[{table}]\n", f"[{table}]\n{key} = 1.0\n")
    else:
        text = MINIMAL + text
    err = load_error(tmp_path, text, "tbl.toml")
    assert f"'{key}'" in str(err)
    assert f"[{table}]" in str(err)
    assert err.where == f"[{table}]"


def test_unknown_key_inside_an_obstacle_names_its_index(tmp_path):
    text = (
        MINIMAL
        + """
[[obstacles]]
shape = "sphere"
centre_enu_m = [1.0, 2.0, 3.0]

[[obstacles]]
shape = "sphere"
centre_enu_m = [1.0, 2.0, 3.0]
raduis_m = 2.0
"""
    )
    err = load_error(tmp_path, text, "obs.toml")
    assert "'raduis_m'" in str(err)
    assert "obstacles[1]" in str(err)
    assert "did you mean 'radius_m'" in str(err)


def test_misspelled_shape(tmp_path):
    text = MINIMAL + '\n[[obstacles]]\nshape = "sphre"\ncentre_enu_m = [0.0, 0.0, 0.0]\n'
    err = load_error(tmp_path, text)
    assert "'sphre'" in str(err)
    assert "shape" in str(err)
    assert "obstacles[0]" in str(err)


def test_obstacle_missing_required_field(tmp_path):
    err = load_error(tmp_path, MINIMAL + '\n[[obstacles]]\nshape = "box"\nmin_enu_m = [0, 0, 0]\n')
    assert "'max_enu_m'" in str(err)
    assert "obstacles[0]" in str(err)


def test_bad_toml_syntax(tmp_path):
    err = load_error(tmp_path, MINIMAL + "\n[gains\nk_z = 1\n", "syntax.toml")
    assert "invalid TOML" in str(err)
    assert isinstance(err.__cause__, Exception)


def test_parameter_error_names_field_and_table(tmp_path):
    err = load_error(tmp_path, MINIMAL + "\n[potential]\na = 0.5\nb = 0.4\n", "pot.toml")
    assert "PotentialParams.b" in str(err)
    assert "[potential]" in str(err)
    assert isinstance(err.__cause__, ParameterError)


@pytest.mark.parametrize(
    "positions",
    ["[[0.0, 0.0], [1.0, 2.0]]", "[[0.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]]", "[]", "[1, 2, 3]"],
)
def test_positions_not_n_by_3(tmp_path, positions):
    text = MINIMAL.replace("[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]", positions)
    err = load_error(tmp_path, text)
    assert "positions_enu_m" in str(err)
    assert "N x 3" in str(err)


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[agents]\npositions_enu_m = [[0.0, 0.0, 0.0]]\n", "duration_s"),
        ("[run]\nduration_s = 10.0\n", "positions_enu_m"),
        ('[run]\nduration_s = "10"\n[agents]\npositions_enu_m = [[0, 0, 0]]\n', "duration_s"),
        ("[run]\nduration_s = 0.0\n[agents]\npositions_enu_m = [[0, 0, 0]]\n", "duration_s"),
        ("[run]\nduration_s = 1.0\ndt_s = 2.0\n[agents]\npositions_enu_m = [[0, 0, 0]]\n", "dt_s"),
        (MINIMAL + '\n[gains]\nvariable = "yes"\n', "variable"),
        (MINIMAL + "\n[sensing]\nk_nearest = 1.5\n", "k_nearest"),
        (MINIMAL + '\n[saturation]\nmode = "vector"\n', "mode"),
        (MINIMAL + '\n[goal]\nposition_enu_m = ["a", 0, 0]\n', "position_enu_m"),
        (MINIMAL + "\n[goal]\nvelocity_enu_mps = [1, 2]\n", "Goal.velocity_enu_mps"),
        (
            MINIMAL + '\n[[obstacles]]\nshape = "cylinder"\ncentre_en_m = 3\nradius_m = 1\n',
            "centre_en_m",
        ),
        ("gains = 3\n" + MINIMAL, "[gains]"),
        ("name = 7\n" + MINIMAL, "name"),
        (MINIMAL + "\n[[obstacles]]\n", "obstacles[0]"),
        (MINIMAL.replace("[agents]\n", "[agents]\nids = [1]\n"), "ids"),
        (MINIMAL.replace("[agents]\n", "[agents]\nids = [4, 4]\n"), "unique"),
    ],
)
def test_missing_and_mistyped_values(tmp_path, text, named):
    err = load_error(tmp_path, text)
    assert named in str(err)
