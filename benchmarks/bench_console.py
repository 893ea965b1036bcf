"""The web console under load: frame rate with 250 vehicles at 10 Hz, and its cost to the service.

A stand-in service (no links, no SITL: 250 vehicles flying a slow circle as a
lattice, one live mission with its goal, obstacles, commands and a 12 m
communication range) feeds the real ``create_app`` in a child process served
by uvicorn, so its CPU is the service's alone. Headless Chromium (Debian's,
loopback only) opens the console:

- frame rate: requestAnimationFrame draws per second, and the time per draw
  (``performance.now()`` around it, inside the page), over ``--seconds``;
- service CPU: the child's user + system CPU per second with 0, 1 and 3
  consoles connected, each reading /console/live at 10 Hz.

Run ``python benchmarks/bench_console.py`` (``--serve PORT`` is the child's
mode). Results go to benchmarks/results/bench_console.json.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from _common import REPO, free_tcp_port, stop, until, write_json
from _machine import machine, print_machine

TOKEN = "bench-console-token-0123456789"
RATE_HZ = 10.0


class FakeService:
    """What the console reads of a SwarmService, for ``n`` vehicles moving at ``rate_hz``.

    The mission topics go through a real LiveBus, written by the same
    ``SwarmTelemetry`` topic shapes (mission, metrics, commands, events).
    """

    def __init__(self, n: int = 250, *, rate_hz: float = RATE_HZ, spacing_m: float = 8.0) -> None:
        import numpy as np

        from flightlog.live import LiveBus
        from gcs.geofence import Geofence
        from swarm_mavlink.geo import Home

        self.n, self.rate_hz = n, rate_hz
        self.home = Home(47.397742, 8.545594, 488.0)
        self._fence = Geofence(radius_m=500.0, max_alt_m=120.0).to_fence().in_frame(self.home)
        self.live = LiveBus()
        self.on_snapshot: list = []
        side = math.ceil(math.sqrt(n))
        k = np.arange(n)
        self._offsets = np.stack(
            [(k % side - side / 2) * spacing_m, (k // side - side / 2) * spacing_m], axis=1
        )
        self._ids = list(range(1, n + 1))
        self._rows: list[dict] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self.mission_id = "m-bench"
        self._next_event_s = 0.0
        self._publish_mission()
        self._step(0.0)

    def fence_frame(self):
        """The service's fence in the mission frame, as the console draws it."""
        return self._fence

    def _publish_mission(self) -> None:
        import numpy as np

        from flightlog.recorder import TOPIC_EVENTS, TOPIC_MISSION

        t_ns = time.time_ns()
        mission = {
            "name": "bench",
            "ids": np.array(self._ids),
            "goal": {"position_enu_m": [200.0, 150.0, 20.0], "velocity_enu_mps": [0, 0, 0]},
            "params": {"sensing": {"comm_range_m": 12.0}},
            "obstacles": [
                {"shape": "sphere", "centre_enu_m": [120.0, 60.0, 20.0], "radius_m": 15.0},
                {"shape": "cylinder", "centre_en_m": [-80.0, 90.0], "radius_m": 6.0},
                {"shape": "box", "min_enu_m": [40.0, -140.0, 0.0], "max_enu_m": [90.0, -110.0, 30]},
            ],
        }
        self.live.publish(TOPIC_MISSION, "swarm.Mission", t_ns, mission, mission=self.mission_id)
        message = {"level": 2, "message": f"mission bench started with {self.n} vehicles"}
        self.live.publish(TOPIC_EVENTS, "foxglove.Log", t_ns, message, mission=self.mission_id)

    def _step(self, t_s: float) -> None:
        import numpy as np

        from flightlog.recorder import TOPIC_EVENTS, TOPIC_METRICS, topic_command

        angle = 0.05 * t_s
        centre = np.array([60.0 * math.cos(angle), 60.0 * math.sin(angle)])
        velocity = 3.0 * np.array([-math.sin(angle), math.cos(angle)])
        heading = math.degrees(math.atan2(velocity[0], velocity[1])) % 360
        pos = centre + self._offsets
        rows = []
        for i, vid in enumerate(self._ids):
            rows.append(
                {
                    "id": vid,
                    "sysid": vid,
                    "network": 0,
                    "link": "fake",
                    "mode": "GUIDED",
                    "armed": True,
                    "ready": True,
                    "lost": False,
                    "position_enu_m": [float(pos[i, 0]), float(pos[i, 1]), 20.0],
                    "lat_deg": None,
                    "lon_deg": None,
                    "alt_m": None,
                    "heading_deg": heading,
                    "velocity_enu_mps": [float(velocity[0]), float(velocity[1]), 0.0],
                    "battery_pct": 90,
                    "link_quality": 1.0,
                    "last_heard_s": 0.05,
                    "mission": self.mission_id,
                }
            )
        t_ns = time.time_ns()
        metrics = {"ids": np.array(self._ids), "centre_enu_m": [*centre, 20.0]}
        metrics["distance_to_goal_m"] = float(np.hypot(*(centre - [200.0, 150.0])))
        self.live.publish(TOPIC_METRICS, "swarm.Metrics", t_ns, metrics, mission=self.mission_id)
        cmd = np.array([*velocity, 0.0])
        for vid in self._ids:
            message = {"sysid": vid, "command_enu_mps": cmd}
            self.live.publish(
                topic_command(vid), "swarm.VelocityCommand", t_ns, message, mission=self.mission_id
            )
        if t_s >= self._next_event_s:  # an event naming two vehicles every 5 s
            self._next_event_s += 5.0
            k = int(t_s) % (self.n - 1)
            text = f"separation alarm: vehicles {k + 1} and {k + 2} are close"
            self.live.publish(
                TOPIC_EVENTS, "foxglove.Log", t_ns, {"level": 3, "message": text}, mission=None
            )
        with self._lock:
            self._rows = rows
        for callback in self.on_snapshot:
            callback()

    def _loop(self) -> None:
        t0 = time.monotonic()
        next_t = t0
        while not self._stop.is_set():
            self._step(time.monotonic() - t0)
            next_t += 1.0 / self.rate_hz
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="fake-fleet", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def vehicles(self) -> list[dict]:
        with self._lock:
            return list(self._rows)

    def missions(self, *, limit: int = 1000) -> list:
        from gcs.history import MissionRow

        now = time.time()
        row = MissionRow(
            id=self.mission_id,
            seq=1,
            state="flying",
            reason="",
            arrived=False,
            vehicles=self._ids,
            request={"name": "bench"},
            progress={"distance_to_goal_m": 150.0, "t_s": 10.0},
            log_path="",
            created_s=now,
            started_s=now,
            ended_s=None,
            updated_s=now,
        )
        return [row][:limit]


def serve(port: int, n: int) -> int:
    """The child: the fake service behind the real app, on uvicorn, until SIGTERM."""
    import uvicorn

    from api.app import create_app
    from api.settings import Settings

    service = FakeService(n)
    service.start()
    try:
        app = create_app(service, Settings(token=TOKEN), manage_service=False)  # type: ignore[arg-type]
        config = uvicorn.Config(
            app, host="127.0.0.1", port=port, log_level="warning", timeout_graceful_shutdown=1
        )
        uvicorn.Server(config).run()
    finally:
        service.stop()
    return 0


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (from /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def cpu_share(pid: int, seconds: float) -> float:
    """The process's CPU over the next ``seconds``, as a fraction of one core."""
    c0, t0 = cpu_s(pid), time.monotonic()
    time.sleep(seconds)
    return (cpu_s(pid) - c0) / (time.monotonic() - t0)


def open_console(context, url: str):
    """A page on the console, token entered, streaming; returns the page."""
    page = context.new_page()
    page.goto(url)
    page.fill("#token-input", TOKEN)
    page.click("#token-submit")
    page.wait_for_function("window.__console && window.__console.stream.frames > 5", timeout=30000)
    return page


def measure_page(page, seconds: float) -> dict:
    """rAF draws per second and the time per draw, read from the page."""
    before = page.evaluate("window.__console.stats()")
    frames0 = before["frames"]
    t0 = time.monotonic()
    time.sleep(seconds)
    after = page.evaluate("window.__console.stats()")
    elapsed = time.monotonic() - t0
    new = after["draws"] - before["draws"]
    ms = sorted(after["drawMs"][-new:]) if new else [0.0]

    def pct(q: float) -> float:
        return ms[min(len(ms) - 1, int(q * len(ms)))]

    return {
        "draws_per_s": new / elapsed,
        "frames_per_s": (after["frames"] - frames0) / elapsed,
        "draw_ms_p50": pct(0.5),
        "draw_ms_p99": pct(0.99),
        "draw_ms_max": ms[-1],
    }


def measure_panning(page, seconds: float) -> dict:
    """Draws per second and time per draw while the view pans on every animation frame
    (the most the page can be asked to draw: an operator dragging the map)."""
    got = page.evaluate(
        """(seconds) => new Promise(done => {
            const c = window.__console, d0 = c.map.draws, n0 = c.map.drawMs.length;
            const t0 = performance.now();
            const step = () => {
                if (performance.now() - t0 < seconds * 1000) {
                    c.view.panBy(1, 0); c.map.markDirty(); requestAnimationFrame(step);
                } else {
                    const ms = c.map.drawMs.slice(-(c.map.draws - d0));
                    done({draws: c.map.draws - d0, s: (performance.now() - t0) / 1000, ms});
                }
            };
            requestAnimationFrame(step);
        })""",
        seconds,
    )
    ms = sorted(got["ms"]) or [0.0]
    return {
        "draws_per_s": got["draws"] / got["s"],
        "draw_ms_p50": ms[len(ms) // 2],
        "draw_ms_p99": ms[min(len(ms) - 1, int(0.99 * len(ms)))],
    }


def frame_bytes(url: str) -> int:
    """Size of one /console/live frame, bytes."""
    import httpx

    headers = {"Authorization": f"Bearer {TOKEN}"}
    with httpx.stream("GET", url + "console/live", headers=headers, timeout=10) as r:
        for line in r.iter_lines():
            if line.startswith("data: "):
                return len(line)
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=250)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--serve", type=int, metavar="PORT", help=argparse.SUPPRESS)
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_console.json"))
    args = ap.parse_args()
    if args.serve:
        return serve(args.serve, args.vehicles)
    sys.path.insert(0, str(REPO / "tests"))
    from browser import chromium

    port = free_tcp_port()
    url = f"http://127.0.0.1:{port}/"
    child = subprocess.Popen(
        [sys.executable, __file__, "--serve", str(port), "--vehicles", str(args.vehicles)],
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    results: dict = {"vehicles": args.vehicles, "rate_hz": RATE_HZ, "seconds": args.seconds}
    print(f"console benchmark: {args.vehicles} vehicles at {RATE_HZ:g} Hz, headless Chromium")
    print_machine()
    try:
        import httpx

        until(lambda: _healthy(httpx, url), 30, "the benchmark's API did not come up", step_s=0.2)
        cpu = {"0": cpu_share(child.pid, args.seconds)}
        with chromium(viewport={"width": 1280, "height": 800}) as context:
            pages = [open_console(context, url)]
            cpu["1"] = cpu_share(child.pid, args.seconds)
            results["page"] = measure_page(pages[0], args.seconds)
            results["panning"] = measure_panning(pages[0], args.seconds / 2)
            results["frame_bytes"] = frame_bytes(url)
            pages += [open_console(context, url) for _ in range(2)]
            cpu["3"] = cpu_share(child.pid, args.seconds)
            results["offsite"] = list(context.offsite)
        results["service_cpu_cores"] = cpu
        results["added_cpu_per_console_cores"] = {
            "first": cpu["1"] - cpu["0"],
            "each of the next two": (cpu["3"] - cpu["1"]) / 2,
        }
    finally:
        stop(child)
    page = results["page"]
    print(
        f"  page: {page['draws_per_s']:.1f} draws/s for {page['frames_per_s']:.1f} frames/s; "
        f"draw p50 {page['draw_ms_p50']:.2f} ms, p99 {page['draw_ms_p99']:.2f} ms"
    )
    pan = results["panning"]
    print(
        f"  panning: {pan['draws_per_s']:.1f} draws/s; draw p50 {pan['draw_ms_p50']:.2f} ms, "
        f"p99 {pan['draw_ms_p99']:.2f} ms; one frame {results['frame_bytes'] / 1000:.0f} kB"
    )
    for k, v in cpu.items():
        print(f"  service CPU with {k} console(s): {100 * v:.1f} % of a core")
    results["machine"] = machine()
    write_json(args.json, results)
    return 0


def _healthy(httpx, url: str) -> bool:
    try:
        return httpx.get(url + "healthz", timeout=1).status_code == 200
    except httpx.HTTPError:
        return False


if __name__ == "__main__":
    sys.exit(main())
