"""Airframe, stabilizer gains and model options, as frozen dataclasses with units.

Default airframe: the OS4 indoor quadrotor of Bouabdallah, Noth and Siegwart
(EPFL), the vehicle of the paper's reference [4]: m = 0.65 kg, l = 0.23 m,
Ixx = Iyy = 7.5e-3 kg m^2, Izz = 1.3e-2 kg m^2, thrust factor b = 3.13e-5
N s^2 and drag factor d = 7.5e-7 N m s^2, so the force-to-moment coefficient
C = d / b = 0.024 m ("PID vs LQ control techniques applied to an indoor micro
quadrotor", IROS 2004). The per-rotor limit is ours: 4.0 N, a thrust-to-weight
ratio of 2.5, typical of such vehicles.

The stabilizer gains are ours too (the paper gives none): time scales
separated by a factor of about four between nested loops (rate 40, attitude
10, velocity 2 rad/s), which the verification tests hold to the settling
and overshoot bounds of the issue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from sitl_quad.errors import AirframeError


def _positive(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise AirframeError(f"{type(owner).__name__}.{name} must be > 0, got {value!r}")
        object.__setattr__(owner, name, float(value))


def _non_negative(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise AirframeError(f"{type(owner).__name__}.{name} must be >= 0, got {value!r}")
        object.__setattr__(owner, name, float(value))


@dataclass(frozen=True, slots=True)
class Airframe:
    """Physical parameters of one quadrotor (X frame, rotors 1 FR, 2 FL, 3 RL, 4 RR)."""

    mass_kg: float = 0.65
    """Mass, kg."""
    arm_m: float = 0.23
    """Moment arm l of each rotor about the roll and pitch axes, m (eq. 12a, 12b)."""
    ixx_kgm2: float = 7.5e-3
    """Moment of inertia about the body x axis, kg m^2."""
    iyy_kgm2: float = 7.5e-3
    """Moment of inertia about the body y axis, kg m^2."""
    izz_kgm2: float = 1.3e-2
    """Moment of inertia about the body z axis, kg m^2."""
    yaw_coeff_m: float = 0.024
    """Force-to-moment coefficient C: yaw moment per newton of rotor thrust, m (eq. 12c)."""
    rotor_min_n: float = 0.0
    """Smallest thrust one rotor can give, N."""
    rotor_max_n: float = 4.0
    """Largest thrust one rotor can give, N (4 x 4.0 N = 2.5 x the weight)."""
    g_mps2: float = 9.81
    """Gravitational acceleration, m/s^2."""

    def __post_init__(self) -> None:
        _positive(self, "mass_kg", "arm_m", "ixx_kgm2", "iyy_kgm2", "izz_kgm2", "yaw_coeff_m")
        _positive(self, "rotor_max_n", "g_mps2")
        _non_negative(self, "rotor_min_n")
        if self.rotor_max_n <= self.rotor_min_n:
            raise AirframeError(
                f"Airframe.rotor_max_n must exceed rotor_min_n "
                f"(got {self.rotor_max_n} <= {self.rotor_min_n})"
            )
        if 4.0 * self.rotor_max_n <= self.mass_kg * self.g_mps2:
            raise AirframeError(
                f"Airframe.rotor_max_n too small to hover: 4 x {self.rotor_max_n} N "
                f"<= weight {self.mass_kg * self.g_mps2:.3f} N"
            )

    @property
    def hover_thrust_n(self) -> float:
        """Total thrust that balances the weight, N."""
        return self.mass_kg * self.g_mps2


def _finite(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise AirframeError(
                f"{type(owner).__name__}.{name} must be a finite number, got {value!r}"
            )
        object.__setattr__(owner, name, float(value))


def _seed(owner: object, name: str = "seed") -> None:
    value = getattr(owner, name)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise AirframeError(f"{type(owner).__name__}.{name} must be an integer >= 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class Wind:
    """Steady horizontal wind plus gusts, acting through linear drag on the air-relative velocity.

    The force on each vehicle is F = -m drag_per_s (v - v_wind), world frame, so
    a hovering vehicle feels m drag_per_s |v_wind|, and one left alone drifts
    with the wind at its speed. Linear drag is what dominates a small
    quadrotor's aerodynamics at these speeds (rotor "H-force" and induced drag
    grow with airspeed times rotor speed, and rotor speed barely changes in
    hover), and it is the form already used by :attr:`ModelOptions.drag_per_s`.
    The default 0.3 1/s is of the order of the linear drag coefficients
    reported for small quadrotors (a few tenths per second): in a 5 m/s wind
    the OS4 airframe (0.65 kg) feels 0.98 N, an acceleration of 1.5 m/s^2 that
    it cancels with a tilt of 8.7 degrees, well inside the stabilizer's 0.5 rad
    limit.

    Gusts are a first-order Gauss-Markov process per horizontal axis (the
    lowest-order form of the Dryden spectrum): stationary, zero mean, standard
    deviation ``gust_mps``, correlation time ``gust_tau_s``, independent per
    vehicle (at swarm spacings of metres, what matters for separation is how
    the vehicles are pushed relative to each other; identical gusts would
    cancel out of every distance). Seeded, so a run is a pure function of its
    inputs. No vertical wind.
    """

    speed_mps: float = 0.0
    """Steady wind speed, m/s (horizontal)."""
    from_deg: float = 0.0
    """Direction the wind blows FROM, degrees clockwise from north (meteorological: 0 = from the
    north, pushing vehicles south (-y); 90 = from the east, pushing them west (-x)); 0..360."""
    gust_mps: float = 0.0
    """Standard deviation of the gusts on each horizontal axis (east, north), m/s; 0 is none."""
    gust_tau_s: float = 3.0
    """Correlation time of the gusts, s. Dryden's is L/V: at 10 m, L is about 75 m, some 15 s
    in a 5 m/s wind; the shorter default gives faster gusts, which the stabilizer follows
    less well, so it is the harder test."""
    drag_per_s: float = 0.3
    """Linear drag coefficient on the air-relative velocity: acceleration -drag_per_s (v - v_wind),
    1/s. The force per unit airspeed is mass_kg x drag_per_s (0.195 N s/m for the OS4)."""
    seed: int = 0
    """Seed of the gusts (numpy's default Generator): the same seed gives the same gusts."""

    def __post_init__(self) -> None:
        _non_negative(self, "speed_mps", "gust_mps", "drag_per_s")
        _positive(self, "gust_tau_s")
        _finite(self, "speed_mps", "from_deg", "gust_mps", "gust_tau_s", "drag_per_s")
        if not 0.0 <= self.from_deg <= 360.0:
            raise AirframeError(f"Wind.from_deg must be in 0..360, got {self.from_deg!r}")
        _seed(self)

    @property
    def steady_enu_mps(self) -> tuple[float, float, float]:
        """The steady wind velocity, ENU, m/s: blowing towards from_deg + 180."""
        a = math.radians(self.from_deg)
        return (-self.speed_mps * math.sin(a), -self.speed_mps * math.cos(a), 0.0)


@dataclass(frozen=True, slots=True)
class ModelOptions:
    """Effects beyond the paper's equations 12 (its recommendation 1), all off by default."""

    rotor_tau_s: float = 0.0
    """Time constant of a first-order lag from commanded to actual rotor thrust, s; 0 is none.

    The default stabilizer gains were tuned without lag: they stay stable up to
    about 0.05 s (small rotors are 0.02-0.05 s); beyond that lower k_rate."""
    thrust_saturation: bool = False
    """Clip the actual rotor thrusts to the airframe's limits inside the model."""
    drag_per_s: float = 0.0
    """Linear aerodynamic drag on body velocities in still air: acceleration -drag_per_s *
    velocity, 1/s. With ``wind`` set this must stay 0: the drag is then the wind's
    (:attr:`Wind.drag_per_s`), on the air-relative velocity, so it is not counted twice."""
    ground: bool = False
    """A ground at z = 0 that vehicles cannot fall through (the live SITL turns it on; the
    paper's scenarios fly through z = 0 freely, as the paper's model does)."""
    wind: Wind | None = None
    """Steady wind and gusts (see :class:`Wind`); None, the default, is still air and the
    paper's model bit for bit."""

    def __post_init__(self) -> None:
        _non_negative(self, "rotor_tau_s", "drag_per_s")
        for name in ("thrust_saturation", "ground"):
            if not isinstance(getattr(self, name), bool):
                raise AirframeError(f"ModelOptions.{name} must be true or false")
        if self.wind is not None:
            if not isinstance(self.wind, Wind):
                raise AirframeError(f"ModelOptions.wind must be a Wind or None, got {self.wind!r}")
            if self.drag_per_s > 0.0:
                raise AirframeError(
                    "ModelOptions.drag_per_s must be 0 when wind is set: the wind acts through "
                    "Wind.drag_per_s on the air-relative velocity (set the drag there)"
                )


@dataclass(frozen=True, slots=True)
class StabilizerGains:
    """Gains and limits of the nested loops (eq. 13-16)."""

    k_pos: float = 1.0
    """Position-hold gain k_x = k_y of 13a/14a, 1/s."""
    k_alt: float = 0.3
    """Position-hold gain k_z of 15a, 1/s.

    15b limits the vertical acceleration to ``climb_accel_max_mps2`` (1 m/s^2),
    so a climb at speed v can only stop without overshoot if k_z v stays below
    that limit; 0.3 keeps take-off, RTL and landing holds nearly overshoot-free."""
    vel_max_mps: float = 6.0
    """Velocity limit of the position-hold loops (13a-15a), m/s."""
    k_vel: float = 2.0
    """Horizontal velocity gains k_u = k_v (13b, 14b), 1/s."""
    k_att: float = 10.0
    """Attitude gains k_theta = k_phi (13c, 14c), 1/s."""
    k_rate: float = 40.0
    """Rate gains k_q = k_p (13d, 14d), 1/s."""
    tilt_max_rad: float = 0.5
    """Roll and pitch limit of 13b/14b, rad (the paper's 0.5)."""
    k_w: float = 3.0
    """Vertical speed gain k_w (15b), 1/s."""
    climb_accel_max_mps2: float = 1.0
    """Vertical acceleration limit of 15b (the paper's tanh has a limit of 1), m/s^2."""
    k_yaw: float = 4.0
    """Heading gain k_psi (16), 1/s."""
    k_yaw_rate: float = 15.0
    """Yaw-rate gain k_r (16), 1/s."""

    def __post_init__(self) -> None:
        _positive(self, *(f.name for f in fields(self)))
