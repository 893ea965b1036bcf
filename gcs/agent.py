"""One vehicle's swarm controller: its own state from its vehicle, the others' from the mesh.

This is the decentralised half of the paper's mixed scheme. An agent is
stepped when its own vehicle reports a new position: it publishes its state
on the mesh, then computes its command with :func:`swarm_core.agent_command`
from that position and the states it heard (:class:`gcs.sensing.Heard`,
range, loss and latency applied on receipt). It has no other source: it
never reads another vehicle's record from the fleet registry.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gcs.mesh import AgentState
from gcs.sensing import Heard
from swarm_core import Goal, ObstacleSet, SwarmCommand, SwarmParams, agent_command


class Agent:
    """The controller of vehicle ``sysid``."""

    def __init__(
        self,
        sysid: int,
        *,
        goal: Goal,
        params: SwarmParams,
        obstacles: ObstacleSet,
        heard: Heard,
        publish: Callable[[AgentState], None],
    ) -> None:
        self.sysid = sysid
        self.goal, self.params, self.obstacles = goal, params, obstacles
        self.heard = heard
        self.publish = publish
        heard.add_receiver(sysid)
        self.command: SwarmCommand | None = None
        """The last command computed (one row)."""
        self.neighbours: frozenset[int] = frozenset()
        """The sysids the last command was computed from (before range and k-nearest)."""

    def step(self, t_s: float, pos_enu_m: np.ndarray, vel_enu_mps: np.ndarray) -> np.ndarray:
        """Publish the own state at mission time ``t_s``; return the velocity command, ENU m/s."""
        self.heard.set_own(self.sysid, pos_enu_m)
        self.publish(
            AgentState(
                self.sysid,
                t_s,
                (float(pos_enu_m[0]), float(pos_enu_m[1]), float(pos_enu_m[2])),
                (float(vel_enu_mps[0]), float(vel_enu_mps[1]), float(vel_enu_mps[2])),
            )
        )
        ids, others = self.heard.neighbours(self.sysid, t_s)
        self.neighbours = frozenset(ids.tolist())
        self.command = agent_command(pos_enu_m, others, self.goal, self.params, self.obstacles)
        return self.command.vel_cmd_enu_mps[0]
