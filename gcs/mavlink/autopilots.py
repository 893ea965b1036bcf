"""Autopilot strategies: what differs between flying an ArduCopter and a PX4 vehicle.

The ground station picks one per vehicle from its HEARTBEAT's ``autopilot``
field (as Skybrush's ``Autopilot`` classes and QGroundControl's firmware
plugins do), and the mission, the safety layer and the service ask it
instead of writing either autopilot's numbers: which custom mode the swarm
flies in (GUIDED, OFFBOARD) and the names of the others, how a mode is set,
what readiness looks like, how a take-off is asked for, how a vehicle is
landed, sent home or told to hold, and what its failsafes switch to.

The two differ most in how control is handed over. ArduCopter is put in
GUIDED first, armed, and takes off in GUIDED; velocity setpoints may stop at
any time (GUID_TIMEOUT brakes it to a hover, still GUIDED). PX4 is armed and
takes off in AUTO.TAKEOFF (ending in AUTO.LOITER); it enters OFFBOARD only
once setpoints are already streaming, and leaves it (COM_OBL_RC_ACT) when
they stop for COM_OF_LOSS_T, so a PX4 vehicle under the swarm's control is
fed a setpoint on every pass (:attr:`Autopilot.needs_setpoint_stream`).

Pure: no sockets; the station turns these answers into messages.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_mavlink import ardupilot as ap
from swarm_mavlink import px4

if TYPE_CHECKING:
    from gcs.mavlink.fleet import VehicleRecord

_EKF_POSITION = mav.EKF_POS_HORIZ_ABS | mav.EKF_POS_VERT_ABS


@dataclass(frozen=True)
class ParamName:
    """A vehicle parameter that means the same on both autopilots, under each one's name.

    ``scale`` turns our unit into the autopilot's (ArduCopter's LAND_SPEED is
    cm/s where PX4's MPC_LAND_SPEED is m/s).
    """

    name: str
    scale: float = 1.0


@dataclass(frozen=True)
class Autopilot:
    """One autopilot's way of being flown by a swarm ground station."""

    name: str
    """"ardupilot" or "px4": how the API, the log and the console name it."""
    mavlink_autopilot: int
    """HEARTBEAT.autopilot of its vehicles (MAV_AUTOPILOT_*)."""
    control_mode: int
    """The custom mode in which the vehicle follows the swarm's velocity setpoints."""
    mode_names: Mapping[int, str]
    hold_mode: int
    """The mode it holds position in on its own (BRAKE, AUTO.LOITER)."""
    takeoff_in_control_mode: bool
    """True: set the control mode, arm, take off in it (ArduCopter GUIDED). False: arm, take
    off (the autopilot's own take-off mode), then hand over to the control mode (PX4)."""
    needs_setpoint_stream: bool
    """True: the control mode is entered only while setpoints stream, and left when they
    stop (PX4 OFFBOARD); every pass feeds a vehicle in it, or about to enter it."""
    setpoint_lead_s: float
    """How long setpoints stream before the control mode is asked for, s (ground time)."""
    climbing_modes: frozenset[int]
    """Modes a vehicle may be in between its take-off and being handed over (not a fall-back)."""
    own_way_home: frozenset[int]
    """Modes in which it returns or lands on its own (a failsafe's choice, not overridden)."""
    failsafe_modes: frozenset[int]
    """Modes its battery failsafe switches to."""
    params: Mapping[str, ParamName]
    """What we mean (``gcs_loss_action``, ``land_speed_mps``...) -> its parameter."""
    land_speed_mps: float
    """Its default final descent rate (LAND_SPEED 50 cm/s, MPC_LAND_SPEED 0.7 m/s)."""
    returns_by_mode: bool = True
    """Sent home by setting its RTL mode (ArduCopter); False: by MAV_CMD_NAV_RETURN_TO_LAUNCH."""
    unsent_messages: frozenset[int] = frozenset()
    """Messages it never sends (PX4: ArduPilot's EKF_STATUS_REPORT): not asked for."""
    has_data_streams: bool = True
    """It answers the older REQUEST_DATA_STREAM, the fallback when SET_MESSAGE_INTERVAL is
    refused (ArduPilot does; PX4 does not implement it)."""

    # ----------------------------------------------------------------- modes

    def mode_name(self, mode: int | None) -> str:
        """The mode's name as the autopilot's ground stations show it ("GUIDED", "AUTO.LOITER")."""
        if mode is None:
            return "unknown"
        return self.mode_names.get(mode, str(mode))

    @property
    def control_mode_name(self) -> str:
        return self.mode_name(self.control_mode)

    def set_mode_params(self, mode: int) -> tuple[float, ...]:
        """MAV_CMD_DO_SET_MODE's parameters for ``mode`` (param1 base mode, then custom)."""
        return (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def in_control(self, v: VehicleRecord) -> bool:
        """Its last HEARTBEAT says it is in the mode that takes the swarm's setpoints."""
        return v.mode == self.control_mode

    # ----------------------------------------------------------------- readiness, take-off

    def ready(self, v: VehicleRecord) -> bool:
        """What a ground script waits for before arming: 3D fix, a position, pre-arm checks."""
        return v.gps_fix >= 3 and v.prearm_ok and v.ekf_flags & _EKF_POSITION == _EKF_POSITION

    def takeoff_params(self, alt_m: float, home_amsl_m: float | None) -> tuple[float, ...]:
        """MAV_CMD_NAV_TAKEOFF's seven parameters to climb ``alt_m`` above home.

        ArduCopter reads param7 as the altitude above home; the rest are unused.
        """
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt_m)

    def mode_before_arming(self, v: VehicleRecord) -> int | None:
        """A mode to set on the ground before arming, when the one it is in would refuse
        the arming; None: arm as it is (ArduCopter is put in GUIDED first anyway)."""
        return None


@dataclass(frozen=True)
class Px4(Autopilot):
    """PX4: OFFBOARD fed by a setpoint stream, AUTO.* modes packed main/sub."""

    def set_mode_params(self, mode: int) -> tuple[float, ...]:
        main, sub = px4.split(mode)
        return (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def ready(self, v: VehicleRecord) -> bool:
        # No EKF_STATUS_REPORT (an ArduPilot message): PX4 reports its arming checks in
        # SYS_STATUS's PREARM bit, and a valid position as LOCAL/GLOBAL_POSITION at all.
        return v.gps_fix >= 3 and v.prearm_ok and v.pos_ned_m is not None

    def takeoff_params(self, alt_m: float, home_amsl_m: float | None) -> tuple[float, ...]:
        """PX4 reads param7 as an altitude above mean sea level (NaN: MIS_TAKEOFF_ALT), and a
        finite latitude/longitude as where to go: NaN keeps it where it is, yaw NaN unchanged.
        As QGroundControl does: home's AMSL altitude plus the climb."""
        target = math.nan if home_amsl_m is None else home_amsl_m + alt_m
        return (-1.0, 0.0, 0.0, math.nan, math.nan, math.nan, target)

    def mode_before_arming(self, v: VehicleRecord) -> int | None:
        """PX4 will not arm in OFFBOARD without setpoints, nor in AUTO.LAND or AUTO.RTL; and
        after a landing begun in OFFBOARD it goes back to OFFBOARD when it disarms (its mode
        intention), so the next arming is refused until a mode is set: Hold first."""
        if v.mode in (px4.OFFBOARD, px4.AUTO_LAND, px4.AUTO_RTL) and not v.armed:
            return self.hold_mode
        return None


ARDUPILOT: Final = Autopilot(
    name="ardupilot",
    mavlink_autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
    control_mode=ap.GUIDED,
    mode_names={**ap.MODE_NAMES, mav.COPTER_MODE_SMART_RTL: "SMART_RTL"},
    hold_mode=ap.BRAKE,
    takeoff_in_control_mode=True,
    needs_setpoint_stream=False,
    setpoint_lead_s=0.0,
    climbing_modes=frozenset({ap.GUIDED}),
    own_way_home=frozenset({ap.RTL, ap.LAND, mav.COPTER_MODE_SMART_RTL}),
    failsafe_modes=frozenset({ap.RTL, ap.LAND, ap.BRAKE, mav.COPTER_MODE_SMART_RTL}),
    params={
        "gcs_loss_action": ParamName("FS_GCS_ENABLE"),
        "gcs_loss_timeout_s": ParamName("FS_GCS_TIMEOUT"),
        "land_speed_mps": ParamName("LAND_SPEED", 100.0),
        "rtl_altitude_m": ParamName("RTL_ALT", 100.0),
        "fence_action": ParamName("FENCE_ACTION"),
        "fence_radius_m": ParamName("FENCE_RADIUS"),
        "fence_alt_max_m": ParamName("FENCE_ALT_MAX"),
        "setpoint_timeout_s": ParamName("GUID_TIMEOUT"),
        "disarm_delay_s": ParamName("DISARM_DELAY"),
    },
    land_speed_mps=0.5,
)
"""ArduCopter 4.x in GUIDED, as the swarm has always flown it."""

PX4: Final = Px4(
    name="px4",
    mavlink_autopilot=mav.MAV_AUTOPILOT_PX4,
    control_mode=px4.OFFBOARD,
    mode_names=px4.MODE_NAMES,
    hold_mode=px4.AUTO_LOITER,
    takeoff_in_control_mode=False,
    needs_setpoint_stream=True,
    setpoint_lead_s=1.2,  # PX4's docs: offboard is enabled after over a second of signal
    climbing_modes=frozenset({px4.AUTO_TAKEOFF, px4.AUTO_LOITER, px4.OFFBOARD}),
    own_way_home=frozenset({px4.AUTO_RTL, px4.AUTO_LAND}),
    failsafe_modes=frozenset({px4.AUTO_RTL, px4.AUTO_LAND, px4.AUTO_LOITER}),
    params={
        "gcs_loss_action": ParamName("NAV_DLL_ACT"),
        "gcs_loss_timeout_s": ParamName("COM_DL_LOSS_T"),
        "land_speed_mps": ParamName("MPC_LAND_SPEED"),
        "rtl_altitude_m": ParamName("RTL_RETURN_ALT"),
        "fence_action": ParamName("GF_ACTION"),
        "fence_radius_m": ParamName("GF_MAX_HOR_DIST"),
        "fence_alt_max_m": ParamName("GF_MAX_VER_DIST"),
        "setpoint_timeout_s": ParamName("COM_OF_LOSS_T"),
        "disarm_delay_s": ParamName("COM_DISARM_PRFLT"),
    },
    land_speed_mps=0.7,
    returns_by_mode=False,
    unsent_messages=frozenset({mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT}),
    has_data_streams=False,
)
"""PX4 1.14+ multicopter in OFFBOARD (shared reference, section 10)."""

AUTOPILOTS: Final[Mapping[int, Autopilot]] = {a.mavlink_autopilot: a for a in (ARDUPILOT, PX4)}
"""HEARTBEAT.autopilot -> strategy."""


def autopilot_of(v: VehicleRecord) -> Autopilot:
    """The strategy for the vehicle, from its HEARTBEAT; ArduPilot's until one says otherwise
    (a generic MAVLink autopilot is flown as ArduPilot is, the protocol's common ground)."""
    return AUTOPILOTS.get(v.autopilot, ARDUPILOT)


def param_name(autopilot: Autopilot, what: str) -> ParamName:
    """The autopilot's parameter for ``what`` (KeyError naming both when it has none)."""
    try:
        return autopilot.params[what]
    except KeyError:
        raise KeyError(f"{autopilot.name} has no parameter for {what!r}") from None
