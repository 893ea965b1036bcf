"""``swarm scenario``: list, check and run the scenario files offline."""

from __future__ import annotations

import argparse

from swarm_cli.options import add_wind_args

_BACKENDS = ("quad", "point-mass")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help="list, check and run scenario files offline")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    verbs.add_parser("list", help="the shipped scenarios").set_defaults(handler=_list)
    check = verbs.add_parser("check", help="load a scenario file and report errors")
    check.add_argument("scenario", help="name (case2) or path to a .toml file")
    check.set_defaults(handler=_check)
    run = verbs.add_parser(
        "run",
        help="fly a scenario offline and print its figures",
        description="Fly a scenario offline in closed loop: the swarm laws at the "
        "scenario's control rate (20 Hz) over the nonlinear quadrotor model at 400 Hz, "
        "or over ideal point masses. Deterministic: gusts, if any, are seeded.",
    )
    run.add_argument("scenario", help="name (case2) or path to a .toml file")
    run.add_argument("--backend", choices=_BACKENDS, default="quad", help="default: quad")
    run.add_argument(
        "--out", metavar="DIR", help="record run.mcap (open it in Foxglove) and summary.json here"
    )
    run.add_argument(
        "--npz", action="store_true", help="with --out, also write the arrays as trajectory.npz"
    )
    run.add_argument(
        "--duration", type=float, metavar="S", help="simulated seconds (default: the file's)"
    )
    run.add_argument(
        "--saturation", choices=("per_axis", "norm"), help="override the file's saturation mode"
    )
    add_wind_args(run)
    run.set_defaults(handler=_run)
    verbs.add_parser(
        "reproduce",
        help="fly the paper's Cases I-V and print the paper's claims next to our figures",
    ).set_defaults(handler=_reproduce)


def _reproduce(args: argparse.Namespace) -> int:
    from scenarios.reproduce import markdown

    print(markdown())
    return 0


def _list(args: argparse.Namespace) -> int:
    from scenarios import list_missions, list_scenarios, load_scenario

    for name in list_scenarios():
        print(f"{name:<20} {load_scenario(name).description}")
    print("missions beyond the paper (scenarios/missions/):")
    for name in list_missions():
        print(f"{name:<20} {load_scenario(name).description}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from scenarios import load_scenario

    s = load_scenario(args.scenario)
    print(
        f"{s.source}: ok ({s.state.n} agents, {len(s.obstacles)} obstacles, "
        f"{s.duration_s:g} s, saturation {s.params.saturation.mode})"
    )
    return 0


def _fmt(value, unit: str = "", digits: int = 2) -> str:
    if value is None:
        return "never" if unit == "s" else "n/a"
    if isinstance(value, list):
        return (
            "[" + ", ".join(f"{v:.{digits}f}" for v in value) + "]" + (f" {unit}" if unit else "")
        )
    return f"{value:.{digits}f}" + (f" {unit}" if unit else "")


def _run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import time
    from pathlib import Path

    from flightlog.analysis import summary
    from scenarios import load_scenario
    from scenarios.errors import ScenarioError
    from scenarios.record import recorded_run
    from scenarios.runner import run_scenario
    from sitl_quad import ModelOptions
    from swarm_cli.options import wind_from_args

    wind = wind_from_args(args)
    if wind is not None and args.backend != "quad":
        raise ScenarioError("wind needs the quad backend (point masses feel no force)")
    if wind is not None and args.out:
        raise ScenarioError("wind with --out is not supported yet: the recorder takes no options")
    options = None if wind is None else ModelOptions(wind=wind)
    s = load_scenario(args.scenario)
    params = s.params
    if args.saturation:
        params = dataclasses.replace(
            params, saturation=dataclasses.replace(params.saturation, mode=args.saturation)
        )
    duration_s = args.duration if args.duration is not None else s.duration_s
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)  # fail before flying, not after
    start = time.perf_counter()
    if out is None:
        tr = run_scenario(
            s, backend=args.backend, params=params, duration_s=duration_s, options=options
        )
    else:
        import signal

        stop: list[str] = []
        # The handler only sets a flag: the run stops between ticks, never inside a write.
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.append("SIGTERM"))
        previous_int = signal.signal(signal.SIGINT, lambda *_: stop.append("Ctrl-C"))
        try:
            tr = recorded_run(
                s,
                out / "run.mcap",
                backend=args.backend,
                params=params,
                duration_s=duration_s,
                should_stop=lambda: stop[0] if stop else None,
            )
        finally:
            signal.signal(signal.SIGTERM, previous)
            signal.signal(signal.SIGINT, previous_int)
    wall_s = time.perf_counter() - start
    fig = summary(tr, params, s.goal.position_enu_m, s.obstacles)
    fig.update(scenario=s.name, backend=args.backend, saturation=params.saturation.mode)
    fig["wall_s"] = wall_s
    print(f"{s.name}: {s.state.n} agents, {args.backend} backend, {duration_s:g} s simulated")
    if wind is not None:
        print(
            f"  wind                  {wind.speed_mps:g} m/s from {wind.from_deg:g} deg, "
            f"gusts {wind.gust_mps:g} m/s (tau {wind.gust_tau_s:g} s, seed {wind.seed})"
        )
    print(f"  real-time factor      {duration_s / wall_s:.0f}x ({wall_s:.2f} s wall)")
    print(f"  centre at the end     {_fmt(fig['centre_final_enu_m'], 'm')}")
    print(f"  goal                  {_fmt(s.goal.position_enu_m.tolist(), 'm')}")
    print(f"  distance to goal      {_fmt(fig['distance_to_goal_m'], 'm')}")
    print(f"  time to goal (1 m)    {_fmt(fig['time_to_goal_s'], 's', 1)}")
    print(f"  final distances       {_fmt(fig['final_pair_distances_m'], 'm', 3)}")
    print(f"  delta (eq. 6)         {_fmt(fig['delta_m'], 'm', 3)}")
    print(f"  formation error       {_fmt(fig['formation_error_final_m'], 'm', 3)} at the end")
    print(
        f"  time to formation     {_fmt(fig['time_to_formation_s'], 's', 1)} (within 5% of delta)"
    )
    print(f"  centre drift          {_fmt(fig['centre_drift_m'], 'm', 3)}")
    print(f"  min separation        {_fmt(fig['min_separation_m'], 'm')}")
    print(f"  mean J_ij             {_fmt(fig['mean_pair_potential'])}")
    print(f"  closest to obstacle   {_fmt(fig['min_obstacle_distance_m'], 'm')}")
    print(f"  path turning          {_fmt(fig['path_turning_rad'], 'rad')} per agent")
    print(f"  off the straight line {_fmt(fig['max_line_deviation_m'], 'm')} (centre)")
    limit = params.saturation.outer_max_mps
    print(
        f"  largest outer command {_fmt(fig['max_outer_axis_mps'], 'm/s')} on an axis, "
        f"{_fmt(fig['max_outer_mps'], 'm/s')} in norm (limit {limit:g} m/s)"
    )
    from scenarios.runner import begin_path, planned_route

    found = planned_route(s, params)
    flown = s.path if found is None else found.path
    if found is not None:
        fig["planned"] = found.reason
        print(f"  planned               {found.reason}: {len(found.path.waypoints)} waypoints")
    if flown is not None:
        from flightlog.analysis import path_figures

        reference = begin_path(flown, s.state.pos_enu_m, params)
        assert reference is not None  # there is a path
        fig.update(path_figures(tr, reference))
        print(
            f"  path                  {fig['path_legs']} legs, {_fmt(fig['path_length_m'], 'm', 1)}"
            f", the reference takes {_fmt(fig['reference_duration_s'], 's', 1)}"
        )
        print(
            f"  cross-track error     {_fmt(fig['max_cross_track_m'], 'm')} at most, "
            f"{_fmt(fig['rms_cross_track_m'], 'm')} RMS (centre to path)"
        )
    if out is not None:
        tmp = out / "summary.json.part"
        tmp.write_text(json.dumps(fig, indent=2) + "\n")
        tmp.replace(out / "summary.json")
        if args.npz:
            from flightlog import analysis

            tr.save_npz(
                out / "trajectory.npz",
                extra={
                    "centre_enu_m": tr.centre_enu_m,
                    "pairs": analysis.pairs(tr.n),
                    "pair_potential": analysis.pair_potential_series(tr, params),
                    "formation_error_m": analysis.formation_error_series(tr, params),
                },
            )
        print(f"  wrote                 {out / 'run.mcap'}, {out / 'summary.json'}")
    return 0
