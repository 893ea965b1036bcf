"""The simulated batteries: the pack model, the vehicle's reports, ArduCopter's battery failsafe.

The model and the vehicle's logic are pure and tested in process; the last
test flies one vehicle of a ``swarm sitl`` child over loopback MAVLink until
its battery failsafe sends it home (marked e2e).
"""

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812
from sitl_client import command_long, connect, free_ports, hello, log_of, start_host, stop, wait

from gcs.energy import estimate_for
from gcs.mavlink.fleet import FleetRegistry
from sitl_quad.battery import (
    OCV_CELL_V,
    Batteries,
    BatteryPack,
    BatteryReading,
    ocv_cell_v,
    packs_for,
    rotor_power_w,
)
from sitl_quad.errors import AirframeError
from sitl_quad.mavlink.vehicle import SimVehicle, VehicleView
from sitl_quad.params import Airframe, StabilizerGains
from swarm_mavlink import ardupilot as ap
from swarm_mavlink.geo import Home

HOVER_N = Airframe().hover_thrust_n / 4.0
"""Each rotor's thrust in hover, N."""


def _hover(n=1, factor=1.0):
    return np.full((n, 4), HOVER_N * factor)


# ------------------------------------------------------------------ the pack model


def test_ocv_rises_with_charge_from_empty_to_full():
    assert np.all(np.diff(OCV_CELL_V) > 0)
    soc = np.linspace(-0.1, 1.1, 241)
    v = ocv_cell_v(soc)
    assert np.all(np.diff(v) >= 0)
    assert v[0] == pytest.approx(3.27)
    assert v[-1] == pytest.approx(4.20)
    assert ocv_cell_v(0.5) == pytest.approx(3.84)
    assert Batteries([BatteryPack(cells=4)]).ocv_v[0] == pytest.approx(4 * 4.20)


def test_hover_power_is_momentum_theory_over_figure_of_merit_and_drive_efficiency():
    pack = BatteryPack()
    area = math.pi * pack.rotor_radius_m**2
    ideal_w = 4 * HOVER_N**1.5 / math.sqrt(2 * pack.air_density_kgpm3 * area)
    expected = ideal_w / (pack.figure_of_merit * pack.drive_efficiency)
    assert rotor_power_w(_hover(), pack)[0] == pytest.approx(expected)
    assert 45.0 < expected < 56.0  # about 51 W for the 0.65 kg OS4 on 10-inch rotors
    assert rotor_power_w(np.zeros((1, 4)), pack)[0] == 0.0


def test_discharge_integrates_the_current_and_the_charge_falls_with_it():
    b = Batteries([BatteryPack()])
    drawn_mah, dt = 0.0, 0.05
    for k in range(1200):  # 60 s, the thrust stepping between hover and a climb
        b.step(dt, _hover(factor=1.4 if (k // 200) % 2 else 1.0), [True])
        drawn_mah += b.current_a[0] * dt / 3.6
    assert b.used_mah[0] == pytest.approx(drawn_mah, rel=1e-12)
    assert 70.0 < drawn_mah < 130.0  # 4.3-7 A for a minute
    assert b.soc[0] == pytest.approx(1.0 - drawn_mah / 3300.0)
    # Power balance: what the rotors and avionics took is V x I, integrated.
    assert b.used_wh[0] == pytest.approx(drawn_mah / 1000.0 * 12.4, rel=0.03)


def test_voltage_sags_under_a_thrust_step_and_recovers_when_it_ends():
    pack = BatteryPack()
    b = Batteries([pack])
    for _ in range(600):  # 30 s of hover: the polarisation settles
        b.step(0.05, _hover(), [True])
    hover_v, hover_a = b.voltage_v[0], b.current_a[0]
    b.step(0.05, _hover(factor=1.6), [True])
    climb_a = b.current_a[0]
    step_drop = hover_v - b.voltage_v[0]
    assert step_drop == pytest.approx((climb_a - hover_a) * pack.r0_ohm, rel=0.1)  # at once
    sag = [b.voltage_v[0]]
    for _ in range(300):  # 15 s more of the climb: the polarisation builds up (tau 15 s)
        b.step(0.05, _hover(factor=1.6), [True])
        sag.append(b.voltage_v[0])
    assert np.all(np.diff(sag) < 0)
    assert sag[0] - sag[-1] > 0.5 * (climb_a - hover_a) * pack.r1_ohm  # 1 - 1/e of it, nearly
    b.step(0.05, _hover(), [True])
    assert b.voltage_v[0] - sag[-1] == pytest.approx(step_drop, rel=0.15)  # the ohmic part back
    rec = [b.voltage_v[0]]
    for _ in range(600):
        b.step(0.05, _hover(), [True])
        rec.append(b.voltage_v[0])
    # Recovering (the slow discharge pulls the other way, far less): up, then level.
    assert rec[200] > rec[0] + 0.01
    assert abs(rec[-1] - rec[-100]) < 0.01


def test_a_disarmed_vehicle_holds_its_charge_and_shows_its_resting_voltage():
    b = Batteries([BatteryPack(start_pct=50.0)])
    for _ in range(100):
        b.step(0.05, _hover(), [False])
    assert b.used_mah[0] == 0.0
    assert b.current_a[0] == 0.0
    assert b.voltage_v[0] == pytest.approx(3 * 3.84)
    b.step(0.05, np.zeros((1, 4)), [True])  # armed on the ground: avionics only
    assert b.current_a[0] == pytest.approx(BatteryPack().avionics_a)


def test_packs_are_stepped_together_and_each_is_its_own():
    packs = packs_for(3, BatteryPack(), [3300, 2200, 5000], [100, 40, 80])
    many = Batteries(packs)
    thrust = _hover(3) * np.array([[1.0], [1.2], [0.8]])
    for _ in range(200):
        many.step(0.05, thrust, [True, True, False])
    for i, pack in enumerate(packs):
        one = Batteries([pack])
        for _ in range(200):
            one.step(0.05, thrust[i : i + 1], [i != 2])
        assert many.voltage_v[i] == one.voltage_v[0]  # bit for bit: deterministic
        assert many.used_mah[i] == one.used_mah[0]
    assert many.used_mah[2] == 0.0
    assert many.voltage_v[1] < many.voltage_v[0]  # 40 % left, and a smaller pack sags more


def test_more_power_than_the_pack_can_give_stops_at_its_maximum():
    b = Batteries([BatteryPack(capacity_mah=100.0)])  # 33 x the resistance of the default
    e = b.ocv_v[0]
    b.step(0.05, _hover(factor=3.0), [True])
    assert b.current_a[0] == pytest.approx(e / (2 * b.r0_ohm[0]) + BatteryPack().avionics_a)
    assert 0.0 <= b.voltage_v[0] < e / 2 + 1e-9


def test_pack_settings_are_checked():
    assert len(packs_for(4, BatteryPack(), 2200, None)) == 4
    assert [p.start_pct for p in packs_for(2, BatteryPack(), None, [10, 20])] == [10, 20]
    with pytest.raises(AirframeError, match="one per vehicle"):
        packs_for(3, BatteryPack(), [1, 2], None)
    for bad in ({"capacity_mah": 0}, {"cells": 0}, {"start_pct": 101}, {"figure_of_merit": 1.5}):
        with pytest.raises(AirframeError):
            BatteryPack(**bad)


# ------------------------------------------------------------------ the vehicle's side


def _reading(volts=11.5, amps=4.8, used_mah=0.0, used_wh=0.0, r=0.03):
    return BatteryReading(volts, amps, used_mah, used_wh, r)


def _view(reading, alt_m=10.0):
    return VehicleView(
        pos_enu_m=np.array([0.0, 0.0, alt_m]),
        vel_enu_mps=np.zeros(3),
        euler_rad=np.zeros(3),
        rates_flu_rps=np.zeros(3),
        thrust_n=4 * HOVER_N,
        battery=reading,
    )


def _vehicle(start_pct=100.0, **params):
    v = SimVehicle(1, [0.0, 0.0, 0.0], Home(), gains=StabilizerGains(), settle_s=0.0)
    for name, value in params.items():
        v.params.set(name, value)
    v.reset_battery_monitor(start_pct)
    return v


def _flying(v, reading, now_s=0.0):
    view = _view(reading, alt_m=0.0)
    for cmd in (
        command_long(176, 1, ap.GUIDED),
        command_long(400, 1),
        command_long(22, *[0] * 6, 10),
    ):
        assert v.handle(cmd, now_s, view)[0].result == M.MAV_RESULT_ACCEPTED
    assert v.in_air


def _texts(msgs):
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def _run(v, reading, t0, t1, dt=0.05):
    texts, t = [], t0
    while t < t1 - 1e-9:
        t += dt
        texts += _texts(v.update(t, dt, _view(reading), 0.0))
    return texts


def test_low_voltage_must_last_batt_low_timer_then_rtl_with_arducopters_texts():
    v = _vehicle(start_pct=30.0, BATT_LOW_VOLT=11.2, BATT_FS_LOW_ACT=2)
    assert v.params["BATT_LOW_TIMER"] == 10
    assert v.params["BATT_FS_VOLTSRC"] == 0
    _flying(v, _reading())
    low = _reading(volts=11.1, used_mah=12.0)
    assert _run(v, low, 0.0, 9.0) == []  # below for 9 s: not yet
    assert _run(v, _reading(volts=11.3), 9.0, 9.5) == []  # back above: the timer restarts
    assert _run(v, low, 9.5, 19.5) == []
    texts = _run(v, low, 19.5, 21.0)
    # 30 % of 3300 mAh left at start: 2310 used before, 12 since.
    assert texts == ["Battery 1 is low 11.10V used 2322 mAh", "Battery Failsafe"]
    assert v.mode == ap.RTL
    assert v.batt_failsafe == 1
    assert _run(v, low, 21.0, 40.0) == []  # once per level


def test_critical_capacity_trips_at_once_and_escalates_to_land_but_never_back():
    v = _vehicle(BATT_LOW_MAH=1000, BATT_CRT_MAH=500, BATT_FS_LOW_ACT=2, BATT_FS_CRT_ACT=1)
    _flying(v, _reading())
    assert _run(v, _reading(used_mah=2299.0), 0.0, 1.0) == []  # 1001 mAh left
    assert _run(v, _reading(used_mah=2301.0), 1.0, 1.1) == [
        "Battery 1 is low 11.50V used 2301 mAh",
        "Battery Failsafe",
    ]
    assert v.mode == ap.RTL
    assert _run(v, _reading(used_mah=2801.0), 1.1, 1.2)[1:] == ["Battery Failsafe"]
    assert v.mode == ap.LAND
    assert v.batt_failsafe == 2
    assert _run(v, _reading(used_mah=0.0, volts=12.6), 1.2, 5.0) == []  # no way back
    assert v.batt_failsafe == 2


def test_a_weaker_action_after_a_stronger_one_is_not_taken():
    v = _vehicle(BATT_LOW_MAH=1000, BATT_CRT_MAH=500, BATT_FS_LOW_ACT=1, BATT_FS_CRT_ACT=2)
    _flying(v, _reading())
    _run(v, _reading(used_mah=2400.0), 0.0, 0.1)
    assert v.mode == ap.LAND
    texts = _run(v, _reading(used_mah=2900.0), 0.1, 0.2)
    assert texts == ["Battery 1 is critical 11.50V used 2900 mAh"]  # announced, RTL not taken
    assert v.mode == ap.LAND


def test_smartrtl_falls_back_to_rtl_and_sag_compensation_ignores_a_sag():
    v = _vehicle(BATT_LOW_VOLT=11.2, BATT_LOW_TIMER=1, BATT_FS_LOW_ACT=3, BATT_FS_VOLTSRC=1)
    _flying(v, _reading())
    sagging = _reading(volts=11.1, amps=8.0, r=0.03)  # resting 11.34 V: above the threshold
    assert _run(v, sagging, 0.0, 5.0) == []
    texts = _run(v, _reading(volts=11.1, amps=1.0), 5.0, 7.0)  # resting 11.13 V
    assert texts[1:] == ["Battery Failsafe", "SmartRTL Unavailable, Trying RTL Mode"]
    assert v.mode == ap.RTL


def test_no_checks_while_disarmed_and_a_landed_vehicle_is_disarmed():
    v = _vehicle(BATT_LOW_MAH=1000, BATT_FS_LOW_ACT=2)
    assert _run(v, _reading(used_mah=3000.0), 0.0, 2.0) == []  # disarmed: nothing
    view = _view(_reading(), alt_m=0.0)
    for cmd in (command_long(176, 1, ap.GUIDED), command_long(400, 1)):
        v.handle(cmd, 2.0, view)
    assert v.armed
    assert not v.in_air
    texts = _texts(v.update(2.05, 0.05, _view(_reading(used_mah=3000.0), alt_m=0.0), 0.0))
    assert texts[1:] == ["Battery Failsafe - Disarming"]
    assert not v.armed


def test_the_reports_are_the_packs_and_the_ground_station_reads_them():
    v = _vehicle(start_pct=60.0, BATT_LOW_MAH=1000, BATT_FS_LOW_ACT=2)
    _flying(v, _reading())
    reading = _reading(volts=11.634, amps=4.87, used_mah=100.4, used_wh=1.2)
    view = _view(reading)
    ss = v._msg_sys_status(1.0, view)
    bs = v._msg_battery_status(1.0, view)
    assert (ss.voltage_battery, ss.current_battery, ss.battery_remaining) == (11634, 487, 56)
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
    assert list(bs.voltages) == [11634] + [65535] * 9  # the pack in the first cell
    assert (bs.current_consumed, bs.energy_consumed) == (1420, 43)  # 1320 + 100 mAh; 36 hJ/Wh
    assert (bs.battery_remaining, bs.charge_state) == (56, M.MAV_BATTERY_CHARGE_STATE_OK)
    registry, vehicle = FleetRegistry(), M.MAVLink(None, srcSystem=1, srcComponent=1)

    def fold(msg, now_s):
        parsed = M.MAVLink(None).parse_buffer(msg.pack(vehicle))[0]
        return registry.on_message("udpout:127.0.0.1:14560", parsed, now_s)

    fold(v.heartbeat(1.0), 1.0)
    fold(ss, 1.0)
    rec = fold(bs, 1.5)
    assert (rec.battery_voltage_v, rec.battery_current_a) == (11.634, 4.87)
    assert (rec.battery_pct, rec.battery_consumed_mah, rec.battery_s) == (56, 1420.0, 1.5)
    assert rec.battery_charge_state == M.MAV_BATTERY_CHARGE_STATE_OK
    e = estimate_for(rec, path_length_m=3000, cruise_speed_mps=5, flying=True)
    assert e.capacity_mah == pytest.approx(1420 / 0.44)  # recovered from % and mAh
    assert e.current_source == "reported"
    assert e.enough
    # The failsafe: health bit off, charge state LOW, HEARTBEAT critical.
    low = _view(_reading(used_mah=1000.0))  # 980 mAh left, under BATT_LOW_MAH
    assert _texts(v.update(2.0, 0.05, low, 0.0))[1:] == ["Battery Failsafe"]
    assert not v._msg_sys_status(2.0, low).onboard_control_sensors_health & (
        M.MAV_SYS_STATUS_SENSOR_BATTERY
    )
    assert v._msg_battery_status(2.0, low).charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW
    assert v.heartbeat(2.0).system_status == M.MAV_STATE_CRITICAL
    rec = fold(v._msg_battery_status(2.0, low), 2.0)
    assert rec.battery_charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW


def test_battery_parameters_are_arducopters_and_settable():
    v = _vehicle()
    names = v.params.names()
    for name in ("BATT_CAPACITY", "BATT_LOW_VOLT", "BATT_CRT_VOLT", "BATT_LOW_MAH",
                 "BATT_CRT_MAH", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "BATT_LOW_TIMER",
                 "BATT_FS_VOLTSRC"):  # fmt: skip
        assert name in names
    assert (v.params["BATT_CAPACITY"], v.params["BATT_LOW_VOLT"]) == (3300, 10.5)
    assert v.params.type_of("BATT_CAPACITY") == M.MAV_PARAM_TYPE_INT32
    reply = v.handle(M.MAVLink_param_set_message(1, 1, b"BATT_FS_LOW_ACT", 2, 2), 0.0, None)
    assert reply[0].param_value == 2
    assert v.params["BATT_FS_LOW_ACT"] == 2
    bad = v.handle(M.MAVLink_param_set_message(1, 1, b"BATT_FS_LOW_ACT", 9, 2), 0.0, None)
    assert "BATT_FS_LOW_ACT must be in [0, 7]" in _texts(bad)[0]
    four = SimVehicle(1, [0, 0, 0], Home(), gains=StabilizerGains(), batt_cells=4)
    assert four.params["BATT_LOW_VOLT"] == 14.0  # 3.5 V per cell


# ------------------------------------------------------------------ over MAVLink


@pytest.mark.e2e
def test_a_low_battery_sends_a_flying_vehicle_home_over_mavlink():
    base = free_ports(1)
    proc = start_host(
        *("--count", "1", "--base-port", str(base), "--settle-s", "1", "--speedup", "4"),
        *("--battery-start-pct", "30", "--duration", "60"),
        *("--param", "BATT_LOW_VOLT=11.2", "--param", "BATT_LOW_TIMER=2"),
        *("--param", "BATT_FS_LOW_ACT=2"),
    )
    try:
        c = connect(base)
        hello(c)
        wait(c, "HEARTBEAT", poke=lambda: hello(c))
        c.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1)
        ground = wait(c, "BATTERY_STATUS", timeout_s=10)
        assert ground.battery_remaining == 30
        assert ground.current_consumed == 2310
        assert ground.current_battery == 0  # disarmed: the pack holds
        rest_mv = ground.voltages[0]
        assert rest_mv == pytest.approx(3 * 3.77 * 1000, abs=20)  # OCV at 30 %
        wait(
            c,
            "SYS_STATUS",
            lambda s: s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK,
        )
        for cmd in (command_long(176, 1, ap.GUIDED), command_long(400, 1)):
            c.mav.send(cmd)
            assert wait(c, "COMMAND_ACK", lambda a, k=cmd.command: a.command == k).result == 0
        c.mav.send(command_long(22, *[0] * 6, 10))
        assert wait(c, "COMMAND_ACK", lambda a: a.command == 22).result == 0
        climbing = wait(c, "SYS_STATUS", lambda s: s.current_battery > 400)  # > 4 A
        assert climbing.voltage_battery < rest_mv - 100  # sagging under load
        text = wait(c, "STATUSTEXT", lambda t: t.text.startswith("Battery 1 is low"), 15)
        volts, used = text.text.split()[4:7:2]
        assert 11.0 < float(volts.rstrip("V")) < 11.2
        assert int(used) > 2310
        wait(c, "HEARTBEAT", lambda h: h.custom_mode == ap.RTL, timeout_s=5)
        after = wait(
            c, "BATTERY_STATUS", lambda b: b.charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW, 5
        )
        assert after.current_consumed > ground.current_consumed  # charge drawn, counted
    finally:
        log = log_of(proc)
        stop(proc)
    assert "Battery Failsafe" in log
