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
