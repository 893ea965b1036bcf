"""`swarm demo`, the README's first command: the whole stack flies case II over HTTP and exits 0,
on an idle machine and on one where three busy processes want every CPU."""

import contextlib
import subprocess
import sys
from collections.abc import Iterator

from helpers import start_swarm, stop_process

from flightlog.logfile import read_run

BUSY_MAX_S = 300
"""A busy process ends itself after this long, whatever happens to the test."""


@contextlib.contextmanager
def busy_processes(count: int) -> Iterator[list[subprocess.Popen]]:
    """``count`` spinning Python children (a build, other tests: a loaded machine), each
    bounded in time by itself and ended by its pid on the way out."""
    code = f"import time\nt = time.monotonic() + {BUSY_MAX_S}\nwhile time.monotonic() < t: pass"
    procs: list[subprocess.Popen] = []
    try:
        for _ in range(count):
            procs.append(subprocess.Popen([sys.executable, "-c", code]))
        yield procs
    finally:
        for p in procs:
            stop_process(p, grace_s=5.0)


def _demo(tmp_path, *args: str) -> str:
    proc = start_swarm(
        *("demo", *args, "--data-dir", str(tmp_path / "runs")),
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        out, _ = proc.communicate(timeout=240)
    finally:
        stop_process(proc)  # SIGTERM first: the demo then ends its own children
    assert proc.returncode == 0, out
    return out


def test_the_demo_flies_case2_through_the_api_and_leaves_log_and_figures(tmp_path):
    out = _demo(tmp_path, "--speedup", "2")
    assert "POST /missions (case2)" in out
    assert " done" in out
    assert "outcome            arrived" in out
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    log = read_run(run / "run.mcap")
    assert log.trajectory.ids.tolist() == [1, 2, 3]
    assert len(list((run / "figures").glob("*.png"))) == 5
    up_log = (tmp_path / "runs" / "demo-up.log").read_text()
    assert "swarm up: stopped" in up_log  # the stack was shut down, its SITL child ended


def test_the_demo_arrives_beside_three_busy_processes(tmp_path):
    """`make demo` (its defaults) while three spinning processes load the 2 CPUs: once,
    all three vehicles went into their GCS failsafe at take-off and the demo never ended.
    Now every vehicle stays in the mission (none diverged, lost or failsafed) and it
    arrives."""
    with busy_processes(3):
        out = _demo(tmp_path)
    assert "outcome            arrived" in out, out
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    log = read_run(run / "run.mcap")
    assert log.trajectory.ids.tolist() == [1, 2, 3]
    left = [t for _, _, t in log.events if any(w in t for w in ("diverged", "lost", "ailsafe"))]
    assert not left, left
