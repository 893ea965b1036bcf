"""The ground station's energy estimate, and the battery as its fleet registry reads it."""

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from gcs.energy import (
    ARRIVAL_HOLD_S,
    CLIMB_MPS,
    DEFAULT_CURRENT_A,
    DEFAULT_RESERVE_PCT,
    DESCENT_MPS,
    EnergyError,
    capacity_from_reports,
    check_fleet,
    cruise_current,
    estimate,
    estimate_for,
    fleet_refusal,
    mission_route,
    refusal,
    route_length_m,
)
from gcs.errors import GcsError
from gcs.mavlink.fleet import FleetRegistry, VehicleRecord
from swarm_core.path import PathShaping, PathSpec, Waypoint


def test_a_mission_that_fits_and_one_that_does_not():
    # 3 km at 5 m/s is 10 min; at 4.8 A that is 800 mAh, 24.2 % of 3300 mAh.
    ok = estimate(
        path_length_m=3000, cruise_speed_mps=5, remaining_pct=60, capacity_mah=3300, current_a=4.8
    )
    assert ok.known
    assert ok.enough
    assert ok.flight_time_s == pytest.approx(600.0)
    assert ok.needed_mah == pytest.approx(800.0)
    assert ok.needed_pct == pytest.approx(800 / 33)
    assert ok.margin_pct == pytest.approx(60 - 20 - 800 / 33)
    assert "to spare" in ok.why
    short = estimate(
        path_length_m=3000, cruise_speed_mps=5, remaining_pct=40, capacity_mah=3300, current_a=4.8
    )
    assert not short.enough
    assert short.margin_pct == pytest.approx(40 - 20 - 800 / 33)
    assert short.why.endswith("short by 4%")
    assert "needs 24% (800 mAh) for 3000 m at 5 m/s (10.0 min) at 4.8 A (given)" in short.why


def test_the_reserve_can_be_arducopters_batt_low_mah_and_extra_time_counts():
    base = {"path_length_m": 1800, "cruise_speed_mps": 6, "capacity_mah": 5000, "current_a": 6.0}
    e = estimate(**base, remaining_pct=30, reserve_mah=1000, extra_time_s=60)
    assert e.reserve_pct == pytest.approx(20.0)
    assert e.flight_time_s == pytest.approx(360.0)
    assert e.needed_mah == pytest.approx(600.0)
    assert e.margin_pct == pytest.approx(30 - 20 - 12)
    assert not e.enough
    assert estimate(**base, remaining_pct=30, reserve_pct=10).enough


def test_remaining_from_consumed_and_capacity_and_capacity_from_the_reports():
    e = estimate(path_length_m=0, cruise_speed_mps=1, consumed_mah=2310, capacity_mah=3300)
    assert e.available_pct == pytest.approx(30.0)
    # ArduPilot reports remaining = (capacity - consumed) / capacity: the ratio gives it back.
    assert capacity_from_reports(30, 2310) == pytest.approx(3300)
    assert capacity_from_reports(95, 100) is None  # a whole % near full says too little
    assert capacity_from_reports(50, 0) is None
    assert capacity_from_reports(None, 100) is None
    e = estimate(path_length_m=600, cruise_speed_mps=5, remaining_pct=30, consumed_mah=2310)
    assert e.capacity_mah == pytest.approx(3300)
    assert e.known


def test_without_a_report_it_says_it_cannot_judge():
    e = estimate(path_length_m=1200, cruise_speed_mps=5)
    assert not e.known
    assert e.enough  # nothing to refuse on
    assert e.current_source == "default"
    assert e.current_a == DEFAULT_CURRENT_A
    assert e.margin_pct is None
    assert e.why.startswith("not checked: no remaining charge reported")
    e = estimate(path_length_m=1200, cruise_speed_mps=5, remaining_pct=98)
    assert not e.known
    assert "no pack capacity" in e.why


def test_the_current_is_the_vehicles_own_only_when_it_flies():
    assert cruise_current(4.7, flying=True) == (4.7, "reported")
    assert cruise_current(4.7, flying=False) == (DEFAULT_CURRENT_A, "default")
    assert cruise_current(0.3, flying=True) == (DEFAULT_CURRENT_A, "default")  # avionics only
    assert cruise_current(None, flying=True) == (DEFAULT_CURRENT_A, "default")


def test_bad_inputs_are_refused_with_the_reason():
    good = {"path_length_m": 100, "cruise_speed_mps": 5, "remaining_pct": 50, "capacity_mah": 1}
    for change, match in (
        ({"path_length_m": -1}, "path_length_m"),
        ({"cruise_speed_mps": 0}, "cruise_speed_mps"),
        ({"capacity_mah": 0}, "capacity_mah"),
        ({"remaining_pct": math.nan}, "finite"),
        ({"reserve_pct": 100}, "reserve_pct"),
        ({"current_a": -1}, "current_a"),
    ):
        with pytest.raises(EnergyError, match=match):
            estimate(**{**good, **change})
    assert issubclass(EnergyError, GcsError)


@settings(max_examples=40)
@given(
    length=st.floats(0, 20_000),
    speed=st.floats(0.5, 15),
    pct=st.floats(0, 100),
    current=st.floats(0, 40),
)
def test_more_path_never_makes_a_mission_fit(length, speed, pct, current):
    kw = {"cruise_speed_mps": speed, "remaining_pct": pct, "capacity_mah": 3300}
    a = estimate(path_length_m=length, current_a=current, **kw)
    b = estimate(path_length_m=length * 1.5 + 10, current_a=current, **kw)
    assert b.needed_mah >= a.needed_mah
    assert b.margin_pct <= a.margin_pct
    assert not (b.enough and not a.enough)
    assert a.enough == (pct - DEFAULT_RESERVE_PCT - a.needed_pct >= 0)


def _parsed(msg):
    packer = M.MAVLink(None, srcSystem=3, srcComponent=1)
    return M.MAVLink(None).parse_buffer(msg.pack(packer))[0]


def _registry_with_vehicle():
    reg = FleetRegistry()
    hb = M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, M.MAV_STATE_ACTIVE, 3
    )
    reg.on_message("udpout:127.0.0.1:14560", _parsed(hb), 0.0)
    return reg


def _sys_status(volts_mv, current_ca, remaining):
    return M.MAVLink_sys_status_message(
        0, 0, 0, 0, volts_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
    )


def test_the_registry_keeps_the_battery_as_reported():
    reg = _registry_with_vehicle()
    rec = reg.on_message("udpout:127.0.0.1:14560", _parsed(_sys_status(11620, 482, 56)), 1.0)
    assert (rec.battery_voltage_v, rec.battery_current_a, rec.battery_pct) == (11.62, 4.82, 56)
    assert rec.battery_s == 1.0
    assert rec.battery_consumed_mah is None  # SYS_STATUS does not say
    assert rec.battery_charge_state is None
    unknown = _parsed(_sys_status(0xFFFF, -1, -1))
    rec = reg.on_message("udpout:127.0.0.1:14560", unknown, 2.0)
    assert (rec.battery_voltage_v, rec.battery_current_a, rec.battery_pct) == (None, None, None)
    # BATTERY_STATUS with cell voltages: the pack is their sum; with the pack in the first
    # field (ArduPilot without cell monitoring) it is that field.
    cells = M.MAVLink_battery_status_message(
        0, 0, 0, 0x7FFF, [3900, 3910, 3905, 3895] + [0xFFFF] * 6, 1210, 1450, 600, 55, 0,
        M.MAV_BATTERY_CHARGE_STATE_LOW, [0, 0, 0, 0],
    )  # fmt: skip
    rec = reg.on_message("udpout:127.0.0.1:14560", _parsed(cells), 3.0)
    assert rec.battery_voltage_v == pytest.approx(15.61)
    assert (rec.battery_current_a, rec.battery_consumed_mah, rec.battery_pct) == (12.1, 1450, 55)
    assert rec.battery_charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW
    assert rec.battery_s == 3.0
    other = M.MAVLink_battery_status_message(1, 0, 0, 0x7FFF, [5000] + [0xFFFF] * 9, 100, 10, 1, 99)
    rec = reg.on_message("udpout:127.0.0.1:14560", _parsed(other), 4.0)
    assert rec.battery_voltage_v == pytest.approx(15.61)  # battery 2 is not the primary


def test_an_estimate_from_a_record():
    rec = VehicleRecord(link="x", sysid=1)
    assert not estimate_for(rec, path_length_m=500, cruise_speed_mps=5, flying=False).known
    rec.battery_pct, rec.battery_consumed_mah, rec.battery_current_a = 30, 2310.0, 4.9
    e = estimate_for(rec, path_length_m=1000, cruise_speed_mps=5, flying=True)
    assert e.current_source == "reported"
    assert e.capacity_mah == pytest.approx(3300)
    assert e.needed_mah == pytest.approx(4.9 * 200 / 3.6)
    assert e.enough  # 30 - 20 - 8.2
    e = estimate_for(rec, path_length_m=3000, cruise_speed_mps=5, flying=True)
    assert not e.enough


# ------------------------------------------------------------------ the fleet before a mission


def _row(vid, pct=None, used=None, amps=None, *, armed=True, z=10.0):
    """A service snapshot row with only what the fleet check reads (gcs.snapshot.vehicle_row)."""
    return {
        "id": vid,
        "armed": armed,
        "position_enu_m": [0.0, 0.0, z],
        "battery_pct": pct,
        "battery_consumed_mah": used,
        "battery_current_a": amps,
    }


# An L: 300 m east then 400 m north, 700 m along (500 m as the crow flies).
ROUTE = [[0.0, 0.0, 10.0], [300.0, 0.0, 10.0], [300.0, 400.0, 10.0]]
LONG = [[0.0, 0.0, 10.0], [20_000.0, 0.0, 10.0]]
"""20 km: more than any of these packs flies."""


def test_the_route_is_the_polylines_length():
    assert route_length_m(ROUTE) == pytest.approx(700.0)
    assert route_length_m([[1.0, 2.0, 3.0]]) == 0.0
    for bad in ([1.0, 2.0, 3.0], [[0.0, 0.0]], [[0.0, 0.0, math.nan]]):
        with pytest.raises(EnergyError, match="route_enu_m"):
            route_length_m(bad)
    e = check_fleet([_row(1, 50, 1650.0, 6.0)], ROUTE, 5.0, hold_s=0.0)[1]
    assert e.flight_time_s == pytest.approx(140.0)  # 700 m, not 500, at 5 m/s
    assert e.needed_mah == pytest.approx(6.0 * 140.0 / 3.6)


def test_a_fleet_with_one_low_vehicle_is_refused_naming_it_with_its_estimate():
    # Vehicles 1 and 2 full-ish (60 %, capacity 3300 from 1320 mAh used), vehicle 3 at 30 %:
    # 700 m at 2 m/s + 15 s settling = 365 s at 12 A is 1217 mAh, 36.9 % of 3300.
    rows = [_row(1, 60, 1320.0, 12.0), _row(2, 80, 660.0, 12.0), _row(3, 30, 2310.0, 12.0)]
    estimates = check_fleet(rows, ROUTE, 2.0)
    assert sorted(estimates) == [1, 2, 3]
    assert estimates[1].enough
    assert estimates[2].enough
    e3 = estimates[3]
    assert not e3.enough
    assert e3.known
    assert e3.flight_time_s == pytest.approx(350.0 + ARRIVAL_HOLD_S)
    assert e3.needed_pct == pytest.approx(100 * 12.0 * 365.0 / 3.6 / 3300)
    why = refusal(estimates)
    assert why == (
        "not enough battery to finish the mission: vehicle 3: needs ~37% (6.1 min at 12.0 A)"
        " + 20% reserve, has 30%"
    )
    # Two short: both named, in id order; a larger reserve refuses vehicle 1 too.
    why = refusal(check_fleet(rows, ROUTE, 2.0, reserve_pct=30.0))
    assert why is not None
    assert "vehicle 1: needs ~37%" in why
    assert "+ 30% reserve, has 60%" in why
    assert why.index("vehicle 1") < why.index("vehicle 3")
    assert "vehicle 2" not in why


def test_a_fleet_that_reports_nothing_is_not_judged_and_passes():
    rows = [_row(k) for k in (1, 2, 3)]
    estimates = check_fleet(rows, ROUTE, 1.0)
    assert all(not e.known and e.enough for e in estimates.values())
    assert "not checked" in estimates[1].why
    assert refusal(estimates) is None
    # A full pack that has used nothing: its capacity is unknown, so it is not judged
    # either, unless the operator gives the capacity.
    full = [_row(1, 100, 0.0, 5.0)]
    assert not check_fleet(full, ROUTE, 1.0)[1].known
    given = check_fleet(full, LONG, 1.0, capacity_mah=3300.0)[1]
    assert given.known
    assert not given.enough
    assert refusal({}) is None


def test_climb_descent_and_the_current_on_the_ground_count():
    # On the ground, disarmed: the default current, the climb to 10 m and, landing, the descent.
    ground = _row(1, 50, 1650.0, 0.4, armed=False, z=0.0)
    e = check_fleet([ground], ROUTE, 5.0, altitude_m=10.0, hold_s=0.0, land=True)[1]
    assert e.current_source == "default"
    assert e.current_a == DEFAULT_CURRENT_A
    assert e.flight_time_s == pytest.approx(140.0 + 10.0 / CLIMB_MPS + 10.0 / DESCENT_MPS)
    why = refusal(check_fleet([ground], LONG, 5.0))
    assert why is not None
    assert "at 5.0 A default) + 20% reserve, has 50%" in why
    # Flying at the mission altitude already: no climb, its own current.
    e = check_fleet([_row(1, 50, 1650.0, 7.5)], ROUTE, 5.0, altitude_m=10.0, hold_s=0.0)[1]
    assert e.current_source == "reported"
    assert e.current_a == 7.5
    assert e.flight_time_s == pytest.approx(140.0)
    with pytest.raises(EnergyError, match="hold_s"):
        check_fleet([ground], ROUTE, 5.0, hold_s=-1.0)
    with pytest.raises(EnergyError, match="cruise_speed_mps"):
        check_fleet([ground], ROUTE, 0.0)


def test_the_route_of_an_a_to_b_mission_and_of_a_path():
    ab = mission_route([10.0, 0.0, 0.2], [160.0, 0.0, 10.0], outer_max_mps=6.0, altitude_m=10.0)
    assert ab.route_enu_m.tolist() == [[10.0, 0.0, 10.0], [160.0, 0.0, 10.0]]  # from altitude
    assert (ab.cruise_speed_mps, ab.loiter_s) == (6.0, 0.0)
    spec = PathSpec(
        (
            Waypoint(np.array([100.0, 0.0, 10.0])),
            Waypoint(np.array([100.0, 50.0, 12.0]), speed_mps=1.5, loiter_s=8.0),
            Waypoint(np.array([0.0, 50.0, 10.0]), loiter_s=4.0),
        ),
        shaping=PathShaping(cruise_mps=2.5),
    )
    r = mission_route([0.0, 0.0, 0.0], [0.0, 50.0, 10.0], outer_max_mps=6.0, altitude_m=10.0,
                      path=spec, rtl=True)  # fmt: skip
    assert len(r.route_enu_m) == 5  # start, three waypoints, back to the start
    along = 100 + math.hypot(50, 2) + math.hypot(100, 2) + 50
    assert route_length_m(r.route_enu_m) == pytest.approx(along)
    assert (r.cruise_speed_mps, r.loiter_s) == (1.5, 12.0)  # the slowest leg; loiters summed


def test_the_whole_check_as_the_service_makes_it():
    # Two vehicles on the ground at the origin; B 600 m east. Vehicle 3 at 30 % of 3300.
    ground = {"armed": False, "z": 0.0}
    rows = [_row(1, 90, 330.0, 0.3, **ground), _row(3, 30, 2310.0, 0.3, **ground)]
    goal = [600.0, 0.0, 10.0]
    kw = {"outer_max_mps": 6.0, "altitude_m": 10.0}
    # 100 s + 10 s climb + 15 s settling at 5 A: 174 mAh, 5.3 %: both fit.
    assert fleet_refusal(rows, goal, **kw) is None
    # 20 km: vehicle 3 (and 1) short, named with their figures.
    why = fleet_refusal(rows, [20_000.0, 0.0, 10.0], **kw, on_arrival="land")
    assert why is not None
    assert "vehicle 1: needs ~" in why
    assert "vehicle 3: needs ~" in why
    assert "min at 5.0 A default) + 20% reserve, has 30%" in why
    unplaced = _row(1, 30, 2310.0) | {"position_enu_m": None}
    assert fleet_refusal([unplaced], [20_000.0, 0.0, 10.0], **kw) is None  # nothing to judge
