"""The simulator's truth about a flight, and a ground station held below the CPU it needs.

What ``tests/test_starved_live.py`` and ``benchmarks/bench_starved.py`` share:

- :class:`Observer`: the SITL's ``--out`` stream read on a loopback socket that
  never speaks (neither a ground station nor a client), every vehicle's
  LOCAL_POSITION_NED, HEARTBEAT and STATUSTEXT as the simulator sent them;
  :func:`closest_pair` puts them on one clock and one frame and finds the two
  vehicles that came closest. The approach, and :func:`sent_wall_s` and the
  frame of :func:`spawn_frame_m`, are those of ``tests/test_multihost.py``
  (its ``Observer``, ``sent_wall_s``, ``mission_frame_m`` and
  ``closest_approaches``), copied here for one host and every pair at once.
- :class:`CpuQuota`: a cgroup v1 ``cpu`` child whose CFS quota holds what is
  put in it (a process from its ``exec`` on) to a share of a core;
  :class:`BusyLoops`: spinning children beside it, the way to starve a process
  without root.
- :func:`cpu_seconds`: a process's utime + stime from ``/proc``.
- :func:`fly`: one whole flight (``swarm sitl`` + ``swarm gcs`` children, the
  observer in this process), its figures as a :class:`Flight`.

Every child is ended by its pid in a ``finally`` (SIGTERM, then SIGKILL after a
bounded wait), every socket is on 127.0.0.0/8, and a cgroup made here is
removed on the way out (its processes moved back to the root group first).
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_cli.ports import free_tcp_port, free_udp_block
from swarm_cli.process import stop_process
from swarm_cli.sitl import grid
from swarm_mavlink.wire import new_parser, parse_datagram

REPO = Path(__file__).resolve().parent.parent
CGROUP_CPU = Path("/sys/fs/cgroup/cpu")
"""The cgroup v1 ``cpu`` controller's root."""
CFS_PERIOD_US = 100_000
"""The quota's period, us (the kernel's default: 100 ms)."""
GUIDED = 4
"""ArduCopter's GUIDED custom mode."""
MAX_GAP_S = 0.35
"""Longest wait between two fixes of one vehicle inside the measured window, wall s (the
ground station asks for 10 Hz of vehicle time); a longer gap could hide an approach."""
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")
"""One clock tick of /proc/PID/stat, s."""


# -- the simulator's truth -------------------------------------------------------------------


class Observer:
    """The SITL's ``--out`` stream on a socket of its own; it never sends.

    Each datagram is stamped with this process's monotonic clock when read
    (the one clock the tracks are laid on). As ``tests/test_multihost.py``'s
    ``Observer``, for one host.
    """

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port: int = self.sock.getsockname()[1]
        self.parser = new_parser()
        self.lock = threading.Lock()
        self.fixes: dict[int, list[tuple[float, ...]]] = {}
        """sysid -> (wall s, vehicle s, north, east, down m, v north, v east, v down m/s)
        of each LOCAL_POSITION_NED, in order (wall: time.monotonic() at receipt)."""
        self.modes: dict[int, list[tuple[float, int, bool]]] = {}
        """sysid -> (wall s, custom mode, armed) of each HEARTBEAT, in order."""
        self.texts: list[tuple[float, int, str]] = []
        """(wall s, sysid, text) of every STATUSTEXT."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="truth-observer", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """What ``swarm sitl --out`` takes to stream here."""
        return f"udp:127.0.0.1:{self.port}"

    def _run(self) -> None:
        while not self._stop.is_set():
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
                    if kind == "LOCAL_POSITION_NED":
                        fix = (wall_s, m.time_boot_ms / 1e3, m.x, m.y, m.z, m.vx, m.vy, m.vz)
                        self.fixes.setdefault(sysid, []).append(fix)
                    elif kind == "HEARTBEAT":
                        armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                        self.modes.setdefault(sysid, []).append((wall_s, m.custom_mode, armed))
                    elif kind == "STATUSTEXT":
                        self.texts.append((wall_s, sysid, m.text))

    def airborne(self, count: int, min_alt_m: float = 5.0) -> bool:
        """Are ``count`` vehicles heard, each above ``min_alt_m``?"""
        with self.lock:
            last = [f[-1] for f in self.fixes.values() if f]
        return len(last) >= count and sum(-f[4] > min_alt_m for f in last) >= count

    def failsafes(self) -> dict[int, str]:
        """sysid -> the first ``GCS Failsafe`` STATUSTEXT it sent."""
        with self.lock:
            texts = list(self.texts)
        out: dict[int, str] = {}
        for _, sysid, text in texts:
            if text.startswith("GCS Failsafe") and "Cleared" not in text:
                out.setdefault(sysid, text)
        return out

    def left_guided(self, t0_s: float, t1_s: float) -> dict[int, int]:
        """sysid -> the first mode other than GUIDED (or disarmed: -1) it flew in while
        airborne, between wall times ``t0_s`` and ``t1_s``."""
        out: dict[int, int] = {}
        with self.lock:
            modes = {k: list(v) for k, v in self.modes.items()}
        for sysid, seen in modes.items():
            for wall, mode, armed in seen:
                if t0_s <= wall <= t1_s and (mode != GUIDED or not armed):
                    out[sysid] = mode if armed else -1
                    break
        return out

    def tracks(self, speedup: float, spacing_m: float) -> list[Track]:
        """Every vehicle's fixes on the shared clock, in one frame (see :func:`spawn_frame_m`)."""
        with self.lock:
            fixes = {k: np.array(v, dtype=float).reshape(-1, 8) for k, v in self.fixes.items()}
        ids = sorted(fixes)
        spawn = grid(max(ids), spacing_m) if ids else np.zeros((0, 3))
        out = []
        for sysid in ids:
            f = fixes[sysid]
            f = f[np.concatenate([[True], np.diff(f[:, 1]) > 0])]  # one fix per vehicle instant
            sent = sent_wall_s(f[:, 0], f[:, 1], speedup)
            # Where the dating moves back (the earliest receipt of a new window), keep the
            # fixes that still come in order: what is left is on one increasing clock.
            ahead = sent > np.concatenate([[-np.inf], np.maximum.accumulate(sent)[:-1]])
            f, sent = f[ahead], sent[ahead]
            pos = spawn_frame_m(f[:, 2:5], spawn[sysid - 1])
            vel = f[:, [6, 5, 7]] * (1.0, 1.0, -1.0)
            out.append(Track(sysid, sent, pos, vel))
        return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()


@dataclass(frozen=True, slots=True)
class Track:
    """One vehicle as the observer saw it."""

    sysid: int
    wall_s: np.ndarray
    """(N,) when each fix left the SITL, on this process's monotonic clock, s."""
    pos_m: np.ndarray
    """(N, 3) ENU position in the SITL host's frame (its home), m."""
    vel_mps: np.ndarray
    """(N, 3) ENU velocity, m/s."""


@dataclass(frozen=True, slots=True)
class Approach:
    """The closest two vehicles came over a window."""

    distance_m: float
    wall_s: float
    a: int
    b: int
    speeds_mps: tuple[float, float]
    max_gap_s: float
    """Longest gap between two fixes of one vehicle inside the window, s."""

    def __str__(self) -> str:
        return (
            f"{self.distance_m:.2f} m between vehicles {self.a} and {self.b} "
            f"(at {self.speeds_mps[0]:.1f} and {self.speeds_mps[1]:.1f} m/s)"
        )


def sent_wall_s(
    received_s: np.ndarray, vehicle_s: np.ndarray, speedup: float, *, window_s: float = 1.0
) -> np.ndarray:
    """When each fix left its SITL, on the observer's clock, s.

    Copied from ``tests/test_multihost.py`` (``sent_wall_s``): a receipt is never earlier
    than its sending, so the earliest receipt relative to the vehicle's own clock (the
    SITL's simulated time, ``speedup`` times the wall clock) within ``window_s`` either
    side of a fix dates the clock, and so the fix. A fix read late (the observer's thread
    waiting for the GIL) is then not moved in time, which at 12 m/s of closing speed would
    invent or hide decimetres.
    """
    received = np.asarray(received_s, dtype=float)
    on_clock = np.asarray(vehicle_s, dtype=float) / speedup
    offset = received - on_clock
    lo = np.searchsorted(received, received - window_s)
    hi = np.searchsorted(received, received + window_s, side="right")
    return on_clock + np.array([offset[a:b].min() for a, b in zip(lo, hi, strict=True)])


def spawn_frame_m(ned_m: np.ndarray, spawn_enu_m: np.ndarray) -> np.ndarray:
    """(N, 3) LOCAL_NED positions of one vehicle as (N, 3) ENU in its SITL host's frame, m.

    A vehicle's LOCAL_NED origin is its spawn point (``spawn_enu_m`` in the host's
    frame: ``swarm_cli.sitl.grid`` for a host without ``--scenario``). As
    ``tests/test_multihost.py``'s ``mission_frame_m`` for a host whose home is the
    mission's: the vehicles of one host are compared, so one frame is all it takes.
    """
    ned = np.asarray(ned_m, dtype=float).reshape(-1, 3)
    return np.asarray(spawn_enu_m, dtype=float) + ned[:, [1, 0, 2]] * (1.0, 1.0, -1.0)


def closest_pair(
    tracks: Sequence[Track], t0_s: float, t1_s: float, *, step_s: float = 0.01
) -> Approach:
    """The two tracks that came closest within wall times [t0_s, t1_s], every pair at once.

    As ``tests/test_multihost.py``'s ``closest_approaches``: all tracks are
    interpolated linearly onto one grid of ``step_s``; each must cover the window.
    """
    grid_s = np.arange(t0_s, t1_s, step_s)
    assert grid_s.size > 1, "an empty window"
    pos = np.empty((len(tracks), grid_s.size, 3))
    max_gap = 0.0
    for i, tr in enumerate(tracks):
        assert np.all(np.diff(tr.wall_s) > 0), (tr.sysid, "fixes out of order")
        inside = tr.wall_s[(tr.wall_s >= t0_s - MAX_GAP_S) & (tr.wall_s <= t1_s + MAX_GAP_S)]
        assert inside.size > 1, (tr.sysid, "no fixes in the window")
        assert inside[0] <= t0_s, (tr.sysid, "fixes begin after the window")
        assert inside[-1] >= grid_s[-1], (tr.sysid, "fixes end before the window")
        max_gap = max(max_gap, float(np.diff(inside).max()))
        for k in range(3):
            pos[i, :, k] = np.interp(grid_s, tr.wall_s, tr.pos_m[:, k])
    best = (np.inf, 0, 0, 0)
    iu, ju = np.triu_indices(len(tracks), 1)
    for start in range(0, grid_s.size, 500):  # chunks: 1225 pairs x 500 instants at a time
        p = pos[:, start : start + 500]
        d = np.linalg.norm(p[iu] - p[ju], axis=2)
        k = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[k] < best[0]:
            best = (float(d[k]), int(iu[k[0]]), int(ju[k[0]]), start + int(k[1]))
    dist, i, j, k = best
    speeds = tuple(
        float(np.linalg.norm([np.interp(grid_s[k], t.wall_s, t.vel_mps[:, c]) for c in range(3)]))
        for t in (tracks[i], tracks[j])
    )
    return Approach(
        dist,
        float(grid_s[k]),
        tracks[i].sysid,
        tracks[j].sysid,
        speeds,
        max_gap,  # type: ignore[arg-type]
    )


# -- holding a process below its need --------------------------------------------------------


def cgroup_unavailable() -> str | None:
    """Why a CPU quota cannot be set here (None: it can)."""
    if os.geteuid() != 0:
        return "not root: a cgroup CPU quota needs root"
    if not (CGROUP_CPU / "cpu.cfs_quota_us").exists():
        return f"no cgroup v1 cpu controller at {CGROUP_CPU}"
    return None


def own_cpu_cgroup() -> Path:
    """This process's group of the cgroup v1 ``cpu`` controller (its directory)."""
    for line in Path("/proc/self/cgroup").read_text().splitlines():
        _, controllers, where = line.split(":", 2)
        if "cpu" in controllers.split(","):
            return CGROUP_CPU / where.lstrip("/")
    return CGROUP_CPU


class CpuQuota:
    """A cgroup v1 ``cpu`` child holding its processes to ``cores`` of a core (CFS quota).

    ``join_preexec`` is a Popen ``preexec_fn`` that puts the child in the group before
    it execs (so it is held from its first instruction). ``close`` moves whatever is
    still in the group back to the root and removes the directory.
    """

    def __init__(self, cores: float, name: str | None = None) -> None:
        why = cgroup_unavailable()
        if why is not None:
            raise RuntimeError(why)
        self.cores = cores
        self.home = own_cpu_cgroup()
        """The group this process is in: where what is left goes back to."""
        self.path = self.home / (name or f"swarm-starved-{os.getpid()}-{time.monotonic_ns()}")
        self.path.mkdir()
        try:
            (self.path / "cpu.cfs_period_us").write_text(str(CFS_PERIOD_US))
            quota = max(1000, round(cores * CFS_PERIOD_US))
            (self.path / "cpu.cfs_quota_us").write_text(str(quota))
        except BaseException:
            self.path.rmdir()
            raise

    def join_preexec(self) -> None:
        """In the child, before exec: join this group."""
        with open(self.path / "cgroup.procs", "w") as f:
            f.write(str(os.getpid()))

    def stat(self) -> dict[str, int]:
        """The group's cpu.stat: nr_periods, nr_throttled, throttled_time (ns)."""
        lines = (self.path / "cpu.stat").read_text().split("\n")
        return {k: int(v) for k, v in (line.split() for line in lines if line.strip())}

    def close(self) -> None:
        """Every process left in the group back to the root's; the group removed."""
        if not self.path.exists():
            return
        deadline = time.monotonic() + 10.0
        while True:
            left = (self.path / "cgroup.procs").read_text().split()
            for pid in left:
                with contextlib.suppress(OSError):  # gone in between
                    (self.home / "cgroup.procs").write_text(pid)
            try:
                self.path.rmdir()
                return
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def __enter__(self) -> CpuQuota:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextlib.contextmanager
def busy_loops(count: int, *, cpus: set[int] | None = None, max_s: float = 900.0) -> Iterator:
    """``count`` spinning Python children (``while True: pass``, each ending itself after
    ``max_s``), pinned to ``cpus`` when given; ended by pid on the way out."""
    code = f"import time\nt = time.monotonic() + {max_s}\nwhile time.monotonic() < t: pass"
    procs: list[subprocess.Popen] = []
    try:
        for _ in range(count):
            p = subprocess.Popen([sys.executable, "-c", code])
            procs.append(p)
            if cpus:
                os.sched_setaffinity(p.pid, cpus)
        yield procs
    finally:
        for p in procs:
            stop_process(p, grace_s=5.0)


def cpu_seconds(pid: int) -> float:
    """utime + stime of process ``pid`` so far, s (its threads included)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


# -- one flight ------------------------------------------------------------------------------


@dataclass
class Flight:
    """What one flight showed: from the simulator's truth and from the ground station."""

    count: int
    closest: Approach | None = None
    """The closest pair over the whole flight (the observer's truth)."""
    state: str = ""
    """The mission's end state and reason, as ``swarm gcs`` printed it."""
    returncode: int | None = None
    wall_s: float = 0.0
    """From the ground station's start to its exit, s."""
    gcs_cpu_s: float = 0.0
    """The ground station's CPU over its life (utime + stime), s."""
    flight_wall_s: float = 0.0
    """From every vehicle airborne to the ground station's exit, s."""
    gcs_cpu_flight_s: float = 0.0
    """Its CPU over that stretch, s."""
    failsafe: dict[int, str] = field(default_factory=dict)
    """sysid -> the GCS failsafe it fell into (STATUSTEXT)."""
    left_guided: dict[int, int] = field(default_factory=dict)
    """sysid -> the mode it left GUIDED for while the ground station flew it (-1 disarmed)."""
    events: list[tuple[float, int, str]] = field(default_factory=list)
    """The log's events: (mission s, level, text)."""
    loop: list[dict] = field(default_factory=list)
    """The loop's figures of each health window (the log's /swarm/metrics ``loop``)."""
    view: dict[str, float] = field(default_factory=dict)
    """The ground station's own view (see :func:`read_log`)."""
    throttled: dict[str, int] = field(default_factory=dict)
    """The cgroup's cpu.stat at the end (empty without a quota)."""
    load: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """os.getloadavg() at the end."""
    log: str = ""
    """The ground station's output (stdout and stderr)."""

    @property
    def need_cores(self) -> float:
        """Its CPU over the flight as a fraction of a core."""
        return self.gcs_cpu_flight_s / self.flight_wall_s if self.flight_wall_s else 0.0

    @property
    def min_rate_ratio(self) -> float | None:
        ratios = [x["command_rate_ratio"] for x in self.loop if "command_rate_ratio" in x]
        return min(ratios) if ratios else None

    def warnings(self, pattern: str) -> list[str]:
        """The WARNING (or worse) events whose text matches ``pattern``."""
        return [t for _, level, t in self.events if level >= 3 and re.search(pattern, t)]

    @property
    def governor_brakes(self) -> int:
        return len(self.warnings("the speed governor brakes the swarm"))

    @property
    def not_keeping_up(self) -> int:
        return len(self.warnings("the ground station is not keeping up"))

    @property
    def lost(self) -> set[int]:
        """The vehicles the ground station marked lost at some point (its events' "vehicle N
        left the mission (lost)")."""
        found = (re.match(r"vehicle (\d+) left the mission \(lost\)", t) for _, _, t in self.events)
        return {int(m.group(1)) for m in found if m}

    @property
    def degraded(self) -> bool:
        """The ground station said it fell behind: a WARNING of the loop's health
        (``gcs.mission.health``: not keeping up, or the governor's brake)."""
        return self.governor_brakes > 0 or self.not_keeping_up > 0

    @property
    def throttled_share(self) -> float | None:
        """The quota's periods in which the group was throttled, over all (None: no quota)."""
        periods = self.throttled.get("nr_periods", 0)
        return self.throttled.get("nr_throttled", 0) / periods if periods else None


def read_log(path: Path) -> tuple[list[tuple[float, int, str]], list[dict], dict[str, float]]:
    """The events, the loop figures and the ground station's own view of a run.mcap:
    ``believed_min_separation_m`` (the least ``min_separation_m`` it logged, from the
    positions it had) and ``final_distance_to_goal_m`` (its last record's)."""
    import orjson
    from mcap.reader import make_reader

    from flightlog.recorder import TOPIC_EVENTS, TOPIC_METRICS, TOPIC_MISSION

    events: list[tuple[float, int, str]] = []
    loop: list[dict] = []
    view: dict[str, float] = {}
    start_ns = None
    with path.open("rb") as f:
        topics = [TOPIC_EVENTS, TOPIC_METRICS, TOPIC_MISSION]
        for _, channel, message in make_reader(f).iter_messages(topics=topics):
            if channel.topic == TOPIC_MISSION:
                start_ns = message.log_time if start_ns is None else start_ns
                continue
            doc = orjson.loads(message.data)
            if channel.topic == TOPIC_EVENTS:
                t = (message.log_time - (start_ns or message.log_time)) / 1e9
                events.append((t, int(doc.get("level", 0)), str(doc.get("message", ""))))
            else:
                if "loop" in doc:
                    loop.append(dict(doc["loop"], t_s=doc.get("t_s")))
                if doc.get("min_separation_m") is not None:
                    view["believed_min_separation_m"] = min(
                        view.get("believed_min_separation_m", np.inf), doc["min_separation_m"]
                    )
                if doc.get("distance_to_goal_m") is not None:
                    view["final_distance_to_goal_m"] = float(doc["distance_to_goal_m"])
    return events, loop, view


SCENARIO = """\
# Written by tests/truth.py: {count} vehicles of `swarm sitl --count {count}` on its {spacing} m
# grid (closer than the lattice's delta of 9.36 m: the swarm spreads as it flies), the
# lattice law a new mission flies by default, norm saturation (6 m/s outer loop, 15 m/s in
# all), a 30 m communication range (benchmarks/bench_large_live.py's), a goal {reach:g} m
# east of the grid's centre. The mission ends on arrival (on_arrival hold).
name = "starved{count}"
description = "{count} vehicles from a {spacing} m grid, lattice law, to a goal {reach:g} m east."

[run]
duration_s = 120.0
dt_s = 0.05

[potential]
a = 0.03
b = 1.0
c = {c:g}
law = "lattice"

[gains]
k_x_max = 1.0
k_y_max = 1.0
k_z = 1.0
variable = true
k_max = 3.0

[saturation]
mode = "norm"
outer_max_mps = 6.0
total_max_mps = 15.0

[sensing]
comm_range_m = 30.0

[goal]
position_enu_m = {goal}

[agents]
positions_enu_m = {positions}
"""
REACH_M = 40.0
"""How far east of the grid's centre the goal is, m."""
C = 25.0
"""The potential's c (the paper's): delta = sqrt(c ln(b / a)) = 9.36 m."""


def write_scenario(path: Path, count: int, spacing_m: float = 6.0) -> Path:
    """The scenario file :func:`fly` flies (see :data:`SCENARIO`), checked by the loader."""
    from scenarios import load_scenario

    spawn = grid(count, spacing_m)
    spawn[:, 2] = 10.0
    positions = "[" + ", ".join(f"[{x:g}, {y:g}, {z:g}]" for x, y, z in spawn) + "]"
    centre = spawn.mean(axis=0)
    goal = f"[{centre[0] + REACH_M:g}, {centre[1]:g}, 10.0]"
    text = SCENARIO.format(
        count=count, spacing=f"{spacing_m:g}", positions=positions, goal=goal, reach=REACH_M, c=C
    )
    path.write_text(text)
    load_scenario(path)
    return path


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO), MAVLINK20="1")


def fly(
    count: int,
    out_dir: Path,
    *,
    scenario: str | None = None,
    latency_s: float = 0.1,
    loss: float = 0.2,
    speedup: float = 1.0,
    spacing_m: float = 6.0,
    quota_cores: float | None = None,
    busy: int = 0,
    gcs_timeout_s: float = 240.0,
    seed: int = 0,
) -> Flight:
    """``swarm sitl --count COUNT`` (a ``spacing_m`` grid) and ``swarm gcs --scenario
    SCENARIO --count COUNT --latency --loss --out OUT_DIR`` flown to their end, the
    observer on the SITL's ``--out``; the scenario is :func:`write_scenario`'s unless given.

    ``quota_cores``: the ground station in a cgroup with that CPU quota (from its exec
    on); ``busy``: that many spinning processes pinned with it to one CPU instead (no
    root needed). The SITL is never held.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    if scenario is None:
        scenario = str(write_scenario(out_dir / "scenario.toml", count, spacing_m))
    base = free_udp_block(count)
    flight = Flight(count)
    obs = Observer()
    sitl_log = (out_dir / "sitl.log").open("w")
    gcs_log = (out_dir / "gcs.log").open("w")
    procs: list[subprocess.Popen] = []
    quota = CpuQuota(quota_cores) if quota_cores is not None else None
    stack = contextlib.ExitStack()
    try:
        sitl = subprocess.Popen(
            [
                *(sys.executable, "-m", "swarm_cli", "sitl", "--count", str(count)),
                *("--base-port", str(base), "--spacing-m", str(spacing_m), "--settle-s", "1"),
                *("--speedup", str(speedup), "--duration", str(gcs_timeout_s + 120)),
                *("--out", obs.url),
            ],
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=sitl_log,
        )
        procs.append(sitl)
        cpus = None
        if busy:
            cpus = {max(os.sched_getaffinity(0))}
            stack.enter_context(busy_loops(busy, cpus=cpus))
        started = time.monotonic()
        gcs = subprocess.Popen(
            [
                *(sys.executable, "-m", "swarm_cli", "gcs", "--scenario", scenario),
                *("--vehicle", f"udpout:127.0.0.1:{base}-{base + count - 1}"),
                *("--count", str(count), "--latency", str(latency_s), "--loss", str(loss)),
                *("--seed", str(seed), "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"),
                *("--out", str(out_dir), "--timeout", str(gcs_timeout_s)),
            ],
            env=_env(),
            stdout=gcs_log,
            stderr=subprocess.STDOUT,
            preexec_fn=None if quota is None else quota.join_preexec,
        )
        procs.append(gcs)
        if cpus:
            os.sched_setaffinity(gcs.pid, cpus)
        airborne_s, cpu_airborne = None, 0.0
        deadline = started + gcs_timeout_s + 60
        while gcs.poll() is None and time.monotonic() < deadline:
            if airborne_s is None and obs.airborne(count):
                airborne_s = time.monotonic()
                with contextlib.suppress(OSError):
                    cpu_airborne = cpu_seconds(gcs.pid)
            with contextlib.suppress(OSError):
                flight.gcs_cpu_s = cpu_seconds(gcs.pid)
            time.sleep(0.05)
        if gcs.poll() is None:
            stop_process(gcs, grace_s=15.0)  # past its own timeout: hung
        ended_s = time.monotonic()
        flight.returncode = gcs.returncode
        flight.wall_s = ended_s - started
        if airborne_s is not None:
            flight.flight_wall_s = ended_s - airborne_s
            flight.gcs_cpu_flight_s = flight.gcs_cpu_s - cpu_airborne
        if quota is not None:
            flight.throttled = quota.stat()
        flight.failsafe = obs.failsafes()
        if airborne_s is not None:
            flight.left_guided = obs.left_guided(airborne_s, ended_s)
        tracks = obs.tracks(speedup, spacing_m)
        if len(tracks) == count:
            first = max(float(t.wall_s[0]) for t in tracks)
            last = min(float(t.wall_s[-1]) for t in tracks)
            flight.closest = closest_pair(tracks, first, min(last, ended_s))
        np.savez(
            out_dir / "tracks.npz",
            **{f"{t.sysid}_{k}": getattr(t, k) for t in tracks for k in ("wall_s", "pos_m")},
        )
    finally:
        stack.close()
        for p in reversed(procs):
            stop_process(p, grace_s=15.0)
        obs.close()
        sitl_log.close()
        gcs_log.close()
        if quota is not None:
            quota.close()
    flight.load = os.getloadavg()
    flight.log = (out_dir / "gcs.log").read_text(errors="replace")
    found = re.findall(r"^mission \S+: (.*)$", flight.log, flags=re.M)
    flight.state = found[-1] if found else f"no end line (exit {flight.returncode})"
    run = out_dir / "run.mcap"
    if run.exists():
        flight.events, flight.loop, flight.view = read_log(run)
    return flight
