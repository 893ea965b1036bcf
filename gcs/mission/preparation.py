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

Beside that sequence, each member's own backstop for a silent ground station
(GUID_TIMEOUT, COM_OF_LOSS_T) is read from the first pass and, once it has
climbed, set to what the mission needs (:mod:`.backstop`); it is ready only
once that has settled. Not a step before arming: the value matters only once
the swarm flies it (the take-off and the climb are the autopilot's own), a
vehicle that never answers (a missing parameter, a lossy link) spends its
tries while it climbs instead of on the ground, and at altitude the link's
loss and the vehicles' clock rate the rule needs have been measured. A
vehicle that refuses or is silent is not failed for it: it flies with its
own value, and a WARNING names the vehicle and that value.
:meth:`Preparation.restore_all` puts the own values back when the mission ends.
"""

from __future__ import annotations

import logging

from gcs.errors import CommandError
from gcs.mavlink.fleet import height_above_home_m
from gcs.mavlink.params import ParamError, PendingParam, same_value
from gcs.mission import backstop
from gcs.mission.divergence import battery_failsafe
from gcs.mission.member import Member, retries_for
from gcs.mission.states import Phase
from swarm_core import SwarmParams

log = logging.getLogger("gcs.mission")

MAX_PREPARE_RESTARTS = 3
"""Times a vehicle that fell back while taking off is prepared again before it is left out."""
MAX_HANDOVER_REFUSALS = 5
"""Times the control mode may be refused at hand-over (PX4's OFFBOARD) before it counts."""
MODE_CONFIRM_S = 2.0
"""GUIDED is asked again when the HEARTBEAT has not said so this long after the ACK, s."""
BACKSTOP_PARAM = "setpoint_timeout_s"
"""The autopilot's parameter the backstop is (:attr:`gcs.mavlink.autopilots.Autopilot.params`)."""
PARAM_TIMEOUT_S = 1.0
"""How long one try of a parameter read or write waits for its PARAM_VALUE, s."""


class Preparation:
    """Takes members from the ground to ``altitude_m`` through the station ``gs``.

    With ``params`` (the mission's), each member's backstop is set on the way
    (:mod:`.backstop`; ``period_s`` is the control period, s of vehicle time).
    """

    def __init__(
        self, gs, altitude_m: float, *, params: SwarmParams | None = None, period_s: float = 0.1
    ) -> None:
        self.gs, self.altitude_m = gs, altitude_m
        self.params, self.period_s = params, period_s

    def step(self, m: Member) -> str | None:
        """One non-blocking step of ``m``'s sequence; why it failed, or None.

        On success the member's phase becomes ready once it is at altitude.
        """
        v = m.vehicle
        now_wall = self.gs.now_s()
        self._backstop(m)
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
            if self._settled(m):  # else: wait for its backstop's answer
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

    # ----------------------------------------------------------- the backstop

    def target_s(self, m: Member, jitter_s: float = 0.0) -> float | None:
        """The backstop ``m`` is to hold, s of its clock (None: no rule for its autopilot)."""
        v = m.vehicle
        if self.params is None or v.flavour.name not in backstop.LIMITS:
            return None
        return backstop.backstop_s(
            self.params,
            v.flavour.name,
            period_s=self.period_s,
            loss=1.0 - v.link_quality,
            jitter_s=jitter_s,
            clock_rate=float(getattr(self.gs, "vehicle_clock_rate", 1.0)),
        )

    def _param(self, m: Member, value: float | None = None, **kw) -> PendingParam:
        name = m.vehicle.flavour.params[BACKSTOP_PARAM].name
        return self.gs.param_start(
            m.vehicle, name, value, timeout_s=PARAM_TIMEOUT_S, retries=retries_for(m.vehicle), **kw
        )

    def _backstop(self, m: Member) -> None:
        """One non-blocking step of reading (at once), then setting (:meth:`_settled`)
        ``m``'s backstop; never fails it."""
        if m.backstop_step in ("done", "known") or self.params is None:
            return
        v = m.vehicle
        if m.backstop is None:
            supported = BACKSTOP_PARAM in v.flavour.params and hasattr(self.gs, "param_start")
            if not supported or self.target_s(m) is None:
                m.backstop_step = "done"  # nothing to set it with: it keeps its own
            elif not v.lost:
                m.backstop_step, m.backstop = "read", self._param(m)
            return
        name = m.backstop.name
        try:
            if not m.backstop.poll():
                return
        except ParamError as e:
            m.backstop, m.backstop_step = None, "done"
            own = "its own value" if m.backstop_s is None else f"its own {m.backstop_s:g} s"
            log.warning("vehicle %s: %s; it flies with %s", v.key, e, own)
            return
        answered = m.backstop
        said = answered.value
        assert said is not None  # answered
        if m.backstop_step == "read":
            m.backstop_s, m.backstop_step = said, "known"  # the read kept: its round trip
            return
        m.backstop = None
        m.backstop_step = "done"
        kept = m.backstop_own_s
        m.backstop_s = said
        if answered.as_asked:
            log.info("vehicle %s: %s set to %g s (its own: %g s)", v.key, name, said, kept)
        elif kept is not None and same_value(said, kept):
            m.backstop_own_s = None  # refused: nothing of ours to take back
            log.warning(
                "vehicle %s: %s = %g s refused; it flies with its own %g s",
                v.key,
                name,
                answered.asked,
                said,
            )
        else:
            log.warning(
                "vehicle %s: %s = %g s asked, it holds %g s; it flies with that",
                v.key,
                name,
                answered.asked,
                said,
            )

    def _settled(self, m: Member) -> bool:
        """Its backstop is settled (set, refused, or nothing to set): it may be ready.

        The write goes now, at altitude, not with the read: by then the link's loss and
        the vehicles' clock rate (a sped-up SITL) have been measured over the climb.
        """
        if self.params is None or m.backstop_step == "done":
            return True
        read = m.backstop
        if m.backstop_step != "known" or read is None or read.value is None:
            return False  # its read is in flight
        v, own, name = m.vehicle, read.value, read.name
        target = self.target_s(m, read.rtt_s or 0.0)
        if target is None or same_value(own, target):
            m.backstop, m.backstop_step = None, "done"
            log.info("vehicle %s: %s is %g s already", v.key, name, own)
            return True
        m.backstop_own_s = own  # from now on ours may be in force: put it back at the end
        m.backstop_step, m.backstop = "set", self._param(m, target)
        return False

    def restore_all(self, members) -> int:
        """Put back the backstop of every member a write of ours may have changed, without
        waiting: the station retries (a bounded number of times) and logs the answer.

        For every end (done, aborted, failed): a held or landed vehicle is served by its
        own value again, as after a fail-safe, where every vehicle is braked and held.
        Returns the writes sent; never raises (it runs as a mission finishes).
        """
        sent = 0
        for m in members:
            own = m.backstop_own_s
            if own is None:
                continue
            m.backstop_own_s, m.backstop, m.backstop_step = None, None, "done"
            try:
                self._param(m, own, background=True)
                sent += 1
            except Exception:
                log.exception("vehicle %s: putting back its own backstop failed", m.vehicle.key)
        return sent

    # ----------------------------------------------------------- hand-over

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
