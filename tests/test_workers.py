"""The ground station over several processes, in one: shares, statuses, the board, the
log's split, vanished agents avoided where they may be, and a follower's abort."""

from __future__ import annotations

import json
from types import SimpleNamespace

import jsonschema
import numpy as np
import pytest

from flightlog.recorder import encode_message
from flightlog.schemas import schema_text
from flightlog.telemetry import SwarmTelemetry
from gcs.fakes import FakeMesh, FakeStation
from gcs.mission import SwarmMission
from gcs.mission.control import GONE_COAST_S, GONE_HELD_S, ControlLoop
from gcs.mission.states import MissionState, Phase
from gcs.workers import WorkerBoard, WorkerError, WorkerSink, shard_links, worker_status
from scenarios import load_scenario
from swarm_core import Goal, ObstacleSet

# ------------------------------------------------------------------ shares


def test_links_are_shared_in_contiguous_nearly_equal_shares_keeping_their_network():
    shares = shard_links(["udpout:127.0.0.1:100-106#net=2"], 3)
    assert [len(s) for s in shares] == [3, 2, 2]
    assert shares[0][0] == "udpout:127.0.0.1:100#net=2"
    assert shares[2][-1] == "udpout:127.0.0.1:106#net=2"
    every = [f"udpout:127.0.0.1:{p}#net=2" for p in range(100, 107)]
    assert [u for share in shares for u in share] == every


def test_one_process_keeps_every_link_even_a_listening_one():
    assert shard_links(["udpin:0.0.0.0:14550", "udpout:h:1"], 1) == [
        ["udpin:0.0.0.0:14550", "udpout:h:1"]
    ]


@pytest.mark.parametrize(
    ("urls", "workers", "says"),
    [
        (["udpout:h:1-2"], 3, "3 workers for 2 links"),
        (["udpout:h:1-2"], 0, "at least 1"),
        (["udpin:0.0.0.0:14550", "udpout:h:1"], 2, "udpin:0.0.0.0:14550 listens"),
    ],
)
def test_shares_that_cannot_be_made_are_refused_naming_why(urls, workers, says):
    with pytest.raises(WorkerError, match=says):
        shard_links(urls, workers)


# ------------------------------------------------------------------ a worker's log


class _Sink:
    def __init__(self) -> None:
        self.written: list[tuple[str, dict]] = []

    def write(self, topic, schema_name, log_time_ns, message) -> None:
        self.written.append((topic, message))


def test_a_worker_writes_its_vehicles_topics_and_its_events_named_not_the_swarm_wide_ones():
    sink = _Sink()
    worker = WorkerSink(sink, "worker 2")  # type: ignore[arg-type]
    worker.write("/vehicles/5/command", "swarm.VelocityCommand", 1, {"sysid": 5})
    worker.write("/events", "foxglove.Log", 2, {"message": "vehicle 5 lost"})
    for topic in ("/swarm/poses", "/tf", "/swarm/metrics", "/swarm/scene", "/swarm/mission"):
        worker.write(topic, "x", 3, {})
    assert sink.written == [
        ("/vehicles/5/command", {"sysid": 5}),
        ("/events", {"message": "worker 2: vehicle 5 lost"}),
    ]


# ------------------------------------------------------------------ status and board


def _members(*phases):
    return {
        ("l", k): SimpleNamespace(phase=p, vehicle=SimpleNamespace(agent_id=k))
        for k, p in enumerate(phases, 1)
    }


def test_a_worker_is_ready_when_every_vehicle_still_heard_is_ready_or_flying():
    mission = SimpleNamespace(mission_id="m", state=MissionState.PREPARING)
    mission.members = _members(Phase.READY, Phase.LOST, Phase.FLYING)
    status = worker_status(1, [1, 2, 3], mission)
    assert status["ready"] is True
    assert status["phases"] == {"ready": 1, "lost": 1, "flying": 1}
    mission.members = _members(Phase.READY, Phase.PREPARING)
    assert worker_status(1, [1, 2], mission)["ready"] is False
    mission.members = _members(Phase.LOST)
    assert worker_status(1, [1], mission)["ready"] is False  # none left to fly
    assert worker_status(1, [1])["state"] == "waiting"
    assert json.loads(json.dumps(status)) == status  # it crosses the mesh as JSON


class _BoardMesh:
    def __init__(self) -> None:
        self.alive = self.status = None
        self.released: list = []

    def on_workers(self, callback):
        self.alive = callback
        return "alive"

    def on_worker_status(self, callback):
        self.status = callback
        return "status"

    def release(self, sub) -> None:
        self.released.append(sub)


def test_the_board_is_ready_only_with_every_worker_alive_and_ready_for_this_mission():
    mesh = _BoardMesh()
    board = WorkerBoard(mesh, [1, 2], mission_id="m")
    assert not board.ready()
    mesh.alive(1, True)
    mesh.alive(2, True)
    mesh.status(1, {"mission_id": "m", "ready": True, "state": "preparing"})
    mesh.status(2, {"mission_id": "other", "ready": True})
    assert not board.ready()  # worker 2 speaks of another mission
    mesh.status(2, {"mission_id": "m", "ready": True, "state": "preparing"})
    assert board.ready()
    mesh.alive(2, False)
    assert not board.ready()
    assert board.summary() == {1: "preparing", 2: "down"}
    mesh.alive(2, True)  # started again: not ready until it says so
    assert not board.ready()
    assert board.pending_changes() == [(1, True), (2, True), (2, False), (2, True)]
    assert board.pending_changes() == []
    board.close()
    assert mesh.released == ["alive", "status"]


# ------------------------------------------------------------------ vanished agents


class _Heard:
    model = SimpleNamespace(stale_s=1.0)

    def __init__(self) -> None:
        self.forgotten: list[int] = []

    def forget(self, sysid) -> None:
        self.forgotten.append(sysid)

    def receive_many(self, states, now) -> None:
        pass

    def advance(self, now) -> None:
        pass


def _loop(t_s: float = 0.0):
    mission = SimpleNamespace(clock_s=t_s, heard=_Heard(), ids=lambda: {1}, mesh=FakeMesh())
    return mission, ControlLoop(mission)  # type: ignore[arg-type]


def _state(sysid, pos, vel):
    return SimpleNamespace(sysid=sysid, pos_enu_m=pos, vel_enu_mps=vel)


def test_an_agent_elsewhere_that_vanishes_in_the_air_is_avoided_on_its_coast_then_still():
    mission, loop = _loop(10.0)
    loop.gone.put((7, True))
    loop.inbox.put(_state(7, (0.0, 0.0, 20.0), (2.0, 0.0, 0.0)))
    loop.drain()
    mission.clock_s = 11.0
    loop.gone.put((7, False))  # its process died
    loop.drain()
    assert mission.heard.forgotten == [7]
    points = np.array(loop.gone_obstacles_enu_m(11.0))
    # From where it may be now (1 s on at 2 m/s) to where its autopilot stops it.
    assert np.allclose(points[0], [2.0, 0.0, 20.0])
    assert np.allclose(points[-1], [2.0 * GONE_COAST_S, 0.0, 20.0])
    assert np.all(np.diff(points[:, 0]) > 0)
    assert np.diff(points[:, 0]).max() <= 1.0
    late = np.array(loop.gone_obstacles_enu_m(11.0 + GONE_COAST_S))
    assert np.allclose(late, [2.0 * GONE_COAST_S, 0.0, 20.0])  # braked: still
    loop.gone.put((7, True))  # back
    loop.drain()
    assert loop.gone_obstacles_enu_m(12.0) == []


def test_a_vanished_agent_is_forgotten_after_a_while_and_one_on_the_ground_at_once():
    mission, loop = _loop()
    for sysid, z in ((7, 20.0), (8, 0.2)):
        loop.gone.put((sysid, True))
        loop.inbox.put(_state(sysid, (0.0, 0.0, z), (0.0, 0.0, 0.0)))
    loop.drain()
    loop.gone.put((7, False))
    loop.gone.put((8, False))
    loop.drain()
    assert set(loop.gone_held) == {7}  # 8 was on the ground
    mission.clock_s = GONE_HELD_S + 0.5
    loop.drain()
    assert loop.gone_held == {}


def test_our_own_agents_leaving_are_not_held_as_someone_elses():
    _, loop = _loop()
    loop.inbox.put(_state(1, (0.0, 0.0, 20.0), (0.0, 0.0, 0.0)))
    loop.drain()
    loop.gone.put((1, False))
    loop.drain()
    assert loop.gone_held == {}


# ------------------------------------------------------------------ the central part's log


def test_the_central_log_draws_and_judges_agents_flown_elsewhere_with_null_gains():
    s = load_scenario("case2")
    sink = _Sink()
    telemetry = SwarmTelemetry(
        sink,
        ids=[1, 2],
        params=s.params,
        goal=Goal(position_enu_m=np.array([50.0, 0.0, 10.0])),
        obstacles=ObstacleSet(()),
        home=s.home,
        start_ns=0,
    )
    command = SimpleNamespace(
        vel_cmd_enu_mps=np.ones((2, 3)),
        outer_enu_mps=np.zeros((2, 3)),
        r_pot_enu_mps=np.zeros((2, 3)),
        obstacle_enu_mps=np.zeros((2, 3)),
        normal_enu_mps=np.zeros((2, 3)),
        k_pot=np.array([0.5, 0.5]),
        n_neighbours=np.array([2, 2]),
    )
    pos = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 10.0]])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    others = ([7], [(5.0, 1.0, 10.0)], [(0.0, 0.0, 0.0)])
    telemetry.tick(1.0, pos, np.zeros((2, 3)), quat, command, ids=[1, 2], others=others)
    topics = {}
    for topic, message in sink.written:
        topics.setdefault(topic, []).append(message)
    assert len(topics["/swarm/poses"][-1]["poses"]) == 3
    metrics = topics["/swarm/metrics"][-1]
    assert list(metrics["ids"]) == [1, 2, 7]
    assert metrics["k_pot"] == [0.5, 0.5, None]
    assert metrics["n_neighbours"] == [2, 2, None]
    assert metrics["min_separation_m"] == pytest.approx(np.hypot(5.0, 1.0))
    schema = json.loads(schema_text("swarm.Metrics"))
    jsonschema.validate(json.loads(encode_message(metrics)), schema)  # as it is logged
    assert "/vehicles/7/command" not in topics  # its own process writes it
    assert {"/vehicles/1/command", "/vehicles/2/command"} <= set(topics)
    assert any("vehicle 7 joined the mission" in e["message"] for e in topics["/events"])


# ------------------------------------------------------------------ a follower's abort


def _follower(central_states):
    """A follower flown through the central part's states (one record a tick each)."""
    s = load_scenario("case2")
    gs, mesh = FakeStation(2, home=s.home), FakeMesh()
    record = None
    central, cgs = None, FakeStation(1, home=s.home)
    central = SwarmMission(
        cgs,
        FakeMesh(),
        cgs.vehicles,
        goal=s.goal,
        params=s.params,
        obstacles=s.obstacles,
        mission_home=s.home,
        altitude_m=10.0,
    )
    record = central.record()
    follower = SwarmMission.from_record(gs, mesh, gs.vehicles, {**record, "state": "preparing"})
    follower.start(timeout_s=600)
    for state, ticks in central_states:
        for _ in range(ticks):
            mesh.publish_mission({**record, "state": state})
            gs.pump()
            if not follower.poll():
                break
    return gs, follower


def test_a_follower_holds_when_its_central_part_aborts_to_a_hold():
    gs, follower = _follower([("flying", 150), ("aborting", 25), ("aborted", 200)])
    assert follower.state == MissionState.ABORTED
    names = [name for _, name in gs.commands]
    assert "land" not in names
    assert follower.landing.holding


def test_a_follower_lands_when_its_central_part_lands():
    gs, follower = _follower([("flying", 150), ("aborting", 25), ("landing", 200)])
    assert [name for _, name in gs.commands].count("land") == 2
    assert follower.state == MissionState.ABORTED  # landed: an abort that landed
    assert not follower.landing.holding


def test_a_followers_log_starts_on_the_central_parts_timeline():
    from gcs.workers import log_start_ns

    assert log_start_ns({"log_start_ns": 5_000_000_000, "clock_s": 12.5}) == 17_500_000_000
    import time

    before = time.time_ns()
    assert log_start_ns({"log_start_ns": None, "clock_s": 3.0}) >= before  # not recorded
    assert log_start_ns({"log_start_ns": 10, "clock_s": -1.0}) >= before  # nonsense: wall


def test_an_agent_elsewhere_gone_silent_in_the_air_is_avoided_until_heard_again():
    mission, loop = _loop(0.0)
    loop.gone.put((7, True))
    loop.inbox.put(_state(7, (0.0, 0.0, 20.0), (1.0, 0.0, 0.0)))
    loop.drain()
    mission.clock_s = 0.9  # within stale_s: heard, not avoided
    loop.drain()
    assert loop.gone_held == {}
    mission.clock_s = 1.5  # stale to the law, but not yet taken for a silent one
    loop.drain()
    assert loop.gone_held == {}
    mission.clock_s = 2.5  # its token is still there, its states stopped (a cut link)
    loop.drain()
    points = np.array(loop.gone_obstacles_enu_m(2.5))
    assert np.allclose(points[0], [2.5, 0.0, 20.0])
    assert np.allclose(points[-1], [GONE_COAST_S, 0.0, 20.0])
    loop.inbox.put(_state(7, (2.0, 0.0, 20.0), (0.0, 0.0, 0.0)))
    loop.drain()
    assert loop.gone_held == {}  # heard again


def test_past_the_cap_only_the_silent_points_nearest_our_vehicles_are_avoided_and_it_is_said():
    from gcs.mission.supervision import MAX_HELD_POINTS, Supervisor

    said = []
    here = SimpleNamespace(vehicle="v1")
    mission = SimpleNamespace(
        clock_s=3.0,
        frame=SimpleNamespace(position_enu_m=lambda v: np.array([0.0, 0.0, 10.0])),
        flying=lambda: [here],
        say=lambda t, level, text: said.append(text),
    )
    sup = Supervisor(mission)  # type: ignore[arg-type]
    few = [np.array([float(k), 0.0, 10.0]) for k in range(10)]
    assert len(sup._nearest(few)) == 10
    many = [np.array([float(k), 0.0, 10.0]) for k in range(MAX_HELD_POINTS + 50, 0, -1)]
    kept = np.array(sup._nearest(many))
    assert len(kept) == MAX_HELD_POINTS
    assert kept[:, 0].max() == MAX_HELD_POINTS  # the nearest, those at 1..200 m
    sup._nearest(many)
    assert len(said) == 1  # once per episode
    assert "the loop or the mesh is overloaded" in said[0]
