"""PX4's parameters on a simulated vehicle: its names, types, defaults and bytewise encoding.

PX4 sends an INT32 parameter "bytewise": PARAM_VALUE's float field carries
the integer's four bytes, not its value, and AUTOPILOT_VERSION says so
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); a PARAM_SET of an INT32 is
read the same way. REAL32 parameters travel as themselves.

The flight logic shared with the ArduPilot personality reads ArduPilot's
names (LAND_SPEED in cm/s, RTL_ALT in cm, ...). :class:`Px4ParamTable` keeps
that table hidden underneath: a PX4 parameter that has an ArduPilot
counterpart writes it through (with the unit converted), and the
ArduPilot-only behaviours PX4 does not have (the GCS failsafe FS_GCS_*, the
DISARM_DELAY idle disarm, the battery failsafe) are switched off there, PX4's
own (COM_DISARM_*, NAV_DLL_ACT, COM_OBL_RC_ACT) running in
:mod:`~sitl_quad.mavlink.px4_modes`. Over the wire only PX4's names exist.

Defaults are PX4's (the parameter definitions in its commander, navigator,
mc_pos_control, geofence and battery modules) unless said otherwise.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.params import GAIN_PARAMS, ParamError, ParamTable
from sitl_quad.params import StabilizerGains

INT32 = mav.MAV_PARAM_TYPE_INT32
REAL = mav.MAV_PARAM_TYPE_REAL32


def int32_to_wire(value: int) -> float:
    """An INT32 parameter as PX4 puts it in the float field: its four bytes."""
    return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])


def wire_to_int32(wire: float) -> int:
    """The INT32 a bytewise-encoded float field carries."""
    return int(struct.unpack("<i", struct.pack("<f", wire))[0])


# name: (type, default, (low, high), ArduPilot name underneath or None, PX4 value -> its value)
_Spec = tuple[int, float, tuple[float, float], str | None, Callable[[float], float] | None]

_PX4: dict[str, _Spec] = {
    "MAV_SYS_ID": (INT32, 1, (1, 254), "SYSID_THISMAV", None),
    "COM_OF_LOSS_T": (REAL, 1.0, (0.0, 60.0), None, None),
    # 0 Position, 1 Altitude, 2 Manual (all three need RC: without it PX4 flies RTL),
    # 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm.
    "COM_OBL_RC_ACT": (INT32, 0, (0, 7), None, None),
    "COM_DISARM_LAND": (REAL, 2.0, (-1.0, 20.0), None, None),
    "COM_DISARM_PRFLT": (REAL, 10.0, (-1.0, 20.0), None, None),
    "MIS_TAKEOFF_ALT": (REAL, 2.5, (0.0, 80.0), None, None),
    "MPC_LAND_SPEED": (REAL, 0.7, (0.3, 2.0), "LAND_SPEED", lambda v: v * 100.0),
    "RTL_RETURN_ALT": (REAL, 60.0, (2.0, 3000.0), "RTL_ALT", lambda v: v * 100.0),
    # 0 Disabled, 1 Hold, 2 Return, 3 Land, 5 Disarm, 6 Terminate (4 is unused).
    "NAV_DLL_ACT": (INT32, 0, (0, 6), None, None),
    "COM_DL_LOSS_T": (INT32, 10, (5, 300), None, None),
    "COM_FAIL_ACT_T": (REAL, 5.0, (0.0, 25.0), None, None),  # Hold before a failsafe acts
    # Geofence: reported and settable, not enforced here (no fence is simulated).
    "GF_ACTION": (INT32, 2, (0, 5), None, None),
    "GF_MAX_HOR_DIST": (REAL, 0.0, (0.0, 10000.0), None, None),
    "GF_MAX_VER_DIST": (REAL, 0.0, (0.0, 10000.0), None, None),
    # Battery: capacity and cells describe the simulated pack; the thresholds and
    # COM_LOW_BAT_ACT are reported, PX4's battery failsafe is not simulated.
    "BAT1_CAPACITY": (REAL, 3300.0, (-1.0, 1_000_000.0), "BATT_CAPACITY", None),
    "BAT1_N_CELLS": (INT32, 3, (1, 16), None, None),
    "BAT_LOW_THR": (REAL, 0.15, (0.12, 0.5), None, None),
    "BAT_CRIT_THR": (REAL, 0.07, (0.05, 0.5), None, None),
    "BAT_EMERGEN_THR": (REAL, 0.05, (0.03, 0.5), None, None),
    "COM_LOW_BAT_ACT": (INT32, 0, (0, 3), None, None),
}

_SIMULATOR = ("SIM_SETTLE_S", *GAIN_PARAMS)
"""Ours in both personalities: the readiness delay and the stabilizer's gains."""

_OFF_UNDERNEATH = {
    "FS_GCS_ENABLE": 0,  # PX4's data-link loss is NAV_DLL_ACT
    "DISARM_DELAY": 0,  # PX4's idle disarm is COM_DISARM_PRFLT
    "BATT_LOW_VOLT": 0.0,  # no ArduPilot battery failsafe
    "GUID_TIMEOUT": 5.0,  # OFFBOARD loss is COM_OF_LOSS_T, checked before this
}

PX4_NAMES = frozenset(_PX4)
"""Every PX4 parameter the simulator has (for a clear error in ArduPilot mode)."""


class Px4ParamTable(ParamTable):
    """PX4's parameters over the wire, ArduPilot's underneath for the shared flight logic."""

    def __init__(
        self,
        sysid: int,
        gains: StabilizerGains,
        settle_s: float,
        *,
        batt_capacity_mah: float = 3300.0,
        batt_cells: int = 3,
    ) -> None:
        super().__init__(
            sysid, gains, settle_s, batt_capacity_mah=batt_capacity_mah, batt_cells=batt_cells
        )
        for name, value in _OFF_UNDERNEATH.items():
            super().set(name, value)
        self._px4_types: dict[str, int] = {}
        self._px4: dict[str, float] = {}
        for name, (ptype, default, _, _, _) in _PX4.items():
            self._px4_types[name] = ptype
            self._px4[name] = float(default)
        self._px4["MAV_SYS_ID"] = float(sysid)
        self._px4["BAT1_CAPACITY"] = float(round(batt_capacity_mah))
        self._px4["BAT1_N_CELLS"] = float(batt_cells)
        for name in ("MPC_LAND_SPEED", "RTL_RETURN_ALT"):
            self.set(name, self._px4[name])  # write the PX4 defaults through
        self._wire_names = [*_PX4, *_SIMULATOR]

    def __getitem__(self, name: str) -> float:
        if name in self._px4:
            return self._px4[name]
        return super().__getitem__(name)

    def __len__(self) -> int:
        return len(self._wire_names)

    def names(self) -> list[str]:
        return list(self._wire_names)

    def type_of(self, name: str) -> int:
        if name in self._px4_types:
            return self._px4_types[name]
        return super().type_of(name)

    def wire_value(self, name: str) -> float:
        """PARAM_VALUE.param_value: INT32 bytewise, as PX4 sends it."""
        if self.type_of(name) == INT32:
            return int32_to_wire(round(self[name]))
        return self[name]

    def from_wire(self, name: str, wire: float) -> float:
        """A PARAM_SET's value: an INT32 parameter's bytes decoded (PX4's bytewise encoding)."""
        if name in self._px4_types and self._px4_types[name] == INT32:
            return float(wire_to_int32(wire))
        return wire

    def set_underneath(self, name: str, value: float) -> float:
        """Change one of the hidden ArduPilot-named parameters (SYSID_MYGCS, ...)."""
        return super().set(name, value)

    def set(self, name: str, value: float) -> float:
        """Change a PX4 (or simulator) parameter; ArduPilot's names are refused with a hint."""
        if name in _SIMULATOR:
            return super().set(name, value)
        spec = _PX4.get(name)
        if spec is None:
            raise ParamError(_unknown(name))
        ptype, _, (low, high), underneath, convert = spec
        if not math.isfinite(value):
            raise ParamError(f"{name}: value must be finite")
        if not low <= value <= high:
            raise ParamError(f"{name} must be in [{low:g}, {high:g}], got {value:g}")
        if ptype == INT32:
            value = float(round(value))
        if underneath is not None:
            super().set(underneath, convert(value) if convert else value)
        self._px4[name] = float(value)
        return self._px4[name]


def _unknown(name: str) -> str:
    from sitl_quad.mavlink.params import ParamTable as _ArduPilot

    ardupilot = _ArduPilot(1, StabilizerGains(), 3.0)
    if name in ardupilot.names():
        return f"unknown parameter {name} (an ArduPilot name; this vehicle runs PX4)"
    return f"unknown parameter {name}"
