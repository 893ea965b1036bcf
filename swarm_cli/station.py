"""``swarm gcs``, ``swarm keys`` and ``swarm ping``: the ground station's commands."""

from __future__ import annotations

import argparse
from pathlib import Path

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
    g.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="K",
        help="fly the swarm from K processes: this one flies the first share of the udpout "
        "links and runs the mission, K - 1 workers (swarm agent) fly the others over the mesh; "
        "a worker that dies is started again (default 1: one process)",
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
    shares = [urls]
    if args.workers != 1:
        from gcs.workers import shard_links

        shares = shard_links(urls, args.workers)
        total = sum(map(len, shares))
        if args.count != total:
            raise GcsError(
                f"--workers flies every link: --count must be the {total} links given, "
                f"not {args.count}"
            )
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
            GroundStation(shares[0], position_hz=args.rate, signing_key=signing_key_of(args))
        )
        mesh = stack.enter_context(
            Mesh(args.swarm_id, listen=zenoh_listen, connect=args.zenoh_connect)
        )
        count = args.count if len(shares) == 1 else len(shares[0])
        pool = board = None
        if len(shares) > 1:
            pool, board = _start_workers(stack, args, shares, mesh, zenoh_listen)
        gs.wait_for(
            lambda: len(gs.vehicles) >= count and all(v.home for v in gs.vehicles),
            timeout_s=args.timeout,
            what=f"{count} vehicles",
        )
        vehicles = sorted(gs.vehicles, key=lambda v: v.agent_id)[:count]
        telemetry = mission = None
        if args.out or bus is not None:  # recorded, watched live, or both
            sink: Any = _Discard()
            start_ns = time.time_ns()
            if args.out:
                own = Path(args.out) / ("run.mcap" if pool is None else "parts/central.mcap")
                sink = rec = stack.enter_context(Recorder.create(own))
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
            ready_elsewhere=None if board is None else board.ready,
        )
        if telemetry is not None:
            mission.log_start_ns = start_ns  # the workers' parts go on this timeline
        stop = Stop.install(mission.abort)
        try:
            if pool is None or board is None:
                result = mission.run(timeout_s=args.timeout)
            else:
                result = _fly_with_workers(gs, mission, pool, board, args.timeout)
        finally:
            stop.restore()
            if pool is not None:
                pool.stop()  # they follow the mission's end, then exit
        if telemetry is not None and mission.telemetry is not None:
            telemetry.finish(
                mission.clock_s,
                aborted=None if result.state == "done" else result.reason or result.state,
            )
        if mission.log_error:
            print(f"swarm gcs: the log is incomplete: {mission.log_error}", file=sys.stderr)
    if pool is not None and args.out:
        _merge_parts(Path(args.out), pool)
    print(
        f"mission {s.name}: {result.state}"
        + (" (arrived)" if result.arrived else "")
        + (f" ({result.reason})" if result.reason else "")
    )
    return 0 if result.state == "done" else 1


def _start_workers(stack, args, shares, mesh, zenoh_listen):
    """The workers of ``--workers``: started now (they wait for the mission on the mesh),
    ended with ``stack``; the pool and the board the central mission watches them by."""

    from gcs.workers import WorkerBoard
    from swarm_cli.workers import WorkerPool

    if args.zenoh_connect:
        connect = args.zenoh_connect[0]  # a router: everyone meets there
    else:
        connect = zenoh_listen[0].replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")
    extra = []
    if getattr(args, "signing_key", None):
        extra += ["--signing-key", args.signing_key]
    for name in ("latency", "jitter", "loss"):
        if getattr(args, name):
            extra += [f"--{name}", str(getattr(args, name))]
    if args.k_nearest is not None:
        extra += ["--k-nearest", str(args.k_nearest)]
    extra += ["--seed", str(args.seed)]
    out_dir = None
    if args.out:
        out_dir = Path(args.out) / "parts"
        out_dir.mkdir(parents=True, exist_ok=True)
    pool = WorkerPool(
        shares,
        connect=connect,
        swarm_id=args.swarm_id,
        timeout_s=args.timeout,
        out_dir=out_dir,
        extra_args=extra,
    )
    board = WorkerBoard(mesh, pool.indices, mission_id=args.swarm_id)
    stack.callback(board.close)
    stack.callback(pool.stop, 5.0)  # on any way out, none is left running
    pool.start()
    return pool, board


def _fly_with_workers(gs, mission, pool, board, timeout_s: float):
    """``mission.run`` with the workers watched ten times a second: one that died is
    started again, and their coming and going is an event of the mission."""
    import time

    from flightlog import foxglove as fx

    mission.start(timeout_s=timeout_s)
    next_watch = 0.0
    try:
        while mission.poll():
            gs.pump(0.01)
            if time.monotonic() >= next_watch:
                next_watch = time.monotonic() + 0.1
                for index, alive in board.pending_changes():
                    level = fx.LOG_INFO if alive else fx.LOG_WARNING
                    word = "up" if alive else "down"
                    mission.say(mission.clock_s, level, f"worker {index} {word}")
                pool.poll(mission, board)
    finally:
        result = mission.finish()
    return result


def _merge_parts(out: Path, pool) -> None:
    """The central part's and the workers' logs, merged into ``out``/run.mcap; the parts are
    removed once the merged file holds every message of theirs."""
    import shutil
    import sys

    from flightlog.merge import MergeError, merge_logs

    parts = [p for p in [out / "parts" / "central.mcap", *pool.outputs()] if p.exists()]
    try:
        report = merge_logs(out / "run.mcap", parts)
    except MergeError as e:
        print(f"swarm gcs: the log parts were kept in {out / 'parts'}: {e}", file=sys.stderr)
        return
    for warning in report.warnings:
        print(f"swarm gcs: merging the log: {warning}", file=sys.stderr)
    shutil.rmtree(out / "parts", ignore_errors=True)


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
