"""The large-swarm law: the lattice pair force, the consensus centre, and a 50-agent flight."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from strategies import positions

from swarm_core import (
    GainParams,
    Goal,
    ObstacleParams,
    ObstacleSet,
    PotentialParams,
    SaturationParams,
    SensingParams,
    Sphere,
    SwarmParams,
    SwarmState,
    agent_command,
    agents_command,
    consensus,
    lattice,
    swarm_command,
)
from swarm_core.neighbours import scatter_rows

LAT = PotentialParams(law="lattice")
DELTA = LAT.delta_m
GOAL = Goal([150.0, -30.0, 10.0])


def test_force_is_zero_at_delta_attracts_inside_the_range_and_is_zero_beyond():
    assert lattice.pair_force(DELTA, LAT) == pytest.approx(0.0, abs=1e-12)
    inside = np.linspace(1.001, LAT.lattice_range - 1e-3, 200) * DELTA
    assert (lattice.pair_force(inside, LAT) > 0).all()
    beyond = np.array([1.0, 1.0001, 1.5, 3.0, 100.0]) * LAT.lattice_range * DELTA
    assert (lattice.pair_force(beyond, LAT) == 0).all()
    assert (lattice.pair_weight(beyond, LAT) == 0).all()


def test_slope_at_delta_is_the_gain_and_the_taper_is_continuous():
    p = PotentialParams(law="lattice", lattice_gain_per_s=0.7)
    h = 1e-6
    slope = (lattice.pair_force(DELTA + h, p) - lattice.pair_force(DELTA - h, p)) / (2 * h)
    assert slope == pytest.approx(0.7, rel=1e-6)
    d = np.linspace(0.5, 2.0, 20001) * DELTA
    assert np.abs(np.diff(lattice.pair_force(d, p))).max() < 1e-2  # no jump (steepest: 3e-3)
    assert lattice.bump(1.2 * DELTA, p) == 1.0
    assert lattice.bump(p.lattice_range * DELTA, p) == 0.0


def test_repulsion_grows_as_the_distance_shrinks_and_stays_finite():
    d = np.geomspace(1.0, 1e-3, 400) * DELTA
    f = lattice.pair_force(d, LAT)
    assert (f[1:] < 0).all()
    grows = d > lattice.MIN_SCALED_DISTANCE * DELTA
    assert (np.diff(f[grows]) < 0).all()  # ever more repulsive down to the cap
    assert np.isfinite(f).all()
    assert np.isfinite(lattice.pair_weight(np.array([0.0, 1e-300]), LAT)).all()
    # Two agents on top of each other: no direction, no push, no NaN.
    out = swarm_command(SwarmState.from_positions(np.zeros((2, 3))), GOAL, SwarmParams(LAT))
    assert np.isfinite(out.vel_cmd_enu_mps).all()


def test_the_paper_law_is_untouched_by_the_consensus_arguments():
    pos = np.random.default_rng(3).uniform(-30, 30, (8, 3))
    paper = PotentialParams(law="paper")
    params = SwarmParams(potential=paper, sensing=SensingParams(comm_range_m=25.0))
    plain = swarm_command(SwarmState.from_positions(pos), GOAL, params)
    given_state = swarm_command(
        SwarmState.from_positions(pos),
        GOAL,
        params,
        centre_prev_enu_m=pos + 5.0,
        pos_prev_enu_m=pos - 1.0,
    )
    for name in plain.__slots__:
        assert np.array_equal(getattr(plain, name), getattr(given_state, name))


def test_lattice_gain_is_one_and_position_gain_full():
    pos = np.array([[0.0, 0, 10], [3.0, 0, 10], [40.0, 0, 10]])
    out = swarm_command(SwarmState.from_positions(pos), GOAL, SwarmParams(LAT))
    assert (out.k_pot == 1.0).all()


sensing = st.sampled_from(
    [
        SensingParams(),
        SensingParams(comm_range_m=25.0),
        SensingParams(comm_range_m=30.0, k_nearest=3),
        SensingParams(k_nearest=2),
    ]
)
potentials = st.sampled_from(
    [LAT, PotentialParams(law="lattice", lattice_gain_per_s=2.5, lattice_range=2.5)]
)
saturation = st.sampled_from(
    [SaturationParams("per_axis"), SaturationParams("norm", total_max_mps=4.0)]
)
OBSTACLES = ObstacleSet((Sphere([20.0, 5.0, 10.0], 3.0),))


@given(
    positions(1, 10),
    sensing,
    potentials,
    saturation,
    st.booleans(),
    st.integers(0, 2**32 - 1),
)
def test_lattice_batched_decentralised_and_single_agent_agree(pos, sens, pot, sat, gain, seed):
    """swarm_command == agents_command == agent_command, row by row, consensus state included."""
    params = SwarmParams(
        potential=pot,
        sensing=sens,
        saturation=sat,
        gains=GainParams() if gain else GainParams(variable=False, k_x_max=0.3, k_y_max=0.3),
        obstacle=ObstacleParams(normal_enabled=True),
    )
    rng = np.random.default_rng(seed)
    n = pos.shape[0]
    centre_prev = pos.mean(axis=0) + rng.normal(0, 5, (n, 3))
    centre_prev[rng.random(n) < 0.3] = np.nan  # some just joined
    pos_prev = pos + rng.normal(0, 1, (n, 3))
    pos_prev[rng.random(n) < 0.2] = np.nan
    batched = swarm_command(
        SwarmState.from_positions(pos),
        GOAL,
        params,
        OBSTACLES,
        centre_prev_enu_m=centre_prev,
        pos_prev_enu_m=pos_prev,
    )
    received = rng.random((n, n)) < 0.7
    np.fill_diagonal(received, False)
    others = np.where(received[..., None], np.broadcast_to(pos, (n, n, 3)), np.nan)
    others_c = np.where(received[..., None], np.broadcast_to(centre_prev, (n, n, 3)), np.nan)
    masked = agents_command(
        pos,
        others,
        received,
        GOAL,
        params,
        OBSTACLES,
        own_centre_prev_enu_m=centre_prev,
        own_pos_prev_enu_m=pos_prev,
        others_centre_enu_m=others_c,
    )
    for i in range(n):
        rest = np.delete(np.arange(n), i)
        kw = {"own_centre_prev_enu_m": centre_prev[i], "own_pos_prev_enu_m": pos_prev[i]}
        everyone = agent_command(
            pos[i], pos[rest], GOAL, params, OBSTACLES, others_centre_enu_m=centre_prev[rest], **kw
        )
        got = received[i]
        one = agent_command(
            pos[i], pos[got], GOAL, params, OBSTACLES, others_centre_enu_m=centre_prev[got], **kw
        )
        for name in ("vel_cmd_enu_mps", "r_pot_enu_mps", "centre_enu_m"):
            np.testing.assert_allclose(
                getattr(everyone, name)[0], getattr(batched, name)[i], rtol=1e-9, atol=1e-7
            )
            np.testing.assert_allclose(
                getattr(one, name)[0], getattr(masked, name)[i], rtol=1e-9, atol=1e-7
            )
        assert everyone.n_neighbours[0] == batched.n_neighbours[i]
        assert one.n_neighbours[0] == masked.n_neighbours[i]


def test_invalid_rows_get_no_estimate_and_start_afresh():
    pos = np.array([[0.0, 0, 10], [9.0, 0, 10], [0.0, 9, 10]])
    state = SwarmState.from_positions(pos, valid=np.array([True, False, True]))
    params = SwarmParams(LAT, sensing=SensingParams(comm_range_m=30.0))
    out = swarm_command(state, GOAL, params, centre_prev_enu_m=pos, pos_prev_enu_m=pos)
    assert np.isnan(out.centre_enu_m[1]).all()
    assert np.isfinite(out.centre_enu_m[[0, 2]]).all()
    again = swarm_command(
        SwarmState.from_positions(pos), GOAL, params, centre_prev_enu_m=out.centre_enu_m
    )
    assert np.allclose(again.centre_enu_m[1], pos.mean(axis=0))  # its local mean


def _ring_edges(n: int, hops: int) -> tuple[np.ndarray, np.ndarray]:
    src = np.repeat(np.arange(n), 2 * hops)
    offsets = np.tile(np.r_[np.arange(1, hops + 1), -np.arange(1, hops + 1)], n)
    return src, (src + offsets) % n


def test_consensus_tracks_a_rigidly_translating_swarm_exactly():
    rng = np.random.default_rng(5)
    pos = rng.uniform(-50, 50, (30, 3))
    src, dst = _ring_edges(30, 2)
    # Started at the mean, without leak, it stays on the mean of a translating swarm.
    c = np.broadcast_to(pos.mean(axis=0), pos.shape).copy()
    p = pos.copy()
    for _ in range(200):
        step = rng.normal(0, 1, 3)
        new = p + step
        c = consensus.edge_update(c, new, p, src, dst, np.zeros_like(p), 0.0)
        p = new
        np.testing.assert_allclose(c, np.broadcast_to(p.mean(axis=0), p.shape), atol=1e-9)
    # From any start, with the leak: the translating swarm's estimates are the
    # static swarm's plus the translation, step for step.
    static = moving = rng.normal(0, 10, pos.shape)
    p = pos.copy()
    for _ in range(100):
        step = rng.normal(0, 1, 3)
        new = p + step
        local = lambda q: (q + scatter_rows(src, q[dst], 30)) / 5.0  # noqa: E731
        static = consensus.edge_update(static, pos, pos, src, dst, local(pos), 0.02)
        moving = consensus.edge_update(moving, new, p, src, dst, local(new), 0.02)
        p = new
        np.testing.assert_allclose(moving - static, np.broadcast_to(p - pos, p.shape), atol=1e-9)


def test_consensus_converges_to_the_mean_on_a_connected_static_graph():
    rng = np.random.default_rng(6)
    pos = rng.uniform(-50, 50, (40, 3))
    src, dst = _ring_edges(40, 3)  # connected, every agent hears six
    c = pos.copy()  # each starts at its own position
    for _ in range(3000):
        c = consensus.edge_update(c, pos, pos, src, dst, pos, 0.0)
    np.testing.assert_allclose(c, np.broadcast_to(pos.mean(axis=0), pos.shape), atol=1e-6)
    # Uneven hearing: they still agree, on the mean weighted by 1 + the number heard.
    pairs = cKDTree(pos).query_pairs(45.0, output_type="ndarray")
    src, dst = np.r_[pairs[:, 0], pairs[:, 1]], np.r_[pairs[:, 1], pairs[:, 0]]
    weight = 1.0 + np.bincount(src, minlength=40)
    c = pos.copy()
    for _ in range(3000):
        c = consensus.edge_update(c, pos, pos, src, dst, pos, 0.0)
    expected = (weight[:, None] * pos).sum(axis=0) / weight.sum()
    np.testing.assert_allclose(c, np.broadcast_to(expected, pos.shape), atol=1e-6)


def test_consensus_replaces_what_is_unknown_and_the_leak_bounds_a_common_error():
    pos = np.array([[0.0, 0, 0], [10.0, 0, 0], [20.0, 0, 0]])
    src, dst = np.array([0, 1, 1, 2]), np.array([1, 0, 2, 1])
    local = np.array([[5.0, 0, 0], [10.0, 0, 0], [15.0, 0, 0]])
    prev = np.array([[1.0, 2, 3], [np.nan, 0, 0], [7.0, 7, 7]])
    c = consensus.edge_update(prev, pos, None, src, dst, local, 0.0)
    np.testing.assert_allclose(c[1], local[1])  # no estimate yet: its local mean
    np.testing.assert_allclose(c[0], (prev[0] + pos[1]) / 2)  # neighbour 1 counts with its position
    assert np.isfinite(c).all()
    # Everybody wrong by the same 100 m: pure consensus keeps it, the leak removes it.
    c0 = np.broadcast_to(pos.mean(axis=0) + 100.0, pos.shape)
    kept, leaked = c0.copy(), c0.copy()
    for _ in range(2000):
        kept = consensus.edge_update(kept, pos, pos, src, dst, local, 0.0)
        leaked = consensus.edge_update(leaked, pos, pos, src, dst, local, 0.02)
    assert np.abs(kept - pos.mean(axis=0)).max() > 99.0
    assert np.abs(leaked - pos.mean(axis=0)).max() < 5.0


def test_fifty_agents_fly_a_regular_lattice_to_the_goal():
    """Point masses at 20 Hz, 12 m grid, 30 m range: nn spacing at delta, centre on the goal."""
    n, dt = 50, 0.05
    side = int(np.ceil(np.sqrt(n)))
    g = np.array([(i % side, i // side) for i in range(n)], float) * 12.0
    pos = np.c_[g - g.mean(axis=0), np.full(n, 10.0)]
    params = SwarmParams(
        potential=LAT,
        sensing=SensingParams(comm_range_m=30.0),
        saturation=SaturationParams("norm", total_max_mps=15.0),
    )
    centre, prev, min_sep = None, None, np.inf
    for _ in range(round(90.0 / dt)):
        out = swarm_command(
            SwarmState.from_positions(pos),
            GOAL,
            params,
            centre_prev_enu_m=centre,
            pos_prev_enu_m=prev,
        )
        centre, prev = out.centre_enu_m, pos
        pos = pos + out.vel_cmd_enu_mps * dt
        min_sep = min(min_sep, cKDTree(pos).query(pos, k=2)[0][:, 1].min())
    nn = cKDTree(pos).query(pos, k=2)[0][:, 1]
    assert np.median(nn) == pytest.approx(DELTA, rel=0.10)
    assert min_sep > 0.7 * DELTA
    assert np.linalg.norm(pos.mean(axis=0) - GOAL.position_enu_m) < 1.0
