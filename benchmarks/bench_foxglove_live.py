"""Foxglove live: the ground station's added CPU per connected Foxglove client.

A ``swarm sitl`` host with ``--vehicles`` vehicles and a ``swarm gcs --api``
server (its own process) fly one long mission (the case II law, norm-clipped
to 5 m/s, to a goal ``--goal-m`` north). Once the swarm cruises, the server
process's CPU time (user + system of all its threads, from /proc) is taken
over windows of ``--seconds`` of wall time:

- ``off``: a server started without ``--foxglove`` (its own run, same mission);
- ``0``, ``1``, ``3``: a server with ``--foxglove`` and that many clients
  connected, each subscribed to every topic it is offered (a client here is
  a thread of this process speaking the Foxglove WebSocket protocol with the
  ``websockets`` package, as the Foxglove app does); the cycle 0, 1, 3 is
  flown ``--cycles`` times and each count's windows averaged.

CPU share = CPU seconds of the server per wall second (1.0 = one core busy).
On a shared machine those windows move by a few per cent of a core with the
neighbours' load, so a second measure takes SITL, MAVLink and Zenoh away:

- ``in-process``: this process feeds a live bus the way the ground station
  does, at the control rate (``--rate``, 10 Hz) for ``--seconds``: each tick
  a :class:`~flightlog.telemetry.SwarmTelemetry` tick of ``--vehicles``
  vehicles into the bus (commands, metrics, scene, events) and the fleet's
  poses, transforms and fixes (:func:`gcs.snapshot.publish_fleet`), as the
  service's 10 Hz snapshot does when someone listens; with no server (the
  bus then skips the fleet topics, as the service does), with a server and
  0, 1 and 3 clients. The clients run in a child process, so this process's
  CPU time is the bus, the encoding and the SDK's own sending threads.

Results go to benchmarks/results/bench_foxglove_live.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
from _common import (
    REPO,
    clipped_case2,
    free_tcp_port,
    start_sitl,
    stop,
    tcp_endpoint,
    until,
    write_json,
)
from _machine import machine, print_machine

TOKEN = "bench-token-0123456789abcdef"
SUBPROTOCOL = "foxglove.sdk.v1"


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Client(threading.Thread):
    """One Foxglove client: subscribes to every channel it is offered and drains the data."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.done = threading.Event()
        self.subscribed = threading.Event()
        self.messages = 0
        self.bytes = 0

    def run(self) -> None:
        from websockets.sync.client import connect

        with connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
            known: set[int] = set()
            while not self.done.is_set():
                try:
                    frame = ws.recv(timeout=0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, bytes):
                    self.messages += 1
                    self.bytes += len(frame)
                    continue
                msg = json.loads(frame)
                if msg["op"] == "advertise":
                    new = [c["id"] for c in msg["channels"] if c["id"] not in known]
                    known.update(new)
                    ws.send(
                        json.dumps(
                            {
                                "op": "subscribe",
                                "subscriptions": [{"id": i, "channelId": i} for i in new],
                            }
                        )
                    )
                    self.subscribed.set()


def fly(args, *, foxglove: bool, windows: list[int]) -> list[dict]:
    """One server and mission; the CPU share of each window (its number of clients)."""
    from api.client import mission_body
    from scenarios import load_scenario

    n, base = args.vehicles, 26000
    port, fox = free_tcp_port(), free_tcp_port()
    env = dict(os.environ, PYTHONPATH=str(REPO), SWARM_API_TOKEN=TOKEN)
    data = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench_foxglove_{os.getpid()}"
    procs = [
        start_sitl(
            *("--count", str(n), "--base-port", str(base), "--settle-s", "1"),
            *("--duration", "900"),
        )
    ]
    cmd = [
        *(sys.executable, "-m", "swarm_cli", "gcs", "--api", f"127.0.0.1:{port}"),
        *("--vehicle", f"udpout:127.0.0.1:{base}-{base + n - 1}", "--data-dir", str(data)),
        *("--zenoh-listen", tcp_endpoint()),
        *("--geofence-radius", str(2 * args.goal_m)),
        *(("--foxglove", f"127.0.0.1:{fox}") if foxglove else ()),
    ]
    server = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs.append(server)
    rows = []
    clients: list[Client] = []
    try:
        with httpx.Client(
            base_url=f"http://127.0.0.1:{port}",
            headers={"Authorization": f"Bearer {TOKEN}"},
            timeout=10,
        ) as c:

            def ready() -> bool:
                try:
                    return sum(v["ready"] for v in c.get("/vehicles").json()) == n
                except httpx.HTTPError:
                    return False

            until(ready, 120, f"{n} ready vehicles")
            s = load_scenario("case2")
            s = dataclasses.replace(s, params=clipped_case2(s.params))
            body = mission_body(s, goal_enu_m=[0.0, args.goal_m, 15.0])
            mission = c.post("/missions", json=body).json()
            until(
                lambda: c.get(f"/missions/{mission['id']}").json()["state"] == "flying",
                120,
                "the mission flying",
            )
            time.sleep(args.settle_s)  # the climb over: cruise
            for count in windows:
                while len(clients) < count:
                    client = Client(f"ws://127.0.0.1:{fox}")
                    client.start()
                    clients.append(client)
                while len(clients) > count:
                    clients.pop().done.set()
                for client in clients:
                    client.subscribed.wait(10)
                time.sleep(1.0)  # subscriptions settle
                got0 = sum(cl.messages for cl in clients)
                cpu0, wall0 = cpu_s(server.pid), time.monotonic()
                time.sleep(args.seconds)
                cpu, wall = cpu_s(server.pid) - cpu0, time.monotonic() - wall0
                state = c.get(f"/missions/{mission['id']}").json()["state"]
                got = sum(cl.messages for cl in clients) - got0
                rows.append(
                    {
                        "foxglove": foxglove,
                        "clients": count,
                        "cpu_share": cpu / wall,
                        "messages_per_client_s": got / wall / count if count else 0.0,
                        "mission_state_after": state,
                    }
                )
                label = f"{count} clients" if foxglove else "no --foxglove"
                print(
                    f"  {label:>14}: CPU {100 * cpu / wall:5.1f}% of a core"
                    + (f", {got / wall / count:6.0f} msgs/s each" if count else "")
                    + f" (mission {state})",
                    flush=True,
                )
    finally:
        for client in clients:
            client.done.set()
        for p in reversed(procs):
            stop(p)
    return rows


def client_process(url: str, count: int) -> int:
    """``--clients-of URL --count K``: K clients until stdin closes (the in-process measure)."""
    clients = [Client(url) for _ in range(count)]
    for client in clients:
        client.start()
    for client in clients:
        client.subscribed.wait(10)
    print("subscribed", flush=True)
    sys.stdin.read()
    for client in clients:
        client.done.set()
    for client in clients:  # each closes its connection properly
        client.join(timeout=10)
    return 0


def in_process(args) -> list[dict]:
    """The bus, the encoding and the SDK per client, with no SITL, MAVLink or Zenoh."""
    import numpy as np

    from flightlog.foxglove_live import FoxgloveLive
    from flightlog.live import LiveBus, Tee
    from flightlog.telemetry import SwarmTelemetry
    from gcs.snapshot import publish_fleet
    from swarm_core import (
        Goal,
        ObstacleSet,
        SensingParams,
        Sphere,
        SwarmParams,
        SwarmState,
        swarm_command,
    )
    from swarm_mavlink.geo import Home

    class Discard:
        def write(self, *message) -> None:
            pass

    n, rate = args.vehicles, args.rate
    rng = np.random.default_rng(1)
    params = SwarmParams(sensing=SensingParams(comm_range_m=25.0))
    goal = Goal(np.array([300.0, 0.0, 20.0]))
    obstacles = ObstacleSet((Sphere(np.array([150.0, 0.0, 20.0]), 5.0),))
    pos0 = rng.uniform([-60, -60, 10], [60, 60, 30], (n, 3))
    ticks = int(args.seconds * rate)
    frames = []
    for k in range(ticks):
        pos = pos0 + np.array([k * 0.3, 0.0, 0.0])
        vel = np.tile([6.0, 0.0, 0.0], (n, 1))
        cmd = swarm_command(SwarmState.from_positions(pos, vel), goal, params, obstacles)
        rows = [
            {
                "id": i + 1,
                "position_enu_m": p.tolist(),
                "lat_deg": 45.0 + p[1] * 1e-5,
                "lon_deg": 7.0 + p[0] * 1e-5,
                "alt_m": p[2],
            }
            for i, p in enumerate(pos)
        ]
        frames.append((k / rate, pos, vel, np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), cmd, rows))

    def run(label: str, server: bool, clients: int) -> dict:
        bus = LiveBus()
        live = FoxgloveLive.start(bus, "127.0.0.1", 0) if server else None
        child = None
        try:
            if clients:
                child = subprocess.Popen(
                    [sys.executable, __file__, "--clients-of", live.url, "--count", str(clients)],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    text=True,
                )
            tel = SwarmTelemetry(
                Tee(Discard(), bus.sink("m")),
                ids=np.arange(1, n + 1),
                params=params,
                goal=goal,
                obstacles=obstacles,
                home=Home(),
                start_ns=0,
            )
            if child is not None:  # the fleet's channels exist, the clients subscribe
                publish_fleet(bus, frames[0][5])
                assert child.stdout.readline().strip() == "subscribed"
                time.sleep(1.0)
            cpu0, wall0 = time.process_time(), time.monotonic()
            for k, (t_s, pos, vel, quat, cmd, rows) in enumerate(frames):
                tel.tick(t_s, pos, vel, quat, cmd)
                if bus.subscribed:
                    publish_fleet(bus, rows)
                time.sleep(max(0.0, wall0 + (k + 1) / rate - time.monotonic()))
            cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
            sent = live.messages_sent if live else 0
        finally:
            if child is not None:
                child.communicate(timeout=30)
            if live is not None:
                live.stop()
        print(f"  {label:>14}: CPU {100 * cpu / wall:5.2f}% of a core, {sent} messages sent")
        return {"case": label, "clients": clients, "cpu_share": cpu / wall, "sent": sent}

    cases = [("no server", False, 0), ("0 clients", True, 0), ("1 client", True, 1)]
    cases += [("3 clients", True, 3)]
    return [run(*case) for case in cases * args.cycles]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=12.0, help="wall time of each window")
    ap.add_argument("--settle-s", type=float, default=5.0, help="after flying, before measuring")
    ap.add_argument("--cycles", type=int, default=2, help="times the 0, 1, 3 cycle is flown")
    ap.add_argument("--goal-m", type=float, default=800.0, help="how far north the goal is")
    ap.add_argument("--rate", type=float, default=10.0, help="in-process tick rate, Hz")
    ap.add_argument("--skip-live", action="store_true", help="the in-process measure only")
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_foxglove_live.json"))
    ap.add_argument("--clients-of", metavar="URL", help=argparse.SUPPRESS)
    ap.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.clients_of:
        return client_process(args.clients_of, args.count)
    print("Foxglove live benchmark (CPU of the swarm gcs --api process per connected client)")
    print_machine()
    print(f"\n  in-process: {args.vehicles} vehicles at {args.rate:g} Hz, {args.seconds:g} s each")
    near = in_process(args)

    def near_share(label: str) -> float:
        shares = [r["cpu_share"] for r in near if r["case"] == label]
        return sum(shares) / len(shares)

    near_summary = {
        "idle_server_added_cpu_share": near_share("0 clients") - near_share("no server"),
        "first_client_added_cpu_share": near_share("1 client") - near_share("0 clients"),
        "per_client_beyond_first_cpu_share": (near_share("3 clients") - near_share("1 client")) / 2,
    }
    added = (f"{k.removesuffix('_cpu_share')} {100 * v:+.2f}%" for k, v in near_summary.items())
    print("  added CPU (share of one core): " + ", ".join(added))
    if args.skip_live:
        out = write_json(
            args.json,
            {
                "machine": machine(),
                "vehicles": args.vehicles,
                "in_process": near,
                "in_process_summary": near_summary,
            },
        )
        print(f"  results written to {out}")
        return 0
    print(f"\n  live: {args.vehicles} vehicles flying, windows of {args.seconds:g} s")
    rows = fly(args, foxglove=False, windows=[0] * args.cycles)
    rows += fly(args, foxglove=True, windows=[0, 1, 3] * args.cycles)

    def mean_share(foxglove: bool, clients: int) -> float:
        shares = [
            r["cpu_share"] for r in rows if r["foxglove"] == foxglove and r["clients"] == clients
        ]
        return sum(shares) / len(shares)

    off, idle = mean_share(False, 0), mean_share(True, 0)
    one, three = mean_share(True, 1), mean_share(True, 3)
    summary = {
        "off_cpu_share": off,
        "clients_cpu_share": {"0": idle, "1": one, "3": three},
        "idle_server_added_cpu_share": idle - off,
        "first_client_added_cpu_share": one - idle,
        "per_client_beyond_first_cpu_share": (three - one) / 2,
    }
    print(
        f"\n  added CPU (share of one core): server with no client {100 * (idle - off):+.1f}%, "
        f"first client {100 * (one - idle):+.1f}%, each further client "
        f"{100 * (three - one) / 2:+.1f}%"
    )
    out = write_json(
        args.json,
        {
            "machine": machine(),
            "vehicles": args.vehicles,
            "windows": rows,
            "summary": summary,
            "in_process": near,
            "in_process_summary": near_summary,
        },
    )
    print(f"  results written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
