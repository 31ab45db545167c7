"""A log's standstill segments and the IMU error description an Allan fit of them gives.

A log without a datasheet of its own sensor (run.toml ``imu_errors``, docs/data.md) can still
describe it: where the IMU stands still, its output is its noise and bias drift alone.
``standstill_segments`` finds those spans from the data, ``describe_standstill`` fits the
white-noise density and the bias instability per axis to them (``insbench.sim.allan.
fit_allan``, IEEE Std 952-1997, annex C) and states where the numbers came from.

Rest is told by the reference where the log has one (its speed and its attitude's turning
near zero, over ``WINDOW_S``), by the IMU alone otherwise (each triad's spread over
``WINDOW_S`` no larger than its own sample-to-sample noise: the window holds no motion, only
noise). The IMU alone cannot tell rest from motion at a constant rate and specific force
(a turntable, a smooth cruise): a window also needs a mean rate under ``MAX_REST_RATE_RADPS``
and a specific force within ``REST_FORCE_TOL`` of g.
"""

import numpy as np

from ..sim.allan import MIN_PAIRS, fit_allan, pooled_allan_deviation
from ..validation import InputError
from .frames import rotation
from .native import STANDARD_GRAVITY, LogError

WINDOW_S = 1.0  # the span rest is judged over, s
MIN_STANDSTILL_S = 5.0  # the shortest segment kept, s (after the margins)
# Cut off each end of a segment found from the reference: the IMU rings for about a second
# after a hand-held board is put down (BROAD: gyro spread 0.5 deg/s against 0.1 at rest),
# which a reference at the board's markers does not see.
MARGIN_S = 1.0
# Reference at rest: under 2 cm/s (BROAD's 50 ms differences of 0.1 mm OptiTrack noise make
# 3 mm/s) and 0.5 deg/s of attitude turning over WINDOW_S (its angle noise, 0.03 deg, makes
# 0.03 deg/s; a hand holding a board still sways degrees per second).
REST_SPEED_MPS = 0.02
# The averaging times a real IMU's standstill and its twin's are compared at, s (those the
# standstill holds MIN_PAIRS disjoint pairs of averages for).
STANDSTILL_TAUS_S = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0)
REST_RATE_RADPS = np.deg2rad(0.5)
# IMU at rest: each axis's standard deviation over a window at most this times its white
# noise, std(first differences) / sqrt(2), which motion smooth at the sample rate leaves
# alone (1 for white noise; 0.55-1.0 on the shipped logs at rest, whose noise is partly
# coloured).
NOISE_RATIO = 2.0
# A mean rate above 0.1 rad/s (5.7 deg/s) is motion, not a MEMS gyro's turn-on bias (Katwijk's
# largest, 3.6 deg/s), and a specific force 5 % off g is acceleration.
MAX_REST_RATE_RADPS = 0.1
REST_FORCE_TOL = 0.05


def reference_at_rest(reference, t, window_s=WINDOW_S):
    """Whether the reference stands still about each time t.

    Parameters
    ----------
    reference : dict
        The log's reference table (``t`` s, ``vel_e``, ``vel_n``, ``vel_u`` m/s, ``qw..qz``
        body -> ENU).
    t : (N,) array
        Times, s on the log's time base.
    window_s : float
        The span, s, centred on each time, over which every reference sample must be still.

    Returns
    -------
    (N,) bool
        True where every reference sample within +-window_s/2 has a speed under
        ``REST_SPEED_MPS`` and an attitude turning under ``REST_RATE_RADPS`` (the rotation
        between the samples half a window either side, over their interval), and those
        samples span at least half the window (no gap in the reference there).
    """
    ref_t = reference["t"]
    half = 0.5 * window_s
    speed = np.linalg.norm(np.stack([reference[c] for c in ("vel_e", "vel_n", "vel_u")], 1), axis=1)
    quat = np.stack([reference[c] for c in ("qw", "qx", "qy", "qz")], axis=1)
    lo = np.searchsorted(ref_t, ref_t - half)
    hi = np.searchsorted(ref_t, ref_t + half, side="right") - 1
    span = ref_t[hi] - ref_t[lo]
    turned = (rotation(quat[lo]).inv() * rotation(quat[hi])).magnitude()
    still = (speed < REST_SPEED_MPS) & (turned < REST_RATE_RADPS * np.maximum(span, 1e-9))
    still &= span >= half
    moving = np.concatenate([[0], np.cumsum(~still)])
    a = np.searchsorted(ref_t, t - half)
    b = np.searchsorted(ref_t, t + half, side="right")
    covered = (b > a) & (ref_t[np.maximum(b - 1, 0)] - ref_t[np.minimum(a, len(ref_t) - 1)] >= half)
    return covered & (moving[b] == moving[a])


def imu_at_rest(t, gyro, accel, window_s=WINDOW_S):
    """Whether the IMU stands still, judged per window of ``window_s`` from its own samples.

    Parameters
    ----------
    t : (N,) array
        Sample times, s.
    gyro, accel : (N, 3) arrays
        Angular rate rad/s and specific force m/s^2, the IMU's axes.
    window_s : float
        Length of the consecutive windows judged, s.

    Returns
    -------
    (N,) bool
        True in windows where, on every axis of both triads, the standard deviation is at
        most ``NOISE_RATIO`` times the white noise the first differences show, the mean rate
        is under ``MAX_REST_RATE_RADPS`` and the mean specific force within
        ``REST_FORCE_TOL`` of g; samples after the last whole window are False.
    """
    n = max(int(round(window_s / np.median(np.diff(t)))), 4)
    m = len(t) // n
    quiet = np.ones(m, dtype=bool)
    for x in (gyro, accel):
        blocks = np.asarray(x)[: m * n].reshape(m, n, 3)
        white = np.diff(blocks, axis=1).std(axis=1) / np.sqrt(2.0)
        quiet &= np.all(blocks.std(axis=1) <= NOISE_RATIO * white, axis=1)
    rate = np.linalg.norm(np.asarray(gyro)[: m * n].reshape(m, n, 3).mean(axis=1), axis=1)
    force = np.linalg.norm(np.asarray(accel)[: m * n].reshape(m, n, 3).mean(axis=1), axis=1)
    quiet &= rate < MAX_REST_RATE_RADPS
    quiet &= np.abs(force - STANDARD_GRAVITY) < REST_FORCE_TOL * STANDARD_GRAVITY
    return np.concatenate([np.repeat(quiet, n), np.zeros(len(t) - m * n, dtype=bool)])


def standstill_segments(
    t, gyro, accel, reference=None, allowed=None, min_length_s=MIN_STANDSTILL_S
):
    """The IMU's standstill segments.

    Parameters
    ----------
    t : (N,) array
        IMU sample times, s.
    gyro, accel : (N, 3) arrays
        Angular rate rad/s and specific force m/s^2.
    reference : dict, optional
        The log's reference table: rest is told by it (``reference_at_rest``, each segment
        then shortened by ``MARGIN_S`` at both ends); without it, by the IMU
        (``imu_at_rest``).
    allowed : (N,) bool array, optional
        Where rest may be found at all (a dataset's own marking of its still phases).
    min_length_s : float
        Shortest segment kept, s.

    Returns
    -------
    (K, 2) int array
        ``[start, stop)`` sample indices of each segment, in time order; none crosses an IMU
        gap longer than 1.5 sample intervals.
    """
    t = np.asarray(t, dtype=float)
    if reference is None:
        still, margin = imu_at_rest(t, gyro, accel), 0.0
    else:
        still, margin = reference_at_rest(reference, t), MARGIN_S
    if allowed is not None:
        still &= np.asarray(allowed, dtype=bool)
    gap = np.diff(t) > 1.5 * np.median(np.diff(t))
    first = still & np.concatenate([[True], ~still[:-1] | gap])
    last = still & np.concatenate([~still[1:] | gap, [True]])
    out = []
    for a, b in zip(np.flatnonzero(first), np.flatnonzero(last), strict=True):
        a, b = np.searchsorted(t, [t[a] + margin, t[b] - margin], side="left")
        if b > a and t[b - 1] - t[a] >= min_length_s:
            out.append((a, b))
    return np.array(out, dtype=int).reshape(-1, 2)


def describe_standstill(t, gyro, accel, segments, found_by):
    """run.toml's ``imu_errors`` from an Allan fit of the standstill segments.

    Parameters
    ----------
    t : (N,) array
        IMU sample times, s (the fit takes their median rate).
    gyro, accel : (N, 3) arrays
        Angular rate rad/s and specific force m/s^2.
    segments : (K, 2) int array
        ``standstill_segments``.
    found_by : str
        How the segments were found, for the description's ``source``.

    Returns
    -------
    dict
        Per axis: ``gyro_noise_density`` rad/s/sqrt(Hz), ``accel_noise_density``
        m/s^2/sqrt(Hz), and, where the deviation's floor is resolved on every axis of a triad,
        its ``*_bias_instability`` and ``*_bias_corr_time_s``; ``source``. No turn-on bias:
        one power-on shows one draw of it, not its spread.

    Raises
    ------
    LogError
        If the standstill is too short to fit (``fit_allan``).
    """
    rate_hz = float(1.0 / np.median(np.diff(t)))
    total = float(sum(t[b - 1] - t[a] for a, b in segments))
    described, unresolved = {}, []
    for triad, x in (("gyro", gyro), ("accel", accel)):
        try:
            fit = fit_allan([x[a:b] for a, b in segments], rate_hz, f"{triad} standstill")
        except InputError as exc:
            raise LogError(str(exc)) from None
        described[f"{triad}_noise_density"] = [float(v) for v in fit["noise_density"]]
        if fit["bias_instability"] is None:
            unresolved.append(f"{triad} (still falling at tau = {fit['taus'][-1]:.3g} s)")
        else:
            described[f"{triad}_bias_instability"] = [float(v) for v in fit["bias_instability"]]
            described[f"{triad}_bias_corr_time_s"] = [float(v) for v in fit["bias_corr_time_s"]]
    source = (
        f"Allan fit of {len(segments)} standstill segments, {total:.1f} s ({found_by}): white "
        "noise on the -1/2 slope, bias instability the floor / 0.664 at its tau (IEEE Std 952 "
        "annex C); no turn-on bias (one power-on is one draw)"
    )
    if unresolved:
        source += "; bias instability not resolved for the " + ", ".join(unresolved)
    return described | {"source": source}


def standstill_allan(t, gyro, accel, reference):
    """The pooled Allan deviation per axis of an IMU's standstill, where its reference stands
    still: what a real log's sensor and its simulated twin (the same route, so the same rest)
    are set side by side by.

    Parameters
    ----------
    t : (N,) array
        IMU sample times, s.
    gyro, accel : (N, 3) arrays
        Angular rate rad/s and specific force m/s^2.
    reference : dict
        The reference at the IMU's times (``reference_at_rest``'s table).

    Returns
    -------
    dict or None
        {"seconds": the standstill's length, s, "taus_s": (T,), "gyro": (T, 3) rad/s,
        "accel": (T, 3) m/s^2}, as lists; None where no segment of MIN_STANDSTILL_S is still.
    """
    segments = standstill_segments(t, gyro, accel, reference=reference)
    if not len(segments):
        return None
    rate_hz = float(1.0 / np.median(np.diff(t)))
    lengths = np.array([b - a for a, b in segments])
    # Fixed averaging times, so that two standstills of other lengths compare tau by tau.
    taus = np.array(
        [
            tau
            for tau in STANDSTILL_TAUS_S
            if (m := round(tau * rate_hz)) >= 1 and np.sum(lengths // (2 * m)) >= MIN_PAIRS
        ]
    )
    if not len(taus):
        return None
    return {
        "seconds": float(sum(t[b - 1] - t[a] for a, b in segments)),
        "taus_s": taus.tolist(),
        **{
            triad: pooled_allan_deviation([x[a:b] for a, b in segments], rate_hz, taus)[0].tolist()
            for triad, x in (("gyro", gyro), ("accel", accel))
        },
    }
