"""Missions beyond A to B, end to end: REST, the service, three SITL vehicles over MAVLink.

One stack flies them in turn, each from where the last one left the swarm holding:

1. a U-shaped trap in front of the goal, asked as a plain A to B: the service sees at
   submit that the field alone would stop the swarm in the pocket (tests/test_routing.py
   shows it offline), plans a path round the U, and every vehicle gets home;
2. a three-leg path: the outer loop's command never comes near its limit and the swarm
   centre keeps within a stated cross-track bound (read back from the mission's log);
3. a QGroundControl plan, tests/data/short_field.plan, written by hand from QGC's
   documented format (a take-off, three waypoints, a speed change, a hold, a polygon
   inclusion fence, an exclusion circle and two rally points): flown, its fence made the
   service's, its route exported back as a plan.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import wait_until
from shapely.geometry import Point

from api.client import mission_body
from flightlog.logfile import read_run
from gcs.qgc_plan import read_plan
from scenarios import load_scenario
from swarm_core.planner import footprints

pytestmark = pytest.mark.e2e

TOKEN = "t0ken-for-the-mission-tests-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
DATA = Path(__file__).parent / "data"
CROSS_TRACK_BOUND_M = 1.5
"""The live centre keeps this close to a path: the offline bound (0.5 m, test_path_missions)
plus what a 10 Hz loop over MAVLink, with its stream latency, adds."""


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from flights import api_stack

    data = tmp_path_factory.mktemp("missions")
    with api_stack(data, TOKEN) as (client, s):
        wait_until(
            lambda: sum(v["ready"] for v in client.get("/vehicles", headers=AUTH).json()) == 3,
            60,
            "three ready vehicles",
            step_s=0.2,
        )
        yield client, s, data


def _fly(client, body, *, watch=None):
    r = client.post("/missions", headers=AUTH, json=body)
    assert r.status_code == 202, r.text
    mission = r.json()

    def ended():
        if watch is not None:
            watch(client.get("/vehicles", headers=AUTH).json())
        m = client.get(f"/missions/{mission['id']}", headers=AUTH).json()
        return m["state"] in ("done", "aborted", "failed") and m

    end = wait_until(ended, 180, f"the end of mission {mission['id']}", step_s=0.25)
    assert end["state"] == "done", end
    assert end["arrived"]
    return mission, end


def _centre(client) -> np.ndarray:
    return np.mean([v["position_enu_m"] for v in client.get("/vehicles", headers=AUTH).json()], 0)


def test_1_the_u_trap_is_reached_through_the_planner(stack):
    client, case2, _ = stack
    # The trap's goal and obstacles, flown by case II's swarm and laws from case II's start.
    # (Not the trap file's lattice law: its agents, 16-28 m apart at that start, are
    # beyond its 13 m range and never gather, so they go round the U one by one.)
    trap = load_scenario("plan_u_trap")
    body = mission_body(case2, goal_enu_m=trap.goal.position_enu_m)
    body["obstacles"] = mission_body(trap)["obstacles"]
    nearest = [np.inf]
    walls = footprints(trap.obstacles, 0.0, 30.0)

    def watch(vehicles):
        for v in vehicles:
            if v["position_enu_m"] is not None and v["position_enu_m"][2] > 5.0:
                p = Point(v["position_enu_m"][0], v["position_enu_m"][1])
                nearest[0] = min([nearest[0]] + [f.polygon.distance(p) for f in walls])

    mission, _end = _fly(client, body, watch=watch)
    flown = mission["request"]["flown"]
    assert "goal" in mission["request"]  # asked A to B ...
    assert flown["planned"]  # ... and planned round the trap, saying why
    assert len(flown["waypoints"]) >= 3
    vehicles = client.get("/vehicles", headers=AUTH).json()
    goal = trap.goal.position_enu_m
    far = max(np.linalg.norm(np.subtract(v["position_enu_m"], goal)) for v in vehicles)
    assert far < 10.0  # every vehicle home, not only the centre
    assert nearest[0] > 5.0  # nobody near the trap's walls (sampled at 4 Hz)


def test_2_a_three_leg_path_never_saturates_and_keeps_to_the_path(stack, tmp_path):
    client, s, _ = stack
    e, n, _ = _centre(client)
    legs = [(e - 40.0, n, None), (e - 40.0, n + 25.0, 2.0), (e - 65.0, n + 25.0, None)]
    body = mission_body(s)
    del body["goal"]
    body["path"] = [
        {"east_m": x, "north_m": y, "alt_m": 12.0, **({"speed_mps": v} if v else {})}
        for x, y, v in legs
    ]
    body["path"][-1]["loiter_s"] = 2.0
    mission, end = _fly(client, body)
    assert end["progress"]["path_legs"] == 3
    got = client.get(f"/missions/{mission['id']}/log", headers=AUTH)
    assert got.status_code == 200, got.text
    (tmp_path / "run.mcap").write_bytes(got.content)
    log = read_run(tmp_path / "run.mcap")
    limit = s.params.saturation.outer_max_mps
    # From the second second: before the agents of a mission begun in the air have heard
    # one another (the mesh's first exchange, 0.1-0.2 s), each takes itself for the
    # centre, and the outer loop answers that offset, not the path.
    heard = log.trajectory.t_s >= log.trajectory.t_s[0] + 1.0
    assert np.nanmax(np.abs(log.trajectory.outer_enu_mps[heard])) < 0.6 * limit
    path = log.mission["path"]
    assert len(path["waypoints"]) == 3
    cross = log.metrics["path_cross_track_m"]  # every tick of the flight, from the log
    assert np.isfinite(cross).sum() > 100
    assert np.nanmax(cross) < CROSS_TRACK_BOUND_M
    assert np.nanmax(log.metrics["path_leg"]) == 2
    last = _centre(client)
    assert np.linalg.norm(last[:2] - np.array(legs[-1][:2])) < 1.0


def test_3_a_qgroundcontrol_plan_is_flown_its_fence_enforced_and_its_route_exported(stack):
    client, s, _ = stack
    complex_plan = json.loads((DATA / "survey_complex.plan").read_text())
    refused = client.post("/missions", headers=AUTH, json=mission_body(s, plan=complex_plan))
    assert refused.status_code == 422, refused.text
    assert "ComplexItem" in refused.text or "survey" in refused.text
    assert not client.get("/fence", headers=AUTH).json()["zones"]  # a refused plan: no change
    plan = json.loads((DATA / "short_field.plan").read_text())
    mission, end = _fly(client, mission_body(s, plan=plan))
    fence = client.get("/fence", headers=AUTH).json()
    assert [z["inclusion"] for z in fence["zones"]] == [True, False]  # the plan's geoFence
    assert end["progress"]["path_legs"] == 3
    assert end["progress"]["cross_track_m"] < CROSS_TRACK_BOUND_M
    assert end["request"]["flown"]["cruise_mps"] == 3.0  # hoverSpeed 5 flown at the limit
    flown = read_plan(client.get(f"/missions/{mission['id']}/plan", headers=AUTH).json())
    given = read_plan(plan)
    assert len(flown.waypoints) == len(given.waypoints)
    for a, b in zip(flown.waypoints, given.waypoints, strict=True):
        assert abs(a.lat_deg - b.lat_deg) < 1e-6
        assert abs(a.lon_deg - b.lon_deg) < 1e-6
        assert a.alt_m == pytest.approx(b.alt_m)
        assert a.loiter_s == b.loiter_s
    assert flown.rally == given.rally  # kept
    assert len(flown.fence.zones) == 2
    goal = given.positions_enu_m(s.home)[-1]
    assert np.linalg.norm(_centre(client)[:2] - goal[:2]) < 1.5
