"""The quadrotor model (eq. 12): equilibrium, signs, options, and the mixer's inverse."""

import numpy as np
import pytest

from sitl_quad import Airframe, AirframeError, ModelOptions, derivatives
from sitl_quad.controller import mix
from sitl_quad.state import PHI, PSI, ROTORS, STATE_DIM, THETA, U, V, W, hover_states
from swarm_core import frames

AF = Airframe()


def test_hover_is_an_equilibrium():
    x = hover_states([[0.0, 0.0, 10.0], [5.0, -3.0, 0.0]], yaw_rad=0.7)
    f = np.full((2, 4), AF.hover_thrust_n / 4)
    assert f.sum(axis=1) == pytest.approx(AF.mass_kg * AF.g_mps2)
    np.testing.assert_allclose(derivatives(x, f), 0.0, atol=1e-12)


def test_signs_of_the_paper_frame():
    f = np.full((1, 4), AF.hover_thrust_n / 4)
    pitched = hover_states([[0.0, 0.0, 0.0]])
    pitched[0, THETA] = 0.1  # nose down
    assert derivatives(pitched, f)[0, U] == pytest.approx(AF.g_mps2 * np.sin(0.1))
    rolled = hover_states([[0.0, 0.0, 0.0]])
    rolled[0, PHI] = 0.1
    assert derivatives(rolled, f)[0, V] < 0.0  # toward -y body: right
    climbing = hover_states([[0.0, 0.0, 0.0]])
    climbing[0, W] = 1.0
    vel_enu = derivatives(climbing, f)[0, 9:12]
    assert vel_enu[2] == pytest.approx(1.0)
    assert frames.enu_to_ned(vel_enu)[2] == pytest.approx(-1.0)  # climb: negative vz in NED
    north = hover_states([[0.0, 0.0, 0.0]], yaw_rad=np.pi / 2)  # nose north
    north[0, U] = 2.0
    np.testing.assert_allclose(derivatives(north, f)[0, 9:12], [0.0, 2.0, 0.0], atol=1e-12)


def test_rotor_geometry_of_the_x_frame():
    x = hover_states([[0.0, 0.0, 0.0]])
    base = AF.hover_thrust_n / 4
    front_right_more = np.array([[base + 0.1, base, base, base]])
    d = derivatives(x, front_right_more)[0]
    assert d[0] < 0
    assert d[1] < 0
    assert d[2] > 0  # and its reaction turns the body counter-clockwise (C > 0)


def test_mixer_inverts_thrust_and_moments():
    f = mix(7.0, (0.05, -0.03, 0.01), AF)
    arm, c = AF.arm_m, AF.yaw_coeff_m
    assert f.sum() == pytest.approx(7.0)
    assert arm * (-f[0] + f[1] + f[2] - f[3]) == pytest.approx(0.05)
    assert arm * (-f[0] - f[1] + f[2] + f[3]) == pytest.approx(-0.03)
    assert c * (f[0] - f[1] + f[2] - f[3]) == pytest.approx(0.01)


def test_mixer_keeps_thrust_then_attitude_then_yaw():
    # Yaw demand alone would push rotors past their limits: yaw is cut, thrust and roll kept.
    f = mix(12.0, (0.2, 0.0, 0.2), AF)
    assert np.all(f <= AF.rotor_max_n + 1e-12)
    assert np.all(f >= AF.rotor_min_n - 1e-12)
    assert f.sum() == pytest.approx(12.0)
    assert AF.arm_m * (-f[0] + f[1] + f[2] - f[3]) == pytest.approx(0.2)
    assert AF.yaw_coeff_m * (f[0] - f[1] + f[2] - f[3]) < 0.2
    # An impossible roll demand is scaled down, thrust still kept.
    f = mix(8.0, (5.0, 0.0, 0.0), AF)
    assert f.sum() == pytest.approx(8.0)
    assert np.all((f >= -1e-12) & (f <= AF.rotor_max_n + 1e-12))
    # More thrust than four rotors have: every rotor at its limit.
    np.testing.assert_allclose(mix(100.0, (0.0, 0.0, 0.0), AF), AF.rotor_max_n)


def test_rotor_lag_drag_and_saturation_options():
    x = hover_states([[0.0, 0.0, 0.0]])
    f_cmd = np.full((1, 4), AF.hover_thrust_n / 4 + 1.0)
    lag = derivatives(x, f_cmd, options=ModelOptions(rotor_tau_s=0.05))[0]
    np.testing.assert_allclose(lag[ROTORS], 1.0 / 0.05)  # first order toward the command
    assert lag[W] == pytest.approx(0.0, abs=1e-12)  # thrust has not changed yet
    moving = hover_states([[0.0, 0.0, 0.0]])
    moving[0, U] = 5.0
    hover_f = np.full((1, 4), AF.hover_thrust_n / 4)
    drag = derivatives(moving, hover_f, options=ModelOptions(drag_per_s=0.2))[0]
    assert drag[U] == pytest.approx(-1.0)
    huge = np.full((1, 4), 50.0)
    sat = derivatives(x, huge, options=ModelOptions(thrust_saturation=True))[0]
    assert sat[W] == pytest.approx(4 * AF.rotor_max_n / AF.mass_kg - AF.g_mps2)


def test_model_rejects_bad_shapes_and_airframes():
    with pytest.raises(ValueError, match="shape"):
        derivatives(np.zeros((2, 12)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="f_cmd_n"):
        derivatives(np.zeros((2, STATE_DIM)), np.zeros((3, 4)))
    with pytest.raises(AirframeError, match="mass_kg"):
        Airframe(mass_kg=0.0)
    with pytest.raises(AirframeError, match="rotor_max_n"):
        Airframe(rotor_max_n=1.0)  # cannot hover
    with pytest.raises(AirframeError, match="rotor_tau_s"):
        ModelOptions(rotor_tau_s=-1.0)


def test_yaw_kinematics_at_tilt():
    x = hover_states([[0.0, 0.0, 0.0]])
    x[0, PHI], x[0, THETA], x[0, 2] = 0.3, 0.2, 1.0  # r = 1 rad/s
    d = derivatives(x, np.full((1, 4), AF.hover_thrust_n / 4))[0]
    assert d[PSI] == pytest.approx(np.cos(0.3) / np.cos(0.2))
