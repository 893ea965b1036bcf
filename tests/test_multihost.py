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
  and the whole swarm arrives, both processes reporting ``done (arrived)``;
- no two of the six vehicles ever come closer than the safety filter's
  ``min_separation_m`` of case 2 (2 m, the ground station's separation alarm
  limit too), within a host or across the two, over the whole flight and from
  the cut until the held vehicles fly again. Measured outside the software under
  test: a second observer on host ``sitl2`` reads the agent's vehicles as the
  first reads host ``sitl``'s; each vehicle's LOCAL_NED (origin: its spawn point
  in its host's frame) is put in the mission frame through each host's home
  (checked against its own GLOBAL_POSITION_INT), and the two hosts' tracks meet
  on the one clock both observers share, this process's. While its link is cut,
  a vehicle is heard by nobody but its observer: before the agents avoided
  silent vehicles, agent 259 flew at 6 m/s to 0.65-0.89 m of a held one, with no
  alarm anywhere.

FS_GCS_TIMEOUT is set to 30 s on that host so that the outage (about 3 s of
wall time, 6 of the vehicles' at the SITL's speed-up of 2) is ridden through by
the brake alone; past the GCS failsafe's
timeout the vehicles land, as tests/test_failsafe.py shows for a ground
station that died.
"""

from __future__ import annotations

import contextlib
import itertools
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from helpers import free_udp_block, poll_until, swarm_env, wait_until
from netns import PrivateNetwork, available
from pymavlink.dialects.v20 import ardupilotmega as mav
from sitl_client import FLIGHT_SPEEDUP

from scenarios import load_scenario
from swarm_cli.sitl import grid
from swarm_core.alarms import separation_limit_m
from swarm_mavlink.geo import Home, enu_to_geodetic, geodetic_to_enu
from swarm_mavlink.wire import new_parser, parse_datagram

GUIDED = 4
HOSTS = ("router", "sitl", "gcs", "sitl2", "agent")
ROUTER_PORT = 7447
CASE2 = load_scenario("case2")
MISSION = CASE2.home
"""The mission frame's origin (ENU), and host sitl's: case 2's home."""
HOME_B = Home(-35.363261, 149.164678, 584.0)
"""Host sitl2's origin, 50 m west of case 2's home (as in tests/test_gcs_agent.py)."""
SPACING_B_M = 25.0
"""Host sitl2's grid spacing, m."""
SPAWN_A_ENU_M = CASE2.state.pos_enu_m * (1.0, 1.0, 0.0)
"""Where host sitl spawns its vehicles (``--scenario case2``: its start, on the ground)."""
SPAWN_B_ENU_M = grid(3, SPACING_B_M)
"""Where host sitl2 spawns its vehicles (the grid of ``--spacing-m``)."""
MAX_GAP_S = 0.3
"""Longest wait between two fixes of one vehicle in a window whose separation is measured,
wall s (the ground station asks for 10 Hz of vehicle time, 20 Hz of wall time)."""
MID_MISSION_M = 20.0
"""The link is cut once every vehicle of the ``sitl`` host has flown this far (case 2's goal is
about 150 m away), m."""
ALARM = r"two vehicles [0-9.]+ m apart"
"""How the ground station and the agent log a separation alarm (gcs.mission.supervision)."""
HELD_MPS = 0.3
"""Horizontal speed under which a vehicle counts as hovering, m/s."""


class Observer:
    """The SITL's ``--out`` stream read on a socket in the SITL's own host: it never speaks, so
    it is neither a ground station nor a client, and a cut between hosts does not reach it.

    Each datagram is stamped with this process's monotonic clock when it is read: the one
    clock that two observers on two SITL hosts share (the vehicles' clocks of two SITL
    processes start and run apart), so their tracks can be laid side by side.
    """

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.parser = new_parser()
        self.lock = threading.Lock()
        self.speed: dict[int, list[tuple[float, float, tuple[float, float]]]] = {}
        """sysid -> (vehicle s, horizontal speed m/s, (north, east) m), in order."""
        self.fixes: dict[int, list[tuple[float, ...]]] = {}
        """sysid -> (wall s, vehicle s, north, east, down m, v north, v east, v down m/s), the
        LOCAL_POSITION_NED of each, in order (wall: time.monotonic() at receipt)."""
        self.geodetic: dict[int, dict[int, tuple[int, int, int]]] = {}
        """sysid -> vehicle ms -> (lat 1e-7 deg, lon 1e-7 deg, alt mm) of GLOBAL_POSITION_INT."""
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
            wall_s = time.monotonic()
            for m in parse_datagram(self.parser, data)[0]:
                sysid, kind = m.get_srcSystem(), m.get_type()
                with self.lock:
                    track = self.speed.setdefault(sysid, [])
                    if kind == "LOCAL_POSITION_NED":
                        t_s = m.time_boot_ms / 1000.0
                        speed = (m.vx**2 + m.vy**2) ** 0.5
                        track.append((t_s, speed, (m.x, m.y)))
                        fix = (wall_s, t_s, m.x, m.y, m.z, m.vx, m.vy, m.vz)
                        self.fixes.setdefault(sysid, []).append(fix)
                    elif kind == "GLOBAL_POSITION_INT":
                        geo = self.geodetic.setdefault(sysid, {})
                        geo[m.time_boot_ms] = (m.lat, m.lon, m.alt)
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

    def track(self, sysid: int, spawn_enu_m: np.ndarray, host_home: Home, label: str) -> Track:
        """Vehicle ``sysid``'s fixes in the mission frame (see :func:`mission_frame_m`)."""
        with self.lock:
            fixes = np.array(self.fixes.get(sysid, []), dtype=float).reshape(-1, 8)
            geo = dict(self.geodetic.get(sysid, {}))
        pos = mission_frame_m(fixes[:, 2:5], spawn_enu_m, host_home)
        vel = fixes[:, [6, 5, 7]] * (1.0, 1.0, -1.0)  # NED to ENU (the frames' turn is tiny)
        # The same instants as GLOBAL_POSITION_INT reported them (same time_boot_ms: built
        # in the same tick), in the mission frame on their own: a check of the spawn point
        # and home taken for this host, independent of both.
        ms = np.round(fixes[:, 1] * 1000.0).astype(int)
        both = [k for k, t in enumerate(ms) if int(t) in geo]
        lla = np.array([geo[int(ms[k])] for k in both], dtype=float).reshape(-1, 3)
        from_geo = geodetic_to_enu(lla[:, 0] * 1e-7, lla[:, 1] * 1e-7, lla[:, 2] * 1e-3, MISSION)
        frame_error = np.linalg.norm(from_geo - pos[both], axis=1) if both else np.array([])
        sent = sent_wall_s(fixes[:, 0], fixes[:, 1], float(FLIGHT_SPEEDUP))
        return Track(label, sent, fixes[:, 0], fixes[:, 1], pos, vel, frame_error)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


class Track(NamedTuple):
    """One vehicle's flight as seen by an observer, on the shared clock and in the mission frame."""

    label: str
    wall_s: np.ndarray
    """(N,) when each fix was sent, on the shared clock (:func:`sent_wall_s`), s."""
    received_s: np.ndarray
    """(N,) time.monotonic() at receipt, s."""
    vehicle_s: np.ndarray
    """(N,) the vehicle's own clock (time_boot_ms), s."""
    pos_m: np.ndarray
    """(N, 3) ENU position in the mission frame (case 2's home), m."""
    vel_mps: np.ndarray
    """(N, 3) ENU velocity, m/s."""
    frame_error_m: np.ndarray
    """Distance between ``pos_m`` and the same fix's GLOBAL_POSITION_INT in the mission frame,
    m, for every fix that has one."""


class Approach(NamedTuple):
    """The closest two tracks came over a window."""

    distance_m: float
    wall_s: float
    a: str
    b: str
    speeds_mps: tuple[float, float]
    """Each one's speed there (3-D), m/s."""


def sent_wall_s(
    received_s: np.ndarray, vehicle_s: np.ndarray, speedup: float, *, window_s: float = 1.0
) -> np.ndarray:
    """When each fix left its SITL, on the observers' clock, s.

    A fix is received some milliseconds after the SITL sent it, and now and then tens of
    them (the observer's thread waits for the GIL or the SITL's tick ran late): 60 ms at
    12 m/s is 0.7 m, which the separation measured across hosts must not invent. The
    vehicle's own clock is the SITL's simulated time, which runs at ``speedup`` times the
    wall clock and has no delay in it; a receipt is never earlier than its sending, so the
    earliest receipt relative to that clock within ``window_s`` either side of a fix
    (``received - vehicle / speedup`` smallest) dates the clock, and so the fix. The
    window follows any slow drift or stall of the SITL's pace.
    """
    received = np.asarray(received_s, dtype=float)
    on_clock = np.asarray(vehicle_s, dtype=float) / speedup
    offset = received - on_clock
    lo = np.searchsorted(received, received - window_s)
    hi = np.searchsorted(received, received + window_s, side="right")
    return on_clock + np.array([offset[a:b].min() for a, b in zip(lo, hi, strict=True)])


def mission_frame_m(ned_m: np.ndarray, spawn_enu_m: np.ndarray, host_home: Home) -> np.ndarray:
    """(N, 3) LOCAL_NED positions of one vehicle as (N, 3) ENU in the mission frame, m.

    A vehicle's LOCAL_NED origin is where it was spawned, ``spawn_enu_m`` in its SITL
    host's ENU frame, whose origin is ``host_home`` (sitl_quad.mavlink.vehicle_state);
    the mission frame's origin is case 2's home. Through geodetic coordinates (WGS84), so
    hosts with different homes land in one frame.
    """
    ned = np.asarray(ned_m, dtype=float).reshape(-1, 3)
    host_enu = np.asarray(spawn_enu_m, dtype=float) + ned[:, [1, 0, 2]] * (1.0, 1.0, -1.0)
    if host_home == MISSION:
        return host_enu
    lat, lon, alt = enu_to_geodetic(host_enu, host_home)
    return geodetic_to_enu(lat, lon, alt, MISSION)


def closest_approaches(
    tracks: Sequence[Track], t0_s: float, t1_s: float, *, step_s: float = 0.01
) -> list[Approach]:
    """For each pair of tracks, where they came closest within wall times [t0_s, t1_s].

    Both are interpolated linearly onto one grid of ``step_s``: the fixes of two hosts
    arrive at different instants. Each track must cover the window with no gap over
    MAX_GAP_S (else an approach could hide between two fixes): AssertionError otherwise.
    Sorted, closest first.
    """
    grid = np.arange(t0_s, t1_s, step_s)
    pos = []
    for tr in tracks:
        assert np.all(np.diff(tr.wall_s) > 0), (tr.label, "fixes out of order")
        inside = tr.wall_s[(tr.wall_s >= t0_s - MAX_GAP_S) & (tr.wall_s <= t1_s + MAX_GAP_S)]
        assert inside.size, (tr.label, "no fixes in the window")
        assert inside[0] <= t0_s, (tr.label, "fixes begin after the window")
        assert inside[-1] >= grid[-1], (tr.label, "fixes end before the window")
        gap = float(np.diff(inside).max()) if inside.size > 1 else 0.0
        assert gap <= MAX_GAP_S, (tr.label, f"a {gap:.2f} s gap in its fixes")
        pos.append(np.stack([np.interp(grid, tr.wall_s, tr.pos_m[:, k]) for k in range(3)], 1))
    out = []
    for (i, a), (j, b) in itertools.combinations(enumerate(tracks), 2):
        d = np.linalg.norm(pos[i] - pos[j], axis=1)
        k = int(np.argmin(d))
        va, vb = (
            float(np.linalg.norm([np.interp(grid[k], t.wall_s, t.vel_mps[:, c]) for c in range(3)]))
            for t in (a, b)
        )
        out.append(Approach(float(d[k]), float(grid[k]), a.label, b.label, (va, vb)))
    return sorted(out)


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
        obs2 = Observer(net.socket("sitl2"))  # the agent's vehicles, in their own host
        obs2_at = f"udp:127.0.0.1:{obs2.port}"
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
                *("sitl", *sitl_args, "--spacing-m", str(SPACING_B_M), "--bind", sitl2),
                *(f"--home={HOME_B.lat_deg},{HOME_B.lon_deg},{HOME_B.alt_m}", "--out", obs2_at),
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
            cut_wall = time.monotonic()
            net.cut("sitl")
            cut_s = {i: obs.now_s(i) for i in (1, 2, 3)}  # each vehicle's clock at the cut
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
            restored_wall = time.monotonic()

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
            obs2.close()
        elapsed = time.monotonic() - started
        # Every vehicle of both hosts in one frame and on one clock: how close they came,
        # over the whole flight and while the link was cut.
        tracks = [obs.track(i, SPAWN_A_ENU_M[i - 1], MISSION, f"sitl/{i}") for i in (1, 2, 3)]
        tracks += [
            obs2.track(i, SPAWN_B_ENU_M[i - 1], HOME_B, f"sitl2/{i} (agent {256 + i})")
            for i in (1, 2, 3)
        ]
        for tr in tracks:  # the frames are right: as each vehicle's own GLOBAL_POSITION_INT
            assert tr.frame_error_m.size > 100, (tr.label, tr.frame_error_m.size)
            assert tr.frame_error_m.max() < 0.05, (tr.label, tr.frame_error_m.max())
        np.savez(  # for a post-mortem: every track, on the shared clock, in the mission frame
            tmp_path / "tracks.npz",
            cut_wall_s=[cut_wall, restored_wall],
            **{f"{k}_{f}": getattr(t, f) for k, t in enumerate(tracks) for f in Track._fields[1:]},
        )
        first = max(float(tr.wall_s[0]) for tr in tracks)
        last = min(float(tr.wall_s[-1]) for tr in tracks)
        overall = closest_approaches(tracks, first, last)

        # The cut's consequences last until the held vehicles fly again, after the link is up
        # (the end of the flight if one never does: asserted below).
        def flies_again_s(tr: Track) -> float:
            fast = np.hypot(tr.vel_mps[:, 0], tr.vel_mps[:, 1]) > 1.0
            moving = tr.wall_s[(tr.wall_s > restored_wall) & fast]
            return min(float(moving[0]), last) if moving.size else last

        rejoined_wall = max(flies_again_s(tr) for tr in tracks[:3])
        in_cut = closest_approaches(tracks, cut_wall, rejoined_wall)
        limit_m = separation_limit_m(CASE2.params)  # the filter's 2 m; the alarm's limit too

        def told(a: Approach) -> str:
            return (
                f"{a.a} - {a.b} {a.distance_m:.2f} m at cut{a.wall_s - cut_wall:+.1f} s "
                f"(speeds {a.speeds_mps[0]:.1f}, {a.speeds_mps[1]:.1f} m/s)"
            )

        def host(label: str) -> str:
            return label.partition("/")[0]

        def closest(found: list[Approach], across: bool) -> str:
            pairs = [a for a in found if (host(a.a) != host(a.b)) == across]
            return told(pairs[0])

        print(
            f"multihost: {elapsed:.0f} s, link cut for {restored_wall - cut_wall:.1f} s, "
            f"held ones flying again at cut+{rejoined_wall - cut_wall:.1f} s, "
            f"{last - first:.0f} s of flight watched; separation alarms logged: "
            f"{_count(logs['gcs'], ALARM)} by the ground station, "
            f"{_count(logs['agent'], ALARM)} by the agent"
        )
        for name, found in (("overall", overall), ("from the cut until flying again", in_cut)):
            print(
                f"multihost: closest {name}: across hosts {closest(found, True)}; "
                f"within a host {closest(found, False)}"
            )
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
        # No two vehicles ever closer than the safety filter keeps them (and than the ground
        # station's separation alarm allows), within a host or across the two, cut or not.
        assert in_cut[0].distance_m >= limit_m, [told(a) for a in in_cut[:4]]
        assert overall[0].distance_m >= limit_m, [told(a) for a in overall[:4]]
