"""MAVSDK-Python flies `swarm sitl` as it flies a real autopilot: arm, take off, offboard, land.

A standard client with its own defaults (MAVSDK 4.x, ground-station sysid 245), against
the SITL with default flags, listening where ``--out`` streams (QGC's convention). The
script is the one a MAVSDK user writes: take off to 5 m, start offboard with a zero
velocity setpoint first, 2 m/s north until 10 m are covered (5 s of cruise), stop
offboard, land, wait for disarm. Each step asserts what the vehicle did, as MAVSDK's
telemetry reports it (altitude, mode, displacement, landed state), not only that the
call returned; every wait is bounded.

Both autopilots `swarm sitl` answers as, with the same script: ArduPilot (the default;
MAVSDK keeps the take-off altitude itself and sends it in NAV_TAKEOFF, offboard is GUIDED,
offboard.stop() is LOITER) and ``--autopilot px4`` (MAVSDK sets MIS_TAKEOFF_ALT by
PARAM_SET and sends NaN for every parameter it leaves out; take-off is AUTO.TAKEOFF, then
AUTO.LOITER; offboard.stop() is AUTO.LOITER; land() is AUTO.LAND).

MAVSDK 4 runs its native library in this process (no mavsdk_server child): the test
destroys it in a ``finally`` and checks no MAVSDK child process is left; the SITL host
is ended by its pid in a ``finally``.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass

import pytest
from mavsdk.asyncio import Autopilot
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, Position, VelocityNed
from mavsdk_flight import (
    Log,
    Watch,
    command,
    horizontal_speed_m_s,
    mavsdk_children,
    mavsdk_link,
    north_east_m,
)
from sitl_client import FLIGHT_SPEEDUP, free_ports, log_of, start_host, stop

TAKEOFF_ALT_M = 5.0
ALT_TOL_M = 0.25
"""How close to the take-off altitude the hover must come."""
LEG_SPEED_M_S = 2.0
LEG_NORTH_M = 10.0
"""The offboard leg: 2 m/s north until this far north of where it began (5 s of cruise)."""
REST_SPEED_M_S = 0.2
"""Slower than this, horizontally and vertically, counts as holding still."""

COMMAND_TIMEOUT_S = 10.0
"""Wall seconds for one MAVSDK command (its own retries included) to be answered."""
READY_TIMEOUT_S = 30.0
TAKEOFF_TIMEOUT_S = 30.0
LEG_TIMEOUT_S = 25.0
HOLD_TIMEOUT_S = 15.0
LAND_TIMEOUT_S = 60.0
FLIGHT_TIMEOUT_S = 110.0
"""The whole flight, wall seconds: under pytest's 120 s so that clean-up still runs."""


@dataclass(frozen=True)
class Case:
    """One autopilot the SITL answers as, and how MAVSDK should see it."""

    sitl_args: tuple[str, ...]
    autopilot: Autopilot
    hover_mode: FlightMode
    """What MAVSDK calls the mode a finished take-off hovers in: ArduCopter stays in GUIDED
    (MAVSDK's OFFBOARD), PX4 goes from AUTO.TAKEOFF to AUTO.LOITER (HOLD)."""


CASES = [
    pytest.param(Case((), Autopilot.ARDUPILOT, FlightMode.OFFBOARD), id="ardupilot"),
    pytest.param(Case(("--autopilot", "px4"), Autopilot.PX4, FlightMode.HOLD), id="px4"),
]


@pytest.mark.e2e
@pytest.mark.parametrize("case", CASES)
def test_mavsdk_arms_takes_off_flies_offboard_velocity_and_lands(case: Case) -> None:
    base = free_ports(2)
    listen_port = base + 1
    host = start_host(
        "--count",
        "1",
        "--base-port",
        str(base),
        "--out",
        f"udp:127.0.0.1:{listen_port}",
        "--speedup",
        FLIGHT_SPEEDUP,
        "--duration",
        "300",  # ends itself even if this test process dies without its finally
        *case.sitl_args,
    )
    log = Log()
    try:
        try:
            asyncio.run(asyncio.wait_for(fly(listen_port, case, log), FLIGHT_TIMEOUT_S))
        except TimeoutError:
            raise AssertionError(
                f"flight not over within {FLIGHT_TIMEOUT_S} s\n{log.tail()}"
            ) from None
        assert not mavsdk_children(), "MAVSDK left a child process"
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n--- swarm sitl log:\n{log_of(host)[-3000:]}") from None
    finally:
        stop(host)


async def fly(port: int, case: Case, log: Log) -> None:
    async with mavsdk_link(port, log) as system, Watch(system, log) as watch:
        autopilot = await system.autopilot_type()
        assert autopilot == case.autopilot, f"MAVSDK sees {autopilot!r}"
        action, offboard = ActionAsync(system), OffboardAsync(system)
        await ready(watch)
        hover = await take_off(watch, action, case)
        held = await offboard_leg(watch, offboard, hover)
        await land(watch, action, held)


async def ready(watch: Watch) -> None:
    """What a MAVSDK script waits for before it arms: position and home ok, on the ground."""
    await watch.until(
        "health: global position and home ok",
        lambda t: t["health"].is_global_position_ok and t["health"].is_home_position_ok,
        READY_TIMEOUT_S,
    )
    await watch.until(
        "a disarmed vehicle on the ground",
        lambda t: t["armed"] is False and t["landed_state"] == LandedState.ON_GROUND,
        READY_TIMEOUT_S,
    )


async def take_off(watch: Watch, action: ActionAsync, case: Case) -> Position:
    """Arm, take off to 5 m; returns the hover position once it holds still there."""
    await command(
        f"set_takeoff_altitude({TAKEOFF_ALT_M})",
        action.set_takeoff_altitude(TAKEOFF_ALT_M),
        COMMAND_TIMEOUT_S,
        watch.log,
    )
    await command("arm()", action.arm(), COMMAND_TIMEOUT_S, watch.log)
    await watch.until("armed", lambda t: t["armed"], COMMAND_TIMEOUT_S)
    await command("takeoff()", action.takeoff(), COMMAND_TIMEOUT_S, watch.log)
    watch.record()
    hover = await watch.until(
        f"a hover at {TAKEOFF_ALT_M} ± {ALT_TOL_M} m",
        lambda t: (
            t["position"]
            if t["in_air"]
            and abs(t["position"].relative_altitude_m - TAKEOFF_ALT_M) < ALT_TOL_M
            and at_rest(t["velocity_ned"])
            else None
        ),
        TAKEOFF_TIMEOUT_S,
    )
    peak_m = max(p.relative_altitude_m for p, _ in watch.samples)
    assert peak_m < TAKEOFF_ALT_M + 2 * ALT_TOL_M, f"take-off overshot to {peak_m:.2f} m"
    await watch.until(
        f"{case.hover_mode.name} and IN_AIR once the take-off is over",
        lambda t: t["flight_mode"] == case.hover_mode and t["landed_state"] == LandedState.IN_AIR,
        COMMAND_TIMEOUT_S,
    )
    return hover


async def offboard_leg(watch: Watch, offboard: OffboardAsync, hover: Position) -> Position:
    """Offboard velocity 2 m/s north for 10 m, then stop; returns where it came to rest."""
    await command(
        "set_velocity_ned(0, 0, 0)",
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0)),
        COMMAND_TIMEOUT_S,
        watch.log,
    )
    await command("offboard.start()", offboard.start(), COMMAND_TIMEOUT_S, watch.log)
    await watch.until(
        "OFFBOARD after offboard.start()",
        lambda t: t["flight_mode"] == FlightMode.OFFBOARD,
        COMMAND_TIMEOUT_S,
    )
    assert await offboard.is_active()
    await command(
        f"set_velocity_ned({LEG_SPEED_M_S} north)",
        offboard.set_velocity_ned(VelocityNedYaw(LEG_SPEED_M_S, 0.0, 0.0, 0.0)),
        COMMAND_TIMEOUT_S,
        watch.log,
    )
    watch.record()
    await watch.until(
        f"{LEG_NORTH_M} m north in offboard",
        lambda t: (
            t["flight_mode"] == FlightMode.OFFBOARD
            and north_east_m(t["position"], hover)[0] >= LEG_NORTH_M
        ),
        LEG_TIMEOUT_S,
    )
    leg = list(watch.samples)
    await command("offboard.stop()", offboard.stop(), COMMAND_TIMEOUT_S, watch.log)

    peak_north_m_s = max(v.north_m_s for _, v in leg)
    assert 0.9 * LEG_SPEED_M_S <= peak_north_m_s <= 1.15 * LEG_SPEED_M_S, (
        f"the leg's north speed peaked at {peak_north_m_s:.2f} m/s, asked {LEG_SPEED_M_S}"
    )
    drift_east_m = max(abs(north_east_m(p, hover)[1]) for p, _ in leg)
    assert drift_east_m < 1.0, f"drifted {drift_east_m:.2f} m east or west flying north"
    alts_m = [p.relative_altitude_m for p, _ in leg]
    band = f"altitude on the leg {min(alts_m):.2f}..{max(alts_m):.2f} m, flown at {TAKEOFF_ALT_M}"
    assert min(alts_m) > TAKEOFF_ALT_M - 1.0, band
    assert max(alts_m) < TAKEOFF_ALT_M + 1.0, band

    # offboard.stop() is a mode change to HOLD (ArduCopter LOITER, PX4 AUTO.LOITER): it brakes.
    await watch.until(
        "HOLD after offboard.stop()",
        lambda t: t["flight_mode"] == FlightMode.HOLD,
        COMMAND_TIMEOUT_S,
    )
    assert not await offboard.is_active()
    held = await watch.until(
        "the vehicle at rest after offboard",
        lambda t: t["position"] if at_rest(t["velocity_ned"]) else None,
        HOLD_TIMEOUT_S,
    )
    north_m, east_m = north_east_m(held, hover)
    assert LEG_NORTH_M <= north_m < LEG_NORTH_M + 3.0, f"came to rest {north_m:.2f} m north"
    assert abs(east_m) < 1.0, f"came to rest {east_m:.2f} m east"
    assert abs(held.relative_altitude_m - TAKEOFF_ALT_M) < 1.0
    return held


def at_rest(velocity_ned: VelocityNed) -> bool:
    """Slower than :data:`REST_SPEED_M_S` horizontally and vertically."""
    return (
        horizontal_speed_m_s(velocity_ned) < REST_SPEED_M_S
        and abs(velocity_ned.down_m_s) < REST_SPEED_M_S
    )


async def land(watch: Watch, action: ActionAsync, held: Position) -> None:
    """Land where it holds; the autopilot disarms by itself on touch-down."""
    await command("land()", action.land(), COMMAND_TIMEOUT_S, watch.log)
    await watch.until(
        "LAND after land()", lambda t: t["flight_mode"] == FlightMode.LAND, COMMAND_TIMEOUT_S
    )
    await watch.until(
        "on the ground and disarmed",
        lambda t: (
            t["landed_state"] == LandedState.ON_GROUND
            and t["in_air"] is False
            and t["armed"] is False
        ),
        LAND_TIMEOUT_S,
    )
    down = watch.latest["position"]
    assert abs(down.relative_altitude_m) < 0.3, f"disarmed at {down.relative_altitude_m:.2f} m"
    north_m, east_m = north_east_m(down, held)
    off = f"landed ({north_m:.2f}, {east_m:.2f}) m from where it held: not straight down"
    assert abs(north_m) < 1.5, off
    assert abs(east_m) < 1.5, off
