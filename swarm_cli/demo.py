"""``swarm demo``: the quickest look at the laws working (the README's first command).

For now it runs the paper's Case I offline with the point-mass backend and
prints each pair's distance after two minutes next to the predicted
equilibrium distance delta = sqrt(c ln(b / a)). Later it grows into the full
live swarm demo.
"""

from __future__ import annotations

import argparse
import itertools


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="run the paper's Case I aggregation offline and compare with eq. 6",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="case1", help="scenario name or file (default case1)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from scenarios import load_scenario
    from scenarios.pointmass import run_point_mass

    scenario = load_scenario(args.scenario)
    pot = scenario.params.potential
    delta = pot.delta_m
    print(f"{scenario.name}: {scenario.description}")
    print(
        f"{scenario.state.n} agents, point-mass backend, {scenario.duration_s:g} s "
        f"at {1 / scenario.dt_s:g} Hz"
    )
    print(
        f"predicted equilibrium distance delta = sqrt(c ln(b/a)) = {delta:.4f} m "
        f"(a = {pot.a:g}, b = {pot.b:g}, c = {pot.c:g})\n"
    )
    run_ = run_point_mass(scenario)
    first, last = run_.pos_enu_m[0], run_.pos_enu_m[-1]
    print(f"{'pair':>8}  {'start m':>9}  {'final m':>9}  {'delta m':>9}  {'error':>8}")
    worst = 0.0
    for i, j in itertools.combinations(range(scenario.state.n), 2):
        d0 = float(np.linalg.norm(first[i] - first[j]))
        d1 = float(np.linalg.norm(last[i] - last[j]))
        err = (d1 - delta) / delta
        worst = max(worst, abs(err))
        pair = f"{run_.ids[i]}-{run_.ids[j]}"
        print(f"{pair:>8}  {d0:9.3f}  {d1:9.3f}  {delta:9.3f}  {100 * err:+7.3f}%")
    drift = float(np.linalg.norm(last.mean(axis=0) - first.mean(axis=0)))
    print(f"\nswarm centre moved {drift:.2e} m (Th1: it should not move)")
    ok = worst < 0.01
    print("all pairs within 1% of delta" if ok else f"largest error {100 * worst:.2f}% exceeds 1%")
    return 0 if ok else 1
