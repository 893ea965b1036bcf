"""PX4's flight modes as they travel in HEARTBEAT.custom_mode and MAV_CMD_DO_SET_MODE.

PX4 packs a main mode and, for AUTO, a sub-mode into the 32-bit custom_mode:
``(sub_mode << 24) | (main_mode << 16)`` (px4_custom_mode.h). DO_SET_MODE
carries them apart: param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main,
param3 = sub. pymavlink's dialects have no enum for these, so they are written
once here, shared by the ground station and the simulator, and held against
the values measured on a real PX4 SITL (shared reference, section 10) by
``tests/test_px4_tables.py``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final

# ------------------------------------------------------------------ main modes

MAIN_MANUAL: Final[int] = 1
MAIN_ALTCTL: Final[int] = 2
MAIN_POSCTL: Final[int] = 3
MAIN_AUTO: Final[int] = 4
MAIN_ACRO: Final[int] = 5
MAIN_OFFBOARD: Final[int] = 6
MAIN_STABILIZED: Final[int] = 7

# ------------------------------------------------------------------ AUTO sub-modes

SUB_READY: Final[int] = 1
SUB_TAKEOFF: Final[int] = 2
SUB_LOITER: Final[int] = 3
SUB_MISSION: Final[int] = 4
SUB_RTL: Final[int] = 5
SUB_LAND: Final[int] = 6


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of PX4's (main, sub) mode."""
    if not (0 <= main <= 255 and 0 <= sub <= 255):
        raise ValueError(f"PX4 main and sub modes are bytes, got {main}, {sub}")
    return (sub << 24) | (main << 16)


def split(custom: int) -> tuple[int, int]:
    """(main, sub) of a PX4 HEARTBEAT.custom_mode (the inverse of :func:`custom_mode`)."""
    return (custom >> 16) & 0xFF, (custom >> 24) & 0xFF


MANUAL: Final[int] = custom_mode(MAIN_MANUAL)
ALTCTL: Final[int] = custom_mode(MAIN_ALTCTL)
POSCTL: Final[int] = custom_mode(MAIN_POSCTL)
OFFBOARD: Final[int] = custom_mode(MAIN_OFFBOARD)
"""The mode a swarm flies in: the vehicle follows SET_POSITION_TARGET_* streamed to it."""
STABILIZED: Final[int] = custom_mode(MAIN_STABILIZED)
AUTO_READY: Final[int] = custom_mode(MAIN_AUTO, SUB_READY)
AUTO_TAKEOFF: Final[int] = custom_mode(MAIN_AUTO, SUB_TAKEOFF)
AUTO_LOITER: Final[int] = custom_mode(MAIN_AUTO, SUB_LOITER)
"""PX4's Hold: where a take-off ends and where an OFFBOARD loss falls back without RC."""
AUTO_MISSION: Final[int] = custom_mode(MAIN_AUTO, SUB_MISSION)
AUTO_RTL: Final[int] = custom_mode(MAIN_AUTO, SUB_RTL)
AUTO_LAND: Final[int] = custom_mode(MAIN_AUTO, SUB_LAND)

MODE_NAMES: Final[Mapping[int, str]] = {
    MANUAL: "MANUAL",
    ALTCTL: "ALTCTL",
    POSCTL: "POSCTL",
    OFFBOARD: "OFFBOARD",
    STABILIZED: "STABILIZED",
    custom_mode(MAIN_ACRO): "ACRO",
    AUTO_READY: "AUTO.READY",
    AUTO_TAKEOFF: "AUTO.TAKEOFF",
    AUTO_LOITER: "AUTO.LOITER",
    AUTO_MISSION: "AUTO.MISSION",
    AUTO_RTL: "AUTO.RTL",
    AUTO_LAND: "AUTO.LAND",
}
"""PX4 custom_mode -> the name QGroundControl shows (main.sub for AUTO)."""
MODE_NUMBERS: Final[Mapping[str, int]] = {name: m for m, name in MODE_NAMES.items()}
"""Name -> PX4 custom_mode: the inverse of :data:`MODE_NAMES`."""
