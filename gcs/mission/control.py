"""The control loop: each position report steps its vehicle's agent, and the command goes out.

An agent is stepped as soon as its vehicle's LOCAL_POSITION_NED is folded in
(at most ``rate_hz`` of that vehicle's time), so the command follows the
telemetry it answers within the loop's own latency rather than waiting for a
shared tick. Agents due at the same moment are stepped in one batched call
(:class:`gcs.agent.Agents`), cut once the oldest report has waited
``BATCH_WAIT_S``. What the agents heard on the mesh is folded into their
tables at most every ``DRAIN_EVERY_S``. A vehicle that is airborne but not
swarmed (a climbing joiner) is still published, so the others keep away.
"""

from __future__ import annotations

import math
import queue
import time
from typing import TYPE_CHECKING, cast

import numpy as np

from gcs.frame import MissionFrame
from gcs.mavlink.fleet import VehicleRecord
from gcs.mesh import AgentState
from gcs.mission.member import Member
from gcs.mission.states import TERMINAL, MissionState, Phase
from swarm_core import frames

if TYPE_CHECKING:
    from gcs.mission.mission import SwarmMission

BATCH_WAIT_S = 0.001
"""Agents due are stepped together once the oldest position waited this long (or the pump ends):
batching cuts the per-agent cost several times, this bounds what it adds to the latency."""
DRAIN_EVERY_S = 0.01
"""Mesh states are folded into the agents' tables at most this often before a step (and at
most a tenth of a control period): 400 agents' states one or two at a time cost a sixth of the
loop; in batches of tens they are one array operation each (sensing.Heard.receive_many). What
an agent knows of its neighbours is at most this much older; they report every period."""
STAMP_SLACK_S = 0.0015
"""time_boot_ms is whole milliseconds: a step is due this much before a full period."""
GONE_HELD_S = 30.0
"""An agent elsewhere whose token vanished while it was in the air (its process died: a
worker being restarted, a ``swarm agent`` killed) is kept as a still obstacle where it was
last heard for this long, or until it is back: its vehicle is braked and held there by its
own autopilot (GUID_TIMEOUT), not gone."""
GONE_COAST_S = 3.0
"""How long such a vehicle may go on at its last velocity before its autopilot brakes it:
ArduCopter's GUID_TIMEOUT default (PX4 gives up offboard after COM_OF_LOSS_T, 1 s). Found
by killing a worker mid-flight: a still obstacle where it vanished let a neighbour come to
1.94 m of a vehicle still coasting on its last command."""
SILENT_ELSEWHERE_S = 2.0
"""An agent elsewhere whose states stopped this long (its token still there) is avoided
where it may coast: twice the mesh's staleness, so a peer that is only slow (a busy
process, a burst of loss) is not taken for a cut one."""
COAST_SPACING_M = 1.0
"""Points along a coast this far apart at most: spheres of the separation limit's size
(over 1 m) overlap, so the stretch is covered end to end."""
GONE_AIRBORNE_M = 1.0
"""Height (mission frame up, m) above which a vanished agent is taken to be in the air."""


class ControlLoop:
    """Report in, law, command out, state published: the fast path of one mission."""

    def __init__(self, mission: SwarmMission) -> None:
        self.m = mission
        self.due: list[Member] = []
        """Members whose report arrived and whose step is pending (the batch)."""
        self.inbox: queue.SimpleQueue[AgentState] = queue.SimpleQueue()
        """Agent states from the mesh (its threads), folded in by :meth:`drain`."""
        self.gone: queue.SimpleQueue[tuple[int, bool]] = queue.SimpleQueue()
        """Liveliness changes (sysid, alive) from the mesh."""
        self.elsewhere: set[int] = set()
        """Sysids with a live agent token that is not ours: flown by a ``swarm agent``."""
        self.remote: dict[int, tuple[tuple[float, float, float], float]] = {}
        """Latest state of every agent heard, not range-limited: the mission's own judgement."""
        self.remote_vel: dict[int, tuple[float, float, float]] = {}
        """The velocity (ENU m/s) in each one's latest state (for the log's swarm-wide view)."""
        self.gone_held: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        """Agents elsewhere that vanished in the air: (last position ENU m, last velocity ENU
        m/s, mission time it vanished), avoided as obstacles for ``GONE_HELD_S`` (see
        :meth:`gone_obstacles_enu_m`)."""
        self._drained_at = -math.inf

    def on_message(self, link, rec: VehicleRecord | None, msg) -> None:
        """The ground station's per-message hook: clock, and the agent step of a flying vehicle."""
        m = self.m
        if rec is None or msg.get_type() != "LOCAL_POSITION_NED":
            return
        member = m.members.get(rec.key)
        if member is None:
            return
        t_v = m.clock.advance(rec)
        if t_v < member.last_step_vehicle_s:
            member.last_step_vehicle_s = -math.inf  # the vehicle rebooted: its clock restarted
        # Stamps are whole milliseconds: allow for their rounding, or 15 Hz would step at 7.5.
        if t_v - member.last_step_vehicle_s < m.period_s - STAMP_SLACK_S:
            return
        member.last_step_vehicle_s = t_v
        if member.phase == Phase.FLYING and m.state == MissionState.FLYING:
            member.rx_perf_s = m.gs.rx_perf_s
            self.due.append(member)
        elif rec.armed and not rec.lost and member.phase in (Phase.PREPARING, Phase.READY):
            self._publish_only(member)  # a climbing joiner: the others hear it coming
            if member.feeding:  # PX4 at hand-over, or ready: OFFBOARD lives on setpoints
                m.gs.send_velocity(rec, np.zeros(3))

    def _publish_only(self, member: Member) -> None:
        """An airborne vehicle not being swarmed (climbing, holding, landing) is still on the
        mesh, so the agents that are keep away from it."""
        m = self.m
        pos = m.frame.position_enu_m(member.vehicle)
        if pos is not None and m.state not in TERMINAL:
            m.heard.set_own(member.vehicle.agent_id, pos)
            m.agents.publish(
                [member.vehicle.agent_id],
                m.clock_s,
                pos[None],
                cast(np.ndarray, MissionFrame.velocity_enu_mps(member.vehicle))[None],  # reported
            )

    def step_if_waiting(self) -> None:
        """Cut the batch when its oldest position has waited ``BATCH_WAIT_S`` (after a link)."""
        if self.due and time.perf_counter() - self.due[0].rx_perf_s > BATCH_WAIT_S:
            self.step_due()

    def step_due(self) -> None:
        """Step every agent whose vehicle reported during this pump, in one batched call."""
        m = self.m
        due, self.due = self.due, []
        pos = [m.frame.position_enu_m(x.vehicle) for x in due]
        due = [x for x, p in zip(due, pos, strict=True) if p is not None]
        if not due:
            return
        if time.perf_counter() - self._drained_at >= min(DRAIN_EVERY_S, 0.1 * m.period_s):
            self.drain()
        sysids = [x.vehicle.agent_id for x in due]
        pos = [p for p in pos if p is not None]
        vel = frames.ned_to_enu(np.array([x.vehicle.vel_ned_mps for x in due]))
        sigma = [x.vehicle.pos_sigma_m for x in due]
        # How old each report is by the time its command goes out, in vehicle seconds (a
        # K-fold SITL moves K times as far per wall second): the filter widens its limits
        # by what the vehicle may have travelled meanwhile, and the governor slows for it.
        now, rate = time.perf_counter(), getattr(m.gs, "vehicle_clock_rate", 1.0)
        ages = [(now - x.rx_perf_s) * rate for x in due]
        commands = m.agents.step(sysids, m.clock_s, pos, vel, sigma, report_age_s=ages)
        for x, command in zip(due, commands, strict=True):
            m.gs.send_velocity(x.vehicle, command)
            m.health.command_sent(time.perf_counter() - x.rx_perf_s, x.vehicle.agent_id)
        m.agents.publish(sysids, m.clock_s, pos, vel)

    def drain(self) -> None:
        """States and liveliness changes heard since the last drain, into the tables."""
        m = self.m
        self._drained_at = time.perf_counter()
        now = m.clock_s
        m.mesh.pull_states()  # the states waiting in Zenoh's queue, into the inbox, here
        while True:
            try:
                sysid, alive = self.gone.get_nowait()
            except queue.Empty:
                break
            ours = sysid in m.ids()
            if alive and not ours:
                self.elsewhere.add(sysid)
                self.gone_held.pop(sysid, None)  # back (its worker restarted)
            if not alive:
                last = self.remote.pop(sysid, None)
                vel = self.remote_vel.pop(sysid, (0.0, 0.0, 0.0))
                if sysid in self.elsewhere and last is not None and last[0][2] > GONE_AIRBORNE_M:
                    self.gone_held[sysid] = (np.array(last[0]), np.array(vel), last[1])
                self.elsewhere.discard(sysid)
                m.heard.forget(sysid)
        for sysid, (_, _, since) in list(self.gone_held.items()):
            if now - since > GONE_HELD_S:
                del self.gone_held[sysid]

        states = []
        while True:
            try:
                state = self.inbox.get_nowait()
            except queue.Empty:
                break
            states.append(state)
            self.remote[state.sysid] = (state.pos_enu_m, now)
            self.remote_vel[state.sysid] = state.vel_enu_mps
            self.gone_held.pop(state.sysid, None)  # heard again
        m.heard.receive_many(states, now)
        m.heard.advance(now)

    def gone_obstacles_enu_m(self, t_s: float) -> list[np.ndarray]:
        """Where each vanished agent's vehicle may be from now on: on its last velocity
        until its autopilot brakes it (``GONE_COAST_S`` after its last state), then still.
        The stretch from here to there, a point every metre or so (ENU m).

        An agent elsewhere still there (its token) but silent ``SILENT_ELSEWHERE_S``, last
        heard in the air, is counted vanished from here on: its vehicle went quiet (a cut
        link, a stalled process), and the others stopped hearing it after stale_s. Looked
        for here, once a supervision tick, rather than at every drain of the mesh.
        """
        for sysid in self.elsewhere:
            last = self.remote.get(sysid)
            if (
                last is not None
                and sysid not in self.gone_held
                and t_s - last[1] > SILENT_ELSEWHERE_S
                and last[0][2] > GONE_AIRBORNE_M
            ):
                last_vel = self.remote_vel.get(sysid, (0.0, 0.0, 0.0))
                self.gone_held[sysid] = (np.array(last[0]), np.array(last_vel), last[1])
        out = []
        for pos, vel, since in self.gone_held.values():
            out += coast_points_enu_m(pos, vel, t_s - since)
        return out


def coast_points_enu_m(pos_enu_m, vel_enu_mps, elapsed_s: float) -> list[np.ndarray]:
    """Where a vehicle last seen at ``pos_enu_m`` flying ``vel_enu_mps``, ``elapsed_s`` ago,
    may be from now on: on that velocity until its autopilot brakes it (``GONE_COAST_S``
    after the last command it had), then still. The stretch from here to there, a point
    every metre or so (ENU m)."""
    pos, vel = np.asarray(pos_enu_m, dtype=float), np.asarray(vel_enu_mps, dtype=float)
    start, stop = min(max(elapsed_s, 0.0), GONE_COAST_S), GONE_COAST_S
    length = float(np.linalg.norm(vel)) * (stop - start)
    count = max(2, int(length / COAST_SPACING_M) + 2)
    return [pos + vel * tau for tau in np.linspace(start, stop, count)]
