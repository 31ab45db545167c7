"""The coasting of an outage: the aided state at each outage start, an INS coasting through
each outage from a given state, and the ``ekf`` aided outside outages and coasting through
them (what the outage protocol's baselines and the -coast rows share)."""

import numpy as np

from insbench.nav.solution import NavState

from .ekf import ErrorStateEkf


def aided_states(test):
    """The ``ekf``'s navigation state at each outage start (after the fix there), as NavStates."""
    starts = test.outages[:, 0]
    out = ErrorStateEkf().run(test, starts)
    return [NavState(t, out.lla[j], out.vel_enu[j], out.quat_nb[j]) for j, t in enumerate(starts)]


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
    from insbench.nav import mechanize

    enu = np.empty((len(test.t), 3))
    which = test.outage_index
    for j, (start, end) in enumerate(test.outages):
        sel = which == j
        imu = imu_of(j, test.imu.span(start, end))
        enu[sel] = mechanize(imu, states[j], test.origin_lla).at(test.t[sel]).enu
    return enu


def coasting(episode, outages):
    """The ``ekf`` aided outside ``outages`` and coasting through them, at the rows: each
    outage's start, then its epochs of episode.t, outage after outage.

    Returns
    -------
    enu, vel : (R, 3)
        ENU positions, m, and velocities, m/s, at the rows.
    rows : (R,) s
    first : list of int
        The row where each outage's rows begin, and R.
    epochs : (R - n,) int
        The rows that are outage epochs (every row but the starts), in order.
    """
    from insbench.nav import lla_to_enu

    rows, first = [], [0]
    for start, end in outages:
        inside = episode.t[(episode.t > start + 1e-9) & (episode.t <= end + 1e-9)]
        rows += [start, *inside]
        first.append(len(rows))
    out = ErrorStateEkf().run(episode, np.asarray(rows))
    epochs = np.delete(np.arange(len(rows)), first[:-1])
    return lla_to_enu(out.lla, episode.origin_lla), out.vel_enu, np.asarray(rows), first, epochs
