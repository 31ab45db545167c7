"""raw-ins: the INS without sensor-error correction, the number every corrector must improve on.

Paper protocol: the free INS from the episode's initial state at t = 0 (the true one in the
paper's ideal simulation). Outage protocol ("pure INS",
the literature's bar): at each outage start the INS takes the aided navigation state of the
``ekf`` and then mechanizes the raw IMU, with no sensor-error estimate applied, as the
bridging papers' "INS only" re-initialised from the integrated solution. (With the filter's
sensor estimates applied it would be ``ekf`` coasting itself.)
"""

import insbench as ib
from insbench.filters.coasting import aided_states, coast


class RawIns(ib.Method):
    """The free INS at the test epochs (paper), or pure INS through each outage (outage)."""

    name = "raw-ins"

    def predict(self, test):
        if test.outages is None:
            return ib.Estimate(enu=test.ins.enu[test.ins_index])
        return ib.Estimate(enu=coast(test, aided_states(test), lambda j, imu: imu))
