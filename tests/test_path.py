"""The path reference: speeds, accelerations, corners, stops and progress (swarm_core.path)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_core import ParameterError, SaturationParams
from swarm_core.path import (
    PathReference,
    PathShaping,
    PathSpec,
    Waypoint,
    max_path_speed_mps,
)

START = np.array([0.0, 0.0, 10.0])
LIMIT = max_path_speed_mps(SaturationParams())
DT = 0.02


def sampled(ref: PathReference, dt: float = DT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(0.0, ref.duration_s + 2.0, dt)
    goals = [ref.goal_at(x) for x in t]
    return (
        t,
        np.array([g.position_enu_m for g in goals]),
        np.array([g.velocity_enu_mps for g in goals]),
    )


def three_legs(**shaping) -> PathReference:
    spec = PathSpec(
        (
            Waypoint([60.0, 0.0, 10.0]),
            Waypoint([60.0, 40.0, 14.0], speed_mps=2.0),
            Waypoint([0.0, 40.0, 14.0], loiter_s=4.0),
        ),
        PathShaping(**shaping),
    )
    return PathReference(START, spec, limit_mps=LIMIT)


def test_half_the_outer_limit_is_the_most_a_path_may_ask():
    assert max_path_speed_mps(SaturationParams(outer_max_mps=6.0)) == pytest.approx(3.0)
    with pytest.raises(ParameterError, match=r"waypoints\[1\]\.speed_mps = 3\.5 m/s"):
        PathReference(
            START,
            PathSpec((Waypoint([10.0, 0, 10]), Waypoint([20.0, 0, 10], speed_mps=3.5))),
            limit_mps=LIMIT,
        )
    with pytest.raises(ParameterError, match="cruise_mps = 4 m/s"):
        PathReference(
            START,
            PathSpec((Waypoint([10.0, 0, 10]),), PathShaping(cruise_mps=4.0)),
            limit_mps=LIMIT,
        )


def test_speed_stays_under_each_legs_speed_and_changes_smoothly():
    ref = three_legs()
    _t, pos, vel = sampled(ref)
    speed = np.linalg.norm(vel, axis=1)
    assert speed.max() <= 3.0 + 1e-9
    # leg 1 (to the second waypoint) asked 2 m/s: away from its corners the speed is 2
    on_leg1 = (pos[:, 0] > 59.0) & (pos[:, 1] > 8.0) & (pos[:, 1] < 32.0)
    assert on_leg1.any()
    assert speed[on_leg1].max() <= 2.0 + 1e-9
    # the acceleration is bounded: path and lateral parts together
    shaping = ref.spec.shaping
    bound = math.hypot(shaping.accel_mps2, shaping.lateral_accel_mps2)
    acc = np.linalg.norm(np.diff(vel, axis=0), axis=1) / DT
    assert acc.max() <= 1.1 * bound
    # the position moves as fast as the velocity says, no jumps
    step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert step.max() <= 3.0 * DT + 1e-6


def test_corners_pass_within_corner_m_and_stops_are_exact():
    ref = three_legs(corner_m=2.0)
    _t, pos, vel = sampled(ref)
    corner = np.array([60.0, 0.0, 10.0])
    d = np.linalg.norm(pos - corner, axis=1).min()
    assert 0.5 < d <= 2.0 + 0.01  # rounded, but close (the arc is sampled every ds)
    # the turn into leg 1 never stops: the speed stays above the corner speed's half
    near = np.linalg.norm(pos - corner, axis=1) < 5.0
    assert np.linalg.norm(vel[near], axis=1).min() > 0.3
    # the loiter: 4 s at the last waypoint with zero velocity, then the end
    last = np.array([0.0, 40.0, 14.0])
    at_last = np.linalg.norm(pos - last, axis=1) < 1e-6
    assert at_last.sum() * DT >= 4.0
    end = ref.goal_at(ref.duration_s + 100.0)
    np.testing.assert_allclose(end.position_enu_m, last, atol=1e-9)
    np.testing.assert_allclose(end.velocity_enu_mps, 0.0)
    np.testing.assert_allclose(ref.goal_at(-5.0).position_enu_m, START)


def test_a_loiter_mid_path_holds_the_reference_still():
    spec = PathSpec((Waypoint([30.0, 0, 10], loiter_s=5.0), Waypoint([30.0, 30.0, 10])))
    ref = PathReference(START, spec, limit_mps=LIMIT)
    _t, pos, vel = sampled(ref)
    held = np.linalg.norm(pos - [30.0, 0, 10], axis=1) < 1e-9
    assert 4.9 <= held.sum() * DT <= 5.2
    assert np.abs(vel[held]).max() < 1e-9


def test_a_hairpin_is_flown_stop_turn_go():
    spec = PathSpec((Waypoint([40.0, 0, 10]), Waypoint([0.0, 0.5, 10])))
    ref = PathReference(START, spec, limit_mps=LIMIT)
    _t, pos, vel = sampled(ref)
    k = int(np.argmax(pos[:, 0]))
    assert pos[k, 0] == pytest.approx(40.0, abs=0.01)
    assert np.linalg.norm(vel[k]) < 0.5


def test_the_length_and_duration_add_up():
    spec = PathSpec((Waypoint([90.0, 0, 10]),), PathShaping(cruise_mps=3.0, accel_mps2=0.5))
    ref = PathReference(START, spec, limit_mps=LIMIT)
    assert ref.length_m == pytest.approx(90.0, rel=1e-9)
    # 6 s to reach 3 m/s (9 m), 6 s to stop (9 m), 72 m at 3 m/s: 36 s
    assert ref.duration_s == pytest.approx(36.0, abs=0.2)


def test_progress_counts_legs_and_cross_track():
    ref = three_legs()
    p = ref.progress(np.array([30.0, 1.5, 10.0]), ref.duration_s * 0.1)
    assert p.leg == 0
    assert p.cross_track_m == pytest.approx(1.5, abs=0.05)
    assert p.along_m == pytest.approx(30.0, abs=0.3)
    q = ref.progress(np.array([60.0, 20.0, 12.0]), ref.duration_s * 0.5)
    assert q.leg == 1
    assert q.cross_track_m < 0.1
    assert not q.done
    assert ref.progress(np.array([0.0, 40.0, 14.0]), ref.duration_s).done
    # lag: the reference has gone on, the centre is still at the start
    r = ref.progress(START, 12.0)
    assert 10.0 < r.lag_m == pytest.approx(ref.along_at(12.0), abs=0.3)


def test_a_path_crossing_itself_keeps_its_branch():
    spec = PathSpec(
        (
            Waypoint([40.0, 0, 10]),
            Waypoint([40.0, 40.0, 10]),
            Waypoint([20.0, 40.0, 10]),
            Waypoint([20.0, -20.0, 10]),
        )
    )
    ref = PathReference(START, spec, limit_mps=LIMIT)
    # (20, 0) lies on leg 0 and on leg 3; late in the flight it is leg 3
    late = ref.progress(np.array([20.0, 0.0, 10.0]), ref.duration_s - 5.0)
    assert late.leg == 3
    early = ref.progress(np.array([20.0, 0.0, 10.0]), 8.0)
    assert early.leg == 0


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: PathSpec(()), "non-empty"),
        (lambda: PathSpec([Waypoint([1.0, 0, 0])]), "tuple"),
        (lambda: PathSpec(("x",)), r"waypoints\[0\]"),
        (lambda: Waypoint([np.nan, 0, 0]), "position_enu_m"),
        (lambda: Waypoint([1.0, 0, 0], loiter_s=-1), "loiter_s"),
        (lambda: Waypoint([1.0, 0, 0], speed_mps=0.0), "speed_mps"),
        (lambda: PathShaping(accel_mps2=0.0), "accel_mps2"),
        (lambda: PathSpec(tuple(Waypoint([k, 0, 0]) for k in range(1001))), "at most 1000"),
    ],
)
def test_bad_paths_are_refused_by_name(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


coords = st.floats(-200.0, 200.0, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.tuples(coords, coords, st.floats(2.0, 40.0)), min_size=1, max_size=5),
    st.lists(st.booleans(), min_size=5, max_size=5),
)
def test_any_path_keeps_its_speed_and_ends_at_rest_on_its_last_waypoint(points, loiters):
    spec = PathSpec(
        tuple(
            Waypoint(p, loiter_s=1.0 if stop else 0.0)
            for p, stop in zip(points, loiters, strict=False)
        )
    )
    ref = PathReference(START, spec, limit_mps=LIMIT)
    _t, pos, vel = sampled(ref, dt=0.1)
    assert np.linalg.norm(vel, axis=1).max() <= spec.shaping.cruise_mps + 1e-9
    assert np.linalg.norm(np.diff(pos, axis=0), axis=1).max() <= 0.1 * 3.0 + 1e-6
    np.testing.assert_allclose(pos[-1], points[-1], atol=1e-9)
    np.testing.assert_allclose(vel[-1], 0.0)
    assert np.isfinite(ref.duration_s)
