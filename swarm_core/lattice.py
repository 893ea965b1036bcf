"""The large-swarm pair law: a finite-range lattice force, zero at delta, unbounded repulsion.

The paper's eq. 5 sums a pull ``a d`` over every neighbour in range against a
bounded push, so the more agents, the denser the swarm (Gazi and Passino, 2003).
This law keeps a pair at delta whatever the number of agents. For a pair at
distance d, with x = d / delta, the force on agent i along (r^j - r^i)
(positive attracts) is

    f(d) = (g delta / 3) (x - 1 / x^2) rho(d)

- zero at delta, with slope g per second there (a pair 10% off delta is pushed
  or pulled at about 0.1 g delta m/s): g is ``PotentialParams.lattice_gain_per_s``;
- repulsion growing without bound as d -> 0 (Gazi and Passino, 2004), held at
  its value at :data:`MIN_SCALED_DISTANCE` delta so nothing overflows (the
  total command is clipped later anyway);
- ``rho`` is Olfati-Saber's bump: 1 up to :data:`TAPER_START` delta, then a
  smooth cosine to 0 at ``lattice_range`` delta, and 0 beyond, so only the
  first ring of a lattice acts and large swarms cannot compress.

The force is symmetric, so the commands of a pair are equal and opposite (the
swarm centre does not move). Agent i's steering is sum_j w(d_ij) (r^j - r^i)
with the pair weight w = f / d (1/s), evaluated in the same four forms as
:mod:`swarm_core.potential`: dense (all hear all), unordered pairs, directed
edges, and masked rows (the batched decentralised form does that inline with
:func:`pair_weight`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.distance import cdist

from swarm_core.neighbours import range_pairs, scatter_rows
from swarm_core.params import PotentialParams

MIN_SCALED_DISTANCE = 0.05
"""Closer than this many delta the push holds its value there, 399.95 g delta / 3 (dimensionless).

At the default gain that is about 1,250 m/s: far above any command limit, so
the clip on the total decides, but finite."""
TAPER_START = 1.2
"""The bump rho is 1 up to this many delta (Olfati-Saber's h), dimensionless.

With ``lattice_range`` below 1.4 the taper starts halfway between 1 and the
range instead, so it always has room."""
_MIN_DIST_M = 1e-9
"""Distances are floored here before dividing: coincident agents have no direction."""
_BLOCK = 512


def _taper_start(potential: PotentialParams) -> float:
    return min(TAPER_START, 0.5 * (1.0 + potential.lattice_range))


def bump(dist_m: ArrayLike, potential: PotentialParams) -> np.ndarray:
    """rho(d): 1 near, a cosine taper, 0 from ``lattice_range`` delta on (dimensionless)."""
    delta = potential.delta_m
    x = np.asarray(dist_m, dtype=float) / delta
    h, r = _taper_start(potential), potential.lattice_range
    s = np.clip((x - h) / (r - h), 0.0, 1.0)
    rho: np.ndarray = 0.5 * (1.0 + np.cos(np.pi * s))
    return rho


def pair_force(dist_m: ArrayLike, potential: PotentialParams) -> np.ndarray:
    """f(d) on agent i along (r^j - r^i), m/s: positive attracts, negative repels."""
    delta = potential.delta_m
    d = np.asarray(dist_m, dtype=float)
    x = np.maximum(d / delta, MIN_SCALED_DISTANCE)
    scale = potential.lattice_gain_per_s * delta / 3.0
    force: np.ndarray = scale * (x - 1.0 / (x * x)) * bump(d, potential)
    return force


def pair_weight(dist_m: ArrayLike, potential: PotentialParams) -> np.ndarray:
    """w(d) = f(d) / d, 1/s: agent i steers at sum_j w_ij (r^j - r^i).

    Takes distances, not squared distances as eq. 5's weight does. Zero from
    ``lattice_range`` delta on; large and negative near zero (the push on a
    coincident pair is zero: it has no direction).
    """
    d = np.asarray(dist_m, dtype=float)
    weight: np.ndarray = pair_force(d, potential) / np.maximum(d, _MIN_DIST_M)
    return weight


def interaction_range_m(potential: PotentialParams) -> float:
    """Distance from which the force is zero, lattice_range * delta, m."""
    return potential.lattice_range * potential.delta_m


def pair_command(
    pos_enu_m: np.ndarray, pairs: np.ndarray, potential: PotentialParams
) -> tuple[np.ndarray, np.ndarray]:
    """Steering (N, 3) from unordered pairs (P, 2) that hear each other, and pair distances, m."""
    n = pos_enu_m.shape[0]
    i, j = pairs[:, 0], pairs[:, 1]
    diff = pos_enu_m[j] - pos_enu_m[i]
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    pull = diff * pair_weight(d, potential)[:, None]  # on i; -pull on j
    r_pot = scatter_rows(np.concatenate([i, j]), np.concatenate([pull, -pull]), n)
    return r_pot, d


def edge_command(
    pos_enu_m: np.ndarray, src: np.ndarray, dst: np.ndarray, potential: PotentialParams
) -> tuple[np.ndarray, np.ndarray]:
    """Steering (N, 3) from directed edges (``src`` hears ``dst``), and each edge's distance, m."""
    n = pos_enu_m.shape[0]
    diff = pos_enu_m[dst] - pos_enu_m[src]
    d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    r_pot = scatter_rows(src, diff * pair_weight(d, potential)[:, None], n)
    return r_pot, d


def dense_command(
    pos_enu_m: np.ndarray, potential: PotentialParams
) -> tuple[np.ndarray, np.ndarray]:
    """Steering (N, 3) when all hear all, and each agent's summed distance to the others, m.

    The force is zero beyond the interaction range, so the steering is the pair
    form over the pairs within it (found with a k-d tree, exact differences even
    for agents almost on top of each other); only the distance sums need every
    pair, in blocks of rows so memory stays bounded.
    """
    n = pos_enu_m.shape[0]
    pairs = range_pairs(pos_enu_m, interaction_range_m(potential))
    r_pot, _ = pair_command(pos_enu_m, pairs, potential)
    pos = pos_enu_m - pos_enu_m.mean(axis=0) if n else pos_enu_m
    dist_sum = np.empty(n)
    for start in range(0, n, _BLOCK):
        rows = slice(start, min(start + _BLOCK, n))
        dist_sum[rows] = cdist(pos[rows], pos).sum(axis=1)
    return r_pot, dist_sum


def masked_command(
    rel_enu_m: np.ndarray, dist_m: np.ndarray, heard: np.ndarray, potential: PotentialParams
) -> np.ndarray:
    """Steering (R, 3) of R agents from relative positions r^j - r^i (R, K, 3) where ``heard``.

    ``rel_enu_m`` and ``dist_m`` (R, K) must be finite where not heard (zeros do).
    """
    w = np.where(heard, pair_weight(dist_m, potential), 0.0)
    r_pot: np.ndarray = np.einsum("rk,rkj->rj", w, rel_enu_m)
    return r_pot
