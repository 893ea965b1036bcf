"""The web console: its frame and routes in-process, then end to end in headless Chromium.

The browser test drives Debian's Chromium (tests/browser.py: loopback only)
against a real ``swarm up`` stack of three sped-up SITL vehicles with a
token, reached through a small TCP relay the test can cut: the page asks
for the token, says so on a 401, shows the three vehicles where /vehicles
puts them, starts a mission from a click on the map and shows it flying,
says the stream dropped and reconnects, aborts after a confirmation, and
says so when the service stops. A screenshot of each step goes to the test's
temporary folder.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import subprocess
import threading
from types import SimpleNamespace

import numpy as np
import orjson
import pytest
from helpers import free_tcp_port, start_swarm, stop_process, swarm_env, tcp_endpoint, wait_until
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_client import FLIGHT_SPEEDUP, free_ports

from api.client import ApiClient, ApiError
from api.console import ConsoleFeed, build_frame, mission_overlay, neighbour_links
from flightlog.live import LiveBus
from flightlog.recorder import TOPIC_EVENTS, TOPIC_METRICS, TOPIC_MISSION, topic_command
from gcs.geofence import Geofence
from gcs.mavlink.fleet import FleetRegistry
from swarm_mavlink.geo import Home

TOKEN = "console-test-token-0123456789"
SPEEDUP = float(FLIGHT_SPEEDUP)

# ------------------------------------------------------------------ in-process


def _fleet_message(sysid: int, kind: str, **fields):
    cls = {"HEARTBEAT": mav.MAVLink_heartbeat_message}
    if kind in cls:
        msg = cls[kind](
            mav.MAV_TYPE_QUADROTOR,
            mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            4,
            mav.MAV_STATE_STANDBY,
            3,
        )
    else:
        msg = mav.MAVLink_global_position_int_message(
            0, -353632610, 1491652300, 584000, 0, 0, 0, 0, fields["hdg"]
        )
    msg.pack(mav.MAVLink(None, srcSystem=sysid, srcComponent=1))
    return msg


def test_the_fleet_reads_the_heading_and_knows_when_it_is_unknown():
    reg = FleetRegistry()
    reg.on_message("link", _fleet_message(1, "HEARTBEAT"), 0.0)
    rec = reg.on_message("link", _fleet_message(1, "GLOBAL_POSITION_INT", hdg=27050), 0.1)
    assert rec is not None
    assert rec.heading_deg == pytest.approx(270.5)
    reg.on_message("link", _fleet_message(1, "GLOBAL_POSITION_INT", hdg=65535), 0.2)
    assert rec.heading_deg is None


def _fake_service(positions: dict[int, list[float]]) -> SimpleNamespace:
    rows = [
        {
            "id": i,
            "position_enu_m": p,
            "mode": "GUIDED",
            "armed": True,
            "ready": True,
            "lost": False,
            "heading_deg": 90.04,
            "velocity_enu_mps": [1.234, 0.0, 0.0],
            "battery_pct": 80,
            "link_quality": 1.0,
            "last_heard_s": 0.123,
            "mission": "m1",
        }
        for i, p in positions.items()
    ]
    return SimpleNamespace(
        vehicles=lambda: list(rows),
        home=Home(-35.36, 149.16, 584.0),
        fence_frame=lambda: (
            Geofence(radius_m=300.0).to_fence().in_frame(Home(-35.36, 149.16, 584.0))
        ),
        live=LiveBus(),
        missions=lambda limit=1000: [],
        on_snapshot=[],
    )


def test_links_are_the_pairs_in_range_and_an_unlimited_range_links_all_few():
    positions = {1: [0.0, 0.0, 10.0], 2: [5.0, 0.0, 10.0], 3: [30.0, 0.0, 10.0]}
    assert sorted(map(sorted, neighbour_links([1, 2, 3], positions, 10.0))) == [[1, 2]]
    assert neighbour_links([1, 2, 3], positions, None) == [[1, 2], [1, 3], [2, 3]]
    assert neighbour_links([1, 2, 3, 9], positions, 40.0) is not None  # 9 not placed: left out
    many = {i: [float(i), 0.0, 0.0] for i in range(1, 100)}
    assert neighbour_links(list(many), many, None) is None  # N^2 lines: not drawn


def test_an_overlay_carries_goal_centre_commands_and_obstacles():
    positions = {1: [0.0, 0.0, 10.0], 2: [5.0, 0.0, 10.0]}
    latest = {
        TOPIC_MISSION: {
            "name": "m",
            "ids": np.array([1, 2]),
            "goal": {"position_enu_m": np.array([50.0, 20.0, 10.0])},
            "params": {"sensing": {"comm_range_m": 8.0}},
            "obstacles": [{"shape": "cylinder", "centre_en_m": [10.0, 0.0], "radius_m": 2.0}],
        },
        TOPIC_METRICS: {"ids": np.array([1, 2]), "centre_enu_m": np.array([2.5, 0.0, 10.0])},
        topic_command(1): {"command_enu_mps": np.array([1.0, 0.5, 0.0])},
    }
    o = mission_overlay("m1", latest, positions)
    assert o is not None
    assert o["ids"] == [1, 2]
    assert o["comm_range_m"] == 8.0
    assert o["links"] == [[1, 2]]
    assert list(o["commands"]) == ["1"]
    assert mission_overlay("m2", {}, positions) is None  # nothing to draw before its mission


def test_a_path_missions_overlay_carries_its_path_reference_and_progress():
    line = [[0.0, 0.0, 10.0], [30.0, 0.0, 10.0], [30.0, 20.0, 10.0]]
    latest = {
        TOPIC_MISSION: {
            "ids": [1],
            "goal": {"position_enu_m": [30.0, 20.0, 10.0]},
            "path": {"waypoints": [{}, {}], "polyline_enu_m": line},
        },
        TOPIC_METRICS: {
            "ids": [1],
            "path": {"leg": 1, "cross_track_m": 0.4, "reference_enu_m": [30.0, 5.0, 10.0]},
        },
    }
    o = mission_overlay("m1", latest, {1: [29.6, 4.0, 10.0]})
    assert o is not None
    assert o["path_enu_m"] == line
    assert o["reference_enu_m"] == [30.0, 5.0, 10.0]
    assert (o["path_leg"], o["path_legs"], o["cross_track_m"]) == (1, 2, 0.4)
    plain = mission_overlay("m2", {TOPIC_MISSION: {"ids": [1]}}, {})
    assert plain is not None
    assert plain["path_enu_m"] is None  # A to B: no path drawn


def test_one_frame_is_built_per_snapshot_and_each_console_gets_its_new_events():
    service = _fake_service({1: [0.0, 0.0, 10.0], 2: [5.0, 0.0, 10.0]})
    bus: LiveBus = service.live
    bus.publish(TOPIC_EVENTS, "foxglove.Log", 1, {"level": 2, "message": "a"}, mission="m1")
    feed = ConsoleFeed(service)  # type: ignore[arg-type]
    assert service.on_snapshot == [feed._snapshot]

    async def frames(after, count, *, then=None):
        """The first ``count`` frames of a console connecting after seq ``after``;
        ``then()`` runs after each frame."""
        out = []
        gen = feed.stream(0.001, after)
        async for chunk in gen:
            if chunk.startswith(b"data: "):
                out.append(orjson.loads(chunk[6:]))
                if len(out) == count:
                    break
                if then is not None:
                    then()
        await gen.aclose()
        return out

    def snapshot_and_event():
        service.on_snapshot[0]()
        bus.publish(TOPIC_EVENTS, "foxglove.Log", 2, {"level": 4, "message": "b"}, mission=None)

    first, second = asyncio.run(frames(None, 2, then=snapshot_and_event))
    assert [e["message"] for e in first["events"]] == ["a"]
    assert [e["message"] for e in second["events"]] == ["b"]
    assert second["seq"] == 2
    assert [v["id"] for v in first["vehicles"]] == [1, 2]
    assert first["vehicles"][0]["velocity_enu_mps"] == [1.23, 0.0, 0.0]  # rounded to 1 cm/s
    assert first["vehicles"][0]["heading_deg"] == 90.0
    assert first["geofence"]["zones"][0]["circle_en_m"] == [0.0, 0.0, 300.0]
    assert first["home"]["lat_deg"] == -35.36
    builds = feed.builds
    (again,) = asyncio.run(frames(1, 1))  # a console reconnecting after seq 1: misses nothing
    assert [e["message"] for e in again["events"]] == ["b"]
    assert feed.builds == builds  # no snapshot since: the shared frame was reused
    assert build_frame(service, [])["overlays"] == []  # type: ignore[arg-type]


def test_the_console_routes_their_token_and_their_422s():
    from fastapi.testclient import TestClient

    from api.app import create_app
    from api.settings import Settings

    service = _fake_service({1: [0.0, 0.0, 10.0]})
    app = create_app(service, Settings(token=TOKEN), manage_service=False)  # type: ignore[arg-type]
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with TestClient(app) as client:
        page = client.get("/")
        assert page.status_code == 200  # the page itself needs no token
        assert "<canvas" in page.text
        assert client.get("/console/console.js").headers["content-type"].startswith("text/")
        assert client.get("/console/presets").status_code == 401
        assert client.get("/console/live").status_code == 401
        presets = {p["name"]: p for p in client.get("/console/presets", headers=auth).json()}
        assert presets["case2"]["goal"] == {"north_m": -30.0, "east_m": 150.0, "alt_m": 10.0}
        assert presets["case5"]["params"]["sensing"]["comm_range_m"] == 40.0
        for query, named in [("rate_hz=0", "rate_hz"), ("rate_hz=1000", "rate_hz")]:
            r = client.get(f"/console/live?{query}", headers=auth)
            assert r.status_code == 422
            assert named in r.text
        r = client.get("/console/live?after=-3", headers=auth)
        assert r.status_code == 422
        assert "after" in r.text
        paths = client.get("/openapi.json").json()["paths"]
        assert not any(p == "/" or p.startswith("/console") for p in paths)


# ------------------------------------------------------------------ end to end, in Chromium


class Relay:
    """A loopback TCP relay in front of the API that the test can cut and refuse.

    ``cut()`` closes every open connection (the browser sees its stream drop);
    while ``refusing`` the relay closes new connections at once (the service
    looks unreachable).
    """

    def __init__(self, upstream_port: int) -> None:
        self.upstream = ("127.0.0.1", upstream_port)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.refusing = False
        self._open: list[socket.socket] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._accept, daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.server.accept()
            except OSError:
                return  # closed
            if self.refusing:
                client.close()
                continue
            try:
                up = socket.create_connection(self.upstream, timeout=5)
            except OSError:
                client.close()
                continue
            up.settimeout(None)
            with self._lock:
                self._open += [client, up]
            for a, b in ((client, up), (up, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                with self._lock:
                    if s in self._open:
                        self._open.remove(s)
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)
                s.close()

    def cut(self) -> None:
        with self._lock:
            sockets, self._open = self._open, []
        for s in sockets:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self.refusing = True
        self.server.close()
        self.cut()


class TileServer:
    """A loopback map-tile server (every tile one small PNG) that counts its requests."""

    def __init__(self) -> None:
        import http.server
        import struct
        import zlib

        def chunk(kind: bytes, data: bytes) -> bytes:
            crc = zlib.crc32(kind + data) & 0xFFFFFFFF
            return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

        rows = b"".join(b"\x00" + b"\x30\x40\x50" * 256 for _ in range(256))
        header = struct.pack(">IIBBBBB", 256, 256, 8, 2, 0, 0, 0)
        png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows))
        png += chunk(b"IEND", b"")
        self.paths: list[str] = []
        paths = self.paths

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                paths.append(self.path)
                self.send_response(200)
                self.send_header("Content-Type", "image/png")
                self.send_header("Content-Length", str(len(png)))
                self.end_headers()
                self.wfile.write(png)

            def log_message(self, *args) -> None:
                pass

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_port}/tiles/{{z}}/{{x}}/{{y}}.png"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def stack(tmp_path):
    """``swarm up``: three SITL vehicles at 2x, the API with a token; its URL behind a relay."""
    port = free_tcp_port()
    base = free_ports(3)
    log = (tmp_path / "up.log").open("wb")
    proc = start_swarm(
        *("up", "--count", "3", "--speedup", FLIGHT_SPEEDUP, "--base-port", str(base)),
        *("--api", f"127.0.0.1:{port}", "--data-dir", str(tmp_path / "runs")),
        *("--zenoh-listen", tcp_endpoint()),
        env=swarm_env(SWARM_API_TOKEN=TOKEN),
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    log.close()
    relay = Relay(port)
    client = ApiClient(f"http://127.0.0.1:{port}", token=TOKEN)

    def ready():
        try:
            return sum(v["ready"] for v in client.vehicles()) == 3
        except ApiError:
            return False

    try:
        wait_until(ready, 90, "three ready vehicles behind the API", step_s=0.3)
        yield SimpleNamespace(
            proc=proc, client=client, relay=relay, url=f"http://127.0.0.1:{relay.port}/"
        )
    finally:
        client.close()
        relay.close()
        stop_process(proc)
        print((tmp_path / "up.log").read_text()[-3000:])


def _banner(page) -> tuple[str, str]:
    return page.evaluate(
        "(() => { const b = document.getElementById('banner');"
        " return [b.hidden ? '' : b.dataset.kind, b.textContent]; })()"
    )


def _drawn_enu(page) -> dict[int, tuple[float, float]]:
    """Where the page drew each vehicle, turned back to ENU metres through its own view."""
    got = page.evaluate(
        "(() => { const c = window.__console; return Object.entries(c.drawn).map(([id, p]) =>"
        " { const q = c.screenToEnu(p.x, p.y); return [Number(id), q.e, q.n]; }); })()"
    )
    return {int(i): (e, n) for i, e, n in got}


def _check_drawn_against_the_page_frame(page) -> None:
    """Each marker is exactly where the view puts its frame's position (to 0.01 px): the frame
    it was drawn from, since a newer one may have come and wait for the next animation frame."""
    worst = page.evaluate(
        "(() => { const c = window.__console; let worst = 0;"
        " for (const v of c.drawnFrame.vehicles) { const d = c.drawn[v.id];"
        "   const s = c.enuToScreen(v.position_enu_m[0], v.position_enu_m[1]);"
        "   worst = Math.max(worst, Math.hypot(d.x - s.x, d.y - s.y)); } return worst; })()"
    )
    assert worst < 0.01


def _check_drawn_against_api(page, client, *, slack_s: float) -> dict[int, tuple[float, float]]:
    """The drawn positions match GET /vehicles, within what the vehicles fly in ``slack_s``."""
    drawn = _drawn_enu(page)
    vehicles = client.vehicles()
    assert sorted(drawn) == sorted(v["id"] for v in vehicles) == [1, 2, 3]
    for v in vehicles:
        speed = math.hypot(*v["velocity_enu_mps"][:2]) * SPEEDUP
        e, n = drawn[v["id"]]
        error = math.dist((e, n), v["position_enu_m"][:2])
        assert error < 0.5 + speed * slack_s, (v["id"], error, speed)
    return drawn


@pytest.mark.e2e
def test_the_console_in_chromium_against_swarm_up(stack, tmp_path):
    from browser import chromium

    shots = tmp_path / "screenshots"
    shots.mkdir()
    errors: list[str] = []
    client = stack.client
    with chromium(viewport={"width": 1280, "height": 800}) as context:
        page = context.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(stack.url)

        # 1. It asks for the token; a wrong one is refused with a 401 message.
        page.wait_for_selector("#token-dialog[open]", timeout=15000)
        page.screenshot(path=shots / "01-token.png")
        page.fill("#token-input", "a-wrong-token-0123456789")
        page.click("#token-submit")
        page.wait_for_function(
            "document.getElementById('banner').dataset.kind === 'auth'", timeout=15000
        )
        _, text = _banner(page)
        assert "401" in text
        assert page.is_visible("#token-dialog")
        page.screenshot(path=shots / "02-refused.png")

        # 2. With the token: three rows, three markers where /vehicles says.
        page.fill("#token-input", TOKEN)
        page.click("#token-submit")
        page.wait_for_function(
            "document.querySelectorAll('#fleet-rows tr').length === 3"
            " && Object.keys(window.__console.drawn).length === 3",
            timeout=20000,
        )
        assert _banner(page)[0] == ""
        assert page.evaluate("sessionStorage.getItem('swarm-gcs.token')") == TOKEN
        rows = page.locator("#fleet-rows tr td:first-child").all_text_contents()
        assert sorted(rows) == ["1", "2", "3"]
        _check_drawn_against_the_page_frame(page)
        start = _check_drawn_against_api(page, client, slack_s=0.6)
        headings = page.evaluate("window.__console.model.frame.vehicles.map(v => v.heading_deg)")
        assert all(isinstance(h, int | float) for h in headings), headings
        page.screenshot(path=shots / "03-fleet.png")

        # Map tiles: none fetched by default; a configured (loopback) tile server is used.
        tiles = TileServer()
        try:
            assert tiles.paths == []
            page.click("#map-tiles")
            page.fill("#tiles-input", tiles.url)
            page.click("#tiles-form button[value=save]")
            # (a Playwright wait, as for every request of the page's: see the abort below)
            page.wait_for_function(
                "[...window.__console.map.tiles.values()].some(i => i.complete && i.naturalWidth)",
                timeout=15000,
            )
            assert tiles.paths
            z = {int(p.split("/")[2]) for p in tiles.paths}
            assert z <= set(range(15, 20)), z  # zoomed to the swarm: a few hundred metres
            page.screenshot(path=shots / "03b-tiles.png")
            page.click("#map-tiles")
            page.click("#tiles-form button[value=off]")
            page.wait_for_function(
                "localStorage.getItem('swarm-gcs.tiles') === null"
                " && window.__console.map.tileUrl === ''",
                timeout=5000,
            )
        finally:
            tiles.close()

        # 3. A mission from a click on the map: 45 m east and 20 m north of home.
        goal_e, goal_n = 45.0, 20.0
        box = page.locator("#map").bounding_box()
        assert box is not None

        def goal_on_screen():
            s = page.evaluate(f"window.__console.enuToScreen({goal_e}, {goal_n})")
            inside = 40 < s["x"] < box["width"] - 40 and 40 < s["y"] < box["height"] - 40
            return s if inside else None

        for _ in range(12):  # zoom out (the wheel, over the map's centre) until the goal shows
            if goal_on_screen():
                break
            page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            page.mouse.wheel(0, 400)
            page.wait_for_function("!window.__console.map.dirty", timeout=5000)
        s = goal_on_screen()
        assert s, "the goal never came into view"
        page.mouse.click(box["x"] + s["x"], box["y"] + s["y"])
        page.wait_for_selector("#start-form:not([hidden])", timeout=5000)
        north = float(page.input_value("#goal-north"))
        east = float(page.input_value("#goal-east"))
        assert math.dist((east, north), (goal_e, goal_n)) < 1.0  # within a pixel or so
        assert page.input_value("#preset") == "case2"
        page.select_option("#on-arrival", "hold")
        page.fill("#mission-name", "console-e2e")
        page.screenshot(path=shots / "04-start-form.png")
        with page.expect_response(lambda r: r.url.endswith("/missions")) as answer:
            page.click("#start-submit")
        assert answer.value.status == 202
        page.wait_for_selector("#start-form", state="hidden", timeout=15000)

        def live_mission():
            ms = [m for m in client.missions() if m["request"].get("name") == "console-e2e"]
            return ms[0] if ms and ms[0]["state"] == "flying" else None

        mission = wait_until(live_mission, 90, "the console's mission flying", step_s=0.3)
        assert mission["request"]["goal"] == {"north_m": north, "east_m": east, "alt_m": 10.0}
        page.wait_for_function("window.__console.model.frame.overlays.length === 1", timeout=15000)
        overlay = page.evaluate("window.__console.model.frame.overlays[0]")
        assert overlay["id"] == mission["id"]
        assert math.dist(overlay["goal_enu_m"][:2], (east, north)) < 0.01

        def moved():
            drawn = _drawn_enu(page)
            return all(math.dist(drawn[i], start[i]) > 10.0 for i in (1, 2, 3))

        wait_until(moved, 90, "the drawn vehicles to move 10 m", step_s=0.3)
        _check_drawn_against_the_page_frame(page)
        _check_drawn_against_api(page, client, slack_s=1.0)
        item = f"#missions li[data-id='{mission['id']}']"
        page.wait_for_selector(f"{item}[data-state='flying'], {item}[data-state='arrived']")
        page.screenshot(path=shots / "05-flying.png")

        # 4. The stream drops (the relay cuts it and refuses for a while), then comes back.
        frames = page.evaluate("window.__console.stream.frames")
        stack.relay.refusing = True
        stack.relay.cut()
        page.wait_for_function(
            "['dropped', 'down'].includes(document.getElementById('banner').dataset.kind)"
            " && /Reconnecting in \\d+ s/.test(document.getElementById('banner').textContent)",
            timeout=15000,
        )
        page.screenshot(path=shots / "06-dropped.png")
        stack.relay.refusing = False
        page.wait_for_function(
            "document.getElementById('banner').hidden"
            f" && window.__console.stream.frames > {frames + 5}",
            timeout=30000,
        )

        # 5. Abort, after the confirmation.
        page.click(f"#missions button[data-abort='{mission['id']}']")
        page.wait_for_selector("#abort-dialog[open]", timeout=5000)
        page.screenshot(path=shots / "07-abort-confirm.png")
        # (wait for the answer in Playwright: the page's requests pass the route guard only
        # while Playwright has control, not while this thread sleeps in wait_until)
        with page.expect_response(lambda r: r.url.endswith("/abort")) as answer:
            page.click("#abort-confirm")
        assert answer.value.status == 200
        ended = wait_until(
            lambda: (m := client.mission(mission["id"]))["state"] in ("aborted", "failed") and m,
            60,
            "the aborted mission",
            step_s=0.3,
        )
        assert ended["state"] == "aborted", ended
        assert "operator" in ended["reason"]
        page.wait_for_selector(
            f"#missions li[data-id='{mission['id']}'][data-state='aborted']", timeout=15000
        )
        page.wait_for_function(
            "[...document.querySelectorAll('#events li')]"
            ".some(li => /aborted/.test(li.textContent))",
            timeout=15000,
        )
        page.screenshot(path=shots / "08-aborted.png")

        # 6. Events name vehicles: hovering one highlights them on the map.
        named = page.evaluate(
            "import('/console/view.js').then(m => [...m.namedVehicles("
            "'separation alarm: vehicles 2 and 5 are 1.1 m apart; vehicle 7, vehicles 1, 4 and 9'"
            ")])"
        )
        assert sorted(named) == [1, 2, 4, 5, 7, 9]

        # 7. The service stops: the console says it cannot reach it.
        stop_process(stack.proc)
        page.wait_for_function(
            "document.getElementById('banner').dataset.kind === 'down'"
            " && /Cannot reach the ground station/"
            ".test(document.getElementById('banner').textContent)",
            timeout=30000,
        )
        page.screenshot(path=shots / "09-stopped.png")
        assert context.offsite == []
    assert errors == []
