"""Can a vehicle fly this mission on what its battery reports? A pure estimate, no I/O.

The charge a mission takes is its flight time times the current the vehicle
draws: (path length / cruise speed + extra time) x current. The current is
the one the vehicle reports while flying (a multirotor cruising at a few m/s
draws about its hover current: the thrust barely changes), else a stated
default, :data:`DEFAULT_CURRENT_A`. What is available is the remaining charge
the vehicle reports, less a reserve kept for landing: by default 20 % of the
capacity, the share the ArduPilot wiki suggests for BATT_LOW_MAH ("20% of the
battery's full capacity is a good choice"), so a plan that passes lands
before ArduCopter's capacity failsafe would fire.

Percentages are of the pack's capacity. The capacity is taken as given, or
recovered from what ArduPilot reports, since it computes remaining % as
(BATT_CAPACITY - consumed) / BATT_CAPACITY: capacity = consumed / (1 - pct),
once at most 90 % is left (the % is a whole number, so its error is then
under a tenth of 1 - pct).
A vehicle that reports neither is not judged (``known`` False, ``enough``
True: there is nothing to refuse on), and the reason says so.

A fleet is judged before a mission is accepted (:func:`check_fleet`,
:func:`refusal`): each chosen vehicle against the route the swarm's centre
will fly, from the service's fleet snapshot (:func:`gcs.snapshot.vehicle_row`).
The time is conservative: the route's length at the cruise speed (a path's own
cruise speed; an A-to-B mission flies at the outer loop's limit, which the
potential field holds until close to B: case II's 150 m took about 25 s at
6 m/s), plus the climb to the mission altitude at :data:`CLIMB_MPS`, the time
the arrival takes to settle (:data:`ARRIVAL_HOLD_S`) and any loiters, and the
descent at :data:`DESCENT_MPS` when the mission ends with a landing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from gcs.errors import GcsError
from swarm_core.path import PathSpec

DEFAULT_CURRENT_A = 5.0
"""Cruise current when the vehicle has reported none in flight, A: the simulated OS4 airframe
hovers on 4.3-4.9 A from its 3S pack (sitl_quad.battery), rounded up."""

DEFAULT_RESERVE_PCT = 20.0
"""Charge kept for landing, % of capacity (the ArduPilot wiki's suggested BATT_LOW_MAH)."""

MIN_FLYING_CURRENT_A = 1.0
"""A reported current below this is avionics only (a vehicle idling or on the ground), not a
cruise current, A."""


RECOVER_CAPACITY_BELOW_PCT = 90.0
"""The capacity is recovered from remaining % and consumed mAh only at or below this %."""

CLIMB_MPS = 1.0
"""Climb rate counted for the take-off, m/s: slower than ArduCopter's 2.5 m/s WPNAV_SPEED_UP,
as the take-off is (the sped-up SITL's arm, take-off and climb to 9.5 m took 12 s)."""

DESCENT_MPS = 0.5
"""Descent rate counted for a landing, m/s: ArduCopter's LAND_SPEED default, its slowest stage."""

ARRIVAL_HOLD_S = 15.0
"""Time counted at B for the swarm to settle and be judged arrived, s (the field slows the
last metres down; the arrival is judged over a few seconds of stillness)."""

FLYING_ABOVE_M = 1.0
"""A vehicle armed and this high in the mission frame is flying: its current is a cruise
current, m."""

CHARGE_STATE_NAMES = {
    1: "OK",
    2: "LOW",
    3: "CRITICAL",
    4: "EMERGENCY",
    5: "FAILED",
    6: "UNHEALTHY",
    7: "CHARGING",
}
"""MAVLink's MAV_BATTERY_CHARGE_STATE by value (BATTERY_STATUS.charge_state; 0 is undefined)."""

LOW_CHARGE_STATES = frozenset({2, 3, 4})
"""Charge states ArduPilot reports once a battery failsafe level is reached (LOW, CRITICAL)
or past it (EMERGENCY)."""


class EnergyError(GcsError, ValueError):
    """An energy estimate was asked with impossible inputs (negative length, zero speed...)."""


@dataclass(frozen=True, slots=True)
class EnergyEstimate:
    """What a mission needs against what the battery has, in % of capacity and mAh."""

    enough: bool
    """The remaining charge covers the mission and the reserve (True when not ``known``)."""
    known: bool
    """The battery reported enough to judge (remaining %, or consumed mAh and a capacity)."""
    flight_time_s: float
    """Path time at cruise speed plus the extra time, s."""
    current_a: float
    """The current the estimate assumes, A."""
    current_source: str
    """``"reported"`` (the vehicle's own draw in flight) or ``"default"``."""
    needed_mah: float
    """Charge the mission takes, mAh."""
    needed_pct: float | None
    """The same in % of capacity (None when the capacity is unknown)."""
    available_pct: float | None
    """Remaining charge, % of capacity (None: not reported)."""
    reserve_pct: float
    """The reserve held back, % of capacity."""
    margin_pct: float | None
    """available - reserve - needed, % (None when not known); negative means short."""
    capacity_mah: float | None
    """The pack's capacity used, mAh (given, or recovered from the reports; None: unknown)."""
    why: str
    """One line for the operator: the figures and the verdict."""


class BatteryReport(Protocol):
    """What the estimate reads of a vehicle (gcs.mavlink.fleet.VehicleRecord has it)."""

    battery_pct: int | None
    battery_consumed_mah: float | None
    battery_current_a: float | None


def capacity_from_reports(remaining_pct: float | None, consumed_mah: float | None) -> float | None:
    """The capacity, mAh, that ArduPilot's remaining % and consumed mAh imply (None if they
    cannot: nothing used yet, an empty report, or above 90 % left, where a whole-number %
    leaves the ratio too uncertain)."""
    if remaining_pct is None or consumed_mah is None:
        return None
    if not (0.0 < remaining_pct <= RECOVER_CAPACITY_BELOW_PCT) or consumed_mah <= 0.0:
        return None
    return consumed_mah / (1.0 - remaining_pct / 100.0)


def cruise_current(reported_a: float | None, flying: bool) -> tuple[float, str]:
    """The current to plan with and where it came from: the vehicle's own while it flies."""
    if flying and reported_a is not None and reported_a >= MIN_FLYING_CURRENT_A:
        return float(reported_a), "reported"
    return DEFAULT_CURRENT_A, "default"


def estimate(
    *,
    path_length_m: float,
    cruise_speed_mps: float,
    remaining_pct: float | None = None,
    consumed_mah: float | None = None,
    capacity_mah: float | None = None,
    current_a: float | None = None,
    current_source: str = "given",
    reserve_pct: float = DEFAULT_RESERVE_PCT,
    reserve_mah: float | None = None,
    extra_time_s: float = 0.0,
) -> EnergyEstimate:
    """Whether the battery covers ``path_length_m`` at ``cruise_speed_mps`` plus a reserve.

    ``remaining_pct`` is what the vehicle reports; without it, ``consumed_mah``
    and ``capacity_mah`` give it. ``current_a`` defaults to
    :data:`DEFAULT_CURRENT_A`. The reserve is ``reserve_pct`` of capacity, or
    ``reserve_mah`` (ArduCopter's BATT_LOW_MAH) when given and the capacity is
    known. ``extra_time_s`` covers climbs, loiters and the landing.
    """
    _check(
        _finite(
            path_length_m,
            cruise_speed_mps,
            remaining_pct,
            consumed_mah,
            capacity_mah,
            current_a,
            reserve_pct,
            reserve_mah,
            extra_time_s,
        ),
        "energy estimate inputs must be finite numbers",
    )
    _check(path_length_m >= 0, f"path_length_m must be >= 0, got {path_length_m}")
    _check(cruise_speed_mps > 0, f"cruise_speed_mps must be > 0, got {cruise_speed_mps}")
    _check(extra_time_s >= 0, f"extra_time_s must be >= 0, got {extra_time_s}")
    _check(0 <= reserve_pct < 100, f"reserve_pct must be in 0..100, got {reserve_pct}")
    if current_a is None:
        current_a, current_source = DEFAULT_CURRENT_A, "default"
    _check(current_a >= 0, f"current_a must be >= 0, got {current_a}")
    if capacity_mah is not None:
        _check(capacity_mah > 0, f"capacity_mah must be > 0, got {capacity_mah}")
    else:
        capacity_mah = capacity_from_reports(remaining_pct, consumed_mah)
    if remaining_pct is None and consumed_mah is not None and capacity_mah is not None:
        remaining_pct = 100.0 * (capacity_mah - consumed_mah) / capacity_mah
    available = None if remaining_pct is None else min(max(float(remaining_pct), 0.0), 100.0)

    flight_s = path_length_m / cruise_speed_mps + extra_time_s
    needed_mah = current_a * flight_s / 3.6
    reserve = reserve_pct
    if reserve_mah is not None and capacity_mah is not None:
        _check(reserve_mah >= 0, f"reserve_mah must be >= 0, got {reserve_mah}")
        reserve = 100.0 * reserve_mah / capacity_mah
    needed_pct = None if capacity_mah is None else 100.0 * needed_mah / capacity_mah
    flight = (
        f"{path_length_m:.0f} m at {cruise_speed_mps:g} m/s ({flight_s / 60:.1f} min) "
        f"at {current_a:.1f} A ({current_source})"
    )
    common: dict[str, Any] = {
        "flight_time_s": flight_s,
        "current_a": current_a,
        "current_source": current_source,
        "needed_mah": needed_mah,
        "needed_pct": needed_pct,
        "available_pct": available,
        "reserve_pct": reserve,
        "capacity_mah": capacity_mah,
    }
    if available is None or needed_pct is None:
        missing = "remaining charge" if available is None else "pack capacity"
        return EnergyEstimate(
            enough=True,
            known=False,
            margin_pct=None,
            why=f"not checked: no {missing} reported; {flight} takes {needed_mah:.0f} mAh",
            **common,
        )
    margin = available - reserve - needed_pct
    enough = margin >= 0.0
    verdict = f"{margin:.0f}% to spare" if enough else f"short by {-margin:.0f}%"
    return EnergyEstimate(
        enough=enough,
        known=True,
        margin_pct=margin,
        why=(
            f"needs {needed_pct:.0f}% ({needed_mah:.0f} mAh) for {flight}; has {available:.0f}%"
            f" with {reserve:.0f}% reserve: {verdict}"
        ),
        **common,
    )


def estimate_for(
    vehicle: BatteryReport,
    *,
    path_length_m: float,
    cruise_speed_mps: float,
    flying: bool,
    capacity_mah: float | None = None,
    reserve_pct: float = DEFAULT_RESERVE_PCT,
    reserve_mah: float | None = None,
    extra_time_s: float = 0.0,
) -> EnergyEstimate:
    """:func:`estimate` from what a vehicle last reported (``flying``: its current is a cruise
    current, e.g. armed and in the air)."""
    current, source = cruise_current(vehicle.battery_current_a, flying)
    return estimate(
        path_length_m=path_length_m,
        cruise_speed_mps=cruise_speed_mps,
        remaining_pct=None if vehicle.battery_pct is None else float(vehicle.battery_pct),
        consumed_mah=vehicle.battery_consumed_mah,
        capacity_mah=capacity_mah,
        current_a=current,
        current_source=source,
        reserve_pct=reserve_pct,
        reserve_mah=reserve_mah,
        extra_time_s=extra_time_s,
    )


def route_length_m(route_enu_m: ArrayLike) -> float:
    """Length of a (K, 3) polyline, m (0 for a single point)."""
    pts = np.asarray(route_enu_m, dtype=float)
    _check(
        pts.ndim == 2 and pts.shape[1] == 3 and len(pts) >= 1,
        f"route_enu_m must be a (K, 3) polyline, got shape {pts.shape}",
    )
    _check(bool(np.isfinite(pts).all()), "route_enu_m must be finite")
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


@dataclass(frozen=True, slots=True)
class MissionRoute:
    """What a mission asks of the swarm's centre, for :func:`check_fleet`."""

    route_enu_m: np.ndarray
    """(K, 3) polyline from the swarm's centre to B, mission frame, m."""
    cruise_speed_mps: float
    """The speed it is flown at, m/s: conservative (the slowest leg of a path)."""
    loiter_s: float
    """A path's loiter times, summed, s."""


def mission_route(
    centre_enu_m: ArrayLike,
    goal_enu_m: ArrayLike,
    *,
    outer_max_mps: float,
    altitude_m: float,
    path: PathSpec | None = None,
    rtl: bool = False,
) -> MissionRoute:
    """The route of a mission about to start, from the swarm's centre now.

    A to B: the straight line to the goal at the outer loop's limit
    (``params.saturation.outer_max_mps``), the speed the potential field flies
    until close to B. A path: through its waypoints at the slowest of its cruise
    speed and its legs' own speeds, its loiters counted apart. The route starts
    at ``altitude_m`` above the centre (the climb is counted by
    :func:`check_fleet`). With ``rtl`` (``on_arrival`` "rtl") it goes on from B
    back to the start, where the vehicles' homes are when they took off from there.
    """
    start = np.array(centre_enu_m, dtype=float).reshape(3)
    start[2] = altitude_m
    if path is None:
        points = [start, np.asarray(goal_enu_m, dtype=float).reshape(3)]
        speed, loiter = float(outer_max_mps), 0.0
    else:
        points = [start] + [w.position_enu_m for w in path.waypoints]
        legs = [w.speed_mps or path.shaping.cruise_mps for w in path.waypoints]
        speed, loiter = min(legs), float(sum(w.loiter_s for w in path.waypoints))
    if rtl:
        points.append(start)
    return MissionRoute(np.vstack(points), speed, loiter)


@dataclass(slots=True)
class _Reported:
    """A snapshot row read as a :class:`BatteryReport`."""

    battery_pct: int | None
    battery_consumed_mah: float | None
    battery_current_a: float | None


def check_fleet(
    rows: Iterable[Mapping[str, Any]],
    route_enu_m: ArrayLike,
    cruise_speed_mps: float,
    *,
    altitude_m: float = 0.0,
    hold_s: float = ARRIVAL_HOLD_S,
    land: bool = False,
    capacity_mah: float | None = None,
    reserve_pct: float = DEFAULT_RESERVE_PCT,
) -> dict[int, EnergyEstimate]:
    """Each vehicle's estimate for flying ``route_enu_m``, by vehicle id.

    ``rows`` are the service's fleet snapshot rows of the chosen vehicles
    (:func:`gcs.snapshot.vehicle_row`: ``id``, ``armed``, ``position_enu_m`` and
    the ``battery_*`` fields). ``route_enu_m`` is the (K, 3) polyline the
    swarm's centre flies: from the centre straight to B for an A-to-B mission,
    through the waypoints for a path (and on to home when the mission ends in
    RTL, with ``land``). The time counted is the route at
    ``cruise_speed_mps``, the climb from the vehicle's height to ``altitude_m``
    at :data:`CLIMB_MPS`, ``hold_s`` (settling at B, plus a path's loiters) and,
    with ``land``, the descent from ``altitude_m`` at :data:`DESCENT_MPS`.
    The current is the vehicle's own while it flies, else the default.
    ``capacity_mah``: the packs' capacity when the operator knows it, else each
    is recovered from its reports.

    A vehicle that reports no remaining charge, or whose capacity cannot be
    known (a full pack that has used nothing yet, when ``capacity_mah`` is not
    given), is not judged: its estimate has ``known`` False and ``enough`` True.
    """
    length = route_length_m(route_enu_m)
    _check(math.isfinite(altitude_m), "altitude_m must be finite")
    _check(math.isfinite(hold_s) and hold_s >= 0, f"hold_s must be >= 0, got {hold_s}")
    out = {}
    for row in rows:
        pos = row.get("position_enu_m")
        height = None if pos is None else float(pos[2])
        flying = bool(row.get("armed")) and height is not None and height > FLYING_ABOVE_M
        climb_m = max(0.0, altitude_m - (height or 0.0))
        extra = climb_m / CLIMB_MPS + hold_s + (max(altitude_m, 0.0) / DESCENT_MPS if land else 0.0)
        report = _Reported(
            row.get("battery_pct"), row.get("battery_consumed_mah"), row.get("battery_current_a")
        )
        out[int(row["id"])] = estimate_for(
            report,
            path_length_m=length,
            cruise_speed_mps=cruise_speed_mps,
            flying=flying,
            capacity_mah=capacity_mah,
            reserve_pct=reserve_pct,
            extra_time_s=extra,
        )
    return out


def shortfall(vehicle_id: int, e: EnergyEstimate) -> str:
    """One vehicle's estimate in a line: "vehicle 3: needs ~41% (6.2 min at 12.5 A) + 20%
    reserve, has 30%"."""
    needed = "?" if e.needed_pct is None else f"{e.needed_pct:.0f}"
    has = "?" if e.available_pct is None else f"{e.available_pct:.0f}"
    assumed = "" if e.current_source == "reported" else f" {e.current_source}"
    return (
        f"vehicle {vehicle_id}: needs ~{needed}% ({e.flight_time_s / 60:.1f} min at "
        f"{e.current_a:.1f} A{assumed}) + {e.reserve_pct:.0f}% reserve, has {has}%"
    )


def refusal(estimates: Mapping[int, EnergyEstimate]) -> str | None:
    """Why the fleet cannot fly the mission, naming every vehicle short of charge with its
    estimate; None when every judged vehicle can (the unjudged ones do not refuse)."""
    short = [shortfall(k, e) for k, e in sorted(estimates.items()) if not e.enough]
    if not short:
        return None
    return "not enough battery to finish the mission: " + "; ".join(short)


def fleet_refusal(
    rows: Iterable[Mapping[str, Any]],
    goal_enu_m: ArrayLike,
    *,
    outer_max_mps: float,
    altitude_m: float,
    path: PathSpec | None = None,
    on_arrival: str = "hold",
    reserve_pct: float = DEFAULT_RESERVE_PCT,
) -> str | None:
    """Why these vehicles (snapshot rows) cannot fly this mission on their batteries, or None.

    The whole check in one call, for :meth:`gcs.service.SwarmService.submit`
    once the vehicles are chosen: the route from the centre of those placed
    (:func:`mission_route`; none placed: nothing to judge), each vehicle's
    estimate (:func:`check_fleet`: settling at B and the loiters held, the
    descent counted unless ``on_arrival`` is "hold"), and the one-line
    :func:`refusal`.
    """
    rows = list(rows)
    placed = [r["position_enu_m"] for r in rows if r.get("position_enu_m") is not None]
    if not placed:
        return None
    route = mission_route(
        np.mean(np.asarray(placed, dtype=float), axis=0),
        goal_enu_m,
        outer_max_mps=outer_max_mps,
        altitude_m=altitude_m,
        path=path,
        rtl=on_arrival == "rtl",
    )
    estimates = check_fleet(
        rows,
        route.route_enu_m,
        route.cruise_speed_mps,
        altitude_m=altitude_m,
        hold_s=ARRIVAL_HOLD_S + route.loiter_s,
        land=on_arrival != "hold",
        reserve_pct=reserve_pct,
    )
    return refusal(estimates)


def _check(ok: bool, message: str) -> None:
    if not ok:
        raise EnergyError(message)


def _finite(*values: float | None) -> bool:
    return all(v is None or math.isfinite(v) for v in values)


__all__ = [
    "ARRIVAL_HOLD_S",
    "CHARGE_STATE_NAMES",
    "CLIMB_MPS",
    "DEFAULT_CURRENT_A",
    "DEFAULT_RESERVE_PCT",
    "DESCENT_MPS",
    "LOW_CHARGE_STATES",
    "BatteryReport",
    "EnergyError",
    "EnergyEstimate",
    "MissionRoute",
    "capacity_from_reports",
    "check_fleet",
    "cruise_current",
    "estimate",
    "estimate_for",
    "fleet_refusal",
    "mission_route",
    "refusal",
    "route_length_m",
    "shortfall",
]
