"""Preparation, per member: readiness, GUIDED, arm, take-off, the climb to mission altitude.

Every vehicle is prepared at once and none blocks the loop: each pass takes
one member one step further (a command sent, or an answer polled), so a
swarm of a hundred is ready in the time of one, and a vehicle that joins
mid-mission is taken off while the others fly. A step is believed only from
what the vehicle says of itself (its HEARTBEAT), never from an ACK alone.
"""

from __future__ import annotations

import logging

from gcs.errors import CommandError
from gcs.mavlink import packets
from gcs.mission.divergence import battery_failsafe
from gcs.mission.member import Member, retries_for
from gcs.mission.states import Phase

log = logging.getLogger("gcs.mission")

MAX_PREPARE_RESTARTS = 3
"""Times a vehicle that fell back while taking off is prepared again before it is left out."""
MODE_CONFIRM_S = 2.0
"""GUIDED is asked again when the HEARTBEAT has not said so this long after the ACK, s."""


class Preparation:
    """Takes members from the ground to ``altitude_m`` through the station ``gs``."""

    def __init__(self, gs, altitude_m: float) -> None:
        self.gs, self.altitude_m = gs, altitude_m

    def step(self, m: Member) -> str | None:
        """One non-blocking step of ``m``'s sequence; why it failed, or None.

        On success the member's phase becomes ready once it is at altitude.
        """
        v = m.vehicle
        now_wall = self.gs.now_s()
        if m.pending is not None:
            try:
                if not m.pending.poll():
                    return None
                if m.pending_step == "mode":
                    m.mode_acked_s = now_wall
                elif m.pending_step == "takeoff":
                    m.takeoff_acked_s = now_wall
            except CommandError as e:
                attempts, m.pending = m.pending.attempts, None
                retried = attempts > 1
                climbing = v.armed and v.pos_ned_m is not None and -v.pos_ned_m[2] > 0.3
                # A retried take-off whose first ACK was lost is refused ("already flying"):
                # the first one was obeyed. Success; if it never climbs, the vehicle disarms
                # on the ground (DISARM_DELAY) and the fell-back rule below starts it again.
                retry_refused = retried and v.armed and v.mode == packets.GUIDED
                if m.pending_step == "takeoff" and not v.armed:
                    # Disarmed on the ground before a take-off got through (DISARM_DELAY ran
                    # out while a lossy link ate the tries): arm it again, a bounded number
                    # of times. Found by the fault-injection test at 20% loss each way.
                    return self._restart(m, f"{e}; it disarmed before the take-off")
                if not (m.pending_step == "takeoff" and (climbing or retry_refused)):
                    mode = packets.MODE_NAMES.get(v.mode, v.mode)  # type: ignore[arg-type]  # None: unheard
                    state = f"{'armed' if v.armed else 'disarmed'}, {mode}"
                    return f"{e} (try {attempts} of {m.pending_step}; {state})"
                log.info("vehicle %s: take-off retry refused after the first: ignored", v.key)
                m.takeoff_acked_s = now_wall
            m.pending = None
        if not v.ready or v.home is None or v.pos_ned_m is None:
            return None
        altitude = -v.pos_ned_m[2]
        airborne = v.armed and altitude > 1.0
        if "mode" not in m.steps_done and v.mode != packets.GUIDED:
            self._send(m, "mode", self.gs.set_mode, packets.GUIDED)
        elif "arm" not in m.steps_done and not v.armed:
            self._send(m, "arm", self.gs.arm)
        elif "takeoff" not in m.steps_done and not airborne and v.mode != packets.GUIDED:
            # The ACK said GUIDED but the HEARTBEAT does not (yet): never take off on hearsay.
            if now_wall - m.mode_acked_s > MODE_CONFIRM_S:
                m.steps_done.discard("mode")  # ask again
        elif "takeoff" not in m.steps_done and not airborne:
            self._send(m, "takeoff", self.gs.takeoff, self.altitude_m)
        elif altitude > self.altitude_m - 0.5 or (airborne and "takeoff" not in m.steps_done):
            m.phase = Phase.READY
            log.info("vehicle %s at %.1f m, ready", v.key, altitude)
        elif (
            "takeoff" in m.steps_done
            and v.heartbeat_s > m.takeoff_acked_s
            and (not v.armed or v.mode != packets.GUIDED)
        ):
            # It took off and fell back (a failsafe landed it, it disarmed): start again,
            # a bounded number of times, then leave it out. Only a HEARTBEAT newer than the
            # take-off's ACK can say so: the one before may predate the arming itself
            # (found by the 100-vehicle soak: restarted, then refused as "already flying").
            # Not when its battery failsafe took it: putting it back in GUIDED would
            # override the autopilot's own decision to come home.
            battery = battery_failsafe(v)
            if battery is not None:
                return f"battery failsafe while taking off ({battery})"
            return self._restart(m, "fell back while taking off")
        return None

    @staticmethod
    def _restart(m: Member, why: str) -> str | None:
        """Prepare ``m`` again from the first step, or say why not once it has too often."""
        m.restarts += 1
        if m.restarts > MAX_PREPARE_RESTARTS:
            return f"{why}: fell back {m.restarts - 1} times while taking off"
        log.warning("vehicle %s: %s: preparing it again", m.vehicle.key, why)
        m.restart()
        return None

    @staticmethod
    def _send(m: Member, step: str, command, *args) -> None:
        """Start ``command`` for the member without waiting; its answer is polled next pass."""
        m.steps_done.add(step)
        m.pending_step = step
        m.pending = command(m.vehicle, *args, wait=False, retries=retries_for(m.vehicle))
