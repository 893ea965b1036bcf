"""Counts over the service's life that outlive the missions that made them (for /metrics).

A live mission keeps its own counts (its telemetry's alarms, its recorder's
bytes, its loop health's commands); when it ends, :meth:`ServiceTotals.ended`
adds them here, so a scrape sees totals that only grow.
"""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass
class ServiceTotals:
    """Totals of the missions that ended; add a live mission's :func:`mission_counts` to read
    the service's whole count."""

    separation_alarms: int = 0
    recorder_bytes: int = 0
    recorder_errors: int = 0
    """Missions whose log could not be opened, or stopped recording mid-flight."""
    commands_sent: int = 0
    """Velocity commands sent by missions."""

    def ended(self, mission, run_log) -> None:
        """Add what ``mission`` (and its log, None if unrecorded) counted."""
        for name, value in mission_counts(mission, run_log).items():
            setattr(self, name, getattr(self, name) + value)

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def mission_counts(mission, run_log) -> dict[str, int]:
    """What one mission has counted so far, by :class:`ServiceTotals` field."""
    telemetry = mission.telemetry
    return {
        "separation_alarms": 0 if telemetry is None else int(telemetry.alarms),
        "recorder_bytes": 0 if run_log is None else int(run_log.recorder.bytes_written),
        "recorder_errors": 1 if mission.log_error else 0,
        "commands_sent": int(mission.health.commands_sent),
    }
