"""Swarm metrics: centre, J, separation, formation error, alignment."""

import itertools

import numpy as np
import pytest

from swarm_core import SensingParams, SwarmParams, SwarmState, swarm_metrics
from swarm_core.metrics import (
    min_separation,
    pair_potential_matrix,
    pairwise_distances,
    velocity_alignment,
)
from swarm_core.potential import pair_potential


def _triangle(side):
    return np.array([[0.0, 0, 5], [side, 0, 5], [side / 2, side * np.sqrt(3) / 2, 5]])


def test_formation_at_delta_has_zero_error_and_minimal_potential():
    params = SwarmParams()
    delta = params.potential.delta_m
    m = swarm_metrics(SwarmState.from_positions(_triangle(delta)), params)
    assert m.formation_error_m == pytest.approx(0.0, abs=1e-12)
    assert m.min_separation_m == pytest.approx(delta)
    assert m.total_potential == pytest.approx(3 * pair_potential(delta, params.potential))
    np.testing.assert_allclose(m.centre_enu_m, _triangle(delta).mean(axis=0))
    for side in (0.8 * delta, 1.2 * delta):
        other = swarm_metrics(SwarmState.from_positions(_triangle(side)), params)
        assert other.total_potential > m.total_potential
        assert other.formation_error_m == pytest.approx(abs(side - delta))


def test_total_potential_counts_out_of_range_pairs_at_bc_over_2():
    params = SwarmParams(sensing=SensingParams(comm_range_m=20.0))
    pos = np.array([[0.0, 0, 0], [10.0, 0, 0], [200.0, 0, 0]])
    m = swarm_metrics(SwarmState.from_positions(pos), params)
    assert m.n_pairs_in_range == 1
    expected = pair_potential(10.0, params.potential) + 2 * 12.5
    assert m.total_potential == pytest.approx(expected)
    assert m.formation_error_m == pytest.approx(abs(10.0 - params.potential.delta_m))
    j = pair_potential_matrix(pos, params.potential, 20.0)
    assert j[np.triu_indices(3, 1)].sum() == pytest.approx(m.total_potential)


def test_formation_error_is_nan_when_nobody_hears_anybody():
    params = SwarmParams(sensing=SensingParams(comm_range_m=5.0))
    m = swarm_metrics(SwarmState.from_positions(_triangle(50.0)), params)
    assert np.isnan(m.formation_error_m)
    assert m.n_pairs_in_range == 0


def test_min_separation_matches_brute_force():
    pos = np.random.default_rng(3).uniform(-50, 50, (40, 3))
    brute = min(np.linalg.norm(a - b) for a, b in itertools.combinations(pos, 2))
    assert min_separation(pos) == pytest.approx(brute)
    d = pairwise_distances(pos)
    assert d[np.triu_indices(40, 1)].min() == pytest.approx(brute)


def test_velocity_alignment():
    assert velocity_alignment(np.array([[1.0, 0, 0], [2.0, 0, 0]])) == pytest.approx(1.0)
    assert velocity_alignment(np.array([[1.0, 0, 0], [-1.0, 0, 0]])) == pytest.approx(0.0)
    assert velocity_alignment(np.array([[1.0, 0, 0], [0.0, 1.0, 0]])) == pytest.approx(
        np.sqrt(2) / 2
    )
    assert velocity_alignment(np.zeros((3, 3))) == 0.0


def test_invalid_agents_are_left_out():
    pos = np.vstack([_triangle(9.0), [[500.0, 0, 0]]])
    valid = np.array([True, True, True, False])
    m = swarm_metrics(SwarmState.from_positions(pos, valid=valid), SwarmParams())
    np.testing.assert_allclose(m.centre_enu_m, _triangle(9.0).mean(axis=0))
    assert m.n_pairs_in_range == 3


def test_formation_error_is_the_worst_pair_not_the_mean():
    params = SwarmParams()
    delta = params.potential.delta_m
    pos = np.array([[0.0, 0, 0], [delta, 0, 0], [0.0, delta + 3.0, 0]])
    m = swarm_metrics(SwarmState.from_positions(pos), params)
    worst = abs(np.hypot(delta, delta + 3.0) - delta)
    assert m.formation_error_m == pytest.approx(worst)


def test_alignment_of_three_agents():
    vel = np.array([[1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0]])
    assert velocity_alignment(vel) == pytest.approx(1.0 / 3.0)


def test_pair_potential_range_is_inclusive():
    pot = SwarmParams().potential
    pos = np.array([[0.0, 0, 0], [20.0, 0, 0]])
    j = pair_potential_matrix(pos, pot, comm_range_m=20.0)
    assert j[0, 1] == pytest.approx(pair_potential(20.0, pot))
    assert j[0, 1] != pytest.approx(12.5)


def test_metrics_for_a_large_swarm_without_range_use_no_edge_lists():
    pos = np.random.default_rng(1).uniform(-500, 500, (3000, 3))
    m = swarm_metrics(SwarmState.from_positions(pos), SwarmParams())
    assert m.n_pairs_in_range == 3000 * 2999 // 2
    assert m.min_separation_m == pytest.approx(min_separation(pos))
