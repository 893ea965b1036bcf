"""`swarm agent` as a process of its own: it joins `swarm gcs`'s swarm over Zenoh and flies."""

import os
import subprocess
from pathlib import Path

import numpy as np
from flights import start_fleet
from helpers import start_swarm, tcp_endpoint
from sitl_client import free_ports, stop

from flightlog.logfile import read_run


def _swarm(*args: str, log: Path | None = None) -> subprocess.Popen:
    """A ``swarm ARGS...`` child, its stdout piped, its log to ``log`` (else discarded)."""
    with open(log or os.devnull, "w") as err:
        return start_swarm(*args, stdout=subprocess.PIPE, stderr=err, text=True)


def test_two_hosts_and_two_ground_stations_fly_one_swarm_over_zenoh(tmp_path):
    """Scaling out on one machine: two SITL hosts, both numbering their vehicles 1-3, on
    two MAVLink networks; `swarm gcs` flies host A's three, `swarm agent` (a second ground
    station, another process) flies host B's three as agents 257-259 (network 1). They meet
    only on the Zenoh mesh, form one swarm of six and arrive together."""
    a = free_ports(6)  # one block: two calls could hand out the same free ports
    b = a + 3
    zenoh = tcp_endpoint()
    host_a = start_fleet(a, 3, "--scenario", "case2")
    host_b = None
    gcs = agent = None
    try:
        # Host B's grid, 25 m apart, its origin 50 m west of case 2's home (over 20 m from
        # host A's vehicles): each vehicle reports its own home, so the frames agree.
        host_b = start_fleet(b, 3, "--spacing-m", "25", "--home=-35.363261,149.164678,584")
        gcs = _swarm(
            *("gcs", "--vehicle", f"udpout:127.0.0.1:{a}-{a + 2}", "--count", "3"),
            *("--no-join", "--scenario", "case2", "--zenoh-listen", zenoh),
            *("--out", str(tmp_path), "--timeout", "180"),
            log=tmp_path / "gcs.log",
        )
        agent = _swarm(
            *("agent", "--id", "257", "--id", "258", "--id", "259"),
            *("--vehicle", f"udpout:127.0.0.1:{b}-{b + 2}#net=1"),
            *("--zenoh-connect", zenoh, "--timeout", "180"),
            log=tmp_path / "agent.log",
        )
        gcs_out, _ = gcs.communicate(timeout=200)
        agent_out, _ = agent.communicate(timeout=60)
    finally:
        for p in (gcs, agent):
            if p is not None:
                stop(p)
        stop(host_a)
        if host_b is not None:
            stop(host_b)
    assert gcs.returncode == 0, gcs_out
    assert "done (arrived)" in gcs_out
    assert agent.returncode == 0, agent_out
    assert "agent 257,258,259: done (arrived)" in agent_out
    log = read_run(tmp_path / "run.mcap")
    # The gcs records the whole swarm as it heard it (the other process's three as well),
    assert log.trajectory.ids.tolist() == [1, 2, 3, 257, 258, 259]
    # ... and its own agents' commands: they heard each other and the three of the other.
    ours = [log.trajectory.ids.tolist().index(k) for k in (1, 2, 3)]
    assert np.all(log.trajectory.n_neighbours[-20:, ours] == 5)
    assert not any(t.startswith("/vehicles/257") for t in log.topics)  # not its own
    # No vehicle of either process was lost or taken out on the way. (Six agents in a plane
    # settle with their closest pairs near delta / 2, 4.6 m: the separation alarm may fire;
    # that is the law's equilibrium, not the two processes'.)
    for name in ("gcs.log", "agent.log"):
        text = (tmp_path / name).read_text()
        assert " lost" not in text
        assert "diverged" not in text


def test_sigterm_aborts_the_mission_safely_and_finishes_the_log(tmp_path):
    import signal
    import threading

    base = free_ports(3)
    host = start_fleet(base, 3, "--scenario", "case2")
    gcs = start_swarm(
        *("gcs", "--count", "3", "--scenario", "case2"),
        *("--vehicle", f"udpout:127.0.0.1:{base}-{base + 2}", "--timeout", "180"),
        *("--zenoh-listen", tcp_endpoint(), "--out", str(tmp_path)),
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
