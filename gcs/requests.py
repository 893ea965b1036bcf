"""What the service is asked to fly, and why it may refuse: the request and its errors.

Checked in the caller's thread before anything reaches the ground-station
loop, so a refusal is an HTTP error naming what is wrong, never a mission
that fails later. What is accepted reaches the loop as typed work
(:class:`StartWork`, :class:`AbortWork`) on its queue.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gcs.errors import GcsError
from gcs.fence import Fence
from swarm_core import ObstacleSet, SwarmParams
from swarm_core.path import PathSpec


class ConflictError(GcsError):
    """The request collides with the fleet's state: vehicles held, none free, no home yet."""


class NotFoundError(GcsError, LookupError):
    """No such mission or vehicle."""


class RequestError(GcsError, ValueError):
    """A mission request that cannot be flown as given; the message names what is wrong."""


@dataclass(frozen=True)
class MissionRequest:
    """What a mission needs, in the service's mission frame (ENU from the swarm's home)."""

    goal_enu_m: np.ndarray
    """B; a path's last waypoint."""
    params: SwarmParams
    obstacles: ObstacleSet = field(default_factory=ObstacleSet)
    vehicles: tuple[int, ...] | None = None
    """Sysids; None: every ready vehicle not held by another mission."""
    on_arrival: str = "hold"
    altitude_m: float = 10.0
    name: str = ""
    record: dict = field(default_factory=dict)
    """The request as the client sent it (kept in the history)."""
    path: PathSpec | None = None
    """A path mission's waypoints in the mission frame; None: A to B."""
    planned: str = ""
    """Why the path was planned around the obstacles (empty: asked for, or none)."""
    fence: Fence | None = None
    """A fence that comes with the mission (a plan's geoFence): checked instead of the
    service's, and the service's from the moment the mission is accepted."""
    notes: tuple[str, ...] = ()
    """Said in the mission's events when it starts (e.g. speeds capped)."""


def choose_vehicles(
    asked: tuple[int, ...] | None, snapshot: dict[int, dict], held: dict[int, str]
) -> list[int]:
    """The vehicle ids a mission gets: those asked for, or every ready free one.

    ``snapshot`` is the fleet by id (service rows), ``held`` maps the ids of
    vehicles in live missions to those missions. RequestError for unknown
    ids, ConflictError for held ones or when none is free.
    """
    if asked is None:
        chosen = sorted(
            s for s, v in snapshot.items() if v["ready"] and not v["lost"] and s not in held
        )
        if not chosen:
            raise ConflictError("no ready vehicle is free for a mission")
        return chosen
    unknown = sorted(set(asked) - set(snapshot))
    if unknown:
        raise RequestError(f"unknown vehicles: {unknown}")
    busy = sorted(s for s in asked if s in held)
    if busy:
        who = sorted({held[s] for s in busy})
        raise ConflictError(f"vehicles {busy} are held by mission(s) {who}")
    return sorted(set(asked))


@dataclass(frozen=True)
class StartWork:
    """Work for the service's loop: fly this accepted mission with these vehicles."""

    mission_id: str
    req: MissionRequest
    vehicle_ids: list[int]


@dataclass(frozen=True)
class AbortWork:
    """Work for the service's loop: abort this mission (if it is still live)."""

    mission_id: str
    reason: str
