"""Full stack in real time: SITL hosts + ground station with agents + MCAP recorder, one machine.

For each N, ``ceil(N / 250)`` ``swarm sitl`` hosts (each its own process, its
own port range and its own MAVLink network ``#net=K``, so vehicle ids stay
distinct past 254; each host's grid is 300 m east of the previous one) and,
in this process, the ground station: one link per vehicle, one agent per
vehicle on a Zenoh mesh, and the recorder writing the telemetry and every
MAVLink packet in and out (/mavlink/raw) to an MCAP file, exactly as
``swarm gcs --out`` does. The swarm flies the case II law (norm-clipped to
5 m/s, 25 m range, as the soak) toward a goal it does not reach while
measured. Over ``--seconds`` of wall time once every vehicle flies:

- commands per vehicle per second, the slowest vehicle's included (every
  vehicle must be commanded at ``--rate`` or faster: >= 95% of it);
- control-loop latency (socket readable -> command sent) p50 / p99; p99 < 20 ms;
- MAVLink sequence gaps over every vehicle (dropped telemetry): 0;
- the MCAP complete: the file reads back with exactly the messages written.

A row passes when all four hold; the figure is the largest N that passes.
Results go to benchmarks/results/bench_fullstack.json.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import (
    REPO,
    Enough,
    clipped_case2,
    start_sitl,
    stop,
    tcp_endpoint,
    wait_vehicles,
    window_close,
    window_open,
    write_json,
)
from _machine import machine, print_machine
from mcap.reader import make_reader

from flightlog.merge import merge_logs
from flightlog.recorder import Recorder
from flightlog.telemetry import SwarmTelemetry
from gcs.mavlink.station import GroundStation
from gcs.mesh import Mesh
from gcs.mission import SwarmMission
from gcs.workers import WorkerBoard, shard_links
from scenarios import load_scenario
from swarm_cli.workers import WorkerPool
from swarm_core import Goal
from swarm_mavlink.geo import enu_to_geodetic

PER_HOST = 250
HOST_SPACING_M = 300.0
P99_LIMIT_MS = 20.0


def _proc_cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a process has used, from /proc (0 once it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _worker_window(path: Path, w0: float, w1: float) -> dict:
    """One worker's commands, latencies and counters within the wall window [w0, w1]."""
    with np.load(path) as z:
        commands, counters = z["commands"], z["counters"]
        written = int(z["mcap_written"])
    inside = (
        commands[(commands[:, 0] >= w0) & (commands[:, 0] <= w1)] if len(commands) else commands
    )
    row = {"latency": inside[:, 1].tolist(), "ids": inside[:, 2].astype(int).tolist()}
    within = counters[(counters[:, 0] >= w0) & (counters[:, 0] <= w1)]
    if len(within) >= 2:
        first, last = within[0], within[-1]
        row |= {
            "received": int(last[1] - first[1]),
            "missed": int(last[2] - first[2]),
            "cpu_core_fraction": float((last[3] - first[3]) / max(last[0] - first[0], 1e-9)),
        }
    row["mcap_written"] = written
    return row


def measure(n: int, seconds: float, rate_hz: float, base: int, out_dir: Path, workers: int) -> dict:
    s = load_scenario("case2")
    params = clipped_case2(s.params)
    counts = [min(PER_HOST, n - i) for i in range(0, n, PER_HOST)]
    hosts, urls = [], []
    window: dict = {}
    run_dir = out_dir / f"fullstack_{n}_{workers}"
    parts = run_dir / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    path = parts / "central.mcap"
    pool = None
    try:
        for k, count in enumerate(counts):
            lat, lon, alt = enu_to_geodetic(np.array([k * HOST_SPACING_M, 0.0, 0.0]), s.home)
            port = base + 300 * k
            hosts.append(
                start_sitl(
                    *("--count", str(count)),
                    *("--base-port", str(port), "--settle-s", "1", "--spacing-m", "10"),
                    f"--home={float(lat):.9f},{float(lon):.9f},{float(alt):.3f}",
                    *("--duration", str(seconds + 900)),  # 1000 vehicles take minutes to get up
                )
            )
            urls.append(f"udpout:127.0.0.1:{port}-{port + count - 1}#net={k}")
        shares = shard_links(urls, workers)
        with contextlib.ExitStack() as stack:
            endpoint = tcp_endpoint()
            gs = stack.enter_context(GroundStation(shares[0], position_hz=rate_hz))
            mesh = stack.enter_context(Mesh("bench", listen=[endpoint]))
            board = None
            if workers > 1:
                pool = WorkerPool(
                    shares,
                    connect=endpoint,
                    swarm_id="bench",
                    timeout_s=seconds + 400,
                    out_dir=parts,
                    stats_dir=parts,
                    max_restarts=0,
                )
                board = WorkerBoard(mesh, pool.indices, mission_id="mission")
                stack.callback(board.close)
                pool.start()
            rec = stack.enter_context(Recorder.create(path))
            wait_vehicles(gs, len(shares[0]), timeout_s=120)
            if any(h.poll() is not None for h in hosts):
                raise RuntimeError("a SITL host exited (its ports were taken?)")
            vehicles = sorted(gs.vehicles, key=lambda v: v.agent_id)
            start_ns = time.time_ns()
            holder: dict = {}

            def clock_ns() -> int:
                m = holder.get("mission")
                return time.time_ns() if m is None else start_ns + round(m.clock_s * 1e9)

            def on_send(link, buf, msg, sysid) -> None:
                rec.write_mavlink(clock_ns(), "out", link.name, sysid, msg, buf)

            gs.on_message.append(
                lambda link, r, msg: rec.write_mavlink(
                    clock_ns(), "in", link.name, msg.get_srcSystem(), msg, bytes(msg.get_msgbuf())
                )
            )
            for link in gs.links.values():
                link.on_send = on_send
            telemetry = SwarmTelemetry(
                rec,
                ids=[v.agent_id for v in vehicles],
                params=params,
                goal=Goal(position_enu_m=np.array([600.0, 600.0, 20.0])),
                obstacles=s.obstacles,
                home=s.home,
                start_ns=start_ns,
                name=f"fullstack {n}",
                backend="mavlink",
                control_rate_hz=rate_hz,
            )
            mission = SwarmMission(
                gs,
                mesh,
                vehicles,
                goal=Goal(position_enu_m=np.array([600.0, 600.0, 20.0])),  # not reached
                params=params,
                obstacles=s.obstacles,
                mission_home=s.home,
                altitude_m=20.0,
                rate_hz=rate_hz,
                telemetry=telemetry,
                ready_elsewhere=None if board is None else board.ready,
            )
            mission.health.trace = []
            mission.log_start_ns = start_ns  # the workers' log parts on this timeline
            holder["mission"] = mission
            pids = [("sitl", h.pid, c) for h, c in zip(hosts, counts, strict=True)]

            def window_hook(t_s: float) -> None:
                if not window:
                    window.update(window_open(mission, vehicles), t0=t_s)
                    window["proc0"] = [_proc_cpu_s(pid) for _, pid, _ in pids]
                elif time.monotonic() - window["wall0"] >= seconds:
                    window.update(window_close(window, mission, vehicles), sim=t_s - window["t0"])
                    window["proc1"] = [_proc_cpu_s(pid) for _, pid, _ in pids]
                    window["wall1"] = time.monotonic()
                    raise Enough

            mission.tick_hooks.append(window_hook)
            with contextlib.suppress(Enough):
                mission.start(timeout_s=seconds + 800)
                try:
                    while mission.poll():
                        gs.pump(0.01)
                        if pool is not None:
                            pool.poll(mission, board)
                finally:
                    if "wall1" in window:  # the workers follow an abort to a hold, then end
                        mission.abort("benchmark over", land=False)
                        deadline = time.monotonic() + 30
                        while time.monotonic() < deadline and mission.poll():
                            gs.pump(0.01)
                    mission.finish()
            telemetry.finish(mission.clock_s)
            if pool is not None:
                pool.stop(timeout_s=60)
        written = rec.messages_written  # closed: the last batch of packets is in
    finally:
        if pool is not None:
            pool.stop(timeout_s=5)
        for h in hosts:
            stop(h)
    if "wall1" not in window:
        raise RuntimeError(f"N={n}: the mission never flew for {seconds} s")
    w0, w1 = window["wall0"], window["wall1"]
    trace = np.array(mission.health.trace, dtype=float).reshape(-1, 3)
    inside = trace[(trace[:, 0] >= w0) & (trace[:, 0] <= w1)]
    latency = inside[:, 1].tolist()
    commanded = collections.Counter(inside[:, 2].astype(int).tolist())
    received, missed = window["received"], window["missed"]
    processes = [
        {
            "role": "central",
            "vehicles": len(vehicles),
            "cpu_core_fraction": window["cpu"] / window["wall"],
        }
    ]
    worker_files = sorted(parts.glob("worker-*.npz"))
    written_parts = written
    for f in worker_files:
        got = _worker_window(f, w0, w1)
        latency += got["latency"]
        commanded.update(got["ids"])
        received += got.get("received", 0)
        missed += got.get("missed", 0)
        written_parts += max(got["mcap_written"], 0)
        processes.append(
            {
                "role": f"worker {f.stem.split('-')[1]}",
                "vehicles": len(set(got["ids"])),
                "cpu_core_fraction": got.get("cpu_core_fraction", math.nan),
            }
        )
    for (role, _, count), c0, c1 in zip(pids, window["proc0"], window["proc1"], strict=True):
        processes.append(
            {"role": role, "vehicles": count, "cpu_core_fraction": (c1 - c0) / window["wall"]}
        )
    for p in processes:
        p["cpu_per_vehicle_pct"] = 100 * p["cpu_core_fraction"] / max(p["vehicles"], 1)
    parts_read = 0
    for part in sorted(parts.glob("*.mcap")):
        with open(part, "rb") as f:
            try:
                parts_read += sum(1 for _ in make_reader(f).iter_messages())
            except Exception as e:  # a worker's part cut short: counted as far as it reads
                print(f"  {part.name}: {e}", flush=True)
    merged = run_dir / "run.mcap"
    t_merge = time.perf_counter()
    merge_logs(merged, sorted(parts.glob("*.mcap")))
    merge_s = time.perf_counter() - t_merge
    with open(merged, "rb") as f:
        read = sum(1 for _ in make_reader(f).iter_messages())
    lat = np.array(latency) * 1e3
    per_vehicle = np.array([commanded.get(i, 0) for i in _all_ids(counts)]) / window["wall"]
    row = {
        "n": n,
        "workers": workers,
        "hosts": len(counts),
        "rate_hz": rate_hz,
        "wall_s": window["wall"],
        "real_time_factor": window["sim"] / window["wall"],
        "commands_per_vehicle_s_mean": float(per_vehicle.mean()),
        "commands_per_vehicle_s_min": float(per_vehicle.min()),
        "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else math.nan,
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else math.nan,
        "gcs_cpu_core_fraction": window["cpu"] / window["wall"],
        "processes": processes,
        "mavlink_received": received,
        "mavlink_missed": missed,
        "mcap_written": written_parts,
        "mcap_read": read,
        "mcap_parts_read": parts_read,
        "mcap_bytes": merged.stat().st_size,
        "merge_s": merge_s,
    }
    row["pass"] = bool(
        row["commands_per_vehicle_s_min"] >= 0.95 * rate_hz
        and row["latency_p99_ms"] < P99_LIMIT_MS
        and row["mavlink_missed"] == 0
        and written_parts == read
    )
    shutil.rmtree(run_dir)
    return row


def _all_ids(counts: list[int]) -> list[int]:
    """Every vehicle's agent id: host k is network k, sysids from 1."""
    return [k * 256 + i + 1 for k, c in enumerate(counts) for i in range(c)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="measured wall seconds per N")
    ap.add_argument("--counts", default="100,250,500,750,1000", help="vehicle counts")
    ap.add_argument("--rate", type=float, default=10.0, help="control rate, Hz (default 10)")
    ap.add_argument(
        "--workers",
        default="1",
        help="ground-station processes, comma-separated (each N is run with each; default 1)",
    )
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_fullstack.json"))
    args = ap.parse_args()
    print("Full-stack benchmark (real time: SITL hosts + ground station + agents + MCAP)")
    print_machine()
    rows = []
    with tempfile.TemporaryDirectory(prefix="fullstack") as out:
        runs = [(int(x), int(w)) for x in args.counts.split(",") for w in args.workers.split(",")]
        for k, (n, workers) in enumerate(runs):
            r = measure(n, args.seconds, args.rate, 21000 + 2000 * (k % 5), Path(out), workers)
            rows.append(r)
            print(
                f"  N={n:<5} {workers} process(es) {r['hosts']} host(s)  cmd/s/vehicle min "
                f"{r['commands_per_vehicle_s_min']:5.1f}"
                f" mean {r['commands_per_vehicle_s_mean']:5.1f}  latency p50 "
                f"{r['latency_p50_ms']:6.2f} p99 {r['latency_p99_ms']:7.2f} ms  RTF "
                f"{r['real_time_factor']:.3f}  GCS {100 * r['gcs_cpu_core_fraction']:5.1f}% core  "
                f"MAVLink missed {r['mavlink_missed']}/{r['mavlink_received']}  MCAP "
                f"{r['mcap_read']}/{r['mcap_written']}  {'PASS' if r['pass'] else 'MISS'}",
                flush=True,
            )
            for p in r["processes"]:
                print(
                    f"      {p['role']:<9} {p['vehicles']:>5} vehicles  "
                    f"{100 * p['cpu_core_fraction']:5.1f}% core  "
                    f"{p['cpu_per_vehicle_pct']:.3f}% per vehicle",
                    flush=True,
                )
    passed = [r["n"] for r in rows if r["pass"]]
    print(f"  largest N passing: {max(passed) if passed else 'none'}")
    write_json(args.json, {"machine": machine(), "rows": rows, "largest_n": max(passed, default=0)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
