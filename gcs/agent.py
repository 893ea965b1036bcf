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
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gcs.mesh import AgentState
from gcs.sensing import Heard
from swarm_core import Goal, ObstacleSet, SwarmCommand, SwarmParams, agents_command


class Agent:
    """What one vehicle's controller keeps between steps."""

    def __init__(self, sysid: int, publish: Callable[[AgentState], None]) -> None:
        self.sysid = sysid
        self.publish = publish
        self._last: tuple[SwarmCommand, int] | None = None
        self.neighbours: frozenset[int] = frozenset()
        """The sysids the last command was computed from (before range and k-nearest)."""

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
        self, *, goal: Goal, params: SwarmParams, obstacles: ObstacleSet, heard: Heard
    ) -> None:
        self.goal, self.params, self.obstacles = goal, params, obstacles
        self.heard = heard
        self.agents: dict[int, Agent] = {}

    def add(self, sysid: int, publish: Callable[[AgentState], None]) -> Agent:
        self.heard.add_receiver(sysid)
        agent = self.agents[sysid] = Agent(sysid, publish)
        return agent

    def step(self, sysids: list[int], t_s: float, pos_enu_m) -> np.ndarray:
        """Commands (R, 3), ENU m/s, of agents ``sysids`` at mission time ``t_s``.

        ``pos_enu_m`` (R, 3) are the agents' own positions. Call :meth:`publish`
        with the same rows after sending the commands: an agent's own state does
        not enter its own command, so the mesh can wait until the vehicles have theirs.
        """
        pos = np.asarray(pos_enu_m, dtype=float).reshape(-1, 3)
        for sysid, p in zip(sysids, pos, strict=True):
            self.heard.set_own(sysid, p)
        senders, others, received = self.heard.received(sysids, t_s)
        command = agents_command(pos, others, received, self.goal, self.params, self.obstacles)
        for r, sysid in enumerate(sysids):
            agent = self.agents[sysid]
            agent.neighbours = frozenset(senders[r][received[r]].tolist())
            agent._last = (command, r)
        return command.vel_cmd_enu_mps

    def publish(self, sysids: list[int], t_s: float, pos_enu_m, vel_enu_mps) -> None:
        """Tell the mesh the agents' states (rows as in :meth:`step`)."""
        pos = np.asarray(pos_enu_m, dtype=float).reshape(-1, 3).tolist()
        vel = np.asarray(vel_enu_mps, dtype=float).reshape(-1, 3).tolist()
        for sysid, p, u in zip(sysids, pos, vel, strict=True):
            self.agents[sysid].publish(AgentState(sysid, t_s, tuple(p), tuple(u)))
