"""A vehicle of the mission: its record, its agent, its mesh endpoint and its own sequence."""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

from gcs.agent import Agent
from gcs.mavlink.commands import PendingCommand
from gcs.mavlink.fleet import VehicleRecord
from gcs.mission.ports import EndpointPort
from gcs.mission.states import Phase


@dataclass(eq=False)
class Member:
    """One vehicle of the mission and where it is in its own sequence."""

    vehicle: VehicleRecord
    agent: Agent
    endpoint: EndpointPort
    phase: Phase = Phase.PREPARING
    pending: PendingCommand | None = None
    """The command in flight (preparation or landing), polled each pass."""
    pending_step: str = ""
    """Which preparation step ``pending`` is: mode, ground mode, arm, takeoff or handover."""
    mode_acked_s: float = 0.0
    """Ground-station time the control mode (GUIDED, OFFBOARD) was last accepted."""
    arm_acked_s: float = 0.0
    """Ground-station time the arming was accepted."""
    feeding: bool = False
    """It is fed a setpoint on every position report while not flying with the swarm: an
    autopilot that leaves its control mode when they stop (PX4 OFFBOARD), at hand-over or
    ready and waiting for the others."""
    feeding_since_s: float = 0.0
    """Ground-station time the feeding began."""
    handovers_refused: int = 0
    """Times the control mode was refused at hand-over (PX4: not enough setpoints yet)."""
    takeoff_acked_s: float = math.inf
    """When the take-off was accepted; a HEARTBEAT older than that says nothing about it."""
    restarts: int = 0
    """Times it fell back while taking off and was prepared again."""
    steps_done: set[str] = field(default_factory=set)
    last_step_vehicle_s: float = -math.inf
    """Vehicle time of the position its agent last stepped on, s."""
    track: collections.deque = field(default_factory=lambda: collections.deque(maxlen=400))
    """(mission time, position, command) of recent ticks: the divergence check's window."""
    rx_perf_s: float = 0.0
    """When the position its next step answers was found readable (perf_counter)."""

    def restart(self) -> None:
        """Prepare it again from the first step (back after a loss, or fell back)."""
        self.steps_done, self.takeoff_acked_s = set(), math.inf
        self.feeding = False


def retries_for(v: VehicleRecord) -> int:
    """Tries enough for a command and its ACK to get through 999 times in 1000 on this link.

    A round trip succeeds with about q^2 (q: the fraction of the vehicle's packets that
    arrive): 3 retries on a clean link, up to 30 on a bad one (50% loss each way: 24).
    """
    q = min(max(v.link_quality, 0.05), 1.0)
    p = q * q
    if p >= 0.999:
        return 3
    return int(min(30, max(3, math.ceil(math.log(0.001) / math.log(1.0 - p)) - 1)))
