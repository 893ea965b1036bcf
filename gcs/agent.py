"""The agents of one process: each vehicle's swarm controller, stepped together.

This is the decentralised half of the paper's mixed scheme. An agent is
stepped when its own vehicle reports a new position: it publishes its state
on the mesh, then computes its command from that position and the states it
heard (:class:`gcs.sensing.Heard`: range, loss and latency applied on
receipt). It has no other source: it never reads another vehicle's record
from the fleet registry. The agents due at the same moment are computed in
one call of :func:`swarm_core.agents_command`, each row from its own received
set, which gives exactly what one call per agent would, at a fraction of the
cost.

A late loop. Each agent measures how long its commands are really held: the
mission time between its steps (the last ``HOLD_SAMPLES``) and the age of the
report each answers (``report_age_s``, given by the loop). The safety filter
plans over that hold, and the speed governor (:mod:`swarm_core.governor`) caps
the law's speed to what one command may fly inside the margin; below its floor
every vehicle is braked until the loop keeps up again (:attr:`Agents.governor`).
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Callable

import numpy as np

from gcs.mesh import AgentState
from gcs.sensing import Heard
from swarm_core import Goal, ObstacleSet, SwarmCommand, SwarmParams, agents_command
from swarm_core.barriers import Walls
from swarm_core.governor import BRAKE_BELOW, cap_speed, govern, hold_bound_s, still_braking
from swarm_core.path import PathReference
from swarm_core.safety import SafetyResult, filter_agents

HOLD_SAMPLES = 5
"""Intervals between an agent's steps (and report ages) its hold bound is taken over."""
HOLD_SLACK_S = 0.002
"""An interval at most this much over the period is punctual (stamps are whole ms)."""
HOLD_RESET_S = 3.0
"""An interval longer than this is no hold: the autopilot brakes on its own by then
(ArduCopter's GUID_TIMEOUT), or the agent was not flying; its samples start afresh."""


@dataclasses.dataclass(frozen=True, slots=True)
class GovernorState:
    """The speed governor over the agents stepped last (see :mod:`swarm_core.governor`)."""

    braking: bool = False
    """Every vehicle is braked and held: the loop's commands come too seldom to steer."""
    reason: str = ""
    """Why, when braking (for the event and the operator)."""
    rate_ratio: float = 1.0
    """Achieved command rate over the nominal, median over the agents stepped."""
    hold_max_s: float = 0.0
    """Longest hold planned over at the last step, s."""
    speed_scale: float = 1.0
    """Smallest speed cap over the full limit at the last step (1: not slowed)."""


class Agent:
    """What one vehicle's controller keeps between steps."""

    def __init__(self, sysid: int, publish: Callable[[AgentState], None]) -> None:
        self.sysid = sysid
        self.publish = publish
        self._last: tuple[SwarmCommand, int] | None = None
        self._law: np.ndarray | None = None
        self.centre_enu_m = np.full(3, np.nan)
        """The agent's estimate of the swarm centre (the lattice law's consensus state)."""
        self.pos_prev_enu_m = np.full(3, np.nan)
        """Its position when it made that estimate (NaN: none yet, start afresh)."""
        self.neighbours: frozenset[int] = frozenset()
        """The sysids the last command was computed from (before range and k-nearest)."""
        self.last_step_s = math.nan
        """Mission time of its last step, s (NaN: none yet)."""
        self.intervals_s: collections.deque[float] = collections.deque(maxlen=HOLD_SAMPLES)
        """Mission time between its last steps, s (its commands' holds)."""
        self.ages_s: collections.deque[float] = collections.deque(maxlen=HOLD_SAMPLES)
        """Ages of the reports its last steps answered, s."""
        self.hold_s = math.nan
        """The hold its last command was planned over, s."""

    def measure(self, t_s: float, age_s: float, dt_s: float) -> float:
        """Fold in a step at mission time ``t_s`` answering a report ``age_s`` old; returns
        the hold its command is to be planned over, s (:func:`hold_bound_s`)."""
        since = t_s - self.last_step_s
        if not (0.0 <= since <= HOLD_RESET_S):  # the first step, a reboot, a long pause
            self.intervals_s.clear()
            self.ages_s.clear()
        elif since > 0.0:
            self.intervals_s.append(since)
        self.last_step_s = t_s
        self.ages_s.append(age_s)
        late = [x for x in self.intervals_s if x > dt_s + HOLD_SLACK_S]
        self.hold_s = hold_bound_s(late, dt_s, max(self.ages_s))
        return self.hold_s

    @property
    def law_command(self) -> np.ndarray | None:
        """The swarm law's last command before the safety filter, (1, 3) ENU m/s."""
        return self._law

    @property
    def command(self) -> SwarmCommand | None:
        """The last command computed, with its parts (one row); None before the first step."""
        if self._last is None:
            return None
        batch, r = self._last
        return SwarmCommand(
            **{name: getattr(batch, name)[r : r + 1] for name in SwarmCommand.__slots__}
        )


class Agents:
    """The agents of this process, sharing one :class:`Heard` (one row each)."""

    def __init__(
        self,
        *,
        goal: Goal,
        params: SwarmParams,
        obstacles: ObstacleSet,
        heard: Heard,
        dt_s: float = 0.1,
    ) -> None:
        self.goal, self.params, self.obstacles = goal, params, obstacles
        self.path: PathReference | None = None
        """A path mission's reference (None: the fixed ``goal``), begun at ``path_start_s``."""
        self.path_start_s = 0.0
        self.walls_of: Callable[[np.ndarray], Walls] | None = None
        """The fence's walls near given positions (R, 3), for the safety filter to keep the
        agents inside (None: no fence in the filter)."""
        self.heard = heard
        self.dt_s = dt_s
        """The control period a command is held for, s (what the safety filter plans over)."""
        self.agents: dict[int, Agent] = {}
        self.publish_many: Callable[[list[AgentState]], None] | None = None
        """Publish several agents' states in one sample (the mesh's ``publish_states``);
        None: each agent's own publisher, one sample each."""
        self.last_safety: SafetyResult | None = None
        """What the safety filter did at the last step (None with the filter off)."""
        self.governor = GovernorState()
        """The speed governor at the last step: ``braking`` says every vehicle is braked
        (their commands zero, then filtered) until the loop keeps up again."""

    def add(self, sysid: int, publish: Callable[[AgentState], None]) -> Agent:
        self.heard.add_receiver(sysid)
        agent = self.agents[sysid] = Agent(sysid, publish)
        return agent

    def step(
        self,
        sysids: list[int],
        t_s: float,
        pos_enu_m,
        vel_enu_mps=None,
        sigma_m=None,
        report_age_s=None,
    ) -> np.ndarray:
        """Commands (R, 3), ENU m/s, of agents ``sysids`` at mission time ``t_s``.

        ``pos_enu_m`` and ``vel_enu_mps`` (R, 3) are the agents' own positions and
        velocities (the velocities only matter to the safety filter; None is at rest),
        ``sigma_m`` (R,) the position uncertainty each vehicle reports (one sigma, m): the
        filter widens its limits by it, and by as much for each neighbour (the mesh does
        not carry theirs; a fleet flies alike receivers).
        The law's commands pass through the safety filter (params.safety), which
        sees every neighbour heard with the age of its state, whatever the law's
        range and k-nearest keep. Call :meth:`publish` with the same rows after
        sending the commands: an agent's own state does not enter its own command,
        so the mesh can wait until the vehicles have theirs.
        """
        pos = np.asarray(pos_enu_m, dtype=float).reshape(-1, 3)
        vel = np.zeros_like(pos) if vel_enu_mps is None else np.asarray(vel_enu_mps, float)
        vel = vel.reshape(-1, 3)
        sigma = np.zeros(len(pos)) if sigma_m is None else np.asarray(sigma_m, dtype=float)
        for sysid, p in zip(sysids, pos, strict=True):
            self.heard.set_own(sysid, p)
        heard = self.heard.received_states(sysids, t_s)
        senders, received = heard.senders, heard.mask
        agents = [self.agents[sysid] for sysid in sysids]
        consensus = (
            self._consensus(agents, pos, heard, t_s)
            if self.params.potential.law == "lattice"
            else {}  # the paper's law has no consensus state: skip the work
        )
        goal = self.goal_at(t_s)
        command = agents_command(
            pos, heard.pos_enu_m, received, goal, self.params, self.obstacles, **consensus
        )
        age = np.zeros(len(pos)) if report_age_s is None else np.asarray(report_age_s, float)
        age = np.broadcast_to(np.maximum(np.nan_to_num(age), 0.0), (len(pos),))
        hold = np.array([a.measure(t_s, x, self.dt_s) for a, x in zip(agents, age, strict=True)])
        late = bool(np.any(hold > self.dt_s) or np.any(age > 0.0))
        law = self._govern(command.vel_cmd_enu_mps, hold)
        command = dataclasses.replace(command, vel_cmd_enu_mps=law)
        self.last_safety = None
        if self.params.safety.enabled:
            held = {}
            if late:  # a punctual loop passes none of these: the filter as it always was
                held = {
                    "hold_s": hold,
                    "others_hold_s": self._others_hold(senders, received, hold),
                    "own_age_s": age,
                }
            self.last_safety = filter_agents(
                pos,
                vel,
                law,
                heard.pos_enu_m,
                np.where(received[..., None], heard.vel_enu_mps, 0.0),
                # Clocks may differ; a late loop's mission clock lags by the report's age.
                np.where(received, np.maximum(heard.age_s, 0.0) + age[:, None], 0.0),
                received,
                dt_s=self.dt_s,
                params=self.params.safety,
                obstacles=self.obstacles,
                own_sigma_m=sigma,
                others_sigma_m=np.broadcast_to(sigma[:, None], received.shape),
                walls=None if self.walls_of is None else self.walls_of(pos),
                **held,
            )
            command = dataclasses.replace(command, vel_cmd_enu_mps=self.last_safety.vel_cmd_enu_mps)
        lattice = self.params.potential.law == "lattice"
        for r, agent in enumerate(agents):
            agent.neighbours = frozenset(senders[r][received[r]].tolist())
            agent._last = (command, r)
            agent._law = law[r : r + 1]
            if lattice:
                agent.centre_enu_m = command.centre_enu_m[r].copy()
                agent.pos_prev_enu_m = pos[r].copy()
        return command.vel_cmd_enu_mps

    def _govern(self, law: np.ndarray, hold: np.ndarray) -> np.ndarray:
        """The law's commands under the speed governor (unchanged while nothing is late)."""
        sat = self.params.saturation.total_max_mps
        vmax = self.params.safety.max_speed_mps if sat is None else sat
        gov = govern(hold, dt_s=self.dt_s, speed_max_mps=vmax)
        ratio = float(np.median(gov.rate_ratio))
        braking = still_braking(self.governor.braking, ratio)
        reason = ""
        if braking:
            reason = (
                f"commands at {100 * ratio:.0f}% of {1 / self.dt_s:g} Hz, held up to "
                f"{1e3 * float(hold.max()):.0f} ms (floor {100 * BRAKE_BELOW:.0f}%): every "
                "vehicle braked until the loop keeps up again"
            )
        self.governor = GovernorState(
            braking=braking,
            reason=reason,
            rate_ratio=ratio,
            hold_max_s=float(hold.max()),
            speed_scale=float(gov.speed_cap_mps.min()) / vmax,
        )
        if braking or gov.brake.any():
            stop = np.full(len(law), braking) | gov.brake
            law = np.where(stop[:, None], 0.0, law)
        slow = hold > self.dt_s
        if slow.any():
            law = np.where(slow[:, None], cap_speed(law, gov.speed_cap_mps), law)
        return law

    def _others_hold(self, senders: np.ndarray, received: np.ndarray, hold: np.ndarray):
        """Each neighbour's hold (R, K): this process's agents' own, measured; an agent
        elsewhere is taken to be held as long as the one hearing it (a fleet flies alike)."""
        known = {sysid: a.hold_s for sysid, a in self.agents.items() if math.isfinite(a.hold_s)}
        out = np.broadcast_to(hold[:, None], received.shape).copy()
        for (r, k), sysid in np.ndenumerate(senders):
            if received[r, k] and int(sysid) in known:
                out[r, k] = max(known[int(sysid)], self.dt_s)
        return out

    def goal_at(self, t_s: float) -> Goal:
        """What the outer loop steers to at mission time ``t_s``: the path's reference, or
        the fixed goal."""
        if self.path is None:
            return self.goal
        return self.path.goal_at(t_s - self.path_start_s)

    def _consensus(self, agents: list[Agent], pos: np.ndarray, heard, t_s: float) -> dict:
        """The lattice law's consensus inputs for agents_command, brought to ``t_s``.

        The consensus adds each agent's own motion since its last step to the mean of
        the estimates; a neighbour's estimate is brought to now by its velocity times its
        age (or a 100 ms mesh makes every estimate lag a period's flight), so it is
        handed over less that motion, which the update adds back. The age is taken
        against the state's own stamp: one process's agents share the mission clock, so
        it is exact for them, where the delivery-based age misses the wait in the inbox,
        an error the consensus would add up every step.
        """
        received = heard.mask
        pos_prev = np.array([a.pos_prev_enu_m for a in agents])
        moved = np.where(np.isfinite(pos_prev), pos - pos_prev, 0.0)
        stamp = np.where(received, heard.stamp_s, t_s)
        since = np.clip(t_s - stamp, 0.0, self.heard.model.stale_s)
        others = heard.centre_enu_m + heard.vel_enu_mps * since[..., None] - moved[:, None, :]
        return {
            "own_centre_prev_enu_m": np.array([a.centre_enu_m for a in agents]),
            "own_pos_prev_enu_m": pos_prev,
            "others_centre_enu_m": np.where(received[..., None], others, np.nan),
        }

    def publish(self, sysids: list[int], t_s: float, pos_enu_m, vel_enu_mps) -> None:
        """Tell the mesh the agents' states (rows as in :meth:`step`)."""
        pos = np.asarray(pos_enu_m, dtype=float).reshape(-1, 3).tolist()
        vel = np.asarray(vel_enu_mps, dtype=float).reshape(-1, 3).tolist()
        states = []
        for sysid, p, u in zip(sysids, pos, vel, strict=True):
            agent = self.agents[sysid]
            c = tuple(agent.centre_enu_m.tolist())
            states.append(AgentState(sysid, t_s, tuple(p), tuple(u), c))
        if self.publish_many is not None:
            self.publish_many(states)
        else:
            for state in states:
                self.agents[state.sysid].publish(state)
