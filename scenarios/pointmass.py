"""Offline point-mass runner: the swarm laws with perfect velocity tracking.

Each agent is a point that flies exactly the velocity it is commanded, held
constant over one control period (zero-order hold): r(t + dt) = r(t) + v dt.
That is the exact motion of a vehicle whose inner loops track velocity
perfectly and whose controller runs at a fixed rate, so it checks the laws
themselves, as the paper's point-mass references do, free of any airframe.
The nonlinear quadrotor runner (sitl_quad) plugs in at the same place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenarios.errors import ScenarioError
from scenarios.schema import Scenario
from swarm_core import Goal, ObstacleSet, SwarmParams, SwarmState, swarm_command


@dataclass(frozen=True, slots=True)
class PointMassRun:
    """Sampled trajectory of a point-mass run, one sample per control period."""

    ids: np.ndarray
    """Agent ids, (N,)."""
    t_s: np.ndarray
    """Sample times, (T,), s; t_s[0] = 0 is the initial state."""
    pos_enu_m: np.ndarray
    """Positions, (T, N, 3), m."""
    vel_enu_mps: np.ndarray
    """Velocity flown over the period that starts at each sample, (T, N, 3), m/s; last row 0."""
    k_pot: np.ndarray
    """Swarm gain of each agent at each sample, (T, N)."""


def simulate_point_mass(
    state: SwarmState,
    goal: Goal,
    params: SwarmParams,
    *,
    duration_s: float,
    dt_s: float,
    obstacles: ObstacleSet | None = None,
) -> PointMassRun:
    """Integrate the swarm under its own commands for ``duration_s`` at period ``dt_s``."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ScenarioError(f"duration_s must be a positive number, got {duration_s}")
    if not (np.isfinite(dt_s) and 0 < dt_s <= duration_s):
        raise ScenarioError(f"dt_s must lie in (0, duration_s], got {dt_s}")
    obstacles = obstacles if obstacles is not None else ObstacleSet()
    steps = round(duration_s / dt_s)
    n = state.n
    pos = np.empty((steps + 1, n, 3))
    vel = np.zeros((steps + 1, n, 3))
    k_pot = np.zeros((steps + 1, n))
    pos[0] = state.pos_enu_m
    current = state
    for k in range(steps):
        cmd = swarm_command(current, goal, params, obstacles)
        vel[k] = cmd.vel_cmd_enu_mps
        k_pot[k] = cmd.k_pot
        pos[k + 1] = pos[k] + vel[k] * dt_s
        current = SwarmState(current.ids, pos[k + 1], vel[k], current.valid)
    k_pot[steps] = swarm_command(current, goal, params, obstacles).k_pot
    return PointMassRun(
        ids=state.ids.copy(),
        t_s=np.arange(steps + 1) * dt_s,
        pos_enu_m=pos,
        vel_enu_mps=vel,
        k_pot=k_pot,
    )


def run_point_mass(scenario: Scenario) -> PointMassRun:
    """Run a loaded scenario with the point-mass backend."""
    return simulate_point_mass(
        scenario.state,
        scenario.goal,
        scenario.params,
        duration_s=scenario.duration_s,
        dt_s=scenario.dt_s,
        obstacles=scenario.obstacles,
    )
