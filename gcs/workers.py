"""The ground station over several processes: what the central part and its workers share.

``swarm gcs --workers K`` flies one swarm from K processes: the central one
flies the first share of the links and runs the mission (its record on the
mesh, supervision, the log), and K - 1 workers (``swarm agent --worker I``)
fly the other shares as followers of that mission, exactly as standalone
agents do. They meet on the Zenoh mesh only: agent states, the mission
record, and here a liveliness token and a status per worker, so the central
part knows which workers live and when their vehicles are ready (it flies
only once every worker's are), and a worker that dies is seen at once.

Why the central part flies a share itself: a mission's state machine judges
its own vehicles first (readiness, arrival, divergence), and a central part
with none would need a second, remote-only copy of it. One process fewer
also leaves a core to the vehicles on a small machine.

A worker records its part of the mission's log (its vehicles' commands,
fixes and /mavlink/raw, its events) to a file of its own; the swarm-wide
topics are the central part's. ``swarm log merge`` makes them one file.
"""

from __future__ import annotations

import collections
import contextlib
import os
import threading
import time
from pathlib import Path

from flightlog.recorder import TOPIC_EVENTS, Recorder
from flightlog.telemetry import SwarmTelemetry
from gcs.errors import GcsError
from gcs.mavlink.links import expand, split_network
from gcs.mission.states import MissionState, Phase
from gcs.rawlog import RawLog

STATUS_PERIOD_S = 1.0
"""A worker's status goes out at least this often (and at every change of its phases)."""
LOOK_PERIOD_S = 0.1
"""How often a worker looks at its members' phases for a change to report."""
WHERE_PERIOD_S = 10.0
"""Where its vehicles are reached (a long list) goes with its status this often."""


class WorkerError(GcsError):
    """The swarm cannot be shared out over workers as asked; the message says why."""


def shard_links(urls: list[str], workers: int) -> list[list[str]]:
    """The links (one vehicle each) split into ``workers`` contiguous shares, the first
    the central part's; WorkerError when they cannot be.

    Only ``udpout`` links are shared out: one vehicle per link, so each process knows
    how many to wait for. A listening link (``udpin``) serves vehicles it learns of only
    as they speak, and stays whole in one process.
    """
    if workers < 1:
        raise WorkerError(f"--workers must be at least 1, got {workers}")
    links = [u for url in urls for u in expand(url)]
    listening = [u for u in links if split_network(u)[0].startswith("udpin:")]
    if workers > 1 and listening:
        raise WorkerError(
            f"--workers shares out udpout links (one vehicle each); {listening[0]} listens: "
            "give each vehicle its own udpout link, or fly it with one process"
        )
    if workers > len(links):
        raise WorkerError(f"{workers} workers for {len(links)} links: at least one link each")
    size, extra = divmod(len(links), workers)
    shares, start = [], 0
    for k in range(workers):
        end = start + size + (1 if k < extra else 0)
        shares.append(links[start:end])
        start = end
    return shares


class WorkerSink:
    """A worker's part of the mission's log: its vehicles' topics and its events.

    The swarm-wide topics (the mission record, poses, transforms, scene,
    metrics) are written by the central part alone: a worker's would hold
    only its share of the swarm, and two writers of one topic would take turns
    in every panel.
    """

    def __init__(self, recorder: Recorder, who: str) -> None:
        self.recorder = recorder
        self.who = who
        """Put before each of its events (``worker 2``), so the merged log says whose."""

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        if topic == TOPIC_EVENTS:
            message = {**message, "message": f"{self.who}: {message['message']}"}
        if topic.startswith("/vehicles/") or topic == TOPIC_EVENTS:
            self.recorder.write(topic, schema_name, log_time_ns, message)


def log_start_ns(record: dict) -> int:
    """Log time, ns, at which a follower made from the central part's ``record`` (just now)
    puts its mission time 0: the central part's log time of the clock it published, so
    every part of the log is on the central part's timeline (the vehicles' clocks run
    alike: a sped-up SITL stays one timeline). Wall time now if the central part does not
    record."""
    start, clock = record.get("log_start_ns"), record.get("clock_s")
    if isinstance(start, int) and isinstance(clock, int | float) and clock >= 0:
        return start + round(clock * 1e9)
    return time.time_ns()


def record_worker(
    stack: contextlib.ExitStack, gs, mission, path: str | Path, *, start_ns: int, who: str
):
    """Record a worker's part of ``mission`` to ``path`` (closed with ``stack``); its
    events read ``who: ...``.

    Its log time is ``start_ns`` plus mission time (:func:`log_start_ns`), for the
    telemetry and /mavlink/raw alike, as the central part stamps its own.
    """
    rec = stack.enter_context(Recorder.create(path))
    raw = RawLog(
        rec,
        time_ns=lambda: start_ns + round(mission.clock_s * 1e9),
        enabled=lambda: mission.telemetry is not None,
        on_failure=mission.recording_stopped,
        label=mission.mission_id,
    )
    gs.tap(raw.write)
    mission.telemetry = SwarmTelemetry(
        WorkerSink(rec, who),
        ids=sorted(m.vehicle.agent_id for m in mission.members.values()),
        params=mission.params,
        goal=mission.goal,
        obstacles=mission.obstacles,
        home=mission.home,
        start_ns=start_ns,
        name=mission.name,
        backend="mavlink",
        control_rate_hz=1.0 / mission.period_s,
    )
    return rec


def worker_status(index: int, ids: list[int], mission=None, *, vehicles=None) -> dict:
    """What worker ``index`` tells the central part: its mission, its vehicles' phases,
    and whether they are ready (every one still heard at altitude, or flying); with
    ``vehicles`` (records), where each is reached (``[url, sysid, autopilot]``), so the
    central part can brake them if this process dies."""
    status: dict = {"index": index, "pid": os.getpid(), "ids": list(ids)}
    if vehicles is not None:
        status["vehicles"] = [[v.link, v.sysid, v.autopilot] for v in vehicles]
    if mission is None:
        return {**status, "mission_id": None, "state": "waiting", "phases": {}, "ready": False}
    phases = [m.phase for m in mission.members.values()]
    present = [p for p in phases if p != Phase.LOST]
    ready = bool(present) and all(p in (Phase.READY, Phase.FLYING) for p in present)
    return {
        **status,
        "mission_id": mission.mission_id,
        "state": str(mission.state),
        "phases": dict(collections.Counter(str(p) for p in phases)),
        "ready": ready,
    }


class StatusBeat:
    """A worker's status on the mesh: once a second, and at once when it changes."""

    def __init__(self, mesh, index: int, ids: list[int], vehicles=()) -> None:
        self.mesh, self.index, self.ids = mesh, index, list(ids)
        self.vehicles = list(vehicles)
        """Its vehicles' records: where they are reached goes out now and then."""
        self._last: dict | None = None
        self._sent_s = -float("inf")
        self._where_s = -float("inf")
        self._looked_s = -float("inf")

    def waiting(self, now_s: float) -> None:
        """Before the mission is heard: say so once a second."""
        if now_s - self._sent_s >= STATUS_PERIOD_S:
            self._publish(worker_status(self.index, self.ids, vehicles=self.vehicles), now_s)

    def follow(self, mission) -> None:
        """Report ``mission`` at every change of its state (call :meth:`send` after each
        pass of its loop for its members' phases)."""
        mission.state_hooks.append(lambda state: self.send(mission))

    def send(self, mission, *, changed_only: bool = False) -> None:
        now_s = time.monotonic()
        if changed_only and now_s - self._looked_s < LOOK_PERIOD_S:
            return  # called every pass of the loop: look ten times a second
        self._looked_s = now_s
        status = worker_status(self.index, self.ids, mission)
        if changed_only and status == self._last and now_s - self._sent_s < STATUS_PERIOD_S:
            return
        self._last = status
        if now_s - self._where_s >= WHERE_PERIOD_S:  # a board that came late learns it too
            self._where_s = now_s
            status = worker_status(self.index, self.ids, mission, vehicles=self.vehicles)
        self._publish(status, now_s)

    def _publish(self, status: dict, now_s: float) -> None:
        self._sent_s = now_s
        self.mesh.publish_worker_status(self.index, status)


class WorkerBoard:
    """What the central part knows of its workers, from the mesh (written on its threads).

    ``expected`` is the worker indices the central part started. :meth:`ready` is the
    central mission's ``ready_elsewhere``: every worker alive and saying its vehicles
    are ready for this mission.
    """

    def __init__(self, mesh, expected: list[int], mission_id: str) -> None:
        self.expected = list(expected)
        self.mission_id = mission_id
        self._lock = threading.Lock()
        self.alive: dict[int, bool] = {}
        self.status: dict[int, dict] = {}
        self.vehicles: dict[int, list[tuple[str, int, int]]] = {}
        """Where each worker's vehicles are reached, kept from its statuses (and after it
        died: it is what the central part brakes them by)."""
        self.changes: collections.deque[tuple[int, bool]] = collections.deque()
        """(index, alive) as they came, for the central part to report."""
        self._subs = [mesh.on_workers(self._on_alive), mesh.on_worker_status(self._on_status)]
        self._mesh = mesh

    def _on_alive(self, index: int, alive: bool) -> None:
        with self._lock:
            if self.alive.get(index) != alive:
                self.changes.append((index, alive))
            self.alive[index] = alive
            if not alive:
                self.status.pop(index, None)  # a new process will say where it is

    def _on_status(self, index: int, status: dict) -> None:
        with self._lock:
            self.status[index] = status
            where = status.get("vehicles")
            if isinstance(where, list):
                self.vehicles[index] = [
                    (str(w[0]), int(w[1]), int(w[2]))
                    for w in where
                    if isinstance(w, list) and len(w) == 3
                ]

    def vehicles_of(self, index: int) -> list[tuple[str, int, int]]:
        """Where worker ``index``'s vehicles are reached (url, sysid, autopilot), as it said."""
        with self._lock:
            return list(self.vehicles.get(index, ()))

    def ready(self) -> bool:
        with self._lock:
            return all(
                self.alive.get(k)
                and self.status.get(k, {}).get("mission_id") == self.mission_id
                and self.status[k].get("ready") is True
                for k in self.expected
            )

    def pending_changes(self) -> list[tuple[int, bool]]:
        with self._lock:
            out = list(self.changes)
            self.changes.clear()
        return out

    def summary(self) -> dict[int, str]:
        """Each expected worker's state in a word (for the operator)."""
        with self._lock:
            out = {}
            for k in self.expected:
                if not self.alive.get(k):
                    out[k] = "down"
                else:
                    out[k] = str(self.status.get(k, {}).get("state", "up"))
            return out

    def close(self) -> None:
        for sub in self._subs:
            self._mesh.release(sub)
        self._subs = []


FLYING_STATES = (MissionState.PREPARING, MissionState.FLYING)
"""A worker that exits while the central mission is in one of these is started again."""


class ProcessStats:
    """What a benchmark measures of one ground-station process (``swarm agent --stats``):
    every command's wall time, latency and vehicle, and once a second its MAVLink counters
    and CPU time, saved at the end for the benchmark to cut to the stretch it measured.

    The wall clock is ``time.monotonic``, one clock for every process of a machine.
    """

    def __init__(self, gs, mission, recorder: Recorder | None = None) -> None:
        self.gs, self.mission, self.recorder = gs, mission, recorder
        mission.health.trace = []
        self.counters: list[tuple[float, int, int, float]] = []
        self._next_s = 0.0

    def sample(self) -> None:
        """(wall, packets received, packets missed, CPU s): call it from the loop."""
        now = time.monotonic()
        if now >= self._next_s:
            self._next_s = now + 1.0
            ids = {m.vehicle.key for m in self.mission.members.values()}
            own = [v for v in self.gs.vehicles if v.key in ids]
            received = sum(v.received for v in own)
            missed = sum(v.missed for v in own)
            self.counters.append((now, received, missed, time.process_time()))

    def save(self, path: str | Path) -> None:
        import numpy as np

        trace = np.array(self.mission.health.trace or [], dtype=float).reshape(-1, 3)
        counters = np.array(self.counters, dtype=float).reshape(-1, 4)
        written = -1
        if self.recorder is not None:
            self.recorder.flush()  # the packets still waiting for their batch are written
            written = self.recorder.messages_written
        np.savez(path, commands=trace, counters=counters, pid=os.getpid(), mcap_written=written)
