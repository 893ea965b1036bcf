"""Counts over the service's life that outlive the missions that made them (for /metrics).

A live mission keeps its own counts (its telemetry's alarms, its recorder's
bytes, its loop health's commands and their latency histogram); when it ends,
:meth:`ServiceTotals.ended` adds them here, so a scrape that adds the live
missions' :func:`mission_counts` to the totals (:func:`service_counts`) sees
numbers that only grow. Plain arithmetic on what the loop thread keeps: a
reader on another thread only copies ints and floats.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, fields

from gcs.mission.health import LATENCY_BUCKETS_S


def _no_latencies() -> list[int]:
    return [0] * (len(LATENCY_BUCKETS_S) + 1)


@dataclass
class Counts:
    """What missions counted, by kind; :meth:`add` sums two."""

    separation_alarms: int = 0
    recorder_bytes: int = 0
    recorder_errors: int = 0
    """Missions whose log could not be opened, or stopped recording mid-flight."""
    commands_sent: int = 0
    """Velocity commands sent by missions."""
    latency_counts: list[int] = field(default_factory=_no_latencies)
    """Commands per control-loop latency bucket of
    :data:`gcs.mission.health.LATENCY_BUCKETS_S` (not cumulative; the last: slower than all)."""
    latency_sum_s: float = 0.0
    """Sum of those commands' latencies, s."""

    def add(self, other: Counts) -> None:
        """Add ``other``'s counts to these (the buckets one by one)."""
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if isinstance(mine, list):
                for i, n in enumerate(theirs):
                    mine[i] += n
            else:
                setattr(self, f.name, mine + theirs)

    def copy(self) -> Counts:
        """These counts as a new :class:`Counts` (the buckets' list copied too)."""
        return Counts(**self.as_dict())  # type: ignore[arg-type]  # the fields, copied

    def as_dict(self) -> dict[str, object]:
        return {f.name: _copy(getattr(self, f.name)) for f in fields(self)}


@dataclass
class ServiceTotals(Counts):
    """Totals of the missions that ended; add a live mission's :func:`mission_counts` to read
    the service's whole count (:func:`service_counts` does)."""

    def ended(self, mission, run_log) -> None:
        """Add what ``mission`` (and its log, None if unrecorded) counted."""
        self.add(mission_counts(mission, run_log))


def mission_counts(mission, run_log) -> Counts:
    """What one mission has counted so far."""
    health = mission.health
    return Counts(
        separation_alarms=int(mission.separation_alarms),
        recorder_bytes=0 if run_log is None else int(run_log.recorder.bytes_written),
        recorder_errors=1 if mission.log_error else 0,
        commands_sent=int(health.commands_sent),
        latency_counts=list(health.latency_counts),
        latency_sum_s=float(health.latency_sum_s),
    )


def service_counts(totals: Counts, live: Iterable[tuple[object, object]]) -> Counts:
    """The ended missions' ``totals`` plus every live (mission, run_log)'s counts, as a new
    :class:`Counts` (``totals`` is left as it is).

    From another thread than the loop's, copy the totals before listing the live missions:
    the service drops a mission from the live set before adding it to the totals, so in that
    order no mission is counted twice.
    """
    out = totals.copy()
    for mission, run_log in live:
        out.add(mission_counts(mission, run_log))
    return out


def _copy(value):
    return list(value) if isinstance(value, list) else value
