"""The MCAP recorder: Foxglove schemas, round trip, crash safety, and the review tools."""

import errno
import io
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import foxglove
import foxglove.channel
import jsonschema
import numpy as np
import orjson
import pytest
from helpers import REPO, start_swarm, swarm_env, wait_until
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from sitl_client import stop

from flightlog.errors import LogFileError, RecorderError
from flightlog.logfile import read_run, recover
from flightlog.recorder import Recorder
from flightlog.schemas import FOXGLOVE, OURS, schema_text
from flightlog.trajectory import VECTOR_SERIES
from scenarios import load_scenario
from scenarios.record import recorded_run
from swarm_core.codec import obstacles_to_records, params_to_record

WAIT_S = 60.0

ALL_SHAPES = """
name = "shapes"
description = "every obstacle shape, a range limit and the normal term"
[run]
duration_s = 12.0
[sensing]
comm_range_m = 25.0
[obstacle]
normal_enabled = true
[goal]
position_enu_m = [80.0, 0.0, 10.0]
[[obstacles]]
shape = "sphere"
centre_enu_m = [30.0, 2.0, 10.0]
radius_m = 2.0
[[obstacles]]
shape = "sphere"
centre_enu_m = [40.0, -12.0, 10.0]
[[obstacles]]
shape = "cylinder"
centre_en_m = [50.0, 10.0]
radius_m = 3.0
z_min_m = 0.0
z_max_m = 30.0
[[obstacles]]
shape = "box"
min_enu_m = [60.0, -20.0, 0.0]
max_enu_m = [62.0, -8.0, 25.0]
[agents]
positions_enu_m = [[0.0, 0.0, 10.0], [10.0, 5.0, 10.0], [5.0, -12.0, 10.0], [-40.0, 0.0, 10.0]]
"""


@pytest.fixture(scope="module")
def shapes_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("shapes")
    (d / "shapes.toml").write_text(ALL_SHAPES)
    s = load_scenario(d / "shapes.toml")
    tr = recorded_run(s, d / "run.mcap", start_ns=1_700_000_000_000_000_000)
    return s, tr, d / "run.mcap"


def _messages(path):
    with open(path, "rb") as f:
        yield from make_reader(f).iter_messages()


def test_every_message_validates_against_its_schema(shapes_run):
    _, _, path = shapes_run
    validators = {
        name: jsonschema.Draft202012Validator(json.loads(schema_text(name)))
        for name in FOXGLOVE + OURS
    }
    seen = {}
    for schema, channel, message in _messages(path):
        assert schema.encoding == "jsonschema"
        assert channel.message_encoding == "json"
        assert schema.data == schema_text(schema.name)  # the official text is in the file
        validators[schema.name].validate(orjson.loads(message.data))
        seen[schema.name] = seen.get(schema.name, 0) + 1
    live_only = {"swarm.MavlinkPacket", "swarm.MavlinkPackets"}  # a packet, their batch
    assert set(seen) == set(FOXGLOVE) | set(OURS) - live_only


def test_foxglove_schemas_are_the_official_ones():
    official = REPO.parent / "shared" / "reference" / "foxglove-schemas"
    if not official.is_dir():
        pytest.skip("shared/reference not beside the repository")
    for name in FOXGLOVE:
        assert schema_text(name) == (official / f"{name.split('.')[1]}.json").read_bytes()


def test_scene_draws_real_shapes_and_only_links_in_range(shapes_run):
    _s, tr, path = shapes_run
    scene = next(orjson.loads(m.data) for _, c, m in _messages(path) if c.topic == "/swarm/scene")
    ents = {e["id"]: e for e in scene["entities"]}
    obs = ents["obstacles"]
    assert len(obs["spheres"]) == 2
    assert len(obs["cylinders"]) == 1
    assert len(obs["cubes"]) == 1
    assert obs["spheres"][0]["size"]["x"] == pytest.approx(4.0)  # a 2 m radius ball
    assert obs["cylinders"][0]["size"] == {"x": 6.0, "y": 6.0, "z": 30.0}
    assert obs["cubes"][0]["size"] == {"x": 2.0, "y": 12.0, "z": 25.0}
    # Vehicle 4 starts 40 m from the others, beyond the 25 m range: no link to it.
    pos = tr.pos_enu_m[0]
    points = [(p["x"], p["y"], p["z"]) for p in ents["links"]["lines"][0]["points"]]
    assert tuple(pos[3]) not in points
    assert len(points) == 2 * 3  # the three pairs among vehicles 1-3
    assert len(ents["vehicles"]["spheres"]) == 4


def test_positions_read_back_equal_the_runners(shapes_run):
    _, tr, path = shapes_run
    log = read_run(path)
    np.testing.assert_array_equal(log.trajectory.pos_enu_m, tr.pos_enu_m)
    np.testing.assert_array_equal(log.trajectory.cmd_enu_mps, tr.cmd_enu_mps)
    np.testing.assert_array_equal(log.trajectory.k_pot, tr.k_pot)
    np.testing.assert_allclose(log.trajectory.t_s, tr.t_s, atol=1e-9)
    assert log.params.sensing.comm_range_m == 25.0
    assert len(log.obstacles) == 4
    events = [e[2] for e in log.events]
    assert events[0] == "mission shapes started with 4 vehicles"
    # its 12 m box stands across the line to the goal: the run flies a planned path
    assert events[1].startswith("planned around the obstacles: obstacle")
    assert events[2] == "vehicle 4 starts out of range of the others"


def test_the_mission_record_is_the_scenario_through_the_one_codec(shapes_run):
    s, tr, path = shapes_run
    log = read_run(path)
    assert log.params == s.params
    assert obstacles_to_records(log.obstacles) == obstacles_to_records(s.obstacles)
    assert log.mission["params"] == params_to_record(s.params)
    assert log.mission["obstacles"] == obstacles_to_records(s.obstacles)
    assert log.mission["name"] == "shapes"
    assert log.mission["description"] == s.description
    assert log.mission["source"] == str(s.source)
    assert log.mission["backend"] == "quad"
    assert log.mission["control_rate_hz"] == 1.0 / s.dt_s
    for name in (*VECTOR_SERIES, "k_pot", "n_neighbours"):
        np.testing.assert_array_equal(getattr(log.trajectory, name), getattr(tr, name), name)


def test_map_fixes_are_geodetic_positions_from_home(shapes_run):
    s, _tr, path = shapes_run
    fixes = [orjson.loads(m.data) for _, c, m in _messages(path) if c.topic == "/vehicles/2/fix"]
    first = fixes[0]
    assert first["latitude"] == pytest.approx(s.home.lat_deg + 5.0 / 111_000, abs=2e-6)
    assert first["longitude"] > s.home.lon_deg  # 10 m east
    assert first["altitude"] == pytest.approx(s.home.alt_m + 10.0, abs=0.01)


def test_recorder_rejects_a_topic_with_two_schemas(tmp_path):
    with Recorder.create(tmp_path / "x.mcap") as rec:
        rec.write("/a", "foxglove.Log", 1, {"x": 1})
        with pytest.raises(RecorderError, match="/a"):
            rec.write("/a", "swarm.Metrics", 2, {"x": 1})
    with pytest.raises(RecorderError, match="cannot create"):
        Recorder.create(tmp_path / "x.mcap" / "inside-a-file.mcap")


def test_recover_of_a_finished_file_keeps_everything(shapes_run, tmp_path):
    _, _, path = shapes_run
    report = recover(path, tmp_path / "copy.mcap")
    assert report.complete
    total = sum(1 for _ in _messages(path))
    assert report.messages == total
    assert sum(1 for _ in _messages(tmp_path / "copy.mcap")) == total
    with pytest.raises(LogFileError, match="differ"):
        recover(path, path)


WRITER = """
import sys, time
from flightlog.recorder import Recorder
rec = Recorder.create(sys.argv[1], flush_period_s=1.0)
k = 0
deadline = time.monotonic() + 120
while time.monotonic() < deadline:  # bounded: the test kills it long before
    rec.write("/events", "foxglove.Log", time.time_ns(), {"k": k, "pad": "x" * 200})
    k += 1
    time.sleep(0.002)
"""


def test_sigkill_loses_at_most_about_a_second(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], env=swarm_env())
    try:
        started = time.time_ns()
        wait_until(lambda: path.exists() and path.stat().st_size > 0, WAIT_S, "the log file")
        wait_until(lambda: time.time_ns() - started > 3.5e9, WAIT_S, "3.5 s of recording")
        killed_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        stop(proc)
    with pytest.raises(LogFileError, match="recover"):
        read_run(path)
    report = recover(path, tmp_path / "recovered.mcap")
    assert not report.complete
    msgs = [
        (m.log_time, orjson.loads(m.data)["k"])
        for _, _, m in _messages(tmp_path / "recovered.mcap")
    ]
    assert report.messages == len(msgs) > 100
    ks = [k for _, k in msgs]
    assert ks == list(range(len(ks)))  # nothing missing before the cut
    lost_s = (killed_ns - msgs[-1][0]) / 1e9
    assert lost_s < 1.6, f"lost the last {lost_s:.2f} s"


def test_sigterm_finishes_the_file(tmp_path):
    out = tmp_path / "run"
    proc = start_swarm(
        *("scenario", "run", "case1", "--duration", "3600", "--out", str(out)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    mcap_path = out / "run.mcap"
    try:
        wait_until(
            lambda: mcap_path.exists() and mcap_path.stat().st_size > 200_000, WAIT_S, "recording"
        )
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=30)
    finally:
        stop(proc)
    assert rc == 143
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        count = sum(1 for _ in reader.iter_messages())
    assert count > 1000
    log = read_run(mcap_path)
    assert log.events[-1][2].startswith("aborted")
    assert "SIGTERM" in log.events[-1][2]


def _swarm(*args):
    return subprocess.run(
        [sys.executable, "-m", "swarm_cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=swarm_env(),
    )


def test_log_tools_on_a_case4_run(tmp_path):
    out = _swarm("scenario", "run", "case4", "--out", str(tmp_path / "r"))
    assert out.returncode == 0, out.stderr
    path = tmp_path / "r" / "run.mcap"
    info = _swarm("log", "info", str(path), "--json")
    assert info.returncode == 0, info.stderr
    facts = json.loads(info.stdout)
    assert facts["outcome"] == "arrived"
    assert facts["vehicles"] == [1, 2, 3]
    assert facts["topics"]["/swarm/poses"]["rate_hz"] == pytest.approx(20.0)
    assert facts["min_separation"]["m"] > 0
    assert facts["time_to_goal_s"] < facts["duration_s"]
    text = _swarm("log", "info", str(path))
    assert "outcome          arrived" in text.stdout
    plot = _swarm("log", "plot", str(path), "-o", str(tmp_path / "fig"))
    assert plot.returncode == 0, plot.stderr
    import matplotlib.image as mpimg

    pngs = sorted((tmp_path / "fig").glob("*.png"))
    assert len(pngs) == 5
    for png in pngs:
        img = mpimg.imread(png)
        assert img.shape[0] > 300
        assert img.shape[1] > 300
        assert img[..., :3].std() > 0.02
    export = _swarm("log", "export", str(path), "--csv", str(tmp_path / "csv"))
    assert export.returncode == 0, export.stderr
    rows = (tmp_path / "csv" / "poses.csv").read_text().splitlines()
    assert rows[0] == "t_s,sysid,x_east_m,y_north_m,z_up_m"
    assert len(rows) == 1 + 1201 * 3
    assert {p.name for p in (tmp_path / "csv").iterdir()} == {
        "poses.csv",
        "commands.csv",
        "metrics.csv",
        "fixes.csv",
        "events.csv",
    }
    fixes = (tmp_path / "csv" / "fixes.csv").read_text().splitlines()
    assert fixes[0] == "t_s,sysid,latitude_deg,longitude_deg,altitude_m"
    assert len(fixes) == 1 + 301 * 3  # 5 Hz over 60 s, three vehicles
    same = _swarm("log", "compare", str(path), str(path), "--json")
    pair = json.loads(same.stdout)
    assert pair["a"] == pair["b"]


def test_log_tools_report_bad_files_in_one_line(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    out = _swarm("log", "info", str(junk))
    assert out.returncode == 2
    assert "junk.mcap" in out.stderr
    assert "Traceback" not in out.stderr
    missing = _swarm("log", "info", str(tmp_path / "nope.mcap"))
    assert missing.returncode == 2
    assert "nope.mcap" in missing.stderr


def test_recover_refuses_what_is_not_an_mcap_file_and_bad_outputs(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"definitely not MCAP")
    with pytest.raises(LogFileError, match="not an MCAP file"):
        recover(junk, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()
    good = tmp_path / "good.mcap"
    with Recorder.create(good) as rec:
        rec.write("/events", "foxglove.Log", 1, {"k": 1})
    with pytest.raises(LogFileError, match="not a directory"):
        recover(good, tmp_path / "missing-dir" / "out.mcap")


def test_a_quiet_recorder_still_flushes_on_time(tmp_path):
    """Without writes, maybe_flush() from the owner's loop keeps the one-second bound."""
    now = [0.0]
    with Recorder.create(tmp_path / "q.mcap", clock=lambda: now[0]) as rec:
        rec.write("/events", "foxglove.Log", 1, {"k": 1})
        size_before = (tmp_path / "q.mcap").stat().st_size
        now[0] = 0.5
        rec.maybe_flush()
        assert (tmp_path / "q.mcap").stat().st_size == size_before  # not yet due
        now[0] = 1.2
        rec.maybe_flush()
        assert (tmp_path / "q.mcap").stat().st_size > size_before  # the chunk is on disk


def test_a_mission_that_never_flew_reads_back_and_says_so(tmp_path):
    from flightlog.review import info, summary_metrics
    from flightlog.telemetry import SwarmTelemetry

    s = load_scenario("case2")
    path = tmp_path / "run.mcap"
    with Recorder.create(path) as rec:
        tel = SwarmTelemetry(
            rec,
            ids=[1, 2, 3],
            params=s.params,
            goal=s.goal,
            obstacles=s.obstacles,
            home=s.home,
            start_ns=time.time_ns(),
            name="never flew",
        )
        tel.finish(4.0, aborted="stopped by SIGTERM")
    log = read_run(path)
    assert log.trajectory.t_s.size == 0
    assert log.trajectory.pos_enu_m.shape == (0, 3, 3)
    facts = info(log)
    assert facts["outcome"].startswith("aborted")
    assert facts["duration_s"] == 0.0
    assert facts["distance_to_goal_m"] is None
    with pytest.raises(LogFileError, match="no flight recorded"):
        summary_metrics(log)
    out = subprocess.run(
        [sys.executable, "-m", "swarm_cli", "log", "plot", str(path), "-o", str(tmp_path / "p")],
        capture_output=True,
        text=True,
        env=swarm_env(),
        timeout=60,
    )
    assert out.returncode == 2
    assert "no flight recorded" in out.stderr


@pytest.mark.parametrize(
    ("spoil", "named"),
    [
        (lambda m: m["params"]["gains"].update(k_xmax=1.0), "params.gains: unknown key 'k_xmax'"),
        (lambda m: m["obstacles"][2].update(shape="cone"), "obstacles[2]: 'shape' must be one of"),
    ],
)
def test_a_damaged_mission_record_is_refused_naming_the_file_and_the_key(
    shapes_run, tmp_path, spoil, named
):
    _, _, path = shapes_run
    mission = read_run(path).mission
    spoil(mission)
    bad = tmp_path / "bad.mcap"
    with Recorder.create(bad) as rec:
        rec.write("/swarm/mission", "swarm.Mission", 1_700_000_000_000_000_000, mission)
    with pytest.raises(LogFileError) as err:
        read_run(bad)
    assert str(bad) in str(err.value)
    assert named in str(err.value)


# The recorder writes through foxglove-sdk's MCAP writer: what it promises on top of the round
# trip above (failing disks, independent recorders, the file Foxglove opens, older files).

EVENT = {"timestamp": {"sec": 1, "nsec": 2}, "level": 2, "message": "m", "name": "n"}


class _FailingStream(io.BytesIO):
    """A seekable stream whose writes fail (EIO) after the first ``good`` ones."""

    name = "failing.mcap"

    def __init__(self, good: int) -> None:
        super().__init__()
        self.good = good

    def write(self, data) -> int:
        if self.good <= 0:
            raise OSError(errno.EIO, "Input/output error")
        self.good -= 1
        return super().write(data)


def test_a_full_disk_is_one_recorder_error_naming_the_file(caplog, capfd):
    caplog.set_level(logging.DEBUG)
    rec = Recorder.create("/dev/full")
    rec.write("/events", "foxglove.Log", 1, EVENT)  # into the buffers
    with pytest.raises(RecorderError, match="cannot flush log file /dev/full: No space left"):
        rec.flush()
    with pytest.raises(RecorderError, match="/dev/full: No space left on device"):
        rec.write("/events", "foxglove.Log", 2, EVENT)
    with pytest.raises(RecorderError, match="cannot finish log file /dev/full: No space left"):
        rec.close()
    rec.close()  # once closed, closed
    assert not [r for r in caplog.records if r.name.startswith("foxglove")]  # no log lines
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("good", [0, 1, 3, 6])
def test_a_stream_whose_writes_fail_raises_from_the_next_call(caplog, good):
    """Whenever the stream fails (its header, a chunk, the summary), the recorder says so."""
    caplog.set_level(logging.DEBUG)

    def record() -> None:
        rec = Recorder(_FailingStream(good), chunk_size=200)
        for k in range(200):
            rec.write("/events", "foxglove.Log", k, EVENT)
        rec.close()

    with pytest.raises(RecorderError, match=r"failing\.mcap: Input/output error"):
        record()
    assert not [r for r in caplog.records if r.name.startswith("foxglove")]


def test_a_stream_closed_under_the_recorder_raises_recorder_errors(tmp_path):
    stream = (tmp_path / "c.mcap").open("wb")
    rec = Recorder(stream)
    rec.write("/events", "foxglove.Log", 1, EVENT)
    stream.close()
    with pytest.raises(RecorderError, match=r"c\.mcap: write to closed file"):
        rec.flush()
    with pytest.raises(RecorderError, match="cannot finish log file"):
        rec.close()


def test_a_stream_that_cannot_seek_is_refused_at_once():
    read_end, write_end = os.pipe()
    os.close(read_end)
    with os.fdopen(write_end, "wb") as pipe, pytest.raises(RecorderError, match="not seekable"):
        Recorder(pipe)


def test_recorders_are_independent_and_leave_the_default_context_alone(tmp_path):
    default_sink = io.BytesIO()
    default_writer = foxglove.open_mcap(default_sink)  # the SDK's global context
    threads = threading.active_count()
    tasks = len(os.listdir("/proc/self/task"))
    a, b = Recorder.create(tmp_path / "a.mcap"), Recorder.create(tmp_path / "b.mcap")
    for k in range(50):
        a.write("/events", "foxglove.Log", k, EVENT)
        b.write("/swarm/metrics", "swarm.Metrics", k, {"t_s": k})
        b.write("/events", "foxglove.Log", k, EVENT)
    assert len(os.listdir("/proc/self/task")) == tasks  # compression on the caller's thread
    assert threading.active_count() == threads
    a.close()
    b.close()
    default_writer.close()
    topics = {
        name: [c.topic for _, c, _ in _messages(tmp_path / name)] for name in ("a.mcap", "b.mcap")
    }
    assert topics["a.mcap"] == ["/events"] * 50
    assert sorted(set(topics["b.mcap"])) == ["/events", "/swarm/metrics"]
    assert len(topics["b.mcap"]) == 100
    summary = make_reader(io.BytesIO(default_sink.getvalue())).get_summary()
    assert summary is not None
    assert summary.statistics.message_count == 0
    assert not summary.channels


def test_closed_recorders_release_their_channels():
    """The service opens a recorder per mission: nothing may pile up across missions."""

    def rss_mb() -> float:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6

    def missions(n: int) -> None:
        for k in range(n):
            with Recorder(io.BytesIO()) as rec:
                for topic in range(20):
                    rec.write(f"/vehicles/{topic}/command", "swarm.VelocityCommand", k, {"k": k})

    missions(20)  # the allocator's first growth
    registry = len(foxglove.channel._channels_by_id)
    before = rss_mb()
    missions(200)
    assert len(foxglove.channel._channels_by_id) == registry
    assert rss_mb() - before < 20.0  # 4000 channels kept would be well over (measured: 0)


def test_the_file_is_the_mcap_foxglove_opens(tmp_path):
    path = tmp_path / "f.mcap"
    with Recorder.create(path, chunk_size=4096) as rec:
        for k in range(300):
            rec.write("/events", "foxglove.Log", 1_000 + k, EVENT)
            rec.write("/vehicles/1/fix", "foxglove.LocationFix", 1_000 + k, {"latitude": 1.0})
            rec.write("/vehicles/2/fix", "foxglove.LocationFix", 1_000 + k, {"latitude": 2.0})
    assert rec.messages_written == 900
    with path.open("rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=False))
    assert header.profile == ""
    assert header.library.startswith("foxglove-sdk-python/")
    assert summary is not None
    assert summary.statistics.message_count == 900
    assert summary.statistics.message_start_time == 1_000
    assert summary.statistics.message_end_time == 1_299
    assert len(summary.chunk_indexes) > 1  # several chunks, each indexed
    assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
    # One schema per name (jsonschema, our text), one json channel per topic.
    names = sorted(s.name for s in summary.schemas.values())
    assert names == ["foxglove.LocationFix", "foxglove.Log"]
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    assert all(s.data == schema_text(s.name) for s in summary.schemas.values())
    assert sorted(c.topic for c in summary.channels.values()) == [
        "/events",
        "/vehicles/1/fix",
        "/vehicles/2/fix",
    ]
    assert all(c.message_encoding == "json" for c in summary.channels.values())
    assert [m.log_time for _, c, m in messages if c.topic == "/events"] == list(range(1000, 1300))
    assert all(m.publish_time == m.log_time for _, _, m in messages)
    assert next(orjson.loads(m.data) for _, c, m in messages if c.topic == "/events") == EVENT


def _rewrite_the_old_way(src, dst):
    """``src`` rewritten as the recorder wrote files before foxglove-sdk: the ``mcap`` package's
    writer, one sequence over all topics from 0, library 'swarm-gcs'."""
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        writer = Writer(f_out, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        writer.start(profile="", library="swarm-gcs")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for sequence, (schema, channel, message) in enumerate(
            make_reader(f_in).iter_messages(log_time_order=False)
        ):
            if schema.name not in schemas:
                schemas[schema.name] = writer.register_schema(
                    name=schema.name, encoding="jsonschema", data=schema.data
                )
            if channel.topic not in channels:
                channels[channel.topic] = writer.register_channel(
                    topic=channel.topic, message_encoding="json", schema_id=schemas[schema.name]
                )
            writer.add_message(
                channel_id=channels[channel.topic],
                log_time=message.log_time,
                publish_time=message.log_time,
                data=message.data,
                sequence=sequence,
            )
        writer.finish()


def test_swarm_log_still_reads_files_of_the_old_writer(shapes_run, tmp_path):
    _, tr, path = shapes_run
    old = tmp_path / "old.mcap"
    _rewrite_the_old_way(path, old)
    with old.open("rb") as f:
        assert make_reader(f).get_header().library == "swarm-gcs"
    log = read_run(old)
    np.testing.assert_array_equal(log.trajectory.pos_enu_m, tr.pos_enu_m)
    assert log.events == read_run(path).events
    new_info, old_info = (_swarm("log", "info", str(p), "--json") for p in (path, old))
    assert old_info.returncode == 0, old_info.stderr
    old_facts, new_facts = json.loads(old_info.stdout), json.loads(new_info.stdout)
    assert old_facts.pop("file") == str(old)
    assert new_facts.pop("file") == str(path)
    assert old_facts == new_facts
    report = recover(old, tmp_path / "old-copy.mcap")
    assert report.complete
    assert report.messages == sum(1 for _ in _messages(old))
