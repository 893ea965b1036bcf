"""Several MCAP logs of one mission into one file: ``swarm log merge OUT IN...``.

A ground station split over worker processes can have each worker record its own
vehicles (their ``/mavlink/raw`` packets and per-vehicle topics) while the central
part records the mission's topics; :func:`merge_logs` makes the one file that
Foxglove and ``swarm log`` read as the mission.

Why it is written here: the ``mcap`` package (1.6) reads and writes MCAP but has no
merge, and foxglove-sdk's ``foxglove.datasets`` merges recordings for reading only
(object storage, into decoded messages), not into a file. The Go ``mcap`` CLI has
``mcap merge``, but it is no pip package (``pymcap`` fetches the Go binary when it
installs, which our installs cannot do), and it would not write our Recorder's file
(writer, chunking) nor take a truncated input. So the merge is built from the
``mcap`` package's record readers and the Recorder's own writer.

What it does:

- **Order and memory.** Messages are written in log-time order over all inputs: one
  heap holds every input's chunks (by their first log time) and the messages of the
  chunks read so far, so a chunk is read only when the merge reaches its first time.
  Memory is a chunk or so per input (1 MiB each as the Recorder writes them), not the
  inputs' size. Equal log times keep the order of the inputs as given, then the order
  in the file.
- **Channels.** One output channel per (topic, message encoding, schema name,
  encoding and data): the same topic in several inputs is one channel. One topic
  under two different schemas (or encodings) is a :class:`MergeError` naming the topic
  and both files. Channel metadata is taken from the first input that has the topic
  (the Recorder writes none); a different one later is a warning.
- **Metadata and attachments.** Copied to the output before the messages; a record
  found identical in several inputs (same name and key/values; same name, media type,
  times and bytes) is written once. Records of one name that differ are all kept, in
  the order of the inputs: MCAP allows several records of a name, each says something
  of the input it came from (a worker's identity, say), and ``swarm log`` reads no
  metadata, so nothing it shows can change (``swarm.mission``, below, is the one
  exception). A metadata record with no keys is dropped (the SDK's writer writes
  none). The output also gets one record of its own, ``swarm.merge``, saying which
  inputs it was made of (their names, messages, and whether each was complete).
- **One mission.** Inputs are refused as different missions when it can be told: two
  inputs whose ``swarm.mission`` metadata records (:data:`MISSION_METADATA`) differ,
  the one name whose records must agree; or two inputs whose first ``/swarm/mission``
  records differ in mission name or start stamp. The central part's file carries
  ``/swarm/mission``; a worker's file need not (and should not, unless the same
  record: ``swarm log`` takes the last one as the mission), so a worker's file is
  checked only if it carries ``swarm.mission`` metadata.
- **The writer.** The Recorder's: foxglove-sdk's MCAP writer with the same options
  (zstd, chunks of ``chunk_size``, 1 MiB by default, profile ``""``, compression on
  the calling thread). As in the Recorder's files, a message's publish time is its log
  time and sequence numbers count per channel from 1 (an input whose publish times
  differ from its log times gets a warning).
- **All or nothing.** Every input is opened and checked (it exists, is an MCAP file,
  its channels agree with the others', one mission) before anything is written. The
  output is written to a temporary file beside it (``OUT.<pid>.part``), synced, and
  renamed to ``OUT`` only when complete; an error removes the temporary file, so a
  failed merge leaves nothing behind. An output that exists is refused, never
  overwritten.
- **A truncated input** (a worker killed mid-write: no summary, its last chunk cut) is
  merged as far as it reads: its records are walked from the start, every chunk that
  decompresses and passes its CRC is kept, reading stops at the first record cut short
  or damaged, and the report carries a warning naming the file and where it stopped.
  Losing a killed worker's last second is better than losing the mission's other
  files. Such an input costs one extra read (the walk) before the merge.

A chunk of a *finished* file that fails its CRC is an error, not a warning: the file
claims to be whole, and a silent gap in it would be a lie in the merged log.
"""

from __future__ import annotations

import contextlib
import hashlib
import heapq
import io
import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import foxglove
import foxglove.channel
import orjson
from foxglove.mcap import MCAPWriteOptions
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream
from mcap.summary import Summary

from flightlog.errors import LogFileError
from flightlog.recorder import TOPIC_MISSION, _GuardedStream

_MAGIC = b"\x89MCAP0\r\n"
"""The eight bytes an MCAP file starts and ends with (the specification's magic)."""
_RECORD_HEAD = struct.Struct("<BQ")
"""An MCAP record's opcode and body length."""
MERGE_METADATA = "swarm.merge"
"""Name of the metadata record the merge adds: the inputs the file was made of."""
MISSION_METADATA = "swarm.mission"
"""Name of a metadata record that says which mission a file is of (any keys, e.g. ``name``
and ``start_ns``): inputs whose records of this name differ are refused as different
missions. The way for a file without /swarm/mission (a worker's) to be checked."""


class MergeError(LogFileError):
    """The logs cannot be merged; the message names the file (or topic) at fault."""


@dataclass(frozen=True, slots=True)
class InputReport:
    """What one input gave the merged file."""

    path: Path
    messages: int
    """Messages copied from it."""
    first_ns: int | None
    """Log time of its first message, ns (None: no message)."""
    last_ns: int | None
    """Log time of its last message, ns."""
    complete: bool
    """False for a truncated input, merged as far as it read."""
    stopped_at: str
    """'end of file', or where and why reading a truncated input stopped."""


@dataclass(frozen=True, slots=True)
class MergeReport:
    """What :func:`merge_logs` wrote."""

    output: Path
    inputs: tuple[InputReport, ...]
    messages: int
    """Messages in the merged file (the inputs' sum)."""
    channels: int
    """Channels in the merged file (one per topic)."""
    metadata: int
    """Metadata records copied (duplicates once), not counting ``swarm.merge``."""
    attachments: int
    """Attachments copied (duplicates once)."""
    start_ns: int | None
    """Log time of the first message, ns."""
    end_ns: int | None
    """Log time of the last message, ns."""
    warnings: tuple[str, ...] = field(default_factory=tuple)
    """Truncated inputs and other things the caller should pass on (the merge went on)."""

    @property
    def duration_s(self) -> float:
        """Log time from the first message to the last, s (0 without messages)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


@dataclass(slots=True)
class _Input:
    """One opened input: where its chunks are and what its channels are."""

    path: Path
    file: IO[bytes]
    chunks: list[tuple[int, int]]
    """(first log time ns, offset of the chunk record) of every chunk to merge."""
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    metadata: list[Metadata]
    attachments: list[tuple[int, tuple]]
    """(offset of the attachment record, its identity) per attachment."""
    complete: bool
    stopped_at: str
    validated: bool
    """True when every chunk listed was already read whole (a walked file)."""
    summary: Summary | None = None
    """Its summary, for a finished input read through it."""
    first_mission: bytes | None = None
    """The bytes of its first /swarm/mission message, when known from a walk."""
    first_mission_ns: int | None = None


def merge_logs(
    output: Path | str, inputs: Sequence[Path | str], *, chunk_size: int = 1 << 20
) -> MergeReport:
    """Merge the MCAP files ``inputs`` into a new file ``output``; see the module docstring.

    Raises :class:`MergeError` (a :class:`~flightlog.errors.LogFileError`) naming what
    is wrong: no inputs, an input given twice, missing, unreadable or not MCAP, one topic
    under two schemas, inputs of two missions, an ``output`` that exists or cannot be
    written. Nothing is written then. A truncated input is no error: it is merged as far
    as it reads and named in :attr:`MergeReport.warnings`.
    """
    out = Path(output)
    paths = [Path(p) for p in inputs]
    _check_paths(out, paths)
    warnings: list[str] = []
    opened: list[_Input] = []
    try:
        for path in paths:
            opened.append(_open_input(path, warnings))
        plan = _plan_channels(opened, warnings)
        _check_one_mission(opened)
        return _write(out, opened, plan, chunk_size, warnings)
    finally:
        for inp in opened:
            inp.file.close()


def _check_paths(out: Path, paths: list[Path]) -> None:
    if not paths:
        raise MergeError("nothing to merge: give one input file or more")
    seen: dict[tuple[int, int], Path] = {}
    for p in paths:
        try:
            st = p.stat()
        except OSError as e:
            raise MergeError(f"cannot read {p}: {e.strerror or e}") from e
        if not p.is_file():
            raise MergeError(f"cannot read {p}: not a file")
        key = (st.st_dev, st.st_ino)
        if key in seen:
            raise MergeError(f"{p} is given twice (as {seen[key]} too): its messages would double")
        seen[key] = p
    if os.path.lexists(out):
        raise MergeError(f"{out} exists: the merge writes a new file (remove it or pick another)")
    if not out.parent.is_dir():
        raise MergeError(f"cannot write {out}: {out.parent} is not a directory")


def _open_input(path: Path, warnings: list[str]) -> _Input:
    try:
        f = path.open("rb")
    except OSError as e:
        raise MergeError(f"cannot read {path}: {e.strerror or e}") from e
    try:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise MergeError(f"{path}: not an MCAP file (no MCAP magic at the start)")
        f.seek(-len(_MAGIC), io.SEEK_END)
        finished = f.read(len(_MAGIC)) == _MAGIC and f.tell() > 2 * len(_MAGIC)
        if finished:
            inp = _from_summary(path, f)
            if inp is not None:
                return inp
        inp = _walk(path, f)
        if not inp.complete:
            warnings.append(
                f"{path}: truncated or damaged (no summary to read it by: its writer was "
                f"stopped before finishing it, or the file was spoiled since); merged its "
                f"{_chunks(len(inp.chunks))} that read whole, reading stopped at {inp.stopped_at}"
            )
        return inp
    except BaseException:
        f.close()
        raise


def _chunks(n: int) -> str:
    return f"{n} chunk" if n == 1 else f"{n} chunks"


def _from_summary(path: Path, f: IO[bytes]) -> _Input | None:
    """The input as its summary lists it; None when it has none to use (walk it instead)."""
    try:
        f.seek(0)
        summary = SeekingReader(f).get_summary()
    except Exception:  # a damaged summary: mcap raises many types there; the walk decides
        return None
    if summary is None:
        return None
    if not summary.chunk_indexes and summary.statistics and summary.statistics.message_count:
        return None  # messages outside chunks: the walk refuses them with a clear error
    try:
        metadata = [_record_at(f, i.offset, Metadata) for i in summary.metadata_indexes]
        attachments = [
            (i.offset, _attachment_identity(_record_at(f, i.offset, Attachment)))
            for i in summary.attachment_indexes
        ]
    except Exception as e:
        raise MergeError(f"{path}: cannot read its metadata or attachments ({e})") from e
    return _Input(
        path=path,
        file=f,
        chunks=[(c.message_start_time, c.chunk_start_offset) for c in summary.chunk_indexes],
        schemas=dict(summary.schemas),
        channels=dict(summary.channels),
        metadata=metadata,
        attachments=attachments,
        complete=True,
        stopped_at="end of file",
        validated=False,
        summary=summary,
    )


def _record_at(f: IO[bytes], offset: int, kind: type) -> Any:
    f.seek(offset)
    record = next(StreamReader(f, skip_magic=True).records)
    if not isinstance(record, kind):
        raise MergeError(f"expected a {kind.__name__} record at byte {offset}")
    return record


def _attachment_identity(a: Attachment) -> tuple:
    return (a.name, a.media_type, a.log_time, a.create_time, hashlib.sha256(a.data).digest())


def _walk(path: Path, f: IO[bytes]) -> _Input:
    """Every record from the start, for a file without a usable summary (a truncated one).

    Each chunk is read whole (decompressed, its CRC checked) and kept; the walk stops at
    the first record that is cut short or fails, or at the end of the data section.
    """
    size = f.seek(0, io.SEEK_END)
    inp = _Input(path, f, [], {}, {}, [], [], complete=False, stopped_at="", validated=True)
    mission_ids: set[int] = set()
    pos = len(_MAGIC)
    while True:
        f.seek(pos)
        head = f.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            cut = "a record cut short" if head else "the file ends there"
            inp.stopped_at = f"byte {pos}: {cut}"
            break
        opcode, length = _RECORD_HEAD.unpack(head)
        end = pos + _RECORD_HEAD.size + length
        if end > size:
            inp.stopped_at = f"byte {pos}: a record cut short ({end - size} bytes missing)"
            break
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            inp.complete, inp.stopped_at = True, "end of file"
            break
        try:
            _walk_record(inp, opcode, f.read(length), pos, mission_ids)
        except MergeError:
            raise
        except Exception as e:  # the damaged record; mcap raises many types there
            inp.stopped_at = f"byte {pos}: {type(e).__name__}: {e}"
            break
        pos = end
    return inp


def _walk_record(inp: _Input, opcode: int, body: bytes, pos: int, mission_ids: set[int]) -> None:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(stream)
        first: int | None = None
        for record in breakup_chunk(chunk, validate_crc=True):
            if isinstance(record, Message):
                first = record.log_time if first is None else min(first, record.log_time)
                if record.channel_id in mission_ids and (
                    inp.first_mission_ns is None or record.log_time < inp.first_mission_ns
                ):
                    inp.first_mission, inp.first_mission_ns = record.data, record.log_time
            else:
                _walk_record_known(inp, record, mission_ids)
        if first is not None:
            inp.chunks.append((first, pos))
    elif opcode == Opcode.MESSAGE:
        raise MergeError(
            f"{inp.path}: messages outside chunks (byte {pos}): not a file the Recorder "
            "writes, and not one the merge reads"
        )
    elif opcode == Opcode.SCHEMA:
        _walk_record_known(inp, Schema.read(stream), mission_ids)
    elif opcode == Opcode.CHANNEL:
        _walk_record_known(inp, Channel.read(stream), mission_ids)
    elif opcode == Opcode.METADATA:
        inp.metadata.append(Metadata.read(stream))
    elif opcode == Opcode.ATTACHMENT:
        inp.attachments.append((pos, _attachment_identity(Attachment.read(stream))))


def _walk_record_known(inp: _Input, record: object, mission_ids: set[int]) -> None:
    if isinstance(record, Schema):
        inp.schemas[record.id] = record
    elif isinstance(record, Channel):
        inp.channels[record.id] = record
        if record.topic == TOPIC_MISSION:
            mission_ids.add(record.id)


_Key = tuple[str, str, str, str, bytes]
"""A channel's identity in the merge: topic, message encoding, schema name, encoding, data."""


@dataclass(slots=True)
class _Plan:
    keys: dict[str, _Key]
    """Per topic, its channel's identity."""
    metadata: dict[str, dict[str, str]]
    """Per topic, the channel metadata written (the first input's)."""
    of_input: list[dict[int, str]]
    """Per input, channel id -> topic."""


def _key(inp: _Input, channel: Channel) -> _Key:
    schema = inp.schemas.get(channel.schema_id) if channel.schema_id else None
    if channel.schema_id and schema is None:
        raise MergeError(
            f"{inp.path}: channel {channel.topic} names schema {channel.schema_id}, "
            "which the file does not hold"
        )
    if schema is None:
        return (channel.topic, channel.message_encoding, "", "", b"")
    return (channel.topic, channel.message_encoding, schema.name, schema.encoding, schema.data)


def _plan_channels(opened: list[_Input], warnings: list[str]) -> _Plan:
    plan = _Plan({}, {}, [])
    owner: dict[str, Path] = {}
    for inp in opened:
        ids: dict[int, str] = {}
        for cid, channel in sorted(inp.channels.items()):
            key = _key(inp, channel)
            known = plan.keys.get(channel.topic)
            if known is None:
                plan.keys[channel.topic] = key
                plan.metadata[channel.topic] = dict(channel.metadata)
                owner[channel.topic] = inp.path
            elif known != key:
                raise MergeError(
                    f"topic {channel.topic} is {_describe(known)} in {owner[channel.topic]} "
                    f"but {_describe(key)} in {inp.path}: one topic, two schemas"
                )
            elif dict(channel.metadata) != plan.metadata[channel.topic]:
                warnings.append(
                    f"{inp.path}: channel {channel.topic} has other channel metadata than in "
                    f"{owner[channel.topic]}; the first is kept"
                )
            ids[cid] = channel.topic
        plan.of_input.append(ids)
    return plan


def _describe(key: _Key) -> str:
    _, encoding, name, schema_encoding, data = key
    digest = hashlib.sha256(data).hexdigest()[:12]
    return f"{encoding} under {name or 'no schema'} ({schema_encoding}, sha256 {digest})"


def _check_one_mission(opened: list[_Input]) -> None:
    """MergeError when two inputs are of different missions: their ``swarm.mission``
    metadata records differ, or their first /swarm/mission records do."""
    tagged: tuple[Path, dict[str, str]] | None = None
    for inp in opened:
        for m in inp.metadata:
            if m.name != MISSION_METADATA:
                continue
            if tagged is None:
                tagged = (inp.path, dict(m.metadata))
            elif dict(m.metadata) != tagged[1]:
                raise MergeError(
                    f"{tagged[0]} and {inp.path} are logs of different missions "
                    f"({MISSION_METADATA} metadata: {tagged[1]} and {dict(m.metadata)})"
                )
    first: tuple[Path, str, object] | None = None
    for inp in opened:
        data = inp.first_mission if inp.validated else _first_mission(inp)
        if data is None:
            continue
        try:
            record = orjson.loads(data)
            mine = (str(record.get("name", "")), record.get("timestamp"))
        except (orjson.JSONDecodeError, AttributeError):
            continue  # not ours to judge: the merge copies bytes, swarm log will complain
        if first is None:
            first = (inp.path, *mine)
        elif (first[1], first[2]) != mine:
            raise MergeError(
                f"{first[0]} and {inp.path} are logs of different missions ({TOPIC_MISSION}: "
                f"{first[1]!r} started {first[2]}, {mine[0]!r} started {mine[1]})"
            )


def _first_mission(inp: _Input) -> bytes | None:
    """The first /swarm/mission message of a finished input, from the chunks that hold it."""
    ids = {cid for cid, c in inp.channels.items() if c.topic == TOPIC_MISSION}
    if not ids:
        return None
    summary = inp.summary
    assert summary is not None  # a finished input: _from_summary read it
    best: tuple[int, bytes] | None = None
    for index in sorted(summary.chunk_indexes, key=lambda c: c.message_start_time):
        if best is not None and index.message_start_time > best[0]:
            break
        if index.message_index_offsets and not ids & index.message_index_offsets.keys():
            continue
        for log_time, channel_id, _, data in _read_chunk(inp, index.chunk_start_offset):
            if channel_id in ids and (best is None or log_time < best[0]):
                best = (log_time, data)
    return None if best is None else best[1]


def _read_chunk(inp: _Input, offset: int) -> list[_Stored]:
    """The messages of the chunk record at ``offset``, in the chunk's order."""
    try:
        inp.file.seek(offset + _RECORD_HEAD.size)
        chunk = Chunk.read(ReadDataStream(inp.file))
        stream, length = get_chunk_data_stream(chunk, validate_crc=not inp.validated)
        return chunk_messages(stream.read(length))
    except Exception as e:  # a damaged chunk in a file that claims to be finished
        raise MergeError(
            f"{inp.path}: the chunk at byte {offset} cannot be read ({type(e).__name__}: {e}); "
            f"the file is damaged ('swarm log recover' keeps what precedes it)"
        ) from e


_Stored = tuple[int, int, int, bytes]
"""A message as stored: log time ns, channel id, publish time ns, data."""
_MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A Message record's fields before its data: channel id, sequence, log and publish time."""
_OP_MESSAGE = int(Opcode.MESSAGE)


def chunk_messages(records: bytes) -> list[_Stored]:
    """The Message records among a decompressed chunk's ``records``, as stored.

    The ``mcap`` package's ``breakup_chunk`` gives the same messages (the tests hold the
    two equal on the Recorder's chunks) but reads every field through a stream object,
    three quarters of the merge's time; this reads a message's fixed fields with one
    struct call. Other records (the chunk's schemas and channels, already known from
    the summary or the walk) are stepped over. ValueError for a record cut short.
    """
    out: list[_Stored] = []
    head = _RECORD_HEAD.unpack_from
    fields = _MESSAGE_HEAD.unpack_from
    skip = _RECORD_HEAD.size
    fixed = _MESSAGE_HEAD.size
    pos, size = 0, len(records)
    while pos < size:
        if pos + skip > size:
            raise ValueError(f"a record head cut short at byte {pos} of the chunk")
        opcode, length = head(records, pos)
        body = pos + skip
        pos = body + length
        if pos > size:
            raise ValueError(f"a record at byte {body - skip} runs past the chunk's end")
        if opcode == _OP_MESSAGE:
            if length < fixed:
                raise ValueError(f"a message record of {length} bytes at byte {body - skip}")
            channel_id, _, log_time, publish_time = fields(records, body)
            out.append((log_time, channel_id, publish_time, records[body + fixed : pos]))
    return out


def _write(
    out: Path, opened: list[_Input], plan: _Plan, chunk_size: int, warnings: list[str]
) -> MergeReport:
    tmp = out.with_name(f"{out.name}.{os.getpid()}.part")
    try:
        stream = tmp.open("xb")
    except OSError as e:
        raise MergeError(f"cannot write {tmp}: {e.strerror or e}") from e
    guarded = _GuardedStream(stream, 0)
    context = foxglove.Context()
    channels: dict[str, foxglove.Channel] = {}
    writer = None
    done = False
    try:
        options = MCAPWriteOptions(profile="", chunk_size=chunk_size, compression_threads=0)
        writer = foxglove.open_mcap(guarded, context=context, writer_options=options)
        schemas: dict[tuple[str, str, bytes], foxglove.Schema] = {}
        for topic, (_, encoding, name, schema_encoding, data) in plan.keys.items():
            schema = None
            if name or schema_encoding or data:
                schema = schemas.setdefault(
                    (name, schema_encoding, data),
                    foxglove.Schema(name=name, encoding=schema_encoding, data=data),
                )
            channels[topic] = foxglove.Channel(
                topic,
                schema=schema,
                message_encoding=encoding,
                context=context,
                metadata=plan.metadata[topic] or None,
            )
        n_metadata, n_attachments = _copy_extras(writer, opened)
        counts, firsts, lasts, republished = _merge_messages(opened, plan, channels)
        writer.write_metadata(MERGE_METADATA, _provenance(opened, counts))
        _check(guarded, tmp, "write")
        writer.close()
        _check(guarded, tmp, "finish")
        stream.flush()
        os.fsync(stream.fileno())
        stream.close()
        _rename_into_place(tmp, out)
        done = True
    except (RuntimeError, OSError) as e:  # the SDK's own (its stream's are kept apart), sync
        _check(guarded, tmp, "write")
        reason = (e.strerror if isinstance(e, OSError) else None) or str(e)
        raise MergeError(f"cannot write {tmp}: {reason}") from e
    finally:
        for channel in channels.values():
            channel.close()
            foxglove.channel._channels_by_id.pop(channel.id(), None)
        if not done:
            if writer is not None:  # now, not at its collection, into a file still open
                with contextlib.suppress(RuntimeError):
                    writer.close()
            with contextlib.suppress(OSError, ValueError):
                stream.close()
            with contextlib.suppress(OSError):
                tmp.unlink()
    for inp, n in zip(opened, republished, strict=True):
        if n:
            warnings.append(
                f"{inp.path}: {n} messages had a publish time other than their log time; "
                "the merged file gives each its log time, as the Recorder does"
            )
    if not any(TOPIC_MISSION in ids.values() for ids in plan.of_input):
        warnings.append(
            f"no input holds {TOPIC_MISSION}: Foxglove reads the merged file, 'swarm log' "
            "needs the central part's log among the inputs"
        )
    reports = tuple(
        InputReport(inp.path, counts[k], firsts[k], lasts[k], inp.complete, inp.stopped_at)
        for k, inp in enumerate(opened)
    )
    starts = [t for t in firsts if t is not None]
    ends = [t for t in lasts if t is not None]
    return MergeReport(
        output=out,
        inputs=reports,
        messages=sum(counts),
        channels=len(channels),
        metadata=n_metadata,
        attachments=n_attachments,
        start_ns=min(starts) if starts else None,
        end_ns=max(ends) if ends else None,
        warnings=tuple(warnings),
    )


def _check(guarded: _GuardedStream, tmp: Path, what: str) -> None:
    e = guarded.error
    if e is not None:
        reason = (e.strerror if isinstance(e, OSError) else None) or str(e)
        raise MergeError(f"cannot {what} {tmp}: {reason}") from e


def _rename_into_place(tmp: Path, out: Path) -> None:
    """``tmp`` becomes ``out``, never over a file that appeared there meanwhile."""
    try:
        os.link(tmp, out)  # fails if out exists: no overwrite, whatever came first
    except FileExistsError as e:
        raise MergeError(f"{out} appeared while merging: not overwritten") from e
    except OSError:  # a file system without hard links: check, then rename
        if os.path.lexists(out):
            raise MergeError(f"{out} appeared while merging: not overwritten") from None
        os.replace(tmp, out)
        return
    tmp.unlink()


def _copy_extras(writer: Any, opened: list[_Input]) -> tuple[int, int]:
    """Metadata and attachments of every input, each distinct one once; their counts."""
    seen_metadata: set[tuple[str, tuple[tuple[str, str], ...]]] = set()
    seen_attachments: set[tuple] = set()
    for inp in opened:
        for m in inp.metadata:
            identity = (m.name, tuple(sorted(m.metadata.items())))
            if identity in seen_metadata or not m.metadata:
                continue
            seen_metadata.add(identity)
            writer.write_metadata(m.name, dict(m.metadata))
        for offset, identity in inp.attachments:
            if identity in seen_attachments:
                continue
            seen_attachments.add(identity)
            a = _record_at(inp.file, offset, Attachment)
            writer.attach(
                log_time=a.log_time,
                create_time=a.create_time,
                name=a.name,
                media_type=a.media_type,
                data=a.data,
            )
    return len(seen_metadata), len(seen_attachments)


def _provenance(opened: list[_Input], counts: list[int]) -> dict[str, str]:
    rows = [
        {"file": inp.path.name, "messages": n, "complete": inp.complete}
        for inp, n in zip(opened, counts, strict=True)
    ]
    return {"inputs": orjson.dumps(rows).decode(), "writer": "swarm log merge"}


def _merge_messages(
    opened: list[_Input], plan: _Plan, channels: dict[str, foxglove.Channel]
) -> tuple[list[int], list[int | None], list[int | None], list[int]]:
    """Write every message of every input in log-time order; per input: count, first and
    last log time, messages whose publish time was not their log time.

    The heap holds (log time, input, chunk offset, index, messages): a chunk not read yet
    has index -1 and no messages, keyed by its first log time; once read, its messages
    (sorted by log time, stably) are one entry keyed by the next one to write. Messages
    are written from the top entry for as long as they come before every other entry,
    so the heap is touched about once per chunk when the inputs' times interleave little.
    """
    k_count = len(opened)
    counts = [0] * k_count
    firsts: list[int | None] = [None] * k_count
    lasts: list[int | None] = [None] * k_count
    republished = [0] * k_count
    bases = [{cid: channels[topic].base for cid, topic in ids.items()} for ids in plan.of_input]
    heap: list[tuple[int, int, int, int, list[tuple[int, Any, bytes]] | None]] = [
        (start, k, offset, -1, None) for k, inp in enumerate(opened) for start, offset in inp.chunks
    ]
    heapq.heapify(heap)
    while heap:
        t, k, offset, i, run = heap[0]
        if run is None:
            run = _chunk_run(opened[k], offset, bases[k], republished, k)
            if run:
                heapq.heapreplace(heap, (run[0][0], k, offset, 0, run))
            else:
                heapq.heappop(heap)
            continue
        if len(heap) == 1:
            bound = None
        elif len(heap) == 2 or heap[1] < heap[2]:
            bound = heap[1][:3]
        else:
            bound = heap[2][:3]
        n = len(run)
        j = i
        if firsts[k] is None:
            firsts[k] = t
        while True:
            log_time, base, data = run[j]
            base.log(data, log_time)
            j += 1
            if j == n or (bound is not None and (run[j][0], k, offset) > bound):
                break
        counts[k] += j - i
        lasts[k] = run[j - 1][0]  # the output's times never go back: the latest yet
        if j == n:
            heapq.heappop(heap)
        else:
            heapq.heapreplace(heap, (run[j][0], k, offset, j, run))
    return counts, firsts, lasts, republished


def _chunk_run(
    inp: _Input, offset: int, bases: dict[int, Any], republished: list[int], k: int
) -> list[tuple[int, Any, bytes]]:
    """The chunk's messages as (log time, output channel, bytes), in log-time order."""
    stored = _read_chunk(inp, offset)
    try:
        run = [(t, bases[cid], data) for t, cid, _, data in stored]
    except KeyError as e:
        raise MergeError(
            f"{inp.path}: a message of channel {e.args[0]} in the chunk at byte {offset}, "
            "a channel the file does not describe"
        ) from None
    republished[k] += sum(1 for t, _, published, _ in stored if published != t)
    run.sort(key=_log_time)
    return run


def _log_time(item: tuple[int, Any, bytes]) -> int:
    return item[0]
