"""The ground station's event loop: links, stream requests, fleet, commands.

One selector (epoll) serves every link; :meth:`GroundStation.pump` waits for
traffic, folds what arrived into the fleet registry, requests streams from
vehicles heard for the first time, and notices lost ones. The HEARTBEAT is not
the loop's: a thread of its own sends it (:mod:`gcs.mavlink.heartbeat`), so a
busy or stalled loop never sets off the vehicles' GCS failsafe; the loop only
estimates how fast the vehicles' clocks run, which sets the heartbeat's pace.

Commands are request-reply: :meth:`GroundStation.command` sends a COMMAND_LONG
and pumps until its COMMAND_ACK (retrying with ``confirmation`` incremented),
and every result other than ACCEPTED becomes a :class:`~gcs.errors.CommandError`
in one place (:mod:`gcs.mavlink.commands`).
"""

from __future__ import annotations

import logging
import math
import select
import selectors
import time
from collections import deque
from collections.abc import Callable
from typing import cast

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.errors import LinkError
from gcs.mavlink import packets
from gcs.mavlink.commands import PendingCommand
from gcs.mavlink.fleet import LOST_AFTER_S, FleetRegistry, VehicleRecord
from gcs.mavlink.heartbeat import Heartbeat
from gcs.mavlink.links import Link, expand, open_link

log = logging.getLogger("gcs")

STREAMS_HZ = {
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 4.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.2,
}
"""What a swarm needs, requested on first contact (ArduPilot accepts SET_MESSAGE_INTERVAL)."""

RATE_CHECK_S = 0.5
"""How often the loop looks at the vehicles' clocks for :attr:`GroundStation.vehicle_clock_rate`,
s of the ground station's clock (each estimate spans at least 2 s)."""
MAX_QUEUED_TAPS = 100_000
"""Heartbeat packets kept for the taps while the loop does not pump (then the oldest go)."""


class GroundStation:
    """MAVLink links to a fleet; use ``with`` (opens and closes the links)."""

    def __init__(
        self,
        urls: list[str],
        *,
        sysid: int = 255,
        heartbeat_hz: float = 1.0,
        lost_after_s: float = LOST_AFTER_S,
        position_hz: float = 10.0,
        signing_key: bytes | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not urls:
            raise LinkError("no vehicle links given")
        if not (math.isfinite(position_hz) and 0 < position_hz <= 50):
            raise LinkError(f"position_hz must be in (0, 50], got {position_hz}")
        self.streams_hz = {**STREAMS_HZ, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: position_hz}
        """Rates asked of each vehicle: positions at the control rate, as agents step on them."""
        self.urls = [u for url in urls for u in expand(url)]
        self.sysid = sysid
        self.signing_key = signing_key
        self.fleet = FleetRegistry(lost_after_s)
        self.links: dict[str, Link] = {}
        self._clock = clock
        if not (math.isfinite(heartbeat_hz) and heartbeat_hz > 0):
            raise LinkError(f"heartbeat_hz must be > 0, got {heartbeat_hz}")
        self._heartbeat_period_s = 1.0 / heartbeat_hz
        self._heartbeat: Heartbeat | None = None
        self._heartbeat_taps: deque[tuple[Link, bytes, object]] = deque(maxlen=MAX_QUEUED_TAPS)
        """Heartbeats sent by its thread, for the taps, which run in the loop's thread."""
        self._next_rate_check = -math.inf
        self._clock_seen: dict[tuple[str, int], tuple[int, float]] = {}
        self._vehicle_clock_rate = 1.0
        self._selector: selectors.BaseSelector | None = None
        self._acks: dict[tuple[str, int, int], int] = {}
        self.rx_perf_s = 0.0
        """perf_counter() when the link being folded was found readable (control-loop latency)."""
        self.after_link: list[Callable[[], None]] = []
        """Called after each readable link's messages are folded (a batch may be cut there)."""
        self.on_message: list[Callable[[Link, VehicleRecord | None, object], None]] = []
        """Callbacks for every message received (missions, tests)."""
        self._taps: list[Callable[[str, str, int | None, object, bytes], None]] = []

    def open(self) -> None:
        self._selector = selectors.DefaultSelector()
        try:
            for url in self.urls:
                link = open_link(url, sysid=self.sysid, signing_key=self.signing_key)
                self.links[url] = link
                self._selector.register(link, selectors.EVENT_READ, link)
                if self._taps:
                    link.on_send = self._tapped_out
        except LinkError:
            self.close()
            raise
        self._heartbeat = Heartbeat(
            self._send_heartbeats,
            period_s=self._heartbeat_period_s,
            clock_rate=lambda: self._vehicle_clock_rate,
        )
        try:
            self._heartbeat.start()
        except Exception:
            self.close()
            raise

    def close(self) -> None:
        if self._heartbeat is not None:
            self._heartbeat.stop()  # before the links: no send on a closed socket
        for link in self.links.values():
            link.close()
        if self._selector is not None:
            self._selector.close()

    def __enter__(self) -> GroundStation:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def stop_heartbeat(self, reason: str) -> None:
        """Send no more HEARTBEATs, on purpose, while the links stay open.

        For an owner whose control loop has died for good: the vehicles' own GCS
        failsafe then takes over, as it would for a dead ground station, instead of
        a live heartbeat vouching for a loop that no longer flies them. Callable from
        any thread (a watchdog's); logged once, by the call that stopped it. There is
        no resuming: a new GroundStation beats again.
        """
        if self._heartbeat is not None and self._heartbeat.stop():
            log.error("heartbeat stopped: %s (the vehicles' GCS failsafe will take over)", reason)

    def heartbeat_age_s(self) -> float:
        """Wall seconds since our last HEARTBEAT went out on every link (inf before open()).

        For /metrics: it stays under a period (at most 1 / heartbeat_hz) while all is well,
        however busy the loop, and grows once the heartbeat is stopped or failing.
        """
        return math.inf if self._heartbeat is None else self._heartbeat.age_s()

    @property
    def vehicle_clock_rate(self) -> float:
        """Vehicle seconds per ground-station second (1 for real vehicles; K on a K-fold SITL)."""
        return self._vehicle_clock_rate

    @vehicle_clock_rate.setter
    def vehicle_clock_rate(self, rate: float) -> None:
        self._vehicle_clock_rate = rate
        if self._heartbeat is not None:
            self._heartbeat.rate_changed()

    def now_s(self) -> float:
        """The ground station's clock, s (monotonic unless another was given): what command
        deadlines, losses and wall-time timeouts are measured on."""
        return self._clock()

    def pop_ack(self, link: str, sysid: int, command: int) -> int | None:
        """The result of the last COMMAND_ACK for ``command`` from that vehicle, consumed
        (None if none came since the last pop)."""
        return self._acks.pop((link, sysid, command), None)

    def tap(self, callback: Callable[[str, str, int | None, object, bytes], None]) -> None:
        """Call ``callback(direction, link, sysid, msg, packet)`` for every packet: ``"in"``
        as received (sysid: its sender), ``"out"`` as sent (sysid: its vehicle, None for all).

        What /mavlink/raw records: the packets as they went over the wire.
        """
        if not self._taps:
            self.on_message.append(self._tapped_in)
            for link in self.links.values():
                link.on_send = self._tapped_out
        self._taps.append(callback)

    def _tapped_in(self, link: Link, rec: VehicleRecord | None, msg) -> None:
        packet = bytes(msg.get_msgbuf())
        for callback in self._taps:
            callback("in", link.name, msg.get_srcSystem(), msg, packet)

    def _tapped_out(self, link: Link, packet: bytes, msg, sysid: int | None) -> None:
        for callback in self._taps:
            callback("out", link.name, sysid, msg, packet)

    def send(self, vehicle: VehicleRecord, msg) -> None:
        """Send one message to a vehicle on its own link."""
        self.links[vehicle.link].send(msg, vehicle.sysid)

    # ----------------------------------------------------------- the loop

    def _send_heartbeats(self) -> None:
        """One HEARTBEAT on every link (the heartbeat's thread): every link is tried, the
        first failure raised after.

        The taps are not called here: they run in the loop's thread, where what they
        write to (the raw log's recorder, a mission's state) is owned. The packets wait
        in a queue that :meth:`pump` hands them, so /mavlink/raw still holds every one.
        """
        hb = packets.heartbeat()
        error: Exception | None = None
        for link in list(self.links.values()):
            try:
                packet = link.send(hb, tap=False)
            except Exception as e:
                error = error or e
                continue
            if link.on_send is not None:
                self._heartbeat_taps.append((link, packet, hb))
        if error is not None:
            raise error

    def _deliver_heartbeat_taps(self) -> None:
        """The heartbeats sent since the last pump, to each link's ``on_send`` (loop thread)."""
        while self._heartbeat_taps:
            link, packet, msg = self._heartbeat_taps.popleft()
            on_send = link.on_send
            if on_send is not None:
                on_send(link, packet, msg, None)

    def _update_vehicle_clock_rate(self, now: float) -> None:
        """Estimate how fast the vehicles' clocks run against ours (a sped-up SITL).

        A vehicle's GCS failsafe counts its own seconds since our last HEARTBEAT;
        at ``--speedup`` K one heartbeat per wall second would be one per K of
        its seconds, and the failsafe window would shrink K-fold. So the
        heartbeat follows the fastest vehicle clock heard (never slower than
        ``heartbeat_hz`` of wall time; at most 50 times faster).
        """
        rates = []
        for rec in self.fleet.vehicles.values():
            seen = self._clock_seen.get(rec.key)
            if seen is not None and now - seen[1] < 2.0 and rec.time_boot_ms >= seen[0]:
                continue  # measure over at least 2 s of our time
            self._clock_seen[rec.key] = (rec.time_boot_ms, now)
            if seen is not None and not rec.lost and rec.time_boot_ms > seen[0]:
                rates.append((rec.time_boot_ms - seen[0]) / 1000.0 / (now - seen[1]))
        if rates:
            rate = min(max(1.0, max(rates)), 50.0)
            if rate != self._vehicle_clock_rate:
                self.vehicle_clock_rate = rate

    def pump(self, timeout_s: float = 0.1) -> None:
        """Serve the links for up to ``timeout_s`` (returns after the first batch of traffic)."""
        self._deliver_heartbeat_taps()
        now = self._clock()
        if now >= self._next_rate_check:
            self._next_rate_check = now + RATE_CHECK_S
            self._update_vehicle_clock_rate(now)
        wait = max(0.0, timeout_s)
        for key, _ in cast(selectors.BaseSelector, self._selector).select(wait):  # open() made it
            link: Link = key.data
            self.rx_perf_s = time.perf_counter()  # the datagrams are ready: received now
            for _, msg in link.receive():
                self._fold(link, msg)
            for callback in self.after_link:
                callback()
        for rec in self.fleet.check_lost(self._clock()):
            log.warning("vehicle %s lost (silent %.1f s)", rec.key, self.fleet.lost_after_s)

    def _fold(self, link: Link, msg) -> None:
        before = self.fleet.vehicles.get((link.name, msg.get_srcSystem()))
        was_lost = before is not None and before.lost
        boot_ms = before.time_boot_ms if before is not None else 0
        rec = self.fleet.on_message(link.name, msg, self._clock())
        if rec is not None and before is None:
            log.info("vehicle %s found", rec.key)
            self._request_streams(link, rec)
        elif rec is not None and (was_lost or rec.time_boot_ms < boot_ms):
            # Back after a silence, or rebooted (its clock went back): an autopilot forgets
            # SET_MESSAGE_INTERVAL across a reboot, so ask again.
            log.info("vehicle %s back%s", rec.key, "" if was_lost else " (rebooted)")
            self._request_streams(link, rec)
        if msg.get_type() == "COMMAND_ACK" and rec is not None:
            self._acks[(link.name, rec.sysid, msg.command)] = msg.result
            if (
                msg.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL
                and msg.result != mav.MAV_RESULT_ACCEPTED
                and rec.flavour.has_data_streams
            ):
                link.send(
                    packets.request_data_stream(rec.sysid, mav.MAV_DATA_STREAM_ALL, 4), rec.sysid
                )
        for callback in self.on_message:
            callback(link, rec, msg)

    def _request_streams(self, link: Link, rec: VehicleRecord) -> None:
        for msg_id, hz in self.streams_hz.items():
            if msg_id not in rec.flavour.unsent_messages:
                link.send(packets.set_message_interval(rec.sysid, msg_id, hz), rec.sysid)
        # Home, and where its LOCAL_NED frame begins (on PX4 the EKF origin, not home).
        for msg_id in (mav.MAVLINK_MSG_ID_HOME_POSITION, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN):
            link.send(
                packets.command_long(rec.sysid, mav.MAV_CMD_REQUEST_MESSAGE, msg_id), rec.sysid
            )

    def set_position_rate(self, position_hz: float) -> None:
        """Ask every vehicle for LOCAL_POSITION_NED at ``position_hz`` (the control rate)."""
        if not (math.isfinite(position_hz) and 0 < position_hz <= 50):
            raise LinkError(f"position_hz must be in (0, 50], got {position_hz}")
        msg_id = mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        self.streams_hz[msg_id] = position_hz
        for rec in self.vehicles:
            self.links[rec.link].send(
                packets.set_message_interval(rec.sysid, msg_id, position_hz), rec.sysid
            )

    ESSENTIAL_STREAMS = frozenset(
        {mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mav.MAVLINK_MSG_ID_HOME_POSITION}
    )
    """What the control loop steps on, and the frame: never slowed down."""
    LOWEST_STREAM_HZ = 0.25

    def lower_streams(self, factor: float = 0.5) -> dict[int, float]:
        """Slow every non-essential stream by ``factor`` (not below 0.25 Hz) on every vehicle.

        When the ground station cannot keep up, what it can spare goes first:
        attitude, GPS, battery and EKF reports; never the positions the agents
        step on, never a command. Returns the new rates by message id.
        """
        if not 0 < factor < 1:
            raise LinkError(f"factor must be in (0, 1), got {factor}")
        changed = {}
        for msg_id, hz in self.streams_hz.items():
            if msg_id not in self.ESSENTIAL_STREAMS and hz > self.LOWEST_STREAM_HZ:
                changed[msg_id] = max(self.LOWEST_STREAM_HZ, hz * factor)
        self.streams_hz.update(changed)
        for rec in self.vehicles:
            for msg_id, hz in changed.items():
                if msg_id not in rec.flavour.unsent_messages:
                    self.links[rec.link].send(
                        packets.set_message_interval(rec.sysid, msg_id, hz), rec.sysid
                    )
        return changed

    def wait_for(
        self, predicate: Callable[[], bool], *, timeout_s: float, what: str = "condition"
    ) -> None:
        """Pump until ``predicate()`` holds; TimeoutError naming ``what`` after ``timeout_s``."""
        deadline = self._clock() + timeout_s
        while not predicate():
            remaining = deadline - self._clock()
            if remaining <= 0:
                raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")
            self.pump(min(0.05, remaining))

    # ----------------------------------------------------------- commands

    def command_start(
        self,
        vehicle: VehicleRecord,
        command: int,
        *params: float,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> PendingCommand:
        """Send a command without waiting: poll the returned :class:`PendingCommand` as you pump.

        This is how one loop prepares many vehicles at once, and keeps flying the
        others while a vehicle that joins mid-mission is armed and taken off.
        """
        return PendingCommand(self, vehicle, command, params, timeout_s=timeout_s, retries=retries)

    def command(
        self,
        vehicle: VehicleRecord,
        command: int,
        *params: float,
        timeout_s: float = 1.0,
        retries: int = 3,
        wait: bool = True,
    ) -> PendingCommand:
        """Send a command and (unless ``wait`` is False) wait for its ACK.

        CommandError unless ACCEPTED; the pending command is returned either way.
        """
        pending = self.command_start(
            vehicle, command, *params, timeout_s=timeout_s, retries=retries
        )
        if wait:
            limit = (timeout_s + 0.1) * (retries + 1) + 1.0  # the pending command ends first
            self.wait_for(pending.poll, timeout_s=limit, what=f"ACK of {command}")
        return pending

    def set_mode(self, vehicle: VehicleRecord, custom_mode: int, **kw) -> PendingCommand:
        """DO_SET_MODE to ``custom_mode`` in the vehicle's autopilot's encoding."""
        params = vehicle.flavour.set_mode_params(custom_mode)
        return self.command(vehicle, mav.MAV_CMD_DO_SET_MODE, *params, **kw)

    def arm(self, vehicle: VehicleRecord, **kw) -> PendingCommand:
        return self.command(vehicle, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, **kw)

    def takeoff(self, vehicle: VehicleRecord, alt_m: float, **kw) -> PendingCommand:
        """Climb ``alt_m`` above home, as the vehicle's autopilot reads MAV_CMD_NAV_TAKEOFF."""
        if not (math.isfinite(alt_m) and alt_m > 0):
            raise ValueError(f"take-off altitude must be > 0 m, got {alt_m}")
        home_amsl_m = None if vehicle.home is None else vehicle.home.alt_m
        params = vehicle.flavour.takeoff_params(alt_m, home_amsl_m)
        return self.command(vehicle, mav.MAV_CMD_NAV_TAKEOFF, *params, **kw)

    def land(self, vehicle: VehicleRecord, **kw) -> PendingCommand:
        return self.command(vehicle, mav.MAV_CMD_NAV_LAND, **kw)

    def return_to_launch(self, vehicle: VehicleRecord, **kw) -> PendingCommand:
        """Home and land: ArduCopter's RTL mode, PX4's MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        if vehicle.flavour.returns_by_mode:
            return self.set_mode(vehicle, packets.RTL, **kw)
        return self.command(vehicle, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, **kw)

    def hold(self, vehicle: VehicleRecord, **kw) -> PendingCommand | None:
        """Leave it holding where it is once the swarm lets go of it.

        ArduCopter needs nothing: braked by a zero velocity, it stays in GUIDED and
        GUID_TIMEOUT keeps it hovering there (None: nothing to acknowledge). PX4
        would leave OFFBOARD by itself when the setpoints stop, for whatever
        COM_OBL_RC_ACT says (it may be Land): it is put in AUTO.LOITER (Hold)
        instead, as QGroundControl's Pause does.
        """
        flavour = vehicle.flavour
        if not flavour.needs_setpoint_stream:
            return None
        return self.set_mode(vehicle, flavour.hold_mode, **kw)

    def send_velocity(self, vehicle: VehicleRecord, vel_enu_mps) -> None:
        """Stream one velocity setpoint (mission frame ENU) to a vehicle in its control mode."""
        msg = packets.velocity_target(
            vehicle.sysid, vehicle.time_boot_ms, packets.velocity_enu_to_ned(vel_enu_mps)
        )
        self.send(vehicle, msg)

    def brake_now(self, vehicles) -> int:
        """Brake ``vehicles`` from any thread (a watchdog's): each one armed, heard and in
        the swarm's control mode is sent a zero velocity (ArduCopter brakes, then
        GUID_TIMEOUT holds it) and, if it needs a setpoint stream (PX4), Hold. Link sends
        only, untapped (the raw log's writer belongs to the loop's thread): nothing the
        loop owns is changed. Returns how many vehicles were sent a brake."""
        sent = 0
        for v in vehicles:
            link = self.links.get(v.link)
            if link is None or v.lost or not v.armed or not v.flavour.in_control(v):
                continue
            brake = packets.velocity_target(v.sysid, v.time_boot_ms, np.zeros(3))
            link.send(brake, v.sysid, tap=False)
            if v.flavour.needs_setpoint_stream:
                params = v.flavour.set_mode_params(v.flavour.hold_mode)
                hold = packets.command_long(v.sysid, mav.MAV_CMD_DO_SET_MODE, *params)
                link.send(hold, v.sysid, tap=False)
            sent += 1
        return sent

    def has_pending(self, vehicle: VehicleRecord) -> bool:
        """Datagrams wait unread on the vehicle's link (the loop is behind, the vehicle is
        not silent)."""
        link = self.links.get(vehicle.link)
        if link is None:
            return False
        readable, _, _ = select.select([link.sock], [], [], 0)
        return bool(readable)

    def brake_elsewhere(self, vehicles: list[tuple[str, int, int]]) -> int:
        """Brake vehicles that another process flies, now, on links opened for it and closed
        at once: ``(url, sysid, HEARTBEAT autopilot)`` each. An ArduCopter is sent a zero
        velocity (it brakes and GUID_TIMEOUT keeps it there); a PX4 is put in Hold, as
        :meth:`hold` does (no answer is waited for). The packets it sends; a link that
        cannot be opened is skipped (logged).

        Why: when the process flying them dies, they would go on at their last command
        for GUID_TIMEOUT (3 s), into their neighbours (``swarm gcs --workers``).
        """
        sent = 0
        for url, sysid, autopilot in vehicles:
            try:
                link = open_link(url, sysid=self.sysid, signing_key=self.signing_key)
            except LinkError as e:
                log.warning("cannot brake vehicle %s on %s: %s", sysid, url, e)
                continue
            try:
                probe = VehicleRecord(link=url, sysid=sysid, autopilot=autopilot)
                flavour = probe.flavour
                if flavour.needs_setpoint_stream:
                    params = flavour.set_mode_params(flavour.hold_mode)
                    msg = packets.command_long(sysid, mav.MAV_CMD_DO_SET_MODE, *params)
                else:
                    msg = packets.velocity_target(sysid, 0, np.zeros(3))
                for _ in range(2):  # a lossy link: twice
                    link.send(msg, sysid)
                    sent += 1
            finally:
                link.close()
        return sent

    def send_position_hold(self, vehicle: VehicleRecord) -> bool:
        """Tell a vehicle in its control mode to hold its last reported position; False if
        none is known."""
        if vehicle.pos_ned_m is None:
            return False
        msg = packets.position_target(vehicle.sysid, vehicle.time_boot_ms, vehicle.pos_ned_m)
        self.send(vehicle, msg)
        return True

    @property
    def vehicles(self) -> list[VehicleRecord]:
        """Every vehicle heard, in the order found."""
        return list(self.fleet.vehicles.values())
