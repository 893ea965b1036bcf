"""Swarm parameters and obstacles as plain records, and back: one codec for every format.

A scenario file's tables, the log's ``/swarm/mission`` record, the mesh's mission
record, a REST mission body and the client that builds one all carry the same two
things: :class:`SwarmParams` as a record of groups (``{"potential": {"a": 0.03, ...},
"gains": {...}}``, the group names of :data:`~swarm_core.params.PARAM_GROUPS`, the
field names of the dataclasses) and an :class:`ObstacleSet` as a list of shape records
(``{"shape": "sphere", "centre_enu_m": [...], "radius_m": 0.0}``). Written once here,
they cannot drift apart: a field added to a dataclass reaches every format, and every
format refuses a misspelled key the same way.
The goal and a path mission's waypoints have their records here too, and
:func:`dataclass_to_record` / :func:`dataclass_from_record` serve any other flat
dataclass (the home position).

Records are plain: dicts, lists, floats, ints, bools, strings and ``None``, ready for
JSON or TOML (numpy arrays become lists of floats, which orjson writes byte for byte as it
writes the arrays). Reading is strict, because a silently ignored key (``k_xmax``) flies
the default instead of what the author meant: unknown keys, missing required fields,
non-numeric vectors and values the dataclasses reject all raise one :class:`RecordError`
that says where (``params.gains``, ``obstacles[2]``) and what. Omitted groups and fields
take the dataclass defaults, so older records (before a group existed) still read.

Pure: no I/O; callers read and write the files.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Collection, Iterable, Mapping
from typing import Any, TypeVar

import numpy as np

from swarm_core.errors import ParameterError
from swarm_core.obstacles import Box, Cylinder, ObstacleSet, Shape, Sphere
from swarm_core.params import PARAM_GROUPS, Goal, SwarmParams
from swarm_core.path import PathShaping, PathSpec, Waypoint

Record = dict[str, Any]
"""A plain record: field name -> plain value."""

T = TypeVar("T")

SHAPE_CLASSES: dict[str, type[Shape]] = {"sphere": Sphere, "cylinder": Cylinder, "box": Box}
"""Obstacle shapes by the name a record gives in its ``shape`` key."""
SHAPE_NAMES: dict[type[Shape], str] = {cls: name for name, cls in SHAPE_CLASSES.items()}
"""The record name of each shape class (the inverse of :data:`SHAPE_CLASSES`)."""


class RecordError(ParameterError):
    """A record that does not describe valid parameters or obstacles.

    ``where`` says which record (``params.gains``, ``obstacles[2]``, a scenario's
    ``[gains]``), ``reason`` what was wrong; ``str()`` is ``"where: reason"``. It is a
    :class:`~swarm_core.errors.ParameterError` (and so a ``ValueError``): callers that
    catch bad input to the laws catch this too. When a dataclass refused a value, its
    own error (naming the field) is the ``__cause__``.
    """

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(f"{where}: {reason}")
        self.where = where
        self.reason = reason


# --- writing ------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """A field value as JSON can carry it: arrays and tuples become lists of Python numbers."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def dataclass_to_record(obj: Any) -> Record:
    """A dataclass instance's fields, in declaration order, as plain values."""
    return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def params_to_record(params: SwarmParams) -> dict[str, Record]:
    """SwarmParams as a record of groups, in the order of :data:`PARAM_GROUPS`."""
    return {name: dataclass_to_record(getattr(params, name)) for name in PARAM_GROUPS}


def goal_to_record(goal: Goal) -> Record:
    """The goal: ``position_enu_m`` and ``velocity_enu_mps`` as lists, m and m/s."""
    return dataclass_to_record(goal)


def path_to_record(spec: PathSpec) -> Record:
    """A path: ``waypoints`` (position, speed, loiter each) and ``shaping``."""
    return {
        "waypoints": [dataclass_to_record(w) for w in spec.waypoints],
        "shaping": dataclass_to_record(spec.shaping),
    }


def shape_to_record(shape: Shape) -> Record:
    """One obstacle: its shape name first, then its fields."""
    return {"shape": SHAPE_NAMES[type(shape)], **dataclass_to_record(shape)}


def obstacles_to_records(obstacles: ObstacleSet) -> list[Record]:
    """Every obstacle of the set as a shape record, in the set's order."""
    return [shape_to_record(s) for s in obstacles.shapes]


# --- reading ------------------------------------------------------------------------------


def check_keys(table: Mapping[str, Any], allowed: Collection[str], where: str) -> None:
    """RecordError naming every key of ``table`` not in ``allowed``, with a spelling hint."""
    problems = []
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(key, list(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            problems.append(f"unknown key {key!r}{hint}")
    if problems:
        raise RecordError(where, "; ".join(problems) + f"; allowed keys: {', '.join(allowed)}")


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise RecordError(where, f"must be a table, got {type(value).__name__}")
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


def _is_vector(value: Any) -> bool:
    """A list (or tuple, or 1-D numeric array, as a caller may hold one) of numbers."""
    if isinstance(value, np.ndarray):
        return value.ndim == 1 and (
            np.issubdtype(value.dtype, np.integer) or np.issubdtype(value.dtype, np.floating)
        )
    return isinstance(value, list | tuple) and all(_is_number(x) for x in value)


def dataclass_from_record(
    cls: type[T], record: Any, where: str, *, extra: Collection[str] = ()
) -> T:
    """Construct dataclass ``cls`` from a record whose keys are its field names.

    Keys in ``extra`` are allowed but not passed on (an obstacle's ``shape``). Omitted
    fields take their defaults. An unknown key, a missing required field, a vector that
    is not a list of numbers and a value the dataclass rejects all become one
    RecordError at ``where``; the dataclass's own message names the field.
    """
    table = _mapping(record, where)
    fields = [f for f in dataclasses.fields(cls) if f.init]  # type: ignore[arg-type]
    check_keys(table, [*extra, *(f.name for f in fields)], where)
    for f in fields:
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required and f.name not in table:
            raise RecordError(where, f"missing required key {f.name!r}")
    for f in fields:
        # Vector fields (annotated ndarray or tuple) are checked here, because numpy's
        # own complaint about a bad element would not say which key it came from.
        vector = any(hint in str(f.type) for hint in ("ndarray", "tuple"))
        value = table.get(f.name)
        if vector and f.name in table and not _is_vector(value):
            raise RecordError(where, f"{f.name!r} must be a list of numbers, got {value!r}")
    kwargs = {f.name: table[f.name] for f in fields if f.name in table}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:  # ParameterError is a ValueError
        raise RecordError(where, str(e)) from e


def params_from_record(record: Any, where: str = "params") -> SwarmParams:
    """SwarmParams from a record of groups; an omitted group takes its defaults."""
    groups = _mapping(record, where)
    check_keys(groups, list(PARAM_GROUPS), where)
    return SwarmParams(
        **{
            name: dataclass_from_record(cls, groups[name], f"{where}.{name}")
            for name, cls in PARAM_GROUPS.items()
            if name in groups
        }
    )


def goal_from_record(record: Any, where: str = "goal") -> Goal:
    """The goal from its record; an omitted velocity is zero (a fixed goal)."""
    return dataclass_from_record(Goal, record, where)


def path_from_record(record: Any, where: str = "path") -> PathSpec:
    """A PathSpec from its record; omitted shaping takes the defaults."""
    table = _mapping(record, where)
    check_keys(table, ("waypoints", "shaping"), where)
    points = table.get("waypoints")
    if not isinstance(points, list | tuple) or not points:
        raise RecordError(f"{where}.waypoints", "must be a non-empty list of waypoint records")
    waypoints = tuple(
        dataclass_from_record(Waypoint, w, f"{where}.waypoints[{i}]") for i, w in enumerate(points)
    )
    shaping = dataclass_from_record(PathShaping, table.get("shaping", {}), f"{where}.shaping")
    try:
        return PathSpec(waypoints, shaping)
    except ParameterError as e:
        raise RecordError(where, str(e)) from e


def shape_from_record(record: Any, where: str) -> Shape:
    """One obstacle from its shape record (``shape`` names the class)."""
    table = _mapping(record, where)
    kind = table.get("shape")
    if not isinstance(kind, str) or kind not in SHAPE_CLASSES:
        got = "missing" if kind is None else f"got {kind!r}"
        raise RecordError(
            where, f"'shape' must be one of {', '.join(map(repr, SHAPE_CLASSES))}; {got}"
        )
    return dataclass_from_record(SHAPE_CLASSES[kind], table, where, extra=("shape",))


def obstacles_from_records(records: Any, where: str = "obstacles") -> ObstacleSet:
    """An ObstacleSet from a list of shape records, in their order; ``obstacles[i]`` in errors."""
    if isinstance(records, str | bytes | Mapping) or not isinstance(records, Iterable):
        raise RecordError(where, f"must be a list of shape records, got {type(records).__name__}")
    return ObstacleSet(tuple(shape_from_record(r, f"{where}[{i}]") for i, r in enumerate(records)))
