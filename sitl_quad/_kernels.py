"""Compiled kernels: the model (eq. 12), the stabilizer (eq. 13-16), the mixer and RK4.

Why compiled: one vehicle-step is a few hundred floating-point operations, far
below what numpy's per-call overhead (about a microsecond per array operation)
can amortise for small fleets, and the simulator takes 400 steps per simulated
second. numba compiles these loops once (cached on disk) and runs each
vehicle's arithmetic as straight scalar code; vehicles are independent, so
the result for one vehicle is bit-for-bit the same alone or in a fleet.

Parameters arrive packed in float64 arrays (numba cannot take our frozen
dataclasses); the packing lives in :mod:`sitl_quad.model` and
:mod:`sitl_quad.controller`, next to the public wrappers, which are the API.
Nothing here is meant to be called directly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Packed airframe + model options (see model.pack_model).
M, L, IXX, IYY, IZZ, CYAW, FMIN, FMAX, G, TAU, SAT, DRAG, GROUND, WIND = range(14)
# Packed stabilizer gains (see controller.pack_gains).
(K_POS, K_ALT, VMAX, K_VEL, K_ATT, K_RATE, TILT, K_W, AZMAX, K_YAW, K_YAWRATE) = range(11)
MODE_VELOCITY = 0
MODE_HOLD = 1
MODE_OFF = 2
MODE_DESCEND = 3


@njit(cache=True, error_model="numpy", inline="always")
def _actual(x, f_cmd, par, k):
    """Rotor k's thrust acting on the body: the lagged state or the command, clipped if asked."""
    f = x[12 + k] if par[TAU] > 0.0 else f_cmd[k]
    if par[SAT] > 0.0:
        f = min(max(f, par[FMIN]), par[FMAX])
    return f


@njit(cache=True, error_model="numpy", inline="always")
def _rhs_one(x, f_cmd, par, wind, dx):
    """Eq. 12a-12l for one vehicle, plus the rotor lag; writes dx.

    ``wind`` (3,) is the wind velocity at the vehicle, world ENU, m/s; it is read
    only when par[WIND] is set, so still air is the paper's model bit for bit.
    """
    p, q, r = x[0], x[1], x[2]
    phi, theta, psi = x[3], x[4], x[5]
    u, v, w = x[6], x[7], x[8]
    tau = par[TAU]
    f0 = _actual(x, f_cmd, par, 0)
    f1 = _actual(x, f_cmd, par, 1)
    f2 = _actual(x, f_cmd, par, 2)
    f3 = _actual(x, f_cmd, par, 3)
    ixx, iyy, izz, arm, c = par[IXX], par[IYY], par[IZZ], par[L], par[CYAW]
    g, m = par[G], par[M]
    dx[0] = (arm * (-f0 + f1 + f2 - f3) - q * r * (izz - iyy)) / ixx
    dx[1] = (arm * (-f0 - f1 + f2 + f3) - p * r * (ixx - izz)) / iyy
    # 12c prints p r (Iyy - Ixx); Euler's equation has p q there.
    dx[2] = (c * (f0 - f1 + f2 - f3) - p * q * (iyy - ixx)) / izz
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    tt = st / ct
    dx[3] = p + q * sf * tt + r * cf * tt
    dx[4] = q * cf - r * sf
    dx[5] = (sf * q + cf * r) / ct
    drag = par[DRAG]
    ua, va, wa = u, v, w  # air-relative body velocities
    if par[WIND] > 0.0:  # minus the wind in the body frame: R^T wind (R of 12j-12l)
        ex, ny, up = wind[0], wind[1], wind[2]
        ua = u - (cp * ct * ex + sp * ct * ny - st * up)
        va = v - ((cp * st * sf - sp * cf) * ex + (sp * st * sf + cp * cf) * ny + ct * sf * up)
        wa = w - ((cp * st * cf + sp * sf) * ex + (sp * st * cf - cp * sf) * ny + ct * cf * up)
    dx[6] = st * g + r * v - q * w - drag * ua
    dx[7] = -ct * sf * g + p * w - u * r - drag * va
    dx[8] = -ct * cf * g + q * u - p * v + (f0 + f1 + f2 + f3) / m - drag * wa
    dx[9] = cp * ct * u + (cp * st * sf - sp * cf) * v + (cp * st * cf + sp * sf) * w
    dx[10] = sp * ct * u + (sp * st * sf + cp * cf) * v + (sp * st * cf - cp * sf) * w
    dx[11] = -st * u + ct * sf * v + ct * cf * w
    for k in range(4):
        if tau > 0.0:
            target = f_cmd[k]
            if par[SAT] > 0.0:
                target = min(max(target, par[FMIN]), par[FMAX])
            dx[12 + k] = (target - x[12 + k]) / tau
        else:
            dx[12 + k] = 0.0


@njit(cache=True, error_model="numpy")
def rhs(x, f_cmd, par, wind, out):
    """Derivatives of every vehicle's state, (N, 16), in the wind (N, 3) ENU, m/s."""
    for i in range(x.shape[0]):
        _rhs_one(x[i], f_cmd[i], par, wind[i], out[i])


@njit(cache=True, error_model="numpy")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, error_model="numpy", inline="always")
def _room(base, delta, lo, hi, s):
    """Shrink s so that lo <= base + s delta <= hi for one rotor."""
    if delta > 1e-12:
        return min(s, (hi - base) / delta)
    if delta < -1e-12:
        return min(s, (lo - base) / delta)
    return s


@njit(cache=True, error_model="numpy")
def mix(thrust, mx, my, mz, par, f):
    """Rotor forces from total thrust and moments, within limits: thrust, then roll/pitch, then yaw.

    Inverts T = F1+F2+F3+F4, Mx = l(-F1+F2+F3-F4), My = l(-F1-F2+F3+F4),
    Mz = C(F1-F2+F3-F4). When the rotors cannot give everything, the total
    thrust is kept (clipped to what four rotors can give), the roll and pitch
    moments are scaled down together until they fit, and yaw gets what is left.
    """
    lo, hi = par[FMIN], par[FMAX]
    t = min(max(thrust, 4.0 * lo), 4.0 * hi) / 4.0
    a = mx / (4.0 * par[L])
    b = my / (4.0 * par[L])
    d0, d1, d2, d3 = -a - b, a - b, a + b, -a + b
    s = 1.0
    s = _room(t, d0, lo, hi, s)
    s = _room(t, d1, lo, hi, s)
    s = _room(t, d2, lo, hi, s)
    s = _room(t, d3, lo, hi, s)
    s = max(s, 0.0)
    b0, b1, b2, b3 = t + s * d0, t + s * d1, t + s * d2, t + s * d3
    y = mz / (4.0 * par[CYAW])
    sy = 1.0
    sy = _room(b0, y, lo, hi, sy)
    sy = _room(b1, -y, lo, hi, sy)
    sy = _room(b2, y, lo, hi, sy)
    sy = _room(b3, -y, lo, hi, sy)
    sy = max(sy, 0.0)
    f[0] = min(max(b0 + sy * y, lo), hi)
    f[1] = min(max(b1 - sy * y, lo), hi)
    f[2] = min(max(b2 + sy * y, lo), hi)
    f[3] = min(max(b3 - sy * y, lo), hi)


@njit(cache=True, error_model="numpy", inline="always")
def _stabilize_one(x, mode, vel_sp, pos_sp, yaw_sp, par, gains, f, att_sp):
    """Eq. 13-16 for one vehicle: rotor forces f (4,) and the commanded roll, pitch (att_sp)."""
    p, q, r = x[0], x[1], x[2]
    phi, theta, psi = x[3], x[4], x[5]
    u, v, w = x[6], x[7], x[8]
    g, m = par[G], par[M]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    # World velocity (eq. 12j-12l).
    vx = cp * ct * u + (cp * st * sf - sp * cf) * v + (cp * st * cf + sp * sf) * w
    vy = sp * ct * u + (sp * st * sf + cp * cf) * v + (sp * st * cf - cp * sf) * w
    vz = -st * u + ct * sf * v + ct * cf * w
    # Velocity setpoint: given (eq. 17 adds r_pot to it upstream), or 13a-15a on position.
    # MODE_DESCEND holds the horizontal position and tracks the vertical speed (LAND).
    sx, sy, sz = vel_sp[0], vel_sp[1], vel_sp[2]
    if mode == 1 or mode == MODE_DESCEND:
        vmax = gains[VMAX]
        sx = vmax * math.tanh(-gains[K_POS] * (x[9] - pos_sp[0]) / vmax)
        sy = vmax * math.tanh(-gains[K_POS] * (x[10] - pos_sp[1]) / vmax)
    if mode == 1:
        sz = vmax * math.tanh(-gains[K_ALT] * (x[11] - pos_sp[2]) / vmax)
    # Horizontal loops in the heading frame, so they hold at any yaw.
    uh = cp * vx + sp * vy
    vh = -sp * vx + cp * vy
    ud = cp * sx + sp * sy
    vd = -sp * sx + cp * sy
    tilt = gains[TILT]
    theta_d = tilt * math.tanh(-gains[K_VEL] * (uh - ud) / (g * tilt))  # 13b
    phi_d = tilt * math.tanh(gains[K_VEL] * (vh - vd) / (g * tilt))  # 14b
    att_sp[0] = phi_d
    att_sp[1] = theta_d
    q_d = -gains[K_ATT] * (theta - theta_d)  # 13c
    p_d = -gains[K_ATT] * (phi - phi_d)  # 14c
    qdot = -gains[K_RATE] * (q - q_d)  # 13d
    pdot = -gains[K_RATE] * (p - p_d)  # 14d
    r_d = -gains[K_YAW] * _wrap(psi - yaw_sp)  # 16a
    rdot = -gains[K_YAWRATE] * (r - r_d)  # 16b
    # 15b on the world vertical speed; thrust tilted by the attitude.
    azmax = gains[AZMAX]
    az = azmax * math.tanh(-gains[K_W] * (vz - sz) / azmax)
    thrust = m * (g + az) / max(ct * cf, 0.5)
    ixx, iyy, izz = par[IXX], par[IYY], par[IZZ]
    mx = ixx * pdot + q * r * (izz - iyy)
    my = iyy * qdot + p * r * (ixx - izz)
    mz = izz * rdot + p * q * (iyy - ixx)
    if mode == MODE_OFF:  # disarmed: the rotors give their minimum
        for k in range(4):
            f[k] = par[FMIN]
        return
    mix(thrust, mx, my, mz, par, f)


@njit(cache=True, error_model="numpy")
def stabilize(x, mode, vel_sp, pos_sp, yaw_sp, par, gains, f_out, att_out):
    """Rotor forces (N, 4) and commanded roll/pitch (N, 2) for every vehicle (gains (N, 11))."""
    for i in range(x.shape[0]):
        _stabilize_one(
            x[i], mode[i], vel_sp[i], pos_sp[i], yaw_sp[i], par, gains[i], f_out[i], att_out[i]
        )


@njit(cache=True, error_model="numpy")
def _touch_ground(xi, impact_out, i):
    """The ground at z = 0: no falling through; contact stops the vehicle and levels it."""
    phi, theta = xi[3], xi[4]
    u, v, w = xi[6], xi[7], xi[8]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    vz = -st * u + ct * sf * v + ct * cf * w
    if -vz > impact_out[i]:
        impact_out[i] = -vz
    xi[11] = 0.0
    for k in range(3):
        xi[k] = 0.0  # rates
        xi[6 + k] = 0.0  # velocities
    xi[3] = 0.0
    xi[4] = 0.0


@njit(cache=True, error_model="numpy")
def advance(
    x, mode, vel_sp, pos_sp, yaw_sp, par, gains, wind, dt, n_steps, f_out, att_out, impact_out
):
    """n_steps of (stabilizer, then RK4 with the forces held) for every vehicle, in place.

    wind (N, 3) is each vehicle's wind velocity (ENU, m/s), held over the n_steps.

    f_out and att_out receive the forces and attitude commands of the last step;
    impact_out[i] keeps the fastest descent speed at which vehicle i touched the
    ground (when the ground is on), for the caller to report and reset.
    """
    n = x.shape[0]
    k1 = np.empty(16)
    k2 = np.empty(16)
    k3 = np.empty(16)
    k4 = np.empty(16)
    tmp = np.empty(16)
    for i in range(n):
        xi = x[i]
        for _ in range(n_steps):
            _stabilize_one(
                xi, mode[i], vel_sp[i], pos_sp[i], yaw_sp[i], par, gains[i], f_out[i], att_out[i]
            )
            fi = f_out[i]
            wi = wind[i]
            _rhs_one(xi, fi, par, wi, k1)
            for k in range(16):
                tmp[k] = xi[k] + 0.5 * dt * k1[k]
            _rhs_one(tmp, fi, par, wi, k2)
            for k in range(16):
                tmp[k] = xi[k] + 0.5 * dt * k2[k]
            _rhs_one(tmp, fi, par, wi, k3)
            for k in range(16):
                tmp[k] = xi[k] + dt * k3[k]
            _rhs_one(tmp, fi, par, wi, k4)
            for k in range(16):
                xi[k] += dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
            if par[TAU] <= 0.0:
                for k in range(4):
                    f = fi[k]
                    if par[SAT] > 0.0:
                        f = min(max(f, par[FMIN]), par[FMAX])
                    xi[12 + k] = f
            xi[5] = _wrap(xi[5])
            if par[GROUND] > 0.0 and xi[11] < 0.0:
                _touch_ground(xi, impact_out, i)


@njit(cache=True, error_model="numpy")
def world_velocity(x, out):
    """World-frame (ENU) velocity of every vehicle from its body velocity (eq. 12j-12l)."""
    for i in range(x.shape[0]):
        phi, theta, psi = x[i, 3], x[i, 4], x[i, 5]
        u, v, w = x[i, 6], x[i, 7], x[i, 8]
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        sp, cp = math.sin(psi), math.cos(psi)
        out[i, 0] = cp * ct * u + (cp * st * sf - sp * cf) * v + (cp * st * cf + sp * sf) * w
        out[i, 1] = sp * ct * u + (sp * st * sf + cp * cf) * v + (sp * st * cf - cp * sf) * w
        out[i, 2] = -st * u + ct * sf * v + ct * cf * w
