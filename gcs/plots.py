"""Figures of a run, the kinds the paper's section VIII shows (Figs. 8-22), as PNG files.

:func:`plot_run` draws five figures of one :class:`~gcs.trajectory.Trajectory`:
the top view with obstacles to scale (Figs. 8, 11, 16, 18, 20, 22), the 3D view
with ground projections (Fig. 14), the pair potentials J_ij (Figs. 9, 12, 17, 19,
21), the velocities (Figs. 13, 15) and the swarm centre close-up (Fig. 10) with
the formation error.

Pure plotting: figures are built as :class:`matplotlib.figure.Figure` objects on
their own :class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, never
through ``pyplot``. So nothing is registered in pyplot's global figure list
(no leak between calls, no "too many figures" warning in a long-running ground
station), no GUI backend is ever selected, and it works on a headless server.
Frame: ENU mission frame (x east, y north, z up), metres, seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from gcs.analysis import (
    FORMATION_TOLERANCE,
    centre_drift_m,
    formation_error_series,
    pair_potential_series,
    pairs,
    time_to_formation,
)
from gcs.trajectory import Trajectory
from swarm_core import ObstacleSet, SwarmParams
from swarm_core.obstacles import Box, Cylinder, Sphere

DPI = 120
"""Resolution of the PNG files, dots per inch."""
FIGSIZE_IN = (8.0, 6.0)
"""Size of every figure, inches (960 x 720 pixels at DPI)."""
MARK_EVERY_S = 5.0
"""Interval of the position marks in the top view, s; longer runs use a longer one."""
MAX_MARKS = 24
"""Most position marks in the top view, so long runs stay readable."""
FIGURE_NAMES = (
    "top_view.png",
    "view_3d.png",
    "pair_potential.png",
    "velocity.png",
    "centre_closeup.png",
)
"""Files written by :func:`plot_run`, in the order returned."""
FORMATION_FLOOR_M = 1e-3
"""Bottom of the formation error axis, m: below a millimetre the formation is exact."""

_OBSTACLE_STYLE = {"facecolor": "0.55", "edgecolor": "black", "alpha": 0.6, "linewidth": 1.0}
_GOAL_STYLE = {"marker": "x", "color": "black", "markersize": 11, "markeredgewidth": 2.5}


def plot_run(
    tr: Trajectory,
    out_dir: Path,
    *,
    params: SwarmParams,
    goal_enu_m,
    obstacles: ObstacleSet,
    title: str = "",
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Write the five figures of a run into ``out_dir``; return their paths (``FIGURE_NAMES``).

    ``params`` gives delta and b c / 2 for the potential and formation plots; the
    goal and obstacles are drawn where the swarm met them. ``progress(k)`` is
    called after figure k (1..5) is saved, so a CLI can drive a progress bar.
    Raises ValueError naming the bad input (an empty trajectory, a missing
    ``out_dir``...) before anything is written.
    """
    out_dir, goal = _check_inputs(tr, out_dir, params, goal_enu_m, obstacles, progress)
    drawers = (
        lambda fig: _top_view(fig, tr, goal, obstacles),
        lambda fig: _view_3d(fig, tr, goal, obstacles),
        lambda fig: _pair_potential(fig, tr, params),
        lambda fig: _velocity(fig, tr),
        lambda fig: _centre_closeup(fig, tr, params),
    )
    subtitles = ("top view", "3D view", "pair potentials", "velocities", "swarm centre")
    paths = []
    for k, (name, draw, sub) in enumerate(zip(FIGURE_NAMES, drawers, subtitles, strict=True), 1):
        fig = _new_figure()
        draw(fig)
        fig.suptitle(f"{title}: {sub}" if title else sub)
        paths.append(_save(fig, out_dir / name))
        if progress is not None:
            progress(k)
    return paths


def _check_inputs(tr, out_dir, params, goal_enu_m, obstacles, progress):
    """Fail early with a message naming the input, rather than deep inside matplotlib."""
    if not isinstance(tr, Trajectory):
        raise ValueError(f"tr must be a Trajectory, got {type(tr).__name__}")
    t, n = tr.t_s.shape[0], tr.n
    if t == 0 or n == 0:
        raise ValueError(f"trajectory is empty ({t} samples, {n} vehicles): nothing to plot")
    for name in ("pos_enu_m", "vel_enu_mps"):
        shape = getattr(tr, name).shape
        if shape != (t, n, 3):
            raise ValueError(f"trajectory {name} has shape {shape}, expected {(t, n, 3)}")
    if not np.isfinite(tr.pos_enu_m).any():
        raise ValueError("trajectory pos_enu_m has no finite sample: nothing to plot")
    if not isinstance(params, SwarmParams):
        raise ValueError(f"params must be a SwarmParams, got {type(params).__name__}")
    if not isinstance(obstacles, ObstacleSet):
        raise ValueError(f"obstacles must be an ObstacleSet, got {type(obstacles).__name__}")
    try:
        goal = np.asarray(goal_enu_m, dtype=float)
    except (TypeError, ValueError):
        goal = np.full(0, np.nan)
    if goal.shape != (3,) or not np.all(np.isfinite(goal)):
        raise ValueError(f"goal_enu_m must be three finite numbers, got {goal_enu_m!r}")
    if progress is not None and not callable(progress):
        raise ValueError(f"progress must be callable or None, got {type(progress).__name__}")
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise ValueError(f"out_dir is not an existing directory: {out_dir}")
    return out_dir, goal


def _new_figure() -> Figure:
    """A figure on its own Agg canvas: no pyplot, no GUI, nothing global."""
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    """Write the PNG through a ``.part`` file and rename it, so no half image is left behind."""
    tmp = path.with_name(path.name + ".part")
    try:
        fig.savefig(tmp, format="png", dpi=DPI)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
        fig.clear()  # drop the artists now; the figure itself is unreferenced on return
    return path


def _colour(i: int) -> str:
    """Vehicle i's colour, the same in every figure."""
    return f"C{i % 10}"


def _elapsed_s(tr: Trajectory) -> np.ndarray:
    """Time since the first sample, s: recordings may carry wall-clock stamps."""
    return tr.t_s - tr.t_s[0]


def _mark_indices(t_s: np.ndarray) -> tuple[float, np.ndarray]:
    """Sample indices of the position marks at constant intervals (start and end excluded)."""
    every = MARK_EVERY_S
    while t_s[-1] / every > MAX_MARKS:
        every *= 2.0
    targets = np.arange(every, t_s[-1], every)
    return every, np.unique(np.searchsorted(t_s, targets).clip(0, t_s.size - 1))


def _top_view(fig: Figure, tr: Trajectory, goal: np.ndarray, obstacles: ObstacleSet) -> None:
    """Paths, constant-interval marks joined across vehicles (Fig. 11), obstacles to scale."""
    ax = fig.add_subplot()
    pos = tr.pos_enu_m
    every, marks = _mark_indices(_elapsed_s(tr))
    ring = [*range(tr.n), 0] if tr.n > 2 else list(range(tr.n))
    for k in marks:
        ax.plot(pos[k, ring, 0], pos[k, ring, 1], ls="--", lw=0.6, color="0.5", zorder=1)
    for i, vid in enumerate(tr.ids):
        c = _colour(i)
        ax.plot(pos[:, i, 0], pos[:, i, 1], lw=1.0, color=c, label=f"vehicle {vid}", zorder=2)
        ax.plot(pos[marks, i, 0], pos[marks, i, 1], "*", ms=5, color=c, zorder=3)
        _start_end(ax, pos[:, i, :2].T, c)
    _obstacles_top(ax, obstacles)
    ax.plot(goal[0], goal[1], ls="none", label="goal", zorder=5, **_GOAL_STYLE)
    handles, _ = ax.get_legend_handles_labels()
    handles += _marker_legend()
    handles.append(
        Line2D([], [], ls="--", lw=0.6, color="0.5", marker="*", ms=5, label=f"every {every:g} s")
    )
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.grid(True, lw=0.3)


def _start_end(ax, xy: np.ndarray, colour: str) -> None:
    """Start as a star, end as a circle (the paper's markers), in the vehicle's colour."""
    ax.plot(*(a[0] for a in xy), "*", ms=13, color=colour, mec="black", mew=0.6, zorder=4)
    ax.plot(*(a[-1] for a in xy), "o", ms=8, color=colour, mec="black", mew=0.6, zorder=4)


def _marker_legend() -> list[Line2D]:
    """Legend entries for the start and end markers, shared by the figures."""
    return [
        Line2D([], [], ls="none", marker="*", ms=11, color="white", mec="black", label="start"),
        Line2D([], [], ls="none", marker="o", ms=7, color="white", mec="black", label="end"),
    ]


def _obstacles_top(ax, obstacles: ObstacleSet) -> None:
    """Each obstacle's footprint to scale; a point threat (radius 0) as a black dot."""
    labelled = False
    for shape in obstacles.shapes:
        label = None if labelled else "obstacle"
        if isinstance(shape, Sphere) and shape.radius_m == 0.0:
            x, y = shape.centre_enu_m[:2]
            ax.plot(x, y, "o", ms=5, color="black", label="point threat", zorder=5)
            continue
        if isinstance(shape, Box):
            size = shape.max_enu_m[:2] - shape.min_enu_m[:2]
            patch = Rectangle(tuple(shape.min_enu_m[:2]), *size, **_OBSTACLE_STYLE)
        elif isinstance(shape, Cylinder):
            patch = Circle(shape.centre_en_m, shape.radius_m, **_OBSTACLE_STYLE)
        else:
            patch = Circle(tuple(shape.centre_enu_m[:2]), shape.radius_m, **_OBSTACLE_STYLE)
        patch.set_label(label)
        patch.set_zorder(4)
        ax.add_patch(patch)
        labelled = True


def _view_3d(fig: Figure, tr: Trajectory, goal: np.ndarray, obstacles: ObstacleSet) -> None:
    """3D paths with thin grey projections on the ground plane, as the paper's Fig. 14."""
    ax = fig.add_subplot(projection="3d")
    pos = tr.pos_enu_m
    floor = min(0.0, float(np.nanmin(pos[..., 2])), float(goal[2]))
    top = max(float(np.nanmax(pos[..., 2])), float(goal[2]))
    top += max(0.1 * (top - floor), 1.0)
    for i, vid in enumerate(tr.ids):
        x, y, z = pos[:, i].T
        c = _colour(i)
        ax.plot(x, y, np.full_like(z, floor), lw=0.6, color="0.6")
        ax.plot(x, y, z, lw=1.2, color=c, label=f"vehicle {vid}")
        ax.plot(x[:1], y[:1], z[:1], "*", ms=12, color=c, mec="black", mew=0.6)
        ax.plot(x[-1:], y[-1:], z[-1:], "o", ms=7, color=c, mec="black", mew=0.6)
    _obstacles_3d(ax, obstacles, floor, top)
    ax.plot(*([g] for g in goal), ls="none", label="goal", **_GOAL_STYLE)
    handles, _ = ax.get_legend_handles_labels()
    handles += _marker_legend()
    handles.append(Line2D([], [], lw=0.6, color="0.6", label=f"ground projection (z = {floor:g})"))
    ax.set_zlim(floor, top)
    _readable_box(ax)
    ax.legend(handles=handles, loc="upper left", ncols=2, fontsize="small")
    ax.set_xlabel("x east (m)", labelpad=12)
    ax.set_ylabel("y north (m)", labelpad=12)
    ax.set_zlabel("z up (m)")


def _readable_box(ax) -> None:
    """Box sides follow the data ranges (x-y to scale), none shorter than 30% of the longest.

    The paper's missions are long and flat (160 m by 40 m by 10 m); to scale the
    altitude would vanish, matplotlib's default cube would stretch it tenfold.
    """
    ranges = np.array([np.ptp(ax.get_xlim3d()), np.ptp(ax.get_ylim3d()), np.ptp(ax.get_zlim3d())])
    ax.set_box_aspect(np.maximum(ranges, 0.3 * ranges.max()), zoom=1.0)


def _obstacles_3d(ax, obstacles: ObstacleSet, floor: float, top: float) -> None:
    """Spheres and cylinders as translucent surfaces, boxes as edges, cut to [floor, top].

    Cutting keeps a 100 m mast from squashing a 10 m flight into the bottom of the view.
    """
    around = np.linspace(0.0, 2.0 * np.pi, 25)[None, :]
    style = {"color": "0.5", "alpha": 0.35, "linewidth": 0}
    for shape in obstacles.shapes:
        if isinstance(shape, Sphere):
            (x, y, z), r = shape.centre_enu_m, shape.radius_m
            if r == 0.0:
                ax.plot([x], [y], [z], "o", ms=5, color="black")
                continue
            polar = np.linspace(0.0, np.pi, 13)[:, None]
            ring = r * np.sin(polar)
            ex, ny = x + ring * np.cos(around), y + ring * np.sin(around)
            ax.plot_surface(ex, ny, np.broadcast_to(z + r * np.cos(polar), ex.shape), **style)
        elif isinstance(shape, Cylinder):
            lo, hi = max(shape.z_min_m, floor), min(shape.z_max_m, top)
            if lo < hi:
                (x, y), r = shape.centre_en_m, shape.radius_m
                ex = np.broadcast_to(x + r * np.cos(around), (2, around.size))
                ny = np.broadcast_to(y + r * np.sin(around), ex.shape)
                up = np.broadcast_to(np.array([[lo], [hi]]), ex.shape)
                ax.plot_surface(ex, ny, up, **style)
        else:
            lo, hi = shape.min_enu_m.copy(), shape.max_enu_m.copy()
            lo[2], hi[2] = max(lo[2], floor), min(hi[2], top)
            if lo[2] < hi[2]:
                for a, b in _box_edges(lo, hi):
                    ax.plot(*np.stack([a, b]).T, color="0.3", lw=0.8)


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The 12 edges of an axis-aligned box, as pairs of corners."""
    corners = np.array([[(lo, hi)[(k >> d) & 1][d] for d in range(3)] for k in range(8)])
    return [(corners[a], corners[a | 1 << d]) for a in range(8) for d in range(3) if not a >> d & 1]


def _pair_label(tr: Trajectory, i: int, j: int) -> str:
    """J_ij with the vehicles' ids as subscript (comma-separated when an id has two digits)."""
    a, b = str(tr.ids[i]), str(tr.ids[j])
    sep = "," if len(a) > 1 or len(b) > 1 else ""
    return f"$J_{{{a}{sep}{b}}}$"


def _pair_potential(fig: Figure, tr: Trajectory, params: SwarmParams) -> None:
    """J_ij of every pair over time; out of range it reads b c / 2 (Fig. 12c)."""
    ax = fig.add_subplot()
    t = _elapsed_s(tr)
    j = pair_potential_series(tr, params)
    for col, (i, k) in enumerate(pairs(tr.n)):
        ax.plot(t, j[:, col], lw=1.2, label=_pair_label(tr, i, k))
    out = params.potential.out_of_range_potential
    ax.axhline(out, ls=":", lw=1.5, color="black", label=f"out of range (b c / 2 = {out:g})")
    if j.shape[1] == 0:
        ax.text(0.5, 0.5, "one vehicle: no pairs", transform=ax.transAxes, ha="center")
    handles, labels = ax.get_legend_handles_labels()  # below the axes: lines fill them
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 5))
    ax.set_xlabel("time (s)")
    ax.set_ylabel("pair potential $J_{ij}$ (m²/s)")
    ax.set_xlim(t[0], max(t[-1], 1e-9))
    ax.grid(True, lw=0.3)


def _velocity(fig: Figure, tr: Trajectory) -> None:
    """Speed and the east, north, up components flown by each vehicle (Figs. 13, 15)."""
    t = _elapsed_s(tr)
    v = tr.vel_enu_mps
    series = (
        ("speed", np.linalg.norm(v, axis=2)),
        ("$v_x$ east", v[..., 0]),
        ("$v_y$ north", v[..., 1]),
        ("$v_z$ up", v[..., 2]),
    )
    axes = fig.subplots(len(series), 1, sharex=True)
    for ax, (name, values) in zip(axes, series, strict=True):
        for i, vid in enumerate(tr.ids):
            ax.plot(t, values[:, i], lw=1.0, color=_colour(i), label=f"vehicle {vid}")
        ax.set_ylabel(f"{name}\n(m/s)", fontsize="small")
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(t[0], max(t[-1], 1e-9))
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=tr.n)


def _centre_closeup(fig: Figure, tr: Trajectory, params: SwarmParams) -> None:
    """Centre path zoomed to its own extent (Fig. 10: is it steady?) and the formation error."""
    top, bottom = fig.subplots(2, 1, height_ratios=(3, 2))
    c = tr.centre_enu_m[:, :2]
    drift = centre_drift_m(tr)
    top.plot(
        c[:, 0],
        c[:, 1],
        lw=1.2,
        color="black",
        label=f"swarm centre (strayed {drift:.3g} m at most)",
    )
    _start_end(top, c.T, "0.8")
    lo, hi = np.nanmin(c, axis=0), np.nanmax(c, axis=0)
    margin = max(0.08 * float(np.max(hi - lo)), 0.01)  # 1 cm at least: a steady centre
    # Widen the data limits rather than fixing the axis limits, which equal aspect would
    # have to override: the box then grows along one axis to keep metres square.
    top.update_datalim([lo - margin, hi + margin])
    top.margins(0.0)
    top.set_aspect("equal", adjustable="datalim")
    top.autoscale_view()
    top.ticklabel_format(useOffset=False)
    top.set_xlabel("x east (m)")
    top.set_ylabel("y north (m)")
    top.legend(handles=[*top.get_legend_handles_labels()[0], *_marker_legend()], fontsize="small")
    top.grid(True, lw=0.3)
    _formation_error(bottom, tr, params)


def _formation_error(ax, tr: Trajectory, params: SwarmParams) -> None:
    """Formation error on a log axis, so the 5% of delta threshold is readable next to metres.

    Values below ``FORMATION_FLOOR_M`` run along the bottom of the axis.
    """
    t = _elapsed_s(tr)
    err = formation_error_series(tr, params)
    limit = FORMATION_TOLERANCE * params.potential.delta_m
    ax.set_xlabel("time (s)")
    ax.set_ylabel("formation error (m)")
    ax.set_xlim(t[0], max(t[-1], 1e-9))
    ax.grid(True, lw=0.3)
    if not np.isfinite(err).any():
        ax.text(0.5, 0.5, "no pair in range", transform=ax.transAxes, ha="center")
        return
    ax.plot(t, np.maximum(err, FORMATION_FLOOR_M), lw=1.2, color="black", label="max |d_ij - δ|")
    ax.axhline(limit, ls=":", lw=1.5, color="C3", label=f"5% of δ = {limit:.2f} m")
    settled = time_to_formation(tr, params)
    if np.isfinite(settled):
        at = settled - tr.t_s[0]
        ax.axvline(at, ls="--", lw=1.0, color="C2", label=f"formation at {at:.1f} s")
    ax.set_yscale("log")
    ax.set_ylim(bottom=FORMATION_FLOOR_M)
    ax.legend(loc="upper right", fontsize="small")
