"""The ground station's HEARTBEAT on a thread of its own, so it never waits for the loop.

A vehicle's GCS failsafe (ArduCopter's FS_GCS_TIMEOUT, PX4's data-link loss) counts
its own seconds since our last HEARTBEAT. Sent from the control loop, the heartbeat
stalled with everything that stalled the loop (numba compilation and mission
preparation at start-up, a long step, a starved CPU), and whole swarms went into
"GCS Failsafe: Land" as they took off. Here a daemon thread sends it instead, every
``period_s`` of *vehicle* time: on a SITL running K times faster than the wall clock
the wall-time period is divided by K, or the vehicles' failsafe window would shrink
K-fold. The thread only sends: the loop still owns everything it reads and estimates
the vehicles' clock rate, which the thread reads through ``clock_rate``.

A failing send does not end the thread (logged once, then tried again each period);
:meth:`Heartbeat.stop` returns at once because the thread waits on an Event.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

log = logging.getLogger("gcs")

JOIN_TIMEOUT_S = 2.0
"""How long :meth:`Heartbeat.stop` waits for a send under way, s (a send takes microseconds)."""


class Heartbeat:
    """Calls ``beat()`` every ``period_s / clock_rate()`` wall seconds on a daemon thread."""

    def __init__(
        self,
        beat: Callable[[], None],
        *,
        period_s: float,
        clock_rate: Callable[[], float] = lambda: 1.0,
        name: str = "gcs-heartbeat",
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"heartbeat period must be > 0 s, got {period_s}")
        self._beat = beat
        self.period_s = period_s
        """Time between heartbeats in the vehicles' clock, s."""
        self._clock_rate = clock_rate
        self._name = name
        self._stopping = False
        self._stop_lock = threading.Lock()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_beat_s = -math.inf
        """time.monotonic() of the last heartbeat sent in full (-inf before the first)."""
        self._last_try_s = -math.inf
        """time.monotonic() of the last beat tried, sent or not: the next is due a period on."""
        self._failing = False
        self.failures = 0
        """Beats that raised (logged once per run of failures)."""

    def start(self) -> None:
        """Beat once now, in the caller (so a broken first send is raised here), then on the
        thread."""
        if self._thread is not None:
            raise RuntimeError("heartbeat already started")
        self._last_try_s = time.monotonic()
        self._beat()
        self._last_beat_s = self._last_try_s
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def stop(self) -> bool:
        """Send no more (returns once a beat under way has finished); idempotent and
        callable from any thread. True for the call that stopped a running heartbeat."""
        with self._stop_lock:
            was_running = self.running
            self._stopping = True
        self._wake.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(JOIN_TIMEOUT_S)
        return was_running

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and not self._stopping

    def age_s(self) -> float:
        """Wall seconds since the last heartbeat went out in full (inf before the first)."""
        return time.monotonic() - self._last_beat_s

    def rate_changed(self) -> None:
        """The vehicles' clock rate changed: reschedule the wait under way now."""
        self._wake.set()

    def wall_period_s(self) -> float:
        """The period in wall time: ``period_s`` over the vehicles' clock rate (1 if unknown)."""
        try:
            rate = self._clock_rate()
        except Exception:  # a broken estimate must not end the heartbeat: the wall rate
            rate = 1.0
        if not (math.isfinite(rate) and rate > 0):
            rate = 1.0
        return self.period_s / rate

    def _run(self) -> None:
        while not self._stopping:
            remaining = self._last_try_s + self.wall_period_s() - time.monotonic()
            if remaining > 0:
                self._wake.wait(remaining)  # set by stop() or by a new rate: look again
                self._wake.clear()
                continue
            self._beat_safely()

    def _beat_safely(self) -> None:
        self._last_try_s = time.monotonic()  # a failed beat waits a period too: no busy loop
        try:
            self._beat()
        except Exception:
            self.failures += 1
            if not self._failing:  # once per run of failures, not once a period
                log.exception("heartbeat send failed (trying again every period)")
            self._failing = True
            return  # not sent: age_s() goes on growing, as the vehicles see it
        if self._failing:
            log.warning("heartbeat sent again after %d failed beats", self.failures)
        self._failing = False
        self._last_beat_s = self._last_try_s
