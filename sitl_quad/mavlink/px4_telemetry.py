"""What a simulated PX4 says about itself: HEARTBEAT, home and origin, prearm health, version.

From PX4-Autopilot's mavlink module (mavlink_main.cpp, the stream classes
under src/modules/mavlink/streams) and the reference measured on a real PX4
SITL (shared reference, section 10):

- HEARTBEAT: autopilot MAV_AUTOPILOT_PX4, custom_mode packed as
  swarm_mavlink.px4 says, base_mode with CUSTOM_MODE_ENABLED, SAFETY_ARMED
  when armed and the AUTO/GUIDED/STABILIZE/MANUAL_INPUT flags of the mode.
- LOCAL_POSITION_NED is relative to the EKF origin, which is where the
  vehicle had its first position (its spawn point here), not home.
  GPS_GLOBAL_ORIGIN says where that is; HOME_POSITION carries home's
  latitude, longitude and altitude and its x, y, z in that local frame.
- SYS_STATUS has MAV_SYS_STATUS_PREARM_CHECK healthy when PX4 would arm now.
- No EKF_STATUS_REPORT (ArduPilot's).
- AUTOPILOT_VERSION: PX4's capability bits (parameters encoded bytewise) and
  its version encoding, (major << 24) | (minor << 16) | (patch << 8) | type.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.px4_modes import Px4FlightModes
from sitl_quad.mavlink.telemetry import MESSAGES
from sitl_quad.mavlink.vehicle_state import DEFAULT_INTERVALS_S, VehicleView
from swarm_core import frames
from swarm_mavlink import px4
from swarm_mavlink.geo import enu_to_geodetic

PX4_VERSION = (1, 15, 4)
FIRMWARE_TYPE_OFFICIAL = 255
FLIGHT_SW_VERSION = (
    (PX4_VERSION[0] << 24) | (PX4_VERSION[1] << 16) | (PX4_VERSION[2] << 8) | FIRMWARE_TYPE_OFFICIAL
)
"""The version a simulated PX4 reports (v1.15.4, official), in PX4's encoding."""

CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
"""PX4's capabilities less those not simulated (FTP, attitude and actuator targets, fence)."""

PX4_INTERVALS_S = {
    k: v for k, v in DEFAULT_INTERVALS_S.items() if k != mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT
}
PX4_INTERVALS_S |= {
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2,  # PX4's normal link: 5 Hz
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 2.0,  # 0.5 Hz
    mav.MAVLINK_MSG_ID_HOME_POSITION: 2.0,  # 0.5 Hz
    mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 10.0,  # 0.1 Hz
}
"""Streams at start: PX4's normal-link rates where they cost little, ours elsewhere."""

_AUTO_FLAGS = (
    mav.MAV_MODE_FLAG_AUTO_ENABLED
    | mav.MAV_MODE_FLAG_GUIDED_ENABLED
    | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
)
_MODE_FLAGS = {
    px4.MANUAL: mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    px4.custom_mode(px4.MAIN_ACRO): mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    px4.STABILIZED: mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED,
    px4.ALTCTL: mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED,
    px4.POSCTL: mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
    | mav.MAV_MODE_FLAG_GUIDED_ENABLED,
}


def base_mode(custom_mode: int, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it (get_mavlink_mode_and_state)."""
    bits = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MODE_FLAGS.get(custom_mode, _AUTO_FLAGS)
    if armed:
        bits |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    return bits


class Px4Telemetry(Px4FlightModes):
    """The messages whose content differs on PX4."""

    DEFAULT_INTERVALS = PX4_INTERVALS_S

    def heartbeat(self, now_s: float):
        if self.failsafe or self.crashed:
            status = mav.MAV_STATE_CRITICAL
        elif self.armed:
            status = mav.MAV_STATE_ACTIVE
        else:
            status = mav.MAV_STATE_STANDBY
        return mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR,
            mav.MAV_AUTOPILOT_PX4,
            base_mode(self.px4_mode, self.armed),
            self.px4_mode,
            status,
            3,
        )

    def _autopilot_version(self):
        return mav.MAVLink_autopilot_version_message(
            CAPABILITIES,
            FLIGHT_SW_VERSION,
            FLIGHT_SW_VERSION,
            0,
            0,
            b"\0" * 8,
            b"\0" * 8,
            b"\0" * 8,
            0,
            0,
            self.sysid,
        )

    def _one_shot(self, msg_id: int, now_s: float, view: VehicleView):
        builder = PX4_MESSAGES.get(msg_id)
        return builder(self, now_s, view) if builder else None

    def _msg_sys_status(self, now_s: float, view: VehicleView):
        msg = super()._msg_sys_status(now_s, view)
        if self.arm_refusal(now_s):
            msg.onboard_control_sensors_health &= ~mav.MAV_SYS_STATUS_PREARM_CHECK
        else:
            msg.onboard_control_sensors_health |= mav.MAV_SYS_STATUS_PREARM_CHECK
        return msg

    def _msg_gps_global_origin(self, now_s: float, view: VehicleView):
        if not self.home_set:
            return None  # no origin before the first position
        return mav.MAVLink_gps_global_origin_message(
            round(self.home.lat_deg * 1e7),
            round(self.home.lon_deg * 1e7),
            round(self.home.alt_m * 1000),
            int(now_s * 1e6),
        )

    def _msg_home_position(self, now_s: float, view: VehicleView):
        if not self.home_set:
            return None
        lat, lon, alt = enu_to_geodetic(self.home_enu_m, self.host_home)
        x, y, z = (float(c) for c in frames.enu_to_ned(self.home_enu_m - self.spawn_enu_m))
        return mav.MAVLink_home_position_message(
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            round(float(alt) * 1000),
            x,
            y,
            z,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(now_s * 1e6),
        )


PX4_MESSAGES = {
    **{k: v for k, v in MESSAGES.items() if k != mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT},
    mav.MAVLINK_MSG_ID_SYS_STATUS: Px4Telemetry._msg_sys_status,
    mav.MAVLINK_MSG_ID_HOME_POSITION: Px4Telemetry._msg_home_position,
    mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: Px4Telemetry._msg_gps_global_origin,
}
"""The messages a simulated PX4 can build (streamed or asked for with REQUEST_MESSAGE)."""
