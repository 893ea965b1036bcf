"""Cost of planning around obstacles: swarm_core.planner on one core.

Scenes (ENU, metres, flight at 10 m, clearance 10 m unless said):

- ``wall``: one 80 m box across the line from (0, 0) to (100, 0);
- ``u-trap``: three boxes, a pocket open towards the start;
- ``ring``: 18 cylinders round the goal with one gap;
- ``field-N``: N obstacles (half boxes, half cylinders) scattered with a fixed
  seed over 300 x 200 m between (0, 0) and (300, 0), none within 25 m of
  either end.

For each: ``blocking_reason`` and ``plan_path`` (median, p90 and min of many
calls, ms), the number of turning points and the path's length. Target (issue
17's brief): tens of obstacles plan in well under 100 ms, stated as
field-30 ``plan_path`` median <= 100 ms; here a target is printed with its
verdict, never enforced. Run: ``.venv/bin/python benchmarks/bench_planner.py``
(``--json FILE`` stores the rows and the machine).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import _one_core  # noqa: F401  (first: one core, one BLAS thread)
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_json
from _machine import print_machine
from _timing import stats_ms, time_calls

from swarm_core.obstacles import Box, Cylinder, ObstacleSet
from swarm_core.planner import PlanError, blocking_reason, plan_path

TARGET_MS = 100.0
"""field-30 plan_path median, ms."""
DELTA_M = 9.3629


def _ring() -> tuple[ObstacleSet, np.ndarray, np.ndarray]:
    half_gap = math.asin((2 * 10.0 + 6.0 + 6.0) / (2 * 60.0))
    angles = half_gap + np.linspace(0.0, 2 * math.pi - 2 * half_gap, 18)
    posts = tuple(Cylinder((60 * math.cos(a), 60 * math.sin(a)), 3.0, 0.0, 30.0) for a in angles)
    return ObstacleSet(posts), np.array([-150.0, 0.0, 10.0]), np.array([0.0, 0.0, 10.0])


def _field(n: int, seed: int = 7) -> tuple[ObstacleSet, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    start, goal = np.array([0.0, 0.0, 10.0]), np.array([300.0, 0.0, 10.0])
    shapes: list[Box | Cylinder] = []
    while len(shapes) < n:
        x, y = rng.uniform(0.0, 300.0), rng.uniform(-100.0, 100.0)
        if min(math.hypot(x, y), math.hypot(x - 300.0, y)) < 25.0 + 15.0:
            continue
        if len(shapes) % 2:
            w, h = rng.uniform(2.0, 30.0, size=2)
            shapes.append(Box([x, y, 0.0], [x + w, y + h, 30.0]))
        else:
            shapes.append(Cylinder((x, y), float(rng.uniform(1.0, 8.0)), 0.0, 30.0))
    return ObstacleSet(tuple(shapes)), start, goal


def scenes() -> dict[str, tuple[ObstacleSet, np.ndarray, np.ndarray]]:
    a, b = np.array([0.0, 0.0, 10.0]), np.array([100.0, 0.0, 10.0])
    out = {
        "wall": (ObstacleSet((Box([48.0, -40.0, 0.0], [52.0, 40.0, 30.0]),)), a, b),
        "u-trap": (
            ObstacleSet(
                (
                    Box([60.0, -25.0, 0.0], [64.0, 25.0, 30.0]),
                    Box([30.0, 21.0, 0.0], [64.0, 25.0, 30.0]),
                    Box([30.0, -25.0, 0.0], [64.0, -21.0, 30.0]),
                )
            ),
            a,
            b,
        ),
        "ring": _ring(),
    }
    for n in (10, 30, 60, 100):
        out[f"field-{n}"] = _field(n)
    return out


def bench(name: str, obstacles: ObstacleSet, start: np.ndarray, goal: np.ndarray) -> dict:
    clearance = 10.0

    def reason() -> object:
        return blocking_reason(start, goal, obstacles, clearance_m=clearance, field_reach_m=DELTA_M)

    def plan() -> object:
        return plan_path(start, goal, obstacles, clearance_m=clearance)

    try:
        result = plan_path(start, goal, obstacles, clearance_m=clearance)
        turns, length = len(result.waypoints_enu_m) - 1, result.length_m
    except PlanError as e:
        print(f"  {name}: {e}")
        turns, length = -1, math.nan
    t_reason = stats_ms(time_calls(reason, warmup=3, min_time_s=0.5, min_reps=10, max_reps=500))
    t_plan = stats_ms(time_calls(plan, warmup=3, min_time_s=1.0, min_reps=10, max_reps=500))
    return {
        "scene": name,
        "obstacles": len(obstacles),
        "reason_ms": t_reason,
        "plan_ms": t_plan,
        "turns": turns,
        "length_m": length,
        "straight_m": float(np.linalg.norm(goal - start)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the rows and the machine to this file")
    args = parser.parse_args()
    machine = print_machine()
    print(
        f"{'scene':>10} {'obst':>5} {'reason ms':>10} {'plan ms':>9} {'p90':>7} {'min':>7} "
        f"{'turns':>6} {'length m':>9} {'straight m':>11}"
    )
    rows = []
    for name, (obstacles, start, goal) in scenes().items():
        r = bench(name, obstacles, start, goal)
        rows.append(r)
        p = r["plan_ms"]
        print(
            f"{name:>10} {r['obstacles']:>5} {r['reason_ms']['median_ms']:>10.2f} "
            f"{p['median_ms']:>9.2f} {p['p90_ms']:>7.2f} {p['min_ms']:>7.2f} "
            f"{r['turns']:>6} {r['length_m']:>9.1f} {r['straight_m']:>11.1f}",
            flush=True,
        )
    f30 = next(r for r in rows if r["scene"] == "field-30")["plan_ms"]["median_ms"]
    verdict = "met" if f30 <= TARGET_MS else "MISSED"
    print(f"target: field-30 plan_path median {f30:.1f} ms <= {TARGET_MS:.0f} ms: {verdict}")
    if args.json:
        write_json(args.json, {"machine": machine, "rows": rows, "target_ms": TARGET_MS})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
