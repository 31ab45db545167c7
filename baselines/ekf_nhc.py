"""ekf-nhc, ekf-nhc-fixed, ekf-nhc-air: the ``ekf`` with a road vehicle's motion constraints
(insbench.filters.constraint has the constraint, its tuning and the zero-velocity update).

``ekf-nhc-fixed`` is the non-holonomic constraint with a sigma set by hand (0.1 m/s), the
surveyed mounting taken as exact. ``ekf-nhc`` is tuned on the outage protocol's
cross-training runs, as the learned methods are trained on them, and never on the scored run:
the mounting's boresight error states, the constraint's sigma per axis inflated by its
residual's correlation, and a zero-velocity update where the IMU says the vehicle stands
still.

``ekf-nhc-air`` is ``ekf-nhc`` on an aircraft, the constraint on the IMU's body axes: a
diagnostic, never ranked. If the simulated aircraft still obeyed a constraint, this row shows
it.
"""

import numpy as np

import insbench as ib
from insbench.filters.constraint import (
    AxleConstraint,
    boresight_info,
    check_vehicle,
    fit_constraint,
    tuned_measurements,
)
from insbench.filters.ekf import estimate, samples_in
from insbench.validation import require_positive

from .ekf import Ekf


class EkfNhcFixed(Ekf):
    """``ekf`` plus the non-holonomic constraint with a hand-set sigma and the surveyed
    mounting taken as exact (the earlier ``ekf-nhc``, kept for continuity). On an aircraft it
    does not hold: the run is skipped.

    Parameters
    ----------
    nhc_rate_hz : float
        Rate of the constraint updates, Hz (at most the IMU rate).
    nhc_sigma_mps : float
        1-sigma of the lateral and vertical axle velocity the constraint allows, m/s.
    """

    name = "ekf-nhc-fixed"
    vehicles = ("ground",)
    applies = "the non-holonomic constraint holds for ground vehicles"

    def __init__(
        self,
        cov_rate_hz=10.0,
        gnss_sigma_floor_m=0.1,
        accel_bias_rw=None,
        gyro_bias_rw=None,
        nhc_rate_hz=10.0,
        nhc_sigma_mps=0.1,
    ):
        super().__init__(cov_rate_hz, gnss_sigma_floor_m, accel_bias_rw, gyro_bias_rw)
        self.nhc_rate_hz = require_positive("nhc_rate_hz", nhc_rate_hz)
        self.nhc_sigma_mps = require_positive("nhc_sigma_mps", nhc_sigma_mps)

    def measurements(self, episode, last):
        check_vehicle(self, episode.vehicle)
        stride = samples_in(1.0 / self.nhc_rate_hz, episode.imu.rate_hz)
        samples = np.arange(stride, last + 1, stride)
        return (AxleConstraint(samples, episode.imu.gyro, episode.mounting, self.nhc_sigma_mps),)


class EkfNhc(Ekf):
    """``ekf`` plus the non-holonomic constraint, the mounting's boresight error states and a
    zero-velocity update, tuned on the cross-training runs (``tune_constraint``); 17 states.

    Parameters
    ----------
    nhc_rate_hz : float
        Rate of the constraint updates (and of the stillness test), Hz (2: the correlation
        inflation makes the constraint's information per second independent of its rate, so
        a rate near 1 / correlation time costs a fifth of 10 Hz and loses nothing).
    zupt_window_s : float
        Window of the stillness detector, s (0.5).
    min_sigma_mps : float
        Floor of the fitted constraint sigma, m/s (0.05: the velocity accuracy of a
        survey-grade reference system, which real training references carry).
    """

    name = "ekf-nhc"
    protocols = ("outage",)
    learns = True
    vehicles = ("ground",)
    applies = "the non-holonomic constraint holds for ground vehicles"

    def __init__(
        self,
        cov_rate_hz=10.0,
        gnss_sigma_floor_m=0.1,
        accel_bias_rw=None,
        gyro_bias_rw=None,
        nhc_rate_hz=2.0,
        zupt_window_s=0.5,
        min_sigma_mps=0.05,
    ):
        super().__init__(cov_rate_hz, gnss_sigma_floor_m, accel_bias_rw, gyro_bias_rw)
        self.nhc_rate_hz = require_positive("nhc_rate_hz", nhc_rate_hz)
        self.zupt_window_s = require_positive("zupt_window_s", zupt_window_s)
        self.min_sigma_mps = require_positive("min_sigma_mps", min_sigma_mps)

    def fit(self, train):
        """Tune the constraint on the training set (a tuple of Episodes with references)."""
        self.constraint_ = fit_constraint(self, train)
        return self

    def model_state(self):
        """The tuned settings, for the model store."""
        ib.check_fitted(self, "constraint_")
        return {"constraint": dict(self.constraint_)}

    def load_model_state(self, state):
        self.constraint_ = {k: float(v) for k, v in state["constraint"].items()}
        return self

    def measurements(self, episode, last):
        return tuned_measurements(self, episode, last)

    def predict(self, test):
        """The filter; info adds the tuned settings and the mounting's pitch and yaw error the
        filter estimated by the end (``boresight_deg``, the survey's rotation less the true)."""
        ib.check_fitted(self, "constraint_")
        out = self.filter().run(test, test.t, self.measurements)
        est = estimate(out, test)
        return ib.Estimate(est.enu, est.cov, {**est.info, **boresight_info(out, self.constraint_)})


class EkfNhcAir(EkfNhc):
    """``ekf-nhc`` on an aircraft: the constraint on the IMU's body axes, tuned on the
    aircraft's training runs. A diagnostic (never ranked): a filter that gains from it shows
    the simulated aircraft obeys a constraint a real one does not."""

    name = "ekf-nhc-air"
    role = "diagnostic"
    vehicles = ("air",)
    applies = "a diagnostic of the aircraft (ekf-nhc is the ground vehicles' row)"
