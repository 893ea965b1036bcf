"""``swarm log``: review recorded runs (info, plot, export, compare), recover killed ones, merge
the files of one mission recorded by several processes, and write the Foxglove layout that
shows them (and the live swarm)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("log", help="review, recover and merge MCAP logs of runs")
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
    merge = verbs.add_parser(
        "merge",
        help="merge one mission's MCAP files (the workers' and the central part's) into one",
    )
    merge.add_argument("dst", metavar="OUT", help="the merged file (must not exist)")
    merge.add_argument("src", metavar="IN", nargs="+", help="the files to merge")
    merge.set_defaults(handler=_merge)
    layout = verbs.add_parser(
        "layout",
        help="the Foxglove layout of our topics (3D, map, plots, events, mission), as JSON",
    )
    layout.add_argument(
        "-o", "--out", metavar="FILE", help="write it to FILE (default: standard output)"
    )
    layout.set_defaults(handler=_layout)


def _fmt(value, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return "never" if unit == "s" else "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}f}" + (f" {unit}" if unit else "")
    return f"{value}" + (f" {unit}" if unit else "")


def _info(args: argparse.Namespace) -> int:
    import json

    from flightlog.logfile import read_run
    from flightlog.review import info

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

    from flightlog.logfile import read_run
    from flightlog.plots import figure_names, plot_run
    from flightlog.review import require_flight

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

    from flightlog.logfile import read_run
    from flightlog.review import export_csv

    log = read_run(args.file)
    with tqdm(total=5, desc="tables", unit="csv", leave=False) as bar:
        paths = export_csv(log, args.csv, progress=bar.update)
    for p in paths:
        print(p)
    return 0


def _compare(args: argparse.Namespace) -> int:
    import json

    from flightlog.logfile import read_run
    from flightlog.review import summary_metrics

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
    from flightlog.logfile import recover

    report = recover(args.src, args.dst)
    state = "complete file, nothing lost" if report.complete else "truncated file"
    print(f"{args.dst}: {report.messages} messages recovered")
    print(f"  {state}; reading stopped at {report.stopped_at}")
    return 0


def _merge(args: argparse.Namespace) -> int:
    import sys

    from flightlog.merge import merge_logs

    report = merge_logs(args.dst, args.src)
    for warning in report.warnings:
        print(f"swarm log merge: warning: {warning}", file=sys.stderr)
    width = max(len(str(i.path)) for i in report.inputs)
    print(
        f"{report.output}: {report.messages} messages on {report.channels} topics, "
        f"{_fmt(report.duration_s, 's')} of log time"
    )
    for i in report.inputs:
        state = "" if i.complete else f"  (truncated: stopped at {i.stopped_at})"
        print(f"  {i.path!s:<{width}} {i.messages:>9} messages{state}")
    if report.metadata or report.attachments:
        print(f"  kept {report.metadata} metadata records, {report.attachments} attachments")
    return 0


def _layout(args: argparse.Namespace) -> int:
    import sys

    from flightlog.foxglove_layout import layout_json

    text = layout_json()
    if args.out is None:
        sys.stdout.write(text)
        return 0
    if _write_whole(args.out, text):  # a file: say where (not into /dev/stdout itself)
        print(args.out)
    return 0


def _write_whole(path: str, text: str) -> bool:
    """Write ``text`` to ``path`` all at once or not at all, and name the path in one
    FlightLogError when it cannot be written.

    A file (or a link to one) gets a temporary file beside it, made with the umask like
    any file the user writes, renamed over it: a failure leaves the old file as it was
    and no temporary behind. Anything else that exists (``/dev/stdout``, a pipe) is
    written in place, never renamed over; a directory is an error. True for a file."""
    import contextlib
    import os

    from flightlog.errors import FlightLogError

    def fail(e: OSError) -> FlightLogError:
        return FlightLogError(f"cannot write the layout to {path}: {e.strerror or e}")

    if os.path.exists(path) and not os.path.isfile(path):
        try:
            with open(path, "w", encoding="utf-8") as f:
                f.write(text)
        except OSError as e:
            raise fail(e) from None
        return False
    real = os.path.realpath(path)
    tmp = f"{real}.{os.getpid()}.tmp"
    made = False
    try:
        with open(tmp, "x", encoding="utf-8") as f:
            made = True
            f.write(text)
        os.replace(tmp, real)
        made = False
    except OSError as e:
        raise fail(e) from None
    finally:
        if made:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return True
