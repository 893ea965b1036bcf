"""A path mission end to end over loopback: SITL vehicles, the ground station, the mesh.

Three vehicles fly a three-leg path (issue 17): the outer loop's command never
comes near its limit, the swarm centre keeps within a stated cross-track bound of
the path, and the swarm arrives at the last waypoint after its loiter.
"""

from __future__ import annotations

import numpy as np
import pytest
from flights import scenario_mission, start_fleet, wait_vehicles
from helpers import tcp_endpoint
from sitl_client import free_ports, stop

from gcs.mavlink.station import GroundStation
from gcs.mesh import Mesh
from scenarios import load_scenario

pytestmark = pytest.mark.e2e

CROSS_TRACK_BOUND_M = 1.5
"""The live centre keeps this close to the path: the offline bound (0.5 m) plus what a
10 Hz loop over MAVLink, with its stream latency, adds."""

SHORT_PATH = """\
name = "path_short"
description = "Three short legs for the end-to-end test: 30 m east, 20 m north and up, 20 m west."
[run]
duration_s = 60.0
[potential]
a = 0.03
b = 1.0
c = 25.0
law = "paper"
[saturation]
mode = "per_axis"
outer_max_mps = 6.0
[[path]]
position_enu_m = [33.7, -5.3, 10.0]
[[path]]
position_enu_m = [33.7, 14.7, 12.0]
speed_mps = 2.0
[[path]]
position_enu_m = [13.7, 14.7, 12.0]
loiter_s = 2.0
[agents]
positions_enu_m = [[-4.0, 7.5, 0.0], [9.0, -3.0, 0.0], [6.0, -20.5, 0.0]]
"""


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    file = tmp_path_factory.mktemp("path") / "path_short.toml"
    file.write_text(SHORT_PATH)
    s = load_scenario(file)
    base = free_ports(3)
    proc = start_fleet(base, 3, "--scenario", str(file))
    outer, progress = [], []
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{base}-{base + 2}"]) as gs,
            Mesh("test-path", listen=[tcp_endpoint()]) as mesh,
        ):
            vehicles = wait_vehicles(gs, 3, what="three vehicles with homes")
            mission = scenario_mission(gs, mesh, vehicles, s)

            def watch(t_s: float) -> None:
                for member in mission.flying():
                    command = member.agent.command
                    if command is not None:
                        outer.append(command.outer_enu_mps[0].copy())
                if "cross_track_m" in mission.progress:
                    progress.append(dict(mission.progress))

            mission.tick_hooks.append(watch)
            result = mission.run(timeout_s=180)
            record = mission.record()
    finally:
        stop(proc)
    return s, result, np.array(outer), progress, record


def test_the_path_is_flown_to_its_last_waypoint(flown):
    s, result, _outer, progress, _record = flown
    assert result.state == "done", result.reason
    assert result.arrived
    assert progress, "no tick reported path progress"
    legs = [p["path_leg"] for p in progress]
    assert legs == sorted(legs)  # the legs in order, none skipped back
    assert set(legs) == {0, 1, 2}
    last = result.position_array([1, 2, 3])[-1].mean(axis=0)
    assert np.linalg.norm(last - s.goal.position_enu_m) < 1.0


def test_the_outer_command_never_saturates_on_the_path(flown):
    s, _result, outer, _progress, _record = flown
    assert len(outer) > 100
    assert np.abs(outer).max() < 0.6 * s.params.saturation.outer_max_mps


def test_the_centre_keeps_to_the_path(flown):
    _s, _result, _outer, progress, _record = flown
    worst = max(p["cross_track_m"] for p in progress)
    assert worst < CROSS_TRACK_BOUND_M


def test_the_mission_record_carries_the_path_and_its_start(flown):
    _s, _result, _outer, _progress, record = flown
    path = record["path"]
    assert len(path["waypoints"]) == 3
    assert len(path["start_enu_m"]) == 3
    assert path["elapsed_s"] > 0
