"""The REST API: through TestClient and through a real uvicorn server, on SITL vehicles."""

import json
import math
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
from flights import start_fleet
from helpers import free_tcp_port, start_swarm, swarm_env, tcp_endpoint, wait_until
from sitl_client import free_ports, stop

from api.client import ApiClient, ApiError, mission_body
from api.settings import SettingsError, load_settings
from flightlog.logfile import read_run
from scenarios import load_scenario

TOKEN = "t0ken-for-the-tests-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def test_settings_refuse_what_they_must():
    with pytest.raises(SettingsError, match="without a token"):
        load_settings("0.0.0.0:8000", environ={})
    with pytest.raises(SettingsError, match="16 characters"):
        load_settings("127.0.0.1:8000", environ={"SWARM_API_TOKEN": "short"})
    with pytest.raises(SettingsError, match="HOST:PORT"):
        load_settings("8000", environ={})
    with pytest.raises(SettingsError, match="0-65535"):
        load_settings("127.0.0.1:70000", environ={})
    ok = load_settings("[::1]:8001", environ={})
    assert (ok.host, ok.port, ok.token) == ("::1", 8001, None)
    assert load_settings("0.0.0.0:80", environ={"SWARM_API_TOKEN": TOKEN}).token == TOKEN


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """Three SITL vehicles (2x speed) and the service behind a TestClient."""
    from flights import api_stack

    data = tmp_path_factory.mktemp("api")
    with api_stack(data, TOKEN) as (client, s):
        wait_until(
            lambda: (
                [v for v in client.get("/vehicles", headers=AUTH).json() if v["ready"]].__len__()
                == 3
            ),
            60,
            "three ready vehicles",
            step_s=0.2,
        )
        yield client, s, data


PUBLIC = {"/healthz", "/", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json"}
"""Routes anyone may GET: the health check and the pages (which then ask for the token)."""


@pytest.mark.e2e
def test_auth_is_required_everywhere_but_healthz(stack):
    from fastapi.routing import APIRoute

    client, _, _ = stack
    assert client.get("/healthz").status_code == 200
    routes = [r for r in client.app.routes if isinstance(r, APIRoute) and r.path not in PUBLIC]
    assert len(routes) >= 8  # every route of the API, found from the app, not listed here
    for route in routes:
        path = re.sub(r"\{\w+\}", "1", route.path)
        for method in route.methods:
            r = client.request(method, path)
            assert r.status_code == 401, (method, path)
            assert r.headers["www-authenticate"] == "Bearer"
            wrong = {"Authorization": "Bearer wrong-token-xxxxxxxx"}
            assert client.request(method, path, headers=wrong).status_code == 401, (method, path)


@pytest.mark.e2e
def test_vehicles_report_frame_and_geodetic_positions(stack):
    client, s, _ = stack
    vehicles = client.get("/vehicles", headers=AUTH).json()
    assert sorted(v["sysid"] for v in vehicles) == [1, 2, 3]
    one = client.get("/vehicles/1", headers=AUTH).json()
    start = s.state.pos_enu_m[0]
    assert math.dist(one["position_enu_m"][:2], start[:2]) < 0.5  # spawned where case2 says
    assert abs(one["lat_deg"] - s.home.lat_deg) < 0.001
    assert one["ready"]
    assert one["link_quality"] > 0.9
    r = client.get("/vehicles/99", headers=AUTH)
    assert r.status_code == 404
    assert "99" in r.json()["detail"]


@pytest.mark.e2e
@pytest.mark.parametrize(
    ("change", "status", "named"),
    [
        (lambda b: b["goal"].update(north_m=float("nan")), 422, "finite"),
        (lambda b: b["goal"].update(east_m=float("inf")), 422, "finite"),
        (lambda b: b["params"]["potential"].update(b=0.01), 422, "b"),
        (lambda b: b["params"]["sensing"].update(comm_range_m=-5.0), 422, "comm_range_m"),
        (lambda b: b["goal"].update(north_m=900.0), 422, "outside the fence"),
        (lambda b: b.update(vehicles=[1, 7]), 422, "unknown vehicles"),
        (lambda b: b.update(colour="red"), 422, "colour"),
        (lambda b: b["params"]["gains"].update(k_maxx=1.0), 422, "k_maxx"),
        (lambda b: b.update(on_arrival="crash"), 422, "on_arrival"),
        (
            lambda b: b["obstacles"].append(
                {"shape": "sphere", "centre_enu_m": [0, 0, 10], "radius_m": -1}
            ),
            422,
            "radius_m",
        ),
        (
            lambda b: b["obstacles"].append(
                {"shape": "box", "min_enu_m": [0, 0, 0], "max_enu_m": [-1, 5, 5]}
            ),
            422,
            "obstacles[0]",
        ),
    ],
)
def test_bad_missions_are_refused_naming_what_is_wrong(stack, change, status, named):
    client, s, _ = stack
    body = mission_body(s)
    change(body)
    headers = {**AUTH, "Content-Type": "application/json"}
    r = client.post("/missions", headers=headers, content=json.dumps(body))  # NaN stays NaN
    assert r.status_code == status, r.text
    assert named in r.text
    assert all(m["state"] != "pending" for m in client.get("/missions", headers=AUTH).json())


def _path_body(s, points, **extra):
    body = mission_body(s)
    del body["goal"]
    body["path"] = [{"east_m": e, "north_m": n, **extra} for e, n in points]
    return body


@pytest.mark.e2e
@pytest.mark.parametrize(
    ("change", "named"),
    [
        (
            lambda b: b.update(goal={"north_m": 0.0, "east_m": 50.0, "alt_m": 10.0}),
            "not goal and path",
        ),
        (lambda b: b["path"][1].update(speed_mps=4.0), r"waypoints[1].speed_mps = 4 m/s"),
        (lambda b: b["path"][0].update(loiter_s=-1.0), "loiter_s"),
        (lambda b: b["path"][1].update(north_m=900.0), "outside the fence"),
        (lambda b: b.update(path_shaping={"cruise_mps": 0.0}), "cruise_mps"),
        (lambda b: b.update(path=[]), "path"),
    ],
)
def test_bad_paths_are_refused_naming_what_is_wrong(stack, change, named):
    client, s, _ = stack
    body = _path_body(s, [(60.0, -5.0), (60.0, 30.0)])
    change(body)
    r = client.post("/missions", headers=AUTH, json=body)
    assert r.status_code == 422, r.text
    assert named in r.text
    assert all(m["state"] != "pending" for m in client.get("/missions", headers=AUTH).json())


@pytest.mark.e2e
def test_the_fence_is_read_replaced_and_a_path_across_an_exclusion_zone_refused(stack):
    client, s, _ = stack
    before = client.get("/fence", headers=AUTH).json()
    assert before["radius_m"] == 400.0
    assert before["alt_max_m"] == 100.0
    assert "circle" in before["type"]
    zone = {
        "kind": "circle",
        "frame": "enu",
        "east_m": 60.0,
        "north_m": 10.0,
        "radius_m": 8.0,
        "inclusion": False,
    }
    fenced = {**before, "type": [*before["type"], "polygon"], "zones": [zone], "margin_m": 2.0}
    bad = {**fenced, "zones": [{**zone, "radius_m": -1.0}]}
    r = client.put("/fence", headers=AUTH, json=bad)
    assert r.status_code == 422, r.text
    assert "zones[0]" in r.text
    assert client.get("/fence", headers=AUTH).json() == before  # nothing changed
    try:
        r = client.put("/fence", headers=AUTH, json=fenced)
        assert r.status_code == 200, r.text
        assert r.json()["zones"][0]["radius_m"] == 8.0
        # leg 1 runs north along east 60 m, through the exclusion circle at (60, 10)
        crossing = client.post(
            "/missions", headers=AUTH, json=_path_body(s, [(60.0, -10.0), (60.0, 30.0)])
        )
        assert crossing.status_code == 422, crossing.text
        assert "exclusion" in crossing.text
        assert "leg 1" in crossing.text
        goal_inside = client.post("/missions", headers=AUTH, json=_path_body(s, [(60.0, 12.0)]))
        assert goal_inside.status_code == 422
        assert "exclusion" in goal_inside.text
    finally:
        assert client.put("/fence", headers=AUTH, json=before).status_code == 200
    assert client.get("/fence", headers=AUTH).json() == before


@pytest.mark.e2e
def test_a_mission_flies_to_arrival_conflicts_are_409_and_the_log_downloads(stack, tmp_path):
    client, s, _ = stack
    r = client.post("/missions", headers=AUTH, json=mission_body(s, on_arrival="hold"))
    assert r.status_code == 202, r.text
    mission = r.json()
    assert r.headers["location"] == f"/missions/{mission['id']}"
    assert mission["state"] == "pending"
    again = client.post("/missions", headers=AUTH, json=mission_body(s, vehicles=[2]))
    assert again.status_code == 409
    assert "held by mission" in again.json()["detail"]
    early = client.get(f"/missions/{mission['id']}/log", headers=AUTH)
    assert early.status_code == 409  # still being written
    events = []
    with client.stream("GET", "/telemetry?rate_hz=5&count=3", headers=AUTH) as sse:
        for text in sse.iter_lines():
            if text.startswith("data:"):
                events.append(json.loads(text[5:]))
    assert len(events) == 3
    assert {v["sysid"] for v in events[0]["vehicles"]} == {1, 2, 3}
    assert client.get("/telemetry?rate_hz=1000", headers=AUTH).status_code == 422

    def ended():
        m = client.get(f"/missions/{mission['id']}", headers=AUTH).json()
        return m if m["state"] in ("done", "aborted", "failed") else None

    final = wait_until(ended, 150, "the mission's end", step_s=0.5)
    assert final["state"] == "done", final
    assert final["arrived"]
    assert final["progress"]["distance_to_goal_m"] < 1.0
    assert final["progress"]["min_separation_m"] > 0.5 * s.params.potential.delta_m
    assert final["started_s"] <= final["ended_s"]
    log = client.get(f"/missions/{mission['id']}/log", headers=AUTH)
    assert log.status_code == 200
    path = tmp_path / "run.mcap"
    path.write_bytes(log.content)
    _, _, data = stack
    for stored in [path, *data.glob("*.sqlite3*")]:  # the log and the history
        assert TOKEN.encode() not in stored.read_bytes(), stored
    run = read_run(path)
    assert run.trajectory.ids.tolist() == [1, 2, 3]
    assert run.topics["/mavlink/raw"].count > 5  # batches of packets (up to 256 or 0.1 s)
    assert any(text.startswith("mission finished") for _, _, text in run.events)
    listed = client.get("/missions", headers=AUTH).json()
    assert listed[0]["id"] == mission["id"]
    assert client.get("/missions/nope", headers=AUTH).status_code == 404


@pytest.mark.e2e
def test_a_real_server_survives_kill_9_with_its_history(tmp_path):
    """uvicorn on an ephemeral port: fly to arrival, start another, kill -9, restart."""
    base = free_ports(3)
    # The restart must not race the vehicles' GCS failsafe (10 vehicle-s, 5 s at 2x).
    host = start_fleet(
        base, 3, "--scenario", "case2", "--param", "FS_GCS_TIMEOUT=60", duration_s=400
    )
    port = free_tcp_port()
    env = swarm_env(SWARM_API_TOKEN=TOKEN)
    gcs_args = [
        *("gcs", "--api", f"127.0.0.1:{port}"),
        *("--vehicle", f"udpout:127.0.0.1:{base}-{base + 2}", "--data-dir", str(tmp_path)),
        *("--zenoh-listen", tcp_endpoint()),
    ]
    s = load_scenario("case2")
    servers = []

    def serve():
        log = (tmp_path / f"gcs{len(servers)}.log").open("wb")
        servers.append(start_swarm(*gcs_args, env=env, stdout=log, stderr=log))
        log.close()
        client = ApiClient(f"http://127.0.0.1:{port}", token=TOKEN)

        def healthy():
            try:
                return client.health()
            except ApiError:
                return None

        wait_until(healthy, 30, "the API", step_s=0.2)
        return client

    try:
        client = serve()
        wait_until(
            lambda: sum(v["ready"] for v in client.vehicles()) == 3,
            60,
            "ready vehicles",
            step_s=0.2,
        )
        first = client.start(mission_body(s))
        done = wait_until(
            lambda: (m := client.mission(first["id"]))["state"] in ("done", "failed") and m,
            150,
            "the first mission",
            step_s=0.5,
        )
        assert done["state"] == "done", done
        goal = s.goal.position_enu_m + np.array([0.0, -60.0, 0.0])  # back south, 60 m
        second = client.start(mission_body(s, goal_enu_m=goal))
        wait_until(
            lambda: client.mission(second["id"])["state"] == "flying", 60, "flying", step_s=0.2
        )
        servers[0].send_signal(signal.SIGKILL)
        servers[0].wait(timeout=10)
        client.close()
        client = serve()
        history = {m["id"]: m for m in client.missions()}
        assert history[first["id"]]["state"] == "done"
        assert history[first["id"]]["arrived"]
        assert history[second["id"]]["state"] == "interrupted"
        assert "flying" in history[second["id"]]["reason"]
        # Its vehicles, still in the air in GUIDED, are told to hold where they are.
        log1 = tmp_path / "gcs1.log"
        wait_until(
            lambda: log1.read_text().count("was in an interrupted mission: holding it") == 3,
            30,
            "the three holds",
            step_s=0.2,
        )

        def hovering():
            vs = client.vehicles()
            return all(np.linalg.norm(v["velocity_enu_mps"]) < 0.5 for v in vs) and vs

        for v in wait_until(hovering, 30, "the vehicles hovering", step_s=0.2):
            assert (v["mode"], v["armed"]) == ("GUIDED", True), v
            assert v["position_enu_m"][2] > 5.0, v
        # The shell client reads the same history.
        cli = [sys.executable, "-m", "swarm_cli", "mission", "--api", f"http://127.0.0.1:{port}"]
        listed = subprocess.run([*cli, "list"], capture_output=True, text=True, env=env, timeout=60)
        assert listed.returncode == 0, listed.stderr
        assert f"{first['id']}  done" in listed.stdout
        assert f"{second['id']}  interrupted" in listed.stdout
        missing = subprocess.run(
            [*cli, "status", "nope"], capture_output=True, text=True, env=env, timeout=60
        )
        assert missing.returncode == 2
        assert "404" in missing.stderr
        # The interrupted mission's vehicles are free again for a new one.
        wait_until(
            lambda: sum(v["ready"] for v in client.vehicles()) == 3,
            60,
            "ready vehicles",
            step_s=0.2,
        )
        third = client.start(mission_body(s, goal_enu_m=goal))
        assert third["vehicles"] == [1, 2, 3]
        client.abort(third["id"])
        client.close()
    finally:
        for p in servers:
            stop(p)
        stop(host)


@pytest.mark.e2e
def test_a_vehicle_leaving_the_geofence_aborts_its_mission_to_a_hold(tmp_path):
    """The goal is inside a 155 m fence, 153 m out; a formation around it must reach outside.
    Flown without the safety filter (which would push the vehicle back: see
    test_fence_walls), the mission is held as a vehicle is about to leave (or leaves),
    and nobody is far out.

    The runs directory is unwritable (a file stands where it should be): the mission flies
    all the same and says its log was not recorded.
    """
    import dataclasses

    from gcs.geofence import Geofence
    from gcs.history import MissionHistory
    from gcs.service import MissionRequest, SwarmService
    from swarm_core import SafetyParams

    s = load_scenario("case2")
    blocked = tmp_path / "runs"
    blocked.write_text("a file, not a directory")
    base = free_ports(3)
    host = start_fleet(base, 3, "--scenario", "case2", duration_s=300)
    try:
        with SwarmService(
            [f"udpout:127.0.0.1:{base}-{base + 2}"],
            history=MissionHistory(tmp_path / "missions.sqlite3"),
            runs_dir=blocked,
            zenoh_listen=[tcp_endpoint()],
            home=s.home,
            geofence=Geofence(radius_m=155.0, max_alt_m=50.0),
        ) as service:
            wait_until(
                lambda: sum(v["ready"] for v in service.vehicles()) == 3, 60, "ready", step_s=0.2
            )
            unfiltered = dataclasses.replace(s.params, safety=SafetyParams(enabled=False))
            row = service.submit(
                MissionRequest(goal_enu_m=s.goal.position_enu_m, params=unfiltered, name="fence")
            )
            end = wait_until(
                lambda: (m := service.mission(row.id)).state in ("done", "aborted", "failed") and m,
                150,
                "the mission's end",
                step_s=0.5,
            )
            vehicles = service.vehicles()
    finally:
        stop(host)
    assert end.state == "aborted", end
    # held before it left (its position a second ahead was outside), or as it left
    assert "leave the geofence" in end.reason or "left the geofence" in end.reason
    assert "log not recorded" in end.reason
    assert all(np.hypot(*v["position_enu_m"][:2]) < 155.0 + 3.0 for v in vehicles)
    assert all(v["armed"] for v in vehicles)  # held in the air, not landed
    assert all(v["position_enu_m"][2] > 5.0 for v in vehicles)
