"""One simulated PX4 multicopter: the ArduCopter vehicle's physics seams with PX4's personality.

The flight model, the stabilizer, the setpoint kinds, the stream scheduler and
the PARAM_* protocol are shared with :class:`~sitl_quad.mavlink.vehicle.SimVehicle`;
what PX4 does differently lives in :mod:`~sitl_quad.mavlink.px4_modes` (modes,
arming, commands, OFFBOARD and failsafes), :mod:`~sitl_quad.mavlink.px4_telemetry`
(what it reports) and :mod:`~sitl_quad.mavlink.px4_params` (its parameters).
This module only puts them together and lists the commands PX4 answers.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.commands import CommandHandler
from sitl_quad.mavlink.px4_modes import Px4FlightModes
from sitl_quad.mavlink.px4_telemetry import Px4Telemetry
from sitl_quad.mavlink.streams import STREAM_COMMANDS

PX4_COMMANDS: Mapping[int, CommandHandler] = {
    mav.MAV_CMD_DO_SET_MODE: Px4FlightModes._px4_set_mode,
    mav.MAV_CMD_COMPONENT_ARM_DISARM: Px4FlightModes._px4_arm_disarm,
    mav.MAV_CMD_NAV_TAKEOFF: Px4FlightModes._px4_takeoff,
    mav.MAV_CMD_NAV_LAND: Px4FlightModes._px4_land,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: Px4FlightModes._px4_return,
    **STREAM_COMMANDS,
}
"""The commands a simulated PX4 answers; any other is UNSUPPORTED."""

PX4_FINITE: Mapping[int, tuple[str, ...]] = {
    mav.MAV_CMD_DO_SET_MODE: ("param1", "param2", "param3"),
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: ("param1", "param2"),
    mav.MAV_CMD_REQUEST_MESSAGE: ("param1",),
}
"""Parameters that must be finite; NAV_TAKEOFF's NaN altitude means MIS_TAKEOFF_ALT."""


class Px4Vehicle(Px4Telemetry):
    """Protocol and flight-mode logic of one vehicle, as PX4 answers."""

    COMMANDS: ClassVar[Mapping[int, CommandHandler]] = PX4_COMMANDS
    FINITE: ClassVar[Mapping[int, tuple[str, ...]]] = PX4_FINITE
