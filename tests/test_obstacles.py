"""Obstacle shapes, repulsion (eq. 7), detection range and the normal term (eq. 8)."""

import numpy as np
import pytest

from swarm_core import Box, Cylinder, ObstacleParams, ObstacleSet, Sphere
from swarm_core.avoidance import obstacle_commands
from swarm_core.obstacles import surface_geometry


def _geometry(shape, points):
    return surface_geometry(np.asarray(points, dtype=float), ObstacleSet((shape,)))


def test_sphere_distance_and_direction():
    d, away = _geometry(Sphere([10.0, 0.0, 5.0], 2.0), [[0.0, 0.0, 5.0], [10.0, 0.0, 6.0]])
    assert d[:, 0] == pytest.approx([8.0, -1.0])
    np.testing.assert_allclose(away[0, 0], [-1.0, 0.0, 0.0])
    np.testing.assert_allclose(away[1, 0], [0.0, 0.0, 1.0])


def test_point_threat_is_a_sphere_of_radius_zero():
    d, away = _geometry(Sphere([3.0, 4.0, 0.0]), [[0.0, 0.0, 0.0]])
    assert d[0, 0] == pytest.approx(5.0)
    np.testing.assert_allclose(away[0, 0], [-0.6, -0.8, 0.0])


def test_cylinder_side_top_and_inside():
    cyl = Cylinder((0.0, 0.0), radius_m=5.0, z_min_m=0.0, z_max_m=30.0)
    pts = [[0.0, 12.0, 10.0], [0.0, 0.0, 40.0], [8.0, 0.0, 34.0], [4.0, 0.0, 10.0], [0, 0, 29.5]]
    d, away = _geometry(cyl, pts)
    assert d[:, 0] == pytest.approx([7.0, 10.0, 5.0, -1.0, -0.5])
    np.testing.assert_allclose(away[0, 0], [0.0, 1.0, 0.0])  # from the side
    np.testing.assert_allclose(away[1, 0], [0.0, 0.0, 1.0])  # above the top
    np.testing.assert_allclose(away[2, 0], [0.6, 0.0, 0.8])  # past the rim
    np.testing.assert_allclose(away[3, 0], [1.0, 0.0, 0.0])  # inside, nearest the side
    np.testing.assert_allclose(away[4, 0], [0.0, 0.0, 1.0])  # inside, nearest the top


def test_box_wall_faces_edges_and_inside():
    wall = Box([10.0, -50.0, 0.0], [11.0, 50.0, 40.0])
    d, away = _geometry(wall, [[0.0, 0.0, 10.0], [13.0, 53.0, 10.0], [10.2, 0.0, 10.0]])
    assert d[:, 0] == pytest.approx([10.0, np.hypot(2.0, 3.0), -0.2])
    np.testing.assert_allclose(away[0, 0], [-1.0, 0.0, 0.0])
    np.testing.assert_allclose(away[1, 0], np.array([2.0, 3.0, 0.0]) / np.hypot(2.0, 3.0))
    np.testing.assert_allclose(away[2, 0], [-1.0, 0.0, 0.0])


def test_columns_follow_the_given_order():
    shapes = (Box([5.0, 5, 5], [6.0, 6, 6]), Sphere([0.0, 0, 10]), Cylinder((0.0, 20.0), 1.0))
    d, _ = surface_geometry(np.zeros((1, 3)), ObstacleSet(shapes))
    assert d[0] == pytest.approx([np.sqrt(75.0), 10.0, 19.0])


def _commands(pos, goal, shapes, params, detection_range_m=None):
    return obstacle_commands(
        np.asarray(pos, dtype=float),
        np.asarray(goal, dtype=float),
        ObstacleSet(tuple(shapes)),
        params,
        detection_range_m,
    )


def test_repulsion_pushes_away_with_the_paper_magnitude():
    p = ObstacleParams(b_obs=1.0, c_obs=100.0, hold_peak=False)
    rep, _ = _commands([[0.0, 0.0, 0.0]], [100.0, 0, 0], [Sphere([12.0, 0.0, 0.0])], p)
    # eq. 7 with the sign of a repulsion: (r - r_obs) b exp(-|r - r_obs|^2 / c)
    np.testing.assert_allclose(rep[0], [-12.0 * np.exp(-144.0 / 100.0), 0.0, 0.0])


def test_hold_peak_keeps_repulsion_from_fading_near_the_surface():
    held = ObstacleParams(b_obs=1.0, c_obs=100.0)
    literal = ObstacleParams(b_obs=1.0, c_obs=100.0, hold_peak=False)
    sphere = [Sphere([0.0, 0.0, 0.0], 10.0)]
    for x in (10.5, 11.0, 12.0, 17.0):
        rep_held, _ = _commands([[x, 0.0, 0.0]], [-100.0, 0, 0], sphere, held)
        rep_lit, _ = _commands([[x, 0.0, 0.0]], [-100.0, 0, 0], sphere, literal)
        assert rep_held[0, 0] == pytest.approx(held.peak_speed_mps)
        assert rep_lit[0, 0] < held.peak_speed_mps
    rep_inside, _ = _commands([[9.0, 0.0, 0.0]], [-100.0, 0, 0], sphere, held)
    assert rep_inside[0, 0] == pytest.approx(held.peak_speed_mps)


def test_detection_range_is_measured_to_the_surface():
    p = ObstacleParams(normal_enabled=True)
    sphere = [Sphere([30.0, 0.0, 0.0], 10.0)]
    rep_in, nor_in = _commands([[0.5, 0.0, 0.0]], [100.0, 0, 0], sphere, p, 20.0)
    rep_out, nor_out = _commands([[-0.5, 0.0, 0.0]], [100.0, 0, 0], sphere, p, 20.0)
    assert np.linalg.norm(rep_in) > 0
    assert np.linalg.norm(nor_in) > 0
    assert np.all(rep_out == 0.0)
    assert np.all(nor_out == 0.0)


def test_normal_term_only_inside_the_cone():
    p = ObstacleParams(normal_enabled=True, epsilon_d=0.98, k_on=2.0, normal_range_m=30.0)
    sphere = [Sphere([10.0, 0.0, 0.0])]
    _, on_path = _commands([[0.0, 0.0, 0.0]], [50.0, 0.0, 0.0], sphere, p)
    # 15 degrees off the line to the goal: cos 15 = 0.966 < 0.98
    _, off_path = _commands([[0.0, 0.0, 0.0]], [50.0, 50.0 * np.tan(np.radians(15)), 0], sphere, p)
    assert np.linalg.norm(on_path[0]) == pytest.approx(2.0 * (1 - 10.0 / 30.0))
    assert np.all(off_path == 0.0)


def test_normal_is_horizontal_normal_and_on_the_short_side():
    p = ObstacleParams(normal_enabled=True)
    # Obstacle slightly north of the straight line east: pass south of it.
    _, n = _commands([[0.0, 0.0, 5.0]], [100.0, 0.0, 5.0], [Sphere([20.0, 1.0, 5.0])], p)
    away = np.array([-20.0, -1.0, 0.0])
    assert n[0, 2] == 0.0
    assert abs(n[0] @ away) < 1e-12
    assert n[0, 1] < 0.0
    # Mirror image: pass north.
    _, n = _commands([[0.0, 0.0, 5.0]], [100.0, 0.0, 5.0], [Sphere([20.0, -1.0, 5.0])], p)
    assert n[0, 1] > 0.0


def test_head_on_tie_veers_right():
    p = ObstacleParams(normal_enabled=True)
    _, east = _commands([[0.0, 0.0, 0.0]], [100.0, 0.0, 0.0], [Sphere([20.0, 0.0, 0.0])], p)
    _, north = _commands([[0.0, 0.0, 0.0]], [0.0, 100.0, 0.0], [Sphere([0.0, 20.0, 0.0])], p)
    assert east[0, 1] < 0
    assert abs(east[0, 0]) < 1e-12
    assert north[0, 0] > 0
    assert abs(north[0, 1]) < 1e-12


def test_closest_aligned_obstacle_wins():
    p = ObstacleParams(normal_enabled=True, k_on=3.0, normal_range_m=40.0)
    shapes = [Sphere([30.0, 0.2, 0.0]), Sphere([10.0, -0.2, 0.0])]
    _, n = _commands([[0.0, 0.0, 0.0]], [100.0, 0.0, 0.0], shapes, p)
    # The nearer one (south of the line) sets both the side (north) and the speed.
    assert n[0, 1] > 0
    assert np.linalg.norm(n[0]) == pytest.approx(3.0 * (1 - (np.hypot(10.0, 0.2)) / 40.0))


def test_normal_off_by_default():
    _, n = _commands([[0.0, 0, 0]], [100.0, 0, 0], [Sphere([20.0, 0, 0])], ObstacleParams())
    assert np.all(n == 0.0)


def _on_surface(shape, q):
    """How far q is from the surface of shape, by the shape's own definition."""
    if isinstance(shape, Sphere):
        return abs(np.linalg.norm(q - shape.centre_enu_m) - shape.radius_m)
    if isinstance(shape, Cylinder):
        rho = np.hypot(q[0] - shape.centre_en_m[0], q[1] - shape.centre_en_m[1])
        side = abs(rho - shape.radius_m) if shape.z_min_m <= q[2] <= shape.z_max_m else np.inf
        caps = min(abs(q[2] - shape.z_min_m), abs(q[2] - shape.z_max_m))
        cap = caps if rho <= shape.radius_m + 1e-9 else np.inf
        return min(side, cap)
    lo, hi = shape.min_enu_m, shape.max_enu_m
    inside_box = np.all((q >= lo - 1e-9) & (q <= hi + 1e-9))
    return np.min(np.abs(np.concatenate([q - lo, hi - q]))) if inside_box else np.inf


def _inside(shape, p):
    if isinstance(shape, Sphere):
        return np.linalg.norm(p - shape.centre_enu_m) < shape.radius_m
    if isinstance(shape, Cylinder):
        rho = np.hypot(p[0] - shape.centre_en_m[0], p[1] - shape.centre_en_m[1])
        return rho < shape.radius_m and shape.z_min_m < p[2] < shape.z_max_m
    return bool(np.all((p > shape.min_enu_m) & (p < shape.max_enu_m)))


def _surface_samples(shape, rng, n=20000):
    u = rng.uniform(size=(n, 3))
    if isinstance(shape, Sphere):
        d = rng.normal(size=(n, 3))
        return shape.centre_enu_m + shape.radius_m * d / np.linalg.norm(d, axis=1)[:, None]
    if isinstance(shape, Cylinder):
        ang = 2 * np.pi * u[:, 0]
        cx, cy = shape.centre_en_m
        r = np.where(u[:, 2] < 0.5, shape.radius_m, shape.radius_m * np.sqrt(u[:, 1]))
        z = np.where(
            u[:, 2] < 0.5,
            shape.z_min_m + (shape.z_max_m - shape.z_min_m) * u[:, 1],
            np.where(u[:, 2] < 0.75, shape.z_min_m, shape.z_max_m),
        )
        return np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang), z], axis=1)
    lo, hi = shape.min_enu_m, shape.max_enu_m
    pts = lo + (hi - lo) * u
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    pts[np.arange(n), axis] = np.where(side == 0, lo[axis], hi[axis])
    return pts


SHAPES = [
    Sphere([13.7, -4.1, 9.3], 3.3),
    Cylinder((7.3, -11.9), 2.7, 1.1, 17.3),
    Cylinder((1.0, -2.0), 3.0, 2.0, 9.0),
    Box([-3.3, 2.9, 0.7], [1.9, 8.3, 6.1]),
]


@pytest.mark.parametrize("shape", SHAPES, ids=["sphere", "cylinder", "cylinder2", "box"])
def test_geometry_against_the_definition_off_origin(shape):
    """Nearest point lies on the surface, sign says inside, and no surface point is closer."""
    rng = np.random.default_rng(11)
    centre = {
        Sphere: lambda s: s.centre_enu_m,
        Cylinder: lambda s: np.array([*s.centre_en_m, 0.5 * (s.z_min_m + s.z_max_m)]),
        Box: lambda s: 0.5 * (s.min_enu_m + s.max_enu_m),
    }[type(shape)](shape)
    pts = centre + rng.uniform(-12.0, 12.0, (400, 3))
    pts[:100] = centre + rng.uniform(-2.0, 2.0, (100, 3))  # many inside
    dist, away = _geometry(shape, pts)
    samples = _surface_samples(shape, rng)
    for p, d, a in zip(pts, dist[:, 0], away[:, 0], strict=True):
        assert np.linalg.norm(a) == pytest.approx(1.0)
        assert (d < 0) == _inside(shape, p) or abs(d) < 1e-9
        assert _on_surface(shape, p - d * a) < 1e-9
        assert np.linalg.norm(samples - p, axis=1).min() >= abs(d) - 1e-9


def test_normal_term_ignores_obstacles_beyond_the_goal():
    p = ObstacleParams(normal_enabled=True, normal_range_m=40.0)
    _, n = _commands([[0.0, 0.0, 0.0]], [5.0, 0.0, 0.0], [Sphere([20.0, 0.0, 0.0])], p)
    assert np.all(n == 0.0)
    _, n = _commands([[0.0, 0.0, 0.0]], [30.0, 0.0, 0.0], [Sphere([20.0, 0.0, 0.0])], p)
    assert np.linalg.norm(n) > 0.0


def test_agent_at_a_sphere_centre_is_pushed_up():
    d, away = _geometry(Sphere([1.0, 2.0, 3.0], 2.0), [[1.0, 2.0, 3.0]])
    assert d[0, 0] == pytest.approx(-2.0)
    np.testing.assert_array_equal(away[0, 0], [0.0, 0.0, 1.0])
