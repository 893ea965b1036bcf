"""Aggregation law (eq. 4-6) and sensing limits: the paper's theorems as properties."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import positions

from swarm_core import (
    GainParams,
    Goal,
    PotentialParams,
    SensingParams,
    SwarmParams,
    SwarmState,
    swarm_command,
)
from swarm_core.metrics import pair_potential_matrix
from swarm_core.neighbours import neighbour_edges
from swarm_core.potential import dense_command, edge_command, pair_potential

PAPER = PotentialParams(law="paper")  # these tests check the paper's own law

PURE = GainParams(k_x_max=0.0, k_y_max=0.0, k_z=0.0)  # no goal pull: r_pot only


def _r_pot(pos, sensing=None):
    params = SwarmParams(potential=PAPER, gains=PURE, sensing=sensing or SensingParams())
    return swarm_command(SwarmState.from_positions(pos), Goal(), params).r_pot_enu_mps


@given(positions(2, 15))
def test_commands_sum_to_zero_dense(pos):
    r = _r_pot(pos)
    scale = np.abs(r).sum() + 1.0
    assert np.abs(r.sum(axis=0)).max() <= 1e-12 * scale


@given(positions(2, 15), st.floats(5.0, 80.0))
def test_commands_sum_to_zero_with_range(pos, range_m):
    r = _r_pot(pos, SensingParams(comm_range_m=range_m))
    scale = np.abs(r).sum() + 1.0
    assert np.abs(r.sum(axis=0)).max() <= 1e-12 * scale


@given(st.floats(0.0, 2 * np.pi), st.floats(-1.5, 1.5), st.floats(-100, 100), st.floats(-100, 100))
def test_pair_at_delta_gets_zero_command(azimuth, elevation, x0, y0):
    delta = SwarmParams(potential=PAPER).potential.delta_m
    u = np.array(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ]
    )
    p0 = np.array([x0, y0, 10.0])
    r = _r_pot(np.stack([p0, p0 + delta * u]))
    assert np.abs(r).max() < 1e-12 * (1 + np.abs(p0).max())


def test_attraction_outside_delta_repulsion_inside():
    delta = SwarmParams(potential=PAPER).potential.delta_m
    far = _r_pot(np.array([[0.0, 0, 0], [2 * delta, 0, 0]]))
    near = _r_pot(np.array([[0.0, 0, 0], [0.5 * delta, 0, 0]]))
    assert far[0, 0] > 0
    assert far[1, 0] < 0
    assert near[0, 0] < 0
    assert near[1, 0] > 0


def test_matches_equation_5_written_out():
    rng = np.random.default_rng(7)
    pos = rng.uniform(-30, 30, (6, 3))
    a, b, c = 0.03, 1.0, 25.0
    expected = np.zeros_like(pos)
    for i in range(6):
        for j in range(6):
            if i != j:
                y = pos[i] - pos[j]
                expected[i] -= y * (a - b * np.exp(-(y @ y) / c))
    np.testing.assert_allclose(_r_pot(pos), expected, rtol=1e-10, atol=1e-12)


@given(positions(2, 12), st.floats(5.0, 60.0))
def test_nothing_acts_beyond_range(pos, range_m):
    """Moving agents that are out of everyone's range changes nobody else's command."""
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
    np.fill_diagonal(d, np.inf)
    r = _r_pot(pos, SensingParams(comm_range_m=range_m))
    lonely = d.min(axis=1) > range_m
    assert np.all(r[lonely] == 0.0)
    # Removing an agent only changes the commands of the agents within its range.
    r_without = _r_pot(pos[1:], SensingParams(comm_range_m=range_m))
    unaffected = d[0, 1:] > range_m
    np.testing.assert_allclose(r_without[unaffected], r[1:][unaffected], atol=1e-12)


def test_range_is_inclusive_and_edges_symmetric():
    pos = np.array([[0.0, 0, 0], [20.0, 0, 0], [40.5, 0, 0]])
    src, dst = neighbour_edges(pos, 20.0, None)
    assert sorted(zip(src.tolist(), dst.tolist(), strict=True)) == [(0, 1), (1, 0)]


def test_k_nearest_keeps_the_closest():
    pos = np.array([[0.0, 0, 0], [5.0, 0, 0], [9.0, 0, 0], [30.0, 0, 0]])
    src, dst = neighbour_edges(pos, None, 1)
    heard = dict(zip(src.tolist(), dst.tolist(), strict=True))
    assert heard == {0: 1, 1: 2, 2: 1, 3: 2}
    src, dst = neighbour_edges(pos, 10.0, 2)
    heard_by_3 = dst[src == 3]
    assert heard_by_3.size == 0  # k-nearest never reaches past the range


@given(positions(2, 10))
def test_dense_and_edge_forms_agree(pos):
    pot = SwarmParams(potential=PAPER).potential
    dense, _ = dense_command(pos, pot)
    src, dst = neighbour_edges(pos, None, None)
    edges, _ = edge_command(pos, src, dst, pot)
    np.testing.assert_allclose(dense, edges, rtol=1e-9, atol=1e-10)


def test_out_of_range_pair_reports_bc_over_2():
    pot = SwarmParams(potential=PAPER).potential
    pos = np.array([[0.0, 0, 0], [10.0, 0, 0], [100.0, 0, 0]])
    j = pair_potential_matrix(pos, pot, comm_range_m=20.0)
    assert j[0, 2] == pytest.approx(12.5)
    assert j[1, 2] == pytest.approx(12.5)
    assert j[0, 1] == pytest.approx(pair_potential(10.0, pot))
    assert j[0, 0] == 0.0


def test_potential_minimum_is_at_delta():
    pot = SwarmParams(potential=PAPER).potential
    d = np.linspace(1.0, 30.0, 29001)
    assert d[np.argmin(pair_potential(d, pot))] == pytest.approx(pot.delta_m, abs=1e-3)


def test_k_nearest_with_coincident_agents_drops_only_self():
    pos = np.array([[0.0, 0, 0], [0.0, 0, 0], [0.0, 0, 0], [50.0, 0, 0]])
    src, dst = neighbour_edges(pos, None, 2)
    for i in range(4):
        heard = dst[src == i]
        assert i not in heard
        assert heard.size == 2
    assert sorted(dst[src == 0].tolist()) == [1, 2]
