"""A swarm mission A to B, flown by one agent per vehicle (the paper's Figure 7 as a loop).

The central part gives only the goal, the parameters and the obstacles (it
publishes them on the mesh); each agent computes its own command with
swarm_core's decentralised form from its own state (from its vehicle) and
the states it heard on the mesh, range-filtered on receipt. An agent never
reads another vehicle's state from the fleet registry.

States: ``preparing`` (readiness, GUIDED, arm, take-off to each vehicle's
altitude), ``flying`` (velocity setpoints at ``rate_hz`` of vehicle time, so a
sped-up SITL stays correct), ``arrived`` (centre within ``arrive_m`` of B and
formation error within 5% of delta, held for ``hold_s``), then ``done``; or
``aborted`` (brake and hold, then land) and ``failed`` (with the reason).
"""

from __future__ import annotations

import logging
import queue
from dataclasses import dataclass, field

import numpy as np

from gcs.geo import Home
from gcs.mavlink import packets
from gcs.mavlink.fleet import VehicleRecord
from gcs.mavlink.station import GroundStation
from gcs.mesh import AgentState, Mesh, NeighbourTable
from swarm_core import Goal, ObstacleSet, SwarmCommand, SwarmParams, agent_command

log = logging.getLogger("gcs.mission")


@dataclass
class MissionResult:
    """How a mission ended, with what the tests and the operator check."""

    state: str
    reason: str = ""
    t_s: list[float] = field(default_factory=list)
    """Mission time of each control tick (vehicle time), s."""
    positions: list[np.ndarray] = field(default_factory=list)
    """Ground-truth positions (mission ENU) of the vehicles at each tick, (N, 3)."""
    heard: list[list[set[int]]] = field(default_factory=list)
    """At each tick, the sysids each agent had in its neighbour table."""


class SwarmMission:
    """One mission over the vehicles of a GroundStation, agents talking over ``mesh``."""

    def __init__(
        self,
        gs: GroundStation,
        mesh: Mesh,
        vehicles: list[VehicleRecord],
        *,
        goal: Goal,
        params: SwarmParams,
        obstacles: ObstacleSet,
        mission_home: Home,
        altitude_m: float,
        rate_hz: float = 10.0,
        arrive_m: float = 1.0,
        hold_s: float = 3.0,
        telemetry=None,
    ) -> None:
        self.gs, self.mesh, self.vehicles = gs, mesh, vehicles
        self.goal, self.params, self.obstacles = goal, params, obstacles
        self.home, self.altitude_m = mission_home, altitude_m
        self.period_s = 1.0 / rate_hz
        self.arrive_m, self.hold_s = arrive_m, hold_s
        self.state = "pending"
        self.telemetry = telemetry
        """A SwarmTelemetry that records every tick (optional)."""
        self.tick_hooks: list = []
        """Called with the mission time after every control tick (operators, tests)."""
        self._inbox: queue.SimpleQueue[AgentState] = queue.SimpleQueue()
        self._gone: queue.SimpleQueue[tuple[int, bool]] = queue.SimpleQueue()
        comm = params.sensing.comm_range_m
        self.tables = {v.sysid: NeighbourTable(v.sysid, comm_range_m=comm) for v in vehicles}
        self._publish = {}

    def _vehicle_time_s(self) -> float:
        return max(v.time_boot_ms for v in self.vehicles) / 1000.0

    def _prepare(self, timeout_s: float) -> None:
        self.state = "preparing"
        gs = self.gs
        gs.wait_for(
            lambda: all(v.ready for v in self.vehicles), timeout_s=timeout_s, what="readiness"
        )
        for v in self.vehicles:
            gs.set_mode(v, packets.GUIDED)
            gs.arm(v)
            gs.takeoff(v, self.altitude_m)
        gs.wait_for(
            lambda: all(
                v.pos_ned_m is not None and -v.pos_ned_m[2] > self.altitude_m - 0.5
                for v in self.vehicles
            ),
            timeout_s=timeout_s,
            what="take-off",
        )

    def run(self, *, timeout_s: float = 300.0) -> MissionResult:
        """Fly the mission to its end (or ``timeout_s`` of wall time); returns the result."""
        result = MissionResult(state="pending")
        self.mesh.on_states(self._inbox.put)
        self.mesh.on_liveliness(lambda sysid, alive: self._gone.put((sysid, alive)))
        for v in self.vehicles:
            self._publish[v.sysid] = self.mesh.agent(v.sysid)
        self.mesh.publish_mission({"goal": self.goal.position_enu_m.tolist()})
        try:
            self._prepare(timeout_s)
        except Exception as e:  # a refused command or a time-out ends the mission, named
            result.state, result.reason = "failed", str(e)
            self.state = "failed"
            return result
        self.state = "flying"
        t0 = self._vehicle_time_s()
        next_tick = t0
        arrived_since = None
        deadline = self.gs._clock() + timeout_s
        while self.state == "flying":
            if self.gs._clock() > deadline:
                result.state, result.reason = "failed", f"not arrived after {timeout_s:g} s"
                return result
            self.gs.pump(0.01)
            now = self._vehicle_time_s()
            if now < next_tick:
                continue
            next_tick = max(next_tick + self.period_s, now)
            t = now - t0
            pos = {v.sysid: v.pos_mission_enu_m(self.home) for v in self.vehicles if not v.lost}
            vel = {v.sysid: v.vel_mission_enu_mps() for v in self.vehicles if not v.lost}
            for sysid, p in pos.items():
                self._publish[sysid](
                    AgentState(sysid, t, tuple(map(float, p)), tuple(map(float, vel[sysid])))
                )
            self._drain(pos)
            heard = []
            commands = []
            for v in self.vehicles:
                if v.lost:
                    heard.append(set())
                    continue
                table = self.tables[v.sysid]
                others = table.neighbours(t)
                heard.append(set(others))
                others_pos = np.array([s.pos_enu_m for s in others.values()]).reshape(-1, 3)
                cmd = agent_command(
                    pos[v.sysid], others_pos, self.goal, self.params, self.obstacles
                )
                self.gs.send_velocity(v, cmd.vel_cmd_enu_mps[0])
                commands.append(cmd)
            # Telemetry rows are fixed per mission; while a vehicle is lost the tick is not
            # recorded (re-forming with who is present is still to be built, issue 6).
            if self.telemetry is not None and len(commands) == len(self.vehicles):
                self._record(t, [v for v in self.vehicles if not v.lost], pos, vel, commands)
            alive = np.array([pos[v.sysid] for v in self.vehicles if not v.lost])
            result.t_s.append(t)
            result.positions.append(
                np.array([pos.get(v.sysid, np.full(3, np.nan)) for v in self.vehicles])
            )
            result.heard.append(heard)
            for hook in self.tick_hooks:
                hook(t)
            centre = alive.mean(axis=0)
            d = np.linalg.norm(alive[:, None] - alive[None], axis=2)[np.triu_indices(len(alive), 1)]
            err = np.abs(d - self.params.potential.delta_m).max() if d.size else 0.0
            ok = (
                np.linalg.norm(centre - self.goal.position_enu_m) < self.arrive_m
                and err < 0.05 * self.params.potential.delta_m
            )
            if ok:
                arrived_since = t if arrived_since is None else arrived_since
                if t - arrived_since >= self.hold_s:
                    self.state = "arrived"
            else:
                arrived_since = None
        for v in self.vehicles:  # hold where they are: brake
            if not v.lost:
                self.gs.send_velocity(v, np.zeros(3))
        result.state = self.state
        return result

    def _record(self, t: float, live: list, pos: dict, vel: dict, commands: list) -> None:
        """One tick into the telemetry: the agents' commands stacked as one SwarmCommand."""
        stacked = SwarmCommand(
            **{
                name: np.concatenate([getattr(c, name) for c in commands])
                for name in SwarmCommand.__slots__
            }
        )
        quat = np.zeros((len(live), 4))
        quat[:, 0] = 1.0  # attitude is not in the registry: identity, nose east
        self.telemetry.tick(
            t,
            np.array([pos[v.sysid] for v in live]),
            np.array([vel[v.sysid] for v in live]),
            quat,
            stacked,
        )

    def _drain(self, own_pos: dict) -> None:
        """States heard since the last tick, into every agent's table (range applied there)."""
        while True:
            try:
                sysid, alive = self._gone.get_nowait()
            except queue.Empty:
                break
            if not alive:
                for table in self.tables.values():
                    table.forget(sysid)
        while True:
            try:
                state = self._inbox.get_nowait()
            except queue.Empty:
                break
            for sysid, table in self.tables.items():
                if sysid in own_pos:
                    table.receive(state, own_pos[sysid])
