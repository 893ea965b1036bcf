"""``swarm``: the project's one console script.

swarm_cli is the one composition root: every argparse parser, the signal
handling, process supervision and logging set-up live here, and nothing below
it knows about argparse. Each command module has ``register(subparsers)``;
this module only assembles them, so adding a subcommand never touches the
others. Heavy imports happen inside the command
handlers, which keeps ``swarm --help`` fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules exposing register(subparsers); later packages append theirs.
COMMAND_MODULES = (
    "swarm_cli.demo",
    "swarm_cli.scenario",
    "swarm_cli.station",
    "swarm_cli.logs",
    "swarm_cli.agent",
    "swarm_cli.sitl",
    "swarm_cli.up",
    "swarm_cli.mission",
    "swarm_cli.router",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Fly quadrotor swarms with the artificial-potential laws of "
        "'Cooperative Control of Swarms of Unmanned Aerial Vehicles'.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        return 130
    except _user_errors() as err:
        print(f"swarm {args.command}: error: {err}", file=sys.stderr)
        return 2
    except Exception as err:
        if type(err).__name__ == "Terminated":  # a signal: files were finished on the way out
            return 130 if str(err) == "Ctrl-C" else 143
        raise


def _user_errors() -> tuple[type[Exception], ...]:
    """The packages' error roots: bad input, reported in one line. Anything else is a bug
    and keeps its traceback."""
    from flightlog.errors import FlightLogError
    from gcs.errors import GcsError
    from scenarios.errors import ScenarioError
    from sitl_quad.errors import SitlError
    from swarm_core.errors import SwarmCoreError
    from swarm_mavlink.errors import SwarmMavlinkError

    return (
        FlightLogError,
        GcsError,
        ScenarioError,
        SitlError,
        SwarmCoreError,
        SwarmMavlinkError,
    )


if __name__ == "__main__":
    sys.exit(main())
