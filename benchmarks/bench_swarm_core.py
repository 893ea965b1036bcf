"""Benchmark of the batched swarm law, ``swarm_core.swarm_command``, on one CPU core.

What it measures: wall time (ms) of one evaluation of ``swarm_command`` (all N
velocity commands at once, no obstacles, a goal far away, default parameters
otherwise) for N = 10, 100, 1000 and 10000 agents, in two settings:

- ``dense``: no communication range, everybody hears everybody (the N x N
  distance-matrix path of ``potential.dense_command``);
- ``range``: ``SensingParams(comm_range_m=20.0)`` (the k-d tree and edge path),
  with the agents spread uniformly in a cube whose volume is chosen so that an
  agent hears about 10 others on average. Cube volume V = (N - 1) * (4/3) pi
  R^3 / 10 ignores the boundary: agents near the faces hear fewer, so the
  measured mean (from ``SwarmCommand.n_neighbours``, reported) is below 10,
  markedly so for small N. The dense setting uses the same positions.

plus, for comparison, the decentralised form ``agent_command`` called once for
each agent of the N = 1000 range swarm (ms per agent call).

Why: the issue sets two targets on ONE core of the 2-core ground station:
N = 10000 with a range limit in <= 15 ms and N = 1000 dense in <= 10 ms per
evaluation. To measure that and not a multi-threaded BLAS, the script pins
itself to the first allowed core and limits BLAS/OpenMP to one thread before
numpy is imported. Timing: warm-up calls, then calls timed one by one with
``time.perf_counter`` (garbage collector off) until about 0.5 s has passed or a
repeat cap is hit; median, min and p90 are reported and the median is compared
with the target. Dense N = 10000 evaluates 10^8 pairs (about a second per
call), so it gets one warm-up and only 3 timed calls.

Results are printed as a table and written as JSON (default
``benchmarks/results/bench_swarm_core.json``). ``--quick`` stops at N = 1000
with fewer repeats. This is a benchmark, not a test: it never fails on a MISS.
"""

# Thread and core setup must happen BEFORE numpy (and scipy) are imported:
# OpenBLAS / OpenMP / MKL read their thread counts once, when the library is
# loaded, and the targets are for ONE core of a 2-core machine. Pinning the
# process to one core also keeps the scheduler from migrating it mid-run.
# OPENBLAS_CORETYPE is deliberately left alone (kernel choice is not ours).
import os
import sys

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"
_NUMPY_PRELOADED = "numpy" in sys.modules  # then the thread limits above come too late
PINNED_CPU: int | None = None
if hasattr(os, "sched_setaffinity"):
    PINNED_CPU = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {PINNED_CPU})

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from datetime import UTC, datetime  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402

# Benchmark the working tree, also when run as `python benchmarks/bench_swarm_core.py`.
REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))

from swarm_core import (  # noqa: E402
    Goal,
    SensingParams,
    SwarmParams,
    SwarmState,
    agent_command,
    swarm_command,
)

SEED = 20240917
COMM_RANGE_M = 20.0
TARGET_NEIGHBOURS = 10.0
GOAL_OFFSET_M = np.array([10_000.0, 10_000.0, 0.0])  # "far away": well outside any swarm here
SIZES_FULL = (10, 100, 1000, 10000)
SIZES_QUICK = (10, 100, 1000)
AGENT_FORM_N = 1000
DENSE_BIG_N = 10000  # from here on the dense case gets the small fixed repeat count
DENSE_BIG_REPEATS = 3
TARGETS_MS = {("dense", 1000): 10.0, ("range", 10000): 15.0}
DEFAULT_JSON = REPO_ROOT / "benchmarks" / "results" / "bench_swarm_core.json"


# --- machine ---------------------------------------------------------------


def _cpu_model() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown"
    for key in ("model name", "Hardware", "Processor", "cpu model"):
        for line in text.splitlines():
            if line.split(":")[0].strip() == key and ":" in line:
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def _blas() -> str:
    try:
        cfg = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        return f"{cfg.get('name', '?')} {cfg.get('version', '')}".strip()
    except Exception:  # layout of show_config is not an API; best effort only
        return "unknown"


def _mem_available_bytes() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def machine_info() -> dict:
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu_count": os.cpu_count(),
        "cpu_model": _cpu_model(),
        "arch": platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "blas": _blas(),
        "pinned_cpu": PINNED_CPU,
        "allowed_cpus_now": allowed,
        "thread_env": {
            k: os.environ.get(k)
            for k in (
                "OPENBLAS_NUM_THREADS",
                "OMP_NUM_THREADS",
                "MKL_NUM_THREADS",
                "OPENBLAS_CORETYPE",
            )
        },
        "numpy_imported_before_env_setup": _NUMPY_PRELOADED,
    }


# --- scenario --------------------------------------------------------------


def box_side_m(n: int, comm_range_m: float, target: float) -> float:
    """Cube side (m) so that each of n uniform agents has ``target`` others in range on average.

    Expected neighbours = (n - 1) * (4/3 pi R^3) / V, boundary ignored.
    """
    sphere = 4.0 / 3.0 * math.pi * comm_range_m**3
    volume = max(n - 1, 1) * sphere / target
    return volume ** (1.0 / 3.0)


def make_swarm(n: int) -> tuple[SwarmState, Goal, float]:
    """n agents uniform in the cube of :func:`box_side_m`, and a goal far away."""
    rng = np.random.default_rng([SEED, n])  # seeded per N: same swarm in --quick and full runs
    side = box_side_m(n, COMM_RANGE_M, TARGET_NEIGHBOURS)
    pos = rng.uniform(0.0, side, size=(n, 3))
    pos[:, 2] += 20.0  # an altitude, for looks only
    goal = Goal(position_enu_m=pos.mean(axis=0) + GOAL_OFFSET_M)
    return SwarmState.from_positions(pos), goal, side


# --- timing ----------------------------------------------------------------


def time_calls(
    fn: Callable[[], object], warmup: int, min_time_s: float, min_reps: int, max_reps: int
) -> np.ndarray:
    """Seconds per call: ``warmup`` untimed calls, then timed ones.

    Stops once ``min_reps`` calls were timed and ``min_time_s`` has passed, or at
    ``max_reps`` calls. The garbage collector is off while timing.
    """
    for _ in range(warmup):
        fn()
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    times: list[float] = []
    try:
        start = time.perf_counter()
        while len(times) < max_reps:
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
            if len(times) >= min_reps and time.perf_counter() - start >= min_time_s:
                break
    finally:
        if enabled:
            gc.enable()
    return np.asarray(times)


def stats_ms(times_s: np.ndarray, per: int = 1) -> dict:
    ms = times_s * 1e3 / per
    return {
        "reps": int(ms.size),
        "median_ms": float(np.median(ms)),
        "min_ms": float(ms.min()),
        "p90_ms": float(np.percentile(ms, 90)),
        "mean_ms": float(ms.mean()),
        "total_timed_s": float(times_s.sum()),
    }


def verdict(median_ms: float, target_ms: float | None) -> str | None:
    if target_ms is None:
        return None
    return "PASS" if median_ms <= target_ms else "MISS"


# --- cases -----------------------------------------------------------------


def bench_swarm_command(setting: str, n: int, quick: bool) -> dict | None:
    state, goal, side = make_swarm(n)
    sensing = SensingParams() if setting == "dense" else SensingParams(comm_range_m=COMM_RANGE_M)
    params = SwarmParams(sensing=sensing)
    big_dense = setting == "dense" and n >= DENSE_BIG_N
    note = ""
    if big_dense:
        need = 4 * n * n * 8  # a few (N, N) float64 arrays live at once
        avail = _mem_available_bytes()
        if avail is not None and avail < need:
            print(
                f"  skipping dense N={n}: needs ~{need / 2**30:.1f} GiB, {avail / 2**30:.1f} free"
            )
            return None
        note = f"{DENSE_BIG_REPEATS} reps only (10^8 pairs per call)"

    def call():
        return swarm_command(state, goal, params)

    cmd = call()  # also a warm-up call
    nb = np.asarray(cmd.n_neighbours, dtype=float)
    if big_dense:
        times = time_calls(call, 0, 0.0, DENSE_BIG_REPEATS, DENSE_BIG_REPEATS)
    elif quick:
        times = time_calls(call, 2, 0.2, 5, 500)
    else:
        times = time_calls(call, 5, 0.5, 10, 5000)
    target = TARGETS_MS.get((setting, n))
    st = stats_ms(times)
    return {
        "case": f"swarm_command {setting}",
        "form": "swarm_command",
        "setting": setting,
        "n": n,
        "comm_range_m": sensing.comm_range_m,
        "box_side_m": side,
        "mean_neighbours": float(nb.mean()),
        "min_neighbours": int(nb.min()),
        "max_neighbours": int(nb.max()),
        "unit": "ms per swarm_command call (all N agents)",
        **st,
        "target_ms": target,
        "result": verdict(st["median_ms"], target),
        "note": note,
    }


def bench_agent_command(n: int, quick: bool) -> dict:
    """agent_command for every agent of the range swarm; ms per single agent call."""
    state, goal, side = make_swarm(n)
    params = SwarmParams(sensing=SensingParams(comm_range_m=COMM_RANGE_M))
    pos = state.pos_enu_m
    # What each agent holds: the positions of all others (it filters by range itself).
    # Built once, outside the timing: the bench measures the law, not the bookkeeping.
    others = [np.delete(pos, i, axis=0) for i in range(n)]

    def one_pass() -> list:
        return [agent_command(pos[i], others[i], goal, params) for i in range(n)]

    # Sanity check (not a test): the two forms must agree, or the comparison is void.
    rows = one_pass()
    batched = swarm_command(state, goal, params)
    decentral = np.concatenate([r.vel_cmd_enu_mps for r in rows])
    max_diff = float(np.max(np.abs(decentral - batched.vel_cmd_enu_mps)))
    nb = np.array([int(r.n_neighbours[0]) for r in rows], dtype=float)
    times = time_calls(one_pass, 0 if quick else 1, 0.2 if quick else 0.5, 3, 50)
    st = stats_ms(times, per=n)
    return {
        "case": "agent_command range",
        "form": "agent_command",
        "setting": "range",
        "n": n,
        "comm_range_m": COMM_RANGE_M,
        "box_side_m": side,
        "mean_neighbours": float(nb.mean()),
        "min_neighbours": int(nb.min()),
        "max_neighbours": int(nb.max()),
        "unit": "ms per agent_command call (one agent, others = N - 1 positions)",
        **st,
        "sweep_median_ms": st["median_ms"] * n,
        "max_abs_diff_vs_swarm_command_mps": max_diff,
        "target_ms": None,
        "result": None,
        "calls_per_rep": n,
        "note": f"per agent call; reps = sweeps of {n} calls, {st['median_ms'] * n:.0f} ms/sweep",
    }


# --- output ----------------------------------------------------------------


def print_machine(info: dict) -> None:
    print("swarm_core benchmark")
    print(f"  cpu      : {info['cpu_model']} ({info['arch']}), {info['cpu_count']} logical cores")
    print(f"  pinned   : cpu {info['pinned_cpu']} (allowed now: {info['allowed_cpus_now']})")
    env = ", ".join(f"{k}={v}" for k, v in info["thread_env"].items() if v is not None)
    print(f"  threads  : {env}")
    print(f"  python   : {info['python']}  numpy {info['numpy']}  scipy {info['scipy']}")
    print(f"  blas     : {info['blas']}")
    if info["numpy_imported_before_env_setup"]:
        print(
            "  WARNING  : numpy was imported before the thread limits were set; they may not apply"
        )
    print()


def print_table(results: list[dict]) -> None:
    head = ("case", "N", "nbrs", "reps", "median", "min", "p90", "target", "result", "note")
    rows = []
    for r in results:
        rows.append(
            (
                r["case"],
                str(r["n"]),
                f"{r['mean_neighbours']:.1f}",
                str(r["reps"]),
                f"{r['median_ms']:.3f}",
                f"{r['min_ms']:.3f}",
                f"{r['p90_ms']:.3f}",
                "" if r["target_ms"] is None else f"<= {r['target_ms']:g}",
                r["result"] or "",
                r["note"],
            )
        )
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    right = {1, 2, 3, 4, 5, 6}

    def fmt(cells) -> str:
        parts = [
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        return "  ".join(parts).rstrip()

    print(fmt(head))
    print("  ".join("-" * w for w in widths))
    for row in rows:
        print(fmt(row))
    print()
    print("times in ms per call (agent_command: per agent call); nbrs = measured mean neighbours;")
    print("target compared with the median; one core, one BLAS thread.")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N up to 1000 only, fewer repeats")
    parser.add_argument(
        "--json",
        type=Path,
        default=DEFAULT_JSON,
        help=f"where to write results (default {DEFAULT_JSON})",
    )
    args = parser.parse_args(argv)

    info = machine_info()
    print_machine(info)
    sizes = SIZES_QUICK if args.quick else SIZES_FULL
    t_start = time.perf_counter()
    results = []
    for setting in ("dense", "range"):
        for n in sizes:
            print(f"  running swarm_command {setting} N={n} ...", flush=True)
            r = bench_swarm_command(setting, n, args.quick)
            if r is not None:
                results.append(r)
    print(f"  running agent_command range N={AGENT_FORM_N} ...", flush=True)
    agent = bench_agent_command(AGENT_FORM_N, args.quick)
    results.append(agent)
    elapsed = time.perf_counter() - t_start
    peak_rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB
    print()
    print_table(results)
    diff = agent["max_abs_diff_vs_swarm_command_mps"]
    print(f"agent_command vs swarm_command: max |difference| {diff:.1e} m/s")
    print(f"run took {elapsed:.1f} s, peak RSS {peak_rss_mib:.0f} MiB")

    out = {
        "benchmark": "bench_swarm_core",
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "quick": args.quick,
        "seed": SEED,
        "comm_range_m": COMM_RANGE_M,
        "target_neighbours": TARGET_NEIGHBOURS,
        "goal_offset_m": GOAL_OFFSET_M.tolist(),
        "machine": info,
        "elapsed_s": elapsed,
        "peak_rss_mib": peak_rss_mib,
        "results": results,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"results written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
