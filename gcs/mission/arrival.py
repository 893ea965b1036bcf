"""Arrival: the swarm's centre at B and the swarm in formation, held for ``hold_s``.

In formation: every pair within communication range within 5% of delta, or,
where that may not be (four agents or more: four only as a tetrahedron), at
the potential's equilibrium: each own agent's aggregation term r_pot (eq. 5, minus the
potential's gradient) below what a 5%-of-delta error of one pair would give,
0.05 delta * 2 a delta^2 / c. The lattice law has formed when the nearest
neighbours are near delta. Pure: judged from the positions passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_core import Goal, SwarmParams
from swarm_core.metrics import formation_error, nearest_neighbour_stats

LATTICE_TOLERANCE = 0.15
"""Above four agents the lattice law has formed when the 5th and 95th percentiles of the
nearest-neighbour distances are within this fraction of delta."""


@dataclass(frozen=True)
class Judgement:
    """The swarm at one tick: the progress the operator sees, and whether it is formed."""

    progress: dict
    """Distance to goal, formation error and minimum separation (m), and more."""
    formed: bool
    distance_m: float


def judge_swarm(
    t: float,
    alive_enu_m: np.ndarray,
    residuals_mps: list[float],
    *,
    goal: Goal,
    params: SwarmParams,
) -> Judgement:
    """Judge the swarm at mission time ``t`` from its positions (N, 3), N >= 1.

    ``residuals_mps`` are the own agents' last |r_pot| (empty when none has a command).
    """
    alive = alive_enu_m
    centre = alive.mean(axis=0)
    iu = np.triu_indices(len(alive), 1)
    d = np.linalg.norm(alive[:, None] - alive[None], axis=2)[iu]
    comm = params.sensing.comm_range_m
    if comm is not None:
        d = d[d <= comm]
    delta = params.potential.delta_m
    err = float(formation_error(d, delta)) if d.size else 0.0
    distance = float(np.linalg.norm(centre - goal.position_enu_m))
    d_all = np.linalg.norm(alive[:, None] - alive[None], axis=2)[iu]
    # Six agents cannot all be delta apart; their formation is the potential's minimum,
    # where every agent's r_pot (minus the gradient) vanishes. The pair force's slope
    # at delta is 2 a delta^2 / c, so a 5% error of one pair leaves this much.
    pot = params.potential
    residual_ok = 0.05 * delta * 2.0 * pot.a * delta**2 / pot.c
    residual = max(residuals_mps, default=math.inf)
    progress = {
        "t_s": t,
        "distance_to_goal_m": distance,
        "formation_error_m": err if d.size else None,
        "min_separation_m": float(d_all.min()) if d_all.size else None,
        "formation_residual_mps": residual if residuals_mps else None,
        "vehicles": len(alive),
    }
    nn = nearest_neighbour_stats(alive, delta) if len(alive) > 1 else None
    if nn is not None:
        progress.update(
            nn_p5=nn.p5,
            nn_p50=nn.p50,
            nn_p95=nn.p95,
            deviation_energy_m2=nn.deviation_energy_m2,
        )
    if len(alive) <= 3:  # every pair can be at delta: each in-range pair within 5%
        formed = err < 0.05 * delta
    elif pot.law == "lattice" and nn is not None:  # every nearest neighbour near delta
        formed = nn.p5 >= 1.0 - LATTICE_TOLERANCE and nn.p95 <= 1.0 + LATTICE_TOLERANCE
    else:
        # The paper's law has no lattice at delta above four, and four are all delta apart
        # only as a tetrahedron, which a swarm that starts level never forms (the vertical
        # forces cancel by symmetry: found flying two ArduCopters and two PX4s): its
        # equilibrium then, the square.
        formed = err < 0.05 * delta or residual <= residual_ok
    return Judgement(progress, formed, distance)


class ArrivalHold:
    """Arrived once the swarm has been at B and formed for ``hold_s`` of mission time."""

    def __init__(self, arrive_m: float, hold_s: float) -> None:
        self.arrive_m, self.hold_s = arrive_m, hold_s
        self.since: float | None = None
        """When the swarm last came to be at B and formed (None: it is not)."""

    def update(self, t: float, judgement: Judgement | None) -> bool:
        """This tick's judgement (None: no vehicle to judge); True once arrived."""
        if judgement is None or not (judgement.distance_m < self.arrive_m and judgement.formed):
            self.since = None
            return False
        self.since = t if self.since is None else self.since
        return t - self.since >= self.hold_s
