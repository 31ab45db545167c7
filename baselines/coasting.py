"""What the outage protocol's baselines share: the aided state at each outage start and an INS
coasting through each outage from a given state."""

import numpy as np

import insbench as ib

from .ekf import Ekf


def aided_states(test):
    """The ``ekf``'s navigation state at each outage start (after the fix there), as NavStates."""
    starts = test.outages[:, 0]
    out = Ekf().run_filter(test, starts)
    return [
        ib.NavState(t, out.lla[j], out.vel_enu[j], out.quat_nb[j]) for j, t in enumerate(starts)
    ]


def coast(test, states, imu_of):
    """ENU positions (M, 3) at test.t of an INS restarted at each outage start.

    Parameters
    ----------
    test : Episode
        An outage-protocol test episode.
    states : sequence of NavState
        The state each outage's INS starts from, at its start time.
    imu_of : callable
        imu_of(j, imu) -> the IMU samples mechanized through outage j, from its span imu.
    """
    enu = np.empty((len(test.t), 3))
    which = test.outage_index
    for j, (start, end) in enumerate(test.outages):
        sel = which == j
        imu = imu_of(j, test.imu.span(start, end))
        enu[sel] = ib.mechanize(imu, states[j], test.origin_lla).at(test.t[sel]).enu
    return enu
