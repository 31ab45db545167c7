"""oracle: the inertial floor, of correctors that use the IMU alone.

It restarts the INS from the true state at the start of the scored span (paper protocol) or of
each outage (outage protocol) and removes from the IMU every error known at that instant: the
drawn bias, scale factor and misalignment, the bias drift as predicted from its realised state
there, and, where a scenario turns them on, the deterministic unmodelled terms (temperature
coefficients at the reported temperature, g-sensitivity, scale-factor nonlinearity). Only what
no one could know then (white noise, the drift's later innovations, and the unmodelled
vibration, which is motion the sensor felt: it leaves it as it leaves the white noise) drives
its error. It reads privileged information by design, so it is a reference row, never
ranked. A method under it on a span without aiding uses a motion prior or information beyond
the IMU (holding the last fix is such a prior): a fact to read, not an accusation.
"""

import insbench as ib
from insbench.filters.coasting import coast


class Oracle(ib.Method):
    """Free INS from the true state at the start of the scored span, or of each outage, on IMU
    data with every error known at that instant removed (``ib.compensate``)."""

    name = "oracle"
    reference = True
    role = "reference"

    def predict(self, test):
        if test.privileged is None:
            raise ib.InputError("oracle: needs the privileged block (a reference method)")
        errors = test.privileged.imu_errors
        if errors is None:
            raise ib.NotApplicable("oracle: the errors of a recorded IMU are unknown")
        if test.outages is not None:
            states = test.privileged.outage_states

            def known(j, imu):
                return ib.compensate(imu, errors, t_known=states[j].t)

            return ib.Estimate(enu=coast(test, states, known))
        start = test.privileged.true_state
        imu = ib.compensate(test.imu.span(start.t), errors, t_known=start.t)
        nav = ib.mechanize(imu, start, test.origin_lla)
        return ib.Estimate(enu=nav.at(test.t).enu)
