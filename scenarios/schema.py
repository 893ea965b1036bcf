"""Scenario files: one TOML file per scenario, read by a strict loader.

Layout (all positions ENU: x east, y north, z up, metres)::

    name = "case2"                 # optional, defaults to the file's stem
    description = "..."            # optional
    [run]        duration_s (required), dt_s (control period, default 0.02)
    [potential]  -> swarm_core.PotentialParams
    [obstacle]   -> swarm_core.ObstacleParams
    [sensing]    -> swarm_core.SensingParams
    [gains]      -> swarm_core.GainParams
    [saturation] -> swarm_core.SaturationParams
    [goal]       -> swarm_core.Goal (position_enu_m, velocity_enu_mps)
    [[path]]     a path mission instead of [goal]: waypoints (position_enu_m, and optional
                 speed_mps, loiter_s) -> swarm_core.path.Waypoint; the goal is the last one
    [path_shaping] -> swarm_core.path.PathShaping (speeds and accelerations along the path)
    [home]       -> swarm_mavlink.geo.Home (lat_deg, lon_deg, alt_m; default ArduPilot's SITL field)
    [[obstacles]] shape = "sphere" | "cylinder" | "box", plus that shape's fields
    [agents]     positions_enu_m = [[x, y, z], ...] (required), ids (default 1..N)

Why strict: a misspelled key (``k_xmax``) that is silently ignored flies the
default instead of the value the author meant, which is the worst kind of
configuration bug for a flight scenario. So every key is checked against the
fields of the dataclass it feeds (taken from ``dataclasses.fields``, never
copied by hand, so the file format follows the parameter classes), and every
problem becomes one :class:`ScenarioError` naming the file, the place and the
key. Omitted keys and tables take the dataclass defaults; TOML has no null, so
an omitted optional range means unlimited (``None``). Value checks are left to
the swarm_core dataclasses, which already name the offending field. The tables
that feed swarm_core (parameter groups, goal, obstacles) are read by
:mod:`swarm_core.codec`, the same strict reader as the log's mission record and the
REST API's bodies, so a scenario file and a mission request refuse the same mistakes.

The loader is a pure function of the file: it builds nothing until the whole
file has been read, and a bad file raises without side effects.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenarios.errors import ScenarioError
from swarm_core import PARAM_GROUPS, Goal, ObstacleSet, SwarmParams, SwarmState
from swarm_core.codec import (
    RecordError,
    check_keys,
    dataclass_from_record,
    goal_from_record,
    obstacles_from_records,
)
from swarm_core.path import PathShaping, PathSpec, Waypoint
from swarm_mavlink.geo import Home

SCENARIO_DIR = Path(__file__).resolve().parent
"""Where the shipped scenario files of the paper live (installed as package data)."""
MISSION_DIR = SCENARIO_DIR / "missions"
"""Shipped scenarios beyond the paper: path missions and the planner's cases. Kept apart so
the paper's cases stay exactly the set every reproduction test walks."""

DEFAULT_DT_S = 0.05
"""Control period of the runners when ``[run]`` omits ``dt_s``, s (20 Hz, a ground station's)."""

_RUN_KEYS = ("duration_s", "dt_s")
_AGENT_KEYS = ("positions_enu_m", "ids")
_TOP_KEYS = (
    "name",
    "description",
    "run",
    *PARAM_GROUPS,
    "goal",
    "path",
    "path_shaping",
    "home",
    "obstacles",
    "agents",
)
_TOP = "top level"


@dataclass(frozen=True, slots=True, eq=False)
class Scenario:
    """A loaded scenario: everything a runner needs, already validated.

    Compared by identity (``eq=False``): its goal and state hold numpy arrays,
    for which a field-by-field ``==`` has no single truth value.
    """

    name: str
    """Short name, e.g. ``case2``."""
    description: str
    """What the scenario shows, with its reference in the paper."""
    source: Path
    """The file it was loaded from (absolute)."""
    duration_s: float
    """Simulated time, s (> 0)."""
    dt_s: float
    """Control period of the runners, s (0 < dt_s <= duration_s)."""
    params: SwarmParams
    """Parameters of the swarm laws."""
    goal: Goal
    """Goal of the swarm centre and path velocity."""
    home: Home
    """Where the mission frame's origin is on Earth (for maps and geodetic output)."""
    obstacles: ObstacleSet
    """Obstacles, in file order."""
    state: SwarmState
    """Initial state: the file's positions, zero velocities, every agent valid."""
    path: PathSpec | None = None
    """A path mission's waypoints (the goal is then the last one); None: fly A to B."""


class _ParseError(Exception):
    """A problem found while parsing; :func:`load_scenario` adds the path, in one place.

    The tables that feed swarm_core's dataclasses are read by :mod:`swarm_core.codec`,
    whose :class:`~swarm_core.codec.RecordError` carries the same ``where`` and ``reason``.
    """

    def __init__(self, where: str, reason: str) -> None:
        super().__init__(reason)
        self.where = where
        self.reason = reason


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios of the paper (Cases I-V), sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def list_missions() -> list[str]:
    """Names of the shipped missions beyond the paper (paths, planner cases), sorted."""
    return sorted(p.stem for p in MISSION_DIR.glob("*.toml"))


def scenario_path(name: str) -> Path:
    """The file of the shipped scenario or mission ``name``; ScenarioError if there is none."""
    if name in list_scenarios():
        return SCENARIO_DIR / f"{name}.toml"
    if name in list_missions():
        return MISSION_DIR / f"{name}.toml"
    shipped = list_scenarios() + list_missions()
    raise ScenarioError(f"unknown scenario {name!r}; shipped: {', '.join(shipped)}")


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a shipped scenario by name (``"case2"``) or any scenario file by path.

    A string containing a path separator or ending in ``.toml`` is a path;
    other strings are names of shipped files. Every failure is a ScenarioError.
    """
    path = _resolve(name_or_path)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except OSError as e:
        raise ScenarioError(f"cannot read file: {e.strerror or e}", path=path) from e
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"invalid TOML: {e}", path=path) from e
    try:
        return _parse(doc, path)
    except (_ParseError, RecordError) as e:
        raise ScenarioError(e.reason, path=path, where=e.where) from e.__cause__


def _resolve(name_or_path: str | os.PathLike[str]) -> Path:
    if not isinstance(name_or_path, str):
        return Path(name_or_path).resolve()
    seps = {sep for sep in ("/", os.sep, os.altsep) if sep}
    if name_or_path.endswith(".toml") or any(s in name_or_path for s in seps):
        return Path(name_or_path).resolve()
    return scenario_path(name_or_path)


def _parse(doc: dict[str, Any], path: Path) -> Scenario:
    check_keys(doc, _TOP_KEYS, _TOP)
    name = _text(doc.get("name", path.stem), _TOP, "name")
    description = _text(doc.get("description", ""), _TOP, "description")
    duration_s, dt_s = _run(doc.get("run", {}))
    params = SwarmParams(
        **{
            key: dataclass_from_record(cls, doc.get(key, {}), f"[{key}]")
            for key, cls in PARAM_GROUPS.items()
        }
    )
    waypoints = _path(doc)
    goal = (
        goal_from_record(doc.get("goal", {}), "[goal]")
        if waypoints is None
        else Goal(waypoints.waypoints[-1].position_enu_m)
    )
    home = dataclass_from_record(Home, doc.get("home", {}), "[home]")
    entries = doc.get("obstacles", [])
    if not isinstance(entries, list):
        raise _ParseError(_TOP, "'obstacles' must be an array of tables ([[obstacles]])")
    obstacles = obstacles_from_records(entries)
    return Scenario(
        name=name,
        description=description,
        source=path,
        duration_s=duration_s,
        dt_s=dt_s,
        params=params,
        goal=goal,
        home=home,
        obstacles=obstacles,
        state=_agents(doc.get("agents", {})),
        path=waypoints,
    )


def _path(doc: dict[str, Any]) -> PathSpec | None:
    """The ``[[path]]`` waypoints and ``[path_shaping]``, or None for an A-to-B scenario."""
    if "path" not in doc:
        if "path_shaping" in doc:
            raise _ParseError("[path_shaping]", "given without a [[path]] to shape")
        return None
    if "goal" in doc:
        raise _ParseError(_TOP, "give [goal] or [[path]], not both: a path ends at its goal")
    entries = doc["path"]
    if not isinstance(entries, list):
        raise _ParseError(_TOP, "'path' must be an array of tables ([[path]])")
    if not entries:
        raise _ParseError(_TOP, "'path' has no waypoints")
    waypoints = tuple(
        dataclass_from_record(Waypoint, e, f"[[path]] number {k + 1}")
        for k, e in enumerate(entries)
    )
    shaping = dataclass_from_record(PathShaping, doc.get("path_shaping", {}), "[path_shaping]")
    try:
        return PathSpec(waypoints, shaping)
    except ValueError as e:  # ParameterError: too many waypoints
        raise _ParseError("[[path]]", str(e)) from e


def _table(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _ParseError(where, f"must be a table, got {type(value).__name__}")
    return value


def _text(value: Any, where: str, key: str) -> str:
    if not isinstance(value, str):
        raise _ParseError(where, f"{key!r} must be a string, got {type(value).__name__}")
    return value


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(value: Any, where: str, key: str) -> float:
    if not _is_number(value) or not math.isfinite(value):
        raise _ParseError(where, f"{key!r} must be a finite number, got {value!r}")
    return float(value)


def _run(table: Any) -> tuple[float, float]:
    where = "[run]"
    table = _table(table, where)
    check_keys(table, _RUN_KEYS, where)
    if "duration_s" not in table:
        raise _ParseError(where, "missing required key 'duration_s'")
    duration_s = _number(table["duration_s"], where, "duration_s")
    dt_s = _number(table.get("dt_s", DEFAULT_DT_S), where, "dt_s")
    if duration_s <= 0.0:
        raise _ParseError(where, f"'duration_s' must be > 0, got {duration_s}")
    if not 0.0 < dt_s <= duration_s:
        raise _ParseError(where, f"'dt_s' must lie in (0, duration_s = {duration_s}], got {dt_s}")
    return duration_s, dt_s


def _agents(table: Any) -> SwarmState:
    where = "[agents]"
    table = _table(table, where)
    check_keys(table, _AGENT_KEYS, where)
    if "positions_enu_m" not in table:
        raise _ParseError(where, "missing required key 'positions_enu_m'")
    rows = table["positions_enu_m"]
    if (
        not isinstance(rows, list)
        or not rows
        or not all(isinstance(r, list) and len(r) == 3 for r in rows)
    ):
        raise _ParseError(where, "'positions_enu_m' must be a non-empty N x 3 list of [x, y, z]")
    positions = [[_number(x, where, "positions_enu_m") for x in r] for r in rows]
    ids = table.get("ids")
    if ids is not None and (
        not isinstance(ids, list)
        or len(ids) != len(rows)
        or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids)
    ):
        raise _ParseError(where, f"'ids' must be a list of {len(rows)} integers, one per position")
    try:
        return SwarmState.from_positions(positions, ids=ids)
    except ValueError as e:  # ParameterError, e.g. repeated ids
        raise _ParseError(where, str(e)) from e
