"""PX4's commander and navigator as a client sees them: modes, arming, OFFBOARD, failsafes.

Read from PX4-Autopilot's source (src/modules/commander: Commander.cpp
``handle_command``, ``arm``, ``disarm``; UserModeIntention.cpp; failsafe/
failsafe.cpp ``checkModeFallback`` and framework.cpp ``getSelectedAction``;
src/modules/navigator/takeoff.cpp):

- Two modes are kept, as PX4 does: the user's intention (what DO_SET_MODE
  asked) and the mode flown (``nav_state``, what HEARTBEAT reports), which a
  failsafe can override. The boot intention is AUTO.LOITER (Hold).
- A mode change is always allowed while disarmed; armed, only into a mode
  that can run now (AUTO.* need the position estimate, OFFBOARD needs
  setpoints within COM_OF_LOSS_T, the stick modes need RC, which a simulated
  vehicle never has). Refused: MAV_RESULT_TEMPORARILY_REJECTED, with
  "Switching to <mode> is currently not available" when the sender is
  component 190 (QGroundControl, MAVSDK), at most once a second.
- Arming: from MAVLink the checks always run (PX4 ignores the force magic
  when arming from outside): position estimate, a ground station when
  NAV_DLL_ACT is on, and the intended mode able to run and not one that
  prevents arming (Land, Return). Refused: TEMPORARILY_REJECTED with
  "Arming denied: Resolve system health failures first" and the failed check.
  After a disarm the intention returns to the last mode chosen that allows
  arming (so after a landing that began in OFFBOARD the next arm is refused
  until a mode is set: the quirk seen on a real PX4).
- OFFBOARD: SET_POSITION_TARGET_* are taken in any mode as the offboard
  signal and flown only in OFFBOARD. When they stop for COM_OF_LOSS_T the
  vehicle flies COM_OBL_RC_ACT; the stick-mode actions (0-2) cannot run
  without RC, so PX4's mode fallback ends in Return. While the intention is
  still OFFBOARD, setpoints that resume bring OFFBOARD back.
- Data-link loss: NAV_DLL_ACT (default 0, off) after COM_DL_LOSS_T without a
  HEARTBEAT from a ground station (any sysid of MAV_TYPE_GCS, as PX4 counts),
  after COM_FAIL_ACT_T in Hold (PX4's delay for a takeover; the OFFBOARD
  fallback has none).
- Take-off: MAV_CMD_NAV_TAKEOFF param7 is AMSL; NaN, or below home +
  MIS_TAKEOFF_ALT, takes MIS_TAKEOFF_ALT above home. AUTO.TAKEOFF, then
  AUTO.LOITER at the altitude. Sent disarmed, it is accepted and flown at arming.
- Land: AUTO.LAND at MPC_LAND_SPEED, then disarm COM_DISARM_LAND after
  touchdown; armed but never airborne: disarm after COM_DISARM_PRFLT.
- Home is where the vehicle first had a position and again where it arms;
  RTL returns there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.commands import ACCEPTED, UNSUPPORTED, CommandArgs, Outcome
from sitl_quad.mavlink.modes import TAKEOFF_DONE_M
from sitl_quad.mavlink.px4_params import Px4ParamTable
from sitl_quad.mavlink.setpoints import _refused
from sitl_quad.mavlink.vehicle import SimVehicle
from sitl_quad.mavlink.vehicle_state import VehicleView
from swarm_mavlink import ardupilot as ap
from swarm_mavlink import px4

REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
DLL_REASON = "No connection to the ground control station"
"""The data-link failsafe's reason (PX4's health text for it)."""
QGC_COMPONENT = 190
"""MAV_COMP_ID_MISSIONPLANNER: PX4 explains a refused mode change only to this component."""

NAV_STATE_NAMES: Mapping[int, str] = {
    px4.MANUAL: "Manual",
    px4.ALTCTL: "Altitude",
    px4.POSCTL: "Position",
    px4.AUTO_MISSION: "Mission",
    px4.AUTO_LOITER: "Hold",
    px4.AUTO_RTL: "Return",
    px4.OFFBOARD: "Offboard",
    px4.STABILIZED: "Stabilized",
    px4.custom_mode(px4.MAIN_ACRO): "Acro",
    px4.AUTO_TAKEOFF: "Takeoff",
    px4.AUTO_LAND: "Land",
}
"""PX4's nav_state names (mode_util::nav_state_names), as its STATUSTEXTs spell them."""

STICK_MODES = frozenset({px4.MANUAL, px4.ALTCTL, px4.POSCTL, px4.STABILIZED, px4.custom_mode(5)})
"""Modes that need RC (manual control): they never run here."""
PREVENTS_ARMING = frozenset({px4.AUTO_LAND, px4.AUTO_RTL})
"""Modes PX4 will not arm in (mode_req_prevent_arming)."""

_INTERNAL = {
    px4.OFFBOARD: ap.GUIDED,
    px4.AUTO_LAND: ap.LAND,
    px4.AUTO_RTL: ap.RTL,
}
"""PX4 mode -> the shared flight logic's (ArduCopter-numbered) mode; the rest hold (LOITER)."""

_OBL_ACTIONS = {0: px4.AUTO_RTL, 1: px4.AUTO_RTL, 2: px4.AUTO_RTL, 3: px4.AUTO_RTL}
_OBL_ACTIONS |= {4: px4.AUTO_LAND, 5: px4.AUTO_LOITER}
"""COM_OBL_RC_ACT -> the mode flown without RC (6 terminate and 7 disarm stop the motors)."""
_DLL_ACTIONS = {1: px4.AUTO_LOITER, 2: px4.AUTO_RTL, 3: px4.AUTO_LAND}
"""NAV_DLL_ACT -> the mode flown (5 disarm and 6 terminate stop the motors)."""


def _base_mode_target(base_mode: int) -> int | None:
    """The mode DO_SET_MODE asks for without the custom-mode flag (Commander.cpp)."""
    if base_mode & mav.MAV_MODE_FLAG_AUTO_ENABLED:
        return px4.AUTO_MISSION
    if base_mode & mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        if base_mode & mav.MAV_MODE_FLAG_GUIDED_ENABLED:
            return px4.POSCTL
        if base_mode & mav.MAV_MODE_FLAG_STABILIZE_ENABLED:
            return px4.STABILIZED
        return px4.MANUAL
    return None


class Px4FlightModes(SimVehicle):
    """PX4's mode intention, arming checks, commands and failsafes over the shared flight logic."""

    PARAM_TABLE = Px4ParamTable
    BOOT_MODE = ap.LOITER
    LANDED_TEXT = ""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.px4_mode = px4.AUTO_LOITER
        """The mode flown (PX4's nav_state): what HEARTBEAT.custom_mode says."""
        self.px4_intent = px4.AUTO_LOITER
        """The mode the user asked for (nav_state_user_intention)."""
        self._after_disarm = px4.AUTO_LOITER
        self.failsafe = ""
        """What overrides the intention now: "" none, "offboard", "datalink-hold" (the delay
        before the data-link action), "datalink"."""
        self.home_enu_m = self.spawn_enu_m.copy()
        """PX4's home (host ENU): the first position, then where it armed."""
        self.home_set = False
        self._offboard_s = -math.inf
        self._offboard_msg: tuple | None = None
        self._pending_takeoff_amsl: float | None = None
        self._took_off = False
        self._landed_s: float | None = None
        self._was_in_air = False
        self._reject_text_s = -math.inf
        self._cmd_component = 0
        self._text_id = 0
        self._dll_act_s = math.inf

    # ------------------------------------------------------------ identity

    def _say(self, severity: int, text: str) -> tuple:
        """A STATUSTEXT, in 50-character chunks of one id when longer, as PX4 sends them."""
        raw = text.encode()
        if len(raw) <= 50:
            return (self._text(severity, text),)
        self._text_id = self._text_id % 0xFFFF + 1
        pieces = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        if len(pieces[-1]) == 50:
            pieces.append(b"")  # a chunk shorter than 50 ends the text
        return tuple(
            mav.MAVLink_statustext_message(severity, piece, self._text_id, seq)
            for seq, piece in enumerate(pieces)
        )

    def set_gcs_sysids(self, sysids: tuple[int, ...]) -> None:
        """PX4 has no SYSID_MYGCS: any MAV_TYPE_GCS HEARTBEAT is a ground station."""
        assert isinstance(self.params, Px4ParamTable)
        self.params.set_underneath("SYSID_MYGCS", float(sysids[0]))
        self.other_gcs_sysids = frozenset(sysids[1:])

    def _feeds_gcs_failsafe(self, msg) -> bool:
        return msg.type == mav.MAV_TYPE_GCS

    # ------------------------------------------------------------ modes

    def can_run(self, mode: int, now_s: float) -> bool:
        """Whether PX4 could fly ``mode`` now (its mode requirements)."""
        if mode == px4.OFFBOARD:
            return now_s - self._offboard_s <= self.params["COM_OF_LOSS_T"]
        if mode in STICK_MODES or mode == px4.AUTO_MISSION:
            return False  # no RC, no mission
        return self.ready(now_s)

    def _fly(self, mode: int, view: VehicleView) -> None:
        """Fly ``mode`` from now: the reported mode and the shared logic's mode under it."""
        entering_offboard = mode == px4.OFFBOARD and self.px4_mode != px4.OFFBOARD
        self.px4_mode = mode
        internal = _INTERNAL.get(mode, ap.LOITER)
        if internal != self.mode or mode == px4.AUTO_LOITER:
            self._set_mode(internal, view)
        if mode != px4.AUTO_TAKEOFF:
            self._pending_takeoff_amsl = None
            if self.in_air:
                self._takeoff_alt_m = None  # a climb left for another mode ends where it is
        if entering_offboard and self._offboard_msg is not None:
            msg, global_frame = self._offboard_msg
            super()._setpoint(msg, self._offboard_s, view, global_frame=global_frame)

    def change_intent(self, mode: int, now_s: float, view: VehicleView) -> bool:
        """UserModeIntention::change: always while disarmed, else only into a mode that can run."""
        if self.armed and not self.can_run(mode, now_s):
            return False
        self.px4_intent = mode
        if mode not in PREVENTS_ARMING and mode != px4.AUTO_TAKEOFF:
            self._after_disarm = mode
        self.failsafe = ""
        self._fly(mode, view)
        return True

    def _reject_mode(self, mode: int, now_s: float) -> tuple:
        """printRejectMode: once a second at most, and only to component 190."""
        if self._cmd_component != QGC_COMPONENT or now_s - self._reject_text_s <= 1.0:
            return ()
        self._reject_text_s = now_s
        name = NAV_STATE_NAMES.get(mode, "mode")
        return self._say(
            mav.MAV_SEVERITY_CRITICAL, f"Switching to {name} is currently not available"
        )

    # ------------------------------------------------------------ commands

    def _on_command(self, msg, now_s: float, view: VehicleView) -> list:
        self._cmd_component = msg.get_srcComponent()
        return super()._on_command(msg, now_s, view)

    def _on_set_mode(self, msg, now_s: float, view: VehicleView) -> list:
        """SET_MODE: PX4 turns it into DO_SET_MODE (main and sub from custom_mode)."""
        main, sub = px4.split(int(msg.custom_mode))
        args = CommandArgs(float(msg.base_mode), float(main), float(sub), 0.0, 0.0)
        outcome = self._px4_set_mode(args, now_s, view)
        return [self._ack(mav.MAVLINK_MSG_ID_SET_MODE, outcome.result), *outcome.extra]

    def _px4_set_mode(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        # PX4 reads each as a uint8_t.
        base, main, sub = (int(p) & 0xFF for p in (args.param1, args.param2, args.param3))
        target: int | None
        if base & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == px4.MAIN_AUTO:
                target = px4.custom_mode(main, sub) if sub > 0 else px4.AUTO_MISSION
                if target not in NAV_STATE_NAMES:
                    self.counters.refused += 1
                    why = self._say(mav.MAV_SEVERITY_CRITICAL, "Unsupported auto mode")
                    return Outcome(REJECTED, extra=why)
            else:
                target = px4.custom_mode(main)
        else:
            target = _base_mode_target(base)
        if target is None or target not in NAV_STATE_NAMES or target == px4.AUTO_READY:
            return Outcome(ACCEPTED)  # PX4: nothing asked, nothing changed
        if target == px4.AUTO_TAKEOFF:
            return self._takeoff(math.nan, now_s, view)
        if not self.change_intent(target, now_s, view):
            self.counters.refused += 1
            return Outcome(REJECTED, extra=self._reject_mode(target, now_s))
        return Outcome(ACCEPTED)

    def _px4_arm_disarm(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        action = round(args.param1) if math.isfinite(args.param1) else -1
        if action not in (0, 1):
            text = f"Unsupported ARM_DISARM param: {args.param1:.3f}"
            return Outcome(UNSUPPORTED, extra=self._say(mav.MAV_SEVERITY_CRITICAL, text))
        if action == 1:
            return self._px4_arm(now_s, view)
        forced = math.isfinite(args.param2) and round(args.param2) == 21196
        if not self.armed:
            return Outcome(ACCEPTED)
        if self.in_air and not forced:
            self.counters.refused += 1
            denied = self._say(mav.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return Outcome(REJECTED, extra=denied)
        self._disarm()
        info = self._say(mav.MAV_SEVERITY_INFO, "Disarmed by external command")
        return Outcome(ACCEPTED, extra=info)

    def arm_refusal(self, now_s: float) -> str:
        """Why PX4 would refuse to arm now ("" when it would arm): its health and mode checks."""
        if not self.ready(now_s):
            return "Preflight Fail: GPS fix too low"
        if self.params["NAV_DLL_ACT"] != 0 and (
            self.last_gcs_s is None or now_s - self.last_gcs_s > self.params["COM_DL_LOSS_T"]
        ):
            return "Preflight Fail: No connection to the ground control station"
        mode = self.px4_intent
        if mode == px4.OFFBOARD and not self.can_run(mode, now_s):
            return "Preflight Fail: No offboard signal"
        if mode in STICK_MODES:
            return "Preflight Fail: No manual control input"
        if mode == px4.AUTO_MISSION:
            return "Preflight Fail: No valid mission"
        if mode in PREVENTS_ARMING:
            return f"Preflight Fail: {NAV_STATE_NAMES[mode]} mode cannot be armed"
        return ""

    def _px4_arm(self, now_s: float, view: VehicleView) -> Outcome:
        if self.armed:
            return Outcome(ACCEPTED)
        why = self.arm_refusal(now_s)
        if why:
            self.counters.refused += 1
            denied = "Arming denied: Resolve system health failures first"
            crit = mav.MAV_SEVERITY_CRITICAL
            return Outcome(REJECTED, extra=self._say(crit, denied) + self._say(crit, why))
        self.armed, self._armed_at = True, now_s
        self.crashed = False
        self._took_off = False
        self._landed_s = None
        self._hold_enu_m = view.pos_enu_m.copy()
        self.home_enu_m = view.pos_enu_m.copy()  # PX4 sets home at arming
        self.home_set = True
        extra = list(self._say(mav.MAV_SEVERITY_INFO, "Armed by external command"))
        if self.px4_mode == px4.AUTO_TAKEOFF and self._pending_takeoff_amsl is not None:
            self._start_takeoff(self._pending_takeoff_amsl, view)
        home = self._one_shot(mav.MAVLINK_MSG_ID_HOME_POSITION, now_s, view)
        return Outcome(ACCEPTED, extra=(*extra, *([home] if home is not None else [])))

    def _px4_takeoff(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        return self._takeoff(args.param7, now_s, view)

    def _home_amsl_m(self) -> float:
        return self.home.alt_m + float(self.home_enu_m[2] - self.spawn_enu_m[2])

    def _takeoff(self, alt_amsl_m: float, now_s: float, view: VehicleView) -> Outcome:
        """Into AUTO.TAKEOFF (navigator's Takeoff::set_takeoff_position for the altitude)."""
        if self.armed and not self.can_run(px4.AUTO_TAKEOFF, now_s):
            self.counters.refused += 1
            return Outcome(REJECTED, extra=self._reject_mode(px4.AUTO_TAKEOFF, now_s))
        minimum = self.params["MIS_TAKEOFF_ALT"]
        floor_amsl = self._home_amsl_m() + minimum
        if not math.isfinite(alt_amsl_m):
            target = floor_amsl
            note = self._say(
                mav.MAV_SEVERITY_INFO, f"Using default takeoff altitude: {minimum:.1f} m"
            )
        elif alt_amsl_m < floor_amsl:
            target = floor_amsl
            note = self._say(
                mav.MAV_SEVERITY_CRITICAL, f"Using minimum takeoff altitude: {minimum:.2f} m"
            )
        else:
            target, note = float(alt_amsl_m), ()
        self.px4_intent = px4.AUTO_TAKEOFF
        self.failsafe = ""
        self._fly(px4.AUTO_TAKEOFF, view)
        self._pending_takeoff_amsl = target
        if self.armed:
            self._start_takeoff(target, view)
        return Outcome(ACCEPTED, extra=note)

    def _start_takeoff(self, alt_amsl_m: float, view: VehicleView) -> None:
        """Climb to ``alt_amsl_m`` over where it is (the shared take-off, then AUTO.LOITER)."""
        self._pending_takeoff_amsl = None
        target_z = self.spawn_enu_m[2] + (alt_amsl_m - self.home.alt_m)
        self._hold_enu_m = view.pos_enu_m.copy()
        self._hold_enu_m[2] = max(target_z, float(view.pos_enu_m[2]))
        self._takeoff_alt_m = float(self._hold_enu_m[2] - self.home_enu_m[2])
        self._target = "hold"
        self.in_air = True
        self._took_off = True
        self._landed_s = None

    def _px4_land(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        if not self.change_intent(px4.AUTO_LAND, now_s, view):
            self.counters.refused += 1
            return Outcome(REJECTED, extra=self._reject_mode(px4.AUTO_LAND, now_s))
        text = self._say(mav.MAV_SEVERITY_INFO, "Landing at current position")
        return Outcome(ACCEPTED, extra=text)

    def _px4_return(self, args: CommandArgs, now_s: float, view: VehicleView) -> Outcome:
        if not self.change_intent(px4.AUTO_RTL, now_s, view):
            self.counters.refused += 1
            return Outcome(REJECTED, extra=self._reject_mode(px4.AUTO_RTL, now_s))
        return Outcome(ACCEPTED, extra=self._say(mav.MAV_SEVERITY_INFO, "Returning to launch"))

    # ------------------------------------------------------------ setpoints

    def _setpoint(self, msg, now_s: float, view: VehicleView, *, global_frame: bool) -> list:
        """Any valid setpoint is the offboard signal; it is flown only in OFFBOARD."""
        if not _refused(msg, global_frame=global_frame):
            self._offboard_s = now_s
            self._offboard_msg = (msg, global_frame)
        if self.px4_mode != px4.OFFBOARD:
            self.counters.setpoints += 1
            self.counters.ignored_not_guided += 1
            return []
        return super()._setpoint(msg, now_s, view, global_frame=global_frame)

    # ------------------------------------------------------------ time

    def _disarm(self) -> None:
        super()._disarm()
        self.px4_intent = self._after_disarm  # UserModeIntention::onDisarm
        self.px4_mode = self.px4_intent
        self.mode = _INTERNAL.get(self.px4_mode, ap.LOITER)
        self.failsafe = ""
        self._pending_takeoff_amsl = None
        self._took_off = False
        self._landed_s = None

    def _touchdown(self, now_s: float) -> list:
        """Landed in AUTO.LAND or Return: motors idle, disarm after COM_DISARM_LAND."""
        if self.in_air:
            self.in_air = False
            self._takeoff_alt_m = None
            self._target = "hold"
        if self._landed_s is None:
            self._landed_s = now_s
        return []

    def _rtl(self, view: VehicleView) -> list:
        """Return: climb to RTL_RETURN_ALT above home if lower, fly to home, land there."""
        rtl_alt = self.home_enu_m[2] + self.params["RTL_RETURN_ALT"]
        if self._rtl_phase == "climb":
            self._hold_enu_m[2] = max(rtl_alt, view.pos_enu_m[2])
            if view.pos_enu_m[2] >= self._hold_enu_m[2] - TAKEOFF_DONE_M:
                self._rtl_phase = "return"
                self._hold_enu_m[:2] = self.home_enu_m[:2]
        elif self._rtl_phase == "return":
            if np.linalg.norm(view.pos_enu_m[:2] - self.home_enu_m[:2]) < 1.0:
                self._rtl_phase = "land"
        return []

    def update(self, now_s: float, dt_s: float, view: VehicleView, impact_mps: float) -> list:
        out = []
        if not self.home_set and self.ready(now_s):
            self.home_set = True  # the first fix: EKF origin and home
            self.home_enu_m = view.pos_enu_m.copy()
            for msg_id in (mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, mav.MAVLINK_MSG_ID_HOME_POSITION):
                m = self._one_shot(msg_id, now_s, view)
                if m is not None:
                    out.append(m)
        out += super().update(now_s, dt_s, view, impact_mps)
        if not self.armed:
            self._was_in_air = False
            return out
        if self._was_in_air and not self.in_air and self._landed_s is None:
            self._landed_s = now_s  # OFFBOARD flown down to the ground
        self._was_in_air = self.in_air
        if self.px4_mode == px4.AUTO_TAKEOFF and self.in_air and self._takeoff_alt_m is None:
            # At altitude the navigator asks for Hold, over the take-off point at its altitude
            # (the hold target stays: re-holding where it is would stop 0.5 m short).
            self.px4_intent = self.px4_mode = px4.AUTO_LOITER
            self._after_disarm = px4.AUTO_LOITER
        out += self._offboard_loss(now_s, view)
        out += self._datalink_loss(now_s, view)
        if self.armed:
            out += self._auto_disarm(now_s)
        return out

    def _failsafe_to(
        self, cause: str, mode: int | None, view: VehicleView, reason: str = ""
    ) -> list:
        """Fly ``mode`` (None: stop the motors) over the intention; "Failsafe activated".

        PX4 says why through its events protocol (which QGroundControl shows), not in
        STATUSTEXT; with no events here, ``reason`` follows as a second STATUSTEXT.
        """
        self.failsafe = cause
        text = list(self._say(mav.MAV_SEVERITY_CRITICAL, "Failsafe activated"))
        if reason:
            text += self._say(mav.MAV_SEVERITY_CRITICAL, reason)
        if mode is None:
            self._disarm()
            return text
        if self.in_air or mode not in (px4.AUTO_RTL, px4.AUTO_LAND):
            self._fly(mode, view)
        else:
            self._fly(px4.AUTO_LAND, view)  # on the ground: land, which disarms
        return text

    def _offboard_loss(self, now_s: float, view: VehicleView) -> list:
        signal = self.can_run(px4.OFFBOARD, now_s)
        if self.px4_mode == px4.OFFBOARD and not signal:
            action = int(self.params["COM_OBL_RC_ACT"])
            return self._failsafe_to(
                "offboard", _OBL_ACTIONS.get(action), view, "No offboard signal"
            )
        if self.failsafe == "offboard" and signal and self.px4_intent == px4.OFFBOARD:
            self.failsafe = ""  # the signal is back: the intention is flown again
            self._fly(px4.OFFBOARD, view)
        return []

    def _datalink_loss(self, now_s: float, view: VehicleView) -> list:
        """NAV_DLL_ACT after COM_DL_LOSS_T, in Hold for COM_FAIL_ACT_T first (time to take over)."""
        action = int(self.params["NAV_DLL_ACT"])
        if self.failsafe == "datalink-hold" and now_s >= self._dll_act_s:
            self._failsafe_to("datalink", _DLL_ACTIONS.get(action), view)
            return []
        if (
            action == 0
            or self.failsafe.startswith("datalink")
            or self.last_gcs_s is None
            or now_s - self.last_gcs_s <= self.params["COM_DL_LOSS_T"]
        ):
            return []
        delay = self.params["COM_FAIL_ACT_T"]
        if delay <= 0.1 or action == 1:
            return self._failsafe_to("datalink", _DLL_ACTIONS.get(action), view, DLL_REASON)
        self._dll_act_s = now_s + delay
        return self._failsafe_to("datalink-hold", px4.AUTO_LOITER, view, DLL_REASON)

    def _auto_disarm(self, now_s: float) -> list:
        if self.in_air or self._pending_takeoff_amsl is not None:
            return []
        if self._landed_s is not None:
            delay, why = self.params["COM_DISARM_LAND"], "landing"
            since = self._landed_s
        elif not self._took_off:
            delay, why = self.params["COM_DISARM_PRFLT"], "auto preflight disarming"
            since = self._armed_at
        else:
            return []
        if delay <= 0 or now_s - since <= delay:
            return []
        self._disarm()
        return list(self._say(mav.MAV_SEVERITY_INFO, f"Disarmed by {why}"))
