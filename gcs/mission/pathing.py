"""A path mission's reference in flight: begun once the swarm is up, replanned on a stall.

The reference (:class:`swarm_core.path.PathReference`) starts at the swarm's centre
when the mission starts flying, not when it is asked for: the vehicles are on the
ground then, and the path's first leg must start where they are. A follower (a
standalone ``swarm agent``) starts its own from where and when the central part
started its, as the mission record says. A swarm among obstacles that stands still far
from its goal (:class:`swarm_core.routing.StallWatch`) gets a path planned around them
from where it is, once. The mission's state machine calls these; they change no state.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from flightlog import foxglove as fx
from gcs.mission.states import Phase
from swarm_core.path import PathReference, max_path_speed_mps
from swarm_core.planner import PlanError
from swarm_core.routing import route

if TYPE_CHECKING:
    from gcs.mission.mission import SwarmMission

log = logging.getLogger("gcs.mission")


def begin_path(
    m: SwarmMission, start_enu_m: np.ndarray | None = None, elapsed_s: float = 0.0
) -> None:
    """Start ``m``'s path reference from the swarm's centre now (the central part), or
    from where and ``elapsed_s`` ago the central part started it (a follower)."""
    assert m.path is not None
    if start_enu_m is None:
        up = [
            x
            for x in m.members.values()
            if x.phase in (Phase.READY, Phase.FLYING) and not x.vehicle.lost
        ]
        pos = [m.frame.position_enu_m(x.vehicle) for x in up]
        here = [p for p in pos if p is not None]
        if not here:
            return  # no position yet: the next pass begins it
        start_enu_m = np.mean(here, axis=0)
    limit = max_path_speed_mps(m.params.saturation)
    m.reference = PathReference(start_enu_m, m.path, limit_mps=limit)
    m.path_start_s = m.clock_s - elapsed_s
    m.agents.path, m.agents.path_start_s = m.reference, m.path_start_s
    m.recording.begin_path(m.reference, m.path_start_s)
    if m.planned:
        m.recording.event(m.clock_s, fx.LOG_INFO, f"path planned: {m.planned}")
    log.info(
        "mission %s: path begun, %d legs, %.0f m, about %.0f s",
        m.mission_id,
        m.reference.legs,
        m.reference.length_m,
        m.reference.duration_s,
    )


def replan_if_stalled(m: SwarmMission, t: float, centre_enu_m: np.ndarray) -> None:
    """A swarm that stood still far from its goal among obstacles gets a path planned
    around them from where it is (once: a second stall is the planner's limit)."""
    if m.stall is None or (m.reference is not None and t - m.path_start_s < m.reference.duration_s):
        return
    why = m.stall.update(t, centre_enu_m, m.goal.position_enu_m)
    if why is None:
        return
    m.stall = None
    try:
        found = route(
            centre_enu_m,
            m.goal.position_enu_m,
            m.obstacles,
            m.params,
            n_agents=len(m.flying()),
            keep_in=m.keep_in,
            keep_out=m.keep_out,
            force=why,
        )
    except PlanError as e:
        m.recording.event(t, fx.LOG_WARNING, f"{why}; no path around: {e}")
        return
    if found is None:
        return
    m.recording.event(t, fx.LOG_WARNING, f"replanned: {found.reason}")
    log.warning("mission %s: replanned: %s", m.mission_id, found.reason)
    m.path, m.planned = found.path, ""
    m.reference = None
    begin_path(m)
    m.publish_mission()
