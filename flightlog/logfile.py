"""Reading our MCAP logs back: the run as arrays, its mission, its events; and recovery.

:func:`read_run` rebuilds a :class:`~flightlog.trajectory.Trajectory` from the
recorded topics (positions from ``/swarm/poses``, velocities, commands and
their parts from ``/vehicles/<sysid>/command``) together with the mission
record, so every review tool works the same on offline and live runs.

:func:`recover` copies every message of every complete chunk of a truncated
file (a killed recorder) into a new, finished file. It walks the records
with mcap's stream reader, which needs no summary, and stops at the first
record that is cut short or fails its CRC.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import orjson
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from flightlog.errors import LogFileError
from flightlog.recorder import TOPIC_EVENTS, TOPIC_METRICS, TOPIC_MISSION, TOPIC_POSES, topic_fix
from flightlog.trajectory import Trajectory, blank_series
from swarm_core import Goal, ObstacleSet, SwarmParams
from swarm_core.codec import (
    RecordError,
    dataclass_from_record,
    goal_from_record,
    obstacles_from_records,
    params_from_record,
)
from swarm_mavlink.geo import Home

MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The eight bytes every MCAP file starts with (the specification's magic)."""
_COMMAND_SERIES = {
    "velocity_enu_mps": "vel_enu_mps",
    "command_enu_mps": "cmd_enu_mps",
    "outer_enu_mps": "outer_enu_mps",
    "r_pot_enu_mps": "r_pot_enu_mps",
    "obstacle_enu_mps": "obstacle_enu_mps",
    "normal_enu_mps": "normal_enu_mps",
    "k_pot": "k_pot",
    "n_neighbours": "n_neighbours",
}
"""A swarm.VelocityCommand record's keys and the Trajectory series each one fills."""


@dataclass(frozen=True, slots=True)
class TopicStats:
    """How much of one topic a file holds."""

    schema: str
    """Schema name, e.g. ``foxglove.PosesInFrame``."""
    count: int
    """Messages."""
    first_ns: int
    """Log time of the first message, ns."""
    last_ns: int
    """Log time of the last message, ns."""

    @property
    def rate_hz(self) -> float:
        """Mean message rate, Hz (0 for a single message)."""
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass(frozen=True, slots=True, eq=False)
class RunLog:
    """A recorded run, read back."""

    path: Path
    """The file."""
    mission: dict
    """The swarm.Mission record as last written (a path mission writes it again at its start)."""
    params: SwarmParams
    """Swarm parameters of the run."""
    goal: Goal
    """Goal of the run."""
    obstacles: ObstacleSet
    """Obstacles of the run."""
    home: Home
    """Origin of the mission frame."""
    trajectory: Trajectory
    """Positions, velocities and commands per tick."""
    start_ns: int
    """Log time of mission time 0, ns."""
    events: list[tuple[float, int, str]] = field(default_factory=list)
    """(mission time s, foxglove log level, text) from /events."""
    topics: dict[str, TopicStats] = field(default_factory=dict)
    """Per-topic counts and times."""
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    """/swarm/metrics as arrays: t_s, total_potential, formation_error_m, ... (NaN for null)."""
    fixes: dict[int, np.ndarray] = field(default_factory=dict)
    """Per sysid, the map fixes as rows (t_s, latitude deg, longitude deg, altitude m)."""


def _open(path: Path):
    try:
        return Path(path).open("rb")
    except OSError as e:
        raise LogFileError(f"cannot read {path}: {e.strerror or e}") from e


def read_run(path: Path | str) -> RunLog:
    """Read a log written by the recorder; LogFileError if it is truncated or not ours."""
    path = Path(path)
    with _open(path) as f:
        try:
            reader = make_reader(f)
            summary = reader.get_summary()
            messages = list(reader.iter_messages(log_time_order=True))
        except Exception as e:  # mcap raises many types on damaged data (struct.error, ...)
            raise LogFileError(
                f"{path}: cannot read as a finished MCAP file ({e}); if the recorder was killed, "
                f"run 'swarm log recover {path} OUT' first"
            ) from e
    if summary is None:
        raise LogFileError(f"{path}: the file has no summary; run 'swarm log recover' first")
    topics: dict[str, list] = {}
    stats: dict[str, list] = {}
    for schema, channel, message in messages:
        topics.setdefault(channel.topic, []).append(message)
        s = stats.setdefault(channel.topic, [schema.name if schema else "", 0, message.log_time, 0])
        s[1] += 1
        s[3] = message.log_time
    if TOPIC_MISSION not in topics:
        raise LogFileError(f"{path}: no {TOPIC_MISSION} record: not a swarm-gcs log")
    # The first record starts the mission's clock; a later one (a live path begun once the
    # vehicles were up, a replan) says more of what was flown: the latest is the mission.
    mission = orjson.loads(topics[TOPIC_MISSION][-1].data)
    start_ns = topics[TOPIC_MISSION][0].log_time
    rows_of = _rows(topics.get(TOPIC_METRICS, []))
    roster = list(dict.fromkeys([*mission["ids"], *(i for r in rows_of.values() for i in r)]))
    ids = np.asarray(roster, dtype=int)
    trajectory = _trajectory(topics, ids, rows_of, start_ns, path)
    events = [
        ((m.log_time - start_ns) / 1e9, d["level"], d["message"])
        for m in topics.get(TOPIC_EVENTS, [])
        for d in (orjson.loads(m.data),)
    ]
    try:
        params = params_from_record(mission["params"])
        goal = goal_from_record(mission["goal"])
        obstacles = obstacles_from_records(mission["obstacles"])
        home = dataclass_from_record(Home, mission["home"], "home")
    except RecordError as e:
        raise LogFileError(f"{path}: {TOPIC_MISSION} record: {e}") from e
    return RunLog(
        path=path,
        mission=mission,
        params=params,
        goal=goal,
        obstacles=obstacles,
        home=home,
        trajectory=trajectory,
        start_ns=start_ns,
        events=events,
        topics={k: TopicStats(*v) for k, v in sorted(stats.items())},
        metrics=_metrics(topics.get(TOPIC_METRICS, [])),
        fixes={int(sysid): _fixes(topics.get(topic_fix(sysid), []), start_ns) for sysid in ids},
    )


def _fixes(messages: list, start_ns: int) -> np.ndarray:
    rows = []
    for m in messages:
        d = orjson.loads(m.data)
        rows.append(((m.log_time - start_ns) / 1e9, d["latitude"], d["longitude"], d["altitude"]))
    return np.array(rows, dtype=float).reshape(-1, 4)


def _rows(metrics: list) -> dict[int, list[int]]:
    """Per log time, the sysids of that tick's rows (a live mission's roster changes)."""
    return {m.log_time: orjson.loads(m.data)["ids"] for m in metrics}


def _trajectory(
    topics: dict, ids: np.ndarray, rows_of: dict, start_ns: int, path: Path
) -> Trajectory:
    """The run as (T, N) arrays over the whole roster ``ids``, NaN where a vehicle was absent."""
    poses = topics.get(TOPIC_POSES, [])  # none: the mission ended before it flew
    times = np.array([m.log_time for m in poses], dtype=np.int64)
    row_of = {t: k for k, t in enumerate(times.tolist())}
    t_count, n = len(poses), len(ids)
    series = blank_series(t_count, n, np.nan)
    pos = series["pos_enu_m"]
    quat = np.full((t_count, n, 4), np.nan)
    column = {int(sysid): i for i, sysid in enumerate(ids)}
    everyone = list(range(n))
    for k, m in enumerate(poses):
        d = orjson.loads(m.data)
        tick_ids = rows_of.get(m.log_time)
        cols = everyone if tick_ids is None else [column[int(x)] for x in tick_ids]
        if len(cols) != len(d["poses"]):
            raise LogFileError(
                f"{path}: /swarm/poses at {m.log_time} has {len(d['poses'])} poses "
                f"for {len(cols)} vehicles"
            )
        for i, p in zip(cols, d["poses"], strict=True):
            pos[k, i] = (p["position"]["x"], p["position"]["y"], p["position"]["z"])
            o = p["orientation"]
            quat[k, i] = (o["w"], o["x"], o["y"], o["z"])
    law = np.full((t_count, n, 3), np.nan)
    filtered = False  # logs from before the safety filter carry no law_enu_mps
    for i, sysid in enumerate(ids):
        for m in topics.get(f"/vehicles/{sysid}/command", []):
            row = row_of.get(m.log_time)
            if row is None:
                continue
            d = orjson.loads(m.data)
            for key, name in _COMMAND_SERIES.items():
                series[name][row, i] = d[key]
            if "law_enu_mps" in d:
                law[row, i] = d["law_enu_mps"]
                filtered = True
    return Trajectory(
        ids=ids,
        t_s=(times - start_ns) / 1e9,
        **series,
        law_cmd_enu_mps=law if filtered else None,
    )


def _metrics(messages: list) -> dict[str, np.ndarray]:
    if not messages:
        return {}
    rows = [orjson.loads(m.data) for m in messages]
    out = {}
    for key in (
        "t_s",
        "total_potential",
        "formation_error_m",
        "min_separation_m",
        "distance_to_goal_m",
    ):
        out[key] = np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)
    out["centre_enu_m"] = np.array([r["centre_enu_m"] for r in rows], dtype=float)
    if any("safety" in r for r in rows):
        for key in ("changed", "max_change_mps", "mean_change_mps"):
            out[f"safety_{key}"] = np.array(
                [r["safety"][key] if "safety" in r else np.nan for r in rows], dtype=float
            )
    if any("path" in r for r in rows):  # a path mission's progress, tick by tick
        for key in ("leg", "along_m", "cross_track_m", "lag_m"):
            out[f"path_{key}"] = np.array(
                [r["path"][key] if "path" in r else np.nan for r in rows], dtype=float
            )
    if all("pair_potential" in r for r in rows) and len({len(r["ids"]) for r in rows}) == 1:
        out["pair_potential"] = np.array([r["pair_potential"] for r in rows], dtype=float)
    return out


@dataclass(frozen=True, slots=True)
class RecoveryReport:
    """What :func:`recover` found."""

    messages: int
    """Messages copied."""
    complete: bool
    """True when the input was a finished file (nothing was lost)."""
    stopped_at: str
    """Why reading stopped: 'end of file' or the error at the damaged record."""


def recover(src: Path | str, dst: Path | str) -> RecoveryReport:
    """Copy every readable message of ``src`` into a new finished file ``dst``.

    ``dst`` is written to a temporary name and renamed at the end, so a failed
    recovery leaves nothing half-written; ``src`` is never modified.
    """
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise LogFileError("recover writes a new file: OUT must differ from IN")
    with _open(src) as f:
        if f.read(8) != MCAP_MAGIC:
            raise LogFileError(f"{src}: not an MCAP file (no MCAP magic at the start)")
    if not dst.parent.is_dir():
        raise LogFileError(f"cannot write {dst}: {dst.parent} is not a directory")
    tmp = dst.with_name(dst.name + ".part")
    copied = 0
    complete = False
    stopped = "end of file"
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    with _open(src) as f_in, tmp.open("wb") as f_out:
        writer = Writer(f_out, compression=CompressionType.ZSTD)
        writer.start(profile="", library="swarm-gcs recover")
        try:
            for record in StreamReader(f_in, validate_crcs=True).records:
                if isinstance(record, Schema):
                    if record.id not in schemas:
                        schemas[record.id] = writer.register_schema(
                            name=record.name, encoding=record.encoding, data=record.data
                        )
                elif isinstance(record, Channel):
                    if record.id not in channels:
                        channels[record.id] = writer.register_channel(
                            topic=record.topic,
                            message_encoding=record.message_encoding,
                            schema_id=schemas.get(record.schema_id, 0),
                            metadata=dict(record.metadata),
                        )
                elif isinstance(record, Message) and record.channel_id in channels:
                    writer.add_message(
                        channel_id=channels[record.channel_id],
                        log_time=record.log_time,
                        publish_time=record.publish_time,
                        data=record.data,
                        sequence=record.sequence,
                    )
                    copied += 1
                elif type(record).__name__ == "Footer":
                    complete = True
        except Exception as e:  # the cut or damaged tail; mcap raises many types there
            stopped = f"{type(e).__name__}: {e}"
        writer.finish()
    tmp.replace(dst)
    return RecoveryReport(messages=copied, complete=complete, stopped_at=stopped)
