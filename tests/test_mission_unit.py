"""Mission logic on fakes (gcs.fakes): states, arrival, separation, loss, abort, the log.

No sockets, no SITL, no Zenoh: perfect-tracking vehicles behind a fake ground
station, so a whole mission flies in well under a second of wall time. What
these say of the real station and vehicles, the end-to-end tests over UDP
(test_gcs_mission*.py) prove.
"""

import collections
import json

import numpy as np
import pytest
from flights import scenario_mission

from flightlog.errors import RecorderError
from gcs.fakes import FakeMesh, FakeStation
from gcs.frame import MissionFrame
from gcs.mavlink.fleet import VehicleRecord
from gcs.mission import TERMINAL, MissionState, Phase, SwarmMission, retries_for
from gcs.mission.clock import MissionClock
from gcs.mission.divergence import left_guided, off_track
from gcs.rawlog import RawLog
from scenarios import load_scenario
from swarm_core import frames
from swarm_mavlink.geo import Home, geodetic_to_enu


def _mission(count=3, *, spacing_m=10.0, **kw):
    s = load_scenario("case2")
    gs = FakeStation(count, home=s.home, spacing_m=spacing_m)
    mesh = FakeMesh()
    mission = scenario_mission(gs, mesh, gs.vehicles, s, **kw)
    return s, gs, mesh, mission


def _states(mesh):
    """The mission's states as it published them, each once."""
    out = []
    for record in mesh.missions:
        if not out or out[-1] != record["state"]:
            out.append(record["state"])
    return out


# ------------------------------------------------------------------ the vocabulary


def test_states_are_the_strings_the_log_and_the_api_carry():
    assert [s.value for s in MissionState] == [
        "pending",
        "preparing",
        "flying",
        "arrived",
        "landing",
        "aborting",
        "done",
        "aborted",
        "failed",
    ]
    assert MissionState.DONE == "done"
    assert f"{MissionState.FLYING}" == "flying"
    assert json.dumps({"state": MissionState.ABORTED}) == '{"state": "aborted"}'
    assert TERMINAL == ("done", "aborted", "failed")
    assert Phase.READY == "ready"


def test_retries_grow_with_the_loss_of_the_link():
    v = VehicleRecord(link="l", sysid=1)
    assert retries_for(v) == 3  # clean
    v.received, v.missed = 50, 50  # half of its packets lost, each way
    assert retries_for(v) == 24
    v.received, v.missed = 1, 99
    assert retries_for(v) == 30  # capped


# ------------------------------------------------------------------ the mission frame


def test_the_mission_frame_puts_a_vehicle_in_enu_from_the_mission_home():
    mission_home = Home(47.3977, 8.5456, 488.0)
    frame = MissionFrame(mission_home)
    v = VehicleRecord(link="l", sysid=1)
    assert frame.position_enu_m(v) is None  # nothing reported yet
    v.pos_ned_m, v.vel_ned_mps = np.array([1.0, 2.0, -3.0]), np.array([0.5, -1.0, 0.2])
    assert frame.position_enu_m(v) is None  # no home yet: no frame
    v.home = Home(47.3978, 8.5457, 489.0)
    origin = geodetic_to_enu(v.home.lat_deg, v.home.lon_deg, v.home.alt_m, mission_home)
    np.testing.assert_allclose(frame.position_enu_m(v), origin + np.array([2.0, 1.0, 3.0]))
    np.testing.assert_allclose(frame.velocity_enu_mps(v), [-1.0, 0.5, -0.2])
    v.home = mission_home  # a new HOME_POSITION: the offset is computed again
    np.testing.assert_allclose(frame.position_enu_m(v), [2.0, 1.0, 3.0], atol=1e-9)
    assert MissionFrame.velocity_enu_mps(VehicleRecord(link="l", sysid=2)) is None


# ------------------------------------------------------------------ the clock


def test_the_mission_clock_aligns_vehicles_and_survives_a_reboot():
    clock = MissionClock()
    a, b = VehicleRecord(link="a", sysid=1), VehicleRecord(link="b", sysid=2)
    a.time_boot_ms, b.time_boot_ms = 100_000, 5_000  # booted at different times
    clock.advance(a)
    clock.advance(b)
    assert clock.t_s == 0.0  # each aligned when first heard
    a.time_boot_ms, b.time_boot_ms = 101_000, 5_500
    clock.advance(a)
    clock.advance(b)
    assert clock.t_s == pytest.approx(1.0)  # the fastest live vehicle
    a.time_boot_ms = 200  # rebooted: realigned, the clock never goes back
    clock.advance(a)
    assert clock.t_s == pytest.approx(1.0)
    a.time_boot_ms = 1_700
    clock.advance(a)
    assert clock.t_s == pytest.approx(2.5)


# ------------------------------------------------------------------ whole missions


def test_a_mission_prepares_flies_arrives_in_formation_and_holds():
    s, gs, mesh, mission = _mission()
    result = mission.run(timeout_s=120)
    assert result.state == "done", result.reason
    assert result.arrived
    assert _states(mesh) == ["preparing", "flying", "arrived", "done"]
    assert sorted(gs.commands[:9]) == sorted(
        (i, step) for i in (1, 2, 3) for step in ("mode", "arm", "takeoff")
    )
    final = result.position_array([1, 2, 3])[-1]
    assert np.linalg.norm(final.mean(axis=0) - s.goal.position_enu_m) < 1.0
    delta = s.params.potential.delta_m
    d = np.linalg.norm(final[:, None] - final[None], axis=2)[np.triu_indices(3, 1)]
    assert np.abs(d - delta).max() < 0.05 * delta
    assert mission.progress["distance_to_goal_m"] < 1.0
    assert mission.separation_alarms == 0
    assert all(v.armed for v in gs.vehicles)  # hold: still in the air
    assert all(m.phase == "done" for m in mission.members.values())
    for sysid in (1, 2, 3):  # braked on arrival
        last = [vel for i, vel in gs.sent if i == sysid][-1]
        np.testing.assert_array_equal(last, np.zeros(3))


@pytest.mark.parametrize("on_arrival", ["land", "rtl"])
def test_on_arrival_land_or_rtl_ends_with_every_vehicle_down(on_arrival):
    _, gs, mesh, mission = _mission(on_arrival=on_arrival)
    result = mission.run(timeout_s=120)
    assert result.state == "done", result.reason
    assert result.arrived
    assert _states(mesh) == ["preparing", "flying", "arrived", "landing", "done"]
    assert sorted(c for c in gs.commands if c[1] in ("land", "rtl")) == [
        (i, on_arrival) for i in (1, 2, 3)
    ]
    assert not any(v.armed for v in gs.vehicles)


def test_an_abort_brakes_then_lands_every_vehicle():
    _, gs, mesh, mission = _mission(brake_s=1.0)
    flying_at = []

    def abort_after_2_s(t):
        flying_at.append(t)
        if t - flying_at[0] > 2.0:
            mission.abort("operator abort")

    speeds = []  # (mission state, horizontal speed) of every position report

    def watch(link, rec, msg):
        speeds.append((mission.state, float(np.hypot(*rec.vel_ned_mps[:2]))))

    mission.tick_hooks.append(abort_after_2_s)
    gs.on_message.append(watch)
    result = mission.run(timeout_s=120)
    assert result.state == "aborted"
    assert result.reason == "operator abort"
    assert not result.arrived
    assert _states(mesh) == ["preparing", "flying", "aborting", "landing", "aborted"]
    assert sorted(c for c in gs.commands if c[1] == "land") == [(i, "land") for i in (1, 2, 3)]
    assert not any(v.armed for v in gs.vehicles)
    assert max(v for st, v in speeds if st == "flying") > 1.0  # it was moving when aborted
    braking = [v for st, v in speeds if st == "aborting"]
    assert braking
    assert max(braking[3:]) == 0.0  # braked at once, holding


def test_an_abort_that_holds_leaves_the_vehicles_braked_in_the_air():
    _, gs, mesh, mission = _mission(brake_s=1.0)
    mission.tick_hooks.append(lambda t: mission.abort("geofence", land=False))
    result = mission.run(timeout_s=120)
    assert result.state == "aborted"
    assert _states(mesh)[-2:] == ["aborting", "aborted"]
    assert all(v.armed for v in gs.vehicles)
    assert not any(c[1] == "land" for c in gs.commands)
    for sysid in (1, 2, 3):
        last = [vel for i, vel in gs.sent if i == sysid][-1]
        np.testing.assert_array_equal(last, np.zeros(3))


def test_a_vehicle_lost_in_flight_is_left_out_and_the_others_arrive():
    s, gs, _, mission = _mission()
    lost = gs.vehicles[2]
    ticks = []

    def lose_vehicle_3(t):
        ticks.append(t)
        if len(ticks) == 20:
            gs.silence(lost)

    mission.tick_hooks.append(lose_vehicle_3)
    result = mission.run(timeout_s=120)
    assert result.state == "done", result.reason
    assert result.arrived
    assert mission.members[lost.key].phase == "lost"
    final = result.position_array([1, 2, 3])[-1]
    assert np.isnan(final[2]).all()
    d = np.linalg.norm(final[0] - final[1])
    assert abs(d - s.params.potential.delta_m) < 0.05 * s.params.potential.delta_m


def test_two_vehicles_too_close_raise_one_alarm_per_episode(caplog):
    """Spawned 1 m apart (under the filter's 2 m): one alarm, however long it takes them
    to part; they do part, and the mission arrives."""
    caplog.set_level("ERROR", logger="gcs.mission")
    _, _, _, mission = _mission(2, spacing_m=1.0)
    result = mission.run(timeout_s=120)
    assert result.state == "done", result.reason
    assert mission.separation_alarms == 1
    alarms = [r.getMessage() for r in caplog.records if "apart" in r.getMessage()]
    assert len(alarms) == 1
    assert "two vehicles 1.00 m apart (< 2.00 m)" in alarms[0]


def test_a_vehicle_that_leaves_guided_is_held_out_and_the_rest_arrive():
    _, gs, _, mission = _mission()
    pilot = gs.vehicles[2]
    ticks = []

    def take_over(t):
        ticks.append(t)
        if len(ticks) == 20:
            pilot.mode = 17  # BRAKE: a pilot took over

    mission.tick_hooks.append(take_over)
    result = mission.run(timeout_s=120)
    assert result.state == "done", result.reason
    assert [sysid for sysid, _ in mission.diverged] == [3]
    assert "left GUIDED (mode BRAKE)" in mission.diverged[0][1]


def test_a_refused_arm_fails_the_mission_naming_the_vehicle():
    _, gs, mesh, mission = _mission()
    gs.refuse["arm"] = "PreArm: throttle not down"
    result = mission.run(timeout_s=60)
    assert result.state == "failed"
    assert "preparing vehicle ('fake:1', 1)" in result.reason
    assert "throttle not down" in result.reason
    assert _states(mesh) == ["preparing", "failed"]


def _disarm_before_takeoff(gs, times):
    """The first ``times`` take-offs of each vehicle find it disarmed (DISARM_DELAY ran out)."""
    takeoff, left = gs.takeoff, collections.Counter()

    def late_takeoff(vehicle, alt_m, **kw):
        if left[vehicle.key] < times:
            left[vehicle.key] += 1
            vehicle.armed = False
            gs.refuse["takeoff"] = "Takeoff: not armed"
        else:
            gs.refuse.pop("takeoff", None)
        return takeoff(vehicle, alt_m, **kw)

    gs.takeoff = late_takeoff


def test_a_vehicle_that_disarmed_before_its_takeoff_is_armed_again():
    _, gs, _, mission = _mission()
    _disarm_before_takeoff(gs, times=1)
    result = mission.run(timeout_s=120)
    assert result.state == "done", result.reason
    assert [name for sysid, name in gs.commands if sysid == 1][:5] == [
        "mode", "arm", "takeoff", "arm", "takeoff",
    ]  # fmt: skip


def test_a_vehicle_that_keeps_disarming_before_its_takeoff_fails_the_mission():
    _, gs, _, mission = _mission()
    _disarm_before_takeoff(gs, times=10)
    result = mission.run(timeout_s=120)
    assert result.state == "failed"
    assert "it disarmed before the take-off: fell back 3 times" in result.reason
    assert "Takeoff: not armed" in result.reason


def test_a_mission_that_cannot_start_times_out():
    _, gs, _, mission = _mission()
    for v in gs.vehicles:
        v.gps_fix = 0  # never ready
    result = mission.run(timeout_s=2.0)
    assert result.state == "failed"
    assert result.reason == "not finished after 2 s"
    assert gs.commands == []  # nothing is armed before it is ready


def test_a_follower_rebuilds_the_mission_the_central_part_published():
    _, _, mesh, central = _mission()
    central.run(timeout_s=120)
    record = mesh.missions[-1]
    vehicles = [VehicleRecord(link="x", sysid=9)]
    follower = SwarmMission.from_record(None, FakeMesh(), vehicles, record)
    assert not follower.central
    published = {k: v for k, v in record.items() if k not in ("clock_s", "log_start_ns")}
    assert follower.record() == {**published, "state": "pending"}
    assert record["clock_s"] >= 0  # the central part's clock, to put a follower's log on


# ------------------------------------------------------------------ divergence alone


def test_the_path_check_passes_a_vehicle_that_follows():
    cmd = np.array([2.0, 0.0, 0.0])
    track = collections.deque(maxlen=400)
    verdicts = [off_track(track, k * 0.1, np.array([0.2 * k, 0.0, 10.0]), cmd) for k in range(80)]
    assert verdicts == [None] * 80


def test_left_guided_names_the_mode():
    v = VehicleRecord(link="l", sysid=1, mode=4)
    assert left_guided(v) is None
    v.mode = 9
    assert left_guided(v) == "left GUIDED (mode LAND)"
    v.mode = None  # no HEARTBEAT yet: no judgement
    assert left_guided(v) is None


def test_the_fake_station_tracks_commands_perfectly():
    """The fakes are only worth what they model: GUIDED and armed, a velocity is flown."""
    s = load_scenario("case2")
    gs = FakeStation(1, home=s.home)
    (v,) = gs.vehicles
    gs.send_velocity(v, [1.0, 0.0, 0.0])
    gs.pump()
    assert frames.ned_to_enu(v.pos_ned_m)[0] == 0.0  # on the ground, disarmed: nothing
    v.mode, v.armed = 4, True
    gs.send_velocity(v, [1.0, 0.0, 0.0])
    for _ in range(10):
        gs.pump()
    np.testing.assert_allclose(gs.position_enu_m(v), [1.0, 0.0, 0.0], atol=1e-9)


# ------------------------------------------------------------- the disk fails, the flight goes on


class _FullDisk:
    """A recorder (or telemetry) whose every write fails as a full disk does."""

    def __init__(self):
        self.writes = 0

    def write_mavlink(self, *args):
        self.writes += 1
        raise RecorderError("cannot write log file run.mcap: No space left on device")

    def tick(self, *args, **kw):
        self.write_mavlink()

    def event(self, *args):
        self.write_mavlink()

    def live_only(self) -> bool:
        return False  # a telemetry with no live view: recording stops whole


def test_raw_mavlink_stops_at_the_first_failed_write_and_says_so_once(caplog):
    disk, failures = _FullDisk(), []
    raw = RawLog(disk, time_ns=lambda: 0, on_failure=failures.append, label="m1")
    for _ in range(3):
        raw.write("in", "udpout:x", 1, None, b"\xfd")
    assert disk.writes == 1  # nothing more is tried
    assert failures == [raw.error]
    assert "No space left" in raw.error
    said = [r.getMessage() for r in caplog.records if "recording stopped" in r.getMessage()]
    assert said == [f"mission m1: recording stopped: {raw.error}"]


def test_raw_mavlink_waits_while_recording_is_off():
    disk = _FullDisk()
    raw = RawLog(disk, time_ns=lambda: 0, enabled=lambda: False)
    raw.write("out", "udpout:x", None, None, b"\xfd")
    assert disk.writes == 0
    assert raw.error == ""


def test_a_mission_whose_log_fails_flies_on_and_says_why(caplog):
    disk = _FullDisk()
    _, _, _, mission = _mission(telemetry=disk)
    result = mission.run(timeout_s=120)
    assert result.state == "done", result.reason
    assert result.arrived
    assert disk.writes == 1
    assert mission.telemetry is None
    assert "No space left" in mission.log_error
    said = [r for r in caplog.records if "recording stopped" in r.getMessage()]
    assert len(said) == 1


def test_a_vehicle_judged_lost_while_its_datagrams_wait_unread_stays_an_obstacle():
    """A starved station reads its links late: a vehicle it judges lost may still hover
    in the swarm's way, and its socket holds datagrams unread. Out of the mesh, it is in
    no neighbour's filter: the mission must hold it as an obstacle where it was last
    seen, not leave it out as an unread socket of a live flight would be."""
    _, gs, _, mission = _mission()
    lost = gs.vehicles[2]
    gs.has_pending = lambda v: v is lost  # its datagrams wait: never "nothing came"
    ticks: list[float] = []
    seen: dict[str, object] = {}

    def lose_then_look(t):
        ticks.append(t)
        if len(ticks) == 20:
            gs.silence(lost)
            seen["last_enu_m"] = mission.frame.position_enu_m(lost)
        if mission.members[lost.key].phase == Phase.LOST:
            seen["lost_ticks"] = seen.get("lost_ticks", 0) + 1
            if seen["lost_ticks"] == 5:  # a few ticks on: the supervision has held it
                seen["obstacles"] = mission.agents.obstacles

    mission.tick_hooks.append(lose_then_look)
    mission.run(timeout_s=120)
    assert "obstacles" in seen, "the vehicle was never judged lost"
    centres = [
        np.asarray(o.centre_enu_m) for o in seen["obstacles"].shapes if hasattr(o, "centre_enu_m")
    ]
    assert centres, "no obstacle held for the lost vehicle"
    gap = min(np.linalg.norm(c - seen["last_enu_m"]) for c in centres)
    assert gap < 5.0, gap  # where it was heard last, or on its way to its backstop's stop
