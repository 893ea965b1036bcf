"""What ``swarm log info`` and ``compare`` report about a run, and ``export``'s CSV tables.

Figures come from :mod:`gcs.analysis` on the trajectory read back from the
log, so a live run and an offline run are judged by the same definitions.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import numpy as np

from gcs import analysis as an
from gcs.errors import LogFileError
from gcs.foxglove import LOG_ERROR
from gcs.logfile import RunLog


def outcome(log: RunLog) -> str:
    """How the mission ended, from its events: arrived, aborted or finished (or unknown)."""
    texts = [(level, text) for _, level, text in log.events]
    if any(level >= LOG_ERROR and text.startswith("aborted") for level, text in texts):
        return "aborted: " + next(
            t for lv, t in texts if lv >= LOG_ERROR and t.startswith("aborted")
        )
    arrived = any(text.startswith("arrived") for _, text in texts)
    finished = any(text.startswith("mission finished") for _, text in texts)
    if arrived:
        return "arrived" + ("" if finished else " (log ends before the mission end)")
    return "finished without arriving" if finished else "unknown (no end event)"


def require_flight(log: RunLog) -> None:
    """LogFileError for a log with no flight (a mission that ended while preparing)."""
    if log.trajectory.t_s.size == 0:
        raise LogFileError(
            f"{log.path}: no flight recorded (the mission ended before flying: "
            f"'{outcome(log)}'); 'swarm log info' shows its events"
        )


def info(log: RunLog) -> dict:
    """The headline facts of a run, JSON-ready (NaN and inf as None)."""
    tr = log.trajectory
    goal = log.goal.position_enu_m
    flew = tr.t_s.size > 0
    d = an.pair_distances(tr)
    if np.isfinite(d).any():
        k, p = np.unravel_index(np.nanargmin(d), d.shape)
        pair = an.pairs(tr.n)[p]
        min_sep = {
            "m": float(d[k, p]),
            "t_s": float(tr.t_s[k]),
            "vehicles": [int(tr.ids[pair[0]]), int(tr.ids[pair[1]])],
        }
    else:
        min_sep = None
    out = {
        "file": str(log.path),
        "mission": log.mission.get("name", ""),
        "backend": log.mission.get("backend", ""),
        "duration_s": float(tr.t_s[-1] - tr.t_s[0]) if flew else 0.0,
        "vehicles": [int(i) for i in tr.ids],
        "outcome": outcome(log),
        "distance_to_goal_m": (float(np.linalg.norm(tr.centre_enu_m[-1] - goal)) if flew else None),
        "min_separation": min_sep,
        "time_to_formation_s": an.time_to_formation(tr, log.params) if flew else None,
        "time_to_goal_s": an.time_to_goal(tr, goal) if flew else None,
        "topics": {
            name: {"schema": s.schema, "count": s.count, "rate_hz": round(s.rate_hz, 3)}
            for name, s in log.topics.items()
        },
        "events": [{"t_s": t, "level": lv, "message": m} for t, lv, m in log.events],
    }
    return an.plain(out)


def summary_metrics(log: RunLog) -> dict:
    """The figures of merit of :func:`gcs.analysis.summary` for a logged run."""
    require_flight(log)
    return an.summary(log.trajectory, log.params, log.goal.position_enu_m, log.obstacles)


def export_csv(
    log: RunLog, out_dir: Path, progress: Callable[[int], None] | None = None
) -> list[Path]:
    """One CSV per topic family: poses, commands, metrics, fixes, events. Returns the paths.

    Each file is written to a temporary name and renamed when complete.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tr = log.trajectory
    written = []

    def table(name: str, header: list[str], rows) -> None:
        path = out_dir / f"{name}.csv"
        tmp = path.with_name(path.name + ".part")
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            for row in rows:
                w.writerow(row)
        tmp.replace(path)
        written.append(path)
        if progress:
            progress(1)

    def per_vehicle(vectors: list[np.ndarray], scalars: tuple[np.ndarray, ...] = ()):
        for k, t in enumerate(tr.t_s):
            for i, sysid in enumerate(tr.ids):
                yield [
                    f"{t:.3f}",
                    int(sysid),
                    *(f"{v:.6g}" for a in vectors for v in a[k, i]),
                    *(f"{a[k, i]:.6g}" for a in scalars),
                ]

    table("poses", ["t_s", "sysid", "x_east_m", "y_north_m", "z_up_m"], per_vehicle([tr.pos_enu_m]))
    parts = {
        "command": tr.cmd_enu_mps,
        "outer": tr.outer_enu_mps,
        "r_pot": tr.r_pot_enu_mps,
        "obstacle": tr.obstacle_enu_mps,
        "normal": tr.normal_enu_mps,
        "velocity": tr.vel_enu_mps,
    }
    cols = [f"{part}_{axis}_mps" for part in parts for axis in ("east", "north", "up")]
    table(
        "commands",
        ["t_s", "sysid", *cols, "k_pot", "n_neighbours"],
        per_vehicle(list(parts.values()), (tr.k_pot, tr.n_neighbours)),
    )
    m = log.metrics
    names = ["total_potential", "formation_error_m", "min_separation_m", "distance_to_goal_m"]
    pair_cols = (
        [f"J_{tr.ids[a]}_{tr.ids[b]}" for a, b in an.pairs(tr.n)] if "pair_potential" in m else []
    )
    table(
        "metrics",
        ["t_s", "centre_east_m", "centre_north_m", "centre_up_m", *names, *pair_cols],
        (
            [f"{m['t_s'][k]:.3f}", *(f"{v:.6g}" for v in m["centre_enu_m"][k])]
            + [f"{m[n][k]:.6g}" for n in names]
            + ([f"{v:.6g}" for v in m["pair_potential"][k]] if pair_cols else [])
            for k in range(len(m.get("t_s", [])))
        ),
    )
    table(
        "fixes",
        ["t_s", "sysid", "latitude_deg", "longitude_deg", "altitude_m"],
        (
            [f"{row[0]:.3f}", sysid, f"{row[1]:.8f}", f"{row[2]:.8f}", f"{row[3]:.3f}"]
            for sysid, rows in sorted(log.fixes.items())
            for row in rows
        ),
    )
    table(
        "events", ["t_s", "level", "message"], ([f"{t:.3f}", lv, msg] for t, lv, msg in log.events)
    )
    return written
