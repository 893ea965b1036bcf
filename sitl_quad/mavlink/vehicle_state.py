"""A simulated vehicle's state, the transitions every part of it uses, and its setpoint.

:class:`VehicleCore` holds what one vehicle knows (mode, armed, in the air,
the target it flies to, its parameters and counters) and the few transitions
that commands, failsafes and setpoints share (change mode, disarm). The
message handlers, telemetry and flight logic are mixins over it in their own
modules; :class:`~sitl_quad.mavlink.vehicle.SimVehicle` puts them together.
:meth:`VehicleCore.setpoint` turns the state into what the stabilizer tracks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.battery import BatteryReading
from sitl_quad.gps import GpsNoiseParams
from sitl_quad.mavlink import status_bits as bits
from sitl_quad.mavlink.params import ParamTable
from sitl_quad.params import StabilizerGains
from swarm_core import frames
from swarm_mavlink import ardupilot as ap
from swarm_mavlink.geo import Home, enu_to_geodetic

# Default stream intervals, s. ArduPilot's defaults on a GCS link are a few Hz;
# these keep 1000 vehicles in one host affordable and are what QGC and MAVProxy show smoothly.
DEFAULT_INTERVALS_S = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 5.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.25,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,
    mav.MAVLINK_MSG_ID_ATTITUDE: 0.25,
    mav.MAVLINK_MSG_ID_VFR_HUD: 0.5,
    mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0.5,
}


@dataclass
class VehicleView:
    """What the physics says of one vehicle now (host frame ENU, body FLU)."""

    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    euler_rad: np.ndarray
    """phi, theta (positive nose down), psi (0 = east)."""
    rates_flu_rps: np.ndarray
    thrust_n: float
    geodetic: tuple[float, float, float] | None = None
    """Latitude, longitude (deg), altitude (m), when the host computed them for all at once."""
    agl_m: float | None = None
    """True height above home, m, for the land detector (which senses ground contact through
    thrust and acceleration, not the GPS); None: judged from ``pos_enu_m``."""
    battery: BatteryReading | None = None
    """What the battery monitor measures now (None: no battery simulated, nothing reported)."""


@dataclass
class Setpoint:
    """What the stabilizer should do for this vehicle."""

    kind: str
    """``off`` (motors at minimum), ``hold`` (position), ``vel`` (velocity), or ``descend``
    (hold the horizontal position, vertical speed from ``vel_enu_mps``: LAND)."""
    pos_enu_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_enu_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float = 0.0
    """Heading, ENU (0 = east)."""


@dataclass
class Counters:
    """What the vehicle received and refused, for tests and the operator."""

    received: int = 0
    commands: int = 0
    setpoints: int = 0
    ignored_not_guided: int = 0
    wrong_target: int = 0
    bad_setpoint: int = 0
    refused: int = 0
    unsupported: int = 0
    rx_errors: int = 0
    """Datagrams or frames that did not parse (set by the host); reported in SYS_STATUS."""


class VehicleCore:
    """The state of one vehicle and the transitions its handlers share."""

    DEFAULT_INTERVALS: Mapping[int, float] = DEFAULT_INTERVALS_S
    """The streams and their intervals at start (and what SET_MESSAGE_INTERVAL 0 restores)."""
    PARAM_TABLE: type[ParamTable] = ParamTable
    """The autopilot's parameter table (names, types, encoding)."""
    BOOT_MODE: int = ap.STABILIZE
    """The (ArduCopter-numbered) mode the flight logic starts in."""

    def __init__(
        self,
        sysid: int,
        spawn_enu_m,
        host_home: Home,
        *,
        gains: StabilizerGains,
        settle_s: float = 3.0,
        mass_kg: float = 0.65,
        gps: GpsNoiseParams | None = None,
        batt_capacity_mah: float = 3300.0,
        batt_cells: int = 3,
    ) -> None:
        self.sysid = int(sysid)
        self.spawn_enu_m = np.asarray(spawn_enu_m, dtype=float).copy()
        lat, lon, alt = enu_to_geodetic(self.spawn_enu_m, host_home)
        self.home = Home(float(lat), float(lon), float(alt))
        self.host_home = host_home
        self.params = self.PARAM_TABLE(
            sysid, gains, settle_s, batt_capacity_mah=batt_capacity_mah, batt_cells=batt_cells
        )
        self.mode = self.BOOT_MODE
        self.armed = False
        self.in_air = False
        self.counters = Counters()
        self.intervals_s = dict(self.DEFAULT_INTERVALS)
        self._next_due = dict.fromkeys(self.intervals_s, 0.0)
        self._armed_at = 0.0
        self._takeoff_alt_m: float | None = None
        self._hold_enu_m = self.spawn_enu_m.copy()
        self._vel_enu_mps = np.zeros(3)
        self._target = "hold"
        self._last_setpoint_s = -math.inf
        self._yaw_rad: float | None = None
        self._yaw_rate_rps = 0.0
        self._rtl_phase = ""
        self._brake_s = 0.0
        self._mass_kg = mass_kg
        self._gps = gps if gps is not None and gps.enabled else None
        self._mask = 0
        self.gains_changed = False
        self.crashed = False
        self.last_gcs_s: float | None = None
        """Vehicle time of the last HEARTBEAT from SYSID_MYGCS (None: never heard one)."""
        self.other_gcs_sysids: frozenset[int] = frozenset()
        """Ground stations besides SYSID_MYGCS whose HEARTBEAT also feeds the GCS failsafe
        (``--gcs-sysid`` given more than once; ArduPilot 4.7's MAV_GCS_SYSID_HI range)."""
        self.gcs_failsafe = False
        self.batt_offset_mah = 0.0
        """Charge the monitor counts as used before start (see ``reset_battery_monitor``)."""
        self.batt_failsafe = 0
        """Battery failsafe level reached: 0 none, 1 low, 2 critical (it only escalates)."""
        self._batt_priority = math.inf
        """Priority of the last battery failsafe action taken (lower is stronger)."""
        self._batt_low_since: float | None = None
        self._batt_crt_since: float | None = None

    def set_gcs_sysids(self, sysids: tuple[int, ...]) -> None:
        """SYSID_MYGCS is the first; the others are ground stations too (failsafe only)."""
        self.params.set("SYSID_MYGCS", float(sysids[0]))
        self.other_gcs_sysids = frozenset(sysids[1:])

    def is_gcs(self, sysid: int) -> bool:
        """Whether ``sysid`` is our ground station: its HEARTBEAT keeps the GCS failsafe quiet.

        As ArduCopter's GCS::sysid_is_gcs: only that; commands are obeyed from anyone.
        """
        return sysid == self.params["SYSID_MYGCS"] or sysid in self.other_gcs_sysids

    def ready(self, now_s: float) -> bool:
        """GPS 3D fix, EKF position flags and pre-arm checks all good."""
        return now_s >= self.params["SIM_SETTLE_S"]

    def local_ned(self, pos_enu_m: np.ndarray) -> np.ndarray:
        """Position in this vehicle's LOCAL_NED (origin at its home)."""
        return frames.enu_to_ned(pos_enu_m - self.spawn_enu_m)

    def _text(self, severity: int, text: str):
        return mav.MAVLink_statustext_message(severity, text[:50].encode())

    def _ack(self, command: int, result: int):
        return mav.MAVLink_command_ack_message(command, result, 0, 0, 0, 0)

    def _set_mode(self, mode: int, view: VehicleView) -> tuple[bool, str]:
        if mode not in bits.SUPPORTED_MODES:
            return False, f"Mode {mode} not supported"
        self._yaw_rate_rps = 0.0
        if mode in (ap.GUIDED, ap.LOITER, ap.BRAKE, ap.ALT_HOLD, ap.STABILIZE):
            self._hold_enu_m = view.pos_enu_m.copy()
            self._target = "hold"
            self._yaw_rad = None
        if mode == ap.RTL:
            self._rtl_phase = "climb"
            self._hold_enu_m = view.pos_enu_m.copy()
        if mode == ap.LAND:
            self._hold_enu_m = view.pos_enu_m.copy()  # LAND holds this spot on the way down
        self.mode = mode
        return True, ""

    def _disarm(self) -> None:
        self.armed = False
        self.in_air = False
        self._takeoff_alt_m = None
        self._target = "hold"

    def setpoint(self, view: VehicleView) -> Setpoint:
        """What the stabilizer must track now."""
        if self._yaw_rad is None and self.armed:
            self._yaw_rad = float(view.euler_rad[2])  # hold the heading it had (ArduCopter)
        yaw = float(view.euler_rad[2]) if self._yaw_rad is None else self._yaw_rad
        if not self.armed or (
            not self.in_air and self._takeoff_alt_m is None and self.mode != ap.GUIDED
        ):
            return Setpoint("off", yaw_rad=yaw)
        if not self.in_air:
            return Setpoint("off", yaw_rad=yaw)  # armed on the ground: idle until take-off
        landing = self.mode == ap.LAND or (self.mode == ap.RTL and self._rtl_phase == "land")
        if landing:
            v = np.array([0.0, 0.0, -self.params["LAND_SPEED"] / 100.0])
            return Setpoint(
                "descend", pos_enu_m=self._hold_enu_m.copy(), vel_enu_mps=v, yaw_rad=yaw
            )
        if self.mode == ap.GUIDED and self._target == "vel":
            return Setpoint("vel", vel_enu_mps=self._vel_enu_mps.copy(), yaw_rad=yaw)
        if self._target == "brake":
            return Setpoint("vel", vel_enu_mps=np.zeros(3), yaw_rad=yaw)
        return Setpoint("hold", pos_enu_m=self._hold_enu_m.copy(), yaw_rad=yaw)
