"""A live mission's flight log (``<runs_dir>/<id>/run.mcap``): opened, fed raw MAVLink, finished.

The service records each mission it flies. What may go wrong here is the
disk, never the flight: a log that cannot be opened leaves the mission to fly
unrecorded (the caller says so in the history), and one that fails mid-flight
is reported once (:class:`gcs.rawlog.RawLog`, the mission's ``log_error``).
"""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

from flightlog.errors import FlightLogError
from flightlog.live import Tee, TopicSink
from flightlog.recorder import Recorder
from flightlog.telemetry import SwarmTelemetry
from gcs.rawlog import RawLog
from swarm_core import Goal, ObstacleSet, SwarmParams
from swarm_mavlink.geo import Home


class RunLog:
    """The recorder and topic telemetry of one mission, and its /mavlink/raw."""

    def __init__(self, recorder: Recorder, telemetry: SwarmTelemetry) -> None:
        self.recorder, self.telemetry = recorder, telemetry
        self.raw: RawLog | None = None

    @classmethod
    def create(
        cls,
        path: Path,
        *,
        ids: list[int],
        params: SwarmParams,
        goal: Goal,
        obstacles: ObstacleSet,
        home: Home,
        name: str,
        control_rate_hz: float,
        live: TopicSink | None = None,
    ) -> RunLog:
        """Open ``path`` (its folder made); OSError or FlightLogError, with nothing left open.

        With ``live`` (the service's live bus for this mission), every topic goes
        there too, before the file.
        """
        recorder = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            recorder = Recorder.create(path)
            sink: TopicSink = recorder if live is None else Tee(recorder, live)
            telemetry = mission_telemetry(
                sink,
                ids=ids,
                params=params,
                goal=goal,
                obstacles=obstacles,
                home=home,
                name=name,
                control_rate_hz=control_rate_hz,
            )
        except BaseException:
            if recorder is not None:
                with contextlib.suppress(FlightLogError):
                    recorder.close()
            raise
        return cls(recorder, telemetry)

    def follow(self, mission) -> None:
        """Record the mission's raw MAVLink on its clock, until it or the disk stops recording."""
        start_ns = self.telemetry.start_ns
        self.raw = RawLog(
            self.recorder,
            time_ns=lambda: start_ns + round(mission.clock_s * 1e9),
            enabled=lambda: mission.telemetry is not None,
            on_failure=mission.recording_stopped,
            label=mission.mission_id,
        )

    def abandon(self, why: str) -> None:
        """The mission could not be made: the log ends at once, marked with why."""
        with contextlib.suppress(FlightLogError):
            self.telemetry.finish(0.0, aborted=why)
            self.recorder.close()

    def finish(self, mission, *, aborted: str | None) -> None:
        """End the log after the mission (``aborted``: why it did not end done)."""
        if mission.telemetry is not None:
            try:
                mission.telemetry.finish(mission.clock_s, aborted=aborted)
                self.recorder.close()
            except FlightLogError as e:
                mission.log_error = str(e)
        else:
            live = mission.recording.live  # the live view hears the end all the same
            if live is not None:
                live.finish(mission.clock_s, aborted=aborted)
            with contextlib.suppress(FlightLogError):  # recording already failed and was reported
                self.recorder.close()


def mission_telemetry(
    sink: TopicSink, *, ids, params, goal, obstacles, home, name, control_rate_hz
):
    """The topics of one live mission into ``sink`` (a log's Tee, or the live bus alone when
    the log could not be opened: the operator still sees the mission)."""
    return SwarmTelemetry(
        sink,
        ids=ids,
        params=params,
        goal=goal,
        obstacles=obstacles,
        home=home,
        start_ns=time.time_ns(),
        name=name,
        source="api",
        backend="mavlink",
        control_rate_hz=control_rate_hz,
    )
