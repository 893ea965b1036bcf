"""Shared test set-up: deterministic hypothesis settings and the ``e2e`` marker.

``make test-fast`` runs ``pytest -m "not e2e"``: the unit and property tests, in
about a minute. A test is e2e when it starts a process, opens a socket, runs
SITL or Zenoh, or flies whole missions for tens of seconds; ``make test`` (what
CI runs) runs everything. Whole e2e files are
listed in :data:`E2E_FILES` and marked here at collection, so their owners need
not remember a ``pytestmark``; in files that mix the two, the e2e tests carry
``@pytest.mark.e2e`` themselves. Polling, free ports and process clean-up shared
by the tests live in ``tests/helpers.py``.
"""

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "repo",
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,  # no replay of earlier failures: every run sees the same examples
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("repo")

E2E_FILES = (
    "test_api_fuzz.py",  # a SwarmService with its Zenoh session and UDP links
    "test_cli.py",  # `python -m swarm_cli ...` children
    "test_console.py",  # the web console in headless Chromium against `swarm up`
    "test_demo.py",  # `swarm demo`: the whole stack
    "test_failsafe.py",
    "test_foxglove_live.py",  # a Foxglove WebSocket client against `swarm up --foxglove`
    "test_fuzz.py",  # a SitlHost on UDP
    "test_gcs_agent.py",
    "test_gcs_mavlink.py",
    "test_gcs_mission.py",
    "test_gcs_mission_life.py",
    "test_large_swarms.py",  # no sockets, but whole flights of 100-250 vehicles: 30 s
    "test_layers.py",  # lint-imports children
    "test_mavproxy.py",
    "test_offline_pages.py",  # every served page in headless Chromium, loopback only
    "test_plots_large.py",  # `swarm log info` children
    "test_recorder.py",  # writer children killed mid-file, `swarm log` children
    "test_safety_live.py",
    "test_safety_paper.py",  # no sockets, but every paper case flown whole: 20 s
    "test_sitl_mavlink.py",
    "test_sitl_vehicle.py",  # a SitlHost on UDP
    "test_sitl_without_gcs.py",  # a child with gcs hidden, a SitlHost on UDP
)
"""Files whose every test (or nearly: unit tests among them run in ``make test`` only)
starts processes, opens sockets or runs SITL/Zenoh; and two whose offline flights are
too long for the inner loop (the paper's cases still fly in it, in test_paper_cases)."""


HEAVY_FILES = (
    "test_api_fuzz.py",
    "test_console.py",
    "test_demo.py",
    "test_flood_live.py",
    "test_large_swarms.py",
    "test_multihost.py",
    "test_offline_pages.py",
    "test_safety_live.py",
    "test_starved_live.py",
)
"""Files whose tests load a core by themselves (thirty-vehicle and 250-vehicle flights,
floods, a starved ground station, five namespace hosts, headless Chromium, the schema
fuzzer). ``make test`` runs the end-to-end tests two at a time (``pytest -m e2e -n 2
--dist loadgroup``): these share one group, so no two of them run at once, and every
other file is a group of its own, so its module-scoped stack is brought up once."""


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "e2e: starts processes, opens sockets, runs SITL/Zenoh or flies for long"
        " (left out by make test-fast)",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in E2E_FILES:
            item.add_marker(pytest.mark.e2e)
        group = "heavy" if item.path.name in HEAVY_FILES else item.path.name
        item.add_marker(pytest.mark.xdist_group(group))
