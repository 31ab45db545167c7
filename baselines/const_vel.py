"""const-vel: through each outage, hold the aided velocity at its start. The simplest motion
prior: what a learned corrector must beat before it can claim to have learned the motion."""

import numpy as np

import insbench as ib
from insbench.filters.coasting import aided_states


class ConstVel(ib.Method):
    """The ``ekf``'s position and velocity at each outage start, then straight on at that
    velocity in the local-level frame of the start."""

    name = "const-vel"
    protocols = ("outage",)

    def predict(self, test):
        enu = np.empty((len(test.t), 3))
        which = test.outage_index
        for j, state in enumerate(aided_states(test)):
            sel = which == j
            step = (test.t[sel] - state.t)[:, None] * state.vel_enu
            enu[sel] = ib.lla_to_enu(ib.enu_to_lla(step, state.lla), test.origin_lla)
        return ib.Estimate(enu=enu)
