"""A path for the swarm centre around obstacles the potential field alone cannot pass.

The paper's recommendation 3: "unreachable goals will occur when the goal and one
or more obstacles are close to each other: a local minimum in the potential
function". The field steers the swarm around a small obstacle by itself (Case IV:
two 2.5 m balls beside the straight line), but stalls in front of a wide wall, in
a U-shaped pocket, or outside a ring of obstacles around the goal. This module
decides which case a mission is in (:func:`blocking_reason`) and, when the field
needs help, plans the shortest path for the swarm centre around the obstacles
(:func:`plan_path`), to be flown as a path mission.

The planning is horizontal (2D, in the ENU mission frame, metres): the swarm
flies at about one altitude, so each obstacle reaching into that altitude band is
its footprint on the ground plane (:func:`footprints`), and the swarm is a disc
of :func:`swarm_radius_m` around its centre. Each footprint grown by the
clearance (swarm radius plus a safety margin) is where the centre must not go:
the configuration space obstacles. The path is a shortest path in the
visibility graph of their vertices.

Shapely does the geometry and networkx the graph search; this module only
builds the one and the other. Growing a shape by the clearance is its Minkowski
sum with a regular 12-gon drawn around the circle of that radius (its edges touch
the circle), so a path clear of the grown polygon is clear of the true shape by
at least the clearance; the polygon reaches at most 3.5 % further, at its corners
(the sides of a box stay at exactly the clearance). Fences (``keep_out``,
``keep_in``) are shapely Polygons in (east, north), m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import networkx as nx
import numpy as np
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import LineString, Point, Polygon
from shapely.geometry.polygon import orient
from shapely.ops import nearest_points

from swarm_core import _validate as v
from swarm_core.errors import SwarmCoreError
from swarm_core.obstacles import Box, Cylinder, ObstacleSet, Sphere

QUAD_SEGS = 3
"""Segments per quarter circle of the inflated obstacles: 12 vertices for a disc,
enough to follow a round obstacle within 3.5 % of the clearance, few enough to
keep the visibility graph small (tens of obstacles plan in milliseconds)."""
FOOTPRINT_QUAD_SEGS = 8
"""Segments per quarter circle of the footprints themselves (only for messages
and the widths across the line; inflation uses the exact centre and radius)."""
NODE_EPS_M = 0.01
"""How much further out than the inflated obstacles the graph's nodes sit, m:
an edge that runs along an inflated boundary then counts as free."""
BAND_MARGIN_M = 3.0
"""Default half-height added above and below the flight's altitudes, m: the
formation is planar (every agent holds the goal's altitude), so its vertical
extent is the altitude tracking error (about a metre) plus the safety margin
(1 m), rounded up. Callers that fly a taller formation pass their own."""


class PlanError(SwarmCoreError, ValueError):
    """No path: the goal is inside an obstacle's clearance, enclosed, or out of the fence."""


@dataclass(frozen=True, slots=True)
class Footprint:
    """The horizontal extent of one obstacle within the flight's altitude band."""

    index: int
    """Position of the obstacle in ``ObstacleSet.shapes`` (for messages)."""
    kind: str
    """``"sphere"``, ``"cylinder"`` or ``"box"``."""
    polygon: Any
    """Shapely geometry in (east, north), m: a Polygon, or a Point for a point threat."""
    disc: tuple[float, float, float] | None
    """(east, north, radius) of a round footprint, m; None for a box."""


@dataclass(frozen=True, slots=True, eq=False)
class Plan:
    """A path for the swarm centre; compared by identity (it holds an array)."""

    waypoints_enu_m: np.ndarray
    """Turning points after the start, ending with the goal, (K, 3), m. The
    altitude goes from the start's to the goal's in proportion to the distance
    flown."""
    length_m: float
    """Length of the polyline from the start through every waypoint, m."""
    reason: str
    """Why the mission is planned (from :func:`blocking_reason`, or the caller's)."""


def footprints(
    obstacles: ObstacleSet,
    z_low_m: float,
    z_high_m: float,
    *,
    quad_segs: int = FOOTPRINT_QUAD_SEGS,
) -> list[Footprint]:
    """The footprint of every obstacle that reaches into the band [z_low_m, z_high_m].

    A sphere gives its widest section inside the band (its full disc when its
    centre is in the band), a cylinder or box its disc or rectangle when its
    altitude range overlaps the band. An obstacle wholly below or above the band
    (or only touching it) does not block and gives no footprint. Round footprints
    are polygons drawn around the circle. A point threat (sphere of radius 0) is a
    shapely Point.
    """
    lo = v.finite("footprints", "z_low_m", z_low_m)
    hi = v.finite("footprints", "z_high_m", z_high_m)
    if hi < lo:
        raise PlanError(f"footprints: z_high_m ({hi}) is below z_low_m ({lo})")
    grow = _circumscribe(quad_segs)
    out: list[Footprint] = []
    for i, s in enumerate(obstacles.shapes):
        if isinstance(s, Sphere):
            x, y, z = (float(c) for c in s.centre_enu_m)
            dz = max(lo - z, z - hi, 0.0)
            if s.radius_m == 0.0:
                if dz == 0.0:
                    out.append(Footprint(i, "sphere", Point(x, y), (x, y, 0.0)))
            elif dz < s.radius_m:
                r = math.sqrt(s.radius_m**2 - dz**2)
                disc = Point(x, y).buffer(r * grow, quad_segs=quad_segs)
                out.append(Footprint(i, "sphere", disc, (x, y, r)))
        elif isinstance(s, Cylinder):
            if s.z_min_m < hi and s.z_max_m > lo:
                x, y = s.centre_en_m
                disc = Point(x, y).buffer(s.radius_m * grow, quad_segs=quad_segs)
                out.append(Footprint(i, "cylinder", disc, (x, y, s.radius_m)))
        elif isinstance(s, Box) and s.min_enu_m[2] < hi and s.max_enu_m[2] > lo:
            rect = shapely.box(s.min_enu_m[0], s.min_enu_m[1], s.max_enu_m[0], s.max_enu_m[1])
            out.append(Footprint(i, "box", rect, None))
    return out


def swarm_radius_m(
    n_agents: int, delta_m: float, positions_enu_m: ArrayLike | None = None
) -> float:
    """Radius of the disc around the swarm centre that holds every agent, m.

    The larger of two figures, because the swarm is not always in formation:

    - the spread now: the largest horizontal distance of the given positions from
      their mean (a swarm that has just taken off is often wider than its
      formation, as in the paper's Case II start);
    - the formation it will settle into: n agents at spacing delta in a hexagonal
      lattice cover n * sqrt(3) / 2 * delta^2, a disc of radius sqrt(area / pi).
      That disc reaches about half a spacing past the outer agents, which is the
      margin an outer agent needs anyway while the formation breathes. For two or
      three agents the lattice is a segment or triangle, and the radius is the
      triangle's circumradius delta / sqrt(3) (two agents get the same, so that a
      third joining does not change the plan); one agent is its own centre (0).
    """
    n = int(n_agents)
    if n < 1:
        raise PlanError(f"swarm_radius_m: n_agents must be at least 1, got {n_agents}")
    delta = v.non_negative("swarm_radius_m", "delta_m", delta_m)
    if n == 1:
        formation = 0.0
    elif n <= 3:
        formation = delta / math.sqrt(3.0)
    else:
        formation = math.sqrt(n * math.sqrt(3.0) / 2.0 * delta**2 / math.pi)
    spread = 0.0
    if positions_enu_m is not None:
        pos = v.points("positions_enu_m", positions_enu_m)
        if len(pos):
            xy = pos[:, :2]
            spread = float(np.max(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))
    return max(spread, formation)


def blocking_reason(
    start_enu_m: ArrayLike,
    goal_enu_m: ArrayLike,
    obstacles: ObstacleSet,
    *,
    clearance_m: float,
    field_reach_m: float,
    keep_out: Sequence[Any] = (),
    keep_in: Any | None = None,
    band_margin_m: float = BAND_MARGIN_M,
) -> str | None:
    """Why the potential field alone would not bring the swarm centre to the goal, or None.

    The rule, on the horizontal plane, for the centre of a swarm that must keep
    ``clearance_m`` (its radius plus a safety margin) from every obstacle:

    1. Every footprint in the altitude band of the flight (the start's and goal's
       altitudes, +- ``band_margin_m``) and every ``keep_out`` polygon is grown by
       the clearance; the grown shapes are merged into connected components.
    2. A component the straight segment start -> goal does not cross is no
       concern. One it crosses is left to the field only when it comes from a
       single obstacle whose footprint is convex and at most ``field_reach_m``
       wide across the line (the extent perpendicular to start -> goal): the
       obstacle's repulsion pushes the swarm aside, as in the paper's Case IV.
       Anything else is a reason: a wider obstacle (a wall), several merged
       obstacles (a barrier, a U-shaped trap, a ring around the goal), or a
       keep-out zone (the field does not know fences). Several obstacles are
       called a trap when the line runs into a pocket of theirs (it enters
       their convex hull more than the clearance before it meets them), a ring
       when their hull holds the goal, a barrier otherwise: words for the
       message only, every one of them is a reason.
    3. The segment leaving ``keep_in`` (shrunk by the clearance) is a reason.

    ``field_reach_m`` is how far sideways the field steers around an obstacle:
    about one lattice spacing delta, the reach of the obstacle repulsion (whose
    push peaks at sqrt(c_obs / 2), 7.1 m for the shipped c_obs = 100 m^2, and
    fades by about 10 m). An obstacle wider than that across the line faces the
    swarm with a flank where the repulsion points back along the line and the
    goal's pull balances it: the local minimum.

    A goal inside a grown obstacle cannot be reached at all: PlanError, naming the
    obstacle and its true distance (the grown polygon reaches up to 3.5 % past the
    clearance at its corners, so that distance can be a little over it). A start
    inside one is allowed (the swarm may already be near an obstacle); the rule
    above applies as for any other start.
    """
    cs = _cspace(start_enu_m, goal_enu_m, obstacles, clearance_m, keep_out, keep_in, band_margin_m)
    reach = v.non_negative("blocking_reason", "field_reach_m", field_reach_m)
    cs.check_goal()
    return cs.reason(reach)


def plan_path(
    start_enu_m: ArrayLike,
    goal_enu_m: ArrayLike,
    obstacles: ObstacleSet,
    *,
    clearance_m: float,
    keep_out: Sequence[Any] = (),
    keep_in: Any | None = None,
    reason: str | None = None,
    band_margin_m: float = BAND_MARGIN_M,
) -> Plan:
    """The shortest path for the swarm centre that keeps ``clearance_m`` from every obstacle.

    A visibility graph: its nodes are the start, the goal and the convex corners
    of the grown obstacles (reflex corners of the shrunk ``keep_in``), put
    NODE_EPS_M further out than the grown shapes so that an edge along a boundary
    is free; its edges join nodes that see each other (the segment does not touch
    a grown obstacle and stays inside the shrunk ``keep_in``) and are tangent to
    the shapes at both ends (only those can be on a shortest path). networkx's A*
    with the straight-line heuristic finds the path; collinear turning points are
    dropped.

    A start inside a grown obstacle (the swarm is already closer than the
    clearance) or outside the shrunk ``keep_in``: the path first goes straight to
    the nearest free point, then on as usual; the field's repulsion pushes the
    swarm that way anyway.

    ``reason`` is stored in the plan; by default it names every obstacle the
    straight line crosses (:func:`blocking_reason` leaving nothing to the field), or
    says the line is clear. PlanError when the goal is inside a grown obstacle or
    out of ``keep_in``, or when no path exists (the goal enclosed with no gap as
    wide as twice the clearance).
    """
    cs = _cspace(start_enu_m, goal_enu_m, obstacles, clearance_m, keep_out, keep_in, band_margin_m)
    cs.check_goal()
    if reason is None:
        reason = cs.reason(-math.inf) or "the straight line is clear"
    start_xy = cs.start_xy
    points = [start_xy]
    if not cs.is_free(start_xy):
        start_xy = cs.escape(start_xy)
        points.append(start_xy)
    if cs.visible(start_xy[None], cs.goal_xy[None])[0]:
        points.append(cs.goal_xy)
        return _plan(np.array(points), cs.start_z, cs.goal, reason)
    corners, prev, nxt = cs.corners()
    nodes = np.vstack([start_xy, cs.goal_xy, corners])
    prev = np.vstack([np.full((2, 2), np.nan), prev])
    nxt = np.vstack([np.full((2, 2), np.nan), nxt])
    i, j = np.triu_indices(len(nodes), k=1)
    d = nodes[j] - nodes[i]
    keep = _tangent(nodes[i], d, prev[i], nxt[i]) & _tangent(nodes[j], -d, prev[j], nxt[j])
    i, j = i[keep], j[keep]
    free = cs.visible(nodes[i], nodes[j])
    i, j = i[free], j[free]
    weights = np.linalg.norm(nodes[j] - nodes[i], axis=1)
    graph: Any = nx.Graph()
    graph.add_nodes_from(range(len(nodes)))
    graph.add_weighted_edges_from(zip(i.tolist(), j.tolist(), weights.tolist(), strict=True))

    def straight(a: int, b: int) -> float:
        return float(np.hypot(*(nodes[a] - nodes[b])))

    try:
        route = nx.astar_path(graph, 0, 1, heuristic=straight, weight="weight")
    except nx.NetworkXNoPath:
        raise PlanError(cs.no_path_message()) from None
    points.extend(nodes[k] for k in route[1:])
    return _plan(np.array(points), cs.start_z, cs.goal, reason)


# -- internals -------------------------------------------------------------------------


def _circumscribe(quad_segs: int) -> float:
    """Radius factor that puts a polygonised circle's edges outside the true circle."""
    return 1.0 / math.cos(math.pi / (4.0 * quad_segs))


def _gon(radius_m: float) -> np.ndarray:
    """Vertices of the regular 4 * QUAD_SEGS-gon whose edges touch the circle of radius_m.

    Its edges face east, north, west and south among others, so a box grown by it
    keeps its sides at exactly the clearance; only the rounded corners sit out,
    by at most 3.5 % of the clearance.
    """
    n = 4 * QUAD_SEGS
    angles = (np.arange(n) + 0.5) * (2.0 * math.pi / n)
    scale = radius_m * _circumscribe(QUAD_SEGS)
    gon: np.ndarray = scale * np.c_[np.cos(angles), np.sin(angles)]
    return gon


def _edge_hulls(geom: Any, dist_m: float) -> Any:
    """Every boundary edge of ``geom`` swept by the gon of radius ``dist_m`` (convex pieces)."""
    gon = _gon(dist_m)
    pieces = []
    for ring in [geom.exterior, *geom.interiors]:
        xy = np.asarray(ring.coords)[:, :2]
        ends = np.concatenate([xy[:-1, None, :] + gon, xy[1:, None, :] + gon], axis=1)
        pieces.append(ends)
    ends = np.concatenate(pieces)
    hulls = shapely.convex_hull(shapely.multipoints(ends))
    return shapely.union_all(hulls)


def _dilate(geom: Any, dist_m: float, *, convex: bool = False) -> Any:
    """``geom`` (a Point or Polygon) grown by the gon of radius ``dist_m``: it holds every
    point within dist_m of ``geom`` (the Minkowski sum, for any polygon, convex or not)."""
    if dist_m <= 0.0:
        return geom
    if geom.geom_type == "Point":
        return Polygon(np.array([geom.x, geom.y]) + _gon(dist_m))
    if convex:  # the hull of every vertex moved by every gon vertex: one call, no union
        xy = np.asarray(geom.exterior.coords)[:-1, None, :2] + _gon(dist_m)
        return shapely.convex_hull(shapely.multipoints(xy.reshape(-1, 2)))
    return shapely.union(geom, _edge_hulls(geom, dist_m))


def _erode(geom: Any, dist_m: float) -> Any:
    """The points of polygon ``geom`` that are further than ``dist_m`` from its boundary."""
    if dist_m <= 0.0:
        return geom
    return shapely.difference(geom, _edge_hulls(geom, dist_m))


def _tangent(at: np.ndarray, d: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """Whether the line through ``at`` along ``d`` leaves both ring neighbours on one side.

    NaN neighbours (the start and the goal) always pass.
    """
    s1 = d[:, 0] * (prev[:, 1] - at[:, 1]) - d[:, 1] * (prev[:, 0] - at[:, 0])
    s2 = d[:, 0] * (nxt[:, 1] - at[:, 1]) - d[:, 1] * (nxt[:, 0] - at[:, 0])
    prod = s1 * s2
    scale = np.sum(d * d, axis=1) * 1e-12
    ok: np.ndarray = np.isnan(prod) | (prod >= -scale)
    return ok


def _convex_corners(ring: Any, left: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vertices of a ring where it turns left (or right), with their neighbours."""
    xy = np.asarray(ring.coords)[:-1, :2]
    if len(xy) < 3:
        empty = np.empty((0, 2))
        return empty, empty, empty
    prev, nxt = np.roll(xy, 1, axis=0), np.roll(xy, -1, axis=0)
    a, b = xy - prev, nxt - xy
    turn = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    tol = 1e-9 * np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    keep = turn > tol if left else turn < -tol
    return xy[keep], prev[keep], nxt[keep]


def _polygons(geom: Any) -> list[Any]:
    """The polygons of a Polygon or MultiPolygon (or of an empty geometry: none)."""
    if geom.is_empty:
        return []
    return list(getattr(geom, "geoms", [geom]))


def _names(indices: Sequence[int]) -> str:
    """'3', '1, 2, 4' or '0-11' for a run."""
    idx = sorted(indices)
    runs: list[str] = []
    k = 0
    while k < len(idx):
        m = k
        while m + 1 < len(idx) and idx[m + 1] == idx[m] + 1:
            m += 1
        runs.append(f"{idx[k]}-{idx[m]}" if m - k >= 2 else ", ".join(map(str, idx[k : m + 1])))
        k = m + 1
    return ", ".join(runs)


def _plan(points: np.ndarray, start_z: float, goal: np.ndarray, reason: str) -> Plan:
    """Drop collinear turning points, give each an altitude, measure the length."""
    pts = [points[0]]
    for k in range(1, len(points)):
        p = points[k]
        if np.hypot(*(p - pts[-1])) < 1e-9:
            continue
        if len(pts) >= 2:
            a, b = pts[-1] - pts[-2], p - pts[-1]
            cross = a[0] * b[1] - a[1] * b[0]
            if abs(cross) <= 1e-9 * np.hypot(*a) * np.hypot(*b) and float(a @ b) > 0.0:
                pts[-1] = p
                continue
        pts.append(p)
    if len(pts) == 1:  # start at the goal
        pts.append(points[-1])
    xy = np.array(pts)
    run = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    frac = run / run[-1] if run[-1] > 0.0 else np.ones_like(run)
    z = start_z + frac * (goal[2] - start_z)
    full = np.c_[xy, z]
    full[-1] = goal
    length = float(np.sum(np.linalg.norm(np.diff(full, axis=0), axis=1)))
    return Plan(waypoints_enu_m=full[1:], length_m=length, reason=reason)


class _CSpace:
    """The grown obstacles of one start/goal pair, and the questions asked of them."""

    def __init__(
        self,
        start: np.ndarray,
        goal: np.ndarray,
        prints: list[Footprint],
        keep_out: Sequence[Any],
        keep_in: Any | None,
        clearance_m: float,
    ) -> None:
        self.start_xy, self.goal_xy = start[:2].copy(), goal[:2].copy()
        self.start_z, self.goal = float(start[2]), goal
        self.clearance = clearance_m
        self.labels = [f"obstacle {f.index} ({f.kind})" for f in prints]
        self.indices: list[int | None] = [f.index for f in prints]
        self.kinds = [f.kind for f in prints]
        self.raw: list[Any] = [f.polygon for f in prints]
        self.discs = [f.disc for f in prints]
        for k, zone in enumerate(keep_out):
            self.labels.append(f"keep-out zone {k}")
            self.indices.append(None)
            self.kinds.append("keep-out")
            self.raw.append(zone)
            self.discs.append(None)
        self.solid = [self._grow(k, clearance_m) for k in range(len(self.raw))]
        self.outer = [self._grow(k, clearance_m + NODE_EPS_M) for k in range(len(self.raw))]
        self.tree = shapely.STRtree(self.solid)
        shapely.prepare(self.solid)
        self.keep_in = None if keep_in is None else _erode(keep_in, clearance_m)
        self.keep_in_nodes = None if keep_in is None else _erode(keep_in, clearance_m + NODE_EPS_M)
        if self.keep_in is not None:
            shapely.prepare(self.keep_in)

    @cached_property
    def solid_union(self) -> Any:
        """The grown obstacles merged: one polygon per connected component."""
        return shapely.union_all(self.solid)

    @cached_property
    def outer_union(self) -> Any:
        """The same, NODE_EPS_M further out: where the graph's nodes sit."""
        return shapely.union_all(self.outer)

    def members(self, comp: Any) -> list[int]:
        """Indices (into labels) of the grown obstacles that make up component ``comp``."""
        return self.hits(comp)

    def _grow(self, k: int, dist: float) -> Any:
        disc = self.discs[k]
        if disc is not None and disc[2] + dist > 0.0:
            return Polygon(np.array(disc[:2]) + _gon(disc[2] + dist))
        if disc is not None:  # a point threat and no clearance: the point itself
            return Point(disc[0], disc[1])
        return _dilate(self.raw[k], dist, convex=self.kinds[k] == "box")

    def hits(self, geom: Any) -> list[int]:
        """Indices (into labels) of the grown obstacles that ``geom`` touches."""
        return sorted(int(k) for k in self.tree.query(geom, predicate="intersects"))

    def is_free(self, xy: np.ndarray) -> bool:
        p = Point(xy)
        inside = self.keep_in is None or bool(self.keep_in.contains(p))
        return inside and not self.hits(p)

    def check_goal(self) -> None:
        """PlanError if the goal is within the clearance of an obstacle or out of keep_in."""
        p = Point(self.goal_xy)
        blocked = self.hits(p)
        if blocked:
            what = ", ".join(f"{self.labels[k]} ({self._gap(k, p):.1f} m away)" for k in blocked)
            raise PlanError(
                f"the goal ({self.goal_xy[0]:.1f}, {self.goal_xy[1]:.1f}) cannot be reached "
                f"clear of the obstacles by {self.clearance:.1f} m: {what}"
            )
        if self.keep_in is not None and not self.keep_in.contains(p):
            raise PlanError(
                f"the goal ({self.goal_xy[0]:.1f}, {self.goal_xy[1]:.1f}) is not inside the "
                f"inclusion zone by {self.clearance:.1f} m"
            )

    def _gap(self, k: int, p: Any) -> float:
        disc = self.discs[k]
        if disc is not None:
            return max(float(p.distance(Point(disc[0], disc[1]))) - disc[2], 0.0)
        return float(self.raw[k].distance(p))

    def reason(self, reach: float) -> str | None:
        line = LineString([self.start_xy, self.goal_xy])
        along = self.goal_xy - self.start_xy
        norm = float(np.hypot(*along))
        across = np.array([-along[1], along[0]]) / norm if norm > 0.0 else np.array([0.0, 1.0])
        found: list[tuple[float, str]] = []
        for comp in _polygons(self.solid_union):
            if not comp.intersects(line):
                continue
            members = self.members(comp)
            raw = shapely.union_all([self.raw[k] for k in members])
            width = self._width(members, across)
            start = Point(self.start_xy)
            enter = float(start.distance(comp.intersection(line)))
            if len(members) == 1 and self.indices[members[0]] is not None:
                convex = raw.convex_hull.area - raw.area <= 1e-9 * max(raw.area, 1.0)
                if convex and width <= reach:
                    continue
                found.append(
                    (
                        enter,
                        f"obstacle {self.indices[members[0]]} ({self.kinds[members[0]]}, "
                        f"{width:.0f} m across the line) blocks the straight line",
                    )
                )
                continue
            names = self._group(members)
            if len(members) == 1:
                found.append(
                    (enter, f"{names} is across the straight line (the field does not see fences)")
                )
                continue
            hull = comp.convex_hull
            if hull.contains(Point(self.goal_xy)):
                what = "surround the goal"
            elif float(start.distance(hull.intersection(line))) < enter - self.clearance:
                what = f"form a {width:.0f} m trap across the line"
            else:
                what = f"form a {width:.0f} m barrier across the line"
            found.append((enter, f"{names} {what}"))
        if self.keep_in is not None and not self.keep_in.contains(line):
            text = f"the straight line leaves the inclusion zone ({self.clearance:.1f} m in)"
            found.append((math.inf, text))
        return "; ".join(text for _, text in sorted(found)) or None

    def _width(self, members: list[int], across: np.ndarray) -> float:
        lo, hi = math.inf, -math.inf
        for k in members:
            disc = self.discs[k]
            if disc is not None:
                c = float(np.dot(disc[:2], across))
                lo, hi = min(lo, c - disc[2]), max(hi, c + disc[2])
            else:
                xy = shapely.get_coordinates(self.raw[k])
                proj = xy @ across
                lo, hi = min(lo, float(proj.min())), max(hi, float(proj.max()))
        return hi - lo

    def _group(self, members: list[int]) -> str:
        obstacles = [self.indices[k] for k in members if self.indices[k] is not None]
        zones = [self.labels[k] for k in members if self.indices[k] is None]
        parts = []
        if obstacles:
            word = "obstacle" if len(obstacles) == 1 else "obstacles"
            parts.append(f"{word} {_names([k for k in obstacles if k is not None])}")
        parts.extend(zones)
        return " and ".join(parts)

    def escape(self, xy: np.ndarray) -> np.ndarray:
        """The nearest point to ``xy`` that is clear of the grown obstacles."""
        blocked = self.outer_union
        region = blocked if self.keep_in_nodes is None else self.keep_in_nodes.difference(blocked)
        p = Point(xy)
        if self.keep_in_nodes is not None:
            target = region
        else:
            target = next(c for c in _polygons(region) if c.covers(p)).boundary
        if target.is_empty:
            raise PlanError(self.no_path_message())
        q = nearest_points(target, p)[0]
        return np.array([q.x, q.y])

    def corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Graph nodes: convex corners of the grown obstacles, reflex ones of keep_in."""
        parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for comp in _polygons(self.outer_union):
            comp = orient(comp, 1.0)
            for ring in [comp.exterior, *comp.interiors]:
                parts.append(_convex_corners(ring, left=True))
        if self.keep_in_nodes is not None:
            for comp in _polygons(self.keep_in_nodes):
                comp = orient(comp, 1.0)
                for ring in [comp.exterior, *comp.interiors]:
                    parts.append(_convex_corners(ring, left=False))
        if not parts:
            empty = np.empty((0, 2))
            return empty, empty, empty
        return (
            np.vstack([p[0] for p in parts]),
            np.vstack([p[1] for p in parts]),
            np.vstack([p[2] for p in parts]),
        )

    def visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment a[k] -> b[k] is clear of the grown obstacles (and in keep_in)."""
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        ok = np.ones(len(lines), dtype=bool)
        if len(self.solid):
            hit = self.tree.query(lines, predicate="intersects")
            ok[hit[0]] = False
        if self.keep_in is not None:
            ok &= shapely.within(lines, self.keep_in)
        return ok

    def no_path_message(self) -> str:
        head = f"no way to the goal clear of the obstacles by {self.clearance:.1f} m"
        gap = 2.0 * self.clearance
        for comp in _polygons(self.solid_union):
            for ring in comp.interiors:
                hole = Polygon(ring)
                for who, xy in (("goal", self.goal_xy), ("start", self.start_xy)):
                    if hole.contains(Point(xy)):
                        members = self.members(comp)
                        return (
                            f"{head}: {self._group(members)} enclose the {who} with no gap "
                            f"{gap:.1f} m wide (twice the clearance)"
                        )
        if self.keep_in is not None:
            return f"{head}: the obstacles and the inclusion zone leave no passage {gap:.1f} m wide"
        return f"{head}: no passage {gap:.1f} m wide"


def _cspace(
    start_enu_m: ArrayLike,
    goal_enu_m: ArrayLike,
    obstacles: ObstacleSet,
    clearance_m: float,
    keep_out: Sequence[Any],
    keep_in: Any | None,
    band_margin_m: float,
) -> _CSpace:
    start = v.vector3("planner", "start_enu_m", start_enu_m)
    goal = v.vector3("planner", "goal_enu_m", goal_enu_m)
    clearance = v.non_negative("planner", "clearance_m", clearance_m)
    margin = v.non_negative("planner", "band_margin_m", band_margin_m)
    z_lo = min(start[2], goal[2]) - margin
    z_hi = max(start[2], goal[2]) + margin
    prints = footprints(obstacles, z_lo, z_hi)
    return _CSpace(start, goal, prints, keep_out, keep_in, clearance)
