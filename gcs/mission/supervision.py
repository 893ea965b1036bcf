"""Supervision, once per tick of mission time: who is in the swarm, and how it is doing.

Runs at ``supervise_hz`` of mission time (and at least once a second of wall
time, so losses are noticed when no vehicle reports). In order: the mesh is
drained; the mission record republished; losses leave the swarm (the paper's
case V), returns are prepared again, joiners join; then, while flying, loop
health (:mod:`.health`), divergence (:mod:`.divergence`), the tick's record
(:mod:`.recording`), separation (:class:`swarm_core.alarms.SeparationAlarm`) and arrival
(:mod:`.arrival`); while aborting or landing, what :mod:`.landing` says.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from flightlog import foxglove as fx
from gcs.frame import MissionFrame
from gcs.mission.arrival import Judgement, judge_swarm
from gcs.mission.control import coast_points_enu_m
from gcs.mission.divergence import SILENT_S, departure_event, left_guided, off_track
from gcs.mission.member import Member
from gcs.mission.states import MissionState, Phase
from swarm_core import ObstacleSet, Sphere
from swarm_core.alarms import AlarmChange

if TYPE_CHECKING:
    from gcs.mission.mission import SwarmMission

log = logging.getLogger("gcs.mission")

S, P = MissionState, Phase
SILENT_OWN_S = 2.0
"""One of our vehicles not heard this long in the air is avoided where it may coast (the
fleet calls it lost at 3 s); agents elsewhere likewise (see gcs.mission.control)."""
MAX_HELD_POINTS = 200
"""Obstacle points of silent vehicles kept at most (the nearest to our own)."""
CENTRAL_HEARD_S = 3.0
"""A follower hears its central part while its record (sent at 1 Hz) is this fresh, s."""
CENTRAL_WAIT_S = 10.0
"""A follower braked after its central part's abort waits this long to hear whether the
central part lands or holds, then lands (as an abort does by default)."""
HELD_RADIUS_M = 1.0
"""A vehicle held out of the swarm is avoided as a sphere this size, m."""
LOST_GIVE_UP_S = 30.0
"""A swarm whose every vehicle has left it, the last of them lost, waits this long (the
station's clock) for one to come back before the mission fails: a cut link that heals
rejoins (the multi-host test's), a vehicle landed by its own failsafe never does."""


class Supervisor:
    """The supervision tick of one mission."""

    def __init__(self, mission: SwarmMission) -> None:
        self.m = mission
        self._last_recorded_t = -np.inf
        self._overloaded = False

    def tick(self) -> None:
        """One supervision tick at the mission's clock."""
        m = self.m
        t = m.clock_s
        m.control.drain()
        if t >= m.next_publish_s:
            m.publish_mission()
        self.members_come_and_go()
        if m.state == S.FLYING:
            event = m.health.check(t, len(m.flying()))
            if event is not None:
                m.say(t, *event)
            self.judge(t)
            if m.state == S.FLYING and (why := self.nobody_left()) is not None:
                m.say(t, fx.LOG_ERROR, why)
                m.fail(why)
        elif m.state == S.ABORTING and t >= m.landing.brake_until_s:
            land = m.landing.land_after_abort
            if m.abort_follows_central:
                # As the central part ends it: its vehicles land, or they hold (an abort to a
                # hold, a failure). Still braking there: brake here too, for a while.
                if m.central_state == S.ABORTING and t < m.landing.brake_until_s + CENTRAL_WAIT_S:
                    return
                if m.central_state != S.ABORTING:
                    land = m.central_state == S.LANDING
            if land:
                m.land_all(S.LANDING)
            else:
                if not m.landing.holding:
                    m.landing.hold_all()
                if not m.landing.holds_pending():
                    m.set_state(S.ABORTED)  # braked: the vehicles hold where they are
        elif m.state == S.ARRIVED and not m.landing.holds_pending():
            m.set_state(S.DONE)  # arrived, and every vehicle holds there
        elif m.state == S.ABORTING:
            m.landing.brake(m.flying())
        elif m.state == S.LANDING and m.landing.landing_pass():
            m.set_state(S.ABORTED if m.landing.abort_reason is not None else S.DONE)

    def members_come_and_go(self) -> None:
        """Losses leave the swarm, returns are prepared again, the ready fly, joiners join."""
        m = self.m
        for member in m.members.values():
            v = member.vehicle
            if v.lost and member.phase in (P.PREPARING, P.READY, P.FLYING):
                log.warning("vehicle %s lost: the swarm goes on without it", v.key)
                member.phase, member.pending = P.LOST, None
                member.endpoint.leave()
                m.heard.forget(v.agent_id)
            elif member.phase == P.LOST and not v.lost and m.state in (S.PREPARING, S.FLYING):
                log.info("vehicle %s is back: preparing it to rejoin", v.key)
                member.phase = P.PREPARING
                member.restart()
                member.endpoint.join()
            elif member.phase == P.READY and m.state == S.FLYING:
                member.phase = P.FLYING
        if m.may_join is not None and m.state == S.FLYING:
            for v in m.gs.vehicles:
                if (
                    v.key not in m.members
                    and v.agent_id not in m.ids()
                    and not v.lost
                    and v.agent_id not in m.control.elsewhere
                    and m.may_join(v)
                ):
                    log.info("vehicle %s joins the mission", v.key)
                    m.add_member(v)

    def nobody_left(self) -> str | None:
        """Why the swarm is empty, when every vehicle has left it (diverged, landed by a
        failsafe, lost past :data:`LOST_GIVE_UP_S`) and no agent elsewhere is heard; None
        while one flies, prepares or may still come back. A mission with nobody in it
        would otherwise say ``flying`` for ever."""
        m = self.m
        if not m.central or not m.members:
            return None
        live = (P.PREPARING, P.READY, P.FLYING)
        if any(x.phase in live for x in m.members.values()):
            return None
        stale = m.heard.model.stale_s
        if any(m.clock_s - when <= stale for _, when in m.control.remote.values()):
            return None  # agents of other processes still fly the mission
        now_s = m.gs.now_s()
        lost = [x.vehicle for x in m.members.values() if x.phase == P.LOST]
        if any(now_s - v.last_heard_s < LOST_GIVE_UP_S for v in lost):
            return None
        parts = []
        if m.diverged:
            parts.append(
                f"{len(m.diverged)} left it ("
                + "; ".join(f"{sysid}: {why}" for sysid, why in m.diverged[:5])
                + ("; ..." if len(m.diverged) > 5 else "")
                + ")"
            )
        if lost:
            ids = ", ".join(str(v.agent_id) for v in lost[:10])
            parts.append(f"{len(lost)} lost for over {LOST_GIVE_UP_S:g} s ({ids})")
        others = len(m.members) - len(m.diverged) - len(lost)
        if others > 0:
            parts.append(f"{others} out of the swarm")
        return "no vehicle is left in the swarm: " + ", ".join(parts)

    def check_divergence(self, t: float) -> None:
        """A vehicle that does not follow its commands is held out of the swarm."""
        now_s = self.m.gs.now_s()
        for member in self.m.flying():
            cmd = member.agent.command
            pos = self.m.frame.position_enu_m(member.vehicle)
            if cmd is None or pos is None or now_s - member.vehicle.last_heard_s > SILENT_S:
                continue
            why = left_guided(member.vehicle)
            if why is None:
                why = off_track(member.track, t, pos, cmd.vel_cmd_enu_mps[0])
            if why is not None:
                self._diverged(member, t, why)

    def _diverged(self, member: Member, t: float, why: str) -> None:
        m, v = self.m, member.vehicle
        event = departure_event(v, why)
        log.error("mission %s: %s", m.mission_id, event)
        member.phase = P.DONE
        member.endpoint.leave()
        m.heard.forget(v.agent_id)
        m.diverged.append((v.agent_id, why))
        if v.flavour.in_control(v):
            m.gs.send_velocity(v, np.zeros(3))  # brake where it is
            m.landing.hold(member)  # and stay (PX4: Hold, not OFFBOARD without setpoints)
        m.recording.event(t, fx.LOG_ERROR, event)

    def held_as_obstacles(self) -> None:
        """Vehicles of ours held in the air out of the swarm (diverged) become obstacles, and
        so do agents elsewhere that vanished in the air (their process died; see
        :data:`gcs.mission.control.GONE_HELD_S`).

        Their states are not on the mesh (the law would pull the swarm toward them);
        the agents avoid them as spheres of ``HELD_RADIUS_M`` instead (eq. 7).
        """
        m = self.m
        held = []
        # Kept at the separation limit by the safety filter's obstacle margin.
        safety = m.params.safety
        radius = max(HELD_RADIUS_M, safety.min_separation_m - safety.obstacle_margin_m)
        for member in m.members.values():
            v = member.vehicle
            if member.phase == P.DONE and v.armed and not v.lost and m.state == S.FLYING:
                pos = m.frame.position_enu_m(v)
                if pos is not None:
                    held.append(Sphere(pos, radius))
        if m.state == S.FLYING:
            # Agents elsewhere whose process died or went silent: where they may be.
            points = m.control.gone_obstacles_enu_m(m.clock_s)
            # Ours gone silent in the air (its link cut: lost, or about to be): the same.
            # Silent means nothing came, not nothing read: a busy loop that has not read its
            # socket yet is not a cut link (has_pending), or every vehicle of an overloaded
            # station would become an obstacle and the law's cost grow with them. Not so for
            # one judged lost: its agent no longer steps nor publishes, so no neighbour's
            # filter has it, yet it is in the air (braked by its own backstop where it
            # was). Held whatever its socket holds: a starved station once judged vehicles
            # lost that still hovered among the swarm, and flew one 1.03 m past another.
            now_s, rate = m.gs.now_s(), getattr(m.gs, "vehicle_clock_rate", 1.0)
            pending = getattr(m.gs, "has_pending", lambda v: False)
            for member in m.members.values():
                v = member.vehicle
                silent_s = now_s - v.last_heard_s
                if member.phase not in (P.FLYING, P.LOST) or silent_s <= SILENT_OWN_S:
                    continue
                pos, vel = m.frame.position_enu_m(v), MissionFrame.velocity_enu_mps(v)
                if v.armed and pos is not None and vel is not None and pos[2] > 1.0:
                    if member.phase == P.LOST:
                        # The whole stretch from where it was heard last: where on it the
                        # vehicle stopped is not known (its backstop may be shorter than
                        # GONE_COAST_S, or commands sent meanwhile may have reached it).
                        points += coast_points_enu_m(pos, vel, 0.0)
                    elif not pending(v):
                        points += coast_points_enu_m(pos, vel, silent_s * rate)
            held += [Sphere(p, radius) for p in self._nearest(points)]
        m.agents.obstacles = ObstacleSet(m.obstacles.shapes + tuple(held))

    def _nearest(self, points: list[np.ndarray]) -> list[np.ndarray]:
        """At most ``MAX_HELD_POINTS`` of them, the nearest to our flying vehicles: every
        one costs each agent's law and filter a column. More than that at once is an
        overloaded loop or mesh rather than cut links, and is said once per episode."""
        if len(points) <= MAX_HELD_POINTS:
            self._overloaded = False
            return points
        m = self.m
        own = [m.frame.position_enu_m(x.vehicle) for x in m.flying()]
        own_enu_m = np.array([p for p in own if p is not None]).reshape(-1, 3)
        cloud = np.array(points)
        if len(own_enu_m):
            gap = cKDTree(own_enu_m).query(cloud)[0]
            cloud = cloud[np.argsort(gap, kind="stable")[:MAX_HELD_POINTS]]
        else:
            cloud = cloud[:MAX_HELD_POINTS]
        if not self._overloaded:
            self._overloaded = True
            m.say(
                m.clock_s,
                fx.LOG_WARNING,
                f"{len(points)} points of silent vehicles to avoid at once: the loop or the "
                f"mesh is overloaded; avoiding the {MAX_HELD_POINTS} nearest",
            )
        return list(cloud)

    def judge(self, t: float) -> None:
        """Record the tick and decide arrival from the vehicles present."""
        m = self.m
        self.check_divergence(t)
        self.held_as_obstacles()
        flying = m.flying()
        pos: dict[int, np.ndarray] = {}
        for x in flying:
            p = m.frame.position_enu_m(x.vehicle)
            if p is not None:
                pos[x.vehicle.agent_id] = p
        if t <= self._last_recorded_t:
            return  # the mission clock stood still (no vehicle reported): nothing new to log
        self._last_recorded_t = t
        commanded = [x for x in flying if x.agent.command is not None]
        if m.keep_history:
            m.result.t_s.append(t)
            m.result.positions.append(pos)
            m.result.heard.append({x.vehicle.agent_id: x.agent.neighbours for x in commanded})
        # The swarm as judged here: own vehicles' truth, plus agents elsewhere heard lately.
        swarm: dict[int, Any] = dict(pos)
        stale = m.heard.model.stale_s
        ours = m.ids()
        elsewhere = [
            sysid
            for sysid, (_, when) in m.control.remote.items()
            if sysid not in ours and t - when <= stale
        ]
        for sysid in elsewhere:
            swarm[sysid] = m.control.remote[sysid][0]
        others = (
            elsewhere,
            [m.control.remote[s][0] for s in elsewhere],
            [m.control.remote_vel[s] for s in elsewhere],
        )
        m.recording.tick(
            t,
            commanded,
            m.frame,
            loop=m.loop,
            with_law=m.params.safety.enabled,
            others=others if elsewhere and m.central else None,  # the central part's view
        )
        for hook in m.tick_hooks:
            hook(t)
        if not m.central and m.central_state in (S.ARRIVED, S.LANDING, S.DONE):
            m.arrived = True  # the central part judged the swarm arrived: so are we
            m.set_state(S.ARRIVED)
            m.on_arrived()
            return
        if not swarm:
            m.arrival.update(t, None)
            return
        own = [x.agent.command for x in commanded]
        residuals = [float(np.linalg.norm(c.r_pot_enu_mps[0])) for c in own if c is not None]
        placed = np.array(list(swarm.values()))
        judged = judge_swarm(t, placed, residuals, goal=m.goal, params=m.params)
        m.progress = judged.progress
        judgement: Judgement | None = judged
        centre = placed.mean(axis=0)
        m.replan_if_stalled(t, centre)
        if m.reference is not None:
            along = m.reference.progress(centre, t - m.path_start_s)
            m.progress.update(
                path_leg=along.leg,
                path_legs=m.reference.legs,
                along_path_m=along.along_m,
                path_length_m=m.reference.length_m,
                cross_track_m=along.cross_track_m,
                path_lag_m=along.lag_m,
            )
            if not along.done:  # at B only counts once the reference is there too
                judgement = None
        elif m.path is not None:
            judgement = None  # the path has not begun: not arrived, whatever the distance
        hears_central = m.gs.now_s() - m.central_heard_s < CENTRAL_HEARD_S
        if not m.judges_arrival or (not m.central and hears_central):
            # The central part says when the swarm is there: it hears every agent, where a
            # follower judging its own vehicles' residuals ended 28 s before it (a cut link
            # had left some of the central part's vehicles behind; found by the
            # multi-host test). Only a follower that lost the central part judges alone.
            judgement = None
        sep = m.progress["min_separation_m"]
        if m.separation.update(sep) is AlarmChange.RAISED:  # once per episode (hysteresis)
            limit = m.separation.limit_m
            log.error("mission %s: two vehicles %.2f m apart (< %.2f m)", m.mission_id, sep, limit)
        if m.arrival.update(t, judgement):
            m.arrived = True
            m.set_state(S.ARRIVED)
            m.on_arrived()
