"""What a client may cost the API (api/limits.py): the token before the body, the body's
size, the caps on open streams, and idle console streams that wait instead of polling.

The app is built over a stand-in service (no vehicles, no loop); the tests that need real
sockets (a body the server must not read, streams a client drops) run it under uvicorn
on a loopback port.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import re
import select
import socket
import sys
import threading
from collections.abc import Iterator
from types import SimpleNamespace

import httpx
import orjson
import pytest
import uvicorn
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from helpers import wait_until

import api.console
from api.app import create_app
from api.console import ConsoleFeed
from api.settings import Settings as ApiSettings
from api.settings import SettingsError, load_settings
from flightlog.live import LiveBus
from gcs.fence import Fence
from gcs.geofence import Geofence
from swarm_mavlink.geo import Home

TOKEN = "limits-token-0123456789abcdef"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
HOME = Home(-35.36, 149.16, 584.0)
PUBLIC = {"/healthz", "/", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json"}
"""The routes anyone may GET, as before the guard (tests/test_api.py lists the same)."""


def stand_in() -> SimpleNamespace:
    """What the routes read of a SwarmService, with one vehicle and no loop."""
    row = {
        "id": 1,
        "position_enu_m": [0.0, 0.0, 10.0],
        "mode": "GUIDED",
        "armed": False,
        "ready": True,
        "lost": False,
        "heading_deg": 0.0,
        "velocity_enu_mps": [0.0, 0.0, 0.0],
        "battery_pct": 90,
        "link_quality": 1.0,
        "last_heard_s": 0.1,
        "mission": None,
    }
    return SimpleNamespace(
        vehicles=lambda: [dict(row)],
        home=HOME,
        fence=Fence.cylinder(300.0, 60.0),
        fence_frame=lambda: Geofence(radius_m=300.0).to_fence().in_frame(HOME),
        live=LiveBus(),
        missions=lambda limit=1000: [],
        on_snapshot=[],
        health=lambda: {"ok": True, "reason": "", "loop_age_s": 0.0},
    )


def build(**limits) -> tuple:
    service = stand_in()
    settings = ApiSettings(token=TOKEN, **limits)
    return create_app(service, settings, manage_service=False), service  # type: ignore[arg-type]


class Counted:
    """A request body that counts what the client was asked to send of it."""

    def __init__(self, total_bytes: int, chunk_bytes: int = 64 * 1024) -> None:
        self.total_bytes = total_bytes
        self.chunk_bytes = chunk_bytes
        self.consumed = 0

    def __iter__(self) -> Iterator[bytes]:
        chunk = b"x" * self.chunk_bytes
        while self.consumed < self.total_bytes:
            self.consumed += len(chunk)
            yield chunk


# ------------------------------------------------------------------ the token first


def test_the_token_is_checked_before_the_body_is_parsed():
    app, _ = build()
    with TestClient(app) as client:
        bad = {"Content-Type": "application/json"}
        r = client.post("/missions", content=b"{not json", headers=bad)
        assert r.status_code == 401  # before: 422, the body parsed before the token was seen
        assert r.headers["www-authenticate"] == "Bearer"
        assert r.json() == {"detail": "a valid bearer token is required"}
        wrong = {**bad, "Authorization": "Bearer wrong-token-0123456789"}
        assert client.post("/missions", content=b"{not json", headers=wrong).status_code == 401
        lower = {**bad, "Authorization": f"bearer {TOKEN}"}  # the scheme in any case, as before
        assert client.post("/missions", content=b"{not json", headers=lower).status_code == 422
        body = Counted(8 * 2**20)
        r = client.post("/missions", content=iter(body), headers=bad)
        assert r.status_code == 401
        assert body.consumed == 0  # the app never asked for a byte of it


def test_every_protected_route_refuses_first_and_the_public_ones_stay_public():
    app, _ = build()
    routes = [r for r in app.routes if isinstance(r, APIRoute) and r.path not in PUBLIC]
    assert len(routes) >= 10
    with TestClient(app) as client:
        for route in routes:
            path = re.sub(r"\{\w+\}", "1", route.path)
            for method in route.methods:
                r = client.request(method, path, content=b"{")
                assert (r.status_code, r.headers.get("www-authenticate")) == (401, "Bearer"), (
                    method,
                    path,
                )
        for path in ("/healthz", "/", "/docs", "/redoc", "/openapi.json", "/console/console.js"):
            assert client.get(path).status_code == 200, path
        assert client.get("/no/such/route").status_code == 404  # not a 401, as before
        paths = client.get("/openapi.json").json()["paths"]
        assert paths["/missions"]["post"]["security"] == [{"HTTPBearer": []}]
        assert paths["/telemetry"]["get"]["security"] == [{"HTTPBearer": []}]
        assert "security" not in paths["/healthz"]["get"]
        assert {"413"} <= set(paths["/missions"]["post"]["responses"])
        assert {"429", "503"} <= set(paths["/telemetry"]["get"]["responses"])


# ------------------------------------------------------------------ the body's size


def test_a_body_over_the_limit_is_refused_naming_it():
    app, _ = build(max_body_bytes=1000)
    with TestClient(app) as client:
        json = {**AUTH, "Content-Type": "application/json"}
        big = b"[" + b"0," * 600 + b"0]"
        for method, path in [("POST", "/missions"), ("PUT", "/fence")]:
            r = client.request(method, path, content=big, headers=json)
            assert r.status_code == 413, (method, path)
            assert "1000 bytes" in r.json()["detail"]
            assert r.headers["connection"] == "close"
        # No Content-Length (chunked): counted as the app reads it.
        r = client.post("/missions", content=iter(Counted(5000, 500)), headers=json)
        assert r.status_code == 413
        assert "max_body_bytes" in r.json()["detail"]
        # Under the limit the body is read and judged as before.
        r = client.post("/missions", content=b'{"goal": 1}', headers=json)
        assert r.status_code == 422
        assert "goal" in r.text


def test_the_limits_are_settings_with_defaults_and_checked_values():
    defaults = load_settings("127.0.0.1:8000", environ={})
    assert (defaults.max_body_bytes, defaults.max_streams, defaults.max_streams_per_client) == (
        4 * 2**20,
        64,
        8,
    )
    env = {
        "SWARM_API_MAX_BODY_BYTES": "65536",
        "SWARM_API_MAX_STREAMS": "10",
        "SWARM_API_MAX_STREAMS_PER_CLIENT": "2",
    }
    s = load_settings("127.0.0.1:8000", environ=env)
    assert (s.max_body_bytes, s.max_streams, s.max_streams_per_client) == (65536, 10, 2)
    with pytest.raises(SettingsError, match="SWARM_API_MAX_STREAMS must be at least 1"):
        load_settings("127.0.0.1:8000", environ={"SWARM_API_MAX_STREAMS": "0"})
    with pytest.raises(SettingsError, match="SWARM_API_MAX_BODY_BYTES must be a whole number"):
        load_settings("127.0.0.1:8000", environ={"SWARM_API_MAX_BODY_BYTES": "4MB"})


# ------------------------------------------------------------------ over a real socket


@pytest.fixture
def served():
    """The app under uvicorn on a loopback port: (app, port)."""
    app, _ = build(max_body_bytes=64 * 1024, max_streams=4, max_streams_per_client=3)
    config = uvicorn.Config(
        app,
        host="127.0.0.1",
        port=0,
        log_level="warning",
        lifespan="off",
        timeout_graceful_shutdown=1,
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_until(lambda: server.started, 10, "uvicorn listening")
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield app, port
    finally:
        server.should_exit = True
        thread.join(10)
        assert not thread.is_alive()


def push_until_answered(port: int, head: bytes, chunk: bytes, total_bytes: int) -> tuple:
    """Send ``head`` then ``chunk`` after ``chunk`` (up to ``total_bytes``) until the server
    answers or stops reading: (bytes of body sent, the answer, whether it closed)."""
    sent = 0
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall(head)
        while sent < total_bytes:
            readable, writable, _ = select.select([sock], [sock], [], 10)
            if readable:
                break
            assert writable, "the server neither reads nor answers"
            try:
                sent += sock.send(chunk)
            except (BrokenPipeError, ConnectionResetError):
                break
        answer = b""
        with contextlib.suppress(ConnectionResetError):
            while part := sock.recv(65536):
                answer += part
        return sent, answer, True


def test_over_a_socket_an_unauthenticated_50_mb_body_is_not_read(served):
    _, port = served
    total = 50 * 2**20
    head = (
        b"POST /missions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        b"Content-Length: %d\r\n\r\n" % total
    )
    sent, answer, _ = push_until_answered(port, head, b"x" * 65536, total)
    assert answer.startswith(b"HTTP/1.1 401"), answer[:200]
    assert b"connection: close" in answer.lower()
    assert sent < total // 10, sent  # the answer came at once, the rest never sent


def test_over_a_socket_a_chunked_body_is_cut_off_past_the_limit(served):
    _, port = served
    total = 50 * 2**20
    head = (
        b"POST /missions HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
        b"Authorization: Bearer " + TOKEN.encode() + b"\r\nTransfer-Encoding: chunked\r\n\r\n"
    )
    data = b"x" * 16384
    chunk = b"%x\r\n" % len(data) + data + b"\r\n"
    sent, answer, _ = push_until_answered(port, head, chunk, total)
    assert answer.startswith(b"HTTP/1.1 413"), answer[:200]
    assert b"65536 bytes" in answer
    assert sent < total // 10, sent


def open_stream(stack: contextlib.ExitStack, client: httpx.Client, path: str) -> httpx.Response:
    return stack.enter_context(client.stream("GET", path, headers=AUTH))


def test_streams_are_capped_per_client_and_in_all_and_a_closed_one_frees_its_slot(served):
    app, port = served
    slots = app.state.stream_slots
    base = f"http://127.0.0.1:{port}"

    def client_from(address: str) -> httpx.Client:
        transport = httpx.HTTPTransport(local_address=address)
        return httpx.Client(base_url=base, transport=transport, timeout=10)

    with contextlib.ExitStack() as stack:
        one, two, three = (stack.enter_context(client_from(f"127.0.0.{k}")) for k in (1, 2, 3))
        first = [
            open_stream(stack, one, path)
            for path in ("/console/live", "/telemetry?rate_hz=1", "/console/live")
        ]
        assert [r.status_code for r in first] == [200, 200, 200]
        over = one.get("/telemetry", headers=AUTH)
        assert over.status_code == 429  # 3 per client
        assert "3 streams" in over.json()["detail"]
        assert "max_streams_per_client" in over.json()["detail"]
        assert open_stream(stack, two, "/console/live").status_code == 200  # 4 in all
        full = three.get("/console/live", headers=AUTH)
        assert full.status_code == 503
        assert full.headers["retry-after"] == "5"
        assert "4 streams" in full.json()["detail"]
        assert one.get("/fence", headers=AUTH).status_code == 200  # other routes: no cap
        assert slots.open() == 4
        assert three.get("/console/live").status_code == 401  # the token before the caps
        assert slots.open() == 4
        first[1].close()  # the client goes away: its stream ends, its slot is given back
        wait_until(lambda: slots.open() == 3, 10, "the closed stream's slot released")
        again = open_stream(stack, three, "/telemetry?rate_hz=1")
        assert again.status_code == 200
        assert slots.open("127.0.0.3") == 1
        line = next(again.iter_lines())
        assert line.startswith("data: ")
        assert orjson.loads(line[6:])["vehicles"][0]["id"] == 1
    wait_until(lambda: slots.open() == 0, 10, "every slot released")


# ------------------------------------------------------------------ idle streams wait


def test_an_idle_console_stream_waits_for_a_snapshot_instead_of_polling(monkeypatch):
    monkeypatch.setattr(api.console, "KEEPALIVE_S", 0.3)
    service = stand_in()
    feed = ConsoleFeed(service)  # type: ignore[arg-type]
    looks = 0
    shared = feed.shared

    def counted(now_s: float):
        nonlocal looks
        looks += 1
        return shared(now_s)

    monkeypatch.setattr(feed, "shared", counted)

    async def run() -> tuple[int, bytes, bytes]:
        stream = feed.stream(0.001, None)  # 1000 Hz asked for: a poller would look 300 times
        try:
            assert await anext(stream) == b"retry: 2000\n\n"
            assert (await anext(stream)).startswith(b"data: ")
            idle = await anext(stream)  # nothing new until the keepalive
            looks_idle = looks
            loop = asyncio.get_running_loop()
            # A snapshot from the ground station's thread wakes it with a frame.
            woken, _ = await asyncio.gather(
                anext(stream), loop.run_in_executor(None, service.on_snapshot[0])
            )
            return looks_idle, idle, woken
        finally:
            await stream.aclose()

    looks_idle, idle, woken = asyncio.run(run())
    assert idle == b": keepalive\n\n"
    assert looks_idle <= 3, looks_idle  # the first frame, the keepalive: no polling between
    assert woken.startswith(b"data: ")
    assert feed.builds == 2  # one per snapshot


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread nice is Linux's")
def test_the_web_thread_is_reniced_alone_and_the_loop_keeps_its_priority():
    """api.serve lowers the thread that runs uvicorn (and what it starts), not the process:
    the flight loop, started before, keeps its nice."""
    from api.serve import WEB_NICE, lower_web_priority

    def nice_of(tid: int) -> int:
        return os.getpriority(os.PRIO_PROCESS, tid)

    loop_tid = threading.get_native_id()
    before = nice_of(loop_tid)
    seen: dict[str, int | bool] = {}

    def web() -> None:
        seen["done"] = lower_web_priority()
        seen["web"] = nice_of(threading.get_native_id())
        child = threading.Thread(
            target=lambda: seen.update(child=nice_of(threading.get_native_id()))
        )
        child.start()
        child.join(5)

    t = threading.Thread(target=web)
    t.start()
    t.join(5)
    assert seen["done"] is True
    assert seen["web"] == max(before, WEB_NICE)
    assert seen["child"] == max(before, WEB_NICE)  # the AnyIO workers it starts later
    assert nice_of(loop_tid) == before
