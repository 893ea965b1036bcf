"""ArduCopter behaviour of a simulated vehicle, in process: modes, targets, params, streams."""

import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812
from sitl_client import command_long, free_ports

from sitl_quad.mavlink.host import SitlHost, sysid_of

TICK_HZ = 20


@pytest.fixture
def host():
    h = SitlHost([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0]], base_port=free_ports(2), settle_s=2.0)
    h.open()
    try:
        yield h
    finally:
        h.close()


def _result(replies, command):
    acks = [r for r in replies if r.get_type() == "COMMAND_ACK" and r.command == command]
    assert len(acks) == 1
    return acks[0].result


def _texts(replies):
    return [r.text for r in replies if r.get_type() == "STATUSTEXT"]


def _fly_to(host, alt_m=10.0, i=0):
    assert _result(host.inject(i, command_long(176, 1, 4)), 176) == 0
    assert _result(host.inject(i, command_long(400, 1)), 400) == 0
    assert _result(host.inject(i, command_long(22, 0, 0, 0, 0, 0, 0, alt_m)), 22) == 0
    for _ in range(40 * TICK_HZ):
        host.tick()
        if (
            abs(host.fleet.pos_enu_m[i, 2] - alt_m) < 0.2
            and abs(host.fleet.vel_enu_mps[i, 2]) < 0.1
        ):
            return
    raise AssertionError("no take-off")


def test_arming_waits_for_readiness_then_auto_disarms(host):
    replies = host.inject(0, command_long(400, 1))
    assert _result(replies, 400) == M.MAV_RESULT_DENIED
    assert any("PreArm" in t for t in _texts(replies))
    host.tick(3 * TICK_HZ)  # past SIM_SETTLE_S
    assert _result(host.inject(0, command_long(400, 1)), 400) == 0
    assert host.vehicles[0].armed
    host.tick(11 * TICK_HZ)  # DISARM_DELAY without take-off
    assert not host.vehicles[0].armed


def test_forced_arming_and_unsupported_mode(host):
    assert _result(host.inject(0, command_long(400, 1, 21196)), 400) == 0  # 21196 forces
    replies = host.inject(0, command_long(176, 1, 23))  # no such copter mode here
    assert _result(replies, 176) == M.MAV_RESULT_DENIED
    assert _texts(replies)


def test_position_targets_in_every_frame(host):
    host.tick(3 * TICK_HZ)
    _fly_to(host)
    v = host.vehicles[0]

    def go(frame, x, y, z, mask=3576, seconds=25):
        host.inject(
            0,
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0
            ),
        )
        host.tick(seconds * TICK_HZ)
        return host.fleet.pos_enu_m[0]

    # LOCAL_NED: north 10, east 5, 12 m up (ENU: east 5, north 10, up 12).
    np.testing.assert_allclose(go(M.MAV_FRAME_LOCAL_NED, 10, 5, -12), [5, 10, 12], atol=0.3)
    # LOCAL_OFFSET_NED: 4 m further north.
    np.testing.assert_allclose(go(M.MAV_FRAME_LOCAL_OFFSET_NED, 4, 0, 0), [5, 14, 12], atol=0.3)
    # BODY_OFFSET_NED: 3 m forward; the nose points east (yaw 0 ENU), so 3 m east.
    np.testing.assert_allclose(go(M.MAV_FRAME_BODY_OFFSET_NED, 3, 0, 0), [8, 14, 12], atol=0.3)
    # An invalid frame holds where it is.
    before = host.fleet.pos_enu_m[0].copy()
    np.testing.assert_allclose(go(M.MAV_FRAME_MISSION, 100, 100, -50), before, atol=0.3)
    assert v.counters.bad_setpoint == 1
    # GLOBAL_INT: back above home at 8 m relative.
    home = v.home
    host.inject(
        0,
        M.MAVLink_set_position_target_global_int_message(
            0,
            1,
            1,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            3576,
            round(home.lat_deg * 1e7),
            round(home.lon_deg * 1e7),
            8.0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        ),
    )
    host.tick(30 * TICK_HZ)
    np.testing.assert_allclose(host.fleet.pos_enu_m[0], [0, 0, 8], atol=0.3)


def test_velocity_with_yaw_and_targets_ignored_outside_guided(host):
    host.tick(3 * TICK_HZ)
    _fly_to(host)
    host.inject(
        0,
        M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 2503, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 0.0, 0
        ),
    )  # east 1 m/s, yaw north
    host.tick(2 * TICK_HZ)  # within GUID_TIMEOUT (3 s)
    assert host.fleet.vel_enu_mps[0, 0] == pytest.approx(1.0, abs=0.1)
    assert host.fleet.euler_rad[0, 2] == pytest.approx(np.pi / 2, abs=0.05)  # nose north (ENU pi/2)
    host.inject(0, command_long(176, 1, 5))  # LOITER
    before = host.vehicles[0].counters.ignored_not_guided
    host.inject(
        0,
        M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, 5.0, 0, 0, 0, 0, 0, 0, 0
        ),
    )
    assert host.vehicles[0].counters.ignored_not_guided == before + 1


def test_rtl_climbs_returns_and_lands(host):
    host.tick(3 * TICK_HZ)
    _fly_to(host, alt_m=5.0)
    host.inject(
        0,
        M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3576, 20, 10, -5, 0, 0, 0, 0, 0, 0, 0, 0
        ),
    )
    host.tick(30 * TICK_HZ)
    assert _result(host.inject(0, command_long(20)), 20) == 0
    peak = 0.0
    for _ in range(120 * TICK_HZ):
        host.tick()
        peak = max(peak, host.fleet.pos_enu_m[0, 2])
        if not host.vehicles[0].armed:
            break
    assert peak == pytest.approx(15.0, abs=0.6)  # RTL_ALT 15 m
    np.testing.assert_allclose(host.fleet.pos_enu_m[0], [0, 0, 0], atol=0.5)
    assert not host.vehicles[0].armed


def test_params_change_live_and_streams_follow_set_message_interval(host):
    v = host.vehicles[0]
    names = [r.param_id for r in host.inject(0, M.MAVLink_param_request_list_message(1, 1))]
    assert {"SYSID_THISMAV", "GUID_TIMEOUT", "SQ_K_VEL", "SQ_TILT_MAX"} <= set(names)
    replies = host.inject(
        0, M.MAVLink_param_set_message(1, 1, b"SQ_K_VEL", 3.5, M.MAV_PARAM_TYPE_REAL32)
    )
    assert replies[0].param_value == pytest.approx(3.5)
    host.tick()
    assert host.fleet._gains[0, 3] == pytest.approx(3.5)  # K_VEL of vehicle 0 only
    assert host.fleet._gains[1, 3] == pytest.approx(2.0)
    bad = host.inject(
        0, M.MAVLink_param_set_message(1, 1, b"SQ_K_VEL", -1.0, M.MAV_PARAM_TYPE_REAL32)
    )
    assert _texts(bad)
    assert v.params["SQ_K_VEL"] == pytest.approx(3.5)
    host.inject(0, command_long(511, M.MAVLINK_MSG_ID_ATTITUDE, 100_000))  # 10 Hz
    assert v.intervals_s[M.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(0.1)
    host.inject(0, command_long(511, M.MAVLINK_MSG_ID_ATTITUDE, -1))  # off
    assert M.MAVLINK_MSG_ID_ATTITUDE not in v.intervals_s
    assert _result(host.inject(0, command_long(511, 99999, 1000)), 511) == M.MAV_RESULT_UNSUPPORTED


def test_hard_landing_is_reported():
    h = SitlHost([[0.0, 0.0, 0.0]], base_port=free_ports(1), settle_s=0.0)
    h.open()
    try:
        h.tick()
        _fly_to(h, alt_m=20.0)
        v = h.vehicles[0]
        texts = []
        h.inject(0, command_long(400, 0, 21196))  # forced disarm in the air: it falls
        for _ in range(5 * TICK_HZ):
            view = h._view(0, h.fleet.vel_enu_mps)
            h.fleet.step(h.steps_per_tick)
            texts += [
                m.text for m in v.update(h.sim_time_s, h.tick_s, view, float(h.fleet.impact_mps[0]))
            ]
            h.fleet.impact_mps[:] = 0.0
            h._apply(0, v, view)
        assert any("hard landing" in t for t in texts)
        assert h.fleet.pos_enu_m[0, 2] == 0.0
        assert v.heartbeat(h.sim_time_s).system_status == M.MAV_STATE_CRITICAL
    finally:
        h.close()


def test_sysids_repeat_past_254_one_network_per_link():
    assert [sysid_of(1, i) for i in (0, 253, 254, 999)] == [1, 254, 1, 238]


def test_ftp_requests_get_a_nak_so_ground_stations_fall_back_at_once(host):
    payload = bytearray(251)
    payload[0:2] = (41).to_bytes(2, "little")
    payload[3] = 4  # OpenFileRO
    replies = host.inject(0, M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload)))
    (nak,) = replies
    data = bytes(nak.payload)
    assert int.from_bytes(data[0:2], "little") == 42
    assert (data[3], data[5], data[12]) == (129, 4, 10)  # NAK of OpenFileRO: file not found
    health = host.vehicles[0]._one_shot(
        M.MAVLINK_MSG_ID_SYS_STATUS, 0.0, host._view(0, host.fleet.vel_enu_mps)
    )
    assert health.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert host.vehicles[0].params["ARMING_CHECK"] == 1


def _target(host, frame, mask, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0, yaw=0.0, yaw_rate=0.0):
    msg = M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, x, y, z, vx, vy, vz, 0, 0, 0, yaw, yaw_rate
    )
    return host.inject(0, msg)


def test_non_finite_setpoints_and_command_params_are_refused(host):
    host.tick(3 * TICK_HZ)
    _fly_to(host)
    v = host.vehicles[0]
    before = host.fleet.pos_enu_m[0].copy()
    for bad in (float("nan"), float("inf")):
        _target(host, M.MAV_FRAME_LOCAL_NED, 3576, x=bad, y=1.0, z=-10.0)
        _target(host, M.MAV_FRAME_LOCAL_NED, 3527, vx=bad)
    assert v.counters.bad_setpoint == 4
    host.tick(2 * TICK_HZ)  # and the host ticks on
    assert np.all(np.isfinite(host.fleet.x))
    np.testing.assert_allclose(host.fleet.pos_enu_m[0], before, atol=0.3)
    replies = host.inject(0, command_long(22, 0, 0, 0, 0, 0, 0, float("nan")))
    assert _result(replies, 22) == M.MAV_RESULT_DENIED
    assert any("finite" in t for t in _texts(replies))


def test_yaw_rate_stops_with_the_next_target_and_on_timeout(host):
    host.tick(3 * TICK_HZ)
    _fly_to(host)
    _target(host, M.MAV_FRAME_LOCAL_NED, 1479, vx=0.5, yaw_rate=0.5)  # velocity + yaw rate
    host.tick(TICK_HZ)
    assert abs(host.fleet.x[0, 2]) > 0.3  # turning
    _target(host, M.MAV_FRAME_LOCAL_NED, 3527, vx=0.5)  # velocity only: the turn stops
    host.tick(2 * TICK_HZ)
    assert abs(host.fleet.x[0, 2]) < 0.05
    _target(host, M.MAV_FRAME_LOCAL_NED, 1479, vx=0.5, yaw_rate=0.5)
    host.tick(5 * TICK_HZ)  # past GUID_TIMEOUT
    assert abs(host.fleet.x[0, 2]) < 0.05


def test_set_mode_message_is_acknowledged(host):
    replies = host.inject(0, M.MAVLink_set_mode_message(1, 1, 4))
    assert _result(replies, M.MAVLINK_MSG_ID_SET_MODE) == M.MAV_RESULT_ACCEPTED
    assert host.vehicles[0].mode == 4
    replies = host.inject(0, M.MAVLink_set_mode_message(1, 0, 4))  # no custom-mode flag
    assert _result(replies, M.MAVLINK_MSG_ID_SET_MODE) == M.MAV_RESULT_DENIED


def test_guided_landing_below_ground_is_detected_and_allows_take_off_again(host):
    host.tick(3 * TICK_HZ)
    _fly_to(host, alt_m=3.0)
    _target(host, M.MAV_FRAME_LOCAL_NED, 3576, z=50.0)  # 50 m below home
    for _ in range(30 * TICK_HZ):
        host.tick()
        if not host.vehicles[0].in_air:
            break
    v = host.vehicles[0]
    assert not v.in_air
    assert v.armed
    assert host.fleet.pos_enu_m[0, 2] == 0.0
    assert _result(host.inject(0, command_long(22, 0, 0, 0, 0, 0, 0, 4.0)), 22) == 0


def test_parameter_ranges_are_enforced(host):
    v = host.vehicles[0]
    for name, value in (("LAND_SPEED", -300.0), ("LAND_SPEED", 0.0), ("SQ_K_ATT", 1e6)):
        replies = host.inject(0, M.MAVLink_param_set_message(1, 1, name.encode(), value, 9))
        assert _texts(replies)
    assert v.params["LAND_SPEED"] == 50
    host.inject(0, M.MAVLink_param_set_message(1, 1, b"DISARM_DELAY", 0.0, 4))
    host.tick(3 * TICK_HZ)
    host.inject(0, command_long(400, 1))
    host.tick(15 * TICK_HZ)
    assert v.armed  # DISARM_DELAY = 0 turns auto-disarm off, as on ArduCopter


def test_start_up_parameters_are_checked_like_a_param_set():
    from sitl_quad.errors import SitlError
    from swarm_cli.sitl import _parse_params

    params = _parse_params(["fs_gcs_timeout=30", "SQ_K_W=3.5"])
    assert params == {"FS_GCS_TIMEOUT": 30.0, "SQ_K_W": 3.5}
    h = SitlHost(np.zeros((2, 3)), base_port=free_ports(2), params=params)
    assert [v.params["FS_GCS_TIMEOUT"] for v in h.vehicles] == [30.0, 30.0]
    assert all(v.gains_changed for v in h.vehicles)  # the stabilizer picks the gain up
    for bad, match in (
        ({"FS_GCS_TIMEOUT": 1.0}, "FS_GCS_TIMEOUT"),  # below ArduCopter's range
        ({"NO_SUCH": 1.0}, "unknown parameter NO_SUCH"),
    ):
        with pytest.raises(SitlError, match=match):
            SitlHost(np.zeros((1, 3)), base_port=free_ports(1), params=bad)
    for text in ("FS_GCS_TIMEOUT", "=3", "FS_GCS_TIMEOUT=soon"):
        with pytest.raises(SitlError, match="NAME=VALUE"):
            _parse_params([text])


def _replies(host, command, *params):
    """The replies to one command, as (type, ACK result or STATUSTEXT severity and text)."""
    out = []
    for r in host.inject(0, command_long(command, *params)):
        if r.get_type() == "COMMAND_ACK":
            assert r.command == command
            out.append(("ACK", r.result))
        elif r.get_type() == "STATUSTEXT":
            out.append(("TEXT", r.severity, r.text))
        else:
            out.append((r.get_type(),))
    return out


def test_every_command_handler_acks_and_explains_as_arducopter_does(host):
    """Each entry of the command table, its ACK result, its reason and what follows, in order."""
    ok, denied, unsupported = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
    warn, info = M.MAV_SEVERITY_WARNING, M.MAV_SEVERITY_INFO
    guided, rtl = 4, 6
    host.tick(3 * TICK_HZ)  # settled: ready to arm
    v = host.vehicles[0]
    nan = float("nan")
    assert _replies(host, 31337) == [("ACK", unsupported)]
    assert _replies(host, 400, nan) == [("ACK", unsupported)]  # neither 1 (arm) nor 0
    assert _replies(host, 400, 0.5) == [("ACK", unsupported)]
    assert _replies(host, 176, 1, nan) == [
        ("ACK", denied),
        ("TEXT", warn, "Command 176: parameters must be finite"),
    ]
    assert _replies(host, 511, 9999, 1e5) == [
        ("ACK", unsupported),
        ("TEXT", info, "No stream for message 9999"),
    ]
    assert _replies(host, 512, 77) == [
        ("ACK", unsupported),
        ("TEXT", info, "Cannot send message 77"),
    ]
    av = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert _replies(host, 512, av) == [("ACK", ok), ("AUTOPILOT_VERSION",)]  # after its ACK
    assert _replies(host, 520, 1) == [("ACK", ok), ("AUTOPILOT_VERSION",)]
    assert _replies(host, 176, 0, guided) == [
        ("ACK", denied),
        ("TEXT", warn, "Only custom modes are supported"),
    ]
    assert _replies(host, 22, 0, 0, 0, 0, 0, 0, 5) == [
        ("ACK", denied),
        ("TEXT", warn, "Takeoff: not in GUIDED or LOITER"),
    ]
    assert _replies(host, 176, 1, rtl) == [("ACK", ok)]
    assert _replies(host, 400, 1) == [
        ("ACK", denied),
        ("TEXT", warn, "Arm: Mode not armable (RTL)"),
    ]
    assert _replies(host, 176, 1, guided) == [("ACK", ok)]
    assert _replies(host, 22, 0, 0, 0, 0, 0, 0, 5) == [
        ("ACK", denied),
        ("TEXT", warn, "Takeoff: not armed"),
    ]
    assert _replies(host, 400, 1) == [("ACK", ok), ("TEXT", info, "Arming motors")]
    assert _replies(host, 400, 1) == [("ACK", ok)]  # already armed: nothing more to say
    assert _replies(host, 22, 0, 0, 0, 0, 0, 0, 0) == [
        ("ACK", denied),
        ("TEXT", warn, "Takeoff: altitude must be > 0"),
    ]
    assert _replies(host, 22, 0, 0, 0, 0, 0, 0, 5) == [("ACK", ok)]
    assert v.in_air
    assert _replies(host, 22, 0, 0, 0, 0, 0, 0, 5) == [
        ("ACK", denied),
        ("TEXT", warn, "Takeoff: already flying"),
    ]
    assert _replies(host, 400, 0) == [("ACK", denied), ("TEXT", warn, "Disarm: vehicle in the air")]
    assert _replies(host, 400, 0, 21196) == [("ACK", ok), ("TEXT", info, "Disarming motors")]
    assert not v.armed
    assert (v.counters.refused, v.counters.unsupported) == (8, 5)
    assert _replies(host, 21) == [("ACK", ok)]
    assert v.mode == 9  # LAND
    assert _replies(host, 20) == [("ACK", ok)]
    assert v.mode == rtl


def test_nan_in_the_parameters_a_command_ignores_is_accepted(host):
    """MAVSDK sends NaN in unused parameters (yaw, latitude, longitude): ArduCopter reads none."""
    nan = float("nan")
    host.tick(3 * TICK_HZ)
    v = host.vehicles[0]
    assert _result(host.inject(0, command_long(176, 1, 4, nan, nan)), 176) == 0
    assert _result(host.inject(0, command_long(400, 1, nan, nan, nan, nan, nan, nan)), 400) == 0
    assert v.armed
    replies = host.inject(0, command_long(22, nan, nan, 0, nan, nan, nan, 5.0))
    assert _result(replies, 22) == 0
    assert v.in_air
    for _ in range(20 * TICK_HZ):
        host.tick()
        if host.fleet.pos_enu_m[0, 2] > 4.5:
            break
    assert _result(host.inject(0, command_long(20, *([nan] * 7))), 20) == 0  # RTL
    assert v.mode == 6
    assert _result(host.inject(0, command_long(21, *([nan] * 7))), 21) == 0  # LAND
    assert v.mode == 9
    replies = host.inject(0, command_long(22, 0, 0, 0, 0, 0, 0, nan))  # the altitude is read
    assert _result(replies, 22) == M.MAV_RESULT_DENIED
    assert v.counters.refused == 1


@pytest.mark.parametrize("mode", [4, 5, 17, 2, 0])  # GUIDED LOITER BRAKE ALT_HOLD STABILIZE
def test_land_rtl_and_mode_changes_are_accepted_from_every_flying_mode(host, mode):
    """The issue's MAVSDK flight: after the offboard leg it holds, and land() must be obeyed."""
    host.tick(3 * TICK_HZ)
    _fly_to(host, alt_m=5.0)
    v = host.vehicles[0]
    _target(host, M.MAV_FRAME_LOCAL_NED, 3527, vx=2.0)  # an offboard-style velocity leg
    host.tick(5 * TICK_HZ)  # it ends: GUID_TIMEOUT, brake, hold
    assert _result(host.inject(0, command_long(176, 1, mode)), 176) == 0
    assert v.mode == mode
    assert _result(host.inject(0, command_long(20)), 20) == 0
    assert v.mode == 6
    assert _result(host.inject(0, command_long(176, 1, mode)), 176) == 0
    assert _result(host.inject(0, command_long(21, 0, 0, 0, float("nan"))), 21) == 0
    assert v.mode == 9
    for _ in range(30 * TICK_HZ):
        host.tick()
        if not v.armed:
            break
    assert not v.armed
    assert host.fleet.pos_enu_m[0, 2] < 0.1


def test_take_off_in_loiter_as_arducopter_allows(host):
    host.tick(3 * TICK_HZ)
    v = host.vehicles[0]
    assert _result(host.inject(0, command_long(176, 1, 5)), 176) == 0  # LOITER
    assert _result(host.inject(0, command_long(400, 1)), 400) == 0
    assert _result(host.inject(0, command_long(22, 0, 0, 0, 0, 0, 0, 4.0)), 22) == 0
    for _ in range(20 * TICK_HZ):
        host.tick()
    assert abs(host.fleet.pos_enu_m[0, 2] - 4.0) < 0.3
    assert v.mode == 5


def test_replies_go_to_the_last_client_and_the_recent_others():
    from sitl_quad.mavlink.endpoint import MAX_PEERS, PEER_KEEP_S, Sender

    class Sock:
        def __init__(self):
            self.sent = []

        def sendto(self, buf, dest):
            self.sent.append(dest)

    sock = Sock()
    s = Sender(sock)
    s.out = ("127.0.0.1", 14550)
    s.write(b"x")
    assert sock.sent == [s.out]  # nobody talked yet: only --out
    a, b = ("127.0.0.1", 1001), ("127.0.0.1", 1002)
    s.heard(a, 0.0)
    s.heard(b, 1.0)  # MAVSDK beside the ground station: both answered
    assert s.peer == b
    assert s.peers == (a, b)
    s.heard(b, PEER_KEEP_S + 0.5)  # a silent too long: dropped
    assert s.peers == (b,)
    s.heard(b, 1000.0)  # the last talker is never dropped for silence
    assert s.peers == (b,)
    for port in range(2000, 2000 + 2 * MAX_PEERS):
        s.heard(("127.0.0.1", port), 1001.0)
    assert len(s.peers) == MAX_PEERS
    assert s.peer == ("127.0.0.1", 2000 + 2 * MAX_PEERS - 1)
    sock.sent.clear()
    s.heard(s.out, 1001.0)  # a client on the --out address gets each message once
    s.write(b"x")
    assert sorted(sock.sent) == sorted(s.peers)
    assert len(sock.sent) == MAX_PEERS
