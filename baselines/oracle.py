"""oracle: the noise-only floor of a corrector with no aiding and no motion prior.

It restarts the INS from the true state at the first scored epoch and removes the drawn
bias, scale factor and misalignment from the IMU, so only the random sensor errors drive its
drift. It reads privileged information by design, so it is a reference row, never ranked; a
method that beats it on a span without aiding has used information it should not have.
"""

import insbench as ib


class Oracle(ib.Method):
    """Free INS from the true state at test.t[0] on error-compensated IMU data."""

    name = "oracle"
    reference = True

    def predict(self, test):
        if test.privileged is None:
            raise ib.InputError("oracle: needs the privileged block (a reference method)")
        start = test.privileged.true_state
        imu = ib.compensate(test.imu.span(start.t), test.privileged.imu_errors)
        nav = ib.mechanize(imu, start, test.origin_lla)
        return ib.Estimate(enu=nav.at(test.t).enu)
