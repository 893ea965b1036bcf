"""Recording cost: messages per second the recorder sustains, and the CPU share of a swarm.

- ``raw``: small JSON messages written back to back through :class:`flightlog.recorder.Recorder`
  (encode, chunk, compress, flush every second).
- ``telemetry``: :class:`flightlog.telemetry.SwarmTelemetry` recording N vehicles at
  20 Hz (every topic of a live run: poses, transforms, commands, metrics every
  tick; scene and map fixes at 5 Hz). States and commands are computed before
  timing, so only recording is measured. CPU share = CPU seconds spent
  recording per second of mission (every thread); the target is under 5% of
  one core for 100 vehicles at 20 Hz.

Each runs through three writers, the same messages and bytes
(:func:`flightlog.recorder.encode_message`), flushed every second:

- ``mcap``: :class:`McapRecorder`, the recorder as it was before foxglove-sdk (the
  ``mcap`` package's writer), kept here as the baseline;
- ``recorder``: today's :class:`~flightlog.recorder.Recorder` (foxglove-sdk's MCAP
  writer, zstd on the calling thread);
- ``sdk_threads``: :class:`SdkThreadedRecorder`, the same SDK writer with its default
  compression threads (one per physical CPU), to show what threads would buy.

Each SDK file is then read back by our reader (``flightlog.logfile.read_run``, what
``swarm log`` uses) and by the ``mcap`` package's reader, and compared message for
message with the baseline's file.

Pinned to one core, written to a temporary directory.
"""

import _one_core  # first, before numpy: one core, one thread

CPU = _one_core.PINNED_CPU

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import foxglove  # noqa: E402
import numpy as np  # noqa: E402
from _common import REPO, write_json  # noqa: E402
from _machine import machine, print_machine  # noqa: E402

from flightlog.recorder import Recorder, encode_message  # noqa: E402
from flightlog.schemas import schema_text  # noqa: E402
from flightlog.telemetry import SwarmTelemetry  # noqa: E402
from swarm_core import (  # noqa: E402
    Goal,
    ObstacleSet,
    SensingParams,
    Sphere,
    SwarmParams,
    SwarmState,
    swarm_command,
)
from swarm_core.frames import quat_enu_flu  # noqa: E402
from swarm_mavlink.geo import Home  # noqa: E402


class McapRecorder:
    """The recorder before foxglove-sdk: the ``mcap`` package's writer (the baseline).

    The write path of the old :class:`~flightlog.recorder.Recorder`: one schema
    per name, one channel per topic, a sequence over all topics, the chunk in
    progress flushed every ``flush_period_s``.
    """

    def __init__(self, path: Path, *, flush_period_s: float = 1.0) -> None:
        from mcap.writer import CompressionType, Writer

        self._file = path.open("wb")
        self._writer = Writer(self._file, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="swarm-gcs")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self.messages_written = 0

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            schema_id = self._schemas.get(schema_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=schema_name, encoding="jsonschema", data=schema_text(schema_name)
                )
                self._schemas[schema_name] = schema_id
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
            self._channels[topic] = channel_id
        self._writer.add_message(
            channel_id=channel_id,
            log_time=int(log_time_ns),
            publish_time=int(log_time_ns),
            data=encode_message(message),
            sequence=self.messages_written,
        )
        self.messages_written += 1
        if time.monotonic() - self._last_flush >= self._flush_period_s:
            self.flush()

    def flush(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        self._writer.finish()
        self._file.close()

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SdkThreadedRecorder:
    """foxglove-sdk's MCAP writer with its default compression threads (for this comparison).

    Otherwise as :class:`~flightlog.recorder.Recorder`: a Context of its own,
    one channel per topic with the same JSON schemas, flushed every ``flush_period_s``.
    """

    def __init__(self, path: Path, *, flush_period_s: float = 1.0) -> None:
        self._context = foxglove.Context()
        options = foxglove.mcap.MCAPWriteOptions(chunk_size=1 << 20, profile="")
        self._writer = foxglove.open_mcap(
            str(path), context=self._context, writer_options=options, allow_overwrite=True
        )
        self._channels: dict[str, foxglove.Channel] = {}
        self._flush_period_s = flush_period_s
        self._last_flush = time.monotonic()
        self.messages_written = 0

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            schema = foxglove.Schema(
                name=schema_name, encoding="jsonschema", data=schema_text(schema_name)
            )
            channel = foxglove.Channel(
                topic, schema=schema, message_encoding="json", context=self._context
            )
            self._channels[topic] = channel
        channel.log(encode_message(message), log_time=int(log_time_ns))
        self.messages_written += 1
        if time.monotonic() - self._last_flush >= self._flush_period_s:
            self.flush()

    def flush(self) -> None:
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        self._writer.close()
        for channel in self._channels.values():
            channel.close()
            foxglove.channel._channels_by_id.pop(channel.id(), None)

    def __enter__(self) -> "SdkThreadedRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


WRITERS: dict[str, Callable[[Path], Any]] = {
    "mcap": McapRecorder,
    "recorder": Recorder.create,
    "sdk_threads": SdkThreadedRecorder,
}
"""Each writer by name: called with a path, it gives a recorder-like ``with`` object."""


def bench_raw(directory: Path, count: int, writer: str = "recorder") -> dict:
    with WRITERS[writer](directory / f"raw_{writer}.mcap") as rec:
        msg = {
            "timestamp": {"sec": 0, "nsec": 0},
            "level": 2,
            "message": "x" * 40,
            "name": "b",
            "file": "",
            "line": 0,
        }
        cpu = time.process_time()
        t = time.perf_counter()
        for k in range(count):
            rec.write("/events", "foxglove.Log", k * 1000, msg)
        rec.flush()
        wall = time.perf_counter() - t
        cpu = time.process_time() - cpu
        return {"msgs_per_s": count / wall, "cpu_s_per_wall_s": cpu / wall}


def bench_telemetry(
    directory: Path, n: int, seconds: float, rate_hz: float = 20.0, writer: str = "recorder"
) -> dict:
    rng = np.random.default_rng(1)
    ticks = int(seconds * rate_hz)
    params = SwarmParams(sensing=SensingParams(comm_range_m=25.0))
    goal = Goal([300.0, 0.0, 20.0])
    obstacles = ObstacleSet((Sphere([150.0, 0.0, 20.0], 5.0),))
    pos0 = rng.uniform([-60, -60, 10], [60, 60, 30], (n, 3))
    frames = []
    for k in range(ticks):
        pos = pos0 + np.array([k * 0.3, 0.0, 0.0])
        vel = np.tile([6.0, 0.0, 0.0], (n, 1)) + rng.normal(0, 0.1, (n, 3))
        cmd = swarm_command(SwarmState.from_positions(pos, vel), goal, params, obstacles)
        quat = quat_enu_flu(np.zeros(n), np.full(n, 0.1), np.zeros(n))
        frames.append((k / rate_hz, pos, vel, quat, cmd))
    path = directory / f"telemetry_{n}_{writer}.mcap"
    with WRITERS[writer](path) as rec:
        tel = SwarmTelemetry(
            rec,
            ids=np.arange(1, n + 1),
            params=params,
            goal=goal,
            obstacles=obstacles,
            home=Home(),
            start_ns=0,
        )
        cpu = time.process_time()
        wall = time.perf_counter()
        for frame in frames:
            tel.tick(*frame)
        rec.flush()
        cpu = time.process_time() - cpu
        wall = time.perf_counter() - wall
        count = rec.messages_written
        tel.finish(seconds)
    return {
        "writer": writer,
        "vehicles": n,
        "mission_s": seconds,
        "messages": count,
        "messages_per_s": count / wall,
        "cpu_share_of_one_core": cpu / seconds,
        "bytes_per_mission_s": path.stat().st_size / seconds,
        "path": str(path),
    }


def same_reading(ours: Path, sdk: Path) -> dict:
    """Read an SDK file with our reader and the mcap package's; compare with the baseline's."""
    from mcap.reader import make_reader

    from flightlog.logfile import read_run

    def messages(path: Path) -> list[tuple[str, str, int, bytes]]:
        with path.open("rb") as f:
            return [
                (channel.topic, schema.name if schema else "", m.log_time, m.data)
                for schema, channel, m in make_reader(f).iter_messages(log_time_order=False)
            ]

    a, b = messages(ours), messages(sdk)
    run_a, run_b = read_run(ours), read_run(sdk)
    with sdk.open("rb") as f:
        summary = make_reader(f).get_summary()
    return {
        "mcap_reader_messages": len(b),
        "same_messages_as_baseline": sorted(a) == sorted(b),
        "same_order_as_baseline": a == b,
        "read_run_same_trajectory": bool(
            np.array_equal(run_a.trajectory.pos_enu_m, run_b.trajectory.pos_enu_m, equal_nan=True)
            and np.array_equal(run_a.trajectory.ids, run_b.trajectory.ids)
        ),
        "read_run_same_events": run_a.events == run_b.events,
        "sdk_has_summary_and_index": summary is not None and bool(summary.chunk_indexes),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_recorder.json"))
    args = ap.parse_args()
    print("recorder benchmark")
    print_machine()
    print(f"  pinned  : core {CPU}")
    sdk_writers = [w for w in WRITERS if w != "mcap"]
    with tempfile.TemporaryDirectory() as d:
        raw = {w: bench_raw(Path(d), 200_000, w) for w in WRITERS}
        rows = [bench_telemetry(Path(d), n, 30.0, writer=w) for n in (3, 10, 100) for w in WRITERS]
        by = {(r["vehicles"], r["writer"]): r for r in rows}
        reading = {
            f"{n} {w}": same_reading(Path(by[n, "mcap"]["path"]), Path(by[n, w]["path"]))
            for n in (3, 10, 100)
            for w in sdk_writers
        }
    for r in rows:
        del r["path"]
    print(
        "\nraw small messages: "
        + ", ".join(
            f"{w} {v['msgs_per_s']:,.0f} msgs/s ({v['cpu_s_per_wall_s']:.2f} CPU s/s)"
            for w, v in raw.items()
        )
    )
    head = f"{'vehicles':>8} {'writer':>11} {'msgs/s':>10} {'CPU share':>10} {'MB/min':>8}"
    print(f"\n{head}  target")
    for r in rows:
        target = "< 5%" if r["vehicles"] == 100 else ""
        verdict = ("PASS" if r["cpu_share_of_one_core"] < 0.05 else "MISS") if target else ""
        print(
            f"{r['vehicles']:>8} {r['writer']:>11} {r['messages_per_s']:>10,.0f} "
            f"{100 * r['cpu_share_of_one_core']:>9.2f}% "
            f"{r['bytes_per_mission_s'] * 60 / 1e6:>8.2f}  {target} {verdict}"
        )
    print("\nthe SDK's files, read back against the baseline's:")
    for key, check in reading.items():
        print(f"  {key:>15}: " + ", ".join(f"{k}={v}" for k, v in check.items()))
    out = write_json(
        args.json,
        {
            "machine": machine(),
            "raw_msgs_per_s": raw["recorder"]["msgs_per_s"],
            "raw_by_writer": raw,
            "telemetry": [r for r in rows if r["writer"] == "recorder"],
            "telemetry_by_writer": rows,
            "sdk_files_read_back": reading,
        },
    )
    print(f"\nresults written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
