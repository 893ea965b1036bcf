"""The fence as ArduPilot keeps it: settings, zones, what is inside, what is refused and why."""

import copy
import math

import numpy as np
import pytest
from shapely.geometry import Point

from gcs.errors import GcsError
from gcs.fence import (
    ALT_MAX,
    ALT_MIN,
    CIRCLE,
    POLYGON,
    CircleZone,
    CircleZoneEnu,
    Fence,
    FenceError,
    PolygonZone,
    PolygonZoneEnu,
)
from gcs.geofence import Geofence
from swarm_core import Box, Cylinder, ObstacleSet, Sphere
from swarm_mavlink.geo import Home, enu_to_geodetic

HOME = Home()


def square_enu(half_m, *, inclusion=True, centre=(0.0, 0.0)):
    e, n = centre
    return PolygonZoneEnu(
        (
            (e - half_m, n - half_m),
            (e + half_m, n - half_m),
            (e + half_m, n + half_m),
            (e - half_m, n + half_m),
        ),
        inclusion=inclusion,
    )


def geodetic(zone_enu):
    """The same polygon with its vertices in lat/lon about HOME."""
    en = np.array(zone_enu.vertices_en_m)
    lat, lon, _ = enu_to_geodetic(np.column_stack([en, np.zeros(len(en))]), HOME)
    return PolygonZone(tuple(zip(lat.tolist(), lon.tolist(), strict=True)), zone_enu.inclusion)


# -- the legacy fences, answer for answer ----------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new"),
    [
        (Geofence(radius_m=100.0, max_alt_m=50.0), Fence.cylinder(100.0, 50.0)),
        (Geofence(radius_m=80.0, max_alt_m=30.0, min_alt_m=2.0), Fence.cylinder(80.0, 30.0, 2.0)),
        (
            Geofence(shape="box", half_east_m=10.0, half_north_m=20.0, max_alt_m=50.0),
            Fence.box(10.0, 20.0, 50.0),
        ),
    ],
)
def test_legacy_cylinder_and_box_answer_as_the_old_geofence(old, new):
    rng = np.random.default_rng(17)
    reach = old.radius_m if old.shape == "cylinder" else max(old.half_east_m, old.half_north_m)
    low, high = [-1.5 * reach, -1.5 * reach, -30.0], [1.5 * reach, 1.5 * reach, old.max_alt_m + 30]
    points = rng.uniform(low, high, size=(4000, 3))
    frame = new.in_frame(HOME)
    expected = old.inside(points)
    assert 0.1 < expected.mean() < 0.9  # both answers occur
    np.testing.assert_array_equal(frame.inside(points), expected)
    for p in points[:200]:
        refused_old = refused_new = False
        try:
            old.check_goal(p)
        except GcsError:
            refused_old = True
        try:
            frame.check_goal(p)
        except FenceError:
            refused_new = True
        assert refused_new == refused_old


def test_cylinder_and_box_contain_what_they_should():
    c = Fence.cylinder(100.0, 50.0).in_frame(HOME)
    points = [
        [0.0, 0.0, 10.0],
        [70.0, 70.0, 10.0],  # 99 m out
        [71.0, 71.0, 10.0],  # 100.4 m out
        [0.0, 0.0, 51.0],  # too high
        [0.0, 0.0, -0.05],  # a landed vehicle a few cm under home's estimate
        [0.0, 0.0, -11.0],  # below FENCE_ALT_MIN's default
        [100.0, 0.0, 50.0],  # on the boundary: inside, as ArduPilot accepts a destination there
    ]
    np.testing.assert_array_equal(c.inside(points), [True, True, False, False, True, False, True])
    b = Fence.box(10.0, 20.0, 50.0).in_frame(HOME)
    np.testing.assert_array_equal(
        b.inside([[9.0, 19.0, 1.0], [11.0, 0.0, 1.0], [0.0, 21.0, 1.0], [10.0, 20.0, 1.0]]),
        [True, False, False, True],
    )
    assert "-10 to 50 m up" in b.describe()


def test_goals_and_obstacles_outside_are_refused_by_name():
    frame = Fence.cylinder(100.0, 120.0).in_frame(HOME)
    frame.check_goal([10.0, 10.0, 10.0])
    with pytest.raises(FenceError, match=r"goal \[200.0, 0.0, 10.0\].*outside.*FENCE_RADIUS"):
        frame.check_goal([200.0, 0.0, 10.0])
    with pytest.raises(FenceError, match=r"obstacle 0 \(sphere\).*outside"):
        frame.check_obstacles(ObstacleSet((Sphere(centre_enu_m=(150.0, 0.0, 5.0), radius_m=2.0),)))
    with pytest.raises(FenceError, match=r"obstacle 1 \(box\) lies above"):
        frame.check_obstacles(
            ObstacleSet(
                (
                    Cylinder(centre_en_m=(0.0, 50.0), radius_m=3.0, z_min_m=0.0, z_max_m=500.0),
                    Box(min_enu_m=(0.0, 0.0, 130.0), max_enu_m=(5.0, 5.0, 140.0)),
                )
            )
        )
    # a mast through the ceiling is inside; a sphere whose footprint just fits is inside
    frame.check_obstacles(
        ObstacleSet(
            (
                Cylinder(centre_en_m=(0.0, 50.0), radius_m=3.0, z_min_m=0.0, z_max_m=500.0),
                Sphere(centre_enu_m=(97.0, 0.0, 5.0), radius_m=2.9),
            )
        )
    )


# -- settings ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "named"),
    [
        ({"radius_m": 0.0}, "radius_m"),
        ({"radius_m": 1.0}, "radius_m: must exceed margin_m"),
        ({"alt_max_m": float("nan")}, "alt_max_m"),
        ({"alt_max_m": "100"}, "alt_max_m"),
        ({"alt_min_m": 130.0}, "alt_min_m: must be below alt_max_m"),
        ({"alt_min_m": 100.0}, "alt_min_m"),
        ({"alt_min_m": float("-inf")}, "alt_min_m"),
        ({"margin_m": -1.0}, "margin_m"),
        ({"margin_m": 60.0}, "margin_m: twice the margin"),
        ({"action": "smartrtl"}, "action"),
        ({"fence_type": 16}, "fence_type"),
        ({"fence_type": True}, "fence_type"),
        ({"enabled": 1}, "enabled"),
        ({"inclusion_union": "yes"}, "inclusion_union"),
        ({"zones": (square_enu(50.0),), "fence_type": ALT_MAX}, "POLYGON bit"),
        ({"zones": (CircleZoneEnu(0.0, 0.0, 1.5, inclusion=True),)}, r"zones\[0\].radius_m"),
        ({"zones": ("a circle",)}, r"zones\[0\]: not a zone"),
    ],
)
def test_bad_settings_are_refused_naming_the_field(kw, named):
    with pytest.raises(FenceError, match=named):
        Fence(**kw)


@pytest.mark.parametrize(
    ("build", "named"),
    [
        (lambda: PolygonZone(((-35.0, 149.0), (-35.1, 149.0)), True), "at least 3 distinct"),
        (lambda: PolygonZone(((-35.0, 149.0),) * 3, True), "at least 3 distinct"),
        (
            lambda: PolygonZone(
                ((-35.0, 149.0), (-35.1, 149.1), (-35.0, 149.1), (-35.1, 149.0)), True
            ),
            "self-intersecting",
        ),
        (lambda: PolygonZone(((-35.0, 149.0), (-35.1, math.nan), (-35.0, 149.1)), True), r"\[1\]"),
        (lambda: PolygonZone(((-95.0, 149.0), (-35.1, 149.0), (-35.0, 149.1)), True), "latitude"),
        (lambda: PolygonZone(((-35.0, 149.0, 3.0), (-35.1, 149.0), (-35.0, 149.1)), True), "pair"),
        (lambda: PolygonZone("abc", True), "vertices_deg"),
        (lambda: PolygonZoneEnu(((0, 0), (1, 1), (2, 2)), True), "self-intersecting"),
        (lambda: CircleZone(-35.0, 149.0, 0.0, True), "radius_m"),
        (lambda: CircleZone(-35.0, 200.0, 10.0, True), "longitude"),
        (lambda: CircleZone(-35.0, 149.0, 10.0, 1), "inclusion"),
        (lambda: CircleZoneEnu(math.inf, 0.0, 10.0, False), "east_m"),
    ],
)
def test_bad_zones_are_refused_naming_the_field(build, named):
    with pytest.raises(FenceError, match=named):
        build()


def test_fence_error_is_a_gcs_value_error():
    assert issubclass(FenceError, GcsError)
    assert issubclass(FenceError, ValueError)


# -- ArduPilot's semantics ---------------------------------------------------------------------


def test_exclusion_zones_and_the_default_floor():
    fence = Fence(
        zones=(
            square_enu(100.0),
            CircleZoneEnu(50.0, 0.0, 10.0, inclusion=False),
            square_enu(5.0, inclusion=False, centre=(-50.0, 0.0)),
        ),
        margin_m=0.0,
    )
    frame = fence.in_frame(HOME)
    points = [
        [0.0, 0.0, 10.0],
        [50.0, 5.0, 10.0],  # in the exclusion circle
        [50.0, 10.0, 10.0],  # on its edge: allowed
        [-50.0, 0.0, 10.0],  # in the exclusion square
        [-55.0, 0.0, 10.0],  # on its edge
        [0.0, 0.0, -50.0],  # ArduCopter's default FENCE_TYPE 7 has no floor
        [0.0, 150.0, 10.0],  # outside the inclusion square
    ]
    np.testing.assert_array_equal(
        frame.inside(points), [True, False, True, False, True, True, False]
    )
    assert frame.breach(points[0]) is None
    assert frame.breach(points[1]) == "inside exclusion circle zones[1]"
    assert frame.breach(points[3]) == "inside exclusion polygon zones[2]"
    assert frame.breach(points[6]) == "outside inclusion polygon zones[0]"
    assert frame.breach([0.0, 0.0, 101.0]) == "above FENCE_ALT_MAX 100 m at 101.0 m"
    floored = Fence(fence_type=ALT_MIN | ALT_MAX, alt_min_m=5.0, margin_m=0.0).in_frame(HOME)
    assert floored.breach([0.0, 0.0, 1.0]) == "below FENCE_ALT_MIN 5 m at 1.0 m"
    assert floored.keep_in is None


def test_inclusion_zones_intersect_unless_fence_options_asks_for_their_union():
    """AC_PolyFence_loader::breached: outside any inclusion zone is a breach, unless
    FENCE_OPTIONS bit 1 makes being inside one of them enough."""
    a, b = square_enu(20.0, centre=(-15.0, 0.0)), square_enu(20.0, centre=(15.0, 0.0))
    points = [[0.0, 0.0, 5.0], [-30.0, 0.0, 5.0], [30.0, 0.0, 5.0], [0.0, 30.0, 5.0]]
    both = Fence(zones=(a, b), margin_m=0.0).in_frame(HOME)
    np.testing.assert_array_equal(both.inside(points), [True, False, False, False])
    assert both.breach(points[1]) == "outside inclusion polygon zones[1]"
    either = Fence(zones=(a, b), margin_m=0.0, inclusion_union=True).in_frame(HOME)
    np.testing.assert_array_equal(either.inside(points), [True, True, True, False])
    assert "outside every inclusion zone (inclusion polygon zones[0]" in either.breach(points[3])
    assert math.isclose(either.keep_in.area, 70.0 * 40.0)
    assert math.isclose(both.keep_in.area, 10.0 * 40.0)
    # the FENCE_RADIUS circle is a fence of its own: it applies on top of the union
    small = Fence(zones=(a, b), radius_m=25.0, margin_m=0.0, inclusion_union=True).in_frame(HOME)
    assert small.breach([-30.0, 0.0, 5.0]).startswith("outside the FENCE_RADIUS circle (25 m")
    with pytest.raises(FenceError, match="allows nowhere"):
        Fence(zones=(square_enu(5.0, centre=(-50, 0)), square_enu(5.0, centre=(50, 0)))).in_frame(
            HOME
        )


def test_zones_in_lat_lon_and_in_the_mission_frame_agree():
    enu = PolygonZoneEnu(
        ((-80.0, -60.0), (90.0, -40.0), (20.0, 10.0), (70.0, 85.0), (-60.0, 70.0)), True
    )
    hole = CircleZoneEnu(-20.0, 30.0, 15.0, inclusion=False)
    lat, lon, _ = enu_to_geodetic(np.array([-20.0, 30.0, 0.0]), HOME)
    by_enu = Fence(zones=(enu, hole)).in_frame(HOME)
    by_deg = Fence(zones=(geodetic(enu), CircleZone(float(lat), float(lon), 15.0, False))).in_frame(
        HOME
    )
    rng = np.random.default_rng(3)
    points = np.column_stack([rng.uniform(-100, 100, (3000, 2)), np.full(3000, 10.0)])
    # away from the edges (a few mm of geodesy), the answers are the same
    edge = by_enu._hard[1].shape.boundary
    far = np.array(
        [
            edge.distance(Point(p[:2])) > 0.05
            and abs(math.hypot(p[0] + 20.0, p[1] - 30.0) - 15.0) > 0.05
            for p in points
        ]
    )
    np.testing.assert_array_equal(by_enu.inside(points)[far], by_deg.inside(points)[far])
    assert by_deg.keep_in.symmetric_difference(by_enu.keep_in).area < 1.0


def test_a_disabled_fence_lets_everything_through():
    frame = Fence(zones=(square_enu(10.0),), enabled=False).in_frame(HOME)
    assert frame.inside([[1e4, 0.0, 1e4]]).all()
    frame.check_path([[0, 0, 0], [1e4, 0, 1e4]])
    assert frame.keep_in is None
    assert frame.keep_out == []
    assert frame.describe() == "fence disabled"


# -- goals and paths, with the margin -----------------------------------------------------------


def test_goals_keep_the_margin_from_every_boundary():
    frame = Fence(
        zones=(CircleZoneEnu(50.0, 0.0, 10.0, inclusion=False),), radius_m=100.0
    ).in_frame(HOME)
    frame.check_goal([0.0, 97.0, 10.0])
    assert frame.inside([[0.0, 99.0, 10.0]]).all()  # inside the fence itself ...
    with pytest.raises(FenceError, match=r"outside the FENCE_RADIUS circle .* with its 2 m margin"):
        frame.check_goal([0.0, 99.0, 10.0])  # ... but within the margin of its edge
    with pytest.raises(
        FenceError, match="inside exclusion circle zones\\[0\\] with its 2 m margin"
    ):
        frame.check_goal([50.0, 11.0, 10.0])
    with pytest.raises(FenceError, match=r"above FENCE_ALT_MAX 100 m with its 2 m margin at 99\.0"):
        frame.check_goal([0.0, 0.0, 99.0])


def test_a_path_is_refused_at_the_first_leg_that_leaves_and_named():
    wall = PolygonZoneEnu(((20.0, -10.0), (30.0, -10.0), (30.0, 40.0), (20.0, 40.0)), False)
    frame = Fence(zones=(square_enu(100.0), wall)).in_frame(HOME)
    frame.check_path([[0.0, 0.0, 10.0], [0.0, 60.0, 10.0], [50.0, 60.0, 10.0], [50.0, 0.0, 10.0]])
    with pytest.raises(
        FenceError, match=r"^leg 2 \(from waypoint 1 to 2\) crosses exclusion polygon zones\[1\]"
    ):
        frame.check_path([[0.0, 0.0, 10.0], [0.0, 20.0, 10.0], [50.0, 20.0, 10.0]])
    # a leg passing 1 m from the wall keeps less than the 2 m margin
    with pytest.raises(
        FenceError, match=r"leg 1 .* crosses exclusion polygon zones\[1\] with its 2 m"
    ):
        frame.check_path([[10.0, 41.0, 10.0], [40.0, 41.0, 10.0]])
    Fence(zones=(square_enu(100.0), wall), margin_m=0.0).in_frame(HOME).check_path(
        [[10.0, 41.0, 10.0], [40.0, 41.0, 10.0]]
    )
    with pytest.raises(
        FenceError, match=r"waypoint 1 \[0.0, 120.0, 10.0\] .* outside inclusion polygon"
    ):
        frame.check_path([[0.0, 0.0, 10.0], [0.0, 120.0, 10.0]])
    with pytest.raises(FenceError, match=r"waypoint 0 .* above FENCE_ALT_MAX"):
        frame.check_path([[0.0, 0.0, 150.0]])


def test_a_swarm_held_near_an_edge_may_be_sent_back_inwards():
    frame = Fence(zones=(CircleZoneEnu(0.0, 50.0, 10.0, inclusion=False),), radius_m=100.0)
    frame = frame.in_frame(HOME)
    near_edge = [0.0, 99.0, 10.0]  # inside the fence, within its 2 m margin
    with pytest.raises(FenceError, match="waypoint 0"):
        frame.check_path([near_edge, [0.0, 80.0, 10.0]])
    frame.check_path([[0.0, 80.0, 10.0], [30.0, 80.0, 10.0]], start_enu_m=near_edge)
    with pytest.raises(FenceError, match=r"^the start \[0.0, 101.0, 10.0\] .* outside the fence"):
        frame.check_path([[0.0, 80.0, 10.0]], start_enu_m=[0.0, 101.0, 10.0])
    with pytest.raises(
        FenceError, match=r"^leg 0 \(from the start to waypoint 0\) crosses exclusion circle zones"
    ):
        frame.check_path([[0.0, 30.0, 10.0]], start_enu_m=[0.0, 70.0, 10.0])


def test_a_leg_between_two_inside_points_may_still_leave_a_concave_zone():
    u_shape = PolygonZoneEnu(
        (
            (-50.0, -50.0),
            (50.0, -50.0),
            (50.0, 50.0),
            (20.0, 50.0),
            (20.0, -20.0),
            (-20.0, -20.0),
            (-20.0, 50.0),
            (-50.0, 50.0),
        ),
        True,
    )
    frame = Fence(zones=(u_shape,), margin_m=1.0).in_frame(HOME)
    a, b = [-35.0, 40.0, 10.0], [35.0, 40.0, 10.0]
    assert frame.inside([a, b]).all()
    with pytest.raises(
        FenceError, match=r"leg 1 \(from waypoint 0 to 1\) leaves inclusion polygon zones\[0\]"
    ):
        frame.check_path([a, b])
    frame.check_path([a, [-35.0, -35.0, 10.0], [35.0, -35.0, 10.0], b])
    union = Fence(zones=(u_shape, square_enu(25.0, centre=(0.0, 40.0))), inclusion_union=True)
    union.in_frame(HOME).check_path([a, b])  # the square bridges the gap
    with pytest.raises(FenceError, match="leaves the union of the inclusion zones"):
        union.in_frame(HOME).check_path([[-35.0, 10.0, 10.0], [35.0, 10.0, 10.0]])


def test_keep_in_and_keep_out_stay_on_the_safe_side_of_circles():
    frame = Fence(
        zones=(CircleZoneEnu(40.0, 0.0, 10.0, False),), radius_m=100.0, margin_m=2.0
    ).in_frame(HOME)
    keep_in, (keep_out,) = frame.keep_in, frame.keep_out
    # keep-in: inscribed in the 98 m circle (100 m less the margin), and nearly all of it
    corners = np.array(keep_in.exterior.coords)
    assert np.hypot(corners[:, 0], corners[:, 1]).max() <= 98.0 + 1e-9
    assert 0.99 * math.pi * 98.0**2 < keep_in.area < math.pi * 98.0**2
    # keep-out: the whole 12 m circle (10 m plus the margin) lies inside its polygon
    angles = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    ring = np.column_stack([40.0 + 12.0 * np.cos(angles), 12.0 * np.sin(angles)])
    assert all(keep_out.buffer(1e-9).covers(Point(p)) for p in ring)
    assert Fence(fence_type=ALT_MAX).in_frame(HOME).keep_in is None
    with pytest.raises(FenceError, match="zones\\[0\\] is too narrow"):
        Fence(zones=(PolygonZoneEnu(((0, 0), (100, 0), (100, 3), (0, 3)), True),)).in_frame(HOME)


def test_obstacles_in_exclusion_zones_or_through_the_ceiling_are_inside():
    frame = Fence(
        zones=(square_enu(50.0), CircleZoneEnu(0.0, 30.0, 10.0, False)), margin_m=0.0
    ).in_frame(HOME)
    frame.check_obstacles(
        ObstacleSet(
            (
                Sphere(centre_enu_m=(0.0, 30.0, 5.0), radius_m=4.0),
                Box(min_enu_m=(-49.0, -49.0, 0.0), max_enu_m=(49.0, -40.0, 300.0)),
            )
        )
    )
    with pytest.raises(
        FenceError, match=r"obstacle 0 \(box\) lies outside inclusion polygon zones\[0\]"
    ):
        frame.check_obstacles(
            ObstacleSet((Box(min_enu_m=(40.0, 0.0, 0.0), max_enu_m=(60.0, 5.0, 9.0)),))
        )


# -- records and parameters -----------------------------------------------------------------


def full_fence():
    return Fence(
        zones=(
            geodetic(square_enu(120.0)),
            CircleZone(-35.3630, 149.1660, 15.0, False),
            square_enu(10.0, inclusion=False, centre=(-40.0, -40.0)),
            CircleZoneEnu(0.0, 0.0, 110.0, True),
        ),
        fence_type=ALT_MAX | CIRCLE | POLYGON | ALT_MIN,
        alt_max_m=60.0,
        alt_min_m=-5.0,
        radius_m=150.0,
        margin_m=3.0,
        action="rtl",
        inclusion_union=True,
    )


def test_the_record_round_trips_and_is_json():
    import json

    fence = full_fence()
    record = json.loads(json.dumps(fence.to_record()))
    assert record["type"] == ["alt_max", "circle", "polygon", "alt_min"]
    assert record["zones"][2]["frame"] == "enu"
    assert Fence.from_record(record) == fence
    assert Fence.from_record({}) == Fence()
    assert Fence.from_record({"type": 5}).fence_type == ALT_MAX | POLYGON


def test_params_round_trip_and_unsupported_ones_are_named():
    fence = full_fence()
    assert Fence.from_params(fence.to_params(), fence.zones) == fence
    assert Fence.from_params({"FENCE_TYPE": 3, "FENCE_RADIUS": 80}).radius_m == 80.0
    assert Fence.from_params({"FENCE_ACTION": 4}).action == "hold"
    with pytest.raises(FenceError, match="FENCE_ACTION: 3 is not supported"):
        Fence.from_params({"FENCE_ACTION": 3})
    with pytest.raises(FenceError, match="unknown fence parameters \\['FENCE_RADUIS'\\]"):
        Fence.from_params({"FENCE_RADUIS": 80})
    with pytest.raises(FenceError, match="FENCE_TYPE: must be a whole number"):
        Fence.from_params({"FENCE_TYPE": 2.5})


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (lambda r: r.update(radius=5), r"unknown fence keys \['radius'\]"),
        (lambda r: r.update(type=["alt_max", "cylinder"]), r"type\[1\]: must be one of"),
        (lambda r: r.update(type="circle"), "type: must be a list"),
        (lambda r: r.update(type=99), "type: must be a FENCE_TYPE bitmask"),
        (lambda r: r.update(zones={}), "zones: must be a list"),
        (
            lambda r: r["zones"][0].update(vertices_deg=r["zones"][0]["vertices_deg"][:2]),
            r"zones\[0\]\.vertices_deg: a polygon needs",
        ),
        (lambda r: r["zones"][1].update(radius_m=-1), r"zones\[1\]\.radius_m: must be > 0"),
        (lambda r: r["zones"][1].pop("inclusion"), r"zones\[1\]: missing \['inclusion'\]"),
        (lambda r: r["zones"][2].update(lat_deg=1.0), r"zones\[2\]: unknown keys \['lat_deg'\]"),
        (lambda r: r["zones"][2].update(frame="ned"), r"zones\[2\]\.frame"),
        (lambda r: r["zones"][3].update(kind="ellipse"), r"zones\[3\]\.kind"),
        (
            lambda r: r["zones"][2]["vertices_en_m"][1].append(0.0),
            r"zones\[2\]\.vertices_en_m\[1\]",
        ),
        (lambda r: r["zones"].append("circle"), r"zones\[4\]: must be an object"),
        (
            lambda r: r["zones"][3].update(radius_m=2.0),
            r"zones\[3\]\.radius_m: an inclusion circle",
        ),
        (lambda r: r.update(alt_min_m=70), "alt_min_m: must be below alt_max_m"),
        (lambda r: r.update(action=None), "action"),
    ],
)
def test_bad_records_are_refused_by_path_and_left_untouched(edit, named):
    record = full_fence().to_record()
    edit(record)
    before = copy.deepcopy(record)
    with pytest.raises(FenceError, match=named):
        Fence.from_record(record)
    assert record == before
    with pytest.raises(FenceError, match="must be an object"):
        Fence.from_record([record])


def test_with_zones_sets_the_polygon_bit_and_describe_names_everything():
    fence = Fence(fence_type=ALT_MAX).with_zones((square_enu(30.0),))
    assert fence.fence_type == ALT_MAX | POLYGON
    text = full_fence().describe()
    assert "circle of radius 150 m about home" in text
    assert "inclusion polygon zones[0] or exclusion circle zones[1]" in text
    assert "-5 to 60 m up" in text
    assert "margin 3 m" in text
    assert "on breach rtl" in text
    frame = Fence.cylinder(50.0, 20.0).in_frame(HOME)
    lla = frame.to_geodetic([[0.0, 0.0, 12.0]])
    np.testing.assert_allclose(lla[0], [HOME.lat_deg, HOME.lon_deg, 12.0])
