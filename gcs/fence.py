"""The fence as ArduPilot keeps it: limits in its parameters, zones uploaded beside the mission.

Pure geometry and validation, no I/O. What ArduPilot does, and where (ArduPilot
master, ``libraries/AC_Fence/``):

- ``FENCE_TYPE`` is a bitmask (AC_Fence.h): 1 maximum altitude, 2 a circle of
  ``FENCE_RADIUS`` about home, 4 the inclusion/exclusion polygons and circles
  uploaded as the fence "mission", 8 minimum altitude. ArduCopter's default is
  7: its floor is only armed once the vehicle has climbed above it
  (AC_Fence.cpp, ``auto_enable_fence_floor``).
- Defaults (AC_Fence.cpp): ``FENCE_ALT_MAX`` 100 m, ``FENCE_ALT_MIN`` -10 m,
  ``FENCE_RADIUS`` 300 m, ``FENCE_MARGIN`` 2 m, ``FENCE_ACTION`` 1.
  Altitudes are above home. Pre-arm checks refuse ``FENCE_RADIUS`` below
  ``FENCE_MARGIN``, an inclusion circle smaller than the margin, ``FENCE_ALT_MAX``
  below ``FENCE_ALT_MIN`` and ``ALT_MAX - ALT_MIN <= 2 MARGIN``.
- ``FENCE_ACTION`` for Copter: 0 report only, 1 RTL or land, 2 always land,
  3 SmartRTL or RTL or land, 4 brake or land, 5 SmartRTL or land.
- Zones (AC_PolyFence_loader.cpp, ``AC_PolyFence_loader::breached``): a point
  breaches when it is inside any exclusion polygon or circle, or outside the
  inclusion zones. Several inclusion zones combine as their *intersection* (the
  point must be inside every one of them) unless ``FENCE_OPTIONS`` bit 1 ("allow
  union of inclusion areas") is set; then being inside any one is enough. The
  ``FENCE_RADIUS`` circle is a separate fence type, so it always applies on top.
  A polygon needs at least 3 vertices and a circle a positive radius.
- Zone vertices are lat/lon; ArduPilot turns them into north/east offsets from
  its origin and tests in that flat frame (``scale_latlon_from_origin``). So do
  we: :meth:`Fence.in_frame` puts every zone in the mission frame (ENU m from
  home, swarm_mavlink.geo's conversion at home's altitude) with straight edges.
  Over a field of a few km the difference from a geodesic edge is centimetres.
  Zones may also be given directly in the mission frame (``CircleZoneEnu``,
  ``PolygonZoneEnu``), which is how the legacy box fence is expressed exactly.

Boundaries count as inside, as in ArduPilot's ``check_destination_within_fence``
(a destination on the circle is accepted). The margin: :meth:`FenceFrame.inside`
and :meth:`FenceFrame.breach` test the fence itself (what the ground station
watches while flying); goals, paths and the planner's regions keep
``FENCE_MARGIN`` from every boundary, as ArduPilot's avoidance does.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.base import BaseGeometry

from gcs.errors import GcsError
from swarm_core import Box, Cylinder, ObstacleSet, Sphere
from swarm_core.barriers import Walls
from swarm_mavlink.geo import Home, enu_to_geodetic, geodetic_to_enu

ALT_MAX = 1
"""FENCE_TYPE bit: maximum altitude (FENCE_ALT_MAX)."""
CIRCLE = 2
"""FENCE_TYPE bit: the circle of FENCE_RADIUS about home."""
POLYGON = 4
"""FENCE_TYPE bit: the inclusion/exclusion polygons and circles (our ``zones``)."""
ALT_MIN = 8
"""FENCE_TYPE bit: minimum altitude (FENCE_ALT_MIN)."""
TYPE_NAMES = {"alt_max": ALT_MAX, "circle": CIRCLE, "polygon": POLYGON, "alt_min": ALT_MIN}
"""The record's names for the FENCE_TYPE bits, in bit order."""
ACTIONS = {"report": 0, "rtl": 1, "land": 2, "hold": 4}
"""What the ground station does on a breach, with the ArduCopter FENCE_ACTION value it
stands for (4 is "brake or land": brake is ArduCopter's hold). SmartRTL (3, 5) has no
counterpart here."""
MAX_ZONES = 100
"""More than ArduPilot stores on a Pixhawk (84 items); bounds the work of a check."""
MAX_VERTICES = 1000
"""Per polygon; QGroundControl's editor never gets near it."""
_QUAD_SEGS = 16
"""Segments per quarter circle when a circle must become a polygon (planner, unions)."""
_PARAM_NAMES = (
    "FENCE_ENABLE",
    "FENCE_TYPE",
    "FENCE_ACTION",
    "FENCE_ALT_MAX",
    "FENCE_ALT_MIN",
    "FENCE_RADIUS",
    "FENCE_MARGIN",
    "FENCE_OPTIONS",
)


class FenceError(GcsError, ValueError):
    """A fence setting is invalid, or something lies outside the fence; says what and where."""


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FenceError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


def _positive(name: str, value: Any) -> float:
    x = _number(name, value)
    if x <= 0:
        raise FenceError(f"{name}: must be > 0, got {value!r}")
    return x


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise FenceError(f"{name}: must be true or false, got {value!r}")
    return value


def _latlon(name: str, lat: Any, lon: Any) -> tuple[float, float]:
    la, lo = _number(f"{name} latitude", lat), _number(f"{name} longitude", lon)
    if not -90.0 <= la <= 90.0:
        raise FenceError(f"{name}: latitude must be in [-90, 90], got {lat!r}")
    if not -180.0 <= lo <= 180.0:
        raise FenceError(f"{name}: longitude must be in [-180, 180], got {lon!r}")
    return la, lo


def _vertices(name: str, vertices: Any, geodetic: bool) -> tuple[tuple[float, float], ...]:
    """The vertices as a tuple of float pairs; FenceError unless they make a simple polygon."""
    if isinstance(vertices, str | bytes) or not isinstance(vertices, Iterable):
        raise FenceError(f"{name}: must be a list of [{'lat, lon' if geodetic else 'e, n'}]")
    out = []
    for k, vertex in enumerate(vertices):
        if isinstance(vertex, str | bytes) or not isinstance(vertex, Iterable):
            raise FenceError(f"{name}[{k}]: must be a pair of numbers, got {vertex!r}")
        pair = tuple(vertex)
        if len(pair) != 2:
            raise FenceError(f"{name}[{k}]: must be a pair of numbers, got {vertex!r}")
        if geodetic:
            out.append(_latlon(f"{name}[{k}]", *pair))
        else:
            out.append((_number(f"{name}[{k}]", pair[0]), _number(f"{name}[{k}]", pair[1])))
    distinct = {p for p in out}
    if len(distinct) < 3:
        raise FenceError(f"{name}: a polygon needs at least 3 distinct vertices, got {len(out)}")
    if len(out) > MAX_VERTICES:
        raise FenceError(f"{name}: at most {MAX_VERTICES} vertices, got {len(out)}")
    xy = [(b, a) for a, b in out] if geodetic else out
    reason = shapely.is_valid_reason(Polygon(xy))
    if reason != "Valid Geometry":
        what = "self-intersecting" if "Self-intersection" in reason else "not a simple polygon"
        raise FenceError(f"{name}: the polygon is {what} ({reason})")
    return tuple(out)


@dataclass(frozen=True, slots=True)
class CircleZone:
    """A circle in lat/lon, as QGroundControl's geofence editor draws it."""

    lat_deg: float
    """Centre latitude, degrees."""
    lon_deg: float
    """Centre longitude, degrees."""
    radius_m: float
    """Radius, m (> 0)."""
    inclusion: bool
    """True: stay inside; False: stay out."""

    def __post_init__(self) -> None:
        lat, lon = _latlon("centre", self.lat_deg, self.lon_deg)
        object.__setattr__(self, "lat_deg", lat)
        object.__setattr__(self, "lon_deg", lon)
        object.__setattr__(self, "radius_m", _positive("radius_m", self.radius_m))
        _flag("inclusion", self.inclusion)


@dataclass(frozen=True, slots=True)
class PolygonZone:
    """A polygon in lat/lon: at least 3 vertices, simple (its edges do not cross)."""

    vertices_deg: tuple[tuple[float, float], ...]
    """(latitude, longitude) pairs, degrees, in order around the polygon (not repeated)."""
    inclusion: bool
    """True: stay inside; False: stay out."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices_deg", _vertices("vertices_deg", self.vertices_deg, True))
        _flag("inclusion", self.inclusion)


@dataclass(frozen=True, slots=True)
class CircleZoneEnu:
    """A circle given in the mission frame (ENU m from home)."""

    east_m: float
    """Centre, east of home, m."""
    north_m: float
    """Centre, north of home, m."""
    radius_m: float
    """Radius, m (> 0)."""
    inclusion: bool
    """True: stay inside; False: stay out."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "east_m", _number("east_m", self.east_m))
        object.__setattr__(self, "north_m", _number("north_m", self.north_m))
        object.__setattr__(self, "radius_m", _positive("radius_m", self.radius_m))
        _flag("inclusion", self.inclusion)


@dataclass(frozen=True, slots=True)
class PolygonZoneEnu:
    """A polygon given in the mission frame: (east, north) m from home."""

    vertices_en_m: tuple[tuple[float, float], ...]
    """(east, north) pairs, m, in order around the polygon (not repeated)."""
    inclusion: bool
    """True: stay inside; False: stay out."""

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "vertices_en_m", _vertices("vertices_en_m", self.vertices_en_m, False)
        )
        _flag("inclusion", self.inclusion)


Zone = CircleZone | PolygonZone | CircleZoneEnu | PolygonZoneEnu
_ZONE_TYPES = (CircleZone, PolygonZone, CircleZoneEnu, PolygonZoneEnu)


def _zone_label(k: int, zone: Zone) -> str:
    side = "inclusion" if zone.inclusion else "exclusion"
    kind = "circle" if isinstance(zone, CircleZone | CircleZoneEnu) else "polygon"
    return f"{side} {kind} zones[{k}]"


@dataclass(frozen=True, slots=True)
class Fence:
    """Where the swarm may go, as ArduPilot's FENCE_* parameters and its uploaded zones say.

    The value fields exist whether or not their FENCE_TYPE bit is set, as the
    parameters do; only the enabled ones are enforced.
    """

    zones: tuple[Zone, ...] = ()
    """Inclusion and exclusion polygons and circles (enforced with the POLYGON bit)."""
    fence_type: int = ALT_MAX | CIRCLE | POLYGON
    """FENCE_TYPE bitmask: ALT_MAX 1, CIRCLE 2, POLYGON 4, ALT_MIN 8 (ArduCopter default 7)."""
    alt_max_m: float = 100.0
    """FENCE_ALT_MAX: highest altitude above home allowed, m."""
    alt_min_m: float = -10.0
    """FENCE_ALT_MIN: lowest altitude above home allowed, m (with the ALT_MIN bit)."""
    radius_m: float = 300.0
    """FENCE_RADIUS: horizontal distance from home allowed, m (with the CIRCLE bit)."""
    margin_m: float = 2.0
    """FENCE_MARGIN: how far goals and planned paths keep from every boundary, m."""
    action: str = "hold"
    """On a breach: "hold" (the ground station's behaviour; ArduCopter's default is
    FENCE_ACTION 1, RTL), "rtl", "land" or "report" (see ACTIONS)."""
    inclusion_union: bool = False
    """FENCE_OPTIONS bit 1: inclusion zones combine as a union instead of an intersection."""
    enabled: bool = True
    """FENCE_ENABLE: False lets everything through."""

    def __post_init__(self) -> None:
        if isinstance(self.zones, str | bytes) or not isinstance(self.zones, Iterable):
            raise FenceError(f"zones: must be a list of zones, got {self.zones!r}")
        zones = tuple(self.zones)
        object.__setattr__(self, "zones", zones)
        for k, zone in enumerate(zones):
            if not isinstance(zone, _ZONE_TYPES):
                raise FenceError(f"zones[{k}]: not a zone: {zone!r}")
        if len(zones) > MAX_ZONES:
            raise FenceError(f"zones: at most {MAX_ZONES}, got {len(zones)}")
        t = self.fence_type
        if isinstance(t, bool) or not isinstance(t, int) or not 0 <= t <= 15:
            raise FenceError(f"fence_type: must be a FENCE_TYPE bitmask in 0..15, got {t!r}")
        for name in ("alt_max_m", "alt_min_m", "radius_m", "margin_m"):
            object.__setattr__(self, name, _number(name, getattr(self, name)))
        if self.alt_max_m <= 0:
            raise FenceError(f"alt_max_m: must be > 0, got {self.alt_max_m:g}")
        if self.alt_min_m >= self.alt_max_m:
            raise FenceError(
                f"alt_min_m: must be below alt_max_m ({self.alt_max_m:g}), got {self.alt_min_m:g}"
            )
        if self.margin_m < 0:
            raise FenceError(f"margin_m: must be >= 0, got {self.margin_m:g}")
        if self.radius_m <= self.margin_m:
            raise FenceError(
                f"radius_m: must exceed margin_m ({self.margin_m:g}), got {self.radius_m:g}"
            )
        if self.alt_max_m - self.alt_min_m <= 2 * self.margin_m:
            raise FenceError(
                f"margin_m: twice the margin ({2 * self.margin_m:g} m) must be less than "
                f"alt_max_m - alt_min_m ({self.alt_max_m - self.alt_min_m:g} m)"
            )
        if self.action not in ACTIONS:
            raise FenceError(f"action: must be one of {sorted(ACTIONS)}, got {self.action!r}")
        _flag("inclusion_union", self.inclusion_union)
        _flag("enabled", self.enabled)
        if zones and not t & POLYGON:
            raise FenceError(
                "fence_type: zones are given but the POLYGON bit (4) is clear, so they would "
                "be ignored; add 'polygon' to the type or remove the zones"
            )
        for k, zone in enumerate(zones):
            if isinstance(zone, CircleZone | CircleZoneEnu) and zone.inclusion:
                if zone.radius_m <= self.margin_m:
                    raise FenceError(
                        f"zones[{k}].radius_m: an inclusion circle must be wider than "
                        f"margin_m ({self.margin_m:g}), got {zone.radius_m:g}"
                    )

    # -- construction ------------------------------------------------------------------

    @classmethod
    def cylinder(cls, radius_m: float, alt_max_m: float, alt_min_m: float = -10.0) -> Fence:
        """The legacy geofence: a vertical cylinder about home (no margin, floor enforced)."""
        return cls(
            fence_type=ALT_MAX | CIRCLE | ALT_MIN,
            radius_m=radius_m,
            alt_max_m=alt_max_m,
            alt_min_m=alt_min_m,
            margin_m=0.0,
        )

    @classmethod
    def box(
        cls, half_east_m: float, half_north_m: float, alt_max_m: float, alt_min_m: float = -10.0
    ) -> Fence:
        """The legacy box about home, as an inclusion polygon in the mission frame."""
        e, n = _positive("half_east_m", half_east_m), _positive("half_north_m", half_north_m)
        square = PolygonZoneEnu(((-e, -n), (e, -n), (e, n), (-e, n)), inclusion=True)
        return cls(
            zones=(square,),
            fence_type=ALT_MAX | POLYGON | ALT_MIN,
            alt_max_m=alt_max_m,
            alt_min_m=alt_min_m,
            margin_m=0.0,
        )

    @classmethod
    def from_params(cls, params: Mapping[str, float], zones: Sequence[Zone] = ()) -> Fence:
        """From ArduPilot's FENCE_* parameters (as a .param file or PARAM_VALUEs hold them).

        Missing parameters take ArduCopter's defaults (FENCE_ACTION: ours, hold).
        """
        unknown = sorted(set(params) - set(_PARAM_NAMES))
        if unknown:
            raise FenceError(f"unknown fence parameters {unknown}; known: {list(_PARAM_NAMES)}")
        kw: dict[str, Any] = {"zones": tuple(zones)}
        for param, field_name in (
            ("FENCE_ALT_MAX", "alt_max_m"),
            ("FENCE_ALT_MIN", "alt_min_m"),
            ("FENCE_RADIUS", "radius_m"),
            ("FENCE_MARGIN", "margin_m"),
        ):
            if param in params:
                kw[field_name] = _number(param, params[param])
        for param in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_OPTIONS"):
            if param in params:
                value = _number(param, params[param])
                if value != int(value):
                    raise FenceError(f"{param}: must be a whole number, got {params[param]!r}")
        if "FENCE_ENABLE" in params:
            kw["enabled"] = int(params["FENCE_ENABLE"]) != 0
        if "FENCE_TYPE" in params:
            kw["fence_type"] = int(params["FENCE_TYPE"])
        if "FENCE_ACTION" in params:
            code = int(params["FENCE_ACTION"])
            names = [name for name, value in ACTIONS.items() if value == code]
            if not names:
                raise FenceError(
                    f"FENCE_ACTION: {code} is not supported here; use one of "
                    + ", ".join(f"{v} ({k})" for k, v in ACTIONS.items())
                )
            kw["action"] = names[0]
        if "FENCE_OPTIONS" in params:
            kw["inclusion_union"] = bool(int(params["FENCE_OPTIONS"]) & 2)
        return cls(**kw)

    def to_params(self) -> dict[str, float]:
        """The FENCE_* parameters this fence stands for (zones go in the fence mission)."""
        return {
            "FENCE_ENABLE": float(self.enabled),
            "FENCE_TYPE": float(self.fence_type),
            "FENCE_ACTION": float(ACTIONS[self.action]),
            "FENCE_ALT_MAX": self.alt_max_m,
            "FENCE_ALT_MIN": self.alt_min_m,
            "FENCE_RADIUS": self.radius_m,
            "FENCE_MARGIN": self.margin_m,
            "FENCE_OPTIONS": 2.0 if self.inclusion_union else 0.0,
        }

    # -- the record (REST body of /fence, the --fence FILE) -----------------------------

    def to_record(self) -> dict[str, Any]:
        """JSON-able; :meth:`from_record` reads it back to an equal fence."""
        return {
            "enabled": self.enabled,
            "type": [name for name, bit in TYPE_NAMES.items() if self.fence_type & bit],
            "alt_max_m": self.alt_max_m,
            "alt_min_m": self.alt_min_m,
            "radius_m": self.radius_m,
            "margin_m": self.margin_m,
            "action": self.action,
            "inclusion_union": self.inclusion_union,
            "zones": [_zone_record(zone) for zone in self.zones],
        }

    @classmethod
    def from_record(cls, record: Any) -> Fence:
        """A fence from its record; missing keys take the defaults, unknown keys are refused.

        ``type`` is a list of names (alt_max, circle, polygon, alt_min) or the
        FENCE_TYPE integer. FenceError names the bad field by its path.
        """
        if not isinstance(record, Mapping):
            raise FenceError(f"a fence record must be an object, got {type(record).__name__}")
        known: tuple[str, ...] = ("enabled", "type", "alt_max_m", "alt_min_m", "radius_m")
        known += ("margin_m", "action", "inclusion_union", "zones")
        unknown = sorted(set(record) - set(known))
        if unknown:
            raise FenceError(f"unknown fence keys {unknown}; known: {list(known)}")
        kw: dict[str, Any] = {k: record[k] for k in known[2:8] if k in record}
        if "enabled" in record:
            kw["enabled"] = record["enabled"]
        if "type" in record:
            kw["fence_type"] = _type_from_record(record["type"])
        if "zones" in record:
            zones = record["zones"]
            if not isinstance(zones, list):
                raise FenceError(f"zones: must be a list, got {type(zones).__name__}")
            kw["zones"] = tuple(_zone_from_record(f"zones[{k}]", z) for k, z in enumerate(zones))
        try:
            return cls(**kw)
        except FenceError as e:
            text = str(e)
            if "type" in record and text.startswith("fence_type"):
                text = "type" + text[len("fence_type") :]
            raise FenceError(text) from None

    def with_zones(self, zones: Sequence[Zone]) -> Fence:
        """The same limits with other zones (the POLYGON bit set when there are any)."""
        t = self.fence_type | POLYGON if zones else self.fence_type
        return replace(self, zones=tuple(zones), fence_type=t)

    # -- use -----------------------------------------------------------------------------

    def in_frame(self, home: Home) -> FenceFrame:
        """The fence in the mission frame about ``home``, ready to test points and paths."""
        return FenceFrame(self, home)

    def describe(self) -> str:
        if not self.enabled:
            return "fence disabled"
        parts = []
        if self.fence_type & CIRCLE:
            parts.append(f"circle of radius {self.radius_m:g} m about home")
        if self.fence_type & POLYGON and self.zones:
            joined = " or " if self.inclusion_union else ", "
            parts.append(joined.join(_zone_label(k, z) for k, z in enumerate(self.zones)))
        low = f"{self.alt_min_m:g}" if self.fence_type & ALT_MIN else "any height"
        high = f"{self.alt_max_m:g} m up" if self.fence_type & ALT_MAX else "no ceiling"
        parts.append(f"{low} to {high}")
        if self.margin_m:
            parts.append(f"margin {self.margin_m:g} m")
        parts.append(f"on breach {self.action}")
        return "; ".join(parts)


def _type_from_record(value: Any) -> int:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    if not isinstance(value, list):
        raise FenceError(f"type: must be a list of {list(TYPE_NAMES)} or an integer, got {value!r}")
    bits = 0
    for k, name in enumerate(value):
        if name not in TYPE_NAMES:
            raise FenceError(f"type[{k}]: must be one of {list(TYPE_NAMES)}, got {name!r}")
        bits |= TYPE_NAMES[name]
    return bits


def _zone_record(zone: Zone) -> dict[str, Any]:
    if isinstance(zone, CircleZone):
        return {
            "kind": "circle",
            "frame": "geodetic",
            "lat_deg": zone.lat_deg,
            "lon_deg": zone.lon_deg,
            "radius_m": zone.radius_m,
            "inclusion": zone.inclusion,
        }
    if isinstance(zone, PolygonZone):
        return {
            "kind": "polygon",
            "frame": "geodetic",
            "vertices_deg": [list(v) for v in zone.vertices_deg],
            "inclusion": zone.inclusion,
        }
    if isinstance(zone, CircleZoneEnu):
        return {
            "kind": "circle",
            "frame": "enu",
            "east_m": zone.east_m,
            "north_m": zone.north_m,
            "radius_m": zone.radius_m,
            "inclusion": zone.inclusion,
        }
    return {
        "kind": "polygon",
        "frame": "enu",
        "vertices_en_m": [list(v) for v in zone.vertices_en_m],
        "inclusion": zone.inclusion,
    }


_ZONE_KEYS = {
    ("circle", "geodetic"): (CircleZone, ("lat_deg", "lon_deg", "radius_m", "inclusion")),
    ("polygon", "geodetic"): (PolygonZone, ("vertices_deg", "inclusion")),
    ("circle", "enu"): (CircleZoneEnu, ("east_m", "north_m", "radius_m", "inclusion")),
    ("polygon", "enu"): (PolygonZoneEnu, ("vertices_en_m", "inclusion")),
}


def _zone_from_record(path: str, record: Any) -> Zone:
    if not isinstance(record, Mapping):
        raise FenceError(f"{path}: must be an object, got {type(record).__name__}")
    kind, frame = record.get("kind"), record.get("frame", "geodetic")
    if kind not in ("circle", "polygon"):
        raise FenceError(f"{path}.kind: must be 'circle' or 'polygon', got {kind!r}")
    if frame not in ("geodetic", "enu"):
        raise FenceError(f"{path}.frame: must be 'geodetic' or 'enu', got {frame!r}")
    cls, keys = _ZONE_KEYS[(kind, frame)]
    unknown = sorted(set(record) - {"kind", "frame", *keys})
    if unknown:
        raise FenceError(f"{path}: unknown keys {unknown} for a {frame} {kind}; known: {keys}")
    missing = [k for k in keys if k not in record]
    if missing:
        raise FenceError(f"{path}: missing {missing} for a {frame} {kind}")
    try:
        zone: Zone = cls(**{k: record[k] for k in keys})
    except FenceError as e:
        raise FenceError(f"{path}.{e}") from None
    return zone


# -- the fence in the mission frame -------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Region:
    """One zone (or the FENCE_RADIUS circle) in the mission frame, grown or shrunk by a margin."""

    label: str
    inclusion: bool
    is_zone: bool
    """True for an uploaded zone, False for the FENCE_RADIUS circle (never in a union)."""
    circle: tuple[float, float, float] | None
    """(east, north, radius) m, exact, when the zone is a circle."""
    shape: BaseGeometry
    """The zone as a polygon (a circle: inscribed if inclusion, circumscribed if exclusion,
    so the polygon is always on the safe side of the circle)."""

    def ok_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which points this zone allows (boundary allowed either way)."""
        if self.circle is not None:
            e, n, r = self.circle
            d = np.hypot(x - e, y - n)
            return d <= r if self.inclusion else d >= r
        if self.inclusion:
            return np.asarray(shapely.intersects_xy(self.shape, x, y), dtype=bool)
        return ~np.asarray(shapely.contains_xy(self.shape, x, y), dtype=bool)

    def ok_leg(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the straight leg a -> b (horizontal parts) stays allowed by this zone."""
        if self.circle is not None:
            e, n, r = self.circle
            c = np.array([e, n])
            if self.inclusion:  # a disc is convex: its ends decide
                return bool(max(np.hypot(*(a - c)), np.hypot(*(b - c))) <= r)
            ab = b - a
            t = 0.0 if not ab.any() else float(np.clip(np.dot(c - a, ab) / np.dot(ab, ab), 0, 1))
            return bool(np.hypot(*(a + t * ab - c)) >= r)
        leg = LineString([a, b]) if (a != b).any() else Point(a)
        if self.inclusion:
            return bool(self.shape.covers(leg))
        return not (self.shape.intersects(leg) and not self.shape.touches(leg))


def _circle_polygon(e: float, n: float, r: float, *, outside: bool) -> Polygon:
    n_vertices = 4 * _QUAD_SEGS
    radius = r / math.cos(math.pi / n_vertices) if outside else r
    poly: Polygon = Point(e, n).buffer(radius, quad_segs=_QUAD_SEGS)
    return poly


_Footprint = tuple[tuple[float, float, float] | None, Polygon, float]


def _footprint(shape: Sphere | Cylinder | Box) -> _Footprint:
    """An obstacle's horizontal footprint (as a circle when it is one) and its base, m."""
    if isinstance(shape, Sphere):
        c, r = np.asarray(shape.centre_enu_m, dtype=float), float(shape.radius_m)
        circle = (float(c[0]), float(c[1]), r)
        return circle, Point(c[0], c[1]).buffer(max(r, 1e-9), quad_segs=_QUAD_SEGS), c[2] - r
    if isinstance(shape, Cylinder):
        (e, n), r = shape.centre_en_m, float(shape.radius_m)
        poly = Point(e, n).buffer(max(r, 1e-9), quad_segs=_QUAD_SEGS)
        return (float(e), float(n), r), poly, float(shape.z_min_m)
    if isinstance(shape, Box):
        lo, hi = np.asarray(shape.min_enu_m, dtype=float), np.asarray(shape.max_enu_m, dtype=float)
        return None, shapely.box(lo[0], lo[1], hi[0], hi[1]), float(lo[2])
    raise FenceError(f"unknown obstacle shape {type(shape).__name__}")


class FenceFrame:
    """A fence in the mission frame: zones as shapely polygons in ENU m from ``home``.

    ``inside`` and ``breach`` test the fence itself; ``check_goal``,
    ``check_path``, ``keep_in`` and ``keep_out`` keep the fence's margin.
    """

    __slots__ = ("_hard", "_safe", "_union_hard", "_union_safe", "fence", "home")

    def __init__(self, fence: Fence, home: Home) -> None:
        self.fence = fence
        self.home = home
        self._hard = self._regions(0.0)
        self._safe = self._regions(fence.margin_m)
        self._union_hard = self._union(self._hard)
        self._union_safe = self._union(self._safe)
        for region in self._safe:
            if region.inclusion and region.is_zone and region.shape.is_empty:
                raise FenceError(
                    f"{region.label} is too narrow to keep the {fence.margin_m:g} m margin"
                )
        keep_in = self.keep_in
        if keep_in is not None and keep_in.is_empty:
            raise FenceError(
                f"the fence allows nowhere: its inclusion areas do not overlap ({fence.describe()})"
            )

    def _union(self, regions: tuple[_Region, ...]) -> BaseGeometry | None:
        """The inclusion zones' union (FENCE_OPTIONS bit 1), or None when they intersect."""
        shapes = [r.shape for r in regions if r.inclusion and r.is_zone]
        if not (self.fence.inclusion_union and shapes):
            return None
        union: BaseGeometry = shapely.union_all(shapes)
        return union

    def _regions(self, margin: float) -> tuple[_Region, ...]:
        f = self.fence
        if not f.enabled:
            return ()
        out = []
        if f.fence_type & CIRCLE:
            r = f.radius_m - margin
            label = f"the FENCE_RADIUS circle ({f.radius_m:g} m about home)"
            circle = _circle_polygon(0, 0, r, outside=False)
            out.append(_Region(label, True, False, (0.0, 0.0, r), circle))
        if f.fence_type & POLYGON:
            for k, zone in enumerate(f.zones):
                label = _zone_label(k, zone)
                grow = -margin if zone.inclusion else margin
                if isinstance(zone, CircleZone | CircleZoneEnu):
                    e, n = self._en(zone)[0]
                    r = zone.radius_m + grow
                    poly = _circle_polygon(e, n, r, outside=not zone.inclusion)
                    out.append(_Region(label, zone.inclusion, True, (e, n, r), poly))
                else:
                    shape: BaseGeometry = Polygon(self._en(zone))
                    if grow:
                        shape = shape.buffer(grow, quad_segs=_QUAD_SEGS)
                    out.append(_Region(label, zone.inclusion, True, None, shape))
        return tuple(out)

    def _en(self, zone: Zone) -> list[tuple[float, float]]:
        if isinstance(zone, CircleZoneEnu):
            return [(zone.east_m, zone.north_m)]
        if isinstance(zone, PolygonZoneEnu):
            return list(zone.vertices_en_m)
        if isinstance(zone, CircleZone):
            lat, lon = np.array([zone.lat_deg]), np.array([zone.lon_deg])
        else:
            lat, lon = (np.array(c) for c in zip(*zone.vertices_deg, strict=True))
        enu = geodetic_to_enu(lat, lon, np.full(lat.shape, self.home.alt_m), self.home)
        return [(float(e), float(n)) for e, n in enu[:, :2]]

    # -- points ----------------------------------------------------------------------------

    def _altitude_limits(self, margin: float) -> tuple[float, float]:
        f = self.fence
        if not f.enabled:
            return -math.inf, math.inf
        low = f.alt_min_m + margin if f.fence_type & ALT_MIN else -math.inf
        high = f.alt_max_m - margin if f.fence_type & ALT_MAX else math.inf
        return low, high

    def _ok(self, points_enu_m: Any, regions: tuple[_Region, ...], margin: float) -> np.ndarray:
        p = np.asarray(points_enu_m, dtype=float).reshape(-1, 3)
        low, high = self._altitude_limits(margin)
        ok = (p[:, 2] >= low) & (p[:, 2] <= high)
        inside_any = np.zeros(len(p), dtype=bool)
        union_zones = False
        for region in regions:
            allowed = region.ok_xy(p[:, 0], p[:, 1])
            if self.fence.inclusion_union and region.inclusion and region.is_zone:
                inside_any |= allowed
                union_zones = True
            else:
                ok &= allowed
        return ok & inside_any if union_zones else ok

    def inside(self, points_enu_m: Any) -> np.ndarray:
        """Which points (N, 3), ENU m from home, are inside the fence (boundary included)."""
        return self._ok(points_enu_m, self._hard, 0.0)

    def _why(self, point: np.ndarray, regions: tuple[_Region, ...], margin: float) -> str | None:
        f = self.fence
        low, high = self._altitude_limits(margin)
        keep = f" with its {margin:g} m margin" if margin else ""
        if point[2] > high:
            return f"above FENCE_ALT_MAX {f.alt_max_m:g} m{keep} at {point[2]:.1f} m"
        if point[2] < low:
            return f"below FENCE_ALT_MIN {f.alt_min_m:g} m{keep} at {point[2]:.1f} m"
        x, y = np.array([point[0]]), np.array([point[1]])
        union = []
        for region in regions:
            allowed = bool(region.ok_xy(x, y)[0])
            if f.inclusion_union and region.inclusion and region.is_zone:
                union.append((region.label, allowed))
            elif not allowed:
                side = "outside" if region.inclusion else "inside"
                return f"{side} {region.label}{keep}"
        if union and not any(a for _, a in union):
            return f"outside every inclusion zone ({', '.join(n for n, _ in union)}){keep}"
        return None

    def breach(self, point_enu_m: Any) -> str | None:
        """What the point breaches (the altitude limit or the zone), or None if inside."""
        return self._why(np.asarray(point_enu_m, dtype=float).reshape(3), self._hard, 0.0)

    def check_goal(self, goal_enu_m: Any) -> None:
        """FenceError unless the goal is inside, keeping the margin."""
        g = np.asarray(goal_enu_m, dtype=float).reshape(3)
        why = self._why(g, self._safe, self.fence.margin_m)
        if why is not None:
            raise FenceError(
                f"the goal {np.round(g, 1).tolist()} (ENU m from home) is outside the fence: {why}"
            )

    def _leg_why(self, a: np.ndarray, b: np.ndarray, hard: bool) -> str | None:
        regions, union = (self._hard, self._union_hard) if hard else (self._safe, self._union_safe)
        margin = 0.0 if hard else self.fence.margin_m
        keep = f" with its {margin:g} m margin" if margin else ""
        for region in regions:
            if union is not None and region.inclusion and region.is_zone:
                continue
            if not region.ok_leg(a, b):
                verb = "leaves" if region.inclusion else "crosses"
                return f"{verb} {region.label}{keep}"
        leg = LineString([a, b]) if (a != b).any() else Point(a)
        if union is not None and not union.covers(leg):
            return f"leaves the union of the inclusion zones{keep}"
        return None

    def check_path(self, points_enu_m: Any, *, start_enu_m: Any = None) -> None:
        """FenceError naming the first waypoint or leg that leaves the fence (margin kept).

        ``points_enu_m`` (K, 3) is the polyline: leg k joins waypoint k-1 to
        waypoint k. Altitude varies linearly along a leg, so its ends decide it;
        zones are tested along the whole segment. ``start_enu_m``, where the
        swarm is now, adds "leg 0" from it to waypoint 0; the start and that
        leg need only be inside the fence itself, not its margin, so a swarm
        held near an edge can still be sent back inwards.
        """
        p = np.asarray(points_enu_m, dtype=float).reshape(-1, 3)
        margin = self.fence.margin_m
        if start_enu_m is not None:
            s = np.asarray(start_enu_m, dtype=float).reshape(3)
            why = self._why(s, self._hard, 0.0)
            if why is not None:
                raise FenceError(
                    f"the start {np.round(s, 1).tolist()} (ENU m from home) is outside "
                    f"the fence: {why}"
                )
        for k in range(len(p)):
            why = self._why(p[k], self._safe, margin)
            if why is not None:
                raise FenceError(
                    f"waypoint {k} {np.round(p[k], 1).tolist()} (ENU m from home) is outside "
                    f"the fence: {why}"
                )
            if k == 0 and start_enu_m is None:
                continue
            if k == 0:
                leg, why = (
                    "leg 0 (from the start to waypoint 0)",
                    self._leg_why(s[:2], p[0, :2], True),
                )
            else:
                leg = f"leg {k} (from waypoint {k - 1} to {k})"
                why = self._leg_why(p[k - 1, :2], p[k, :2], False)
            if why is not None:
                raise FenceError(f"{leg} {why}")

    def check_obstacles(self, obstacles: ObstacleSet) -> None:
        """FenceError naming the first obstacle whose footprint or base lies outside.

        An obstacle taller than the fence (a mast) is still inside; so is one
        in or near an exclusion zone (nobody flies there anyway). The footprint
        must lie within the FENCE_RADIUS circle and the inclusion zones.
        """
        f = self.fence
        keep_ins = [r for r in self._hard if r.inclusion]
        union = f.inclusion_union and any(r.is_zone for r in keep_ins)
        for k, shape in enumerate(obstacles.shapes):
            circle, foot, base = _footprint(shape)
            what = f"obstacle {k} ({type(shape).__name__.lower()})"
            if f.enabled and f.fence_type & ALT_MAX and base > f.alt_max_m:
                raise FenceError(f"{what} lies above the fence ({f.describe()})")
            inside_union = False
            for region in keep_ins:
                if circle is not None and region.circle is not None:
                    (e, n, r), (ce, cn, cr) = circle, region.circle
                    fits = math.hypot(e - ce, n - cn) + r <= cr
                else:
                    fits = bool(region.shape.covers(foot))
                if union and region.is_zone:
                    inside_union |= fits
                elif not fits:
                    raise FenceError(f"{what} lies outside {region.label} ({f.describe()})")
            if union and not inside_union:
                raise FenceError(f"{what} lies outside every inclusion zone ({f.describe()})")

    # -- for a planner -----------------------------------------------------------------------

    @property
    def keep_in(self) -> BaseGeometry | None:
        """Where the swarm may be, margin kept, as one (multi)polygon; None if unbounded."""
        parts = [r.shape for r in self._safe if r.inclusion and not r.is_zone]
        if self._union_safe is not None:
            parts.append(self._union_safe)
        else:
            parts += [r.shape for r in self._safe if r.inclusion and r.is_zone]
        if not parts:
            return None
        area: BaseGeometry = shapely.intersection_all(parts)
        return area

    @property
    def keep_out(self) -> list[BaseGeometry]:
        """The exclusion zones, margin kept, as polygons (circles circumscribed)."""
        return [r.shape for r in self._safe if not r.inclusion]

    def describe(self) -> str:
        return self.fence.describe()

    def walls(self, points_enu_m: Any) -> Walls:
        """For each point (N, 3), the planes of the fence (its margin kept) nearest it, as the
        safety filter takes them (:class:`swarm_core.barriers.Walls`): a vehicle about to
        leave is pushed back, not only held. Each zone gives the plane tangent to it at the
        boundary point nearest the vehicle (a circle: its radius' normal), with its normal
        into the allowed side; the ceiling and the floor (when enforced) give theirs."""
        p = np.asarray(points_enu_m, dtype=float).reshape(-1, 3)
        r = len(p)
        normals: list[np.ndarray] = []
        offsets: list[np.ndarray] = []
        masks: list[np.ndarray] = []
        low, high = self._altitude_limits(self.fence.margin_m)
        for limit, up in ((high, -1.0), (low, 1.0)):
            if math.isfinite(limit):
                normals.append(np.broadcast_to([0.0, 0.0, up], (r, 3)))
                offsets.append(np.full(r, up * limit))
                masks.append(np.ones(r, dtype=bool))
        xy = p[:, :2]
        for region in self._safe:
            if region.circle is not None:
                e, n, radius = region.circle
                c = np.array([e, n])
                away = xy - c
                dist = np.hypot(away[:, 0], away[:, 1])
                u = np.where(dist[:, None] > 0, away / np.maximum(dist, 1e-12)[:, None], [1.0, 0.0])
                sign = -1.0 if region.inclusion else 1.0
                nrm = sign * u
                off = nrm @ c + (-radius if region.inclusion else radius)
                ok = dist > 0
            else:
                pts = shapely.points(xy)
                lines = shapely.shortest_line(region.shape.boundary, pts)
                q = shapely.get_coordinates(shapely.get_point(lines, 0))
                inside = np.asarray(shapely.contains_xy(region.shape, xy[:, 0], xy[:, 1]))
                v = xy - q
                dist = np.hypot(v[:, 0], v[:, 1])
                u = v / np.maximum(dist, 1e-12)[:, None]
                allowed_here = inside if region.inclusion else ~inside
                nrm = np.where(allowed_here[:, None], u, -u)
                off = np.einsum("rj,rj->r", nrm, q)
                ok = dist > 0
            normals.append(np.column_stack([nrm, np.zeros(r)]))
            offsets.append(off)
            masks.append(ok)
        if not normals:
            return Walls(np.zeros((r, 0, 3)), np.zeros((r, 0)), np.zeros((r, 0), dtype=bool))
        return Walls(np.stack(normals, axis=1), np.stack(offsets, axis=1), np.stack(masks, axis=1))

    def outline(self) -> dict[str, Any]:
        """The fence to draw (the console's map): each zone as a circle (east, north,
        radius) or a polygon's vertices, ENU m, with its label and kind; the altitudes."""
        zones: list[dict[str, Any]] = []
        for r in self._hard:
            zone: dict[str, Any] = {"label": r.label, "inclusion": r.inclusion}
            if r.circle is not None:
                zone["circle_en_m"] = list(r.circle)
            else:
                zone["polygon_en_m"] = [list(p) for p in r.shape.exterior.coords]
            zones.append(zone)
        low, high = self._altitude_limits(0.0)
        return {
            "zones": zones,
            "alt_min_m": low if math.isfinite(low) else None,
            "alt_max_m": high if math.isfinite(high) else None,
            "describe": self.describe(),
        }

    def to_geodetic(self, points_enu_m: Any) -> np.ndarray:
        """(lat_deg, lon_deg, alt above home m) of ENU points (N, 3): for messages and maps."""
        p = np.asarray(points_enu_m, dtype=float).reshape(-1, 3)
        lat, lon, _ = enu_to_geodetic(np.column_stack([p[:, :2], np.zeros(len(p))]), self.home)
        return np.column_stack([lat, lon, p[:, 2]])
