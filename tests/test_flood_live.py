"""Floods beside a 30-vehicle flight: the control loop keeps its period, the mission arrives.

A ``swarm sitl`` host of 30 vehicles and a ``swarm gcs --api`` service, each its own
process, on loopback (benchmarks/bench_flood.py's stack, floods and log reading, in a
shorter run). While the mission flies: three clients post 50 MB bodies to /missions
without a token for 10 s, then 200 /console/live streams with the token are held open
and read for 10 s (from 25 loopback addresses, 8 each; the service's total cap raised
to 256 so all are served). Every window of the loop during the floods has no overrun,
every unauthenticated POST is answered 401 (or 413) before its body was read, and the
mission arrives. docs/flood.md has the benchmark's figures, before and after.
"""

from __future__ import annotations

import sys
import time

import httpx
import pytest
from helpers import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import bench_flood as bf  # the benchmarks folder, put on the path just above

COUNT = 30
FLOOD_S = 10.0
BODY_MB = bf.BODY_BYTES / 1e6
UNREAD_MB = 16.0
"""The most of a refused body a client may have pushed when the answer comes: what the
loopback socket buffers take without the server reading (a few MB); a server that reads
the body first answers only once all 50 MB are in."""


@pytest.mark.e2e
@pytest.mark.timeout(420)
@pytest.mark.xfail(
    strict=False,
    reason="issue 26, open: in 1 of 4 fresh-clone suite runs the mission did not arrive "
    "within 240 s (aborted; the overrun and refusal checks had passed); not yet explained",
)  # the stack up, two 10 s floods, then a 150 m flight
def test_floods_beside_a_thirty_vehicle_flight_cost_no_overrun_and_it_arrives():
    body = bf.flood_body()
    with (
        bf.stack(COUNT, env={"SWARM_API_MAX_STREAMS": "256"}) as s,
        httpx.Client(base_url=s.url, headers=bf.auth(), timeout=30) as c,
    ):
        mission_id = bf.start_mission(c)
        # The token before the body: headers alone get their 401, no byte of the body sent.
        probe = bf.post_unauthenticated(
            s.port, body, deadline=time.monotonic() + 5.0, headers_only=True
        )
        assert probe["status"] == 401, probe
        assert probe["sent"] == 0, probe

        t0 = bf.mission_clock(c, mission_id)
        bodies = bf.BodyFlood(s.port, body, max_requests=2000)  # bounded; the flood ends at FLOOD_S
        bodies.start(time.monotonic() + FLOOD_S)
        bodies.join(FLOOD_S + 60.0)
        t1 = bf.mission_clock(c, mission_id)

        streams = bf.StreamFlood(s.port)
        try:
            streams.open()
            streams.start_reading()
            stop_at = time.monotonic() + FLOOD_S
            bf.poll(lambda: time.monotonic() >= stop_at, FLOOD_S + 1.0, "the stream flood")
            held, statuses, read = streams.held, dict(streams.statuses), streams.bytes_read
        finally:
            streams.close()
        t2 = bf.mission_clock(c, mission_id)
        final = bf.mission_end(c, mission_id, timeout_s=240.0)
        log = s.data_dir / mission_id / "run.mcap"
        bf.poll(log.exists, 30.0, "the mission log")
        windows = bf.loop_windows(log)

    report = bodies.report()
    assert report["requests"] >= bf.BODY_CLIENTS, report
    assert set(report["statuses"]) <= {"401", "413"}, report
    assert report["sent_before_answer_max_mb"] < UNREAD_MB < BODY_MB, report
    assert statuses == {"200": bf.STREAMS}, statuses
    assert held == bf.STREAMS
    assert read > 0  # the streams were served frames, not just opened
    during_bodies = [w for w in windows if t0 < w["t_s"] <= t1 + 1.0]
    during_streams = [w for w in windows if t1 < w["t_s"] <= t2 + 1.0]
    assert len(during_bodies) >= FLOOD_S - 2, windows
    assert len(during_streams) >= FLOOD_S - 2, windows
    late = [w for w in during_bodies + during_streams if w["overruns"] > 0]
    assert not late, late
    assert final["arrived"], final
    assert final["state"] == "done", final
