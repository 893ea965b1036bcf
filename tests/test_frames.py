"""Frame and attitude conversions: signs from the issue, round trips, and the
Euler map proved against the matrices it was derived from."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_core import frames
from swarm_core.frames import (
    FRD_FROM_FLU,
    NED_FROM_ENU,
    body_flu_to_frd,
    body_frd_to_flu,
    enu_to_ned,
    euler_flu_enu_to_frd_ned,
    frd_ned_to_flu_enu,
    ned_to_enu,
    quat_enu_flu,
    quat_from_rotmat,
    quat_ned_frd,
    rot_enu_from_flu,
    rot_ned_from_frd,
    rotmat_from_quat,
    wrap_pi,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)

PI = np.pi
angle = st.floats(-PI, PI, allow_nan=False)
big_angle = st.floats(-20.0, 20.0, allow_nan=False)
tilt = st.floats(-1.4, 1.4, allow_nan=False)  # |pitch| < 80 deg: away from gimbal lock
coord = st.floats(-1e3, 1e3, allow_nan=False)
vecs = st.integers(1, 8).flatmap(lambda n: arrays(np.float64, (n, 3), elements=coord))
angles_n = st.integers(1, 8).flatmap(lambda n: arrays(np.float64, (3, n), elements=angle))
unit_quat = arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)).filter(
    lambda q: np.linalg.norm(q) > 0.1
)


def _close_angle(a, b, atol=1e-9):
    return np.all(np.abs(wrap_pi(np.asarray(a) - np.asarray(b))) <= atol)


def _hamilton(p, q):
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def _quat_rotate(q, v):
    """q v q* with Hamilton products, independent of rotmat_from_quat."""
    v4 = np.concatenate([np.zeros((*v.shape[:-1], 1)), v], axis=-1)
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return _hamilton(_hamilton(q, v4), conj)[..., 1:]


def _euler_zyx_from_rotmat(r):
    """(x, y, z) angles of R = Rz Ry Rx, valid away from |y| = pi/2."""
    return (
        np.arctan2(r[..., 2, 1], r[..., 2, 2]),
        -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0)),
        np.arctan2(r[..., 1, 0], r[..., 0, 0]),
    )


# --- signs the issue asks for -------------------------------------------------


def test_climb_is_negative_vz_ned():
    assert enu_to_ned([0.0, 0.0, 2.0])[2] == -2.0
    assert ned_to_enu([0.0, 0.0, -2.0])[2] == 2.0


def test_north_is_plus_y_enu_and_plus_x_ned():
    np.testing.assert_array_equal(enu_to_ned([0.0, 5.0, 0.0]), [5.0, 0.0, 0.0])
    np.testing.assert_array_equal(ned_to_enu([5.0, 0.0, 0.0]), [0.0, 5.0, 0.0])
    np.testing.assert_array_equal(enu_to_ned([3.0, 0.0, 0.0]), [0.0, 3.0, 0.0])  # east


def test_nose_north_and_nose_east():
    assert yaw_enu_to_ned(PI / 2) == pytest.approx(0.0, abs=1e-15)
    assert yaw_ned_to_enu(0.0) == pytest.approx(PI / 2)
    assert yaw_enu_to_ned(0.0) == pytest.approx(PI / 2)
    # The matrices agree: the body x axis points north / east in both worlds.
    np.testing.assert_allclose(rot_enu_from_flu(0, 0, PI / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_ned_from_frd(0, 0, 0) @ [1, 0, 0], [1, 0, 0])
    np.testing.assert_allclose(rot_enu_from_flu(0, 0, 0) @ [1, 0, 0], [1, 0, 0])
    np.testing.assert_allclose(rot_ned_from_frd(0, 0, PI / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_yaw_ned_is_clockwise():
    # A small clockwise turn from north (toward east) is positive NED yaw, negative ENU change.
    assert yaw_enu_to_ned(PI / 2 - 0.1) == pytest.approx(0.1)


def test_positive_paper_pitch_is_nose_down_and_negative_mavlink_pitch():
    theta = 0.3
    nose_enu = rot_enu_from_flu(0.0, theta, 0.0) @ [1.0, 0.0, 0.0]
    assert nose_enu[2] < 0.0  # nose down in a z-up world
    # u' = g sin(theta): gravity seen in the body has a forward component.
    g_body = rot_enu_from_flu(0.0, theta, 0.0).T @ [0.0, 0.0, -9.81]
    assert g_body[0] == pytest.approx(9.81 * np.sin(theta))
    roll, pitch, _ = euler_flu_enu_to_frd_ned(0.0, theta, 0.0)
    assert pitch == pytest.approx(-theta)
    assert roll == 0.0
    assert (rot_ned_from_frd(roll, pitch, 0.0) @ [1.0, 0.0, 0.0])[2] > 0.0  # nose down in NED


def test_positive_paper_roll_is_right_wing_down_and_positive_mavlink_roll():
    phi = 0.3
    r = rot_enu_from_flu(phi, 0.0, 0.0)
    g_body = r.T @ [0.0, 0.0, -9.81]
    assert g_body[1] == pytest.approx(-9.81 * np.sin(phi))  # accelerates toward -y_flu: right
    assert (r @ [0.0, -1.0, 0.0])[2] < 0.0  # right wing down
    roll, pitch, _ = euler_flu_enu_to_frd_ned(phi, 0.0, 0.0)
    assert roll == pytest.approx(phi)
    assert pitch == 0.0
    assert (rot_ned_from_frd(roll, 0.0, 0.0) @ [0.0, 1.0, 0.0])[2] > 0.0  # right wing down, NED


def test_body_axes():
    np.testing.assert_array_equal(body_flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(FRD_FROM_FLU @ [1.0, 2.0, 3.0], [1.0, -2.0, -3.0])
    np.testing.assert_array_equal(NED_FROM_ENU @ [1.0, 2.0, 3.0], enu_to_ned([1.0, 2.0, 3.0]))


# --- round trips ------------------------------------------------------------------


@given(vecs)
def test_world_and_body_round_trips(v):
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(v)), v)
    np.testing.assert_array_equal(body_frd_to_flu(body_flu_to_frd(v)), v)
    np.testing.assert_array_equal(body_flu_to_frd(body_frd_to_flu(v)), v)
    np.testing.assert_array_equal(enu_to_ned(v), v @ NED_FROM_ENU.T)


@given(big_angle)
def test_yaw_round_trips(a):
    assert _close_angle(yaw_ned_to_enu(yaw_enu_to_ned(a)), a)
    assert _close_angle(yaw_enu_to_ned(yaw_ned_to_enu(a)), a)
    assert -PI < yaw_enu_to_ned(a) <= PI


@given(big_angle, angle, big_angle)
def test_euler_round_trips(a, b, c):
    back = frd_ned_to_flu_enu(*euler_flu_enu_to_frd_ned(a, b, c))
    assert all(_close_angle(x, y) for x, y in zip(back, (a, b, c), strict=True))
    back = euler_flu_enu_to_frd_ned(*frd_ned_to_flu_enu(a, b, c))
    assert all(_close_angle(x, y) for x, y in zip(back, (a, b, c), strict=True))


@given(big_angle, big_angle, big_angle)
def test_quaternion_round_trips(a, b, c):
    r = rot_enu_from_flu(a, b, c)
    np.testing.assert_allclose(rotmat_from_quat(quat_from_rotmat(r)), r, atol=1e-12)
    q = quat_enu_flu(a, b, c)
    np.testing.assert_allclose(quat_from_rotmat(rotmat_from_quat(q)), q, atol=1e-12)


@given(unit_quat)
def test_quat_from_any_quaternion_is_canonical(q):
    q = q / np.linalg.norm(q)
    back = quat_from_rotmat(rotmat_from_quat(q))
    expected = q if q[0] >= 0 else -q
    if abs(q[0]) > 1e-9:  # at w == 0 both signs are the same rotation
        np.testing.assert_allclose(back, expected, atol=1e-12)
    assert back[0] >= 0.0


def test_wrap_pi_interval():
    np.testing.assert_allclose(wrap_pi([PI, -PI, 3 * PI, 0.0, -1e-300]), [PI, PI, PI, 0.0, -1e-300])
    assert wrap_pi(-PI / 2) == pytest.approx(-PI / 2)
    assert wrap_pi(2 * PI + 0.5) == pytest.approx(0.5)


# --- matrices and quaternions -------------------------------------------------------


@given(big_angle, big_angle, big_angle)
def test_rot_enu_from_flu_is_eq_12j_12l(phi, theta, psi):
    c, s = np.cos, np.sin
    paper = np.array(
        [
            [
                c(psi) * c(theta),
                c(psi) * s(theta) * s(phi) - s(psi) * c(phi),
                c(psi) * s(theta) * c(phi) + s(psi) * s(phi),
            ],
            [
                s(psi) * c(theta),
                s(psi) * s(theta) * s(phi) + c(psi) * c(phi),
                s(psi) * s(theta) * c(phi) - c(psi) * s(phi),
            ],
            [-s(theta), c(theta) * s(phi), c(theta) * c(phi)],
        ]
    )
    r = rot_enu_from_flu(phi, theta, psi)
    np.testing.assert_allclose(r, paper, atol=1e-15)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


@given(big_angle, big_angle, big_angle, arrays(np.float64, 3, elements=coord))
def test_quaternion_rotates_like_its_matrix(a, b, c, v):
    for r, q in (
        (rot_enu_from_flu(a, b, c), quat_enu_flu(a, b, c)),
        (rot_ned_from_frd(a, b, c), quat_ned_frd(a, b, c)),
    ):
        assert np.linalg.norm(q) == pytest.approx(1.0)
        assert q[0] >= 0.0
        np.testing.assert_allclose(_quat_rotate(q, v), r @ v, atol=1e-9)
        np.testing.assert_allclose(rotmat_from_quat(q), r, atol=1e-12)


@given(angle, angle, angle)
def test_quat_ned_frd_matches_mavlink_euler_to_quaternion(roll, pitch, yaw):
    # mavlink_euler_to_quaternion (c_library_v2 mavlink_conversions.h), up to sign.
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    ref = np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
    q = quat_ned_frd(roll, pitch, yaw)
    assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) <= 1e-12


# --- the Euler map, proved against the matrices --------------------------------------


@given(big_angle, big_angle, big_angle)
def test_euler_map_equals_matrix_composition(phi, theta, psi):
    composed = NED_FROM_ENU @ rot_enu_from_flu(phi, theta, psi) @ FRD_FROM_FLU
    roll, pitch, yaw = euler_flu_enu_to_frd_ned(phi, theta, psi)
    np.testing.assert_allclose(rot_ned_from_frd(roll, pitch, yaw), composed, atol=1e-12)
    # And back: the FLU/ENU matrix is recovered from the MAVLink angles.
    back = NED_FROM_ENU @ rot_ned_from_frd(roll, pitch, yaw) @ FRD_FROM_FLU
    np.testing.assert_allclose(
        rot_enu_from_flu(*frd_ned_to_flu_enu(roll, pitch, yaw)), back, atol=1e-12
    )


@given(angle, tilt, angle)
def test_euler_map_equals_angles_read_off_the_composed_matrix(phi, theta, psi):
    composed = NED_FROM_ENU @ rot_enu_from_flu(phi, theta, psi) @ FRD_FROM_FLU
    from_matrix = _euler_zyx_from_rotmat(composed)
    closed_form = euler_flu_enu_to_frd_ned(phi, theta, psi)
    assert all(_close_angle(x, y) for x, y in zip(closed_form, from_matrix, strict=True))
    # The quaternions are the same rotation seen through the constant axis swaps.
    np.testing.assert_allclose(rotmat_from_quat(quat_ned_frd(*closed_form)), composed, atol=1e-12)


# --- shapes ------------------------------------------------------------------------


@given(angles_n)
def test_vectorised_matches_scalar(abc):
    a, b, c = abc
    n = a.shape[0]
    r = rot_enu_from_flu(a, b, c)
    q = quat_enu_flu(a, b, c)
    e = euler_flu_enu_to_frd_ned(a, b, c)
    assert r.shape == (n, 3, 3)
    assert q.shape == (n, 4)
    assert all(x.shape == (n,) for x in e)
    for i in range(n):
        np.testing.assert_allclose(r[i], rot_enu_from_flu(a[i], b[i], c[i]), atol=0)
        np.testing.assert_allclose(q[i], quat_enu_flu(a[i], b[i], c[i]), atol=1e-15)
        np.testing.assert_allclose([x[i] for x in e], euler_flu_enu_to_frd_ned(a[i], b[i], c[i]))


def test_shapes_and_broadcasting():
    v = np.arange(30.0).reshape(2, 5, 3)
    assert ned_to_enu(v).shape == (2, 5, 3)
    assert body_flu_to_frd(v).shape == (2, 5, 3)
    assert rot_enu_from_flu(0.1, 0.2, 0.3).shape == (3, 3)
    assert quat_enu_flu(0.1, 0.2, 0.3).shape == (4,)
    assert rot_ned_from_frd(np.zeros((2, 5)), 0.0, 0.0).shape == (2, 5, 3, 3)
    assert quat_from_rotmat(rot_ned_from_frd(np.zeros((2, 5)), 0.0, 0.0)).shape == (2, 5, 4)
    roll, pitch, yaw = euler_flu_enu_to_frd_ned(np.zeros(4), 0.0, 0.0)
    assert roll.shape == pitch.shape == yaw.shape == (4,)


@pytest.mark.parametrize(
    ("func", "bad"),
    [
        (ned_to_enu, [1.0, 2.0]),
        (enu_to_ned, 1.0),
        (body_flu_to_frd, np.zeros((3, 2))),
        (body_frd_to_flu, [1.0, 2.0, 3.0, 4.0]),
        (quat_from_rotmat, np.eye(4)),
        (rotmat_from_quat, [1.0, 0.0, 0.0]),
    ],
)
def test_bad_shapes_raise(func, bad):
    with pytest.raises(ValueError, match="shape"):
        func(bad)


def test_quat_x_to_points_x_along_the_direction():
    rng = np.random.default_rng(3)
    dirs = np.vstack([rng.normal(size=(50, 3)), [[-1.0, 0, 0], [0, 0, 1.0], [2.0, 0, 0]]])
    rot = frames.rotmat_from_quat(frames.quat_x_to(dirs))
    x_axis = rot[..., :, 0]
    np.testing.assert_allclose(x_axis, dirs / np.linalg.norm(dirs, axis=1)[:, None], atol=1e-12)
    np.testing.assert_allclose(frames.quat_x_to([0.0, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0])
