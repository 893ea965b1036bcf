"""Real-time factor of the offline closed-loop runner (quadrotor backend), on one core.

RTF = simulated seconds / wall seconds. Two numbers per case, because they
answer different questions:

- ``loop``: the run itself (swarm laws at 20 Hz, 400 Hz model and
  stabilizer, the in-memory trajectory; no MCAP recording, which
  bench_recorder.py measures), timed inside one warm process;
- ``process``: a whole ``python -c`` child process that imports the project,
  loads the compiled kernels from numba's cache, and runs the case, the cost a
  user pays per ``swarm scenario run``. Its fixed start-up (about 0.7 s here)
  dominates short runs.

Cases: the paper's Case I (3 vehicles, 120 s; target >= 200x) and a 100-vehicle
Case II-like swarm (random start in a 150 m box, goal 150 m away, 60 s; target
>= 20x). Pinned to one core with one BLAS thread, set before numpy loads.
"""

import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"
CPU = min(os.sched_getaffinity(0))
os.sched_setaffinity(0, {CPU})

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from scenarios import load_scenario  # noqa: E402
from scenarios.runner import fly, make_backend, run_scenario  # noqa: E402
from swarm_core import Goal, SwarmParams  # noqa: E402

CASE_100 = """
import numpy as np, time, sys
from scenarios.runner import fly, make_backend
from swarm_core import Goal, SwarmParams, ObstacleSet
rng = np.random.default_rng(7)
pos = rng.uniform([-75, -75, 5], [75, 75, 25], (100, 3))
fly(make_backend("quad", pos), np.arange(1, 101), Goal([225.0, 0.0, 15.0]), SwarmParams(),
    ObstacleSet(), duration_s=DURATION)
"""


def _swarm_100():
    rng = np.random.default_rng(7)
    return rng.uniform([-75, -75, 5], [75, 75, 25], (100, 3))


def _loop_case1(repeats: int) -> tuple[float, float]:
    s = load_scenario("case1")
    run_scenario(s, duration_s=1.0)  # load the kernels
    best = min(_timed(lambda: run_scenario(s)) for _ in range(repeats))
    return s.duration_s, best


def _loop_case100(duration_s: float, repeats: int) -> tuple[float, float]:
    from swarm_core import ObstacleSet

    pos = _swarm_100()

    def once():
        fly(
            make_backend("quad", pos),
            np.arange(1, 101),
            Goal([225.0, 0.0, 15.0]),
            SwarmParams(),
            ObstacleSet(),
            duration_s=duration_s,
        )

    return duration_s, min(_timed(once) for _ in range(repeats))


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _process(code: str) -> float:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_runner.json"))
    ap.add_argument("--quick", action="store_true", help="shorter 100-vehicle run, one repeat")
    args = ap.parse_args()
    repeats = 1 if args.quick else 3
    dur100 = 10.0 if args.quick else 60.0
    print("offline runner benchmark (quad backend)")
    print(f"  cpu     : {platform.processor() or platform.machine()}, pinned to core {CPU}")
    print(f"  python  : {platform.python_version()}  numpy {np.__version__}")
    rows = []
    sim, wall = _loop_case1(repeats)
    rows.append(("case1 loop", 3, sim, wall, 200.0))
    wall = _process(
        "from scenarios import load_scenario\nfrom scenarios.runner import run_scenario\n"
        "run_scenario(load_scenario('case1'))"
    )
    rows.append(("case1 process", 3, sim, wall, 200.0))
    sim, wall = _loop_case100(dur100, repeats)
    rows.append(("100 vehicles loop", 100, sim, wall, 20.0))
    wall = _process(CASE_100.replace("DURATION", repr(dur100)))
    rows.append(("100 vehicles process", 100, sim, wall, 20.0))
    print(f"\n{'case':<22}{'N':>5}{'sim s':>8}{'wall s':>9}{'RTF':>9}{'target':>8}  result")
    results = []
    for name, n, sim_s, wall_s, target in rows:
        rtf = sim_s / wall_s
        verdict = "PASS" if rtf >= target else "MISS"
        print(f"{name:<22}{n:>5}{sim_s:>8.0f}{wall_s:>9.3f}{rtf:>9.0f}{target:>7.0f}x  {verdict}")
        results.append(
            {"case": name, "n": n, "sim_s": sim_s, "wall_s": wall_s, "rtf": rtf, "target": target}
        )
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": platform.platform(), "results": results}, indent=2))
    print(f"\nresults written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
