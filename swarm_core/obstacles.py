"""Obstacles with real extent, and the distance from agents to their surfaces.

The paper models threats as points (section IV); its recommendation 3 asks for
obstacles with real distances. Each shape here reports, for every agent, the
signed distance to its surface (negative inside) and the unit vector pointing
from the nearest surface point towards the agent (the outward normal when the
agent is inside). The avoidance laws use that point in place of the paper's
r_obs, so a point threat is simply a sphere of radius 0 and behaves exactly as
in the paper.

Shapes, all in the mission frame (ENU, z up, metres):

- :class:`Sphere`: centre and radius (radius 0 is the paper's point threat);
- :class:`Cylinder`: vertical, for pylons, masts and buildings;
- :class:`Box`: axis-aligned, for walls and blocks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_core import _validate as v
from swarm_core.errors import ParameterError

_UP = np.array([0.0, 0.0, 1.0])
_EAST = np.array([1.0, 0.0, 0.0])

_Geometry = Callable[..., tuple[np.ndarray, np.ndarray]]
"""One shape kind's (distance (N, M), away (N, M, 3)) from positions and its packed arrays."""


@dataclass(frozen=True, slots=True)
class Sphere:
    """A ball; radius 0 is a point threat as in the paper."""

    centre_enu_m: np.ndarray
    """Centre in the mission frame, m."""
    radius_m: float = 0.0
    """Radius, m (>= 0)."""

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "centre_enu_m", v.vector3("Sphere", "centre_enu_m", self.centre_enu_m)
        )
        object.__setattr__(self, "radius_m", v.non_negative("Sphere", "radius_m", self.radius_m))


@dataclass(frozen=True, slots=True)
class Cylinder:
    """A vertical cylinder standing between two altitudes."""

    centre_en_m: tuple[float, float]
    """Axis position (east, north), m."""
    radius_m: float
    """Radius, m (> 0)."""
    z_min_m: float = 0.0
    """Bottom altitude in the mission frame, m."""
    z_max_m: float = 100.0
    """Top altitude in the mission frame, m (> z_min_m)."""

    def __post_init__(self) -> None:
        en = np.array(self.centre_en_m, dtype=float)
        if en.shape != (2,) or not np.all(np.isfinite(en)):
            raise ParameterError("Cylinder.centre_en_m must be two finite numbers (east, north)")
        object.__setattr__(self, "centre_en_m", (float(en[0]), float(en[1])))
        object.__setattr__(self, "radius_m", v.positive("Cylinder", "radius_m", self.radius_m))
        lo = v.finite("Cylinder", "z_min_m", self.z_min_m)
        hi = v.finite("Cylinder", "z_max_m", self.z_max_m)
        if hi <= lo:
            raise ParameterError(f"Cylinder.z_max_m must exceed z_min_m (got {hi} <= {lo})")
        object.__setattr__(self, "z_min_m", lo)
        object.__setattr__(self, "z_max_m", hi)


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned box given by its two opposite corners."""

    min_enu_m: np.ndarray
    """Corner with the smallest coordinates, m."""
    max_enu_m: np.ndarray
    """Corner with the largest coordinates, m (each > the min corner's)."""

    def __post_init__(self) -> None:
        lo = v.vector3("Box", "min_enu_m", self.min_enu_m)
        hi = v.vector3("Box", "max_enu_m", self.max_enu_m)
        if np.any(hi <= lo):
            raise ParameterError(
                f"Box.max_enu_m must exceed min_enu_m on every axis (got {hi.tolist()} "
                f"and {lo.tolist()})"
            )
        object.__setattr__(self, "min_enu_m", lo)
        object.__setattr__(self, "max_enu_m", hi)


Shape = Sphere | Cylinder | Box


@dataclass(frozen=True, slots=True)
class ObstacleSet:
    """Obstacles packed into arrays per shape kind, in the order they were given."""

    shapes: tuple[Shape, ...] = ()
    """The obstacles as given; column j of every result belongs to shapes[j]."""
    _packed: tuple[tuple[np.ndarray, _Geometry, tuple[np.ndarray, ...]], ...] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        shapes = tuple(self.shapes)
        for i, s in enumerate(shapes):
            if not isinstance(s, Sphere | Cylinder | Box):
                raise ParameterError(f"ObstacleSet.shapes[{i}] is not a Sphere, Cylinder or Box")
        object.__setattr__(self, "shapes", shapes)
        packed = []
        # Each kind's packer takes only its own shapes; the isinstance filter guarantees it,
        # which a checker cannot follow through the loop, hence the loose callable type.
        kinds: tuple[tuple[type, Callable[[list[Any]], tuple[np.ndarray, ...]], object], ...] = (
            (Sphere, _pack_spheres, _sphere_geometry),
            (Cylinder, _pack_cylinders, _cylinder_geometry),
            (Box, _pack_boxes, _box_geometry),
        )
        for kind, pack, fn in kinds:
            cols = np.array([j for j, s in enumerate(shapes) if isinstance(s, kind)], dtype=int)
            if cols.size:
                packed.append((cols, fn, pack([shapes[j] for j in cols])))
        object.__setattr__(self, "_packed", tuple(packed))

    def __len__(self) -> int:
        return len(self.shapes)


def _pack_spheres(spheres: list[Sphere]) -> tuple[np.ndarray, ...]:
    return np.array([s.centre_enu_m for s in spheres]), np.array([s.radius_m for s in spheres])


def _pack_cylinders(cyls: list[Cylinder]) -> tuple[np.ndarray, ...]:
    return (
        np.array([c.centre_en_m for c in cyls]),
        np.array([c.radius_m for c in cyls]),
        np.array([c.z_min_m for c in cyls]),
        np.array([c.z_max_m for c in cyls]),
    )


def _pack_boxes(boxes: list[Box]) -> tuple[np.ndarray, ...]:
    return np.array([b.min_enu_m for b in boxes]), np.array([b.max_enu_m for b in boxes])


def _sphere_geometry(
    pos: np.ndarray, centres: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    rel = pos[:, None, :] - centres[None, :, :]
    rho = np.linalg.norm(rel, axis=2)
    at_centre = rho == 0.0
    away = np.where(at_centre[..., None], _UP, rel / np.where(at_centre, 1.0, rho)[..., None])
    return rho - radii[None, :], away


def _cylinder_geometry(
    pos: np.ndarray, axis: np.ndarray, radii: np.ndarray, z_lo: np.ndarray, z_hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    h = pos[:, None, :2] - axis[None, :, :]
    rho = np.linalg.norm(h, axis=2)
    on_axis = rho == 0.0
    radial = np.where(on_axis[..., None], _EAST[:2], h / np.where(on_axis, 1.0, rho)[..., None])
    z = pos[:, None, 2]
    # Outside gaps measured directly (not as agent minus nearest point, whose
    # rounding would call interior points "outside" by 1e-16 m).
    gap_r = np.maximum(rho - radii[None, :], 0.0)
    gap_z = np.maximum(np.maximum(z_lo[None, :] - z, z - z_hi[None, :]), 0.0)
    dz = np.where(z > z_hi[None, :], gap_z, -gap_z)
    dist_out = np.hypot(gap_r, gap_z)
    outside = dist_out > 0.0
    rel = np.concatenate([radial * gap_r[..., None], dz[..., None]], axis=2)
    away_out = rel / np.where(outside, dist_out, 1.0)[..., None]
    # Inside: the nearest of side, top and bottom faces sets depth and direction.
    depths = np.stack([radii[None, :] - rho, z_hi[None, :] - z, z - z_lo[None, :]], axis=2)
    face = np.argmin(depths, axis=2)
    depth = np.take_along_axis(depths, face[..., None], axis=2)[..., 0]
    radial3 = np.concatenate([radial, np.zeros((*radial.shape[:2], 1))], axis=2)
    away_in = np.where((face == 0)[..., None], radial3, np.where((face == 1)[..., None], _UP, -_UP))
    dist = np.where(outside, dist_out, -depth)
    away = np.where(outside[..., None], away_out, away_in)
    return dist, away


def _box_geometry(pos: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = pos[:, None, :]
    rel = p - np.clip(p, lo[None], hi[None])
    dist_out = np.linalg.norm(rel, axis=2)
    outside = dist_out > 0.0
    away_out = rel / np.where(outside, dist_out, 1.0)[..., None]
    depths = np.concatenate([p - lo[None], hi[None] - p], axis=2)  # -x,-y,-z,+x,+y,+z faces
    face = np.argmin(depths, axis=2)
    depth = np.take_along_axis(depths, face[..., None], axis=2)[..., 0]
    normals = np.concatenate([-np.eye(3), np.eye(3)])
    dist = np.where(outside, dist_out, -depth)
    away = np.where(outside[..., None], away_out, normals[face])
    return dist, away


def surface_geometry(
    pos_enu_m: np.ndarray, obstacles: ObstacleSet
) -> tuple[np.ndarray, np.ndarray]:
    """Signed surface distance (N, M), m, and unit vectors away from the surface (N, M, 3).

    Column j belongs to ``obstacles.shapes[j]``. The distance is negative inside an
    obstacle; the vector then points out through the nearest face. An agent exactly
    at a sphere's centre is pushed up, one on a cylinder's axis east: arbitrary but
    fixed, so results never depend on rounding.
    """
    pos = np.asarray(pos_enu_m, dtype=float)
    n, m = pos.shape[0], len(obstacles)
    dist = np.empty((n, m))
    away = np.empty((n, m, 3))
    for cols, fn, arrays in obstacles._packed:
        d, a = fn(pos, *arrays)
        dist[:, cols] = d
        away[:, cols] = a
    return dist, away
