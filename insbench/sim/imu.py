"""IMU data and the error model of the seed paper's eqs. (5)-(6).

``ideal_imu`` gives the error-free measurements of a trajectory; ``corrupt`` applies

    measured = (I + diag(SF) + M) true + b + b_GM(t) + b_RW(t) + eta,    eta ~ N(0, (N sqrt(f))^2)

per sensor triad, where SF and b are the paper's scale factor and bias, eta the white noise of
density N at sample rate f, M the misalignment, b_GM the Gauss-Markov bias instability, b_RW
the random-walk bias, and the output is quantized. The magnitudes come from a grade
(insbench.sim.grades); by default every term the grade's datasheet defines is simulated.
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.signal import lfilter

from ..nav.strapdown import inverse_kernel
from ..validation import read_only, require_array, require_positive
from .grades import check_terms, get_grade
from .seeding import rng


@dataclass(frozen=True)
class BiasDrift:
    """The realised time-varying bias of one triad at the sample times t (N,): its
    Gauss-Markov part (N, 3) of correlation time tau_s and its random-walk part (N, 3)."""

    t: np.ndarray
    gauss_markov: np.ndarray
    random_walk: np.ndarray
    tau_s: float

    def known_at(self, t, t_known):
        """The drift at times t (M,) as known at t_known: realised up to t_known, then the
        minimum-variance prediction from its state there (the Gauss-Markov part decays as
        exp(-(t - t_known) / tau_s), the random walk holds)."""
        k = np.searchsorted(self.t, t)
        k0 = max(int(np.searchsorted(self.t, t_known, side="right")) - 1, 0)
        ahead = np.asarray(t) > self.t[k0]
        decay = np.exp(-np.clip(np.asarray(t) - self.t[k0], 0.0, None) / self.tau_s)[:, None]
        predicted = self.gauss_markov[k0] * decay + self.random_walk[k0]
        realised = (
            self.gauss_markov[np.minimum(k, len(self.t) - 1)]
            + self.random_walk[np.minimum(k, len(self.t) - 1)]
        )
        return np.where(ahead[:, None], predicted, realised)


@dataclass(frozen=True)
class ImuErrors:
    """The errors drawn for one IMU (SI units; zero where a term is off): the constants and,
    where a bias-instability or rate-random-walk term is on, the realised bias drift."""

    grade: str
    terms: tuple
    gyro_scale_factor: np.ndarray  # (3,) fraction
    accel_scale_factor: np.ndarray  # (3,) fraction
    gyro_bias: np.ndarray  # (3,) rad/s
    accel_bias: np.ndarray  # (3,) m/s^2
    gyro_misalignment: np.ndarray  # (3, 3) rad, zero diagonal
    accel_misalignment: np.ndarray  # (3, 3) rad, zero diagonal
    gyro_drift: BiasDrift | None = None  # rad/s
    accel_drift: BiasDrift | None = None  # m/s^2


@dataclass(frozen=True)
class ImuData:
    """IMU samples in body axes.

    Sample k is the mean over (t[k] - 1/rate_hz, t[k]]: ``gyro`` the angular rate omega_ib^b,
    rad/s, ``accel`` the specific force f^b, m/s^2. ``errors`` holds the constants ``corrupt``
    drew (None for ideal data).
    """

    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    rate_hz: float
    errors: ImuErrors | None = field(default=None, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "rate_hz", require_positive("rate_hz", self.rate_hz))
        t = read_only(require_array("ImuData.t", self.t, (None,)))
        object.__setattr__(self, "t", t)
        for name in ("gyro", "accel"):
            arr = require_array(f"ImuData.{name}", getattr(self, name), (len(t), 3))
            object.__setattr__(self, name, read_only(arr))

    def __len__(self):
        return len(self.t)

    def span(self, t_start, t_end=np.inf):
        """The samples of the intervals inside (t_start, t_end], with the same errors."""
        dt = 1.0 / self.rate_hz
        keep = (self.t - dt >= t_start - 1e-9 * dt) & (self.t <= t_end + 1e-9 * dt)
        return replace(self, t=self.t[keep], gyro=self.gyro[keep], accel=self.accel[keep])


def ideal_imu(traj):
    """Error-free IMU of a trajectory: the exact discrete inverse of ``mechanize``.

    Returns
    -------
    ImuData
        len(traj) - 1 samples, one per interval, at times traj.t[1:].
    """
    gyro, accel = inverse_kernel(traj.lla, traj.vel_enu, traj.quat_nb, 1.0 / traj.rate_hz)
    return ImuData(traj.t[1:], gyro, accel, traj.rate_hz)


def _signed(gen, magnitude):
    """Per-axis constants of the table's magnitude with a random sign each."""
    return magnitude * gen.choice([-1.0, 1.0], size=3)


def _misalignment(gen, sigma):
    m = gen.normal(0.0, sigma, size=(3, 3))
    np.fill_diagonal(m, 0.0)
    return m


def _gauss_markov(gen, n, spec, dt):
    """First-order Gauss-Markov bias, stationary from the first sample (3 axes)."""
    phi = np.exp(-dt / spec.bias_corr_time_s)
    drive = gen.normal(0.0, spec.bias_instability * np.sqrt(1.0 - phi * phi), size=(n, 3))
    drive[0] = gen.normal(0.0, spec.bias_instability, size=3)
    return lfilter([1.0], [1.0, -phi], drive, axis=0)


def _triad(t, true, spec, sf, bias, mis, terms, gen, dt):
    """Measured samples of one triad and its realised bias drift (None without drift terms)."""
    n = len(true)
    out = true @ (np.eye(3) + np.diag(sf) + mis).T + bias
    if "noise" in terms:
        out += gen.normal(0.0, spec.noise_density / np.sqrt(dt), size=(n, 3))
    drift = None
    if {"bias_instability", "rate_random_walk"} & set(terms):
        gm = rw = np.zeros((n, 3))
        if "bias_instability" in terms:
            gm = _gauss_markov(gen, n, spec, dt)
        if "rate_random_walk" in terms:
            rw = np.cumsum(gen.normal(0.0, spec.random_walk * np.sqrt(dt), size=(n, 3)), axis=0)
        out += gm + rw
        drift = BiasDrift(read_only(t), read_only(gm), read_only(rw), spec.bias_corr_time_s)
    if "quantization" in terms:
        out = np.round(out / spec.quantization) * spec.quantization
    return out, drift


def corrupt(imu, grade="paper", seed=0, terms=None):
    """Apply a grade's sensor errors, eqs. (5)-(6), to ideal IMU data.

    Parameters
    ----------
    imu : ImuData
        Error-free samples (``ideal_imu``).
    grade : str or Grade
        'paper' (Table 3), 'consumer', 'industrial', 'tactical', or a custom Grade.
    seed : int
        Root seed: constants from its 'imu_errors' stream, noise from 'imu_noise'.
    terms : sequence of str, optional
        Error terms to apply, of 'scale_factor', 'bias', 'noise' (the paper's) and
        'bias_instability', 'rate_random_walk', 'misalignment', 'quantization'; default every
        term the grade defines (``Grade.terms``).

    Returns
    -------
    ImuData
        Measured samples; ``.errors`` holds the drawn constants and bias drift.
    """
    g = get_grade(grade)
    terms = check_terms(g, terms)
    consts = rng(seed, "imu_errors")
    # Draw every constant whatever the terms, so turning a term on leaves the others unchanged.
    gyro_sf, accel_sf = _signed(consts, g.gyro.scale_factor), _signed(consts, g.accel.scale_factor)
    gyro_b, accel_b = _signed(consts, g.gyro.bias), _signed(consts, g.accel.bias)
    gyro_m, accel_m = (
        _misalignment(consts, g.gyro.misalignment),
        _misalignment(consts, g.accel.misalignment),
    )
    on = {t: 1.0 if t in terms else 0.0 for t in ("scale_factor", "bias", "misalignment")}
    errors = ImuErrors(
        g.name,
        terms,
        gyro_sf * on["scale_factor"],
        accel_sf * on["scale_factor"],
        gyro_b * on["bias"],
        accel_b * on["bias"],
        gyro_m * on["misalignment"],
        accel_m * on["misalignment"],
    )
    noise = rng(seed, "imu_noise")
    dt = 1.0 / imu.rate_hz
    gyro, gyro_drift = _triad(
        imu.t, imu.gyro, g.gyro, errors.gyro_scale_factor, errors.gyro_bias,
        errors.gyro_misalignment, terms, noise, dt,
    )  # fmt: skip
    accel, accel_drift = _triad(
        imu.t, imu.accel, g.accel, errors.accel_scale_factor, errors.accel_bias,
        errors.accel_misalignment, terms, noise, dt,
    )  # fmt: skip
    errors = replace(errors, gyro_drift=gyro_drift, accel_drift=accel_drift)
    return ImuData(imu.t, gyro, accel, imu.rate_hz, errors)


def compensate(meas, errors, t_known=None):
    """Remove the errors known at time t_known from measured samples.

    Inverts ``(I + diag(SF) + M) true + b`` for the constants. With ``t_known``, the bias drift
    (bias instability, rate random walk) is removed as it is known at that instant: realised
    up to t_known, predicted from its state there afterwards (``BiasDrift.known_at``). What is
    left is what no one could know at t_known: the white noise, the drift's innovations after
    t_known, the quantization.
    """

    def undo(x, sf, b, m, drift):
        if drift is not None and t_known is not None:
            x = x - drift.known_at(meas.t, t_known)
        return np.linalg.solve(np.eye(3) + np.diag(sf) + m, (x - b).T).T

    return replace(
        meas,
        gyro=undo(meas.gyro, errors.gyro_scale_factor, errors.gyro_bias,
                  errors.gyro_misalignment, errors.gyro_drift),
        accel=undo(meas.accel, errors.accel_scale_factor, errors.accel_bias,
                   errors.accel_misalignment, errors.accel_drift),
        errors=None,
    )  # fmt: skip
