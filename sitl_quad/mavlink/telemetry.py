"""The telemetry a simulated ArduCopter sends, one small builder per message.

Each builder reads the vehicle's state and the physics' view of it and
returns one pymavlink message; :meth:`Telemetry._one_shot` picks the builder
from :data:`MESSAGES`. Positions are in the vehicle's LOCAL_NED (origin at its
home) or geodetic; attitude and heading are NED, as ArduPilot reports them.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.gps import GpsNoiseParams
from sitl_quad.mavlink import status_bits as bits
from sitl_quad.mavlink.battery_monitor import CHARGE_STATES, BatteryMonitor
from sitl_quad.mavlink.vehicle_state import VehicleView
from swarm_core import frames
from swarm_mavlink import ardupilot as ap
from swarm_mavlink.geo import enu_to_geodetic

EKF_POSNE_NOISE_M = 0.5
"""ArduPilot's EK3_POSNE_M_NSE default: the GPS horizontal noise its EKF assumes, m."""

EKF_ALT_NOISE_M = 2.0
"""ArduPilot's EK3_ALT_M_NSE default: the height noise its EKF assumes, m."""

EKF_GATE_SIGMAS = 5.0
"""ArduPilot's EK3_POS_I_GATE and EK3_HGT_I_GATE defaults (500: five standard deviations)."""

EKF_QUIET_RATIO = 0.05
"""The innovation test ratio reported when nothing disturbs the estimate."""


class Telemetry(BatteryMonitor):
    """Builders of every message the vehicle streams or sends on request."""

    def heartbeat(self, now_s: float):
        if self.crashed or self.gcs_failsafe or self.batt_failsafe:
            status = mav.MAV_STATE_CRITICAL
        elif not self.armed:
            status = mav.MAV_STATE_STANDBY
        else:
            status = mav.MAV_STATE_ACTIVE
        return mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_QUADROTOR,
            mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
            bits.base_mode(self.mode, self.armed),
            self.mode,
            status,
            3,
        )

    def _autopilot_version(self):
        return mav.MAVLink_autopilot_version_message(
            bits.CAPABILITIES,
            0x040600FF,
            0,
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
        """Build message ``msg_id`` from the current state; None if we do not send it."""
        builder = MESSAGES.get(msg_id)
        return builder(self, now_s, view) if builder else None

    # Scalar arithmetic on purpose in the builders below: they run for every
    # stream message of every vehicle, where numpy's per-call cost would dominate.

    def _msg_heartbeat(self, now_s: float, view: VehicleView):
        return self.heartbeat(now_s)

    def _msg_autopilot_version(self, now_s: float, view: VehicleView):
        return self._autopilot_version()

    def _local_ned_scalars(self, view: VehicleView):
        """Position (origin at home) and velocity in LOCAL_NED, as Python floats."""
        p, s0 = view.pos_enu_m, self.spawn_enu_m
        e, n_, u = float(p[0] - s0[0]), float(p[1] - s0[1]), float(p[2] - s0[2])
        ve, vn, vu = (float(x) for x in view.vel_enu_mps)
        return (n_, e, -u), (vn, ve, -vu)

    def _geodetic(self, view: VehicleView) -> tuple[float, float, float]:
        """Latitude, longitude (deg) and altitude (m), computed once per view."""
        if view.geodetic is None:
            lat, lon, alt = enu_to_geodetic(view.pos_enu_m, self.host_home)
            view.geodetic = (float(lat), float(lon), float(alt))
        return view.geodetic

    def _msg_local_position_ned(self, now_s: float, view: VehicleView):
        ned, vel_ned = self._local_ned_scalars(view)
        return mav.MAVLink_local_position_ned_message(_time_ms(now_s), *ned, *vel_ned)

    def _msg_global_position_int(self, now_s: float, view: VehicleView):
        lat, lon, alt = self._geodetic(view)
        _, vel_ned = self._local_ned_scalars(view)
        rel_alt_m = float(view.pos_enu_m[2] - self.spawn_enu_m[2])
        return mav.MAVLink_global_position_int_message(
            _time_ms(now_s),
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            round(float(alt) * 1000),
            round(rel_alt_m * 1000),
            *(min(max(round(v * 100), -32768), 32767) for v in vel_ned),
            _heading_cdeg(view),
        )

    def _msg_attitude(self, now_s: float, view: VehicleView):
        phi, theta, _ = (float(x) for x in view.euler_rad)
        roll, pitch = phi, -theta
        p, q, r = view.rates_flu_rps
        return mav.MAVLink_attitude_message(
            _time_ms(now_s), float(roll), float(pitch), float(_yaw_ned_rad(view)), p, -q, -r
        )

    def _msg_sys_status(self, now_s: float, view: VehicleView):
        # GEOFENCE healthy (no breach) is a health bit only, as ArduPilot reports it. The
        # battery is healthy until a battery failsafe has triggered (ArduPilot's
        # update_sensor_status_flags); without a battery it is present, not enabled.
        prearm = bits.PREARM if self.ready(now_s) else 0
        enabled = bits.SENSORS | bits.PREARM
        health = bits.SENSORS | mav.MAV_SYS_STATUS_GEOFENCE | prearm
        reading = view.battery
        volts_mv, current_ca, remaining = 0xFFFF, -1, -1
        if reading is None:
            enabled &= ~mav.MAV_SYS_STATUS_SENSOR_BATTERY
            health &= ~mav.MAV_SYS_STATUS_SENSOR_BATTERY
        else:
            volts_mv = min(max(round(reading.voltage_v * 1000), 0), 0xFFFF)
            current_ca = _centiamps(reading.current_a)
            remaining = self.battery_remaining_pct(reading)
            if self.batt_failsafe:
                health &= ~mav.MAV_SYS_STATUS_SENSOR_BATTERY
        return mav.MAVLink_sys_status_message(
            bits.SENSORS | bits.PREARM,
            enabled,
            health,
            250,
            volts_mv,
            current_ca,
            remaining,
            0,  # drop_rate_comm
            min(self.counters.rx_errors, 0xFFFF),  # errors_comm: what did not parse
            0,
            0,
            0,
            0,
        )

    def _msg_gps_raw_int(self, now_s: float, view: VehicleView):
        ready = self.ready(now_s)
        lat, lon, alt = self._geodetic(view)
        speed = float(np.linalg.norm(view.vel_enu_mps[:2]))
        eph, epv, h_acc, v_acc = 80, 120, 0, 0
        if self._gps is not None:
            eph, epv, h_acc, v_acc = gps_accuracy(self._gps)
        return mav.MAVLink_gps_raw_int_message(
            int(now_s * 1e6),
            3 if ready else 1,
            round(float(lat) * 1e7),
            round(float(lon) * 1e7),
            round(float(alt) * 1000),
            eph if ready else 9999,
            epv if ready else 9999,
            int(speed * 100),
            _heading_cdeg(view),
            12 if ready else 3,
            h_acc=h_acc,
            v_acc=v_acc,
        )

    def _msg_ekf_status_report(self, now_s: float, view: VehicleView):
        flags = bits.EKF_READY if self.ready(now_s) else bits.EKF_SETTLING
        horiz, vert = EKF_QUIET_RATIO, EKF_QUIET_RATIO
        if self._gps is not None:
            horiz, vert = ekf_test_ratios(self._gps)
        return mav.MAVLink_ekf_status_report_message(
            flags, EKF_QUIET_RATIO, horiz, vert, EKF_QUIET_RATIO, 0.0
        )

    def _msg_extended_sys_state(self, now_s: float, view: VehicleView):
        landed = mav.MAV_LANDED_STATE_IN_AIR if self.in_air else mav.MAV_LANDED_STATE_ON_GROUND
        if self.in_air and (
            self.mode == ap.LAND or (self._rtl_phase == "land" and self.mode == ap.RTL)
        ):
            landed = mav.MAV_LANDED_STATE_LANDING
        elif self._takeoff_alt_m is not None:
            landed = mav.MAV_LANDED_STATE_TAKEOFF
        return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_MC, landed)

    def _msg_battery_status(self, now_s: float, view: VehicleView):
        """BATTERY_STATUS as GCS_MAVLINK::send_battery_status fills it for an analog monitor.

        No cell voltages: the pack voltage goes in voltages[0] (spilling into the
        next fields past 65.534 V), the rest are UINT16_MAX and voltages_ext 0;
        function and type unknown, no temperature (INT16_MAX), and no time
        remaining (0: an analog monitor has no estimate). energy_consumed counts
        from start (hJ = 36 x Wh).
        """
        reading = view.battery
        if reading is None:
            return None
        cells = []
        left_mv = reading.voltage_v * 1000.0
        for _ in range(10):
            cells.append(0xFFFF if left_mv < 0.001 else int(min(left_mv, 0xFFFE)))
            left_mv -= 0xFFFE
        return mav.MAVLink_battery_status_message(
            0,
            mav.MAV_BATTERY_FUNCTION_UNKNOWN,
            mav.MAV_BATTERY_TYPE_UNKNOWN,
            0x7FFF,
            cells,
            _centiamps(reading.current_a),
            round(self.battery_consumed_mah(reading)),
            round(reading.used_wh * 36.0),
            self.battery_remaining_pct(reading),
            0,
            CHARGE_STATES[self.batt_failsafe],
            [0, 0, 0, 0],
            0,
            0,
        )

    def _msg_vfr_hud(self, now_s: float, view: VehicleView):
        _, _, alt = self._geodetic(view)
        throttle = int(np.clip(100 * view.thrust_n / (2.5 * self._mass_kg * 9.81), 0, 100))
        return mav.MAVLink_vfr_hud_message(
            0.0,
            float(np.linalg.norm(view.vel_enu_mps[:2])),
            _heading_cdeg(view) // 100,
            throttle,
            float(alt),
            float(view.vel_enu_mps[2]),
        )

    def _msg_home_position(self, now_s: float, view: VehicleView):
        return mav.MAVLink_home_position_message(
            round(self.home.lat_deg * 1e7),
            round(self.home.lon_deg * 1e7),
            round(self.home.alt_m * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
        )

    def _msg_position_target_local_ned(self, now_s: float, view: VehicleView):
        sp = self.setpoint(view)
        tgt = self.local_ned(sp.pos_enu_m) if sp.kind == "hold" else np.zeros(3)
        v = frames.enu_to_ned(sp.vel_enu_mps)
        return mav.MAVLink_position_target_local_ned_message(
            _time_ms(now_s),
            mav.MAV_FRAME_LOCAL_NED,
            self._mask,
            *tgt,
            *v,
            0.0,
            0.0,
            0.0,
            float(frames.yaw_enu_to_ned(sp.yaw_rad)),
            0.0,
        )


def _centiamps(current_a: float) -> int:
    """A current in cA as MAVLink's int16 carries it."""
    return min(max(round(current_a * 100), -0x7FFF), 0x7FFF)


def _time_ms(now_s: float) -> int:
    """time_boot_ms of simulated time (wraps as MAVLink's uint32 does)."""
    return int(now_s * 1000) & 0xFFFFFFFF


def _yaw_ned_rad(view: VehicleView) -> float:
    """Heading in NED (0 = north, clockwise), wrapped to [-pi, pi)."""
    psi = float(view.euler_rad[2])
    return (math.pi / 2 - psi + math.pi) % (2 * math.pi) - math.pi


def _heading_cdeg(view: VehicleView) -> int:
    """Heading in centidegrees, 0..35999."""
    return round(math.degrees(_yaw_ned_rad(view)) % 360 * 100) % 36000


def gps_accuracy(gps: GpsNoiseParams) -> tuple[int, int, int, int]:
    """GPS_RAW_INT's eph, epv (cm) and h_acc, v_acc (mm) for the configured GPS error.

    h_acc and v_acc are the 1-sigma error per axis, sqrt(sigma^2 + walk^2), in
    mm, as MAVLink defines them. eph and epv are DOPs x 100 in MAVLink; like
    ArduPilot's drivers that fill them from the receiver's accuracy, they are
    here the same 1-sigma error in cm (a DOP for a range error of 1 m), so a
    ground station showing "HDOP" shows the configured noise.
    """

    def cm(m: float) -> int:
        return min(max(round(m * 100), 1), 65534)

    def mm(m: float) -> int:
        return min(max(round(m * 1000), 1), 0xFFFFFFFE)

    return cm(gps.h_acc_m), cm(gps.v_acc_m), mm(gps.h_acc_m), mm(gps.v_acc_m)


def ekf_test_ratios(gps: GpsNoiseParams) -> tuple[float, float]:
    """EKF_STATUS_REPORT's pos_horiz_variance and pos_vert_variance for the configured noise.

    ArduPilot reports there the square root of its innovation test ratio,
    |innovation| / (gate x expected innovation); with its default noise
    assumptions (EK3_POSNE_M_NSE 0.5 m, EK3_ALT_M_NSE 2 m, gates of 5 sigma)
    a white GPS noise sigma gives about sigma / 2.5 horizontally and sigma / 10
    vertically (ground stations warn at 0.5 and fail at 0.8-1). The slow bias
    does not show: the EKF follows it, which is why it is dangerous.
    """
    horiz = gps.sigma_h_m / (EKF_GATE_SIGMAS * EKF_POSNE_NOISE_M)
    vert = gps.sigma_v_m / (EKF_GATE_SIGMAS * EKF_ALT_NOISE_M)
    return max(EKF_QUIET_RATIO, horiz), max(EKF_QUIET_RATIO, vert)


MESSAGES = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: Telemetry._msg_heartbeat,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: Telemetry._msg_local_position_ned,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Telemetry._msg_global_position_int,
    mav.MAVLINK_MSG_ID_ATTITUDE: Telemetry._msg_attitude,
    mav.MAVLINK_MSG_ID_SYS_STATUS: Telemetry._msg_sys_status,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: Telemetry._msg_gps_raw_int,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: Telemetry._msg_ekf_status_report,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: Telemetry._msg_extended_sys_state,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: Telemetry._msg_battery_status,
    mav.MAVLINK_MSG_ID_VFR_HUD: Telemetry._msg_vfr_hud,
    mav.MAVLINK_MSG_ID_HOME_POSITION: Telemetry._msg_home_position,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: Telemetry._msg_position_target_local_ned,
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: Telemetry._msg_autopilot_version,
}
"""The messages the vehicle can build (streamed or asked for with REQUEST_MESSAGE)."""
