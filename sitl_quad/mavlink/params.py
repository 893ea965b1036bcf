"""The parameter table of one simulated vehicle (PARAM_* protocol, C-cast encoding).

ArduPilot encodes integer parameters "C-cast": the float field carries the
number itself, not its bit pattern, and says so in AUTOPILOT_VERSION
(PARAM_ENCODE_C_CAST). Names follow ArduCopter where it has one
(SYSID_THISMAV, GUID_TIMEOUT, LAND_SPEED, RTL_ALT, DISARM_DELAY, BATT_*); our
stabilizer's gains are under SQ_* and the readiness delay under SIM_SETTLE_S.

The battery monitor's parameters are ArduCopter's with its defaults
(libraries/AP_BattMonitor/AP_BattMonitor_Params.cpp): BATT_LOW_VOLT 10.5 V,
BATT_LOW_TIMER 10 s, BATT_FS_VOLTSRC 0 (raw voltage), every other threshold and
both actions 0 (off: a failsafe only warns). Two start from the simulated
pack instead, as an operator would set them: BATT_CAPACITY is the pack's
capacity, and BATT_LOW_VOLT is 3.5 V per cell (ArduCopter's 10.5 V is that
for a 3S pack, the default one).
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.params import StabilizerGains

INT = mav.MAV_PARAM_TYPE_INT16
INT32 = mav.MAV_PARAM_TYPE_INT32
REAL = mav.MAV_PARAM_TYPE_REAL32

# name -> (StabilizerGains field) for the stabilizer's gains and limits.
GAIN_PARAMS = {
    "SQ_K_POS": "k_pos",
    "SQ_K_ALT": "k_alt",
    "SQ_VEL_MAX": "vel_max_mps",
    "SQ_K_VEL": "k_vel",
    "SQ_K_ATT": "k_att",
    "SQ_K_RATE": "k_rate",
    "SQ_TILT_MAX": "tilt_max_rad",
    "SQ_K_W": "k_w",
    "SQ_ACC_Z_MAX": "climb_accel_max_mps2",
    "SQ_K_YAW": "k_yaw",
    "SQ_K_YAWRATE": "k_yaw_rate",
}
assert set(GAIN_PARAMS.values()) == {f.name for f in fields(StabilizerGains)}


# Ranges where ArduCopter documents one (LAND_SPEED 30-200 cm/s, ...); 0 disables DISARM_DELAY.
_RANGES = {
    "GUID_TIMEOUT": (0.1, 5.0),
    "LAND_SPEED": (30, 200),
    "WPNAV_SPEED_UP": (10, 1000),
    "RTL_ALT": (200, 300000),
    "DISARM_DELAY": (0, 127),
    "ARMING_CHECK": (0, 1 << 20),
    "SIM_SETTLE_S": (0.0, 600.0),
    "SYSID_MYGCS": (1, 255),
    "FS_GCS_ENABLE": (0, 7),
    "FS_GCS_TIMEOUT": (2.0, 120.0),
    "BATT_MONITOR": (4, 4),  # analog voltage and current, the only monitor simulated
    "BATT_CAPACITY": (0, 1_000_000),
    "BATT_LOW_TIMER": (0, 120),
    "BATT_FS_VOLTSRC": (0, 1),
    "BATT_LOW_VOLT": (0.0, 1000.0),
    "BATT_CRT_VOLT": (0.0, 1000.0),
    "BATT_LOW_MAH": (0.0, 1_000_000.0),
    "BATT_CRT_MAH": (0.0, 1_000_000.0),
    "BATT_FS_LOW_ACT": (0, 7),
    "BATT_FS_CRT_ACT": (0, 7),
}

LOW_VOLT_PER_CELL_V = 3.5
"""BATT_LOW_VOLT per cell at start: ArduCopter's default 10.5 V over the three cells of 3S."""


class ParamError(ValueError):
    """A PARAM_SET the vehicle refuses (unknown name, bad value)."""


class ParamTable:
    """Ordered parameters with their MAVLink types; values are floats."""

    def __init__(
        self,
        sysid: int,
        gains: StabilizerGains,
        settle_s: float,
        *,
        batt_capacity_mah: float = 3300.0,
        batt_cells: int = 3,
    ) -> None:
        self._types: dict[str, int] = {}
        self._values: dict[str, float] = {}
        self._add("SYSID_THISMAV", sysid, INT)
        self._add("SYSID_MYGCS", 255, INT)
        self._add("GUID_TIMEOUT", 3.0, REAL)
        self._add("LAND_SPEED", 50, INT)  # cm/s, ArduCopter's unit
        self._add("WPNAV_SPEED_UP", 250, INT)  # cm/s
        self._add("RTL_ALT", 1500, INT)  # cm
        self._add("DISARM_DELAY", 10, INT)  # s
        # GCS failsafe: 0 off, 1 RTL, 5 LAND (ArduCopter's numbers); ArduCopter's default
        # timeout is 5 s, ours 10 s as our operators asked.
        self._add("FS_GCS_ENABLE", 5, INT)
        self._add("FS_GCS_TIMEOUT", 10.0, REAL)  # s
        self._add("ARMING_CHECK", 1, INT)  # all pre-arm checks on (ArduCopter's default)
        self._add("SIM_SETTLE_S", settle_s, REAL)
        self._add("BATT_MONITOR", 4, INT)
        self._add("BATT_CAPACITY", round(batt_capacity_mah), INT32)  # mAh
        self._add("BATT_LOW_TIMER", 10, INT)  # s
        self._add("BATT_FS_VOLTSRC", 0, INT)  # 0 raw, 1 sag compensated
        self._add("BATT_LOW_VOLT", round(LOW_VOLT_PER_CELL_V * batt_cells, 2), REAL)  # V
        self._add("BATT_CRT_VOLT", 0.0, REAL)  # V, 0 off
        self._add("BATT_LOW_MAH", 0.0, REAL)  # mAh left, 0 off
        self._add("BATT_CRT_MAH", 0.0, REAL)
        # 0 none, 1 land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or land, 5 terminate,
        # 6 DO_LAND_START or RTL, 7 brake or land (ArduCopter's numbers).
        self._add("BATT_FS_LOW_ACT", 0, INT)
        self._add("BATT_FS_CRT_ACT", 0, INT)
        for name, attr in GAIN_PARAMS.items():
            self._add(name, getattr(gains, attr), REAL)

    def _add(self, name: str, value: float, ptype: int) -> None:
        self._types[name] = ptype
        self._values[name] = float(value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __len__(self) -> int:
        return len(self._values)

    def names(self) -> list[str]:
        return list(self._values)

    def index(self, name: str) -> int:
        return self.names().index(name)

    def type_of(self, name: str) -> int:
        return self._types[name]

    def wire_value(self, name: str) -> float:
        """PARAM_VALUE.param_value: the number itself (ArduPilot's C-cast encoding)."""
        return self._values[name]

    def from_wire(self, name: str, wire: float) -> float:
        """The value a PARAM_SET carries (C-cast: the number itself)."""
        return wire

    def set(self, name: str, value: float) -> float:
        """Change one parameter; returns the value stored (integers are rounded)."""
        if name not in self._values:
            from sitl_quad.mavlink.px4_params import PX4_NAMES

            hint = " (a PX4 name; this vehicle runs ArduPilot)" if name in PX4_NAMES else ""
            raise ParamError(f"unknown parameter {name}{hint}")
        if value != value or value in (float("inf"), float("-inf")):
            raise ParamError(f"{name}: value must be finite")
        low, high = _RANGES.get(name, (-math.inf, math.inf))
        if name in GAIN_PARAMS:
            low, high = 1e-6, 1000.0
        if not low <= value <= high:
            raise ParamError(f"{name} must be in [{low:g}, {high:g}], got {value:g}")
        if name == "SYSID_THISMAV" and not 1 <= value <= 254:
            raise ParamError("SYSID_THISMAV must be in 1..254")
        if self._types[name] in (INT, INT32):
            value = float(round(value))
        self._values[name] = float(value)
        return self._values[name]

    def gains(self, base: StabilizerGains) -> StabilizerGains:
        """The stabilizer gains as the table now says."""
        return replace(base, **{attr: self._values[name] for name, attr in GAIN_PARAMS.items()})
