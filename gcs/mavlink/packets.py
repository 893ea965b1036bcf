"""Pure builders of the messages a ground station sends, and the frame conversions they need.

No sockets: each function returns a pymavlink message object; links pack
and send it. Tested byte for byte.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_core import frames
from swarm_mavlink import ardupilot as ap

# ArduCopter's numbers live in swarm_mavlink.ardupilot, shared with the simulator; what differs
# by autopilot is asked of gcs.mavlink.autopilots. GUIDED, RTL and MODE_NAMES stay here for the
# fakes and the tests that speak ArduCopter.
GUIDED = ap.GUIDED
"""ArduCopter's GUIDED custom mode."""
RTL = ap.RTL
"""ArduCopter's RTL custom mode."""
MODE_NAMES = ap.MODE_NAMES
"""ArduCopter custom modes by number (the ones a swarm operator meets)."""


def heartbeat():
    """The ground station's 1 Hz HEARTBEAT (type GCS, no autopilot)."""
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
    )


def command_long(sysid: int, command: int, *params: float, confirmation: int = 0, compid: int = 1):
    """COMMAND_LONG with up to seven parameters (the rest 0).

    NaN is allowed: MAVLink reads it as "not given" in many commands (PX4's
    take-off: NaN latitude and longitude stay where it is; 0 would be the
    equator). An infinity means nothing anywhere and is refused.
    """
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    if len(p) != 7 or any(math.isinf(x) for x in p):
        raise ValueError(f"command {command}: up to seven parameters, none infinite, got {params}")
    return mav.MAVLink_command_long_message(sysid, compid, command, confirmation, *p)


def set_message_interval(sysid: int, msg_id: int, rate_hz: float):
    """SET_MESSAGE_INTERVAL as a command: ``rate_hz`` <= 0 turns the stream off."""
    interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
    return command_long(sysid, mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)


def request_data_stream(sysid: int, stream_id: int, rate_hz: int, compid: int = 1):
    """The older REQUEST_DATA_STREAM, for autopilots that ignore SET_MESSAGE_INTERVAL."""
    return mav.MAVLink_request_data_stream_message(sysid, compid, stream_id, int(rate_hz), 1)


def velocity_target(sysid: int, time_boot_ms: int, vel_ned_mps, compid: int = 1, yaw_ned_rad=None):
    """SET_POSITION_TARGET_LOCAL_NED carrying a velocity (and optionally a yaw), LOCAL_NED."""
    v = np.asarray(vel_ned_mps, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"velocity must be three finite numbers, got {vel_ned_mps!r}")
    mask = ap.VELOCITY_ONLY if yaw_ned_rad is None else ap.VELOCITY_AND_YAW
    yaw = 0.0 if yaw_ned_rad is None else float(yaw_ned_rad)
    return mav.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF,
        sysid,
        compid,
        mav.MAV_FRAME_LOCAL_NED,
        mask,
        0.0,
        0.0,
        0.0,
        float(v[0]),
        float(v[1]),
        float(v[2]),
        0.0,
        0.0,
        0.0,
        yaw,
        0.0,
    )


def velocity_enu_to_ned(vel_enu_mps) -> np.ndarray:
    """A mission-frame (ENU) velocity as the NED velocity a vehicle is sent.

    Velocities need no origin: the same vector in every vehicle's LOCAL_NED.
    """
    return frames.enu_to_ned(vel_enu_mps)


def position_target(sysid: int, time_boot_ms: int, pos_ned_m, compid: int = 1):
    """SET_POSITION_TARGET_LOCAL_NED carrying a position in the vehicle's LOCAL_NED frame.

    Used to hold a vehicle where it is: unlike a zero velocity, a position
    target does not lapse after GUID_TIMEOUT and does not let the vehicle drift.
    """
    p = np.asarray(pos_ned_m, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"position must be three finite numbers, got {pos_ned_m!r}")
    return mav.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms) & 0xFFFFFFFF,
        sysid,
        compid,
        mav.MAV_FRAME_LOCAL_NED,
        ap.POSITION_ONLY,
        float(p[0]),
        float(p[1]),
        float(p[2]),
        *(0.0,) * 8,
    )
