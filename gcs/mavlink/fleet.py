"""The fleet registry: what each vehicle last said, keyed by (link, sysid).

Updated from parsed messages only (no sockets, no clock of its own: the
caller passes the time), so it is tested without a network. Positions and
velocities are NED in the vehicle's own LOCAL_NED frame, whose origin is the
vehicle's EKF origin (GPS_GLOBAL_ORIGIN; HOME_POSITION gives home's place in
it): on PX4 that is where it booted, not home. :class:`gcs.frame.MissionFrame`
puts them in the shared mission frame through these origins (or through the
home, or the first GLOBAL_POSITION_INT, until an origin is known).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.mavlink.autopilots import Autopilot, autopilot_of
from gcs.mavlink.links import network_of
from swarm_mavlink.geo import Home, enu_to_geodetic

LOST_AFTER_S = 3.0
"""A vehicle silent this long is lost; when it speaks again it is back."""
_UINT16_UNKNOWN = 0xFFFF
"""A uint16 battery field (SYS_STATUS.voltage_battery, a BATTERY_STATUS cell) not in use."""
_HEADING_UNKNOWN = 65535
"""GLOBAL_POSITION_INT.hdg when the vehicle does not know its heading (cdeg otherwise)."""


@dataclass
class VehicleRecord:
    """One vehicle as the ground station knows it."""

    link: str
    sysid: int
    compid: int = 1
    mode: int | None = None
    """Custom mode from the last HEARTBEAT, in its autopilot's encoding (:attr:`flavour`)."""
    autopilot: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    """HEARTBEAT.autopilot (MAV_AUTOPILOT_*): which strategy flies it."""
    armed: bool = False
    system_status: int = 0
    last_heard_s: float = 0.0
    """Ground-station clock (monotonic) when the vehicle last spoke."""
    heartbeat_s: float = -1.0
    """Ground-station clock when its last HEARTBEAT came: mode and armed are that fresh."""
    lost: bool = False
    time_boot_ms: int = 0
    """The vehicle's clock, from LOCAL_POSITION_NED (simulated time on a sped-up SITL)."""
    pos_ned_m: np.ndarray | None = None
    vel_ned_mps: np.ndarray | None = None
    home: Home | None = None
    origin: Home | None = None
    """The geodetic origin of its LOCAL_NED frame (GPS_GLOBAL_ORIGIN, else HOME_POSITION
    less home's local x, y, z); None until one of them came."""
    home_ned_m: np.ndarray | None = None
    """Home in its LOCAL_NED frame (HOME_POSITION x, y, z), m; None: at the origin."""
    origin_exact: bool = False
    """The origin came from GPS_GLOBAL_ORIGIN itself (HOME_POSITION no longer moves it)."""
    lat_deg: float | None = None
    """Latitude from the last GLOBAL_POSITION_INT, deg."""
    lon_deg: float | None = None
    alt_m: float | None = None
    """Altitude (MSL) from the last GLOBAL_POSITION_INT, m."""
    heading_deg: float | None = None
    """Heading from the last GLOBAL_POSITION_INT, deg clockwise from north (None: unknown)."""
    battery_pct: int | None = None
    """Remaining charge it reports, % (SYS_STATUS or BATTERY_STATUS; None: it does not know)."""
    battery_voltage_v: float | None = None
    """Pack voltage it reports, V (None: unknown)."""
    battery_current_a: float | None = None
    """Current it reports drawing, A (None: it does not measure current)."""
    battery_consumed_mah: float | None = None
    """Charge it counts as used, mAh (BATTERY_STATUS; None: no estimate)."""
    battery_charge_state: int | None = None
    """BATTERY_STATUS.charge_state (MAV_BATTERY_CHARGE_STATE_OK, _LOW, _CRITICAL...; None:
    not reported)."""
    battery_s: float | None = None
    """Ground-station clock when a battery report (SYS_STATUS or BATTERY_STATUS) last came."""
    gps_fix: int = 0
    pos_sigma_m: float = 0.0
    """Horizontal position uncertainty it reports, one sigma, m (GPS_RAW_INT h_acc); 0 when
    it does not say. The safety filter widens its limits by it."""
    ekf_flags: int = 0
    prearm_ok: bool = False
    received: int = 0
    """Packets received from it."""
    missed: int = 0
    """Packets missing, from gaps in its sequence numbers."""
    statustexts: list[str] = field(default_factory=list)
    """The last 20 STATUSTEXT lines."""
    statustext_count: int = 0
    """STATUSTEXT lines ever received (to tell new ones from old)."""
    _last_seq: int | None = None

    network: int = 0
    """The MAVLink network its link belongs to (``URL#net=K``; 0 without one)."""

    @property
    def key(self) -> tuple[str, int]:
        return (self.link, self.sysid)

    @property
    def agent_id(self) -> int:
        """Its name on the mesh, among the agents and in the log: network * 256 + sysid."""
        return self.network * 256 + self.sysid

    @property
    def flavour(self) -> Autopilot:
        """Its autopilot's strategy (:mod:`gcs.mavlink.autopilots`)."""
        return autopilot_of(self)

    @property
    def ready(self) -> bool:
        """What a ground script waits for before arming, as its autopilot reports it."""
        return self.flavour.ready(self)

    @property
    def link_quality(self) -> float:
        """Fraction of its packets that arrived (1.0 when none missed)."""
        total = self.received + self.missed
        return self.received / total if total else 1.0


def height_above_home_m(v: VehicleRecord) -> float:
    """How high the vehicle is above its home, m (0 before it reports a position).

    Its LOCAL_NED z is from the EKF origin, which on PX4 need not be home.
    """
    if v.pos_ned_m is None:
        return 0.0
    home_z = 0.0 if v.home_ned_m is None else float(v.home_ned_m[2])
    return -(float(v.pos_ned_m[2]) - home_z)


class FleetRegistry:
    """Every vehicle heard, by (link, sysid)."""

    def __init__(self, lost_after_s: float = LOST_AFTER_S) -> None:
        self.vehicles: dict[tuple[str, int], VehicleRecord] = {}
        self.lost_after_s = lost_after_s

    def on_message(self, link: str, msg, now_s: float) -> VehicleRecord | None:
        """Fold one message in; returns the vehicle it came from (None for non-vehicles)."""
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        key = (link, sysid)
        rec = self.vehicles.get(key)
        kind = msg.get_type()
        if rec is None:
            if (
                kind != "HEARTBEAT"
                or msg.type == mav.MAV_TYPE_GCS
                or msg.autopilot == mav.MAV_AUTOPILOT_INVALID
            ):
                return None  # a vehicle announces itself with an autopilot HEARTBEAT
            rec = VehicleRecord(link=link, sysid=sysid, compid=compid, network=network_of(link))
            self.vehicles[key] = rec
        if compid != rec.compid:
            return rec  # another component of the same system (a gimbal, a companion)
        seq = msg.get_seq()
        if rec._last_seq is None:
            rec._last_seq = seq
        elif seq != rec._last_seq:  # the same number again is a duplicate: neither lost nor new
            gap = (seq - rec._last_seq - 1) % 256
            if gap < 128:
                rec.missed += gap
                rec._last_seq = seq
            elif rec.missed > 0:
                rec.missed -= 1  # a late packet, counted missing when it was overtaken
        rec.received += 1
        rec.last_heard_s = now_s
        rec.lost = False
        handler = _FOLD.get(kind)
        if handler is not None:
            handler(rec, msg)
            if kind == "HEARTBEAT":
                rec.heartbeat_s = now_s
            elif kind in ("SYS_STATUS", "BATTERY_STATUS"):
                rec.battery_s = now_s
        return rec

    def check_lost(self, now_s: float) -> list[VehicleRecord]:
        """Mark vehicles silent for ``lost_after_s`` as lost; returns those newly lost."""
        newly = []
        for rec in self.vehicles.values():
            if not rec.lost and now_s - rec.last_heard_s > self.lost_after_s:
                rec.lost = True
                newly.append(rec)
        return newly


def _heartbeat(rec: VehicleRecord, m) -> None:
    rec.autopilot = m.autopilot
    rec.mode = m.custom_mode if m.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else None
    rec.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
    rec.system_status = m.system_status


def _local_position(rec: VehicleRecord, m) -> None:
    rec.time_boot_ms = m.time_boot_ms
    rec.pos_ned_m = np.array([m.x, m.y, m.z])
    rec.vel_ned_mps = np.array([m.vx, m.vy, m.vz])


def _home(rec: VehicleRecord, m) -> None:
    rec.home = home = Home(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
    local_ned = np.array([m.x, m.y, m.z], dtype=float)
    if not np.all(np.isfinite(local_ned)) or not local_ned.any():
        rec.home_ned_m = None
        if not rec.origin_exact:
            rec.origin = home  # home is the origin (or the autopilot does not say where it is)
        return
    rec.home_ned_m = local_ned
    if rec.origin_exact:
        return
    # Home sits at (x, y, z) NED from the origin: the origin is home moved back by that.
    lat, lon, alt = enu_to_geodetic(-np.array([local_ned[1], local_ned[0], -local_ned[2]]), home)
    rec.origin = Home(float(lat), float(lon), float(alt))


def _global_origin(rec: VehicleRecord, m) -> None:
    rec.origin = Home(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1000.0)
    rec.origin_exact = True


def _global_position(rec: VehicleRecord, m) -> None:
    rec.lat_deg, rec.lon_deg, rec.alt_m = m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0
    rec.heading_deg = None if m.hdg == _HEADING_UNKNOWN else m.hdg / 100.0
    if rec.home is None and rec.pos_ned_m is not None and abs(rec.pos_ned_m).max() < 0.5:
        # No HOME_POSITION yet and still at its origin: this position is its home.
        rec.home = Home(m.lat / 1e7, m.lon / 1e7, (m.alt - m.relative_alt) / 1000.0)


def _sys_status(rec: VehicleRecord, m) -> None:
    rec.prearm_ok = bool(m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)
    rec.battery_pct = m.battery_remaining if m.battery_remaining >= 0 else None
    volts_mv = m.voltage_battery
    rec.battery_voltage_v = None if volts_mv == _UINT16_UNKNOWN else volts_mv / 1e3
    rec.battery_current_a = None if m.current_battery < 0 else m.current_battery / 100.0


def _battery_status(rec: VehicleRecord, m) -> None:
    if m.id != 0:
        return  # the primary battery only, the one SYS_STATUS speaks of
    # Cell voltages, or the pack's in the first fields (ArduPilot without cell monitoring):
    # the pack is the sum of the fields in use, UINT16_MAX (and 0 in voltages_ext) unused.
    cells = [v for v in m.voltages if v != _UINT16_UNKNOWN]
    cells += [v for v in getattr(m, "voltages_ext", ()) or () if v not in (0, _UINT16_UNKNOWN)]
    rec.battery_voltage_v = sum(cells) / 1e3 if cells else None
    rec.battery_current_a = None if m.current_battery < 0 else m.current_battery / 100.0
    rec.battery_consumed_mah = None if m.current_consumed < 0 else float(m.current_consumed)
    rec.battery_pct = m.battery_remaining if m.battery_remaining >= 0 else None
    state = getattr(m, "charge_state", 0)
    rec.battery_charge_state = state if state else None


def _gps(rec: VehicleRecord, m) -> None:
    rec.gps_fix = m.fix_type
    # h_acc, mm, is a MAVLink 2 extension (0 when not given). eph is a dilution of
    # precision times 100, not a distance, so it is not used.
    h_acc = getattr(m, "h_acc", 0) or 0
    rec.pos_sigma_m = h_acc / 1000.0 if 0 < h_acc < 0xFFFFFFFF else 0.0


def _ekf(rec: VehicleRecord, m) -> None:
    rec.ekf_flags = m.flags


def _statustext(rec: VehicleRecord, m) -> None:
    rec.statustexts = [*rec.statustexts[-19:], m.text]
    rec.statustext_count += 1


_FOLD = {
    "HEARTBEAT": _heartbeat,
    "LOCAL_POSITION_NED": _local_position,
    "HOME_POSITION": _home,
    "GPS_GLOBAL_ORIGIN": _global_origin,
    "GLOBAL_POSITION_INT": _global_position,
    "SYS_STATUS": _sys_status,
    "BATTERY_STATUS": _battery_status,
    "GPS_RAW_INT": _gps,
    "EKF_STATUS_REPORT": _ekf,
    "STATUSTEXT": _statustext,
}
