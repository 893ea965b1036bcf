"""The planner around obstacles: when the field needs a plan, and the plan it gets.

Clearances are checked here independently of the planner's own polygons: the
distance from every leg of a path to each obstacle's exact footprint (a disc's
centre and radius, a box's rectangle), which the planner's circumscribed
polygons must respect to within rounding. Length bounds come in pairs: a lower
bound from a line every path must cross outside the clearance, and an upper one
from a hand-drawn path that this same checker finds clear.
"""

import itertools
import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon

from scenarios import list_scenarios, load_scenario
from swarm_core.errors import SwarmCoreError
from swarm_core.obstacles import Box, Cylinder, ObstacleSet, Sphere
from swarm_core.planner import (
    PlanError,
    blocking_reason,
    footprints,
    plan_path,
    swarm_radius_m,
)

DELTA_M = 9.3629  # the paper's c = 25 lattice spacing (case2, case4)
ROUNDING_M = 1e-6  # the planner draws polygons around circles: no polygon tolerance needed
START = np.array([0.0, 0.0, 10.0])
GOAL = np.array([100.0, 0.0, 10.0])
CLEARANCE_M = 5.0


def _gap_m(segment, shape: Sphere | Cylinder | Box) -> float:
    """Exact horizontal distance from a segment (or point) to a shape's footprint (flat flights)."""
    if isinstance(shape, Sphere):
        return float(segment.distance(Point(shape.centre_enu_m[:2]))) - shape.radius_m
    if isinstance(shape, Cylinder):
        return float(segment.distance(Point(shape.centre_en_m))) - shape.radius_m
    lo, hi = shape.min_enu_m, shape.max_enu_m
    return float(segment.distance(shapely.box(lo[0], lo[1], hi[0], hi[1])))


def _legs(start, waypoints):
    pts = np.vstack([np.asarray(start, dtype=float)[None, :], np.asarray(waypoints)])
    return [LineString([a[:2], b[:2]]) for a, b in itertools.pairwise(pts)]


def _assert_clear(start, waypoints, obstacles, clearance_m, zones=()):
    """Every leg keeps clearance_m from every obstacle (and keep-out polygon)."""
    for k, leg in enumerate(_legs(start, waypoints)):
        for j, shape in enumerate(obstacles.shapes):
            gap = _gap_m(leg, shape)
            assert gap >= clearance_m - ROUNDING_M, f"leg {k} is {gap:.3f} m from obstacle {j}"
        for j, zone in enumerate(zones):
            gap = float(leg.distance(zone))
            assert gap >= clearance_m - ROUNDING_M, f"leg {k} is {gap:.3f} m from zone {j}"


def _length(start, waypoints):
    pts = np.vstack([np.asarray(start, dtype=float)[None, :], np.asarray(waypoints)])
    return float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1)))


def _assert_no_collinear_turns(start, waypoints):
    pts = np.vstack([np.asarray(start, dtype=float)[None, :], np.asarray(waypoints)])[:, :2]
    for a, b, c in zip(pts[:-2], pts[1:-1], pts[2:], strict=True):
        u, w = b - a, c - b
        cross = u[0] * w[1] - u[1] * w[0]
        assert abs(cross) > 1e-9 * np.hypot(*u) * np.hypot(*w), f"collinear turn at {b}"


def _check(plan, start, goal, obstacles, clearance_m, lower_m, hand_path):
    np.testing.assert_allclose(plan.waypoints_enu_m[-1], goal)
    _assert_clear(start, plan.waypoints_enu_m, obstacles, clearance_m)
    _assert_no_collinear_turns(start, plan.waypoints_enu_m)
    _assert_clear(start, hand_path, obstacles, clearance_m)  # the upper bound is a real path
    assert plan.length_m == pytest.approx(_length(start, plan.waypoints_enu_m))
    assert lower_m <= plan.length_m <= _length(start, hand_path)
    assert plan.length_m <= 1.5 * lower_m


# -- the three cases of the issue ---------------------------------------------------------


def _wall():
    return ObstacleSet((Box([48.0, -40.0, 0.0], [52.0, 40.0, 30.0]),))


def test_wall_between_a_and_b_is_planned_around_an_end():
    obstacles = _wall()
    reason = blocking_reason(START, GOAL, obstacles, clearance_m=CLEARANCE_M, field_reach_m=DELTA_M)
    assert reason == "obstacle 0 (box, 80 m across the line) blocks the straight line"
    plan = plan_path(START, GOAL, obstacles, clearance_m=CLEARANCE_M)
    assert plan.reason == reason
    # Every path crosses x = 50 at |y| >= 40 + clearance.
    lower = 2.0 * math.hypot(50.0, 40.0 + CLEARANCE_M)
    c = CLEARANCE_M + 0.5
    hand = [[48.0 - c, 40.0 + c, 10.0], [52.0 + c, 40.0 + c, 10.0], GOAL]
    _check(plan, START, GOAL, obstacles, CLEARANCE_M, lower, hand)


def _u_trap():
    """A pocket open towards the start, its base between the pocket and the goal."""
    return ObstacleSet(
        (
            Box([60.0, -25.0, 0.0], [64.0, 25.0, 30.0]),  # base
            Box([30.0, 21.0, 0.0], [64.0, 25.0, 30.0]),  # north arm
            Box([30.0, -25.0, 0.0], [64.0, -21.0, 30.0]),  # south arm
        )
    )


def test_u_trap_in_front_of_the_goal_is_planned_around():
    obstacles = _u_trap()
    reason = blocking_reason(START, GOAL, obstacles, clearance_m=CLEARANCE_M, field_reach_m=DELTA_M)
    assert reason == "obstacles 0-2 form a 50 m trap across the line"
    plan = plan_path(START, GOAL, obstacles, clearance_m=CLEARANCE_M)
    # Every path crosses x = 62 (the base) at |y| >= 25 + clearance.
    lower = math.hypot(62.0, 25.0 + CLEARANCE_M) + math.hypot(38.0, 25.0 + CLEARANCE_M)
    c = CLEARANCE_M + 0.5
    hand = [[30.0 - c, 25.0 + c, 10.0], [64.0 + c, 25.0 + c, 10.0], GOAL]
    _check(plan, START, GOAL, obstacles, CLEARANCE_M, lower, hand)
    # The path never enters the pocket.
    pocket = shapely.box(30.0, -21.0, 60.0, 21.0)
    assert not any(leg.intersects(pocket) for leg in _legs(START, plan.waypoints_enu_m))


RING_R_M = 40.0  # ring radius (cylinder axes)
POST_R_M = 3.0  # each cylinder's radius


def _ring(gap_free_m):
    """Cylinders on a circle round the origin, with one gap facing east.

    The gap leaves ``gap_free_m`` between the surfaces of the two cylinders either
    side of it; elsewhere neighbours are 20 degrees apart, 7.9 m between surfaces,
    so their clearance zones (2 x 5 m) overlap and close the ring.
    """
    half_gap = math.asin((gap_free_m + 2.0 * POST_R_M) / (2.0 * RING_R_M))
    arc = 2.0 * math.pi - 2.0 * half_gap
    n = math.ceil(arc / math.radians(20.0)) + 1
    angles = half_gap + np.linspace(0.0, arc, n)
    posts = [
        Cylinder((RING_R_M * math.cos(a), RING_R_M * math.sin(a)), POST_R_M, 0.0, 30.0)
        for a in angles
    ]
    return ObstacleSet(tuple(posts)), half_gap


def test_goal_inside_a_ring_is_reached_through_its_gap():
    obstacles, half_gap = _ring(2.0 * CLEARANCE_M + 6.0)
    start, goal = np.array([-100.0, 0.0, 10.0]), np.array([0.0, 0.0, 10.0])
    reason = blocking_reason(start, goal, obstacles, clearance_m=CLEARANCE_M, field_reach_m=DELTA_M)
    assert reason is not None
    assert reason.endswith("surround the goal")
    plan = plan_path(start, goal, obstacles, clearance_m=CLEARANCE_M)
    # Through the gap: some leg crosses the chord between the posts either side of it.
    ends = [RING_R_M * np.array([math.cos(a), math.sin(a)]) for a in (half_gap, -half_gap)]
    chord = LineString(ends)
    assert any(leg.intersects(chord) for leg in _legs(start, plan.waypoints_enu_m))
    # Every path crosses that chord: from the start to it, then on to the goal.
    lower = float(chord.distance(Point(start[:2]))) + RING_R_M * math.cos(half_gap)
    out = RING_R_M + POST_R_M + CLEARANCE_M + 1.0
    hand = [[-out, out, 10.0], [out, out, 10.0], [out, 0.0, 10.0], goal]
    _check(plan, start, goal, obstacles, CLEARANCE_M, lower, hand)


def test_ring_whose_gap_is_narrower_than_twice_the_clearance_has_no_path():
    obstacles, _ = _ring(2.0 * CLEARANCE_M - 1.0)
    start, goal = np.array([-100.0, 0.0, 10.0]), np.array([0.0, 0.0, 10.0])
    with pytest.raises(PlanError, match=r"no way to the goal clear of the obstacles by 5.0 m") as e:
        plan_path(start, goal, obstacles, clearance_m=CLEARANCE_M)
    assert "enclose the goal" in str(e.value)
    assert f"obstacles 0-{len(obstacles) - 1} " in str(e.value)
    assert isinstance(e.value, ValueError)
    assert isinstance(e.value, SwarmCoreError)


# -- what the field handles is left alone --------------------------------------------------


CASE4_AGENTS = np.array([[-4.0, 7.5, 10.0], [9.0, -3.0, 10.0], [6.0, -20.5, 10.0]])


def test_case4_small_spheres_are_left_to_the_field():
    scenario = load_scenario("case4")
    assert [s.radius_m for s in scenario.obstacles.shapes] == [2.5, 2.5]
    start = scenario.state.pos_enu_m.mean(axis=0)
    np.testing.assert_allclose(start, CASE4_AGENTS.mean(axis=0))
    clearance = swarm_radius_m(3, DELTA_M, scenario.state.pos_enu_m) + 1.0
    goal = [150.0, -30.0, 10.0]
    # The straight line does pass within the clearance of both spheres...
    line = LineString([start[:2], goal[:2]])
    assert all(
        line.distance(Point(s.centre_enu_m[:2])) < clearance for s in scenario.obstacles.shapes
    )
    # ...but each is one small convex obstacle the field steers around.
    assert (
        blocking_reason(
            start, goal, scenario.obstacles, clearance_m=clearance, field_reach_m=DELTA_M
        )
        is None
    )
    # With no field at all the planner would name both.
    reason = blocking_reason(
        start, goal, scenario.obstacles, clearance_m=clearance, field_reach_m=0.0
    )
    assert reason is not None
    assert "obstacle 0 (sphere" in reason
    assert "obstacle 1 (sphere" in reason


@pytest.mark.parametrize("name", list_scenarios())
def test_shipped_scenarios_fly_as_today(name):
    scenario = load_scenario(name)
    positions = scenario.state.pos_enu_m
    delta = scenario.params.potential.delta_m
    clearance = swarm_radius_m(len(positions), delta, positions) + 1.0
    reason = blocking_reason(
        positions.mean(axis=0),
        scenario.goal.position_enu_m,
        scenario.obstacles,
        clearance_m=clearance,
        field_reach_m=delta,
    )
    assert reason is None


def test_obstacle_entirely_above_the_flight_band_does_not_block():
    high = ObstacleSet((Box([48.0, -40.0, 20.0], [52.0, 40.0, 30.0]),))  # 10 m above, margin 3
    assert footprints(high, 7.0, 13.0) == []
    assert (
        blocking_reason(START, GOAL, high, clearance_m=CLEARANCE_M, field_reach_m=DELTA_M) is None
    )
    plan = plan_path(START, GOAL, high, clearance_m=CLEARANCE_M)
    np.testing.assert_allclose(plan.waypoints_enu_m, [GOAL])
    # The same wall lowered into the band blocks.
    low = ObstacleSet((Box([48.0, -40.0, 12.0], [52.0, 40.0, 30.0]),))
    assert blocking_reason(START, GOAL, low, clearance_m=CLEARANCE_M, field_reach_m=DELTA_M)


def test_obstacles_off_the_line_do_not_block():
    off = ObstacleSet(
        (
            Box([40.0, 20.0, 0.0], [60.0, 80.0, 30.0]),  # 20 m north: clear by 15 m
            Cylinder((50.0, -30.0), 10.0),  # 20 m south of the line
        )
    )
    assert blocking_reason(START, GOAL, off, clearance_m=CLEARANCE_M, field_reach_m=0.0) is None
    plan = plan_path(START, GOAL, off, clearance_m=CLEARANCE_M)
    np.testing.assert_allclose(plan.waypoints_enu_m, [GOAL])
    assert plan.reason == "the straight line is clear"
    assert plan.length_m == pytest.approx(100.0)


def test_wide_obstacle_blocks_and_narrow_one_does_not():
    post = ObstacleSet((Cylinder((50.0, 1.0), 4.0),))  # 8 m across
    assert blocking_reason(START, GOAL, post, clearance_m=5.0, field_reach_m=DELTA_M) is None
    tower = ObstacleSet((Cylinder((50.0, 1.0), 6.0),))  # 12 m across
    reason = blocking_reason(START, GOAL, tower, clearance_m=5.0, field_reach_m=DELTA_M)
    assert reason == "obstacle 0 (cylinder, 12 m across the line) blocks the straight line"
    # Two posts that each pass but whose clearance zones merge are a barrier.
    pair = ObstacleSet((Cylinder((50.0, 5.0), 3.0), Cylinder((50.0, -5.0), 3.0)))
    reason = blocking_reason(START, GOAL, pair, clearance_m=5.0, field_reach_m=DELTA_M)
    assert reason == "obstacles 0, 1 form a 16 m barrier across the line"


# -- footprints and the swarm's radius ------------------------------------------------------


def test_footprints_keep_indices_and_cut_spheres_at_the_band():
    obstacles = ObstacleSet(
        (
            Box([0.0, 0.0, 50.0], [1.0, 1.0, 60.0]),  # above: dropped
            Sphere([10.0, 0.0, 17.0], 5.0),  # centre 4 m above the band: a 3 m disc
            Cylinder((20.0, 0.0), 2.0, 0.0, 12.0),
            Sphere([30.0, 0.0, 10.0]),  # a point threat
            Box([40.0, 0.0, 0.0], [42.0, 3.0, 11.0]),
        )
    )
    prints = footprints(obstacles, 8.0, 13.0)
    assert [(f.index, f.kind) for f in prints] == [
        (1, "sphere"),
        (2, "cylinder"),
        (3, "sphere"),
        (4, "box"),
    ]
    assert prints[0].disc == pytest.approx((10.0, 0.0, 3.0))
    assert prints[0].polygon.contains(Point(10.0, 0.0).buffer(2.999, quad_segs=64))
    assert prints[2].polygon.equals(Point(30.0, 0.0))
    assert prints[3].polygon.equals(shapely.box(40.0, 0.0, 42.0, 3.0))
    with pytest.raises(PlanError, match="z_high_m"):
        footprints(obstacles, 13.0, 8.0)


def test_swarm_radius_is_the_larger_of_spread_and_formation():
    assert swarm_radius_m(1, DELTA_M) == 0.0
    assert swarm_radius_m(2, DELTA_M) == pytest.approx(DELTA_M / math.sqrt(3.0))
    assert swarm_radius_m(3, DELTA_M) == pytest.approx(DELTA_M / math.sqrt(3.0))
    seven = math.sqrt(7 * math.sqrt(3.0) / 2.0 / math.pi) * DELTA_M
    assert swarm_radius_m(7, DELTA_M) == pytest.approx(seven)  # 1.39 delta: covers the hexagon
    assert swarm_radius_m(7, DELTA_M) > DELTA_M
    # Case IV's start: the agent at (6, -20.5) is 15.3 m from the centre.
    assert swarm_radius_m(3, DELTA_M, CASE4_AGENTS) == pytest.approx(15.345, abs=1e-3)
    # Altitude does not count: the spread is horizontal.
    tall = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 100.0]])
    assert swarm_radius_m(2, 1.0, tall) == pytest.approx(1.0 / math.sqrt(3.0))
    with pytest.raises(PlanError, match="n_agents"):
        swarm_radius_m(0, DELTA_M)


# -- goals that cannot be reached, starts near obstacles, fences -----------------------------


def test_goal_within_the_clearance_of_an_obstacle_is_refused():
    box = Box([97.0, 2.0, 0.0], [99.0, 4.0, 20.0])  # sqrt(5) m from the goal
    obstacles = ObstacleSet((Sphere([0.0, 50.0, 10.0], 1.0), box))
    for call in (
        lambda: blocking_reason(START, GOAL, obstacles, clearance_m=5.0, field_reach_m=DELTA_M),
        lambda: plan_path(START, GOAL, obstacles, clearance_m=5.0),
    ):
        with pytest.raises(PlanError, match=r"obstacle 1 \(box\) \(2.2 m away\)") as e:
            call()
        assert "goal (100.0, 0.0) cannot be reached clear of the obstacles by 5.0 m" in str(e.value)
        assert "obstacle 0" not in str(e.value)


def test_start_within_the_clearance_first_moves_clear():
    obstacles = _wall()
    start = np.array([45.0, 0.0, 10.0])  # 3 m from the wall, inside the 5 m clearance
    plan = plan_path(start, GOAL, obstacles, clearance_m=CLEARANCE_M)
    first = plan.waypoints_enu_m[0]
    # Straight back west to the clearance (the graph's nodes sit 1 cm further out).
    assert 48.0 - CLEARANCE_M - 0.02 <= first[0] <= 48.0 - CLEARANCE_M
    assert first[1] == pytest.approx(0.0, abs=1e-9)
    _assert_clear(first, plan.waypoints_enu_m[1:], obstacles, CLEARANCE_M)
    np.testing.assert_allclose(plan.waypoints_enu_m[-1], GOAL)


def test_keep_out_zone_is_a_reason_and_is_avoided():
    zone = Polygon([(40.0, -10.0), (60.0, -10.0), (60.0, 10.0), (40.0, 10.0)])
    reason = blocking_reason(
        START, GOAL, ObstacleSet(), clearance_m=3.0, field_reach_m=DELTA_M, keep_out=[zone]
    )
    assert reason == "keep-out zone 0 is across the straight line (the field does not see fences)"
    plan = plan_path(START, GOAL, ObstacleSet(), clearance_m=3.0, keep_out=[zone])
    _assert_clear(START, plan.waypoints_enu_m, ObstacleSet(), 3.0, zones=[zone])
    assert plan.length_m <= _length(START, [[37.0, 13.0, 10], [63.0, 13.0, 10], GOAL])


def test_path_stays_inside_an_l_shaped_inclusion_zone():
    corners = [(-10, -10), (110, -10), (110, 10), (10, 10), (10, 110), (-10, 110)]
    fence = Polygon(corners)
    start, goal = np.array([100.0, 0.0, 10.0]), np.array([0.0, 100.0, 10.0])
    reason = blocking_reason(
        start, goal, ObstacleSet(), clearance_m=4.0, field_reach_m=DELTA_M, keep_in=fence
    )
    assert reason == "the straight line leaves the inclusion zone (4.0 m in)"
    plan = plan_path(start, goal, ObstacleSet(), clearance_m=4.0, keep_in=fence)
    # Round the inner corner (10, 10): every turning point is near it.
    turns = plan.waypoints_enu_m[:-1, :2]
    assert len(turns) >= 1
    assert np.all(np.linalg.norm(turns - [10.0, 10.0], axis=1) <= 1.04 * 4.0 + 0.02)
    inner = fence.exterior
    for leg in _legs(start, plan.waypoints_enu_m):
        assert fence.contains(leg)
        assert leg.distance(inner) >= 4.0 - ROUNDING_M
    assert plan.length_m <= 2 * math.hypot(90.0, 4.0) + 20.0
    with pytest.raises(PlanError, match="not inside the inclusion zone"):
        plan_path(start, [0.0, 108.0, 10.0], ObstacleSet(), clearance_m=4.0, keep_in=fence)


def test_altitude_goes_from_start_to_goal_along_the_path():
    goal = np.array([100.0, 0.0, 30.0])
    plan = plan_path(START, goal, _wall(), clearance_m=CLEARANCE_M, reason="replanned")
    assert plan.reason == "replanned"
    xy = np.vstack([START, plan.waypoints_enu_m])[:, :2]
    run = np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))
    np.testing.assert_allclose(plan.waypoints_enu_m[:, 2], 10.0 + 20.0 * run / run[-1])
    np.testing.assert_allclose(plan.waypoints_enu_m[-1], goal)


def test_start_at_the_goal_is_a_path_of_one_point():
    plan = plan_path(GOAL, GOAL, _wall(), clearance_m=CLEARANCE_M)
    np.testing.assert_allclose(plan.waypoints_enu_m, [GOAL])
    assert plan.length_m == 0.0


def test_point_threat_on_the_line_blocks_a_plan_even_without_clearance():
    point = ObstacleSet((Sphere([50.0, 0.0, 10.0]),))
    plan = plan_path(START, GOAL, point, clearance_m=0.0)
    assert plan.reason.startswith("obstacle 0 (sphere, 0 m across the line)")
    turns = plan.waypoints_enu_m[:-1, :2]
    assert len(turns) >= 1  # round the point, just off it
    assert np.all(np.linalg.norm(turns - [50.0, 0.0], axis=1) <= 0.011)
    assert np.all(np.abs(turns[:, 1]) > 0.0)
    plan = plan_path(START, GOAL, point, clearance_m=2.0)
    _assert_clear(START, plan.waypoints_enu_m, point, 2.0)


# -- property: a returned path keeps the clearance -----------------------------------------


_box = st.tuples(
    st.floats(10.0, 90.0), st.floats(-40.0, 40.0), st.floats(1.0, 30.0), st.floats(1.0, 30.0)
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    boxes=st.lists(_box, min_size=1, max_size=6),
    start=st.tuples(st.floats(-20.0, 0.0), st.floats(-50.0, 50.0)),
    goal=st.tuples(st.floats(100.0, 120.0), st.floats(-50.0, 50.0)),
    clearance=st.floats(0.5, 8.0),
)
def test_returned_paths_keep_the_clearance(boxes, start, goal, clearance):
    obstacles = ObstacleSet(tuple(Box([x, y, 0.0], [x + w, y + h, 20.0]) for x, y, w, h in boxes))
    s, g = np.array([*start, 10.0]), np.array([*goal, 10.0])
    for p in (s, g):
        assume(all(_gap_m(Point(p[:2]), b) > clearance + 0.1 for b in obstacles.shapes))
    try:
        plan = plan_path(s, g, obstacles, clearance_m=clearance)
    except PlanError as e:
        message = str(e)
        plan = None
    if plan is None:
        assert "no way to the goal" in message
        return
    np.testing.assert_allclose(plan.waypoints_enu_m[-1], g)
    _assert_clear(s, plan.waypoints_enu_m, obstacles, clearance)
    assert plan.length_m >= float(np.linalg.norm(g - s)) - 1e-9
