"""GET /metrics: the service in the Prometheus text format, for a monitoring stack to scrape.

Read at scrape time by one :class:`SwarmCollector` per app, registered in the
app's own :class:`~prometheus_client.CollectorRegistry` (never the process's
default one: a process may hold several apps, as the tests do). The collector
reads only what is safe from another thread: the 10 Hz vehicle snapshot, the
history (its own lock), the ended missions' totals plus each live mission's
counts (:func:`gcs.stats.service_counts`: ints and floats copied), and, once
the loop thread has opened them, the mesh's and the links' counters.

Every metric, its unit and its labels are in docs/metrics.md. Labels are
bounded whatever the fleet's size: vehicle states, mission states and drop
reasons are fixed sets; only the control-loop gauges carry a ``mission`` label,
one series per live mission, gone when it ends. No per-vehicle series.

Counters only grow: the collector reports each one's highest value seen
(:class:`_Monotone`). Two of the service's counts can step back for a moment,
a packet counted missing that arrives late, and a mission between leaving the
live set and being added to the totals; a scrape in between would otherwise
read as a counter reset, and ``rate()`` would jump.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator

from fastapi import FastAPI, Response
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest
from prometheus_client.core import (
    CounterMetricFamily,
    GaugeMetricFamily,
    HistogramMetricFamily,
    Metric,
)
from prometheus_client.registry import Collector

from api.models import ErrorOut
from gcs.history import HistoryError
from gcs.mesh import DROP_REASONS
from gcs.mission.health import LATENCY_BUCKETS_S
from gcs.service import SwarmService
from gcs.stats import service_counts

VEHICLE_STATES = ("lost", "in_mission", "ready", "not_ready")
"""What ``swarm_vehicles{state=...}`` counts, each vehicle in exactly one, first match wins:

- ``lost``: silent for longer than the loss timeout (3 s);
- ``in_mission``: heard, and held by a live mission (pending to landing);
- ``ready``: heard, free, and ready to fly (3D fix, EKF position, pre-arm checks passed);
- ``not_ready``: heard, free, not ready.
"""


SIGNING_REJECTS = ("unsigned", "bad_signature", "replayed", "malformed")
"""Why signing refuses a frame (:class:`swarm_mavlink.signing.SigningCounters`)."""


def vehicle_state(row: dict) -> str:
    """A snapshot row's (GET /vehicles) place in :data:`VEHICLE_STATES`."""
    if row["lost"]:
        return "lost"
    if row["mission"] is not None:
        return "in_mission"
    return "ready" if row["ready"] else "not_ready"


class _Monotone:
    """The highest value each counter has had: what a counter reports (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._high: dict[tuple, float] = {}

    def __call__(self, key: tuple, value: float) -> float:
        with self._lock:
            high = max(self._high.get(key, value), value)
            self._high[key] = high
            return high


class SwarmCollector(Collector):
    """The service's state as metric families, read when scraped."""

    def __init__(self, service: SwarmService) -> None:
        self.service = service
        self._monotone = _Monotone()

    def collect(self) -> Iterator[Metric]:
        s = self.service
        rows = s.vehicles()
        yield from self._vehicles(rows)
        yield from self._links(rows)
        # The totals first: an ending mission leaves the live set before it joins them, so read
        # in this order it is never counted twice (at most missed once, which _Monotone hides).
        ended = s.totals.copy()
        live = s.live_missions()
        yield from self._loop(live)
        counts = service_counts(ended, [(m, log) for _, m, log in live])
        yield self._counter(
            "swarm_commands_sent",
            "Velocity commands sent to vehicles by missions.",
            counts.commands_sent,
        )
        yield self._latency(counts.latency_counts, counts.latency_sum_s)
        yield self._counter(
            "swarm_separation_alarms",
            "Separation alarms raised by missions (one per episode of two vehicles too close).",
            counts.separation_alarms,
        )
        yield self._counter(
            "swarm_recorder_bytes", "Bytes of flight log (MCAP) written.", counts.recorder_bytes
        )
        yield self._counter(
            "swarm_recorder_errors",
            "Missions whose flight log could not be opened or stopped recording mid-flight.",
            counts.recorder_errors,
        )
        yield from self._mesh()
        yield from self._missions()

    # ---------------------------------------------------------------- families

    def _vehicles(self, rows: list[dict]) -> Iterator[Metric]:
        by_state = dict.fromkeys(VEHICLE_STATES, 0)
        armed = 0
        for r in rows:
            by_state[vehicle_state(r)] += 1
            armed += bool(r["armed"] and not r["lost"])
        g = GaugeMetricFamily(
            "swarm_vehicles",
            "Vehicles heard, by state (lost, in_mission, ready, not_ready; see docs/metrics.md).",
            labels=["state"],
        )
        for state, n in by_state.items():
            g.add_metric([state], n)
        yield g
        yield GaugeMetricFamily("swarm_vehicles_armed", "Vehicles heard and armed.", armed)

    def _links(self, rows: list[dict]) -> Iterator[Metric]:
        quality = [r["link_quality"] for r in rows if not r["lost"]]
        if quality:
            yield GaugeMetricFamily(
                "swarm_mavlink_link_quality_min",
                "Worst link quality among the vehicles not lost (fraction of packets received).",
                min(quality),
            )
        gs = getattr(self.service, "gs", None)  # set by the loop thread once it has started
        if gs is None:
            return
        received = missed = 0
        for v in gs.vehicles:
            received += v.received
            missed += v.missed
        yield self._counter(
            "swarm_mavlink_packets_received",
            "MAVLink packets received from the vehicles.",
            received,
        )
        yield self._counter(
            "swarm_mavlink_packets_missed",
            "MAVLink packets from the vehicles that never came (gaps in their sequence numbers).",
            missed,
        )
        links = list(getattr(gs, "links", {}).values())
        yield self._counter(
            "swarm_mavlink_packets_sent",
            "MAVLink packets sent to the vehicles (one per destination).",
            sum(link.sent for link in links),
        )
        yield self._counter(
            "swarm_mavlink_bad_datagrams",
            "UDP datagrams received holding bytes that did not parse as MAVLink.",
            sum(link.bad_datagrams for link in links),
        )
        verifiers = [link.verifier for link in links if link.verifier is not None]
        if verifiers:  # signing on (--signing-key): what it refused, by why
            c = CounterMetricFamily(
                "swarm_mavlink_signing_rejected",
                "MAVLink frames refused by message signing, by reason (unsigned, bad_signature,"
                " replayed, malformed).",
                labels=["reason"],
            )
            for reason in SIGNING_REJECTS:
                total = sum(getattr(v.counters, reason) for v in verifiers)
                c.add_metric([reason], self._monotone(("signing", reason), total))
            yield c

    def _loop(self, live: list) -> Iterator[Metric]:
        yield GaugeMetricFamily(
            "swarm_control_rate_hz",
            "Control rate the missions fly at: commands per vehicle per second asked for.",
            float(self.service.rate_hz),
        )
        health = self.service.health()
        yield GaugeMetricFamily(
            "swarm_loop_up",
            "1 while the flight loop is alive and passing (what /healthz answers 200 for).",
            float(health["ok"]),
        )
        if health["loop_age_s"] is not None:
            yield GaugeMetricFamily(
                "swarm_loop_last_pass_age_seconds",
                "Seconds since the flight loop's last pass (it passes every 10 ms when idle).",
                float(health["loop_age_s"]),
            )
        gs = getattr(self.service, "gs", None)
        if gs is not None and hasattr(gs, "heartbeat_age_s"):
            age = gs.heartbeat_age_s()
            if math.isfinite(age):
                yield GaugeMetricFamily(
                    "swarm_gcs_heartbeat_age_seconds",
                    "Seconds since the ground station's last HEARTBEAT went out (its own thread:"
                    " about 1 s of vehicle time at most while it lives).",
                    age,
                )
        dog = self.service.watchdog
        yield self._counter(
            "swarm_loop_watchdog_stalls",
            "Stalls of the flight loop in which the watchdog braked the flying vehicles.",
            0 if dog is None else dog.stalls,
        )
        yield self._counter(
            "swarm_loop_faults",
            "Errors caught in the flight loop (each failed its missions safe).",
            self.service.loop_faults,
        )
        families = {
            "command_rate_ratio": GaugeMetricFamily(
                "swarm_control_command_rate_ratio",
                "Commands sent over those the flying vehicles' reports called for, last window.",
                labels=["mission"],
            ),
            "vehicle_clock_rate": GaugeMetricFamily(
                "swarm_control_vehicle_clock_rate",
                "Mission seconds per wall second over the last window (SITL speed-up; under 1:"
                " the station starves).",
                labels=["mission"],
            ),
            "overruns": GaugeMetricFamily(
                "swarm_control_overruns",
                "Commands sent later than one control period after their report, last window.",
                labels=["mission"],
            ),
        }
        degraded = GaugeMetricFamily(
            "swarm_control_degraded",
            "1 when the mission's control loop fell behind in the last window (streams lowered).",
            labels=["mission"],
        )
        governed = {
            "braking": GaugeMetricFamily(
                "swarm_control_governor_braking",
                "1 while the speed governor brakes the swarm (commands held too long to fly).",
                labels=["mission"],
            ),
            "speed_scale": GaugeMetricFamily(
                "swarm_control_governor_speed_scale",
                "The swarm's speed limit over its nominal one, as the governor scales it for"
                " the commands' real hold (1: the loop keeps time).",
                labels=["mission"],
            ),
            "hold_max_ms": GaugeMetricFamily(
                "swarm_control_hold_max_ms",
                "Longest time a command was held (interval plus report age) in the window, ms.",
                labels=["mission"],
            ),
        }
        for mission_id, mission, _ in live:
            health = mission.health
            loop = health.loop
            if loop is None:  # no window judged yet (not flying, or just started)
                continue
            for key, family in families.items():
                family.add_metric([mission_id], float(loop[key]))
            degraded.add_metric([mission_id], float(health.degraded))
            for key, family in governed.items():
                if key in loop:
                    family.add_metric([mission_id], float(loop[key]))
        yield from families.values()
        yield degraded
        yield from governed.values()

    def _latency(self, counts: list[int], sum_s: float) -> Metric:
        buckets = []
        cumulative = 0.0
        for i, (bound, n) in enumerate(zip((*LATENCY_BUCKETS_S, math.inf), counts, strict=True)):
            cumulative += self._monotone(("latency", i), n)
            buckets.append((_le(bound), cumulative))
        return HistogramMetricFamily(
            "swarm_control_latency_seconds",
            "Control-loop latency: a vehicle's report readable to the command answering it sent.",
            buckets=buckets,
            sum_value=self._monotone(("latency_sum",), sum_s),
        )

    def _mesh(self) -> Iterator[Metric]:
        mesh = getattr(self.service, "mesh", None)  # set by the loop thread once it has started
        if mesh is None:
            return
        counters = mesh.counters
        yield self._counter(
            "swarm_mesh_states_received",
            "Agent states the live missions received over the Zenoh mesh and trusted.",
            counters.received,
        )
        dropped = dict(counters.dropped)
        c = CounterMetricFamily(
            "swarm_mesh_dropped",
            "Mesh samples dropped, by reason (bad_key, bad_size, sysid_mismatch, non_finite,"
            " bad_mission).",
            labels=["reason"],
        )
        for reason in DROP_REASONS:
            c.add_metric([reason], self._monotone(("mesh_dropped", reason), dropped[reason]))
        yield c

    def _missions(self) -> Iterator[Metric]:
        try:
            by_state = self.service.history.count_by_state()
        except HistoryError:  # closed: the service is stopping
            return
        g = GaugeMetricFamily(
            "swarm_missions", "Missions in the history, by state.", labels=["state"]
        )
        for state, n in by_state.items():
            g.add_metric([state], n)
        yield g

    def _counter(self, name: str, doc: str, value: float) -> Metric:
        return CounterMetricFamily(name, doc, self._monotone((name,), value))


def _le(bound: float) -> str:
    return "+Inf" if math.isinf(bound) else repr(bound)


def metrics_registry(service: SwarmService) -> CollectorRegistry:
    """A registry of its own holding one :class:`SwarmCollector` over ``service``."""
    registry = CollectorRegistry(auto_describe=False)
    registry.register(SwarmCollector(service))
    return registry


def install_metrics(app: FastAPI, service: SwarmService, auth: list) -> None:
    """Add /metrics to ``app``; ``auth`` is the dependency list every protected route takes."""
    registry = metrics_registry(service)

    @app.get(
        "/metrics",
        dependencies=auth,
        response_class=Response,
        responses={
            200: {
                "content": {"text/plain": {"schema": {"type": "string"}}},
                "description": "Prometheus text exposition format (see docs/metrics.md)",
            },
            401: {"model": ErrorOut, "description": "no or wrong bearer token"},
        },
    )
    def metrics() -> Response:
        """The service's metrics in the Prometheus text format, read now."""
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)
