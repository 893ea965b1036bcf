"""Builders of Foxglove's well-known messages, as plain dicts ready for JSON.

Pure functions of arrays: no I/O, no clock. Every message validates against
the official schema of its type (tests check each one), which is what lets
Foxglove's 3D, map, plot and log panels show our topics without any set-up.
Frames: everything is in the ``world`` frame, ENU, metres; orientations are
quaternions [w, x, y, z] in our arrays and {x, y, z, w} objects in the
messages. Times are integer nanoseconds in, ``{sec, nsec}`` out.
"""

from __future__ import annotations

import numpy as np

from swarm_core import Box, Cylinder, Sphere
from swarm_core.frames import quat_x_to

WORLD = "world"
"""The one frame of the mission (ENU)."""

LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 1, 2, 3, 4, 5
"""foxglove.LogLevel values."""

_PALETTE = (
    (0.12, 0.47, 0.71),
    (1.00, 0.50, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.50, 0.50, 0.50),
    (0.74, 0.74, 0.13),
    (0.09, 0.75, 0.81),
)
_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def stamp(t_ns: int) -> dict:
    """A foxglove Timestamp from integer nanoseconds."""
    t_ns = int(t_ns)
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def vehicle_color(index: int, alpha: float = 1.0) -> dict:
    """A stable colour per vehicle row, the same in every panel and figure."""
    r, g, b = _PALETTE[index % len(_PALETTE)]
    return {"r": r, "g": g, "b": b, "a": alpha}


def _vec(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(q_wxyz) -> dict:
    return {
        "x": float(q_wxyz[1]),
        "y": float(q_wxyz[2]),
        "z": float(q_wxyz[3]),
        "w": float(q_wxyz[0]),
    }


def _pose(pos, q_wxyz=None) -> dict:
    return {"position": _vec(pos), "orientation": _IDENTITY if q_wxyz is None else _quat(q_wxyz)}


def vehicle_frame(sysid: int) -> str:
    """Frame id of a vehicle's body (FLU), child of ``world``."""
    return f"vehicle_{int(sysid)}"


def poses_in_frame(t_ns: int, pos_enu_m: np.ndarray, quat_wxyz: np.ndarray) -> dict:
    """foxglove.PosesInFrame: every vehicle's pose, in row order."""
    return {
        "timestamp": stamp(t_ns),
        "frame_id": WORLD,
        "poses": [_pose(p, q) for p, q in zip(pos_enu_m, quat_wxyz, strict=True)],
    }


def frame_transforms(t_ns: int, ids, pos_enu_m: np.ndarray, quat_wxyz: np.ndarray) -> dict:
    """foxglove.FrameTransforms: world -> vehicle_<sysid> per vehicle, so panels can follow one."""
    ts = stamp(t_ns)
    return {
        "transforms": [
            {
                "timestamp": ts,
                "parent_frame_id": WORLD,
                "child_frame_id": vehicle_frame(i),
                "translation": _vec(p),
                "rotation": _quat(q),
            }
            for i, p, q in zip(ids, pos_enu_m, quat_wxyz, strict=True)
        ]
    }


def location_fix(t_ns: int, sysid: int, lat_deg: float, lon_deg: float, alt_m: float) -> dict:
    """foxglove.LocationFix of one vehicle (altitude above the WGS84 ellipsoid, m)."""
    return {
        "timestamp": stamp(t_ns),
        "frame_id": vehicle_frame(sysid),
        "latitude": float(lat_deg),
        "longitude": float(lon_deg),
        "altitude": float(alt_m),
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
    }


def log(t_ns: int, level: int, message: str, name: str = "swarm") -> dict:
    """foxglove.Log: one event (mission start, join, loss, arrival, abort, error)."""
    return {
        "timestamp": stamp(t_ns),
        "level": int(level),
        "message": str(message),
        "name": name,
        "file": "",
        "line": 0,
    }


def _entity(t_ns: int, entity_id: str, **primitives) -> dict:
    entity = {
        "timestamp": stamp(t_ns),
        "frame_id": WORLD,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for kind in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        entity[kind] = primitives.get(kind, [])
    return entity


def _obstacle_primitives(shapes, color: dict) -> dict:
    """Each obstacle in its real shape and size; a point threat as a small marker ball."""
    spheres, cylinders, cubes = [], [], []
    for s in shapes:
        if isinstance(s, Sphere):
            d = max(2.0 * s.radius_m, 0.5)
            spheres.append({"pose": _pose(s.centre_enu_m), "size": _vec((d, d, d)), "color": color})
        elif isinstance(s, Cylinder):
            h = s.z_max_m - s.z_min_m
            centre = (s.centre_en_m[0], s.centre_en_m[1], 0.5 * (s.z_min_m + s.z_max_m))
            d = 2.0 * s.radius_m
            cylinders.append(
                {
                    "pose": _pose(centre),
                    "size": _vec((d, d, h)),
                    "bottom_scale": 1.0,
                    "top_scale": 1.0,
                    "color": color,
                }
            )
        elif isinstance(s, Box):
            lo, hi = s.min_enu_m, s.max_enu_m
            cubes.append({"pose": _pose(0.5 * (lo + hi)), "size": _vec(hi - lo), "color": color})
    return {"spheres": spheres, "cylinders": cylinders, "cubes": cubes}


def scene_update(
    t_ns: int,
    pos_enu_m: np.ndarray,
    cmd_enu_mps: np.ndarray,
    links: np.ndarray,
    obstacles,
    goal_enu_m: np.ndarray,
    *,
    vehicle_diameter_m: float = 1.0,
    path_enu_m: np.ndarray | None = None,
    reference_enu_m: np.ndarray | None = None,
) -> dict:
    """foxglove.SceneUpdate: vehicles, command arrows, neighbour links, obstacles and the goal.

    ``links`` (P, 2) are row pairs that hear each other (only those are drawn).
    A path mission adds its rounded path (``path_enu_m``, (M, 3), a line strip) and
    the reference the swarm centre follows now (``reference_enu_m``, a small ball).
    Entities are replaced by id on every update, so the static ones (obstacles,
    goal) survive a seek in the player.
    """
    n = pos_enu_m.shape[0]
    size = _vec((vehicle_diameter_m,) * 3)
    spheres = [
        {"pose": _pose(pos_enu_m[i]), "size": size, "color": vehicle_color(i)} for i in range(n)
    ]
    speed = np.linalg.norm(cmd_enu_mps, axis=1)
    quats = quat_x_to(cmd_enu_mps)
    arrows = [
        {
            "pose": _pose(pos_enu_m[i], quats[i]),
            "shaft_length": float(speed[i]),
            "shaft_diameter": 0.15,
            "head_length": 0.5,
            "head_diameter": 0.4,
            "color": vehicle_color(i, 0.8),
        }
        for i in range(n)
        if speed[i] > 1e-6
    ]
    points = [_vec(pos_enu_m[k]) for pair in np.asarray(links).reshape(-1, 2) for k in pair]
    line = {
        "type": 2,  # LINE_LIST: one segment per pair
        "pose": _pose((0.0, 0.0, 0.0)),
        "thickness": 0.05,
        "scale_invariant": False,
        "points": points,
        "color": {"r": 0.6, "g": 0.6, "b": 0.6, "a": 0.8},
        "colors": [],
        "indices": [],
    }
    goal_color = {"r": 0.1, "g": 0.8, "b": 0.2, "a": 0.6}
    goal = {"pose": _pose(goal_enu_m), "size": _vec((1.5, 1.5, 1.5)), "color": goal_color}
    obstacle_color = {"r": 0.3, "g": 0.3, "b": 0.3, "a": 0.7}
    entities = [
        _entity(t_ns, "vehicles", spheres=spheres),
        _entity(t_ns, "commands", arrows=arrows),
        _entity(t_ns, "links", lines=[line] if points else []),
        _entity(t_ns, "goal", cubes=[goal]),
        _entity(t_ns, "obstacles", **_obstacle_primitives(obstacles, obstacle_color)),
    ]
    if path_enu_m is not None:
        strip = {
            **line,
            "type": 0,  # LINE_STRIP: the path as flown by the reference
            "thickness": 0.2,
            "points": [_vec(p) for p in np.asarray(path_enu_m, dtype=float)],
            "color": {"r": 0.1, "g": 0.6, "b": 0.9, "a": 0.8},
        }
        entities.append(_entity(t_ns, "path", lines=[strip]))
    if reference_enu_m is not None:
        ball = {
            "pose": _pose(reference_enu_m),
            "size": _vec((0.8, 0.8, 0.8)),
            "color": {"r": 0.1, "g": 0.6, "b": 0.9, "a": 0.9},
        }
        entities.append(_entity(t_ns, "reference", spheres=[ball]))
    return {"deletions": [], "entities": entities}
