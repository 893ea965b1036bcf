"""What the service flies for a request, before any vehicle moves (SwarmService._routed).

No sockets: the service is made, not started; its fence and the vehicles' rows are given.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.fence import Fence, FenceError, PolygonZoneEnu
from gcs.history import MissionHistory
from gcs.requests import MissionRequest
from gcs.service import SwarmService
from swarm_core import SwarmParams
from swarm_core.path import PathSpec, Waypoint
from swarm_mavlink.geo import Home

HOME = Home(-35.363261, 149.16523, 584.0)
L_SHAPE = PolygonZoneEnu(((0, 0), (200, 0), (200, 60), (60, 60), (60, 200), (0, 200)), True)
"""An L: a 60 m wide arm east and one north, joined at the corner by home."""


@pytest.fixture
def service(tmp_path):
    fence = Fence(zones=(L_SHAPE,), margin_m=2.0, radius_m=1000.0)
    return SwarmService(
        [],
        history=MissionHistory(tmp_path / "h.sqlite3"),
        runs_dir=tmp_path,
        home=HOME,
        geofence=fence,
    )


def rows(*points):
    return [{"position_enu_m": list(p)} for p in points]


def test_a_straight_line_out_of_a_concave_fence_is_planned_inside_it(service):
    frame = service.fence_frame()
    req = MissionRequest(goal_enu_m=np.array([30.0, 170.0, 10.0]), params=SwarmParams())
    start = (170.0, 30.0, 0.0)  # the far end of the east arm; the goal up the north arm
    routed = service._routed(req, frame, rows(start, (172.0, 28.0, 0.0), (168.0, 32.0, 0.0)))
    assert routed.path is not None
    assert "leaves the fence" in routed.planned
    points = np.array([w.position_enu_m for w in routed.path.waypoints])
    frame.check_path(points, start_enu_m=np.array([170.0, 30.0, 10.0]))  # inside, margin kept


def test_a_straight_line_inside_the_fence_is_left_alone(service):
    frame = service.fence_frame()
    req = MissionRequest(goal_enu_m=np.array([150.0, 30.0, 10.0]), params=SwarmParams())
    routed = service._routed(req, frame, rows((20.0, 30.0, 0.0)))
    assert routed.path is None
    assert routed.planned == ""


def test_a_path_across_the_fence_is_refused_naming_the_leg(service):
    frame = service.fence_frame()
    path = PathSpec((Waypoint([150.0, 30.0, 10.0]), Waypoint([30.0, 170.0, 10.0])))
    req = MissionRequest(goal_enu_m=np.array([30.0, 170.0, 10.0]), params=SwarmParams(), path=path)
    with pytest.raises(FenceError, match="leg 1"):
        service._routed(req, frame, rows((20.0, 30.0, 0.0)))
