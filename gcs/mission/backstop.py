"""The vehicles' own backstop for a silent ground station: how long each may coast.

When the ground station stops sending (its loop or process dies, the link
drops), each vehicle flies its last velocity until its autopilot's timeout:
ArduCopter in GUIDED brakes after GUID_TIMEOUT (3 s by default), PX4 leaves
OFFBOARD for COM_OBL_RC_ACT after COM_OF_LOSS_T (1 s). At 15 m/s, 3 s is 45 m,
several times the distance between neighbours. A mission therefore sets it,
per vehicle, to what its own parameters need (:func:`backstop_s`), and puts
the vehicle's value back when it ends.

The rule, all in the vehicle's seconds:

- density: two neighbours at the formation spacing delta, coasting head-on at
  the top speed each, use up the margin down to the separation limit in
  ``(delta - limit) / (2 v_top)``. ``v_top`` is the hardest bound on any
  command the mission sends: ``saturation.total_max_mps`` and, with the safety
  filter on, ``safety.max_speed_mps`` (the outer loop's 6 m/s is not a bound
  on the sum: the pair terms add to it). With no bound at all it is 0;
- never below its autopilot's floor (:attr:`Limits.floor_s`, ground-station
  time): a value a normal loop's jitter would trip would brake (ArduCopter) or
  throw out of OFFBOARD (PX4) a vehicle whose ground station is alive;
- never below what the link needs (:func:`link_need_s`): a setpoint every
  period through the measured loss, several of them lost in a row;
- within what the autopilot documents (:data:`LIMITS`).

Pure: no sockets, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm_core import SwarmParams
from swarm_core.alarms import separation_limit_m

FLOOR_S = 0.5
"""Lowest backstop, s of ground-station time: five periods of a 10 Hz loop. A setpoint may
then be late by four periods before the vehicle acts: one lost on the link, plus a pass held
up by what a busy ground station does besides (a supervision tick, a log chunk written, a
garbage collection; the loop's watchdog itself waits 0.4 s before it calls a loop stuck)."""
LOSS_RUN_CHANCE = 1e-6
"""Chance, per setpoint, that the run of lost ones starting there trips the backstop: at
10 Hz, one spurious trip in some 30 hours of flight per vehicle."""
MAX_LOSS_RUN = 30
"""Lost setpoints in a row counted at most (a link losing more than 60% is not flown on)."""


@dataclass(frozen=True)
class Limits:
    """What an autopilot accepts for its backstop, s."""

    low_s: float
    high_s: float
    floor_s: float = FLOOR_S
    """The lowest we set, s of ground-station time."""


PX4_FLOOR_S = 1.0
"""PX4's floor, its own default: a trip there is no brake but the end of OFFBOARD (the vehicle
does COM_OBL_RC_ACT, Return without RC, and leaves the swarm), and real PX4 vehicles were
flown with their positions, hence our setpoints, at 5 Hz: 0.5 s would be two lost in a row."""

LIMITS = {
    "ardupilot": Limits(0.1, 5.0),
    "px4": Limits(0.0, 60.0, PX4_FLOOR_S),
}
"""By autopilot name: ArduCopter documents GUID_TIMEOUT @Range 0.1 5 s (Parameters.cpp; it
does not enforce it on a PARAM_SET, so we do); PX4 COM_OF_LOSS_T 0 to 60 s. A trip of
ArduCopter's only brakes it to a hover in GUIDED until the next setpoint."""


def top_speed_mps(params: SwarmParams) -> float | None:
    """The fastest command the mission can send a vehicle, m/s (None: nothing bounds it)."""
    bounds = []
    if params.saturation.total_max_mps is not None:
        bounds.append(params.saturation.total_max_mps)
    if params.safety.enabled:
        bounds.append(params.safety.max_speed_mps)
    return min(bounds) if bounds else None


def density_s(params: SwarmParams) -> float:
    """Time two neighbours at the spacing, closing at twice the top speed, take to come to the
    separation limit, s (0 when the spacing is already at the limit or no speed bound)."""
    speed = top_speed_mps(params)
    margin = params.potential.delta_m - separation_limit_m(params)
    if speed is None or margin <= 0:
        return 0.0
    return margin / (2.0 * speed)


def link_need_s(period_s: float, loss: float, jitter_s: float) -> float:
    """The backstop a setpoint stream needs not to be tripped by a live link, s.

    One setpoint every ``period_s`` through ``loss`` (the fraction lost): runs of ``n``
    lost in a row happen with a chance loss^n per setpoint, so the gap between two that
    arrive is up to (n + 1) periods with loss^n at most :data:`LOSS_RUN_CHANCE`, plus
    ``jitter_s`` by which a setpoint may come late (the measured round trip bounds it).
    """
    loss = min(max(loss, 0.0), 1.0)
    if loss <= 0.0:
        run = 1
    elif loss >= 1.0:
        run = MAX_LOSS_RUN
    else:
        run = math.ceil(math.log(LOSS_RUN_CHANCE) / math.log(loss) - 1e-9)
        run = min(max(run, 1), MAX_LOSS_RUN)
    return (run + 1) * period_s + max(jitter_s, 0.0)


def backstop_s(
    params: SwarmParams,
    autopilot: str,
    *,
    period_s: float,
    loss: float = 0.0,
    jitter_s: float = 0.0,
    clock_rate: float = 1.0,
) -> float:
    """The backstop for a vehicle of ``autopilot`` flown with ``params``, s of its own clock.

    ``period_s`` is the control period (vehicle time), ``loss`` the link's measured loss,
    ``jitter_s`` how late a setpoint may come (ground-station time), ``clock_rate``
    vehicle seconds per ground-station second (K on a K-fold SITL).
    """
    limits = LIMITS[autopilot]
    rate = max(clock_rate, 1.0)
    need = max(
        density_s(params),
        limits.floor_s * rate,
        link_need_s(period_s, loss, jitter_s * rate),
    )
    return round(min(max(need, limits.low_s), limits.high_s), 3)
