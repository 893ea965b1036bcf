"""MAVSDK-Python (4.x, asyncio) as a test's ground station: bounded steps over its telemetry.

MAVSDK 4 is a ctypes binding of the native library (``mavsdk/lib/libcmavsdk.so``)
running inside this process: there is no ``mavsdk_server`` child any more, so
ending a flight means :meth:`Mavsdk.destroy` (stops its threads and closes its
sockets), which :func:`mavsdk_link` does in a ``finally``. :func:`mavsdk_children`
lets a test prove that no such child was left behind anyway.

:class:`Watch` keeps the latest value of each telemetry stream a flight script
needs (each MAVSDK stream is an async generator that unsubscribes in its
``finally``) and waits, bounded, on a condition over them; every command goes
through :func:`command`, bounded too. A timeout fails the test with what MAVSDK
last saw, which is what one needs to tell a test bug from a vehicle bug.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import pymap3d
from mavsdk import LogLevel, log_subscribe, log_unsubscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

T = TypeVar("T")

CONNECT_TIMEOUT_S = 20.0
"""Wall seconds for MAVSDK to hear the vehicle's HEARTBEAT and call it an autopilot."""


@dataclass
class Log:
    """What MAVSDK's native library logged (INFO and above), for a failing test's message."""

    lines: list[str] = field(default_factory=list)

    def __call__(self, level: LogLevel, message: str, _file: str | None, _line: int) -> bool:
        if level >= LogLevel.INFO:
            self.lines.append(f"{level.name}: {message}")
        return True  # handled: keep the native library from printing it too

    def tail(self, count: int = 15) -> str:
        return "\n".join(self.lines[-count:])


@contextlib.asynccontextmanager
async def mavsdk_link(port: int, log: Log) -> AsyncIterator[System]:
    """MAVSDK as a ground station (sysid 245, its default) listening on 127.0.0.1:``port``.

    Yields the first autopilot it hears there; destroys the MAVSDK instance on the way out,
    whatever happened.
    """
    log_subscribe(log)
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await asyncio.wait_for(
            mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}"), CONNECT_TIMEOUT_S
        )
        system = await asyncio.wait_for(
            mavsdk.first_autopilot(timeout_s=CONNECT_TIMEOUT_S), CONNECT_TIMEOUT_S + 5.0
        )
        if system is None:
            raise AssertionError(
                f"MAVSDK heard no autopilot on udp 127.0.0.1:{port} within"
                f" {CONNECT_TIMEOUT_S} s; its log:\n{log.tail()}"
            )
        yield system
    finally:
        mavsdk.destroy()
        log_unsubscribe()


async def command(what: str, call: Awaitable[T], timeout_s: float, log: Log) -> T:
    """``call`` (a MAVSDK command) within ``timeout_s``; a refusal or timeout fails the test.

    MAVSDK raises ActionError/OffboardError carrying the vehicle's result (DENIED, TIMEOUT...);
    the assertion adds MAVSDK's own log, where it says what it sent and what came back.
    """
    try:
        return await asyncio.wait_for(call, timeout_s)
    except TimeoutError:
        raise AssertionError(
            f"MAVSDK {what}: no answer within {timeout_s} s\n{log.tail()}"
        ) from None
    except Exception as exc:  # MavsdkError subclasses, one per plugin
        raise AssertionError(f"MAVSDK {what} failed: {exc!r}\n{log.tail()}") from exc


STREAMS = ("position", "velocity_ned", "armed", "in_air", "landed_state", "flight_mode", "health")
"""The telemetry a flight script watches, by the name of MAVSDK's ``subscribe_*`` method."""


class Watch:
    """The latest value of each of :data:`STREAMS`, and bounded waits on conditions over them.

    Use as ``async with Watch(system, log) as watch``: one task per stream, cancelled (which
    runs each generator's ``finally``, so MAVSDK unsubscribes) on the way out.
    """

    def __init__(self, system: System, log: Log) -> None:
        self.telemetry = TelemetryAsync(system)
        self.log = log
        self.latest: dict[str, Any] = {}
        self.samples: list[tuple[Any, Any]] = []
        """(position, velocity_ned) at every position update since :meth:`record` began."""
        self._recording = False
        self._changed = asyncio.Event()
        self._tasks: list[asyncio.Task[None]] = []

    async def __aenter__(self) -> Watch:
        for name in STREAMS:
            stream = getattr(self.telemetry, f"subscribe_{name}")()
            self._tasks.append(asyncio.create_task(self._follow(name, stream)))
        return self

    async def __aexit__(self, *_exc: object) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    async def _follow(self, name: str, stream: AsyncIterator[Any]) -> None:
        async for value in stream:
            self.latest[name] = value
            if name == "position" and self._recording and "velocity_ned" in self.latest:
                self.samples.append((value, self.latest["velocity_ned"]))
            self._changed.set()

    def record(self) -> None:
        """Start (again) collecting :attr:`samples`."""
        self.samples = []
        self._recording = True

    async def until(
        self, what: str, cond: Callable[[dict[str, Any]], T | None], timeout_s: float
    ) -> T:
        """``cond(latest)``'s first truthy value within ``timeout_s`` wall seconds.

        ``cond`` is tried on every telemetry update (a stream not yet heard from is a
        KeyError, taken as false); the timeout fails the test with the latest values.
        """

        async def holds() -> T:
            while True:
                self._changed.clear()
                with contextlib.suppress(KeyError):
                    if value := cond(self.latest):
                        return value
                await self._changed.wait()

        try:
            return await asyncio.wait_for(holds(), timeout_s)
        except TimeoutError:
            raise AssertionError(
                f"MAVSDK saw no {what} within {timeout_s} s; latest: {self.describe()}\n"
                f"{self.log.tail()}"
            ) from None

    def describe(self) -> str:
        """The latest telemetry, short: for failure messages."""
        out = []
        for name in STREAMS:
            value = self.latest.get(name)
            if name == "position" and value is not None:
                value = f"rel_alt {value.relative_altitude_m:.2f} m"
            elif name == "velocity_ned" and value is not None:
                value = f"({value.north_m_s:.2f}, {value.east_m_s:.2f}, {value.down_m_s:.2f}) m/s"
            elif name == "health" and value is not None:
                value = {k: v for k, v in vars(value).items() if not v} or "all ok"
            out.append(f"{name}={value}")
        return ", ".join(out)


def north_east_m(position: Any, origin: Any) -> tuple[float, float]:
    """Where ``position`` is from ``origin`` (MAVSDK Positions), north and east in metres."""
    north, east, _down = pymap3d.geodetic2ned(
        position.latitude_deg,
        position.longitude_deg,
        position.absolute_altitude_m,
        origin.latitude_deg,
        origin.longitude_deg,
        origin.absolute_altitude_m,
    )
    return float(north), float(east)


def horizontal_speed_m_s(velocity: Any) -> float:
    return math.hypot(velocity.north_m_s, velocity.east_m_s)


def mavsdk_children() -> list[str]:
    """This process's children whose command line names MAVSDK (a leaked ``mavsdk_server``)."""
    me = str(os.getpid())
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text()
            ppid = stat.rsplit(")", 1)[1].split()[1]
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError):  # gone meanwhile, or not ours to read
            continue
        if ppid == me and "mavsdk" in cmdline.lower():
            found.append(f"{proc.name}: {cmdline}")
    return found
