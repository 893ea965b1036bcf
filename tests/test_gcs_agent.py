"""`swarm agent` as a process of its own: it joins `swarm gcs`'s swarm over Zenoh and flies."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
from sitl_client import FLIGHT_SPEEDUP, free_ports, start_host, stop

from gcs.logfile import read_run

REPO = Path(__file__).resolve().parent.parent


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _swarm(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen(
        [sys.executable, "-m", "swarm_cli", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )


def test_a_standalone_agent_flies_its_vehicle_in_the_gcs_swarm(tmp_path):
    base = free_ports(3)
    zenoh = f"tcp/127.0.0.1:{_free_tcp_port()}"
    host = start_host(
        *("--count", "3", "--base-port", str(base), "--settle-s", "1", "--speedup", FLIGHT_SPEEDUP),
        *("--scenario", "case2", "--duration", "240"),
    )
    gcs = agent = None
    try:
        gcs = _swarm(
            *("gcs", "--vehicle", f"udpout:127.0.0.1:{base}-{base + 1}", "--count", "2"),
            *("--no-join", "--scenario", "case2", "--zenoh-listen", zenoh),
            *("--out", str(tmp_path), "--timeout", "180"),
        )
        agent = _swarm(
            *("agent", "--sysid", "3", "--vehicle", f"udpout:127.0.0.1:{base + 2}"),
            *("--zenoh-connect", zenoh, "--timeout", "180"),
        )
        gcs_out, _ = gcs.communicate(timeout=200)
        agent_out, _ = agent.communicate(timeout=60)
    finally:
        for p in (gcs, agent):
            if p is not None:
                stop(p)
        stop(host)
    assert gcs.returncode == 0, gcs_out
    assert "done (arrived)" in gcs_out
    assert agent.returncode == 0, agent_out
    assert "agent 3: done (arrived)" in agent_out
    log = read_run(tmp_path / "run.mcap")
    assert log.trajectory.ids.tolist() == [1, 2]  # the gcs records its own vehicles
    # ... whose agents heard each other and agent 3, which lives in another process.
    assert np.all(log.trajectory.n_neighbours[-20:] == 2)


def test_sigterm_aborts_the_mission_safely_and_finishes_the_log(tmp_path):
    import signal
    import threading

    base = free_ports(3)
    host = start_host(
        *("--count", "3", "--base-port", str(base), "--settle-s", "1", "--speedup", FLIGHT_SPEEDUP),
        *("--scenario", "case2", "--duration", "240"),
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    gcs = subprocess.Popen(
        [
            *(sys.executable, "-m", "swarm_cli", "gcs", "--count", "3", "--scenario", "case2"),
            *("--vehicle", f"udpout:127.0.0.1:{base}-{base + 2}", "--timeout", "180"),
            *("--zenoh-listen", f"tcp/127.0.0.1:{_free_tcp_port()}", "--out", str(tmp_path)),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    flying = threading.Event()
    lines = []

    def read_log():
        for line in gcs.stderr:
            lines.append(line)
            if "swarm: flying" in line:
                flying.set()

    reader = threading.Thread(target=read_log, daemon=True)
    reader.start()
    try:
        assert flying.wait(90), "".join(lines[-20:])
        gcs.send_signal(signal.SIGTERM)
        out = gcs.stdout.read()
        gcs.wait(timeout=120)
    finally:
        stop(gcs)
        stop(host)
    reader.join(timeout=5)
    assert gcs.returncode == 1, out
    assert "aborted (stopped by SIGTERM)" in out
    text = "".join(lines)
    assert "aborting" in text
    assert "landing" in text
    log = read_run(tmp_path / "run.mcap")  # a finished file: summary and index written
    assert any(t.startswith("aborted") for _, _, t in log.events)
