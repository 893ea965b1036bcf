"""The live bus: one mission's topics reach the log and the live readers alike."""

import io

import numpy as np
import orjson
import pytest
from mcap.reader import make_reader

from flightlog import foxglove as fx
from flightlog.errors import RecorderError
from flightlog.live import LiveBus, Tee, is_fleet_topic
from flightlog.recorder import TOPIC_EVENTS, TOPIC_METRICS, TOPIC_MISSION, TOPIC_POSES, Recorder
from flightlog.telemetry import SwarmTelemetry
from gcs.snapshot import publish_fleet
from swarm_core import Goal, ObstacleSet, SwarmCommand, SwarmParams
from swarm_mavlink.geo import Home

HOME = Home(lat_deg=47.0, lon_deg=8.0, alt_m=400.0)


def _command(n: int) -> SwarmCommand:
    zeros = np.zeros((n, 3))
    return SwarmCommand(
        vel_cmd_enu_mps=np.tile([1.0, 0.0, 0.0], (n, 1)),
        outer_enu_mps=zeros,
        r_pot_enu_mps=zeros,
        k_pot=np.ones(n),
        obstacle_enu_mps=zeros,
        normal_enu_mps=zeros,
        n_neighbours=np.full(n, n - 1),
        centre_enu_m=np.zeros(3),
        delta_av_m=np.full(n, 4.0),
    )


def _telemetry(sink) -> SwarmTelemetry:
    return SwarmTelemetry(
        sink,
        ids=[1, 2, 3],
        params=SwarmParams(),
        goal=Goal(position_enu_m=np.array([50.0, 0.0, 10.0])),
        obstacles=ObstacleSet(),
        home=HOME,
        start_ns=1_000_000_000,
        name="m",
    )


def _tick(telemetry: SwarmTelemetry, t_s: float) -> None:
    pos = np.array([[0.0, 0.0, 10.0], [5.0, 0.0, 10.0], [0.0, 5.0, 10.0]]) + t_s
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    telemetry.tick(t_s, pos, np.zeros((3, 3)), quat, _command(3))


def test_tee_gives_the_bus_what_the_log_gets_and_the_fleet_topics_only_to_the_log():
    bus = LiveBus()
    heard: list[tuple[str, bytes]] = []
    bus.subscribe(lambda topic, _schema, _t, msg: heard.append((topic, msg)))
    stream = io.BytesIO()
    recorder = Recorder(stream)
    telemetry = _telemetry(Tee(recorder, bus.sink("m1")))
    for k in range(3):
        _tick(telemetry, 0.1 * k)
    telemetry.finish(0.3)
    recorder.close()
    logged: dict[str, list] = {}
    for _schema, channel, message in make_reader(io.BytesIO(stream.getvalue())).iter_messages():
        logged.setdefault(channel.topic, []).append(orjson.loads(message.data))
    live_topics = {topic for topic, _ in heard}
    assert live_topics == {t for t in logged if not is_fleet_topic(t)}
    assert {TOPIC_POSES, "/tf"} <= set(logged)
    assert TOPIC_POSES not in live_topics
    latest = bus.latest("m1")
    # The latest live message of a topic is the last one logged, field for field.
    for topic in (TOPIC_METRICS, TOPIC_MISSION, "/vehicles/2/command"):
        assert (
            orjson.loads(orjson.dumps(latest[topic], option=orjson.OPT_SERIALIZE_NUMPY))
            == (logged[topic][-1])
        )
    events = bus.events()
    assert [e["message"] for e in events] == [m["message"] for m in logged[TOPIC_EVENTS]]
    assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
    assert all(e["mission"] == "m1" for e in events)
    assert bus.events(after_seq=events[-2]["seq"]) == events[-1:]
    bus.end("m1")
    assert bus.latest("m1") == {}
    assert bus.missions() == []
    assert len(bus.events()) == len(events)  # the feed outlives the mission


def test_live_sinks_get_the_message_before_a_failing_recorder_raises():
    class Broken:
        def write(self, *_args) -> None:
            raise RecorderError("disk full")

    bus = LiveBus()
    with pytest.raises(RecorderError, match="disk full"):
        Tee(Broken(), bus.sink("m")).write(TOPIC_EVENTS, "foxglove.Log", 5, fx.log(5, 2, "x"))
    assert bus.events()[0]["message"] == "x"


def test_a_failing_subscriber_is_dropped_and_the_others_go_on():
    bus = LiveBus()
    good: list[str] = []

    def bad(*_args) -> None:
        raise ValueError("boom")

    bus.subscribe(bad)
    bus.subscribe(lambda topic, *_: good.append(topic))
    bus.publish("/a", "foxglove.Log", 1, {}, mission="m")
    bus.publish("/b", "foxglove.Log", 2, {}, mission="m")
    assert good == ["/a", "/b"]
    assert bus.subscribed  # the good one is still there
    bus.unsubscribe(good.append)  # not subscribed: no error


def test_events_kept_are_bounded_and_numbered_on():
    bus = LiveBus(events_kept=3)
    for k in range(5):
        bus.publish(TOPIC_EVENTS, "foxglove.Log", k, fx.log(k, 2, f"e{k}"), mission=None)
    assert [e["message"] for e in bus.events()] == ["e2", "e3", "e4"]
    assert [e["seq"] for e in bus.events()] == [3, 4, 5]


def test_fleet_topics_carry_every_placed_vehicle_in_row_order():
    bus = LiveBus()
    rows = [
        {"id": 7, "position_enu_m": [1.0, 2.0, 3.0], "lat_deg": 47.1, "lon_deg": 8.1, "alt_m": 5.0},
        {"id": 3, "position_enu_m": None, "lat_deg": None, "lon_deg": None, "alt_m": None},
        {
            "id": 5,
            "position_enu_m": [4.0, 5.0, 6.0],
            "lat_deg": None,
            "lon_deg": None,
            "alt_m": 1.0,
        },
    ]
    publish_fleet(bus, rows)
    fleet = bus.latest(None)
    poses = fleet[TOPIC_POSES]["poses"]
    assert [[p["position"][k] for k in "xyz"] for p in poses] == [[1, 2, 3], [4, 5, 6]]
    frames = [t["child_frame_id"] for t in fleet["/tf"]["transforms"]]
    assert frames == [fx.vehicle_frame(7), fx.vehicle_frame(5)]
    assert set(fleet) == {TOPIC_POSES, "/tf", "/vehicles/7/fix"}
    assert fleet["/vehicles/7/fix"]["latitude"] == pytest.approx(47.1)


def test_recorder_counts_the_bytes_it_wrote(tmp_path):
    path = tmp_path / "r.mcap"
    recorder = Recorder.create(path)
    recorder.write(TOPIC_EVENTS, "foxglove.Log", 1, fx.log(1, 2, "hello"))
    recorder.flush()
    assert 0 < recorder.bytes_written <= path.stat().st_size
    recorder.close()
    assert recorder.bytes_written == path.stat().st_size


class _DiskFullAfter:
    """A recorder whose disk fills after ``n`` messages."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.closed = False

    def write(self, *_args) -> None:
        if self.n <= 0:
            raise RecorderError("cannot write log file run.mcap: No space left on device")
        self.n -= 1

    def close(self) -> None:
        self.closed = True
        raise RecorderError("cannot finish log file run.mcap: No space left on device")


def test_a_full_disk_stops_the_recording_not_the_live_view():
    from types import SimpleNamespace

    from gcs.mission.recording import MissionRecording
    from gcs.runlog import RunLog

    bus = LiveBus()
    disk = _DiskFullAfter(3)  # the mission record and the start line, then one more
    telemetry = _telemetry(Tee(disk, bus.sink("m")))
    recording = MissionRecording(telemetry, "m")
    recording.event(0.5, fx.LOG_INFO, "first")
    recording.event(1.0, fx.LOG_INFO, "the disk is full now")  # the recorder raises
    assert recording.telemetry is None  # not recording: RawLog and the log's end know it
    assert "No space left" in recording.error
    recording.event(2.0, fx.LOG_WARNING, "vehicle 2 lost contact with the swarm")
    messages = [e["message"] for e in bus.events()]
    assert messages[-3:] == [
        "the disk is full now",  # the live part had it before the disk refused it
        "recording stopped: cannot write log file run.mcap: No space left on device",
        "vehicle 2 lost contact with the swarm",
    ]
    assert disk.n == 0  # nothing more reached the recorder
    mission = SimpleNamespace(telemetry=None, recording=recording, clock_s=3.0, log_error="x")
    RunLog(disk, telemetry).finish(mission, aborted="aborted by the operator")
    assert bus.events()[-1]["message"] == "aborted at 3.00 s: aborted by the operator"
    assert disk.closed


def test_recording_without_live_sinks_stops_whole():
    from gcs.mission.recording import MissionRecording

    recording = MissionRecording(_telemetry(_DiskFullAfter(2)), "m")
    recording.event(1.0, fx.LOG_INFO, "refused")
    assert recording.telemetry is None
    assert recording.live is None
    assert recording.writer is None
    recording.event(2.0, fx.LOG_INFO, "dropped")  # nothing to write to: no error either
