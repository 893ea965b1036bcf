"""A QGroundControl plan flown end to end: REST, the service, SITL vehicles over MAVLink.

tests/data/short_field.plan was written by hand from QGroundControl's documented plan
format (a take-off, three waypoints, a speed change, a hold, a polygon inclusion fence,
an exclusion circle and two rally points) near the SITL's home. It is flown, its
fence becomes the service's, and the flown route comes back as a plan.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import wait_until

from api.client import mission_body
from gcs.qgc_plan import read_plan

pytestmark = pytest.mark.e2e

TOKEN = "t0ken-for-the-plan-tests-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from flights import api_stack

    with api_stack(tmp_path_factory.mktemp("plan"), TOKEN) as (client, s):
        wait_until(
            lambda: sum(v["ready"] for v in client.get("/vehicles", headers=AUTH).json()) == 3,
            60,
            "three ready vehicles",
            step_s=0.2,
        )
        yield client, s


def test_a_plan_with_an_unknown_item_is_refused_naming_it(stack):
    client, s = stack
    plan = json.loads((DATA / "survey_complex.plan").read_text())
    r = client.post("/missions", headers=AUTH, json=mission_body(s, plan=plan))
    assert r.status_code == 422, r.text
    assert "ComplexItem" in r.text or "survey" in r.text
    before = client.get("/fence", headers=AUTH).json()
    assert not before["zones"]  # a refused plan leaves the fence alone


def test_a_plan_is_flown_its_fence_enforced_and_its_route_exported(stack):
    client, s = stack
    plan = json.loads((DATA / "short_field.plan").read_text())
    r = client.post("/missions", headers=AUTH, json=mission_body(s, plan=plan))
    assert r.status_code == 202, r.text
    mission_id = r.json()["id"]
    fence = client.get("/fence", headers=AUTH).json()
    assert [z["inclusion"] for z in fence["zones"]] == [True, False]  # the plan's geoFence
    end = wait_until(
        lambda: (
            (m := client.get(f"/missions/{mission_id}", headers=AUTH).json())["state"]
            in ("done", "aborted", "failed")
            and m
        ),
        150,
        "the plan's end",
        step_s=0.5,
    )
    assert end["state"] == "done", end
    assert end["arrived"]
    assert end["progress"]["path_legs"] == 3
    assert end["progress"]["cross_track_m"] < 1.5
    # the hover speed (5 m/s) was flown at the path limit, and said so
    assert end["request"]["flown"]["cruise_mps"] == 3.0
    flown = read_plan(client.get(f"/missions/{mission_id}/plan", headers=AUTH).json())
    given = read_plan(plan)
    assert len(flown.waypoints) == len(given.waypoints)
    for a, b in zip(flown.waypoints, given.waypoints, strict=True):
        assert abs(a.lat_deg - b.lat_deg) < 1e-6
        assert abs(a.lon_deg - b.lon_deg) < 1e-6
        assert a.alt_m == pytest.approx(b.alt_m)
        assert a.loiter_s == b.loiter_s
    assert flown.rally == given.rally  # kept
    assert len(flown.fence.zones) == 2
    vehicles = client.get("/vehicles", headers=AUTH).json()
    last = np.array([v["position_enu_m"] for v in vehicles]).mean(axis=0)
    goal = given.positions_enu_m(s.home)[-1]
    assert np.linalg.norm(last[:2] - goal[:2]) < 1.5
