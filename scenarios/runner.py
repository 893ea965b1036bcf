"""The closed-loop scenario runner: the swarm laws flying a vehicle backend at a fixed rate.

The loop is the paper's Figure 7 as a ground station runs it: every control
period it reads each vehicle's position and velocity, computes the swarm
command (swarm_core: eq. 5, 7, 8, 9-11, 18, 19, with the sensing limits), sends
it, and lets the vehicles fly it for one period (zero-order hold). Backends:

- ``quad``: the nonlinear quadrotor and its stabilizer (sitl_quad) at 400 Hz;
- ``point-mass``: perfect velocity tracking, for checking the laws alone.

There is no randomness anywhere in the loop, so a run is a pure function of
the scenario and the options: the same inputs give the same arrays, bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import numpy as np

from flightlog.trajectory import Trajectory, blank_series
from scenarios.errors import ScenarioError
from scenarios.schema import Scenario
from sitl_quad import Airframe, Fleet, ModelOptions, StabilizerGains
from swarm_core import Goal, ObstacleSet, SwarmParams, SwarmState, swarm_command
from swarm_core.frames import quat_enu_flu
from swarm_core.path import PathReference, PathSpec, max_path_speed_mps
from swarm_core.planner import PlanError
from swarm_core.routing import Route, StallWatch, needs_watch, route
from swarm_core.safety import filter_swarm

BACKENDS = ("quad", "point-mass")
DEFAULT_CONTROL_RATE_HZ = 20.0


class Backend(Protocol):
    """What the runner needs from simulated vehicles."""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and world velocities, each (N, 3)."""

    def command(self, vel_enu_mps: np.ndarray) -> None:
        """Hold these velocity setpoints from now on."""

    def fly(self, dt_s: float) -> None:
        """Advance the vehicles by ``dt_s``."""

    def attitude_wxyz(self) -> np.ndarray:
        """Attitude quaternions (N, 4), [w, x, y, z], body FLU in world ENU."""


PathObserver = Callable[[float, PathReference, str], None]
"""Called with (t_s, reference, reason) when the swarm begins a path mid-run (a replan)."""

Observer = Callable[..., None]
"""Called every control tick with (t_s, positions, velocities, attitudes, command) and the
keyword ``law_cmd_enu_mps``: the law's command before the safety filter (the command's
``vel_cmd_enu_mps`` is what was sent)."""


class PointMassBackend:
    """Agents that fly exactly the velocity they are told: r += v dt."""

    def __init__(self, pos_enu_m: np.ndarray) -> None:
        self._pos = np.array(pos_enu_m, dtype=float)
        self._vel = np.zeros_like(self._pos)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self._pos.copy(), self._vel.copy()

    def command(self, vel_enu_mps: np.ndarray) -> None:
        self._vel = np.array(vel_enu_mps, dtype=float)

    def fly(self, dt_s: float) -> None:
        self._pos += self._vel * dt_s

    def attitude_wxyz(self) -> np.ndarray:
        """Points have no attitude: the identity, nose east."""
        q = np.zeros((self._pos.shape[0], 4))
        q[:, 0] = 1.0
        return q


class QuadBackend:
    """The nonlinear quadrotor fleet of sitl_quad, starting in hover, nose east."""

    def __init__(
        self,
        pos_enu_m: np.ndarray,
        *,
        airframe: Airframe | None = None,
        options: ModelOptions | None = None,
        gains: StabilizerGains | None = None,
    ) -> None:
        self.fleet = Fleet(pos_enu_m, 0.0, airframe=airframe, options=options, gains=gains)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.fleet.pos_enu_m, self.fleet.vel_enu_mps

    def command(self, vel_enu_mps: np.ndarray) -> None:
        self.fleet.command_velocity(vel_enu_mps)

    def fly(self, dt_s: float) -> None:
        steps = round(dt_s / self.fleet.dt_s)
        if abs(steps * self.fleet.dt_s - dt_s) > 1e-9:
            raise ScenarioError(
                f"control period {dt_s} s is not a whole number of physics steps "
                f"({self.fleet.dt_s} s)"
            )
        self.fleet.step(steps)

    def attitude_wxyz(self) -> np.ndarray:
        e = self.fleet.euler_rad
        return quat_enu_flu(e[:, 0], e[:, 1], e[:, 2])


def fly(
    backend: Backend,
    ids: np.ndarray,
    goal: Goal,
    params: SwarmParams,
    obstacles: ObstacleSet,
    *,
    duration_s: float,
    control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ,
    observer: Observer | None = None,
    path: PathSpec | PathReference | None = None,
    replan: bool = False,
    on_path: PathObserver | None = None,
) -> Trajectory:
    """Run the closed loop for ``duration_s`` at ``control_rate_hz``; one sample per period.

    ``observer`` (the telemetry recorder) sees every tick as it happens, so a
    run killed half way has already left its record. With a ``path`` the goal
    is its reference at each tick, begun from the swarm's centre at t = 0 (a
    PathSpec), or as given (a PathReference, already begun). With ``replan``, a
    swarm among obstacles that stalls far from its goal gets a path planned around
    them from where it is (:mod:`swarm_core.routing`); ``on_path`` hears of every
    path begun after t = 0, with the reason.
    """
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ScenarioError(f"duration_s must be a positive number, got {duration_s}")
    if not (np.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise ScenarioError(f"control_rate_hz must be a positive number, got {control_rate_hz}")
    dt_s = 1.0 / control_rate_hz
    steps = round(duration_s * control_rate_hz)
    if steps < 1 or abs(steps * dt_s - duration_s) > 1e-9 * max(1.0, duration_s):
        raise ScenarioError(
            f"duration_s = {duration_s} is not a whole number of control periods ({dt_s} s)"
        )
    n = int(np.asarray(ids).shape[0])
    valid = np.ones(n, dtype=bool)
    shape3 = (steps + 1, n, 3)
    rec = blank_series(steps + 1, n)
    quad = isinstance(backend, QuadBackend)
    euler = np.zeros(shape3) if quad else None
    rotors = np.zeros((steps + 1, n, 4)) if quad else None
    law = np.zeros(shape3)
    centre_prev = pos_prev = None  # the lattice law's consensus on the swarm centre
    reference = begin_path(path, backend.read()[0], params)
    ref_t0 = 0.0
    stall = StallWatch() if replan and needs_watch(obstacles) else None
    for k in range(steps + 1):
        pos, vel = backend.read()
        if stall is not None and (reference is None or k * dt_s - ref_t0 >= reference.duration_s):
            why = stall.update(k * dt_s, pos.mean(axis=0), goal.position_enu_m)
            if why is not None:
                stall = None  # once: a second stall is the planner's limit, not a new trap
                try:
                    found = route(
                        pos.mean(axis=0),
                        goal.position_enu_m,
                        obstacles,
                        params,
                        n_agents=n,
                        force=why,
                    )
                except PlanError:
                    found = None
                if found is not None:
                    reference, ref_t0 = begin_path(found.path, pos, params), k * dt_s
                    assert reference is not None  # begun from a PathSpec
                    if on_path is not None:
                        on_path(k * dt_s, reference, f"replanned: {found.reason}")
        c = swarm_command(
            SwarmState(ids, pos, vel, valid),
            goal if reference is None else reference.goal_at(k * dt_s - ref_t0),
            params,
            obstacles,
            centre_prev_enu_m=centre_prev,
            pos_prev_enu_m=pos_prev,
        )
        centre_prev, pos_prev = c.centre_enu_m, pos.copy()
        law[k] = c.vel_cmd_enu_mps
        if params.safety.enabled:
            safe = filter_swarm(
                pos, vel, c.vel_cmd_enu_mps, dt_s=dt_s, params=params.safety, obstacles=obstacles
            )
            c = dataclasses.replace(c, vel_cmd_enu_mps=safe.vel_cmd_enu_mps)
        rec["pos_enu_m"][k], rec["vel_enu_mps"][k] = pos, vel
        rec["cmd_enu_mps"][k] = c.vel_cmd_enu_mps
        for name in ("outer_enu_mps", "r_pot_enu_mps", "obstacle_enu_mps", "normal_enu_mps"):
            rec[name][k] = getattr(c, name)
        rec["k_pot"][k], rec["n_neighbours"][k] = c.k_pot, c.n_neighbours
        if quad:
            # quad: the backend is a QuadBackend and both arrays were made above.
            assert isinstance(backend, QuadBackend)
            assert euler is not None
            assert rotors is not None
            euler[k] = backend.fleet.euler_rad
            rotors[k] = backend.fleet.forces_n
        if observer is not None:
            observer(k * dt_s, pos, vel, backend.attitude_wxyz(), c, law_cmd_enu_mps=law[k])
        if k < steps:
            backend.command(c.vel_cmd_enu_mps)
            backend.fly(dt_s)
    return Trajectory(
        ids=np.asarray(ids).copy(),
        t_s=np.arange(steps + 1) * dt_s,
        **rec,
        law_cmd_enu_mps=law if params.safety.enabled else None,
        euler_rad=euler,
        rotor_n=rotors,
    )


def begin_path(
    path: PathSpec | PathReference | None, pos_enu_m: np.ndarray, params: SwarmParams
) -> PathReference | None:
    """The reference of a path flown from the swarm's centre now (None: no path)."""
    if path is None or isinstance(path, PathReference):
        return path
    centre = np.asarray(pos_enu_m, dtype=float).mean(axis=0)
    return PathReference(centre, path, limit_mps=max_path_speed_mps(params.saturation))


def make_backend(
    name: str,
    pos_enu_m: np.ndarray,
    *,
    airframe: Airframe | None = None,
    options: ModelOptions | None = None,
    gains: StabilizerGains | None = None,
) -> Backend:
    """A backend by name: ``quad`` or ``point-mass``."""
    if name == "quad":
        return QuadBackend(pos_enu_m, airframe=airframe, options=options, gains=gains)
    if name == "point-mass":
        return PointMassBackend(pos_enu_m)
    raise ScenarioError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")


def run_scenario(
    scenario: Scenario,
    *,
    backend: str = "quad",
    params: SwarmParams | None = None,
    control_rate_hz: float | None = None,
    duration_s: float | None = None,
    options: ModelOptions | None = None,
    observer: Observer | None = None,
    path: PathReference | None = None,
    plan: bool = True,
    on_path: PathObserver | None = None,
) -> Trajectory:
    """Fly a loaded scenario; ``params`` and the rates override the file's for experiments.

    A scenario with a ``[[path]]`` flies it from its start centre; ``path`` (a reference
    already begun, as the recorder makes to log it) takes its place. An A-to-B scenario
    that the potential field alone would not bring home (a wall across the line, a trap)
    flies a planned path instead, and replans if it stalls (``plan``; the paper's cases
    are left to the field: see :func:`planned_route`)."""
    rate = control_rate_hz if control_rate_hz is not None else 1.0 / scenario.dt_s
    flown: PathSpec | PathReference | None = path if path is not None else scenario.path
    if flown is None and plan:
        found = planned_route(scenario, params)
        flown = None if found is None else found.path
    return fly(
        make_backend(backend, scenario.state.pos_enu_m, options=options),
        scenario.state.ids,
        scenario.goal,
        params if params is not None else scenario.params,
        scenario.obstacles,
        duration_s=duration_s if duration_s is not None else scenario.duration_s,
        control_rate_hz=rate,
        observer=observer,
        path=flown,
        replan=plan and scenario.path is None,
        on_path=on_path,
    )


def planned_route(scenario: Scenario, params: SwarmParams | None = None) -> Route | None:
    """The path an A-to-B scenario flies when the field alone would not bring it home (None:
    the field does, as in all the paper's cases, or the scenario has its own path)."""
    if scenario.path is not None:
        return None
    pos = scenario.state.pos_enu_m
    return route(
        pos.mean(axis=0),
        scenario.goal.position_enu_m,
        scenario.obstacles,
        params if params is not None else scenario.params,
        n_agents=len(pos),
    )
