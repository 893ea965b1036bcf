"""Velocity saturation and the outer position loop on the swarm centre (eq. 18, 19, 15a).

The horizontal command steers the agent's estimate of the swarm centre to the
goal; the vertical one steers the agent's own altitude, on purpose, so the
formation arrives level (section VII):

    u_d = sat(x_d' - k_x (rbar_x - x_d))                              (eq. 18)
    v_d = sat(y_d' - k_y (rbar_y - y_d))                              (eq. 19)
    w_d = sat(z_d' - k_z (z - z_d))                                   (eq. 15a)

Two saturations with the same smooth law, limit * tanh(s / limit):

- ``per_axis`` applies it to each component, as the paper's 6 tanh(x / 6).
  When two axes saturate the vehicle flies at 45 degrees, not at the goal.
- ``norm`` applies it to the vector's magnitude and keeps its direction (the
  paper's recommendation 5); below the limit both modes are nearly linear.
"""

from __future__ import annotations

import numpy as np

from swarm_core.errors import ParameterError
from swarm_core.params import SaturationMode


def saturate(vel_mps: np.ndarray, mode: SaturationMode, limit_mps: float) -> np.ndarray:
    """Smoothly limit velocities (..., 3): each axis (``per_axis``) or the norm (``norm``)."""
    vel = np.asarray(vel_mps, dtype=float)
    if mode == "per_axis":
        limited: np.ndarray = limit_mps * np.tanh(vel / limit_mps)
        return limited
    if mode == "norm":
        speed = np.linalg.norm(vel, axis=-1, keepdims=True)
        moving = speed > 0.0
        safe = np.where(moving, speed, 1.0)
        scale = np.where(moving, limit_mps * np.tanh(safe / limit_mps) / safe, 1.0)
        scaled: np.ndarray = vel * scale
        return scaled
    raise ParameterError(f"saturate: unknown saturation mode {mode!r}")


def clip_norm(vel_mps: np.ndarray, limit_mps: float) -> np.ndarray:
    """Scale down velocities (..., 3) longer than ``limit_mps``; shorter ones pass unchanged.

    A hard clip, not the smooth tanh law, because it is a safety bound on the
    summed command: below the bound the laws must act exactly as written (a
    smooth law would bend even small commands and break the symmetry of eq. 5).
    """
    vel = np.asarray(vel_mps, dtype=float)
    speed = np.linalg.norm(vel, axis=-1, keepdims=True)
    limited: np.ndarray = vel * np.minimum(1.0, limit_mps / np.maximum(speed, limit_mps))
    return limited


def outer_command(
    centre_enu_m: np.ndarray,
    pos_enu_m: np.ndarray,
    goal_enu_m: np.ndarray,
    goal_vel_enu_mps: np.ndarray,
    k_x: np.ndarray,
    k_y: np.ndarray,
    k_z: float,
) -> np.ndarray:
    """Unsaturated outer-loop velocity (N, 3), m/s: horizontal on the centre, vertical on self."""
    cmd = np.empty_like(pos_enu_m, dtype=float)
    cmd[:, 0] = goal_vel_enu_mps[0] - k_x * (centre_enu_m[:, 0] - goal_enu_m[0])
    cmd[:, 1] = goal_vel_enu_mps[1] - k_y * (centre_enu_m[:, 1] - goal_enu_m[1])
    cmd[:, 2] = goal_vel_enu_mps[2] - k_z * (pos_enu_m[:, 2] - goal_enu_m[2])
    return cmd
