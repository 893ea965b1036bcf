"""Recording: each supervision tick and each event into the flight log, until the disk fails.

The mission records through a :class:`~flightlog.telemetry.SwarmTelemetry`
(optional). A failing disk must not stop a flight: the first RecorderError
is logged once, kept as the mission's ``log_error`` (the service and the CLI
report it), and nothing more is recorded. /mavlink/raw stops with it
(:class:`gcs.rawlog.RawLog` checks ``telemetry``). A live ground station's
telemetry also feeds the live bus (a :class:`~flightlog.live.Tee`); that part
goes on (``live``), so the operator's console and Foxglove still see the
mission, its alarms and why it is no longer recorded.
"""

from __future__ import annotations

import logging
from typing import cast

import numpy as np

from flightlog import foxglove as fx
from flightlog.errors import RecorderError
from gcs.frame import MissionFrame
from gcs.mission.member import Member
from swarm_core import SwarmCommand

log = logging.getLogger("gcs.mission")


class MissionRecording:
    """The mission's log: ``telemetry`` while it records, ``error`` once it stopped."""

    def __init__(self, telemetry, mission_id: str) -> None:
        self.telemetry = telemetry
        """A SwarmTelemetry that records every supervision tick; None when not recording."""
        self.mission_id = mission_id
        self.error = ""
        """Why recording stopped mid-mission, if it did (the mission flies on)."""
        self.live = None
        """Once recording stopped: the same telemetry, writing to the live sinks only (None
        when it has none)."""

    def stop(self, error: str, t_s: float, *, said: bool = False) -> None:
        """The disk, not the flight, at mission time ``t_s``: say so once (unless the caller
        ``said`` it), record no more, fly on; the live view goes on and is told."""
        telemetry = self.telemetry
        if telemetry is not None and not said:
            log.error("mission %s: recording stopped: %s", self.mission_id, error)
        self.error, self.telemetry = error, None
        if telemetry is not None and telemetry.live_only():
            self.live = telemetry
            telemetry.event(t_s, fx.LOG_ERROR, f"recording stopped: {error}")

    @property
    def writer(self):
        """Where ticks and events go: the recording telemetry, else its live part, else None."""
        return self.telemetry if self.telemetry is not None else self.live

    def begin_path(self, reference, t: float) -> None:
        """The path's reference began at mission time ``t``: the log and the live view get
        the mission record again, with the path (when recording, or live)."""
        writer = self.writer
        if writer is None:
            return
        try:
            writer.begin_path(reference, t)
        except RecorderError as e:
            self.stop(str(e), t)

    def event(self, t: float, level: int, text: str) -> None:
        """An event on /events (when recording, or live)."""
        writer = self.writer
        if writer is None:
            return
        try:
            writer.event(t, level, text)
        except RecorderError as e:
            self.stop(str(e), t)

    def tick(
        self,
        t: float,
        live: list[Member],
        frame: MissionFrame,
        *,
        loop: dict | None,
        with_law: bool,
        others=None,
    ) -> None:
        """One tick: the agents' last commands stacked as one SwarmCommand, with the truth.

        ``with_law``: the law's commands before the safety filter are recorded too.
        ``others``: (ids, positions, velocities) of agents flown by other processes, as
        heard (see :meth:`flightlog.telemetry.SwarmTelemetry.tick`).
        """
        writer = self.writer
        if writer is None or not live:
            return
        commands = [m.agent.command for m in live]
        stacked = SwarmCommand(
            **{
                name: np.concatenate([getattr(c, name) for c in commands])
                for name in SwarmCommand.__slots__
            }
        )
        law = np.concatenate([m.agent.law_command for m in live]) if with_law else None
        quat = np.zeros((len(live), 4))
        quat[:, 0] = 1.0  # attitude is not in the registry: identity, nose east
        try:
            writer.tick(
                t,
                np.array([frame.position_enu_m(m.vehicle) for m in live]),
                # Live members have reported a velocity.
                np.array(
                    [cast(np.ndarray, MissionFrame.velocity_enu_mps(m.vehicle)) for m in live]
                ),
                quat,
                stacked,
                ids=[m.vehicle.agent_id for m in live],
                loop=loop,
                law_cmd_enu_mps=law,
                others=others,
            )
        except RecorderError as e:
            self.stop(str(e), t)
