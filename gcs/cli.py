"""``swarm log``: review recorded runs (info, plot, export, compare) and recover killed ones."""

from __future__ import annotations

import argparse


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
    _mesh_options(g)
    service_options(g)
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
    p = sub.add_parser("log", help="review and recover MCAP logs of runs")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    info = verbs.add_parser("info", help="duration, vehicles, topics, outcome, key figures")
    info.add_argument("file")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(handler=_info)
    plot = verbs.add_parser(
        "plot",
        help="the paper's kinds of figures, as PNG files (bands and a colour map for large swarms)",
    )
    plot.add_argument("file")
    plot.add_argument("-o", "--out", required=True, metavar="DIR")
    plot.set_defaults(handler=_plot)
    export = verbs.add_parser("export", help="one CSV per topic family")
    export.add_argument("file")
    export.add_argument("--csv", required=True, metavar="DIR")
    export.set_defaults(handler=_export)
    compare = verbs.add_parser("compare", help="the figures of two runs side by side")
    compare.add_argument("a")
    compare.add_argument("b")
    compare.add_argument("--json", action="store_true")
    compare.set_defaults(handler=_compare)
    recover = verbs.add_parser("recover", help="rewrite a truncated file with every complete chunk")
    recover.add_argument("src", metavar="IN")
    recover.add_argument("dst", metavar="OUT")
    recover.set_defaults(handler=_recover)


def service_options(p: argparse.ArgumentParser) -> None:
    """``--api`` and what the REST service needs (shared with ``swarm up``)."""
    a = p.add_argument_group("REST service (instead of one --scenario mission)")
    a.add_argument("--api", metavar="HOST:PORT", help="serve the REST API (e.g. 127.0.0.1:8000)")
    a.add_argument("--token-file", metavar="FILE", help="bearer token (else $SWARM_API_TOKEN)")
    a.add_argument("--data-dir", default="runs", metavar="DIR", help="mission logs (default runs)")
    a.add_argument("--db", metavar="FILE", help="mission history (default DIR/missions.sqlite3)")
    a.add_argument(
        "--home", metavar="LAT,LON,ALT", help="origin of the mission frame (default: first home)"
    )
    a.add_argument("--geofence-radius", type=float, default=500.0, metavar="M")
    a.add_argument("--geofence-alt", type=float, default=120.0, metavar="M")


def signing_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing with the fleet key (swarm keys generate FILE)",
    )


def _mesh_options(p: argparse.ArgumentParser) -> None:
    """The section V sensing options (beyond the scenario's range), shared with ``swarm agent``."""
    m = p.add_argument_group("mesh model (the paper's section V future work)")
    m.add_argument("--latency", type=float, default=0.0, metavar="S", help="added delay, s")
    m.add_argument("--jitter", type=float, default=0.0, metavar="S", help="extra random delay")
    m.add_argument("--loss", type=float, default=0.0, metavar="P", help="state loss probability")
    m.add_argument(
        "--k-nearest", type=int, default=None, metavar="K", help="hear only the K nearest"
    )
    m.add_argument("--seed", type=int, default=0, help="seed of the loss and jitter draws")


def link_model_of(args: argparse.Namespace):
    from gcs.sensing import LinkModel

    return LinkModel(latency_s=args.latency, jitter_s=args.jitter, loss=args.loss, seed=args.seed)


def params_of(args: argparse.Namespace, params):
    """The scenario's parameters with ``--k-nearest`` applied."""
    import dataclasses

    if args.k_nearest is None:
        return params
    sensing = dataclasses.replace(params.sensing, k_nearest=args.k_nearest)
    return dataclasses.replace(params, sensing=sensing)


def _gcs(args: argparse.Namespace) -> int:
    import contextlib
    import logging
    import sys
    import time
    from pathlib import Path

    from gcs.errors import GcsError, RecorderError
    from gcs.mavlink.station import GroundStation
    from gcs.mesh import Mesh
    from gcs.mission import SwarmMission
    from gcs.recorder import Recorder
    from gcs.telemetry import SwarmTelemetry
    from scenarios import load_scenario
    from swarm_cli.signals import Stop

    urls = args.vehicle + args.listen
    if args.api:
        if args.scenario or args.count:
            raise GcsError("--api serves missions over REST: leave out --scenario and --count")
        from api.serve import serve  # the CLI is the edge: it may wire the API in

        return serve(args, urls)
    if not (args.scenario and args.count):
        raise GcsError("give --scenario and --count for one mission, or --api to serve")
    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(message)s"
    )
    s = load_scenario(args.scenario)
    params = params_of(args, s.params)
    link_model = link_model_of(args)
    zenoh_listen = args.zenoh_listen or ([] if args.zenoh_connect else ["tcp/127.0.0.1:7447"])
    with contextlib.ExitStack() as stack:
        gs = stack.enter_context(
            GroundStation(
                args.vehicle + args.listen, position_hz=args.rate, signing_key=signing_key_of(args)
            )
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
        telemetry = None
        if args.out:
            rec = stack.enter_context(Recorder.create(Path(args.out) / "run.mcap"))
            start_ns = time.time_ns()

            clock = {"mission": None}

            def raw(direction, link, sysid, msg, packet: bytes) -> None:
                # Mission time once the mission exists (it follows vehicle time, like the
                # telemetry, so a sped-up run has one timeline); wall time before that.
                m = clock["mission"]
                if clock.get("failed") or (m is not None and m.telemetry is None):
                    return  # recording failed (reported once): the mission flies on
                now = time.time_ns() if m is None else start_ns + round(m.clock_s * 1e9)
                try:
                    rec.write_mavlink(now, direction, link.name, sysid, msg, packet)
                except RecorderError as e:
                    logging.getLogger("gcs").error("recording stopped: %s", e)
                    clock["failed"] = True
                    if m is not None:
                        m.log_error, m.telemetry = str(e), None

            gs.on_message.append(
                lambda link, r, msg: raw(
                    "in", link, msg.get_srcSystem(), msg, bytes(msg.get_msgbuf())
                )
            )
            for link in gs.links.values():
                link.on_send = lambda link, buf, msg, sysid: raw("out", link, sysid, msg, buf)
            telemetry = SwarmTelemetry(
                rec,
                ids=[v.agent_id for v in vehicles],
                params=params,
                goal=s.goal,
                obstacles=s.obstacles,
                home=s.home,
                start_ns=start_ns,
                name=s.name,
                description=s.description,
                source=str(s.source),
                backend="mavlink",
                control_rate_hz=args.rate,
            )
        chosen = {v.key for v in vehicles}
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
        )
        if telemetry is not None:
            clock["mission"] = mission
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


def signing_key_of(args: argparse.Namespace) -> bytes | None:
    """The fleet key from ``--signing-key FILE`` (None: signing off)."""
    from gcs.mavlink.signing import load_key

    return None if getattr(args, "signing_key", None) is None else load_key(args.signing_key)


def _keys_generate(args: argparse.Namespace) -> int:
    from gcs.mavlink.signing import generate_key_file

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


def _fmt(value, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return "never" if unit == "s" else "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}" + (f" {unit}" if unit else "")
    return f"{value}" + (f" {unit}" if unit else "")


def _info(args: argparse.Namespace) -> int:
    import json

    from gcs.logfile import read_run
    from gcs.review import info

    facts = info(read_run(args.file))
    if args.json:
        print(json.dumps(facts, indent=2))
        return 0
    print(f"{facts['file']}")
    print(f"  mission          {facts['mission']} ({facts['backend']} backend)")
    print(f"  duration         {_fmt(facts['duration_s'], 's', 2)}")
    print(f"  vehicles         {', '.join(map(str, facts['vehicles']))}")
    print(f"  outcome          {facts['outcome']}")
    print(f"  distance to goal {_fmt(facts['distance_to_goal_m'], 'm')}")
    sep = facts["min_separation"]
    if sep:
        v1, v2 = sep["vehicles"]
        print(f"  min separation   {sep['m']:.2f} m, vehicles {v1} and {v2}, at {sep['t_s']:.2f} s")
    nn = facts["nearest_neighbour"]
    if nn:
        spread = "/".join(_fmt(nn[k]) for k in ("p5", "p50", "p95"))
        print(
            f"  nearest neighbour p5/p50/p95 {spread} of delta ({nn['delta_m']:.2f} m) at "
            f"{nn['t_s']:.2f} s, deviation energy {_fmt(nn['deviation_energy_m2'], 'm²', 3)}"
        )
    print(f"  time to formation {_fmt(facts['time_to_formation_s'], 's', 1)}")
    print(f"  time to goal     {_fmt(facts['time_to_goal_s'], 's', 1)}")
    print("  topics:")
    for name, t in facts["topic_groups"].items():
        line = f"    {name:<24} {t['schema']:<26} {t['count']:>7} msgs {t['rate_hz']:>7.2f} Hz"
        if "rate_hz_min" in t:  # one topic per vehicle, folded
            lo, hi = t["rate_hz_min"], t["rate_hz_max"]
            rates = f"{lo:.2f} Hz" if hi - lo < 0.005 else f"{lo:.2f}-{hi:.2f} Hz"
            line = (
                f"    {name:<24} {t['schema']:<26} {t['count']:>7} msgs "
                f"{t['topics']:>4} topics, {rates} each"
            )
        print(line)
    print("  events:")
    for e in facts["events"]:
        print(f"    {e['t_s']:8.2f} s  {e['message']}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from gcs.logfile import read_run
    from gcs.plots import figure_names, plot_run
    from gcs.review import require_flight

    log = read_run(args.file)
    require_flight(log)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    total = len(figure_names(log.trajectory))
    with tqdm(total=total, desc="figures", unit="fig", leave=False) as bar:
        paths = plot_run(
            log.trajectory,
            out,
            params=log.params,
            goal_enu_m=log.goal.position_enu_m,
            obstacles=log.obstacles,
            title=log.mission.get("name", ""),
            progress=lambda k: bar.update(k - bar.n),
        )
    for p in paths:
        print(p)
    return 0


def _export(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from gcs.logfile import read_run
    from gcs.review import export_csv

    log = read_run(args.file)
    with tqdm(total=5, desc="tables", unit="csv", leave=False) as bar:
        paths = export_csv(log, args.csv, progress=bar.update)
    for p in paths:
        print(p)
    return 0


def _compare(args: argparse.Namespace) -> int:
    import json

    from gcs.logfile import read_run
    from gcs.review import summary_metrics

    a, b = summary_metrics(read_run(args.a)), summary_metrics(read_run(args.b))
    if args.json:
        print(json.dumps({"a": a, "b": b}, indent=2))
        return 0
    print(f"{'figure':<26} {'A':>22} {'B':>22}")
    print(f"{'':<26} {args.a[-22:]:>22} {args.b[-22:]:>22}")
    for key in a:
        va, vb = a[key], b[key]
        if isinstance(va, list) or isinstance(vb, list):
            continue
        print(f"{key:<26} {_cell(va):>22} {_cell(vb):>22}")
    return 0


def _cell(value) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)


def _recover(args: argparse.Namespace) -> int:
    from gcs.logfile import recover

    report = recover(args.src, args.dst)
    state = "complete file, nothing lost" if report.complete else "truncated file"
    print(f"{args.dst}: {report.messages} messages recovered")
    print(f"  {state}; reading stopped at {report.stopped_at}")
    return 0
