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
  ``websockets`` package, as the Foxglove app does), then ``0`` again.

CPU share = CPU seconds of the server per wall second (1.0 = one core busy).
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=12.0, help="wall time of each window")
    ap.add_argument("--settle-s", type=float, default=5.0, help="after flying, before measuring")
    ap.add_argument("--goal-m", type=float, default=400.0, help="how far north the goal is")
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_foxglove_live.json"))
    args = ap.parse_args()
    print("Foxglove live benchmark (CPU of the swarm gcs --api process per connected client)")
    print_machine()
    print(f"  {args.vehicles} vehicles flying, windows of {args.seconds:g} s")
    rows = fly(args, foxglove=False, windows=[0])
    rows += fly(args, foxglove=True, windows=[0, 1, 3, 0])
    off = rows[0]["cpu_share"]
    on = [r for r in rows if r["foxglove"]]
    idle = min(r["cpu_share"] for r in on if r["clients"] == 0)
    one = next(r["cpu_share"] for r in on if r["clients"] == 1)
    three = next(r["cpu_share"] for r in on if r["clients"] == 3)
    summary = {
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
        {"machine": machine(), "vehicles": args.vehicles, "windows": rows, "summary": summary},
    )
    print(f"  results written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
