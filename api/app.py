"""The REST API's routes: thin over the SwarmService given to :func:`create_app`.

Every route but ``/healthz`` needs ``Authorization: Bearer <token>`` when the
settings have a token. Errors are JSON ``{"detail": ...}`` whose message
names what was wrong: 422 for a request that cannot be flown (pydantic's
field errors, or the laws' own parameter checks, or the geofence), 409 when
it collides with the fleet (vehicles held by another mission, none free),
404 for an unknown mission or vehicle, 401 without the token. The token, the
body's size (413) and the caps on open streams (429, 503) are checked by
:class:`api.limits.Guard` before the app reads the request's body.
"""

import asyncio
import dataclasses
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from fastapi import Body, Depends, FastAPI, HTTPException, Query, Request, Response, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.sse import EventSourceResponse

from api.console import CONSOLE_LIVE_PATH, install_console
from api.docs import install_docs
from api.limits import DENIED, Guard, StreamSlots, protected_routes, token_matches
from api.metrics import install_metrics
from api.models import ErrorOut, GoalGeo, Health, MissionIn, MissionOut, VehicleOut, WaypointGeo
from api.plans import install_plans, plan_mission
from api.settings import Settings
from gcs.fence import Fence, FenceError
from gcs.geofence import GeofenceError
from gcs.history import LIVE, MissionRow
from gcs.mission import MissionError
from gcs.qgc_plan import PlanError
from gcs.service import ConflictError, MissionRequest, NotFoundError, RequestError, SwarmService
from swarm_core import SwarmCoreError
from swarm_core.codec import RecordError, obstacles_from_records, params_from_record
from swarm_core.path import PathShaping, PathSpec, Waypoint
from swarm_mavlink.geo import geodetic_to_enu

Responses = dict[int | str, dict[str, Any]]
"""Extra OpenAPI responses of a route, as FastAPI types them."""

_bearer = HTTPBearer(auto_error=False)
TELEMETRY_PATH = "/telemetry"


def create_app(service: SwarmService, settings: Settings, *, manage_service: bool = True):
    """The FastAPI app; with ``manage_service`` its lifespan starts and stops the service."""

    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        if manage_service:
            await asyncio.to_thread(service.start)
        try:
            yield
        finally:
            if manage_service:
                await asyncio.to_thread(service.stop)

    app = FastAPI(
        title="swarm-gcs",
        description="Fly quadrotor swarms A to B with the paper's potential laws.",
        version="0.1.0",
        lifespan=lifespan,
        docs_url=None,  # served by install_docs
        redoc_url=None,
    )

    def authorized(
        creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    ) -> None:
        # Guard (api.limits) has refused a wrong token before the body was read; this
        # dependency declares the security scheme in the OpenAPI document, and checks again.
        if settings.token is None:
            return
        if not token_matches(None if creds is None else creds.credentials, settings.token):
            raise HTTPException(
                status.HTTP_401_UNAUTHORIZED, DENIED, headers={"WWW-Authenticate": "Bearer"}
            )

    auth = [Depends(authorized)]
    denied: Responses = {401: {"model": ErrorOut, "description": "no or wrong bearer token"}}
    missing: Responses = {404: {"model": ErrorOut, "description": "no such mission or vehicle"}}
    conflict: Responses = {
        409: {"model": ErrorOut, "description": "collides with the fleet's state"}
    }
    too_large: Responses = {
        413: {"model": ErrorOut, "description": "a body over the API's max_body_bytes"}
    }
    busy: Responses = {
        429: {"model": ErrorOut, "description": "this client has max_streams_per_client open"},
        503: {"model": ErrorOut, "description": "max_streams are open (see Retry-After)"},
    }

    @app.exception_handler(RequestValidationError)
    async def _invalid(_r: Request, e: RequestValidationError):
        # FastAPI echoes each bad input back; a NaN or an infinity cannot be written as JSON
        # (the default handler then fails with a 500), so name the field and the fault only.
        detail = [
            {"loc": list(err.get("loc", ())), "msg": err.get("msg", ""), "type": err.get("type")}
            for err in e.errors()
        ]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(ConflictError)
    async def _conflict(_r: Request, e: ConflictError):
        return JSONResponse({"detail": str(e)}, status_code=409)

    @app.exception_handler(NotFoundError)
    async def _not_found(_r: Request, e: NotFoundError):
        return JSONResponse({"detail": str(e)}, status_code=404)

    for error in (RequestError, GeofenceError, FenceError, PlanError, SwarmCoreError, MissionError):

        @app.exception_handler(error)
        async def _unprocessable(_r: Request, e: Exception):
            # The same shape as a field error, so a client reads every 422 one way.
            detail = [{"loc": ["body"], "msg": str(e), "type": "value_error"}]
            return JSONResponse({"detail": detail}, status_code=422)

    @app.get(
        "/healthz",
        response_model=Health,
        responses={503: {"model": Health, "description": "The flight loop is dead or stalled"}},
    )
    def healthz():
        """200 while the flight loop is alive and passing; 503 with the reason when it is
        not, so that a supervisor (compose's healthcheck) restarts the service."""
        home = service.home
        health = service.health()
        body = {
            "status": "ok" if health["ok"] else "failing",
            "reason": health["reason"],
            "loop_age_s": health["loop_age_s"],
            "vehicles": len(service.vehicles()),
            "home": None if home is None else dataclasses.asdict(home),
        }
        return body if health["ok"] else JSONResponse(body, status_code=503)

    @app.get("/vehicles", response_model=list[VehicleOut], dependencies=auth, responses=denied)
    def vehicles():
        return service.vehicles()

    @app.get(
        "/vehicles/{vehicle_id}",
        response_model=VehicleOut,
        dependencies=auth,
        responses={**denied, **missing},
    )
    def vehicle(vehicle_id: int):
        """One vehicle by id (network * 256 + sysid; the sysid on a single network)."""
        return service.vehicle(vehicle_id)

    @app.post(
        "/missions",
        status_code=202,
        response_model=MissionOut,
        dependencies=auth,
        responses={**denied, **conflict, **too_large},
    )
    def start_mission(body: MissionIn, response: Response):
        row = service.submit(_request(service, body))
        response.headers["Location"] = f"/missions/{row.id}"
        return _out(row)

    @app.get("/fence", dependencies=auth, responses=denied)
    def get_fence() -> dict[str, Any]:
        """The fence the service enforces, as ArduPilot keeps one: FENCE_TYPE's parts (``type``:
        alt_max, circle, polygon, alt_min), FENCE_ALT_MAX/MIN, FENCE_RADIUS about home,
        FENCE_MARGIN, the action on a breach, and the inclusion/exclusion ``zones``
        (circles and polygons, lat/lon or the mission frame). PUT takes the same record."""
        return service.fence.to_record()

    @app.put("/fence", dependencies=auth, responses={**denied, **conflict, **too_large})
    def put_fence(
        record: Annotated[dict[str, Any], Body(examples=[EXAMPLE_FENCE])],
    ) -> dict[str, Any]:
        """Replace the fence: missions start only inside it, planned paths keep its margin,
        and a vehicle leaving it aborts its mission to a hold. 422 names the bad field; 409
        when a vehicle of a live mission would be outside it at once. Nothing changes on
        either."""
        service.set_fence(Fence.from_record(record))
        return service.fence.to_record()

    @app.get("/missions", response_model=list[MissionOut], dependencies=auth, responses=denied)
    def missions(limit: Annotated[int, Query(ge=1, le=1000)] = 100):
        return [_out(r) for r in service.missions(limit=limit)]

    @app.get(
        "/missions/{mission_id}",
        response_model=MissionOut,
        dependencies=auth,
        responses={**denied, **missing},
    )
    def mission(mission_id: str):
        return _out(service.mission(mission_id))

    @app.post(
        "/missions/{mission_id}/abort",
        response_model=MissionOut,
        dependencies=auth,
        responses={**denied, **missing},
    )
    def abort(mission_id: str):
        return _out(service.abort(mission_id))

    @app.get(
        "/missions/{mission_id}/log",
        dependencies=auth,
        response_class=FileResponse,
        responses={
            200: {"content": {"application/octet-stream": {}}},
            **denied,
            **missing,
            **conflict,
        },
    )
    def mission_log(mission_id: str):
        row = service.mission(mission_id)
        if row.state in LIVE:
            raise ConflictError(f"mission {mission_id} is still {row.state}: its log is open")
        path = Path(row.log_path)
        if not path.is_file():
            raise NotFoundError(f"mission {mission_id} has no log file")
        return FileResponse(path, media_type="application/octet-stream", filename="run.mcap")

    @app.get(
        TELEMETRY_PATH,
        response_class=EventSourceResponse,
        dependencies=auth,
        responses={**denied, **busy},
    )
    async def telemetry(
        rate_hz: Annotated[float, Query(gt=0, le=settings.max_sse_hz)] = 2.0,
        count: Annotated[int | None, Query(ge=1, le=1_000_000)] = None,
    ) -> AsyncIterator[dict]:
        """Fleet snapshots at ``rate_hz`` (server-sent events; ``count`` ends the stream)."""
        period = 1.0 / rate_hz
        sent = 0
        next_t = time.monotonic()
        while count is None or sent < count:
            yield {"t": time.time(), "vehicles": service.vehicles()}
            sent += 1
            next_t += period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))

    install_docs(app)
    install_console(app, service, settings, auth)
    install_metrics(app, service, auth)
    install_plans(app, service, auth, {**denied, **missing})
    # Outside every route, so a refusal (401, 413, a stream cap) comes before the body is read.
    slots = StreamSlots(per_client=settings.max_streams_per_client, total=settings.max_streams)
    app.state.stream_slots = slots  # the streams open now, for whoever asks (the tests)
    app.add_middleware(
        Guard,
        token=settings.token,
        max_body_bytes=settings.max_body_bytes,
        protected=protected_routes(lambda: app.router.routes, authorized),
        stream_paths=frozenset({TELEMETRY_PATH, CONSOLE_LIVE_PATH}),
        slots=slots,
    )
    return app


def _out(row: MissionRow) -> dict:
    return {
        "id": row.id,
        "state": row.state,
        "reason": row.reason,
        "arrived": row.arrived,
        "vehicles": row.vehicles,
        "progress": row.progress,
        "created_s": row.created_s,
        "started_s": row.started_s,
        "ended_s": row.ended_s,
        "updated_s": row.updated_s,
        "log": f"/missions/{row.id}/log",
        "request": row.request,
    }


EXAMPLE_FENCE = {
    "type": ["alt_max", "circle", "polygon"],
    "alt_max_m": 60.0,
    "radius_m": 400.0,
    "margin_m": 2.0,
    "action": "hold",
    "zones": [
        {
            "kind": "circle",
            "frame": "geodetic",
            "lat_deg": -35.3625,
            "lon_deg": 149.1652,
            "radius_m": 20.0,
            "inclusion": False,
        },
    ],
}
"""An example PUT /fence body (OpenAPI): a 400 m circle about home, a 60 m ceiling and a
20 m exclusion circle."""


def _path(body: MissionIn, home) -> PathSpec:
    """The body's waypoints in the mission frame (altitudes default to the take-off's)."""
    points = []
    for w in body.path or ():
        alt = body.altitude_m if w.alt_m is None else w.alt_m
        if isinstance(w, WaypointGeo):
            enu = geodetic_to_enu(w.lat, w.lon, home.alt_m + alt, home)
        else:
            enu = np.array([w.east_m, w.north_m, alt])
        points.append(Waypoint(enu, speed_mps=w.speed_mps, loiter_s=w.loiter_s))
    asked = body.path_shaping
    shaping = PathShaping() if asked is None else PathShaping(**asked.model_dump())
    return PathSpec(tuple(points), shaping)


def _request(service: SwarmService, body: MissionIn) -> MissionRequest:
    """The body as a MissionRequest in the mission frame; the laws' own checks run here."""
    home = service.home
    if home is None:
        raise ConflictError("no vehicle has reported its home yet: the swarm has no frame")
    # pydantic has checked types and keys; the codec runs the laws' own checks, its errors
    # naming the group (params.potential: ...) or the obstacle (obstacles[2]: ...).
    try:
        groups = {name: group.model_dump() for name, group in body.params if group is not None}
        params = params_from_record(groups)
        obstacles = obstacles_from_records([o.model_dump() for o in body.obstacles])
    except RecordError as e:
        raise RequestError(str(e)) from e
    path, fence = None, None
    notes: tuple[str, ...] = ()
    altitude_m: float = body.altitude_m
    on_arrival: str = body.on_arrival
    if body.plan is not None:
        asked = plan_mission(
            body.plan,
            home=home,
            base_fence=service.fence,
            params=params,
            altitude_m=altitude_m,
            on_arrival=on_arrival,
        )
        path, fence, notes = asked.path, asked.fence, asked.notes
        altitude_m, on_arrival = asked.altitude_m, asked.on_arrival
    elif body.path is not None:
        path = _path(body, home)
    if path is not None:
        goal = path.waypoints[-1].position_enu_m
    else:
        g = body.goal
        if isinstance(g, GoalGeo):
            goal = geodetic_to_enu(g.lat, g.lon, home.alt_m + g.alt_m, home)
        elif g is not None:  # the model's validator: one of goal, path and plan
            goal = np.array([g.east_m, g.north_m, g.alt_m])
    return MissionRequest(
        goal_enu_m=goal,
        path=path,
        params=params,
        obstacles=obstacles,
        vehicles=None if body.vehicles is None else tuple(body.vehicles),
        on_arrival=on_arrival,
        altitude_m=altitude_m,
        fence=fence,
        notes=notes,
        name=body.name,
        record=body.model_dump(mode="json"),
    )
