"""The safety filter over the hold a command really has, and the speed governor.

Under the filter's own model (a first-order lag tau, commands held piecewise
constant): a head-on pair whose commands are held ``hold_s`` and computed from
reports ``age`` old keeps its distance when the filter is told the true hold,
and does not when it plans over the nominal period (the fix matters); with the
hold equal to the period the filter is what it was, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.agent import Agents
from gcs.mission.health import LoopHealth
from gcs.sensing import Heard
from swarm_core import Goal, ObstacleSet, SwarmParams
from swarm_core.errors import ParameterError
from swarm_core.governor import (
    BRAKE_BELOW,
    RELEASE_AT,
    cap_speed,
    govern,
    hold_bound_s,
    still_braking,
)
from swarm_core.params import SafetyParams
from swarm_core.safety import filter_agents, filter_swarm

P = SafetyParams(floor_m=None)
DT = 0.1
SUBSTEPS_PER_S = 200


def _head_on(gap_m: float, speed: float, hold_s: float, age_s: float, plan_s: float, y: float):
    """Smallest distance of two lagged vehicles told to fly through each other for 12 s.

    Commands are recomputed every ``hold_s`` from the states ``age_s`` before (the old
    command flies meanwhile) and filtered planning over ``plan_s``."""
    tau = P.tracking_tau_s
    pos = np.array([[-0.5 * (gap_m + 2.0), 0.0, 10.0], [0.5 * (gap_m + 2.0), y, 10.0]])
    vel = np.zeros((2, 3))
    cmd = np.zeros((2, 3))
    nominal = np.array([[speed, 0.0, 0.0], [-speed, 0.0, 0.0]])
    h = 1.0 / SUBSTEPS_PER_S
    history = [(0.0, pos.copy(), vel.copy())]
    t, next_cmd, closest = 0.0, 0.0, np.inf
    while t < 12.0:
        if t >= next_cmd - 1e-12:
            # The report the command answers: the state age_s ago (at rest before t = 0).
            seen = next(
                (p, v) for ts, p, v in reversed(history) if ts <= t - age_s + 1e-12
            ) if t - age_s >= 0 else (history[0][1], history[0][2])  # fmt: skip
            p_seen, v_seen = seen
            out = filter_agents(
                p_seen, v_seen, nominal,
                p_seen[::-1][:, None, :], v_seen[::-1][:, None, :],
                np.full((2, 1), age_s), np.ones((2, 1), bool),
                dt_s=DT, params=P,
                hold_s=np.full(2, plan_s), own_age_s=np.full(2, age_s),
            )  # fmt: skip
            cmd = out.vel_cmd_enu_mps
            next_cmd += hold_s
        # The lag, exactly: v' = (u - v) / tau, integrated in closed form over h.
        decay = np.exp(-h / tau)
        pos = pos + cmd * h + (vel - cmd) * tau * (1.0 - decay)
        vel = cmd + (vel - cmd) * decay
        t += h
        history.append((t, pos.copy(), vel.copy()))
        closest = min(closest, float(np.linalg.norm(pos[0] - pos[1])))
    return closest


@settings(max_examples=25, deadline=None)
@given(
    gap=st.floats(1.0, 20.0),
    speed=st.floats(3.0, 12.0),
    hold=st.floats(0.3, 1.2),
    age=st.floats(0.0, 0.3),
    y=st.floats(-0.5, 0.5),
)
def test_a_head_on_pair_held_long_keeps_its_distance_when_the_filter_knows_the_hold(
    gap, speed, hold, age, y
):
    closest = _head_on(gap, speed, hold, age, plan_s=hold, y=y)
    assert closest >= P.min_separation_m - 1e-6


@pytest.mark.parametrize(("hold", "age"), [(1.0, 0.0), (0.8, 0.3)])
def test_the_same_pair_planned_over_the_nominal_period_comes_too_close(hold, age):
    """The issue's failure, in the model: the filter planning over dt_s lets the pair
    through 2 m; told the true hold, the very same flight keeps it."""
    nominal = _head_on(4.0, 10.0, hold, 0.0, plan_s=DT, y=0.0)
    assert nominal < P.min_separation_m - 0.5
    assert _head_on(4.0, 10.0, hold, age, plan_s=hold, y=0.0) >= P.min_separation_m - 1e-6


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(2, 8),
    spread=st.floats(2.0, 30.0),
)
def test_with_the_hold_at_the_period_the_filter_is_unchanged_bit_for_bit(seed, n, spread):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-spread, spread, (n, 3)) + np.array([0, 0, 20.0])
    vel = rng.uniform(-8, 8, (n, 3))
    nominal = rng.uniform(-12, 12, (n, 3))
    before = filter_swarm(pos, vel, nominal, dt_s=DT, params=SafetyParams())
    after = filter_swarm(pos, vel, nominal, dt_s=DT, params=SafetyParams(), hold_s=np.full(n, DT))
    for name in ("vel_cmd_enu_mps", "changed", "binding", "infeasible", "min_gap_m"):
        assert np.array_equal(getattr(before, name), getattr(after, name)), name
    others = np.broadcast_to(pos[None], (n, n, 3))
    others_v = np.broadcast_to(vel[None], (n, n, 3))
    mask = ~np.eye(n, dtype=bool)
    age = rng.uniform(0, 0.3, (n, n))
    a = filter_agents(pos, vel, nominal, others, others_v, age, mask, dt_s=DT, params=P)
    b = filter_agents(
        pos, vel, nominal, others, others_v, age, mask, dt_s=DT, params=P,
        hold_s=np.full(n, DT), others_hold_s=np.full((n, n), DT), own_age_s=np.zeros(n),
    )  # fmt: skip
    assert np.array_equal(a.vel_cmd_enu_mps, b.vel_cmd_enu_mps)


def test_a_hold_shorter_than_the_period_is_refused():
    z = np.zeros((1, 3))
    with pytest.raises(ParameterError, match="hold_s"):
        filter_agents(
            z, z, z, np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), np.zeros((1, 1)),
            np.ones((1, 1), bool), dt_s=DT, params=P, hold_s=np.array([0.05]),
        )  # fmt: skip


@given(
    hold=st.lists(st.floats(0.05, 5.0), min_size=1, max_size=20),
    vmax=st.floats(1.0, 20.0),
    margin=st.one_of(st.none(), st.floats(0.1, 5.0)),
)
def test_the_governor_cap_times_the_hold_fits_inside_the_margin(hold, vmax, margin):
    dt = 0.05
    hold_s = np.maximum(np.array(hold), dt)
    g = govern(hold_s, dt_s=dt, speed_max_mps=vmax, margin_m=margin)
    budget = vmax * dt if margin is None else margin
    assert np.all(g.speed_cap_mps * hold_s <= budget * (1 + 1e-12))
    assert np.all(g.speed_cap_mps <= vmax)
    assert np.array_equal(g.brake, dt / hold_s < BRAKE_BELOW)
    if margin is None:  # a punctual agent is left alone
        assert np.all(g.speed_cap_mps[hold_s == dt] == vmax)


def test_the_brake_has_a_hysteresis_and_caps_keep_commands_within():
    assert still_braking(False, BRAKE_BELOW - 0.01)
    assert still_braking(True, 0.5 * (BRAKE_BELOW + RELEASE_AT))
    assert not still_braking(False, 0.5 * (BRAKE_BELOW + RELEASE_AT))
    assert not still_braking(True, RELEASE_AT)
    v = np.array([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0]])
    out = cap_speed(v, np.array([2.5, 2.0]))
    assert np.allclose(out[0], [1.5, 2.0, 0.0])
    assert out[1] is not None
    assert np.array_equal(out[1], v[1])
    assert hold_bound_s([0.1, 0.4, 0.2], 0.1, 0.05) == pytest.approx(0.45)
    assert hold_bound_s([], 0.1) == 0.1


def _agents(n: int) -> Agents:
    params = SwarmParams()
    heard = Heard(comm_range_m=params.sensing.comm_range_m)
    agents = Agents(
        goal=Goal(position_enu_m=np.array([100.0, 0.0, 10.0])),
        params=params,
        obstacles=ObstacleSet(),
        heard=heard,
        dt_s=DT,
    )
    for i in range(1, n + 1):
        agents.add(i, lambda state: None)
    return agents


def test_agents_measure_their_holds_slow_down_and_brake_below_the_floor():
    agents = _agents(2)
    pos = np.array([[0.0, 0.0, 10.0], [20.0, 0.0, 10.0]])
    punctual = [agents.step([1, 2], t, pos) for t in (0.0, 0.1, 0.2)]
    assert agents.governor.rate_ratio == 1.0
    assert not agents.governor.braking
    assert agents.agents[1].hold_s == DT
    slow = agents.step([1, 2], 0.5, pos)  # held 0.3 s: a third of the rate
    assert agents.agents[1].hold_s == pytest.approx(0.3)
    assert agents.governor.speed_scale == pytest.approx(1 / 3)
    assert np.all(np.linalg.norm(slow, axis=1) <= punctual[-1].max() + 1e-9)
    assert not agents.governor.braking
    agents.step([1, 2], 1.0, pos)  # held 0.5 s: a fifth of the rate, under the floor
    assert agents.governor.braking
    assert "braked" in agents.governor.reason
    assert np.allclose(agents.step([1, 2], 1.5, pos), 0.0)  # still braked: zero commands
    for t in np.arange(1.6, 2.15, 0.1):  # the loop keeps up again: the last 5 intervals
        agents.step([1, 2], float(t), pos)
    assert not agents.governor.braking
    assert agents.governor.rate_ratio == 1.0


def test_loop_health_says_when_the_governor_brakes_and_lets_go():
    agents = _agents(1)
    health = LoopHealth(DT, lambda factor: {})
    health.governor_of = lambda: agents.governor
    pos = np.array([[0.0, 0.0, 10.0]])
    health.check(0.0, flying=1)
    for t in (0.0, 0.6, 1.2):
        agents.step([1], t, pos)
        health.command_sent(0.001, 1)
    level, text = health.check(1.2, flying=1)
    assert health.braking
    assert "brakes the swarm" in text
    assert level == 3
    assert health.loop is not None
    assert health.loop["braking"] is True
    assert health.loop["hold_max_ms"] == 600.0
    for t in np.arange(1.3, 2.4, 0.1):
        agents.step([1], float(t), pos)
        health.command_sent(0.001, 1)
    level, text = health.check(2.4, flying=1)
    assert not health.braking
    assert "lets the swarm go" in text


def test_loop_health_without_the_agents_brakes_on_the_window_rate():
    health = LoopHealth(DT, lambda factor: {})
    health.check(0.0, flying=1)
    health.command_sent(0.001)  # 1 of 10
    level, text = health.check(1.0, flying=1)
    assert health.braking
    assert "brakes the swarm" in text
    assert "not keeping up" in text
    assert level == 3
