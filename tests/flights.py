"""What the mission tests share: a scenario's mission; sped-up SITL hosts and a station's vehicles.

The SITL + ground station + mission set-up was written out in test_gcs_mission,
test_gcs_mission_life, test_faults and test_safety_live alike, and the mission
from a scenario in test_mission_unit and test_mission_record too; here it is
once, so that every such test starts its hosts, waits for its vehicles and flies
a scenario the same way. Kept apart from ``helpers`` because it imports ``gcs``
(``helpers`` and ``sitl_client`` need only the simulator's side).
"""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sitl_client import FLIGHT_SPEEDUP, start_host

from gcs.mission import SwarmMission


def start_fleet(base: int, count: int, *extra: str, duration_s: int = 240) -> subprocess.Popen:
    """A ``swarm sitl`` host of ``count`` vehicles on ports ``base...``, sped up, settled in 1 s.

    ``extra``: more ``swarm sitl`` flags (``--scenario``, ``--home``, ``--out``...).
    End it with ``sitl_client.stop`` in a ``finally``.
    """
    return start_host(
        *("--count", str(count), "--base-port", str(base), "--settle-s", "1"),
        *("--speedup", FLIGHT_SPEEDUP, "--duration", str(duration_s)),
        *extra,
    )


def home_north_of(s, metres: float) -> str:
    """The ``swarm sitl --home`` flag of a host ``metres`` north of scenario ``s``'s home."""
    return f"--home={s.home.lat_deg + metres / 111_132.0},{s.home.lon_deg},{s.home.alt_m}"


def wait_vehicles(gs, count: int, *, timeout_s: float = 30.0, what: str | None = None) -> list:
    """Exactly ``count`` vehicles heard, each with its home, sorted by sysid.

    AssertionError (naming ``what``) after ``timeout_s``.
    """
    gs.wait_for(
        lambda: len(gs.vehicles) == count and all(v.home for v in gs.vehicles),
        timeout_s=timeout_s,
        what=what or f"{count} vehicles with homes",
    )
    return sorted(gs.vehicles, key=lambda v: v.sysid)


def scenario_mission(gs, mesh, vehicles, s, **overrides: Any) -> SwarmMission:
    """A mission flying scenario ``s`` (its goal or path, params, obstacles, home) at 10 m.

    ``overrides``: any other ``SwarmMission`` keyword, or one of those to replace.
    """
    kwargs: dict[str, Any] = {
        "goal": s.goal,
        "params": s.params,
        "obstacles": s.obstacles,
        "mission_home": s.home,
        "altitude_m": 10.0,
        "path": s.path,
    }
    kwargs.update(overrides)
    return SwarmMission(gs, mesh, vehicles, **kwargs)


@contextlib.contextmanager
def api_stack(
    data_dir: Path, token: str, scenario: str = "case2", sitl_args: tuple[str, ...] = ()
) -> Iterator[tuple[Any, Any]]:
    """Three SITL vehicles (sped up) at ``scenario``'s start (case II by default; more
    ``swarm sitl`` flags in ``sitl_args``) and a SwarmService behind a TestClient with
    ``token``, its history and logs in ``data_dir``: yields (client, scenario); the SITL
    host is ended on the way out."""
    from fastapi.testclient import TestClient
    from helpers import tcp_endpoint
    from sitl_client import free_ports, stop

    from api.app import create_app
    from api.settings import Settings
    from gcs.geofence import Geofence
    from gcs.history import MissionHistory
    from gcs.service import SwarmService
    from scenarios import load_scenario

    s = load_scenario(scenario)
    base = free_ports(3)
    host = start_fleet(base, 3, "--scenario", scenario, *sitl_args, duration_s=300)
    try:
        service = SwarmService(
            [f"udpout:127.0.0.1:{base}-{base + 2}"],
            history=MissionHistory(data_dir / "missions.sqlite3"),
            runs_dir=data_dir,
            zenoh_listen=[tcp_endpoint()],
            home=s.home,
            geofence=Geofence(radius_m=400.0, max_alt_m=100.0),
        )
        app = create_app(service, Settings(token=token, data_dir=data_dir))
        app.state.service = service  # for tests that reach behind the API (fault injection)
        with TestClient(app) as client:
            yield client, s
    finally:
        stop(host)
