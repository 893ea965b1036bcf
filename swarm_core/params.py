"""Parameter sets of the swarm laws, as frozen dataclasses with units.

Every field carries a docstring with its meaning and unit. Construction
validates: a bad value raises :class:`~swarm_core.errors.ParameterError` (a
``ValueError``) that names the field, so nothing downstream ever sees an
inconsistent set. Defaults are the paper's numbers where it gives them
(section VIII); the others are ours and say so.

Frame: all positions and velocities in swarm_core are in the mission frame,
ENU (x east, y north, z up, metres), the z-up world frame of the paper's
equations 12. The laws only rely on z being "up".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from swarm_core import _validate as v
from swarm_core.errors import ParameterError

SaturationMode = Literal["per_axis", "norm"]
SATURATION_MODES: tuple[str, ...] = ("per_axis", "norm")
PotentialLaw = Literal["paper", "lattice"]
POTENTIAL_LAWS: tuple[str, ...] = ("paper", "lattice")


@dataclass(frozen=True, slots=True)
class PotentialParams:
    """Aggregation potential of equation 4: J_ij = a d^2 / 2 + (b c / 2) exp(-d^2 / c)."""

    a: float = 0.03
    """Attraction gain, 1/s: the far-field pull is a * distance (m/s)."""
    b: float = 1.0
    """Repulsion gain, 1/s; must exceed ``a`` or no equilibrium distance exists (eq. 6)."""
    c: float = 25.0
    """Repulsion region, m^2: repulsion fades over a distance of about sqrt(c)."""
    law: PotentialLaw = "lattice"
    """Which pair law steers the agents: ``paper`` is eq. 4-5 exactly (the paper's cases
    say so in their files); ``lattice`` (the default for new missions) is the large-swarm
    law of :mod:`swarm_core.lattice`: a pair force with a finite range that forms a regular
    lattice at spacing delta for any number of agents, steered by a consensus estimate of
    the swarm centre. Both use the same delta, from a, b and c."""
    lattice_gain_per_s: float = 0.5
    """Stiffness of the lattice law, 1/s: a pair 10% away from delta is pushed or pulled
    at about 0.1 * gain * delta m/s. Only for ``law = "lattice"``. 0.5 measured best on
    the quadrotor model (benchmarks/bench_lattice.py, N = 100 and 250): 2 already rings
    with the vehicles' 0.45 s velocity lag, 1 forms the same lattice with less margin."""
    lattice_range: float = 1.4
    """Interaction range of the lattice law as a multiple of delta (dimensionless, > 1):
    neighbours beyond it exert no force. Below sqrt(3) = 1.73, the second ring of a
    hexagonal lattice is out of reach, which is what keeps large swarms from compressing
    (Olfati-Saber uses 1.2). 1.4 still gathers agents that start up to 1.4 delta apart
    (a 12 m grid); at 1.5 the taper's pull on agents near 1.3 delta held their nearer
    neighbours at 0.85 delta (nn p5 0.85 against 1.00 at 1.4, 100-250 point masses)."""
    consensus_leak: float = 1e-4
    """Leak of the lattice law's swarm-centre estimate toward the agent's local mean, a
    fraction per control step in [0, 1) (dimensionless): 0 is pure dynamic average
    consensus (a common error, e.g. from agents that left, persists for ever); larger
    values bound the drift but bring back the local mean's inward bias, which acts as a
    spring to the goal and compresses large swarms (point masses, 120 s): 0.02 ended 250
    agents at nn p5 / p50 0.52 / 0.57 delta, 3e-4 at 0.90 / 0.95, 1e-4 at 0.95 / 0.99
    (a time constant of 10,000 steps, 500 s at 20 Hz). Only for ``law = "lattice"``."""

    def __post_init__(self) -> None:
        own = type(self).__name__
        object.__setattr__(self, "a", v.positive(own, "a", self.a))
        object.__setattr__(self, "b", v.positive(own, "b", self.b))
        object.__setattr__(self, "c", v.positive(own, "c", self.c))
        if self.law not in POTENTIAL_LAWS:
            raise ParameterError(
                f"{own}.law must be one of {', '.join(POTENTIAL_LAWS)}, got {self.law!r}"
            )
        object.__setattr__(
            self,
            "lattice_gain_per_s",
            v.positive(own, "lattice_gain_per_s", self.lattice_gain_per_s),
        )
        rng = v.finite(own, "lattice_range", self.lattice_range)
        if not 1.0 < rng <= 3.0:
            raise ParameterError(f"{own}.lattice_range must lie in (1, 3], got {rng}")
        object.__setattr__(self, "lattice_range", rng)
        leak = v.finite(own, "consensus_leak", self.consensus_leak)
        if not 0.0 <= leak < 1.0:
            raise ParameterError(f"{own}.consensus_leak must lie in [0, 1), got {leak}")
        object.__setattr__(self, "consensus_leak", leak)
        if self.b <= self.a:
            raise ParameterError(
                f"{own}.b must be greater than a (got b={self.b}, a={self.a}): "
                "with b <= a the potential has no equilibrium distance"
            )

    @property
    def delta_m(self) -> float:
        """Equilibrium distance of eq. 6, sqrt(c ln(b / a)), m."""
        return math.sqrt(self.c * math.log(self.b / self.a))

    @property
    def out_of_range_potential(self) -> float:
        """J_ij reported for a pair out of range: b c / 2 (paper, Fig. 12c), m^2/s."""
        return 0.5 * self.b * self.c


@dataclass(frozen=True, slots=True)
class ObstacleParams:
    """Obstacle repulsion (eq. 7) and the normal evasive term (eq. 8)."""

    b_obs: float = 1.0
    """Repulsion strength, 1/s: the push is b_obs * d * exp(-d^2 / c_obs) m/s at distance d."""
    c_obs: float = 100.0
    """Repulsion region, m^2: the push peaks at d = sqrt(c_obs / 2) and fades beyond sqrt(c_obs)."""
    hold_peak: bool = True
    """Hold the push at its peak closer than sqrt(c_obs / 2) to the surface (and inside).

    Eq. 7 taken literally weakens towards the obstacle and vanishes on it, so a
    strong goal command could push an agent through; holding the peak keeps the
    repulsion monotone. Off reproduces the paper's law exactly."""
    normal_enabled: bool = False
    """Add the normal evasive term of eq. 8 (the paper's Case IV-b / V)."""
    k_on: float = 2.0
    """Normal term speed at the obstacle surface, m/s."""
    epsilon_d: float = 0.98
    """Cone test threshold of eq. 8 (a cosine, dimensionless); 0.98 is a cone of 11.5 degrees."""
    normal_range_m: float = 30.0
    """Distance to the surface at which the normal term starts, m.

    Its speed grows linearly from 0 there to k_on at the surface (our reading of
    "varies linearly with the distance to the threat")."""

    def __post_init__(self) -> None:
        own = type(self).__name__
        object.__setattr__(self, "b_obs", v.non_negative(own, "b_obs", self.b_obs))
        object.__setattr__(self, "c_obs", v.positive(own, "c_obs", self.c_obs))
        object.__setattr__(self, "k_on", v.non_negative(own, "k_on", self.k_on))
        eps = v.finite(own, "epsilon_d", self.epsilon_d)
        if not -1.0 < eps < 1.0:
            raise ParameterError(f"{own}.epsilon_d must lie in (-1, 1), got {eps}")
        object.__setattr__(self, "epsilon_d", eps)
        object.__setattr__(
            self, "normal_range_m", v.positive(own, "normal_range_m", self.normal_range_m)
        )
        for name in ("hold_peak", "normal_enabled"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"{own}.{name} must be true or false")

    @property
    def peak_distance_m(self) -> float:
        """Distance at which eq. 7's push is strongest, sqrt(c_obs / 2), m."""
        return math.sqrt(0.5 * self.c_obs)

    @property
    def peak_speed_mps(self) -> float:
        """Strongest push eq. 7 can give, m/s; a goal command above it overpowers the obstacle."""
        d = self.peak_distance_m
        return self.b_obs * d * math.exp(-(d * d) / self.c_obs)


@dataclass(frozen=True, slots=True)
class SensingParams:
    """Sensing limits of section V."""

    comm_range_m: float | None = None
    """Communication range between agents, m; ``None`` is unlimited."""
    detection_range_m: float | None = None
    """Obstacle detection range, measured to the obstacle's surface, m; ``None`` is unlimited."""
    k_nearest: int | None = None
    """Hear only the k nearest agents within range (animal-swarm filtering); ``None`` hears all."""

    def __post_init__(self) -> None:
        own = type(self).__name__
        object.__setattr__(
            self, "comm_range_m", v.optional_positive(own, "comm_range_m", self.comm_range_m)
        )
        object.__setattr__(
            self,
            "detection_range_m",
            v.optional_positive(own, "detection_range_m", self.detection_range_m),
        )
        k = self.k_nearest
        if k is not None and (isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1):
            raise ParameterError(f"{own}.k_nearest must be a positive integer or None, got {k!r}")


@dataclass(frozen=True, slots=True)
class GainParams:
    """Outer-loop position gains and the variable swarm gain of equations 9-11."""

    k_x_max: float = 1.0
    """Largest horizontal position gain on the swarm centre along x (east), 1/s (eq. 10)."""
    k_y_max: float = 1.0
    """Largest horizontal position gain on the swarm centre along y (north), 1/s (eq. 11)."""
    k_z: float = 1.0
    """Vertical position gain on the agent's own altitude, 1/s (eq. 15a)."""
    variable: bool = True
    """Use the variable swarm gain of eq. 9; off uses ``k_pot_fixed``."""
    k_max: float = 3.0
    """Cap of the variable swarm gain k_pot (eq. 9), dimensionless."""
    delta_scale_m: float = 10.0
    """Distance scale of the exponential in eq. 9 (the paper's 10), m."""
    k_pot_fixed: float = 2.0
    """Swarm gain when ``variable`` is off (the paper's fixed-gain run used 2), dimensionless."""

    def __post_init__(self) -> None:
        own = type(self).__name__
        for name in ("k_x_max", "k_y_max", "k_z"):
            object.__setattr__(self, name, v.non_negative(own, name, getattr(self, name)))
        for name in ("k_max", "delta_scale_m", "k_pot_fixed"):
            object.__setattr__(self, name, v.positive(own, name, getattr(self, name)))
        if not isinstance(self.variable, bool):
            raise ParameterError(f"{own}.variable must be true or false")


@dataclass(frozen=True, slots=True)
class SaturationParams:
    """Velocity limits of the outer loop (13a-15a) and, optionally, of the whole command."""

    mode: SaturationMode = "norm"
    """``per_axis``: limit * tanh(x / limit) on each axis, as the paper (bends the path to
    45 degrees when saturated); ``norm``: the same law on the vector's magnitude, direction
    kept (the paper's recommendation 5). New missions default to ``norm``."""
    outer_max_mps: float = 6.0
    """Limit of the outer-loop velocity command, m/s (the paper's 6)."""
    total_max_mps: float | None = 15.0
    """Hard limit on the magnitude of the summed command, m/s; ``None`` leaves it free.

    Commands below it pass unchanged, whatever the mode. The outer loop alone
    is bounded, but k_pot r_pot grows with distance (a spread-out swarm can ask
    for hundreds of m/s), so a ground station needs a bound on the sum. 15 m/s
    is above what the paper's cases fly (about 13 m/s at most) and within what
    small quadrotors can do."""

    def __post_init__(self) -> None:
        own = type(self).__name__
        if self.mode not in SATURATION_MODES:
            raise ParameterError(
                f"{own}.mode must be one of {', '.join(SATURATION_MODES)}, got {self.mode!r}"
            )
        object.__setattr__(
            self, "outer_max_mps", v.positive(own, "outer_max_mps", self.outer_max_mps)
        )
        object.__setattr__(
            self, "total_max_mps", v.optional_positive(own, "total_max_mps", self.total_max_mps)
        )


@dataclass(frozen=True, slots=True)
class SafetyParams:
    """The safety filter between the swarm law and every vehicle (:mod:`swarm_core.safety`).

    It changes a command only where keeping it could bring two vehicles closer than
    ``min_separation_m`` or a vehicle closer than ``obstacle_margin_m`` to an obstacle's
    surface; elsewhere its output is the law's command, bit for bit. The tracking model
    it assumes (a first-order lag ``tracking_tau_s``) and the inflation for old states
    (``accel_max_mps2``) are what make the guarantee hold for a real quadrotor."""

    enabled: bool = True
    """Filter every command (default); off flies the law unguarded."""
    min_separation_m: float = 2.0
    """No two vehicles closer than this, centre to centre, m."""
    obstacle_margin_m: float = 1.0
    """No vehicle closer than this to an obstacle's surface, m."""
    tracking_tau_s: float = 1.0
    """Time constant of the first-order lag with which the filter assumes a vehicle tracks
    its velocity command, s. Our stabilizer settles a small velocity step to 5% in ~1.35 s
    (tau ~ 0.45 s), but tilt-limited it tracks the large commands of a crowded swarm
    slower: with the paper's law squeezing 50 or 100 agents over the quadrotor model,
    0.5 s and 0.8 s let pairs come to 1.4-1.9 m, 1.0 s held 2 m (benchmarks)."""
    rate_per_s: float = 2.0
    """Barrier rate gamma, 1/s: a pair may close its lead-point gap by at most this fraction
    per second (times the control period, capped at 1 per period). Larger reacts later."""
    accel_max_mps2: float = 5.0
    """Largest acceleration the filter assumes of any vehicle, m/s^2 (m/s per s): a
    neighbour's state that is ``age`` seconds old is inflated by its speed times age plus
    accel * age^2 / 2 (a quadrotor tilted 0.5 rad: g tan 0.5 = 5.4 m/s^2 horizontally)."""
    brake_mps2: float = 3.0
    """Deceleration the filter counts on from each vehicle along the line to a neighbour or
    an obstacle, m/s^2: kept below what the vehicle can do (our SITL tilts to 5.4 m/s^2)
    because the law's other commands share its acceleration; set it to the autopilot's
    limit where that is lower (ArduCopter's WPNAV_ACCEL defaults to 2.5 m/s^2)."""
    max_speed_mps: float = 15.0
    """Largest command the filter may return, m/s (the vehicles' own speed limit)."""
    floor_m: float | None = 2.0
    """Lowest altitude the filter lets a vehicle fly, m, in the mission frame (up from the
    mission's home): neighbours are avoided upward or sideways, never into the ground.
    ``None``: no floor (the offline model has no ground)."""

    def __post_init__(self) -> None:
        own = type(self).__name__
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"{own}.enabled must be true or false")
        for name in (
            "min_separation_m",
            "tracking_tau_s",
            "rate_per_s",
            "accel_max_mps2",
            "brake_mps2",
            "max_speed_mps",
        ):
            object.__setattr__(self, name, v.positive(own, name, getattr(self, name)))
        object.__setattr__(
            self,
            "obstacle_margin_m",
            v.non_negative(own, "obstacle_margin_m", self.obstacle_margin_m),
        )
        if self.floor_m is not None:
            object.__setattr__(self, "floor_m", v.finite(own, "floor_m", self.floor_m))


@dataclass(frozen=True, slots=True)
class Goal:
    """Where the swarm centre should go (the paper's point B) and the path velocity."""

    position_enu_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Goal position x_d, y_d, z_d in the mission frame, m."""
    velocity_enu_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Path velocity feed-forward x_d', y_d', z_d' (zero for a fixed goal), m/s."""

    def __post_init__(self) -> None:
        own = type(self).__name__
        object.__setattr__(
            self, "position_enu_m", v.vector3(own, "position_enu_m", self.position_enu_m)
        )
        object.__setattr__(
            self, "velocity_enu_mps", v.vector3(own, "velocity_enu_mps", self.velocity_enu_mps)
        )


@dataclass(frozen=True, slots=True)
class SwarmParams:
    """Everything an agent needs besides states: one object handed to the controller."""

    potential: PotentialParams = field(default_factory=PotentialParams)
    """Aggregation potential (eq. 4-6)."""
    obstacle: ObstacleParams = field(default_factory=ObstacleParams)
    """Obstacle repulsion and normal term (eq. 7-8)."""
    sensing: SensingParams = field(default_factory=SensingParams)
    """Communication and detection ranges (section V)."""
    gains: GainParams = field(default_factory=GainParams)
    """Position gains and variable swarm gain (eq. 9-11, 18-19, 15a)."""
    saturation: SaturationParams = field(default_factory=SaturationParams)
    """Velocity limits (13a-15a and recommendation 5)."""
    safety: SafetyParams = field(default_factory=SafetyParams)
    """The safety filter on the summed command (minimum separation, obstacle margin)."""

    def __post_init__(self) -> None:
        for name, cls in PARAM_GROUPS.items():
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(f"SwarmParams.{name} must be a {cls.__name__}")


PARAM_GROUPS: dict[str, type] = {
    "potential": PotentialParams,
    "obstacle": ObstacleParams,
    "sensing": SensingParams,
    "gains": GainParams,
    "saturation": SaturationParams,
    "safety": SafetyParams,
}
"""SwarmParams' groups by field name: the scenario tables, the REST groups and the log's
record are all built from this one table, so a new group reaches every one of them."""
