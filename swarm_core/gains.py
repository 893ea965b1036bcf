"""Variable swarm and position gains of equations 9-11.

    k_pot = k_max tanh(exp(|delta - delta_av| / 10) / k_max)          (eq. 9)
    k_x = k_x_max / k_pot,  k_y = k_y_max / k_pot                      (eq. 10, 11)

delta_av, exactly: the mean distance from the agent to the neighbours it hears
(after the range and nearest-neighbour filters). An agent that hears nobody
counts as in formation (delta_av = delta), so it flies at full position gain,
as the lone agent of the paper's Case V-a does. k_pot scales the agent's
r_pot; the position gains act on its estimate of the swarm centre. With the
variable gain off, k_pot is the constant ``k_pot_fixed`` and eq. 10-11 still
hold. In formation k_pot = k_max tanh(1 / k_max) (0.965 for k_max = 3).
"""

from __future__ import annotations

import numpy as np

from swarm_core.params import GainParams


def swarm_gain(delta_m: float, delta_av_m: np.ndarray, gains: GainParams) -> np.ndarray:
    """k_pot per agent (eq. 9, or the fixed gain), dimensionless."""
    delta_av_m = np.asarray(delta_av_m, dtype=float)
    if not gains.variable:
        return np.full(delta_av_m.shape, gains.k_pot_fixed)
    gap = np.abs(delta_m - delta_av_m) / gains.delta_scale_m
    # exp overflows past gap ~709, where tanh is 1 anyway; clip keeps it quiet.
    k_pot: np.ndarray = gains.k_max * np.tanh(np.exp(np.minimum(gap, 700.0)) / gains.k_max)
    return k_pot


def position_gains(k_pot: np.ndarray, gains: GainParams) -> tuple[np.ndarray, np.ndarray]:
    """k_x and k_y per agent (eq. 10-11), 1/s."""
    return gains.k_x_max / k_pot, gains.k_y_max / k_pot
