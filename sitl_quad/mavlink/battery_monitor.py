"""The battery monitor and battery failsafe of a simulated ArduCopter.

As ArduPilot does it, read from its source:

- What is reported (libraries/AP_BattMonitor/AP_BattMonitor_Backend.cpp,
  ``capacity_remaining_pct``): consumed mAh is what the monitor integrated,
  remaining % is (BATT_CAPACITY - consumed) / BATT_CAPACITY. A pack that starts
  partly charged is told to the monitor at start as ArduPilot's
  ``reset_remaining(percentage)`` (MAV_CMD_BATTERY_RESET) does it: consumed =
  (100 - pct) % of BATT_CAPACITY.
- The checks (``check_failsafe_types`` and ``update_failsafes``, same file):
  the voltage compared is the raw one (BATT_FS_VOLTSRC 0, ArduPilot's default)
  or the sag-compensated resting estimate (1); below BATT_CRT_VOLT or
  BATT_LOW_VOLT it must stay for more than BATT_LOW_TIMER seconds (0 turns the
  voltage checks off); below BATT_CRT_MAH or BATT_LOW_MAH remaining trips at
  once; a threshold of 0 is off.
- Escalation (libraries/AP_BattMonitor/AP_BattMonitor.cpp,
  ``check_failsafes``): only while armed; a level is acted on only when it is
  higher than the one already reached (none, low, critical: never back), with
  the STATUSTEXT "Battery 1 is low 10.40V used 2640 mAh" (WARNING, the raw
  voltage); the action runs only if its priority is at least that of the last
  battery action (ArduCopter's order: terminate, land, RTL, SmartRTL or land,
  SmartRTL, none; 6 and 7 rank below none).
- The action (ArduCopter/events.cpp, ``handle_battery_failsafe`` and
  ``do_failsafe_action``): landed, the vehicle disarms ("Battery Failsafe -
  Disarming"); flying, "Battery Failsafe", then BATT_FS_*_ACT: 1 LAND, 2 RTL,
  3 SmartRTL or RTL and 6 DO_LAND_START or RTL fly RTL here (no SmartRTL, no
  mission: ArduCopter's fallbacks, with their texts), 4 SmartRTL or land
  lands, 5 terminate disarms (it falls), 7 brake or land brakes. LAND starts
  at once (ArduCopter pauses 4 s first), and FS_OPTIONS is not modelled.

The health bit of the battery in SYS_STATUS clears once a failsafe has
triggered, and HEARTBEAT says CRITICAL, as ArduCopter reports any failsafe.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.battery import BatteryReading
from sitl_quad.mavlink.vehicle_state import VehicleCore, VehicleView
from swarm_mavlink import ardupilot as ap

LOW, CRITICAL = 1, 2
"""Battery failsafe levels (0 is none)."""

ACTION_PRIORITY = (5, 1, 2, 4, 3, 0)
"""ArduCopter's battery failsafe actions, strongest first (Copter.h ``_failsafe_priorities``)."""

CHARGE_STATES = (
    mav.MAV_BATTERY_CHARGE_STATE_OK,
    mav.MAV_BATTERY_CHARGE_STATE_LOW,
    mav.MAV_BATTERY_CHARGE_STATE_CRITICAL,
)
"""BATTERY_STATUS.charge_state per failsafe level (AP_BattMonitor::get_mavlink_charge_state)."""


def action_priority(action: int) -> int:
    """Rank of a failsafe action (0 strongest); actions not in the list rank last."""
    return ACTION_PRIORITY.index(action) if action in ACTION_PRIORITY else len(ACTION_PRIORITY)


class BatteryMonitor(VehicleCore):
    """Consumed charge, remaining %, and the low and critical battery failsafes."""

    def reset_battery_monitor(self, remaining_pct: float) -> None:
        """Tell the monitor the pack holds ``remaining_pct`` % now (ArduPilot's reset_remaining)."""
        pct = min(max(float(remaining_pct), 0.0), 100.0)
        self.batt_offset_mah = (100.0 - pct) / 100.0 * self.params["BATT_CAPACITY"]

    def battery_consumed_mah(self, reading: BatteryReading) -> float:
        """Charge the monitor counts as used, mAh."""
        return self.batt_offset_mah + reading.used_mah

    def battery_remaining_pct(self, reading: BatteryReading) -> int:
        """Remaining % as ArduPilot reports it (0..100; -1 without BATT_CAPACITY)."""
        capacity = self.params["BATT_CAPACITY"]
        if capacity <= 10:  # ArduPilot's "a very very small battery": no estimate
            return -1
        left = 100.0 * (capacity - self.battery_consumed_mah(reading)) / capacity
        return int(min(max(left, 0.0), 100.0))

    def _battery_levels(self, now_s: float, reading: BatteryReading) -> int:
        """The failsafe level the readings call for now (update_failsafes)."""
        p = self.params
        volts = reading.resting_v if p["BATT_FS_VOLTSRC"] == 1 else reading.voltage_v
        left_mah = p["BATT_CAPACITY"] - self.battery_consumed_mah(reading)
        timer_s = p["BATT_LOW_TIMER"]

        def held(threshold: float, since: float | None) -> tuple[bool, float | None]:
            if not (volts > 0 and threshold > 0 and volts < threshold):
                return False, None
            if since is None:
                return False, now_s
            return timer_s > 0 and now_s - since > timer_s, since

        crt_volt, self._batt_crt_since = held(p["BATT_CRT_VOLT"], self._batt_crt_since)
        if crt_volt or (p["BATT_CRT_MAH"] > 0 and left_mah < p["BATT_CRT_MAH"]):
            return CRITICAL
        low_volt, self._batt_low_since = held(p["BATT_LOW_VOLT"], self._batt_low_since)
        if low_volt or (p["BATT_LOW_MAH"] > 0 and left_mah < p["BATT_LOW_MAH"]):
            return LOW
        return 0

    def _check_battery_failsafe(self, now_s: float, view: VehicleView) -> list:
        """Run the checks (armed only); returns the STATUSTEXTs of a new level and its action."""
        reading = view.battery
        if reading is None or not self.armed:
            return []
        level = self._battery_levels(now_s, reading)
        if level <= self.batt_failsafe:
            return []
        self.batt_failsafe = level
        name = "low" if level == LOW else "critical"
        out = [
            self._text(
                mav.MAV_SEVERITY_WARNING,
                f"Battery 1 is {name} {reading.voltage_v:.2f}V used "
                f"{self.battery_consumed_mah(reading):.0f} mAh",
            )
        ]
        action = int(self.params["BATT_FS_LOW_ACT" if level == LOW else "BATT_FS_CRT_ACT"])
        priority = action_priority(action)
        if priority <= self._batt_priority:
            self._batt_priority = priority
            out += self._battery_action(action, view)
        return out

    def _battery_action(self, action: int, view: VehicleView) -> list:
        """handle_battery_failsafe: disarm if landed, else announce and act."""
        warn = mav.MAV_SEVERITY_WARNING
        if not self.in_air:
            self._disarm()
            return [self._text(warn, "Battery Failsafe - Disarming")]
        out = [self._text(warn, "Battery Failsafe")]
        if action == 5:  # terminate, without the advanced failsafe: disarm in the air
            self._disarm()
            return out
        fallback = {
            3: "SmartRTL Unavailable, Trying RTL Mode",
            4: "SmartRTL Unavailable, Using Land Mode",
            6: "Trying RTL Mode",
        }
        if action in fallback:
            out.append(self._text(warn, fallback[action]))
        mode = {1: ap.LAND, 2: ap.RTL, 3: ap.RTL, 4: ap.LAND, 6: ap.RTL, 7: ap.BRAKE}.get(action)
        if mode is not None and mode != self.mode:  # ArduCopter: the same mode is a no-op
            self._set_mode(mode, view)
        return out
