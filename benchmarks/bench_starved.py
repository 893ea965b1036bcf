"""A starved ground station: the closest pair against the CPU share it gets, 50 vehicles live.

A ``swarm sitl --count N`` host (50 vehicles, 6 m grid) and a ``swarm gcs
--scenario ... --latency 0.1 --loss 0.2 --out DIR`` ground station flying them
with the lattice law to a goal 40 m east (``tests/truth.py``'s scenario), each
its own process on loopback. First one flight unheld, to measure what the
ground station needs: its CPU (utime + stime from /proc) over the stretch from
every vehicle airborne to its exit, in cores. Then one flight per ``--shares``
(50%, 25%, 10% of that need) with the ground station in a cgroup v1 ``cpu``
group whose CFS quota is that share of the need (100 ms period), from its
exec on; the SITL and this process are never held.

Per flight, from the simulator's truth (the SITL's ``--out`` stream, read here;
``tests/truth.py``): the closest two vehicles came over the whole flight, and
any ``GCS Failsafe`` STATUSTEXT; from the ground station's MCAP log: the
smallest command rate ratio of a health window, the governor's brakes and the
"not keeping up" warnings; its printed end state. A markdown table on stdout,
the figures in benchmarks/results/bench_starved.json. Needs root and the
cgroup v1 cpu controller (``/sys/fs/cgroup/cpu``). Every child is ended by pid
in a ``finally``; the group is removed after each flight.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from _common import REPO, write_json

sys.path.insert(0, str(REPO / "tests"))

import truth  # tests/ on the path first


def row(label: str, quota: float | None, f: truth.Flight) -> dict:
    c = f.closest
    return {
        "share": label,
        "quota_cores": quota,
        "closest_m": None if c is None else round(c.distance_m, 2),
        "pair": None if c is None else [c.a, c.b],
        "speeds_mps": None if c is None else [round(v, 1) for v in c.speeds_mps],
        "truth_max_gap_s": None if c is None else round(c.max_gap_s, 3),
        "min_rate_ratio": f.min_rate_ratio,
        "governor_brakes": f.governor_brakes,
        "not_keeping_up": f.not_keeping_up,
        "failsafes": len(f.failsafe),
        "lost_by_station": len(f.lost),
        "left_guided": len(f.left_guided),
        "state": f.state,
        "final_distance_to_goal_m": f.view.get("final_distance_to_goal_m"),
        "believed_min_separation_m": f.view.get("believed_min_separation_m"),
        "gcs_cores_over_flight": round(f.need_cores, 4),
        "flight_wall_s": round(f.flight_wall_s, 1),
        "throttled_share": None if f.throttled_share is None else round(f.throttled_share, 3),
        "loadavg": [round(x, 2) for x in f.load],
    }


def print_table(rows: list[dict]) -> None:
    print(
        "| CPU share | quota, cores | closest pair (truth), m | pair | min command-rate ratio"
        " | governor brakes | not keeping up | failsafes | vehicles lost by the station | mission"
        " | centre to goal at the end, m"
        " | load (1 min) |"
    )
    print("|---:|---:|---:|---|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in rows:
        quota = "none" if r["quota_cores"] is None else f"{r['quota_cores']:.3f}"
        pair = "-" if r["pair"] is None else f"{r['pair'][0]}, {r['pair'][1]}"
        print(
            f"| {r['share']} | {quota} | {r['closest_m']} | {pair} | {r['min_rate_ratio']} "
            f"| {r['governor_brakes']} | {r['not_keeping_up']} | {r['failsafes']} "
            f"| {r['lost_by_station']} "
            f"| {r['state']} | {_m(r['final_distance_to_goal_m'])} | {r['loadavg'][0]} |",
            flush=True,
        )


def _m(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def main() -> int:
    from _machine import machine, print_machine

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=50, help="vehicles (default 50)")
    ap.add_argument(
        "--shares",
        default="50,25,10",
        help="percent of the measured need to hold the ground station to (default 50,25,10)",
    )
    ap.add_argument("--latency", type=float, default=0.1, help="mesh delay, s (default 0.1)")
    ap.add_argument("--loss", type=float, default=0.2, help="mesh loss (default 0.2)")
    ap.add_argument(
        "--timeout", type=float, default=180.0, help="the ground station's --timeout (180 s)"
    )
    ap.add_argument(
        "--need",
        type=float,
        help="the need in cores, instead of measuring it with an unheld flight first",
    )
    ap.add_argument("--keep", type=Path, help="keep each flight's logs under this folder")
    ap.add_argument("--json", default=str(REPO / "benchmarks" / "results" / "bench_starved.json"))
    args = ap.parse_args()
    why = truth.cgroup_unavailable()
    if why is not None:
        ap.error(why)
    shares = [float(x) for x in args.shares.split(",") if x]
    print(
        f"A starved ground station: {args.count} vehicles, --latency {args.latency} "
        f"--loss {args.loss}, quotas at {args.shares} % of its need"
    )
    print_machine()
    rows: list[dict] = []
    base = args.keep or Path(tempfile.mkdtemp(prefix="bench-starved-"))
    need = args.need
    kw = {"latency_s": args.latency, "loss": args.loss, "gcs_timeout_s": args.timeout}
    started = time.monotonic()
    if need is None:
        f = truth.fly(args.count, base / "unheld", **kw)
        need = f.need_cores
        rows.append(row("100% (unheld)", None, f))
        print(f"  unheld: {need:.3f} cores over {f.flight_wall_s:.0f} s ({f.state})", flush=True)
    for share in shares:
        quota = need * share / 100.0
        f = truth.fly(args.count, base / f"share{share:g}", quota_cores=quota, **kw)
        rows.append(row(f"{share:g}%", quota, f))
        print(f"  {share:g}%: {rows[-1]}", flush=True)
    print()
    print_table(rows)
    print(f"\n  {time.monotonic() - started:.0f} s in all; logs under {base}")
    write_json(
        args.json,
        {
            "count": args.count,
            "latency_s": args.latency,
            "loss": args.loss,
            "need_cores": need,
            "rows": rows,
            "machine": machine(),
            "loadavg_end": list(os.getloadavg()),
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
