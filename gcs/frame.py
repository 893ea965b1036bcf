"""The mission frame: where a vehicle is in the swarm's shared ENU frame, in one place.

Each vehicle reports NED positions from its own LOCAL_NED origin (its EKF
origin: where a PX4 booted; home on an ArduCopter that has not moved it);
the swarm flies, is judged and is logged in ENU from one mission home. The
offset between the two is geodetic (and not free), so it is computed once
per vehicle origin and again only when the vehicle reports a new one (a new
GPS_GLOBAL_ORIGIN or HOME_POSITION is a new :class:`~swarm_mavlink.geo.Home`
object). Until it says where its origin is, its home stands for it. The
mission, the service's fleet snapshot and the tests all ask this class.
"""

from __future__ import annotations

import numpy as np

from gcs.mavlink.fleet import VehicleRecord
from swarm_core import frames
from swarm_mavlink.geo import Home, geodetic_to_enu


class MissionFrame:
    """ENU from ``home``: vehicles' positions and velocities in it (None while unknown)."""

    def __init__(self, home: Home) -> None:
        self.home = home
        self._origins: dict[tuple[str, int], tuple[Home, np.ndarray]] = {}

    def origin_enu_m(self, v: VehicleRecord) -> np.ndarray | None:
        """Where the vehicle's LOCAL_NED origin is in the mission frame, m (None: unknown)."""
        local = v.origin if v.origin is not None else v.home
        if local is None:
            return None
        cached = self._origins.get(v.key)
        if cached is None or cached[0] is not local:
            origin = geodetic_to_enu(local.lat_deg, local.lon_deg, local.alt_m, self.home)
            self._origins[v.key] = cached = (local, origin)
        return cached[1]

    def position_enu_m(self, v: VehicleRecord) -> np.ndarray | None:
        """The vehicle's last reported position in the mission frame, m."""
        if v.pos_ned_m is None:
            return None
        origin = self.origin_enu_m(v)
        return None if origin is None else origin + frames.ned_to_enu(v.pos_ned_m)

    @staticmethod
    def velocity_enu_mps(v: VehicleRecord) -> np.ndarray | None:
        """The vehicle's last reported velocity in the mission frame (no origin needed), m/s."""
        return None if v.vel_ned_mps is None else frames.ned_to_enu(v.vel_ned_mps)
