"""The composed command: decentralised and batched forms agree; gains and outer loop."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import positions

from swarm_core import (
    Box,
    Cylinder,
    GainParams,
    Goal,
    ObstacleParams,
    ObstacleSet,
    ParameterError,
    PotentialParams,
    SaturationParams,
    SensingParams,
    Sphere,
    SwarmParams,
    SwarmState,
    agent_command,
    agents_command,
    swarm_command,
)
from swarm_core.gains import swarm_gain

PAPER = PotentialParams(law="paper")  # these tests check the paper's own law

OBSTACLES = ObstacleSet(
    (
        Sphere([20.0, 5.0, 10.0], 3.0),
        Cylinder((-15.0, 10.0), 4.0, 0.0, 40.0),
        Box([5.0, -40.0, 0.0], [7.0, -20.0, 30.0]),
        Sphere([0.0, 0.0, 0.0]),
    )
)

sensing = st.sampled_from(
    [
        SensingParams(),
        SensingParams(comm_range_m=25.0),
        SensingParams(comm_range_m=40.0, detection_range_m=15.0),
        SensingParams(k_nearest=2),
        SensingParams(comm_range_m=30.0, k_nearest=3),
    ]
)
gains = st.sampled_from([GainParams(), GainParams(variable=False, k_x_max=0.3, k_y_max=0.3)])
saturation = st.sampled_from(
    [SaturationParams("per_axis"), SaturationParams("norm", total_max_mps=4.0)]
)


@given(positions(1, 10), sensing, gains, saturation, st.booleans())
def test_decentralised_equals_batched(pos, sens, gain, sat, normal):
    params = SwarmParams(
        potential=PAPER,
        sensing=sens,
        gains=gain,
        saturation=sat,
        obstacle=ObstacleParams(normal_enabled=normal),
    )
    goal = Goal([150.0, -30.0, 50.0])
    batched = swarm_command(SwarmState.from_positions(pos), goal, params, OBSTACLES)
    for i in range(pos.shape[0]):
        one = agent_command(pos[i], np.delete(pos, i, axis=0), goal, params, OBSTACLES)
        for name in ("vel_cmd_enu_mps", "r_pot_enu_mps", "centre_enu_m", "normal_enu_mps"):
            np.testing.assert_allclose(
                getattr(one, name)[0], getattr(batched, name)[i], rtol=1e-9, atol=1e-9
            )
        assert one.n_neighbours[0] == batched.n_neighbours[i]
        assert one.k_pot[0] == pytest.approx(batched.k_pot[i], rel=1e-12)


@given(positions(1, 10), sensing, gains, saturation, st.booleans(), st.integers(0, 2**32 - 1))
def test_many_agents_batched_equal_each_agent_alone(pos, sens, gain, sat, normal, seed):
    """agents_command over random received sets (NaN where not received) = agent_command."""
    params = SwarmParams(
        potential=PAPER,
        sensing=sens,
        gains=gain,
        saturation=sat,
        obstacle=ObstacleParams(normal_enabled=normal),
    )
    goal = Goal([150.0, -30.0, 50.0])
    rng = np.random.default_rng(seed)
    n = pos.shape[0]
    received = rng.random((n, n)) < 0.7
    np.fill_diagonal(received, False)
    others = np.where(received[..., None], np.broadcast_to(pos, (n, n, 3)), np.nan)
    batched = agents_command(pos, others, received, goal, params, OBSTACLES)
    for i in range(n):
        one = agent_command(pos[i], pos[received[i]], goal, params, OBSTACLES)
        for name in ("vel_cmd_enu_mps", "r_pot_enu_mps", "centre_enu_m", "normal_enu_mps"):
            np.testing.assert_allclose(
                getattr(one, name)[0], getattr(batched, name)[i], rtol=1e-9, atol=1e-9
            )
        assert one.n_neighbours[0] == batched.n_neighbours[i]
        assert one.k_pot[0] == pytest.approx(batched.k_pot[i], rel=1e-12)


def test_agents_command_checks_its_inputs():
    own = np.zeros((2, 3))
    with pytest.raises(ParameterError, match="others_pos_enu_m"):
        agents_command(
            own, np.zeros((3, 1, 3)), np.ones((3, 1)), Goal(), SwarmParams(potential=PAPER)
        )
    with pytest.raises(ParameterError, match="received"):
        agents_command(
            own, np.zeros((2, 1, 3)), np.ones((2, 2)), Goal(), SwarmParams(potential=PAPER)
        )
    with pytest.raises(ParameterError, match="finite"):
        agents_command(
            own, np.full((2, 1, 3), np.nan), np.ones((2, 1)), Goal(), SwarmParams(potential=PAPER)
        )
    none = agents_command(
        own, np.zeros((2, 0, 3)), np.zeros((2, 0)), Goal(), SwarmParams(potential=PAPER)
    )
    assert none.n_neighbours.tolist() == [0, 0]


def test_command_is_the_sum_of_its_parts():
    pos = np.array([[0.0, 0, 10], [30.0, 5, 12], [10.0, -20, 8]])
    params = SwarmParams(
        potential=PAPER,
        obstacle=ObstacleParams(normal_enabled=True),
        saturation=SaturationParams(total_max_mps=None),
    )
    c = swarm_command(SwarmState.from_positions(pos), Goal([150.0, -30, 10]), params, OBSTACLES)
    parts = c.outer_enu_mps + c.k_pot[:, None] * c.r_pot_enu_mps
    parts += c.obstacle_enu_mps + c.normal_enu_mps
    np.testing.assert_allclose(c.vel_cmd_enu_mps, parts)


def test_total_limit_applies_to_the_sum():
    pos = np.array([[0.0, 0, 0], [100.0, 0, 0]])
    params = SwarmParams(potential=PAPER, saturation=SaturationParams("norm", total_max_mps=2.0))
    c = swarm_command(SwarmState.from_positions(pos), Goal([1000.0, 0, 0]), params)
    assert np.all(np.linalg.norm(c.vel_cmd_enu_mps, axis=1) <= 2.0 + 1e-12)


def test_outer_loop_uses_centre_horizontally_and_own_altitude_vertically():
    pos = np.array([[-5.0, 0.0, 0.0], [5.0, 0.0, 20.0]])
    params = SwarmParams(
        potential=PAPER,
        gains=GainParams(k_x_max=0.5, k_y_max=0.5, k_z=0.25, variable=False, k_pot_fixed=1.0),
        saturation=SaturationParams("per_axis", outer_max_mps=1000.0),
    )
    c = swarm_command(SwarmState.from_positions(pos), Goal([10.0, 4.0, 10.0]), params)
    # Same horizontal command for both (centre at x = 0), opposite vertical ones.
    np.testing.assert_allclose(c.outer_enu_mps[:, 0], 1000 * np.tanh(0.5 * 10.0 / 1000))
    np.testing.assert_allclose(c.outer_enu_mps[:, 1], 1000 * np.tanh(0.5 * 4.0 / 1000))
    np.testing.assert_allclose(
        c.outer_enu_mps[:, 2], 1000 * np.tanh(np.array([0.25 * 10.0, -0.25 * 10.0]) / 1000)
    )


def test_goal_velocity_is_fed_forward():
    params = SwarmParams(
        potential=PAPER,
        gains=GainParams(k_x_max=0.0, k_y_max=0.0, k_z=0.0),
        saturation=SaturationParams("per_axis"),
    )
    goal = Goal([0.0, 0.0, 0.0], velocity_enu_mps=[1.0, -2.0, 0.5])
    c = swarm_command(SwarmState.from_positions([[3.0, 4.0, 5.0]]), goal, params)
    np.testing.assert_allclose(c.outer_enu_mps[0], 6.0 * np.tanh(np.array([1.0, -2.0, 0.5]) / 6))


def test_variable_gain_range_and_position_gains():
    g = GainParams(k_x_max=1.2, k_y_max=0.6)
    k = swarm_gain(9.3629, np.array([9.3629, 19.3629, 1e6]), g)
    assert k[0] == pytest.approx(3 * np.tanh(1 / 3))
    assert k[1] == pytest.approx(3 * np.tanh(np.e / 3))
    assert k[2] == pytest.approx(3.0)
    pos = np.array([[0.0, 0, 0], [40.0, 0, 0]])
    c = swarm_command(
        SwarmState.from_positions(pos), Goal([100.0, 0, 0]), SwarmParams(potential=PAPER, gains=g)
    )
    delta_av = 40.0
    assert c.delta_av_m == pytest.approx([delta_av, delta_av])
    assert c.k_pot[0] == pytest.approx(3 * np.tanh(np.exp(abs(9.3629 - 40.0) / 10) / 3), rel=1e-4)


def test_lone_agent_flies_at_full_position_gain():
    params = SwarmParams(potential=PAPER, sensing=SensingParams(comm_range_m=40.0))
    pos = np.array([[0.0, 0, 0], [10.0, 0, 0], [200.0, 0, 0]])
    c = swarm_command(SwarmState.from_positions(pos), Goal([150.0, 0, 0]), params)
    assert c.n_neighbours.tolist() == [1, 1, 0]
    assert c.k_pot[2] == pytest.approx(3 * np.tanh(1 / 3))
    np.testing.assert_allclose(c.centre_enu_m[2], pos[2])
    assert np.all(c.r_pot_enu_mps[2] == 0.0)


def test_invalid_rows_are_neither_heard_nor_commanded():
    pos = np.array([[0.0, 0, 0], [15.0, 0, 0], [0.0, 15.0, 0]])
    valid = np.array([True, False, True])
    params = SwarmParams(potential=PAPER)
    goal = Goal([50.0, 0, 0])
    full = swarm_command(SwarmState.from_positions(pos, valid=valid), goal, params)
    only = swarm_command(SwarmState.from_positions(pos[valid]), goal, params)
    assert np.all(full.vel_cmd_enu_mps[1] == 0.0)
    np.testing.assert_allclose(full.vel_cmd_enu_mps[valid], only.vel_cmd_enu_mps)


def test_state_rejects_bad_arrays():
    with pytest.raises(ParameterError, match="pos_enu_m"):
        SwarmState.from_positions(np.zeros((3, 2)))
    with pytest.raises(ParameterError, match="pos_enu_m"):
        SwarmState.from_positions([[0.0, np.nan, 0.0]])
    with pytest.raises(ParameterError, match="ids"):
        SwarmState.from_positions(np.zeros((2, 3)), ids=[4, 4])
    with pytest.raises(ParameterError, match="own_pos_enu_m"):
        agent_command([0.0, 0.0], np.zeros((0, 3)), Goal(), SwarmParams(potential=PAPER))


def test_state_arrays_are_read_only_copies():
    pos = np.zeros((2, 3))
    s = SwarmState.from_positions(pos)
    pos[0, 0] = 99.0
    assert s.pos_enu_m[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        s.pos_enu_m[0, 0] = 1.0


def test_position_gains_divide_by_the_swarm_gain():
    """Eq. 10-11: k_x = k_x_max / k_pot and k_y = k_y_max / k_pot, each with its own maximum."""
    pos = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0]])  # far from delta: k_pot well above 1
    gains = GainParams(k_x_max=0.2, k_y_max=0.05, k_z=0.0)
    params = SwarmParams(
        potential=PAPER,
        gains=gains,
        saturation=SaturationParams("per_axis", outer_max_mps=1e6, total_max_mps=None),
    )
    goal = Goal([115.0, -40.0, 0.0])
    c = swarm_command(SwarmState.from_positions(pos), goal, params)
    k_pot = c.k_pot[0]
    assert k_pot > 1.5
    centre = pos.mean(axis=0)
    expected_x = 1e6 * np.tanh((gains.k_x_max / k_pot) * (goal.position_enu_m[0] - centre[0]) / 1e6)
    expected_y = 1e6 * np.tanh((gains.k_y_max / k_pot) * (goal.position_enu_m[1] - centre[1]) / 1e6)
    assert c.outer_enu_mps[0, 0] == pytest.approx(expected_x, rel=1e-9)
    assert c.outer_enu_mps[0, 1] == pytest.approx(expected_y, rel=1e-9)


def test_empty_and_all_invalid_swarms_give_empty_or_zero_commands():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        empty = swarm_command(
            SwarmState.from_positions(np.zeros((0, 3))), Goal(), SwarmParams(potential=PAPER)
        )
        assert empty.vel_cmd_enu_mps.shape == (0, 3)
        none_valid = SwarmState.from_positions(np.ones((2, 3)), valid=np.zeros(2, dtype=bool))
        c = swarm_command(none_valid, Goal(), SwarmParams(potential=PAPER))
        assert np.all(c.vel_cmd_enu_mps == 0.0)


def test_agent_command_checks_its_inputs():
    with pytest.raises(ParameterError, match="others_pos_enu_m"):
        agent_command([0.0, 0.0, 0.0], np.zeros((3, 2)), Goal(), SwarmParams(potential=PAPER))
    with pytest.raises(ParameterError, match="others_pos_enu_m"):
        agent_command([0.0, 0.0, 0.0], np.zeros(6), Goal(), SwarmParams(potential=PAPER))
    with pytest.raises(ParameterError, match="goal"):
        agent_command(
            [0.0, 0.0, 0.0], np.zeros((0, 3)), [1.0, 2.0, 3.0], SwarmParams(potential=PAPER)
        )
    with pytest.raises(ParameterError, match="params"):
        swarm_command(SwarmState.from_positions(np.zeros((1, 3))), Goal(), None)
    alone = agent_command([1.0, 2.0, 3.0], [], Goal([1.0, 2.0, 3.0]), SwarmParams(potential=PAPER))
    assert np.all(alone.vel_cmd_enu_mps == 0.0)


def test_default_total_limit_bounds_a_spread_out_swarm():
    pos = np.random.default_rng(5).uniform(-200.0, 200.0, (100, 3))
    c = swarm_command(
        SwarmState.from_positions(pos), Goal([1e4, 0.0, 0.0]), SwarmParams(potential=PAPER)
    )
    raw = c.outer_enu_mps + c.k_pot[:, None] * c.r_pot_enu_mps
    assert np.linalg.norm(raw, axis=1).max() > 100.0  # what the laws alone would ask for
    assert np.linalg.norm(c.vel_cmd_enu_mps, axis=1).max() <= 15.0 + 1e-9
