"""Quaternion and Euler-angle helpers.

Quaternions are scalar-first ``(w, x, y, z)`` tuples. ``q_nb`` rotates body vectors into the
navigation frame: ``v_n = q_nb * v_b * conj(q_nb)``. Euler angles are ``(roll, pitch, yaw)``
of ``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``, right-handed about the body axes (x forward,
y left, z up, ROS REP 103): yaw counter-clockwise from East, and a nose-up attitude has
*negative* pitch.

The scalar functions are numba-compiled and work on tuples, so the strapdown kernels call
them without allocating; the ``*_array`` functions apply them row by row to (N, k) arrays.
"""

import numpy as np
from numba import njit

# Below this rotation angle (rad) the Taylor series of sin(x/2)/x and cos(x/2) are exact to
# double precision (next term < 1e-17) and avoid the 0/0 of the closed form.
_SMALL_ANGLE = 1e-2


@njit(cache=True)
def quat_mul(p, q):
    """Hamilton product p * q."""
    return (
        p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3],
        p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2],
        p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1],
        p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0],
    )


@njit(cache=True)
def quat_conj(q):
    """Conjugate, the inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


@njit(cache=True)
def quat_normalize(q):
    """Unit quaternion along q."""
    n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@njit(cache=True)
def quat_from_rotvec(x, y, z):
    """Unit quaternion of the rotation vector (x, y, z), rad."""
    a2 = x * x + y * y + z * z
    if a2 < _SMALL_ANGLE * _SMALL_ANGLE:
        c = 1.0 - a2 / 8.0 + a2 * a2 / 384.0 - a2 * a2 * a2 / 46080.0
        s = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0 - a2 * a2 * a2 / 645120.0
    else:
        a = np.sqrt(a2)
        c = np.cos(0.5 * a)
        s = np.sin(0.5 * a) / a
    return (c, s * x, s * y, s * z)


@njit(cache=True)
def rotvec_from_quat(q):
    """Rotation vector, rad, of a unit quaternion (the inverse of quat_from_rotvec)."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = np.sqrt(x * x + y * y + z * z)
    if s == 0.0:
        return (0.0, 0.0, 0.0)
    # atan2 stays accurate for tiny s, so angle / s needs no series.
    k = 2.0 * np.arctan2(s, w) / s
    return (k * x, k * y, k * z)


@njit(cache=True)
def quat_rotate(q, v):
    """Rotate the 3-vector v by the unit quaternion q: C(q) v."""
    w, x, y, z = q
    # t = 2 (q_v x v); v' = v + w t + q_v x t  (Rodrigues in quaternion form)
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return (
        v[0] + w * tx + y * tz - z * ty,
        v[1] + w * ty + z * tx - x * tz,
        v[2] + w * tz + x * ty - y * tx,
    )


@njit(cache=True)
def quat_from_euler(roll, pitch, yaw):
    """q_nb of C_nb = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


@njit(cache=True)
def euler_from_quat(q):
    """(roll, pitch, yaw), rad, of q_nb; pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi]."""
    w, x, y, z = q
    c31 = 2.0 * (x * z - w * y)
    c32 = 2.0 * (y * z + w * x)
    c33 = 1.0 - 2.0 * (x * x + y * y)
    c21 = 2.0 * (x * y + w * z)
    c11 = 1.0 - 2.0 * (y * y + z * z)
    return np.arctan2(c32, c33), np.arcsin(min(1.0, max(-1.0, -c31))), np.arctan2(c21, c11)


def mat_from_euler_array(euler):
    """C_nb = Rz(yaw) Ry(pitch) Rx(roll) (N, 3, 3) of Euler rows (N, 3) rad (numpy)."""
    roll, pitch, yaw = np.asarray(euler, dtype=float).T
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rows = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def euler_from_mat_array(mat_nb):
    """(roll, pitch, yaw) rows (N, 3) rad of C_nb (N, 3, 3), the inverse of
    ``mat_from_euler_array`` (numpy)."""
    roll = np.arctan2(mat_nb[:, 2, 1], mat_nb[:, 2, 2])
    pitch = np.arcsin(np.clip(-mat_nb[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(mat_nb[:, 1, 0], mat_nb[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=1)


@njit(cache=True)
def quat_from_euler_array(euler):
    """q_nb rows (N, 4) of Euler rows (N, 3) (roll, pitch, yaw)."""
    out = np.empty((euler.shape[0], 4))
    for i in range(euler.shape[0]):
        out[i] = quat_from_euler(euler[i, 0], euler[i, 1], euler[i, 2])
    return out


@njit(cache=True)
def euler_from_quat_array(quat):
    """Euler rows (N, 3) (roll, pitch, yaw) of q_nb rows (N, 4)."""
    out = np.empty((quat.shape[0], 3))
    for i in range(quat.shape[0]):
        out[i] = euler_from_quat((quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]))
    return out


@njit(cache=True)
def rotate_array(quat, vec, inverse=False):
    """Rotate vector rows (N, 3) by q_nb rows (N, 4): C_nb v, or C_nb^T v when inverse."""
    out = np.empty_like(vec)
    for i in range(vec.shape[0]):
        q = (quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
        if inverse:
            q = quat_conj(q)
        out[i] = quat_rotate(q, (vec[i, 0], vec[i, 1], vec[i, 2]))
    return out


@njit(cache=True)
def quat_slerp_array(t_src, quat, t):
    """Quaternion rows (N, 4) at times t, each within [t_src[0], t_src[-1]], by spherical
    linear interpolation of rows quat (M, 4) at increasing times t_src (M >= 2):
    q(t) = q_i exp(f log(q_i^-1 q_i+1)), f the fraction of the interval (t_i, t_i+1] at t,
    along the shorter arc."""
    out = np.empty((t.shape[0], 4))
    last = t_src.shape[0] - 2
    for k in range(t.shape[0]):
        i = min(max(np.searchsorted(t_src, t[k], side="right") - 1, 0), last)
        qa = (quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
        qb = (quat[i + 1, 0], quat[i + 1, 1], quat[i + 1, 2], quat[i + 1, 3])
        v = rotvec_from_quat(quat_mul(quat_conj(qa), qb))
        f = (t[k] - t_src[i]) / (t_src[i + 1] - t_src[i])
        out[k] = quat_normalize(quat_mul(qa, quat_from_rotvec(f * v[0], f * v[1], f * v[2])))
    return out
