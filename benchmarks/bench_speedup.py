"""Faster than real time: the largest speedup at which 100 vehicles over UDP still arrive.

For each speedup K (``--speedups``, ascending): one ``swarm sitl`` host of 100
vehicles at ``--speedup K`` (its own process) and, in this process, the
ground station flying a case II mission over UDP with one agent per vehicle:
the case II law norm-clipped to 5 m/s with a 25 m range (as the soak; the
paper's unclipped per-axis law asks a 100-vehicle swarm for ~170 m/s), to a
goal 80 m away. A row passes when the swarm's centre arrives (within 1 m of
the goal, held 3 s of mission time) within the budget and the ground station
kept up (the mission's loop health: at least 90% of the commands the
reports called for). The mission time it took, the formation (smallest
separation, largest formation residual) and the loop health at arrival are
reported next to the 1x row: a speedup the ground station cannot follow
shows as a later arrival, a looser formation and a falling command ratio.
Why not the mission's own "arrived in formation": with this law a
100-agent swarm does not settle at the potential's equilibrium within
minutes at any speedup, 1x included (the bounded repulsion against a
hundred attractions squeezes it; see docs/reliability.md). The sweep stops
at the first K that does not pass; the figure is the largest K that did.
Results go to benchmarks/results/bench_speedup.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
os.environ.setdefault("MAVLINK20", "1")

from _machine import machine, print_machine  # noqa: E402

from gcs.mavlink.station import GroundStation  # noqa: E402
from gcs.mesh import Mesh  # noqa: E402
from gcs.mission import SwarmMission  # noqa: E402
from scenarios import load_scenario  # noqa: E402
from swarm_core import Goal, SaturationParams, SensingParams  # noqa: E402

N = 100
MISSION_S = 400.0
"""Mission-time budget for one flight, s (divided by K for the wall-clock timeout)."""


class Arrived(Exception):  # noqa: N818 (ends the measured run, not an error)
    pass


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(speedup: float, base: int) -> dict:
    s = load_scenario("case2")
    params = replace(
        s.params,
        saturation=SaturationParams(mode="norm", outer_max_mps=6.0, total_max_mps=5.0),
        sensing=SensingParams(comm_range_m=25.0),
    )
    host = subprocess.Popen(
        [
            *(sys.executable, "-m", "swarm_cli", "sitl", "--count", str(N)),
            *("--base-port", str(base), "--settle-s", "1", "--spacing-m", "10"),
            *("--speedup", f"{speedup:g}", "--duration", str(MISSION_S / speedup + 300)),
        ],
        env=dict(os.environ, PYTHONPATH=str(REPO)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wall0 = time.monotonic()
    try:
        with (
            GroundStation([f"udpout:127.0.0.1:{base}-{base + N - 1}"]) as gs,
            Mesh("speedup", listen=[f"tcp/127.0.0.1:{_free_tcp_port()}"]) as mesh,
        ):
            gs.wait_for(
                lambda: len(gs.vehicles) == N and all(v.home for v in gs.vehicles),
                timeout_s=120,
                what=f"{N} vehicles",
            )
            if host.poll() is not None:
                raise RuntimeError(f"the SITL host exited: are ports {base}+ free?")
            # The grid spans 0-90 m east and north: the goal is 80 m beyond its centre.
            goal = Goal(position_enu_m=np.array([45.0 + 80.0, 45.0, 35.0]))
            m = SwarmMission(
                gs,
                mesh,
                sorted(gs.vehicles, key=lambda v: v.agent_id),
                goal=goal,
                params=params,
                obstacles=s.obstacles,
                mission_home=s.home,
                altitude_m=35.0,
                keep_history=False,
            )
            seen: dict = {}

            def arrival(t_s: float) -> None:
                d = m.progress.get("distance_to_goal_m")
                if d is None or d >= 1.0:
                    seen.pop("since", None)
                    return
                seen.setdefault("since", t_s)
                if t_s - seen["since"] >= 3.0:
                    seen.update(t=t_s, progress=dict(m.progress), loop=dict(m.loop or {}))
                    raise Arrived

            m.tick_hooks.append(arrival)
            r = None
            with contextlib.suppress(Arrived):  # measured: the host stops below, and its vehicles
                r = m.run(timeout_s=MISSION_S / speedup + 120)
            loop = seen.get("loop", m.loop) or {}
            progress = seen.get("progress", m.progress)
    finally:
        host.terminate()
        try:
            host.wait(timeout=15)
        except subprocess.TimeoutExpired:
            host.kill()
            host.wait(timeout=10)
    arrived = "t" in seen
    return {
        "speedup": speedup,
        "centre_arrived": arrived,
        "arrival_mission_time_s": seen.get("t"),
        "state": None if r is None else r.state,
        "reason": None if r is None else r.reason,
        "wall_s": time.monotonic() - wall0,
        "min_separation_m": progress.get("min_separation_m"),
        "formation_residual_mps": progress.get("formation_residual_mps"),
        "formation_error_m": progress.get("formation_error_m"),
        "separation_alarms": m.separation_alarms,
        "loop": loop,
        "pass": bool(arrived and loop.get("command_rate_ratio", 0.0) >= 0.9),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedups", default="1,2,4,8,16", help="ascending, comma-separated")
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_speedup.json"))
    args = ap.parse_args()
    print(f"Speedup benchmark ({N} vehicles, case II law, over UDP)")
    print_machine()
    rows = []
    for k, speedup in enumerate(float(x) for x in args.speedups.split(",")):
        r = measure(speedup, 25000 + 200 * (k % 3))
        rows.append(r)
        loop = r["loop"] or {}
        print(
            f"  {speedup:4g}x: centre arrived {r['centre_arrived']} at "
            f"{r['arrival_mission_time_s']} s mission time ({r['wall_s']:.1f} s wall), min "
            f"separation {r['min_separation_m']}, residual {r['formation_residual_mps']}, "
            f"alarms {r['separation_alarms']}, loop {loop.get('command_rate_ratio')} of the rate,"
            f" {loop.get('overruns')} late: {'PASS' if r['pass'] else 'MISS'}",
            flush=True,
        )
        if not r["pass"]:
            break
    passed = [r["speedup"] for r in rows if r["pass"]]
    result = {
        "machine": machine(),
        "vehicles": N,
        "rows": rows,
        "largest_speedup": max(passed, default=0),
    }
    print(f"  largest speedup at which the swarm still arrives: {result['largest_speedup']}x")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
