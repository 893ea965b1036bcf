"""The geofence: a vertical cylinder or a box around home, in the mission frame (ENU, m).

Pure geometry. A mission whose goal or obstacles reach outside is refused
before it starts; a vehicle found outside while flying aborts its mission
to a hold (the ground station does that, not this module).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gcs.errors import GcsError
from swarm_core import Box, Cylinder, ObstacleSet, Sphere

if TYPE_CHECKING:
    from gcs.fence import Fence


class GeofenceError(GcsError, ValueError):
    """A geofence setting is invalid, or something lies outside the fence; says what."""


@dataclass(frozen=True, slots=True)
class Geofence:
    """Where the swarm may go: ``shape`` "cylinder" (radius about home) or "box" (half-sizes)."""

    shape: str = "cylinder"
    radius_m: float = 500.0
    """Cylinder: horizontal distance from home allowed, m."""
    half_east_m: float = 500.0
    """Box: half-size along east, m."""
    half_north_m: float = 500.0
    """Box: half-size along north, m."""
    max_alt_m: float = 120.0
    """Highest altitude above home allowed, m."""
    min_alt_m: float = -10.0
    """Lowest altitude above home allowed, m. ArduPilot's FENCE_ALT_MIN default: a vehicle
    resting on the ground (a few cm under home in its estimate) or on lower terrain is inside."""

    def __post_init__(self) -> None:
        if self.shape not in ("cylinder", "box"):
            raise GeofenceError(f"geofence shape must be cylinder or box, got {self.shape!r}")
        for name in ("radius_m", "half_east_m", "half_north_m", "max_alt_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise GeofenceError(f"geofence {name} must be a finite number > 0, got {value}")
        low = self.min_alt_m
        if not (isinstance(low, int | float) and math.isfinite(low) and low < self.max_alt_m):
            raise GeofenceError(
                f"geofence min_alt_m must be a finite number below max_alt_m, got {low}"
            )

    def inside(self, points_enu_m) -> np.ndarray:
        """Which points (N, 3) are inside the fence (boundary included)."""
        p = np.asarray(points_enu_m, dtype=float).reshape(-1, 3)
        up = (p[:, 2] >= self.min_alt_m) & (p[:, 2] <= self.max_alt_m)
        if self.shape == "cylinder":
            flat = np.hypot(p[:, 0], p[:, 1]) <= self.radius_m
        else:
            flat = (np.abs(p[:, 0]) <= self.half_east_m) & (np.abs(p[:, 1]) <= self.half_north_m)
        return up & flat

    def check_goal(self, goal_enu_m) -> None:
        """GeofenceError unless the goal is inside."""
        if not self.inside(goal_enu_m)[0]:
            raise GeofenceError(
                f"the goal {np.round(np.asarray(goal_enu_m, dtype=float), 1).tolist()} "
                f"(ENU m from home) is outside the geofence ({self.describe()})"
            )

    def check_obstacles(self, obstacles: ObstacleSet) -> None:
        """GeofenceError naming the first obstacle whose footprint or base lies outside.

        An obstacle taller than the fence (a mast) is still inside: its height is
        clipped to the fence's, and what lies below ground does not count.
        """
        for k, shape in enumerate(obstacles.shapes):
            pts = _extent(shape)
            base_inside = pts[:, 2].min() <= self.max_alt_m
            pts[:, 2] = np.clip(pts[:, 2], 0.0, self.max_alt_m)
            if not (base_inside and self.inside(pts).all()):
                raise GeofenceError(
                    f"obstacle {k} ({type(shape).__name__.lower()}) lies outside the "
                    f"geofence ({self.describe()})"
                )

    def to_fence(self) -> Fence:
        """The same fence in ArduPilot's model (:class:`gcs.fence.Fence`), which the
        service enforces: the same answers for every point."""
        from gcs.fence import Fence

        if self.shape == "cylinder":
            return Fence.cylinder(self.radius_m, self.max_alt_m, self.min_alt_m)
        return Fence.box(self.half_east_m, self.half_north_m, self.max_alt_m, self.min_alt_m)

    def describe(self) -> str:
        heights = f"{self.min_alt_m:g} to {self.max_alt_m:g} m up"
        if self.shape == "cylinder":
            return f"cylinder of radius {self.radius_m:g} m, {heights}"
        return f"box of +-{self.half_east_m:g} m east, +-{self.half_north_m:g} m north, {heights}"


def _extent(shape) -> np.ndarray:
    """The corners of the shape's bounding box, (8, 3), m."""
    if isinstance(shape, Sphere):
        c, r = np.asarray(shape.centre_enu_m, dtype=float), float(shape.radius_m)
        lo, hi = c - r, c + r
    elif isinstance(shape, Cylinder):
        (e, n), r = shape.centre_en_m, float(shape.radius_m)
        lo = np.array([e - r, n - r, shape.z_min_m])
        hi = np.array([e + r, n + r, shape.z_max_m])
    elif isinstance(shape, Box):
        lo, hi = np.asarray(shape.min_enu_m, dtype=float), np.asarray(shape.max_enu_m, dtype=float)
    else:
        raise GeofenceError(f"unknown obstacle shape {type(shape).__name__}")
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
