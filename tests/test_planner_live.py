"""The planner end to end over MAVLink: a U-shaped trap in front of the goal, through REST.

The mission is a plain A to B with the trap's obstacles. The field alone would stop the
swarm inside the pocket (tests/test_routing.py shows it offline); the service sees that
at submit, plans a path round the U, and three SITL vehicles fly it home.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import wait_until

from api.client import mission_body
from swarm_core.planner import footprints

pytestmark = pytest.mark.e2e

TOKEN = "t0ken-for-the-planner-tests-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def test_the_u_trap_is_reached_through_the_planner(tmp_path):
    from flights import api_stack

    with api_stack(tmp_path, TOKEN, scenario="plan_u_trap") as (client, s):
        wait_until(
            lambda: sum(v["ready"] for v in client.get("/vehicles", headers=AUTH).json()) == 3,
            60,
            "three ready vehicles",
            step_s=0.2,
        )
        r = client.post("/missions", headers=AUTH, json=mission_body(s))
        assert r.status_code == 202, r.text
        mission = r.json()
        assert "goal" in mission["request"]  # asked A to B ...
        flown = mission["request"]["flown"]
        assert flown["planned"]  # ... and planned round the trap, saying why
        assert len(flown["waypoints"]) >= 3
        worst = [np.inf]

        def ended():
            m = client.get(f"/missions/{mission['id']}", headers=AUTH).json()
            for v in client.get("/vehicles", headers=AUTH).json():
                if v["position_enu_m"] is not None and v["position_enu_m"][2] > 5.0:
                    p = np.asarray(v["position_enu_m"][:2])
                    for f in footprints(s.obstacles, 0.0, 30.0):
                        worst[0] = min(worst[0], f.polygon.distance(_point(p)))
            return m["state"] in ("done", "aborted", "failed") and m

        end = wait_until(ended, 180, "the mission's end", step_s=0.25)
        vehicles = client.get("/vehicles", headers=AUTH).json()
    assert end["state"] == "done", end
    assert end["arrived"]
    far = max(
        np.linalg.norm(np.asarray(v["position_enu_m"]) - s.goal.position_enu_m) for v in vehicles
    )
    assert far < 10.0  # every vehicle home, not only the centre
    assert worst[0] > 5.0  # nobody near the trap's walls (sampled at 4 Hz)


def _point(p):
    from shapely.geometry import Point

    return Point(float(p[0]), float(p[1]))
