"""``swarm log merge`` and flightlog.merge: one mission recorded by several processes, one file.

The inputs are written by the Recorder itself: a central part (the mission record, the
swarm's poses, events) and two workers, each with its own vehicles' /mavlink/raw packets,
commands and map fixes, all three writing the shared /events.
"""

from __future__ import annotations

import errno
import hashlib
import io
import tempfile
from pathlib import Path

import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream

from flightlog import merge as merge_module
from flightlog.errors import FlightLogError, LogFileError
from flightlog.logfile import read_run
from flightlog.merge import MERGE_METADATA, MergeError, chunk_messages, merge_logs
from flightlog.recorder import TOPIC_EVENTS, TOPIC_MAVLINK_RAW, Recorder, topic_command, topic_fix
from flightlog.review import info
from flightlog.telemetry import SwarmTelemetry
from scenarios import load_scenario
from swarm_cli.main import main

T0_NS = 1_700_000_000_000_000_000
TICK_NS = 50_000_000  # 20 Hz
TICKS = 40
IDS = (1, 2, 3, 4)
WORKERS = {1: (1, 2), 2: (3, 4)}


def _event(t_ns: int, text: str) -> dict:
    return {
        "timestamp": {"sec": t_ns // 10**9, "nsec": t_ns % 10**9},
        "level": 2,
        "message": text,
        "name": "swarm",
        "file": "",
        "line": 0,
    }


def _pose(x: float) -> dict:
    return {
        "position": {"x": x, "y": 0.0, "z": 10.0},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
    }


def _command(sysid: int, k: int) -> dict:
    v = [0.1 * sysid, 0.01 * k, 0.0]
    return {
        "velocity_enu_mps": v,
        "command_enu_mps": v,
        "outer_enu_mps": v,
        "r_pot_enu_mps": [0.0, 0.0, 0.0],
        "obstacle_enu_mps": [0.0, 0.0, 0.0],
        "normal_enu_mps": [0.0, 0.0, 0.0],
        "k_pot": 1.0,
        "n_neighbours": 3,
    }


def _fix(sysid: int) -> dict:
    return {
        "timestamp": {"sec": 0, "nsec": 0},
        "frame_id": f"vehicle_{sysid}",
        "latitude": 47.0 + sysid * 1e-5,
        "longitude": 8.0,
        "altitude": 500.0,
        "position_covariance": [0.0] * 9,
        "position_covariance_type": 0,
    }


def _packet(t_ns: int, sysid: int, k: int, direction: str) -> dict:
    return {
        "timestamp": {"sec": t_ns // 10**9, "nsec": t_ns % 10**9},
        "direction": direction,
        "link": f"udp:{14540 + sysid}",
        "sysid": sysid,
        "msgid": 0,
        "type": "HEARTBEAT",
        "packet_hex": f"fd09000000{sysid:02x}01{k:06x}",
    }


def write_central(rec: Recorder, name: str = "merge test", start_ns: int = T0_NS) -> None:
    """The central part's topics: the mission record, the swarm's poses, events."""
    s = load_scenario("case2")
    tel = SwarmTelemetry(
        rec,
        ids=list(IDS),
        params=s.params,
        goal=s.goal,
        obstacles=s.obstacles,
        home=s.home,
        start_ns=start_ns,
        name=name,
    )
    for k in range(TICKS):
        t = start_ns + k * TICK_NS
        rec.write("/swarm/poses", "foxglove.PosesInFrame", t, _poses(t, k))
    tel.finish(TICKS * TICK_NS / 1e9)


def _poses(t_ns: int, k: int) -> dict:
    return {
        "timestamp": {"sec": t_ns // 10**9, "nsec": t_ns % 10**9},
        "frame_id": "world",
        "poses": [_pose(0.1 * k + i) for i in range(len(IDS))],
    }


def write_worker(rec: Recorder, worker: int, ticks: range = range(TICKS)) -> None:
    """One worker's topics: its vehicles' packets (in and out), commands, fixes; an event."""
    ids = WORKERS[worker]
    for k in ticks:
        t = T0_NS + k * TICK_NS
        if k == ticks.start:
            rec.write(TOPIC_EVENTS, "foxglove.Log", t + 1, _event(t + 1, f"worker {worker} up"))
        for sysid in ids:
            rec.write(
                TOPIC_MAVLINK_RAW,
                "swarm.MavlinkPacket",
                t - 7_000 * sysid,
                _packet(t - 7_000 * sysid, sysid, k, "in"),
            )
            rec.write(topic_command(sysid), "swarm.VelocityCommand", t, _command(sysid, k))
            rec.write(
                TOPIC_MAVLINK_RAW,
                "swarm.MavlinkPacket",
                t + 3_000 * sysid,
                _packet(t + 3_000 * sysid, sysid, k, "out"),
            )
            if k % 4 == 0:
                rec.write(topic_fix(sysid), "foxglove.LocationFix", t, _fix(sysid))


def add_metadata(rec: Recorder, name: str, values: dict[str, str]) -> None:
    """A metadata record in a Recorder's file (the Recorder has no call of its own for it)."""
    rec._writer.write_metadata(name, values)


@pytest.fixture
def mission(tmp_path: Path) -> list[Path]:
    """central.mcap, worker1.mcap, worker2.mcap of one mission, finished files."""
    paths = [tmp_path / "central.mcap", tmp_path / "worker1.mcap", tmp_path / "worker2.mcap"]
    with Recorder.create(paths[0]) as rec:
        write_central(rec)
        add_metadata(rec, "swarm.mission", {"name": "merge test"})
    for worker, path in zip(WORKERS, paths[1:], strict=True):
        with Recorder.create(path) as rec:
            write_worker(rec, worker)
            add_metadata(rec, "swarm.mission", {"name": "merge test"})
            add_metadata(rec, "swarm.worker", {"worker": str(worker)})
            rec._writer.attach(
                log_time=T0_NS,
                create_time=T0_NS,
                name="roster.json",
                media_type="application/json",
                data=orjson.dumps({"ids": list(WORKERS[worker])}),
            )
            rec._writer.attach(
                log_time=T0_NS,
                create_time=T0_NS,
                name="fleet.json",
                media_type="application/json",
                data=b'{"fleet": 4}',
            )
    return paths


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as f:
        return [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]


def _summary(path: Path):
    with path.open("rb") as f:
        return make_reader(f).get_summary()


def _digests(paths: list[Path]) -> dict[Path, str]:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


def test_the_merged_file_holds_every_message_once_in_log_time_order(mission, tmp_path):
    out = tmp_path / "run.mcap"
    report = merge_logs(out, mission)
    merged = _messages(out)
    inputs = [_messages(p) for p in mission]
    assert len(merged) == report.messages == sum(len(m) for m in inputs)
    assert sorted(merged) == sorted(m for msgs in inputs for m in msgs)  # the same bytes
    times = [t for _, t, _ in merged]  # as written, not as a reader sorts them
    assert times == sorted(times)
    assert [i.messages for i in report.inputs] == [len(m) for m in inputs]
    assert all(i.complete for i in report.inputs)
    assert report.start_ns == min(times)
    assert report.end_ns == max(times)
    assert report.warnings == ()


def test_one_channel_per_topic_and_the_inputs_schemas(mission, tmp_path):
    out = tmp_path / "run.mcap"
    report = merge_logs(out, mission)
    summary = _summary(out)
    topics = [c.topic for c in summary.channels.values()]
    assert len(topics) == len(set(topics)) == report.channels
    expected = {c.topic for p in mission for c in _summary(p).channels.values()}
    assert set(topics) == expected
    assert {TOPIC_EVENTS, TOPIC_MAVLINK_RAW, topic_command(4), "/swarm/mission"} <= expected
    counts = {
        summary.channels[cid].topic: n
        for cid, n in summary.statistics.channel_message_counts.items()
    }
    assert counts[TOPIC_EVENTS] == sum(
        1 for p in mission for topic, _, _ in _messages(p) if topic == TOPIC_EVENTS
    )
    given = {(s.name, s.data) for p in mission for s in _summary(p).schemas.values()}
    assert {(s.name, s.data) for s in summary.schemas.values()} == given


def test_swarm_log_reads_the_merged_mission(mission, tmp_path):
    out = tmp_path / "run.mcap"
    merge_logs(out, mission)
    log = read_run(out)
    assert log.mission["name"] == "merge test"
    assert log.start_ns == T0_NS
    assert list(log.trajectory.ids) == list(IDS)
    assert log.trajectory.t_s.size == TICKS
    # the workers' commands line up with the central part's poses, vehicle by vehicle
    assert log.trajectory.cmd_enu_mps[5, 3, 0] == pytest.approx(0.4)
    assert log.trajectory.cmd_enu_mps[7, 0, 1] == pytest.approx(0.07)
    assert all(log.fixes[i].shape == (TICKS // 4, 4) for i in IDS)
    texts = [text for _, _, text in log.events]
    assert "worker 1 up" in texts
    assert "worker 2 up" in texts
    groups = info(log)["topic_groups"]
    assert groups["/vehicles/*/command"]["topics"] == 4
    assert groups["/vehicles/*/command"]["count"] == 4 * TICKS
    assert groups[TOPIC_MAVLINK_RAW]["count"] == 2 * 4 * TICKS


def test_metadata_and_attachments_are_kept_each_distinct_one_once(mission, tmp_path):
    out = tmp_path / "run.mcap"
    report = merge_logs(out, mission)
    with out.open("rb") as f:
        reader = make_reader(f)
        metadata = [(m.name, m.metadata) for m in reader.iter_metadata()]
        attachments = sorted((a.name, a.data) for a in reader.iter_attachments())
    ours = [m for m in metadata if m[0] != MERGE_METADATA]
    assert ours == [
        ("swarm.mission", {"name": "merge test"}),
        ("swarm.worker", {"worker": "1"}),
        ("swarm.worker", {"worker": "2"}),
    ]
    assert report.metadata == 3
    assert attachments == [
        ("fleet.json", b'{"fleet": 4}'),
        ("roster.json", b'{"ids":[1,2]}'),
        ("roster.json", b'{"ids":[3,4]}'),
    ]
    assert report.attachments == 3
    (provenance,) = [m for name, m in metadata if name == MERGE_METADATA]
    rows = orjson.loads(provenance["inputs"])
    assert [r["file"] for r in rows] == [p.name for p in mission]
    assert sum(r["messages"] for r in rows) == report.messages


def test_the_output_is_written_as_the_recorder_writes(mission, tmp_path):
    out = tmp_path / "run.mcap"
    merge_logs(out, mission)
    with out.open("rb") as f:
        header = make_reader(f).get_header()
    with mission[1].open("rb") as f:
        recorders = make_reader(f).get_header()
    assert (header.profile, header.library) == (recorders.profile, recorders.library)
    summary = _summary(out)
    assert summary.chunk_indexes
    assert summary.statistics.message_count > 0
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert max(c.uncompressed_size for c in summary.chunk_indexes) <= (1 << 20) + (1 << 16)
    assert not list(tmp_path.glob("*.part"))


def test_merging_is_stable_and_one_file_merges_to_itself(mission, tmp_path):
    one = tmp_path / "one.mcap"
    report = merge_logs(one, [mission[1]])
    # the file's own order where log times tie, log-time order otherwise (a stable sort)
    assert _messages(one) == sorted(_messages(mission[1]), key=lambda m: m[1])
    assert report.messages == len(_messages(mission[1]))
    again = tmp_path / "again.mcap"
    merge_logs(again, [one, mission[2], mission[0]])  # a merged file merges on
    assert sorted(_messages(again)) == sorted(m for p in mission for m in _messages(p))


def test_equal_log_times_keep_the_order_of_the_inputs(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for path, who in ((a, "a"), (b, "b")):
        with Recorder.create(path) as rec:
            for k in range(3):
                rec.write(TOPIC_EVENTS, "foxglove.Log", 100 + k, _event(100 + k, f"{who}{k}"))
    out = tmp_path / "out.mcap"
    merge_logs(out, [b, a])
    texts = [orjson.loads(d)["message"] for _, _, d in _messages(out)]
    assert texts == ["b0", "a0", "b1", "a1", "b2", "a2"]


def _truncated_worker(path: Path, worker: int) -> tuple[int, int]:
    """What a worker killed mid-write leaves: chunks flushed, the last one cut in two, no
    summary. Returns (messages in the whole chunks, messages written in all)."""
    buf = io.BytesIO()
    rec = Recorder(buf)
    write_worker(rec, worker, range(0, 20))
    rec.flush()
    whole_chunks = rec.messages_written
    flushed = len(buf.getvalue())
    write_worker(rec, worker, range(20, TICKS))
    rec.flush()
    written = rec.messages_written
    path.write_bytes(buf.getvalue()[: flushed + 200])  # 200 bytes into the next chunk
    rec.close()
    return whole_chunks, written


def test_a_truncated_input_is_merged_as_far_as_it_reads_with_a_warning(mission, tmp_path):
    cut = tmp_path / "worker2-killed.mcap"
    whole, written = _truncated_worker(cut, 2)
    assert 0 < whole < written
    out = tmp_path / "run.mcap"
    report = merge_logs(out, [mission[0], mission[1], cut])
    assert len(report.warnings) == 1
    assert str(cut) in report.warnings[0]
    assert "truncated" in report.warnings[0]
    (_, _, third) = report.inputs
    assert (third.complete, third.messages) == (False, whole)
    assert "cut short" in third.stopped_at
    merged = _messages(out)
    assert len(merged) == len(_messages(mission[0])) + len(_messages(mission[1])) + whole
    times = [t for _, t, _ in merged]
    assert times == sorted(times)
    log = read_run(out)  # still the mission: swarm log reads it
    assert list(log.trajectory.ids) == list(IDS)


def test_an_input_killed_right_after_a_flush_loses_nothing(mission, tmp_path):
    buf = io.BytesIO()
    rec = Recorder(buf)
    write_worker(rec, 2)
    rec.flush()
    killed = tmp_path / "worker2-killed.mcap"
    killed.write_bytes(buf.getvalue())
    rec.close()
    out = tmp_path / "run.mcap"
    report = merge_logs(out, [mission[0], mission[1], killed])
    assert report.inputs[2].messages == len(_messages(mission[2]))
    assert not report.inputs[2].complete  # no summary, no end: still named in a warning
    assert len(report.warnings) == 1
    assert str(killed) in report.warnings[0]


def _not_mcap(tmp_path: Path) -> Path:
    p = tmp_path / "notes.mcap"
    p.write_text("not a log\n")
    return p


def _other_schema(tmp_path: Path) -> Path:
    p = tmp_path / "odd.mcap"
    with Recorder.create(p) as rec:
        rec.write(TOPIC_EVENTS, "swarm.Metrics", T0_NS, {"t_s": 0.0})
    return p


def _worker_of(tmp_path: Path, mission: str) -> Path:
    p = tmp_path / "w9.mcap"
    with Recorder.create(p) as rec:
        write_worker(rec, 2)
        add_metadata(rec, "swarm.mission", {"name": mission})
    return p


def _other_mission(tmp_path: Path) -> Path:
    p = tmp_path / "other.mcap"
    with Recorder.create(p) as rec:
        write_central(rec, name="another mission", start_ns=T0_NS + 10**9)
    return p


@pytest.mark.parametrize(
    ("make_inputs", "match"),
    [
        (lambda m, t: [], "nothing to merge"),
        (lambda m, t: [m[0], t / "gone.mcap"], r"cannot read .*gone\.mcap: No such file"),
        (lambda m, t: [m[0], t], r"cannot read .*: not a file"),
        (lambda m, t: [m[0], _not_mcap(t)], r"notes\.mcap: not an MCAP file"),
        (lambda m, t: [m[0], m[1], m[1]], r"worker1\.mcap is given twice"),
        (
            lambda m, t: [m[0], _other_schema(t)],
            r"topic /events is json under foxglove\.Log .* in .*central\.mcap but json under "
            r"swarm\.Metrics .* in .*odd\.mcap",
        ),
        (
            lambda m, t: [m[0], m[1], _other_mission(t)],
            r"central\.mcap and .*other\.mcap are logs of different missions",
        ),
        (
            lambda m, t: [m[1], _worker_of(t, "another mission")],
            r"worker1\.mcap and .*w9\.mcap are logs of different missions \(swarm\.mission",
        ),
    ],
    ids=[
        "no input",
        "missing",
        "directory",
        "not mcap",
        "twice",
        "schema clash",
        "two missions",
        "two missions by metadata",
    ],
)
def test_bad_inputs_are_refused_naming_them_and_nothing_is_written(
    mission, tmp_path, make_inputs, match
):
    inputs = make_inputs(mission, tmp_path)
    before = _digests([p for p in inputs if p.is_file()])
    listing = sorted(tmp_path.iterdir())
    out = tmp_path / "run.mcap"
    with pytest.raises(MergeError, match=match):
        merge_logs(out, inputs)
    assert sorted(tmp_path.iterdir()) == listing  # no output, no temporary file
    assert _digests(list(before)) == before


def test_an_output_that_exists_is_never_overwritten(mission, tmp_path):
    out = tmp_path / "run.mcap"
    out.write_bytes(b"precious")
    with pytest.raises(MergeError, match=r"run\.mcap exists"):
        merge_logs(out, mission)
    assert out.read_bytes() == b"precious"
    with pytest.raises(MergeError, match="is not a directory"):
        merge_logs(tmp_path / "nowhere" / "run.mcap", mission)


def test_a_damaged_chunk_in_a_finished_file_is_an_error_not_a_gap(mission, tmp_path):
    bad = tmp_path / "damaged.mcap"
    data = bytearray(mission[1].read_bytes())
    offset = _summary(mission[1]).chunk_indexes[0].chunk_start_offset
    data[offset + 100] ^= 0xFF  # inside the compressed bytes of the first chunk
    bad.write_bytes(bytes(data))
    listing = sorted(tmp_path.iterdir())
    with pytest.raises(MergeError, match=r"damaged\.mcap: the chunk at byte \d+ cannot be read"):
        merge_logs(tmp_path / "run.mcap", [mission[0], bad])
    assert sorted(tmp_path.iterdir()) == listing


def test_merge_errors_are_flightlog_errors():
    assert issubclass(MergeError, LogFileError)
    assert issubclass(MergeError, FlightLogError)


def test_swarm_log_merge_prints_what_it_merged(mission, tmp_path, capsys):
    cut = tmp_path / "worker2-killed.mcap"
    whole, _ = _truncated_worker(cut, 2)
    out = tmp_path / "run.mcap"
    assert main(["log", "merge", str(out), str(mission[0]), str(mission[1]), str(cut)]) == 0
    printed = capsys.readouterr()
    total = len(_messages(mission[0])) + len(_messages(mission[1])) + whole
    assert f"{out}: {total} messages on" in printed.out
    assert f"{len(_messages(mission[1]))} messages" in printed.out
    assert f"{whole} messages  (truncated: stopped at byte" in printed.out
    assert "s of log time" in printed.out
    assert "warning:" in printed.err
    assert str(cut) in printed.err
    assert main(["log", "merge", str(out), str(mission[0])]) == 2
    assert "swarm log: error:" in capsys.readouterr().err
    assert out.exists()


def test_the_merged_file_reads_whole_record_by_record(mission, tmp_path):
    out = tmp_path / "run.mcap"
    merge_logs(out, mission)
    with out.open("rb") as f:
        kinds = {type(r).__name__ for r in StreamReader(f, validate_crcs=True).records}
    assert {"Header", "Footer", "Statistics", "ChunkIndex", "MetadataIndex"} <= kinds


def test_the_fast_chunk_reader_gives_the_mcap_packages_messages(mission):
    for path in mission:
        with path.open("rb") as f:
            chunks = [r for r in StreamReader(f, emit_chunks=True).records if type(r) is Chunk]
        assert chunks
        for chunk in chunks:
            stream, length = get_chunk_data_stream(chunk, validate_crc=True)
            records = stream.read(length)
            theirs = [
                (m.log_time, m.channel_id, m.publish_time, m.data)
                for m in breakup_chunk(chunk, validate_crc=True)
                if isinstance(m, Message)
            ]
            assert chunk_messages(records) == theirs
            with pytest.raises(ValueError, match="runs past the chunk's end"):
                chunk_messages(records[:-1])


def test_a_truncated_log_of_another_mission_is_refused_too(mission, tmp_path):
    buf = io.BytesIO()
    rec = Recorder(buf)
    write_central(rec, name="another mission", start_ns=T0_NS + 10**9)
    rec.flush()
    killed = tmp_path / "other-killed.mcap"
    killed.write_bytes(buf.getvalue())
    rec.close()
    with pytest.raises(MergeError, match=r"other-killed\.mcap are logs of different missions"):
        merge_logs(tmp_path / "run.mcap", [mission[0], killed])


class _FillingFile:
    """A file that takes ``room`` bytes and then fails as a full disk does."""

    def __init__(self, stream, room: int) -> None:
        self._stream, self._room = stream, room

    def write(self, data) -> int:
        if len(data) > self._room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self._room -= len(data)
        return self._stream.write(data)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def test_a_full_disk_is_one_merge_error_and_leaves_nothing(mission, tmp_path, monkeypatch):
    real = merge_module._GuardedStream
    monkeypatch.setattr(
        merge_module, "_GuardedStream", lambda stream, pos: real(_FillingFile(stream, 4096), pos)
    )
    listing = sorted(tmp_path.iterdir())
    with pytest.raises(MergeError, match=r"cannot write .*run\.mcap\.\d+\.part: No space left"):
        merge_logs(tmp_path / "run.mcap", mission)
    assert sorted(tmp_path.iterdir()) == listing


_WRITES = st.lists(
    st.tuples(st.sampled_from(["/a", "/b", TOPIC_EVENTS]), st.integers(0, 40)), max_size=40
)


@settings(max_examples=40)
@given(inputs=st.lists(_WRITES, min_size=1, max_size=3), chunk_size=st.integers(150, 3000))
def test_any_interleaving_merges_in_log_time_then_input_then_file_order(inputs, chunk_size):
    """Small chunks (several per file, times out of order within and across them) and
    ties: the merged file is every message, sorted by (log time, input, place in file)."""
    with tempfile.TemporaryDirectory() as d:
        paths = []
        expected = []
        for k, writes in enumerate(inputs):
            path = Path(d) / f"in{k}.mcap"
            with Recorder.create(path, chunk_size=chunk_size) as rec:
                for i, (topic, t) in enumerate(writes):
                    rec.write(topic, "foxglove.Log", t, {"k": k, "i": i, "pad": "x" * 40})
                    expected.append((t, k, i, topic))
            paths.append(path)
        report = merge_logs(Path(d) / "out.mcap", paths, chunk_size=chunk_size)
        got = []
        for topic, t, data in _messages(Path(d) / "out.mcap"):
            m = orjson.loads(data)
            got.append((t, m["k"], m["i"], topic))
    assert got == sorted(expected)
    assert report.messages == len(expected)
    assert report.channels == len({topic for _, _, _, topic in expected})
