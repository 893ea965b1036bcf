"""The operator's web console at / : its page, its static files, its live stream, its presets.

The page is plain files shipped in the package (``api/static/console``: no
build step, nothing fetched beyond this origin). It holds no data of its
own, so it is served without the token; everything it shows comes from
token-protected routes, read with ``Authorization: Bearer`` like any client:

- ``GET /console/live``: server-sent events, one JSON frame per fleet
  snapshot (at most ``rate_hz``): the vehicles, each live mission's overlay
  (goal, centre, commands, obstacles, neighbour links within communication
  range), the geofence, home, the recent missions, and the /events lines the
  client has not seen yet (``after`` is the last ``seq`` it had, so a console
  that reconnects misses nothing the bus still keeps).
- ``GET /console/presets``: the scenario presets a start form offers (their
  parameter groups, obstacles and goal, as POST /missions takes them).

One frame is built per snapshot and shared by every connected console; only
the events part is per client. The console routes stay out of the OpenAPI
schema: they are the console's, not the API a script should build on.
"""

import asyncio
import bisect
import contextlib
import dataclasses
import math
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import orjson
from fastapi import FastAPI, Query
from fastapi.responses import FileResponse, StreamingResponse
from fastapi.staticfiles import StaticFiles

from api.settings import Settings
from flightlog.recorder import TOPIC_METRICS, TOPIC_MISSION, topic_command
from gcs.service import SwarmService
from swarm_core.neighbours import range_pairs

STATIC_DIR = Path(__file__).resolve().parent / "static" / "console"
"""The console's files, found beside this module (so it works installed as well)."""
DEFAULT_RATE_HZ = 10.0
"""Frames a second a console asks for unless it says otherwise."""
EVENTS_FIRST = 200
"""Events sent to a console that connects with no ``after``: the most recent ones."""
ALL_PAIRS_UP_TO = 60
"""Unlimited communication range: every pair is a link, drawn only up to this many vehicles."""
MISSIONS_LISTED = 25
"""Missions in each frame's list, newest first."""
MISSIONS_EVERY_S = 0.5
"""The missions list (a history query) is refreshed at most this often."""
KEEPALIVE_S = 2.0
"""A comment line this often when nothing new is sent, so a dead connection is noticed."""
CONSOLE_LIVE_PATH = "/console/live"
"""The live stream's path (the API caps the streams open on it, see api.limits)."""
_JSON = orjson.OPT_SERIALIZE_NUMPY


def install_console(app: FastAPI, service: SwarmService, settings: Settings, auth: list) -> None:
    """Add the console's page, its static files and its live stream to ``app``.

    ``auth`` is the dependency list every protected route takes.
    """
    feed = ConsoleFeed(service)
    presets: list[dict] = []
    max_hz = settings.max_sse_hz

    @app.get("/", include_in_schema=False)
    def console_page() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/console/presets", dependencies=auth, include_in_schema=False)
    def console_presets() -> list[dict]:
        if not presets:
            presets.extend(scenario_presets())
        return presets

    @app.get(CONSOLE_LIVE_PATH, dependencies=auth, include_in_schema=False)
    async def console_live(
        rate_hz: Annotated[float, Query(gt=0, le=max_hz)] = min(DEFAULT_RATE_HZ, max_hz),
        after: Annotated[int | None, Query(ge=0)] = None,
    ) -> StreamingResponse:
        return StreamingResponse(
            feed.stream(1.0 / rate_hz, after, stopping=getattr(app.state, "should_exit", None)),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    # After the routes above, so /console/live and /console/presets are not taken for files.
    app.mount("/console", StaticFiles(directory=STATIC_DIR), name="console")


class ConsoleFeed:
    """The frames every console reads: one build per fleet snapshot, shared.

    A service that calls ``on_snapshot`` callbacks (SwarmService does, after
    each 10 Hz snapshot) marks the frame stale and wakes the waiting streams:
    an idle console costs nothing between snapshots. One without them gets a
    frame rebuilt at most every ``min_period_s``, and its streams look that often.
    """

    def __init__(self, service: SwarmService, *, min_period_s: float = 0.05) -> None:
        self.service = service
        self.min_period_s = min_period_s
        self.generation = 0
        """Bumped by each snapshot; the frame is rebuilt when it moved."""
        self.builds = 0
        """Frames built so far (for the benchmark: one per snapshot, not per console)."""
        self._built_generation = -1
        self._built_at = -math.inf
        self._body = b"{}"
        self._missions: list[dict] = []
        self._missions_at = -math.inf
        self._events: list[dict[str, Any]] = []
        self._event_seqs: list[int] = []
        self._events_at = -math.inf
        self._wakeups = Wakeups()
        callbacks = getattr(service, "on_snapshot", None)
        self._driven = isinstance(callbacks, list)
        if isinstance(callbacks, list):
            callbacks.append(self._snapshot)

    def _snapshot(self) -> None:
        # On the ground station's loop thread: an int bump and a wake-up per event loop.
        self.generation += 1
        self._wakeups.notify()

    def shared(self, now_s: float) -> tuple[int, bytes]:
        """(generation, JSON of the frame without its events), rebuilt if a snapshot came."""
        stale = (
            self.generation != self._built_generation
            if self._driven
            else now_s - self._built_at >= self.min_period_s
        )
        if stale:
            if now_s - self._missions_at >= MISSIONS_EVERY_S:
                self._missions = mission_rows(self.service)
                self._missions_at = now_s
            if not self._driven:
                self.generation += 1
            self._built_generation = self.generation
            self._built_at = now_s
            self._body = orjson.dumps(build_frame(self.service, self._missions), option=_JSON)
            self.builds += 1
            self._events_at = -math.inf  # the events are read again with the frame
        return self._built_generation, self._body

    def events_after(self, seq: int, now_s: float) -> list[dict[str, Any]]:
        """The bus's events after ``seq``: read from the bus once per frame (or per
        ``min_period_s``) for every console, each console's part found by bisection."""
        if now_s - self._events_at >= self.min_period_s:
            self._events = self.service.live.events()
            self._event_seqs = [e["seq"] for e in self._events]
            self._events_at = now_s
        return self._events[bisect.bisect_right(self._event_seqs, seq) :]

    async def stream(
        self, period_s: float, after: int | None, *, stopping: Callable[[], bool] | None = None
    ) -> AsyncIterator[bytes]:
        """One console's SSE: a frame when the snapshot moved, with its new events, at most
        one per ``period_s``; between snapshots it waits for the next one.

        Ends when ``stopping()`` turns true (the server was told to stop: an open
        stream would otherwise hold its graceful shutdown up)."""
        if after is None:
            backlog = self.service.live.events()
            seq = backlog[-EVENTS_FIRST - 1]["seq"] if len(backlog) > EVENTS_FIRST else 0
        else:
            seq = after
        sent_generation = -1
        last_sent = time.monotonic()
        next_t = time.monotonic()
        yield b"retry: 2000\n\n"
        while stopping is None or not stopping():
            snapshot = self._wakeups.armed()  # before reading, so no snapshot is missed
            now = time.monotonic()
            generation, body = self.shared(now)
            events = self.events_after(seq, now)
            if generation != sent_generation or events:
                if events:
                    seq = events[-1]["seq"]
                head = b'{"seq":%d,"events":' % seq + orjson.dumps(events) + b","
                yield b"data: " + head + body[1:] + b"\n\n"
                sent_generation, last_sent = generation, now
            elif now - last_sent >= KEEPALIVE_S:
                yield b": keepalive\n\n"
                last_sent = now
            next_t = max(next_t + period_s, now)
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))  # at most one per period
            if self._driven and self.generation == sent_generation:
                remaining_s = last_sent + KEEPALIVE_S - time.monotonic()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(snapshot.wait(), timeout=max(0.0, remaining_s))


class Wakeups:
    """Wakes the streams of each asyncio event loop from another thread.

    ``notify`` is called on the ground station's loop thread at each snapshot:
    one ``call_soon_threadsafe`` per event loop with a stream waiting (the
    server has one), nothing when none waits. A stream takes the event with
    ``armed`` before it reads the state, and waits on it after.
    """

    def __init__(self) -> None:
        self._events: dict[asyncio.AbstractEventLoop, asyncio.Event] = {}

    def armed(self) -> asyncio.Event:
        """The event the next ``notify`` sets, for the running loop (call it in the loop)."""
        loop = asyncio.get_running_loop()
        event = self._events.get(loop)
        if event is None:
            event = self._events[loop] = asyncio.Event()
        return event

    def notify(self) -> None:
        """Set every armed event, each in its own loop (from any thread)."""
        for loop in list(self._events):
            try:
                loop.call_soon_threadsafe(self._fire, loop)
            except RuntimeError:  # the loop is closed: nobody waits in it any more
                self._events.pop(loop, None)

    def _fire(self, loop: asyncio.AbstractEventLoop) -> None:
        event = self._events.pop(loop, None)
        if event is not None:
            event.set()


# ------------------------------------------------------------------ the frame (pure reads)


def build_frame(service: SwarmService, missions: list[dict]) -> dict[str, Any]:
    """What a console draws, from the service's snapshot and live bus."""
    vehicles = service.vehicles()
    home = service.home
    fence = service.fence_frame()
    positions = {v["id"]: v["position_enu_m"] for v in vehicles if v["position_enu_m"] is not None}
    bus = service.live
    overlays = [mission_overlay(m, bus.latest(m), positions) for m in bus.missions()]
    return {
        "t": time.time(),
        "home": None if home is None else dataclasses.asdict(home),
        "geofence": None if fence is None else fence.outline(),
        "vehicles": [console_vehicle(v) for v in vehicles],
        "overlays": [o for o in overlays if o is not None],
        "missions": missions,
    }


def console_vehicle(row: dict) -> dict:
    """What the console shows of a /vehicles row, rounded to what it can show (1 cm, 0.1 deg):
    a 250-vehicle frame is then about half the size."""

    def rounded(xs: list[float] | None, digits: int) -> list[float] | None:
        return None if xs is None else [round(x, digits) for x in xs]

    heading = row.get("heading_deg")
    return {
        "id": row["id"],
        "autopilot": row.get("autopilot", "ardupilot"),
        "mode": row["mode"],
        "armed": row["armed"],
        "ready": row["ready"],
        "lost": row["lost"],
        "position_enu_m": rounded(row["position_enu_m"], 2),
        "heading_deg": None if heading is None else round(heading, 1),
        "velocity_enu_mps": rounded(row["velocity_enu_mps"], 2),
        "battery_pct": row["battery_pct"],
        "battery_charge_state": row.get("battery_charge_state"),
        "link_quality": round(row["link_quality"], 3),
        "last_heard_s": round(row["last_heard_s"], 2),
        "mission": row["mission"],
    }


def mission_overlay(
    mission_id: str, latest: dict[str, dict], positions: dict[int, list[float]]
) -> dict | None:
    """One live mission on the map: None until its /swarm/mission message is out."""
    mission = latest.get(TOPIC_MISSION)
    if mission is None:
        return None
    metrics = latest.get(TOPIC_METRICS) or {}
    ids = [int(i) for i in np.asarray(metrics.get("ids", mission.get("ids", [])), dtype=int)]
    comm = (mission.get("params") or {}).get("sensing", {}).get("comm_range_m")
    commands: dict[str, Any] = {}
    for i in ids:
        command = latest.get(topic_command(i))
        if command is not None:
            commands[str(i)] = command["command_enu_mps"]
    goal = (mission.get("goal") or {}).get("position_enu_m")
    path = mission.get("path") or {}
    progress = metrics.get("path") or {}
    return {
        "id": mission_id,
        "name": mission.get("name", ""),
        "ids": ids,
        "goal_enu_m": goal,
        "centre_enu_m": metrics.get("centre_enu_m"),
        "distance_to_goal_m": metrics.get("distance_to_goal_m"),
        "comm_range_m": comm,
        "obstacles": mission.get("obstacles", []),
        "commands": commands,
        "links": neighbour_links(ids, positions, comm),
        "path_enu_m": path.get("polyline_enu_m"),
        "reference_enu_m": progress.get("reference_enu_m"),
        "path_leg": progress.get("leg"),
        "path_legs": len(path["waypoints"]) if path.get("waypoints") else None,
        "cross_track_m": progress.get("cross_track_m"),
    }


def neighbour_links(
    ids: list[int], positions: dict[int, list[float]], comm_range_m: float | None
) -> list[list[int]] | None:
    """Pairs of vehicle ids within communication range, by their positions now.

    An unlimited range links every pair: listed up to :data:`ALL_PAIRS_UP_TO`
    vehicles, None beyond (the console then says "all in range" instead of
    drawing N^2 lines).
    """
    placed = [i for i in ids if i in positions]
    if comm_range_m is None:
        if len(placed) > ALL_PAIRS_UP_TO:
            return None
        return [[a, b] for k, a in enumerate(placed) for b in placed[k + 1 :]]
    if len(placed) < 2:
        return []
    pos = np.array([positions[i] for i in placed], dtype=float)
    pairs = range_pairs(pos, float(comm_range_m))
    ids_arr = np.array(placed)
    return ids_arr[pairs].tolist()


def mission_rows(service: SwarmService) -> list[dict]:
    """The recent missions, newest first, as the missions panel lists them."""
    return [
        {
            "id": r.id,
            "name": str((r.request or {}).get("name", "")),
            "state": r.state,
            "reason": r.reason,
            "arrived": r.arrived,
            "vehicles": r.vehicles,
            "progress": r.progress,
            "created_s": r.created_s,
            "started_s": r.started_s,
            "ended_s": r.ended_s,
        }
        for r in service.missions(limit=MISSIONS_LISTED)
    ]


def scenario_presets() -> list[dict]:
    """Every scenario as a start-form preset: its parameters, obstacles and goal, as
    POST /missions takes them (JSON types only)."""
    from scenarios import list_scenarios, load_scenario
    from swarm_core.codec import obstacles_to_records, params_to_record

    out = []
    for s in (load_scenario(n) for n in list_scenarios()):
        goal = np.asarray(s.goal.position_enu_m, dtype=float)
        out.append(
            {
                "name": s.name,
                "description": s.description,
                "vehicles": int(s.state.n),
                "goal": {"north_m": goal[1], "east_m": goal[0], "alt_m": goal[2]},
                "params": params_to_record(s.params),
                "obstacles": obstacles_to_records(s.obstacles),
            }
        )
    result: list[dict] = orjson.loads(orjson.dumps(out, option=_JSON))
    return result
