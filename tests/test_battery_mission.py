"""A vehicle whose battery runs low leaves the swarm, the rest arrive (issue 17, part 5).

The unit tests read the divergence check's wording from a vehicle record; the
end-to-end test (marked e2e) flies case II's three SITL vehicles through
SwarmMission with vehicle 3's pack at 30 % and ArduCopter's low-battery
failsafe set to RTL: it trips mid-flight, flies home on its own, and the other
two re-form and arrive without it, as the paper's case V has a vehicle leave.
"""

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from gcs.mavlink import packets
from gcs.mavlink.fleet import VehicleRecord
from gcs.mission.divergence import battery_failsafe, departure_event, left_guided

LOW_TEXT = "Battery 1 is low 10.40V used 2312 mAh"


def _record(mode=packets.GUIDED, texts=(), charge_state=None, pct=None):
    v = VehicleRecord(link="l", sysid=3, mode=mode)
    v.statustexts = list(texts)
    v.battery_charge_state, v.battery_pct = charge_state, pct
    return v


def test_a_battery_failsafe_rtl_is_named_for_the_battery():
    v = _record(packets.RTL, ["Arming motors", LOW_TEXT, "Battery Failsafe"])
    assert battery_failsafe(v) == LOW_TEXT
    assert left_guided(v) == f"battery failsafe ({LOW_TEXT}): RTL"
    # The latest level's text: critical after low.
    crit = "Battery 1 is critical 10.10V used 2900 mAh"
    v = _record(M.COPTER_MODE_LAND, [LOW_TEXT, "Battery Failsafe", crit, "Battery Failsafe"])
    assert left_guided(v) == f"battery failsafe ({crit}): LAND"


def test_the_charge_state_or_a_bare_failsafe_text_says_so_when_the_level_text_is_missing():
    v = _record(packets.RTL, charge_state=M.MAV_BATTERY_CHARGE_STATE_CRITICAL, pct=8)
    assert left_guided(v) == "battery failsafe (charge state CRITICAL, 8% left): RTL"
    v = _record(M.COPTER_MODE_LAND, ["Battery Failsafe"], charge_state=1)
    assert left_guided(v) == "battery failsafe (Battery Failsafe): LAND"


def test_other_mode_changes_are_not_blamed_on_the_battery():
    assert left_guided(_record(packets.GUIDED, [LOW_TEXT])) is None  # warned only: still ours
    assert left_guided(_record(None, [LOW_TEXT])) is None  # no HEARTBEAT yet
    ok = _record(packets.RTL, ["Arming motors"], charge_state=M.MAV_BATTERY_CHARGE_STATE_OK)
    assert battery_failsafe(ok) is None
    assert left_guided(ok) == "left GUIDED (mode RTL)"
    # BATT_FS_LOW_ACT 0 only warns; a pilot who takes over in LOITER is a pilot.
    pilot = _record(M.COPTER_MODE_LOITER, [LOW_TEXT])
    assert left_guided(pilot) == f"left GUIDED (mode LOITER); battery low ({LOW_TEXT})"


def test_the_event_says_a_battery_departure_is_not_held():
    v = _record(packets.RTL, [LOW_TEXT])
    why = left_guided(v)
    assert why is not None
    assert departure_event(v, why) == (
        f"vehicle 3 left the swarm (battery failsafe ({LOW_TEXT}): RTL): not held, it flies RTL"
        " on its own"
    )
    brake = _record(M.COPTER_MODE_BRAKE)
    assert departure_event(brake, "left GUIDED (mode BRAKE)") == (
        "vehicle 3 diverged (left GUIDED (mode BRAKE)): held"
    )
    off = "moved 1.0 m of the 25.0 m commanded horizontally in 5 s"
    assert departure_event(_record(), off) == f"vehicle 3 diverged ({off}): held"


@pytest.mark.e2e
def test_a_vehicle_whose_battery_runs_low_leaves_and_the_rest_arrive():
    from flights import scenario_mission, start_fleet, wait_vehicles
    from helpers import tcp_endpoint
    from sitl_client import free_ports, stop

    from gcs.mavlink.station import GroundStation
    from gcs.mesh import Mesh
    from scenarios import load_scenario

    s = load_scenario("case2")
    base = free_ports(3)
    # 30 % of 3300 mAh is 990 mAh left; BATT_LOW_MAH 960 trips once 30 mAh more are used:
    # some 22 s armed at 4-5 A (the SITL's clock), i.e. mid-flight, after the 12 s take-off
    # and well before case II's 150 m are flown (about 25 s).
    extra = ("--battery-start-pct", "100,100,30", "--param", "BATT_LOW_MAH=960")
    proc = start_fleet(base, 3, "--scenario", "case2", *extra, "--param", "BATT_FS_LOW_ACT=2")
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{base}-{base + 2}"]) as gs,
            Mesh("test", listen=[tcp_endpoint()]) as mesh,
        ):
            vehicles = wait_vehicles(gs, 3, what="three vehicles with homes")
            mission = scenario_mission(gs, mesh, vehicles, s)
            result = mission.run(timeout_s=120)
            v3 = vehicles[2]
            end3 = mission.frame.position_enu_m(v3)
            launch3 = mission.frame.origin_enu_m(v3)  # its home, where RTL takes it
            mode3, texts3 = v3.mode, list(v3.statustexts)
    finally:
        stop(proc)
    assert end3 is not None
    assert launch3 is not None
    assert result.state == "done", result.reason
    assert result.arrived
    # Vehicle 3 left the swarm for its battery, in RTL by its own failsafe.
    assert [k for k, _ in mission.diverged] == [3]
    why = mission.diverged[0][1]
    assert why.startswith("battery failsafe (Battery 1 is low "), why
    assert why.endswith("): RTL"), why
    assert mode3 == packets.RTL
    assert any(t.startswith("Battery 1 is low") for t in texts3)
    # It left mid-flight (it flew with the swarm first) and was not held: it went home.
    with_3 = [p for p in result.positions if 3 in p]
    assert len(with_3) > 10
    left_at = with_3[-1][3]
    # Some 67 m from home when it left, 13 m by the time the others arrived (RTL at 5 m/s).
    homeward_m = np.linalg.norm(left_at[:2] - launch3[:2]) - np.linalg.norm(end3[:2] - launch3[:2])
    assert homeward_m > 20.0
    # The other two flew on and arrived at B together.
    last = result.positions[-1]
    assert sorted(last) == [1, 2]
    centre = np.mean([last[1], last[2]], axis=0)
    assert np.linalg.norm(centre[:2] - s.goal.position_enu_m[:2]) < 1.0


@pytest.mark.e2e
def test_the_service_refuses_a_mission_the_batteries_cannot_finish(tmp_path):
    from flights import api_stack
    from helpers import wait_until

    from api.client import mission_body

    token = "t0ken-for-the-tests-0123456789"
    auth = {"Authorization": f"Bearer {token}"}
    # Vehicle 3 at 21 % (2607 of 3300 mAh used): 1 % above the 20 % reserve, and case II
    # takes ~2 % (150 m at 6 m/s, the climb and the settling at 5 A, on the ground).
    battery = ("--battery-start-pct", "100,100,21")
    with api_stack(tmp_path, token, sitl_args=battery) as (client, s):

        def reporting():
            rows = client.get("/vehicles", headers=auth).json()
            return len(rows) == 3 and all(v["ready"] and v["battery_pct"] for v in rows)

        wait_until(reporting, 30.0, "three ready vehicles reporting their batteries")
        rows = {v["id"]: v for v in client.get("/vehicles", headers=auth).json()}
        assert rows[3]["battery_pct"] == 21
        assert rows[3]["battery_consumed_mah"] == 2607.0
        assert rows[3]["battery_charge_state"] == "OK"
        refused = client.post("/missions", headers=auth, json=mission_body(s))
        assert refused.status_code == 422, refused.text
        why = refused.json()["detail"][0]["msg"]
        assert why.startswith("not enough battery to finish the mission: vehicle 3: needs ~2%")
        assert "+ 20% reserve, has 21%" in why
        assert "vehicle 1" not in why  # a full pack that used nothing is not judged
        assert client.get("/missions", headers=auth).json() == []  # nothing was accepted
        body = mission_body(s, vehicles=[1, 2])
        without_3 = client.post("/missions", headers=auth, json=body)
        assert without_3.status_code == 202, without_3.text
