"""When a mission needs the planner, and the path it then flies (recommendation 3).

The potential field brings a swarm home past small obstacles by itself (the
paper's Case IV); behind a wall, in a trap or outside a ring it stops in a local
minimum. :func:`route` asks :func:`swarm_core.planner.blocking_reason` which case a
mission is in and, when the field needs help, turns
:func:`~swarm_core.planner.plan_path`'s turning points into a :class:`PathSpec` to
fly. :class:`StallWatch` notices a swarm that stopped far from its goal anyway
(a trap the rule did not foresee, obstacles that moved in), so the caller can plan
again from where it is. Both the offline runner and the ground station use these,
so a scenario flies the same route offline as live.

Pure: positions in, a path out.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

from swarm_core.obstacles import ObstacleSet
from swarm_core.params import SwarmParams
from swarm_core.path import PathShaping, PathSpec, Waypoint, max_path_speed_mps
from swarm_core.planner import PlanError, blocking_reason, plan_path, swarm_radius_m

STALL_WINDOW_S = 5.0
"""A swarm whose centre moved less than ``STALL_SPEED_MPS`` on average over this long is
stalled ("centre speed near zero for a few seconds")."""
STALL_SPEED_MPS = 0.1
STALL_FAR_M = 5.0
"""Only a swarm farther than this from its goal is stalled (near it, it is settling)."""


@dataclass(frozen=True, slots=True)
class Route:
    """A planned path and why the field alone would not do."""

    path: PathSpec
    reason: str
    clearance_m: float
    """How far the path keeps the swarm centre from every obstacle, m."""


def clearance_m(params: SwarmParams, n_agents: int, positions_enu_m: np.ndarray | None) -> float:
    """How far a planned path keeps the swarm centre from every obstacle, m.

    The swarm's radius (its formation's, :func:`~swarm_core.planner.swarm_radius_m`; or its
    spread now when ``positions_enu_m`` are given: callers plan with the formation, since
    a swarm spread out at the start aggregates in its first seconds),
    plus the safety filter's margin (its obstacle margin and half its separation), plus
    the reach of the obstacle repulsion's core, sqrt(c_obs / 2), where eq. 7's push
    peaks. An edge agent passing inside that core is pushed at full strength while
    the rest fly on: a formation with a finite-range law (the lattice) loses it there
    (measured: with the margin alone, one of three agents was left behind the wall of
    scenarios/missions/plan_wall.toml; with the core added, all three arrive).
    """
    safety = params.safety
    core = math.sqrt(params.obstacle.c_obs / 2.0)
    margin = safety.obstacle_margin_m + safety.min_separation_m / 2.0 + core
    return swarm_radius_m(n_agents, params.potential.delta_m, positions_enu_m) + margin


def route(
    start_enu_m: np.ndarray,
    goal_enu_m: np.ndarray,
    obstacles: ObstacleSet,
    params: SwarmParams,
    *,
    n_agents: int,
    positions_enu_m: np.ndarray | None = None,
    keep_in: Polygon | None = None,
    keep_out: tuple[Polygon, ...] = (),
    force: str | None = None,
) -> Route | None:
    """The path around the obstacles when the field would not bring the swarm home, else None.

    ``keep_out`` (exclusion zones) block like obstacles; ``keep_in`` (the inclusion area)
    bounds the planned path but is no reason to plan (nor to refuse a goal near its edge).
    ``force`` (a reason, e.g. "stalled 40 m from the goal") plans even when the straight
    line looks clear. PlanError when no path exists (the goal enclosed, inside an
    obstacle's clearance, or outside the fence).
    """
    start = np.asarray(start_enu_m, dtype=float)
    goal = np.asarray(goal_enu_m, dtype=float)
    clear = clearance_m(params, n_agents, positions_enu_m)
    reason = force
    if reason is None:  # the fence's inclusion area is the path's business, not the field's
        reason = blocking_reason(
            start,
            goal,
            obstacles,
            clearance_m=clear,
            field_reach_m=params.potential.delta_m,
            keep_out=keep_out,
        )
    if reason is None:
        return None
    try:
        plan = plan_path(
            start,
            goal,
            obstacles,
            clearance_m=clear,
            keep_out=keep_out,
            keep_in=keep_in,
            reason=reason,
        )
    except PlanError:
        if keep_in is None:
            raise
        # A goal nearer the inclusion boundary than the clearance: plan without it; the
        # caller's fence check (with its own margin) judges the path.
        plan = plan_path(
            start, goal, obstacles, clearance_m=clear, keep_out=keep_out, reason=reason
        )
    cruise = min(PathShaping().cruise_mps, max_path_speed_mps(params.saturation))
    path = PathSpec(
        tuple(Waypoint(p) for p in plan.waypoints_enu_m), PathShaping(cruise_mps=cruise)
    )
    return Route(path, plan.reason, clear)


class StallWatch:
    """Notices a swarm centre that has stood still, far from its goal, for a few seconds."""

    def __init__(
        self,
        window_s: float = STALL_WINDOW_S,
        speed_mps: float = STALL_SPEED_MPS,
        far_m: float = STALL_FAR_M,
    ) -> None:
        self.window_s, self.speed_mps, self.far_m = window_s, speed_mps, far_m
        self._track: collections.deque[tuple[float, np.ndarray]] = collections.deque()

    def reset(self) -> None:
        """Forget the track (a new path begins: give it a window before judging)."""
        self._track.clear()

    def update(self, t_s: float, centre_enu_m: np.ndarray, goal_enu_m: np.ndarray) -> str | None:
        """Add this moment; a reason ("stalled 40 m from the goal") once stalled, else None."""
        centre = np.asarray(centre_enu_m, dtype=float)
        self._track.append((float(t_s), centre))
        while self._track and t_s - self._track[0][0] > self.window_s:
            self._track.popleft()
        t0, c0 = self._track[0]
        if t_s - t0 < 0.9 * self.window_s:
            return None
        far = float(np.linalg.norm(centre[:2] - np.asarray(goal_enu_m, dtype=float)[:2]))
        moved = float(np.linalg.norm(centre[:2] - c0[:2]))
        if far > self.far_m and moved < self.speed_mps * (t_s - t0):
            return f"stalled {far:.0f} m from the goal (moved {moved:.1f} m in {t_s - t0:.0f} s)"
        return None


def needs_watch(obstacles: ObstacleSet) -> bool:
    """A stall is the planner's business only where obstacles can make one: without any, a
    swarm standing still is the law's own doing (Case I has no goal to go to)."""
    return len(obstacles.shapes) > 0
