"""The dead-man's switch of the flight loop: brakes the swarm when the loop stops stepping.

The safety filter keeps vehicles apart only while the loop that runs it is
alive and on time. A loop that is stuck (a deadlock, a step that never
returns, a pass far longer than the control period) leaves every vehicle
flying on its last command until the autopilot's own timeout (ArduCopter's
GUID_TIMEOUT, 3 s by default; PX4's COM_OF_LOSS_T), metres into its
neighbours. So a thread of its own, which shares nothing with the loop but
the time of its last pass, watches that time: once it is older than the
bound while a mission flies, it calls ``brake`` (the owner's way to send
every flying vehicle a zero velocity, or Hold) and keeps calling it once a
``rebrake_s`` until the loop beats again. The owner then learns of the stall
(:meth:`LoopWatchdog.take_stall`): a short one (a starved machine) leaves its
missions braked, flying on from where they stopped at the pace the speed
governor allows; one past :data:`STUCK_S` (a loop that was stuck, not slow)
ends them as failed.

Pure threading and a clock: no MAVLink here (the owner's ``brake`` sends), so
it is tested with a fake clock-free brake and a loop that simply stops
beating.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger("gcs.watchdog")

STALL_S = 0.4
"""A flying swarm whose loop has not passed for this long (wall time at 1x) is braked: four
control periods at 10 Hz, about 2.4 m at the swarm's top speed of 6 m/s; within the
0.5 s a safety engineer asks of the brake."""
STUCK_S = 3.0
"""A loop silent this long (wall time) was stuck, not starved: its missions fail once it is
back. ArduCopter's own GUID_TIMEOUT is 3 s by default: by then a vehicle has stopped
taking velocity commands anyway, and what it last heard is no mission to resume."""
CHECK_PERIOD_S = 0.05
"""How often the switch looks at the loop's last pass."""
REBRAKE_S = 0.5
"""While the loop stays stuck the brake is sent again this often (a lossy link)."""


class LoopWatchdog:
    """Watches a loop's heartbeat (:meth:`beat`); brakes while it is stale and armed.

    ``armed()`` says whether anything flies (a stuck loop with nothing in the air
    needs no brake); ``brake(age_s)`` must be safe to call from this thread
    (sending on a link whose send is locked is). ``stall_s()`` is read at every
    check, so the owner can shorten it when the vehicles' clocks run faster
    (a K-fold SITL travels K times as far per wall second).
    """

    def __init__(
        self,
        *,
        brake: Callable[[float], None],
        armed: Callable[[], bool],
        stall_s: Callable[[], float] = lambda: STALL_S,
        clock: Callable[[], float] = time.monotonic,
        check_period_s: float = CHECK_PERIOD_S,
        rebrake_s: float = REBRAKE_S,
        name: str = "gcs-watchdog",
    ) -> None:
        self._brake, self._armed, self._stall_s = brake, armed, stall_s
        self._clock = clock
        self.check_period_s, self.rebrake_s = check_period_s, rebrake_s
        self._last_beat_s = clock()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._stall: float | None = None
        """Longest stale age seen in the stall not yet taken by the owner, s."""
        self._braked_s = -float("inf")
        self.stalls = 0
        """Stalls in which the switch braked, since it started."""
        self.brakes_sent = 0
        """Calls of ``brake`` (re-brakes included)."""
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._last_beat_s = self._clock()
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def beat(self) -> None:
        """The loop passed (called once per pass, from the loop's thread). Closing a stall in
        which the switch braked, it records the stall's whole length (the brakes, half a
        second apart, saw only its start)."""
        now = self._clock()
        with self._lock:
            if self._braked_s >= self._last_beat_s:
                self._stall = max(self._stall or 0.0, now - self._last_beat_s)
            self._last_beat_s = now

    def age_s(self) -> float:
        """Seconds since the loop's last pass."""
        return self._clock() - self._last_beat_s

    @property
    def stalled(self) -> bool:
        """The loop is stale beyond the bound now (whether or not anything flies)."""
        return self.age_s() > self._stall_s()

    def take_stall(self) -> float | None:
        """How long the loop was silent in a stall in which the switch braked, once (None if
        it has not braked since the last call). The loop calls it each pass, after
        :meth:`beat`, to judge the missions it was flying: their vehicles were braked
        behind its back."""
        with self._lock:
            stall, self._stall = self._stall, None
        return stall

    def _run(self) -> None:
        while not self._stop.wait(self.check_period_s):
            age = self.age_s()
            if age <= self._stall_s():
                continue
            try:
                if not self._armed():
                    continue
                now = self._clock()
                if now - self._braked_s < self.rebrake_s:
                    continue
                first = self._braked_s < self._last_beat_s
                self._braked_s = now
                with self._lock:
                    self._stall = max(self._stall or 0.0, age)
                if first:
                    self.stalls += 1
                    log.error(
                        "the flight loop has not passed for %.2f s: braking every flying vehicle",
                        age,
                    )
                self.brakes_sent += 1
                self._brake(age)
            except Exception:  # the switch itself must survive whatever the owner's brake does
                log.exception("the watchdog's brake failed")


class ClockScaledBound:
    """The watchdog's bound, wall s: ``stall_s`` of vehicle time, so shorter on a K-fold
    SITL, by the vehicles' clock rate (``rate_of()``) smoothed over about ``tau_s`` (a
    burst of delayed telemetry makes the raw estimate jump above 1 at 1x, which would
    brake a swarm whose loop merely hiccupped). Called from the watchdog's thread."""

    def __init__(
        self,
        rate_of: Callable[[], float],
        stall_s: float = STALL_S,
        tau_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._rate_of, self.stall_s, self.tau_s, self._clock = rate_of, stall_s, tau_s, clock
        self.rate = 1.0
        self._at = clock()

    def __call__(self) -> float:
        rate = max(1.0, float(self._rate_of()))
        now = self._clock()
        dt = min(1.0, max(0.0, now - self._at))
        self._at = now
        self.rate += (rate - self.rate) * dt / self.tau_s
        return self.stall_s / max(1.0, self.rate)


def stall_verdict(stall_s: float, bound_s: float) -> tuple[bool, str]:
    """What a mission is told after a stall in which the watchdog braked it: whether it
    must fail (silent past :data:`STUCK_S`: stuck, not starved) and the words."""
    braked = (
        f"the flight loop stalled for {stall_s:.2f} s (bound {bound_s:.2f} s): "
        "the watchdog braked every vehicle"
    )
    if stall_s >= STUCK_S:
        return True, f"{braked}; stuck past {STUCK_S:g} s"
    return False, f"{braked}; flying on"
