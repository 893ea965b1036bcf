"""Swarm telemetry: what one control tick of the swarm becomes in the log.

:class:`SwarmTelemetry` turns the state and commands of a tick into the
topics of :mod:`flightlog.recorder` (poses, transforms, map fixes, the 3D scene,
metrics, per-vehicle commands) and notices events worth a line in
``/events``: mission start, a vehicle joining or losing the swarm, arrival,
and the end. The offline runner calls it now; the live ground station will
call it the same way. Heavy, view-only topics (scene, map fixes) are written
at a lower rate than the control loop; everything needed for review is
written every tick.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from flightlog import foxglove as fx
from flightlog.live import Tee, TopicSink
from flightlog.recorder import (
    TOPIC_EVENTS,
    TOPIC_METRICS,
    TOPIC_MISSION,
    TOPIC_POSES,
    TOPIC_SCENE,
    TOPIC_TF,
    topic_command,
    topic_fix,
)
from swarm_core import Goal, ObstacleSet, SwarmCommand, SwarmParams
from swarm_core.alarms import AlarmChange, SeparationAlarm
from swarm_core.codec import (
    dataclass_to_record,
    goal_to_record,
    obstacles_to_records,
    params_to_record,
    path_to_record,
)
from swarm_core.frames import enu_to_ned
from swarm_core.metrics import closest_pair, formation_error, min_separation, total_potential
from swarm_core.neighbours import range_pairs
from swarm_core.path import PathReference
from swarm_core.potential import pair_potential
from swarm_mavlink.geo import Home, enu_to_geodetic

PAIR_LIMIT = 32
"""Above this many vehicles, per-pair J_ij is left out of /swarm/metrics (N^2 numbers a tick)."""
ARRIVAL_M = 1.0
"""The centre within this distance of the goal counts as arrived, m."""


class SwarmTelemetry:
    """Writes the ticks of one mission into a sink: a :class:`~flightlog.recorder.Recorder`,
    or a :class:`~flightlog.live.Tee` of one and the live bus."""

    def __init__(
        self,
        recorder: TopicSink,
        *,
        ids,
        params: SwarmParams,
        goal: Goal,
        obstacles: ObstacleSet,
        home: Home,
        start_ns: int,
        name: str = "",
        description: str = "",
        source: str = "",
        backend: str = "",
        control_rate_hz: float = 20.0,
        view_rate_hz: float = 5.0,
        safety_m: float | None = None,
        path: PathReference | None = None,
    ) -> None:
        self._rec = recorder
        self.ids = np.asarray(ids).astype(int)
        self.params = params
        self.goal = goal
        self.obstacles = obstacles
        self.home = home
        self.start_ns = int(start_ns)
        self._view_period_s = 1.0 / view_rate_hz
        self._next_view_s = 0.0
        self._heard_before: dict[int, bool] | None = None
        self._present = set(self.ids.tolist())
        self._arrived = False
        self._alarm = (
            SeparationAlarm.for_params(params) if safety_m is None else SeparationAlarm(safety_m)
        )
        self.path = path
        """The path the swarm centre follows (None: A to B); begun at ``path_start_s``."""
        self.path_start_s = 0.0
        self._path_line: np.ndarray | None = None
        self._reference_enu_m: np.ndarray | None = None
        """Where the path's reference was at the last tick (metrics and scene share it)."""
        mission = {
            "timestamp": fx.stamp(self.start_ns),
            "name": name,
            "description": description,
            "source": source,
            "backend": backend,
            "control_rate_hz": float(control_rate_hz),
            "ids": self.ids,
            "home": dataclass_to_record(home),
            "goal": goal_to_record(goal),
            "params": params_to_record(params),
            "obstacles": obstacles_to_records(obstacles),
        }
        self._mission = mission
        if path is not None:
            self._path_line = path.polyline_enu_m()
            mission["path"] = path_record(path, 0.0)
        self._rec.write(TOPIC_MISSION, "swarm.Mission", self.start_ns, mission)
        self.event(
            0.0, fx.LOG_INFO, f"mission {name or 'unnamed'} started with {len(self.ids)} vehicles"
        )

    def begin_path(self, path: PathReference, t_s: float) -> None:
        """The swarm centre follows ``path`` from mission time ``t_s``: /swarm/mission is
        written again with it (a live mission learns where its path starts only when
        its vehicles are up), and /events says so."""
        self.path, self.path_start_s = path, float(t_s)
        self._path_line = path.polyline_enu_m()
        self._mission = {**self._mission, "path": path_record(path, t_s)}
        self._rec.write(TOPIC_MISSION, "swarm.Mission", self._t_ns(t_s), self._mission)
        self.event(
            t_s,
            fx.LOG_INFO,
            f"path begun: {path.legs} legs, {path.length_m:.0f} m, about "
            f"{path.duration_s:.0f} s at up to {path.spec.shaping.cruise_mps:g} m/s",
        )

    @property
    def safety_m(self) -> float:
        """Two vehicles closer than this raise a separation alarm in /events, m (by default
        :func:`swarm_core.alarms.separation_limit_m`)."""
        return self._alarm.limit_m

    @property
    def alarms(self) -> int:
        """Separation alarms raised so far (one per episode, not per tick)."""
        return self._alarm.count

    def live_only(self) -> bool:
        """Write on to the live sinks only, the recorder having failed; False (and nothing
        changed) when this telemetry has no live sinks."""
        sink = self._rec
        if isinstance(sink, Tee) and sink.live:
            self._rec = sink.live_only()
            return True
        return False

    def _t_ns(self, t_s: float) -> int:
        return self.start_ns + round(t_s * 1e9)

    def event(self, t_s: float, level: int, message: str) -> None:
        """One line in /events."""
        self._rec.write(
            TOPIC_EVENTS, "foxglove.Log", self._t_ns(t_s), fx.log(self._t_ns(t_s), level, message)
        )

    def tick(
        self,
        t_s: float,
        pos_enu_m: np.ndarray,
        vel_enu_mps: np.ndarray,
        quat_wxyz: np.ndarray,
        command: SwarmCommand,
        *,
        ids=None,
        loop: dict | None = None,
        law_cmd_enu_mps: np.ndarray | None = None,
        others=None,
    ) -> None:
        """Record one control tick: state, commands and metrics.

        ``others``, (ids, positions ENU m, velocities ENU m/s) of agents flown by another
        process (a worker, a ``swarm agent``) as heard on the mesh, are rows of the
        swarm-wide topics too (poses, transforms, scene, metrics, separation), so one
        writer draws and judges the whole swarm; their commands and fixes are written by
        the process that flies them, and their gain and neighbour count in /swarm/metrics
        are null.

        ``law_cmd_enu_mps`` (N, 3) is the swarm law's command before the safety
        filter, when one ran: each vehicle's command record then carries both, and
        /swarm/metrics says how many commands the filter changed and by how much.

        ``loop``, the control loop's health (rate kept, overruns, latency), goes
        into /swarm/metrics when given.

        Row i is ``ids[i]``; ``ids`` defaults to the mission's vehicles. A live
        mission passes the vehicles present: one missing from the roster gets a
        "left" event, a new one is added to the roster with a "joined" event,
        and readers place rows by the ``ids`` of the tick's /swarm/metrics.
        """
        t_ns = self._t_ns(t_s)
        rec = self._rec
        ids = self.ids if ids is None else np.asarray(ids).astype(int)
        own = len(ids)
        every_id, every_pos, every_quat = ids, np.asarray(pos_enu_m, dtype=float), quat_wxyz
        if others is not None and len(others[0]):
            every_id = np.concatenate([ids, np.asarray(others[0]).astype(int)])
            every_pos = np.vstack([every_pos, np.asarray(others[1], dtype=float).reshape(-1, 3)])
            identity = np.zeros((len(others[0]), 4))
            identity[:, 0] = 1.0  # attitude is not on the mesh
            every_quat = np.vstack([quat_wxyz, identity])
        self._roster(t_s, every_id)
        rec.write(
            TOPIC_POSES,
            "foxglove.PosesInFrame",
            t_ns,
            fx.poses_in_frame(t_ns, every_pos, every_quat),
        )
        rec.write(
            TOPIC_TF,
            "foxglove.FrameTransforms",
            t_ns,
            fx.frame_transforms(t_ns, every_id, every_pos, every_quat),
        )
        cmd = command.vel_cmd_enu_mps
        cmd_ned = enu_to_ned(cmd)
        stamp = fx.stamp(t_ns)
        law = cmd if law_cmd_enu_mps is None else np.asarray(law_cmd_enu_mps, dtype=float)
        for i, sysid in enumerate(ids):
            message = {
                "timestamp": stamp,
                "t_s": t_s,
                "sysid": int(sysid),
                "command_enu_mps": cmd[i],
                "command_ned_mps": cmd_ned[i],
                "outer_enu_mps": command.outer_enu_mps[i],
                "r_pot_enu_mps": command.r_pot_enu_mps[i],
                "k_pot": float(command.k_pot[i]),
                "obstacle_enu_mps": command.obstacle_enu_mps[i],
                "normal_enu_mps": command.normal_enu_mps[i],
                "velocity_enu_mps": vel_enu_mps[i],
                "n_neighbours": int(command.n_neighbours[i]),
            }
            if law_cmd_enu_mps is not None:
                message["law_enu_mps"] = law[i]
            rec.write(topic_command(sysid), "swarm.VelocityCommand", t_ns, message)
        safety = None
        if law_cmd_enu_mps is not None:
            change = np.linalg.norm(cmd - law, axis=1)
            changed = np.any(cmd != law, axis=1)
            safety = {
                "changed": int(changed.sum()),
                "max_change_mps": float(change.max()) if len(change) else 0.0,
                "mean_change_mps": float(change[changed].mean()) if changed.any() else 0.0,
            }
        links = self._metrics(t_s, t_ns, every_id, every_pos, command, loop, safety, own=own)
        if t_s + 1e-9 >= self._next_view_s:
            self._next_view_s = t_s + self._view_period_s
            every_cmd = np.zeros_like(every_pos)  # no arrow for a command computed elsewhere
            every_cmd[:own] = cmd
            rec.write(
                TOPIC_SCENE,
                "foxglove.SceneUpdate",
                t_ns,
                fx.scene_update(
                    t_ns,
                    every_pos,
                    every_cmd,
                    links,
                    self.obstacles.shapes,
                    self.goal.position_enu_m,
                    path_enu_m=self._path_line,
                    reference_enu_m=self._reference_enu_m,
                ),
            )
            lat, lon, alt = enu_to_geodetic(pos_enu_m, self.home)
            for i, sysid in enumerate(ids):
                rec.write(
                    topic_fix(sysid),
                    "foxglove.LocationFix",
                    t_ns,
                    fx.location_fix(t_ns, sysid, lat[i], lon[i], alt[i]),
                )
        self._events(t_s, ids, command)

    def _roster(self, t_s: float, ids: np.ndarray) -> None:
        """Events for vehicles that left or (re)joined the mission since the last tick."""
        now = set(ids.tolist())
        for sysid in ids.tolist():
            if sysid not in self._present:
                known = sysid in set(self.ids.tolist())
                if not known:
                    self.ids = np.append(self.ids, sysid)
                self.event(
                    t_s,
                    fx.LOG_INFO,
                    f"vehicle {sysid} {'is back in' if known else 'joined'} the mission",
                )
        for sysid in sorted(self._present - now):
            self.event(t_s, fx.LOG_WARNING, f"vehicle {sysid} left the mission (lost)")
        self._present = now

    def _metrics(
        self,
        t_s: float,
        t_ns: int,
        ids: np.ndarray,
        pos: np.ndarray,
        command: SwarmCommand,
        loop: dict | None = None,
        safety: dict | None = None,
        *,
        own: int | None = None,
    ) -> np.ndarray:
        """Write /swarm/metrics; return the row pairs within communication range.

        Rows from ``own`` on are agents flown elsewhere: no gain nor count of theirs here.
        """
        pot = self.params.potential
        n = pos.shape[0]
        comm = self.params.sensing.comm_range_m
        # Every pair (N^2 of them) only where it is used: as the links with an unlimited
        # range, or for the per-pair record of a small swarm.
        every_pair = None
        if comm is None or n <= PAIR_LIMIT:
            every_pair = np.stack(np.triu_indices(n, 1), axis=1)
        links = cast(np.ndarray, every_pair) if comm is None else range_pairs(pos, comm)
        d_links = np.linalg.norm(pos[links[:, 0]] - pos[links[:, 1]], axis=1)
        total = total_potential(d_links, n, pot)
        centre = pos.mean(axis=0)
        sep = min_separation(pos)
        err = float(formation_error(d_links, pot.delta_m))
        message = {
            "timestamp": fx.stamp(t_ns),
            "t_s": t_s,
            "ids": ids,
            "centre_enu_m": centre,
            "total_potential": total,
            "formation_error_m": err if math.isfinite(err) else None,
            "min_separation_m": sep if math.isfinite(sep) else None,
            "distance_to_goal_m": float(np.linalg.norm(centre - self.goal.position_enu_m)),
            "k_pot": command.k_pot,
            "n_neighbours": command.n_neighbours,
            "pairs_in_range": len(links),
        }
        if own is not None and own < n:
            message["k_pot"] = [
                *np.asarray(command.k_pot, dtype=float).tolist(),
                *[None] * (n - own),
            ]
            message["n_neighbours"] = [
                *np.asarray(command.n_neighbours).astype(int).tolist(),
                *[None] * (n - own),
            ]
        if n <= PAIR_LIMIT and every_pair is not None:
            d_all = np.linalg.norm(pos[every_pair[:, 0]] - pos[every_pair[:, 1]], axis=1)
            j = pair_potential(d_all, pot)
            if comm is not None:
                j = np.where(d_all <= comm, j, pot.out_of_range_potential)
            message["pair_potential"] = j
        if loop is not None:
            message["loop"] = loop
        if safety is not None:
            message["safety"] = safety
        done = True
        if self.path is not None:
            progress = self.path.progress(centre, t_s - self.path_start_s)
            done = progress.done
            self._reference_enu_m = self.path.goal_at(t_s - self.path_start_s).position_enu_m
            message["path"] = {
                "leg": progress.leg,
                "along_m": progress.along_m,
                "cross_track_m": progress.cross_track_m,
                "lag_m": progress.lag_m,
                "reference_enu_m": self._reference_enu_m,
            }
        self._rec.write(TOPIC_METRICS, "swarm.Metrics", t_ns, message)
        self._separation_alarm(t_s, ids, pos, sep)
        if message["distance_to_goal_m"] < ARRIVAL_M and done and not self._arrived:
            self._arrived = True
            self.event(
                t_s,
                fx.LOG_INFO,
                f"arrived: centre {message['distance_to_goal_m']:.2f} m from the goal",
            )
        return links

    def _separation_alarm(self, t_s: float, ids: np.ndarray, pos: np.ndarray, sep: float) -> None:
        """An ERROR event when two vehicles come closer than ``safety_m``, once per episode
        (:class:`~swarm_core.alarms.SeparationAlarm`), naming the pair and the distance."""
        change = self._alarm.update(sep)
        if change is AlarmChange.RAISED:
            pair = closest_pair(pos)
            assert pair is not None  # sep < limit: there are two vehicles at least
            i, j, _ = pair
            self.event(
                t_s,
                fx.LOG_ERROR,
                f"separation alarm: vehicles {ids[i]} and {ids[j]} are "
                f"{sep:.2f} m apart, closer than the safety distance {self.safety_m:.2f} m",
            )
        elif change is AlarmChange.CLEARED:
            self.event(t_s, fx.LOG_INFO, f"separation back above {self.safety_m:.2f} m")

    def _events(self, t_s: float, ids: np.ndarray, command: SwarmCommand) -> None:
        heard = {int(k): int(c) for k, c in zip(ids, command.n_neighbours, strict=True)}
        before = self._heard_before
        if before is not None:
            for sysid, count in heard.items():
                if count and not before.get(sysid, False):
                    self.event(
                        t_s, fx.LOG_INFO, f"vehicle {sysid} joined the swarm (hears {count})"
                    )
                elif not count and before.get(sysid, False):
                    self.event(t_s, fx.LOG_WARNING, f"vehicle {sysid} lost contact with the swarm")
        else:
            for sysid, count in heard.items():
                if not count:
                    self.event(
                        t_s, fx.LOG_INFO, f"vehicle {sysid} starts out of range of the others"
                    )
        self._heard_before = {k: bool(c) for k, c in heard.items()}

    def finish(self, t_s: float, *, aborted: str | None = None) -> None:
        """The last line: how the mission ended."""
        if aborted:
            self.event(t_s, fx.LOG_ERROR, f"aborted at {t_s:.2f} s: {aborted}")
        else:
            self.event(t_s, fx.LOG_INFO, f"mission finished at {t_s:.2f} s")


def path_record(path: PathReference, start_s: float) -> dict:
    """The path in /swarm/mission: as asked (waypoints, shaping), where and when it began,
    and the rounded line it flies (thinned to about 2 m), so a review can draw it."""
    return {
        **path_to_record(path.spec),
        "start_enu_m": path.start_enu_m,
        "start_s": float(start_s),
        "length_m": path.length_m,
        "duration_s": path.duration_s,
        "polyline_enu_m": path.polyline_enu_m(),
    }
