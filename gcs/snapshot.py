"""One vehicle as the service shows it (GET /vehicles): plain JSON types, mission frame.

Kept apart from the service's loop so the row's fields (what the API and its
clients read) are in one short place; :func:`publish_fleet` turns the rows into
the live bus's fleet topics, the same messages the flight log carries.
"""

from __future__ import annotations

import time

import numpy as np

from flightlog import foxglove as fx
from flightlog.live import LiveBus
from flightlog.recorder import TOPIC_POSES, TOPIC_TF, topic_fix
from gcs.energy import CHARGE_STATE_NAMES
from gcs.frame import MissionFrame
from gcs.mavlink.fleet import VehicleRecord


def vehicle_row(
    v: VehicleRecord, frame: MissionFrame | None, now_s: float, mission: str | None
) -> dict:
    """The vehicle at ground-station time ``now_s``; positions are None without a frame.

    The battery is as last reported (None: never), its charge state by MAVLink's
    name ("OK", "LOW", "CRITICAL"...): what :func:`gcs.energy.check_fleet` judges
    a mission on, and what the operator sees before sending one.
    """
    pos = None if frame is None else frame.position_enu_m(v)
    vel = MissionFrame.velocity_enu_mps(v)
    return {
        "id": v.agent_id,
        "sysid": v.sysid,
        "network": v.network,
        "link": v.link,
        "autopilot": v.flavour.name,
        "mode": v.flavour.mode_name(v.mode) if v.mode is not None else "None",
        "armed": v.armed,
        "ready": v.ready,
        "lost": v.lost,
        "position_enu_m": None if pos is None else pos.tolist(),
        "lat_deg": v.lat_deg,
        "lon_deg": v.lon_deg,
        "alt_m": v.alt_m,
        "heading_deg": v.heading_deg,
        "velocity_enu_mps": None if vel is None else vel.tolist(),
        "battery_pct": v.battery_pct,
        "battery_voltage_v": v.battery_voltage_v,
        "battery_current_a": v.battery_current_a,
        "battery_consumed_mah": v.battery_consumed_mah,
        "battery_charge_state": CHARGE_STATE_NAMES.get(v.battery_charge_state or 0),
        "battery_age_s": None if v.battery_s is None else max(0.0, now_s - v.battery_s),
        "link_quality": v.link_quality,
        "last_heard_s": max(0.0, now_s - v.last_heard_s),
        "mission": mission,
    }


def publish_fleet(bus: LiveBus, rows: list[dict]) -> None:
    """The whole fleet's poses, transforms and map fixes to the live bus, in the order of
    ``rows`` (vehicles with no position yet left out)."""
    placed = [r for r in rows if r["position_enu_m"] is not None]
    t_ns = time.time_ns()
    pos = np.array([r["position_enu_m"] for r in placed], dtype=float).reshape(-1, 3)
    quat = np.zeros((len(placed), 4))
    quat[:, 0] = 1.0  # attitude is not in the registry: identity, nose east
    ids = [r["id"] for r in placed]
    poses = fx.poses_in_frame(t_ns, pos, quat)
    bus.publish(TOPIC_POSES, "foxglove.PosesInFrame", t_ns, poses, mission=None)
    tf = fx.frame_transforms(t_ns, ids, pos, quat)
    bus.publish(TOPIC_TF, "foxglove.FrameTransforms", t_ns, tf, mission=None)
    for r in placed:
        if r["lat_deg"] is not None and r["lon_deg"] is not None:
            fix = fx.location_fix(t_ns, r["id"], r["lat_deg"], r["lon_deg"], r["alt_m"] or 0.0)
            bus.publish(topic_fix(r["id"]), "foxglove.LocationFix", t_ns, fix, mission=None)
