"""The nested stabilizer (eq. 13-16) closed on the model, verified before adding the swarm."""

import numpy as np
import pytest

from sitl_quad import Airframe, Fleet, StabilizerGains
from sitl_quad.controller import rotor_forces
from sitl_quad.state import hover_states

AF = Airframe()
RATE_HZ = 400


def _step_response(fleet, seconds, every=1):
    t, vel, pos, yaw, att_sp, forces = [], [], [], [], [], []
    for _ in range(int(seconds * RATE_HZ / every)):
        fleet.step(every)
        t.append(fleet.t_s)
        vel.append(fleet.vel_enu_mps)
        pos.append(fleet.pos_enu_m)
        yaw.append(fleet.euler_rad[:, 2])
        att_sp.append(fleet.att_sp_rad.copy())
        forces.append(fleet.forces_n.copy())
    return tuple(np.array(a) for a in (t, vel, pos, yaw, att_sp, forces))


def _settling_time(t, y, target, band):
    outside = np.abs(y - target) > band
    return 0.0 if not outside.any() else float(t[np.nonzero(outside)[0].max()])


def test_hover_holds_still():
    fleet = Fleet([[0.0, 0.0, 10.0]])
    forces, _ = rotor_forces(fleet.x, np.zeros(3), 0.0, airframe=AF, hold_pos_enu_m=[[0, 0, 10.0]])
    np.testing.assert_allclose(forces, AF.hover_thrust_n / 4)
    fleet.step(RATE_HZ * 5)
    np.testing.assert_allclose(fleet.pos_enu_m, [[0.0, 0.0, 10.0]], atol=1e-9)


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, -135.0, 30.0])
def test_north_velocity_step_at_any_heading(yaw_deg):
    fleet = Fleet([[0.0, 0.0, 10.0]], yaw_rad=np.radians(yaw_deg))
    fleet.command_velocity([[0.0, 2.0, 0.0]])
    t, vel, _, _, _, _ = _step_response(fleet, 6.0)
    vn = vel[:, 0, 1]
    assert _settling_time(t, vn, 2.0, 0.05 * 2.0) < 3.0
    assert vn.max() < 2.0 * 1.10
    assert np.abs(vel[:, 0, 0]).max() < 0.05 * 2.0  # no sideways drift east or west
    assert vel[-1, 0, 1] == pytest.approx(2.0, abs=1e-3)


def test_altitude_step_settles():
    fleet = Fleet([[0.0, 0.0, 10.0]])
    fleet.command_hold([[0.0, 0.0, 15.0]])
    t, _, pos, _, _, _ = _step_response(fleet, 25.0)
    z = pos[:, 0, 2]
    # k_alt = 0.3 1/s: about 3.3 s time constant, so 5% takes about 10 s.
    assert _settling_time(t, z, 15.0, 0.05 * 5.0) < 12.0
    assert z.max() < 15.0 + 0.1 * 5.0
    assert z[-1] == pytest.approx(15.0, abs=0.01)


def test_yaw_step_settles():
    fleet = Fleet([[0.0, 0.0, 10.0]])
    fleet.command_yaw(1.5)
    t, _, pos, yaw, _, _ = _step_response(fleet, 5.0)
    assert _settling_time(t, yaw[:, 0], 1.5, 0.05 * 1.5) < 2.0
    assert yaw[:, 0].max() < 1.5 * 1.10
    np.testing.assert_allclose(pos[-1, 0], [0.0, 0.0, 10.0], atol=0.01)  # holds its place


def test_limits_hold_under_violent_commands():
    fleet = Fleet([[0.0, 0.0, 10.0], [5.0, 5.0, 10.0]])
    gains = fleet.gains
    for vel, yaw in (([25.0, -25.0, 8.0], 3.0), ([-30.0, 0.0, -10.0], -2.5), ([0, 30.0, 0], 0)):
        fleet.command_velocity([vel, [-v for v in vel]])
        fleet.command_yaw(yaw)
        _, _, _, _, att_sp, forces = _step_response(fleet, 3.0)
        assert np.abs(att_sp).max() <= gains.tilt_max_rad
        assert forces.min() >= AF.rotor_min_n - 1e-12
        assert forces.max() <= AF.rotor_max_n + 1e-12
    assert np.abs(fleet.euler_rad[:, :2]).max() < 0.6  # attitude itself stays near its limit


def test_vectorised_equals_one_at_a_time():
    starts = np.array([[0.0, 0, 10], [20.0, -5, 3], [-7.0, 12, 30]])
    cmds = np.array([[2.0, -1.0, 0.5], [-3.0, 4.0, -1.0], [0.0, 6.0, 2.0]])
    yaws = np.array([0.0, 1.0, -2.0])
    together = Fleet(starts, yaw_rad=yaws)
    together.command_velocity(cmds)
    together.command_yaw(yaws[::-1])
    together.step(RATE_HZ * 4)
    for i in range(3):
        alone = Fleet(starts[i : i + 1], yaw_rad=yaws[i])
        alone.command_velocity(cmds[i : i + 1])
        alone.command_yaw(yaws[::-1][i])
        alone.step(RATE_HZ * 4)
        assert np.array_equal(alone.x[0], together.x[i])


def test_position_hold_flies_to_a_point_and_stops():
    fleet = Fleet([[0.0, 0.0, 10.0]], yaw_rad=0.4)
    fleet.command_hold([[30.0, -20.0, 18.0]])
    fleet.step(RATE_HZ * 40)
    np.testing.assert_allclose(fleet.pos_enu_m[0], [30.0, -20.0, 18.0], atol=0.05)
    assert np.linalg.norm(fleet.vel_enu_mps[0]) < 0.01


def test_gains_are_validated():
    with pytest.raises(ValueError, match="k_vel"):
        StabilizerGains(k_vel=0.0)


def test_rotor_forces_is_pure():
    x = hover_states([[0.0, 0.0, 10.0]])
    before = x.copy()
    rotor_forces(x, np.array([1.0, 0.0, 0.0]), 0.0, airframe=AF)
    assert np.array_equal(x, before)


def test_ground_stops_a_fall_and_reports_the_impact():
    from sitl_quad import ModelOptions

    fleet = Fleet([[0.0, 0.0, 5.0], [3.0, 0.0, 0.0]], options=ModelOptions(ground=True))
    fleet.command_off()
    fleet.step(RATE_HZ * 3)
    pos = fleet.pos_enu_m
    assert np.all(pos[:, 2] == 0.0)  # never below the ground
    assert fleet.impact_mps[0] == pytest.approx(np.sqrt(2 * 9.81 * 5.0), rel=0.02)
    assert fleet.impact_mps[1] < 0.1  # it was already on the ground
    np.testing.assert_array_equal(fleet.vel_enu_mps, 0.0)
    fleet.command_hold([[0.0, 0.0, 2.0], [3.0, 0.0, 2.0]])  # and it can take off again
    fleet.step(RATE_HZ * 25)
    np.testing.assert_allclose(fleet.pos_enu_m[:, 2], 2.0, atol=0.05)


def test_without_ground_vehicles_fly_through_zero_as_in_the_paper():
    fleet = Fleet([[0.0, 0.0, 1.0]])
    fleet.command_hold([[0.0, 0.0, -5.0]])
    fleet.step(RATE_HZ * 30)
    assert fleet.pos_enu_m[0, 2] == pytest.approx(-5.0, abs=0.05)


def test_north_step_with_rotor_lag_and_drag_still_settles():
    from sitl_quad import ModelOptions, SitlError

    lagged = Fleet([[0.0, 0.0, 10.0]], options=ModelOptions(rotor_tau_s=0.05, drag_per_s=0.1))
    lagged.command_velocity([[0.0, 2.0, 0.0]])
    _t, vel, pos, _, _, _ = _step_response(lagged, 8.0)
    assert np.abs(lagged.euler_rad[0, :2]).max() < 0.1  # stable, level again
    assert vel[-1, 0, 1] == pytest.approx(2.0, rel=0.1)  # drag costs a few percent, no more
    assert abs(pos[-1, 0, 2] - 10.0) < 0.5
    with pytest.raises(SitlError, match="rotor_tau_s"):
        Fleet([[0.0, 0.0, 0.0]], options=ModelOptions(rotor_tau_s=0.001))
