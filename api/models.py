"""The API's request and response bodies (pydantic lives here, at the edge, and nowhere else).

The swarm-parameter bodies are generated from swarm_core's own dataclasses,
field for field, so the API can never drift from the laws: unknown fields
are refused, NaN and infinities are refused, and the dataclasses' own
checks (b > a, ranges > 0, ...) run when the request is turned into a
mission, their messages naming the field.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator

from swarm_core import (
    GainParams,
    ObstacleParams,
    PotentialParams,
    SafetyParams,
    SaturationParams,
    SensingParams,
)
from swarm_core.path import MAX_WAYPOINTS, PathShaping

STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


def _model_of(cls: type, name: str) -> type[BaseModel]:
    """A pydantic model with the dataclass's fields, types and defaults."""
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {f.name: (hints[f.name], f.default) for f in dataclasses.fields(cls)}
    return create_model(name, __config__=STRICT, __doc__=cls.__doc__, **fields)


PotentialIn = _model_of(PotentialParams, "PotentialIn")
ObstacleParamsIn = _model_of(ObstacleParams, "ObstacleParamsIn")
SensingIn = _model_of(SensingParams, "SensingIn")
GainsIn = _model_of(GainParams, "GainsIn")
SaturationIn = _model_of(SaturationParams, "SaturationIn")
SafetyIn = _model_of(SafetyParams, "SafetyIn")
PathShapingIn = _model_of(PathShaping, "PathShapingIn")


class ParamsIn(BaseModel):
    """Swarm parameters by group, as in swarm_core.SwarmParams; an omitted group: defaults."""

    model_config = STRICT
    # The group models are made by create_model at import: mypy cannot see them as types.
    potential: PotentialIn | None = None  # type: ignore[valid-type]
    obstacle: ObstacleParamsIn | None = None  # type: ignore[valid-type]
    sensing: SensingIn | None = None  # type: ignore[valid-type]
    gains: GainsIn | None = None  # type: ignore[valid-type]
    saturation: SaturationIn | None = None  # type: ignore[valid-type]
    safety: SafetyIn | None = None  # type: ignore[valid-type]


class GoalLocal(BaseModel):
    """Goal B relative to the swarm's home: metres north and east, altitude above home."""

    model_config = STRICT
    north_m: float
    east_m: float
    alt_m: float = Field(gt=0)


class GoalGeo(BaseModel):
    """Goal B as WGS84 latitude and longitude, altitude above the swarm's home."""

    model_config = STRICT
    lat: float = Field(ge=-90, le=90)
    lon: float = Field(ge=-180, le=180)
    alt_m: float = Field(gt=0)


class WaypointLocal(BaseModel):
    """A path's waypoint relative to the swarm's home: metres north and east, altitude above
    home (default: the mission's ``altitude_m``); the speed of the leg that ends here (default
    the path's cruise speed) and how long to hold here."""

    model_config = STRICT
    north_m: float
    east_m: float
    alt_m: float | None = Field(default=None, gt=0)
    speed_mps: float | None = Field(default=None, gt=0)
    loiter_s: float = Field(default=0.0, ge=0, le=3600)


class WaypointGeo(BaseModel):
    """A path's waypoint as WGS84 latitude and longitude, altitude above the swarm's home."""

    model_config = STRICT
    lat: float = Field(ge=-90, le=90)
    lon: float = Field(ge=-180, le=180)
    alt_m: float | None = Field(default=None, gt=0)
    speed_mps: float | None = Field(default=None, gt=0)
    loiter_s: float = Field(default=0.0, ge=0, le=3600)


Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vector2 = Annotated[list[float], Field(min_length=2, max_length=2)]


class SphereIn(BaseModel):
    """A sphere; ``radius_m`` 0 is the paper's point threat. Mission frame ENU from home, m."""

    model_config = STRICT
    shape: Literal["sphere"]
    centre_enu_m: Vector3
    radius_m: float = Field(default=0.0, ge=0)


class CylinderIn(BaseModel):
    """A vertical cylinder (a mast, a tree). Mission frame ENU from home, m."""

    model_config = STRICT
    shape: Literal["cylinder"]
    centre_en_m: Vector2
    radius_m: float = Field(gt=0)
    z_min_m: float = 0.0
    z_max_m: float = 100.0


class BoxIn(BaseModel):
    """An axis-aligned box by two opposite corners. Mission frame ENU from home, m."""

    model_config = STRICT
    shape: Literal["box"]
    min_enu_m: Vector3
    max_enu_m: Vector3


ObstacleIn = Annotated[SphereIn | CylinderIn | BoxIn, Field(discriminator="shape")]


class MissionIn(BaseModel):
    """A mission: A to B (the swarm flies from where it is to ``goal``), or a path (its
    centre follows ``path``'s waypoints at a pace its outer loop can track, then
    ``on_arrival``), or a QGroundControl ``plan``. Give one of the three."""

    model_config = STRICT
    goal: GoalLocal | GoalGeo | None = None
    path: list[WaypointLocal | WaypointGeo] | None = Field(
        default=None, min_length=1, max_length=MAX_WAYPOINTS
    )
    path_shaping: PathShapingIn | None = None  # type: ignore[valid-type]
    plan: dict[str, Any] | None = Field(
        default=None,
        description="a QGroundControl .plan file's JSON: its mission items become the path, "
        "its geoFence the fence, its rally points are kept (GET /missions/{id}/plan gives "
        "them back); unknown items are named in a 422",
    )
    vehicles: list[Annotated[int, Field(ge=1, le=65535)]] | None = Field(
        default=None,
        min_length=1,
        description="vehicle ids (network * 256 + sysid; the sysid on a single MAVLink "
        "network); default: every ready vehicle not in use",
    )
    params: ParamsIn = Field(default_factory=ParamsIn)
    obstacles: list[ObstacleIn] = Field(default_factory=list, max_length=1000)
    on_arrival: Literal["hold", "land", "rtl"] = "hold"
    altitude_m: float = Field(default=10.0, gt=0, le=1000, description="take-off altitude, m")
    name: str = Field(default="", max_length=200)

    @model_validator(mode="after")
    def _goal_or_path(self) -> MissionIn:
        given = [k for k in ("goal", "path", "plan") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "give one of goal (A to B), path (waypoints) and plan (a QGroundControl plan), "
                f"not {' and '.join(given) if given else 'none'}"
            )
        if self.path_shaping is not None and self.path is None:
            raise ValueError("path_shaping is given without a path")
        return self


class Progress(BaseModel):
    t_s: float | None = None
    distance_to_goal_m: float | None = None
    formation_error_m: float | None = None
    min_separation_m: float | None = None
    formation_residual_mps: float | None = None
    """Largest aggregation term r_pot of this station's agents: 0 at the potential's minimum."""
    nn_p5: float | None = None
    """5th percentile of the nearest-neighbour distances, as a fraction of delta."""
    nn_p50: float | None = None
    """Median nearest-neighbour distance, as a fraction of delta."""
    nn_p95: float | None = None
    """95th percentile of the nearest-neighbour distances, as a fraction of delta."""
    deviation_energy_m2: float | None = None
    """Olfati-Saber's deviation energy of the formation from a lattice at delta, m^2."""
    vehicles: int | None = None
    path_leg: int | None = None
    """A path mission: the leg the swarm centre is on, 0-based (leg k ends at waypoint k)."""
    path_legs: int | None = None
    along_path_m: float | None = None
    """Distance along the path of the point nearest the centre, m."""
    path_length_m: float | None = None
    cross_track_m: float | None = None
    """Distance from the centre to the path, m."""
    path_lag_m: float | None = None
    """How far the centre is behind the path's reference, m (negative: ahead)."""


class MissionOut(BaseModel):
    id: str
    state: Literal[
        "pending",
        "preparing",
        "flying",
        "arrived",
        "aborting",
        "landing",
        "done",
        "aborted",
        "failed",
        "interrupted",
    ]
    reason: str
    arrived: bool
    vehicles: list[int]
    progress: Progress
    created_s: float
    started_s: float | None
    ended_s: float | None
    updated_s: float
    log: str
    """URL of the log (GET downloads the MCAP once the mission has ended)."""
    request: dict


class VehicleOut(BaseModel):
    id: int
    """network * 256 + sysid: unique across MAVLink networks (the sysid on network 0)."""
    sysid: int
    network: int
    link: str
    autopilot: Literal["ardupilot", "px4"] = "ardupilot"
    """Its autopilot, from its HEARTBEAT: how the ground station flies it (GUIDED, OFFBOARD)."""
    mode: str
    """Its flight mode as its autopilot names it ("GUIDED", "AUTO.LOITER")."""
    armed: bool
    ready: bool
    lost: bool
    position_enu_m: list[float] | None
    """Mission frame (ENU from the swarm's home), m."""
    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None
    heading_deg: float | None = None
    """Where the nose points, deg clockwise from north (GLOBAL_POSITION_INT); None: unknown."""
    velocity_enu_mps: list[float] | None
    battery_pct: int | None
    """Remaining charge, % of capacity (SYS_STATUS or BATTERY_STATUS); None: not reported."""
    battery_voltage_v: float | None = None
    """Pack voltage under load, V."""
    battery_current_a: float | None = None
    """Current drawn, A."""
    battery_consumed_mah: float | None = None
    """Charge used since the pack was reset, mAh (BATTERY_STATUS.current_consumed)."""
    battery_charge_state: str | None = None
    """MAVLink's charge state ("OK", "LOW", "CRITICAL"...): LOW or worse once a battery
    failsafe level is reached; None: not reported."""
    battery_age_s: float | None = None
    """Seconds since the last battery report; None: never."""
    link_quality: float
    """Fraction of the vehicle's packets received (from sequence numbers)."""
    last_heard_s: float
    """Seconds since the vehicle was last heard."""
    mission: str | None
    """The live mission holding the vehicle, if any."""


class Health(BaseModel):
    """The service's health: ``failing`` (with 503) when its flight loop is dead or stalled."""

    status: Literal["ok", "failing"]
    reason: str = ""
    """Why it is failing ("" when ok)."""
    loop_age_s: float | None = None
    """Seconds since the flight loop's last pass (None before it started)."""
    vehicles: int
    home: dict | None


class ErrorOut(BaseModel):
    """An error: what was wrong, in words."""

    detail: str
