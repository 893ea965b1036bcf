"""Several hosts for real: a router, two SITL hosts, a ground station and an agent host, each a
network namespace on a private switch; one SITL host's link is cut mid-mission and restored.

docs/multihost.md is the recipe this follows. Every host is a namespace of
:mod:`netns` (no interface or address of ours in the root namespace), so the
processes reach each other only over the veths: the ground station flies host
``sitl``'s three vehicles over MAVLink, ``swarm agent`` flies host ``sitl2``'s
three as agents 257-259, and the two meet only through ``swarm router``.

The cut is the ``sitl`` host's cable pulled at the switch while the swarm
flies. What the software does, and what is asserted:

- the vehicles, no longer hearing velocity setpoints, brake after GUID_TIMEOUT
  (3 s of vehicle time) and hover where they are, still armed and in GUIDED:
  held by the autopilot (seen by an observer inside the ``sitl`` host, which the
  cut does not touch, on the SITL's ``--out`` stream);
- the ground station marks each lost after 3 s of silence and the swarm goes on
  without them (the agent host's three keep flying);
- once the link is back it hears them again, prepares them afresh (already in
  GUIDED, armed, at altitude: ready at once) and they rejoin: they fly again
  and the whole swarm arrives, both processes reporting ``done (arrived)``.

FS_GCS_TIMEOUT is set to 30 s on that host so that the outage (about 3 s of
wall time, 6 of the vehicles' at the SITL's speed-up of 2) is ridden through by
the brake alone; past the GCS failsafe's
timeout the vehicles land, as tests/test_failsafe.py shows for a ground
station that died.
"""

from __future__ import annotations

import contextlib
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import free_udp_block, poll_until, swarm_env, wait_until
from netns import PrivateNetwork, available
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_client import FLIGHT_SPEEDUP

from swarm_mavlink.wire import new_parser, parse_datagram

GUIDED = 4
HOSTS = ("router", "sitl", "gcs", "sitl2", "agent")
ROUTER_PORT = 7447
HOME_B = "--home=-35.363261,149.164678,584"
"""Host sitl2's origin, 50 m west of case 2's home (as in tests/test_gcs_agent.py)."""
MID_MISSION_M = 20.0
"""The link is cut once every vehicle of the ``sitl`` host has flown this far (case 2's goal is
about 150 m away), m."""
HELD_MPS = 0.3
"""Horizontal speed under which a vehicle counts as hovering, m/s."""


class Observer:
    """The SITL's ``--out`` stream read on a socket in the SITL's own host: it never speaks, so
    it is neither a ground station nor a client, and a cut between hosts does not reach it."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.parser = new_parser()
        self.lock = threading.Lock()
        self.speed: dict[int, list[tuple[float, float, tuple[float, float]]]] = {}
        """sysid -> (vehicle s, horizontal speed m/s, (north, east) m), in order."""
        self.modes: dict[int, list[tuple[float, int, bool]]] = {}
        """sysid -> (vehicle s, custom mode, armed), in order."""
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            for m in parse_datagram(self.parser, data)[0]:
                sysid, kind = m.get_srcSystem(), m.get_type()
                with self.lock:
                    track = self.speed.setdefault(sysid, [])
                    if kind == "LOCAL_POSITION_NED":
                        speed = (m.vx**2 + m.vy**2) ** 0.5
                        track.append((m.time_boot_ms / 1000.0, speed, (m.x, m.y)))
                    elif kind == "HEARTBEAT":
                        t = track[-1][0] if track else 0.0
                        armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                        self.modes.setdefault(sysid, []).append((t, m.custom_mode, armed))

    def now_s(self, sysid: int) -> float:
        """The vehicle's clock as last reported, s (0 before any position)."""
        with self.lock:
            track = self.speed.get(sysid) or [(0.0, 0.0, (0.0, 0.0))]
            return track[-1][0]

    def since(self, sysid: int, t0_s: float) -> list[tuple[float, float, tuple[float, float]]]:
        with self.lock:
            return [x for x in self.speed.get(sysid, []) if x[0] >= t0_s]

    def modes_since(self, sysid: int, t0_s: float) -> list[tuple[float, int, bool]]:
        with self.lock:
            return [x for x in self.modes.get(sysid, []) if x[0] >= t0_s]

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


def _answers(sock: socket.socket, address: tuple[str, int], timeout_s: float) -> bool:
    """Does a MAVLink vehicle answer at ``address`` from the host ``sock`` lives in?

    A HEARTBEAT from sysid 250 (not the SITL's SYSID_MYGCS: it feeds no failsafe) once a
    second; any MAVLink message back within ``timeout_s`` is an answer. Nothing there
    (ICMP port unreachable) or silence is not.
    """
    link = mav.MAVLink(None, srcSystem=250, srcComponent=190)
    hello = link.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(link)
    parser = new_parser()
    sock.settimeout(0.2)
    sock.connect(address)
    last = [0.0]

    def poke() -> None:
        if time.monotonic() - last[0] > 1.0:
            last[0] = time.monotonic()
            with contextlib.suppress(OSError):  # refused or unreachable: nobody there yet
                sock.send(hello)

    def heard() -> bool:
        try:
            return bool(parse_datagram(parser, sock.recv(65536))[0])
        except (TimeoutError, ConnectionRefusedError, OSError):
            return False

    try:
        return poll_until(heard, timeout_s, step_s=0, poke=poke)
    finally:
        sock.close()


def _swarm(net: PrivateNetwork, host: str, log: Path, *args: str) -> subprocess.Popen:
    """``swarm ARGS...`` in ``host``, stdout and stderr into ``log``."""
    with open(log, "w") as out:
        return net.popen(
            host,
            [sys.executable, "-m", "swarm_cli", *args],
            env=swarm_env(),
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
        )


def _root_view() -> tuple[set[str], str]:
    """The root namespace's interface names and IPv4 addresses."""
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True)
    addrs = subprocess.run(["ip", "-o", "-4", "addr"], capture_output=True, text=True, check=True)
    names = {line.split(":")[1].strip().split("@")[0] for line in links.stdout.splitlines()}
    return names, addrs.stdout


def _count(path: Path, pattern: str) -> int:
    return len(re.findall(pattern, path.read_text(errors="replace")))


def test_the_router_listens_where_told_with_multicast_scouting_off():
    from swarm_cli.router import DEFAULT_LISTEN, router_config

    doc = router_config([], [])
    assert doc["mode"] == "router"
    assert doc["listen"]["endpoints"] == [DEFAULT_LISTEN] == ["tcp/0.0.0.0:7447"]
    assert doc["scouting"]["multicast"]["enabled"] is False
    assert "connect" not in doc
    doc = router_config(["tcp/10.0.0.1:7447", "tcp/10.0.1.1:7447"], ["tcp/10.0.2.1:7447"])
    assert doc["listen"]["endpoints"] == ["tcp/10.0.0.1:7447", "tcp/10.0.1.1:7447"]
    assert doc["connect"]["endpoints"] == ["tcp/10.0.2.1:7447"]


@pytest.mark.e2e
def test_a_swarm_across_five_hosts_rides_out_a_cut_link_and_arrives(tmp_path):
    why = available()
    if why is not None:
        pytest.skip(why)
    started = time.monotonic()
    # One base port for both SITL hosts (each its own namespace); free on the root's
    # loopback too, so that nothing answering there below is someone else's.
    base = free_udp_block(3)
    links_before, _ = _root_view()
    with PrivateNetwork(HOSTS) as net:
        router, sitl, sitl2 = (net.address(h) for h in ("router", "sitl", "sitl2"))
        links_after, root_addrs = _root_view()
        assert links_after == links_before  # nothing of ours in the root namespace...
        assert net.prefix + "." not in root_addrs  # ...and no address of the private net
        for host in HOSTS:  # and no way out of it: each host's one route is the switch
            routes = net.run(host, ["ip", "-4", "route"]).stdout.splitlines()
            assert [r.split()[:3] for r in routes] == [[f"{net.prefix}.0/24", "dev", "eth0"]]

        obs = Observer(net.socket("sitl"))
        try:
            logs = {h: tmp_path / f"{h}.log" for h in HOSTS}
            zenoh = f"tcp/{router}:{ROUTER_PORT}"
            _swarm(net, "router", logs["router"], "router", "--listen", zenoh)
            sitl_args = ("--count", "3", "--base-port", str(base), "--settle-s", "1")
            sitl_args += ("--speedup", FLIGHT_SPEEDUP, "--duration", "240")
            _swarm(
                net,
                "sitl",
                logs["sitl"],
                *("sitl", *sitl_args, "--scenario", "case2", "--bind", sitl),
                *("--out", f"udp:127.0.0.1:{obs.port}", "--param", "FS_GCS_TIMEOUT=30"),
            )
            _swarm(
                net,
                "sitl2",
                logs["sitl2"],
                *("sitl", *sitl_args, "--spacing-m", "25", HOME_B, "--bind", sitl2),
            )
            wait_until(lambda: "listening on" in logs["router"].read_text(), 30, "the router ready")
            # The hosts reach each other over the switch, and only there: the ground
            # station's host hears the vehicles at the SITL host's address, not at its own
            # loopback, and neither does the root namespace (the machine's loopback).
            assert _answers(net.socket("gcs"), (sitl, base), 20), "the vehicles, from gcs"
            assert _answers(net.socket("agent"), (sitl2, base + 2), 20), "sitl2, from agent"
            assert not _answers(net.socket("gcs"), ("127.0.0.1", base), 1.5)
            root = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            assert not _answers(root, ("127.0.0.1", base), 1.5)

            gcs = _swarm(
                net,
                "gcs",
                logs["gcs"],
                *("gcs", "--vehicle", f"udpout:{sitl}:{base}-{base + 2}", "--count", "3"),
                *("--scenario", "case2", "--zenoh-connect", zenoh, "--timeout", "150"),
                *("--out", str(tmp_path)),
            )
            agent = _swarm(
                net,
                "agent",
                logs["agent"],
                *("agent", "--id", "257", "--id", "258", "--id", "259"),
                *("--vehicle", f"udpout:{sitl2}:{base}-{base + 2}#net=1"),
                *("--zenoh-connect", zenoh, "--timeout", "150"),
            )

            def under_way(i: int) -> bool:  # flying fast, 20 m from where it took off
                track = obs.since(i, 0.0)
                if not track or track[-1][1] < 2.0:
                    return False
                (n0, e0), (n, e) = track[0][2], track[-1][2]
                return ((n - n0) ** 2 + (e - e0) ** 2) ** 0.5 > MID_MISSION_M

            wait_until(lambda: all(map(under_way, (1, 2, 3))), 90, "the swarm on its way")
            assert gcs.poll() is None, logs["gcs"].read_text()[-2000:]
            assert agent.poll() is None, logs["agent"].read_text()[-2000:]
            net.cut("sitl")
            cut_s = {i: obs.now_s(i) for i in (1, 2, 3)}  # each vehicle's clock at the cut
            cut_wall = time.monotonic()
            assert not _answers(net.socket("gcs"), (sitl, base), 1.5)  # the cut is real

            def held(i: int) -> bool:  # stopped after the cut, and still stopped
                after = obs.since(i, cut_s[i])
                return len(after) > 5 and all(s < HELD_MPS for _, s, _ in after[-5:])

            def lost_and_held() -> bool:
                lost = _count(logs["gcs"], r"lost: the swarm goes on without it")
                return lost == 3 and all(held(i) for i in (1, 2, 3))

            wait_until(lost_and_held, 20, "the three vehicles lost and held", step_s=0.1)
            restored_s = {i: obs.now_s(i) for i in (1, 2, 3)}
            net.restore("sitl")
            cut_wall = time.monotonic() - cut_wall

            wait_until(
                lambda: _count(logs["gcs"], r"is back: preparing it to rejoin") == 3,
                30,
                "the three vehicles back",
                step_s=0.1,
            )
            gcs.wait(timeout=150)
            agent.wait(timeout=60)
        finally:
            obs.close()
        elapsed = time.monotonic() - started
        gcs_log, agent_log = logs["gcs"].read_text(), logs["agent"].read_text()
        assert gcs.returncode == 0, gcs_log[-3000:]
        assert "done (arrived)" in gcs_log
        assert agent.returncode == 0, agent_log[-3000:]
        assert "agent 257,258,259: done (arrived)" in agent_log
        assert "diverged" not in gcs_log + agent_log
        assert " lost" not in agent_log  # the agent host's vehicles never went away
        for i in (1, 2, 3):
            during = obs.since(i, cut_s[i])
            during = [x for x in during if x[0] <= restored_s[i]]
            # Braked within GUID_TIMEOUT (3 s) plus the brake (at most 3 s), vehicle time...
            stopped = [t - cut_s[i] for t, s, _ in during if s < HELD_MPS]
            assert stopped, during[:10]
            assert stopped[0] < 3.0 + 3.0, during[:10]
            # ...then hovering there until the link came back: within a metre of where it
            # stopped, never out of GUIDED, never disarmed (no failsafe landed it).
            t_stop = cut_s[i] + stopped[0]
            still = [p for t, _, p in during if t >= t_stop]
            drift = max(((n - still[0][0]) ** 2 + (e - still[0][1]) ** 2) ** 0.5 for n, e in still)
            assert drift < 1.0, (i, drift)
            modes = [x for x in obs.modes_since(i, cut_s[i]) if x[0] <= restored_s[i]]
            assert modes
            assert all(m == GUIDED and armed for _, m, armed in modes), modes[-5:]
            # Back with the swarm: it flew on after the link was restored.
            later = obs.since(i, restored_s[i])
            assert any(s > 1.0 for _, s, _ in later), later[-5:]
        print(f"multihost: {elapsed:.0f} s, link cut for {cut_wall:.1f} s")
