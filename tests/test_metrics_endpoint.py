"""GET /metrics: the collector over a stand-in service with exact values, and a real stack.

The unit tests read the real :class:`api.metrics.SwarmCollector` over the parts
a :class:`~gcs.service.SwarmService` hands it (a real history, real totals, a
real mission flown on :mod:`gcs.fakes`, snapshot rows built by the real
:func:`gcs.snapshot.vehicle_row`), so every value is known. The e2e test
scrapes a service over three SITL vehicles while a mission flies and after it.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from prometheus_client.parser import text_string_to_metric_families

from api.metrics import VEHICLE_STATES, SwarmCollector, metrics_registry
from gcs.fakes import FakeMesh, FakeStation
from gcs.frame import MissionFrame
from gcs.history import ENDED, LIVE, MissionHistory
from gcs.mesh import DROP_REASONS, STATE_LAYOUT, AgentState, Mesh, decode_or_fault, encode_state
from gcs.mission.health import LATENCY_BUCKETS_S, LoopHealth
from gcs.snapshot import vehicle_row
from gcs.stats import ServiceTotals
from scenarios import load_scenario

TOKEN = "t0ken-for-the-metrics-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


class StandIn:
    """What the collector reads of a SwarmService, over a FakeStation and a real history."""

    def __init__(self, gs: FakeStation, history: MissionHistory) -> None:
        self.gs, self.history = gs, history
        self.rate_hz = 10.0
        self.totals = ServiceTotals()
        self.mesh = SimpleNamespace(counters=Mesh("s").counters)
        self.live: list = []
        """(mission id, mission, run log) of the missions flying."""
        self.held: dict[int, str] = {}
        self._frame = MissionFrame(gs.home)
        self.watchdog = None
        self.loop_faults = 0
        self.loop = {"ok": True, "reason": "", "loop_age_s": 0.004}
        """What health() answers (tests change it)."""

    def health(self) -> dict:
        return dict(self.loop)

    def vehicles(self) -> list[dict]:
        now = self.gs.now_s()
        held = self.held
        return [vehicle_row(v, self._frame, now, held.get(v.agent_id)) for v in self.gs.vehicles]

    def live_missions(self) -> list:
        return list(self.live)


@pytest.fixture
def stand_in(tmp_path):
    s = load_scenario("case2")
    history = MissionHistory(tmp_path / "missions.sqlite3")
    history.open()
    try:
        yield StandIn(FakeStation(5, home=s.home), history)
    finally:
        history.close()


def scrape(collector) -> dict:
    """Every sample, by (name, sorted labels), from the text format as a scraper parses it."""
    from prometheus_client import CollectorRegistry, generate_latest

    registry = CollectorRegistry()
    registry.register(collector)
    return parse(generate_latest(registry).decode())


def parse(text: str) -> dict:
    out = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            out[(sample.name, tuple(sorted(sample.labels.items())))] = sample.value
    return out


def by_label(samples: dict, name: str, label: str) -> dict:
    return {dict(k[1])[label]: v for k, v in samples.items() if k[0] == name}


def histogram(samples: dict, name: str) -> tuple[dict[float, float], float, float]:
    """(cumulative count by upper bound, _count, _sum)."""
    buckets = {float(le): v for le, v in by_label(samples, f"{name}_bucket", "le").items()}
    return buckets, samples[(f"{name}_count", ())], samples[(f"{name}_sum", ())]


# ------------------------------------------------------------------ the parts


def test_latencies_fall_in_fixed_buckets_counted_as_they_come():
    health = LoopHealth(0.1, lambda factor: {})
    for latency_s in (0.0005, 0.0007, 0.001, 0.03, 2.0):
        health.command_sent(latency_s)
    counts = dict(zip((*LATENCY_BUCKETS_S, math.inf), health.latency_counts, strict=True))
    assert counts[0.0005] == 1  # an upper bound is inclusive, as Prometheus's le
    assert counts[0.001] == 2
    assert counts[0.05] == 1
    assert counts[math.inf] == 1  # slower than the last bound
    assert sum(health.latency_counts) == health.commands_sent == 5
    assert health.latency_sum_s == pytest.approx(2.0322)


def test_a_dropped_state_says_why():
    good = AgentState(7, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    payload = encode_state(good)
    assert decode_or_fault(payload, 7) == good
    assert decode_or_fault(payload[:-1], 7) == "bad_size"
    assert decode_or_fault(payload, 8) == "sysid_mismatch"
    nan = encode_state(AgentState(7, 1.0, (math.nan, 0, 0), (0, 0, 0)))
    assert decode_or_fault(nan, 7) == "non_finite"
    centre = encode_state(AgentState(7, 1.0, (0, 0, 0), (0, 0, 0), (math.inf, 0.0, 0.0)))
    assert decode_or_fault(centre, 7) == "non_finite"
    assert len(payload) == STATE_LAYOUT.size


def test_the_mesh_counts_each_drop_under_its_reason():
    """The real receive path of Mesh.on_states and on_mission, fed samples by a stub session."""
    subscribers = {}

    class Session:
        def declare_subscriber(self, key, callback):
            subscribers[key] = callback
            return key

    def sample(key: str, payload: bytes):
        return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload))

    mesh = Mesh("s1")
    mesh._session = Session()  # what on_* declare on, stubbed
    received: list = []
    mesh.on_states(received.append)
    mesh.on_mission(received.append)
    states, mission = subscribers["swarm/s1/agents/*/state"], subscribers["swarm/s1/mission"]
    good = encode_state(AgentState(5, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    states(sample("swarm/s1/agents/5/state", good))
    states(sample("swarm/s1/agents/5/state", b"garbage"))
    states(sample("swarm/s1/agents/6/state", good))
    states(sample("swarm/s1/agents/6/state", good))
    states(sample("swarm/s1/agents/x/state", good))
    infinite = encode_state(AgentState(5, math.inf, (0, 0, 0), (0, 0, 0)))
    states(sample("swarm/s1/agents/5/state", infinite))
    mission(sample("swarm/s1/mission", b"{not json"))
    assert mesh.counters.received == 1
    assert len(received) == 1
    assert mesh.counters.dropped == {
        "bad_key": 1,
        "bad_size": 1,
        "sysid_mismatch": 2,
        "non_finite": 1,
        "bad_mission": 1,
    }
    assert mesh.counters.dropped_malformed == 6  # the total, as before the reasons


def test_missions_are_counted_by_state(tmp_path):
    with MissionHistory(tmp_path / "h.sqlite3") as history:
        assert history.count_by_state() == dict.fromkeys((*LIVE, *ENDED), 0)
        for i in range(4):
            history.add(f"m{i}", [1], {}, "")
        history.update("m0", state="flying")
        history.update("m1", state="done")
        history.update("m2", state="done")
        counts = history.count_by_state()
    assert (counts["pending"], counts["flying"], counts["done"]) == (1, 1, 2)
    assert sum(counts.values()) == 4


# ------------------------------------------------------------------ the collector


def test_vehicles_by_state_and_link_loss(stand_in):
    gs = stand_in.gs
    v1, v2, v3, v4, v5 = gs.vehicles
    v1.lost = True
    stand_in.held = {2: "m", 3: "m"}
    v4.prearm_ok = False
    v2.armed = v3.armed = True
    counts = [(10, 0), (90, 10), (50, 0), (40, 0), (30, 30)]  # received, missed
    for v, (rx, miss) in zip(gs.vehicles, counts, strict=True):
        v.received, v.missed = rx, miss
    collector = SwarmCollector(stand_in)
    m = scrape(collector)
    assert by_label(m, "swarm_vehicles", "state") == {
        "lost": 1,
        "in_mission": 2,
        "ready": 1,
        "not_ready": 1,
    }
    assert list(VEHICLE_STATES) == ["lost", "in_mission", "ready", "not_ready"]
    assert m[("swarm_vehicles_armed", ())] == 2
    assert m[("swarm_mavlink_packets_received_total", ())] == 220
    assert m[("swarm_mavlink_packets_missed_total", ())] == 40
    assert m[("swarm_mavlink_link_quality_min", ())] == 0.5  # v5; v1 (lost) left out
    assert m[("swarm_control_rate_hz", ())] == 10.0
    v5.missed = 29  # a late packet, counted missing when it was overtaken
    v5.received = 31
    m = scrape(collector)
    assert m[("swarm_mavlink_packets_missed_total", ())] == 40  # a counter never steps back
    assert m[("swarm_mavlink_packets_received_total", ())] == 221


def test_the_loop_says_whether_it_is_up_and_how_old_its_last_pass_is(stand_in):
    collector = SwarmCollector(stand_in)
    m = scrape(collector)
    assert m[("swarm_loop_up", ())] == 1
    assert m[("swarm_loop_last_pass_age_seconds", ())] == 0.004
    assert m[("swarm_loop_faults_total", ())] == 0
    assert m[("swarm_loop_watchdog_stalls_total", ())] == 0
    assert ("swarm_gcs_heartbeat_age_seconds", ()) not in m  # a station with no heartbeat
    stand_in.gs.heartbeat_age_s = lambda: 0.25
    assert scrape(collector)[("swarm_gcs_heartbeat_age_seconds", ())] == 0.25
    stand_in.loop = {"ok": False, "reason": "stalled", "loop_age_s": 2.5}
    stand_in.loop_faults = 3
    stand_in.watchdog = SimpleNamespace(stalls=1)
    m = scrape(collector)
    assert m[("swarm_loop_up", ())] == 0
    assert m[("swarm_loop_last_pass_age_seconds", ())] == 2.5
    assert m[("swarm_loop_faults_total", ())] == 3
    assert m[("swarm_loop_watchdog_stalls_total", ())] == 1


def test_link_totals_and_what_signing_refused(stand_in):
    """Two links' counts summed; their verifiers fed real frames (signed, unsigned, forged)."""
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from swarm_mavlink.signing import Verifier, sign_outgoing

    key, other = bytes(range(32)), bytes(range(1, 33))

    def heartbeat(signing_key: bytes | None) -> bytes:
        packer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        if signing_key is not None:
            sign_outgoing(packer, signing_key)
        return mav.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3).pack(packer)

    a, b = Verifier(key), Verifier(key)
    signed = heartbeat(key)
    assert a.filter(signed) == signed
    assert a.filter(signed) == b""  # replayed
    assert a.filter(heartbeat(None)) == b""  # unsigned
    assert b.filter(heartbeat(other)) == b""  # another key
    assert b.filter(heartbeat(other)) == b""
    stand_in.gs.links = {
        "l1": SimpleNamespace(sent=100, bad_datagrams=2, verifier=a),
        "l2": SimpleNamespace(sent=50, bad_datagrams=1, verifier=b),
    }
    m = scrape(SwarmCollector(stand_in))
    assert m[("swarm_mavlink_packets_sent_total", ())] == 150
    assert m[("swarm_mavlink_bad_datagrams_total", ())] == 3
    assert by_label(m, "swarm_mavlink_signing_rejected_total", "reason") == {
        "unsigned": 1,
        "bad_signature": 2,
        "replayed": 1,
        "malformed": 0,
    }
    for link in stand_in.gs.links.values():
        link.verifier = None  # signing off: no such family
    m = scrape(SwarmCollector(stand_in))
    assert not [k for k in m if k[0] == "swarm_mavlink_signing_rejected_total"]


def test_mesh_drops_by_reason_and_missions_by_state(stand_in):
    stand_in.mesh.counters.received = 7
    stand_in.mesh.counters.dropped["sysid_mismatch"] = 3
    stand_in.history.add("a", [1], {}, "")
    stand_in.history.add("b", [2], {}, "")
    stand_in.history.update("b", state="aborted")
    m = scrape(SwarmCollector(stand_in))
    assert m[("swarm_mesh_states_received_total", ())] == 7
    dropped = by_label(m, "swarm_mesh_dropped_total", "reason")
    assert dropped == {r: (3 if r == "sysid_mismatch" else 0) for r in DROP_REASONS}
    missions = by_label(m, "swarm_missions", "state")
    assert set(missions) == {*LIVE, *ENDED}
    assert (missions["pending"], missions["aborted"]) == (1, 1)
    assert sum(missions.values()) == 2


def test_before_the_loop_starts_there_is_no_link_or_mesh_family(stand_in):
    del stand_in.gs, stand_in.mesh  # the loop thread sets them once it has opened them
    stand_in.vehicles = lambda: []
    m = scrape(SwarmCollector(stand_in))
    assert not [k for k in m if k[0].startswith(("swarm_mavlink_packets", "swarm_mesh"))]
    assert by_label(m, "swarm_vehicles", "state") == dict.fromkeys(VEHICLE_STATES, 0)
    assert m[("swarm_commands_sent_total", ())] == 0
    assert m[("swarm_control_latency_seconds_count", ())] == 0


def test_a_mission_counts_while_it_flies_and_its_totals_stay_when_it_ends(stand_in):
    from flights import scenario_mission

    s = load_scenario("case2")
    gs = FakeStation(3, home=s.home)
    stand_in.gs = gs
    mission = scenario_mission(gs, FakeMesh(), gs.vehicles, s)
    stand_in.live = [("m1", mission, None)]
    collector = SwarmCollector(stand_in)
    mission.start(timeout_s=120)
    for _ in range(10_000):  # bounded: the fakes fly case2 in a few hundred pumps
        if mission.health.loop is not None and mission.state == "flying":
            break
        gs.pump(0.01)
        assert mission.poll()
    m = scrape(collector)
    sent = mission.health.commands_sent
    assert sent > 0
    assert m[("swarm_commands_sent_total", ())] == sent
    buckets, count, total_s = histogram(m, "swarm_control_latency_seconds")
    assert count == buckets[math.inf] == sent
    assert list(buckets) == [*LATENCY_BUCKETS_S, math.inf]
    assert list(buckets.values()) == sorted(buckets.values())  # cumulative
    assert total_s == pytest.approx(mission.health.latency_sum_s)
    loop = mission.health.loop
    ratio = m[("swarm_control_command_rate_ratio", (("mission", "m1"),))]
    assert ratio == loop["command_rate_ratio"]
    assert (
        m[("swarm_control_vehicle_clock_rate", (("mission", "m1"),))] == loop["vehicle_clock_rate"]
    )
    assert m[("swarm_control_overruns", (("mission", "m1"),))] == loop["overruns"]
    assert m[("swarm_control_degraded", (("mission", "m1"),))] == float(mission.degraded)
    while mission.poll():  # to its end; the fakes arrive well within the mission's timeout
        gs.pump(0.01)
    mission.finish()
    final = mission.health.commands_sent
    assert final > sent
    stand_in.live = []  # the service pops the live mission first...
    m = scrape(collector)
    assert m[("swarm_commands_sent_total", ())] >= sent  # ...a scrape then sees no step back
    stand_in.totals.ended(mission, None)  # ...then adds its counts to the totals
    m = scrape(collector)
    assert m[("swarm_commands_sent_total", ())] == final
    buckets, count, _ = histogram(m, "swarm_control_latency_seconds")
    assert count == buckets[math.inf] == final
    assert m[("swarm_separation_alarms_total", ())] == mission.separation_alarms
    assert m[("swarm_recorder_bytes_total", ())] == 0  # flown unrecorded
    assert not [k for k in m if k[0] == "swarm_control_command_rate_ratio"]  # no live mission


def test_the_route_needs_the_token_and_each_app_has_its_own_registry(stand_in, tmp_path):
    from fastapi.testclient import TestClient

    from api.app import create_app
    from api.settings import Settings

    other = StandIn(FakeStation(2, home=stand_in.gs.home), stand_in.history)
    apps = [
        create_app(service, Settings(token=TOKEN, data_dir=tmp_path), manage_service=False)
        for service in (stand_in, other)
    ]
    seen = []
    for app in apps:
        with TestClient(app) as client:
            assert client.get("/metrics").status_code == 401
            bad = client.get("/metrics", headers={"Authorization": "Bearer not-the-token-xxxxx"})
            assert bad.status_code == 401
            r = client.get("/metrics", headers=AUTH)
            assert r.status_code == 200
            assert r.headers["content-type"].startswith("text/plain")
            seen.append(sum(by_label(parse(r.text), "swarm_vehicles", "state").values()))
            schema = client.get("/openapi.json").json()["paths"]["/metrics"]["get"]
            assert "text/plain" in schema["responses"]["200"]["content"]
            assert "401" in schema["responses"]
    assert seen == [5, 2]
    assert metrics_registry(stand_in) is not metrics_registry(stand_in)


# ------------------------------------------------------------------ a real stack


@pytest.mark.e2e
def test_metrics_of_a_real_service_during_a_mission_and_after_it(tmp_path):
    """Three SITL vehicles (sped up) behind a SwarmService and its app: scraped as it flies."""
    from flights import api_stack
    from helpers import wait_until

    from api.client import mission_body

    with api_stack(tmp_path, TOKEN) as (client, s):

        def metrics() -> dict:
            r = client.get("/metrics", headers=AUTH)
            assert r.status_code == 200, r.text
            return parse(r.text)

        def ready() -> bool:
            vehicles = client.get("/vehicles", headers=AUTH).json()
            return sum(v["ready"] for v in vehicles) == 3

        wait_until(ready, 60, "three ready vehicles", step_s=0.2)
        assert client.get("/metrics").status_code == 401
        m = metrics()
        assert by_label(m, "swarm_vehicles", "state") == {
            "lost": 0,
            "in_mission": 0,
            "ready": 3,
            "not_ready": 0,
        }
        assert m[("swarm_mavlink_packets_received_total", ())] > 0
        r = client.post("/missions", headers=AUTH, json=mission_body(s, on_arrival="hold"))
        assert r.status_code == 202, r.text
        mission_id = r.json()["id"]

        def state() -> str:
            return client.get(f"/missions/{mission_id}", headers=AUTH).json()["state"]

        wait_until(lambda: state() == "flying", 90, "the mission flying", step_s=0.2)
        flying = metrics()
        assert by_label(flying, "swarm_missions", "state")["flying"] == 1
        vehicles = client.get("/vehicles", headers=AUTH).json()
        states = by_label(flying, "swarm_vehicles", "state")
        assert sum(states.values()) == len(vehicles) == 3
        assert states["in_mission"] == 3
        sent = flying[("swarm_commands_sent_total", ())]
        wait_until(
            lambda: metrics()[("swarm_commands_sent_total", ())] > sent,
            30,
            "more commands sent",
            step_s=0.2,
        )
        buckets, count, total_s = histogram(metrics(), "swarm_control_latency_seconds")
        assert count > 0
        assert count == buckets[math.inf]
        assert total_s > 0
        wait_until(
            lambda: state() in ENDED,
            150,
            "the mission's end",
            step_s=0.5,
        )
        assert state() == "done"
        after = metrics()
        missions = by_label(after, "swarm_missions", "state")
        assert (missions["flying"], missions["done"]) == (0, 1)
        commands = after[("swarm_commands_sent_total", ())]
        assert commands > sent
        buckets, count, _ = histogram(after, "swarm_control_latency_seconds")
        assert count == buckets[math.inf] == commands  # one latency per command, all ended
        assert after[("swarm_recorder_bytes_total", ())] > 0
        assert after[("swarm_recorder_errors_total", ())] == 0
        assert after[("swarm_mesh_dropped_total", (("reason", "bad_size"),))] == 0
        assert not [k for k in after if k[0] == "swarm_control_command_rate_ratio"]
        # The vehicles are released in the next fleet snapshot (at most 0.1 s after "done").
        wait_until(
            lambda: by_label(metrics(), "swarm_vehicles", "state")["in_mission"] == 0,
            5,
            "the vehicles released by the ended mission",
            step_s=0.05,
        )
        vehicles = client.get("/vehicles", headers=AUTH).json()
        states = by_label(metrics(), "swarm_vehicles", "state")
        assert sum(states.values()) == len(vehicles) == 3
        assert states["in_mission"] == 0
