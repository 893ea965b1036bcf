"""Abort and landing: brake to a hold, then land (or keep holding), and see every vehicle down.

An abort (the operator, a geofence breach, the central part's own abort)
first brakes every flying vehicle to a hold for ``brake_s`` of mission time,
then lands them, or leaves them holding where they are when asked (the
geofence: the operator decides). Landing after arrival follows
``on_arrival`` (land, or RTL); after an abort it is always LAND. A vehicle
lost when the others were told to land, and back armed, is landed too.
"""

from __future__ import annotations

import logging

import numpy as np

from gcs.mavlink.commands import PendingCommand
from gcs.mavlink.fleet import VehicleRecord
from gcs.mission.member import Member, retries_for
from gcs.mission.states import Phase

log = logging.getLogger("gcs.mission")


class Landing:
    """What ends a mission's flight, over the members of ``members``, through ``gs``."""

    def __init__(self, gs, members: dict, *, brake_s: float, on_arrival: str) -> None:
        self.gs, self.members = gs, members
        self.brake_s, self.on_arrival = brake_s, on_arrival
        self.abort_reason: str | None = None
        """Why the mission was aborted (None: it was not)."""
        self.land_after_abort = True
        self.brake_until_s = 0.0
        """Mission time the braking ends, s."""
        self.holding = False
        """Every vehicle was told to hold (an abort that does not land)."""

    def request(self, reason: str, *, land: bool) -> None:
        """Ask for an abort (any thread: acted on at the mission's next pass)."""
        self.abort_reason = reason or "abort requested"
        self.land_after_abort = land

    def brake(self, flying: list[Member]) -> None:
        """Zero velocity to every flying vehicle: each holds where it is."""
        for m in flying:
            self.gs.send_velocity(m.vehicle, np.zeros(3))

    def begin_abort(self, clock_s: float, flying) -> None:
        """Stop preparing, brake everything airborne, start the brake timer."""
        self.brake_until_s = clock_s + self.brake_s
        for m in self.members.values():
            m.pending = None
            if m.phase in (Phase.PREPARING, Phase.READY):
                m.phase = Phase.FLYING if m.vehicle.armed else Phase.DONE
        self.brake(flying())

    def land_all(self) -> None:
        """Tell every armed vehicle heard to land (the others are done), but not one already
        returning or landing on its own (its battery failsafe chose RTL or LAND: that is the
        autopilot's call, not to be overridden)."""
        for m in self.members.values():
            v = m.vehicle
            own_way = m.phase == Phase.DONE and v.mode in v.flavour.own_way_home
            if v.lost or not v.armed or own_way:
                m.phase = Phase.DONE
                continue
            m.phase = Phase.LANDING
            m.pending = self.land_command(m.vehicle)

    def land_command(self, v: VehicleRecord) -> PendingCommand:
        """RTL after an arrival that asks for it; LAND otherwise (always after an abort)."""
        if self.abort_reason is None and self.on_arrival == "rtl":
            return self.gs.return_to_launch(v, wait=False, retries=retries_for(v))
        return self.gs.land(v, wait=False, retries=retries_for(v))

    def hold_all(self) -> None:
        """Braked, and asked to stay: every vehicle holds where it is, the mission is over
        once :meth:`holds_pending` is False."""
        self.holding = True
        for m in self.members.values():
            self.hold(m)

    def holds_pending(self) -> bool:
        """A hold command (PX4: Hold) has not been answered yet, nor given up on."""
        return any(m.pending is not None and m.phase == Phase.DONE for m in self.members.values())

    def hold(self, m: Member) -> None:
        """Let go of one member, left holding where it is (:meth:`StationPort.hold`)."""
        m.phase, m.feeding = Phase.DONE, False
        v = m.vehicle
        if v.armed and not v.lost and v.flavour.in_control(v):
            m.pending = self.gs.hold(v, wait=False, retries=retries_for(v))

    def landing_pass(self) -> bool:
        """Land any vehicle back armed since the others were told to; True once all are down."""
        for m in self.members.values():
            v = m.vehicle
            if m.phase != Phase.LANDING and v.armed and not v.lost:
                # Lost when the others were told to land, and back armed: land it too.
                log.warning("vehicle %s is back while landing: landing it", v.key)
                m.phase = Phase.LANDING
                m.pending = self.land_command(v)
        return all(not m.vehicle.armed or m.vehicle.lost for m in self.members.values())
