"""The ground station as a service: missions started, watched and aborted from other threads.

One thread owns the MAVLink links and the Zenoh mesh (the ground station's
event loop is single-threaded) and flies every mission; other threads (the
REST API) talk to it only through this class: :meth:`SwarmService.submit`
and :meth:`SwarmService.abort` queue work for the loop, and
:meth:`SwarmService.vehicles` returns snapshots the loop publishes ten times
a second. Missions and their progress are kept in a
:class:`~gcs.history.MissionHistory`; each mission records
``<runs_dir>/<id>/run.mcap`` with its vehicles' MAVLink packets, and its
topics go to :attr:`SwarmService.live` (a :class:`~flightlog.live.LiveBus`)
as they are written, with the fleet's poses: what the web console
and a Foxglove live server read.

Safety: the loop fails safe. Whatever raises in a mission's pass or control
step fails that mission with its vehicles braked and held
(:meth:`gcs.mission.SwarmMission.fail_safe`); whatever raises elsewhere in a
pass fails every live mission the same way, and the loop goes on serving
the next; a loop that stops passing is braked behind its back by a
dead-man's switch on its own thread (:class:`gcs.watchdog.LoopWatchdog`),
and its missions fail once it is back. :meth:`SwarmService.health` says the
truth of it for ``/healthz``. A vehicle of a flying mission found outside the geofence aborts
that mission to a hold; when the service stops, flying vehicles are braked
to a hold and their missions marked interrupted; vehicles of missions that
were interrupted by a dead service are told to hold when they are heard again.

Why it is a little over 400 lines: the loop thread and the thread-safe
surface the API calls are one object with one lock; what is not (the
requests and work items, a mission's log, the vehicle snapshots) is apart
in :mod:`gcs.requests`, :mod:`gcs.runlog` and :mod:`gcs.snapshot`.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
from shapely.geometry import Polygon

from flightlog import foxglove as fx
from flightlog.errors import FlightLogError
from flightlog.live import LiveBus
from gcs.energy import fleet_refusal
from gcs.errors import GcsError
from gcs.fence import Fence, FenceError, FenceFrame
from gcs.frame import MissionFrame
from gcs.geofence import Geofence
from gcs.history import LIVE, MissionHistory, MissionRow
from gcs.mavlink.fleet import VehicleRecord
from gcs.mavlink.station import GroundStation
from gcs.mesh import Mesh, default_listen
from gcs.mission import SwarmMission
from gcs.mission.states import TERMINAL
from gcs.requests import (  # the request and its refusals are the service's API too
    AbortWork,
    ConflictError,
    MissionRequest,
    NotFoundError,
    RequestError,
    StartWork,
    choose_vehicles,
)
from gcs.runlog import RunLog, mission_telemetry
from gcs.snapshot import publish_fleet, vehicle_row
from gcs.stats import ServiceTotals
from gcs.watchdog import ClockScaledBound, LoopWatchdog, stall_verdict
from swarm_core import Goal
from swarm_core.codec import path_to_record
from swarm_core.path import max_path_speed_mps
from swarm_core.planner import PlanError
from swarm_core.routing import route
from swarm_mavlink.geo import Home

log = logging.getLogger("gcs.service")

SNAPSHOT_PERIOD_S = 0.1
PROGRESS_PERIOD_S = 1.0
"""How often a flying mission's progress is written to the history."""
LOOP_FAULTS_DEAD = 20
"""Faults of the loop's own pass (not a mission's) within ``LOOP_FAULT_WINDOW_S`` after
which it is given up as dead: it stops, its vehicles braked, and /healthz says so."""
LOOP_FAULT_WINDOW_S = 10.0
LOOP_DEAD_S = 10.0
"""A loop stuck this long is dead: the HEARTBEAT stops too, so that each vehicle's own
GCS failsafe takes over as it would for a ground station that died."""
LOOKAHEAD_S = 1.0
"""A vehicle that will be outside the fence this soon at its velocity is held before it
leaves: a second at 6 m/s is 6 m, what a braking quadrotor needs."""


@dataclass
class _Live:
    row_id: str
    mission: SwarmMission
    log: RunLog | None
    """None when the mission could not be recorded (it flies all the same)."""
    keys: set
    last_state: str = "pending"
    next_progress_s: float = 0.0


class SwarmService:
    """Links, mesh and missions behind a thread-safe face."""

    def __init__(
        self,
        urls: list[str],
        *,
        history: MissionHistory,
        runs_dir: Path | str,
        swarm_id: str = "swarm",
        zenoh_listen: Sequence[str] = (),
        zenoh_connect: Sequence[str] = (),
        home: Home | None = None,
        geofence: Geofence | Fence | None = None,
        rate_hz: float = 10.0,
        mission_timeout_s: float = 900.0,
        gcs_sysid: int = 255,
        signing_key: bytes | None = None,
        live: LiveBus | None = None,
    ) -> None:
        self.urls = list(urls)
        self.history = history
        self.runs_dir = Path(runs_dir)
        self.swarm_id = swarm_id
        self.zenoh_listen, self.zenoh_connect = list(zenoh_listen), list(zenoh_connect)
        fence = geofence.to_fence() if isinstance(geofence, Geofence) else geofence
        self.fence: Fence = fence if fence is not None else Geofence().to_fence()
        """Where the swarm may go (ArduPilot's fence model); replaced whole by set_fence."""
        self._fence_frame: FenceFrame | None = None
        self.rate_hz = rate_hz
        self.mission_timeout_s = mission_timeout_s
        self.gcs_sysid = gcs_sysid
        self.signing_key = signing_key
        self._commands: queue.SimpleQueue[StartWork | AbortWork] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._snapshot: list[dict] = []
        self._held: dict[int, str] = {}
        """vehicle id -> id of the live mission holding it (pending ones included)."""
        self._live: dict[str, _Live] = {}
        self._hold_on_sight: set[int] = set()
        self._frame: MissionFrame | None = None if home is None else MissionFrame(home)
        """The mission frame: the configured home, else the first home heard."""
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self.on_snapshot: list[Callable[[], None]] = []
        self.live = live or LiveBus()
        """Every mission's topics as they are written, and the fleet's poses: the console's
        and the Foxglove live server's source."""
        self.totals = ServiceTotals()
        """Counts of the missions that ended (a live one's: :func:`gcs.stats.mission_counts`)."""
        self.watchdog: LoopWatchdog | None = None
        """The loop's dead-man's switch, once the loop runs."""
        self._dead: str | None = None
        """Why the loop stopped for good (None while it runs or has not started)."""
        self._targets: tuple[VehicleRecord, ...] = ()
        """The vehicles of live missions, for the watchdog's brake (swapped whole by the loop,
        read by the watchdog's thread)."""
        self._faults: list[float] = []
        """When the loop's own pass last raised (within the window)."""
        self.loop_faults = 0
        """Faults caught in the loop since the start (a mission's, or the pass's)."""
        self._stall_bound_s = ClockScaledBound(
            lambda: getattr(getattr(self, "gs", None), "vehicle_clock_rate", 1.0)
        )
        """The watchdog's bound (wall s), on the vehicles' smoothed clock rate."""

    # ------------------------------------------------------------ lifecycle

    def start(self, *, timeout_s: float = 15.0) -> None:
        """Open the history, the links and the mesh (in the loop thread); errors are raised here."""
        for row in self.history.open():
            log.warning("mission %s was interrupted (%s)", row.id, row.reason)
            self._hold_on_sight.update(row.vehicles)
        self._thread = threading.Thread(target=self._loop, name="gcs-loop", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise GcsError(f"the ground-station loop did not start within {timeout_s:g} s")
        if self._error is not None:
            self._thread.join(timeout=5)
            raise self._error

    def stop(self, *, timeout_s: float = 15.0) -> None:
        """Brake flying vehicles to a hold, finish every log, mark live missions interrupted."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
        self.history.close()

    def __enter__(self) -> SwarmService:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------ queries (any thread)

    @property
    def home(self) -> Home | None:
        """Origin of the mission frame: the configured home, else the first vehicle's home."""
        return None if self._frame is None else self._frame.home

    def health(self) -> dict:
        """Whether the flight loop is alive and passing: ``ok``, the ``reason`` when not, and
        the loop's last-pass age (s). /healthz answers 503 when ``ok`` is False, so that a
        supervisor (a compose healthcheck) restarts a service whose loop is dead."""
        dog, thread = self.watchdog, self._thread
        age = None if dog is None else dog.age_s()
        reason = ""
        if self._dead is not None:
            reason = f"the flight loop is dead: {self._dead}"
        elif thread is None or not thread.is_alive() or dog is None:
            reason = "the flight loop is not running"
        elif dog.stalled:
            reason = f"the flight loop has not passed for {age:.2f} s"
        return {"ok": not reason, "reason": reason, "loop_age_s": age}

    def vehicles(self) -> list[dict]:
        """The last fleet snapshot (at most 0.1 s old), one plain dict per vehicle."""
        with self._lock:
            return list(self._snapshot)

    def vehicle(self, vehicle_id: int) -> dict:
        """One vehicle by id (network * 256 + sysid; the sysid on a single network)."""
        for v in self.vehicles():
            if v["id"] == vehicle_id:
                return v
        raise NotFoundError(f"no vehicle with id {vehicle_id}")

    def live_missions(self) -> list[tuple[str, SwarmMission, RunLog | None]]:
        """The missions flying now: id, mission, log (read-only use: the loop thread owns them)."""
        return [(mid, live.mission, live.log) for mid, live in list(self._live.items())]

    def missions(self, *, limit: int = 1000) -> list[MissionRow]:
        return self.history.list(limit=limit)

    def mission(self, mission_id: str) -> MissionRow:
        row = self.history.get(mission_id)
        if row is None:
            raise NotFoundError(f"no mission {mission_id!r}")
        return row

    # ------------------------------------------------------------ commands (any thread)

    def submit(self, req: MissionRequest) -> MissionRow:
        """Accept a mission (checked now, flown by the loop); RequestError or ConflictError."""
        health = self.health()
        if not health["ok"]:  # it would stay pending for ever
            raise ConflictError(f"the ground station cannot fly it now: {health['reason']}")
        if self._frame is None:
            raise ConflictError("no vehicle has reported its home yet: the swarm has no frame")
        fence = self.fence_frame() if req.fence is None else self._fence_for(req.fence)
        assert fence is not None  # there is a frame
        fence.check_goal(req.goal_enu_m)
        fence.check_obstacles(req.obstacles)
        if req.path is not None:
            req.path.check_speeds(max_path_speed_mps(req.params.saturation))
        snapshot = {v["id"]: v for v in self.vehicles()}
        with self._lock:
            chosen = choose_vehicles(req.vehicles, snapshot, self._held)
        req = self._routed(req, fence, [snapshot[s] for s in chosen])
        with self._lock:
            chosen = choose_vehicles(req.vehicles, snapshot, self._held)
            short = fleet_refusal(
                [snapshot[k] for k in chosen],
                req.goal_enu_m,
                outer_max_mps=req.params.saturation.outer_max_mps,
                altitude_m=req.altitude_m,
                path=req.path,
                on_arrival=req.on_arrival,
            )
            if short is not None:
                raise RequestError(short)
            mission_id = uuid.uuid4().hex[:12]
            log_path = self.runs_dir / mission_id / "run.mcap"
            record = {**req.record, "flown": flown_record(req)}
            row = self.history.add(mission_id, chosen, record, str(log_path))
            if req.fence is not None:
                self.fence = req.fence
            for s in chosen:
                self._held[s] = mission_id
        self._commands.put(StartWork(mission_id, req, chosen))
        return row

    def _routed(self, req: MissionRequest, fence: FenceFrame, rows: list[dict]) -> MissionRequest:
        """The request with the path it flies: its own (kept inside the fence), or one planned
        around the obstacles when the field alone would not bring the swarm home (also
        inside the fence); RequestError when there is no way. The start is where the
        chosen vehicles are, at the mission's altitude."""
        here = [r["position_enu_m"] for r in rows if r["position_enu_m"] is not None]
        start = np.mean(here, axis=0) if here else np.zeros(3)
        start[2] = req.altitude_m
        if req.path is not None:
            points = np.array([w.position_enu_m for w in req.path.waypoints])
            fence.check_path(points, start_enu_m=start)
            return req
        keep_in, keep_out = fence.keep_in, fence.keep_out
        try:  # the straight line may leave a concave inclusion zone: then it is planned
            fence.check_path(np.asarray(req.goal_enu_m, dtype=float)[None], start_enu_m=start)
            leaves = None
        except FenceError as e:
            leaves = f"the straight line to the goal leaves the fence: {e}"
        if leaves is None and not req.obstacles and not keep_out:
            return req  # nothing to go around
        try:
            found = route(
                start,
                req.goal_enu_m,
                req.obstacles,
                req.params,
                n_agents=len(rows),
                keep_in=keep_in if isinstance(keep_in, Polygon) else None,
                keep_out=tuple(p for p in keep_out if isinstance(p, Polygon)),
                force=leaves,
            )
        except PlanError as e:
            raise RequestError(f"no way to the goal: {e}") from e
        if found is None:
            return req
        points = np.array([w.position_enu_m for w in found.path.waypoints])
        fence.check_path(points, start_enu_m=start)
        return dataclasses.replace(req, path=found.path, planned=found.reason)

    def fence_frame(self) -> FenceFrame | None:
        """The fence in the mission frame (None before the swarm has a home)."""
        frame, cached = self._frame, self._fence_frame
        if frame is None:
            return None
        if cached is None or cached.fence is not self.fence or cached.home != frame.home:
            cached = self._fence_frame = self.fence.in_frame(frame.home)
        return cached

    def set_fence(self, fence: Fence) -> None:
        """Enforce ``fence`` from now on (PUT /fence). FenceError when it is unusable here (no
        room left by its margin) and ConflictError when a vehicle of a live mission would
        be outside it at once: the fence stays as it was."""
        new = None if self._frame is None else self._fence_for(fence)
        self.fence = fence
        for live in list(self._live.values()):  # their safety filters keep to the new one
            live.mission.agents.walls_of = None if new is None else new.walls

    def _fence_for(self, fence: Fence) -> FenceFrame:
        """``fence`` in the mission frame, checked against the live missions' vehicles (see
        set_fence); nothing changes."""
        assert self._frame is not None
        new = fence.in_frame(self._frame.home)  # FenceError: unusable here
        held = set(self._held)
        for r in self.vehicles():
            if r["id"] in held and r["position_enu_m"] is not None:
                why = new.breach(r["position_enu_m"])
                if why is not None:
                    raise ConflictError(
                        f"vehicle {r['id']} of a live mission would be outside the new "
                        f"fence ({why}); abort or wait for the mission first"
                    )
        return new

    def abort(self, mission_id: str, reason: str = "aborted by the operator") -> MissionRow:
        row = self.mission(mission_id)
        if row.state in LIVE:
            self._commands.put(AbortWork(mission_id, reason))
        return row

    # ------------------------------------------------------------ the loop (its thread)

    def _loop(self) -> None:
        try:
            gs = GroundStation(
                self.urls,
                sysid=self.gcs_sysid,
                position_hz=self.rate_hz,
                signing_key=self.signing_key,
            )
            gs.open()
            listen = default_listen(self.zenoh_listen, self.zenoh_connect)
            mesh = Mesh(self.swarm_id, listen=listen, connect=self.zenoh_connect)
            try:
                mesh.open()
            except Exception:
                gs.close()
                raise
        except BaseException as e:  # reported to start()'s caller
            self._error = e
            self._ready.set()
            return
        self.gs, self.mesh = gs, mesh
        gs.tap(self._raw)
        self.watchdog = dog = LoopWatchdog(
            brake=self._watchdog_brake,
            armed=lambda: bool(self._targets),
            stall_s=self._stall_bound_s,
        )
        dog.start()
        self._ready.set()
        next_snapshot = 0.0
        why_stopped = "the service stopped"
        try:
            while not self._stop.is_set():
                dog.beat()
                stall = dog.take_stall()
                if stall is not None:
                    self._after_stall(stall)
                self._guard("the links' pump", gs.pump, 0.01)
                self._guard("a queued request", self._do_commands)
                for live in list(self._live.values()):
                    try:
                        self._poll(live)
                    except Exception as e:  # the service's part of it (the history, the log)
                        self._fault_live(live, e)
                now = time.monotonic()
                if now >= next_snapshot:
                    next_snapshot = now + SNAPSHOT_PERIOD_S
                    self._guard("the fleet snapshot", self._publish_snapshot)
                    self._targets = self._live_vehicles()
        except BaseException as e:
            self._dead = f"{type(e).__name__}: {e}"
            why_stopped = f"the flight loop died ({self._dead})"
            log.critical("the ground-station loop failed: %s", self._dead, exc_info=True)
            raise
        finally:
            dog.stop()
            for live in list(self._live.values()):
                try:
                    self._interrupt(live, why_stopped)
                except Exception:
                    log.exception("mission %s: interrupting it raised", live.row_id)
            if self._dead is None and not self._stop.is_set():
                self._dead = "the loop ended"
            mesh.close()
            gs.close()

    def _guard(self, what: str, step: Callable, *args) -> None:
        """Run one piece of a pass; an error fails every live mission safe, and the loop goes
        on. Past ``LOOP_FAULTS_DEAD`` of them in ``LOOP_FAULT_WINDOW_S`` it is given up
        (GcsError out of the loop: dead, braked, /healthz 503)."""
        try:
            step(*args)
        except Exception as e:
            self.loop_faults += 1
            log.exception("the flight loop: %s raised", what)
            now = time.monotonic()
            self._faults = [t for t in self._faults if now - t < LOOP_FAULT_WINDOW_S] + [now]
            for live in list(self._live.values()):
                self._fault_live(live, e, where=what)
            if len(self._faults) >= LOOP_FAULTS_DEAD:
                raise GcsError(
                    f"{len(self._faults)} faults in {LOOP_FAULT_WINDOW_S:g} s, the last in "
                    f"{what}: {type(e).__name__}: {e}"
                ) from e

    def _fault_live(self, live: _Live, e: BaseException, *, where: str = "") -> None:
        """A live mission hit by a fault outside its own guards: failed safe, and closed."""
        if not where:
            self.loop_faults += 1
            log.exception("mission %s: the service's part of its pass raised", live.row_id)
        error = f"{type(e).__name__}: {e}" + (f" (in {where})" if where else "")
        m = live.mission
        if m.state not in TERMINAL:
            m.fail_safe(error[:300])
        try:
            self._close(live)
        except Exception:
            log.exception("mission %s: closing it after a fault raised", live.row_id)
            self._live.pop(live.row_id, None)
            self._end(live.row_id, "failed", m.reason or error[:300])

    def _live_vehicles(self) -> tuple[VehicleRecord, ...]:
        """The vehicles of live missions, as the watchdog brakes them."""
        fleet = self.gs.fleet.vehicles
        return tuple(fleet[k] for live in self._live.values() for k in live.keys if k in fleet)

    def _watchdog_brake(self, age_s: float) -> None:
        """The watchdog's brake, on its own thread: every vehicle of a live mission
        (:meth:`GroundStation.brake_now`: link sends only); stuck past ``LOOP_DEAD_S``,
        the HEARTBEAT stops too."""
        self.gs.brake_now(self._targets)
        if age_s > LOOP_DEAD_S and self._dead is None:
            # For good: a service whose vehicles were handed to their own failsafe must be
            # restarted (/healthz says 503 from now on), not quietly pick up again.
            self._dead = f"stuck for {age_s:.0f} s; the HEARTBEAT was stopped"
            self.gs.stop_heartbeat(f"the flight loop has been stuck for {age_s:.0f} s")

    def _after_stall(self, stall_s: float) -> None:
        """The loop is back from a stall in which the watchdog braked its vehicles.

        A starved loop (back within ``STUCK_S``) flies on from where its vehicles were
        stopped: the filter plans the next commands over the hold they really had and
        the governor slows or brakes the swarm while the loop stays late; said as a
        WARNING. A loop that was stuck past ``STUCK_S`` fails its missions, braked and
        held: what they were doing is long gone.
        """
        fail, why = stall_verdict(stall_s, self._stall_bound_s())
        for live in list(self._live.values()):
            if live.mission.state not in TERMINAL:
                live.mission.after_watchdog_stall(fail, why)

    def _do_commands(self) -> None:
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            if isinstance(cmd, StartWork):
                self._start(cmd.mission_id, cmd.req, cmd.vehicle_ids)
            elif isinstance(cmd, AbortWork):
                live = self._live.get(cmd.mission_id)
                if live is not None:
                    live.mission.abort(cmd.reason)

    def _start(self, mission_id: str, req: MissionRequest, ids: list[int]) -> None:
        by_id = {v.agent_id: v for v in self.gs.vehicles}
        vehicles = [by_id[s] for s in ids if s in by_id and not by_id[s].lost]
        if len(vehicles) != len(ids):
            gone = sorted(set(ids) - {v.agent_id for v in vehicles})
            self._end(mission_id, "failed", f"vehicles {gone} were lost before the start")
            return
        path = self.runs_dir / mission_id / "run.mcap"
        goal = Goal(position_enu_m=req.goal_enu_m)
        try:
            run_log = RunLog.create(
                path,
                ids=ids,
                params=req.params,
                goal=goal,
                obstacles=req.obstacles,
                home=cast(MissionFrame, self._frame).home,  # submit() refuses a mission without one
                name=req.name or mission_id,
                control_rate_hz=self.rate_hz,
                live=self.live.sink(mission_id),
            )
        except (OSError, GcsError, FlightLogError) as e:
            # An unwritable or full disk must not keep the swarm on the ground: fly, say so.
            log.error("mission %s: not recorded: %s", mission_id, e)
            self.history.update(mission_id, reason=f"log not recorded: {e}")
            run_log = None
        if run_log is None:  # the operator still sees it live
            telemetry = mission_telemetry(
                self.live.sink(mission_id),
                ids=ids,
                params=req.params,
                goal=goal,
                obstacles=req.obstacles,
                home=cast(MissionFrame, self._frame).home,
                name=req.name or mission_id,
                control_rate_hz=self.rate_hz,
            )
        else:
            telemetry = run_log.telemetry
        try:
            mission = self._mission(mission_id, req, vehicles, goal, telemetry)
        except GcsError as e:
            if run_log is not None:
                run_log.abandon(str(e))
            self._end(mission_id, "failed", str(e))
            return
        if run_log is None:
            mission.log_error = f"log not recorded ({path})"
        else:
            run_log.follow(mission)
        for note in req.notes:
            mission.say(0.0, fx.LOG_WARNING, note)
        live = _Live(mission_id, mission, run_log, {v.key for v in vehicles})
        self._live[mission_id] = live
        mission.start(timeout_s=self.mission_timeout_s)
        self._poll(live)

    def _mission(self, mission_id, req, vehicles, goal, telemetry) -> SwarmMission:
        fence = self.fence_frame()
        keep_in = None if fence is None else fence.keep_in
        return SwarmMission(
            self.gs,
            self.mesh,
            vehicles,
            goal=goal,
            params=req.params,
            obstacles=req.obstacles,
            mission_home=cast(MissionFrame, self._frame).home,
            altitude_m=req.altitude_m,
            rate_hz=self.rate_hz,
            on_arrival=req.on_arrival,
            telemetry=telemetry,
            mission_id=mission_id,
            name=req.name,
            keep_history=False,
            path=req.path,
            planned=req.planned,
            keep_in=keep_in if isinstance(keep_in, Polygon) else None,
            keep_out=() if fence is None else tuple(fence.keep_out),
            fence=fence,
        )

    def _poll(self, live: _Live) -> None:
        m = live.mission
        running = m.poll()
        if m.state != live.last_state:
            live.last_state = m.state
            self.history.update(
                live.row_id,
                state=m.state,
                reason=_reason(m.reason, m.log_error),
                arrived=m.arrived,
                progress=m.progress or None,
            )
        elif m.progress and time.monotonic() >= live.next_progress_s:
            live.next_progress_s = time.monotonic() + PROGRESS_PERIOD_S
            self.history.update(live.row_id, progress=m.progress)
        if not running:
            self._close(live)

    def _close(self, live: _Live, *, state: str | None = None, reason: str | None = None) -> None:
        m = live.mission
        result = m.finish()
        state, reason = state or result.state, reason if reason is not None else result.reason
        aborted = None if state == "done" else reason or state
        if live.log is not None:
            live.log.finish(m, aborted=aborted)
        elif m.telemetry is not None:  # unrecorded, live only: the console hears the end
            m.telemetry.finish(m.clock_s, aborted=aborted)
        self._live.pop(live.row_id, None)
        self.live.end(live.row_id)
        self.totals.ended(m, live.log)
        progress = dict(m.progress)
        if live.log is not None:
            progress["log_messages"] = live.log.recorder.messages_written  # to check the file by
        self._end(
            live.row_id,
            state,
            _reason(reason, m.log_error),
            arrived=result.arrived,
            progress=progress,
        )

    def _end(self, mission_id: str, state: str, reason: str, **kw) -> None:
        self.history.update(mission_id, state=state, reason=reason, **kw)
        with self._lock:
            for s in [s for s, mid in self._held.items() if mid == mission_id]:
                del self._held[s]
        log.info("mission %s %s%s", mission_id, state, f" ({reason})" if reason else "")

    def _hold(self, v: VehicleRecord) -> bool:
        """Keep a vehicle left by an interrupted mission where it is; False if it cannot be.

        On ArduCopter its GUID_TIMEOUT has braked it already, and a position target
        keeps it there; on PX4 (which leaves OFFBOARD when setpoints stop) it is Hold.
        """
        if v.flavour.needs_setpoint_stream:
            self.gs.hold(v, wait=False)
            return True
        return self.gs.send_position_hold(v)

    def _interrupt(self, live: _Live, reason: str) -> None:
        for key in live.keys:
            v = self.gs.fleet.vehicles.get(key)
            if v is not None and not v.lost and v.armed:
                self.gs.send_velocity(v, np.zeros(3))  # brake where it is
                if v.flavour.in_control(v):
                    self.gs.hold(v, wait=False)  # and stay (PX4: Hold)
        self._close(live, state="interrupted", reason=reason)

    # ------------------------------------------------------------ snapshots and safety

    def _publish_snapshot(self) -> None:
        now = self.gs.now_s()
        rows = []
        for v in self.gs.vehicles:
            if self._frame is None and v.home is not None:
                self._frame = MissionFrame(v.home)  # the first home heard is the swarm's frame
            rows.append(vehicle_row(v, self._frame, now, self._held.get(v.agent_id)))
            if v.agent_id in self._hold_on_sight and not v.lost and v.pos_ned_m is not None:
                self._hold_on_sight.discard(v.agent_id)
                if v.armed and v.flavour.in_control(v) and self._hold(v):
                    log.warning("vehicle %s was in an interrupted mission: holding it", v.key)
        with self._lock:
            self._snapshot = rows
        if self.live.subscribed:
            publish_fleet(self.live, rows)
        self._check_geofence(rows)
        for callback in self.on_snapshot:
            callback()

    def _check_geofence(self, rows: list[dict]) -> None:
        """A vehicle of a flying mission outside the fence aborts its mission to a hold: the
        vehicles brake and hold where they are. One about to leave (where it will be in
        LOOKAHEAD_S at its velocity) is pushed back by the safety filter, which has the
        fence's walls; a mission flown without the filter is held before it leaves."""
        fence = self.fence_frame()
        if fence is None:
            return
        for live in self._live.values():
            if live.mission.state != "flying":
                continue
            for r in rows:
                if (r["link"], r["sysid"]) not in live.keys or r["position_enu_m"] is None:
                    continue
                here = np.asarray(r["position_enu_m"], dtype=float)
                ahead = here + LOOKAHEAD_S * np.asarray(r["velocity_enu_mps"] or (0, 0, 0))
                why = fence.breach(here)
                if why is not None:
                    what = f"vehicle {r['id']} left the geofence ({why})"
                elif not live.mission.params.safety.enabled:
                    why = fence.breach(ahead)
                    what = f"vehicle {r['id']} was about to leave the geofence ({why})"
                if why is not None:
                    live.mission.abort(what, land=False)
                    break

    # ------------------------------------------------------------ /mavlink/raw

    def _raw(self, direction: str, link: str, sysid: int | None, msg, packet: bytes) -> None:
        """A packet to or from a vehicle of a recorded live mission goes into that one's log."""
        for live in self._live.values():
            if (link, sysid) in live.keys and live.log is not None and live.log.raw is not None:
                live.log.raw.write(direction, link, sysid, msg, packet)
                return


def flown_record(req: MissionRequest) -> dict:
    """The route a mission flies, kept in its history row (GET /missions/{id}/plan): its
    path's waypoints, or its goal, in the mission frame, with its speeds and ends."""
    if req.path is None:
        waypoints = [{"position_enu_m": [float(x) for x in req.goal_enu_m]}]
        cruise = max_path_speed_mps(req.params.saturation)
    else:
        waypoints = path_to_record(req.path)["waypoints"]
        cruise = req.path.shaping.cruise_mps
    return {
        "waypoints": waypoints,
        "cruise_mps": cruise,
        "on_arrival": req.on_arrival,
        "altitude_m": req.altitude_m,
        "planned": req.planned,
    }


def _reason(reason: str, log_error: str) -> str:
    """The mission's reason, with the recording's trouble after it (never hidden)."""
    return "; ".join(x for x in (reason, log_error) if x)
