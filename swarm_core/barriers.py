"""The safety filter's constraint rows: one control barrier function per neighbour,
obstacle, fence wall and the floor, as linear rows a . u >= b on each agent's velocity
command.

The vehicle model, and why the constraint is exact for it. A quadrotor does
not fly its command at once: it tracks it with a lag. With a first-order lag
of time constant tau (v' = (u - v) / tau), the *lead point* q = p + tau v
moves exactly with the command (q' = v + tau v' = u). So for a pair i, j and
the unit vector n from j to i, the lead-point gap sigma = n . (q_i - q_j)
changes over a control period T, with the commands held (zero-order hold), by
exactly n . (u_i - u_j) T. The position gap s = n . (p_i - p_j) follows
sigma as a low-pass (s' = (sigma - s) / tau), so while sigma stays above the
limit D and s starts above it, s, and with it the true distance |p_i - p_j|
>= s, stays above D for the whole period. The discrete barrier asks

    sigma(T) - D >= (1 - lam) (sigma - D),   lam = min(1, rate * T)

that is n . (u_i - u_j) >= -(lam / T) (sigma - D), and each agent of a pair
that hears the other takes half: n . u_i >= -(lam / T) (sigma - D) / 2 for i
and the mirror for j, which sum to the pair's constraint whatever the other
commands. A vehicle that does not run the filter (held, lost, foreign) is
assumed to hold its velocity, and the agent takes the whole constraint.
Obstacles are convex, so the plane tangent at the nearest surface point
bounds the distance the same way, with the agent taking all of it.

Any lag up to tau. The rows above are exact for a lag of exactly tau; a
vehicle that tracks faster (down to a point mass, tau = 0) breaks them when
it is separating (its lead point promises separation it can cancel at once).
Each row's bound is affine in tau, so asking it for both tau and 0 asks it
for every lag in between: every neighbour and obstacle gives two rows, and
the filter is sound for any first-order lag from 0 to ``tracking_tau_s``.

Old and uncertain states. A neighbour's state heard ``age`` seconds ago is
moved forward by its velocity times its age; since no vehicle accelerates
faster than ``accel_max_mps2``, its true position then lies within
a age^2 / 2 and its velocity within a age, so the limit D grows by
a age^2 / 2 + tau a age, plus the position uncertainty each vehicle reports
(one sigma, its GPS eph).

Commands held longer than a period (a late ground station). The rows plan
over the horizon a command is really held for, ``hold_s`` (per agent, >= the
nominal period ``dt_s``; equal to it everywhere, the rows are bit for bit those
of a punctual loop). A robust barrier for a sampled-data system bounds the
state's evolution over the sampling interval under the held command; here the
lead point makes that bound exact: with u held for H, sigma(H) - D =
(sigma - D) + n . (u_i - u_j) H, so the decay is capped at gap / H (not gap /
T) and the rate at 1 / H. The braking rows (closing pairs) ask
the continuous inequality dh/dt >= -alpha(h) at the sample only, which a long
hold outruns (the pair builds up speed the reserve then lacks); for a hold
longer than the period each lagged row also asks that the reserve be whole at
the hold's end, computed exactly for the lag (:func:`held_bound`).
The position row (tau = 0) is exact for a point
mass held H with the same cap. A pair's row is shared, so both agents must use
the same horizon or their halves no longer add up to the pair's row (the split
is computed from beta): each uses the larger of the two holds, a symmetric
function of the pair (both compute it alike) and the smallest one sound for
whichever command stays in force longer. The agent's own report is ``age``
old (the loop's latency, the link's delay) like a neighbour's: the vehicle
may have moved |v| age + a age^2 / 2 since, and its lead point tau a age more,
which widens its own uncertainty (:func:`swarm_core.safety.filter_agents`).

Where the halves meet. The certificates split each pair's row at zero
velocity, so that u = 0 meets every row of every agent (the filter's problem
is then never empty), but that brakes every pair cruising in line closer than
2 speed / rate. Here a pair whose present velocities meet its row splits at
its mean velocity along n, so that keeping those velocities meets both
halves and a pair flying together is left alone; any other pair splits at
that mean clipped to +-beta / 2, so that u = 0 meets both halves. Both agents
compute the same split (it is antisymmetric in n), so the halves add up.
Should an agent's rows conflict all the same (pairs of both kinds, a gap
already negative, a neighbour that does not cooperate), it takes the command
that violates them least (DAQP's soft constraints) and says so
(``infeasible``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_core.obstacles import ObstacleSet, surface_geometry
from swarm_core.params import SafetyParams


@dataclass(frozen=True, slots=True)
class Rows:
    """Constraint rows a . u >= b for R agents, K rows each (masked)."""

    a: np.ndarray  # (R, K, 3) unit vectors
    b: np.ndarray  # (R, K) m/s
    gap: np.ndarray  # (R, K) lead-point gap above the limit, m
    mask: np.ndarray  # (R, K) bool

    @classmethod
    def none(cls, r: int) -> Rows:
        """No rows for any of ``r`` agents (no obstacles, no floor)."""
        empty = np.zeros((r, 0))
        return cls(a=np.zeros((r, 0, 3)), b=empty, gap=empty, mask=empty.astype(bool))


def decay_rate(params: SafetyParams, dt_s: float) -> float:
    """lam / T: the barrier's allowed decay per second, capped at one period's worth
    (``dt_s`` may be the hold a command really has; :func:`decay_rates` per agent).

    A vehicle that tracks faster than tau (a point mass at the extreme) can leave the
    lead-point row's safe set when rate (T + tau) > 1; the position row, exact for it,
    then holds the distance, and the lead rows give way first (the safety
    filter's QP).
    """
    return min(params.rate_per_s, 1.0 / dt_s)


def decay_rates(params: SafetyParams, hold_s: np.ndarray) -> np.ndarray:
    """:func:`decay_rate` for each hold (any shape), 1/s: one hold's worth at most."""
    rates: np.ndarray = np.minimum(params.rate_per_s, 1.0 / np.asarray(hold_s, dtype=float))
    return rates


def held_bound(
    beta: np.ndarray,
    gap_m: np.ndarray,
    lead_gap_m: np.ndarray,
    closing_mps: np.ndarray,
    hold_s: np.ndarray,
    dt_s: float,
    tau: float,
    decel_mps2: float,
) -> np.ndarray:
    """A lagged row's bound, made sound over a hold of ``hold_s`` (module docstring).

    Held for H, a closing command x (the commands' difference along -n) takes the pair
    to h(H) = (lead gap) - x H - max(c(H), 0)^2 / (2 decel), c(H) = c E + x (1 - E),
    E = exp(-H / tau): exact for the lag, concave in x. The row asks h(H) >= min(h, 0)
    (the reserve is whole again at the next command, or no worse), i.e. x <= x_max in
    closed form; while x <= x_max the lead point, and so the vehicle, stays off the limit
    for the whole hold. Where the hold is the nominal period ``beta`` is returned bit for
    bit; the position rows (tau = 0) are exact over the hold by their cap alone.
    """
    long = hold_s > dt_s
    if tau == 0.0 or not np.any(long):
        return beta
    h = np.broadcast_to(hold_s, beta.shape)
    e = np.exp(-h / tau)
    k = 1.0 - e
    target = np.minimum(gap_m, 0.0)
    x1 = (lead_gap_m - target) / h
    c_end = closing_mps * e + x1 * k
    ratio = h / k
    y = decel_mps2 * (
        -ratio + np.sqrt(ratio * ratio + 2.0 * np.maximum(ratio * c_end, 0.0) / decel_mps2)
    )
    x_max = np.where(c_end <= 0.0, x1, (y - closing_mps * e) / k)
    out: np.ndarray = np.where(long, np.maximum(beta, -x_max), beta)
    return out


def pair_rows(
    own_pos: np.ndarray, own_vel: np.ndarray, own_sigma: np.ndarray, others_pos: np.ndarray,
    others_vel: np.ndarray, others_age: np.ndarray, others_sigma: np.ndarray, mask: np.ndarray,
    reciprocal: np.ndarray, params: SafetyParams, dt_s: float, tau: float,
    hold_s: np.ndarray | None = None,
) -> Rows:  # fmt: skip
    """The pair rows; ``hold_s`` (R, K) is each pair's horizon (default ``dt_s``), the
    larger of its two agents' holds (see the module docstring)."""
    acc = params.accel_max_mps2
    hold = np.full(mask.shape, float(dt_s)) if hold_s is None else np.asarray(hold_s, float)
    age = np.where(mask, np.maximum(others_age, 0.0), 0.0)
    pos_j = np.where(mask[..., None], others_pos + others_vel * age[..., None], 0.0)
    vel_j = np.where(mask[..., None], others_vel, 0.0)
    diff = own_pos[:, None, :] - pos_j
    dist = np.sqrt(np.einsum("rkj,rkj->rk", diff, diff))
    # Coincident estimates: any fixed direction is as good as another (up).
    n = np.where(
        (dist > 0.0)[..., None], diff / np.where(dist > 0.0, dist, 1.0)[..., None], [0, 0, 1.0]
    )
    rel_vel = own_vel[:, None, :] - vel_j
    rate = decay_rates(params, hold)
    # Where the neighbour truly is: within err_m of the estimate (an old state, GPS).
    err_m = 0.5 * acc * age * age + own_sigma[:, None] + others_sigma
    # The two agents of a pair see the line between them at angles up to theta apart
    # when their views are of different ages, so their halves need not add up along
    # the true line: the lead term and each period's commands (at most sqrt(3) vmax a
    # box) can be off by theta times them; held over the barrier's horizon (1 / rate),
    # that is the margin below.
    # (GPS error does not enter: both agents see the same two reported positions.)
    stale_m = 0.5 * acc * age * age
    theta = np.minimum(1.0, 2.0 * stale_m / np.maximum(dist - err_m, 1e-3))
    rel_speed = np.sqrt(np.einsum("rkj,rkj->rk", rel_vel, rel_vel))
    skew_m = theta * (
        tau * (rel_speed + acc * age) + 2.0 * np.sqrt(3.0) * params.max_speed_mps / rate
    )
    limit = params.min_separation_m + err_m + tau * acc * age + skew_m
    closing = -np.einsum("rkj,rkj->rk", n, rel_vel)
    # Two agents braking: twice the deceleration each is counted on for.
    reserve, beta_of = braking(closing, tau, 2.0 * params.brake_mps2)
    gap = dist - limit - reserve
    beta = beta_of(decay(gap, rate, hold))  # the pair's row: n . (u_i - u_j) >= beta
    beta = held_bound(
        beta, gap, dist - limit - tau * closing, closing, hold, dt_s, tau, 2.0 * params.brake_mps2
    )
    own_share = np.where(reciprocal, 0.5, 1.0)
    # Where the pair's commands split (see the module docstring): at the pair's mean
    # velocity along n, clipped so that zero velocity meets the row whenever the gap is
    # non-negative. Both agents compute it alike (antisymmetric in n), to the velocity
    # error of an old state, a * age, which each covers for its own view. A neighbour
    # that does not run the filter holds its velocity (to within a * age): the whole row.
    n_vi = np.einsum("rj,rkj->rk", own_vel, n)
    n_vj = np.einsum("rkj,rkj->rk", n, vel_j)
    half = np.maximum(-0.5 * beta, 0.0)
    mean = 0.5 * (n_vi + n_vj)
    keep = (n_vi - n_vj) >= beta  # their velocities meet the row: split at the mean
    mean = np.where(keep, mean, np.clip(mean, -half, half))
    split = np.where(reciprocal, mean + 0.5 * acc * age, n_vj + acc * age)
    b = beta * own_share + split
    return Rows(a=n, b=np.where(mask, b, -np.inf), gap=np.where(mask, gap, np.inf), mask=mask)


def obstacle_rows(
    own_pos: np.ndarray,
    own_vel: np.ndarray,
    own_sigma: np.ndarray,
    obstacles: ObstacleSet,
    params: SafetyParams,
    dt_s: float,
    tau: float,
    hold_s: np.ndarray | None = None,
) -> Rows:
    """The agent alone keeps off each obstacle; ``hold_s`` (R,) its hold (default dt_s)."""
    r = own_pos.shape[0]
    if len(obstacles) == 0:
        return Rows.none(r)
    dist, away = surface_geometry(own_pos, obstacles)
    closing = -np.einsum("rmj,rj->rm", away, own_vel)
    reserve, beta_of = braking(closing, tau, params.brake_mps2)  # the agent alone brakes
    gap = dist - params.obstacle_margin_m - own_sigma[:, None] - reserve
    b = _held(beta_of, gap, gap + reserve - tau * closing, closing, params, dt_s, hold_s, tau)
    return Rows(a=away, b=b, gap=gap, mask=np.ones(dist.shape, dtype=bool))


def floor_rows(
    own_pos: np.ndarray,
    own_vel: np.ndarray,
    own_sigma: np.ndarray,
    params: SafetyParams,
    dt_s: float,
    tau: float,
    hold_s: np.ndarray | None = None,
) -> Rows:
    """The ground as one more obstacle: no vehicle below ``floor_m`` (a plane, so exact)."""
    r = own_pos.shape[0]
    if params.floor_m is None:
        return Rows.none(r)
    closing = -own_vel[:, 2:3]
    reserve, beta_of = braking(closing, tau, params.brake_mps2)
    gap = own_pos[:, 2:3] - params.floor_m - 1.5 * own_sigma[:, None] - reserve
    b = _held(beta_of, gap, gap + reserve - tau * closing, closing, params, dt_s, hold_s, tau)
    up = np.broadcast_to([0.0, 0.0, 1.0], (r, 1, 3))
    return Rows(a=up, b=b, gap=gap, mask=np.ones((r, 1), dtype=bool))


@dataclass(frozen=True, slots=True)
class Walls:
    """Planes each agent must stay on the positive side of: n . p >= d (a fence's nearest
    boundary, linearised at the agent: exact for the plane, and for a circle or a convex
    region the tangent plane bounds the true distance as an obstacle's does)."""

    normals: np.ndarray
    """(R, M, 3) unit vectors pointing into the allowed side."""
    offsets_m: np.ndarray
    """(R, M) d, m."""
    mask: np.ndarray
    """(R, M) bool: which planes are real (agents may have fewer)."""


def wall_rows(
    own_pos: np.ndarray,
    own_vel: np.ndarray,
    own_sigma: np.ndarray,
    walls: Walls | None,
    params: SafetyParams,
    dt_s: float,
    tau: float,
    hold_s: np.ndarray | None = None,
) -> Rows:
    """A fence's walls as rows: the agent alone keeps its lead point on the allowed side
    (no margin beyond the fence's own, which its planes already include; its position
    uncertainty is added)."""
    r = own_pos.shape[0]
    if walls is None or walls.normals.shape[1] == 0:
        return Rows.none(r)
    n = walls.normals
    dist = np.einsum("rmj,rj->rm", n, own_pos) - walls.offsets_m
    closing = -np.einsum("rmj,rj->rm", n, own_vel)
    reserve, beta_of = braking(closing, tau, params.brake_mps2)
    gap = dist - own_sigma[:, None] - reserve
    b = _held(beta_of, gap, gap + reserve - tau * closing, closing, params, dt_s, hold_s, tau)
    mask = walls.mask
    return Rows(a=n, b=np.where(mask, b, -np.inf), gap=np.where(mask, gap, np.inf), mask=mask)


FAR_M = 2.0
"""Gap above its limit at which the barrier's allowed decay is twice ``rate`` times the gap, m.

The decay alpha(h) = rate h (1 + h / FAR_M) is the class-K function of the barrier: near
the limit it is the linear rate that the vehicles can follow, while pairs and obstacles
many metres clear of their limit are left alone (a linear decay would start braking
them early, and would change the paper's Case V-b, where the law turns agents sharply
10 m from one another)."""


def decay(gap_m: np.ndarray, rate: float | np.ndarray, dt_s: float | np.ndarray) -> np.ndarray:
    """alpha(h), m/s: at most h / T, one period's worth (the lead row's exactness); T is
    the hold the command really has (``rate`` and ``dt_s`` may be arrays broadcast with
    the gaps)."""
    g = np.asarray(gap_m, dtype=float)
    pos = np.maximum(g, 0.0)
    alpha: np.ndarray = np.where(
        g > 0.0, np.minimum(rate * g * (1.0 + pos / FAR_M), g / dt_s), rate * g
    )
    return alpha


def _held(
    beta_of: Callable[[np.ndarray], np.ndarray],
    gap: np.ndarray,
    lead_gap: np.ndarray,
    closing: np.ndarray,
    params: SafetyParams,
    dt_s: float,
    hold_s: np.ndarray | None,
    tau: float,
) -> np.ndarray:
    """A one-agent row's bound over its hold (R,) (default ``dt_s``: as before, bit for bit)."""
    if hold_s is None:
        return beta_of(decay(gap, decay_rate(params, dt_s), dt_s))
    hold = np.asarray(hold_s, dtype=float)[:, None]
    beta = beta_of(decay(gap, decay_rates(params, hold), hold))
    return held_bound(beta, gap, lead_gap, closing, hold, dt_s, tau, params.brake_mps2)


def braking(
    closing_mps: np.ndarray, tau: float, decel_mps2: float
) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """The braking reserve B(c) of a closing speed, and the row's bound beta(gap, rate).

    B(c) = tau c for c <= 0 (the lead point: a separating pair's lag carries it further
    apart) and tau c + c^2 / (2 decel) for c > 0: the lag's coast plus braking at
    ``decel``. With h = d - limit - B(c), asking dh/dt >= -alpha(h) of a vehicle that
    tracks its command with the lag tau gives, on the commands' difference along n,

        n . (u_i - u_j) >= beta = tau (c - alpha(h)) / B'(c) - c

    (the centripetal part of the distance's curvature, which only helps, is left out).
    For c <= 0 that is -alpha(h): the lead-point row, exact over a held period. With
    tau = 0 (the position row) B = 0 and beta = -alpha(h). beta <= 0 whenever h >= 0.
    The returned ``beta`` takes alpha(h) (:func:`decay`).
    """
    c = np.asarray(closing_mps, dtype=float)
    if tau == 0.0:
        return np.zeros_like(c), lambda decay: -decay
    pos = np.maximum(c, 0.0)
    reserve = tau * c + pos * pos / (2.0 * decel_mps2)
    slope = tau + pos / decel_mps2

    def beta(decay: np.ndarray) -> np.ndarray:
        bound: np.ndarray = tau * (c - decay) / slope - c
        return bound

    return reserve, beta
