"""The fence in the safety filter: a vehicle about to leave is pushed back, not only held.

gcs.fence.FenceFrame.walls gives each vehicle the planes of the fence nearest it; the
filter (swarm_core.safety) keeps its lead point on the allowed side as it keeps it off
an obstacle. Flown here with the first-order lag the filter is built for.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.agent import Agents
from gcs.fence import CircleZoneEnu, Fence, PolygonZoneEnu
from gcs.sensing import Heard
from swarm_core import Goal, ObstacleSet, SafetyParams, SwarmParams
from swarm_core.safety import filter_agents
from swarm_mavlink.geo import Home

HOME = Home(-35.36, 149.16, 584.0)


FILTER = SafetyParams()


def fly(frame, start, command, seconds=40.0, params=FILTER):
    """A lagged vehicle flying ``command`` through the filter with the fence's walls; its
    positions at 100 Hz."""
    p = np.array([start], dtype=float)
    v = np.zeros((1, 3))
    tau, dt = params.tracking_tau_s, 0.1
    track = []
    for _ in range(round(seconds / dt)):
        u = filter_agents(
            p,
            v,
            np.array([command], dtype=float),
            np.zeros((1, 0, 3)),
            np.zeros((1, 0, 3)),
            np.zeros((1, 0)),
            np.zeros((1, 0), dtype=bool),
            dt_s=dt,
            params=params,
            walls=frame.walls(p),
        ).vel_cmd_enu_mps
        for _ in range(10):
            v += (u - v) * (0.01 / tau)
            p += v * 0.01
            track.append(p[0].copy())
    return np.array(track)


def test_the_walls_measure_the_distance_to_each_boundary_on_its_allowed_side():
    zones = (
        PolygonZoneEnu(((-50, -50), (50, -50), (50, 50), (-50, 50)), inclusion=True),
        CircleZoneEnu(20.0, 0.0, 5.0, inclusion=False),
    )
    frame = Fence(zones=zones, margin_m=2.0, alt_max_m=60.0).in_frame(HOME)
    pts = np.array([[45.0, 0.0, 10.0], [17.0, 0.0, 10.0], [0.0, 0.0, 57.0]])
    w = frame.walls(pts)
    d = np.einsum("rmj,rj->rm", w.normals, pts) - w.offsets_m
    # no plane says a point is further inside than its true clearance from that boundary
    assert d[0].min() == pytest.approx(3.0)  # 50 - 45 - the 2 m margin
    assert d[1].min() == pytest.approx(-4.0)  # 3 m from the centre of a 5 m circle + 2 m
    assert d[2].min() == pytest.approx(1.0)  # the ceiling, 60 - 2 - 57
    assert np.allclose(np.linalg.norm(w.normals, axis=2), 1.0)


def test_a_vehicle_flying_out_is_stopped_at_the_fence_and_slides_along_it():
    frame = Fence.cylinder(100.0, 50.0).in_frame(HOME)
    track = fly(frame, [80.0, 0.0, 10.0], [5.0, 1.0, 0.0])
    radius = np.hypot(track[:, 0], track[:, 1])
    assert radius.max() < 100.0 + 0.05
    assert radius[-1] > 98.0  # it went as far as it may
    assert track[-1, 1] > 10.0  # and on along the wall, as its command's tangent part asks


def test_an_exclusion_zone_is_kept_out_of_and_the_ceiling_kept_under():
    zones = (CircleZoneEnu(40.0, 0.0, 8.0, inclusion=False),)
    frame = Fence(zones=zones, margin_m=1.0, alt_max_m=30.0, radius_m=300.0).in_frame(HOME)
    track = fly(frame, [0.0, 0.5, 10.0], [4.0, 0.0, 1.0], seconds=30.0)
    assert np.hypot(track[:, 0] - 40.0, track[:, 1]).min() > 8.0 + 1.0 - 0.05
    assert track[:, 2].max() < 30.0 - 1.0 + 0.05


def test_the_agents_hand_the_walls_to_the_filter():
    frame = Fence.cylinder(100.0, 50.0).in_frame(HOME)
    agents = Agents(
        goal=Goal([500.0, 0.0, 10.0]),  # far outside: the law pulls straight out
        params=SwarmParams(),
        obstacles=ObstacleSet(),
        heard=Heard(comm_range_m=None),
    )
    agents.add(1, lambda state: None)
    pos, vel = np.array([[99.5, 0.0, 10.0]]), np.array([[3.0, 0.0, 0.0]])
    free = agents.step([1], 0.0, pos, vel)
    assert free[0, 0] > 2.0  # no walls: out it goes
    agents.walls_of = frame.walls
    held = agents.step([1], 0.1, pos, vel)
    assert held[0, 0] < 0.0  # walls: braked and pushed back in
    assert agents.last_safety is not None
    assert agents.last_safety.changed[0]
