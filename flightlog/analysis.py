"""Figures of merit of a run, the quantities the paper's Cases I-V are judged by.

Definitions (each used by the acceptance tests and printed by ``swarm scenario run``):

- formation error at a sample: max |d_ij - delta| over the pairs within
  communication range (NaN when no pair is in range);
- time to formation: the first sample from which the formation error stays
  below 5% of delta until the end ("settled", not "touched once");
- time to goal: the first sample from which the swarm centre stays within
  1 m of the goal until the end;
- centre drift: the largest distance of the centre from where it started;
- J_ij: eq. 4 for pairs in range, b c / 2 for pairs out of range (Fig. 12c);
- path turning: the summed absolute change of each agent's horizontal
  heading, sampled at the control rate while it flies faster than 0.5 m/s,
  averaged over agents, rad; a smoother path turns less;
- deviation from the straight line: the largest distance of the centre from
  the straight line between its start and the goal, m.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from flightlog.trajectory import Trajectory
from swarm_core import ObstacleSet, SwarmParams
from swarm_core.metrics import formation_error
from swarm_core.obstacles import surface_geometry
from swarm_core.path import PathReference
from swarm_core.potential import pair_potential

FORMATION_TOLERANCE = 0.05
"""Formation reached when every in-range pair is within this fraction of delta."""
GOAL_TOLERANCE_M = 1.0
"""Goal reached when the centre is within this distance, m."""
MOVING_MPS = 0.5
"""Speed above which an agent's heading is defined for the path-turning measure, m/s."""


def pairs(n: int) -> np.ndarray:
    """Unordered index pairs (P, 2), i < j, in the order used by the pair series below."""
    return np.array(list(itertools.combinations(range(n), 2)), dtype=int).reshape(-1, 2)


def pair_distances(tr: Trajectory) -> np.ndarray:
    """Distances of every pair at every sample, (T, P), m."""
    p = pairs(tr.n)
    return np.linalg.norm(tr.pos_enu_m[:, p[:, 0]] - tr.pos_enu_m[:, p[:, 1]], axis=2)


def in_range(tr: Trajectory, params: SwarmParams) -> np.ndarray:
    """Which pairs hear each other at each sample, (T, P)."""
    d = pair_distances(tr)
    r = params.sensing.comm_range_m
    return np.isfinite(d) if r is None else d <= r  # a pair with an absent vehicle: not in range


def pair_potential_series(tr: Trajectory, params: SwarmParams) -> np.ndarray:
    """J_ij of every pair at every sample, b c / 2 when out of range, (T, P)."""
    j = pair_potential(pair_distances(tr), params.potential)
    return np.where(in_range(tr, params), j, params.potential.out_of_range_potential)


def formation_error_series(tr: Trajectory, params: SwarmParams) -> np.ndarray:
    """:func:`swarm_core.metrics.formation_error` at each sample, (T,), m; NaN with no pair
    in range."""
    return formation_error(pair_distances(tr), params.potential.delta_m, in_range(tr, params))


def settled_time(t_s: np.ndarray, ok: np.ndarray) -> float:
    """First time from which ``ok`` holds to the end; NaN if it does not hold at the end."""
    if ok.size == 0 or not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    return float(t_s[0] if bad.size == 0 else t_s[bad[-1] + 1])


def formation_time(t_s: np.ndarray, err_m: np.ndarray, delta_m: float) -> float:
    """Settled time of a formation error series ``err_m`` below 5% of delta, s (NaN if
    never); a sample with no pair in range (NaN) is not formed."""
    return settled_time(t_s, np.nan_to_num(err_m, nan=np.inf) < FORMATION_TOLERANCE * delta_m)


def time_to_formation(tr: Trajectory, params: SwarmParams) -> float:
    """Settled time of the formation error below 5% of delta, s (NaN if never)."""
    return formation_time(tr.t_s, formation_error_series(tr, params), params.potential.delta_m)


def time_to_goal(tr: Trajectory, goal_enu_m: np.ndarray) -> float:
    """Settled time of the centre within 1 m of the goal, s (NaN if never)."""
    dist = np.linalg.norm(tr.centre_enu_m - goal_enu_m, axis=1)
    return settled_time(tr.t_s, dist < GOAL_TOLERANCE_M)


def centre_drift_m(tr: Trajectory) -> float:
    """Largest distance of the centre from its start, m."""
    c = tr.centre_enu_m
    return float(np.linalg.norm(c - c[0], axis=1).max())


def min_obstacle_distance_m(tr: Trajectory, obstacles: ObstacleSet) -> float:
    """Closest any agent came to any obstacle's surface over the run, m (negative: inside)."""
    if len(obstacles) == 0:
        return math.inf
    p = tr.pos_enu_m.reshape(-1, 3)
    d, _ = surface_geometry(p[np.isfinite(p).all(axis=1)], obstacles)
    return float(d.min()) if d.size else math.inf


def path_turning_rad(tr: Trajectory, where: np.ndarray | None = None) -> float:
    """Mean over agents of the summed absolute horizontal heading change while moving, rad.

    ``where`` (T - 1, N), optional, restricts the sum to chosen steps (e.g. near obstacles).
    """
    v = tr.vel_enu_mps[..., :2]
    heading = np.arctan2(v[..., 1], v[..., 0])
    moving = np.linalg.norm(v, axis=-1) > MOVING_MPS
    turn = np.abs(np.angle(np.exp(1j * np.diff(heading, axis=0))))
    keep = moving[1:] & moving[:-1]
    if where is not None:
        keep &= where
    return float(np.where(keep, turn, 0.0).sum(axis=0).mean())


def max_line_deviation_m(tr: Trajectory, goal_enu_m: np.ndarray) -> float:
    """Largest distance of the centre from the straight line from its start to the goal, m."""
    c = tr.centre_enu_m
    axis = goal_enu_m - c[0]
    length = np.linalg.norm(axis)
    if length == 0.0:
        return float(np.linalg.norm(c - c[0], axis=1).max())
    u = axis / length
    rel = c - c[0]
    return float(np.linalg.norm(rel - np.outer(rel @ u, u), axis=1).max())


def altitude_time(tr: Trajectory, goal_enu_m: np.ndarray) -> float:
    """Settled time of every agent within 1 m of the goal altitude, s."""
    z = tr.pos_enu_m[..., 2]
    ok = np.all(np.isnan(z) | (np.abs(z - goal_enu_m[2]) < GOAL_TOLERANCE_M), axis=1)
    return settled_time(tr.t_s, ok)


def horizontal_goal_time(tr: Trajectory, goal_enu_m: np.ndarray) -> float:
    """Settled time of the centre within 1 m of the goal horizontally, s."""
    dist = np.linalg.norm(tr.centre_enu_m[:, :2] - goal_enu_m[:2], axis=1)
    return settled_time(tr.t_s, dist < GOAL_TOLERANCE_M)


def summary(tr: Trajectory, params: SwarmParams, goal_enu_m, obstacles: ObstacleSet) -> dict:
    """The headline figures of a run, as plain floats (JSON-ready; NaN and inf as None)."""
    goal = np.asarray(goal_enu_m, dtype=float)
    err = formation_error_series(tr, params)
    j = pair_potential_series(tr, params)
    d = pair_distances(tr)
    figures = {
        "duration_s": float(tr.t_s[-1]),
        "agents": tr.n,
        "delta_m": params.potential.delta_m,
        "centre_final_enu_m": [float(x) for x in tr.centre_enu_m[-1]],
        "distance_to_goal_m": float(np.linalg.norm(tr.centre_enu_m[-1] - goal)),
        "formation_error_final_m": float(err[-1]),
        "time_to_formation_s": time_to_formation(tr, params),
        "time_to_goal_s": time_to_goal(tr, goal),
        "centre_drift_m": centre_drift_m(tr),
        "min_separation_m": float(np.nanmin(d)) if np.isfinite(d).any() else math.inf,
        "final_pair_distances_m": [float(x) for x in d[-1]],
        "mean_pair_potential": float(j.mean()) if j.size else math.nan,
        "min_obstacle_distance_m": min_obstacle_distance_m(tr, obstacles),
        "path_turning_rad": path_turning_rad(tr),
        "max_line_deviation_m": max_line_deviation_m(tr, goal),
        "max_speed_mps": float(np.nanmax(np.linalg.norm(tr.vel_enu_mps, axis=2))),
        "max_outer_axis_mps": float(np.nanmax(np.abs(tr.outer_enu_mps))),
        "max_outer_mps": float(np.nanmax(np.linalg.norm(tr.outer_enu_mps, axis=2))),
    }
    return plain(figures)


def path_figures(tr: Trajectory, path: PathReference, start_s: float = 0.0) -> dict:
    """How well the swarm centre followed a path: cross-track error (max, mean, RMS), its
    lag behind the reference at the end of each leg, and when the reference finished."""
    centre = tr.centre_enu_m
    progress = [path.progress(c, t - start_s) for c, t in zip(centre, tr.t_s, strict=True)]
    cross = np.array([p.cross_track_m for p in progress])
    lag = np.array([p.lag_m for p in progress])
    return plain(
        {
            "path_length_m": path.length_m,
            "path_legs": path.legs,
            "reference_duration_s": path.duration_s,
            "max_cross_track_m": float(cross.max()),
            "mean_cross_track_m": float(cross.mean()),
            "rms_cross_track_m": float(np.sqrt(np.mean(cross**2))),
            "max_lag_m": float(np.abs(lag).max()),
        }
    )


def plain(value):
    """``value`` with every non-finite float as None, recursively: what JSON can carry."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
