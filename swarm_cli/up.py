"""``swarm up``: the embedded stack in one process tree, ready for REST missions.

A ``swarm sitl`` host (a child process), and in this process the ground
station with its agents, the Zenoh peer and the API (and, with ``--foxglove
HOST:PORT``, a Foxglove WebSocket server of the live topics). SIGTERM or Ctrl-C
stops the API (uvicorn's graceful shutdown), brakes any flying vehicle to a
hold, finishes every log, and ends the SITL child by its pid, escalating to
kill. No router or database server is needed.
"""

from __future__ import annotations

import argparse

from swarm_cli.options import foxglove_option, mesh_options, service_options, signing_option


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "up",
        help="SITL swarm + ground station + API (+ Foxglove live) in one command",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_up_options(p)
    mesh_options(p)
    service_options(p)
    foxglove_option(p)
    signing_option(p)
    p.set_defaults(handler=run, api="127.0.0.1:8000")


def add_up_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--count", type=int, default=3, help="simulated vehicles (default 3)")
    p.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="the SITL vehicles answer as ArduCopter (default) or PX4 (swarm sitl --autopilot)",
    )
    p.add_argument("--scenario", default="case2", help="spawn positions and home (default case2)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated time per wall time")
    p.add_argument("--base-port", type=int, default=14561, help="UDP port of vehicle 1")
    p.add_argument("--swarm-id", default="swarm", help="Zenoh key chunk of the swarm")
    p.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT")
    p.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT")
    p.add_argument("--rate", type=float, default=10.0, help="control rate, Hz (default 10)")
    p.add_argument("--battery-mah", metavar="MAH[,MAH...]", help="SITL pack capacity (swarm sitl)")
    p.add_argument("--battery-start-pct", metavar="PCT[,PCT...]", help="SITL charge at start, %%")
    p.add_argument(
        "--sitl-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="SITL start-up parameter, as swarm sitl --param (e.g. BATT_FS_LOW_ACT=2)",
    )


def sitl_command(args: argparse.Namespace) -> list[str]:
    """The SITL child's command line (also what docker compose's sitl service runs)."""
    import sys

    return [
        sys.executable,
        "-m",
        "swarm_cli",
        "sitl",
        *("--count", str(args.count), "--base-port", str(args.base_port)),
        *("--autopilot", getattr(args, "autopilot", "ardupilot")),
        *("--scenario", args.scenario, "--speedup", f"{args.speedup:g}"),
        *(("--signing-key", args.signing_key) if getattr(args, "signing_key", None) else ()),
        *(("--battery-mah", args.battery_mah) if getattr(args, "battery_mah", None) else ()),
        *(
            ("--battery-start-pct", args.battery_start_pct)
            if getattr(args, "battery_start_pct", None)
            else ()
        ),
        *(a for item in getattr(args, "sitl_param", []) for a in ("--param", item)),
    ]


def run(args: argparse.Namespace) -> int:
    import os
    import subprocess
    import sys
    from pathlib import Path

    from gcs.errors import GcsError
    from scenarios import load_scenario
    from swarm_cli.options import foxglove_address_of
    from swarm_cli.process import stop_process
    from swarm_cli.serving import serve_api

    if not 1 <= args.count <= 254:
        raise GcsError(f"--count must be 1-254 (one MAVLink network), got {args.count}")
    foxglove_address_of(args)  # a bad --foxglove fails before the SITL child starts
    scenario = load_scenario(args.scenario)
    if scenario.state.n < args.count:
        raise GcsError(
            f"scenario {scenario.name} has {scenario.state.n} start positions, "
            f"fewer than --count {args.count}"
        )
    repo = str(Path(__file__).resolve().parent.parent)
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join(filter(None, [repo, os.environ.get("PYTHONPATH")]))
    )
    sitl = subprocess.Popen(sitl_command(args), env=env, stdin=subprocess.DEVNULL)
    last = args.base_port + args.count - 1
    try:
        return serve_api(args, [f"udpout:127.0.0.1:{args.base_port}-{last}"], home=scenario.home)
    finally:
        stop_process(sitl)
        print("swarm up: stopped", file=sys.stderr)
