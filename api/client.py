"""A small client of the REST API (httpx), for ``swarm mission``, ``swarm demo`` and scripts."""

from __future__ import annotations

import os
from pathlib import Path

import httpx

from api.settings import TOKEN_ENV
from gcs.errors import GcsError

URL_ENV = "SWARM_API_URL"


class ApiError(GcsError):
    """The API answered with an error (or could not be reached); carries the status."""

    def __init__(self, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.status = status


class ApiClient:
    """Calls the API at ``base_url`` with the bearer ``token`` (default: $SWARM_API_TOKEN)."""

    def __init__(
        self, base_url: str | None = None, *, token: str | None = None, timeout_s: float = 10.0
    ) -> None:
        self.base_url = (base_url or os.environ.get(URL_ENV) or "http://127.0.0.1:8000").rstrip("/")
        token = token if token is not None else os.environ.get(TOKEN_ENV)
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url, headers=headers, timeout=timeout_s)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> ApiClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _call(self, method: str, path: str, **kw) -> httpx.Response:
        try:
            r = self._http.request(method, path, **kw)
        except httpx.HTTPError as e:
            raise ApiError(f"cannot reach the API at {self.base_url}: {e}") from e
        if r.status_code >= 400:
            try:
                detail = r.json().get("detail", r.text)
            except ValueError:
                detail = r.text
            if isinstance(detail, list):  # pydantic's field errors
                detail = "; ".join(
                    f"{'.'.join(map(str, d.get('loc', [])))}: {d.get('msg')}" for d in detail
                )
            raise ApiError(f"{method} {path}: {r.status_code} {detail}", r.status_code)
        return r

    def health(self) -> dict:
        return self._call("GET", "/healthz").json()

    def vehicles(self) -> list[dict]:
        return self._call("GET", "/vehicles").json()

    def start(self, body: dict) -> dict:
        return self._call("POST", "/missions", json=body).json()

    def mission(self, mission_id: str) -> dict:
        return self._call("GET", f"/missions/{mission_id}").json()

    def missions(self, limit: int = 100) -> list[dict]:
        return self._call("GET", "/missions", params={"limit": limit}).json()

    def abort(self, mission_id: str) -> dict:
        return self._call("POST", f"/missions/{mission_id}/abort").json()

    def plan(self, mission_id: str) -> dict:
        """The route the mission flew, as a QGroundControl plan (JSON object)."""
        return self._call("GET", f"/missions/{mission_id}/plan").json()

    def fence(self) -> dict:
        return self._call("GET", "/fence").json()

    def set_fence(self, record: dict) -> dict:
        return self._call("PUT", "/fence", json=record).json()

    def download_log(self, mission_id: str, path: Path | str) -> Path:
        """The mission's MCAP into ``path`` (written to a .part file, renamed when complete)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part")
        try:
            with self._http.stream("GET", f"/missions/{mission_id}/log") as r:
                if r.status_code >= 400:
                    r.read()
                    raise ApiError(
                        f"GET /missions/{mission_id}/log: {r.status_code} {r.text}", r.status_code
                    )
                with tmp.open("wb") as f:
                    for chunk in r.iter_bytes():
                        f.write(chunk)
        except httpx.HTTPError as e:
            raise ApiError(f"cannot download the log from {self.base_url}: {e}") from e
        tmp.replace(path)
        return path


def mission_body(
    scenario,
    *,
    goal_enu_m=None,
    vehicles: list[int] | None = None,
    on_arrival: str = "hold",
    altitude_m: float = 10.0,
    path: list[dict] | None = None,
    plan: dict | None = None,
) -> dict:
    """A POST /missions body with a scenario's parameters, obstacles and (default) goal.

    The goal is relative to the swarm's home, which is the scenario's home when
    the service was started with it (``swarm up --scenario``). ``path`` (waypoints as
    the API takes them) flies a path instead; so does a scenario with a ``[[path]]``
    when neither a goal nor a path is given. ``plan`` (a QGroundControl plan's JSON) flies
    that plan, with the scenario's parameters and obstacles.
    """
    import numpy as np
    import orjson

    from swarm_core.codec import dataclass_to_record, obstacles_to_records, params_to_record

    body: dict = {}
    if plan is not None:
        body["plan"] = plan
    elif path is None and goal_enu_m is None and scenario.path is not None:
        path = [
            {
                "north_m": float(w.position_enu_m[1]),
                "east_m": float(w.position_enu_m[0]),
                "alt_m": float(w.position_enu_m[2]),
                "speed_mps": w.speed_mps,
                "loiter_s": w.loiter_s,
            }
            for w in scenario.path.waypoints
        ]
        body["path_shaping"] = dataclass_to_record(scenario.path.shaping)
    if path is not None:
        body["path"] = path
    elif plan is None:
        g = np.asarray(scenario.goal.position_enu_m if goal_enu_m is None else goal_enu_m, float)
        body["goal"] = {"north_m": float(g[1]), "east_m": float(g[0]), "alt_m": float(g[2])}
    body |= {
        "params": params_to_record(scenario.params),
        "obstacles": obstacles_to_records(scenario.obstacles),
        "on_arrival": on_arrival,
        "altitude_m": altitude_m,
        "name": scenario.name,
    }
    if vehicles is not None:
        body["vehicles"] = list(vehicles)
    return orjson.loads(orjson.dumps(body, option=orjson.OPT_SERIALIZE_NUMPY))
