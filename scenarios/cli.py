"""``swarm scenario``: list, check and run the scenario files offline."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help="list, check and run scenario files offline")
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    verbs.add_parser("list", help="the shipped scenarios").set_defaults(handler=_list)
    check = verbs.add_parser("check", help="load a scenario file and report errors")
    check.add_argument("scenario", help="name (case2) or path to a .toml file")
    check.set_defaults(handler=_check)
    run = verbs.add_parser("run", help="run a scenario with the point-mass backend")
    run.add_argument("scenario", help="name (case2) or path to a .toml file")
    run.set_defaults(handler=_run)


def _list(args: argparse.Namespace) -> int:
    from scenarios import list_scenarios, load_scenario

    for name in list_scenarios():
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


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from scenarios import load_scenario
    from scenarios.pointmass import run_point_mass
    from swarm_core import SwarmState, swarm_metrics
    from swarm_core.metrics import min_separation

    s = load_scenario(args.scenario)
    run = run_point_mass(s)
    end = SwarmState(run.ids, run.pos_enu_m[-1], run.vel_enu_mps[-2], s.state.valid)
    m = swarm_metrics(end, s.params)
    lowest = min(min_separation(p) for p in run.pos_enu_m)
    to_goal = float(np.linalg.norm(m.centre_enu_m - s.goal.position_enu_m))
    print(f"{s.name}: {s.duration_s:g} s, point-mass backend")
    centre, goal = np.round(m.centre_enu_m, 2).tolist(), s.goal.position_enu_m.tolist()
    print(f"  centre      {centre} m (goal {goal})")
    print(f"  to goal     {to_goal:.2f} m")
    print(f"  formation   max |d_ij - delta| = {m.formation_error_m:.3f} m")
    print(f"  separation  {m.min_separation_m:.2f} m at the end, {lowest:.2f} m at the closest")
    return 0
