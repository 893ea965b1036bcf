"""``swarm gcs``, ``swarm keys`` and ``swarm ping``: the ground station's commands."""

from __future__ import annotations

import argparse

from swarm_cli.options import (
    foxglove_address_of,
    foxglove_option,
    link_model_of,
    mesh_options,
    params_of,
    service_options,
    setup_logging,
    signing_key_of,
    signing_option,
)


def register(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser(
        "gcs",
        help="fly a swarm mission A to B over MAVLink (agents talk over Zenoh)",
        description="Connect to the vehicles, take them off and fly the scenario's mission "
        "with one agent per vehicle; agents hear each other only over the Zenoh mesh.",
    )
    g.add_argument(
        "--vehicle",
        action="append",
        default=[],
        metavar="URL",
        help="udpout:HOST:PORT (a PORT1-PORT2 range is one link per port); repeatable",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="URL",
        help="udpin:HOST:PORT, one port for several vehicles; repeatable",
    )
    g.add_argument("--count", type=int, help="vehicles to wait for (one mission, no --api)")
    g.add_argument("--scenario", help="goal, parameters, obstacles and home (no --api)")
    g.add_argument("--altitude", type=float, default=10.0, help="take-off altitude, m")
    g.add_argument("--swarm-id", default="swarm", help="Zenoh key chunk of this swarm")
    g.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT")
    g.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT")
    g.add_argument("--out", metavar="DIR", help="record run.mcap here (with /mavlink/raw)")
    g.add_argument("--timeout", type=float, default=600.0, help="wall seconds before giving up")
    g.add_argument(
        "--rate", type=float, default=10.0, help="control rate, Hz of vehicle time (default 10)"
    )
    g.add_argument(
        "--on-arrival", choices=("hold", "land", "rtl"), default="hold", help="then what"
    )
    g.add_argument(
        "--no-join",
        action="store_true",
        help="fly only the first COUNT vehicles (default: vehicles found later join)",
    )
    mesh_options(g)
    service_options(g)
    foxglove_option(g)
    signing_option(g)
    g.set_defaults(handler=_gcs)
    keys = sub.add_parser("keys", help="MAVLink 2 signing keys")
    kv = keys.add_subparsers(dest="verb", metavar="VERB", required=True)
    gen = kv.add_parser("generate", help="a new random fleet key in FILE (mode 0600)")
    gen.add_argument("file")
    gen.set_defaults(handler=_keys_generate)
    ping = sub.add_parser(
        "ping", help="wait for a vehicle's HEARTBEAT on a link (health checks, set-up)"
    )
    ping.add_argument("url", help="udpout:HOST:PORT (a range: every port must answer)")
    ping.add_argument("--timeout", type=float, default=5.0, help="seconds (default 5)")
    ping.add_argument("--signing-key", metavar="FILE", help="the fleet key, if signing is on")
    ping.set_defaults(handler=_ping)


def _gcs(args: argparse.Namespace) -> int:
    import contextlib
    import sys
    import time
    from pathlib import Path
    from typing import Any

    from flightlog.live import Tee
    from flightlog.recorder import Recorder
    from gcs.errors import GcsError
    from gcs.mavlink.station import GroundStation
    from gcs.mesh import Mesh, default_listen
    from gcs.mission import SwarmMission
    from gcs.rawlog import RawLog
    from scenarios import load_scenario
    from scenarios.record import scenario_telemetry
    from scenarios.runner import planned_route
    from swarm_cli.signals import Stop

    urls = args.vehicle + args.listen
    if args.api:
        if args.scenario or args.count:
            raise GcsError("--api serves missions over REST: leave out --scenario and --count")
        from swarm_cli.serving import serve_api

        return serve_api(args, urls)
    if not (args.scenario and args.count):
        raise GcsError("give --scenario and --count for one mission, or --api to serve")
    foxglove_at = foxglove_address_of(args)
    setup_logging()
    s = load_scenario(args.scenario)
    params = params_of(args, s.params)
    link_model = link_model_of(args)
    zenoh_listen = default_listen(args.zenoh_listen, args.zenoh_connect)
    with contextlib.ExitStack() as stack:
        bus = None
        if foxglove_at is not None:  # first: a port in use fails before the links open
            from flightlog.live import LiveBus
            from swarm_cli.serving import start_foxglove

            bus = LiveBus()
            stack.enter_context(start_foxglove(bus, *foxglove_at))
        gs = stack.enter_context(
            GroundStation(urls, position_hz=args.rate, signing_key=signing_key_of(args))
        )
        mesh = stack.enter_context(
            Mesh(args.swarm_id, listen=zenoh_listen, connect=args.zenoh_connect)
        )
        gs.wait_for(
            lambda: len(gs.vehicles) >= args.count and all(v.home for v in gs.vehicles),
            timeout_s=args.timeout,
            what=f"{args.count} vehicles",
        )
        vehicles = sorted(gs.vehicles, key=lambda v: v.agent_id)[: args.count]
        telemetry = mission = None
        if args.out or bus is not None:  # recorded, watched live, or both
            sink: Any = _Discard()
            start_ns = time.time_ns()
            if args.out:
                sink = rec = stack.enter_context(Recorder.create(Path(args.out) / "run.mcap"))
                # Mission time once the mission exists (it follows vehicle time, like the
                # telemetry, so a sped-up run has one timeline); wall time before that.
                raw = RawLog(
                    rec,
                    time_ns=lambda: (
                        time.time_ns()
                        if mission is None
                        else start_ns + round(mission.clock_s * 1e9)
                    ),
                    enabled=lambda: mission is None or mission.telemetry is not None,
                    on_failure=lambda error: (
                        None if mission is None else mission.recording_stopped(error)
                    ),
                )
                gs.tap(raw.write)
            if bus is not None:
                sink = Tee(sink, _BusSink(bus, args.swarm_id))
            telemetry = scenario_telemetry(
                sink,
                s,
                ids=[v.agent_id for v in vehicles],
                params=params,
                start_ns=start_ns,
                backend="mavlink",
                control_rate_hz=args.rate,
            )
        chosen = {v.key for v in vehicles}
        # As offline: a scenario the field alone would not bring home flies a planned path.
        found = planned_route(s, params)
        mission = SwarmMission(
            gs,
            mesh,
            vehicles,
            goal=s.goal,
            params=params,
            obstacles=s.obstacles,
            mission_home=s.home,
            altitude_m=args.altitude,
            rate_hz=args.rate,
            on_arrival=args.on_arrival,
            link_model=link_model,
            may_join=None if args.no_join else (lambda v: v.key not in chosen),
            telemetry=telemetry,
            mission_id=args.swarm_id,
            name=s.name,
            path=s.path if found is None else found.path,
            planned="" if found is None else found.reason,
        )
        stop = Stop.install(mission.abort)
        try:
            result = mission.run(timeout_s=args.timeout)
        finally:
            stop.restore()
        if telemetry is not None and mission.telemetry is not None:
            telemetry.finish(
                mission.clock_s,
                aborted=None if result.state == "done" else result.reason or result.state,
            )
        if mission.log_error:
            print(f"swarm gcs: the log is incomplete: {mission.log_error}", file=sys.stderr)
    print(
        f"mission {s.name}: {result.state}"
        + (" (arrived)" if result.arrived else "")
        + (f" ({result.reason})" if result.reason else "")
    )
    return 0 if result.state == "done" else 1


class _Discard:
    """The recorder of a mission flown live with no ``--out``: writes go nowhere."""

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        pass


class _BusSink:
    """Every topic of the one mission to the live bus, its fleet topics too: with no
    service there is no fleet snapshot, so the mission's own poses are the live ones."""

    def __init__(self, bus, mission: str) -> None:
        self.bus, self.mission = bus, mission

    def write(self, topic: str, schema_name: str, log_time_ns: int, message: dict) -> None:
        self.bus.publish(topic, schema_name, log_time_ns, message, mission=self.mission)


def _keys_generate(args: argparse.Namespace) -> int:
    from swarm_mavlink.signing import generate_key_file

    print(generate_key_file(args.file))
    return 0


def _ping(args: argparse.Namespace) -> int:
    from gcs.mavlink.links import expand
    from gcs.mavlink.station import GroundStation

    links = expand(args.url)
    with GroundStation(links, signing_key=signing_key_of(args)) as gs:
        try:
            gs.wait_for(
                lambda: len({v.link for v in gs.vehicles}) == len(links),
                timeout_s=args.timeout,
                what=f"a HEARTBEAT on each of {len(links)} link(s)",
            )
        except TimeoutError as e:
            heard = sorted({v.link for v in gs.vehicles})
            print(f"swarm ping: {e} (answered: {', '.join(heard) or 'none'})")
            return 1
        for v in sorted(gs.vehicles, key=lambda v: (v.link, v.sysid)):
            print(f"{v.link} sysid {v.sysid} id {v.agent_id}")
    return 0
