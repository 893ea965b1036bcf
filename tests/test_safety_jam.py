"""The safety filter in a jam: its rows never conflict, and the separation holds.

Under the model the filter assumes (each vehicle tracks its command with a first-order
lag of at most ``tracking_tau_s``, down to a point mass, the command held for one
period; every state heard now), braking is always allowed: in a state where every row's
gap is non-negative, zero velocity meets every row, so each agent's problem has a
solution, and a row already behind its gap is capped at braking rather than left to
conflict. These tests pack clusters of 20 to 60 agents at the separation limit between
walls and above the floor, push them at one point every period, and check that no agent's
problem is ever infeasible and that no pair, wall or floor is ever passed.

Such a jam's problems are degenerate: an agent at the limit from neighbours on opposite
sides is left a sliver of commands, or u = 0 alone, and the QP solver once called some of
them infeasible (the agent then took the least violating command, which passed its
neighbours). The filter now finds a command that meets every row wherever u = 0 does.
"""

from types import SimpleNamespace

import daqp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swarm_core import SafetyParams, safety
from swarm_core.barriers import Walls
from swarm_core.safety import SafetyResult, filter_agents

P = SafetyParams(floor_m=0.0)
LIMIT_M = P.min_separation_m
DT = 0.05
SUB = 10
TOL_M = 1e-6  # the QP solver's feasibility tolerance, in metres over a period
BOX = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])


def _lattice(n: int, spacing_m: float, layers: int, rng: np.random.Generator) -> np.ndarray:
    """n points of a square lattice (``layers`` deep) at ``spacing_m``, the floor's height
    under the lowest, shuffled so that the cluster has no favoured order."""
    per = int(np.ceil(n / layers))
    side = int(np.ceil(np.sqrt(per)))
    idx = np.arange(n)
    z, rest = np.divmod(idx, side * side)
    y, x = np.divmod(rest, side)
    pts = np.c_[x, y, z].astype(float) * spacing_m
    return pts[rng.permutation(n)]


def _walls(pos: np.ndarray, slack_m: float) -> Walls:
    """A box around the cluster, ``slack_m`` beyond its outermost agents."""
    lo, hi = pos[:, :2].min(axis=0) - slack_m, pos[:, :2].max(axis=0) + slack_m
    offsets = np.array([lo[0], -hi[0], lo[1], -hi[1]])
    r = pos.shape[0]
    return Walls(
        normals=np.broadcast_to(BOX, (r, 4, 3)).copy(),
        offsets_m=np.broadcast_to(offsets, (r, 4)).copy(),
        mask=np.ones((r, 4), dtype=bool),
    )


def _filter(pos, vel, nominal, walls: Walls, hold_s: float = DT) -> SafetyResult:
    """Every agent with every other as a neighbour (states heard now), each command
    held ``hold_s`` (the period, or a late loop's longer hold)."""
    r = pos.shape[0]
    others = np.array([[j for j in range(r) if j != i] for i in range(r)])
    return filter_agents(
        pos,
        vel,
        nominal,
        pos[others],
        vel[others],
        np.zeros(others.shape),
        np.ones(others.shape, dtype=bool),
        dt_s=DT,
        params=P,
        walls=walls,
        hold_s=None if hold_s == DT else np.full(r, hold_s),
    )


def _fly(pos, vel, cmd, tau: float):
    """One period of the lag tau (tau = 0: a point mass), exactly; the smallest pair
    distance and wall / floor clearance on the way, sampled SUB times."""
    h = DT / SUB
    closest, lowest = np.inf, np.inf
    for _ in range(SUB):
        if tau == 0.0:
            pos, vel = pos + cmd * h, cmd.copy()
        else:
            decay = np.exp(-h / tau)
            pos = pos + cmd * h + (vel - cmd) * tau * (1.0 - decay)
            vel = cmd + (vel - cmd) * decay
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        np.fill_diagonal(d, np.inf)
        closest = min(closest, float(d.min()))
        lowest = min(lowest, float(pos[:, 2].min()))
    return pos, vel, closest, lowest


def _clearance(pos: np.ndarray, walls: Walls) -> float:
    return float((np.einsum("rmj,rj->rm", walls.normals, pos) - walls.offsets_m).min())


@settings(max_examples=40, deadline=None)
@given(
    st.integers(20, 60),
    st.integers(1, 3),
    st.integers(0, 2**32 - 1),
    st.floats(1.0, 15.0),
    st.sampled_from([0.0, 0.5 * P.tracking_tau_s, P.tracking_tau_s]),
)
def test_a_cluster_at_the_limit_pushed_at_one_point_never_conflicts(n, layers, seed, speed, tau):
    """Closed loop: 20-60 agents at exactly the limit, between walls at their outermost
    and the floor under the lowest, each told every period to fly at ``speed`` through a
    point (the centre, or a corner: into a wall), flown over lags from 0 to tau."""
    rng = np.random.default_rng(seed)
    pos = _lattice(n, LIMIT_M, layers, rng) + np.array([0.0, 0.0, P.floor_m])
    vel = np.zeros_like(pos)
    walls = _walls(pos, 0.0)
    target = pos.mean(axis=0) if seed % 2 else pos.min(axis=0)
    for _ in range(30):
        towards = target - pos + rng.normal(0, 0.5, pos.shape)
        nominal = speed * towards / np.linalg.norm(towards, axis=1, keepdims=True)
        out = _filter(pos, vel, nominal, walls)
        assert not out.infeasible.any()
        pos, vel, closest, lowest = _fly(pos, vel, out.vel_cmd_enu_mps, tau)
        assert closest >= LIMIT_M - TOL_M
        assert lowest >= P.floor_m - TOL_M
        assert _clearance(pos, walls) >= -TOL_M


@settings(max_examples=40, deadline=None)
@given(
    st.integers(20, 60),
    st.integers(0, 2**32 - 1),
    st.floats(0.0, 3.0),
    st.floats(0.0, 12.0),
    st.booleans(),
    st.sampled_from([DT, 2 * DT, 0.4]),
)
def test_braking_meets_every_row_of_a_safe_state(n, seed, extra_m, speed, together, hold):
    """Zero velocity passes the filter untouched wherever every row's gap is non-negative,
    however the agents move: in particular agents flying together in line (``together``:
    one common velocity, the case a split at the pair's mean once left conflicting), and
    over a late loop's longer hold as over the period."""
    rng = np.random.default_rng(seed)
    pos = _lattice(n, LIMIT_M + extra_m, 2, rng) + rng.uniform(0, 0.2, (n, 3))
    pos[:, 2] += P.floor_m + 0.5
    if together:
        vel = np.broadcast_to(rng.normal(0, 1, 3), (n, 3)) * speed
    else:
        vel = rng.normal(0, 1, (n, 3)) * speed / np.sqrt(3)
    walls = _walls(pos, 0.5)
    zero = np.zeros_like(pos)
    out = _filter(pos, vel, zero, walls, hold)
    for _ in range(8):  # slow them down until the state is in the filter's safe set
        if out.min_gap_m.min() >= 0.0:
            break
        vel = vel / 2.0
        out = _filter(pos, vel, zero, walls, hold)
    assume(out.min_gap_m.min() >= 0.0)
    assert not out.changed.any()
    assert not out.infeasible.any()
    assert not out.braking.any()


def _boxed() -> tuple[np.ndarray, np.ndarray, Walls]:
    """Agent 0 at the limit from three still neighbours, two on opposite sides along x
    (their directions 6e-5 rad off the x axis, on opposite sides of it, so climbing
    closes on one of them) and one on its -y side, and a wall at the agent on its +y
    side: its only commands are all but u = 0. Positions, velocities, walls."""
    at = np.array([0.0, 0.0, 5.0])
    out = [at - 2.0 * np.array([1, 0, 6.1e-5]), at + 2.0 * np.array([1, 0, 6.33e-5])]
    pos = np.array([at, *out, at - 2.0 * np.array([0, 1, 5.7e-5])])
    minus_y = np.array([[[0.0, -1.0, 0.0]]])
    wall = Walls(normals=minus_y, offsets_m=np.zeros((1, 1)), mask=np.ones((1, 1), dtype=bool))
    return pos, np.zeros_like(pos), wall


def _alone(pos, vel, nominal, walls: Walls) -> SafetyResult:
    """Agent 0's filter with the others as neighbours (states heard now)."""
    return filter_agents(
        pos[:1],
        vel[:1],
        nominal[None],
        pos[None, 1:],
        vel[None, 1:],
        np.zeros((1, len(pos) - 1)),
        np.ones((1, len(pos) - 1), dtype=bool),
        dt_s=DT,
        params=P,
        walls=walls,
    )


@pytest.mark.parametrize("tau", [0.0, P.tracking_tau_s])
def test_an_agent_boxed_in_at_the_limit_is_not_infeasible(tau):
    """The degenerate case the solver called infeasible (taken from the closed loop
    above): the law pushes the agent into its -y neighbour and up, and it must stay put."""
    nominal = np.array([-0.1493, -7.8711, 1.4223])
    pos, vel, wall = _boxed()
    out = _alone(pos, vel, nominal, wall)
    assert not out.infeasible.any()
    assert not out.braking.any()  # every gap is >= 0: nothing to give up
    cmd = out.vel_cmd_enu_mps
    assert np.linalg.norm(cmd) < 0.01  # its only commands are all but zero
    flown = pos.copy()
    flown[:1], _, _, _ = _fly(pos[:1], vel[:1], cmd, tau)
    d = np.linalg.norm(flown[1:] - flown[0], axis=1)
    assert d.min() >= LIMIT_M - TOL_M
    assert _clearance(flown[:1], wall) >= -TOL_M


def _failing_solve(*args, **kwargs):
    """A QP solver that finds nothing (flag -1, as DAQP on a jam's degenerate rows)."""
    return np.full(3, np.nan), np.nan, -1, {}


@settings(max_examples=20, deadline=None)
@given(
    st.integers(20, 40),
    st.integers(0, 2**32 - 1),
    st.floats(1.0, 15.0),
    st.sampled_from([0.0, P.tracking_tau_s]),
)
def test_where_the_solver_finds_nothing_the_rows_are_still_kept(n, seed, speed, tau):
    """The last resort, exercised: with a solver that never answers, every agent of a
    jam at the limit takes its law's command scaled towards zero until it meets every
    row, so none is infeasible and no pair, wall or floor is passed."""
    rng = np.random.default_rng(seed)
    pos = _lattice(n, LIMIT_M, 2, rng) + np.array([0.0, 0.0, P.floor_m])
    vel = np.zeros_like(pos)
    walls = _walls(pos, 0.0)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(safety, "daqp", SimpleNamespace(solve=_failing_solve))
        for _ in range(5):
            towards = pos.mean(axis=0) - pos + rng.normal(0, 0.5, pos.shape)
            nominal = speed * towards / np.linalg.norm(towards, axis=1, keepdims=True)
            out = _filter(pos, vel, nominal, walls)
            assert not out.infeasible.any()
            assert np.abs(out.vel_cmd_enu_mps).max() <= P.max_speed_mps
            pos, vel, closest, lowest = _fly(pos, vel, out.vel_cmd_enu_mps, tau)
            assert closest >= LIMIT_M - TOL_M
            assert lowest >= P.floor_m - TOL_M
            assert _clearance(pos, walls) >= -TOL_M
    assert daqp.solve is not _failing_solve
