"""PX4 vehicles over loopback UDP: `swarm sitl --autopilot px4` flown by the unchanged mission.

Three PX4-mode vehicles fly case II to arrival; two ArduCopters and two PX4s
fly one mission on two links; a PX4 whose OFFBOARD stream stops mid-flight
falls back as PX4 does (Return) and the mission takes it out of the swarm.
Each test starts its own hosts (sped up) and ends them by pid.
"""

import contextlib

import numpy as np
import pytest
from flights import home_north_of, scenario_mission, start_fleet, wait_vehicles
from helpers import tcp_endpoint
from sitl_client import free_ports, stop

from gcs.mavlink.autopilots import PX4
from gcs.mavlink.station import GroundStation
from gcs.mesh import Mesh
from scenarios import load_scenario
from swarm_mavlink import px4

pytestmark = pytest.mark.e2e


def _pairwise_m(pos):
    iu = np.triu_indices(pos.shape[1], 1)
    return np.linalg.norm(pos[:, :, None] - pos[:, None], axis=3)[:, iu[0], iu[1]]


@contextlib.contextmanager
def _px4_case2(name: str):
    """Three PX4-mode vehicles at case II's start: (scenario, station, mesh, vehicles)."""
    s = load_scenario("case2")
    base = free_ports(3)
    host = start_fleet(base, 3, "--scenario", "case2", "--autopilot", "px4")
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{base}-{base + 2}"]) as gs,
            Mesh(name, listen=[tcp_endpoint()]) as mesh,
        ):
            yield s, gs, mesh, wait_vehicles(gs, 3, what="three PX4 vehicles")
    finally:
        stop(host)


def test_a_px4_swarm_flies_case2_to_arrival_and_lands():
    with _px4_case2("px4") as (s, gs, mesh, vehicles):
        assert all(v.flavour is PX4 for v in vehicles)
        mission = scenario_mission(gs, mesh, vehicles, s, on_arrival="land")
        modes_seen = {v.sysid: set() for v in vehicles}
        together = []  # every vehicle's mode at once, at each HEARTBEAT

        def heartbeat_modes(link, rec, msg):
            if rec is not None and msg.get_type() == "HEARTBEAT":
                modes_seen[rec.sysid].add(rec.mode)
                together.append({v.mode for v in vehicles})

        gs.on_message.append(heartbeat_modes)
        result = mission.run(timeout_s=180)
        landed = all(not v.armed for v in vehicles)
    assert result.state == "done", result.reason
    assert result.arrived
    assert {px4.OFFBOARD} in together  # flown in OFFBOARD, all three at once
    # Landed by PX4's own AUTO.LAND (each back in OFFBOARD, its mode intention, once disarmed).
    assert all(px4.AUTO_LAND in seen for seen in modes_seen.values()), modes_seen
    assert landed
    pos = result.position_array([1, 2, 3])  # while flying, up to arrival
    d = _pairwise_m(pos)
    delta = s.params.potential.delta_m
    assert np.linalg.norm(pos[-1].mean(axis=0) - s.goal.position_enu_m) < 1.0
    assert np.abs(d[-1] - delta).max() < 0.05 * delta
    assert d.min() > 0.5 * delta  # never closer than half of delta


def test_two_ardupilots_and_two_px4s_fly_one_mission_on_two_links():
    s = load_scenario("case2")
    block = free_ports(4)
    ardupilot = start_fleet(block, 2)
    px4_link = f"udpout:127.0.0.1:{block + 2}-{block + 3}"
    px4_flags = ("--autopilot", "px4", "--sysid-start", "3", home_north_of(s, 15.0))
    px4_host = start_fleet(block + 2, 2, *px4_flags)  # 15 m north: the spawns do not overlap
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{block}-{block + 1}", px4_link]) as gs,
            Mesh("mixed", listen=[tcp_endpoint()]) as mesh,
        ):
            vehicles = wait_vehicles(gs, 4, what="two ArduCopters and two PX4s")
            assert [v.flavour.name for v in vehicles] == ["ardupilot", "ardupilot", "px4", "px4"]
            result = scenario_mission(gs, mesh, vehicles, s).run(timeout_s=180)
            # Held at B: the ArduCopters in GUIDED (GUID_TIMEOUT), the PX4s put in Hold; the
            # ACK ended the mission, the HEARTBEAT saying so may come a moment later.
            held = ["GUIDED", "GUIDED", "AUTO.LOITER", "AUTO.LOITER"]
            with contextlib.suppress(TimeoutError):
                gs.wait_for(
                    lambda: [v.flavour.mode_name(v.mode) for v in vehicles] == held,
                    timeout_s=5.0,
                    what="the PX4s in Hold",
                )
            modes = [v.flavour.mode_name(v.mode) for v in vehicles]
    finally:
        stop(ardupilot)
        stop(px4_host)
    assert result.state == "done", result.reason
    assert result.arrived
    assert modes == held
    pos = result.position_array([1, 2, 3, 4])
    final = pos[-1]
    assert np.linalg.norm(final.mean(axis=0) - s.goal.position_enu_m) < 1.5
    d = _pairwise_m(pos)
    assert np.nanmin(d) > 0.5 * s.params.potential.delta_m


def test_a_px4_whose_offboard_stream_stops_falls_back_and_leaves_the_swarm():
    with _px4_case2("offboard-loss") as (s, gs, mesh, vehicles):
        lone = vehicles[2]
        send_velocity = gs.send_velocity
        cut = []

        def send_unless_cut(v, vel_enu_mps):
            if not (cut and v is lone):
                send_velocity(v, vel_enu_mps)

        gs.send_velocity = send_unless_cut  # the link eats its setpoints from here on
        mission = scenario_mission(gs, mesh, vehicles, s)
        mission.tick_hooks.append(lambda t: cut.append(t) if t > 4.0 and not cut else None)
        result = mission.run(timeout_s=180)
        lone_mode, lone_armed = lone.mode, lone.armed
        texts = list(lone.statustexts)
    assert cut
    assert result.state == "done", result.reason
    assert result.arrived
    assert [sysid for sysid, _ in mission.diverged] == [3]
    # COM_OBL_RC_ACT 0 without RC: Return, PX4's own decision, neither overridden nor landed.
    assert mission.diverged[0][1] == "left OFFBOARD (mode AUTO.RTL)"
    assert lone_mode == px4.AUTO_RTL
    assert lone_armed  # still on its way home when the other two arrived
    assert "Failsafe activated" in texts
    final = result.position_array([1, 2])[-1]
    d = np.linalg.norm(final[0] - final[1])
    assert abs(d - s.params.potential.delta_m) < 0.05 * s.params.potential.delta_m
