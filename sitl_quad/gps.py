"""GPS position error of N vehicles: white noise plus a slowly wandering bias, seeded.

A pure model, no I/O and no clock: :meth:`GpsNoise.step` advances it by a
time step and returns each vehicle's position error, (N, 3), ENU, m, to add
to the true position. Two parts, per axis and independent per vehicle:

- white noise, N(0, sigma) afresh at every step (receiver noise, multipath);
  ``sigma_h_m`` on east and north each, ``sigma_v_m`` on up;
- a bias that wanders slowly (satellite geometry, atmosphere): a first-order
  Gauss-Markov process, that is a random walk pulled back towards zero over
  ``walk_tau_s``, with stationary standard deviation ``walk_h_m`` /
  ``walk_v_m``. Over times short against ``walk_tau_s`` it is a random walk of
  ``walk_m * sqrt(2 / walk_tau_s)`` m per square-root second; unlike a pure
  random walk it stays bounded, as GPS errors do. It starts from its
  stationary distribution (a receiver is biased from its first fix), advanced
  with the exact discretisation, so its statistics do not depend on the step.

So each axis's error has standard deviation sqrt(sigma^2 + walk^2) at all
times: :attr:`GpsNoiseParams.h_acc_m` and :attr:`~GpsNoiseParams.v_acc_m`,
which the SITL reports as GPS_RAW_INT h_acc, v_acc and eph, epv. All zero by
default: no error, and no random numbers drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl_quad.errors import AirframeError, SitlError
from sitl_quad.params import _non_negative, _positive

GPS_STREAM = 1
"""The GPS noise draws from numpy's Generator seeded with [seed, GPS_STREAM] (the gusts use
stream 0), so one --seed gives independent gusts and GPS errors."""


@dataclass(frozen=True, slots=True)
class GpsNoiseParams:
    """How wrong each vehicle's GPS position is (all 0, the default: exact)."""

    sigma_h_m: float = 0.0
    """Standard deviation of the white noise on each horizontal axis (east, north), m.
    Consumer receivers: 0.5-2 m; RTK: 0.01-0.02 m."""
    sigma_v_m: float = 0.0
    """Standard deviation of the white noise on the vertical axis, m (GPS: about 1.5 x the
    horizontal)."""
    walk_h_m: float = 0.0
    """Stationary standard deviation of the slowly wandering bias on each horizontal axis, m."""
    walk_v_m: float = 0.0
    """Stationary standard deviation of the slowly wandering bias on the vertical axis, m."""
    walk_tau_s: float = 60.0
    """Correlation time of the bias, s (GPS errors wander over minutes)."""

    def __post_init__(self) -> None:
        _non_negative(self, "sigma_h_m", "sigma_v_m", "walk_h_m", "walk_v_m")
        _positive(self, "walk_tau_s")
        for name in ("sigma_h_m", "sigma_v_m", "walk_h_m", "walk_v_m"):
            if not math.isfinite(getattr(self, name)):
                raise AirframeError(f"GpsNoiseParams.{name} must be finite")

    @property
    def enabled(self) -> bool:
        """True when any error is configured."""
        return any(v > 0.0 for v in (self.sigma_h_m, self.sigma_v_m, self.walk_h_m, self.walk_v_m))

    @property
    def h_acc_m(self) -> float:
        """Standard deviation of the whole error on each horizontal axis, m."""
        return math.hypot(self.sigma_h_m, self.walk_h_m)

    @property
    def v_acc_m(self) -> float:
        """Standard deviation of the whole error on the vertical axis, m."""
        return math.hypot(self.sigma_v_m, self.walk_v_m)


class GpsNoise:
    """The GPS errors of N vehicles: ``GpsNoise(n, params, seed).step(dt_s) -> (N, 3)`` m, ENU.

    Deterministic for a given (n, params, seed). Row i is vehicle i's error for
    the whole run: call :meth:`step` once per GPS sample (or control tick) with
    the time since the last call.
    """

    def __init__(self, n: int, params: GpsNoiseParams | None = None, seed: int = 0) -> None:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise SitlError(f"GpsNoise.n must be an integer >= 1, got {n!r}")
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise SitlError(f"GpsNoise.seed must be an integer >= 0, got {seed!r}")
        self.params = params or GpsNoiseParams()
        if not isinstance(self.params, GpsNoiseParams):
            raise SitlError(f"GpsNoise.params must be GpsNoiseParams, got {params!r}")
        self.n = int(n)
        p = self.params
        self._rng = np.random.default_rng([int(seed), GPS_STREAM])
        self._white_sigma = np.array([p.sigma_h_m, p.sigma_h_m, p.sigma_v_m])
        self._walk_sigma = np.array([p.walk_h_m, p.walk_h_m, p.walk_v_m])
        self._bias = np.zeros((self.n, 3))
        self._offsets = np.zeros((self.n, 3))
        if p.enabled:
            self._bias = self._walk_sigma * self._rng.standard_normal((self.n, 3))
            self._offsets = self._bias.copy()

    def step(self, dt_s: float) -> np.ndarray:
        """Advance by ``dt_s`` seconds; the new position errors (N, 3), ENU, m (a copy)."""
        if isinstance(dt_s, bool) or not (math.isfinite(dt_s) and dt_s > 0):
            raise SitlError(f"dt_s must be a positive number, got {dt_s!r}")
        if not self.params.enabled:
            return self._offsets.copy()
        a = math.exp(-dt_s / self.params.walk_tau_s)
        walk = self._rng.standard_normal((self.n, 3))
        white = self._rng.standard_normal((self.n, 3))
        self._bias = a * self._bias + math.sqrt(1.0 - a * a) * self._walk_sigma * walk
        self._offsets = self._bias + self._white_sigma * white
        offsets: np.ndarray = self._offsets.copy()
        return offsets

    @property
    def offsets_enu_m(self) -> np.ndarray:
        """The errors of the last :meth:`step` (at first the bias alone), (N, 3), m (a copy)."""
        return self._offsets.copy()

    @property
    def bias_enu_m(self) -> np.ndarray:
        """The slowly wandering part alone, (N, 3), m (a copy)."""
        return self._bias.copy()


__all__ = ["GPS_STREAM", "GpsNoise", "GpsNoiseParams"]
