"""ekf, ekf-sf: the loosely coupled, closed-loop error-state EKF on GNSS position fixes
(insbench.filters.ekf; the equations, their sources and the validation are in docs/ekf.md)."""

import numpy as np

import insbench as ib
from insbench.filters.ekf import ErrorStateEkf, estimate
from insbench.validation import require_positive, require_range


class Ekf(ib.Method):
    """Loosely coupled closed-loop error-state EKF: 15 states, GNSS position updates.

    The subclass ``ekf-sf`` adds the sensor-calibration states the grade's datasheet defines.

    Parameters
    ----------
    cov_rate_hz, gnss_sigma_floor_m : float
    accel_bias_rw, gyro_bias_rw : float or None
        The filter engine's (insbench.filters.ekf.ErrorStateEkf): the rate of the transition
        matrix, Hz (10), the fix sigma's floor, m (0.1), and the bias random walks,
        m/s^2/sqrt(s) and rad/s/sqrt(s) (None: from the grade).
    """

    name = "ekf"
    scale_factors = False

    def __init__(
        self, cov_rate_hz=10.0, gnss_sigma_floor_m=0.1, accel_bias_rw=None, gyro_bias_rw=None
    ):
        self.cov_rate_hz = require_positive("cov_rate_hz", cov_rate_hz)
        self.gnss_sigma_floor_m = require_positive("gnss_sigma_floor_m", gnss_sigma_floor_m)
        for key, value in (("accel_bias_rw", accel_bias_rw), ("gyro_bias_rw", gyro_bias_rw)):
            if value is not None:
                require_range(key, value, 0.0, np.inf)
        self.accel_bias_rw = accel_bias_rw
        self.gyro_bias_rw = gyro_bias_rw

    def filter(self):
        """The filter engine with this method's settings."""
        return ErrorStateEkf(
            self.name,
            self.cov_rate_hz,
            self.gnss_sigma_floor_m,
            self.accel_bias_rw,
            self.gyro_bias_rw,
            self.scale_factors,
        )

    def measurements(self, episode, last):
        """The filter's pseudo-measurements over the first ``last`` IMU samples of a run
        (none for ekf; a motion constraint and a zero-velocity update in ekf-nhc)."""
        return ()

    def predict(self, test):
        """Run the filter from the initial state over test.imu, aided by test.fixes (none
        inside the scored span or an outage: there it coasts).

        Returns
        -------
        Estimate
            ENU positions at test.t and their 3x3 covariance (local-level frame, m^2); info
            holds the last bias (and scale-factor) estimates with their sigmas and the NIS.
        """
        return estimate(self.filter().run(test, test.t, self.measurements), test)


class EkfScaleFactor(Ekf):
    """``ekf`` plus the sensor-calibration states of the datasheet: accelerometer and gyro
    scale factors (21 states) and, where the grade defines a misalignment, the six
    off-diagonal elements of each triad's misalignment matrix (33 states)."""

    name = "ekf-sf"
    scale_factors = True
