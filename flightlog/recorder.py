"""The recorder: one MCAP file per run, safe against crashes.

Every message is JSON (``json`` message encoding) under a registered JSON
schema (``jsonschema`` schema encoding), the form Foxglove reads without
plug-ins. Crash safety comes from time, not size: the chunk in progress is
closed and written out at least every ``flush_period_s`` of wall time, so a
killed process loses at most that much, and the stock reader's recovery path
(or ``swarm log recover``) gets everything before it. :meth:`Recorder.close`
writes the summary and index, which a normal stop, SIGTERM and Ctrl-C all
reach (the CLI turns SIGTERM into an exception so ``with`` blocks unwind).

The file is written by foxglove-sdk's MCAP writer (Rust; two to three times the
messages per second of the ``mcap`` package's writer, see
``benchmarks/bench_recorder.py``), in a :class:`foxglove.Context` of the
recorder's own, so its channels reach this file only and many recorders live
in one process. Its zstd compression runs on the calling thread
(``compression_threads=0``): no worker threads on a two-core ground station.
Files written before by the ``mcap`` package's writer read the same: the
format, schemas, topics and bytes are unchanged; the header's ``library``
now names the SDK, and message sequence numbers count per channel from 1
(nothing reads them).

Topics are the single source of truth for the rest of the code base; the
constants below name them.
"""

from __future__ import annotations

import contextlib
import errno
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import foxglove
import foxglove.channel
import numpy as np
import orjson
from foxglove.mcap import MCAPWriteOptions

from flightlog.errors import RecorderError
from flightlog.schemas import schema_text

TOPIC_MISSION = "/swarm/mission"
TOPIC_POSES = "/swarm/poses"
TOPIC_TF = "/tf"
TOPIC_SCENE = "/swarm/scene"
TOPIC_METRICS = "/swarm/metrics"
TOPIC_EVENTS = "/events"
TOPIC_MAVLINK_RAW = "/mavlink/raw"
"""Reserved for the live ground station: every MAVLink packet in or out (the tlog), in
batches (swarm.MavlinkPackets)."""
RAW_BATCH_PACKETS = 256
"""Packets per /mavlink/raw record at most: one MCAP message per packet cost 2.6 us of the
ground station's time, one per batch 0.65 us a packet (32 000 packets a second at 1000
vehicles)."""
RAW_BATCH_S = 0.1
"""A batch is written once its first packet is this old (s of the recorder's clock), so a
quiet link's packets are on file within the flush period all the same."""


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
    """Where the stream is, 0 when it cannot say (a closed file)."""
    try:
        return stream.tell()
    except (OSError, ValueError):
        return 0


class _GuardedStream:
    """The stream as the SDK's writer sees it: the first failure is kept, never raised into Rust.

    The SDK does not raise a write error from ``Channel.log`` (it logs a warning
    per message instead) and reports it from ``flush`` and ``close`` only as a
    ``RuntimeError`` that has lost the ``OSError``. So the failure is caught
    here, where it happens, kept in :attr:`error` for the recorder to raise
    as a RecorderError naming the file, and from then on writes are dropped
    (the file is lost anyway) while the position the writer expects is kept.
    """

    def __init__(self, stream: IO[bytes], position: int) -> None:
        self._stream = stream
        self.error: OSError | ValueError | None = None
        """The first OSError (full, gone) or ValueError (a closed file) of the stream."""
        self._pos = position  # kept here: the writer's writes and seeks are the only ones
        self._end = position

    def _fail(self, error: OSError | ValueError) -> None:
        if self.error is None:
            self.error = error

    def write(self, data: bytes | bytearray) -> int:
        written = len(data)
        if self.error is None:
            try:
                result = self._stream.write(data)
            except (OSError, ValueError) as e:
                self._fail(e)
            else:
                if result is None:  # a non-blocking raw file with no room
                    self._fail(BlockingIOError(errno.EAGAIN, "the stream would block"))
                else:
                    written = result
        self._pos += written
        self._end = max(self._end, self._pos)
        return written

    def seek(self, offset: int, whence: int = 0) -> int:
        if whence == 1 and offset == 0:  # the writer asks where it is after most writes:
            return self._pos  # answered here, as a buffered file's seek would flush it
        if self.error is None:
            try:
                self._pos = self._stream.seek(offset, whence)
                self._end = max(self._end, self._pos)
                return self._pos
            except (OSError, ValueError) as e:
                self._fail(e)
        base = {0: 0, 1: self._pos, 2: self._end}[whence]
        self._pos = max(0, base + offset)
        return self._pos

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        if self.error is None:
            try:
                self._stream.flush()
            except (OSError, ValueError) as e:
                self._fail(e)


class Recorder:
    """Writes messages to one MCAP stream; use :meth:`create` for a file, and ``with``.

    ``stream`` must be seekable (a file, ``io.BytesIO``): the writer fills in
    each chunk's lengths once the chunk is closed.
    """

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
        self._closed = False
        self._final_bytes = 0
        self._schemas: dict[str, foxglove.Schema] = {}
        self._channels: dict[str, tuple[foxglove.Channel, str]] = {}
        self.messages_written = 0
        self.packets_written = 0
        """MAVLink packets written to /mavlink/raw (in ``messages_written`` batches)."""
        self._raw: list[dict] = []
        self._raw_first_ns = 0
        self._raw_since = 0.0
        try:
            seekable = stream.seekable()
        except (OSError, ValueError):
            seekable = False
        if not seekable:
            self._close_stream()
            raise RecorderError(f"cannot record to {self._name()}: the stream is not seekable")
        self._start_offset = _tell(stream)  # before the writer puts its magic and header
        self._guarded = _GuardedStream(stream, self._start_offset)
        self._context = foxglove.Context()
        options = MCAPWriteOptions(profile="", chunk_size=chunk_size, compression_threads=0)
        try:
            self._writer = foxglove.open_mcap(
                self._guarded, context=self._context, writer_options=options
            )
        except (RuntimeError, OSError, ValueError) as e:
            self._close_stream()
            raise RecorderError(f"cannot start log file {self._name()}: {e}") from e
        self._last_flush = clock()
        if self._guarded.error is not None:  # the header's write failed
            with contextlib.suppress(RecorderError):
                self.close()
            self._check("start")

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

    def _name(self) -> str:
        return str(getattr(self._stream, "name", "the log stream"))

    def _check(self, what: str) -> None:
        """Raise the stream's first failure, if any, as one RecorderError naming the file."""
        e = self._guarded.error
        if e is not None:
            reason = (e.strerror if isinstance(e, OSError) else None) or str(e)
            raise RecorderError(f"cannot {what} log file {self._name()}: {reason}") from e

    def _channel(self, topic: str, schema_name: str) -> foxglove.Channel:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema_name:
                raise RecorderError(f"topic {topic} already carries {known[1]}, not {schema_name}")
            return known[0]
        schema = self._schemas.get(schema_name)
        if schema is None:
            schema = foxglove.Schema(
                name=schema_name, encoding="jsonschema", data=schema_text(schema_name)
            )
            self._schemas[schema_name] = schema
        channel = foxglove.Channel(
            topic, schema=schema, message_encoding="json", context=self._context
        )
        self._channels[topic] = (channel, schema_name)
        return channel

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        """Append one message (a JSON-able dict; numpy arrays allowed) at ``log_time_ns``.

        Its publish time is its log time.
        """
        if self._closed:
            raise RecorderError("recorder is closed")
        self._check("write")
        channel = self._channel(topic, schema_name)
        data = encode_message(message)
        channel.log(data, log_time=int(log_time_ns))
        self._check("write")
        self.messages_written += 1
        self.maybe_flush()

    def write_mavlink(
        self, log_time_ns: int, direction: str, link: str, sysid: int | None, msg, packet: bytes
    ) -> None:
        """One MAVLink packet, as it went over the wire, on /mavlink/raw (``direction`` in/out).

        Packets are written in batches (:data:`RAW_BATCH_PACKETS`, :data:`RAW_BATCH_S`);
        :meth:`flush` and :meth:`close` write what is waiting.
        """
        if self._closed:
            raise RecorderError("recorder is closed")
        t_ns = int(log_time_ns)
        if not self._raw:
            self._raw_first_ns, self._raw_since = t_ns, self._clock()
        self._raw.append(
            {
                "timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
                "direction": direction,
                "link": link,
                "sysid": int(sysid or 0),
                "msgid": msg.get_msgId(),
                "type": msg.get_type(),
                "packet_hex": packet.hex(),
            }
        )
        if len(self._raw) >= RAW_BATCH_PACKETS or self._clock() - self._raw_since >= RAW_BATCH_S:
            self._write_raw()

    def _write_raw(self) -> None:
        """The packets waiting, as one /mavlink/raw record at its first packet's time."""
        if not self._raw:
            return
        batch, self._raw = self._raw, []
        t_ns = self._raw_first_ns
        self.write(
            TOPIC_MAVLINK_RAW,
            "swarm.MavlinkPackets",
            t_ns,
            {"timestamp": batch[0]["timestamp"], "packets": batch},
        )
        self.packets_written += len(batch)

    @property
    def bytes_written(self) -> int:
        """Bytes of the MCAP stream pushed to it so far (the chunk in progress as far as
        compressed: the SDK's writer compresses as it goes)."""
        if self._closed and self._owns:
            return self._final_bytes
        return max(0, _tell(self._stream) - self._start_offset)

    def maybe_flush(self) -> None:
        """Flush if the chunk in progress is older than ``flush_period_s``.

        Every write calls it; an owner whose topics can fall quiet (a live
        ground station between missions) calls it from its loop as well, so
        the one-second bound holds without writes.
        """
        if self._raw and self._clock() - self._raw_since >= RAW_BATCH_S:
            self._write_raw()
        if self._clock() - self._last_flush >= self._flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file now."""
        if self._closed:
            return
        self._check("flush")
        if self._raw:
            self._write_raw()
        try:
            self._writer.flush()
        except RuntimeError as e:  # the SDK's own (the stream's failures are kept apart)
            self._check("flush")
            raise RecorderError(f"cannot flush log file {self._name()}: {e}") from e
        self._check("flush")
        self._last_flush = self._clock()

    def close(self) -> None:
        """Write the summary and index and close the file; safe to call twice.

        The channels are closed and dropped from the SDK's registry of channels
        (``foxglove.channel._channels_by_id``, which would otherwise keep every
        recorder's channels alive: the service opens one recorder per mission).
        """
        if self._closed:
            return
        with contextlib.suppress(RecorderError):  # the stream failed: close says so below
            self._write_raw()  # what is waiting is written first
        self._closed = True
        try:
            try:
                self._writer.close()
            except RuntimeError as e:
                self._check("finish")
                raise RecorderError(f"cannot finish log file {self._name()}: {e}") from e
            self._check("finish")
        finally:
            for channel, _ in self._channels.values():
                channel.close()
                foxglove.channel._channels_by_id.pop(channel.id(), None)
            self._channels.clear()
            self._final_bytes = max(0, _tell(self._stream) - self._start_offset)
            self._close_stream()

    def _close_stream(self) -> None:
        if self._owns:
            with contextlib.suppress(OSError, ValueError):  # the error raised says what went wrong
                self._stream.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
