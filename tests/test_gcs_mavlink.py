"""The ground station's MAVLink side against our SITL over loopback, and its pure parts."""

import os
import time

import numpy as np
import pytest
from flights import start_fleet
from helpers import swarm_env
from sitl_client import free_ports, start_host, stop

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.errors import CommandError, LinkError
from gcs.frame import MissionFrame
from gcs.mavlink import packets
from gcs.mavlink.fleet import FleetRegistry
from gcs.mavlink.links import expand
from gcs.mavlink.station import GroundStation
from swarm_mavlink.geo import Home

WAIT_S = 30.0


def test_connection_strings_expand_and_reject_nonsense():
    assert expand("udpout:127.0.0.1:14561-14563") == [
        "udpout:127.0.0.1:14561",
        "udpout:127.0.0.1:14562",
        "udpout:127.0.0.1:14563",
    ]
    assert expand("udpin:0.0.0.0:14550") == ["udpin:0.0.0.0:14550"]
    for bad in ("tcp:1.2.3.4:5", "udpout:127.0.0.1", "udpout:127.0.0.1:9-3", "udpin:0.0.0.0:1-2"):
        with pytest.raises(LinkError):
            expand(bad)


def test_networks_give_vehicles_distinct_ids_beyond_254():
    """Two SITL hosts both numbered 1..N: sysids collide, agent ids do not."""
    from gcs.mavlink.links import network_of

    assert expand("udpout:127.0.0.1:14561-14562#net=3") == [
        "udpout:127.0.0.1:14561#net=3",
        "udpout:127.0.0.1:14562#net=3",
    ]
    assert expand("udpout:127.0.0.1:14561#net=0") == ["udpout:127.0.0.1:14561"]
    assert network_of("udpout:127.0.0.1:14561#net=3") == 3
    assert network_of("udpout:127.0.0.1:14561") == 0
    for bad in ("#net=256", "#net=-1", "#net=", "#net=x", "#port=2", "#"):
        with pytest.raises(LinkError, match="net=K"):
            expand("udpout:127.0.0.1:14561" + bad)
    fleet = FleetRegistry()
    a = fleet.on_message("udpout:127.0.0.1:14561", _hb(7, 0), 0.0)
    b = fleet.on_message("udpout:127.0.0.1:14600#net=3", _hb(7, 0), 0.0)
    assert (a.sysid, a.network, a.agent_id) == (7, 0, 7)
    assert (b.sysid, b.network, b.agent_id) == (7, 3, 3 * 256 + 7)


def test_velocity_packet_byte_for_byte():
    packer = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = packets.velocity_target(7, 12345, packets.velocity_enu_to_ned([1.0, 2.0, 0.5]))
    buf = msg.pack(packer)
    parsed = mav.MAVLink(None).parse_buffer(buf)[0]
    assert parsed.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    assert (parsed.target_system, parsed.coordinate_frame, parsed.type_mask) == (7, 1, 3527)
    assert (parsed.vx, parsed.vy, parsed.vz) == (2.0, 1.0, -0.5)  # north, east, down
    assert buf[0] == 0xFD  # MAVLink 2
    assert buf.hex() == msg.pack(mav.MAVLink(None, srcSystem=255, srcComponent=190)).hex()
    with pytest.raises(ValueError, match="finite"):
        packets.velocity_target(7, 0, [np.nan, 0.0, 0.0])


def test_position_hold_packet():
    msg = packets.position_target(7, 99, [3.0, -4.0, -10.0])
    parsed = mav.MAVLink(None).parse_buffer(msg.pack(mav.MAVLink(None, srcSystem=255)))[0]
    assert (parsed.target_system, parsed.coordinate_frame, parsed.type_mask) == (7, 1, 3576)
    assert (parsed.x, parsed.y, parsed.z) == (3.0, -4.0, -10.0)
    assert parsed.type_mask & 0b111 == 0  # position used; velocity, accel, yaw, rate ignored
    with pytest.raises(ValueError, match="finite"):
        packets.position_target(7, 0, [0.0, np.inf, 0.0])


def _hb(sysid, seq, armed=False, mode=4):
    m = mav.MAVLink_heartbeat_message(2, 3, 1 | (128 if armed else 0), mode, 3, 3)
    packer = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    packer.seq = seq
    return mav.MAVLink(None).parse_buffer(m.pack(packer))[0]


def test_registry_counts_loss_marks_lost_and_back():
    fleet = FleetRegistry(lost_after_s=3.0)
    assert fleet.on_message("a", _hb(5, 0), 0.0) is not None
    fleet.on_message("a", _hb(5, 1, armed=True), 0.5)
    fleet.on_message("a", _hb(5, 4), 1.0)  # 2 and 3 missing
    rec = fleet.vehicles[("a", 5)]
    assert (rec.received, rec.missed) == (3, 2)
    assert rec.link_quality == pytest.approx(0.6)
    fleet.on_message("a", _hb(5, 3), 1.0)  # late, not lost: overtaken by 4
    fleet.on_message("a", _hb(5, 4), 1.0)  # a duplicate
    fleet.on_message("a", _hb(5, 5), 1.0)
    assert (rec.received, rec.missed) == (6, 1)
    assert fleet.check_lost(3.9) == []
    assert fleet.check_lost(4.1) == [rec]
    assert rec.lost
    fleet.on_message("a", _hb(5, 5), 5.0)
    assert not rec.lost
    gcs_hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    other = mav.MAVLink(None).parse_buffer(gcs_hb.pack(mav.MAVLink(None, srcSystem=200)))[0]
    assert fleet.on_message("a", other, 5.0) is None  # another ground station is no vehicle


@pytest.fixture(scope="module")
def sitl_three():
    base = free_ports(4)
    listen = base + 3  # one block: separate calls could hand out the same free ports
    proc = start_fleet(base, 3, "--out", f"udp:127.0.0.1:{listen}", duration_s=300)
    try:
        yield base, listen, proc
    finally:
        stop(proc)


def test_finds_every_vehicle_on_separate_ports_and_puts_them_in_one_frame(sitl_three):
    base, _, _ = sitl_three
    with GroundStation([f"udpout:127.0.0.1:{base}-{base + 2}"]) as gs:
        gs.wait_for(lambda: len(gs.vehicles) == 3, timeout_s=WAIT_S, what="three vehicles")
        gs.wait_for(
            lambda: all(v.home is not None and v.pos_ned_m is not None for v in gs.vehicles),
            timeout_s=WAIT_S,
            what="homes and positions",
        )
        assert sorted(v.sysid for v in gs.vehicles) == [1, 2, 3]
        home = gs.vehicles[0].home
        mission = Home(home.lat_deg, home.lon_deg, home.alt_m)
        frame = MissionFrame(mission)
        by_sysid = {v.sysid: frame.position_enu_m(v) for v in gs.vehicles}
        # The SITL spawns a 10 m grid: vehicle 2 is 10 m east of vehicle 1, vehicle 3 10 m north.
        np.testing.assert_allclose(by_sysid[2] - by_sysid[1], [10.0, 0.0, 0.0], atol=0.05)
        np.testing.assert_allclose(by_sysid[3] - by_sysid[1], [0.0, 10.0, 0.0], atol=0.05)
        gs.wait_for(lambda: all(v.ready for v in gs.vehicles), timeout_s=WAIT_S, what="readiness")


def test_commands_fly_a_vehicle_and_refusals_raise(sitl_three):
    base, _, _ = sitl_three
    with GroundStation([f"udpout:127.0.0.1:{base + 1}"]) as gs:
        gs.wait_for(
            lambda: gs.vehicles and gs.vehicles[0].ready, timeout_s=WAIT_S, what="a ready vehicle"
        )
        v = gs.vehicles[0]
        with pytest.raises(CommandError) as err:
            gs.takeoff(v, 5.0)  # not in GUIDED yet: DENIED, with the vehicle's reason
        assert err.value.result == mav.MAV_RESULT_DENIED
        assert "GUIDED" in str(err.value)
        with pytest.raises(CommandError) as err:
            gs.command(v, 31337)
        assert err.value.result == mav.MAV_RESULT_UNSUPPORTED
        gs.set_mode(v, packets.GUIDED)
        gs.arm(v)
        gs.takeoff(v, 5.0)
        gs.wait_for(lambda: v.pos_ned_m[2] < -4.7, timeout_s=WAIT_S, what="take-off")
        start_n = v.pos_ned_m[0]

        def flying_north():
            gs.send_velocity(v, [0.0, 2.0, 0.0])  # mission ENU: north
            return v.pos_ned_m[0] - start_n > 4.0

        gs.wait_for(flying_north, timeout_s=WAIT_S, what="4 m north")
        assert v.vel_ned_mps[0] == pytest.approx(2.0, abs=0.3)
        assert v.armed
        assert v.mode == packets.GUIDED
        gs.land(v)
        gs.wait_for(lambda: not v.armed, timeout_s=60, what="landing and disarm")


def test_one_listening_port_routes_by_sysid(sitl_three):
    _, listen, _ = sitl_three
    with GroundStation([f"udpin:127.0.0.1:{listen}"]) as gs:
        gs.wait_for(
            lambda: len(gs.vehicles) == 3, timeout_s=WAIT_S, what="three vehicles on one port"
        )
        assert {v.link for v in gs.vehicles} == {f"udpin:127.0.0.1:{listen}"}
        v3 = next(v for v in gs.vehicles if v.sysid == 3)
        gs.command(v3, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        with pytest.raises(CommandError):
            gs.command(v3, 31337)  # the reply came back from vehicle 3, routed by its address


def test_a_killed_host_is_lost_within_three_seconds():
    base = free_ports(1)
    proc = start_host("--count", "1", "--base-port", str(base), "--duration", "120")
    try:
        with GroundStation([f"udpout:127.0.0.1:{base}"], lost_after_s=3.0) as gs:
            gs.wait_for(lambda: len(gs.vehicles) == 1, timeout_s=WAIT_S, what="the vehicle")
            v = gs.vehicles[0]
            proc.kill()
            proc.wait(timeout=10)
            killed = gs.now_s()
            gs.wait_for(lambda: v.lost, timeout_s=10, what="lost")
            assert gs.now_s() - killed < 3.0 + 1.5  # 3 s of silence, a heartbeat period of slack
    finally:
        stop(proc)


def test_the_loop_estimates_the_vehicles_clock_rate():
    """At --speedup 4 a heartbeat a wall second is one per 4 vehicle seconds: the
    vehicle's GCS failsafe (counted in its own time) would fire 4 times sooner. The loop
    measures the vehicles' clock against its own; the heartbeat's thread keeps pace with
    it (tests/test_heartbeat.py)."""
    from gcs.mavlink.fleet import VehicleRecord

    port = free_ports(1)
    now = [0.0]
    with GroundStation([f"udpout:127.0.0.1:{port}"], clock=lambda: now[0]) as gs:
        rec = VehicleRecord(link=gs.urls[0], sysid=1)
        gs.fleet.vehicles[rec.key] = rec
        for step in range(200):  # 20 s of ground-station time in 0.1 s steps
            now[0] = step * 0.1
            rec.time_boot_ms = int(now[0] * 4000)  # the vehicle's clock runs 4x
            rec.last_heard_s = now[0]
            gs.pump(0.0)
        assert gs.vehicle_clock_rate == pytest.approx(4.0, rel=0.05)
        # A real vehicle (clock at our rate) gets the ordinary 1 Hz.
        for step in range(200, 500):
            now[0] = step * 0.1
            rec.time_boot_ms = int(20 * 4000 + (now[0] - 20) * 1000)
            rec.last_heard_s = now[0]
            gs.pump(0.0)
        assert gs.vehicle_clock_rate == pytest.approx(1.0, rel=0.05)


def test_swarm_ping_waits_for_every_link_and_says_which_did_not_answer():
    import subprocess
    import sys

    base = free_ports(3)
    host = start_host("--count", "2", "--base-port", str(base), "--settle-s", "1")

    def ping(url, timeout="20"):
        return subprocess.run(
            [sys.executable, "-m", "swarm_cli", "ping", url, "--timeout", timeout],
            capture_output=True,
            text=True,
            env=swarm_env(),
            timeout=60,
        )

    try:
        ok = ping(f"udpout:127.0.0.1:{base}-{base + 1}")
        bad = ping(f"udpout:127.0.0.1:{base}-{base + 2}", timeout="2")
    finally:
        stop(host)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert f"udpout:127.0.0.1:{base + 1} sysid 2" in ok.stdout
    assert bad.returncode == 1
    assert "answered" in bad.stdout
    assert f"{base + 2}" not in bad.stdout.split("answered:")[1]


def test_lowering_streams_spares_positions_and_home():
    import socket

    from gcs.mavlink.fleet import VehicleRecord

    port = free_ports(1)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", port))
    sink.settimeout(5)
    try:
        with GroundStation([f"udpout:127.0.0.1:{port}"]) as gs:
            sink.recv(280)  # the opening heartbeat
            rec = VehicleRecord(link=gs.urls[0], sysid=4)
            gs.fleet.vehicles[rec.key] = rec
            before = dict(gs.streams_hz)
            changed = gs.lower_streams(0.5)
            assert mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED not in changed
            assert mav.MAVLINK_MSG_ID_HOME_POSITION not in changed
            assert changed[mav.MAVLINK_MSG_ID_ATTITUDE] == before[mav.MAVLINK_MSG_ID_ATTITUDE] / 2
            assert changed[mav.MAVLINK_MSG_ID_SYS_STATUS] == 0.5
            asked = {}
            got = []
            deadline = time.monotonic() + 5.0
            while len(got) < len(changed):  # the heartbeat's thread may beat in between
                assert time.monotonic() < deadline, got
                got += [
                    m
                    for m in mav.MAVLink(None).parse_buffer(sink.recv(280)) or []
                    if m.get_type() != "HEARTBEAT"
                ]
            for m in got:
                assert (m.get_type(), m.command, m.target_system) == ("COMMAND_LONG", 511, 4)
                asked[int(m.param1)] = 1e6 / m.param2
            assert asked == pytest.approx(changed)
            with pytest.raises(LinkError, match="factor"):
                gs.lower_streams(1.5)
    finally:
        sink.close()
