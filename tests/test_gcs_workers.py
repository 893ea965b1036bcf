"""`swarm gcs --workers 3`: one swarm from three processes; a worker killed mid-flight is
started again, its vehicles rejoin, the swarm arrives, and the log is one file."""

import contextlib
import math
import os
import re
import signal
import subprocess
import threading

import numpy as np
import pytest
from flights import start_fleet
from helpers import start_swarm, tcp_endpoint
from pymavlink import mavutil
from sitl_client import free_ports, stop, wait

from flightlog.logfile import read_run

pytestmark = pytest.mark.e2e


def test_three_processes_fly_one_swarm_and_a_killed_worker_is_started_again(tmp_path):
    base = free_ports(6)
    host = start_fleet(base, 6, "--spacing-m", "10")
    gcs = start_swarm(
        *("gcs", "--vehicle", f"udpout:127.0.0.1:{base}-{base + 5}", "--count", "6"),
        *("--scenario", "case2", "--workers", "3", "--zenoh-listen", tcp_endpoint()),
        *("--out", str(tmp_path), "--timeout", "180"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: list[str] = []
    flying = threading.Event()

    def read_log() -> None:
        for line in gcs.stderr:
            lines.append(line)
            if "mission swarm: flying" in line:
                flying.set()

    reader = threading.Thread(target=read_log, daemon=True)
    reader.start()
    pids: set[int] = set()

    def worker_pids() -> dict[int, int]:
        found = {}
        for line in list(lines):
            m = re.search(r"worker (\d+) started \(pid (\d+)", line)
            if m:
                found[int(m.group(1))] = int(m.group(2))
        pids.update(found.values())
        return found

    watch = None
    try:
        assert flying.wait(120), "".join(lines[-30:])
        victim = worker_pids()[2]  # it flies vehicles 5 and 6
        # Kill it on its way: once vehicle 5 has flown 3 m from where the flight began. A
        # watcher of our own (sysid 250: it does not feed the vehicle's GCS failsafe).
        watch = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{base + 4}", source_system=250, source_component=190
        )
        first = wait(watch, "LOCAL_POSITION_NED", timeout_s=20)
        wait(
            watch,
            "LOCAL_POSITION_NED",
            lambda m: math.hypot(m.x - first.x, m.y - first.y) > 3.0,
            timeout_s=60,
        )
        os.kill(victim, signal.SIGKILL)
        out = gcs.stdout.read()  # stderr is the reader's
        gcs.wait(timeout=240)
    finally:
        if watch is not None:
            watch.close()
        stop(gcs)
        for pid in worker_pids().values():  # ended with the central part; here, to be sure
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        stop(host)
    reader.join(timeout=5)
    text = "".join(lines)
    assert gcs.returncode == 0, out + text[-3000:]
    assert "mission case2: done (arrived)" in out
    assert "worker 2 exited (code -9): starting it again" in text
    assert len(worker_pids()) == 2  # ... worker 2's second start replaced its first
    assert len(pids) == 3
    assert not (tmp_path / "parts").exists()  # merged, then removed
    log = read_run(tmp_path / "run.mcap")
    events = [t for _, _, t in log.events]
    assert any("worker 2 down" in e for e in events)
    assert any(e.startswith("worker 1: ") for e in events)  # the workers' own events
    # The central part's swarm-wide view holds every vehicle, and each has its commands.
    assert sorted(log.trajectory.ids.tolist()) == [1, 2, 3, 4, 5, 6]
    commanded = {int(topic.split("/")[2]) for topic in log.topics if topic.endswith("/command")}
    assert commanded == {1, 2, 3, 4, 5, 6}
    assert np.nanmin(log.metrics["min_separation_m"]) > 2.0  # safety distance kept
