"""A LiPo pack per vehicle: charge from the rotors' thrust, voltage that sags and recovers.

Pure numpy, vectorised over the N vehicles of a fleet and deterministic (no
noise). Three laws, each with where it comes from:

- Electrical power from thrust. Ideal momentum theory gives the induced
  power of a rotor of disk area A producing thrust T in hover as
  P_ideal = T^(3/2) / sqrt(2 rho A) (Leishman, *Principles of Helicopter
  Aerodynamics*, 2nd ed., ch. 2). A real rotor needs P_ideal / FM at the
  shaft, FM the figure of merit (0.5-0.7 for small propellers, ibid.), and
  the motor and ESC turn electrical power into shaft power with an efficiency
  eta (0.7-0.8 for small brushless drives). So P_elec = sum_i T_i^1.5 /
  (sqrt(2 rho A) FM eta), plus a constant avionics current. Forward flight
  is costed as hover at the same thrust (the thrust does rise with the tilt),
  which overstates it somewhat at speed: translational lift is not modelled.
  With the defaults (0.65 kg, 10-inch rotors, FM 0.6, eta 0.75) hover takes
  50.8 W: 4.1 A from a full 3S pack (12.5 V), 4.5 A at 11.3 V, plus 0.25 A of
  avionics.
- Open-circuit voltage from state of charge: a per-cell table of a LiPo's
  resting voltage (4.20 V full, 3.84 V at half, 3.27 V empty), the curve hobby
  pack makers publish for resting cells, interpolated linearly. A typical
  curve, not a measured one of any particular pack.
- Terminal voltage: the first-order Thevenin equivalent circuit,
  V = OCV(SoC) - I R0 - V1 with dV1/dt = (I R1 - V1) / tau: the ohmic drop R0
  appears at once with the load, the polarisation V1 builds up and relaxes
  with time constant tau, so the voltage sags under a thrust step and
  recovers when the load drops. The current that delivers power P solves
  P = I (OCV - V1 - I R0); past the pack's maximum power the current is held
  at that point (the pack cannot give more). Resistances are per cell for a
  3300 mAh pack (R0 10 mOhm, R1 6 mOhm, tau 15 s, orders of magnitude of
  fitted Thevenin models of hobby LiPo cells) and scale as 3300 / capacity,
  so a smaller pack of the same build sags more.

State of charge is integrated from the current (coulomb counting, no
Peukert or temperature effect); a pack run past empty stays at the empty
voltage and keeps counting what it was asked for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sitl_quad.errors import AirframeError

OCV_SOC = np.linspace(0.0, 1.0, 21)
"""State of charge of each entry of :data:`OCV_CELL_V`, 0 (empty) to 1 (full), in 5 % steps."""
OCV_CELL_V = np.array(
    [
        3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
        3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20,
    ]
)  # fmt: skip
"""Resting (open-circuit) voltage of one LiPo cell at each of :data:`OCV_SOC`, V."""

REFERENCE_CAPACITY_MAH = 3300.0
"""The capacity the default resistances are given for; they scale as this / capacity."""


@dataclass(frozen=True, slots=True)
class BatteryPack:
    """One vehicle's pack and its power train. Defaults: a 3S 3300 mAh LiPo on the OS4 airframe.

    3S 3300 mAh because it is the pack ArduCopter's defaults describe
    (BATT_CAPACITY 3300 mAh, BATT_LOW_VOLT 10.5 V = 3.5 V per cell of 3S), and
    it suits a 0.65 kg quadrotor (some 270 g of LiPo); it hovers 34 min
    down to 20 % left.
    """

    capacity_mah: float = 3300.0
    """Charge of the full pack, mAh."""
    cells: int = 3
    """Cells in series."""
    start_pct: float = 100.0
    """State of charge at start, % of capacity."""
    r0_cell_ohm: float = 0.010
    """Ohmic resistance per cell of a 3300 mAh pack (wiring included), Ohm."""
    r1_cell_ohm: float = 0.006
    """Polarisation resistance per cell of a 3300 mAh pack, Ohm."""
    tau_s: float = 15.0
    """Polarisation time constant, s."""
    avionics_a: float = 0.25
    """Current of the autopilot, receiver and radio while armed, A."""
    rotor_radius_m: float = 0.127
    """Rotor radius (10-inch propellers), m: an assumption, the OS4 papers do not give it here."""
    figure_of_merit: float = 0.6
    """Ideal over actual rotor power in hover."""
    drive_efficiency: float = 0.75
    """Shaft power over electrical power of motor and ESC."""
    air_density_kgpm3: float = 1.225
    """Air density, kg/m^3 (ISA sea level)."""

    def __post_init__(self) -> None:
        for name in (
            "capacity_mah",
            "r0_cell_ohm",
            "tau_s",
            "rotor_radius_m",
            "figure_of_merit",
            "drive_efficiency",
            "air_density_kgpm3",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise AirframeError(f"BatteryPack.{name} must be > 0, got {value!r}")
            if not math.isfinite(value):
                raise AirframeError(f"BatteryPack.{name} must be finite, got {value!r}")
        for name in ("r1_cell_ohm", "avionics_a"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
                raise AirframeError(f"BatteryPack.{name} must be >= 0, got {value!r}")
        if isinstance(self.cells, bool) or not isinstance(self.cells, int) or self.cells < 1:
            raise AirframeError(f"BatteryPack.cells must be an integer >= 1, got {self.cells!r}")
        start = self.start_pct
        if isinstance(start, bool) or not isinstance(start, int | float) or not 0 <= start <= 100:
            raise AirframeError(f"BatteryPack.start_pct must be in 0..100, got {start!r}")
        if self.figure_of_merit > 1 or self.drive_efficiency > 1:
            raise AirframeError("BatteryPack.figure_of_merit and drive_efficiency must be <= 1")

    @property
    def r0_ohm(self) -> float:
        """Ohmic resistance of the whole pack, Ohm."""
        return self.cells * self.r0_cell_ohm * REFERENCE_CAPACITY_MAH / self.capacity_mah

    @property
    def r1_ohm(self) -> float:
        """Polarisation resistance of the whole pack, Ohm."""
        return self.cells * self.r1_cell_ohm * REFERENCE_CAPACITY_MAH / self.capacity_mah

    @property
    def power_coeff_w(self) -> float:
        """Electrical watts per rotor per N^1.5 of thrust: 1 / (sqrt(2 rho A) FM eta)."""
        area = math.pi * self.rotor_radius_m**2
        return 1.0 / (
            math.sqrt(2.0 * self.air_density_kgpm3 * area)
            * self.figure_of_merit
            * self.drive_efficiency
        )


def ocv_cell_v(soc: ArrayLike) -> np.ndarray:
    """Open-circuit voltage of one cell at state of charge ``soc`` (0..1, clipped), V."""
    volts: np.ndarray = np.interp(
        np.clip(np.asarray(soc, dtype=float), 0.0, 1.0), OCV_SOC, OCV_CELL_V
    )
    return volts


def rotor_power_w(thrust_n: ArrayLike, pack: BatteryPack) -> np.ndarray:
    """Electrical power the motors draw for these rotor thrusts (N, 4), N, per vehicle (N,), W."""
    t = np.clip(np.asarray(thrust_n, dtype=float), 0.0, None)
    power: np.ndarray = pack.power_coeff_w * np.sum(t**1.5, axis=-1)
    return power


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """What one vehicle's battery monitor would measure now."""

    voltage_v: float
    """Terminal voltage of the pack, V (sagging under load)."""
    current_a: float
    """Current drawn, A."""
    used_mah: float
    """Charge drawn since start, mAh."""
    used_wh: float
    """Energy drawn since start, Wh."""
    ohmic_r_ohm: float
    """The pack's ohmic resistance: what a monitor's resistance estimate converges to, Ohm."""

    @property
    def resting_v(self) -> float:
        """Voltage with the ohmic sag taken out (ArduPilot's voltage_resting_estimate), V."""
        return self.voltage_v + self.current_a * self.ohmic_r_ohm


class Batteries:
    """The packs of N vehicles, stepped together. Not thread-safe; one owner steps it."""

    def __init__(self, packs: list[BatteryPack]) -> None:
        if not packs:
            raise AirframeError("Batteries needs at least one pack")
        self.packs = list(packs)
        n = len(packs)
        self.capacity_mah = np.array([p.capacity_mah for p in packs])
        self.cells = np.array([p.cells for p in packs], dtype=float)
        self.r0_ohm = np.array([p.r0_ohm for p in packs])
        self.r1_ohm = np.array([p.r1_ohm for p in packs])
        self.tau_s = np.array([p.tau_s for p in packs])
        self.avionics_a = np.array([p.avionics_a for p in packs])
        self._k_w = np.array([p.power_coeff_w for p in packs])
        self.start_soc = np.array([p.start_pct / 100.0 for p in packs])
        self.used_mah = np.zeros(n)
        """Charge drawn since start, per vehicle, mAh."""
        self.used_wh = np.zeros(n)
        """Energy drawn since start, per vehicle, Wh."""
        self.v1_v = np.zeros(n)
        """Polarisation voltage of the RC branch, per vehicle, V."""
        self.current_a = np.zeros(n)
        """Current of the last step, per vehicle, A."""
        self.voltage_v = self.ocv_v.copy()
        """Terminal voltage after the last step, per vehicle, V."""

    @property
    def n(self) -> int:
        """Number of packs."""
        return int(self.capacity_mah.shape[0])

    @property
    def soc(self) -> np.ndarray:
        """True state of charge, 0..1 (clipped at empty), per vehicle."""
        soc: np.ndarray = np.clip(self.start_soc - self.used_mah / self.capacity_mah, 0.0, 1.0)
        return soc

    @property
    def ocv_v(self) -> np.ndarray:
        """Open-circuit voltage of each pack, V."""
        ocv: np.ndarray = self.cells * ocv_cell_v(self.soc)
        return ocv

    def load_current_a(self, power_w: ArrayLike) -> np.ndarray:
        """The current that delivers electrical power ``power_w`` (N,) now, A.

        Solves P = I (E - I R0) with E = OCV - V1 for the smaller root; beyond the
        pack's maximum power E^2 / (4 R0) the current stays at E / (2 R0).
        """
        p = np.clip(np.asarray(power_w, dtype=float), 0.0, None)
        e = np.clip(self.ocv_v - self.v1_v, 1e-6, None)
        disc = np.clip(e * e - 4.0 * self.r0_ohm * p, 0.0, None)
        current: np.ndarray = (e - np.sqrt(disc)) / (2.0 * self.r0_ohm)
        return current

    def step(self, dt_s: float, thrust_n: ArrayLike, armed: ArrayLike) -> None:
        """Draw current for ``dt_s`` seconds at rotor thrusts (N, 4), N; ``armed`` (N,) bool.

        A disarmed vehicle draws nothing (its pack holds, as if unplugged); an
        armed one draws the avionics current plus what its rotors need.
        """
        if not (math.isfinite(dt_s) and dt_s >= 0):
            raise AirframeError(f"dt_s must be >= 0, got {dt_s}")
        on = np.asarray(armed, dtype=bool)
        t = np.clip(np.asarray(thrust_n, dtype=float), 0.0, None)
        power = self._k_w * np.sum(t**1.5, axis=-1)
        current = np.where(on, self.load_current_a(power) + self.avionics_a, 0.0)
        # Exact discretisation of dV1/dt = (I R1 - V1) / tau with I held over the step.
        decay = np.exp(-dt_s / self.tau_s)
        self.v1_v = current * self.r1_ohm + (self.v1_v - current * self.r1_ohm) * decay
        ocv = self.ocv_v
        voltage = np.clip(ocv - self.v1_v - current * self.r0_ohm, 0.0, None)
        self.used_mah = self.used_mah + current * dt_s / 3.6
        self.used_wh = self.used_wh + voltage * current * dt_s / 3600.0
        self.current_a = current
        self.voltage_v = voltage

    def reading(self, i: int) -> BatteryReading:
        """Vehicle ``i``'s battery as its monitor measures it now."""
        return BatteryReading(
            voltage_v=float(self.voltage_v[i]),
            current_a=float(self.current_a[i]),
            used_mah=float(self.used_mah[i]),
            used_wh=float(self.used_wh[i]),
            ohmic_r_ohm=float(self.r0_ohm[i]),
        )


def packs_for(
    n: int, base: BatteryPack, capacity_mah: ArrayLike | None, start_pct: ArrayLike | None
) -> list[BatteryPack]:
    """N packs like ``base``, with one capacity and start charge for all or one per vehicle."""
    from dataclasses import replace

    def per_vehicle(values: ArrayLike | None, default: float, name: str) -> list[float]:
        if values is None:
            return [default] * n
        arr = np.atleast_1d(np.asarray(values, dtype=float))
        if arr.shape == (1,):
            return [float(arr[0])] * n
        if arr.shape != (n,):
            raise AirframeError(f"{name}: give one value or one per vehicle ({n}), got {arr.size}")
        return [float(v) for v in arr]

    caps = per_vehicle(capacity_mah, base.capacity_mah, "battery capacity")
    starts = per_vehicle(start_pct, base.start_pct, "battery start %")
    return [replace(base, capacity_mah=c, start_pct=s) for c, s in zip(caps, starts, strict=True)]


__all__ = [
    "OCV_CELL_V",
    "OCV_SOC",
    "Batteries",
    "BatteryPack",
    "BatteryReading",
    "ocv_cell_v",
    "packs_for",
    "rotor_power_w",
]
