"""QGroundControl .plan files: read one into a path, a fence and rally points; write one back.

The format is QGroundControl's documented JSON (dev guide, "Plan File Format";
``docs/en/qgc-dev-guide/file_formats/plan.md`` in mavlink/qgroundcontrol):
``fileType`` "Plan", ``version`` 1, a ``mission`` (version 2: ``items``,
``plannedHomePosition`` [lat, lon, AMSL alt], ``cruiseSpeed``, ``hoverSpeed``
...), a ``geoFence`` (version 2: ``polygons`` [{polygon: [[lat, lon]...],
inclusion, version 1}], ``circles`` [{circle: {center, radius}, inclusion,
version}]) and ``rallyPoints`` (version 2: [lat, lon, alt] relative to home;
version 3: {coordinate, frame}). A SimpleItem carries one MAVLink mission item:
``command``, ``frame``, ``params`` (param1..4, lat, lon, alt; QGroundControl
writes NaN as null, MissionItem.cc), ``autoContinue``.

What we fly, and how it is read:

- MAV_CMD_NAV_WAYPOINT (16): a waypoint; param1, the hold time, is its loiter.
- MAV_CMD_NAV_LOITER_TIME (19): a waypoint with param1 seconds of loiter.
- MAV_CMD_NAV_TAKEOFF (22), before any waypoint: its altitude is the mission's
  take-off altitude (the swarm takes off by itself, straight up).
- MAV_CMD_DO_CHANGE_SPEED (178): param2 m/s for the following legs (-1 no
  change, -2 back to the default, which is the plan's ``hoverSpeed``: QGC's
  default speed for multirotors; ``cruiseSpeed`` is for fixed wings).
- MAV_CMD_NAV_LAND (21) / MAV_CMD_NAV_RETURN_TO_LAUNCH (20), last: on_arrival
  "land" / "rtl" (without them, "hold"). A LAND with a position first flies there.
- Frames: MAV_FRAME_GLOBAL_RELATIVE_ALT (3) and its _INT (6): altitude above
  home; MAV_FRAME_GLOBAL (0) and _INT (5): AMSL, made relative with
  ``plannedHomePosition``'s altitude (so the plan's home must be the swarm's).
  Positions stay in degrees in both (QGroundControl stores degrees).

Anything else is refused with a PlanError naming the item, its command and its
name from pymavlink's enums: nothing is silently skipped. QGroundControl's UI
keys (Altitude, AltitudeMode, AMSLAltAboveTerrain) are not read: the frame and
params are what the vehicle would get.

The geoFence holds zones only, as ArduPilot's fence mission does; FENCE_RADIUS,
FENCE_ALT_MAX and the other limits are parameters, taken from ``base_fence``. A
home-centred circle (circle version 2, ``homeCentered``) is FENCE_RADIUS.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.errors import GcsError
from gcs.fence import (
    CIRCLE,
    CircleZone,
    CircleZoneEnu,
    Fence,
    FenceError,
    PolygonZone,
    PolygonZoneEnu,
    Zone,
)
from swarm_mavlink.geo import Home, enu_to_geodetic, geodetic_to_enu

WAYPOINT = mav.MAV_CMD_NAV_WAYPOINT
LOITER_TIME = mav.MAV_CMD_NAV_LOITER_TIME
TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF
CHANGE_SPEED = mav.MAV_CMD_DO_CHANGE_SPEED
LAND = mav.MAV_CMD_NAV_LAND
RTL = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
RELATIVE_FRAMES = (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
AMSL_FRAMES = (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT)
ON_ARRIVAL = ("hold", "land", "rtl")
_DEFAULT_SPEED = -2.0
"""DO_CHANGE_SPEED param2 that means "back to the vehicle's default speed" (MAVLink)."""


class PlanError(GcsError, ValueError):
    """A .plan file cannot be read or holds something we do not fly; names the field or item."""


@dataclass(frozen=True, slots=True)
class PlanWaypoint:
    """A waypoint of a plan, geodetic, with what to do on the way and on arrival."""

    lat_deg: float
    """Latitude, degrees."""
    lon_deg: float
    """Longitude, degrees."""
    alt_m: float
    """Altitude above home, m."""
    speed_mps: float | None = None
    """Speed on the leg that ends here, m/s; None: the plan's default speed."""
    loiter_s: float = 0.0
    """Time to hold here, s."""

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m", "loiter_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise PlanError(f"PlanWaypoint.{name}: must be a number, got {value!r}")
            if not math.isfinite(value):
                raise PlanError(f"PlanWaypoint.{name}: must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not -90 <= self.lat_deg <= 90 or not -180 <= self.lon_deg <= 180:
            raise PlanError(f"PlanWaypoint: no such place {self.lat_deg}, {self.lon_deg}")
        if self.loiter_s < 0:
            raise PlanError(f"PlanWaypoint.loiter_s: must be >= 0, got {self.loiter_s:g}")
        s = self.speed_mps
        if s is not None:
            if isinstance(s, bool) or not isinstance(s, int | float) or not math.isfinite(s):
                raise PlanError(f"PlanWaypoint.speed_mps: must be a finite number, got {s!r}")
            if s <= 0:
                raise PlanError(f"PlanWaypoint.speed_mps: must be > 0, got {s:g}")
            object.__setattr__(self, "speed_mps", float(s))

    def position_enu_m(self, home: Home) -> np.ndarray:
        """Position in the mission frame (3,), m: up is the altitude above home, exactly."""
        enu = geodetic_to_enu(self.lat_deg, self.lon_deg, home.alt_m, home)
        return np.array([float(enu[0]), float(enu[1]), self.alt_m])

    @classmethod
    def from_enu(
        cls,
        position_enu_m: Any,
        home: Home,
        *,
        speed_mps: float | None = None,
        loiter_s: float = 0.0,
    ) -> PlanWaypoint:
        """The waypoint at a mission-frame position (for exporting a flown path)."""
        p = np.asarray(position_enu_m, dtype=float).reshape(3)
        lat, lon, _ = enu_to_geodetic(np.array([p[0], p[1], 0.0]), home)
        return cls(float(lat), float(lon), float(p[2]), speed_mps, loiter_s)


@dataclass(frozen=True, slots=True)
class RallyPoint:
    """A rally (safe) point kept for RTL."""

    lat_deg: float
    """Latitude, degrees."""
    lon_deg: float
    """Longitude, degrees."""
    alt_m: float
    """Altitude above home, m."""

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            object.__setattr__(self, name, _num(f"RallyPoint.{name}", getattr(self, name)))
        if not -90 <= self.lat_deg <= 90 or not -180 <= self.lon_deg <= 180:
            raise PlanError(f"RallyPoint: no such place {self.lat_deg}, {self.lon_deg}")


@dataclass(frozen=True, slots=True)
class PlanFile:
    """What a .plan holds that the swarm flies."""

    waypoints: tuple[PlanWaypoint, ...]
    on_arrival: str
    """"hold", "land" or "rtl" (from a final NAV_LAND or NAV_RETURN_TO_LAUNCH)."""
    home: Home
    """plannedHomePosition; its altitude is AMSL as QGroundControl writes it."""
    cruise_speed_mps: float
    """The default speed of legs with no DO_CHANGE_SPEED before them (hoverSpeed), m/s."""
    takeoff_alt_m: float | None
    """NAV_TAKEOFF's altitude above home, m, or None without one."""
    fence: Fence
    rally: tuple[RallyPoint, ...]

    def positions_enu_m(self, home: Home) -> np.ndarray:
        """The waypoints in the mission frame about ``home`` (K, 3), m."""
        return np.array([w.position_enu_m(home) for w in self.waypoints]).reshape(-1, 3)


def _cmd_name(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else "an unknown command"


def _frame_name(frame: int) -> str:
    entry = mav.enums["MAV_FRAME"].get(frame)
    return entry.name if entry is not None else "an unknown frame"


def _num(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlanError(f"{path}: must be a finite number, got {json.dumps(value)}")
    return float(value)


def _int(path: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise PlanError(f"{path}: must be an integer, got {json.dumps(value)}")
    return value


def _obj(path: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise PlanError(f"{path}: must be an object, got {json.dumps(value)[:40]}")
    return value


def _list(path: str, value: Any) -> list[Any]:
    if not isinstance(value, list):
        raise PlanError(f"{path}: must be a list, got {json.dumps(value)[:40]}")
    return value


def _key(path: str, obj: Mapping[str, Any], key: str) -> Any:
    if key not in obj:
        raise PlanError(f"{path}: missing key {key!r}")
    return obj[key]


def _version(path: str, obj: Mapping[str, Any], *allowed: int) -> int:
    v = _int(f"{path}.version", _key(path, obj, "version"))
    if v not in allowed:
        raise PlanError(f"{path}.version: {v} is not supported (only {list(allowed)})")
    return v


def _reject_constant(name: str) -> Any:
    raise PlanError(f"invalid JSON: {name} is not a JSON number (QGroundControl writes null)")


def _load(source: str | os.PathLike[str] | Mapping[str, Any]) -> Mapping[str, Any]:
    if isinstance(source, Mapping):
        return source
    if isinstance(source, str) and source.lstrip().startswith("{"):
        text, where = source, "the plan"
    else:
        try:
            text, where = Path(source).read_text(encoding="utf-8"), str(source)
        except (OSError, UnicodeDecodeError) as e:
            raise PlanError(f"cannot read the plan file {str(source)!r}: {e}") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as e:
        raise PlanError(f"{where} is not valid JSON: {e}") from None
    return _obj("the plan", data)


def read_plan(
    source: str | os.PathLike[str] | Mapping[str, Any], *, base_fence: Fence | None = None
) -> PlanFile:
    """A QGroundControl plan (JSON text, a path, or the parsed object) as what we fly.

    ``base_fence`` gives the fence's limits (FENCE_ALT_MAX, FENCE_RADIUS, margin,
    action...; default Fence()); the plan's geoFence gives its zones.
    """
    plan = _load(source)
    if plan.get("fileType") != "Plan":
        raise PlanError(f"fileType: must be 'Plan', got {json.dumps(plan.get('fileType'))}")
    _version("the plan", plan, 1)
    mission = _obj("mission", _key("the plan", plan, "mission"))
    _version("mission", mission, 2)
    home_list = _list(
        "mission.plannedHomePosition", _key("mission", mission, "plannedHomePosition")
    )
    if len(home_list) != 3:
        raise PlanError("mission.plannedHomePosition: must be [latitude, longitude, altitude]")
    lat, lon, alt = (_num(f"mission.plannedHomePosition[{k}]", v) for k, v in enumerate(home_list))
    try:
        home = Home(lat, lon, alt)
    except ValueError as e:
        raise PlanError(f"mission.plannedHomePosition: {e}") from None
    speed = _num("mission.hoverSpeed", _key("mission", mission, "hoverSpeed"))
    if speed <= 0:
        raise PlanError(f"mission.hoverSpeed: must be > 0, got {speed:g}")
    if "cruiseSpeed" in mission:
        _num("mission.cruiseSpeed", mission["cruiseSpeed"])
    items = _list("mission.items", _key("mission", mission, "items"))
    waypoints, on_arrival, takeoff = _read_items(items, home)
    fence = _read_fence(
        plan.get("geoFence", {"version": 2, "circles": [], "polygons": []}),
        base_fence if base_fence is not None else Fence(),
    )
    rally = _read_rally(plan.get("rallyPoints", {"version": 2, "points": []}), home)
    return PlanFile(tuple(waypoints), on_arrival, home, speed, takeoff, fence, rally)


def _position(
    where: str, item: Mapping[str, Any], params: list[Any], home: Home
) -> tuple[float, float, float]:
    frame = _int(f"{where}.frame", _key(where, item, "frame"))
    cmd = item["command"]
    if frame not in RELATIVE_FRAMES + AMSL_FRAMES:
        raise PlanError(
            f"{where}: {_cmd_name(cmd)} ({cmd}) in frame {_frame_name(frame)} ({frame}) is not "
            "supported (only 3/6, altitude above home, and 0/5, AMSL)"
        )
    lat = _num(f"{where}.params[4] (latitude)", params[4])
    lon = _num(f"{where}.params[5] (longitude)", params[5])
    alt = _num(f"{where}.params[6] (altitude)", params[6])
    if not -90 <= lat <= 90 or not -180 <= lon <= 180:
        raise PlanError(f"{where}: no such place {lat}, {lon}")
    if lat == 0 and lon == 0:
        raise PlanError(
            f"{where}: {_cmd_name(cmd)} ({cmd}) at latitude 0, longitude 0 (ArduPilot's "
            "'where the vehicle is') is not supported: give the position"
        )
    if frame in AMSL_FRAMES:
        alt -= home.alt_m
    return lat, lon, alt


def _read_items(items: list[Any], home: Home) -> tuple[list[PlanWaypoint], str, float | None]:
    waypoints: list[PlanWaypoint] = []
    speed: float | None = None
    takeoff: float | None = None
    on_arrival = "hold"
    ended_by: str | None = None
    for i, raw in enumerate(items):
        where = f"mission item {i}"
        item = _obj(where, raw)
        kind = item.get("type")
        if kind == "ComplexItem":
            sub = item.get("complexItemType", "?")
            raise PlanError(
                f"{where}: a ComplexItem ({sub}) is not supported: only SimpleItem waypoints, "
                "loiters, a takeoff, speed changes and a final land or RTL"
            )
        if kind != "SimpleItem":
            raise PlanError(f"{where}.type: must be 'SimpleItem', got {json.dumps(kind)}")
        cmd = _int(f"{where}.command", _key(where, item, "command"))
        name = f"{_cmd_name(cmd)} ({cmd})"
        params = _list(f"{where}.params", _key(where, item, "params"))
        if len(params) != 7:
            raise PlanError(f"{where}.params: must hold 7 values, got {len(params)}")
        for k, value in enumerate(params):
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int | float)
            ):
                raise PlanError(
                    f"{where}.params[{k}]: must be a number or null, got {json.dumps(value)}"
                )
        auto = _key(where, item, "autoContinue")
        if not isinstance(auto, bool):
            raise PlanError(f"{where}.autoContinue: must be true or false, got {json.dumps(auto)}")
        if ended_by is not None:
            raise PlanError(
                f"{where}: {name} after {ended_by}, which ends the mission, is not supported"
            )
        if not auto:
            raise PlanError(
                f"{where}: {name} with autoContinue false (stop and wait) is not supported"
            )
        if cmd in (WAYPOINT, LOITER_TIME):
            hold = 0.0 if params[0] is None else _num(f"{where}.params[0] (hold time)", params[0])
            if hold < 0:
                raise PlanError(f"{where}.params[0] (hold time): must be >= 0, got {hold:g}")
            lat, lon, alt = _position(where, item, params, home)
            waypoints.append(PlanWaypoint(lat, lon, alt, speed, hold))
        elif cmd == TAKEOFF:
            if takeoff is not None or waypoints:
                raise PlanError(f"{where}: {name} after the start of the mission is not supported")
            frame = _int(f"{where}.frame", _key(where, item, "frame"))
            if frame not in RELATIVE_FRAMES + AMSL_FRAMES:
                raise PlanError(
                    f"{where}: {name} in frame {_frame_name(frame)} ({frame}) is not supported"
                )
            takeoff = _num(f"{where}.params[6] (altitude)", params[6])
            if frame in AMSL_FRAMES:
                takeoff -= home.alt_m
            if takeoff <= 0:
                raise PlanError(f"{where}: {name} altitude must be above home, got {takeoff:g} m")
        elif cmd == CHANGE_SPEED:
            kind_code = (
                1 if params[0] is None else _num(f"{where}.params[0] (speed type)", params[0])
            )
            if kind_code not in (0, 1):
                raise PlanError(
                    f"{where}: {name} of speed type {kind_code:g} (climb or descent) is not "
                    "supported, only 0 (airspeed) or 1 (ground speed)"
                )
            value = _num(f"{where}.params[1] (speed)", params[1])
            if value > 0:
                speed = value
            elif value == _DEFAULT_SPEED:
                speed = None
            elif value != -1:
                raise PlanError(f"{where}.params[1] (speed): must be > 0, -1 or -2, got {value:g}")
        elif cmd == LAND:
            lat_v, lon_v = params[4], params[5]
            if lat_v not in (None, 0) or lon_v not in (None, 0):
                if not waypoints:
                    raise PlanError(f"{where}: {name} with a position needs a waypoint before it")
                lat, lon, _ = _position(where, item, [*params[:6], 0.0], home)
                waypoints.append(PlanWaypoint(lat, lon, waypoints[-1].alt_m, speed))
            on_arrival, ended_by = "land", name
        elif cmd == RTL:
            on_arrival, ended_by = "rtl", name
        else:
            raise PlanError(f"{where}: {name} is not supported")
    if not waypoints:
        raise PlanError(
            "mission.items: no waypoint to fly (MAV_CMD_NAV_WAYPOINT or MAV_CMD_NAV_LOITER_TIME)"
        )
    return waypoints, on_arrival, takeoff


def _read_fence(raw: Any, base: Fence) -> Fence:
    fence = _obj("geoFence", raw)
    _version("geoFence", fence, 2)
    if "breachReturn" in fence:
        raise PlanError("geoFence.breachReturn: a fence return point (ArduPlane) is not supported")
    zones: list[Zone] = []
    for j, p in enumerate(_list("geoFence.polygons", _key("geoFence", fence, "polygons"))):
        where = f"geoFence.polygons[{j}]"
        poly = _obj(where, p)
        _version(where, poly, 1)
        try:
            zones.append(PolygonZone(_key(where, poly, "polygon"), _key(where, poly, "inclusion")))
        except FenceError as e:
            raise PlanError(f"{where}: {e}") from None
    radius: float | None = None
    for j, c in enumerate(_list("geoFence.circles", _key("geoFence", fence, "circles"))):
        where = f"geoFence.circles[{j}]"
        circle = _obj(where, c)
        version = _version(where, circle, 1, 2)
        home_centred = circle.get("homeCentered", False)
        if (version == 2) != (home_centred is True):
            raise PlanError(
                f"{where}: version {version} and homeCentered {json.dumps(home_centred)} disagree"
            )
        body = _obj(f"{where}.circle", _key(where, circle, "circle"))
        r = _num(f"{where}.circle.radius", _key(f"{where}.circle", body, "radius"))
        inclusion = _key(where, circle, "inclusion")
        if home_centred:
            if inclusion is not True or radius is not None:
                raise PlanError(f"{where}: a home-centred circle must be the one inclusion circle")
            radius = r
            continue
        centre = _list(f"{where}.circle.center", _key(f"{where}.circle", body, "center"))
        if len(centre) != 2:
            raise PlanError(f"{where}.circle.center: must be [latitude, longitude]")
        lat = _num(f"{where}.circle.center[0]", centre[0])
        lon = _num(f"{where}.circle.center[1]", centre[1])
        try:
            zones.append(CircleZone(lat, lon, r, inclusion))
        except FenceError as e:
            raise PlanError(f"{where}: {e}") from None
    try:
        out = base.with_zones(zones)
        if radius is not None:
            out = replace(out, radius_m=radius, fence_type=out.fence_type | CIRCLE)
    except FenceError as e:
        raise PlanError(f"geoFence: {e}") from None
    return out


def _read_rally(raw: Any, home: Home) -> tuple[RallyPoint, ...]:
    rally = _obj("rallyPoints", raw)
    version = _version("rallyPoints", rally, 2, 3)
    out = []
    for k, p in enumerate(_list("rallyPoints.points", _key("rallyPoints", rally, "points"))):
        where = f"rallyPoints.points[{k}]"
        frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
        if version == 3:
            point = _obj(where, p)
            frame = _int(f"{where}.frame", _key(where, point, "frame"))
            p = _key(where, point, "coordinate")
            if frame not in RELATIVE_FRAMES + AMSL_FRAMES:
                raise PlanError(f"{where}: frame {_frame_name(frame)} ({frame}) is not supported")
        coordinate = _list(where, p)
        if len(coordinate) != 3:
            raise PlanError(f"{where}: must be [latitude, longitude, altitude]")
        lat, lon, alt = (_num(f"{where}[{i}]", v) for i, v in enumerate(coordinate))
        if not -90 <= lat <= 90 or not -180 <= lon <= 180:
            raise PlanError(f"{where}: no such place {lat}, {lon}")
        out.append(RallyPoint(lat, lon, alt - home.alt_m if frame in AMSL_FRAMES else alt))
    return tuple(out)


# -- writing --------------------------------------------------------------------------------


def _item(seq: int, command: int, frame: int, params: list[float | None]) -> dict[str, Any]:
    item: dict[str, Any] = {
        "autoContinue": True,
        "command": command,
        "doJumpId": seq,
        "frame": frame,
        "params": params,
        "type": "SimpleItem",
    }
    if frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT:
        item.update({"AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": 1})
    return item


def write_plan(
    waypoints: Sequence[PlanWaypoint],
    *,
    home: Home,
    fence: Fence | None = None,
    rally: Sequence[RallyPoint] = (),
    cruise_speed_mps: float = 3.0,
    on_arrival: str = "hold",
    takeoff_alt_m: float | None = None,
) -> dict[str, Any]:
    """A QGroundControl plan (JSON-able) that :func:`read_plan` reads back to the same path.

    Altitudes are written relative to home (frame 3); a takeoff to
    ``takeoff_alt_m`` (default: the first waypoint's altitude) comes first, as
    QGroundControl's copter plans do. Only the fence's zones go in the file
    (its limits are vehicle parameters); mission-frame zones are converted to
    lat/lon about ``home``. ``home.alt_m`` is written as plannedHomePosition's
    altitude (QGroundControl reads it as AMSL).
    """
    if not waypoints:
        raise PlanError("write_plan: no waypoints")
    if on_arrival not in ON_ARRIVAL:
        raise PlanError(f"on_arrival: must be one of {list(ON_ARRIVAL)}, got {on_arrival!r}")
    cruise = _num("cruise_speed_mps", cruise_speed_mps)
    if cruise <= 0:
        raise PlanError(f"cruise_speed_mps: must be > 0, got {cruise:g}")
    takeoff = waypoints[0].alt_m if takeoff_alt_m is None else _num("takeoff_alt_m", takeoff_alt_m)
    if takeoff <= 0:
        raise PlanError(f"takeoff_alt_m: must be above home, got {takeoff:g}")
    rel, mission_frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_MISSION
    items = [_item(1, TAKEOFF, rel, [0, 0, 0, None, home.lat_deg, home.lon_deg, takeoff])]
    speed: float | None = None
    for w in waypoints:
        if w.speed_mps != speed:
            value = _DEFAULT_SPEED if w.speed_mps is None else w.speed_mps
            items.append(
                _item(len(items) + 1, CHANGE_SPEED, mission_frame, [1, value, -1, 0, 0, 0, 0])
            )
            speed = w.speed_mps
        params = [w.loiter_s, 0, 0, None, w.lat_deg, w.lon_deg, w.alt_m]
        items.append(_item(len(items) + 1, WAYPOINT, rel, params))
    if on_arrival == "land":
        items.append(_item(len(items) + 1, LAND, rel, [0, 0, 0, None, 0, 0, 0]))
    elif on_arrival == "rtl":
        items.append(_item(len(items) + 1, RTL, mission_frame, [0, 0, 0, 0, 0, 0, 0]))
    return {
        "fileType": "Plan",
        "geoFence": _write_fence(fence, home),
        "groundStation": "swarm-gcs",
        "mission": {
            "cruiseSpeed": cruise,
            "firmwareType": mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": cruise,
            "items": items,
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m],
            "vehicleType": mav.MAV_TYPE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {
            "points": [[p.lat_deg, p.lon_deg, p.alt_m] for p in rally],
            "version": 2,
        },
        "version": 1,
    }


def _write_fence(fence: Fence | None, home: Home) -> dict[str, Any]:
    polygons, circles = [], []
    for zone in fence.zones if fence is not None else ():
        if isinstance(zone, PolygonZoneEnu):
            en = np.array(zone.vertices_en_m)
            lat, lon, _ = enu_to_geodetic(np.column_stack([en, np.zeros(len(en))]), home)
            zone = PolygonZone(tuple(zip(lat.tolist(), lon.tolist(), strict=True)), zone.inclusion)
        elif isinstance(zone, CircleZoneEnu):
            lat, lon, _ = enu_to_geodetic(np.array([zone.east_m, zone.north_m, 0.0]), home)
            zone = CircleZone(float(lat), float(lon), zone.radius_m, zone.inclusion)
        if isinstance(zone, PolygonZone):
            vertices = [list(v) for v in zone.vertices_deg]
            polygons.append({"inclusion": zone.inclusion, "polygon": vertices, "version": 1})
        else:
            circle = {"center": [zone.lat_deg, zone.lon_deg], "radius": zone.radius_m}
            circles.append({"circle": circle, "inclusion": zone.inclusion, "version": 1})
    return {"circles": circles, "polygons": polygons, "version": 2}
