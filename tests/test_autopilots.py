"""Autopilot strategies: ArduCopter and PX4 told apart by HEARTBEAT, each flown its own way.

The strategy tables are checked against the protocol; the missions fly on
fakes (gcs.fakes) whose PX4 keeps PX4's hand-over rules. The same flights
over UDP against `swarm sitl --autopilot px4` are in test_px4_missions.py.
"""

import math

import numpy as np
import pytest
from flights import scenario_mission
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.fakes import FakeMesh, FakeStation
from gcs.mavlink import packets
from gcs.mavlink.autopilots import ARDUPILOT, PX4, autopilot_of, param_name
from gcs.mavlink.fleet import FleetRegistry, VehicleRecord, height_above_home_m
from gcs.mission import Phase
from gcs.mission.divergence import departure_event, left_guided
from scenarios import load_scenario
from swarm_mavlink import ardupilot as ap
from swarm_mavlink import px4
from swarm_mavlink.geo import Home, geodetic_to_enu

HOME = Home(-35.363261, 149.165230, 584.0)


def _packed(msg, sysid=1):
    packer = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mav.MAVLink(None).parse_buffer(msg.pack(packer))[0]


def _heartbeat(autopilot, mode, armed=False):
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return _packed(
        mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, autopilot, base, mode, 3, 3)
    )


# ------------------------------------------------------------------ telling them apart


def test_the_heartbeat_picks_the_strategy_and_names_the_mode():
    fleet = FleetRegistry()
    v = fleet.on_message("udp", _heartbeat(mav.MAV_AUTOPILOT_PX4, px4.AUTO_LOITER), 0.0)
    assert v is not None
    assert v.flavour is PX4
    assert v.flavour.mode_name(v.mode) == "AUTO.LOITER"
    assert left_guided(v) == "left OFFBOARD (mode AUTO.LOITER)"
    a = fleet.on_message("udp2", _heartbeat(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, ap.BRAKE), 0.0)
    assert a is not None
    assert a.flavour is ARDUPILOT
    assert left_guided(a) == "left GUIDED (mode BRAKE)"
    assert departure_event(v, "x") == "vehicle 1 diverged (x): held"  # PX4's Hold holds it
    v.mode = px4.AUTO_RTL  # PX4's offboard loss without RC: Return
    assert left_guided(v) == "left OFFBOARD (mode AUTO.RTL)"
    assert departure_event(v, left_guided(v)) == (
        "vehicle 1 diverged (left OFFBOARD (mode AUTO.RTL)): not held, it flies AUTO.RTL on its own"
    )
    generic = VehicleRecord(link="x", sysid=3, autopilot=mav.MAV_AUTOPILOT_GENERIC)
    assert autopilot_of(generic) is ARDUPILOT  # the protocol's common ground


def test_px4_modes_are_set_as_main_and_sub_and_ardupilot_as_one_number():
    assert PX4.set_mode_params(px4.OFFBOARD) == (1, px4.MAIN_OFFBOARD, 0)
    assert PX4.set_mode_params(px4.AUTO_LOITER) == (1, px4.MAIN_AUTO, px4.SUB_LOITER)
    assert ARDUPILOT.set_mode_params(ap.GUIDED) == (1, ap.GUIDED)


def test_a_px4_takeoff_asks_for_an_amsl_altitude_and_stays_where_it_is():
    p = PX4.takeoff_params(5.0, 584.0)
    assert p[6] == 589.0  # param7: AMSL, as QGroundControl sends it
    assert all(math.isnan(x) for x in p[3:6])  # yaw, lat, lon: unchanged (0 is the equator)
    assert math.isnan(PX4.takeoff_params(5.0, None)[6])  # no home: MIS_TAKEOFF_ALT
    assert ARDUPILOT.takeoff_params(5.0, 584.0) == (0, 0, 0, 0, 0, 0, 5.0)  # above home
    msg = packets.command_long(1, mav.MAV_CMD_NAV_TAKEOFF, *p)
    assert math.isnan(msg.param5)
    assert msg.param7 == 589.0
    with pytest.raises(ValueError, match="infinite"):
        packets.command_long(1, mav.MAV_CMD_NAV_TAKEOFF, math.inf)


def test_px4_is_ready_without_ardupilots_ekf_report():
    v = VehicleRecord(link="x", sysid=1, autopilot=mav.MAV_AUTOPILOT_PX4)
    v.gps_fix, v.prearm_ok = 3, True
    assert not v.ready  # no position yet
    v.pos_ned_m = np.zeros(3)
    assert v.ready
    v.prearm_ok = False
    assert not v.ready
    a = VehicleRecord(link="y", sysid=2, gps_fix=3, prearm_ok=True, pos_ned_m=np.zeros(3))
    assert not a.ready  # ArduCopter: the EKF must say it has a position
    a.ekf_flags = mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS
    assert a.ready


def test_parameters_that_differ_by_name_are_mapped_in_one_place():
    assert param_name(ARDUPILOT, "gcs_loss_action").name == "FS_GCS_ENABLE"
    assert param_name(PX4, "gcs_loss_action").name == "NAV_DLL_ACT"
    assert param_name(ARDUPILOT, "land_speed_mps").scale == 100.0  # LAND_SPEED is cm/s
    assert param_name(PX4, "land_speed_mps").name == "MPC_LAND_SPEED"
    assert set(ARDUPILOT.params) == set(PX4.params)
    with pytest.raises(KeyError, match="px4 has no parameter for 'nope'"):
        param_name(PX4, "nope")


# ------------------------------------------------------------------ the local frame's origin


def test_the_local_origin_is_home_less_homes_local_position_until_the_ekf_origin_comes():
    fleet = FleetRegistry()
    fleet.on_message("udp", _heartbeat(mav.MAV_AUTOPILOT_PX4, px4.AUTO_LOITER), 0.0)
    # Home 30 m north, 40 m east and 2 m above where the EKF began (PX4: home set at arming).
    lat, lon, alt = HOME.lat_deg + 30 / 111_320, HOME.lon_deg, HOME.alt_m + 2.0
    home_msg = mav.MAVLink_home_position_message(
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
        30.0,
        0.0,
        -2.0,
        [1, 0, 0, 0],
        0,
        0,
        0,
    )
    v = fleet.on_message("udp", _packed(home_msg), 0.1)
    assert v is not None
    assert v.origin is not None
    assert v.home is not None
    back = geodetic_to_enu(v.origin.lat_deg, v.origin.lon_deg, v.origin.alt_m, v.home)
    np.testing.assert_allclose(back, [0.0, -30.0, -2.0], atol=1e-3)  # 30 m south, 2 m below
    v.pos_ned_m = np.array([30.0, 0.0, -7.0])  # 5 m above home
    assert height_above_home_m(v) == pytest.approx(5.0)
    origin = mav.MAVLink_gps_global_origin_message(
        round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7), round(HOME.alt_m * 1000)
    )
    fleet.on_message("udp", _packed(origin), 0.2)
    assert v.origin_exact
    assert v.origin.lat_deg == pytest.approx(HOME.lat_deg)
    fleet.on_message("udp", _packed(home_msg), 0.3)  # a later home does not move it
    assert v.origin.lat_deg == pytest.approx(HOME.lat_deg)


# ------------------------------------------------------------------ missions on fakes


def _mission(autopilots, count=None, **kw):
    s = load_scenario("case2")
    gs = FakeStation(count or len(autopilots), home=s.home, autopilots=autopilots)
    mesh = FakeMesh()
    return s, gs, mesh, scenario_mission(gs, mesh, gs.vehicles, s, **kw)


def test_a_px4_swarm_is_armed_taken_off_handed_to_offboard_and_lands():
    s, gs, _, mission = _mission(("px4",) * 3, on_arrival="land")
    result = mission.run(timeout_s=300)
    assert result.state == "done", result.reason
    assert result.arrived
    # Armed first, take-off in AUTO.TAKEOFF, OFFBOARD only once fed: never GUIDED's order.
    assert [name for sysid, name in gs.commands if sysid == 1] == [
        "arm", "takeoff", "mode", "land",
    ]  # fmt: skip
    final = np.array([gs.position_enu_m(v) for v in gs.vehicles])
    assert np.linalg.norm(final[:, :2].mean(axis=0) - s.goal.position_enu_m[:2]) < 1.0
    assert all(not v.armed for v in gs.vehicles)


def test_a_px4_left_in_offboard_on_the_ground_is_put_in_hold_before_it_is_armed():
    # PX4 goes back to OFFBOARD when it disarms after a landing begun there, and will not
    # arm in it without setpoints: the ground station sets Hold first.
    _, gs, _, mission = _mission(("px4",))
    gs.vehicles[0].mode = px4.OFFBOARD
    result = mission.run(timeout_s=300)
    assert result.state == "done", result.reason
    assert [name for _, name in gs.commands][:3] == ["mode", "arm", "takeoff"]


def test_offboard_is_asked_for_only_after_setpoints_have_streamed():
    _, gs, _, mission = _mission(("px4",))
    asked = []
    set_mode = gs.set_mode

    def watch(v, mode, **kw):
        if mode == px4.OFFBOARD:
            asked.append(gs.t_s - gs._sims[v.key].setpoint_s)
        return set_mode(v, mode, **kw)

    gs.set_mode = watch
    result = mission.run(timeout_s=300)
    assert result.state == "done", result.reason
    assert asked
    assert all(age <= gs.period_s + 1e-9 for age in asked)


def _refuse_offboard(gs, times):
    """The first ``times`` OFFBOARD requests of each vehicle are refused, as PX4 does before it
    has had setpoints for long enough."""
    set_mode, refused = gs.set_mode, {}

    def refusing(v, mode, **kw):
        if mode == px4.OFFBOARD and refused.get(v.key, 0) < times:
            refused[v.key] = refused.get(v.key, 0) + 1
            gs.refuse["mode"] = "Switching to Offboard is currently not available"
        else:
            gs.refuse.pop("mode", None)
        return set_mode(v, mode, **kw)

    gs.set_mode = refusing
    return refused


def test_a_refused_offboard_is_fed_longer_and_asked_again():
    _, gs, _, mission = _mission(("px4",) * 2)
    refused = _refuse_offboard(gs, times=2)
    result = mission.run(timeout_s=300)
    assert result.state == "done", result.reason
    assert list(refused.values()) == [2, 2]


def test_offboard_refused_over_and_over_fails_the_mission_naming_it():
    _, gs, _, mission = _mission(("px4",))
    _refuse_offboard(gs, times=100)
    result = mission.run(timeout_s=300)
    assert result.state == "failed"
    assert "Switching to Offboard is currently not available" in result.reason
    assert "of handover" in result.reason


def test_a_mixed_swarm_of_ardupilot_and_px4_arrives_in_formation():
    s, gs, _, mission = _mission(("ardupilot", "px4", "ardupilot", "px4"))
    result = mission.run(timeout_s=300)
    assert result.state == "done", result.reason
    assert result.arrived
    modes = {v.sysid: v.flavour.mode_name(v.mode) for v in gs.vehicles}
    # Held at B: ArduCopter in GUIDED (GUID_TIMEOUT), PX4 put in Hold rather than left to
    # fall out of OFFBOARD when the setpoints stop.
    assert modes == {1: "GUIDED", 2: "AUTO.LOITER", 3: "GUIDED", 4: "AUTO.LOITER"}
    pos = np.array([gs.position_enu_m(v) for v in gs.vehicles])
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)[np.triu_indices(4, 1)]
    assert d.min() > 0.5 * s.params.potential.delta_m


def test_a_px4_vehicle_whose_setpoints_stop_returns_on_its_own_and_the_rest_arrive():
    _, gs, _, mission = _mission(("px4",) * 3)
    lone = gs.vehicles[2]
    dropped = []

    def drop_at_3_s(t):
        if t > 3.0 and not dropped:
            gs.drop_setpoints(lone)
            dropped.append(t)

    mission.tick_hooks.append(drop_at_3_s)
    result = mission.run(timeout_s=300)
    assert dropped
    assert result.state == "done", result.reason
    assert result.arrived
    assert [why for sysid, why in mission.diverged] == ["left OFFBOARD (mode AUTO.RTL)"]
    assert lone.mode == px4.AUTO_RTL  # PX4's own decision: not put in Hold, not landed by us
    assert mission.members[lone.key].phase == Phase.DONE


def test_a_px4_abort_that_holds_puts_every_vehicle_in_hold():
    _, gs, _, mission = _mission(("px4",) * 3)

    def abort_at_4_s(t):
        if t > 4.0:
            mission.abort("operator", land=False)

    mission.tick_hooks.append(abort_at_4_s)
    result = mission.run(timeout_s=300)
    assert result.state == "aborted"
    assert all(v.mode == px4.AUTO_LOITER and v.armed for v in gs.vehicles)


# ------------------------------------------------------------------ streams asked of each


class _Link:
    """A link that keeps what the station sends (never opened: no socket)."""

    def __init__(self, name: str) -> None:
        self.name, self.sent = name, []

    def send(self, msg, sysid=None) -> None:
        self.sent.append(msg)


@pytest.mark.parametrize(
    ("autopilot", "asks_ekf", "falls_back"),
    [(mav.MAV_AUTOPILOT_ARDUPILOTMEGA, True, True), (mav.MAV_AUTOPILOT_PX4, False, False)],
)
def test_each_autopilot_is_asked_only_for_what_it_sends(autopilot, asks_ekf, falls_back):
    from gcs.mavlink.station import GroundStation

    gs = GroundStation(["udpout:127.0.0.1:9"])  # never opened
    link = _Link("fake")
    gs.links[link.name] = link
    gs._fold(link, _heartbeat(autopilot, 0))
    asked = {int(m.param1) for m in link.sent if getattr(m, "command", None) == 511}
    assert mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED in asked
    assert (mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT in asked) is asks_ekf
    requested = {int(m.param1) for m in link.sent if getattr(m, "command", None) == 512}
    assert requested == {mav.MAVLINK_MSG_ID_HOME_POSITION, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN}
    link.sent.clear()
    refused = mav.MAVLink_command_ack_message(511, mav.MAV_RESULT_UNSUPPORTED)
    gs._fold(link, _packed(refused))
    # The older REQUEST_DATA_STREAM only where it exists (ArduPilot; PX4 never had it).
    assert any(m.get_type() == "REQUEST_DATA_STREAM" for m in link.sent) is falls_back
