"""Large swarms offline: the paper's law and the lattice law, with the safety filter off and on.

Each run flies N agents from a 12 m grid to a goal 150 m away (the paper's
case II parameters a, b, c; norm saturation, 6 m/s outer loop, 15 m/s total
limit; 30 m communication range; 20 Hz swarm loop, zero-order hold) over the
quadrotor model (sitl_quad, 400 Hz) or point masses, and reports:

- the smallest distance between two vehicles at any sample of the flight;
- the nearest-neighbour distances at the end, p5 / p50 / p95 over delta;
- the time the swarm centre first came within 1 m of the goal (- if never).

``--out DIR`` also writes each run's figures for N = 100 (the top view in docs/large-swarms.md).
Run: ``.venv/bin/python benchmarks/bench_large_swarms.py [--n 3 10 50 100 250 1000]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import print_machine

from scenarios.runner import PointMassBackend, QuadBackend, fly
from swarm_core import (
    Goal,
    ObstacleSet,
    PotentialParams,
    SafetyParams,
    SaturationParams,
    SensingParams,
    SwarmParams,
)
from swarm_core.metrics import nearest_neighbour_distances, nearest_neighbour_stats

GOAL_ENU_M = (150.0, -30.0, 10.0)
SPACING_M = 12.0
RANGE_M = 30.0


def grid(n: int) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    i, j = np.divmod(np.arange(n), side)
    xy = np.c_[j, i] * SPACING_M
    return np.c_[xy - xy.mean(axis=0), np.full(n, 10.0)]


def params_for(law: str, safety: bool) -> SwarmParams:
    return SwarmParams(
        potential=PotentialParams(law=law),
        sensing=SensingParams(comm_range_m=RANGE_M),
        saturation=SaturationParams(mode="norm", outer_max_mps=6.0, total_max_mps=15.0),
        safety=SafetyParams(enabled=safety),
    )


def run(n: int, law: str, safety: bool, backend: str, duration_s: float) -> tuple[dict, object]:
    start = grid(n)
    vehicles = QuadBackend(start) if backend == "quad" else PointMassBackend(start)
    params = params_for(law, safety)
    t0 = time.perf_counter()
    tr = fly(
        vehicles,
        np.arange(1, n + 1),
        Goal(position_enu_m=np.array(GOAL_ENU_M)),
        params,
        ObstacleSet(),
        duration_s=duration_s,
        control_rate_hz=20.0,
    )
    wall = time.perf_counter() - t0
    delta = params.potential.delta_m
    closest = min(float(np.nanmin(nearest_neighbour_distances(p))) for p in tr.pos_enu_m)
    end = nearest_neighbour_stats(tr.pos_enu_m[-1], delta)
    err = np.linalg.norm(tr.centre_enu_m - np.array(GOAL_ENU_M), axis=1)
    reached = np.flatnonzero(err <= 1.0)
    changed = None
    if tr.law_cmd_enu_mps is not None:
        changed = float(np.any(tr.cmd_enu_mps != tr.law_cmd_enu_mps, axis=2).mean())
    row = {
        "n": n,
        "law": law,
        "safety": safety,
        "backend": backend,
        "min_separation_m": closest,
        "nn_p5": end.p5,
        "nn_p50": end.p50,
        "nn_p95": end.p95,
        "time_to_goal_s": float(tr.t_s[reached[0]]) if reached.size else None,
        "final_error_m": float(err[-1]),
        "filter_share": changed,
        "wall_s": wall,
    }
    return row, tr


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[3, 10, 50, 100, 250, 1000])
    ap.add_argument("--backend", choices=("quad", "point-mass"), default="quad")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--laws", nargs="+", default=["paper", "lattice"])
    ap.add_argument("--out", type=Path, help="write figures of the N = 100 runs here")
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args(argv)
    print_machine()
    print(
        f"{'N':>5} {'law':>8} {'safety':>6} {'min sep m':>9} {'nn p5':>6} {'p50':>6} "
        f"{'p95':>6} {'to goal s':>9} {'filtered':>8} {'wall s':>7}"
    )
    rows = []
    for n in args.n:
        for law in args.laws:
            for safety in (False, True):
                row, tr = run(n, law, safety, args.backend, args.duration)
                rows.append(row)
                goal = "-" if row["time_to_goal_s"] is None else f"{row['time_to_goal_s']:.1f}"
                share = "" if row["filter_share"] is None else f"{100 * row['filter_share']:.1f}%"
                print(
                    f"{n:>5} {law:>8} {'on' if safety else 'off':>6} "
                    f"{row['min_separation_m']:>9.2f} {row['nn_p5']:>6.2f} {row['nn_p50']:>6.2f} "
                    f"{row['nn_p95']:>6.2f} {goal:>9} {share:>8} {row['wall_s']:>7.1f}",
                    flush=True,
                )
                if args.out and n == 100:
                    from flightlog.plots import plot_run

                    dest = args.out / f"n100_{law}_{'safe' if safety else 'unsafe'}"
                    dest.mkdir(parents=True, exist_ok=True)
                    plot_run(
                        tr,
                        dest,
                        params=params_for(law, safety),
                        goal_enu_m=np.array(GOAL_ENU_M),
                        obstacles=ObstacleSet(),
                        title=f"{n} agents, {law} law, safety {'on' if safety else 'off'}",
                    )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
