"""PX4 behaviour of a simulated vehicle (``swarm sitl --autopilot px4``), in process."""

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from sitl_quad.errors import SitlError
from sitl_quad.mavlink.host import SitlHost
from sitl_quad.mavlink.px4_params import int32_to_wire, wire_to_int32
from sitl_quad.mavlink.px4_telemetry import FLIGHT_SW_VERSION
from swarm_mavlink import px4

TICK_HZ = 20
NAN = float("nan")
REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED
VEL_ONLY = 0b0000_1111_1100_0111  # 4039: velocity only, no yaw
POS_ONLY = 0b0000_1111_1111_1000  # 4088: position only, no yaw


def _host(*, params=None, spawn=((0.0, 0.0, 0.0),)):
    """A PX4 host ticked in process: never opened, so no socket (a unit test)."""
    return SitlHost([list(s) for s in spawn], settle_s=1.0, autopilot="px4", params=params)


@pytest.fixture
def host():
    return _host()


def _cmd(host, command, *params, comp=190):
    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
    msg = M.MAVLink_command_long_message(1, 1, command, 0, *p)
    msg.pack(M.MAVLink(None, srcSystem=245, srcComponent=comp))  # the sender's ids
    return host.inject(0, msg)


def _ack(replies, command):
    acks = [r for r in replies if r.get_type() == "COMMAND_ACK" and r.command == command]
    assert len(acks) == 1
    return acks[0].result


def _texts(replies):
    """The STATUSTEXTs, chunks of one id joined (PX4 splits texts over 50 characters)."""
    out, open_id = [], None
    for r in replies:
        if r.get_type() != "STATUSTEXT":
            continue
        if r.id and r.id == open_id:
            out[-1] += r.text
        else:
            out.append(r.text)
        open_id = r.id if r.id and len(r.text) == 50 else None
    return out


def _velocity(host, vn=0.0, ve=0.0, vd=0.0):
    msg = M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0
    )
    return host.inject(0, msg)


def _mode(host, i=0):
    return host.vehicles[i].heartbeat(host.sim_time_s).custom_mode


def _tick_until(host, cond, seconds, every=None):
    for _ in range(int(seconds * TICK_HZ)):
        if every is not None:
            every()
        host.tick()
        if cond():
            return
    raise AssertionError("condition not reached")


def _airborne(host, alt_m=2.5):
    """Ready, armed, taken off with NaN (MIS_TAKEOFF_ALT), at altitude in AUTO.LOITER."""
    host.tick(int(1.5 * TICK_HZ))
    assert _ack(_cmd(host, 400, 1), 400) == 0
    assert _ack(_cmd(host, 22, NAN, NAN, NAN, NAN, NAN, NAN, NAN), 22) == 0
    _tick_until(host, lambda: _mode(host) == px4.AUTO_LOITER, 20)
    assert abs(host.fleet.pos_enu_m[0, 2] - alt_m) < 0.6


def test_heartbeat_says_px4_and_boots_in_hold(host):
    hb = host.vehicles[0].heartbeat(0.0)
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == px4.AUTO_LOITER  # PX4's boot intention without RC
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY


def test_arming_waits_for_a_position_then_says_so_as_px4(host):
    replies = _cmd(host, 400, 1)
    assert _ack(replies, 400) == REJECTED
    assert _texts(replies) == [
        "Arming denied: Resolve system health failures first",
        "Preflight Fail: GPS fix too low",
    ]
    sys_status = host.vehicles[0]._one_shot(M.MAVLINK_MSG_ID_SYS_STATUS, 0.0, host._one_view(0))
    assert not sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    host.tick(int(1.5 * TICK_HZ))
    sys_status = host.vehicles[0]._one_shot(
        M.MAVLINK_MSG_ID_SYS_STATUS, host.sim_time_s, host._one_view(0)
    )
    assert sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    replies = _cmd(host, 400, 1)
    assert _ack(replies, 400) == 0
    assert "Armed by external command" in _texts(replies)
    hb = host.vehicles[0].heartbeat(host.sim_time_s)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert _ack(_cmd(host, 400, NAN), 400) == M.MAV_RESULT_UNSUPPORTED


def test_armed_but_never_airborne_disarms_after_com_disarm_prflt(host):
    host.tick(int(1.5 * TICK_HZ))
    assert _ack(_cmd(host, 400, 1), 400) == 0
    host.tick(9 * TICK_HZ)
    assert host.vehicles[0].armed
    host.tick(2 * TICK_HZ)  # past COM_DISARM_PRFLT (10 s)
    assert not host.vehicles[0].armed


def test_offboard_is_refused_without_setpoints_then_accepted_with_them(host):
    _airborne(host)
    replies = _cmd(host, 176, 1, px4.MAIN_OFFBOARD)
    assert _ack(replies, 176) == REJECTED
    assert _texts(replies) == ["Switching to Offboard is currently not available"]
    assert _mode(host) == px4.AUTO_LOITER
    for _ in range(5):  # streamed before the mode change, as PX4 requires
        _velocity(host, vn=2.0)
        host.tick(2)
    assert _ack(_cmd(host, 176, 1, px4.MAIN_OFFBOARD), 176) == 0
    assert _mode(host) == px4.OFFBOARD
    start = host.fleet.pos_enu_m[0].copy()
    for _ in range(3 * TICK_HZ):
        _velocity(host, vn=2.0)
        host.tick()
    moved = host.fleet.pos_enu_m[0] - start
    assert moved[1] > 4.0  # north
    assert abs(moved[0]) < 0.5


@pytest.mark.parametrize(
    ("action", "fallback"), [(0, px4.AUTO_RTL), (4, px4.AUTO_LAND), (5, px4.AUTO_LOITER)]
)
def test_offboard_loss_falls_back_after_com_of_loss_t(action, fallback, caplog):
    host = _host(params={"COM_OBL_RC_ACT": action, "RTL_RETURN_ALT": 5})
    try:
        _airborne(host)
        for _ in range(5):
            _velocity(host, vn=1.0)
            host.tick(2)
        _velocity(host, vn=1.0)  # the last setpoint
        lost_at = host.sim_time_s
        assert _ack(_cmd(host, 176, 1, px4.MAIN_OFFBOARD), 176) == 0
        out = []
        caplog.clear()
        for _ in range(3 * TICK_HZ):
            before = _mode(host)
            host.tick()
            if _mode(host) != before:
                out.append((host.sim_time_s - lost_at, _mode(host)))
        # Without RC, PX4's stick-mode actions (0-2) end in Return; 4 lands, 5 holds.
        assert out[0][1] == fallback
        assert 1.0 <= out[0][0] <= 1.0 + 2 / TICK_HZ  # COM_OF_LOSS_T
        hb = host.vehicles[0].heartbeat(host.sim_time_s)
        assert hb.system_status == M.MAV_STATE_CRITICAL  # in failsafe
        said = [r.getMessage() for r in caplog.records if r.name == "sitl"]  # what the host sent
        assert said[:2] == ["[1] Failsafe activated", "[1] No offboard signal"]
        if fallback == px4.AUTO_LOITER:  # the intention is still OFFBOARD: setpoints bring it back
            _velocity(host, vn=1.0)
            host.tick()
            assert _mode(host) == px4.OFFBOARD
    finally:
        host.close()


def test_takeoff_altitude_is_amsl_and_nan_means_mis_takeoff_alt(host):
    v = host.vehicles[0]
    host.tick(int(1.5 * TICK_HZ))
    home_amsl = v.home.alt_m
    assert _ack(_cmd(host, 400, 1), 400) == 0
    replies = _cmd(host, 22, NAN, NAN, NAN, NAN, NAN, NAN, home_amsl + 6.0)  # QGC: home + 6
    assert _ack(replies, 22) == 0
    assert _mode(host) == px4.AUTO_TAKEOFF
    _tick_until(host, lambda: _mode(host) == px4.AUTO_LOITER, 20)
    host.tick(8 * TICK_HZ)
    assert abs(host.fleet.pos_enu_m[0, 2] - 6.0) < 0.05  # holds at the altitude, not short of it
    ext = v._one_shot(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, host.sim_time_s, host._one_view(0))
    assert ext.landed_state == M.MAV_LANDED_STATE_IN_AIR


def test_takeoff_below_the_minimum_is_raised_and_nan_says_the_default(host):
    host.tick(int(1.5 * TICK_HZ))
    v = host.vehicles[0]
    replies = _cmd(host, 22, 0, 0, 0, NAN, NAN, NAN, v.home.alt_m + 1.0)  # sent disarmed
    assert _ack(replies, 22) == 0
    assert _texts(replies) == ["Using minimum takeoff altitude: 2.50 m"]
    assert _mode(host) == px4.AUTO_TAKEOFF
    assert not v.in_air  # flown at arming
    assert _ack(_cmd(host, 400, 1), 400) == 0
    _tick_until(host, lambda: _mode(host) == px4.AUTO_LOITER, 20)
    assert abs(host.fleet.pos_enu_m[0, 2] - 2.5) < 0.6
    replies = _cmd(host, 21, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
    assert _texts(replies) == ["Landing at current position"]
    replies = _cmd(host, 22, *[NAN] * 7)
    assert _texts(replies) == ["Using default takeoff altitude: 2.5 m"]


def test_land_lands_and_disarms_after_com_disarm_land(host):
    _airborne(host)
    v = host.vehicles[0]
    assert _ack(_cmd(host, 400, 0), 400) == REJECTED  # "Disarming denied: not landed"
    assert _ack(_cmd(host, 21), 21) == 0
    assert _mode(host) == px4.AUTO_LAND
    ext = v._one_shot(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, host.sim_time_s, host._one_view(0))
    assert ext.landed_state == M.MAV_LANDED_STATE_LANDING
    _tick_until(host, lambda: not v.in_air, 20)
    touchdown = host.sim_time_s
    assert v.armed  # COM_DISARM_LAND (2 s) after touchdown
    _tick_until(host, lambda: not v.armed, 4)
    assert 2.0 <= host.sim_time_s - touchdown <= 2.0 + 2 / TICK_HZ
    assert _mode(host) == px4.AUTO_LOITER  # the intention after disarming


def test_arm_after_an_offboard_landing_is_refused_until_a_mode_is_set(host):
    """The quirk measured on a real PX4: the intention returns to OFFBOARD after the landing."""
    _airborne(host)
    for _ in range(5):
        _velocity(host)
        host.tick(2)
    assert _ack(_cmd(host, 176, 1, px4.MAIN_OFFBOARD), 176) == 0
    assert _ack(_cmd(host, 21), 21) == 0
    v = host.vehicles[0]
    _tick_until(host, lambda: not v.armed, 20)
    assert _mode(host) == px4.OFFBOARD
    replies = _cmd(host, 400, 1)
    assert _ack(replies, 400) == REJECTED
    assert "Preflight Fail: No offboard signal" in _texts(replies)
    assert _ack(_cmd(host, 176, 1, px4.MAIN_AUTO, px4.SUB_LOITER), 176) == 0  # disarmed: allowed
    assert _ack(_cmd(host, 400, 1), 400) == 0


def test_return_climbs_flies_home_and_lands(host):
    host.vehicles[0].params.set("RTL_RETURN_ALT", 6.0)
    _airborne(host)
    for _ in range(5):
        _velocity(host, ve=3.0)
        host.tick(2)
    assert _ack(_cmd(host, 176, 1, px4.MAIN_OFFBOARD), 176) == 0
    for _ in range(4 * TICK_HZ):
        _velocity(host, ve=3.0)
        host.tick()
    assert host.fleet.pos_enu_m[0, 0] > 8.0
    replies = _cmd(host, 20)
    assert _texts(replies) == ["Returning to launch"]
    assert _mode(host) == px4.AUTO_RTL
    v = host.vehicles[0]
    _tick_until(host, lambda: not v.armed, 60)
    assert np.linalg.norm(host.fleet.pos_enu_m[0, :2]) < 1.5


def test_local_position_is_from_the_ekf_origin_and_home_moves_at_arming():
    host = _host(spawn=((30.0, 40.0, 0.0),))
    try:
        v = host.vehicles[0]
        view = host._one_view(0)
        assert v._one_shot(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0.0, view) is None  # no fix yet
        sent = []
        for _ in range(int(1.5 * TICK_HZ)):
            host.tick()
        sent = [
            m.get_type()
            for m in v.update(host.sim_time_s, 0.0, host._one_view(0), 0.0)
            if m.get_type() != "STATUSTEXT"
        ]
        assert sent == []  # origin and home went out once, at the first fix
        origin = v._one_shot(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, host.sim_time_s, view)
        assert origin.latitude == round(v.home.lat_deg * 1e7)
        home = v._one_shot(M.MAVLINK_MSG_ID_HOME_POSITION, host.sim_time_s, view)
        assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0)
        replies = _cmd(host, 512, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
        assert [r.get_type() for r in replies] == ["COMMAND_ACK", "GPS_GLOBAL_ORIGIN"]
        # Fly 10 m north, land there and arm again: home moves, the origin does not.
        _airborne(host)
        for _ in range(5):
            _velocity(host, vn=2.0)
            host.tick(2)
        assert _ack(_cmd(host, 176, 1, px4.MAIN_OFFBOARD), 176) == 0
        _tick_until(
            host, lambda: host.fleet.pos_enu_m[0, 1] > 49.5, 15, every=lambda: _velocity(host, 2.0)
        )
        assert _ack(_cmd(host, 176, 1, px4.MAIN_AUTO, px4.SUB_LOITER), 176) == 0
        host.tick(3 * TICK_HZ)
        assert _ack(_cmd(host, 21), 21) == 0
        _tick_until(host, lambda: not v.armed, 30)
        replies = _cmd(host, 400, 1)
        assert _ack(replies, 400) == 0
        home = next(r for r in replies if r.get_type() == "HOME_POSITION")
        lpos = v._one_shot(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, host.sim_time_s, host._one_view(0))
        assert home.x == pytest.approx(lpos.x, abs=0.05)
        assert home.x > 9.0  # north of the origin, where it landed
        assert home.y == pytest.approx(0.0, abs=0.5)
        assert lpos.x == pytest.approx(host.fleet.pos_enu_m[0, 1] - 40.0, abs=0.01)
    finally:
        host.close()


def test_parameters_have_px4_names_and_int32_go_bytewise(host):
    v = host.vehicles[0]
    replies = host.inject(0, M.MAVLink_param_request_list_message(1, 1))
    by_name = {r.param_id: r for r in replies}
    for name in (
        "MAV_SYS_ID",
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "COM_DISARM_LAND",
        "COM_DISARM_PRFLT",
        "MIS_TAKEOFF_ALT",
        "MPC_LAND_SPEED",
        "RTL_RETURN_ALT",
        "NAV_DLL_ACT",
        "COM_DL_LOSS_T",
        "GF_ACTION",
        "GF_MAX_HOR_DIST",
        "GF_MAX_VER_DIST",
        "BAT1_CAPACITY",
    ):
        assert name in by_name, name
    assert "SYSID_THISMAV" not in by_name
    assert "LAND_SPEED" not in by_name
    sysid = by_name["MAV_SYS_ID"]
    assert sysid.param_type == M.MAV_PARAM_TYPE_INT32
    assert wire_to_int32(sysid.param_value) == 1  # its bytes, not 1.0
    assert sysid.param_value != 1.0
    assert by_name["COM_DL_LOSS_T"].param_value == int32_to_wire(10)
    assert by_name["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)
    assert by_name["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    # PARAM_SET of an INT32 is decoded bytewise too, and what it maps to follows.
    set_msg = M.MAVLink_param_set_message(
        1, 1, b"COM_OBL_RC_ACT", int32_to_wire(5), M.MAV_PARAM_TYPE_INT32
    )
    (echo,) = host.inject(0, set_msg)
    assert wire_to_int32(echo.param_value) == 5
    assert v.params["COM_OBL_RC_ACT"] == 5
    host.inject(
        0, M.MAVLink_param_set_message(1, 1, b"MPC_LAND_SPEED", 1.2, M.MAV_PARAM_TYPE_REAL32)
    )
    assert v.params["LAND_SPEED"] == pytest.approx(120.0)  # the shared landing reads cm/s
    (warn,) = host.inject(0, M.MAVLink_param_set_message(1, 1, b"LAND_SPEED", 90, 4))
    assert "ArduPilot name" in warn.text


def test_param_flags_take_the_autopilots_own_names():
    with pytest.raises(SitlError, match="an ArduPilot name"):
        SitlHost([[0, 0, 0]], autopilot="px4", params={"FS_GCS_TIMEOUT": 30})
    with pytest.raises(SitlError, match="a PX4 name"):
        SitlHost([[0, 0, 0]], params={"COM_OF_LOSS_T": 2})
    h = SitlHost([[0, 0, 0]], autopilot="px4", params={"COM_OF_LOSS_T": 2, "SQ_K_POS": 1.5})
    assert h.vehicles[0].params["COM_OF_LOSS_T"] == 2.0


def test_autopilot_version_is_px4s(host):
    replies = _cmd(host, 512, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    (av,) = [r for r in replies if r.get_type() == "AUTOPILOT_VERSION"]
    caps = av.capabilities
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
    ):
        assert caps & bit
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert av.flight_sw_version == FLIGHT_SW_VERSION == 0x010F04FF
    assert [r.get_type() for r in _cmd(host, 520, 1)] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]


def test_streams_have_no_ekf_status_and_carry_extended_sys_state(host):
    v = host.vehicles[0]
    host.tick(int(1.5 * TICK_HZ))
    kinds = {m.get_type() for m in v.streams(host.sim_time_s + 20.0, host._one_view(0))}
    assert "EKF_STATUS_REPORT" not in kinds
    for kind in (
        "HEARTBEAT",
        "SYS_STATUS",
        "GPS_RAW_INT",
        "GLOBAL_POSITION_INT",
        "LOCAL_POSITION_NED",
        "ATTITUDE",
        "BATTERY_STATUS",
        "EXTENDED_SYS_STATE",
        "HOME_POSITION",
        "GPS_GLOBAL_ORIGIN",
    ):
        assert kind in kinds, kind
    assert (
        _ack(_cmd(host, 512, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT), 512) == M.MAV_RESULT_UNSUPPORTED
    )


def test_datalink_loss_is_off_by_default_and_nav_dll_act_acts():
    host = _host(params={"NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5})
    try:
        v = host.vehicles[0]
        host.tick(int(1.5 * TICK_HZ))
        replies = _cmd(host, 400, 1)
        assert "Preflight Fail: No connection to the ground control station" in _texts(replies)
        gcs = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
        gcs.pack(M.MAVLink(None, srcSystem=77, srcComponent=190))  # any sysid counts on PX4
        host.inject(0, gcs)
        assert _ack(_cmd(host, 400, 1), 400) == 0
        assert _ack(_cmd(host, 22, *[NAN] * 7), 22) == 0
        _tick_until(
            host, lambda: _mode(host) == px4.AUTO_LOITER, 20, every=lambda: host.inject(0, gcs)
        )
        silent_from = host.sim_time_s
        _tick_until(host, lambda: v.failsafe == "datalink-hold", 8)
        assert host.sim_time_s - silent_from > 5.0 - 1 / TICK_HZ  # COM_DL_LOSS_T after the last
        assert _mode(host) == px4.AUTO_LOITER  # Hold for COM_FAIL_ACT_T (5 s) first
        held_from = host.sim_time_s
        _tick_until(host, lambda: _mode(host) == px4.AUTO_LAND, 8)  # NAV_DLL_ACT 3: Land
        assert host.sim_time_s - held_from == pytest.approx(5.0, abs=1.5 / TICK_HZ)
        assert v.failsafe == "datalink"
        assert v.in_air
    finally:
        host.close()
    quiet = _host()
    try:
        _airborne(quiet)
        quiet.tick(15 * TICK_HZ)  # no ground station at all, NAV_DLL_ACT 0: nothing happens
        assert _mode(quiet) == px4.AUTO_LOITER
    finally:
        quiet.close()


def test_mode_changes_while_armed_need_a_mode_that_can_run(host):
    _airborne(host)
    assert _ack(_cmd(host, 176, 1, px4.MAIN_POSCTL), 176) == REJECTED  # no RC
    replies = _cmd(host, 176, 1, px4.MAIN_POSCTL, comp=1)  # not QGC/MAVSDK: no explanation
    assert _texts(replies) == []
    assert _ack(_cmd(host, 176, 1, px4.MAIN_AUTO, px4.SUB_RTL), 176) == 0
    assert _mode(host) == px4.AUTO_RTL
    assert _ack(_cmd(host, 176, 1, px4.MAIN_AUTO, px4.SUB_LAND), 176) == 0
    assert _mode(host) == px4.AUTO_LAND
    assert _ack(_cmd(host, 176, 1, 99), 176) == 0  # unknown main mode: PX4 changes nothing
    assert _mode(host) == px4.AUTO_LAND
    set_mode = M.MAVLink_set_mode_message(1, 1, px4.AUTO_LOITER)
    assert _ack(host.inject(0, set_mode), M.MAVLINK_MSG_ID_SET_MODE) == 0
    assert _mode(host) == px4.AUTO_LOITER
    assert math.isfinite(host.fleet.pos_enu_m[0, 2])
