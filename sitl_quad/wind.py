"""The wind each vehicle feels: the steady wind of :class:`~sitl_quad.params.Wind` plus gusts.

Gusts are a first-order Gauss-Markov process on each horizontal axis of each
vehicle, advanced with its exact discretisation

    g[k+1] = a g[k] + sigma sqrt(1 - a^2) w[k],   a = exp(-dt / tau),   w ~ N(0, 1),

so its standard deviation is ``sigma`` (``Wind.gust_mps``) at every step and
every step size, and its autocorrelation is exp(-|t| / tau). It starts from
the stationary distribution (the gusts are already blowing at t = 0). The
random numbers come from one ``numpy.random.Generator`` seeded with
[``Wind.seed``, ``WIND_STREAM``], so the same seed gives the same gusts, bit for bit.

:class:`~sitl_quad.sim.Fleet` holds the wind over ``GUST_STEP_S`` (a
zero-order hold: with a correlation time of seconds the held steps are far
below the gusts' own changes) and advances it on a fixed grid of physics
steps, so how a caller chunks ``Fleet.step`` does not change the result.
"""

from __future__ import annotations

import math

import numpy as np

from sitl_quad.errors import SitlError
from sitl_quad.params import Wind

WIND_STREAM = 0
"""The gusts draw from numpy's Generator seeded with [seed, WIND_STREAM] (the GPS noise uses
stream 1), so one seed gives independent gusts and GPS errors."""
GUST_STEP_S = 0.05
"""How often the gusts are advanced, s (20 Hz, the swarm's control rate)."""


class WindField:
    """The wind velocity at each of N vehicles, (N, 3) ENU m/s, advanced in time."""

    def __init__(self, n: int, wind: Wind) -> None:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise SitlError(f"WindField.n must be an integer >= 1, got {n!r}")
        if not isinstance(wind, Wind):
            raise SitlError(f"WindField.wind must be a Wind, got {wind!r}")
        self.wind = wind
        self._rng = np.random.default_rng([wind.seed, WIND_STREAM])
        self._steady = np.array(wind.steady_enu_mps)
        self._gust = np.zeros((int(n), 2))
        if wind.gust_mps > 0.0:
            self._gust = wind.gust_mps * self._rng.standard_normal((int(n), 2))
        self.velocity_enu_mps = np.empty((int(n), 3))
        """Wind at each vehicle now, (N, 3), ENU, m/s (the kernels read this array)."""
        self._update()

    def _update(self) -> None:
        self.velocity_enu_mps[:] = self._steady
        self.velocity_enu_mps[:, :2] += self._gust

    def advance(self, dt_s: float) -> None:
        """Move the gusts on by ``dt_s`` seconds."""
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise SitlError(f"dt_s must be a positive number, got {dt_s}")
        if self.wind.gust_mps == 0.0:
            return
        a = math.exp(-dt_s / self.wind.gust_tau_s)
        noise = self._rng.standard_normal(self._gust.shape)
        self._gust = a * self._gust + self.wind.gust_mps * math.sqrt(1.0 - a * a) * noise
        self._update()

    @property
    def gust_enu_mps(self) -> np.ndarray:
        """The gust part alone, (N, 3), ENU, m/s (a copy)."""
        out = np.zeros((self._gust.shape[0], 3))
        out[:, :2] = self._gust
        return out


__all__ = ["GUST_STEP_S", "WIND_STREAM", "WindField"]
