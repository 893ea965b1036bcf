"""The ground station's HEARTBEAT keeps its pace on a thread of its own.

A UDP socket on loopback stands in for a vehicle. The thread that owns the
GroundStation never pumps in these tests (it is the loop, busy elsewhere), yet the
heartbeats arrive at the configured rate, twice as often at a vehicle clock rate of
2, and not at all once the station is closed or its heartbeat stopped.
"""

from __future__ import annotations

import logging
import socket
import threading
import time

import numpy as np
import pytest
from helpers import wait_until
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_client import free_ports

from gcs.mavlink.heartbeat import Heartbeat
from gcs.mavlink.links import open_link
from gcs.mavlink.station import GroundStation


class Vehicle:
    """A socket where a vehicle would listen: what the ground station sends it, timed."""

    def __init__(self) -> None:
        self.port = free_ports(1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.setblocking(False)
        self.parser = mav.MAVLink(None)
        self.heartbeats: list[tuple[float, object]] = []  # (time.monotonic(), message)
        self.others: list[object] = []

    def read(self) -> int:
        """Take what arrived; the number of heartbeats heard so far."""
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return len(self.heartbeats)
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT":
                    self.heartbeats.append((time.monotonic(), m))
                else:
                    self.others.append(m)

    def periods_s(self) -> np.ndarray:
        return np.diff([t for t, _ in self.heartbeats])

    def close(self) -> None:
        self.sock.close()


def busy_for(seconds: float, vehicle: Vehicle, until_beats: int) -> None:
    """Hold the loop's thread busy (never pumping) while the vehicle listens, up to
    ``seconds`` or until it has heard ``until_beats`` heartbeats."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and vehicle.read() < until_beats:
        sum(range(2000))  # CPU work, as a long step or numba compilation would be


def test_heartbeats_keep_arriving_while_the_loop_is_busy_and_stop_on_close():
    vehicle = Vehicle()
    try:
        gs = GroundStation([f"udpout:127.0.0.1:{vehicle.port}"], heartbeat_hz=10.0)
        with gs:
            wait_until(lambda: vehicle.read() >= 1, 2.0, "the heartbeat of opening", step_s=0.0)
            busy_for(10.0, vehicle, until_beats=11)  # never pumps
            assert vehicle.read() >= 11, "heartbeats stalled with the loop"
            periods = vehicle.periods_s()
            assert np.median(periods) == pytest.approx(0.1, abs=0.03)
            assert periods.max() < 0.5  # a loaded machine may be late, never stalled
            assert gs.heartbeat_age_s() < 0.5
            for _, m in vehicle.heartbeats:  # a ground station's, as packets.heartbeat()
                assert (m.type, m.autopilot, m.system_status) == (
                    mav.MAV_TYPE_GCS,
                    mav.MAV_AUTOPILOT_INVALID,
                    mav.MAV_STATE_ACTIVE,
                )
                assert (m.get_srcSystem(), m.get_srcComponent()) == (
                    255,
                    mav.MAV_COMP_ID_MISSIONPLANNER,
                )
        heard = vehicle.read()  # what was sent before close() returned
        # Three periods after close(): nothing more (a late one would show up here).
        wait_until(lambda: gs.heartbeat_age_s() > 0.35, 2.0, "three periods", step_s=0.02)
        assert vehicle.read() == heard
    finally:
        vehicle.close()


def test_stop_heartbeat_silences_it_with_the_links_open(caplog):
    vehicle = Vehicle()
    try:
        with GroundStation([f"udpout:127.0.0.1:{vehicle.port}"], heartbeat_hz=10.0) as gs:
            busy_for(5.0, vehicle, until_beats=3)
            assert vehicle.read() >= 3
            with caplog.at_level(logging.ERROR, logger="gcs"):
                gs.stop_heartbeat("the control loop died")
            assert "the control loop died" in caplog.text
            assert caplog.records[-1].levelno == logging.ERROR
            heard = vehicle.read()  # what was sent before stop_heartbeat() returned
            wait_until(lambda: gs.heartbeat_age_s() > 0.4, 2.0, "four periods of silence")
            assert vehicle.read() == heard
            # The links are still open: the loop can still command the vehicle.
            gs.links[gs.urls[0]].send(mav.MAVLink_command_long_message(1, 1, 400, 0, *[0.0] * 7))
            wait_until(lambda: vehicle.read() >= 0 and vehicle.others, 2.0, "a command")
            assert vehicle.read() == heard
            gs.stop_heartbeat("again")  # idempotent, not logged twice
            assert "again" not in caplog.text
    finally:
        vehicle.close()


def test_at_a_vehicle_clock_rate_of_two_the_period_halves():
    """At --speedup 2 the vehicle counts two of its seconds per wall second: the heartbeat
    keeps to heartbeat_hz of the vehicle's time, so twice as often in ours."""
    vehicle = Vehicle()
    try:
        with GroundStation([f"udpout:127.0.0.1:{vehicle.port}"], heartbeat_hz=5.0) as gs:
            busy_for(5.0, vehicle, until_beats=4)
            slow = np.median(vehicle.periods_s())
            gs.vehicle_clock_rate = 2.0  # as the loop's estimate would set it
            changed_at = time.monotonic()
            busy_for(10.0, vehicle, until_beats=len(vehicle.heartbeats) + 8)
            fast = np.median(np.diff([t for t, _ in vehicle.heartbeats if t > changed_at]))
        assert slow == pytest.approx(0.2, abs=0.05)
        assert fast == pytest.approx(0.1, abs=0.03)
    finally:
        vehicle.close()


def test_a_failing_send_does_not_end_the_thread(caplog):
    beats: list[float] = []
    fail = [True]

    def beat() -> None:
        beats.append(time.monotonic())
        if fail[0] and len(beats) > 1:
            raise OSError("network is down")

    hb = Heartbeat(beat, period_s=0.02)
    try:
        with caplog.at_level(logging.ERROR, logger="gcs"):
            hb.start()
            wait_until(lambda: len(beats) >= 6, 5.0, "beats through the failures", step_s=0.01)
        assert hb.failures >= 4
        assert caplog.text.count("heartbeat send failed") == 1  # once, not every period
        assert hb.age_s() >= 0.04  # what failed does not count as sent
        fail[0] = False
        wait_until(lambda: hb.age_s() < 0.04, 5.0, "a heartbeat sent again", step_s=0.01)
        assert hb.running
    finally:
        hb.stop()
    assert not hb.running


def test_stop_returns_at_once_during_a_long_period():
    hb = Heartbeat(lambda: None, period_s=60.0)
    hb.start()
    t0 = time.monotonic()
    hb.stop()
    assert time.monotonic() - t0 < 0.5  # it waits on an Event, not a sleep


def test_taps_see_the_threads_heartbeats_in_the_loops_thread():
    """The raw log's tap is not thread-safe (a recorder, a mission's state): the
    heartbeat's thread queues its packets, and pump() hands them over in order."""
    vehicle = Vehicle()
    seen: list[tuple[str, str, int | None, str, bytes, threading.Thread]] = []
    try:
        with GroundStation([f"udpout:127.0.0.1:{vehicle.port}"], heartbeat_hz=20.0) as gs:
            gs.tap(
                lambda d, link, sysid, msg, packet: seen.append(
                    (d, link, sysid, msg.get_type(), packet, threading.current_thread())
                )
            )
            # Some beats may have gone out (or wait unread) from before the tap: five more.
            busy_for(5.0, vehicle, until_beats=vehicle.read() + 5)
            assert seen == []  # nothing called from the heartbeat's thread
            gs.pump(0.0)
            assert len(seen) >= 3  # the queued heartbeats, handed over by pump()
        vehicle.read()
        assert {s[5] for s in seen} == {threading.current_thread()}
        assert {(d, sysid, kind) for d, _, sysid, kind, _, _ in seen} == {
            ("out", None, "HEARTBEAT")
        }
        wire = [m.get_msgbuf() for _, m in vehicle.heartbeats]
        logged = [s[4] for s in seen]
        assert logged == wire[wire.index(logged[0]) :][: len(logged)]  # same bytes, same order
    finally:
        vehicle.close()


def test_concurrent_sends_keep_one_sequence_each():
    """Two threads sending on one link: every packet its own sequence number."""
    vehicle = Vehicle()
    link = open_link(f"udpout:127.0.0.1:{vehicle.port}")
    seqs: list[int] = []
    try:
        msg_a = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)

        def sender() -> None:
            for _ in range(100):
                link.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))

        threads = [threading.Thread(target=sender) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(10)
        link.send(msg_a)

        def all_heard() -> bool:
            vehicle.read()
            return len(vehicle.heartbeats) >= 201

        wait_until(all_heard, 5.0, "201 packets", step_s=0.01)
        seqs = [m.get_seq() for _, m in vehicle.heartbeats]
        assert sorted(seqs) == sorted(i % 256 for i in range(201))
    finally:
        link.close()
        vehicle.close()


@pytest.mark.e2e  # a SITL child: not for the fast target's no-process inner loop
def test_a_busy_loop_does_not_set_off_the_gcs_failsafe_and_a_stopped_heartbeat_does():
    """Our SITL at --speedup 2 with FS_GCS_TIMEOUT at its floor (2 vehicle s, 1 wall s),
    flying: a loop that does not pump for 4 wall s (8 of the vehicle's seconds) leaves it
    in GUIDED; stop_heartbeat() hands it to its GCS failsafe, which lands it."""
    from sitl_client import start_host, stop

    from gcs.mavlink import packets

    port = free_ports(1)
    host = start_host(
        *("--count", "1", "--base-port", str(port), "--settle-s", "1", "--speedup", "2"),
        *("--param", "FS_GCS_TIMEOUT=2"),
    )
    texts: list[str] = []
    try:
        with GroundStation([f"udpout:127.0.0.1:{port}"]) as gs:
            gs.on_message.append(
                lambda link, rec, msg: (
                    texts.append(msg.text) if msg.get_type() == "STATUSTEXT" else None
                )
            )
            gs.wait_for(lambda: gs.vehicles and gs.vehicles[0].ready, timeout_s=30, what="ready")
            v = gs.vehicles[0]
            gs.wait_for(lambda: gs.vehicle_clock_rate > 1.8, timeout_s=10, what="the rate 2")
            gs.set_mode(v, packets.GUIDED)
            gs.arm(v)
            gs.takeoff(v, 5.0)
            gs.wait_for(lambda: v.pos_ned_m[2] < -4.5, timeout_s=30, what="take-off")
            deadline = time.monotonic() + 4.0
            while time.monotonic() < deadline:  # the loop busy, as numba compiling would be
                sum(range(2000))
            gs.wait_for(lambda: v.heartbeat_s > gs.now_s() - 0.5, timeout_s=5, what="fresh")
            assert v.mode == packets.GUIDED, texts
            assert not any("Failsafe" in t for t in texts), texts
            gs.stop_heartbeat("the test's loop died")
            gs.wait_for(lambda: v.mode == 9, timeout_s=10, what="LAND by the GCS failsafe")
            gs.wait_for(lambda: "GCS Failsafe: Land" in texts, timeout_s=5, what="its text")
    finally:
        stop(host)
