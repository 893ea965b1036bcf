"""The flight-mode logic run every tick: take-off, GUIDED timeout and brake, RTL, land, failsafe.

:meth:`FlightLogic.update` advances the state as time passes (not as
messages arrive): it completes take-offs, brakes a GUIDED vehicle whose
velocity target lapsed, walks RTL through climb, return and land, detects
landing and hard landings, disarms, and starts the GCS and battery failsafes
(the battery's in :mod:`~sitl_quad.mavlink.battery_monitor`).
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.battery_monitor import BatteryMonitor
from sitl_quad.mavlink.vehicle_state import VehicleView
from swarm_core import frames
from swarm_mavlink import ardupilot as ap

HARD_LANDING_MPS = 3.0
"""Touching the ground faster than this is reported as a hard landing, m/s."""

TAKEOFF_DONE_M = 0.5
"""Take-off is complete within this distance of its altitude, m."""

BRAKED_MPS = 0.2
"""After a GUIDED velocity timeout the vehicle brakes to below this speed, then holds there."""

BRAKE_MAX_S = 3.0
"""...or holds where it is after braking this long (in wind a zero-velocity setpoint settles
at a drift: a vehicle braking from 6 m/s is below BRAKED_MPS within 2 s in still air)."""


class FlightLogic(BatteryMonitor):
    """What changes with time alone."""

    LANDED_TEXT = "Landed"
    """Said when a GUIDED vehicle's land detector fires (empty: nothing is said)."""

    def update(self, now_s: float, dt_s: float, view: VehicleView, impact_mps: float) -> list:
        """Advance the mode logic; returns any STATUSTEXT to send."""
        out = []
        if view.agl_m is None:
            low = view.pos_enu_m[2] <= self.spawn_enu_m[2] + 0.05
        else:
            low = view.agl_m <= 0.05
        on_ground = low and abs(view.vel_enu_mps[2]) < 0.2
        if impact_mps > HARD_LANDING_MPS:
            self.crashed = True  # CRITICAL until the next arming, as a failsafe state
            out.append(
                self._text(
                    mav.MAV_SEVERITY_CRITICAL, f"Crash: hard landing at {impact_mps:.1f} m/s"
                )
            )
        if not self.armed:
            return out
        out += self._check_gcs_failsafe(now_s, view)
        out += self._check_battery_failsafe(now_s, view)
        if not self.armed:  # the battery failsafe disarmed it (landed, or terminate)
            return out
        if self._yaw_rate_rps and self._yaw_rad is not None:
            self._yaw_rad = float(frames.wrap_pi(self._yaw_rad + self._yaw_rate_rps * dt_s))
        if self.mode == ap.GUIDED and self._target == "vel":
            if now_s - self._last_setpoint_s > self.params["GUID_TIMEOUT"]:
                self._target = "brake"  # stop where it is, then hover there, still GUIDED
                self._brake_s = now_s
                self._yaw_rate_rps = 0.0
        if self._target == "brake" and (
            np.linalg.norm(view.vel_enu_mps) < BRAKED_MPS or now_s - self._brake_s > BRAKE_MAX_S
        ):
            self._hold_enu_m = view.pos_enu_m.copy()
            self._target = "hold"
        if (
            self._takeoff_alt_m is not None
            and abs(view.pos_enu_m[2] - self._hold_enu_m[2]) < TAKEOFF_DONE_M
        ):
            self._takeoff_alt_m = None
        if self.mode == ap.RTL:
            out += self._rtl(view)
        if self.mode == ap.LAND or (self.mode == ap.RTL and self._rtl_phase == "land"):
            if on_ground:
                return out + self._touchdown(now_s)
        if self.in_air and self.mode == ap.GUIDED and on_ground and self._takeoff_alt_m is None:
            sp = self.setpoint(view)
            pushing_down = (sp.kind == "vel" and sp.vel_enu_mps[2] <= 0.0) or (
                sp.kind == "hold" and sp.pos_enu_m[2] <= self.spawn_enu_m[2] + 0.2
            )
            if pushing_down:  # the land detector: motors to idle, ready to take off again
                self.in_air = False
                self._armed_at = now_s
                if self.LANDED_TEXT:
                    out.append(self._text(mav.MAV_SEVERITY_INFO, self.LANDED_TEXT))
        delay = self.params["DISARM_DELAY"]
        if not self.in_air and delay > 0 and now_s - self._armed_at > delay:
            self._disarm()
            out.append(self._text(mav.MAV_SEVERITY_INFO, "Disarming motors (auto)"))
        return out

    def _touchdown(self, now_s: float) -> list:
        """LAND (or RTL's landing) touched down: ArduCopter disarms at once."""
        self._disarm()
        return [self._text(mav.MAV_SEVERITY_INFO, "Land complete, disarming")]

    def _check_gcs_failsafe(self, now_s: float, view: VehicleView) -> list:
        """Ground station silent for FS_GCS_TIMEOUT while flying: LAND (5) or RTL (1).

        As ArduCopter: only once a ground station has been heard, only in the air,
        and the GUIDED velocity timeout has already stopped the vehicle by then.
        """
        action = int(self.params["FS_GCS_ENABLE"])
        if (
            action == 0
            or self.gcs_failsafe
            or self.last_gcs_s is None
            or not self.in_air
            or now_s - self.last_gcs_s <= self.params["FS_GCS_TIMEOUT"]
            or self.mode == ap.LAND
        ):
            return []
        self.gcs_failsafe = True
        mode, name = (ap.RTL, "RTL") if action == 1 else (ap.LAND, "Land")
        self._set_mode(mode, view)
        return [self._text(mav.MAV_SEVERITY_CRITICAL, f"GCS Failsafe: {name}")]

    def _rtl(self, view: VehicleView) -> list:
        rtl_alt = self.spawn_enu_m[2] + self.params["RTL_ALT"] / 100.0
        if self._rtl_phase == "climb":
            self._hold_enu_m[2] = max(rtl_alt, view.pos_enu_m[2])
            if view.pos_enu_m[2] >= self._hold_enu_m[2] - TAKEOFF_DONE_M:
                self._rtl_phase = "return"
                self._hold_enu_m[:2] = self.spawn_enu_m[:2]
        elif self._rtl_phase == "return":
            if np.linalg.norm(view.pos_enu_m[:2] - self.spawn_enu_m[:2]) < 1.0:
                self._rtl_phase = "land"
        return []
