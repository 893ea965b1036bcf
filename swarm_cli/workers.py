"""The worker processes of ``swarm gcs --workers K``: started, watched, started again, ended.

Each worker is a ``swarm agent --worker I --count N`` over its share of the
links (:func:`gcs.workers.shard_links`), joined to the central part's Zenoh
endpoint. The central mission polls the pool after every supervision tick:
a worker that exited while the mission prepares or flies is started again
at once (its vehicles meanwhile brake and hold where they are: GUID_TIMEOUT;
the others avoid them there), at most ``max_restarts`` times each; past that
the mission is aborted, since a share of the swarm would fly uncommanded.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from flightlog import foxglove as fx
from gcs.workers import FLYING_STATES
from swarm_cli.process import stop_process

log = logging.getLogger("gcs.workers")

MAX_RESTARTS = 3
"""Times one worker is started again within a mission before the mission is aborted."""


@dataclass
class Worker:
    index: int
    links: list[str]
    proc: subprocess.Popen | None = None
    starts: int = 0
    outputs: list[Path] = field(default_factory=list)
    """The log parts it wrote, one per start."""


class WorkerPool:
    """K - 1 worker processes of one mission (the central part is the first share)."""

    def __init__(
        self,
        shares: list[list[str]],
        *,
        connect: str,
        swarm_id: str,
        timeout_s: float,
        out_dir: Path | None = None,
        extra_args: list[str] | None = None,
        max_restarts: int = MAX_RESTARTS,
        stats_dir: Path | None = None,
    ) -> None:
        self.workers = [Worker(k, links) for k, links in enumerate(shares) if k > 0]
        self.connect, self.swarm_id, self.timeout_s = connect, swarm_id, timeout_s
        self.out_dir = out_dir
        self.stats_dir = stats_dir
        """Where each start writes its ``--stats`` (benchmarks; None: not asked)."""
        self.extra_args = list(extra_args or [])
        self.max_restarts = max_restarts
        self.failed: str | None = None
        """Why the pool gave up on a worker (the mission is aborted with it)."""

    @property
    def indices(self) -> list[int]:
        return [w.index for w in self.workers]

    def _command(self, w: Worker) -> list[str]:
        cmd = [sys.executable, "-m", "swarm_cli", "agent", "--worker", str(w.index)]
        cmd += ["--count", str(len(w.links)), "--swarm-id", self.swarm_id]
        cmd += ["--zenoh-connect", self.connect, "--timeout", f"{self.timeout_s:g}"]
        for url in w.links:
            cmd += ["--vehicle", url]
        if self.out_dir is not None:
            part = self.out_dir / f"worker-{w.index}-{w.starts}.mcap"
            w.outputs.append(part)
            cmd += ["--out", str(part)]
        if self.stats_dir is not None:
            cmd += ["--stats", str(self.stats_dir / f"worker-{w.index}-{w.starts}.npz")]
        return cmd + self.extra_args

    def _spawn(self, w: Worker) -> None:
        cmd = self._command(w)
        w.starts += 1
        w.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, env=os.environ.copy(), preexec_fn=_die_with_parent
        )
        log.info("worker %d started (pid %d, %d links)", w.index, w.proc.pid, len(w.links))

    def start(self) -> None:
        for w in self.workers:
            self._spawn(w)

    def poll(self, mission, board=None) -> None:
        """Start again a worker that exited while the mission prepares or flies (its
        vehicles braked first, through ``board``'s record of where they are, by the
        mission's station); abort the mission once one has exited too often."""
        for w in self.workers:
            if w.proc is None or w.proc.poll() is None:
                continue
            code, w.proc = w.proc.returncode, None
            if code == 0 or mission.state not in FLYING_STATES:
                continue  # its mission ended (it judged the swarm arrived), or the central one
            if board is not None:
                where = board.vehicles_of(w.index)
                sent = mission.gs.brake_elsewhere(where)
                log.warning(
                    "worker %d died: braked its %d vehicles (%d packets)", w.index, len(where), sent
                )
            if w.starts > self.max_restarts:
                self.failed = f"worker {w.index} exited {w.starts} times (last code {code})"
                mission.say(mission.clock_s, fx.LOG_ERROR, self.failed)
                mission.abort(self.failed, land=False)
                continue
            mission.say(
                mission.clock_s,
                fx.LOG_WARNING,
                f"worker {w.index} exited (code {code}): starting it again; its "
                f"{len(w.links)} vehicles were braked and hold where they are until it is back",
            )
            self._spawn(w)

    def stop(self, timeout_s: float = 20.0) -> None:
        """Wait for the workers to end their missions (they follow the central part's
        end), then end any still running: SIGTERM, then SIGKILL."""
        deadline = time.monotonic() + timeout_s
        for w in self.workers:
            if w.proc is None:
                continue
            try:
                w.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("worker %d still running: ending it", w.index)
            stop_process(w.proc, grace_s=5.0)
            w.proc = None

    def outputs(self) -> list[Path]:
        return [p for w in self.workers for p in w.outputs if p.exists()]


def _die_with_parent() -> None:
    """In the child, before it runs: SIGTERM it when the central process dies, however it
    dies (a worker must not fly on, nor hold its ports, without the mission it follows).
    Linux's PR_SET_PDEATHSIG; elsewhere nothing (the workers' --timeout still ends them)."""
    import contextlib
    import ctypes
    import signal

    # The thread that forks must outlive the child for this: the central part's main one.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
