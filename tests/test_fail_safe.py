"""The flight loop fails safe: a fault in a step brakes and holds, and the mission says why.

On fakes (no sockets): a mission whose law, filter or fence raises mid-flight,
a mission whose vehicles all leave it, and the dead-man's switch of
:mod:`gcs.watchdog` on a loop that stops beating. The same faults through the
REST service over UDP are in test_fail_safe_live.py.
"""

import threading
import time

import numpy as np
import pytest
from flights import scenario_mission

from gcs.fakes import FakeMesh, FakeStation
from gcs.mission import MissionState
from gcs.mission.supervision import LOST_GIVE_UP_S
from gcs.watchdog import LoopWatchdog
from scenarios import load_scenario


def _mission(count=3, **kw):
    s = load_scenario("case2")
    gs = FakeStation(count, home=s.home, spacing_m=10.0)
    mission = scenario_mission(gs, FakeMesh(), gs.vehicles, s, **kw)
    return gs, mission


def _fly_until(mission, gs, predicate, *, limit=5000):
    """Pump and poll until ``predicate()`` or the mission ends (bounded in passes)."""
    for _ in range(limit):
        if predicate() or not mission.poll():
            return
        gs.pump()
    raise AssertionError("the condition never came")


def _last_velocity(gs, agent_id):
    return [vel for i, vel in gs.sent if i == agent_id][-1]


@pytest.mark.parametrize("where", ["walls", "law"])
def test_a_step_that_raises_mid_flight_brakes_every_vehicle_and_fails(where):
    gs, mission = _mission()
    mission.start(timeout_s=300)
    _fly_until(mission, gs, lambda: mission.state == MissionState.FLYING)
    start = len(gs.sent)
    _fly_until(mission, gs, lambda: len(gs.sent) > start + 60)  # well on its way
    assert mission.state == MissionState.FLYING

    def boom(*_a, **_k):
        raise ValueError("all the input arrays must have the same shape")

    if where == "walls":
        mission.agents.walls_of = boom  # what a fence of absurd numbers did (gcs/fence.py)
    else:
        mission.agents.step = boom
    sent_before = len(gs.sent)
    for _ in range(20):
        gs.pump()  # the guarded callback keeps the fault; the pump itself does not raise
        if not mission.poll():
            break
    result = mission.finish()
    assert result.state == "failed"
    assert "ValueError" in result.reason
    assert "braked" in result.reason
    assert len(gs.sent) > sent_before
    for v in gs.vehicles:
        np.testing.assert_array_equal(_last_velocity(gs, v.agent_id), np.zeros(3))
        assert v.armed  # held in the air, not landed or disarmed
    assert not any(c[1] == "land" for c in gs.commands)
    # Unhooked: the station's callbacks no longer reach the failed mission.
    assert not gs.on_message
    assert not gs.after_link


def test_a_px4_vehicle_is_put_in_hold_by_the_fail_safe():
    s = load_scenario("case2")
    gs = FakeStation(2, home=s.home, spacing_m=10.0, autopilots=("px4", "px4"))
    mission = scenario_mission(gs, FakeMesh(), gs.vehicles, s)
    mission.start(timeout_s=300)
    _fly_until(mission, gs, lambda: mission.state == MissionState.FLYING)
    gs.pump()
    mission.poll()
    before = len(gs.commands)

    def boom(*_a, **_k):
        raise RuntimeError("stuck")

    mission.agents.step = boom
    for _ in range(20):
        gs.pump()
        if not mission.poll():
            break
    assert mission.state == MissionState.FAILED
    modes = [c for c in gs.commands[before:] if c[1] == "mode"]
    assert sorted(i for i, _ in modes) == [1, 2]  # each told to Hold


def test_a_pass_that_raises_fails_safe_too():
    gs, mission = _mission()
    mission.start(timeout_s=300)
    _fly_until(mission, gs, lambda: mission.state == MissionState.FLYING)

    def boom():
        raise KeyError("level")

    mission.supervisor.tick = boom
    gs.pump()
    mission._next_wall_tick = -1.0  # the next pass ticks
    assert mission.poll() is False
    assert mission.state == MissionState.FAILED
    assert "KeyError" in mission.reason


def test_a_mission_whose_vehicles_all_left_it_fails_naming_why():
    gs, mission = _mission(2)
    mission.start(timeout_s=3000)
    ticks = []

    def take_over(t):
        ticks.append(t)
        if len(ticks) == 10:
            for v in gs.vehicles:
                v.mode = 9  # LAND: what a GCS failsafe does to an ArduCopter

    mission.tick_hooks.append(take_over)
    _fly_until(mission, gs, lambda: False)
    result = mission.finish()
    assert result.state == "failed"
    assert result.reason.startswith("no vehicle is left in the swarm: 2 left it")


def test_a_swarm_all_lost_waits_for_them_then_fails():
    gs, mission = _mission(2)
    mission.start(timeout_s=3000)
    ticks = []

    def cut(t):
        ticks.append(t)
        if len(ticks) == 10:
            for v in gs.vehicles:
                gs.silence(v)

    mission.tick_hooks.append(cut)
    _fly_until(mission, gs, lambda: False, limit=int(LOST_GIVE_UP_S * 10 * 3))
    result = mission.finish()
    assert result.state == "failed"
    assert "2 lost for over" in result.reason
    # It waited for them: not failed before the give-up time had run since they went silent.
    assert gs.now_s() - max(v.last_heard_s for v in gs.vehicles) >= LOST_GIVE_UP_S


# ------------------------------------------------------------------ the watchdog


def _wait(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def test_the_watchdog_brakes_a_stuck_loop_and_the_loop_learns_of_it():
    brakes = []
    armed = threading.Event()
    armed.set()
    dog = LoopWatchdog(
        brake=brakes.append,
        armed=armed.is_set,
        stall_s=lambda: 0.2,
        check_period_s=0.01,
        rebrake_s=0.1,
    )
    dog.start()
    try:
        beating = time.monotonic() + 0.5
        while time.monotonic() < beating:  # a live loop: never braked
            dog.beat()
            time.sleep(0.01)
        assert brakes == []
        assert dog.take_stall() is None
        stuck = time.monotonic()
        assert _wait(lambda: len(brakes) >= 2)  # braked, then braked again while stuck
        assert 0.2 <= brakes[0] < 0.5
        assert time.monotonic() - stuck < 2.0
        assert dog.stalled
        assert dog.stalls == 1
        silent_s = time.monotonic() - stuck
        dog.beat()  # the loop is back
        stall = dog.take_stall()
        assert stall is not None
        assert stall >= silent_s  # the whole silence, not the age at the last brake
        assert dog.take_stall() is None  # once
    finally:
        dog.stop()


def test_the_watchdog_does_not_brake_when_nothing_flies_and_survives_its_brake():
    calls = []
    flying = threading.Event()

    def bad_brake(age):
        calls.append(age)
        raise OSError("link closed")

    dog = LoopWatchdog(
        brake=bad_brake,
        armed=flying.is_set,
        stall_s=lambda: 0.05,
        check_period_s=0.01,
        rebrake_s=0.05,
    )
    dog.start()
    try:
        assert not _wait(lambda: calls, timeout_s=0.3)  # stale, but nothing in the air
        flying.set()
        assert _wait(lambda: len(calls) >= 2)  # the brake raised; the switch went on
    finally:
        dog.stop()
    assert not dog._thread.is_alive()


def test_the_bound_follows_the_vehicles_clock_smoothed():
    """At --speedup 2 the bound halves, but only as the smoothed rate gets there: one
    reading of a burst of late telemetry does not shrink it at once."""
    from gcs.watchdog import STALL_S, ClockScaledBound

    now = [0.0]
    rate = [1.0]
    bound = ClockScaledBound(lambda: rate[0], clock=lambda: now[0])
    assert bound() == STALL_S
    rate[0] = 4.0  # one burst
    now[0] += 0.05
    assert bound() > 0.95 * STALL_S
    rate[0] = 2.0  # a real 2x clock, for a minute
    for _ in range(600):
        now[0] += 0.1
        last = bound()
    assert last == pytest.approx(STALL_S / 2, rel=0.01)


def test_a_stall_past_stuck_fails_and_a_shorter_one_flies_on():
    from gcs.watchdog import STUCK_S, stall_verdict

    fail, why = stall_verdict(STUCK_S + 0.1, 0.4)
    assert fail
    assert "stuck past" in why
    assert "watchdog braked every vehicle" in why
    fail, why = stall_verdict(1.0, 0.4)
    assert not fail
    assert why.endswith("flying on")
    assert "1.00 s (bound 0.40 s)" in why
