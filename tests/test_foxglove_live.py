"""Foxglove live: the live bus on a foxglove-sdk WebSocket server, read by a protocol client.

The client here speaks the Foxglove WebSocket protocol with the ``websockets``
package (JSON control messages; binary message data: opcode 0x01, u32
subscription id, u64 log time in ns, payload), so the tests check what the
Foxglove app receives, not what the SDK says it sent.
"""

from __future__ import annotations

import json
import math
import struct
import time

import numpy as np
import pytest
from helpers import (
    free_tcp_port,
    free_udp_block,
    start_swarm,
    stop_process,
    swarm_env,
    tcp_endpoint,
    wait_until,
)
from websockets.sync.client import connect

from api.settings import SettingsError, parse_address
from flightlog import foxglove as fx
from flightlog.foxglove_live import (
    FoxgloveLive,
    FoxgloveLiveError,
)
from flightlog.live import LiveBus
from flightlog.recorder import encode_message
from flightlog.schemas import schema_text

SUBPROTOCOL = "foxglove.sdk.v1"
"""What foxglove-sdk 0.30's server accepts (it refuses the older foxglove.websocket.v1)."""
OP_MESSAGE_DATA = 0x01
TOKEN = "t0ken-for-the-foxglove-tests-0123"


class FoxgloveClient:
    """A minimal Foxglove WebSocket client: advertisements, subscriptions, message data."""

    def __init__(self, url: str, *, timeout_s: float = 10.0) -> None:
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout_s)
        self.ws = self._connection.__enter__()
        self.server_info = json.loads(self.ws.recv(timeout=timeout_s))
        self.channels: dict[str, dict] = {}  # topic -> its advertised channel
        self.topic_of_sub: dict[int, str] = {}
        self.received: dict[str, list[tuple[int, bytes]]] = {}  # topic -> [(log_time, payload)]

    def close(self) -> None:
        self._connection.__exit__(None, None, None)

    def pump(self, timeout_s: float) -> None:
        """Take one frame (or none within ``timeout_s``) and file it."""
        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})
            elif msg["op"] == "unadvertise":
                gone = set(msg["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            return
        assert frame[0] == OP_MESSAGE_DATA, frame[:1]
        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
        topic = self.topic_of_sub[sub_id]
        self.received.setdefault(topic, []).append((log_time, bytes(frame[13:])))

    def wait_for(self, probe, timeout_s: float, what: str):
        """Pump frames until ``probe()`` is truthy; AssertionError naming ``what``."""
        deadline = time.monotonic() + timeout_s
        while not (value := probe()):
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            self.pump(min(left, 0.2))
        return value

    def subscribe(self, topics) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self.topic_of_sub) + 1
            self.topic_of_sub[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def latest(self, topic: str) -> tuple[int, dict] | None:
        got = self.received.get(topic)
        return None if not got else (got[-1][0], json.loads(got[-1][1]))

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------- pure parts


def test_addresses_name_the_flag():
    assert parse_address("127.0.0.1:8765", flag="--foxglove") == ("127.0.0.1", 8765)
    assert parse_address("[::1]:0", flag="--foxglove") == ("::1", 0)
    for bad, said in (("8765", "HOST:PORT"), ("h:x", "number"), ("h:70000", "0-65535")):
        with pytest.raises(SettingsError, match=f"--foxglove .*{said}"):
            parse_address(bad, flag="--foxglove")


# ---------------------------------------------------------------- the bus -> server path


def _poses(t_ns: int, pos) -> dict:
    pos = np.asarray(pos, float)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(pos), 1))
    return fx.poses_in_frame(t_ns, pos, quat)


@pytest.mark.e2e
def test_the_bus_reaches_a_client_as_the_log_bytes_and_a_late_one_gets_the_mission():
    bus = LiveBus()
    mission = {"timestamp": fx.stamp(1_000_000_000), "name": "m", "ids": [1, 2]}
    bus.publish("/swarm/mission", "swarm.Mission", 1_000_000_000, mission, mission="m1")
    with FoxgloveLive.start(bus, "127.0.0.1", 0) as live:
        assert bus.subscribed
        idle = _poses(2_000_000_000, [[1.0, 2.0, 3.0]])
        bus.publish("/swarm/poses", "foxglove.PosesInFrame", 2_000_000_000, idle, mission=None)
        assert live.messages_sent == 0  # nobody watches: nothing encoded
        with FoxgloveClient(live.url) as client:
            assert client.server_info["op"] == "serverInfo"
            client.wait_for(
                lambda: {"/swarm/mission", "/swarm/poses"} <= set(client.channels),
                10,
                "the advertised channels",
            )
            adv = client.channels["/swarm/mission"]
            assert (adv["encoding"], adv["schemaName"]) == ("json", "swarm.Mission")
            assert adv["schemaEncoding"] == "jsonschema"
            assert adv["schema"].encode() == schema_text("swarm.Mission")
            client.subscribe(["/swarm/mission", "/swarm/poses"])
            # Written before the server existed, sent on subscribing.
            client.wait_for(lambda: client.received.get("/swarm/mission"), 10, "the mission")
            log_time, payload = client.received["/swarm/mission"][0]
            assert (log_time, payload) == (1_000_000_000, encode_message(mission))
            client.wait_for(lambda: client.received.get("/swarm/poses"), 10, "latest poses")
            assert client.received["/swarm/poses"][0][1] == encode_message(idle)
            for k in range(1, 6):
                t_ns = 2_000_000_000 + k * 100_000_000
                msg = _poses(t_ns, [[1.0 + k, 2.0, 3.0], [np.float32(k), 0.0, 0.0]])
                bus.publish("/swarm/poses", "foxglove.PosesInFrame", t_ns, msg, mission=None)
            client.wait_for(
                lambda: len(client.received["/swarm/poses"]) == 6, 10, "five more poses"
            )
            last_time, last = client.received["/swarm/poses"][-1]
            assert last_time == 2_500_000_000
            assert last == encode_message(_poses(2_500_000_000, [[6.0, 2.0, 3.0], [5, 0, 0]]))
            # A topic first seen now is advertised to the connected client.
            line = fx.log(3_000_000_000, 2, "hi")
            bus.publish("/events", "foxglove.Log", 3_000_000_000, line, mission="m1")
            client.wait_for(lambda: "/events" in client.channels, 10, "/events advertised")
    assert not bus.subscribed  # stopping left the bus


@pytest.mark.e2e
def test_a_port_in_use_and_a_bad_host_are_one_clear_error():
    bus = LiveBus()
    first = FoxgloveLive.start(bus, "127.0.0.1", 0)
    try:
        with pytest.raises(FoxgloveLiveError, match=rf"ws://127\.0\.0\.1:{first.port}.*in use"):
            FoxgloveLive.start(bus, "127.0.0.1", first.port)
    finally:
        first.stop()
    with pytest.raises(FoxgloveLiveError, match=r"ws://no-such-host\.invalid:8765"):
        FoxgloveLive.start(bus, "no-such-host.invalid", 8765)
    assert not bus.subscribed


# ---------------------------------------------------------------- a running stack


def _get(port: int, path: str):
    import httpx

    r = httpx.get(
        f"http://127.0.0.1:{port}{path}", headers={"Authorization": f"Bearer {TOKEN}"}, timeout=5
    )
    r.raise_for_status()
    return r.json()


def _check_poses_against_vehicles(client: FoxgloveClient, api_port: int, speedup: float) -> float:
    """The latest /swarm/poses against GET /vehicles read right after it; the largest speed
    (m/s of vehicle time) among the vehicles, to tell whether they were moving."""
    before = len(client.received.get("/swarm/poses", []))
    client.wait_for(
        lambda: len(client.received.get("/swarm/poses", [])) > before, 10, "fresh poses"
    )
    received_at = time.monotonic()
    _, poses = client.latest("/swarm/poses")
    rows = [r for r in _get(api_port, "/vehicles") if r["position_enu_m"] is not None]
    elapsed_s = time.monotonic() - received_at
    live = np.array([[p["position"][k] for k in "xyz"] for p in poses["poses"]])
    api = np.array([r["position_enu_m"] for r in rows])
    assert live.shape == api.shape == (3, 3), (live, rows)
    speed = max(math.hypot(*r["velocity_enu_mps"]) for r in rows)
    # Both are snapshots of 0.1 s period; between the two reads a vehicle moves at most
    # its speed (in vehicle time) for the read gap and two periods.
    tolerance_m = 0.5 + (speed + 1.0) * speedup * (elapsed_s + 0.2)
    gap = np.linalg.norm(live - api, axis=1)
    assert (gap <= tolerance_m).all(), (gap, tolerance_m, live, api)
    return speed


@pytest.mark.e2e
def test_a_running_stack_serves_poses_that_match_the_api_and_the_mission_topics(tmp_path):
    from api.client import mission_body
    from scenarios import load_scenario

    speedup = 2.0
    api_port, fox_port, base = free_tcp_port(), free_tcp_port(), free_udp_block(3)
    out = (tmp_path / "up.log").open("wb")
    proc = start_swarm(
        *("up", "--count", "3", "--speedup", f"{speedup:g}", "--base-port", str(base)),
        *("--api", f"127.0.0.1:{api_port}", "--foxglove", f"127.0.0.1:{fox_port}"),
        *("--data-dir", str(tmp_path / "runs"), "--zenoh-listen", tcp_endpoint()),
        env=swarm_env(SWARM_API_TOKEN=TOKEN),
        stdout=out,
        stderr=out,
    )
    out.close()
    try:

        def ready():
            try:
                return sum(v["ready"] for v in _get(api_port, "/vehicles")) == 3
            except Exception:
                return False

        wait_until(ready, 90, "three ready vehicles", step_s=0.3)
        said = (tmp_path / "up.log").read_text()
        assert f"Foxglove live on ws://127.0.0.1:{fox_port}" in said, said
        with FoxgloveClient(f"ws://127.0.0.1:{fox_port}") as client:
            client.wait_for(lambda: "/swarm/poses" in client.channels, 10, "/swarm/poses")
            client.subscribe(["/swarm/poses"])
            on_ground = _check_poses_against_vehicles(client, api_port, speedup)
            assert on_ground < 1.0

            import httpx

            s = load_scenario("case2")
            started = httpx.post(
                f"http://127.0.0.1:{api_port}/missions",
                json=mission_body(s),
                headers={"Authorization": f"Bearer {TOKEN}"},
                timeout=10,
            )
            assert started.status_code in (200, 201, 202), started.text
            mission_id = started.json()["id"]
            wanted = ("/swarm/mission", "/swarm/metrics", "/events", "/swarm/scene")
            client.wait_for(lambda: set(wanted) <= set(client.channels), 60, "the mission's topics")
            client.subscribe(wanted)
            client.wait_for(
                lambda: all(client.received.get(t) for t in wanted[:3]), 30, "mission messages"
            )
            _, mission = client.latest("/swarm/mission")
            assert mission["ids"] == [1, 2, 3]
            _, metrics = client.latest("/swarm/metrics")
            assert set(metrics["ids"]) <= {1, 2, 3}, metrics  # those present in the tick

            def moving():
                return _check_poses_against_vehicles(client, api_port, speedup) > 1.0

            client.wait_for(moving, 90, "vehicles moving, matched against /vehicles")
            for _ in range(3):  # and again while they fly
                _check_poses_against_vehicles(client, api_port, speedup)
            client.wait_for(
                lambda: client.latest("/swarm/metrics")[1]["ids"] == [1, 2, 3],
                30,
                "metrics of the three vehicles in flight",
            )

            # A client that connects mid-mission gets the mission (written once) at once.
            with FoxgloveClient(f"ws://127.0.0.1:{fox_port}") as late:
                late.wait_for(lambda: "/swarm/mission" in late.channels, 10, "late: mission")
                late.subscribe(["/swarm/mission"])
                late.wait_for(lambda: late.received.get("/swarm/mission"), 10, "late: replay")
                assert late.latest("/swarm/mission")[1] == mission
        row = _get(api_port, f"/missions/{mission_id}")
        assert row["state"] in ("flying", "preparing", "done"), row
    finally:
        stop_process(proc, grace_s=20)


@pytest.mark.e2e
def test_a_one_shot_gcs_mission_is_served_live_without_a_log(tmp_path):
    """``swarm gcs --scenario case2 --count 3 --foxglove`` (no --api, no --out)."""
    from flights import start_fleet
    from sitl_client import free_ports, stop

    base, fox_port = free_ports(3), free_tcp_port()
    host = start_fleet(base, 3, "--scenario", "case2", duration_s=300)
    out = (tmp_path / "gcs.log").open("wb")
    gcs = start_swarm(
        *("gcs", "--vehicle", f"udpout:127.0.0.1:{base}-{base + 2}"),
        *("--scenario", "case2", "--count", "3", "--foxglove", f"127.0.0.1:{fox_port}"),
        *("--zenoh-listen", tcp_endpoint(), "--timeout", "240"),
        stdout=out,
        stderr=out,
        cwd=tmp_path,
    )
    out.close()
    try:

        def connected():
            try:
                return FoxgloveClient(f"ws://127.0.0.1:{fox_port}", timeout_s=2)
            except OSError:
                return None

        with wait_until(connected, 30, "the Foxglove server", step_s=0.2) as client:
            wanted = ("/swarm/mission", "/swarm/poses", "/swarm/metrics")
            client.wait_for(lambda: set(wanted) <= set(client.channels), 90, "mission topics")
            client.subscribe(wanted)
            client.wait_for(lambda: all(client.received.get(t) for t in wanted), 30, "messages")
            assert client.latest("/swarm/mission")[1]["ids"] == [1, 2, 3]
            client.wait_for(  # the mission's poses: those present in the tick, then all three
                lambda: len(client.latest("/swarm/poses")[1]["poses"]) == 3, 60, "three poses"
            )
        assert not list(tmp_path.glob("**/*.mcap"))  # served live, nothing recorded
        assert f"Foxglove live on ws://127.0.0.1:{fox_port}" in (tmp_path / "gcs.log").read_text()
    finally:
        stop_process(gcs, grace_s=20)
        stop(host)
