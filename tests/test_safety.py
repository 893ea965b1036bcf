"""Properties of the safety filter alone (swarm_core.safety), under the model it assumes.

The model: each vehicle tracks its velocity command with a first-order lag of
``tracking_tau_s``, the command held for one control period. The vehicles here
fly exactly that model (closed form, sampled finely within each period), and
the checks are that no pair ever comes closer than the limit, that the law's
command passes untouched where nothing is near, and that a pair shares the
correction.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_core import ObstacleSet, ParameterError, SafetyParams, Sphere
from swarm_core.safety import consideration_radius_m, filter_agents, filter_swarm

P = SafetyParams()
DT = 0.05
SUB = 25
TOL_M = 1e-6  # the QP solver's feasibility tolerance, in metres over a period


def _fly_lag(pos, vel, cmd, tau=P.tracking_tau_s, dt=DT, sub=SUB):
    """Exact first-order-lag flight for one period; the closest pair distance on the way."""
    h = dt / sub
    decay = np.exp(-h / tau)
    closest = np.inf
    for _ in range(sub):
        pos = pos + cmd * h + (vel - cmd) * tau * (1.0 - decay)
        vel = cmd + (vel - cmd) * decay
        if len(pos) > 1:
            d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
            np.fill_diagonal(d, np.inf)
            closest = min(closest, float(d.min()))
    return pos, vel, closest


vec = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(0.0, 20.0),
    vec,
    vec,
    vec,
    st.floats(0.0, 12.0),
    st.floats(0.0, 15.0),
    st.floats(0.0, 15.0),
    vec,
    vec,
)
def test_a_pair_in_the_safe_set_never_comes_closer_than_the_limit(
    extra_m, direction, v1, v2, speed, s1, s2, c1, c2
):
    if np.linalg.norm(direction) < 1e-3:
        direction = np.array([1.0, 0.0, 0.0])
    n = direction / np.linalg.norm(direction)
    vel = np.stack([v1, v2]) * speed
    rel = float(n @ (vel[0] - vel[1]))  # separating speed along n
    # Start in the safe set: the gap, less the braking reserve of the closing speed c,
    # at or above the limit (well above the floor).
    c = max(0.0, -rel)
    d = P.min_separation_m + extra_m + c * P.tracking_tau_s + c * c / (4.0 * P.brake_mps2)
    pos = np.stack([n * d / 2, -n * d / 2]) + np.array([0, 0, 500.0])
    nominal = np.stack([c1 * s1, c2 * s2])
    out = filter_swarm(pos, vel, nominal, dt_s=DT, params=P)
    assert not out.infeasible.any()
    _, _, closest = _fly_lag(pos, vel, out.vel_cmd_enu_mps)
    assert closest >= P.min_separation_m - TOL_M


@settings(max_examples=25, deadline=None)
@given(st.integers(3, 9), st.integers(0, 2**32 - 1), st.floats(3.0, 15.0))
def test_a_cluster_told_to_crush_together_stays_apart(n, seed, speed):
    """Closed loop: every period each agent is told to fly through the cluster's centre."""
    rng = np.random.default_rng(seed)
    grid = np.array([(i % 3, i // 3, 0) for i in range(n)], dtype=float) * 4.0
    pos = grid + rng.uniform(-0.8, 0.8, (n, 3)) * [1, 1, 0] + [0, 0, 10.0]
    vel = np.zeros((n, 3))
    closest = np.inf
    for _ in range(60):
        towards = pos.mean(axis=0) - pos + rng.normal(0, 1.0, (n, 3))
        nominal = speed * towards / np.linalg.norm(towards, axis=1, keepdims=True)
        out = filter_swarm(pos, vel, nominal, dt_s=DT, params=P)
        # In such a jam one agent's rows can conflict (out.infeasible): it then takes the
        # least violating command, and the distance below must hold all the same.
        pos, vel, c = _fly_lag(pos, vel, out.vel_cmd_enu_mps)
        closest = min(closest, c)
    assert closest >= P.min_separation_m - TOL_M


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 12), st.integers(0, 2**32 - 1))
def test_the_laws_command_passes_bit_for_bit_when_nothing_is_near(n, seed):
    rng = np.random.default_rng(seed)
    nominal = rng.uniform(-10, 10, (n, 3))
    vel = rng.uniform(-10, 10, (n, 3))
    speed = max(np.linalg.norm(nominal, axis=1).max(), np.linalg.norm(vel, axis=1).max())
    spacing = consideration_radius_m(P, DT, speed) + 1.0
    pos = np.c_[np.arange(n) * spacing, rng.uniform(-1, 1, n), np.full(n, 500.0)]  # far up
    out = filter_swarm(pos, vel, nominal, dt_s=DT, params=P)
    assert out.vel_cmd_enu_mps.tobytes() == nominal.tobytes()
    assert not out.changed.any()
    assert (out.change_mps == 0).all()


def test_a_head_on_pair_shares_the_correction():
    pos = np.array([[0.0, 0, 10], [6.0, 0, 10]])
    vel = np.array([[3.0, 0, 0], [-3.0, 0, 0]])
    nominal = np.array([[8.0, 1.0, 0], [-8.0, -1.0, 0]])
    out = filter_swarm(pos, vel, nominal, dt_s=DT, params=P)
    assert out.changed.all()
    assert out.change_mps[0] == pytest.approx(out.change_mps[1], rel=1e-12)
    np.testing.assert_allclose(out.vel_cmd_enu_mps[0], -out.vel_cmd_enu_mps[1], atol=1e-12)
    # The sideways part of the law's command is kept: only the closing part is cut.
    np.testing.assert_allclose(out.vel_cmd_enu_mps[:, 1], nominal[:, 1])


def test_a_held_vehicle_is_avoided_without_its_help():
    """A vehicle that does not run the filter (held, hovering) costs the agent all of it."""
    pos = np.array([[0.0, 0, 10], [30.0, 0.5, 10]])
    vel = np.zeros((2, 3))
    closest = np.inf
    for _ in range(200):
        nominal = np.array([[10.0, 0, 0], [0, 0, 0]])
        out = filter_swarm(pos, vel, nominal, dt_s=DT, params=P, reciprocal=np.array([True, False]))
        cmd = out.vel_cmd_enu_mps.copy()
        cmd[1] = 0.0  # the held vehicle hovers whatever is asked
        pos, vel, c = _fly_lag(pos, vel, cmd)
        closest = min(closest, c)
    assert closest >= P.min_separation_m - TOL_M
    assert closest < P.min_separation_m + 2.0  # it got close: the filter, not luck, held it


def test_an_obstacle_is_kept_at_its_margin():
    ball = ObstacleSet((Sphere(np.array([40.0, 0.0, 10.0]), 5.0),))
    pos = np.array([[0.0, 0.0, 10.0]])
    vel = np.zeros((1, 3))
    closest = np.inf
    for _ in range(300):
        out = filter_swarm(pos, vel, np.array([[15.0, 0, 0]]), dt_s=DT, params=P, obstacles=ball)
        pos, vel, _ = _fly_lag(pos, vel, out.vel_cmd_enu_mps, sub=5)
        closest = min(closest, float(np.linalg.norm(pos[0] - [40.0, 0, 10]) - 5.0))
    assert closest >= P.obstacle_margin_m - TOL_M
    assert closest < P.obstacle_margin_m + 0.2


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.0, 0.5),
    st.floats(0.0, 6.0),
    vec,
    vec,
    vec,
    st.floats(0.0, 1.0),
    st.floats(0.0, 1.0),
    st.floats(0.0, 15.0),
)
def test_an_old_state_is_inflated_enough(age_s, extra_m, v_heard, dv, dp, fv, fp, s1):
    """The neighbour's true state anywhere the acceleration bound allows after ``age_s``."""
    acc = P.accel_max_mps2
    v_heard = v_heard * 5.0
    dv = dv / max(1.0, np.linalg.norm(dv)) * fv * acc * age_s
    dp = dp / max(1.0, np.linalg.norm(dp)) * fp * 0.5 * acc * age_s**2
    heard_pos = np.array([2.0 + extra_m, 0.0, 10.0])
    true_pos = heard_pos + v_heard * age_s + dp
    true_vel = v_heard + dv
    own_pos, own_vel = np.array([0.0, 0.0, 10.0]), np.zeros(3)
    # The agent sees an old state; its neighbour (fresh to itself) sees the agent's now.
    a = filter_agents(
        own_pos[None], own_vel[None], np.array([[s1, 0.0, 0.0]]),
        heard_pos[None, None], v_heard[None, None], np.array([[age_s]]), np.array([[True]]),
        dt_s=DT, params=P,
    )  # fmt: skip
    b = filter_agents(
        true_pos[None], true_vel[None], -np.array([[s1, 0.0, 0.0]]),
        own_pos[None, None], own_vel[None, None], np.zeros((1, 1)), np.array([[True]]),
        dt_s=DT, params=P,
    )  # fmt: skip
    # Only start from states in which both agents judge the pair safe.
    if a.min_gap_m[0] < 0 or b.min_gap_m[0] < 0:
        return
    cmd = np.stack([a.vel_cmd_enu_mps[0], b.vel_cmd_enu_mps[0]])
    _, _, closest = _fly_lag(np.stack([own_pos, true_pos]), np.stack([own_vel, true_vel]), cmd)
    assert closest >= P.min_separation_m - TOL_M


def test_the_swarm_form_equals_the_agents_form():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 12, (8, 3))
    vel = rng.uniform(-3, 3, (8, 3))
    nominal = rng.uniform(-8, 8, (8, 3))
    whole = filter_swarm(pos, vel, nominal, dt_s=DT, params=P)
    for i in range(8):
        others = np.delete(np.arange(8), i)
        one = filter_agents(
            pos[i : i + 1], vel[i : i + 1], nominal[i : i + 1],
            pos[others][None], vel[others][None], np.zeros((1, 7)), np.ones((1, 7), bool),
            dt_s=DT, params=P,
        )  # fmt: skip
        np.testing.assert_allclose(one.vel_cmd_enu_mps[0], whole.vel_cmd_enu_mps[i], atol=1e-9)


def test_disabled_passes_everything():
    pos = np.array([[0.0, 0, 10], [0.5, 0, 10]])
    nominal = np.array([[5.0, 0, 0], [-5.0, 0, 0]])
    out = filter_swarm(pos, np.zeros((2, 3)), nominal, dt_s=DT, params=SafetyParams(enabled=False))
    assert out.vel_cmd_enu_mps.tobytes() == nominal.tobytes()


def test_starting_inside_the_limit_pushes_apart():
    pos = np.array([[0.0, 0, 10], [1.0, 0, 10]])
    out = filter_swarm(pos, np.zeros((2, 3)), np.zeros((2, 3)), dt_s=DT, params=P)
    assert out.vel_cmd_enu_mps[0, 0] < 0 < out.vel_cmd_enu_mps[1, 0]


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"pos_enu_m": [[np.nan, 0, 0]]}, "pos_enu_m must be finite"),
        ({"vel_enu_mps": [[0, 0]]}, "vel_enu_mps must be (1, 3)"),
        ({"dt_s": 0.0}, "dt_s must be a positive number"),
        ({"params": object()}, "params must be a SafetyParams"),
    ],
)
def test_bad_input_is_named(kwargs, words):
    args = {
        "pos_enu_m": [[0.0, 0, 0]],
        "vel_enu_mps": [[0.0, 0, 0]],
        "nominal_enu_mps": [[0.0, 0, 0]],
        "dt_s": DT,
        "params": P,
    }
    args.update(kwargs)
    pos, vel, nominal = args.pop("pos_enu_m"), args.pop("vel_enu_mps"), args.pop("nominal_enu_mps")
    with pytest.raises(ParameterError, match=words.replace("(", r"\(").replace(")", r"\)")):
        filter_swarm(pos, vel, nominal, **args)


def test_bad_safety_params_are_named():
    with pytest.raises(ParameterError, match="min_separation_m"):
        SafetyParams(min_separation_m=-1.0)
    with pytest.raises(ParameterError, match="enabled"):
        SafetyParams(enabled="yes")


def test_the_floor_is_never_crossed():
    """Told to dive at 10 m/s from 12 m, a vehicle stops above the floor (2 m)."""
    pos, vel = np.array([[0.0, 0.0, 12.0]]), np.zeros((1, 3))
    lowest = np.inf
    for _ in range(200):
        out = filter_swarm(pos, vel, np.array([[0.0, 0.0, -10.0]]), dt_s=DT, params=P)
        pos, vel, _ = _fly_lag(pos, vel, out.vel_cmd_enu_mps, sub=5)
        lowest = min(lowest, float(pos[0, 2]))
    assert lowest >= P.floor_m - TOL_M
    assert lowest < P.floor_m + 0.5
    none = SafetyParams(floor_m=None)
    out = filter_swarm(pos, vel, np.array([[0.0, 0.0, -10.0]]), dt_s=DT, params=none)
    assert out.vel_cmd_enu_mps[0, 2] == -10.0
