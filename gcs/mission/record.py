"""The mission as the mesh carries it (``swarm/<id>/mission``), and back.

The central part publishes this record once a second and on every change of
state, so a standalone ``swarm agent`` that starts late still gets the goal,
the parameters and the obstacles, and follows the central part's state. It
is plain JSON, parameters and obstacles in the one codec every format uses
(:mod:`swarm_core.codec`); reading it refuses what is not a usable mission,
naming the field.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import orjson

from gcs.mission.result import MissionError
from swarm_core import Goal, ObstacleSet, SwarmParams
from swarm_core.codec import (
    goal_from_record,
    goal_to_record,
    obstacles_from_records,
    obstacles_to_records,
    params_from_record,
    params_to_record,
    path_from_record,
    path_to_record,
)
from swarm_core.path import PathSpec
from swarm_mavlink.geo import Home


def mission_record(
    *,
    mission_id: str,
    name: str,
    state: str,
    goal: Goal,
    params: SwarmParams,
    obstacles: ObstacleSet,
    home: Home,
    altitude_m: float,
    rate_hz: float,
    arrive_m: float,
    hold_s: float,
    on_arrival: str,
    path: PathSpec | None = None,
    path_begun: tuple[np.ndarray, float] | None = None,
) -> dict:
    """All a standalone agent needs, in plain JSON types.

    A path mission adds its waypoints and shaping, and once its reference has begun,
    where (``start_enu_m``) and how long ago (``elapsed_s``, mission time): a follower
    starts its own reference there, so every agent steers to the same point.
    """
    record = {
        "mission_id": mission_id,
        "name": name,
        "state": state,
        "goal": goal_to_record(goal),
        "params": params_to_record(params),
        "obstacles": obstacles_to_records(obstacles),
        "home": dataclasses.asdict(home),
        "altitude_m": altitude_m,
        "rate_hz": rate_hz,
        "arrive_m": arrive_m,
        "hold_s": hold_s,
        "on_arrival": on_arrival,
    }
    if path is not None:
        path_record = path_to_record(path)
        if path_begun is not None:
            start, elapsed_s = path_begun
            path_record.update(start_enu_m=start, elapsed_s=float(elapsed_s))
        record["path"] = path_record
    return orjson.loads(orjson.dumps(record, option=orjson.OPT_SERIALIZE_NUMPY))


def mission_settings(
    record: dict, *, adjust_params: Callable[[SwarmParams], SwarmParams] | None = None
) -> dict:
    """The mission's keyword arguments from a record; MissionError naming what is wrong.

    ``adjust_params`` may change the published parameters for this agent (its own
    k-nearest, say).
    """
    if not isinstance(record, dict):
        kind = type(record).__name__
        raise MissionError(f"a mission record must be a JSON object, got {kind}")
    try:
        goal = goal_from_record(record["goal"])
        params = params_from_record(record["params"])
        settings = {
            "goal": goal,
            "params": params,
            "obstacles": obstacles_from_records(record["obstacles"]),
            "mission_home": Home(**record["home"]),
        }
        settings.update(
            {k: float(record[k]) for k in ("altitude_m", "rate_hz", "arrive_m", "hold_s")}
        )
        settings["on_arrival"] = str(record["on_arrival"])
        settings["mission_id"] = str(record["mission_id"])
        settings["name"] = str(record.get("name", ""))
        if record.get("path") is not None:
            spec = {k: v for k, v in record["path"].items() if k in ("waypoints", "shaping")}
            settings["path"] = path_from_record(spec, "mission record path")
        if adjust_params is not None:
            settings["params"] = adjust_params(params)
    except KeyError as e:
        raise MissionError(f"mission record has no {e.args[0]!r}") from e
    except (TypeError, ValueError) as e:
        raise MissionError(f"mission record is not usable: {e}") from e
    return settings
