"""IMU data and the error model of the seed paper's eqs. (5)-(6).

``ideal_imu`` gives the error-free measurements of a trajectory; ``corrupt`` applies

    measured = (I + diag(SF) + M) true + b + b_GM(t) + b_RW(t) + eta,    eta ~ N(0, (N sqrt(f))^2)

per sensor triad, where SF and b are the paper's scale factor and bias, eta the white noise of
density N at sample rate f, and the misalignment M, Gauss-Markov bias instability b_GM,
random-walk bias b_RW and output quantization are opt-in terms. The magnitudes come from a
grade (insbench.sim.grades).
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.signal import lfilter

from ..nav.strapdown import inverse_kernel
from ..validation import read_only, require_array, require_positive
from .grades import PAPER_TERMS, check_terms, get_grade
from .seeding import rng


@dataclass(frozen=True)
class ImuErrors:
    """The error constants drawn for one IMU (SI units; zero where a term is off)."""

    grade: str
    terms: tuple
    gyro_scale_factor: np.ndarray  # (3,) fraction
    accel_scale_factor: np.ndarray  # (3,) fraction
    gyro_bias: np.ndarray  # (3,) rad/s
    accel_bias: np.ndarray  # (3,) m/s^2
    gyro_misalignment: np.ndarray  # (3, 3) rad, zero diagonal
    accel_misalignment: np.ndarray  # (3, 3) rad, zero diagonal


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


def _triad(true, spec, sf, bias, mis, terms, gen, dt):
    n = len(true)
    out = true @ (np.eye(3) + np.diag(sf) + mis).T + bias
    if "noise" in terms:
        out += gen.normal(0.0, spec.noise_density / np.sqrt(dt), size=(n, 3))
    if "bias_instability" in terms:
        out += _gauss_markov(gen, n, spec, dt)
    if "rate_random_walk" in terms:
        out += np.cumsum(gen.normal(0.0, spec.random_walk * np.sqrt(dt), size=(n, 3)), axis=0)
    if "quantization" in terms:
        out = np.round(out / spec.quantization) * spec.quantization
    return out


def corrupt(imu, grade="paper", seed=0, terms=PAPER_TERMS):
    """Apply a grade's sensor errors, eqs. (5)-(6), to ideal IMU data.

    Parameters
    ----------
    imu : ImuData
        Error-free samples (``ideal_imu``).
    grade : str or Grade
        'paper' (Table 3), 'consumer', 'industrial', 'tactical', or a custom Grade.
    seed : int
        Root seed: constants from its 'imu_errors' stream, noise from 'imu_noise'.
    terms : sequence of str
        Error terms to apply; the default is the paper's scale factor, bias and white noise.
        Opt-in: 'bias_instability', 'rate_random_walk', 'misalignment', 'quantization'.

    Returns
    -------
    ImuData
        Measured samples; ``.errors`` holds the drawn constants.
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
    gyro = _triad(
        imu.gyro, g.gyro, errors.gyro_scale_factor, errors.gyro_bias,
        errors.gyro_misalignment, terms, noise, dt,
    )  # fmt: skip
    accel = _triad(
        imu.accel, g.accel, errors.accel_scale_factor, errors.accel_bias,
        errors.accel_misalignment, terms, noise, dt,
    )  # fmt: skip
    return ImuData(imu.t, gyro, accel, imu.rate_hz, errors)


def compensate(meas, errors):
    """Remove the constant errors (bias, scale factor, misalignment) from measured samples.

    Inverts ``(I + diag(SF) + M) true + b``; what is left is the random part of the errors.
    """

    def undo(x, sf, b, m):
        return np.linalg.solve(np.eye(3) + np.diag(sf) + m, (x - b).T).T

    return replace(
        meas,
        gyro=undo(meas.gyro, errors.gyro_scale_factor, errors.gyro_bias, errors.gyro_misalignment),
        accel=undo(
            meas.accel, errors.accel_scale_factor, errors.accel_bias, errors.accel_misalignment
        ),
        errors=None,
    )
