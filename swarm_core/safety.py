"""The safety filter: the command nearest the law's that keeps every vehicle apart.

Whatever the swarm law asks, the filter returns, for each agent, the velocity
command closest to it (least squares) under one linear constraint per
neighbour and per obstacle, so that no two vehicles come closer than
``min_separation_m`` and none closer than ``obstacle_margin_m`` to an
obstacle's surface. Where no constraint binds the law's command passes
through unchanged, bit for bit. The constraints are control barrier
functions (Ames et al., IEEE TAC 2017), shared between the two agents of a
pair as the safety-barrier certificates of Wang, Ames and Egerstedt (IEEE
T-RO 2017) share them, so agents that hear each other need no coordination.

The rows themselves, and why they are exact for a quadrotor that tracks its
command with a lag, are in :mod:`swarm_core.barriers`; this module gathers
each agent's rows and finds the command.

Solving. Most agents have no binding constraint and are returned at once.
An agent with one binding constraint that the projection onto it satisfies
is solved in closed form (that projection is then the exact optimum). The
rest are small QPs (3 unknowns, a row per neighbour) handed to DAQP, a dual
active-set solver, one per agent; that path is rare in flight.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import daqp
import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from swarm_core.barriers import (
    Rows,
    Walls,
    decay_rate,
    floor_rows,
    obstacle_rows,
    pair_rows,
    wall_rows,
)
from swarm_core.errors import ParameterError
from swarm_core.obstacles import ObstacleSet
from swarm_core.params import SafetyParams

_NO_OBSTACLES = ObstacleSet()
_TOL = 1e-9
"""A constraint counts as met within this many m/s (solver and rounding tolerance)."""
_DAQP_OPTIMAL = (1, 2)
"""DAQP's exit flags for a solution (2: optimal, soft constraints relaxed)."""


@dataclass(frozen=True, slots=True)
class SafetyResult:
    """The filtered commands, one row per agent, and what the filter did."""

    vel_cmd_enu_mps: np.ndarray
    """Commands to send, (R, 3), m/s; equal to the law's where ``changed`` is False."""
    changed: np.ndarray
    """The filter changed this agent's command, (R,) bool."""
    change_mps: np.ndarray
    """How much: |filtered - law's|, (R,), m/s."""
    binding: np.ndarray
    """Constraints the law's command broke, (R,) int."""
    infeasible: np.ndarray
    """No command met every constraint; the least violating one was taken, (R,) bool."""
    min_gap_m: np.ndarray
    """Smallest lead-point gap above its limit over the agent's constraints, (R,), m
    (inf with none): how close the agent is to needing the filter."""


def _solve(
    nominal: np.ndarray, rows: Rows, vmax: float, hard: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The least-squares command under the rows, per agent; see the module docstring."""
    a, b, mask = rows.a, rows.b, rows.mask
    r = nominal.shape[0]
    out = nominal.copy()
    infeasible = np.zeros(r, dtype=bool)
    slack = b - np.einsum("rkj,rj->rk", a, nominal)  # > 0: broken by the law's command
    broken = mask & (slack > 0.0)
    binding = broken.sum(axis=1)
    todo = np.flatnonzero(binding > 0)
    if todo.size == 0:
        return out, binding, infeasible
    # Closed form: project onto the most broken row; exact when it meets the others.
    worst = np.argmax(np.where(broken[todo], slack[todo], -np.inf), axis=1)
    a_w = a[todo, worst]
    cand = nominal[todo] + slack[todo, worst][:, None] * a_w
    ok = np.all(
        ~mask[todo] | (np.einsum("tkj,tj->tk", a[todo], cand) >= b[todo] - _TOL), axis=1
    ) & np.all(np.abs(cand) <= vmax, axis=1)
    out[todo[ok]] = cand[ok]
    for i in todo[~ok]:
        m = mask[i]
        out[i], infeasible[i] = _qp(nominal[i], a[i][m], b[i][m], vmax, hard[i][m])
    return out, binding, infeasible


def _qp(
    nominal: np.ndarray, a: np.ndarray, b: np.ndarray, vmax: float, hard: np.ndarray
) -> tuple[np.ndarray, bool]:
    """min |u - nominal|^2 s.t. a u >= b, |u_k| <= vmax.

    When the rows conflict, the lead-point rows give way first (a negative lead gap says
    the vehicle did not track as modelled; the position rows still hold the distance),
    then, if even the position rows conflict, every row (DAQP's soft constraints).
    """
    h = np.eye(3)
    f = -np.asarray(nominal, dtype=float)
    k = a.shape[0]
    upper = np.concatenate([np.full(3, vmax), np.full(k, 1e30)])
    lower = np.concatenate([np.full(3, -vmax), b])
    a = np.ascontiguousarray(a, dtype=float)
    x, _, flag, _ = daqp.solve(h, f, a, upper, lower)
    if flag in _DAQP_OPTIMAL and np.all(a @ x >= b - 1e-6):
        return np.asarray(x), False
    for soft in (~hard, np.ones(k, dtype=bool)):
        sense = np.concatenate([np.zeros(3), np.where(soft, 8, 0)]).astype(np.int32)
        x, _, flag, _ = daqp.solve(h, f, a, upper, lower, sense)
        if flag in _DAQP_OPTIMAL and np.all((a @ x >= b - 1e-6) | soft):
            return np.asarray(x), True
    # Nothing better is known: brake (zero velocity is inside the box).
    return np.zeros(3), True


def _result(
    nominal: np.ndarray,
    filtered: np.ndarray,
    binding: np.ndarray,
    infeasible: np.ndarray,
    gaps: np.ndarray,
) -> SafetyResult:
    change = np.linalg.norm(filtered - nominal, axis=1)
    changed = np.any(filtered != nominal, axis=1)
    min_gap = gaps.min(axis=1) if gaps.shape[1] else np.full(nominal.shape[0], np.inf)
    return SafetyResult(
        vel_cmd_enu_mps=filtered,
        changed=changed,
        change_mps=change,
        binding=binding,
        infeasible=infeasible,
        min_gap_m=min_gap,
    )


def _points(name: str, value: ArrayLike, r: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or (r is not None and arr.shape[0] != r):
        want = "(R, 3)" if r is None else f"({r}, 3)"
        raise ParameterError(f"safety: {name} must be {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"safety: {name} must be finite")
    return arr


def _check_common(params: object, dt_s: float, obstacles: object) -> None:
    if not isinstance(params, SafetyParams):
        raise ParameterError(f"safety: params must be a SafetyParams, got {type(params).__name__}")
    if not isinstance(obstacles, ObstacleSet):
        raise ParameterError(f"safety: obstacles must be an ObstacleSet, got {type(obstacles)}")
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ParameterError(f"safety: dt_s must be a positive number, got {dt_s}")


def filter_agents(
    own_pos_enu_m: ArrayLike,
    own_vel_enu_mps: ArrayLike,
    nominal_enu_mps: ArrayLike,
    others_pos_enu_m: ArrayLike,
    others_vel_enu_mps: ArrayLike,
    others_age_s: ArrayLike,
    received: ArrayLike,
    *,
    dt_s: float,
    params: SafetyParams,
    obstacles: ObstacleSet = _NO_OBSTACLES,
    reciprocal: ArrayLike | None = None,
    own_sigma_m: ArrayLike | None = None,
    others_sigma_m: ArrayLike | None = None,
    walls: Walls | None = None,
    hold_s: ArrayLike | None = None,
    others_hold_s: ArrayLike | None = None,
    own_age_s: ArrayLike | None = None,
) -> SafetyResult:
    """The decentralised filter, batched: R agents, each from what it heard only.

    Row r is agent r with its own position, velocity and law's command (R, 3),
    and its neighbours' states where ``received[r]`` (R, K) is True:
    positions and velocities (R, K, 3) as heard, ``others_age_s`` (R, K) how
    old each is. ``reciprocal`` (R, K, default all True) says which neighbours
    run this filter too (they take half of each pair's constraint); the others
    (held, lost, foreign vehicles) are assumed to hold their velocity.
    ``own_sigma_m`` (R,) and ``others_sigma_m`` (R, K) are position
    uncertainties (one sigma, m; default 0). ``dt_s`` is the control period the
    command will be held for. ``walls`` (R agents' planes) keep each agent inside a
    fence: a vehicle about to leave it is pushed back.

    A late loop. ``hold_s`` (R,, s, >= ``dt_s``; default ``dt_s``) bounds how long
    each agent's command will really be held (from the report it answers until the
    next command is in force); each agent's rows plan over it, and each pair row over
    the larger of the pair's holds, ``others_hold_s`` (R, K) giving the neighbours'
    (default: the agent's own, a fleet flies alike). ``own_age_s`` (R,, s, default 0)
    is how old the agent's own report is when its command goes out: its uncertainty
    grows by what it may have flown meanwhile (see :mod:`swarm_core.barriers`). With
    the defaults the result is what it was before these arguments, bit for bit.
    """
    _check_common(params, dt_s, obstacles)
    own = _points("own_pos_enu_m", own_pos_enu_m)
    r = own.shape[0]
    vel = _points("own_vel_enu_mps", own_vel_enu_mps, r)
    nominal = _points("nominal_enu_mps", nominal_enu_mps, r)
    mask = np.asarray(received, dtype=bool)
    if mask.ndim != 2 or mask.shape[0] != r:
        raise ParameterError(f"safety: received must be (R, K) with R = {r}, got {mask.shape}")
    k = mask.shape[1]
    o_pos = np.asarray(others_pos_enu_m, dtype=float).reshape(r, k, 3)
    o_vel = np.asarray(others_vel_enu_mps, dtype=float).reshape(r, k, 3)
    o_age = np.broadcast_to(np.asarray(others_age_s, dtype=float), (r, k))
    for name, arr in (("positions", o_pos), ("velocities", o_vel)):
        if not np.isfinite(arr[mask]).all():
            raise ParameterError(f"safety: received {name} must be finite")
    if not (np.isfinite(o_age[mask]).all() and (o_age[mask] >= 0).all()):
        raise ParameterError("safety: others_age_s must be finite and >= 0 where received")
    recip = np.ones((r, k), dtype=bool) if reciprocal is None else np.asarray(reciprocal, bool)
    own_sig = np.zeros(r) if own_sigma_m is None else np.asarray(own_sigma_m, dtype=float)
    o_sig = np.zeros((r, k)) if others_sigma_m is None else np.asarray(others_sigma_m, float)
    o_sig = np.where(mask, np.broadcast_to(o_sig, (r, k)), 0.0)
    if recip.shape != (r, k) or own_sig.shape != (r,):
        raise ParameterError("safety: reciprocal must be (R, K) and own_sigma_m (R,)")
    if not (np.isfinite(own_sig).all() and (own_sig >= 0).all() and (o_sig >= 0).all()):
        raise ParameterError("safety: position uncertainties must be finite and >= 0")
    if not params.enabled:
        z = np.zeros(r)
        return SafetyResult(nominal.copy(), z.astype(bool), z, z.astype(int), z.astype(bool), z)
    if walls is not None and walls.normals.shape[:1] != (r,):
        raise ParameterError(f"safety: walls must be for R = {r} agents")
    hold, pair_hold = _holds(hold_s, others_hold_s, dt_s, r, k)
    age = _own_age(own_age_s, r)
    parts, taus = [], []
    for tau in (params.tracking_tau_s, 0.0):
        taus += [tau, tau, tau, tau]
        sig = own_sig if age is None else own_sig + own_drift_m(vel, age, params, tau)
        pair = pair_rows(
            own, vel, sig, o_pos, o_vel, o_age, o_sig, mask, recip, params, dt_s, tau, pair_hold
        )
        parts += [
            pair,
            obstacle_rows(own, vel, sig, obstacles, params, dt_s, tau, hold),
            floor_rows(own, vel, sig, params, dt_s, tau, hold),
            wall_rows(own, vel, sig, walls, params, dt_s, tau, hold),
        ]
    # Every part's rows side by side; the position rows (tau 0) are the hard ones.
    stacked: dict[str, Any] = {
        name: np.concatenate([getattr(p, name) for p in parts], axis=1)
        for name in ("a", "b", "gap", "mask")
    }
    rows = Rows(**stacked)
    pairs = zip(parts, taus, strict=True)
    hard = np.concatenate([np.full(p.b.shape, tau == 0.0) for p, tau in pairs], axis=1)
    filtered, binding, infeasible = _solve(nominal, rows, params.max_speed_mps, hard)
    return _result(nominal, filtered, binding, infeasible, rows.gap)


def own_drift_m(
    vel_enu_mps: np.ndarray, age_s: np.ndarray, params: SafetyParams, tau: float
) -> np.ndarray:
    """How far an agent may be from its own report ``age_s`` (R,) old, for rows of lag tau, m.

    Its position moved |v| age + a age^2 / 2 at most (speed |v| reported, acceleration at
    most a = ``accel_max_mps2``) and its velocity a age, so its lead point p + tau v moved
    that plus tau a age: the same bound an old neighbour state gets, without moving the
    report forward (the agent's own uncertainty grows by it, in every row it has).
    """
    speed = np.sqrt(np.einsum("rj,rj->r", vel_enu_mps, vel_enu_mps))
    acc = params.accel_max_mps2
    drift: np.ndarray = speed * age_s + 0.5 * acc * age_s * age_s + tau * acc * age_s
    return drift


def _holds(
    hold_s: ArrayLike | None, others_hold_s: ArrayLike | None, dt_s: float, r: int, k: int
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Each agent's hold (R,) and each pair's, the larger of the two (R, K); None: dt_s."""
    if hold_s is None and others_hold_s is None:
        return None, None
    own = np.full(r, float(dt_s)) if hold_s is None else np.asarray(hold_s, dtype=float)
    if own.shape != (r,):
        raise ParameterError(f"safety: hold_s must be ({r},), got {own.shape}")
    others = own[:, None] if others_hold_s is None else np.asarray(others_hold_s, float)
    others = np.broadcast_to(others, (r, k)) if others.size else np.zeros((r, k))
    for name, arr in (("hold_s", own), ("others_hold_s", others)):
        if not (np.isfinite(arr).all() and (arr >= dt_s).all()):
            raise ParameterError(f"safety: {name} must be finite and >= dt_s ({dt_s} s)")
    return own, np.maximum(own[:, None], others)


def _own_age(own_age_s: ArrayLike | None, r: int) -> np.ndarray | None:
    if own_age_s is None:
        return None
    age = np.broadcast_to(np.asarray(own_age_s, dtype=float), (r,))
    if not (np.isfinite(age).all() and (age >= 0).all()):
        raise ParameterError("safety: own_age_s must be finite and >= 0")
    return age


def consideration_radius_m(params: SafetyParams, dt_s: float, speed_max_mps: float) -> float:
    """Beyond this distance no pair constraint can bind, m.

    A pair's row binds only if -rate * gap / 2 exceeds n . u >= -speed, i.e. for a gap
    below 2 speed / rate; the gap is the distance less the lead term (at most
    2 tau speed) and the limit. Non-reciprocal rows need (speed + speed) / rate.
    """
    rate = decay_rate(params, dt_s)
    return (
        params.min_separation_m
        + 2.0 * params.tracking_tau_s * speed_max_mps
        + 2.0 * speed_max_mps / rate
        + 1e-6
    )


def filter_swarm(
    pos_enu_m: ArrayLike,
    vel_enu_mps: ArrayLike,
    nominal_enu_mps: ArrayLike,
    *,
    dt_s: float,
    params: SafetyParams,
    obstacles: ObstacleSet = _NO_OBSTACLES,
    valid: ArrayLike | None = None,
    reciprocal: ArrayLike | None = None,
    sigma_m: ArrayLike | None = None,
    hold_s: ArrayLike | None = None,
) -> SafetyResult:
    """The filter for a whole swarm whose states are all known now (age 0).

    Each valid agent is constrained by every other valid agent near enough to
    matter (:func:`consideration_radius_m`), whatever the law's range: safety
    does not depend on who the law listens to. Equal, row for row, to
    :func:`filter_agents` given those neighbours. ``reciprocal`` (N,) marks the
    agents that run the filter (default all); invalid rows are returned as given.
    ``hold_s`` (N,) is how long each agent's command is held (default ``dt_s``; see
    :func:`filter_agents`).
    """
    _check_common(params, dt_s, obstacles)
    pos = _points("pos_enu_m", pos_enu_m)
    n = pos.shape[0]
    vel = _points("vel_enu_mps", vel_enu_mps, n)
    nominal = _points("nominal_enu_mps", nominal_enu_mps, n)
    ok = np.ones(n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    coop = np.ones(n, dtype=bool) if reciprocal is None else np.asarray(reciprocal, dtype=bool)
    sig = np.zeros(n) if sigma_m is None else np.asarray(sigma_m, dtype=float)
    hold = None if hold_s is None else np.asarray(hold_s, dtype=float)
    if ok.shape != (n,) or coop.shape != (n,) or sig.shape != (n,):
        raise ParameterError("safety: valid, reciprocal and sigma_m must be (N,)")
    if hold is not None and hold.shape != (n,):
        raise ParameterError(f"safety: hold_s must be ({n},), got {hold.shape}")
    idx = np.flatnonzero(ok & coop)
    everyone = np.flatnonzero(ok)
    out = _result(nominal, nominal.copy(), np.zeros(n, int), np.zeros(n, bool), np.zeros((n, 0)))
    if idx.size == 0 or not params.enabled:
        return out
    speed = max(
        float(np.linalg.norm(nominal[idx], axis=1).max()),
        float(np.linalg.norm(vel[everyone], axis=1).max()),
    )
    horizon = dt_s if hold is None else max(dt_s, float(hold[everyone].max()))
    radius = consideration_radius_m(params, horizon, speed) + 2.0 * sig.max(initial=0.0)
    tree = cKDTree(pos[everyone])
    near = tree.query_ball_point(pos[idx], radius)
    k = max((len(x) for x in near), default=1)
    cols = np.full((idx.size, max(k, 1)), -1, dtype=np.intp)
    for row, found in enumerate(near):
        found = [everyone[j] for j in found if everyone[j] != idx[row]]
        cols[row, : len(found)] = found
    mask = cols >= 0
    safe = np.where(mask, cols, 0)
    res = filter_agents(
        pos[idx],
        vel[idx],
        nominal[idx],
        pos[safe],
        vel[safe],
        np.zeros(mask.shape),
        mask,
        dt_s=dt_s,
        params=params,
        obstacles=obstacles,
        reciprocal=coop[safe],
        own_sigma_m=sig[idx],
        others_sigma_m=np.where(mask, sig[safe], 0.0),
        hold_s=None if hold is None else hold[idx],
        others_hold_s=None if hold is None else np.where(mask, hold[safe], hold[idx][:, None]),
    )
    fields: dict[str, np.ndarray] = {}
    for name in SafetyResult.__slots__:
        full = getattr(out, name).copy()
        if name == "min_gap_m":
            full = np.full(n, np.inf)
        full[idx] = getattr(res, name)
        fields[name] = full
    return SafetyResult(**fields)
