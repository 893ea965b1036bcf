"""Offline point-mass checks of the laws: the paper's Case I and the obstacle behaviours."""

import itertools

import numpy as np
import pytest

from scenarios import load_scenario
from scenarios.pointmass import run_point_mass, simulate_point_mass
from swarm_core import (
    GainParams,
    Goal,
    ObstacleParams,
    ObstacleSet,
    PotentialParams,
    SaturationParams,
    Sphere,
    SwarmParams,
    SwarmState,
)
from swarm_core.obstacles import surface_geometry

PAPER = PotentialParams(law="paper")  # these tests check the paper's own law


def _pair_distances(pos):
    return np.array(
        [np.linalg.norm(pos[i] - pos[j]) for i, j in itertools.combinations(range(3), 2)]
    )


def test_case1_forms_equilateral_triangle_at_delta_and_centre_stays():
    scenario = load_scenario("case1")
    assert scenario.duration_s == pytest.approx(120.0)
    assert scenario.state.n == 3
    run = run_point_mass(scenario)
    delta = scenario.params.potential.delta_m
    assert delta == pytest.approx(9.363, abs=1e-3)
    start = _pair_distances(run.pos_enu_m[0])
    assert np.all(np.abs(start - delta) / delta > 0.2), "case1 must start away from formation"
    final = _pair_distances(run.pos_enu_m[-1])
    assert np.all(np.abs(final - delta) / delta < 0.01), final
    centre = run.pos_enu_m.mean(axis=1)
    assert np.abs(centre - centre[0]).max() < 1e-9  # Th1: the centre does not move


@pytest.mark.parametrize("seed", range(5))
def test_aggregation_from_random_starts(seed):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-20.0, 20.0, (3, 3))
    params = SwarmParams(potential=PAPER, gains=GainParams(k_x_max=0.0, k_y_max=0.0, k_z=0.0))
    run = simulate_point_mass(
        SwarmState.from_positions(pos), Goal(), params, duration_s=120.0, dt_s=0.05
    )
    final = _pair_distances(run.pos_enu_m[-1])
    assert np.all(np.abs(final - params.potential.delta_m) < 0.01 * params.potential.delta_m)


# A goal 100 m east behind a sphere: the goal command saturates at 6 m/s, and the
# obstacle's peak push (b_obs = 2, c_obs = 100: 8.6 m/s) is stronger.
SPHERE = ObstacleSet((Sphere([50.0, 0.0, 10.0], 5.0),))
GOAL = Goal([100.0, 0.0, 10.0])
STRONG = ObstacleParams(b_obs=2.0, c_obs=100.0)


def _fly(start, obstacle_params, duration_s=80.0):
    params = SwarmParams(
        potential=PAPER, obstacle=obstacle_params, saturation=SaturationParams("norm")
    )
    assert obstacle_params.peak_speed_mps > params.saturation.outer_max_mps
    state = SwarmState.from_positions(np.array([start], dtype=float))
    return simulate_point_mass(
        state, GOAL, params, duration_s=duration_s, dt_s=0.02, obstacles=SPHERE
    )


def _min_surface_distance(run):
    d, _ = surface_geometry(run.pos_enu_m.reshape(-1, 3), SPHERE)
    return float(d.min())


@pytest.mark.parametrize(
    "start",
    [[0.0, 0.0, 10.0], [0.0, 3.0, 10.0], [0.0, -2.0, 14.0], [20.0, 0.5, 6.0], [50.0, -40.0, 10.0]],
)
def test_repulsion_keeps_agent_out_of_sphere(start):
    run = _fly(start, STRONG)
    assert _min_surface_distance(run) > 0.0


def test_pure_repulsion_stalls_head_on():
    run = _fly([0.0, 0.0, 10.0], STRONG)
    final = run.pos_enu_m[-1, 0]
    assert final[0] < 45.0  # stuck in front of the obstacle
    assert abs(final[1]) < 1e-9
    assert abs(final[2] - 10.0) < 1e-9
    assert np.linalg.norm(run.vel_enu_mps[-2, 0]) < 1e-3  # and at rest


def test_normal_term_turns_head_on_stall_into_a_pass():
    run = _fly([0.0, 0.0, 10.0], ObstacleParams(b_obs=2.0, c_obs=100.0, normal_enabled=True))
    final = run.pos_enu_m[-1, 0]
    assert np.linalg.norm(final - GOAL.position_enu_m) < 1.0  # arrived behind the obstacle
    assert _min_surface_distance(run) > 0.0
    passed = run.pos_enu_m[:, 0, 0] > 50.0
    assert passed.any()
    assert run.pos_enu_m[np.argmax(passed), 0, 1] < 0.0  # head-on tie: veered right (south)
