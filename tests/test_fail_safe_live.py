"""The flight loop fails safe through the REST service, on three SITL vehicles over UDP.

A fault injected into a flying mission's control step, and a step that gets
stuck: every vehicle is braked within 0.5 s (the commands on the wire, seen by
a tap on the ground station, or the watchdog's brake), the mission ends
``failed`` naming why, /healthz says 503 while the loop is stuck and 200 once
it is back, and the next mission flies.
"""

import re
import threading
import time

import numpy as np
import pytest
from helpers import wait_until

from api.client import mission_body
from gcs.watchdog import STUCK_S

TOKEN = "t0ken-for-the-tests-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
BRAKE_WITHIN_S = 0.5


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from flights import api_stack

    data = tmp_path_factory.mktemp("failsafe")
    with api_stack(data, TOKEN) as (client, s):
        wait_until(
            lambda: sum(v["ready"] for v in client.get("/vehicles", headers=AUTH).json()) == 3,
            60,
            "three ready vehicles",
            step_s=0.2,
        )
        yield client, s, client.app.state.service


def _goal_away(client, s) -> list[float] | None:
    """The scenario's goal, or 80 m short of it when the swarm already holds there (a
    test before this one flew it there): a mission that arrives at once is no flight."""
    rows = client.get("/vehicles", headers=AUTH).json()
    here = [r["position_enu_m"] for r in rows if r["position_enu_m"] is not None]
    goal = np.asarray(s.goal.position_enu_m, dtype=float)
    if here and np.linalg.norm(np.mean(here, axis=0)[:2] - goal[:2]) < 40.0:
        return [goal[0] - 80.0, goal[1], goal[2]]
    return None


def _fly(client, s):
    """A mission started and flying, with the mission object the loop flies."""
    body = mission_body(s, on_arrival="hold", goal_enu_m=_goal_away(client, s))
    r = client.post("/missions", headers=AUTH, json=body)
    assert r.status_code == 202, r.text
    mission_id = r.json()["id"]
    service = client.app.state.service

    def flying():
        state = client.get(f"/missions/{mission_id}", headers=AUTH).json()["state"]
        assert state not in ("done", "failed", "aborted"), state
        live = {mid: m for mid, m, _ in service.live_missions()}
        m = live.get(mission_id)
        return m if m is not None and state == "flying" and m.clock_s > 0 else None

    mission = wait_until(flying, 90, "the mission flying", step_s=0.1)
    # Well under way: a few seconds of commands.
    start = mission.clock_s
    wait_until(lambda: mission.clock_s > start + 3.0, 30, "three mission seconds", step_s=0.1)
    return mission_id, mission


def _ended(client, mission_id, timeout_s=30.0):
    def end():
        m = client.get(f"/missions/{mission_id}", headers=AUTH).json()
        return m if m["state"] in ("done", "aborted", "failed", "interrupted") else None

    return wait_until(end, timeout_s, "the mission's end", step_s=0.05)


class _ZeroVelocityTap:
    """When each vehicle was first sent a zero velocity after :meth:`arm` (the brake)."""

    def __init__(self) -> None:
        self.armed_at: float | None = None
        self.braked: dict[int, float] = {}
        self.lock = threading.Lock()

    def arm(self) -> None:
        self.armed_at = time.monotonic()

    def __call__(self, direction, link, sysid, msg, packet) -> None:
        if direction != "out" or self.armed_at is None or sysid is None:
            return
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            if (msg.vx, msg.vy, msg.vz) == (0.0, 0.0, 0.0):
                with self.lock:
                    self.braked.setdefault(sysid, time.monotonic())


def _next_mission_flies(client, s):
    mission_id, _ = _fly(client, s)
    assert client.post(f"/missions/{mission_id}/abort", headers=AUTH).status_code in (200, 202)
    assert _ended(client, mission_id, 60)["state"] in ("aborted", "done")


@pytest.mark.e2e
def test_a_control_step_that_raises_brakes_every_vehicle_fails_and_the_next_flies(stack):
    client, s, service = stack
    tap = _ZeroVelocityTap()
    service.gs.tap(tap)
    mission_id, mission = _fly(client, s)

    def boom(*_a, **_k):
        raise ValueError("all the input arrays must have the same shape")

    tap.arm()
    mission.agents.step = boom  # what a fence of absurd numbers did in gcs/fence.py
    final = _ended(client, mission_id)
    assert final["state"] == "failed"
    assert "ValueError" in final["reason"]
    assert "braked" in final["reason"]
    wait_until(lambda: len(tap.braked) == 3, 5, "a brake for every vehicle")
    assert max(tap.braked.values()) - tap.armed_at < BRAKE_WITHIN_S
    assert client.get("/healthz").status_code == 200  # the loop lives on
    _next_mission_flies(client, s)


@pytest.mark.e2e
def test_a_stuck_step_is_braked_by_the_watchdog_healthz_says_503_and_the_next_flies(stack):
    client, s, service = stack
    mission_id, mission = _fly(client, s)
    dog = service.watchdog
    brakes: list[float] = []
    real_brake = dog._brake

    def counted(age_s):
        brakes.append(time.monotonic())
        real_brake(age_s)

    dog._brake = counted
    release = threading.Event()
    real_step = mission.agents.step

    def stuck(*a, **k):
        release.wait(10.0)  # a deadlock, bounded so that the test ends whatever happens
        return real_step(*a, **k)

    stuck_at = time.monotonic()
    mission.agents.step = stuck
    try:
        r = wait_until(
            lambda: (h := client.get("/healthz")).status_code == 503 and h, 5, "a 503 /healthz"
        )
        assert r.json()["status"] == "failing"
        assert "has not passed" in r.json()["reason"]
        # A mission asked of a stuck loop would stay pending for ever: refused, saying why.
        refused = client.post("/missions", headers=AUTH, json=mission_body(s, vehicles=[1]))
        assert refused.status_code == 409, refused.text
        assert "cannot fly it now" in refused.json()["detail"]
        wait_until(lambda: brakes, 5, "the watchdog's brake")
        assert brakes[0] - stuck_at < BRAKE_WITHIN_S + 0.1  # the step began at most 0.1 s in
        metrics = client.get("/metrics", headers=AUTH).text
        age = [ln for ln in metrics.splitlines() if ln.startswith("swarm_loop_last_pass_age")]
        assert age
        assert float(age[0].split()[-1]) > 0.15  # a live loop passes every 10 ms
        # Stuck, not merely starved: silent past STUCK_S, after which its missions fail.
        wait_until(
            lambda: service.health()["loop_age_s"] > STUCK_S + 0.2, 8, "a loop stuck past STUCK_S"
        )
    finally:
        release.set()
    final = _ended(client, mission_id)
    assert final["state"] == "failed"
    assert "stalled" in final["reason"]
    assert "watchdog braked" in final["reason"]
    wait_until(lambda: client.get("/healthz").status_code == 200, 5, "a healthy loop again")

    # The vehicles held where they were braked: none is moving off.
    def still():
        rows = client.get("/vehicles", headers=AUTH).json()
        return all(np.hypot(*r["velocity_enu_mps"][:2]) < 0.5 for r in rows)

    wait_until(still, 10, "every vehicle braked to a hover")
    _next_mission_flies(client, s)


@pytest.mark.e2e
def test_a_short_stall_is_braked_and_the_swarm_flies_on_to_arrival(stack):
    """A starved loop, silent a second (past the watchdog's bound, short of STUCK_S): its
    vehicles are braked meanwhile, and the mission picks up and arrives."""
    client, s, service = stack
    mission_id, mission = _fly(client, s)
    dog = service.watchdog
    stalls_before = dog.stalls
    real_step = mission.agents.step
    once = threading.Event()

    def slow_once(*a, **k):
        if not once.is_set():
            once.set()
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:  # a second of work that will not yield
                pass
        return real_step(*a, **k)

    mission.agents.step = slow_once
    final = _ended(client, mission_id, 150)
    assert final["state"] == "done", final
    assert final["arrived"]
    assert dog.stalls == stalls_before + 1
    assert final["progress"]["min_separation_m"] > 2.0


@pytest.mark.e2e
def test_a_fence_of_absurd_numbers_mid_flight_leaves_no_vehicle_unmanaged(stack):
    """The issue's first case: PUT /fence with one far exclusion triangle (finite vertices
    near 1e308 m) while a mission flies. It once killed the loop (the mission
    ``interrupted``, the vehicles on their last command, /healthz "ok"). Now the fence is
    refused, naming the field, and the flight goes on, or the loop fails the mission safe:
    either way the loop lives, /healthz is 200 and the next mission flies."""
    client, s, service = stack
    before = client.get("/fence", headers=AUTH).json()
    mission_id, mission = _fly(client, s)
    far = {
        "kind": "polygon",
        "frame": "enu",
        "vertices_en_m": [[1e308, 1e308], [1.5e308, 1e308], [1e308, 1.5e308]],
        "inclusion": False,
    }
    fenced = {**before, "type": sorted({*before["type"], "polygon"}), "zones": [far]}
    tap = _ZeroVelocityTap()
    service.gs.tap(tap)
    tap.arm()
    try:
        r = client.put("/fence", headers=AUTH, json=fenced)
        assert r.status_code in (200, 422), r.text
        if r.status_code == 422:
            assert "zones[0]" in r.text
            assert client.get("/fence", headers=AUTH).json() == before  # nothing changed
            clock = mission.clock_s
            wait_until(lambda: mission.clock_s > clock + 2.0, 20, "two more mission seconds")
            state = client.get(f"/missions/{mission_id}", headers=AUTH).json()
            assert state["state"] == "flying", state
            abort = client.post(f"/missions/{mission_id}/abort", headers=AUTH)
            assert abort.status_code in (200, 202)
        else:  # accepted: the loop must have failed the mission safe, braked
            final = _ended(client, mission_id)
            assert final["state"] == "failed", final
            assert "braked" in final["reason"]
            wait_until(lambda: len(tap.braked) == 3, 5, "a brake for every vehicle")
            assert max(tap.braked.values()) - tap.armed_at < BRAKE_WITHIN_S + 0.1
        _ended(client, mission_id, 60)
        assert service.health()["ok"], service.health()
        assert client.get("/healthz").status_code == 200
    finally:
        client.put("/fence", headers=AUTH, json=before)
    _next_mission_flies(client, s)


@pytest.mark.e2e
@pytest.mark.parametrize(
    "obstacle",
    [
        {"shape": "sphere", "centre_enu_m": [1e308, 0, 10], "radius_m": 5.0},
        {"shape": "sphere", "centre_enu_m": [60, 0, 10], "radius_m": 1.5e308},
    ],
    ids=["far-sphere", "huge-sphere"],
)
def test_an_obstacle_of_absurd_numbers_is_refused_or_failed_safe(stack, obstacle):
    """The issue's obstacle cases: a sphere at 1e308 m once reached the loop
    (``ParameterError`` there, the loop dead), a radius of 1.5e308 a plain-text 500.
    Now a clear 4xx naming the obstacle, or a mission that fails with its vehicles
    braked; the loop lives and the next mission flies."""
    client, s, service = stack
    body = mission_body(s, on_arrival="hold")
    body["obstacles"] = [obstacle]
    r = client.post("/missions", headers=AUTH, json=body)
    assert r.status_code in (202, 409, 422), r.text
    if r.status_code == 202:
        final = _ended(client, r.json()["id"], 120)
        if final["state"] == "failed":
            assert "braked" in final["reason"] or "refused" in final["reason"], final
        else:  # flown to its end: nothing absurd reached the law
            assert final["state"] == "done", final
    else:
        assert re.search(r"obstacles?(\[| )0", r.text), r.text  # names the obstacle
    assert service.health()["ok"], service.health()
    assert client.get("/healthz").status_code == 200
    _next_mission_flies(client, s)
