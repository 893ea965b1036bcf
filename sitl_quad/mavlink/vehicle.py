"""One simulated ArduCopter as MAVLink sees it: a pure state machine over parsed messages.

No sockets and no clock here: :meth:`SimVehicle.handle` takes a message and
the simulated time and returns the replies; :meth:`SimVehicle.update` runs
the flight-mode logic (take-off, guided targets and their timeout, land,
RTL, auto-disarm, hard-landing reports); :meth:`SimVehicle.setpoint` says
what the stabilizer must do; :meth:`SimVehicle.streams` returns the
telemetry that is due. The host feeds it and moves the bytes.

Frames: each vehicle's LOCAL_NED origin is its own home (where it was
spawned), as on a real ArduCopter; the physics is in the host's ENU frame.

One job per module, put together here as mixins over one state
(:class:`~sitl_quad.mavlink.vehicle_state.VehicleCore`):

- ``vehicle_state``: the state, mode changes, disarm, the setpoint;
- ``commands``: COMMAND_LONG/INT and SET_MODE, the flight commands;
- ``setpoints``: SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT;
- ``streams`` and ``telemetry``: which messages are due and how each is built;
- ``param_protocol``: PARAM_* (and the MAVFTP refusal);
- ``modes``: what changes with time alone (take-off, brake, RTL, land, failsafe);
- ``battery_monitor``: consumed charge, remaining %, the battery failsafe.

What the vehicle answers is in two tables here: :attr:`SimVehicle.COMMANDS`
(MAV_CMD -> handler) and ``_HANDLERS`` (message type -> handler).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.commands import FLIGHT_COMMANDS, CommandHandler, Commands
from sitl_quad.mavlink.modes import BRAKE_MAX_S, BRAKED_MPS, HARD_LANDING_MPS, FlightLogic
from sitl_quad.mavlink.param_protocol import Parameters
from sitl_quad.mavlink.setpoints import Setpoints
from sitl_quad.mavlink.streams import STREAM_COMMANDS, Streams
from sitl_quad.mavlink.vehicle_state import Counters, Setpoint, VehicleView

__all__ = [
    "BRAKED_MPS",
    "BRAKE_MAX_S",
    "HARD_LANDING_MPS",
    "Counters",
    "Setpoint",
    "SimVehicle",
    "VehicleView",
]


class SimVehicle(Commands, Setpoints, Streams, Parameters, FlightLogic):
    """Protocol and flight-mode logic of one vehicle."""

    COMMANDS: ClassVar[Mapping[int, CommandHandler]] = {**FLIGHT_COMMANDS, **STREAM_COMMANDS}
    """The commands the simulator answers; any other is UNSUPPORTED."""

    def handle(self, msg, now_s: float, view: VehicleView) -> list:
        """Replies to one parsed message (empty when none is due)."""
        self.counters.received += 1
        kind = msg.get_type()
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.counters.wrong_target += 1
            return []
        if kind == "HEARTBEAT" and self._feeds_gcs_failsafe(msg):
            self.last_gcs_s = now_s
            if self.gcs_failsafe:
                self.gcs_failsafe = False  # the mode it chose stays, as on ArduCopter
                return [self._text(mav.MAV_SEVERITY_INFO, "GCS Failsafe Cleared")]
        handler = _HANDLERS.get(kind)
        # By name, so that an autopilot personality's override of a handler is the one called.
        return getattr(self, handler.__name__)(msg, now_s, view) if handler else []

    def _feeds_gcs_failsafe(self, msg) -> bool:
        """ArduCopter's handle_heartbeat: any HEARTBEAT from SYSID_MYGCS, whatever its type."""
        return self.is_gcs(msg.get_srcSystem())

    def _on_mission_request_list(self, msg, now_s: float, view: VehicleView) -> list:
        return [
            mav.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type
            )
        ]

    def _on_timesync(self, msg, now_s: float, view: VehicleView) -> list:
        if msg.tc1 != 0:
            return []  # a reply to someone else's request
        return [mav.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1)]


_HANDLERS: Mapping[str, Callable[..., list]] = {
    "COMMAND_LONG": SimVehicle._on_command,
    "COMMAND_INT": SimVehicle._on_command,
    "SET_MODE": SimVehicle._on_set_mode,
    "REQUEST_DATA_STREAM": SimVehicle._on_request_data_stream,
    "PARAM_REQUEST_LIST": SimVehicle._on_param_request_list,
    "PARAM_REQUEST_READ": SimVehicle._on_param_request_read,
    "PARAM_SET": SimVehicle._on_param_set,
    "MISSION_REQUEST_LIST": SimVehicle._on_mission_request_list,
    "TIMESYNC": SimVehicle._on_timesync,
    "FILE_TRANSFER_PROTOCOL": SimVehicle._on_ftp,
    "SET_POSITION_TARGET_LOCAL_NED": SimVehicle._on_setpoint_local,
    "SET_POSITION_TARGET_GLOBAL_INT": SimVehicle._on_setpoint_global,
}
