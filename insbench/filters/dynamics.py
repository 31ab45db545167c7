"""The numba kernels of ekf, ekf-sf and ekf-nhc: the system matrix of the error state, its
transition matrix and system noise over a mechanized chunk, and the rotation helpers they and
the filter's body-velocity model share. docs/ekf.md derives the equations.
"""

import numpy as np
from numba import njit

from insbench.nav import (
    earth_rate_enu,
    normal_gravity,
    quat_rotate,
    radii,
    transport_rate_enu,
)

from .states import (
    ACC_BIAS,
    ACC_MIS,
    ACC_SF,
    ATT,
    GYRO_BIAS,
    GYRO_MIS,
    GYRO_SF,
    N_STATES_MIS,
    N_STATES_SF,
    OFF_DIAGONAL,
    POS,
    VEL,
    E,
    N,
    U,
)


@njit(cache=True)
def skew(a0, a1, a2):
    """[a x], the cross-product matrix: [a x] b = a x b."""
    s = np.zeros((3, 3))
    s[0, 1], s[0, 2] = -a2, a1
    s[1, 0], s[1, 2] = a2, -a0
    s[2, 0], s[2, 1] = -a1, a0
    return s


@njit(cache=True)
def dcm(q0, q1, q2, q3):
    """C_nb of the quaternion q_nb: column j is q_nb rotating the body axis e_j."""
    q = (q0, q1, q2, q3)
    c = np.empty((3, 3))
    c[:, 0] = quat_rotate(q, (1.0, 0.0, 0.0))
    c[:, 1] = quat_rotate(q, (0.0, 1.0, 0.0))
    c[:, 2] = quat_rotate(q, (0.0, 0.0, 1.0))
    return c


@njit(cache=True)
def _error_dynamics(lat, h, v, f_n, cg_a, cg_g, t_a, t_g, n):
    """System matrix F (n, n) of the error state, the linearised eqs. (1)-(4) in ENU.

    Parameters
    ----------
    lat, h : float
        Latitude rad and height m of the nominal state.
    v : (3,) ENU velocity, m/s.
    f_n : (3,) specific force in ENU, C f_hat, m/s^2.
    cg_a, cg_g : (3, 3)
        C G_a and C G_g: how a bias error of each body axis enters, G = A_hat^-1 the
        compensation matrix (A_hat = I + diag(s_hat) + M_hat).
    t_a, t_g : (3, 3, 3)
        t[:, i, j] = C G[:, i] f_j (w_j for the gyros): how the error of element (i, j) of A
        enters (the diagonal: scale factors; off it: misalignments).
    n : int
        15 (biases), 21 (and scale factors) or 33 (and misalignments).

    Notes
    -----
    With dr = T (lla_hat - lla), T = diag((R_N + h) cos L, R_M + h, 1) over (lon, lat, h) in
    E, N, U order, C_hat = (I + [psi x]) C, and the sensor model f~ = A f + b + n compensated
    as f_hat = A_hat^-1 (f~ - b_hat), the sensor errors enter as
    f_hat - f = -G (db + dA f) + G n, dA = A_hat - A = diag(ds) + dM (likewise for the gyros):

    - position (eqs. (1), (4) perturbed): d(dr)/dt = F_rr dr + dv;
    - velocity (eq. (2)): d(dv)/dt = [v x] (2 dw_ie + dw_en) - [(2 w_ie + w_en) x] dv
      - [f^n x] psi + dg^n + C df;
    - attitude (eq. (3)): d(psi)/dt = -[w_in x] psi - dw_in + C dw_ib;

    where dw_ie, dw_en are the changes of the earth and transport rates with dr and dv. The
    change of the radii of curvature with latitude is left out (relative size e^2 of terms
    already of order v / R). Same structure as Groves (2013), ch. 14 (there in NED); derived
    here in ENU. The scale-factor and cross-coupling states are Groves' (2013) sec. 14.2.7.
    """
    w_ie = earth_rate_enu(lat)
    w_en = transport_rate_enu(lat, h, v[0], v[1])
    r_m, r_n = radii(lat)
    rm, rn = r_m + h, r_n + h
    tan_lat, cos_lat = np.tan(lat), np.cos(lat)

    # d(omega_ie^n)/d(dr): through latitude only, dL = dr_N / (R_M + h).
    d_ie = np.zeros((3, 3))
    d_ie[1, 1], d_ie[2, 1] = -w_ie[2] / rm, w_ie[1] / rm
    # d(omega_en^n)/d(dr) and d(omega_en^n)/d(dv), omega_en^n = (-v_N/rm, v_E/rn, v_E tanL/rn).
    d_en_r = np.zeros((3, 3))
    d_en_r[2, 1] = v[0] / (rn * cos_lat**2 * rm)
    d_en_r[0, 2], d_en_r[1, 2], d_en_r[2, 2] = v[1] / rm**2, -v[0] / rn**2, -v[0] * tan_lat / rn**2
    d_en_v = np.zeros((3, 3))
    d_en_v[0, 1], d_en_v[1, 0], d_en_v[2, 0] = -1.0 / rm, 1.0 / rn, tan_lat / rn
    # Normal gravity is quadratic in h, so the central difference is its exact derivative.
    dgamma_dh = 0.5 * (normal_gravity(lat, h + 1.0) - normal_gravity(lat, h - 1.0))
    dgamma_dlat = (normal_gravity(lat + 1e-6, h) - normal_gravity(lat - 1e-6, h)) / 2e-6

    f = np.zeros((n, n))
    # Position: the perturbed D matrix of eq. (4) in metres.
    f_rr = np.zeros((3, 3))
    f_rr[E, E] = v[2] / rn - v[1] * tan_lat / rm
    f_rr[E, N], f_rr[E, U] = v[0] * tan_lat / rm, -v[0] / rn
    f_rr[N, N], f_rr[N, U] = v[2] / rm, -v[1] / rm
    f[POS, POS] = f_rr
    f[POS, VEL] = np.eye(3)
    # Velocity, eq. (2).
    v_x = skew(v[0], v[1], v[2])
    f_vr = v_x @ (2.0 * d_ie + d_en_r)
    f_vr[U, N] -= dgamma_dlat / rm  # g^n = (0, 0, -gamma(L, h))
    f_vr[U, U] -= dgamma_dh
    f[VEL, POS] = f_vr
    f[VEL, VEL] = (
        -skew(2.0 * w_ie[0] + w_en[0], 2.0 * w_ie[1] + w_en[1], 2.0 * w_ie[2] + w_en[2])
        + v_x @ d_en_v
    )
    f[VEL, ATT] = -skew(f_n[0], f_n[1], f_n[2])
    f[VEL, ACC_BIAS] = -cg_a
    # Attitude, eq. (3).
    f[ATT, POS] = -(d_ie + d_en_r)
    f[ATT, VEL] = -d_en_v
    f[ATT, ATT] = -skew(w_ie[0] + w_en[0], w_ie[1] + w_en[1], w_ie[2] + w_en[2])
    f[ATT, GYRO_BIAS] = -cg_g
    if n >= N_STATES_SF:
        for j in range(3):
            f[VEL, ACC_SF.start + j] = -t_a[:, j, j]
            f[ATT, GYRO_SF.start + j] = -t_g[:, j, j]
    if n == N_STATES_MIS:
        for k in range(6):
            i, j = OFF_DIAGONAL[k]
            f[VEL, ACC_MIS.start + k] = -t_a[:, i, j]
            f[ATT, GYRO_MIS.start + k] = -t_g[:, i, j]
    return f


@njit(cache=True)
def error_transition(lla, vel, quat, gyro, accel, dt, stride, g_a, g_g, psd, n):
    """Transition matrix and system noise of the error state over one mechanized chunk.

    Parameters
    ----------
    lla, vel, quat : (m + 1, 3), (m + 1, 3), (m + 1, 4)
        Nominal states of the chunk (``ib.mechanize`` output: start state, then one per sample).
    gyro, accel : (m, 3)
        The compensated IMU samples that produced them, rad/s and m/s^2.
    dt : float
        IMU sample interval, s.
    stride : int
        Samples per covariance step: F is evaluated on the means over each step.
    g_a, g_g : (3, 3)
        The compensation matrices A_hat^-1 of the current sensor-error estimates.
    psd : (4,)
        Spectral densities: accelerometer and gyro white noise ((m/s^2)^2/Hz, (rad/s)^2/Hz),
        accelerometer and gyro bias random walk ((m/s^2)^2/s, (rad/s)^2/s).
    n : int
        Number of error states, 15, 21 or 33.

    Returns
    -------
    phi, q : (n, n)
        Phi = prod_j (I + F_j tau + (F_j tau)^2 / 2), the power series of exp(F tau)
        (Groves 2013, ch. 3), and Q accumulated as Q <- Phi_j Q Phi_j^T + Q_j with
        Q_j = (Phi_j Q_c Phi_j^T + Q_c) tau / 2 (ibid., the trapezoidal system-noise form).
    """
    m = gyro.shape[0]
    phi = np.eye(n)
    q = np.zeros((n, n))
    cols_a, cols_g = np.ascontiguousarray(g_a.T), np.ascontiguousarray(g_g.T)  # G[:, i] rows
    for j0 in range(0, m, stride):
        j1 = min(j0 + stride, m)
        k = j1 - j0
        tau = k * dt
        c_nb = np.zeros((3, 3))
        cf = np.zeros((3, 3, 3))  # cf[j] = mean of C f_j
        cw = np.zeros((3, 3, 3))
        v = np.zeros(3)
        lat = h = 0.0
        for i in range(j0, j1):
            # The attitude over sample i: mean of its end points, the mechanization's
            # midpoint attitude to second order.
            c = 0.5 * (
                dcm(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
                + dcm(quat[i + 1, 0], quat[i + 1, 1], quat[i + 1, 2], quat[i + 1, 3])
            )
            c_nb += c
            for a in range(3):
                cf[a] += c * accel[i, a]
                cw[a] += c * gyro[i, a]
            v += 0.5 * (vel[i] + vel[i + 1])
            lat += 0.5 * (lla[i, 0] + lla[i + 1, 0])
            h += 0.5 * (lla[i, 2] + lla[i + 1, 2])
        c_nb, cf, cw, v, lat, h = c_nb / k, cf / k, cw / k, v / k, lat / k, h / k
        f_n = np.zeros(3)
        t_a = np.zeros((3, 3, 3))
        t_g = np.zeros((3, 3, 3))
        for a in range(3):
            f_n += cf[a][:, a]  # C f = sum_j C e_j f_j
            for b in range(3):
                t_a[:, b, a] = cf[a] @ cols_a[b]
                t_g[:, b, a] = cw[a] @ cols_g[b]
        cg_a, cg_g = c_nb @ g_a, c_nb @ g_g
        a_j = _error_dynamics(lat, h, v, f_n, cg_a, cg_g, t_a, t_g, n) * tau
        phi_j = np.eye(n) + a_j + 0.5 * (a_j @ a_j)
        # White noise enters as C G n: its density is rotated into ENU with the attitude.
        q_c = np.zeros((n, n))
        q_c[VEL, VEL] = psd[0] * (cg_a @ cg_a.T)
        q_c[ATT, ATT] = psd[1] * (cg_g @ cg_g.T)
        q_c[ACC_BIAS, ACC_BIAS] = psd[2] * np.eye(3)
        q_c[GYRO_BIAS, GYRO_BIAS] = psd[3] * np.eye(3)
        q_j = 0.5 * tau * (phi_j @ q_c @ phi_j.T + q_c)
        phi = phi_j @ phi
        q = phi_j @ q @ phi_j.T + q_j
    return phi, q
