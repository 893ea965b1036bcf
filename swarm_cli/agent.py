"""``swarm agent``: vehicles' agents as a process of their own, anywhere on the Zenoh mesh.

The central part (``swarm gcs``) publishes the mission on
``swarm/<id>/mission`` once a second; this process waits for it, then flies
its vehicles (one or many: a second ground station sharing the swarm)
exactly as in-process agents would: it prepares them, publishes their
states, and commands each from what it heard. It follows the
central part's abort, judges arrival from its own vehicle and the agents it
hears, and then does what the mission says (hold, land, rtl).
"""

from __future__ import annotations

import argparse

from swarm_cli.options import (
    link_model_of,
    mesh_options,
    params_of,
    setup_logging,
    signing_key_of,
    signing_option,
)


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser(
        "agent",
        help="fly vehicles as standalone agents of a swarm (joins over Zenoh)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    a.add_argument(
        "--id",
        "--sysid",
        dest="ids",
        type=int,
        action="append",
        default=[],
        help="a vehicle to fly, by id (network * 256 + sysid; the sysid on a link without "
        "#net=K); repeatable",
    )
    a.add_argument(
        "--count",
        type=int,
        default=0,
        help="instead of --id: fly every vehicle on the links, waiting until this many are heard",
    )
    a.add_argument("--vehicle", action="append", default=[], metavar="URL", help="udpout:HOST:PORT")
    a.add_argument("--listen", action="append", default=[], metavar="URL", help="udpin:HOST:PORT")
    a.add_argument("--gcs-sysid", type=int, default=255, help="MAVLink sysid of this agent")
    a.add_argument("--swarm-id", default="swarm", help="Zenoh key chunk of the swarm")
    a.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT")
    a.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT")
    a.add_argument(
        "--timeout", type=float, default=600.0, help="wall seconds for the whole mission"
    )
    a.add_argument(
        "--out",
        metavar="FILE",
        help="record this process's part of the mission's log here (MCAP: its vehicles' "
        "/mavlink/raw, commands and fixes, its events), to merge with `swarm log merge`",
    )
    a.add_argument(
        "--worker",
        type=int,
        metavar="K",
        help="run as worker K of a `swarm gcs --workers` ground station (liveliness and "
        "status on the mesh)",
    )
    a.add_argument(
        "--stats",
        metavar="FILE",
        help="for benchmarks: write every command's time, latency and vehicle, and the "
        "MAVLink counters once a second, to FILE (.npz) at the end",
    )
    mesh_options(a)
    signing_option(a)
    a.set_defaults(handler=_agent)


def _agent(args: argparse.Namespace) -> int:
    import contextlib
    import logging
    import queue

    from gcs.errors import LinkError
    from gcs.mavlink.station import GroundStation
    from gcs.mesh import Mesh
    from gcs.mission import MissionError, SwarmMission
    from gcs.workers import StatusBeat
    from swarm_cli.signals import Stop

    setup_logging()
    log = logging.getLogger("gcs.agent")
    bad = [i for i in args.ids if not (1 <= i % 256 <= 254 and i < 65536)]
    if bad:
        raise LinkError(f"--id must be network * 256 + sysid with sysid 1-254, got {bad}")
    if bool(args.ids) == bool(args.count):
        raise LinkError("give the vehicles to fly: --id (repeatable) or --count, not both")
    if args.count < 0:
        raise LinkError(f"--count must be positive, got {args.count}")
    ids = sorted(set(args.ids))
    if not args.zenoh_listen and not args.zenoh_connect:
        raise LinkError("a standalone agent needs --zenoh-connect (or --zenoh-listen)")
    link_model = link_model_of(args)
    records: queue.SimpleQueue[dict] = queue.SimpleQueue()
    with contextlib.ExitStack() as stack:
        gs = stack.enter_context(
            GroundStation(
                args.vehicle + args.listen,
                sysid=args.gcs_sysid,
                signing_key=signing_key_of(args),
            )
        )
        mesh = stack.enter_context(
            Mesh(args.swarm_id, listen=args.zenoh_listen, connect=args.zenoh_connect)
        )
        if args.worker is not None:
            mesh.worker(args.worker)  # the central part sees this process come and go
        subscription = mesh.on_mission(records.put)
        if args.count:
            gs.wait_for(
                lambda: sum(1 for v in gs.vehicles if v.home) >= args.count,
                timeout_s=args.timeout,
                what=f"{args.count} vehicles",
            )
            ids = sorted(v.agent_id for v in gs.vehicles if v.home)[: args.count]
        else:
            gs.wait_for(
                lambda: {v.agent_id for v in gs.vehicles if v.home} >= set(ids),
                timeout_s=args.timeout,
                what=f"vehicle(s) {ids}",
            )
        vehicles = sorted((v for v in gs.vehicles if v.agent_id in ids), key=lambda v: v.agent_id)
        mission = None
        made_from: dict = {}
        beat = None if args.worker is None else StatusBeat(mesh, args.worker, ids, vehicles)

        def next_mission() -> bool:
            nonlocal mission
            if beat is not None:
                beat.waiting(gs.now_s())
            while mission is None:
                try:
                    record = records.get_nowait()
                except queue.Empty:
                    return False
                if not isinstance(record, dict) or record.get("state") not in (
                    "preparing",
                    "flying",
                ):
                    continue  # a finished mission, or one between states
                try:
                    mission = SwarmMission.from_record(
                        gs,
                        mesh,
                        vehicles,
                        record,
                        link_model=link_model,
                        adjust_params=lambda p: params_of(args, p),
                        judges_arrival=args.worker is None,
                    )
                except MissionError as e:
                    log.warning("ignoring a mission record: %s", e)
                    continue
                made_from.update(record)
            return True

        gs.wait_for(next_mission, timeout_s=args.timeout, what="a mission on the mesh")
        assert mission is not None  # next_mission is true only once it has set one
        mesh.release(subscription)  # the mission follows the central part from here
        gs.set_position_rate(1.0 / mission.period_s)
        rec = None
        if args.out:
            from gcs.workers import log_start_ns, record_worker

            who = f"worker {args.worker}" if args.worker is not None else f"agent {ids}"
            start_ns = log_start_ns(made_from)
            rec = record_worker(stack, gs, mission, args.out, start_ns=start_ns, who=who)
        if beat is not None:
            beat.follow(mission)
        log.info("agents %s: mission %s (%s)", ids, mission.mission_id, mission.name)
        stats = None
        if args.stats:
            from gcs.workers import ProcessStats

            stats = ProcessStats(gs, mission, rec)
        stop = Stop.install(mission.abort)
        try:
            if beat is None and stats is None:
                result = mission.run(timeout_s=args.timeout)
            else:  # mission.run, telling the central part where the vehicles are as it goes
                mission.start(timeout_s=args.timeout)
                try:
                    while mission.poll():
                        if beat is not None:
                            beat.send(mission, changed_only=True)
                        if stats is not None:
                            stats.sample()
                        gs.pump(0.01)
                finally:
                    result = mission.finish()
                    if beat is not None:
                        beat.send(mission)  # the last word: its end
        finally:
            stop.restore()
        if mission.telemetry is not None:
            mission.telemetry.finish(mission.clock_s, aborted=None)
        if stats is not None:
            stats.save(args.stats)
    print(
        f"agent {','.join(map(str, ids))}: {result.state}"
        + (" (arrived)" if result.arrived else "")
        + (f" ({result.reason})" if result.reason else "")
    )
    return 0 if result.state == "done" else 1
