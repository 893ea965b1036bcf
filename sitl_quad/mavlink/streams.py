"""Which telemetry streams are on, at what interval, and the commands that change them.

ArduPilot's two ways are both answered: SET_MESSAGE_INTERVAL (per message)
and the older REQUEST_DATA_STREAM (per group, mapped as ArduPilot maps it).
REQUEST_MESSAGE and REQUEST_AUTOPILOT_CAPABILITIES send one message now.
"""

from __future__ import annotations

from collections.abc import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.commands import ACCEPTED, UNSUPPORTED, CommandArgs, CommandHandler, Outcome
from sitl_quad.mavlink.telemetry import Telemetry
from sitl_quad.mavlink.vehicle_state import VehicleView

# REQUEST_DATA_STREAM groups as ArduPilot maps them.
STREAM_GROUPS = {
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mav.MAVLINK_MSG_ID_SYS_STATUS,
        mav.MAVLINK_MSG_ID_GPS_RAW_INT,
        mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    ),
    mav.MAV_DATA_STREAM_POSITION: (
        mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE,),
    mav.MAV_DATA_STREAM_EXTRA2: (mav.MAVLINK_MSG_ID_VFR_HUD,),
    mav.MAV_DATA_STREAM_EXTRA3: (
        mav.MAVLINK_MSG_ID_BATTERY_STATUS,
        mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
        mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
}
STREAM_GROUPS[mav.MAV_DATA_STREAM_ALL] = tuple(m for g in STREAM_GROUPS.values() for m in g)


class Streams(Telemetry):
    """Stream intervals and the one-shot message requests."""

    def streams(self, now_s: float, view: VehicleView) -> list:
        """Every stream message that is due now."""
        out = []
        for msg_id, interval in self.intervals_s.items():
            due = self._next_due.get(msg_id, 0.0)
            if now_s + 1e-9 >= due:
                self._next_due[msg_id] = max(due + interval, now_s)
                m = self._one_shot(msg_id, now_s, view)
                if m is not None:
                    out.append(m)
        return out

    def _set_interval(self, msg_id: int, interval_us: float, now_s: float) -> None:
        if interval_us < 0:
            self.intervals_s.pop(msg_id, None)
        elif interval_us == 0:
            self.intervals_s[msg_id] = self.DEFAULT_INTERVALS[msg_id]
        else:
            self.intervals_s[msg_id] = interval_us / 1e6
        self._next_due[msg_id] = now_s

    def _on_request_data_stream(self, msg, now_s: float, view: VehicleView) -> list:
        ids = [m for m in STREAM_GROUPS.get(msg.req_stream_id, ()) if m in self.DEFAULT_INTERVALS]
        for msg_id in ids:
            if not msg.start_stop or msg.req_message_rate <= 0:
                self.intervals_s.pop(msg_id, None)
            else:
                self.intervals_s[msg_id] = 1.0 / msg.req_message_rate
                self._next_due[msg_id] = now_s
        return []

    def _cmd_set_message_interval(
        self, args: CommandArgs, now_s: float, view: VehicleView
    ) -> Outcome:
        msg_id, interval_us = int(args.param1), args.param2
        if msg_id not in self.DEFAULT_INTERVALS:
            return Outcome(UNSUPPORTED, f"No stream for message {msg_id}")
        self._set_interval(msg_id, interval_us, now_s)
        return Outcome(ACCEPTED)

    def _cmd_request_message(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        reply = self._one_shot(int(args.param1), now_s, view)
        if reply is None:
            return Outcome(UNSUPPORTED, f"Cannot send message {int(args.param1)}")
        return Outcome(ACCEPTED, extra=(reply,))

    def _cmd_request_capabilities(
        self, args: CommandArgs, now_s: float, view: VehicleView
    ) -> Outcome:
        return Outcome(ACCEPTED, extra=(self._autopilot_version(),))


STREAM_COMMANDS: Mapping[int, CommandHandler] = {
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: Streams._cmd_set_message_interval,
    mav.MAV_CMD_REQUEST_MESSAGE: Streams._cmd_request_message,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Streams._cmd_request_capabilities,
}
"""The stream commands this module answers."""
