"""swarm_core: the swarm laws of the paper, pure and vectorised.

Aggregation (eq. 4-6), obstacle repulsion with real shapes (eq. 7), the normal
evasive term (eq. 8), sensing ranges (section V), variable gains (eq. 9-11)
and the outer loop on the swarm centre (eq. 18, 19, 15a), composed into one
velocity command per agent. numpy and scipy.spatial only: no I/O, clocks or
global state. Frame: ENU mission frame, metres and seconds.
"""

from swarm_core.controller import SwarmCommand, agent_command, agents_command, swarm_command
from swarm_core.errors import ParameterError, SwarmCoreError
from swarm_core.metrics import SwarmMetrics, swarm_metrics
from swarm_core.obstacles import Box, Cylinder, ObstacleSet, Sphere
from swarm_core.params import (
    PARAM_GROUPS,
    GainParams,
    Goal,
    ObstacleParams,
    PotentialParams,
    SafetyParams,
    SaturationParams,
    SensingParams,
    SwarmParams,
)
from swarm_core.state import SwarmState

__all__ = [
    "PARAM_GROUPS",
    "Box",
    "Cylinder",
    "GainParams",
    "Goal",
    "ObstacleParams",
    "ObstacleSet",
    "ParameterError",
    "PotentialParams",
    "SafetyParams",
    "SaturationParams",
    "SensingParams",
    "Sphere",
    "SwarmCommand",
    "SwarmCoreError",
    "SwarmMetrics",
    "SwarmParams",
    "SwarmState",
    "agent_command",
    "agents_command",
    "swarm_command",
    "swarm_metrics",
]
