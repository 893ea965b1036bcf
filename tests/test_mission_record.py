"""The mission record the central part publishes: what a standalone agent rebuilds from it."""

import json

import numpy as np
import pytest

from gcs.mavlink.fleet import VehicleRecord
from gcs.mission import MissionError, SwarmMission
from scenarios import load_scenario


class _Endpoint:
    def __call__(self, state):
        pass

    def join(self):
        pass

    def leave(self):
        pass


class _Mesh:
    def agent(self, sysid):
        return _Endpoint()


def _central():
    s = load_scenario("case4")  # obstacles, a range, every parameter group
    return s, SwarmMission(
        None,
        _Mesh(),
        [VehicleRecord(link="l", sysid=1)],
        goal=s.goal,
        params=s.params,
        obstacles=s.obstacles,
        mission_home=s.home,
        altitude_m=12.0,
        on_arrival="land",
        mission_id="m7",
        name=s.name,
    )


def test_a_published_record_rebuilds_the_same_mission():
    s, central = _central()
    record = json.loads(json.dumps(central.record()))  # as it crosses the mesh
    follower = SwarmMission.from_record(None, _Mesh(), [VehicleRecord(link="l", sysid=3)], record)
    assert not follower.central
    assert follower.mission_id == "m7"
    assert follower.params == s.params
    assert len(follower.obstacles) == len(s.obstacles) > 0
    for a, b in zip(follower.obstacles.shapes, s.obstacles.shapes, strict=True):
        assert type(a) is type(b)
        assert repr(a) == repr(b)
    np.testing.assert_array_equal(follower.goal.position_enu_m, s.goal.position_enu_m)
    assert follower.home == s.home
    assert (follower.altitude_m, follower.on_arrival) == (12.0, "land")


@pytest.mark.parametrize(
    ("change", "named"),
    [
        (lambda r: r.pop("goal"), "goal"),
        (lambda r: r.update(on_arrival="crash"), "on_arrival"),
        (lambda r: r["params"]["potential"].update(b=-1.0), "b"),
        (lambda r: r.update(altitude_m=float("nan")), "altitude_m"),
        (lambda r: r["obstacles"].append({"shape": "sphere"}), "centre"),
    ],
)
def test_a_bad_record_is_refused_naming_what_is_wrong(change, named):
    _, central = _central()
    record = json.loads(json.dumps(central.record()))
    change(record)
    with pytest.raises(MissionError, match=named):
        SwarmMission.from_record(None, _Mesh(), [VehicleRecord(link="l", sysid=3)], record)
