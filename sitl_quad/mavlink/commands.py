"""COMMAND_LONG and COMMAND_INT: one small handler per command, and the ACK around them.

:meth:`Commands._on_command` checks the parameters the command reads (a
NaN or infinity in one it ignores is fine: MAVSDK and others put NaN in the
unused ones, as MAVLink allows), looks the command up in
the vehicle's table (``SimVehicle.COMMANDS``, flight commands from here and
stream commands from :mod:`~sitl_quad.mavlink.streams`), and turns the
handler's :class:`Outcome` into the COMMAND_ACK, a STATUSTEXT with the reason,
and whatever the command asked for, in ArduPilot's order. The older SET_MODE
message is answered here too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.vehicle_state import VehicleCore, VehicleView
from swarm_mavlink import ardupilot as ap

FORCE_MAGIC = 21196
"""param2 of COMPONENT_ARM_DISARM that forces arming or disarming (ArduPilot)."""

ACCEPTED, DENIED, UNSUPPORTED = (
    mav.MAV_RESULT_ACCEPTED,
    mav.MAV_RESULT_DENIED,
    mav.MAV_RESULT_UNSUPPORTED,
)


class CommandArgs(NamedTuple):
    """The parameters of a COMMAND_LONG or COMMAND_INT that a command handler reads.

    param5 and param6 (COMMAND_INT's x and y) are read by none of the commands
    the simulator answers; param7 is COMMAND_INT's z.
    """

    param1: float
    param2: float
    param3: float
    param4: float
    param7: float

    @classmethod
    def of(cls, msg) -> CommandArgs:
        p7 = msg.param7 if hasattr(msg, "param7") else msg.z
        return cls(msg.param1, msg.param2, msg.param3, msg.param4, p7)


@dataclass(frozen=True)
class Outcome:
    """What a command handler decided: the ACK result, a reason, and messages to follow."""

    result: int
    reason: str = ""
    """Sent as a STATUSTEXT after the ACK when not empty."""
    extra: tuple = ()
    """Messages sent after the ACK (and the reason), e.g. the one REQUEST_MESSAGE asked for."""


CommandHandler = Callable[[Any, CommandArgs, float, VehicleView], Outcome]
"""A command handler: (vehicle, args, now_s, view) -> Outcome."""

FINITE_PARAMS: Mapping[int, tuple[str, ...]] = {
    mav.MAV_CMD_DO_SET_MODE: ("param1", "param2"),
    mav.MAV_CMD_NAV_TAKEOFF: ("param7",),
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: ("param1", "param2"),
    mav.MAV_CMD_REQUEST_MESSAGE: ("param1",),
}
"""The parameters a command reads as numbers, which must be finite (else DENIED).

As ArduCopter reads them: NAV_LAND and NAV_RETURN_TO_LAUNCH read none (any
NaN is fine), COMPONENT_ARM_DISARM compares param1 with 1 and 0 (NaN is
neither: UNSUPPORTED) and param2 with the force magic, NAV_TAKEOFF reads only
its altitude (param7) and whether param3 is zero.
"""

TAKEOFF_MODES = (ap.GUIDED, ap.LOITER)
"""ArduCopter modes with a user take-off (has_user_takeoff); ALT_HOLD too when param3 != 0."""


class Commands(VehicleCore):
    """The command envelope and the flight commands (mode, arm, take-off, land, RTL)."""

    COMMANDS: ClassVar[Mapping[int, CommandHandler]] = {}
    """MAV_CMD -> handler; set by the vehicle class that composes the mixins."""
    FINITE: ClassVar[Mapping[int, tuple[str, ...]]] = FINITE_PARAMS
    """MAV_CMD -> the parameters that must be finite (the autopilot's reading of them)."""

    def _on_command(self, msg, now_s: float, view: VehicleView) -> list:
        """COMMAND_LONG or COMMAND_INT: one handler per command, then the ACK and any reason.

        The ACK comes first; a refusal's reason follows as a STATUSTEXT (WARNING
        when denied, INFO otherwise), then what the command asked for (the
        message of REQUEST_MESSAGE), in the order ArduPilot sends them.
        """
        self.counters.commands += 1
        cmd = msg.command
        args = CommandArgs.of(msg)
        if not all(math.isfinite(getattr(args, p)) for p in self.FINITE.get(cmd, ())):
            self.counters.refused += 1
            return [
                self._ack(cmd, mav.MAV_RESULT_DENIED),
                self._text(mav.MAV_SEVERITY_WARNING, f"Command {cmd}: parameters must be finite"),
            ]
        handler = self.COMMANDS.get(cmd)
        outcome = handler(self, args, now_s, view) if handler else Outcome(UNSUPPORTED)
        if outcome.result == DENIED:
            self.counters.refused += 1
        elif outcome.result == UNSUPPORTED:
            self.counters.unsupported += 1
        replies = [self._ack(cmd, outcome.result)]
        if outcome.reason:
            denied = outcome.result == DENIED
            severity = mav.MAV_SEVERITY_WARNING if denied else mav.MAV_SEVERITY_INFO
            replies.append(self._text(severity, outcome.reason))
        return replies + list(outcome.extra)

    def _on_set_mode(self, msg, now_s: float, view: VehicleView) -> list:
        """The older SET_MODE message; ArduPilot answers it with a COMMAND_ACK for id 11."""
        if msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            done, reason = self._set_mode(int(msg.custom_mode), view)
        else:
            done, reason = False, "Only custom modes are supported"
        result = mav.MAV_RESULT_ACCEPTED if done else mav.MAV_RESULT_DENIED
        replies = [self._ack(mav.MAVLINK_MSG_ID_SET_MODE, result)]
        if not done:
            replies.append(self._text(mav.MAV_SEVERITY_WARNING, reason))
        return replies

    def _cmd_set_mode(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        if not int(args.param1) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome(DENIED, "Only custom modes are supported")
        done, reason = self._set_mode(int(args.param2), view)
        return Outcome(ACCEPTED if done else DENIED, reason)

    def _cmd_arm_disarm(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        force = args.param2 == FORCE_MAGIC
        if args.param1 == 1:
            return self._arm(now_s, view, force=force)
        if args.param1 != 0:
            return Outcome(UNSUPPORTED)  # ArduCopter: neither arm (1) nor disarm (0)
        if self.in_air and not force:
            return Outcome(DENIED, "Disarm: vehicle in the air")
        self._disarm()
        return Outcome(ACCEPTED, extra=(self._text(mav.MAV_SEVERITY_INFO, "Disarming motors"),))

    def _arm(self, now_s: float, view: VehicleView, *, force: bool) -> Outcome:
        if self.armed:
            return Outcome(ACCEPTED)
        if not (self.ready(now_s) or force):
            return Outcome(DENIED, "PreArm: Waiting for GPS and EKF")
        if self.mode in (ap.RTL, ap.LAND, ap.AUTO) and not force:
            return Outcome(DENIED, f"Arm: Mode not armable ({ap.MODE_NAMES[self.mode]})")
        self.armed, self._armed_at = True, now_s
        self.crashed = False
        self._hold_enu_m = view.pos_enu_m.copy()
        return Outcome(ACCEPTED, extra=(self._text(mav.MAV_SEVERITY_INFO, "Arming motors"),))

    def _cmd_takeoff(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        alt_m = args.param7
        if not (self.mode in TAKEOFF_MODES or (self.mode == ap.ALT_HOLD and args.param3 != 0)):
            return Outcome(DENIED, "Takeoff: not in GUIDED or LOITER")
        if not self.armed:
            return Outcome(DENIED, "Takeoff: not armed")
        if self.in_air:
            return Outcome(DENIED, "Takeoff: already flying")
        if not alt_m > 0:
            return Outcome(DENIED, "Takeoff: altitude must be > 0")
        self._takeoff_alt_m = float(alt_m)
        self.in_air = True
        self._hold_enu_m = view.pos_enu_m.copy()
        self._hold_enu_m[2] = self.spawn_enu_m[2] + float(alt_m)
        self._target = "hold"
        return Outcome(ACCEPTED)

    def _cmd_land(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        self._set_mode(ap.LAND, view)
        return Outcome(ACCEPTED)

    def _cmd_return_to_launch(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        self._set_mode(ap.RTL, view)
        return Outcome(ACCEPTED)


FLIGHT_COMMANDS: Mapping[int, CommandHandler] = {
    mav.MAV_CMD_DO_SET_MODE: Commands._cmd_set_mode,
    mav.MAV_CMD_COMPONENT_ARM_DISARM: Commands._cmd_arm_disarm,
    mav.MAV_CMD_NAV_TAKEOFF: Commands._cmd_takeoff,
    mav.MAV_CMD_NAV_LAND: Commands._cmd_land,
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: Commands._cmd_return_to_launch,
}
"""The flight commands this module answers."""
