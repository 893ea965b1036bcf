"""GET /metrics: what one scrape costs the service with 250 vehicles, by part, on one core.

The collector (api.metrics.SwarmCollector) reads a stand-in of the service's
thread-safe face, built from real parts: 250 snapshot rows from the real
``vehicle_row`` over ``gcs.fakes.FakeStation`` records (the fleet's packet counts
summed from those records, as from the ground station's registry), a real
SQLite history of ``--missions`` missions, the ended missions' totals, and two
live missions' loop health. Timed: the history's count by state alone, the
collector plus the text encoding (``generate_latest``: what the route does),
and the whole route through Starlette's TestClient (auth included, no socket),
beside GET /healthz through the same client: what the client and Starlette cost.
Results go to benchmarks/results/bench_metrics.json.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

import _one_core  # first, before numpy: one core, one thread  # noqa: F401
from _common import REPO, write_json
from _machine import machine, print_machine
from _timing import stats_ms, time_calls

TOKEN = "bench-token-0123456789abcdef"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=250)
    ap.add_argument("--missions", type=int, default=1000, help="missions in the history")
    ap.add_argument("--seconds", type=float, default=2.0, help="timed per measure, at least")
    ap.add_argument("--json", default=str(REPO / "benchmarks/results/bench_metrics.json"))
    args = ap.parse_args()

    from fastapi.testclient import TestClient
    from prometheus_client import generate_latest

    from api.app import create_app
    from api.metrics import metrics_registry
    from api.settings import Settings
    from gcs.fakes import FakeStation
    from gcs.frame import MissionFrame
    from gcs.history import MissionHistory
    from gcs.mesh import MeshCounters
    from gcs.mission.health import LoopHealth
    from gcs.snapshot import vehicle_row
    from gcs.stats import ServiceTotals
    from scenarios import load_scenario

    print("/metrics scrape benchmark (in process, one core)")
    print_machine()
    s = load_scenario("case2")
    gs = FakeStation(args.vehicles, home=s.home)
    frame = MissionFrame(s.home)
    for i, v in enumerate(gs.vehicles):
        v.received, v.missed, v.lost = 10_000 + i, i % 7, i % 50 == 0
    held = {v.agent_id: f"m{v.agent_id % 2}" for v in gs.vehicles[: args.vehicles // 2]}
    rows = [vehicle_row(v, frame, 1.0, held.get(v.agent_id)) for v in gs.vehicles]

    def live_mission() -> SimpleNamespace:
        health = LoopHealth(0.1, lambda factor: {})
        for k in range(5000):
            health.command_sent(0.0002 * (k % 40))
        health.loop = {"command_rate_ratio": 1.0, "overruns": 0, "vehicle_clock_rate": 1.0}
        return SimpleNamespace(health=health, separation_alarms=1, log_error="")

    with tempfile.TemporaryDirectory() as tmp:
        history = MissionHistory(Path(tmp) / "missions.sqlite3")
        history.open()
        try:
            for k in range(args.missions):
                history.add(f"m{k}", [1], {}, "")
                history.update(f"m{k}", state="done" if k % 3 else "aborted")
            live = [("m0", live_mission(), None), ("m1", live_mission(), None)]
            service = SimpleNamespace(
                gs=gs,
                mesh=SimpleNamespace(counters=MeshCounters()),
                history=history,
                totals=ServiceTotals(),
                rate_hz=10.0,
                home=None,  # for GET /healthz, the reference route
                vehicles=lambda: list(rows),
                live_missions=lambda: list(live),
            )
            registry = metrics_registry(service)  # type: ignore[arg-type]  # the stand-in
            text = generate_latest(registry)
            settings = Settings(token=TOKEN, data_dir=Path(tmp))
            app = create_app(service, settings, manage_service=False)  # type: ignore[arg-type]
            headers = {"Authorization": f"Bearer {TOKEN}"}
            with TestClient(app) as client:
                assert client.get("/metrics", headers=headers).status_code == 200

                def route() -> None:
                    client.get("/metrics", headers=headers)

                def healthz() -> None:  # the client's and Starlette's own cost, for reference
                    client.get("/healthz")

                measures = {
                    "history_count_by_state": history.count_by_state,
                    "collect_and_encode": lambda: generate_latest(registry),
                    "route_via_testclient": route,
                    "healthz_via_testclient": healthz,
                }
                results = {}
                for name, fn in measures.items():
                    times = time_calls(fn, 20, args.seconds, 100, 20_000)
                    results[name] = stats_ms(times)
        finally:
            history.close()

    print(f"  {args.vehicles} vehicles, {args.missions} missions, {len(text)} bytes per scrape")
    print(f"  {'measure':<24} {'median ms':>10} {'p90 ms':>8} {'reps':>6}")
    for name, r in results.items():
        print(f"  {name:<24} {r['median_ms']:>10.3f} {r['p90_ms']:>8.3f} {r['reps']:>6}")
    write_json(
        args.json,
        {
            "machine": machine(),
            "vehicles": args.vehicles,
            "missions": args.missions,
            "bytes_per_scrape": len(text),
            "results": results,
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
