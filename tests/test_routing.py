"""The planner in flight, offline: which missions it takes, what they fly, the stall watch.

The issue's three cases (a wall between A and B, a U-trap before the goal, a goal
inside a ring with one gap) fail with the field alone and arrive with the planner;
the paper's cases are left to the field and fly bit for bit as before.
"""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import LineString

from flightlog.analysis import min_obstacle_distance_m
from scenarios import list_scenarios, load_scenario
from scenarios.runner import planned_route, run_scenario
from swarm_core import SwarmParams
from swarm_core.planner import footprints
from swarm_core.routing import StallWatch, clearance_m, needs_watch

PLANNER_CASES = ("plan_wall", "plan_u_trap", "plan_ring")

STALL = """\
name = "stall"
[run]
duration_s = 60.0
[goal]
position_enu_m = [100.0, 0.0, 10.0]
[[obstacles]]
shape = "sphere"
centre_enu_m = [50.0, 0.0, 10.0]
radius_m = 4.0
[agents]
positions_enu_m = [[0.0, 0.0, 10.0]]
"""


def farthest_from_goal_m(s, tr) -> float:
    return float(np.linalg.norm(tr.pos_enu_m[-1] - s.goal.position_enu_m, axis=1).max())


@pytest.mark.parametrize("name", list_scenarios())
def test_the_papers_cases_are_left_to_the_field(name):
    s = load_scenario(name)
    assert planned_route(s) is None


@pytest.mark.e2e  # whole flights: in make test, not the inner loop
@pytest.mark.parametrize("name", [n for n in list_scenarios() if load_scenario(n).obstacles])
def test_the_papers_cases_with_obstacles_fly_as_before(name):
    # only these are watched for stalls (needs_watch); the others fly no planner code
    s = load_scenario(name)
    planned = run_scenario(s, backend="point-mass")
    alone = run_scenario(s, backend="point-mass", plan=False)
    np.testing.assert_array_equal(planned.pos_enu_m, alone.pos_enu_m)
    np.testing.assert_array_equal(planned.cmd_enu_mps, alone.cmd_enu_mps)


@pytest.mark.e2e
@pytest.mark.parametrize("name", PLANNER_CASES)
def test_the_field_alone_does_not_bring_the_swarm_home(name):
    s = load_scenario(name)
    tr = run_scenario(s, backend="point-mass", plan=False)
    # stalled before the wall or in the trap, or split around the ring: someone is far
    assert farthest_from_goal_m(s, tr) > 30.0


@pytest.mark.e2e
@pytest.mark.parametrize("name", PLANNER_CASES)
def test_the_planned_path_brings_every_agent_home_clear_of_the_obstacles(name):
    s = load_scenario(name)
    found = planned_route(s)
    assert found is not None
    assert found.reason
    tr = run_scenario(s, backend="quad")
    assert farthest_from_goal_m(s, tr) < 10.0  # the whole formation, not only its centre
    assert min_obstacle_distance_m(tr, s.obstacles) > s.params.safety.obstacle_margin_m + 5.0
    # the path itself keeps the clearance from every footprint (checked by shapely here,
    # not by the planner's own buffers)
    start = s.state.pos_enu_m.mean(axis=0)
    line = LineString([start[:2]] + [w.position_enu_m[:2] for w in found.path.waypoints])
    for f in footprints(s.obstacles, 0.0, 30.0):
        assert line.distance(f.polygon) >= 0.99 * found.clearance_m


def test_the_clearance_is_the_formation_the_margin_and_the_repulsions_core():
    p = SwarmParams()
    r = p.potential.delta_m / np.sqrt(3.0)  # three agents: a triangle of side delta
    core = np.sqrt(p.obstacle.c_obs / 2.0)
    margin = p.safety.obstacle_margin_m + p.safety.min_separation_m / 2.0
    assert clearance_m(p, 3, None) == pytest.approx(r + margin + core)


@pytest.mark.e2e
def test_a_stall_among_obstacles_is_replanned_from_where_the_swarm_is(tmp_path):
    f = tmp_path / "stall.toml"
    f.write_text(STALL)
    s = load_scenario(f)
    assert planned_route(s) is None  # one small ball: the rule leaves it to the field
    alone = run_scenario(s, backend="point-mass", plan=False)
    assert np.linalg.norm(alone.centre_enu_m[-1] - s.goal.position_enu_m) > 40.0  # stuck
    begun = []
    tr = run_scenario(
        s, backend="point-mass", on_path=lambda t, ref, why: begun.append((t, ref, why))
    )
    assert len(begun) == 1
    t, _ref, why = begun[0]
    assert why.startswith("replanned: stalled")
    assert 5.0 <= t < 30.0
    assert np.linalg.norm(tr.centre_enu_m[-1] - s.goal.position_enu_m) < 1.0


def test_the_stall_watch_waits_a_window_and_ignores_a_swarm_near_its_goal():
    goal = np.array([100.0, 0.0, 10.0])
    w = StallWatch(window_s=5.0, speed_mps=0.1, far_m=5.0)
    assert all(w.update(t, np.array([10.0, 0, 10]), goal) is None for t in np.arange(0, 4.4, 0.1))
    assert "stalled 90 m" in (w.update(4.6, np.array([10.0, 0, 10]), goal) or "")
    moving = StallWatch()
    assert all(
        moving.update(t, np.array([t * 1.0, 0, 10]), goal) is None for t in np.arange(0, 20, 0.1)
    )
    near, settling = StallWatch(), goal + np.array([2.0, 0, 0])
    assert all(near.update(t, settling, goal) is None for t in np.arange(0, 20, 0.1))


def test_only_missions_with_obstacles_are_watched_for_stalls():
    assert not needs_watch(load_scenario("case2").obstacles)
    assert needs_watch(load_scenario("case4").obstacles)
