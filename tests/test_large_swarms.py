"""Large swarms over the quadrotor model: the filter keeps 2 m and the centre still arrives.

Offline closed loop (scenarios.runner.fly, 20 Hz swarm loop over the 400 Hz
quadrotor model), the default law and safety filter, 30 m communication range.
"""

import numpy as np
import pytest

from scenarios.runner import QuadBackend, fly
from swarm_core import Goal, ObstacleSet, SaturationParams, SensingParams, SwarmParams
from swarm_core.metrics import nearest_neighbour_distances, nearest_neighbour_stats

PARAMS = SwarmParams(
    sensing=SensingParams(comm_range_m=30.0),
    saturation=SaturationParams(mode="norm", outer_max_mps=6.0, total_max_mps=15.0),
)
LIMIT_M = PARAMS.safety.min_separation_m


def _grid(n: int, spacing_m: float) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    i, j = np.divmod(np.arange(n), side)
    xy = np.c_[j, i] * spacing_m
    return np.c_[xy - xy.mean(axis=0), np.full(n, 10.0)]


def _random_starts(n: int, seed: int) -> np.ndarray:
    """Uniform in a disc as dense as 1 agent per 12 m^2, no two closer than 2.5 m."""
    rng = np.random.default_rng(seed)
    radius = np.sqrt(n * 12.0 / np.pi)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        p = rng.uniform(-radius, radius, 2)
        if np.linalg.norm(p) <= radius and all(np.linalg.norm(p - q) >= 2.5 for q in pts):
            pts.append(p)
    return np.c_[np.array(pts), rng.uniform(9.0, 11.0, n)]


def _fly(start: np.ndarray, goal, duration_s: float):
    n = start.shape[0]
    return fly(
        QuadBackend(start),
        np.arange(1, n + 1),
        Goal(position_enu_m=np.array(goal, dtype=float)),
        PARAMS,
        ObstacleSet(),
        duration_s=duration_s,
        control_rate_hz=20.0,
    )


def _closest(tr) -> float:
    return min(float(np.nanmin(nearest_neighbour_distances(p))) for p in tr.pos_enu_m)


@pytest.mark.parametrize(
    ("name", "start", "goal", "p5_min"),
    [
        # From a grid just beyond delta the lattice forms on the way: every nearest
        # neighbour near delta at the end.
        ("100 on a 12 m grid", lambda: _grid(100, 12.0), (150.0, -30.0, 10.0), 0.85),
        # Packed three to a delta (2.5 m apart at least), the crowd spreads out as it flies;
        # in 70 s it has not finished (p50 0.75 delta), but it is no crowd any more.
        ("250 random, dense", lambda: _random_starts(250, 7), (60.0, 40.0, 10.0), 0.5),
    ],
)
def test_a_large_swarm_keeps_its_distance_and_arrives(name, start, goal, p5_min):
    first = start()
    assert np.nanmin(nearest_neighbour_distances(first)) < 0.3 * PARAMS.potential.delta_m or (
        p5_min > 0.8
    )
    tr = _fly(first, goal, 70.0)
    assert _closest(tr) >= LIMIT_M, name
    err = np.linalg.norm(tr.centre_enu_m - np.array(goal), axis=1)
    assert err[-1] < 1.0, name
    end = nearest_neighbour_stats(tr.pos_enu_m[-1], PARAMS.potential.delta_m)
    assert end.p5 > p5_min, name


def test_the_paper_law_crushes_a_large_swarm_that_the_filter_then_holds_apart():
    """The paper's law at 50 agents: pairs at centimetres without the filter, >= 2 m with."""
    import dataclasses

    from swarm_core import PotentialParams, SafetyParams

    paper = dataclasses.replace(PARAMS, potential=PotentialParams(law="paper"))
    start, goal = _grid(50, 12.0), (150.0, -30.0, 10.0)
    n = start.shape[0]

    def run(params):
        return fly(
            QuadBackend(start),
            np.arange(1, n + 1),
            Goal(position_enu_m=np.array(goal)),
            params,
            ObstacleSet(),
            duration_s=30.0,
            control_rate_hz=20.0,
        )

    unsafe = run(dataclasses.replace(paper, safety=SafetyParams(enabled=False)))
    assert _closest(unsafe) < 0.5
    safe = run(paper)
    assert _closest(safe) >= LIMIT_M
    assert np.any(safe.cmd_enu_mps != safe.law_cmd_enu_mps)
