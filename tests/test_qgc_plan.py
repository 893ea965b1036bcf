"""QGroundControl .plan files: what is read, what is refused and named, and the way back."""

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from gcs.errors import GcsError
from gcs.fence import ALT_MAX, CIRCLE, POLYGON, CircleZone, Fence, PolygonZone, PolygonZoneEnu
from gcs.qgc_plan import PlanError, PlanWaypoint, RallyPoint, read_plan, write_plan
from swarm_mavlink.geo import Home

DATA = Path(__file__).parent / "data"
SURVEY = DATA / "survey_fence.plan"
HOME = Home(-35.363261, 149.16523, 584.0)  # the plans' plannedHomePosition


def survey():
    return json.loads(SURVEY.read_text())


def simple(command, params, frame=3):
    return {
        "autoContinue": True,
        "command": command,
        "doJumpId": 9,
        "frame": frame,
        "params": params,
        "type": "SimpleItem",
    }


def test_the_hand_written_survey_plan_is_read_whole():
    plan = read_plan(SURVEY)
    assert plan.home == HOME
    assert plan.takeoff_alt_m == 20.0
    assert plan.cruise_speed_mps == 3.0  # hoverSpeed: QGC's default speed for multirotors
    assert plan.on_arrival == "rtl"
    assert plan.waypoints == (
        PlanWaypoint(-35.3625, 149.1645, 20.0, None, 0.0),
        PlanWaypoint(-35.3625, 149.1660, 25.0, 4.0, 0.0),  # after DO_CHANGE_SPEED 4 m/s
        PlanWaypoint(-35.3640, 149.1660, 25.0, 4.0, 10.0),  # NAV_LOITER_TIME 10 s, frame 6
        PlanWaypoint(-35.3640, 149.1645, 20.0, 4.0, 0.0),  # AMSL 604 m, home at 584 m
    )
    assert plan.rally == (
        RallyPoint(-35.3630, 149.1640, 15.0),
        RallyPoint(-35.3645, 149.1665, 15.0),
    )
    inclusion, exclusion = plan.fence.zones
    assert isinstance(inclusion, PolygonZone)
    assert inclusion.inclusion
    assert len(inclusion.vertices_deg) == 4
    assert exclusion == CircleZone(-35.3633, 149.1675, 30.0, inclusion=False)
    assert plan.fence.fence_type & POLYGON
    # the path from home, the waypoints and the rally points all keep inside its fence
    frame = plan.fence.in_frame(HOME)
    enu = plan.positions_enu_m(HOME)
    np.testing.assert_allclose(enu[:, 2], [20.0, 25.0, 25.0, 20.0])
    assert 130.0 < np.hypot(*(enu[1, :2] - enu[0, :2])) < 140.0  # 0.0015 deg of longitude
    frame.check_path(np.vstack([[0.0, 0.0, 20.0], enu]))
    rally = [PlanWaypoint(p.lat_deg, p.lon_deg, p.alt_m).position_enu_m(HOME) for p in plan.rally]
    assert frame.inside(rally).all()
    # text and the parsed object read the same
    assert read_plan(SURVEY.read_text()) == plan
    assert read_plan(survey()) == plan


def test_a_complex_item_is_refused_by_name():
    with pytest.raises(
        PlanError, match=r"^mission item 1: a ComplexItem \(survey\) is not supported"
    ):
        read_plan(DATA / "survey_complex.plan")


def test_an_unsupported_command_is_named_with_its_number():
    plan = survey()
    plan["mission"]["items"].insert(4, simple(183, [9, 1500, 0, 0, 0, 0, 0], frame=2))
    with pytest.raises(
        PlanError, match=r"^mission item 4: MAV_CMD_DO_SET_SERVO \(183\) is not supported$"
    ):
        read_plan(plan)


def item(i):
    return lambda p: p["mission"]["items"][i]


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (lambda p: p.update(fileType="Mission"), "fileType: must be 'Plan'"),
        (lambda p: p.update(version=2), r"the plan.version: 2 is not supported"),
        (lambda p: p.pop("mission"), "the plan: missing key 'mission'"),
        (lambda p: p["mission"].update(version=1), "mission.version"),
        (lambda p: p["mission"]["plannedHomePosition"].pop(), "mission.plannedHomePosition"),
        (
            lambda p: p["mission"]["plannedHomePosition"].__setitem__(0, None),
            r"plannedHomePosition\[0\]",
        ),
        (lambda p: p["mission"]["plannedHomePosition"].__setitem__(0, 91.0), "plannedHomePosition"),
        (lambda p: p["mission"].pop("hoverSpeed"), "mission: missing key 'hoverSpeed'"),
        (lambda p: p["mission"].update(hoverSpeed=0), "mission.hoverSpeed: must be > 0"),
        (lambda p: p["mission"].update(items={}), "mission.items: must be a list"),
        (lambda p: item(1)(p).update(type="Waypoint"), r"mission item 1\.type"),
        (
            lambda p: p["mission"]["items"].insert(2, simple(177, [1, 3, 0, 0, 0, 0, 0], 2)),
            r"mission item 2: MAV_CMD_DO_JUMP \(177\) is not supported",
        ),
        (
            lambda p: p["mission"]["items"].insert(1, simple(31999, [0] * 7)),
            r"mission item 1: an unknown command \(31999\) is not supported",
        ),
        (
            lambda p: item(1)(p).update(frame=10),
            r"mission item 1: MAV_CMD_NAV_WAYPOINT \(16\) in frame "
            r"MAV_FRAME_GLOBAL_TERRAIN_ALT \(10\)",
        ),
        (lambda p: item(1)(p).update(frame=1), r"MAV_FRAME_LOCAL_NED \(1\) is not supported"),
        (
            lambda p: item(1)(p)["params"].pop(),
            r"mission item 1\.params: must hold 7 values, got 6",
        ),
        (
            lambda p: item(1)(p)["params"].__setitem__(4, None),
            r"mission item 1\.params\[4\] \(latitude\): must be a finite number, got null",
        ),
        (lambda p: item(1)(p)["params"].__setitem__(6, "20"), r"mission item 1\.params\[6\]"),
        (
            lambda p: item(1)(p)["params"].__setitem__(0, -3),
            r"params\[0\] \(hold time\): must be >= 0",
        ),
        (lambda p: item(3)(p)["params"].__setitem__(4, 95.0), "mission item 3: no such place"),
        (
            lambda p: item(3)(p).update(params=[0, 0, 0, None, 0, 0, 25]),
            "mission item 3: .* at latitude 0, longitude 0",
        ),
        (lambda p: item(1)(p).update(autoContinue=False), "autoContinue false"),
        (lambda p: item(1)(p).pop("autoContinue"), "mission item 1: missing key 'autoContinue'"),
        (
            lambda p: p["mission"]["items"].append(
                simple(16, [0, 0, 0, None, -35.363, 149.165, 20])
            ),
            r"mission item 7: MAV_CMD_NAV_WAYPOINT \(16\) after "
            r"MAV_CMD_NAV_RETURN_TO_LAUNCH \(20\)",
        ),
        (
            lambda p: p["mission"]["items"].insert(2, copy.deepcopy(item(0)(p))),
            r"mission item 2: MAV_CMD_NAV_TAKEOFF \(22\) after the start",
        ),
        (lambda p: item(0)(p)["params"].__setitem__(6, 0), "altitude must be above home"),
        (lambda p: item(2)(p)["params"].__setitem__(0, 2), "speed type 2 .* not supported"),
        (
            lambda p: item(2)(p)["params"].__setitem__(1, 0),
            r"params\[1\] \(speed\): must be > 0, -1 or -2",
        ),
        (
            lambda p: p["mission"].update(items=[item(0)(p), item(6)(p)]),
            "mission.items: no waypoint",
        ),
        (lambda p: p["geoFence"].update(version=1), r"geoFence.version: 1 is not supported"),
        (lambda p: p["geoFence"].update(breachReturn=[-35.36, 149.16, 30]), "breachReturn"),
        (
            lambda p: p["geoFence"]["polygons"][0].update(
                polygon=[[-35.36, 149.16], [-35.37, 149.16]]
            ),
            r"geoFence.polygons\[0\]: vertices_deg: a polygon needs at least 3",
        ),
        (
            lambda p: p["geoFence"]["polygons"][0].update(
                polygon=[
                    [-35.3610, 149.1625],
                    [-35.3655, 149.1680],
                    [-35.3610, 149.1680],
                    [-35.3655, 149.1625],
                ]
            ),
            r"geoFence.polygons\[0\]: vertices_deg: the polygon is self-intersecting",
        ),
        (
            lambda p: p["geoFence"]["polygons"][0].pop("inclusion"),
            r"geoFence.polygons\[0\]: missing key 'inclusion'",
        ),
        (
            lambda p: p["geoFence"]["circles"][0]["circle"].update(radius=-5),
            r"geoFence.circles\[0\]: radius_m: must be > 0",
        ),
        (
            lambda p: p["geoFence"]["circles"][0].update(version=2),
            r"geoFence.circles\[0\]: version 2 and homeCentered false disagree",
        ),
        (
            lambda p: p["geoFence"]["circles"][0]["circle"].update(center=[-35.36]),
            r"geoFence.circles\[0\].circle.center: must be \[latitude, longitude\]",
        ),
        (
            lambda p: p["geoFence"]["circles"][0].update(
                inclusion=True, circle={"center": [-35.3633, 149.1675], "radius": 1.5}
            ),
            r"geoFence: zones\[1\].radius_m: an inclusion circle must be wider than margin_m",
        ),
        (lambda p: p["rallyPoints"].update(version=1), "rallyPoints.version"),
        (
            lambda p: p["rallyPoints"]["points"][1].pop(),
            r"rallyPoints.points\[1\]: must be \[latitude",
        ),
        (
            lambda p: p["rallyPoints"].update(
                version=3, points=[{"coordinate": [-35.36, 149.16, 5], "frame": 10}]
            ),
            r"rallyPoints.points\[0\]: frame MAV_FRAME_GLOBAL_TERRAIN_ALT \(10\) is not supported",
        ),
    ],
)
def test_each_refusal_names_what_is_wrong_and_changes_nothing(edit, named):
    plan = survey()
    edit(plan)
    before = copy.deepcopy(plan)
    with pytest.raises(PlanError, match=named):
        read_plan(plan)
    assert plan == before


def test_the_geofence_exclusion_circle_blocking_the_path_is_found():
    """The fence from the file refuses a path through its exclusion circle, by leg."""
    plan = read_plan(SURVEY)
    frame = plan.fence.in_frame(HOME)
    centre = PlanWaypoint(-35.3633, 149.1675, 20.0).position_enu_m(HOME)
    north = np.array([0.0, 60.0, 0.0])
    with pytest.raises(
        GcsError, match=r"leg 1 \(from waypoint 0 to 1\) crosses exclusion circle zones\[1\]"
    ):
        frame.check_path([centre - north, centre + north])


def test_bad_json_and_unreadable_files_are_named(tmp_path):
    with pytest.raises(PlanError, match="not valid JSON"):
        read_plan('{"fileType": "Plan", ')
    text = SURVEY.read_text().replace('"hoverSpeed": 3', '"hoverSpeed": NaN')
    with pytest.raises(PlanError, match="NaN is not a JSON number"):
        read_plan(text)
    with pytest.raises(PlanError, match="cannot read the plan file"):
        read_plan(tmp_path / "missing.plan")
    (tmp_path / "list.plan").write_text("[]")
    with pytest.raises(PlanError, match="the plan: must be an object"):
        read_plan(tmp_path / "list.plan")
    assert issubclass(PlanError, ValueError)
    assert issubclass(PlanError, GcsError)


def test_land_with_a_position_a_home_centred_circle_and_amsl_rally_points():
    plan = survey()
    items = plan["mission"]["items"]
    items[6] = simple(21, [0, 0, 0, None, -35.3632, 149.1650, 0])
    items[0]["frame"], items[0]["params"][6] = 0, 609.0  # takeoff in AMSL: 25 m above home
    plan["geoFence"]["circles"].append(
        {
            "circle": {"center": [0, 0], "radius": 250},
            "homeCentered": True,
            "inclusion": True,
            "version": 2,
        }
    )
    plan["rallyPoints"] = {
        "points": [
            {"coordinate": [-35.363, 149.164, 600], "frame": 0},
            {"coordinate": [-35.363, 149.164, 12], "frame": 3},
        ],
        "version": 3,
    }
    out = read_plan(plan, base_fence=Fence(fence_type=ALT_MAX, alt_max_m=60.0, margin_m=3.0))
    assert out.on_arrival == "land"
    assert out.waypoints[-1] == PlanWaypoint(-35.3632, 149.1650, 20.0, 4.0)  # flown to, then land
    assert out.takeoff_alt_m == 25.0
    assert out.fence.fence_type == ALT_MAX | CIRCLE | POLYGON
    assert out.fence.radius_m == 250.0
    assert (out.fence.alt_max_m, out.fence.margin_m) == (60.0, 3.0)  # the limits are parameters
    assert out.rally == (RallyPoint(-35.363, 149.164, 16.0), RallyPoint(-35.363, 149.164, 12.0))
    # DO_CHANGE_SPEED -2 goes back to the default speed; -1 changes nothing
    plan = survey()
    plan["mission"]["items"].insert(4, simple(178, [1, -2, -1, 0, 0, 0, 0], frame=2))
    plan["mission"]["items"].insert(3, simple(178, [1, -1, -1, 0, 0, 0, 0], frame=2))
    speeds = [w.speed_mps for w in read_plan(plan).waypoints]
    assert speeds == [None, 4.0, None, None]


@pytest.mark.parametrize("on_arrival", ["hold", "land", "rtl"])
def test_write_plan_round_trips_through_read_plan_exactly(on_arrival):
    waypoints = (
        PlanWaypoint(-35.3625, 149.1645, 20.0),
        PlanWaypoint(-35.3625, 149.1660, 25.0, 4.0),
        PlanWaypoint(-35.3640, 149.1660, 25.0, 4.0, 10.0),
        PlanWaypoint(-35.3640, 149.1645, 18.5, None, 2.5),
        PlanWaypoint(-35.3630, 149.1650, 30.0, 1.5),
    )
    fence = read_plan(SURVEY).fence
    rally = (RallyPoint(-35.3630, 149.1640, 15.0),)
    doc = write_plan(
        waypoints,
        home=HOME,
        fence=fence,
        rally=rally,
        cruise_speed_mps=2.5,
        on_arrival=on_arrival,
        takeoff_alt_m=12.0,
    )
    text = json.dumps(doc, indent=4, allow_nan=False)  # valid JSON: no NaN anywhere
    back = read_plan(text, base_fence=fence)
    assert back.waypoints == waypoints
    assert back.on_arrival == on_arrival
    assert back.fence == fence
    assert back.rally == rally
    assert back.home == HOME
    assert back.cruise_speed_mps == 2.5
    assert back.takeoff_alt_m == 12.0
    assert doc["mission"]["items"][0]["command"] == 22
    assert [i["doJumpId"] for i in doc["mission"]["items"]] == list(
        range(1, len(doc["mission"]["items"]) + 1)
    )
    # and writing what was read gives the same document
    again = write_plan(
        back.waypoints,
        home=back.home,
        fence=back.fence,
        rally=back.rally,
        cruise_speed_mps=back.cruise_speed_mps,
        on_arrival=back.on_arrival,
        takeoff_alt_m=back.takeoff_alt_m,
    )
    assert again == doc


def test_a_flown_path_in_the_mission_frame_is_exported_with_its_zones():
    home = Home()
    path_enu = np.array([[0.0, 0.0, 10.0], [40.0, 0.0, 10.0], [40.0, 60.0, 15.0]])
    waypoints = [PlanWaypoint.from_enu(p, home, speed_mps=2.0) for p in path_enu]
    square = PolygonZoneEnu(
        ((-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)), True
    )
    doc = write_plan(waypoints, home=home, fence=Fence(zones=(square,)))
    back = read_plan(doc)
    np.testing.assert_allclose(back.positions_enu_m(home), path_enu, atol=1e-6)
    assert back.takeoff_alt_m == 10.0  # the first waypoint's altitude by default
    (zone,) = back.fence.zones
    assert isinstance(zone, PolygonZone)
    corners = Fence(zones=(zone,)).in_frame(home).keep_in.buffer(2.0, join_style="mitre").bounds
    np.testing.assert_allclose(corners, (-100.0, -100.0, 100.0, 100.0), atol=1e-3)


@pytest.mark.parametrize(
    ("kw", "named"),
    [
        ({"waypoints": []}, "no waypoints"),
        ({"on_arrival": "orbit"}, "on_arrival"),
        ({"cruise_speed_mps": 0.0}, "cruise_speed_mps"),
        ({"takeoff_alt_m": -1.0}, "takeoff_alt_m"),
    ],
)
def test_write_plan_refuses_what_it_cannot_write(kw, named):
    args = {"waypoints": [PlanWaypoint(-35.3625, 149.1645, 20.0)], "home": HOME} | kw
    with pytest.raises(PlanError, match=named):
        write_plan(args.pop("waypoints"), **args)


@pytest.mark.parametrize(
    ("kw", "named"),
    [
        ({"lat_deg": 91.0}, "no such place"),
        ({"alt_m": float("nan")}, "alt_m"),
        ({"speed_mps": 0.0}, "speed_mps"),
        ({"loiter_s": -1.0}, "loiter_s"),
        ({"lon_deg": "149"}, "lon_deg"),
    ],
)
def test_a_bad_waypoint_is_refused_naming_the_field(kw, named):
    args = {"lat_deg": -35.36, "lon_deg": 149.16, "alt_m": 10.0} | kw
    with pytest.raises(PlanError, match=named):
        PlanWaypoint(**args)
    if "speed_mps" not in kw and "loiter_s" not in kw:
        with pytest.raises(PlanError, match=named):
            RallyPoint(**args)
