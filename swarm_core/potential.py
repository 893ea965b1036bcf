"""Aggregation potential of equations 4-6: quadratic attraction, exponential repulsion.

For a pair at distance d,

    J_ij(d) = a d^2 / 2 + (b c / 2) exp(-d^2 / c)                      (eq. 4)

and agent i's steering velocity is minus the gradient over its neighbours,

    r_pot^i = -sum_j (r^i - r^j) [a - b exp(-||r^i - r^j||^2 / c)]     (eq. 5)

which vanishes at delta = sqrt(c ln(b / a)) (eq. 6). The pair weight
``a - b exp(-d^2 / c)`` is symmetric, so the commands of a pair are equal and
opposite and the swarm centre does not move (the paper's Th1).

Two evaluations give the same numbers: a dense one (everybody hears everybody:
one distance matrix and a matrix product) and one over directed edges
``(src, dst)`` meaning "src hears dst", used when a range or a nearest-neighbour
filter makes hearing sparse or one-sided.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.distance import cdist

from swarm_core.neighbours import scatter_rows
from swarm_core.params import PotentialParams


def pair_potential(dist_m: ArrayLike, potential: PotentialParams) -> np.ndarray:
    """J_ij of eq. 4 for distances ``dist_m`` (any shape), m^2/s."""
    d2 = np.square(np.asarray(dist_m, dtype=float))
    j: np.ndarray = 0.5 * potential.a * d2 + 0.5 * potential.b * potential.c * np.exp(
        -d2 / potential.c
    )
    return j


# exp() of arguments below about -708 underflows to subnormals, which numpy
# computes some 20 times slower; exp(-700) ~ 1e-304 is zero for every purpose here.
_EXP_FLOOR = -700.0
# Rows per block of the dense form: bounds memory at _BLOCK x N doubles per array.
_BLOCK = 512


def pair_weight(dist2_m2: ArrayLike, potential: PotentialParams) -> np.ndarray:
    """The bracket of eq. 5, a - b exp(-d^2 / c), from squared distances, 1/s.

    Positive beyond delta (attraction), negative inside it (repulsion).
    """
    x = np.asarray(dist2_m2, dtype=float) * (-1.0 / potential.c)
    np.maximum(x, _EXP_FLOOR, out=x)
    np.exp(x, out=x)
    x *= -potential.b
    x += potential.a
    out: np.ndarray = x
    return out


def dense_command(
    pos_enu_m: np.ndarray, potential: PotentialParams
) -> tuple[np.ndarray, np.ndarray]:
    """r_pot for every agent when all hear all, and each agent's summed distance to the others, m.

    Uses r_pot^i = -(r^i sum_j w_ij - sum_j w_ij r^j): a matrix product instead
    of an (N, N, 3) array of differences, in blocks of rows so memory stays
    bounded for large N. Positions are centred first so the two sums do not
    cancel large coordinates.
    """
    pos = pos_enu_m - pos_enu_m.mean(axis=0)
    n = pos.shape[0]
    r_pot = np.empty((n, 3))
    dist_sum = np.empty(n)
    for start in range(0, n, _BLOCK):
        rows = slice(start, min(start + _BLOCK, n))
        d2 = cdist(pos[rows], pos, "sqeuclidean")
        w = pair_weight(d2, potential)
        k = np.arange(rows.stop - start)
        w[k, start + k] = 0.0
        r_pot[rows] = w @ pos - pos[rows] * w.sum(axis=1)[:, None]
        np.sqrt(d2, out=d2)
        dist_sum[rows] = d2.sum(axis=1)
    return r_pot, dist_sum


def pair_command(
    pos_enu_m: np.ndarray, pairs: np.ndarray, potential: PotentialParams
) -> tuple[np.ndarray, np.ndarray]:
    """r_pot for every agent from unordered pairs (P, 2) that hear each other, and pair distances.

    The weight is symmetric, so each pair is evaluated once and its two equal
    and opposite pushes go to both agents.
    """
    n = pos_enu_m.shape[0]
    i, j = pairs[:, 0], pairs[:, 1]
    diff = pos_enu_m[i] - pos_enu_m[j]
    d2 = np.einsum("ij,ij->i", diff, diff)
    push = diff * (-pair_weight(d2, potential))[:, None]  # on i; -push on j
    r_pot = scatter_rows(np.concatenate([i, j]), np.concatenate([push, -push]), n)
    return r_pot, np.sqrt(d2)


def edge_command(
    pos_enu_m: np.ndarray, src: np.ndarray, dst: np.ndarray, potential: PotentialParams
) -> tuple[np.ndarray, np.ndarray]:
    """r_pot for every agent from directed edges, and each edge's distance, m.

    Agent ``src[e]`` is pushed or pulled by agent ``dst[e]``; an agent with no
    edge gets zero.
    """
    n = pos_enu_m.shape[0]
    diff = pos_enu_m[src] - pos_enu_m[dst]
    d2 = np.einsum("ij,ij->i", diff, diff)
    contrib = diff * (-pair_weight(d2, potential))[:, None]
    r_pot = scatter_rows(src, contrib, n)
    return r_pot, np.sqrt(d2)
