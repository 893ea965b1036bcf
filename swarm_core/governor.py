"""The speed governor: a late loop slows the swarm, and a loop too late brakes it.

The safety filter plans each command over the time it is really held
(``hold_s``, :mod:`swarm_core.barriers`). What a vehicle flies on one command
grows with that hold: at speed v it travels v * hold before the next command
can correct it. The governor keeps that distance what it is at a punctual
loop, the margin ``margin_m`` (by default the travel of one nominal period at
the full speed limit, ``speed_max_mps * dt_s``, which the filter's tuning
and the law's gains assume): the speed cap is ``margin_m / hold_s``, so it
scales with the achieved command rate ``dt_s / hold_s`` and
``cap * hold_s <= margin_m`` always. Below ``BRAKE_BELOW`` of the nominal rate
the commands come too seldom to steer a swarm at all: every vehicle is braked
(its command set to zero, then filtered) and held until the rate is back
above ``RELEASE_AT`` (a hysteresis, so the swarm does not stutter at the edge).

Pure: the holds come in as numbers, measured elsewhere (:mod:`gcs.agent`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from swarm_core.errors import ParameterError

BRAKE_BELOW = 0.25
"""Achieved command rate, over the nominal, below which every vehicle is braked."""
RELEASE_AT = 0.5
"""Achieved command rate, over the nominal, at which a braked swarm is let go again."""


@dataclass(frozen=True, slots=True)
class Governed:
    """What the governor allows each of R agents."""

    rate_ratio: np.ndarray
    """Achieved command rate over the nominal, dt_s / hold_s, (R,) in (0, 1]."""
    speed_cap_mps: np.ndarray
    """Largest speed it may be commanded, (R,), m/s: cap * hold_s <= margin."""
    brake: np.ndarray
    """Its commands come under ``BRAKE_BELOW`` of the nominal rate: brake it, (R,) bool."""


def hold_bound_s(intervals_s: Iterable[float], dt_s: float, age_s: float = 0.0) -> float:
    """How long the next command may be held, s: the longest of the recent intervals
    between commands (at least ``dt_s``), plus the age of the report it answers."""
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ParameterError(f"governor: dt_s must be a positive number, got {dt_s}")
    longest = max((float(x) for x in intervals_s), default=dt_s)
    return max(dt_s, longest) + max(float(age_s), 0.0)


def govern(
    hold_s: ArrayLike,
    *,
    dt_s: float,
    speed_max_mps: float,
    margin_m: float | None = None,
    floor: float = BRAKE_BELOW,
) -> Governed:
    """The speed cap and brake of agents whose commands are held ``hold_s`` (R,), s.

    ``margin_m`` is what a vehicle may travel on one command (default: one nominal
    period at ``speed_max_mps``, so a punctual loop, hold = dt_s, is left alone);
    ``floor`` the achieved rate below which it is braked.
    """
    hold = np.atleast_1d(np.asarray(hold_s, dtype=float))
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ParameterError(f"governor: dt_s must be a positive number, got {dt_s}")
    if not (np.isfinite(hold).all() and (hold > 0).all()):
        raise ParameterError("governor: hold_s must be finite and positive")
    if not (np.isfinite(speed_max_mps) and speed_max_mps > 0):
        raise ParameterError(f"governor: speed_max_mps must be positive, got {speed_max_mps}")
    margin = speed_max_mps * dt_s if margin_m is None else float(margin_m)
    if not (np.isfinite(margin) and margin > 0.0):
        raise ParameterError(f"governor: margin_m must be positive, got {margin_m}")
    if not 0.0 <= floor <= 1.0:
        raise ParameterError(f"governor: floor must be in [0, 1], got {floor}")
    ratio = np.minimum(1.0, dt_s / hold)
    # Punctual (hold <= dt_s) and the default margin: the full limit exactly, not to an ulp.
    cap = np.where(hold <= dt_s, speed_max_mps, np.minimum(speed_max_mps, margin / hold))
    if margin_m is not None:
        cap = np.minimum(speed_max_mps, margin / hold)
    return Governed(rate_ratio=ratio, speed_cap_mps=cap, brake=ratio < floor)


def still_braking(
    braking: bool, rate_ratio: float, *, floor: float = BRAKE_BELOW, release: float = RELEASE_AT
) -> bool:
    """The swarm-wide brake after one more measure of the achieved rate: engaged below
    ``floor``, released at ``release`` or above, else as it was."""
    if rate_ratio < floor:
        return True
    if rate_ratio >= release:
        return False
    return braking


def cap_speed(vel_enu_mps: np.ndarray, cap_mps: np.ndarray) -> np.ndarray:
    """Commands (R, 3) scaled down to at most ``cap_mps`` (R,) in norm; those within it
    are returned bit for bit."""
    speed = np.sqrt(np.einsum("rj,rj->r", vel_enu_mps, vel_enu_mps))
    over = speed > cap_mps
    if not over.any():
        return vel_enu_mps
    scale = np.where(over, cap_mps / np.where(over, speed, 1.0), 1.0)
    out: np.ndarray = np.where(over[:, None], vel_enu_mps * scale[:, None], vel_enu_mps)
    return out
