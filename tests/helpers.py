"""What many tests need: wait on a condition, find free ports, start and end processes.

Written once here so that every test waits the same bounded way (on a condition,
never a fixed sleep) and ends every process it started by its pid, escalating to
a kill. Imported by the tests (``from helpers import wait_until``); the tests
directory is on ``sys.path`` as it is for ``sitl_client``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from swarm_cli.ports import free_tcp_port
from swarm_cli.ports import free_udp_block as _free_udp_block
from swarm_cli.process import stop_process as _stop_process

__all__ = [
    "REPO",
    "free_tcp_port",
    "free_udp_block",
    "poll_until",
    "start_swarm",
    "stop_process",
    "swarm_env",
    "tcp_endpoint",
    "wait_until",
]

REPO = Path(__file__).resolve().parent.parent

UDP_PORTS = (21000, 32000)
"""Where the tests' UDP blocks come from: below Linux's ephemeral range (32768+)."""


def free_udp_block(count: int) -> int:
    """A base port with ``count`` consecutive free UDP ports on loopback, in this pytest-xdist
    worker's own share of :data:`UDP_PORTS`.

    ``make test`` runs two workers at once; a block is free when it is checked and bound by
    the vehicles a moment later, so two workers drawing from one range could both be handed
    it in between. Each worker draws from its own slice instead (the whole range without
    xdist).
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    index = int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0
    lo, hi = UDP_PORTS
    span = (hi - lo) // max(1, workers)
    start = lo + min(index, workers - 1) * span
    return _free_udp_block(count, start=start, stop=start + span)


T = TypeVar("T")


def poll_until(
    probe: Callable[[], T],
    timeout_s: float,
    *,
    step_s: float = 0.05,
    poke: Callable[[], object] | None = None,
) -> T:
    """``probe()``'s first truthy value within ``timeout_s``, else its last (falsy) one.

    ``poke()``, when given, runs before every probe (send a packet, pump a link):
    for conditions that only come true while the test keeps doing something.
    Bounded in time and so in count: at most ``timeout_s / step_s + 1`` probes
    (``step_s`` may be 0 when ``poke`` itself blocks for a while). The probe runs
    once more at the deadline, so a slow last step is not lost.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        if poke is not None:
            poke()
        value = probe()
        if value or time.monotonic() >= deadline:
            return value
        time.sleep(step_s)


def wait_until(
    probe: Callable[[], T],
    timeout_s: float,
    what: str,
    *,
    step_s: float = 0.05,
    poke: Callable[[], object] | None = None,
) -> T:
    """``probe()``'s first truthy value; AssertionError naming ``what`` after ``timeout_s``.

    See :func:`poll_until` for ``step_s`` and ``poke``.
    """
    value = poll_until(probe, timeout_s, step_s=step_s, poke=poke)
    if not value:
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
    return value


def tcp_endpoint() -> str:
    """A Zenoh endpoint on a loopback TCP port that is free now: ``tcp/127.0.0.1:PORT``."""
    return f"tcp/127.0.0.1:{free_tcp_port()}"


def swarm_env(**extra: str) -> dict[str, str]:
    """The environment for a ``python -m swarm_cli`` child: this checkout first on the path."""
    return dict(os.environ, PYTHONPATH=str(REPO), **extra)


def start_swarm(*args: str, env: dict[str, str] | None = None, **popen: Any) -> subprocess.Popen:
    """A ``swarm ARGS...`` child of this checkout (``popen``: Popen's own keywords).

    End it with :func:`stop_process` in a ``finally``.
    """
    return subprocess.Popen(
        [sys.executable, "-m", "swarm_cli", *args], env=env or swarm_env(), **popen
    )


def stop_process(proc: subprocess.Popen, *, grace_s: float = 10.0) -> None:
    """End ``proc`` by its pid: SIGTERM, then SIGKILL after ``grace_s``; close its pipes.

    A no-op for a process that already exited (only its pipes are closed), so it
    belongs in every ``finally`` that follows a start.
    """
    _stop_process(proc, grace_s=grace_s)
    for pipe in (proc.stdin, proc.stdout, proc.stderr):
        if pipe is not None:
            pipe.close()
