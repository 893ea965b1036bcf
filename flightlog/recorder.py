"""The recorder: one MCAP file per run, safe against crashes.

Every message is JSON (``json`` message encoding) under a registered JSON
schema (``jsonschema`` schema encoding), the form Foxglove reads without
plug-ins. Crash safety comes from time, not size: the chunk in progress is
closed and written out at least every ``flush_period_s`` of wall time, so a
killed process loses at most that much, and the stock reader's recovery path
(or ``swarm log recover``) gets everything before it. :meth:`Recorder.close`
writes the summary and index, which a normal stop, SIGTERM and Ctrl-C all
reach (the CLI turns SIGTERM into an exception so ``with`` blocks unwind).

Topics are the single source of truth for the rest of the code base; the
constants below name them.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import numpy as np
import orjson
from mcap.writer import CompressionType, Writer

from flightlog.errors import RecorderError
from flightlog.schemas import schema_text

TOPIC_MISSION = "/swarm/mission"
TOPIC_POSES = "/swarm/poses"
TOPIC_TF = "/tf"
TOPIC_SCENE = "/swarm/scene"
TOPIC_METRICS = "/swarm/metrics"
TOPIC_EVENTS = "/events"
TOPIC_MAVLINK_RAW = "/mavlink/raw"
"""Reserved for the live ground station: every MAVLink packet in or out (the tlog)."""


def topic_fix(sysid: int) -> str:
    """The map-panel topic of one vehicle."""
    return f"/vehicles/{int(sysid)}/fix"


def topic_command(sysid: int) -> str:
    """The command (and its parts) sent to one vehicle."""
    return f"/vehicles/{int(sysid)}/command"


_JSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY


def encode_message(message: dict) -> bytes:
    """The bytes a message is logged as: JSON by orjson, numpy arrays allowed.

    Public so the Foxglove live server sends a topic exactly as the log holds it.
    """
    return orjson.dumps(message, option=_JSON_OPTIONS, default=_json_default)


def _json_default(value):
    """What orjson leaves to us: numpy arrays that are not C-contiguous (views, slices)."""
    if isinstance(value, np.ndarray):
        return np.ascontiguousarray(value)
    if isinstance(value, tuple | set):
        return list(value)
    raise TypeError(f"cannot write {type(value).__name__} to a log message")


def _tell(stream: IO[bytes]) -> int:
    """Where the stream is, 0 when it cannot say (a pipe, a closed file)."""
    try:
        return stream.tell()
    except (OSError, ValueError):
        return 0


class Recorder:
    """Writes messages to one MCAP stream; use :meth:`create` for a file, and ``with``."""

    def __init__(
        self,
        stream: IO[bytes],
        *,
        flush_period_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        owns_stream: bool = False,
        chunk_size: int = 1 << 20,
    ) -> None:
        if not flush_period_s > 0:
            raise RecorderError(f"flush_period_s must be > 0, got {flush_period_s}")
        self._stream = stream
        self._owns = owns_stream
        self._clock = clock
        self._flush_period_s = float(flush_period_s)
        self._start_offset = _tell(stream)  # before the writer puts its magic and header
        self._writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="swarm-gcs")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._sequence = 0
        self._last_flush = clock()
        self._closed = False
        self._final_bytes = 0
        self.messages_written = 0

    @classmethod
    def create(cls, path: Path | str, **kwargs) -> Recorder:
        """Open ``path`` for writing (parents created) and record into it."""
        path = Path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            stream = path.open("wb")
        except OSError as e:
            raise RecorderError(f"cannot create log file {path}: {e.strerror or e}") from e
        return cls(stream, owns_stream=True, **kwargs)

    def _channel(self, topic: str, schema_name: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema_name:
                raise RecorderError(f"topic {topic} already carries {known[1]}, not {schema_name}")
            return known[0]
        schema_id = self._schemas.get(schema_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                name=schema_name, encoding="jsonschema", data=schema_text(schema_name)
            )
            self._schemas[schema_name] = schema_id
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=schema_id
        )
        self._channels[topic] = (channel_id, schema_name)
        return channel_id

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        """Append one message (a JSON-able dict; numpy arrays allowed) at ``log_time_ns``."""
        if self._closed:
            raise RecorderError("recorder is closed")
        channel_id = self._channel(topic, schema_name)
        data = encode_message(message)
        with self._io("write"):
            self._writer.add_message(
                channel_id=channel_id,
                log_time=int(log_time_ns),
                publish_time=int(log_time_ns),
                data=data,
                sequence=self._sequence,
            )
        self._sequence += 1
        self.messages_written += 1
        self.maybe_flush()

    def write_mavlink(
        self, log_time_ns: int, direction: str, link: str, sysid: int | None, msg, packet: bytes
    ) -> None:
        """One MAVLink packet, as it went over the wire, on /mavlink/raw (``direction`` in/out)."""
        t_ns = int(log_time_ns)
        self.write(
            TOPIC_MAVLINK_RAW,
            "swarm.MavlinkPacket",
            t_ns,
            {
                "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
                "direction": direction,
                "link": link,
                "sysid": int(sysid or 0),
                "msgid": msg.get_msgId(),
                "type": msg.get_type(),
                "packet_hex": packet.hex(),
            },
        )

    @property
    def bytes_written(self) -> int:
        """Bytes of the MCAP stream pushed to it so far (its chunk in progress not yet)."""
        if self._closed and self._owns:
            return self._final_bytes
        return max(0, _tell(self._stream) - self._start_offset)

    @contextlib.contextmanager
    def _io(self, what: str):
        """A failing disk (full, gone) becomes one RecorderError naming the file."""
        try:
            yield
        except OSError as e:
            name = getattr(self._stream, "name", "the log stream")
            raise RecorderError(f"cannot {what} log file {name}: {e.strerror or e}") from e

    def maybe_flush(self) -> None:
        """Flush if the chunk in progress is older than ``flush_period_s``.

        Every write calls it; an owner whose topics can fall quiet (a live
        ground station between missions) calls it from its loop as well, so
        the one-second bound holds without writes.
        """
        if self._clock() - self._last_flush >= self._flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file now."""
        if not self._closed:
            with self._io("flush"):
                self._writer.flush()
            self._last_flush = self._clock()

    def close(self) -> None:
        """Write the summary and index and close the file; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            with self._io("finish"):
                self._writer.finish()
        finally:
            self._final_bytes = max(0, _tell(self._stream) - self._start_offset)
            if self._owns:
                with contextlib.suppress(OSError):  # the error above says what went wrong
                    self._stream.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
