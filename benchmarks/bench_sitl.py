"""SITL cost: CPU per simulated vehicle at real time, and the real-time factor achieved.

For N = 10, 100, 500, 1000 vehicles in one host, run in real time (speedup 1)
for a fixed wall time with the default stream rates, every vehicle streaming
to a sink socket on loopback (as to a ground station with --out), and report
CPU seconds per vehicle-second and simulated/wall time. Target: 1000 vehicles
at a real-time factor of at least 0.99 on one core, i.e. 0.1% of a core per
vehicle (a real ArduCopter SITL costs about 3% per vehicle here).
Each N runs in its own child process pinned to one core.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

CHILD = r"""
import os, socket, sys, time
os.environ["MAVLINK20"] = "1"
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
from sitl_quad.cli import grid
from sitl_quad.mavlink.host import SitlHost
n, wall_s, base = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sink.bind(("127.0.0.1", 0))
host = SitlHost(grid(n, 10.0), base_port=base, out=sink.getsockname(), settle_s=1.0)
with host:
    cpu0, w0 = time.process_time(), time.monotonic()
    host.run(max_wall_s=wall_s)
    cpu, wall = time.process_time() - cpu0, time.monotonic() - w0
    sent = sum(s.sent for s in host._senders)
print(f'{{"n": {n}, "sim_s": {host.sim_time_s}, "wall_s": {wall}, "cpu_s": {cpu}, "sent": {sent}}}')
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="wall seconds per N (default 30)")
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_sitl.json"))
    args = ap.parse_args()
    print("SITL benchmark (real time, default stream rates, streaming to a loopback sink)")
    print(f"  cpu     : {platform.processor() or platform.machine()}, one core per run")
    print(f"  python  : {platform.python_version()}")
    rows = []
    env = dict(os.environ, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1")
    for k, n in enumerate((10, 100, 500, 1000)):
        out = subprocess.run(
            [sys.executable, "-c", CHILD, str(n), str(args.seconds), str(32000 + 1100 * k)],
            capture_output=True,
            text=True,
            env=env,
            timeout=args.seconds * 4 + 120,
            check=True,
        )
        r = json.loads(out.stdout.strip().splitlines()[-1])
        r["rtf"] = r["sim_s"] / r["wall_s"]
        r["cpu_share_per_vehicle"] = r["cpu_s"] / (r["n"] * r["sim_s"])
        r["msgs_per_s"] = r["sent"] / r["wall_s"]
        rows.append(r)
    print(f"\n{'N':>6} {'RTF':>7} {'CPU/vehicle':>12} {'core used':>10} {'msgs/s':>9}  target")
    for r in rows:
        target = ""
        if r["n"] == 1000:
            ok = r["rtf"] >= 0.99 and r["cpu_share_per_vehicle"] <= 0.001
            target = "RTF >= 0.99, <= 0.1%/vehicle: " + ("PASS" if ok else "MISS")
        print(
            f"{r['n']:>6} {r['rtf']:>7.3f} {100 * r['cpu_share_per_vehicle']:>11.3f}% "
            f"{r['cpu_s'] / r['wall_s']:>10.2f} {r['msgs_per_s']:>9.0f}  {target}"
        )
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rows, indent=2))
    print(f"\nresults written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
