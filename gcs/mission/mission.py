"""SwarmMission: the loop of the paper's Figure 7, built from the pieces beside it.

Per position report (:class:`.control.ControlLoop`): the mission clock
advances (:mod:`.clock`), and a flying vehicle's agent is due; the agents
due are stepped together (the law, :class:`gcs.agent.Agents`) and their
commands sent. Per pass after a pump (:meth:`SwarmMission.poll`): members
are prepared (:mod:`.preparation`) or their landing polled. Per supervision
tick (:class:`.supervision.Supervisor`): the mesh is drained, losses,
returns and joiners handled, then loop health, divergence, the tick's
record, separation and arrival; abort and landing are :mod:`.landing`. This
module wires them, holds the mission's state and makes its transitions.

Fail safe: whatever raises inside a pass or a control step (the law, the
filter, a fence's walls, the log) ends the mission ``failed`` with the
error named, after every vehicle of it in the air is braked and told to
hold (:meth:`SwarmMission.fail_safe`); the ground station's loop goes on for
the other missions. A loop that stops passing altogether is the watchdog's
(:mod:`gcs.watchdog`).

Why it is some 540 lines: every state transition of a mission is here and
nowhere else, so that the state machine reads in one file; the work each
state does is in the modules beside it (a path's reference: :mod:`.pathing`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from flightlog import foxglove as fx
from gcs.agent import Agents
from gcs.errors import CommandError
from gcs.frame import MissionFrame
from gcs.mavlink.fleet import VehicleRecord
from gcs.mission import pathing
from gcs.mission.arrival import ArrivalHold
from gcs.mission.clock import MissionClock
from gcs.mission.control import ControlLoop
from gcs.mission.health import LoopHealth
from gcs.mission.landing import Landing
from gcs.mission.member import Member
from gcs.mission.ports import MeshPort, StationPort
from gcs.mission.preparation import Preparation
from gcs.mission.record import mission_record, mission_settings
from gcs.mission.recording import MissionRecording
from gcs.mission.result import MissionError, MissionResult, check_settings
from gcs.mission.states import TERMINAL, MissionState, Phase
from gcs.mission.supervision import Supervisor
from gcs.sensing import Heard, LinkModel
from swarm_core import Goal, ObstacleSet, SwarmParams
from swarm_core.alarms import SeparationAlarm
from swarm_core.path import PathReference, PathSpec
from swarm_core.routing import StallWatch, needs_watch
from swarm_mavlink.geo import Home

log = logging.getLogger("gcs.mission")

S, P = MissionState, Phase


class SwarmMission:
    """One mission over vehicles of a GroundStation, agents talking over ``mesh``.

    ``gs`` is anything with the ground station's mission face (a
    :class:`~gcs.mavlink.station.GroundStation`, or :class:`gcs.fakes.FakeStation`
    in unit tests); ``mesh`` likewise (:class:`~gcs.mesh.Mesh`, :class:`gcs.fakes.FakeMesh`).
    """

    def __init__(
        self,
        gs: StationPort,
        mesh: MeshPort,
        vehicles: list[VehicleRecord],
        *,
        goal: Goal,
        params: SwarmParams,
        obstacles: ObstacleSet,
        mission_home: Home,
        altitude_m: float,
        rate_hz: float = 10.0,
        supervise_hz: float = 10.0,
        arrive_m: float = 1.0,
        hold_s: float = 3.0,
        brake_s: float = 2.0,
        on_arrival: str = "hold",
        link_model: LinkModel | None = None,
        may_join: Callable[[VehicleRecord], bool] | None = None,
        telemetry=None,
        mission_id: str = "mission",
        name: str = "",
        central: bool = True,
        keep_history: bool = True,
        path: PathSpec | None = None,
        planned: str = "",
        keep_in=None,
        keep_out: tuple = (),
        fence=None,
        ready_elsewhere: Callable[[], bool] | None = None,
        judges_arrival: bool = True,
    ) -> None:
        check_settings(
            on_arrival,
            positive={
                "altitude_m": altitude_m,
                "rate_hz": rate_hz,
                "supervise_hz": supervise_hz,
                "arrive_m": arrive_m,
            },
            non_negative={"hold_s": hold_s, "brake_s": brake_s},
        )
        self.gs, self.mesh = gs, mesh
        self.goal, self.params, self.obstacles = goal, params, obstacles
        self.path = path
        """A path mission's waypoints (``goal`` is then the last one); None: A to B."""
        self.reference: PathReference | None = None
        """The path's reference, once begun (when the swarm is up: it starts at its centre)."""
        self.path_start_s = 0.0
        """Mission time the reference began, s."""
        self.planned = planned
        """Why the path was planned around the obstacles ("" if it was asked for)."""
        self.keep_in, self.keep_out = keep_in, keep_out
        """The fence as the planner sees it (shapely polygons, ENU m), for a replan."""
        self.stall = StallWatch() if central and needs_watch(obstacles) else None
        """Watches for a swarm stalled far from its goal among obstacles (the central part)."""
        self.home, self.altitude_m = mission_home, altitude_m
        self.frame = MissionFrame(mission_home)
        self.period_s = 1.0 / rate_hz
        self.supervise_period_s = 1.0 / supervise_hz
        self.arrive_m, self.hold_s, self.brake_s = arrive_m, hold_s, brake_s
        self.on_arrival = on_arrival
        self.may_join = may_join
        self.mission_id, self.name = mission_id, name
        self.keep_history = keep_history
        """Keep every tick's positions in the result (tests); a long-running service does not."""
        self.central = central
        """The central part publishes the mission; a standalone agent (False) follows it."""
        self.log_start_ns: int | None = None
        """The central part's log time of mission time 0, ns, when it records (published
        with the record, so the parts written by other processes share its timeline)."""
        self.central_heard_s = -float("inf")
        """When the central part's record last came (the station's clock): a follower
        that hears it leaves the judgement of arrival to it."""
        self.abort_follows_central = False
        """The abort came from the central part's: land or hold as it does."""
        self.judges_arrival = judges_arrival
        """A follower that is a worker of the central part (False) leaves the judgement of
        arrival to it: one swarm, one arrival, whatever share each process sees."""
        self.ready_elsewhere = ready_elsewhere
        """The central part of a swarm flown by several processes (``swarm gcs --workers``)
        waits for this to say the other processes' vehicles are ready too before it flies."""
        self.central_state: str | None = None
        """The central part's state, as last heard (followers only)."""
        self.tick_hooks: list[Callable[[float], None]] = []
        """Called with the mission time after every supervision tick (operators, tests)."""
        self.state_hooks: list[Callable[[MissionState], None]] = []
        """Called with the new state at every transition (a worker's status, operators)."""
        self.state: MissionState = S.PENDING
        self.reason = ""
        self.heard = Heard(comm_range_m=params.sensing.comm_range_m, model=link_model)
        self.agents = Agents(
            goal=goal, params=params, obstacles=obstacles, heard=self.heard, dt_s=self.period_s
        )
        if fence is not None:
            self.agents.walls_of = fence.walls  # the safety filter keeps them inside
        self.agents.publish_many = mesh.publish_states  # one sample a step
        self.members: dict[tuple[str, int], Member] = {}
        self.clock = MissionClock()
        self.recording = MissionRecording(telemetry, mission_id)
        self.health = LoopHealth(self.period_s, lambda factor: self.gs.lower_streams(factor))
        self.health.governor_of = lambda: self.agents.governor  # its brakes said as events
        self.preparation = Preparation(gs, altitude_m)
        self.separation = SeparationAlarm.for_params(params)
        """Two vehicles closer than the safety filter's limit (delta / 2 with it off)."""
        self.arrival = ArrivalHold(arrive_m, hold_s)
        self.landing = Landing(gs, self.members, brake_s=brake_s, on_arrival=on_arrival)
        self.diverged: list[tuple[int, str]] = []
        """(sysid, why) of the vehicles taken out of the swarm for not following it."""
        self.progress: dict = {}
        """Distance to goal, formation error and minimum separation at the last tick (m)."""
        self.arrived = False
        self.result = MissionResult(state=S.PENDING)
        self.control = ControlLoop(self)
        self.supervisor = Supervisor(self)
        self.next_publish_s = 0.0
        """Mission time the mission record is next republished on the mesh, s."""
        self._initial = [v.key for v in vehicles]
        self._subscriptions: list = []
        self.fault: str | None = None
        """What raised inside a control step run from the ground station's callbacks, until
        the next pass acts on it (:meth:`fail_safe`)."""
        self._on_message = self._guarded(self.control.on_message)
        self._step_if_waiting = self._guarded(self.control.step_if_waiting)
        for v in vehicles:
            self.add_member(v)

    # ------------------------------------------------------------ public

    def abort(self, reason: str = "abort requested", *, land: bool = True) -> None:
        """Brake and hold, then land unless ``land`` is False (the vehicles keep holding).

        Thread-safe: the loop acts on it at its next pass.
        """
        self.landing.request(reason, land=land)

    @property
    def clock_s(self) -> float:
        """Mission time, s (vehicle time; 0 when the mission object was made)."""
        return self.clock.t_s

    @property
    def telemetry(self):
        """The SwarmTelemetry recording the mission; None when not (or no longer) recording."""
        return self.recording.telemetry

    @telemetry.setter
    def telemetry(self, telemetry) -> None:
        self.recording.telemetry = telemetry

    @property
    def log_error(self) -> str:
        """Why recording stopped mid-mission, if it did (the mission flies on)."""
        return self.recording.error

    @log_error.setter
    def log_error(self, error: str) -> None:
        self.recording.error = error

    def recording_stopped(self, error: str) -> None:
        """Another writer of the mission's log (its /mavlink/raw, which said so) failed: the
        disk, not the flight. Keep why, record no more, fly on."""
        self.recording.stop(error, self.clock_s, said=True)

    @property
    def separation_alarms(self) -> int:
        """Times two vehicles came closer than the separation limit (each logged)."""
        return self.separation.count

    @property
    def loop(self) -> dict | None:
        """The control loop's health over the last window (see :mod:`gcs.mission.health`)."""
        return self.health.loop

    @property
    def degraded(self) -> bool:
        """The loop could not keep up in the last window (reported; streams were lowered)."""
        return self.health.degraded

    @property
    def _latency(self):
        """Every command's latency, s (the benchmarks read it under this name)."""
        return self.health.latency_s

    def record(self) -> dict:
        """The mission as the mesh carries it (plain JSON types): all a standalone agent needs."""
        ref = self.reference
        begun = None if ref is None else (ref.start_enu_m, self.clock_s - self.path_start_s)
        return mission_record(
            mission_id=self.mission_id,
            name=self.name,
            state=self.state,
            goal=self.goal,
            params=self.params,
            obstacles=self.obstacles,
            home=self.home,
            altitude_m=self.altitude_m,
            rate_hz=1.0 / self.period_s,
            arrive_m=self.arrive_m,
            hold_s=self.hold_s,
            on_arrival=self.on_arrival,
            path=self.path,
            path_begun=begun,
        )

    @classmethod
    def from_record(
        cls,
        gs: StationPort,
        mesh: MeshPort,
        vehicles: list[VehicleRecord],
        record: dict,
        *,
        adjust_params: Callable[[SwarmParams], SwarmParams] | None = None,
        **kw,
    ) -> SwarmMission:
        """A follower of the mission a central part published (see :meth:`record`).

        ``adjust_params`` may change the published parameters for this agent
        (its own k-nearest, say). MissionError naming the field when the record
        is not a usable mission.
        """
        settings = mission_settings(record, adjust_params=adjust_params)
        return cls(gs, mesh, vehicles, central=False, **settings, **kw)

    def flying(self) -> list[Member]:
        """The members flying with the swarm now (not lost)."""
        return [m for m in self.members.values() if m.phase == P.FLYING and not m.vehicle.lost]

    def ids(self) -> set[int]:
        """Agent ids of this mission's own vehicles."""
        return {m.vehicle.agent_id for m in self.members.values()}

    # ------------------------------------------------------------ the loop

    def run(self, *, timeout_s: float = 300.0) -> MissionResult:
        """Fly the mission to its end (or ``timeout_s`` of wall time); returns the result."""
        self.start(timeout_s=timeout_s)
        try:
            while self.poll():
                self.gs.pump(0.01)
        finally:
            result = self.finish()
        return result

    def after_watchdog_stall(self, fail: bool, why: str) -> None:
        """The loop is back from a stall in which a watchdog braked the vehicles
        (:func:`gcs.watchdog.stall_verdict` gives ``fail`` and ``why``).

        A starved loop (back within ``STUCK_S``) flies on from where its vehicles were
        stopped: the filter plans the next commands over the hold they really had and
        the governor slows or brakes the swarm while the loop stays late; said as a
        WARNING. A loop that was stuck past ``STUCK_S`` fails the mission, braked and
        held: what it was doing is long gone.
        """
        if fail:
            self.say(self.clock_s, fx.LOG_ERROR, why)
            self.fail(why)
        else:
            self.say(self.clock_s, fx.LOG_WARNING, why)

    def start(self, *, timeout_s: float = 300.0) -> None:
        """Subscribe and begin preparing; then call :meth:`poll` after every pump.

        This split lets one ground-station loop fly several missions (the REST
        service); :meth:`run` is start, pump and poll until done, finish.
        """
        self.result = MissionResult(state=S.PENDING)
        self._subscriptions = [
            # Pulled by the control loop's drain (gcs.mesh.Mesh.pull_states), on its thread.
            self.mesh.on_states(self.control.inbox.put, pulled=True),
            self.mesh.on_liveliness(lambda sysid, alive: self.control.gone.put((sysid, alive))),
        ]
        if not self.central:
            self._subscriptions.append(self.mesh.on_mission(self._on_central))
        # Guarded: an error in a step run from the pump must not unwind the ground station's
        # loop (and every other mission with it); it is kept, and the next pass fails safe.
        self.gs.on_message.append(self._on_message)
        self.gs.after_link.append(self._step_if_waiting)
        self.set_state(S.PREPARING)
        self._deadline = self.gs.now_s() + timeout_s
        self._timeout_s = timeout_s
        self._next_tick = self.clock_s
        self._next_wall_tick = self.gs.now_s() + 1.0

    def poll(self) -> bool:
        """One pass of the mission after a pump; False once it has ended.

        Never raises for the mission's own faults: see :meth:`fail_safe`.
        """
        if self.state in TERMINAL:
            return False
        if self.fault is not None:
            self.fail_safe(self.fault)
            return False
        try:
            return self._poll()
        except Exception as e:
            log.exception("mission %s: a pass raised", self.mission_id)
            self.fail_safe(_describe(e))
            return False

    def _guarded(self, callback: Callable) -> Callable:
        """``callback`` as the ground station calls it, its errors kept in :attr:`fault`."""

        def guarded(*args) -> None:
            if self.fault is not None or self.state in TERMINAL:
                return
            try:
                callback(*args)
            except Exception as e:
                log.exception("mission %s: a control step raised", self.mission_id)
                self.fault = _describe(e)

        return guarded

    def fail_safe(self, error: str) -> None:
        """A fault of the mission's own code: brake every vehicle of it that is armed and
        in its control mode, tell it to hold, and end ``failed`` naming the error.

        Each step is on its own, so that the part that raised (the recorder, the mesh)
        cannot keep the vehicles from being braked.
        """
        reason = f"fail-safe: the control loop raised {error}; every vehicle braked and held"
        for m in self.members.values():
            v = m.vehicle
            try:
                if v.lost or not v.armed or not v.flavour.in_control(v):
                    continue
                self.gs.send_velocity(v, np.zeros(3))  # brake where it is
                self.gs.hold(v, wait=False)  # and stay (PX4: Hold)
                m.phase = P.DONE
            except Exception:
                log.exception("mission %s: braking vehicle %s failed", self.mission_id, v.key)
        self.reason = reason
        log.error("mission %s failed: %s", self.mission_id, reason)
        try:
            self.recording.event(self.clock_s, fx.LOG_ERROR, reason)
        except Exception:
            log.exception("mission %s: the fail-safe event was not recorded", self.mission_id)
        try:
            self.set_state(S.FAILED)
        except Exception:
            log.exception("mission %s: announcing the failure raised", self.mission_id)
            self.state = S.FAILED

    def _poll(self) -> bool:
        if self.gs.now_s() > self._deadline:
            self.fail(f"not finished after {self._timeout_s:g} s")
            return False
        if self.control.due:
            self.control.step_due()
        if self.landing.abort_reason is not None and self.state != S.LANDING:
            self._begin_abort()
        for m in list(self.members.values()):
            if m.phase == P.PREPARING:
                failed = self.preparation.step(m)
                if failed is not None:
                    self._member_failed(m, failed)
            elif m.pending is not None and m.phase in (P.LANDING, P.DONE):
                self._poll_quietly(m)  # a landing, or a hold
        if self.state == S.PREPARING and self._initial_ready():
            if self.path is not None and self.central:
                self._begin_path()
            self.set_state(S.FLYING)
        elif self.state == S.FLYING and self.path and self.central and self.reference is None:
            self._begin_path()  # no position at the transition: as soon as there is one
        wall = self.gs.now_s()
        if self.clock_s >= self._next_tick or wall >= self._next_wall_tick:
            # On the mission clock, and at least once a second of wall time: when no vehicle
            # reports, the clock stops, but losses must still be noticed and the inbox drained.
            self._next_tick = max(self._next_tick + self.supervise_period_s, self.clock_s)
            self._next_wall_tick = wall + 1.0
            self.supervisor.tick()
        return self.state not in TERMINAL

    def finish(self) -> MissionResult:
        """Unhook from the ground station and the mesh; the result of the mission."""
        if self._on_message in self.gs.on_message:
            self.gs.on_message.remove(self._on_message)
        if self._step_if_waiting in self.gs.after_link:
            self.gs.after_link.remove(self._step_if_waiting)
        for sub in self._subscriptions:
            self.mesh.release(sub)
        self._subscriptions = []
        for m in self.members.values():
            m.endpoint.close()
        result = self.result
        result.state, result.reason, result.arrived = self.state, self.reason, self.arrived
        result.latency_s = np.array(self.health.latency_s)
        return result

    # ------------------------------------------------------------ members

    def add_member(self, v: VehicleRecord) -> Member:
        """Take a vehicle into the mission (MissionError if its agent id is taken)."""
        if v.agent_id in self.ids():
            # Agents, the mesh and the log know a vehicle by its agent id: one per mission.
            raise MissionError(
                f"agent id {v.agent_id} (sysid {v.sysid}) is on two links; give each MAVLink "
                "network its own number (URL#net=K) so every vehicle has a distinct id"
            )
        endpoint = self.mesh.agent(v.agent_id)
        member = Member(vehicle=v, agent=self.agents.add(v.agent_id, endpoint), endpoint=endpoint)
        self.members[v.key] = member
        return member

    def _initial_ready(self) -> bool:
        """Every initial vehicle still heard is ready (the lost ones are not waited for), and
        a follower also waits for the central part to fly."""
        phases = [self.members[k].phase for k in self._initial]
        present = [p for p in phases if p != P.LOST]
        ready = bool(present) and all(p == P.READY for p in present)
        if not self.central:
            ready = ready and self.central_state in (S.FLYING, S.ARRIVED)
        elif ready and self.ready_elsewhere is not None:
            ready = self.ready_elsewhere()
        return ready

    def _member_failed(self, m: Member, reason: str) -> None:
        if self.state == S.PREPARING and m.vehicle.key in self._initial:
            self.fail(f"preparing vehicle {m.vehicle.key}: {reason}")
        else:  # a joiner that could not join: the swarm flies on without it
            log.warning("vehicle %s left out: %s", m.vehicle.key, reason)
            m.phase = P.DONE

    def say(self, t: float, level: int, text: str) -> None:
        """An event for the operator: the log, and /events when recording."""
        (log.warning if level >= fx.LOG_WARNING else log.info)(
            "mission %s: %s", self.mission_id, text
        )
        self.recording.event(t, level, text)

    def _poll_quietly(self, m: Member) -> None:
        try:
            if m.pending is None or m.pending.poll():
                m.pending = None
        except CommandError as e:
            log.warning("vehicle %s: %s", m.vehicle.key, e)
            m.pending = None

    # ------------------------------------------------------------ state, ends

    def set_state(self, state: MissionState) -> None:
        """Enter ``state`` (logged, and the mission record republished at once)."""
        if state != self.state:
            log.info("mission %s: %s", self.mission_id, state)
            self.state = state
            self.publish_mission()
            for hook in self.state_hooks:
                hook(state)

    def publish_mission(self) -> None:
        """The mission record on the mesh (the central part), and when to do it again."""
        if self.central:
            # With its clock now, and where its log's time begins: a follower's part of the
            # log is put on this timeline (see :func:`gcs.workers.log_start_ns`).
            clock = {"clock_s": self.clock_s, "log_start_ns": self.log_start_ns}
            self.mesh.publish_mission({**self.record(), **clock})
        self.next_publish_s = self.clock_s + 1.0

    def _begin_path(self, start_enu_m: np.ndarray | None = None, elapsed_s: float = 0.0) -> None:
        pathing.begin_path(self, start_enu_m, elapsed_s)

    def replan_if_stalled(self, t: float, centre_enu_m: np.ndarray) -> None:
        """See :func:`.pathing.replan_if_stalled` (the supervisor calls it every tick)."""
        pathing.replan_if_stalled(self, t, centre_enu_m)

    def _on_central(self, record: dict) -> None:
        """A follower hears the central part: an abort there is an abort here, and its
        path's start is ours."""
        if not isinstance(record, dict) or record.get("mission_id") != self.mission_id:
            return
        self.central_state = record.get("state")
        self.central_heard_s = self.gs.now_s()
        begun = record.get("path") or {}
        if self.path is not None and self.reference is None and "start_enu_m" in begun:
            try:
                start = np.asarray(begun["start_enu_m"], dtype=float).reshape(3)
                self._begin_path(start, float(begun["elapsed_s"]))
            except (KeyError, TypeError, ValueError) as e:
                log.error("mission %s: the central part's path start: %s", self.mission_id, e)
        if (
            self.central_state in (S.ABORTING, S.ABORTED, S.FAILED)
            and self.landing.abort_reason is None
        ):
            self.abort_follows_central = True
            self.abort(f"the central part's mission is {self.central_state}")

    def fail(self, reason: str) -> None:
        """End ``failed``: the flying vehicles are braked to a hold, not landed."""
        self.reason = reason
        log.error("mission %s failed: %s", self.mission_id, reason)
        for m in self.members.values():
            if m.phase == P.FLYING and not m.vehicle.lost:
                self.gs.send_velocity(m.vehicle, np.zeros(3))  # brake to a hold
                self.gs.hold(m.vehicle, wait=False)  # and stay there (PX4: Hold)
        self.set_state(S.FAILED)

    def on_arrived(self) -> None:
        """The swarm arrived: brake, then hold (done) or land as ``on_arrival`` says."""
        self.landing.brake(self.flying())
        if self.on_arrival == "hold":
            for m in self.flying():
                self.landing.hold(m)  # DONE once every hold is answered (the supervisor)
        else:
            self.land_all(S.LANDING)

    def _begin_abort(self) -> None:
        if self.state in TERMINAL or self.state == S.ABORTING:
            return
        log.warning("mission %s aborted: %s", self.mission_id, self.landing.abort_reason)
        self.reason = self.landing.abort_reason or ""
        self.landing.begin_abort(self.clock_s, self.flying)
        self.set_state(S.ABORTING)

    def land_all(self, state: MissionState) -> None:
        """Tell every armed vehicle to land, and enter ``state``."""
        self.landing.land_all()
        self.set_state(state)


def _describe(e: BaseException) -> str:
    """An error as one line of a mission's reason: its type, and its text cut at 200."""
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text[:200]}{'...' if len(text) > 200 else ''}"
