"""Preparation, per member: readiness, the control mode, arm, take-off, the climb, hand-over.

Each vehicle's autopilot strategy (:mod:`gcs.mavlink.autopilots`) says the
order: ArduCopter is put in GUIDED, armed and takes off in it; PX4 is armed,
takes off in AUTO.TAKEOFF, and at altitude is fed setpoints and then handed
over to OFFBOARD.

Every vehicle is prepared at once and none blocks the loop: each pass takes
one member one step further (a command sent, or an answer polled), so a
swarm of a hundred is ready in the time of one, and a vehicle that joins
mid-mission is taken off while the others fly. A step is believed only from
what the vehicle says of itself (its HEARTBEAT), never from an ACK alone.
"""

from __future__ import annotations

import logging

from gcs.errors import CommandError
from gcs.mavlink.fleet import height_above_home_m
from gcs.mission.divergence import battery_failsafe
from gcs.mission.member import Member, retries_for
from gcs.mission.states import Phase

log = logging.getLogger("gcs.mission")

MAX_PREPARE_RESTARTS = 3
"""Times a vehicle that fell back while taking off is prepared again before it is left out."""
MAX_HANDOVER_REFUSALS = 5
"""Times the control mode may be refused at hand-over (PX4's OFFBOARD) before it counts."""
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
                if m.pending_step in ("mode", "handover", "ground mode"):
                    m.mode_acked_s = now_wall
                elif m.pending_step == "arm":
                    m.arm_acked_s = now_wall
                elif m.pending_step == "takeoff":
                    m.takeoff_acked_s = now_wall
            except CommandError as e:
                attempts, m.pending = m.pending.attempts, None
                retried = attempts > 1
                climbing = v.armed and height_above_home_m(v) > 0.3
                # A retried take-off whose first ACK was lost is refused ("already flying"):
                # the first one was obeyed. Success; if it never climbs, the vehicle disarms
                # on the ground (DISARM_DELAY) and the fell-back rule below starts it again.
                retry_refused = retried and v.armed and v.flavour.in_control(v)
                if m.pending_step == "handover" and m.handovers_refused < MAX_HANDOVER_REFUSALS:
                    # PX4 refuses OFFBOARD until it has had setpoints for a while (lost ones
                    # on a lossy link): feed it longer and ask again.
                    m.handovers_refused += 1
                    m.steps_done.discard("handover")
                    m.feeding_since_s = now_wall
                    log.info("vehicle %s: %s: feeding it and asking again", v.key, e)
                    return None
                if m.pending_step == "takeoff" and not v.armed:
                    # Disarmed on the ground before a take-off got through (DISARM_DELAY ran
                    # out while a lossy link ate the tries): arm it again, a bounded number
                    # of times. Found by the fault-injection test at 20% loss each way.
                    return self._restart(m, f"{e}; it disarmed before the take-off")
                if not (m.pending_step == "takeoff" and (climbing or retry_refused)):
                    state = f"{'armed' if v.armed else 'disarmed'}, {v.flavour.mode_name(v.mode)}"
                    return f"{e} (try {attempts} of {m.pending_step}; {state})"
                log.info("vehicle %s: take-off retry refused after the first: ignored", v.key)
                m.takeoff_acked_s = now_wall
            m.pending = None
        if not v.ready or v.home is None or v.pos_ned_m is None:
            return None
        flavour = v.flavour
        altitude = height_above_home_m(v)
        airborne = v.armed and altitude > 1.0
        in_control = flavour.in_control(v)
        climbed = altitude > self.altitude_m - 0.5 or (airborne and "takeoff" not in m.steps_done)
        if flavour.takeoff_in_control_mode and "mode" not in m.steps_done and not in_control:
            self._send(m, "mode", self.gs.set_mode, flavour.control_mode)
        elif "arm" not in m.steps_done and not v.armed:
            before = flavour.mode_before_arming(v)
            if before is None:
                self._send(m, "arm", self.gs.arm)
            elif "ground mode" not in m.steps_done:
                self._send(m, "ground mode", self.gs.set_mode, before)
            elif now_wall - m.mode_acked_s > MODE_CONFIRM_S:
                m.steps_done.discard("ground mode")  # accepted, never seen: ask again
        elif (
            flavour.takeoff_in_control_mode
            and "takeoff" not in m.steps_done
            and not (airborne or in_control)
        ):
            # The ACK said GUIDED but the HEARTBEAT does not (yet): never take off on hearsay.
            if now_wall - m.mode_acked_s > MODE_CONFIRM_S:
                m.steps_done.discard("mode")  # ask again
        elif "takeoff" not in m.steps_done and not airborne:
            if v.armed:  # the HEARTBEAT says so, not only the ACK
                self._send(m, "takeoff", self.gs.takeoff, self.altitude_m)
            elif now_wall - m.arm_acked_s > MODE_CONFIRM_S:
                m.steps_done.discard("arm")  # accepted, never seen armed: ask again
        elif climbed and (in_control or not flavour.needs_setpoint_stream):
            m.phase, m.feeding = Phase.READY, flavour.needs_setpoint_stream
            log.info("vehicle %s at %.1f m, ready", v.key, altitude)
        elif climbed and v.armed and v.mode not in flavour.own_way_home:
            self._hand_over(m, now_wall)
        elif (
            "takeoff" in m.steps_done
            and v.heartbeat_s > m.takeoff_acked_s
            and (not v.armed or v.mode not in flavour.climbing_modes)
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

    def _hand_over(self, m: Member, now_wall: float) -> None:
        """At altitude, not yet in the control mode (PX4 in AUTO.LOITER): feed it setpoints,
        and once they have streamed ``setpoint_lead_s`` ask for the control mode; again if
        its HEARTBEAT has not said so ``MODE_CONFIRM_S`` after the ACK (PX4 refuses OFFBOARD
        until it has seen setpoints: the control loop sends one per position report)."""
        flavour = m.vehicle.flavour
        if not m.feeding:
            m.feeding, m.feeding_since_s = True, now_wall
            return
        if "handover" not in m.steps_done:
            if now_wall - m.feeding_since_s >= flavour.setpoint_lead_s:
                self._send(m, "handover", self.gs.set_mode, flavour.control_mode)
        elif now_wall - m.mode_acked_s > MODE_CONFIRM_S:
            m.steps_done.discard("handover")  # accepted, never seen: ask again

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
