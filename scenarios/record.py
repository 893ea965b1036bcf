"""An offline run recorded to MCAP as it flies, as the ground station records a live one.

The recorder sees every tick as it happens (not the finished trajectory), so
an interrupted run leaves a log of everything up to the interruption: SIGTERM
and Ctrl-C finish the file (summary, index and an "aborted" event), SIGKILL
loses at most the last second.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

from gcs.recorder import Recorder
from gcs.telemetry import SwarmTelemetry
from gcs.trajectory import Trajectory
from scenarios.runner import run_scenario
from scenarios.schema import Scenario
from swarm_core import SwarmParams


class Terminated(Exception):  # noqa: N818 (a signal, not an error)
    """SIGTERM arrived: unwind, finishing files on the way."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated(f"signal {signum}")


def recorded_run(
    scenario: Scenario,
    path: Path,
    *,
    backend: str = "quad",
    params: SwarmParams | None = None,
    duration_s: float | None = None,
    start_ns: int | None = None,
) -> Trajectory:
    """Fly ``scenario`` and record it to ``path``; returns the trajectory.

    Log times are ``start_ns`` (default: the wall clock at the start) plus the
    simulated time, so Foxglove shows real dates and the run's own timeline.
    """
    params = params if params is not None else scenario.params
    start_ns = time.time_ns() if start_ns is None else int(start_ns)
    last_t = [0.0]
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        with Recorder.create(path) as rec:
            tel = SwarmTelemetry(
                rec,
                ids=scenario.state.ids,
                params=params,
                goal=scenario.goal,
                obstacles=scenario.obstacles,
                home=scenario.home,
                start_ns=start_ns,
                name=scenario.name,
                description=scenario.description,
                source=str(scenario.source),
                backend=backend,
                control_rate_hz=1.0 / scenario.dt_s,
            )

            def observe(t_s, pos, vel, quat, command) -> None:
                last_t[0] = t_s
                tel.tick(t_s, pos, vel, quat, command)

            try:
                tr = run_scenario(
                    scenario,
                    backend=backend,
                    params=params,
                    duration_s=duration_s,
                    observer=observe,
                )
            except (KeyboardInterrupt, Terminated) as stop:
                reason = (
                    "interrupted (Ctrl-C)" if isinstance(stop, KeyboardInterrupt) else "SIGTERM"
                )
                tel.finish(last_t[0], aborted=reason)
                raise
            tel.finish(last_t[0])
    finally:
        signal.signal(signal.SIGTERM, previous)
    return tr
