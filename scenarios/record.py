"""An offline run recorded to MCAP as it flies, as the ground station records a live one.

The recorder sees every tick as it happens (not the finished trajectory), so
an interrupted run leaves a log of everything up to the interruption: SIGTERM
and Ctrl-C finish the file (summary, index and an "aborted" event), SIGKILL
loses at most the last second.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from flightlog.foxglove import LOG_ERROR, LOG_INFO, LOG_WARNING
from flightlog.recorder import Recorder
from flightlog.telemetry import SwarmTelemetry
from flightlog.trajectory import Trajectory
from scenarios.runner import begin_path, planned_route, run_scenario
from scenarios.schema import Scenario
from swarm_core import SwarmParams
from swarm_core.path import PathReference


class Terminated(Exception):  # noqa: N818 (a signal, not an error)
    """A stop was asked for (SIGTERM): raised between two ticks, never inside a write."""


def scenario_telemetry(
    recorder: Recorder,
    scenario: Scenario,
    *,
    start_ns: int,
    backend: str,
    params: SwarmParams | None = None,
    ids=None,
    control_rate_hz: float | None = None,
    path: PathReference | None = None,
) -> SwarmTelemetry:
    """The telemetry of one run of ``scenario``, offline or live: its mission record
    carries the scenario's goal, obstacles, home, name, description and file.

    ``params`` (default the scenario's), ``ids`` (default the scenario's agents) and
    ``control_rate_hz`` (default 1 / the scenario's dt_s) are what the run really flies;
    ``path``, the reference of a path scenario as flown (begun at t = 0).
    """
    return SwarmTelemetry(
        recorder,
        ids=scenario.state.ids if ids is None else ids,
        params=scenario.params if params is None else params,
        goal=scenario.goal,
        obstacles=scenario.obstacles,
        home=scenario.home,
        start_ns=start_ns,
        name=scenario.name,
        description=scenario.description,
        source=str(scenario.source),
        backend=backend,
        control_rate_hz=1.0 / scenario.dt_s if control_rate_hz is None else control_rate_hz,
        path=path,
    )


def recorded_run(
    scenario: Scenario,
    path: Path,
    *,
    backend: str = "quad",
    params: SwarmParams | None = None,
    duration_s: float | None = None,
    start_ns: int | None = None,
    should_stop: Callable[[], str | None] = lambda: None,
) -> Trajectory:
    """Fly ``scenario`` and record it to ``path``; returns the trajectory.

    Log times are ``start_ns`` (default: the wall clock at the start) plus the
    simulated time, so Foxglove shows real dates and the run's own timeline.
    ``should_stop`` is polled between ticks (the CLI's SIGTERM handler only
    sets a flag it reads): a reason string ends the run with an "aborted"
    event, and the file is finished either way. Any other error is written as
    an error event before it propagates.
    """
    params = params if params is not None else scenario.params
    start_ns = time.time_ns() if start_ns is None else int(start_ns)
    last_t = [0.0]
    found = planned_route(scenario, params)
    spec = scenario.path if found is None else found.path
    reference = begin_path(spec, scenario.state.pos_enu_m, params)
    with Recorder.create(path) as rec:
        tel = scenario_telemetry(
            rec, scenario, params=params, start_ns=start_ns, backend=backend, path=reference
        )
        if found is not None:
            tel.event(0.0, LOG_INFO, f"planned around the obstacles: {found.reason}")

        def replanned(t_s: float, ref, reason: str) -> None:
            tel.event(t_s, LOG_WARNING, reason)
            tel.begin_path(ref, t_s)

        def observe(t_s, pos, vel, quat, command, *, law_cmd_enu_mps=None) -> None:
            reason = should_stop()
            if reason:
                raise Terminated(reason)
            last_t[0] = t_s
            tel.tick(t_s, pos, vel, quat, command, law_cmd_enu_mps=law_cmd_enu_mps)

        try:
            tr = run_scenario(
                scenario,
                backend=backend,
                params=params,
                duration_s=duration_s,
                observer=observe,
                path=reference,
                on_path=replanned,
            )
        except Terminated as stop:
            tel.finish(last_t[0], aborted=str(stop))
            raise
        except KeyboardInterrupt:
            tel.finish(last_t[0], aborted="interrupted (Ctrl-C)")
            raise
        except Exception as err:
            tel.event(last_t[0], LOG_ERROR, f"error: {type(err).__name__}: {err}")
            tel.finish(last_t[0], aborted="error")
            raise
        tel.finish(last_t[0])
    return tr
