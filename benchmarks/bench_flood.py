"""Floods beside a flight: does the control loop keep its period while clients misbehave?

A ``swarm sitl`` host of ``--count`` vehicles (30) and a ``swarm gcs --api``
service, each its own process, on loopback; this process starts a mission by
REST (norm-clipped to 5 m/s, 25 m range, 150 m east) and, once it flies, runs
one flood for ``--seconds``:

- ``none``: nothing (the baseline);
- ``bodies``: three client threads posting 50 MB JSON bodies to /missions
  without a token, one after the other, bounded in count and time;
- ``streams``: 200 /console/live streams with the token, held open and read,
  from 25 loopback source addresses (8 each, the default per-client cap), with
  ``SWARM_API_MAX_STREAMS`` raised to 256 so that all 200 are served;
- ``streams-default``: the same 200 with the default caps (64 in all), then 20
  more from an address that already holds 8: what is refused, with which status.

Meanwhile /healthz is asked every 0.2 s. After the mission ends, its MCAP log
(the complete record: every HEALTH_WINDOW_S window's ``loop`` figures ride in
/swarm/metrics) gives, over the windows of the flood and over the flight:
overruns (max, total), the command rate ratio (min), the p99 latency (max).
``--repo`` runs the service of another checkout (the "before" of
docs/flood.md). Every process is ended by pid in a ``finally``; all traffic is
to 127.0.0.0/8. Results go to benchmarks/results/bench_flood-<label>.json.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import selectors
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from _common import REPO, free_tcp_port, write_json

TOKEN = "bench-flood-token-0123456789abcdef"
BODY_BYTES = 50_000_000
"""A flood body: 50 MB of valid JSON (a mission with a huge vehicles list)."""
BODY_CLIENTS = 3
STREAMS = 200
STREAM_SOURCES = 25
"""Loopback source addresses the streams come from (127.0.0.2 ...): 8 each."""
GOAL_EAST_M = 150.0
CASES = ("none", "bodies", "streams", "streams-default")


# ------------------------------------------------------------------ the stack


@dataclass
class Stack:
    """A SITL host and a ``swarm gcs --api`` service of checkout ``repo``, on loopback."""

    port: int
    count: int
    data_dir: Path
    procs: list[subprocess.Popen] = field(default_factory=list)
    logs: list[Any] = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def service_pid(self) -> int:
        return self.procs[-1].pid


def _free_udp_block(count: int) -> int:
    from swarm_cli.ports import free_udp_block

    return free_udp_block(count, start=33000 if count < 100 else 40000, stop=60000)


@contextlib.contextmanager
def stack(
    count: int,
    *,
    repo: Path = REPO,
    speedup: float = 1.0,
    env: dict[str, str] | None = None,
    base: int | None = None,
    duration_s: float = 900.0,
) -> Iterator[Stack]:
    """SITL + service up, every vehicle ready on the API; both ended by pid on the way out.

    ``env``: more environment for the service (the stream caps). ``base``: the first UDP
    port (default: a free block).
    """
    import httpx

    base = _free_udp_block(count) if base is None else base
    port = free_tcp_port()
    data = Path(tempfile.mkdtemp(prefix="bench_flood_"))
    child_env = dict(os.environ, PYTHONPATH=str(repo), MAVLINK20="1")
    child_env.pop("SWARM_API_TOKEN", None)
    s = Stack(port=port, count=count, data_dir=data)
    try:
        for name, args, extra in (
            (
                "sitl",
                [
                    *("sitl", "--count", str(count), "--base-port", str(base)),
                    *("--settle-s", "1", "--speedup", f"{speedup:g}"),
                    *("--duration", f"{duration_s:g}"),
                ],
                {},
            ),
            (
                "gcs",
                [
                    *("gcs", "--api", f"127.0.0.1:{port}"),
                    *("--vehicle", f"udpout:127.0.0.1:{base}-{base + count - 1}"),
                    *(
                        "--data-dir",
                        str(data),
                        "--zenoh-listen",
                        f"tcp/127.0.0.1:{free_tcp_port()}",
                    ),
                ],
                {"SWARM_API_TOKEN": TOKEN, **(env or {})},
            ),
        ):
            log = (data / f"{name}.log").open("wb")
            s.logs.append(log)
            s.procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "swarm_cli", *args],
                    env=dict(child_env, **extra),
                    cwd=str(repo),
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                )
            )
        with httpx.Client(base_url=s.url, headers=auth(), timeout=10) as c:

            def ready() -> bool:
                for p in s.procs:
                    if p.poll() is not None:
                        raise RuntimeError(f"a child exited early: see {data}/*.log")
                try:
                    return sum(v["ready"] for v in c.get("/vehicles").json()) == count
                except (httpx.HTTPError, ValueError, TypeError):
                    return False

            poll(ready, 120.0, f"{count} ready vehicles on the API", step_s=0.5)
        yield s
    finally:
        for p in reversed(s.procs):
            end(p)
        for log in s.logs:
            log.close()


def end(proc: subprocess.Popen, grace_s: float = 15.0) -> None:
    """SIGTERM by pid, SIGKILL after ``grace_s``."""
    from swarm_cli.process import stop_process

    stop_process(proc, grace_s=grace_s)


def auth() -> dict[str, str]:
    return {"Authorization": f"Bearer {TOKEN}"}


def poll(probe: Callable[[], object], timeout_s: float, what: str, step_s: float = 0.1) -> Any:
    """``probe()``'s first truthy value; RuntimeError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = probe()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise RuntimeError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(step_s)


# ------------------------------------------------------------------ the mission


def mission_request(east_m: float = GOAL_EAST_M) -> dict:
    """A goal east of home, the case II law clipped to 5 m/s over 25 m (what large live
    swarms fly); only fields the service took before today's work too."""
    return {
        "goal": {"north_m": 0.0, "east_m": east_m, "alt_m": 10.0},
        "params": {
            "saturation": {"mode": "norm", "outer_max_mps": 6.0, "total_max_mps": 5.0},
            "sensing": {"comm_range_m": 25.0},
        },
        "on_arrival": "hold",
        "altitude_m": 10.0,
        "name": "flood",
    }


def start_mission(client, body: dict | None = None, *, timeout_s: float = 120.0) -> str:
    """POST /missions; returns its id once it flies with a mission clock."""
    r = client.post("/missions", json=body or mission_request())
    if r.status_code != 202:
        raise RuntimeError(f"POST /missions: {r.status_code} {r.text}")
    mission_id = r.json()["id"]

    def flying() -> bool:
        m = client.get(f"/missions/{mission_id}").json()
        if m["state"] in ("done", "aborted", "failed", "interrupted"):
            raise RuntimeError(f"the mission ended before it flew: {m['state']} {m['reason']}")
        return m["state"] == "flying" and (m["progress"].get("t_s") or 0) > 2.0

    poll(flying, timeout_s, "the mission flying", step_s=0.2)
    return mission_id


def mission_clock(client, mission_id: str) -> float:
    return float(client.get(f"/missions/{mission_id}").json()["progress"]["t_s"] or 0.0)


def mission_end(client, mission_id: str, timeout_s: float) -> dict:
    """The mission's final row; aborted (and so not arrived) after ``timeout_s``."""
    ends = ("done", "aborted", "failed", "interrupted")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = client.get(f"/missions/{mission_id}").json()
        if m["state"] in ends:
            return m
        time.sleep(0.5)
    client.post(f"/missions/{mission_id}/abort")
    return poll(
        lambda: (m := client.get(f"/missions/{mission_id}").json())["state"] in ends and m,
        60.0,
        "the aborted mission's end",
        step_s=0.5,
    )


def loop_windows(log_path: Path | str) -> list[dict]:
    """Every HEALTH_WINDOW_S window of a mission's log, in order, each its ``loop`` figures
    and ``t_s``, the mission time at which it was judged.

    The loop figures ride in every /swarm/metrics record, the last window's until the next
    one is judged: a window is a record whose figures differ from the one before (two
    windows with the same figures to the microsecond of p99 would be one).
    """
    import orjson
    from mcap.reader import make_reader

    from flightlog.recorder import TOPIC_METRICS

    windows: list[dict] = []
    last = None
    with Path(log_path).open("rb") as f:
        for _, _, message in make_reader(f).iter_messages(
            topics=[TOPIC_METRICS], log_time_order=True
        ):
            record = orjson.loads(message.data)
            loop = record.get("loop")
            if loop is not None and loop != last:
                windows.append({"t_s": record["t_s"], **loop})
                last = loop
    return windows


def summary(windows: list[dict]) -> dict[str, Any]:
    """Overruns (max, total), command rate ratio (min) and p99 (max) over ``windows``."""
    p99 = [w["latency_p99_ms"] for w in windows if w.get("latency_p99_ms") is not None]
    return {
        "windows": len(windows),
        "overruns_max": max((w["overruns"] for w in windows), default=0),
        "overruns_total": sum(w["overruns"] for w in windows),
        "windows_with_overruns": sum(w["overruns"] > 0 for w in windows),
        "rate_ratio_min": min((w["command_rate_ratio"] for w in windows), default=None),
        "p99_ms_max": max(p99, default=None),
    }


# ------------------------------------------------------------------ the floods


def flood_body(size: int = BODY_BYTES) -> bytes:
    """``size`` bytes of a valid mission-shaped JSON document: the parser's worst case is
    a document it must read whole, and this one it must also build (a huge list)."""
    head = b'{"goal":{"north_m":0,"east_m":10,"alt_m":10},"vehicles":['
    tail = b"1]}"
    n = (size - len(head) - len(tail)) // 2
    body = head + b"1," * n + tail
    return body + b" " * (size - len(body))


@dataclass
class BodyFlood:
    """``clients`` threads, each posting ``body`` to /missions without a token, one request
    after the other, until ``stop_at`` or ``max_requests`` each.

    Each request sends its headers, then the body in 1 MiB pieces while watching for an
    answer: ``sent_before_answer`` says how much of the body the client had pushed when
    the server answered (a server that reads the whole body first sees it all).
    """

    port: int
    body: bytes
    clients: int = BODY_CLIENTS
    max_requests: int = 200
    results: list[dict] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _threads: list[threading.Thread] = field(default_factory=list)

    def start(self, stop_at: float) -> None:
        for k in range(self.clients):
            t = threading.Thread(target=self._run, args=(stop_at,), name=f"body-{k}", daemon=True)
            t.start()
            self._threads.append(t)

    def join(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for t in self._threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))

    def _run(self, stop_at: float) -> None:
        for _ in range(self.max_requests):
            if time.monotonic() >= stop_at:
                return
            result = post_unauthenticated(self.port, self.body, deadline=stop_at + 60.0)
            with self._lock:
                self.results.append(result)

    def report(self) -> dict[str, Any]:
        statuses: dict[str, int] = {}
        for r in self.results:
            statuses[str(r["status"])] = statuses.get(str(r["status"]), 0) + 1
        done = [r for r in self.results if r["status"] is not None]
        return {
            "requests": len(self.results),
            "statuses": statuses,
            "sent_before_answer_max_mb": round(max((r["sent"] for r in done), default=0) / 1e6, 2),
            "answer_s_max": round(max((r["answer_s"] for r in done), default=0.0), 3),
        }


def post_unauthenticated(
    port: int, body: bytes, *, deadline: float, chunk: int = 2**20, headers_only: bool = False
) -> dict:
    """One POST /missions of ``body`` without a token over a raw socket: the status, the
    body bytes sent when the answer came, seconds to the answer. ``headers_only``: send
    no body at all and wait for the answer (a server that waits for the body never answers
    before ``deadline``)."""
    t0 = time.monotonic()
    head = (
        f"POST /missions HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
        f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n"
    ).encode()
    sent = 0
    reply = b""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(head)
        s.setblocking(False)
        view = memoryview(body)
        sel = selectors.DefaultSelector()
        sel.register(s, selectors.EVENT_READ | (0 if headers_only else selectors.EVENT_WRITE))
        try:
            while time.monotonic() < deadline:
                for _key, events in sel.select(timeout=0.5):
                    if events & selectors.EVENT_READ:
                        try:
                            data = s.recv(65536)
                        except (BlockingIOError, InterruptedError):
                            continue
                        except OSError:
                            data = b""
                        reply += data
                        if not data or b"\r\n" in reply:
                            return _answered(reply, sent, t0)
                    if events & selectors.EVENT_WRITE:
                        try:
                            sent += s.send(view[sent : sent + chunk])
                        except (BlockingIOError, InterruptedError):
                            continue
                        except OSError:  # reset: the server closed; its answer may be queued
                            sel.modify(s, selectors.EVENT_READ)
                        if sent >= len(body):
                            sel.modify(s, selectors.EVENT_READ)
        finally:
            sel.close()
    return {"status": None, "sent": sent, "answer_s": time.monotonic() - t0}


def _answered(reply: bytes, sent: int, t0: float) -> dict:
    line = reply.split(b"\r\n", 1)[0].split()
    status = int(line[1]) if len(line) >= 2 and line[1].isdigit() else "closed"
    return {"status": status, "sent": sent, "answer_s": time.monotonic() - t0}


@dataclass
class StreamFlood:
    """``n`` /console/live streams with the token, from ``sources`` loopback addresses
    (127.0.0.2 ... in turn, ``n / sources`` each), held open and read by one thread.

    ``statuses`` counts the answers: 200 for a stream held, 429 / 503 for one refused.
    """

    port: int
    n: int = STREAMS
    sources: int = STREAM_SOURCES
    statuses: dict[str, int] = field(default_factory=dict)
    bytes_read: int = 0
    _socks: list[socket.socket] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _reader: threading.Thread | None = None

    def open(self, *, first_source: int = 2, count: int | None = None) -> None:
        per = max(1, -(-self.n // self.sources))
        for k in range(self.n if count is None else count):
            address = f"127.0.0.{first_source + k // per}"
            status, s = open_stream(self.port, address)
            self.statuses[str(status)] = self.statuses.get(str(status), 0) + 1
            if s is not None:
                self._socks.append(s)

    @property
    def held(self) -> int:
        return len(self._socks)

    def start_reading(self) -> None:
        self._reader = threading.Thread(target=self._read, name="streams", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        sel = selectors.DefaultSelector()
        for s in self._socks:
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(timeout=0.2):
                    try:
                        data = key.fileobj.recv(1 << 18)  # type: ignore[union-attr]
                    except (BlockingIOError, InterruptedError):
                        continue
                    except OSError:
                        data = b""
                    if not data:
                        sel.unregister(key.fileobj)
                    self.bytes_read += len(data)
        finally:
            sel.close()

    def close(self) -> None:
        self._stop.set()
        if self._reader is not None:
            self._reader.join(timeout=5)
        for s in self._socks:
            with contextlib.suppress(OSError):
                s.close()
        self._socks.clear()


def open_stream(port: int, source: str, *, timeout_s: float = 10.0):
    """GET /console/live from ``source``; (status, the socket if 200 else None)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.settimeout(timeout_s)
        s.bind((source, 0))
        s.connect(("127.0.0.1", port))
        s.sendall(
            (
                f"GET /console/live?rate_hz=10 HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
                f"Authorization: Bearer {TOKEN}\r\nAccept: text/event-stream\r\n\r\n"
            ).encode()
        )
        reply = b""
        while b"\r\n\r\n" not in reply and len(reply) < 65536:
            data = s.recv(4096)
            if not data:
                break
            reply += data
        line = reply.split(b"\r\n", 1)[0].split()
        status = int(line[1]) if len(line) >= 2 and line[1].isdigit() else "closed"
    except OSError as e:
        s.close()
        return f"error:{type(e).__name__}", None
    if status != 200:
        s.close()
        return status, None
    return status, s


class HealthProbe:
    """GET /healthz every ``period_s`` on a thread; the latencies, s."""

    def __init__(self, url: str, period_s: float = 0.2) -> None:
        self.url, self.period_s = url, period_s
        self.latency_s: list[float] = []
        self.failures = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="healthz", daemon=True)

    def __enter__(self) -> HealthProbe:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=40)

    def _run(self) -> None:
        import httpx

        with httpx.Client(base_url=self.url, timeout=30) as c:
            while not self._stop.is_set():
                t0 = time.monotonic()
                try:
                    c.get("/healthz")
                except httpx.HTTPError:
                    self.failures += 1
                self.latency_s.append(time.monotonic() - t0)
                self._stop.wait(max(0.0, self.period_s - (time.monotonic() - t0)))


# ------------------------------------------------------------------ one case


def stream_env(case: str) -> dict[str, str]:
    """The service's environment for ``case``: room for all 200 streams for ``streams``."""
    return {"SWARM_API_MAX_STREAMS": "256"} if case == "streams" else {}


def run_case(
    case: str,
    *,
    count: int,
    seconds: float,
    repo: Path,
    speedup: float,
    on_flood: Callable[[Stack], None] | None = None,
    renice_web: int = 0,
) -> dict[str, Any]:
    """One flight with one flood; ``on_flood(stack)`` runs once the flood is under way
    (a profile of the service)."""
    import httpx

    body = flood_body() if case == "bodies" else b""
    load_before = os.getloadavg()[0]
    with (
        stack(count, repo=repo, speedup=speedup, env=stream_env(case)) as s,
        httpx.Client(base_url=s.url, headers=auth(), timeout=30) as c,
    ):
        if renice_web:
            # The service's main thread serves the API (uvicorn); on Linux this PID's
            # priority is that thread's alone: the flight loop's thread keeps nice 0.
            os.setpriority(os.PRIO_PROCESS, s.service_pid, renice_web)
        mission_id = start_mission(c)
        flood: dict[str, Any] = {}
        streams = StreamFlood(s.port)
        with HealthProbe(s.url) as health:
            t0 = mission_clock(c, mission_id)
            stop_at = time.monotonic() + seconds
            try:
                if case == "bodies":
                    bodies = BodyFlood(s.port, body)
                    bodies.start(stop_at)
                elif case.startswith("streams"):
                    streams.open()
                    if case == "streams-default":
                        # 20 more from 127.0.0.2, which holds its 8 if any are held.
                        streams.open(first_source=2, count=20)
                    streams.start_reading()
                if on_flood is not None:
                    on_flood(s)
                while time.monotonic() < stop_at:
                    time.sleep(min(0.5, max(0.0, stop_at - time.monotonic())))
                if case == "bodies":
                    bodies.join(90.0)
                    flood = bodies.report()
                elif case.startswith("streams"):
                    flood = {"statuses": streams.statuses, "held": streams.held}
                    flood["read_mb"] = round(streams.bytes_read / 1e6, 1)
            finally:
                streams.close()
            t1 = mission_clock(c, mission_id)
            healthz = list(health.latency_s)
        final = mission_end(c, mission_id, timeout_s=150.0)
        log = s.data_dir / mission_id / "run.mcap"
        poll(log.exists, 30.0, "the mission log")
    windows = loop_windows(log)
    during = [w for w in windows if t0 < w["t_s"] <= t1 + 1.0]
    shutil.rmtree(s.data_dir, ignore_errors=True)
    return {
        "case": case,
        "flood_mission_s": [round(t0, 2), round(t1, 2)],
        "flood": flood,
        "during_flood": summary(during),
        "flight": summary(windows),
        "healthz_max_s": round(max(healthz, default=0.0), 3),
        "healthz_requests": len(healthz),
        "renice_web": renice_web,
        "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "state": final["state"],
        "arrived": bool(final["arrived"]),
        "reason": final["reason"],
        "windows": windows,
    }


@contextlib.contextmanager
def profiled(out: Path | None, seconds: float) -> Iterator[Callable[[Stack], None] | None]:
    """An ``on_flood`` that records the service with py-spy for ``seconds`` (raw folded
    stacks, every thread, idle frames left out) to ``out``; ended by pid on the way out."""
    if out is None:
        yield None
        return
    procs: list[subprocess.Popen] = []
    spy = Path(sys.executable).with_name("py-spy")

    def start(s: Stack) -> None:
        out.parent.mkdir(parents=True, exist_ok=True)
        procs.append(
            subprocess.Popen(
                [
                    *(str(spy), "record", "--nonblocking", "--threads", "-r", "100"),
                    *("-f", "raw", "-d", f"{seconds:g}", "-o", str(out)),
                    *("--pid", str(s.service_pid)),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )

    try:
        yield start
    finally:
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=seconds + 10)
            end(p, grace_s=5)


def print_row(label: str, r: dict[str, Any]) -> None:
    d, f = r["during_flood"], r["flight"]
    print(
        f"  {label:7} {r['case']:16} overruns/window max {d['overruns_max']:3} total "
        f"{d['overruns_total']:4} ({d['windows_with_overruns']}/{d['windows']} windows; "
        f"flight {f['overruns_total']})  rate min {d['rate_ratio_min']}  p99 max "
        f"{d['p99_ms_max']} ms  /healthz max {r['healthz_max_s']} s  arrived {r['arrived']} "
        f"({r['state']}: {r['reason'][:90]})  load {r['loadavg_1min']}  flood {r['flood']}",
        flush=True,
    )


def main() -> int:
    from _machine import machine, print_machine

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=30, help="vehicles (default 30)")
    ap.add_argument("--seconds", type=float, default=20.0, help="flood time (default 20)")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated: {CASES}")
    ap.add_argument("--speedup", type=float, default=1.0, help="SITL speed-up (default 1)")
    ap.add_argument("--repo", type=Path, default=REPO, help="the checkout whose service flies")
    ap.add_argument("--label", default="main", help="name of the checkout in the results")
    ap.add_argument("--json", help="default: benchmarks/results/bench_flood-LABEL.json")
    ap.add_argument(
        "--renice-web",
        type=int,
        default=0,
        metavar="N",
        help="an experiment: the service's API thread at nice N, its flight loop at 0",
    )
    ap.add_argument(
        "--profile",
        type=Path,
        metavar="DIR",
        help="py-spy the service over the flood: DIR/LABEL-CASE.txt (folded stacks)",
    )
    args = ap.parse_args()
    cases = [c for c in args.cases.split(",") if c]
    unknown = set(cases) - set(CASES)
    if unknown:
        ap.error(f"unknown cases {sorted(unknown)}: choose from {CASES}")
    print(f"Floods beside a {args.count}-vehicle flight ({args.label}: {args.repo})")
    print_machine()
    results = []
    for case in cases:
        out = None if args.profile is None else args.profile / f"{args.label}-{case}.txt"
        with profiled(out, min(args.seconds, 10.0)) as on_flood:
            r = run_case(
                case,
                count=args.count,
                seconds=args.seconds,
                repo=args.repo,
                speedup=args.speedup,
                on_flood=on_flood,
                renice_web=args.renice_web,
            )
        print_row(args.label, r)
        results.append(r)
    out = args.json or REPO / "benchmarks" / "results" / f"bench_flood-{args.label}.json"
    commit = subprocess.run(
        ["git", "-C", str(args.repo), "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
        check=False,
    ).stdout.strip()
    write_json(
        out,
        {"label": args.label, "repo": str(args.repo), "commit": commit, "cases": results}
        | {"machine": machine()},
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
