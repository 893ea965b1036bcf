"""End to end over loopback: swarm sitl vehicles flown A to B by agents talking over Zenoh."""

import numpy as np
from flights import home_north_of, scenario_mission, start_fleet, wait_vehicles
from helpers import start_swarm, tcp_endpoint
from sitl_client import free_ports, stop

from gcs.mavlink.station import GroundStation
from gcs.mesh import Mesh
from scenarios import load_scenario


def _fly(name: str):
    s = load_scenario(name)
    base = free_ports(3)
    proc = start_fleet(base, 3, "--scenario", name)
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{base}-{base + 2}"]) as gs,
            Mesh("test", listen=[tcp_endpoint()]) as mesh,
        ):
            vehicles = wait_vehicles(gs, 3, what="three vehicles with homes")
            return s, scenario_mission(gs, mesh, vehicles, s).run(timeout_s=180)
    finally:
        stop(proc)


def test_case2_a_to_b_through_one_shared_listening_port():
    """Case II flown with every vehicle reaching the station through one port, routed by sysid.

    As through a MAVLink router: one link, three systems on it. The link per vehicle
    (udpout) is flown by the range test and the lost-vehicle test below.
    """
    s = load_scenario("case2")
    block = free_ports(4)
    listen = block + 3
    host = start_fleet(block, 3, "--scenario", "case2", "--out", f"udp:127.0.0.1:{listen}")
    try:
        with (
            GroundStation([f"udpin:127.0.0.1:{listen}"]) as gs,
            Mesh("shared", listen=[tcp_endpoint()]) as mesh,
        ):
            vehicles = wait_vehicles(gs, 3, what="three vehicles on one port")
            assert len(gs.links) == 1
            result = scenario_mission(gs, mesh, vehicles, s).run(timeout_s=180)
    finally:
        stop(host)
    assert result.state == "done", result.reason
    assert result.arrived
    delta = s.params.potential.delta_m
    pos = result.position_array([1, 2, 3])
    iu = np.triu_indices(3, 1)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=3)[:, iu[0], iu[1]]
    assert np.linalg.norm(pos[-1].mean(axis=0) - s.goal.position_enu_m) < 1.0
    assert np.abs(d[-1] - delta).max() < 0.05 * delta
    assert d.min() > 0.5 * delta  # never closer than half of delta


def test_agents_hear_exactly_the_vehicles_within_range():
    s, result = _fly("case2_comm20")
    assert result.state == "done", result.reason
    assert result.arrived
    comm = s.params.sensing.comm_range_m

    def truth(pos):
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        return [{j + 1 for j in range(3) if j != i and d[i, j] <= comm} for i in range(3)], d

    checked = exact = 0
    recent = []
    rows = zip(result.position_array([1, 2, 3]), result.heard, strict=True)
    for k, (pos, heard_by) in enumerate(rows):
        if k < 3 or len(heard_by) < 3:  # until every agent has stepped and been heard
            continue
        heard = [heard_by[i] for i in (1, 2, 3)]
        now, d = truth(pos)
        # A state crosses the mesh within a tick or two (a loaded machine): what an agent
        # holds is the range decision on this tick's or one of the two previous ticks'.
        near_boundary = np.any(np.abs(d - comm) < 1.0)
        if len(recent) == 2 and not near_boundary:
            for i in range(3):
                allowed = set().union(now[i], *(r[i] for r in recent))
                assert heard[i] <= allowed, (heard, now, recent)  # never beyond the range
                exact += heard[i] in (now[i], *(r[i] for r in recent))
            checked += 1
        recent = [now, *recent][:2]
    assert checked > 100
    # Exactly the vehicles in range, but for a sender gone stale for a moment (no state
    # for 1 s of mission time: a loaded machine can pause a vehicle's stream).
    assert exact >= 0.95 * 3 * checked, (exact, checked)


def test_swarm_gcs_command_flies_and_records_everything(tmp_path):
    import json
    import subprocess

    import jsonschema
    import orjson
    from mcap.reader import make_reader

    from flightlog.schemas import schema_text

    base = free_ports(3)
    host = start_fleet(base, 3, "--scenario", "case2")
    gcs = None
    try:
        gcs = start_swarm(
            "gcs",
            *("--vehicle", f"udpout:127.0.0.1:{base}-{base + 2}", "--count", "3"),
            *("--scenario", "case2", "--zenoh-listen", tcp_endpoint()),
            *("--out", str(tmp_path), "--timeout", "180"),
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        out, _ = gcs.communicate(timeout=200)
    finally:
        if gcs is not None:
            stop(gcs)
        stop(host)
    assert gcs.returncode == 0, out
    assert "done (arrived)" in out
    validator = jsonschema.Draft202012Validator(json.loads(schema_text("swarm.MavlinkPackets")))
    counts, packets, heartbeats_in = {}, 0, 0
    with open(tmp_path / "run.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/mavlink/raw":
                batch = orjson.loads(message.data)
                validator.validate(batch)
                packets += len(batch["packets"])
                heartbeats_in += sum(
                    p["type"] == "HEARTBEAT" and p["direction"] == "in" for p in batch["packets"]
                )
    assert packets > 1000
    assert packets > 10 * counts["/mavlink/raw"]  # in batches
    assert heartbeats_in >= 3 * 10  # three vehicles at 1 Hz for well over 10 s
    assert counts["/swarm/poses"] > 100
    assert {"/vehicles/1/command", "/vehicles/2/command", "/vehicles/3/command"} <= set(counts)


def test_a_vehicle_lost_mid_mission_the_others_still_arrive_in_formation():
    s = load_scenario("case2")
    base = free_ports(3)
    pair = start_fleet(base, 2)
    # The third vehicle in a host of its own, spawned 25 m north (its home moved north).
    lone = start_fleet(base + 2, 1, "--sysid-start", "3", home_north_of(s, 25.0))
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{base}-{base + 2}"]) as gs,
            Mesh("lost", listen=[tcp_endpoint()]) as mesh,
        ):
            vehicles = wait_vehicles(gs, 3, what="three vehicles")
            mission = scenario_mission(gs, mesh, vehicles, s)
            killed = []

            def kill_at_5_s(t):
                if t > 5.0 and not killed:
                    lone.kill()
                    killed.append(gs.now_s())

            mission.tick_hooks.append(kill_at_5_s)
            result = mission.run(timeout_s=180)
            lost = vehicles[2]
            assert killed
            assert lost.lost
    finally:
        stop(pair)
        stop(lone)
    assert result.state == "done", result.reason
    assert result.arrived
    final = result.position_array([1, 2, 3])[-1]
    assert np.all(np.isnan(final[2]))  # the lost one is not counted
    d = np.linalg.norm(final[0] - final[1])
    assert abs(d - s.params.potential.delta_m) < 0.05 * s.params.potential.delta_m
    assert np.linalg.norm(final[:2].mean(axis=0) - s.goal.position_enu_m) < 1.0
