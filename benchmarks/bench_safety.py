"""Cost of the safety filter, alone and behind the law, per agent-step.

The decentralised batched form, as the ground station runs it: every agent of
the swarm in one call, each with the neighbours it heard within a 30 m range
packed into columns (what gcs.sensing.Heard.received_states returns). Two
layouts:

- ``lattice``: agents at delta (9.36 m) on a hexagonal lattice, commands of a
  cruising swarm: nothing binds, the filter's cost is building and checking
  the rows;
- ``crush``: agents 2.5 m apart told to fly to the centre at 8 m/s: every
  agent binds, most through the closed form, the rest through DAQP.

Target (issue 14): at most 20 us per agent-step for law plus filter at N = 1000
(range-limited, batched). Run: ``.venv/bin/python benchmarks/bench_safety.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import print_machine

from swarm_core import Goal, PotentialParams, SafetyParams, SensingParams, SwarmParams
from swarm_core.controller import agents_command
from swarm_core.safety import filter_agents

RANGE_M = 30.0
DT_S = 0.05


def hex_lattice(n: int, spacing_m: float) -> np.ndarray:
    side = int(np.ceil(np.sqrt(n)))
    i, j = np.divmod(np.arange(n), side)
    x = (j + 0.5 * (i % 2)) * spacing_m
    y = i * spacing_m * np.sqrt(3) / 2
    return np.c_[x, y, np.full(n, 10.0)]


def packed(pos: np.ndarray, range_m: float):
    """Each agent's neighbours within range, packed (R, K) as Heard packs them."""
    near = cKDTree(pos).query_ball_point(pos, range_m)
    k = max(len(x) - 1 for x in near)
    cols = np.full((len(pos), max(k, 1)), -1)
    for r, found in enumerate(near):
        found = [j for j in found if j != r]
        cols[r, : len(found)] = found
    mask = cols >= 0
    return np.where(mask, cols, 0), mask


def timed(fn, repeats: int) -> float:
    fn()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench(n: int, layout: str, law: str) -> dict:
    spacing = 9.363 if layout == "lattice" else 2.5
    pos = hex_lattice(n, spacing)
    rng = np.random.default_rng(1)
    if layout == "lattice":
        vel = np.tile([5.0, 1.0, 0.0], (n, 1)) + rng.normal(0, 0.2, (n, 3))
    else:
        towards = pos.mean(axis=0) - pos
        vel = 2.0 * towards / np.maximum(np.linalg.norm(towards, axis=1, keepdims=True), 1e-9)
    cols, mask = packed(pos, RANGE_M)
    others, others_vel = pos[cols], vel[cols]
    age = np.full(mask.shape, 0.05)
    params = SwarmParams(
        potential=PotentialParams(law=law), sensing=SensingParams(comm_range_m=RANGE_M)
    )
    goal = Goal(position_enu_m=np.add(pos.mean(axis=0), (150.0, -30.0, 0.0)))
    safety = SafetyParams()

    def law_only():
        return agents_command(pos, others, mask, goal, params).vel_cmd_enu_mps

    nominal = law_only()
    if layout == "crush":
        towards = pos.mean(axis=0) - pos
        nominal = 8.0 * towards / np.maximum(np.linalg.norm(towards, axis=1, keepdims=True), 1e-9)

    def filt():
        return filter_agents(
            pos, vel, nominal, others, others_vel, age, mask, dt_s=DT_S, params=safety
        )

    def both():
        cmd = law_only()
        return filter_agents(pos, vel, cmd, others, others_vel, age, mask, dt_s=DT_S, params=safety)

    reps = 5 if n <= 1000 else 2
    t_law, t_filter, t_both = timed(law_only, reps), timed(filt, reps), timed(both, reps)
    res = filt()
    return {
        "n": n,
        "layout": layout,
        "law": law,
        "k_mean": float(mask.sum(axis=1).mean()),
        "law_us": t_law / n * 1e6,
        "filter_us": t_filter / n * 1e6,
        "both_us": t_both / n * 1e6,
        "changed": int(res.changed.sum()),
        "infeasible": int(res.infeasible.sum()),
    }


def main() -> int:
    print_machine()
    print(
        f"{'N':>6} {'layout':>8} {'law':>8} {'K':>5} {'law us':>8} {'filter us':>10} "
        f"{'law+filter us':>14} {'changed':>8} {'infeasible':>10}   (per agent-step)"
    )
    for layout in ("lattice", "crush"):
        for law in ("paper", "lattice"):
            for n in (100, 1000, 10000):
                r = bench(n, layout, law)
                print(
                    f"{r['n']:>6} {r['layout']:>8} {r['law']:>8} {r['k_mean']:>5.1f} "
                    f"{r['law_us']:>8.2f} {r['filter_us']:>10.2f} {r['both_us']:>14.2f} "
                    f"{r['changed']:>8} {r['infeasible']:>10}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
