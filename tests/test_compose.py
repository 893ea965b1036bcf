"""docker-compose.yml checked without a Docker engine: it parses, its commands are ours, it agrees.

There is no Docker engine here, so this is what can be proven: the file is
valid YAML with the services the README promises, every command of ours
parses with our own CLI parser exactly as written, ports and Zenoh
endpoints agree across services, and the topology is the one `swarm up`
builds (the same vehicles, ports, scenario and API port).
"""

import tomllib
from pathlib import Path

import pytest
import yaml

from gcs.mavlink.links import expand
from swarm_cli.main import build_parser

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def compose():
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def _args(service: dict):
    command = service["command"]
    assert isinstance(command, list), "commands are lists: no shell word-splitting surprises"
    return build_parser().parse_args(command)


def test_the_services_and_their_dependencies(compose):
    services = compose["services"]
    assert set(services) == {"zenoh", "sitl", "gcs"}
    assert services["zenoh"]["image"].startswith("eclipse/zenoh:")
    for name in ("sitl", "gcs"):
        assert services[name]["build"] == "."
        assert services[name]["healthcheck"]["test"][0] == "CMD"
    deps = services["gcs"]["depends_on"]
    assert deps["sitl"]["condition"] == "service_healthy"
    assert deps["zenoh"]["condition"] == "service_started"
    assert "runs" in compose["volumes"]
    assert services["gcs"]["volumes"] == ["runs:/data"]
    dockerfile = (REPO / "Dockerfile").read_text()
    assert 'ENTRYPOINT ["swarm"]' in dockerfile
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    include = pyproject["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = [p.rstrip("*") for p in include]
    assert "swarm_mavlink" in packages
    for package in packages:  # every package the wheel ships is in the image
        assert f"COPY {package} " in dockerfile


def test_every_command_parses_with_our_cli_and_the_ports_agree(compose):
    services = compose["services"]
    sitl, gcs = _args(services["sitl"]), _args(services["gcs"])
    assert sitl.handler.__module__ == "swarm_cli.sitl"
    assert gcs.handler.__module__ == "swarm_cli.station"
    assert sitl.bind == "0.0.0.0"  # reachable from the gcs container
    vehicle_ports = [int(u.rsplit(":", 1)[1]) for url in gcs.vehicle for u in expand(url)]
    assert vehicle_ports == list(range(sitl.base_port, sitl.base_port + sitl.count))
    assert all(u.split(":")[1] == "sitl" for url in gcs.vehicle for u in expand(url))
    router = services["zenoh"]["command"]
    listen = router[router.index("--listen") + 1]
    assert gcs.zenoh_connect == [f"tcp/zenoh:{listen.rsplit(':', 1)[1]}"]
    api_host, api_port = gcs.api.rsplit(":", 1)
    assert api_host == "0.0.0.0"
    assert services["gcs"]["ports"] == [f"127.0.0.1:{api_port}:{api_port}"]
    assert "SWARM_API_TOKEN" in services["gcs"]["environment"]  # 0.0.0.0 needs a token
    health = " ".join(services["gcs"]["healthcheck"]["test"])
    assert f"127.0.0.1:{api_port}/healthz" in health
    ping = _args({"command": services["sitl"]["healthcheck"]["test"][2:]})
    assert [int(u.rsplit(":", 1)[1]) for u in expand(ping.url)] == vehicle_ports


def test_the_same_topology_as_swarm_up(compose):
    from swarm_cli.up import sitl_command

    up = build_parser().parse_args(["up"])
    sitl = _args(compose["services"]["sitl"])
    gcs = _args(compose["services"]["gcs"])
    ours = build_parser().parse_args(sitl_command(up)[3:])  # after "python -m swarm_cli"
    for field in ("count", "base_port", "scenario"):
        assert getattr(ours, field) == getattr(sitl, field), field
    assert up.api.rsplit(":", 1)[1] == gcs.api.rsplit(":", 1)[1]
    assert up.rate == gcs.rate


def test_swarm_up_starts_its_sitl_as_the_autopilot_asked():
    from swarm_cli.up import sitl_command

    for argv, autopilot in ((["up"], "ardupilot"), (["up", "--autopilot", "px4"], "px4")):
        up = build_parser().parse_args(argv)
        assert build_parser().parse_args(sitl_command(up)[3:]).autopilot == autopilot
