"""Loop health: does the ground station keep up with the vehicles? Said, acted on, never hidden.

Over each ``HEALTH_WINDOW_S`` of mission time: ``command_rate_ratio``, the
commands sent over those the flying vehicles' reports called for at the
control rate (1.0: every report answered); ``overruns``, commands sent later
than one control period after their report; ``latency_p99_ms``;
``vehicle_clock_rate``, mission seconds per wall second (the SITL's speedup,
or under 1 when this process starves). Falling behind (under 90% of the rate,
or over 5% overruns) raises a WARNING event and halves the non-essential
telemetry streams (:meth:`GroundStation.lower_streams`); commands are never
dropped to catch up.

The speed governor (:mod:`swarm_core.governor`, run by the agents: a late
loop slows the swarm, one under its floor brakes every vehicle) is judged here
too: a WARNING event when it engages the brake, an INFO when it lets go, and
``braking``, ``hold_max_ms`` and ``speed_scale`` in the window's figures. It is
read from ``governor_of`` (the mission's ``lambda: agents.governor``); without
it, the brake is judged from the window's command rate ratio alone.

Every latency is also counted into the fixed buckets of
:data:`LATENCY_BUCKETS_S` as it comes (a bisection, no sample kept for it):
the histogram ``GET /metrics`` exports, which must only grow and cost nothing
to read whatever the mission's length.
"""

from __future__ import annotations

import bisect
import collections
import time
from collections.abc import Callable

import numpy as np

from flightlog import foxglove as fx
from swarm_core.governor import BRAKE_BELOW, still_braking

HEALTH_WINDOW_S = 1.0
"""Mission time over which the control loop's health is judged, s."""
LATENCY_SAMPLES = 200_000
"""Control-loop latencies kept (the most recent), for the benchmark and /swarm/metrics."""
LATENCY_BUCKETS_S: tuple[float, ...] = (
    0.0005,
    0.001,
    0.002,
    0.005,
    0.01,
    0.02,
    0.05,
    0.1,
    0.2,
    0.5,
    1.0,
)
"""Upper bounds (inclusive, s) of the latency histogram's buckets; one more bucket holds what
is slower than the last. From well under a loop tick (0.5 ms) to ten 10 Hz periods."""


class LoopHealth:
    """Counts the commands the loop sends and how late; judges each window."""

    def __init__(
        self,
        period_s: float,
        lower_streams: Callable[[float], dict],
        *,
        wall_clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.period_s = period_s
        self.lower_streams = lower_streams
        """Called with 0.5 when the loop falls behind; returns the streams it lowered."""
        self.wall_clock = wall_clock
        self.latency_s: collections.deque[float] = collections.deque(maxlen=LATENCY_SAMPLES)
        """Every command's latency, telemetry readable to command sent, s (the last ones)."""
        self.loop: dict | None = None
        """The control loop's health over the last window."""
        self.trace: list[tuple[float, float, int]] | None = None
        """(wall clock, latency s, agent id) of every command while a benchmark asks for them
        (``swarm agent --stats``): None, and nothing kept, otherwise."""
        self.degraded = False
        """The loop could not keep up in the last window (reported; streams were lowered)."""
        self.latency_counts = [0] * (len(LATENCY_BUCKETS_S) + 1)
        """Commands per latency bucket, not cumulative: ``[i]`` counts latencies in
        (``LATENCY_BUCKETS_S[i-1]``, ``LATENCY_BUCKETS_S[i]``], the last one those above 1 s."""
        self.latency_sum_s = 0.0
        """Sum of every command's latency, s (with the counts: the histogram's mean)."""
        self.governor_of: Callable[[], object] | None = None
        """The agents' speed governor state (``gcs.agent.GovernorState``: ``braking``,
        ``reason``, ``hold_max_s``, ``speed_scale``), read once a window; None: the brake
        is judged from the window's command rate ratio."""
        self.braking = False
        """Every vehicle is braked and held: the loop's commands come too seldom to steer
        (the mission holds its vehicles until this is False again)."""
        self._sent = 0
        self._window: tuple[float, float, int] | None = None
        self._window_latency: list[float] = []

    @property
    def commands_sent(self) -> int:
        """Velocity commands sent so far in the mission."""
        return self._sent

    def command_sent(self, latency_s: float, agent_id: int = 0) -> None:
        """One command sent to ``agent_id``, ``latency_s`` after the report it answers was
        readable."""
        if self.trace is not None:
            self.trace.append((self.wall_clock(), latency_s, agent_id))
        self.latency_s.append(latency_s)
        self._window_latency.append(latency_s)
        self.latency_counts[bisect.bisect_left(LATENCY_BUCKETS_S, latency_s)] += 1
        self.latency_sum_s += latency_s
        self._sent += 1

    def check(self, t: float, flying: int) -> tuple[int, str] | None:
        """Judge the window ending at mission time ``t`` with ``flying`` vehicles.

        Returns the event to say (level, text) when the loop starts or stops
        falling behind, else None.
        """
        now = self.wall_clock()
        if self._window is None:
            self._window, self._window_latency = (t, now, self._sent), []
            return None
        t0, wall0, sent0 = self._window
        if t - t0 < HEALTH_WINDOW_S:
            return None
        asked = flying * (t - t0) / self.period_s
        ratio = (self._sent - sent0) / asked if asked > 0 else 1.0
        lat = np.asarray(self._window_latency)
        overruns = int((lat > self.period_s).sum())
        self.loop = {
            "command_rate_ratio": round(float(ratio), 4),
            "overruns": overruns,
            "latency_p99_ms": round(float(np.percentile(lat, 99)) * 1e3, 3) if lat.size else None,
            "vehicle_clock_rate": round((t - t0) / max(now - wall0, 1e-9), 4),
        }
        self._window, self._window_latency = (t, now, self._sent), []
        behind = ratio < 0.9 or overruns > 0.05 * max(lat.size, 1)
        brake = self._brake(float(ratio))
        event = None
        if behind and not self.degraded:
            lowered = self.lower_streams(0.5)
            event = (
                fx.LOG_WARNING,
                f"the ground station is not keeping up: commands at {100 * ratio:.0f}% of "
                f"{1 / self.period_s:g} Hz, {overruns} late, p99 {self.loop['latency_p99_ms']} ms;"
                f" {len(lowered)} non-essential streams halved",
            )
        elif not behind and self.degraded:
            event = (fx.LOG_INFO, "the ground station keeps up again")
        self.degraded = behind
        return _joined(event, brake)

    def _brake(self, ratio: float) -> tuple[int, str] | None:
        """The governor's brake over this window, into ``loop`` and ``braking``; its event
        when it engages or lets go."""
        governor = None if self.governor_of is None else self.governor_of()
        if governor is None:
            braking, reason = still_braking(self.braking, ratio), ""
            if braking:
                reason = (
                    f"commands at {100 * ratio:.0f}% of {1 / self.period_s:g} Hz (floor "
                    f"{100 * BRAKE_BELOW:.0f}%): every vehicle braked until the loop keeps up"
                )
        else:
            braking = bool(getattr(governor, "braking", False))
            reason = str(getattr(governor, "reason", ""))
            assert self.loop is not None
            self.loop["braking"] = braking
            self.loop["hold_max_ms"] = round(1e3 * float(getattr(governor, "hold_max_s", 0.0)), 1)
            self.loop["speed_scale"] = round(float(getattr(governor, "speed_scale", 1.0)), 4)
        event = None
        if braking and not self.braking:
            event = (fx.LOG_WARNING, f"the speed governor brakes the swarm: {reason}")
        elif not braking and self.braking:
            event = (fx.LOG_INFO, "the speed governor lets the swarm go: the loop keeps up again")
        self.braking = braking
        return event


def _joined(a: tuple[int, str] | None, b: tuple[int, str] | None) -> tuple[int, str] | None:
    """Two events of one window as one (the mission says one per check), at the higher level."""
    if a is None or b is None:
        return a or b
    return (max(a[0], b[0]), f"{a[1]}; {b[1]}")
