"""QGroundControl plans over REST: a mission from a .plan, and a flown mission back to one.

A plan is the interchange format operators already have (QGroundControl's plan
view). :func:`plan_mission` turns one into what the service flies: its mission
items become a path in the mission frame, its geoFence the fence (within the
service's limits), its take-off altitude and final RTL/LAND the mission's. The
speeds a plan asks for are QGroundControl's (its multirotor default, hoverSpeed, is
often 5 m/s); a path may ask at most half the outer loop's limit, so faster legs are
flown at that limit and the mission says so. ``GET /missions/{id}/plan`` writes
the route a mission flew (its own path, the planner's, or its goal) back to a .plan,
with the fence and the rally points it was given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fastapi import FastAPI

from gcs.fence import Fence
from gcs.history import MissionRow
from gcs.qgc_plan import PlanWaypoint, RallyPoint, read_plan, write_plan
from gcs.requests import RequestError
from swarm_core import SwarmParams
from swarm_core.path import PathShaping, PathSpec, Waypoint, max_path_speed_mps
from swarm_mavlink.geo import Home


@dataclass(frozen=True)
class PlanMission:
    """What a plan asks the service to fly."""

    path: PathSpec
    altitude_m: float
    on_arrival: str
    fence: Fence | None
    """The plan's zones within the service's limits (None: the plan has no geoFence)."""
    notes: tuple[str, ...]
    """Said at the mission's start (speeds capped)."""


def plan_mission(
    plan: dict[str, Any],
    *,
    home: Home,
    base_fence: Fence,
    params: SwarmParams,
    altitude_m: float,
    on_arrival: str,
) -> PlanMission:
    """The mission a QGroundControl plan describes, in the frame about ``home``.

    ``altitude_m`` and ``on_arrival`` are the body's, taken when the plan has no
    take-off item or no final RTL/LAND. PlanError names the item the service cannot fly.
    """
    found = read_plan(plan, base_fence=base_fence)
    limit = max_path_speed_mps(params.saturation)
    capped = []
    waypoints = []
    for k, (w, p) in enumerate(zip(found.waypoints, found.positions_enu_m(home), strict=True)):
        speed = w.speed_mps
        if speed is not None and speed > limit:
            capped.append(f"waypoint {k} {speed:g} m/s")
            speed = limit
        waypoints.append(Waypoint(p, speed_mps=speed, loiter_s=w.loiter_s))
    cruise = found.cruise_speed_mps
    if cruise > limit:
        capped.insert(0, f"the plan's hoverSpeed {cruise:g} m/s")
        cruise = limit
    notes: tuple[str, ...] = ()
    if capped:
        notes = (
            f"plan speeds flown at {limit:g} m/s, half the outer loop's limit: "
            + ", ".join(capped),
        )
    return PlanMission(
        path=PathSpec(tuple(waypoints), PathShaping(cruise_mps=cruise)),
        altitude_m=altitude_m if found.takeoff_alt_m is None else found.takeoff_alt_m,
        on_arrival=on_arrival if found.on_arrival == "hold" else found.on_arrival,
        fence=found.fence if found.fence.zones else None,
        notes=notes,
    )


def flown_plan(row: MissionRow, *, home: Home, fence: Fence) -> dict[str, Any]:
    """A mission's route as a QGroundControl plan (JSON-able): its waypoints about ``home``,
    the fence, and the rally points of the plan it came from. RequestError for a mission
    whose route was not recorded (from before routes were kept)."""
    flown = row.request.get("flown")
    if not isinstance(flown, dict):
        raise RequestError(f"mission {row.id} has no recorded route to export")
    waypoints = [
        PlanWaypoint.from_enu(
            w["position_enu_m"], home, speed_mps=w.get("speed_mps"), loiter_s=w.get("loiter_s", 0.0)
        )
        for w in flown["waypoints"]
    ]
    rally: tuple[RallyPoint, ...] = ()
    source = row.request.get("plan")
    if isinstance(source, dict):
        rally = read_plan(source, base_fence=fence).rally
    return write_plan(
        waypoints,
        home=home,
        fence=fence,
        rally=rally,
        cruise_speed_mps=float(flown["cruise_mps"]),
        on_arrival=str(flown["on_arrival"]),
        takeoff_alt_m=float(flown["altitude_m"]),
    )


def install_plans(app: FastAPI, service, auth: list, responses: dict) -> None:
    """GET /missions/{id}/plan: the route a mission flew, as a .plan file."""

    @app.get("/missions/{mission_id}/plan", dependencies=auth, responses=responses)
    def mission_plan(mission_id: str) -> dict[str, Any]:
        """The route the mission flew (its path, the planner's, or its goal) as a
        QGroundControl plan, with the fence and the rally points it was given: open it
        in QGroundControl's plan view, or start it again with ``plan``."""
        row = service.mission(mission_id)
        home = service.home
        if home is None:
            raise RequestError("the swarm has no home yet: nothing to place the plan on")
        return flown_plan(row, home=home, fence=service.fence)
