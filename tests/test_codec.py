"""The one codec of parameters and obstacles: round trips through JSON, the old bytes, errors.

Every format (scenario files, the log's /swarm/mission record, REST bodies) goes through
swarm_core.codec, so these properties hold for all of them at once.
"""

import dataclasses
import math
import typing

import numpy as np
import orjson
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from api.models import MissionIn, ParamsIn
from swarm_core import (
    PARAM_GROUPS,
    Box,
    Cylinder,
    Goal,
    ObstacleSet,
    ParameterError,
    Sphere,
    SwarmCoreError,
    SwarmParams,
)
from swarm_core.codec import (
    SHAPE_CLASSES,
    RecordError,
    goal_from_record,
    goal_to_record,
    obstacles_from_records,
    obstacles_to_records,
    params_from_record,
    params_to_record,
    shape_from_record,
)

# --- strategies -----------------------------------------------------------------------------


def _field_values(cls: type) -> st.SearchStrategy[dict]:
    """Values for every field of a parameter group: the default, or one near it."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        hint, default = hints[f.name], f.default
        if hint is bool:
            s = st.booleans()
        elif typing.get_origin(hint) is typing.Literal:
            s = st.sampled_from(typing.get_args(hint))
        elif f.name == "k_nearest":
            s = st.none() | st.integers(1, 50)
        elif default is None:
            s = st.none() | st.floats(0.1, 500.0)
        else:
            scale = abs(default) if default else 1.0
            s = st.just(default) | st.floats(0.5 * scale, 2.0 * scale).map(
                lambda x, d=default: math.copysign(x, d) if d else x
            )
            if default is not None and f.name in ("total_max_mps", "floor_m"):
                s = s | st.none()
        out[f.name] = s
    return st.fixed_dictionaries(out)


@st.composite
def swarm_params(draw) -> SwarmParams:
    groups = {}
    for name, cls in PARAM_GROUPS.items():
        values = draw(_field_values(cls))
        try:
            groups[name] = cls(**values)
        except ParameterError:
            assume(False)  # e.g. epsilon_d drawn >= 1: not a valid set, not the codec's job
    return SwarmParams(**groups)


coord = st.floats(-1000.0, 1000.0)
size = st.floats(0.01, 100.0)
spheres = st.builds(
    lambda c, r: Sphere(np.array(c), r), st.tuples(coord, coord, coord), st.floats(0.0, 100.0)
)
cylinders = st.builds(
    lambda en, r, lo, h: Cylinder(en, r, lo, lo + h), st.tuples(coord, coord), size, coord, size
)
boxes = st.builds(
    lambda lo, ext: Box(np.array(lo), np.array(lo) + np.array(ext)),
    st.tuples(coord, coord, coord),
    st.tuples(size, size, size),
)
obstacle_sets = st.lists(spheres | cylinders | boxes, max_size=6).map(
    lambda s: ObstacleSet(tuple(s))
)


def _through_json(record):
    """What a reader gets back: the record written as JSON and parsed again."""
    return orjson.loads(orjson.dumps(record))


# --- round trips ----------------------------------------------------------------------------


@given(swarm_params())
def test_params_survive_json(params):
    record = params_to_record(params)
    assert list(record) == [f.name for f in dataclasses.fields(SwarmParams)]
    for name, group in record.items():
        assert list(group) == [f.name for f in dataclasses.fields(PARAM_GROUPS[name])]
    assert params_from_record(_through_json(record)) == params


@given(obstacle_sets)
def test_obstacles_survive_json(obstacles):
    records = obstacles_to_records(obstacles)
    back = obstacles_from_records(_through_json(records))
    assert [type(s) for s in back.shapes] == [type(s) for s in obstacles.shapes]
    for a, b in zip(back.shapes, obstacles.shapes, strict=True):
        for f in dataclasses.fields(a):
            np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))
    assert obstacles_to_records(back) == records


@given(obstacle_sets)
def test_obstacle_records_are_the_bytes_the_log_always_had(obstacles):
    """The log wrote each shape's dataclass fields as they were (numpy arrays included)
    behind its name: the plain records must serialise to the very same bytes."""
    old = [
        {
            "shape": {Sphere: "sphere", Cylinder: "cylinder", Box: "box"}[type(s)],
            **{f.name: getattr(s, f.name) for f in dataclasses.fields(s)},
        }
        for s in obstacles.shapes
    ]
    numpy = orjson.OPT_SERIALIZE_NUMPY
    assert orjson.dumps(obstacles_to_records(obstacles)) == orjson.dumps(old, option=numpy)


@given(swarm_params())
def test_params_record_is_what_asdict_gives(params):
    """The REST client's body was built with dataclasses.asdict per group: the same record."""
    old = {f.name: dataclasses.asdict(getattr(params, f.name)) for f in dataclasses.fields(params)}
    assert params_to_record(params) == old


@given(st.sets(st.sampled_from(list(PARAM_GROUPS))))
def test_omitted_groups_take_their_defaults(kept):
    """A record from before a group existed (an old log) still reads."""
    full = params_to_record(SwarmParams())
    assert params_from_record({k: v for k, v in full.items() if k in kept}) == SwarmParams()


def test_omitted_fields_take_their_defaults():
    params = params_from_record({"potential": {"a": 0.05}, "sensing": {}})
    assert params.potential.a == 0.05
    assert params.potential.b == SwarmParams().potential.b
    assert params.sensing == SwarmParams().sensing


@given(swarm_params(), obstacle_sets)
def test_a_rest_body_carries_every_group_and_shape_through_the_codec(params, obstacles):
    """The REST models cover every group and field of PARAM_GROUPS, and a body built from
    the codec's records reads back to the same parameters and obstacles (as api.app does)."""
    assert list(ParamsIn.model_fields) == list(PARAM_GROUPS)
    body = MissionIn(
        goal={"north_m": 0.0, "east_m": 0.0, "alt_m": 10.0},
        params=params_to_record(params),
        obstacles=obstacles_to_records(obstacles),
    )
    body = MissionIn.model_validate_json(body.model_dump_json())
    groups = {name: group.model_dump() for name, group in body.params if group is not None}
    assert params_from_record(groups) == params
    back = obstacles_from_records([o.model_dump() for o in body.obstacles])
    assert obstacles_to_records(back) == obstacles_to_records(obstacles)


@given(st.tuples(coord, coord, coord), st.tuples(coord, coord, coord))
def test_a_goal_survives_json(position, velocity):
    goal = Goal(np.array(position), np.array(velocity))
    back = goal_from_record(_through_json(goal_to_record(goal)))
    np.testing.assert_array_equal(back.position_enu_m, goal.position_enu_m)
    np.testing.assert_array_equal(back.velocity_enu_mps, goal.velocity_enu_mps)
    record = goal_to_record(goal)
    assert record == {"position_enu_m": list(position), "velocity_enu_mps": list(velocity)}


# --- errors ---------------------------------------------------------------------------------


def test_record_error_is_a_swarm_core_parameter_error():
    assert issubclass(RecordError, ParameterError)
    assert issubclass(RecordError, SwarmCoreError)
    assert issubclass(RecordError, ValueError)


@given(st.sampled_from(list(PARAM_GROUPS)), st.text("abcdefghijklmnopqrstuvwxyz_", min_size=1))
def test_an_unknown_field_is_refused_naming_group_and_key(group, key):
    cls = PARAM_GROUPS[group]
    assume(key not in {f.name for f in dataclasses.fields(cls)})
    with pytest.raises(RecordError) as info:
        params_from_record({group: {key: 1.0}})
    assert info.value.where == f"params.{group}"
    assert repr(key) in info.value.reason
    assert str(info.value).startswith(f"params.{group}: unknown key")


def test_a_misspelled_field_gets_a_hint():
    with pytest.raises(RecordError, match=r"params\.gains: unknown key 'k_xmax' \(did you mean"):
        params_from_record({"gains": {"k_xmax": 1.0}})


def test_an_unknown_group_is_refused():
    with pytest.raises(RecordError) as info:
        params_from_record({"potental": {}})
    assert info.value.where == "params"
    assert "did you mean 'potential'" in info.value.reason


@pytest.mark.parametrize(
    ("record", "field"),
    [
        ({"potential": {"a": 0.5, "b": 0.4}}, "PotentialParams.b"),
        ({"sensing": {"comm_range_m": -1.0}}, "SensingParams.comm_range_m"),
        ({"saturation": {"mode": "vector"}}, "SaturationParams.mode"),
        ({"gains": {"variable": "yes"}}, "GainParams.variable"),
    ],
)
def test_a_rejected_value_names_group_and_field_and_keeps_the_cause(record, field):
    with pytest.raises(RecordError) as info:
        params_from_record(record)
    group = next(iter(record))
    assert str(info.value).startswith(f"params.{group}: {field}")
    assert isinstance(info.value.__cause__, ParameterError)


@pytest.mark.parametrize("record", [[], "potential", 3, None])
def test_params_must_be_a_table(record):
    with pytest.raises(RecordError, match="params: must be a table"):
        params_from_record(record)


@given(st.lists(spheres, min_size=1, max_size=4), st.data())
def test_a_bad_shape_is_named_by_its_index(shapes, data):
    records = obstacles_to_records(ObstacleSet(tuple(shapes)))
    k = data.draw(st.integers(0, len(records) - 1))
    name = data.draw(st.text(min_size=1).filter(lambda s: s not in SHAPE_CLASSES))
    records[k]["shape"] = name
    with pytest.raises(RecordError) as info:
        obstacles_from_records(records)
    assert info.value.where == f"obstacles[{k}]"
    assert repr(name) in info.value.reason


@pytest.mark.parametrize(
    ("record", "said"),
    [
        ({"centre_enu_m": [0, 0, 0]}, "one of 'sphere', 'cylinder', 'box'; missing"),
        ({"shape": "box", "min_enu_m": [0, 0, 0]}, "missing required key 'max_enu_m'"),
        ({"shape": "sphere", "centre_enu_m": ["a", 0, 0]}, "'centre_enu_m' must be a list of"),
        ({"shape": "cylinder", "centre_en_m": 3, "radius_m": 1}, "'centre_en_m' must be a list"),
        ({"shape": "sphere", "centre_enu_m": [0, 0, 0], "raduis_m": 1}, "did you mean 'radius_m'"),
        ({"shape": "sphere", "centre_enu_m": [0, 0, 0], "radius_m": -1}, "Sphere.radius_m"),
        ({"shape": "box", "min_enu_m": [0, 0, 0], "max_enu_m": [-1, 5, 5]}, "Box.max_enu_m"),
        ("sphere", "must be a table, got str"),
    ],
)
def test_a_bad_obstacle_says_what_is_wrong(record, said):
    ok = {"shape": "sphere", "centre_enu_m": [0.0, 0.0, 0.0]}
    with pytest.raises(RecordError) as info:
        obstacles_from_records([ok, record])
    assert info.value.where == "obstacles[1]"
    assert said in info.value.reason


def test_records_a_caller_holds_with_numpy_values_read_too():
    goal = goal_from_record({"position_enu_m": np.array([1.0, 2.0, 3.0])})
    np.testing.assert_array_equal(goal.position_enu_m, [1.0, 2.0, 3.0])
    sphere = shape_from_record(
        {"shape": "sphere", "centre_enu_m": [np.float64(1.0), 2, 3], "radius_m": np.float64(2)},
        "here",
    )
    assert sphere.radius_m == 2.0
    with pytest.raises(RecordError, match="must be a list of numbers"):
        goal_from_record({"position_enu_m": np.zeros((1, 3))})
    with pytest.raises(RecordError, match="must be a list of numbers"):
        goal_from_record({"position_enu_m": [True, 0.0, 0.0]})


@pytest.mark.parametrize(
    ("record", "said"),
    [
        ({"position_enu_m": [1, 2]}, "Goal.position_enu_m must have 3 components"),
        ({"position_enu_m": [1, 2, "x"]}, "'position_enu_m' must be a list of numbers"),
        ({"positon_enu_m": [1, 2, 3]}, "did you mean 'position_enu_m'"),
    ],
)
def test_a_bad_goal_says_what_is_wrong(record, said):
    with pytest.raises(RecordError) as info:
        goal_from_record(record)
    assert info.value.where == "goal"
    assert said in info.value.reason


@pytest.mark.parametrize("records", [{"shape": "sphere"}, "sphere", 3])
def test_obstacles_must_be_a_list(records):
    with pytest.raises(RecordError, match="obstacles: must be a list"):
        obstacles_from_records(records)


def test_a_path_survives_json():
    from swarm_core.codec import path_from_record, path_to_record
    from swarm_core.path import PathShaping, PathSpec, Waypoint

    spec = PathSpec(
        (Waypoint([1.0, 2.0, 3.0], speed_mps=2.0), Waypoint([5.0, 2.0, 3.0], loiter_s=3.0)),
        PathShaping(cruise_mps=2.5, corner_m=1.0),
    )
    record = orjson.loads(orjson.dumps(path_to_record(spec)))
    again = path_from_record(record)
    assert path_to_record(again) == record
    assert again.waypoints[1].loiter_s == 3.0
    assert again.shaping.corner_m == 1.0


@pytest.mark.parametrize(
    ("record", "where"),
    [
        ({"waypoints": [{"position_enu_m": [1, 2]}]}, r"path\.waypoints\[0\]: .*3 components"),
        ({"waypoints": [{"pos": [1, 2, 3]}]}, r"path\.waypoints\[0\]: unknown key 'pos'"),
        ({"waypoints": []}, r"path\.waypoints: must be a non-empty list"),
        ({"waypoints": [{"position_enu_m": [1, 2, 3]}], "speed": 2}, "unknown key 'speed'"),
        (
            {"waypoints": [{"position_enu_m": [1, 2, 3]}], "shaping": {"cruise_mps": -1}},
            r"path\.shaping: .*cruise_mps must be > 0",
        ),
    ],
)
def test_a_bad_path_record_names_where(record, where):
    from swarm_core.codec import path_from_record

    with pytest.raises(RecordError, match=where):
        path_from_record(record)
