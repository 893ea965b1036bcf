"""The SITL over loopback UDP, driven by a plain pymavlink client as a ground script would."""

import os
import struct

import numpy as np
import pytest
from sitl_client import connect, free_ports, hello, log_of, start_host, stop, wait

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

M = mavutil.mavlink
SPEEDUP = 4.0
VEL_MASK = 3527  # velocity only


@pytest.fixture(scope="module")
def fleet():
    base = free_ports(10)
    proc = start_host(
        "--count",
        "10",
        "--base-port",
        str(base),
        "--sysid-start",
        "11",
        "--settle-s",
        "2",
        "--speedup",
        str(SPEEDUP),
        "--duration",
        "300",
    )
    try:
        yield base, proc
    finally:
        stop(proc)


def _boot_s(msg) -> float:
    return msg.time_boot_ms / 1000.0


def test_guided_flight_take_off_fly_north_brake_land(fleet):
    base, _proc = fleet
    c = connect(base)
    hello(c)
    hb = wait(c, "HEARTBEAT", poke=lambda: hello(c))
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert c.target_system == 11
    c.mav.request_data_stream_send(11, 1, M.MAV_DATA_STREAM_ALL, 10, 1)
    wait(c, "GPS_RAW_INT", lambda g: g.fix_type >= 3)
    wait(
        c,
        "EKF_STATUS_REPORT",
        lambda e: e.flags & M.EKF_POS_HORIZ_ABS and e.flags & M.EKF_POS_VERT_ABS,
    )
    wait(
        c, "SYS_STATUS", lambda s: s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    )
    c.mav.command_long_send(11, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
    assert wait(c, "COMMAND_ACK", lambda a: a.command == M.MAV_CMD_DO_SET_MODE).result == 0
    c.mav.command_long_send(11, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert wait(c, "COMMAND_ACK", lambda a: a.command == M.MAV_CMD_COMPONENT_ARM_DISARM).result == 0
    hb = wait(c, "HEARTBEAT", lambda h: h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == 4
    c.mav.command_long_send(11, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10)
    assert wait(c, "COMMAND_ACK", lambda a: a.command == M.MAV_CMD_NAV_TAKEOFF).result == 0
    wait(c, "LOCAL_POSITION_NED", lambda p: p.z < -9.7 and abs(p.vz) < 0.3, timeout_s=60)
    # Stream vx = 2 m/s north for 5 s (vehicle time) at 10 Hz.
    start = wait(c, "LOCAL_POSITION_NED")
    t0, x0 = _boot_s(start), start.x
    last = start
    sent = 0
    while _boot_s(last) - t0 < 5.0 and sent < 500:
        c.mav.set_position_target_local_ned_send(
            0, 11, 1, M.MAV_FRAME_LOCAL_NED, VEL_MASK, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0
        )
        sent += 1
        msg = c.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.1 / SPEEDUP)
        if msg is not None:
            last = msg
            if _boot_s(msg) - t0 > 3.0:
                assert msg.vx == pytest.approx(2.0, abs=0.15)  # flying north at 2 m/s
                assert abs(msg.vy) < 0.15
                assert msg.z == pytest.approx(-10.0, abs=0.5)  # holding altitude
    assert last.x - x0 == pytest.approx(2.0 * 5.0, abs=3.0)
    stopped_setpoints = _boot_s(last)
    # No more setpoints: after GUID_TIMEOUT (3 s) it brakes and hovers, still GUIDED.
    seen = []

    def stopped(p):
        seen.append(p)
        return abs(p.vx) < 0.1 and _boot_s(p) > stopped_setpoints + 3

    still = wait(c, "LOCAL_POSITION_NED", stopped, timeout_s=30)
    assert _boot_s(still) - stopped_setpoints < 8.0
    early = [p for p in seen if _boot_s(p) < stopped_setpoints + 2.5]
    assert early, "samples before the timeout"
    assert all(p.vx > 1.5 for p in early)  # still flying north until GUID_TIMEOUT
    hb = wait(c, "HEARTBEAT")
    assert hb.custom_mode == 4
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    c.mav.command_long_send(11, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait(c, "COMMAND_ACK", lambda a: a.command == M.MAV_CMD_NAV_LAND).result == 0
    hb = wait(
        c, "HEARTBEAT", lambda h: not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout_s=60
    )
    assert hb.custom_mode == 9  # LAND, disarmed on touchdown
    ground = wait(c, "LOCAL_POSITION_NED")
    assert abs(ground.z) < 0.1


def test_ten_vehicles_answer_their_own_sysid_on_their_own_port(fleet):
    base, _ = fleet
    for i in range(10):
        c = connect(base + i)
        hello(c)
        hb = wait(c, "HEARTBEAT", poke=lambda c=c: hello(c), timeout_s=10)
        assert hb.get_srcSystem() == 11 + i
        c.mav.param_request_read_send(11 + i, 1, b"SYSID_THISMAV", -1)
        p = wait(c, "PARAM_VALUE", lambda m: m.param_id == "SYSID_THISMAV")
        assert p.param_value == 11 + i
        c.close()


def test_refused_command_is_denied_with_a_reason_and_unknown_is_unsupported(fleet):
    base, _ = fleet
    c = connect(base + 3)
    hello(c)
    wait(c, "HEARTBEAT", poke=lambda: hello(c))
    c.mav.command_long_send(14, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10)
    ack = wait(c, "COMMAND_ACK", lambda a: a.command == M.MAV_CMD_NAV_TAKEOFF)
    assert ack.result == M.MAV_RESULT_DENIED
    text = wait(c, "STATUSTEXT")
    assert "Takeoff" in text.text
    c.mav.command_long_send(14, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait(c, "COMMAND_ACK", lambda a: a.command == 31337).result == M.MAV_RESULT_UNSUPPORTED
    c.mav.command_long_send(
        14, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
    )
    av = wait(c, "AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    c.mav.mission_request_list_send(14, 1, 0)
    assert wait(c, "MISSION_COUNT").count == 0
    c.mav.timesync_send(0, 123456789)
    ts = wait(c, "TIMESYNC", lambda t: t.ts1 == 123456789)
    assert ts.tc1 > 0


def test_garbage_never_crashes_never_moves_and_is_counted(fleet):
    base, proc = fleet
    port = base + 5
    c = connect(port)
    hello(c)
    wait(c, "HEARTBEAT", poke=lambda: hello(c))
    c.mav.request_data_stream_send(16, 1, M.MAV_DATA_STREAM_ALL, 10, 1)
    before = wait(c, "LOCAL_POSITION_NED")
    errors_before = wait(c, "SYS_STATUS").errors_comm
    rng = np.random.default_rng(0)
    raw = c.port  # the client's UDP socket
    dest = ("127.0.0.1", port)
    attacker = mavutil.mavlink.MAVLink(None, srcSystem=66, srcComponent=1)
    good = attacker.command_long_encode(
        16, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0
    ).pack(attacker)
    garbage = [bytes(rng.integers(0, 256, n, dtype=np.uint8)) for n in (1, 7, 40, 280, 1000)]
    garbage += [good[: len(good) // 2], good[:-3]]  # truncated frames
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    garbage.append(bytes(bad_crc))
    unknown = bytearray(good)
    unknown[7:10] = struct.pack("<I", 0xABCDE)[:3]  # a message id nobody knows
    garbage.append(bytes(unknown))
    for g in garbage * 5:
        raw.sendto(g, dest)
    # Well-formed but for another vehicle: must not arm this one.
    wrong = attacker.command_long_encode(
        99, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0
    ).pack(attacker)
    raw.sendto(wrong, dest)
    status = wait(
        c, "SYS_STATUS", lambda s: s.errors_comm >= errors_before + 30, poke=lambda: hello(c)
    )
    assert status.errors_comm >= errors_before + 30
    hb = wait(c, "HEARTBEAT", poke=lambda: hello(c))
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    after = wait(c, "LOCAL_POSITION_NED")
    assert (after.x, after.y, after.z) == pytest.approx((before.x, before.y, before.z), abs=1e-3)
    assert proc.poll() is None  # the host is still running


def test_sigterm_stops_the_host_cleanly():
    base = free_ports(2)
    proc = start_host("--count", "2", "--base-port", str(base), "--duration", "120")
    try:
        c = connect(base)
        hello(c)
        hb = wait(c, "HEARTBEAT", poke=lambda: hello(c))
        assert hb.system_status == M.MAV_STATE_STANDBY
        proc.terminate()
        rc = proc.wait(timeout=20)
        err = log_of(proc)
    finally:
        stop(proc)
    assert rc == 0
    assert "stopped (SIGTERM)" in err
