"""A ground station and a mesh without sockets, SITL or Zenoh: mission logic in milliseconds.

:class:`FakeStation` has the face a mission uses (:class:`gcs.mission.ports.StationPort`)
over perfect-tracking vehicles: each :meth:`FakeStation.pump` advances the
station's clock by one position period, moves every vehicle (a take-off
climbs, a landing descends and disarms, a GUIDED vehicle flies exactly the
velocity it was last sent), and reports each position to the ``on_message``
hooks as the real station does. Commands are answered at the next poll
(accepted, or refused as a test asks). :class:`FakeMesh` delivers every
state, liveliness change and mission record to the subscribers at once.

A fake vehicle is an ArduCopter unless ``autopilots`` says "px4" for it; a
fake PX4 keeps PX4's hand-over rules, as our SITL and a real PX4 do: it takes
off in AUTO.TAKEOFF and holds in AUTO.LOITER, refuses OFFBOARD until
setpoints have been arriving, and leaves OFFBOARD for AUTO.RTL when they stop
for ``offboard_loss_s`` (COM_OF_LOSS_T; PX4's COM_OBL_RC_ACT default without
RC ends in Return).

This is the seam of Crazyswarm2's perfect-tracking backend: the swarm layer
tested without the flight stack. The end-to-end tests over UDP stay the proof
that the real station and vehicles behave as these fakes say.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.errors import CommandError
from gcs.mavlink import packets
from gcs.mavlink.autopilots import PX4
from gcs.mavlink.fleet import LOST_AFTER_S, VehicleRecord
from gcs.mesh import AgentState
from swarm_core import frames
from swarm_mavlink import ardupilot as ap
from swarm_mavlink import px4
from swarm_mavlink.geo import Home

STABILIZE = mav.COPTER_MODE_STABILIZE
"""Where a fake vehicle starts, before it is switched to GUIDED."""


class FakeMessage:
    """A parsed MAVLink message as far as a mission reads it: its type."""

    def __init__(self, kind: str) -> None:
        self.kind = kind

    def get_type(self) -> str:
        return self.kind


@dataclass
class _Sim:
    """One fake vehicle's motion: where it is going and how."""

    takeoff_alt_m: float | None = None
    landing: bool = False
    vel_cmd_enu_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ignores_commands: bool = False
    silent: bool = False
    setpoint_s: float = -1e9
    """Station time of the last setpoint that reached it (PX4's offboard signal)."""
    drops_setpoints: bool = False


class FakePending:
    """A command answered at its first poll: accepted (its effect applied) or refused."""

    def __init__(self, station: FakeStation, v: VehicleRecord, name: str, effect) -> None:
        self.station, self.vehicle, self.name, self.effect = station, v, name, effect
        self.attempts = station.attempts.get(name, 1)
        self.done = False

    def poll(self) -> bool:
        if self.done:
            return True
        refusal = self.station.refuse.get(self.name)
        if refusal is None:
            refusal = self.effect()  # None: done; a reason: the vehicle itself refused
        if refusal is not None:
            raise CommandError(
                f"vehicle {self.vehicle.key}: command {self.name} denied ({refusal})",
                command=0,
                result=mav.MAV_RESULT_DENIED,
            )
        self.done = True
        return True


class FakeStation:
    """``count`` ready vehicles on the ground, ``spacing_m`` apart east, sharing one home."""

    def __init__(
        self,
        count: int,
        *,
        home: Home,
        spacing_m: float = 10.0,
        position_hz: float = 10.0,
        climb_mps: float = 2.5,
        lost_after_s: float = LOST_AFTER_S,
        autopilots: tuple[str, ...] = (),
        offboard_loss_s: float = 1.0,
    ) -> None:
        """``autopilots[i]`` is vehicle i's ("ardupilot" or "px4"; ArduCopter past its end)."""
        self.home = home
        self.offboard_loss_s = offboard_loss_s
        self.period_s = 1.0 / position_hz
        self.climb_mps = climb_mps
        self.lost_after_s = lost_after_s
        self.t_s = 0.0
        self.rx_perf_s = 0.0
        self.on_message: list = []
        self.after_link: list = []
        self.sent: list[tuple[int, np.ndarray]] = []
        """Every velocity setpoint sent: (agent id, ENU m/s)."""
        self.commands: list[tuple[int, str]] = []
        """Every command sent: (agent id, mode/arm/takeoff/land/rtl)."""
        self.lowered: list[float] = []
        """Factors :meth:`lower_streams` was called with."""
        self.refuse: dict[str, str] = {}
        """Command name -> the reason it is refused with (tests set it)."""
        self.attempts: dict[str, int] = {}
        """Command name -> the attempts its refusal reports (1 unless a test says)."""
        self._vehicles: list[VehicleRecord] = []
        self._sims: dict[tuple[str, int], _Sim] = {}
        for i in range(count):
            v = VehicleRecord(link=f"fake:{i + 1}", sysid=i + 1, mode=STABILIZE)
            if i < len(autopilots) and autopilots[i] == "px4":
                v.autopilot, v.mode = mav.MAV_AUTOPILOT_PX4, px4.AUTO_LOITER
            elif i < len(autopilots) and autopilots[i] != "ardupilot":
                raise ValueError(f"autopilots[{i}]: ardupilot or px4, got {autopilots[i]!r}")
            v.home, v.gps_fix, v.prearm_ok = home, 3, True
            v.ekf_flags = mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS
            v.pos_ned_m, v.vel_ned_mps = np.array([0.0, spacing_m * i, 0.0]), np.zeros(3)
            self._vehicles.append(v)
            self._sims[v.key] = _Sim()

    # ----------------------------------------------------------- the station's face

    @property
    def vehicles(self) -> list[VehicleRecord]:
        return list(self._vehicles)

    def now_s(self) -> float:
        return self.t_s

    def send_velocity(self, vehicle: VehicleRecord, vel_enu_mps) -> None:
        vel = np.asarray(vel_enu_mps, dtype=float).reshape(3)
        self.sent.append((vehicle.agent_id, vel.copy()))
        sim = self._sims[vehicle.key]
        if sim.drops_setpoints:
            return
        sim.setpoint_s = self.t_s
        if vehicle.armed and vehicle.flavour.in_control(vehicle) and not sim.ignores_commands:
            sim.vel_cmd_enu_mps = vel
            sim.takeoff_alt_m = None

    def lower_streams(self, factor: float = 0.5) -> dict[int, float]:
        self.lowered.append(factor)
        return {}

    def set_mode(self, vehicle: VehicleRecord, custom_mode: int, **kw) -> FakePending:
        is_px4 = vehicle.flavour is PX4
        if (is_px4 and custom_mode == px4.AUTO_RTL) or (not is_px4 and custom_mode == packets.RTL):
            return self._command(vehicle, "rtl", lambda: self._land(vehicle, custom_mode))
        if is_px4 and custom_mode == px4.AUTO_LAND:
            return self._command(vehicle, "land", lambda: self._land(vehicle, custom_mode))
        return self._command(vehicle, "mode", lambda: self._set_mode(vehicle, custom_mode))

    def arm(self, vehicle: VehicleRecord, **kw) -> FakePending:
        def arm() -> str | None:
            sim = self._sims[vehicle.key]
            if vehicle.flavour is PX4 and (
                vehicle.mode in (px4.AUTO_LAND, px4.AUTO_RTL)
                or (
                    vehicle.mode == px4.OFFBOARD
                    and self.t_s - sim.setpoint_s > self.offboard_loss_s
                )
            ):
                return "Arming denied: Resolve system health failures first"
            vehicle.armed = True
            return None

        return self._command(vehicle, "arm", arm)

    def takeoff(self, vehicle: VehicleRecord, alt_m: float, **kw) -> FakePending:
        def climb() -> str | None:
            if vehicle.flavour is PX4:
                if not vehicle.armed:
                    return "Takeoff denied: disarmed"
                vehicle.mode = px4.AUTO_TAKEOFF
            self._sims[vehicle.key].takeoff_alt_m = alt_m
            return None

        return self._command(vehicle, "takeoff", climb)

    def land(self, vehicle: VehicleRecord, **kw) -> FakePending:
        mode = px4.AUTO_LAND if vehicle.flavour is PX4 else ap.LAND
        return self._command(vehicle, "land", lambda: self._land(vehicle, mode))

    def return_to_launch(self, vehicle: VehicleRecord, **kw) -> FakePending:
        if vehicle.flavour is PX4:
            return self.set_mode(vehicle, px4.AUTO_RTL, **kw)
        return self.set_mode(vehicle, packets.RTL, **kw)

    def hold(self, vehicle: VehicleRecord, **kw) -> FakePending | None:
        """As the real station: nothing for an ArduCopter (GUID_TIMEOUT holds it), Hold for
        a PX4."""
        if not vehicle.flavour.needs_setpoint_stream:
            return None
        return self.set_mode(vehicle, vehicle.flavour.hold_mode)

    def pump(self, timeout_s: float = 0.1) -> None:
        """One position period of every vehicle, reported as the real station would."""
        self.t_s += self.period_s
        for v in self._vehicles:
            sim = self._sims[v.key]
            if sim.silent:
                if not v.lost and self.t_s - v.last_heard_s > self.lost_after_s:
                    v.lost = True
                continue
            if (
                v.flavour is PX4
                and v.mode == px4.OFFBOARD
                and self.t_s - sim.setpoint_s > self.offboard_loss_s
            ):
                self._land(v, px4.AUTO_RTL)  # COM_OBL_RC_ACT 0 without RC: Return
                v.statustexts.append("Failsafe activated")
            self._move(v, sim)
            v.time_boot_ms = round(self.t_s * 1000)
            v.last_heard_s = v.heartbeat_s = self.t_s
            v.lost = False
            self.rx_perf_s = time.perf_counter()
            for callback in list(self.on_message):
                callback(None, v, FakeMessage("LOCAL_POSITION_NED"))
            for callback in list(self.after_link):
                callback()

    # ----------------------------------------------------------- what tests do to vehicles

    def silence(self, vehicle: VehicleRecord, silent: bool = True) -> None:
        """Stop (or resume) the vehicle's reports: lost after ``lost_after_s``."""
        self._sims[vehicle.key].silent = silent

    def drop_setpoints(self, vehicle: VehicleRecord) -> None:
        """Its setpoints stop reaching it (a link that drops them): a PX4 leaves OFFBOARD."""
        self._sims[vehicle.key].drops_setpoints = True

    def ignore_commands(self, vehicle: VehicleRecord) -> None:
        """The vehicle stays where it is whatever it is told (a stuck or saturated vehicle)."""
        sim = self._sims[vehicle.key]
        sim.ignores_commands, sim.vel_cmd_enu_mps = True, np.zeros(3)

    def position_enu_m(self, vehicle: VehicleRecord) -> np.ndarray:
        """Where the vehicle is, ENU from the shared home, m."""
        return frames.ned_to_enu(self._pos_ned_m(vehicle))

    # ----------------------------------------------------------- inside

    def _command(self, vehicle: VehicleRecord, name: str, effect) -> FakePending:
        self.commands.append((vehicle.agent_id, name))
        return FakePending(self, vehicle, name, effect)

    def _set_mode(self, vehicle: VehicleRecord, mode: int) -> str | None:
        """A PX4 refuses OFFBOARD without a recent setpoint, as PX4's commander does."""
        sim = self._sims[vehicle.key]
        if (
            vehicle.flavour is PX4
            and mode == px4.OFFBOARD
            and self.t_s - sim.setpoint_s > self.offboard_loss_s
        ):
            return "Switching to Offboard is currently not available"
        vehicle.mode = mode
        return None

    def _land(self, vehicle: VehicleRecord, mode: int) -> None:
        vehicle.mode = mode
        sim = self._sims[vehicle.key]
        sim.landing, sim.takeoff_alt_m, sim.vel_cmd_enu_mps = True, None, np.zeros(3)

    @staticmethod
    def _pos_ned_m(v: VehicleRecord) -> np.ndarray:
        if v.pos_ned_m is None:  # a fake vehicle always knows where it is
            raise AssertionError(f"fake vehicle {v.key} has no position")
        return v.pos_ned_m

    def _move(self, v: VehicleRecord, sim: _Sim) -> None:
        dt = self.period_s
        pos = self._pos_ned_m(v)
        vel_ned = np.zeros(3)
        if not v.armed:
            pass
        elif sim.landing:
            vel_ned[2] = min(self.climb_mps, -pos[2] / dt)
        elif sim.takeoff_alt_m is not None:
            vel_ned[2] = -min(self.climb_mps, max(0.0, (sim.takeoff_alt_m + pos[2]) / dt))
            if v.mode == px4.AUTO_TAKEOFF and vel_ned[2] == 0.0:
                v.mode = px4.AUTO_LOITER  # PX4: the take-off ends in Hold
        elif v.flavour.in_control(v):
            vel_ned = frames.enu_to_ned(sim.vel_cmd_enu_mps)
        v.pos_ned_m = pos = pos + vel_ned * dt
        v.vel_ned_mps = vel_ned
        if sim.landing and v.armed and pos[2] >= -0.01:
            v.armed, sim.landing = False, False  # on the ground: disarmed


class _Endpoint:
    def __init__(self, mesh: FakeMesh, sysid: int) -> None:
        self.mesh, self.sysid = mesh, sysid
        self.joined = False

    def __call__(self, state: AgentState) -> None:
        self.mesh.states.append(state)
        for callback in list(self.mesh._on_states):
            callback(state)

    def join(self) -> None:
        if not self.joined:
            self.joined = True
            self.mesh._live(self.sysid, True)

    def leave(self) -> None:
        if self.joined:
            self.joined = False
            self.mesh._live(self.sysid, False)

    def close(self) -> None:
        self.leave()


class FakeMesh:
    """Every publication delivered at once to every subscriber, and kept for tests to read."""

    def __init__(self) -> None:
        self.states: list[AgentState] = []
        """Every agent state published."""
        self.missions: list[dict] = []
        """Every mission record published (as it crossed the mesh: JSON)."""
        self.alive: set[int] = set()
        self._on_states: list = []
        self._on_live: list = []
        self._on_mission: list = []

    def agent(self, sysid: int) -> _Endpoint:
        endpoint = _Endpoint(self, sysid)
        endpoint.join()
        return endpoint

    def on_states(self, callback, *, pulled: bool = False):
        """Every state at once, pulled or not (there is no queue to wait in)."""
        self._on_states.append(callback)
        return ("states", callback)

    def pull_states(self) -> int:
        return 0  # delivered as published

    def on_liveliness(self, callback):
        self._on_live.append(callback)
        for sysid in sorted(self.alive):  # history, as Zenoh gives it
            callback(sysid, True)
        return ("live", callback)

    def on_mission(self, callback):
        self._on_mission.append(callback)
        return ("mission", callback)

    def publish_states(self, states: list[AgentState]) -> None:
        """A batch, as :meth:`gcs.mesh.Mesh.publish_states` (delivered state by state)."""
        for state in states:
            self.states.append(state)
            for callback in list(self._on_states):
                callback(state)

    def publish_mission(self, mission: dict) -> None:
        record = json.loads(json.dumps(mission))
        self.missions.append(record)
        for callback in list(self._on_mission):
            callback(record)

    def release(self, declared) -> None:
        kind, callback = declared
        subs = {"states": self._on_states, "live": self._on_live, "mission": self._on_mission}
        if callback in subs[kind]:
            subs[kind].remove(callback)

    def _live(self, sysid: int, alive: bool) -> None:
        (self.alive.add if alive else self.alive.discard)(sysid)
        for callback in list(self._on_live):
            callback(sysid, alive)
