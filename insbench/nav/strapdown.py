"""ENU/LLA strapdown mechanization, eqs. (1)-(4) of the seed paper, and its exact inverse.

One step k -> k+1 over dt = 1 / rate with the IMU sample of that interval (mean angular rate
omega_ib^b and mean specific force f^b):

- attitude, eq. (3) with the navigation-frame rotation:
  ``C_nb[k+1] = exp(-[omega_in^n dt]x) C_nb[k] exp([omega_ib^b dt]x)``
  with ``omega_in^n = omega_ie^n + omega_en^n`` evaluated at state k;
- velocity, eq. (2):
  ``v[k+1] = v[k] + dt (C_nb[k+1/2] f^b - (2 omega_ie^n + omega_en^n) x v[k] + g^n)``
  where C_nb[k+1/2] is the attitude halfway between steps k and k+1;
- position, eqs. (1) and (4), trapezoidal in velocity:
  ``lla[k+1] = lla[k] + dt D(lat[k], h[k+1/2]) (v[k] + v[k+1]) / 2``.

``ideal_imu`` (insbench.sim.imu) solves these same equations for omega_ib^b and f^b given two true
states, so an error-free IMU mechanizes back onto the truth to rounding; the reference
trajectories integrate their positions with ``integrate_position`` for the same reason.
"""

import numpy as np
from numba import njit

from .earth import (
    earth_rate_enu,
    metres_per_radian,
    normal_gravity,
    transport_rate_enu,
)
from .rotation import (
    quat_conj,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    quat_rotate,
    rotvec_from_quat,
)
from .solution import NavSolution


@njit(cache=True)
def _nav_frame_rates(lat, h, v_e, v_n):
    """omega_ie^n and omega_en^n at a state, rad/s."""
    return earth_rate_enu(lat), transport_rate_enu(lat, h, v_e, v_n)


@njit(cache=True)
def _kinematic_accel(lat, h, v, w_ie, w_en):
    """The non-specific-force part of eq. (2): -(2 omega_ie + omega_en) x v + g^n, m/s^2."""
    wx = 2.0 * w_ie[0] + w_en[0]
    wy = 2.0 * w_ie[1] + w_en[1]
    wz = 2.0 * w_ie[2] + w_en[2]
    return (
        -(wy * v[2] - wz * v[1]),
        -(wz * v[0] - wx * v[2]),
        -(wx * v[1] - wy * v[0]) - normal_gravity(lat, h),
    )


@njit(cache=True)
def _nav_frame_turn(w_ie, w_en, dt):
    """Quaternion of the navigation frame's turn over dt, exp(-[omega_in^n dt]x)."""
    return quat_from_rotvec(
        -(w_ie[0] + w_en[0]) * dt, -(w_ie[1] + w_en[1]) * dt, -(w_ie[2] + w_en[2]) * dt
    )


@njit(cache=True)
def _midpoint(q0, q1):
    """Attitude halfway between q0 and q1: the normalised sum is the exact slerp midpoint."""
    if q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3] < 0.0:
        q1 = (-q1[0], -q1[1], -q1[2], -q1[3])
    return quat_normalize((q0[0] + q1[0], q0[1] + q1[1], q0[2] + q1[2], q0[3] + q1[3]))


@njit(cache=True)
def _position_step(lat, lon, h, v0, v1, dt):
    """Eqs. (1), (4): lla after dt at the mean of velocities v0 and v1 (ENU, m/s)."""
    h1 = h + 0.5 * dt * (v0[2] + v1[2])
    h_mid = 0.5 * (h + h1)
    m_lat, m_lon = metres_per_radian(lat, h_mid)
    lat1 = lat + 0.5 * dt * (v0[1] + v1[1]) / m_lat
    lon1 = lon + 0.5 * dt * (v0[0] + v1[0]) / m_lon
    return lat1, lon1, h1


@njit(cache=True)
def integrate_position(lla0, vel_enu, dt):
    """Positions (N, 3) lla from lla0 by the mechanization's position step over vel_enu (N, 3)."""
    n = vel_enu.shape[0]
    lla = np.empty((n, 3))
    lla[0] = lla0
    for k in range(n - 1):
        v0 = (vel_enu[k, 0], vel_enu[k, 1], vel_enu[k, 2])
        v1 = (vel_enu[k + 1, 0], vel_enu[k + 1, 1], vel_enu[k + 1, 2])
        lla[k + 1] = _position_step(lla[k, 0], lla[k, 1], lla[k, 2], v0, v1, dt)
    return lla


@njit(cache=True)
def _mechanize_kernel(lla0, vel0, quat0, gyro, accel, dt):
    m = gyro.shape[0]
    lla = np.empty((m + 1, 3))
    vel = np.empty((m + 1, 3))
    quat = np.empty((m + 1, 4))
    lla[0], vel[0], quat[0] = lla0, vel0, quat0
    lat, lon, h = lla0[0], lla0[1], lla0[2]
    v = (vel0[0], vel0[1], vel0[2])
    q = (quat0[0], quat0[1], quat0[2], quat0[3])
    for k in range(m):
        wx, wy, wz = gyro[k, 0] * dt, gyro[k, 1] * dt, gyro[k, 2] * dt
        w_ie, w_en = _nav_frame_rates(lat, h, v[0], v[1])
        q1 = quat_normalize(
            quat_mul(quat_mul(_nav_frame_turn(w_ie, w_en, dt), q), quat_from_rotvec(wx, wy, wz))
        )
        f_n = quat_rotate(_midpoint(q, q1), (accel[k, 0], accel[k, 1], accel[k, 2]))
        a = _kinematic_accel(lat, h, v, w_ie, w_en)
        v1 = (v[0] + dt * (f_n[0] + a[0]), v[1] + dt * (f_n[1] + a[1]), v[2] + dt * (f_n[2] + a[2]))
        q = q1
        lat, lon, h = _position_step(lat, lon, h, v, v1, dt)
        v = v1
        lla[k + 1, 0], lla[k + 1, 1], lla[k + 1, 2] = lat, lon, h
        vel[k + 1, 0], vel[k + 1, 1], vel[k + 1, 2] = v
        quat[k + 1, 0], quat[k + 1, 1], quat[k + 1, 2], quat[k + 1, 3] = q
    return lla, vel, quat


@njit(cache=True)
def inverse_kernel(lla, vel, quat, dt):
    """Body rates and specific force (M = N - 1, 3) that carry each state k to state k + 1.

    Solves the attitude and velocity steps of ``_mechanize_kernel`` for omega_ib^b and f^b.
    """
    m = lla.shape[0] - 1
    gyro = np.empty((m, 3))
    accel = np.empty((m, 3))
    for k in range(m):
        lat, h = lla[k, 0], lla[k, 2]
        v = (vel[k, 0], vel[k, 1], vel[k, 2])
        q0 = (quat[k, 0], quat[k, 1], quat[k, 2], quat[k, 3])
        q1 = (quat[k + 1, 0], quat[k + 1, 1], quat[k + 1, 2], quat[k + 1, 3])
        w_ie, w_en = _nav_frame_rates(lat, h, v[0], v[1])
        # q1 = turn * q0 * dq  =>  dq = q0^-1 * turn^-1 * q1
        dq = quat_mul(quat_mul(quat_conj(q0), quat_conj(_nav_frame_turn(w_ie, w_en, dt))), q1)
        r = rotvec_from_quat(dq)
        w = (r[0] / dt, r[1] / dt, r[2] / dt)
        a = _kinematic_accel(lat, h, v, w_ie, w_en)
        f_n = (
            (vel[k + 1, 0] - v[0]) / dt - a[0],
            (vel[k + 1, 1] - v[1]) / dt - a[1],
            (vel[k + 1, 2] - v[2]) / dt - a[2],
        )
        gyro[k] = w
        accel[k] = quat_rotate(quat_conj(_midpoint(q0, q1)), f_n)
    return gyro, accel


def mechanize_arrays(lla0, vel0, quat0, gyro, accel, dt):
    """``mechanize`` on plain arrays, for a filter that steps the strapdown chunk by chunk
    thousands of times a run and needs neither the checks of ImuData nor a NavSolution.

    Parameters
    ----------
    lla0, vel0, quat0 : (3,), (3,), (4,)
        State before the first sample: lat, lon rad, h m; ENU velocity m/s; quat_nb.
    gyro, accel : (M, 3) float64
        Body rates rad/s and specific force m/s^2, one row per sample.
    dt : float
        Sample interval, s.

    Returns
    -------
    lla, vel_enu, quat_nb : (M + 1, 3), (M + 1, 3), (M + 1, 4)
        The start state, then one row per sample.
    """
    return _mechanize_kernel(
        np.asarray(lla0, dtype=float),
        np.asarray(vel0, dtype=float),
        np.asarray(quat0, dtype=float),
        gyro,
        accel,
        dt,
    )


def mechanize(meas, initial_state, origin_lla=None):
    """Free-running strapdown INS.

    Parameters
    ----------
    meas : ImuData
        M samples; sample k is the mean rate and specific force over (t_k - dt, t_k].
    initial_state : NavState
        State at ``meas.t[0] - dt``.
    origin_lla : (3,) array, optional
        Origin of the ENU positions; defaults to the initial position.

    Returns
    -------
    NavSolution
        M + 1 epochs: the initial state, then one per IMU sample.
    """
    lla, vel, quat = mechanize_arrays(
        initial_state.lla,
        initial_state.vel_enu,
        initial_state.quat_nb,
        meas.gyro,
        meas.accel,
        1.0 / meas.rate_hz,
    )
    origin = initial_state.lla if origin_lla is None else origin_lla
    t = np.concatenate([[initial_state.t], meas.t])
    return NavSolution(t, lla, vel, quat, np.asarray(origin, dtype=float))
