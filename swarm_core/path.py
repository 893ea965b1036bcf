"""Path missions: a time-parametrised reference for the swarm centre (recommendation 2).

The paper flies A to B with a fixed goal, so the outer loop (eq. 18-19) asks
for k (rbar - x_d), which saturates at 6 m/s for any goal more than a few
metres away, and with the per-axis law it flies 45-degree legs. Its
recommendation 2 is trajectory shaping: give the outer loop a reference that
moves, x_d(t) with its velocity x_d'(t) as the feed-forward, at a pace the
swarm can follow. Then u_d = x_d' - k (rbar - x_d) stays near x_d' and never
reaches the limit.

The reference runs along the waypoints' polyline with each corner rounded by
a circular arc (so the velocity's direction turns smoothly, never jumps). Its
speed is the largest profile that respects, at every point, the leg's speed,
the corner's lateral acceleration (v^2 / r <= a_lat) and the path
acceleration a: a forward pass accelerates from each stop, a backward pass
brakes before each corner and stop (the standard two-pass profile on a
sampled arc length). The speed is continuous and the acceleration bounded.
Waypoints with a loiter time, the end and hairpin turns are stops.

Pure numpy: no clock. The caller says what time it is (s since the path
began) and gets the Goal to hand the controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm_core import _validate as v
from swarm_core.errors import ParameterError
from swarm_core.params import Goal, SaturationParams

MAX_WAYPOINTS = 1000
"""More than a QGroundControl survey of a field has; bounds the work of building a path."""
HAIRPIN_RAD = math.radians(170.0)
"""A turn sharper than this is flown as stop, turn, go: an arc would be too small to help."""
FEEDFORWARD_SHARE = 0.5
"""The share of the outer loop's limit the reference's own speed may take; the rest is
left to the feedback k (rbar - x_d), so the sum stays on the linear part of tanh."""


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A point of a path in the mission frame, with what to do on the way there."""

    position_enu_m: np.ndarray
    """Where the swarm centre should pass (or stop), m."""
    speed_mps: float | None = None
    """Speed on the leg that ends here, m/s; None: the path's cruise speed."""
    loiter_s: float = 0.0
    """Time to hold here before going on, s (0: pass through, corner rounded)."""

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "position_enu_m", v.vector3("Waypoint", "position_enu_m", self.position_enu_m)
        )
        object.__setattr__(
            self, "speed_mps", v.optional_positive("Waypoint", "speed_mps", self.speed_mps)
        )
        object.__setattr__(self, "loiter_s", v.non_negative("Waypoint", "loiter_s", self.loiter_s))


@dataclass(frozen=True, slots=True)
class PathShaping:
    """How the reference moves along a path: its speeds and accelerations."""

    cruise_mps: float = 3.0
    """Speed of legs that give none, m/s (at most half the outer loop's limit)."""
    accel_mps2: float = 0.5
    """Acceleration along the path, m/s^2: gentle, so a formation of agents follows as one."""
    lateral_accel_mps2: float = 0.5
    """Centripetal acceleration in corners, m/s^2: sets the corner speed, sqrt(a r). The
    path acceleration still applies on top, so the total is at most the two combined."""
    corner_m: float = 2.0
    """How far a rounded corner may pass from its waypoint, m (ArduCopter's WPNAV_RADIUS
    default is 2 m): it bounds the arc's radius."""
    ds_m: float = 0.2
    """Arc-length step of the sampled profile, m."""

    def __post_init__(self) -> None:
        for name in ("cruise_mps", "accel_mps2", "lateral_accel_mps2", "corner_m", "ds_m"):
            object.__setattr__(self, name, v.positive("PathShaping", name, getattr(self, name)))


def max_path_speed_mps(saturation: SaturationParams) -> float:
    """The fastest a reference may move so the outer-loop command stays inside its limit."""
    return FEEDFORWARD_SHARE * saturation.outer_max_mps


@dataclass(frozen=True, slots=True)
class PathSpec:
    """A path as asked for: waypoints and shaping, before it knows where it starts."""

    waypoints: tuple[Waypoint, ...]
    shaping: PathShaping = field(default_factory=PathShaping)

    def __post_init__(self) -> None:
        if not isinstance(self.waypoints, tuple) or not self.waypoints:
            raise ParameterError("PathSpec.waypoints must be a non-empty tuple of Waypoint")
        if len(self.waypoints) > MAX_WAYPOINTS:
            raise ParameterError(
                f"PathSpec.waypoints: {len(self.waypoints)} waypoints, at most {MAX_WAYPOINTS}"
            )
        for k, w in enumerate(self.waypoints):
            if not isinstance(w, Waypoint):
                raise ParameterError(f"PathSpec.waypoints[{k}] must be a Waypoint")

    def check_speeds(self, limit_mps: float) -> None:
        """ParameterError naming the first speed above ``limit_mps`` (max_path_speed_mps)."""
        asked = [("cruise_mps", self.shaping.cruise_mps)] + [
            (f"waypoints[{k}].speed_mps", w.speed_mps)
            for k, w in enumerate(self.waypoints)
            if w.speed_mps is not None
        ]
        for name, speed in asked:
            if speed is not None and speed > limit_mps + 1e-9:
                raise ParameterError(
                    f"path {name} = {speed:g} m/s is above {limit_mps:g} m/s, the most a path "
                    f"may ask: half the outer loop's limit, so its command never saturates"
                )


@dataclass(frozen=True, slots=True)
class PathProgress:
    """Where the swarm centre is along the path at one moment."""

    leg: int
    """Leg the centre is on, 0-based: leg k runs from point k to waypoint k (point 0 is
    the start); a corner's arc counts to the leg it turns onto."""
    along_m: float
    """Distance along the (rounded) path of the point nearest the centre, m."""
    cross_track_m: float
    """Distance from the centre to that point, m."""
    lag_m: float
    """How far the centre is behind the reference along the path, m (negative: ahead)."""
    done: bool
    """The reference has reached the last waypoint and finished its loiter."""


class PathReference:
    """The swarm centre's reference x_d(t), x_d'(t) along a path, from its start point."""

    def __init__(self, start_enu_m: np.ndarray, spec: PathSpec, *, limit_mps: float) -> None:
        if not isinstance(spec, PathSpec):
            raise ParameterError(f"spec must be a PathSpec, got {type(spec).__name__}")
        spec.check_speeds(limit_mps)
        self.spec = spec
        self.start_enu_m = v.vector3("PathReference", "start_enu_m", start_enu_m)
        pts = np.vstack([self.start_enu_m] + [w.position_enu_m for w in spec.waypoints])
        shaping = spec.shaping
        speeds = [w.speed_mps or shaping.cruise_mps for w in spec.waypoints]
        stops = [w.loiter_s > 0 for w in spec.waypoints]
        pos, tan, cap, leg, stop_at = _sample(pts, speeds, stops, shaping)
        speed = _profile(pos, cap, shaping.accel_mps2)
        ds = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        mean = speed[1:] + speed[:-1]
        dt = np.divide(2.0 * ds, mean, out=np.zeros_like(ds), where=mean > 0)
        t = np.concatenate([[0.0], np.cumsum(dt)])
        s = np.concatenate([[0.0], np.cumsum(ds)])
        vel = tan * speed[:, None]
        # A loiter is the same sample twice, the second one later by the loiter time.
        for k in sorted(stop_at, reverse=True):
            wait = spec.waypoints[stop_at[k]].loiter_s
            t = np.concatenate([t[: k + 1], t[k:] + wait])
            s, pos, vel, leg = (np.insert(a, k, a[k], axis=0) for a in (s, pos, vel, leg))
        self.t_s, self.s_m, self.pos_enu_m, self.vel_enu_mps, self.leg = t, s, pos, vel, leg
        self.duration_s = float(t[-1])
        self.length_m = float(s[-1])
        self.legs = len(spec.waypoints)
        self.final = Goal(pts[-1].copy(), np.zeros(3))

    def goal_at(self, t_s: float) -> Goal:
        """The reference at ``t_s`` seconds since the path began (clamped to its ends)."""
        t = min(max(float(t_s), 0.0), self.duration_s)
        k = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 2))
        span = self.t_s[k + 1] - self.t_s[k]
        f = (t - self.t_s[k]) / span if span > 0 else 0.0
        pos = self.pos_enu_m[k] + f * (self.pos_enu_m[k + 1] - self.pos_enu_m[k])
        vel = self.vel_enu_mps[k] + f * (self.vel_enu_mps[k + 1] - self.vel_enu_mps[k])
        if t >= self.duration_s:
            vel = np.zeros(3)
        return Goal(pos, vel)

    def along_at(self, t_s: float) -> float:
        """The reference's distance along the path at ``t_s``, m."""
        return float(np.interp(min(max(t_s, 0.0), self.duration_s), self.t_s, self.s_m))

    def progress(
        self, centre_enu_m: np.ndarray, t_s: float, window_m: float = 50.0
    ) -> PathProgress:
        """Where the centre is along the path, searched within ``window_m`` of the reference
        (a path that crosses itself must not make the centre jump to the other branch)."""
        c = np.asarray(centre_enu_m, dtype=float).reshape(3)
        s_ref = self.along_at(t_s)
        near = np.flatnonzero(np.abs(self.s_m - s_ref) <= window_m)
        d = np.linalg.norm(self.pos_enu_m[near] - c, axis=1)
        k = int(near[int(np.argmin(d))])
        return PathProgress(
            leg=int(self.leg[k]),
            along_m=float(self.s_m[k]),
            cross_track_m=float(d.min()),
            lag_m=s_ref - float(self.s_m[k]),
            done=t_s >= self.duration_s,
        )

    def polyline_enu_m(self, step_m: float = 2.0) -> np.ndarray:
        """The rounded path the reference flies, thinned to about ``step_m``, (M, 3), m."""
        stride = max(1, round(step_m / self.spec.shaping.ds_m))
        keep = np.unique(np.concatenate([np.arange(0, len(self.s_m), stride), [len(self.s_m) - 1]]))
        out: np.ndarray = self.pos_enu_m[keep]
        return out


def _sample(
    pts: np.ndarray, speeds: list[float], stops: list[bool], shaping: PathShaping
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[int, int]]:
    """The path sampled every ~ds: positions, unit tangents, speed caps, leg of each sample,
    and the sample index of each loiter stop (-> waypoint index)."""
    legs = np.diff(pts, axis=0)
    length = np.linalg.norm(legs, axis=1)
    unit = np.divide(legs, length[:, None], out=np.zeros_like(legs), where=length[:, None] > 0)
    n = len(speeds)
    # Where each leg's straight part begins and ends, and the arc (if any) at its end.
    trim_in = np.zeros(n)
    trim_out = np.zeros(n)
    arcs: list[tuple[float, float] | None] = [None] * n  # (radius, turn angle) at waypoint k
    for k in range(n - 1):
        if stops[k] or length[k] == 0 or length[k + 1] == 0:
            continue
        turn = math.acos(float(np.clip(unit[k] @ unit[k + 1], -1.0, 1.0)))
        if turn < 1e-6 or turn > HAIRPIN_RAD:
            continue
        half = turn / 2.0
        r = shaping.corner_m / (1.0 / math.cos(half) - 1.0)
        tangent = min(r * math.tan(half), 0.5 * length[k], 0.5 * length[k + 1])
        r = tangent / math.tan(half)
        trim_out[k], trim_in[k + 1] = tangent, tangent
        arcs[k] = (r, turn)
    pos: list[np.ndarray] = [pts[:1]]
    tan: list[np.ndarray] = [unit[:1]]
    cap: list[np.ndarray] = [np.zeros(1)]
    leg: list[np.ndarray] = [np.zeros(1, dtype=int)]
    stop_at: dict[int, int] = {}
    count = 1
    for k in range(n):
        a = pts[k] + unit[k] * trim_in[k]
        b = pts[k + 1] - unit[k] * trim_out[k]
        straight = float(np.linalg.norm(b - a))
        m = max(1, math.ceil(straight / shaping.ds_m))
        f = np.arange(1, m + 1)[:, None] / m
        seg_pos = a + f * (b - a)
        seg_cap = np.full(m, speeds[k])
        arc = arcs[k]
        if arc is None:
            seg_cap[-1] = 0.0  # a stop: loiter, hairpin, the end, or a zero-length leg
            if stops[k]:
                stop_at[count + m - 1] = k
            pos.append(seg_pos)
            tan.append(np.repeat(unit[k : k + 1], m, axis=0))
            cap.append(seg_cap)
            leg.append(np.full(m, k))
            count += m
            continue
        r, turn = arc
        normal = unit[k + 1] - (unit[k + 1] @ unit[k]) * unit[k]
        normal = normal / np.linalg.norm(normal)
        centre = b + normal * r
        j = max(2, math.ceil(r * turn / shaping.ds_m))
        phi = np.arange(1, j + 1)[:, None] * (turn / j)
        arc_pos = centre + r * (-normal * np.cos(phi) + unit[k] * np.sin(phi))
        arc_tan = normal * np.sin(phi) + unit[k] * np.cos(phi)
        corner = min(speeds[k], speeds[k + 1], math.sqrt(shaping.lateral_accel_mps2 * r))
        pos += [seg_pos, arc_pos]
        tan += [np.repeat(unit[k : k + 1], m, axis=0), arc_tan]
        cap += [seg_cap, np.full(j, corner)]
        leg += [np.full(m, k), np.full(j, k + 1)]
        count += m + j
    return (
        np.vstack(pos),
        np.vstack(tan),
        np.concatenate(cap),
        np.concatenate(leg),
        stop_at,
    )


def _profile(pos: np.ndarray, cap: np.ndarray, accel_mps2: float) -> np.ndarray:
    """The fastest speed under ``cap`` at every sample with |dv/dt| <= accel (two passes)."""
    ds = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    speed = cap.astype(float).copy()
    for k in range(len(ds)):  # accelerate out of every stop
        speed[k + 1] = min(speed[k + 1], math.sqrt(speed[k] ** 2 + 2.0 * accel_mps2 * ds[k]))
    for k in range(len(ds) - 1, -1, -1):  # brake into every corner and stop
        speed[k] = min(speed[k], math.sqrt(speed[k + 1] ** 2 + 2.0 * accel_mps2 * ds[k]))
    return speed
