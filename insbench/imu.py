"""IMU data, sensor grades and the error model of the seed paper's eqs. (5)-(6).

``ideal_imu`` gives the error-free measurements of a trajectory; ``corrupt`` applies

    measured = (I + diag(SF) + M) true + b + b_GM(t) + b_RW(t) + eta,    eta ~ N(0, (N sqrt(f))^2)

per sensor triad, where SF and b are the paper's scale factor and bias, eta the white noise of
density N at sample rate f, and the misalignment M, Gauss-Markov bias instability b_GM,
random-walk bias b_RW and output quantization are opt-in terms. Datasheet units (deg/h,
ug, deg/s/rtHz, %) are converted to SI in ``_grade`` and nowhere else.
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.signal import lfilter

from .seeding import rng
from .strapdown import inverse_kernel
from .validation import InputError, read_only, require_array, require_choice, require_positive

G0 = 9.80665  # standard gravity, m/s^2: the "g" of datasheet micro-g
DEG = np.pi / 180.0
HOUR = 3600.0

PAPER_TERMS = ("scale_factor", "bias", "noise")
EXTRA_TERMS = ("bias_instability", "rate_random_walk", "misalignment", "quantization")
TERMS = PAPER_TERMS + EXTRA_TERMS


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


@dataclass(frozen=True)
class SensorSpec:
    """Error magnitudes of one sensor triad, SI units (rad/s for gyros, m/s^2 for accels)."""

    scale_factor: float  # fraction
    bias: float
    noise_density: float  # per sqrt(Hz)
    bias_instability: float = 0.0  # Gauss-Markov standard deviation
    bias_corr_time_s: float = 100.0
    random_walk: float = 0.0  # bias random walk, per sqrt(s)
    misalignment: float = 0.0  # rad, standard deviation of each off-diagonal term
    quantization: float = 0.0  # output resolution


@dataclass(frozen=True)
class Grade:
    """A sensor grade: both triads, the datasheet output rate and the warm-up time.

    The densities are rate-independent, so data at any other IMU rate are simulated too
    (white-noise sigma = density * sqrt(rate))."""

    name: str
    gyro: SensorSpec
    accel: SensorSpec
    rate_hz: float
    warmup_s: float
    source: str


def _grade(
    name,
    source,
    *,
    gyro_sf_pct,
    gyro_bias_deg_h,
    gyro_noise_deg_s_rthz,
    accel_sf_pct,
    accel_bias_ug,
    accel_noise_ug_rthz,
    gyro_bi_deg_h=0.0,
    gyro_rrw_deg_h_rth=0.0,
    accel_bi_ug=0.0,
    accel_rw_ug_rth=0.0,
    bias_corr_time_s=100.0,
    misalignment_mrad=0.0,
    gyro_lsb_deg_s=0.0,
    accel_lsb_mg=0.0,
    rate_hz=100.0,
    warmup_s=5.0,
):
    """A Grade from datasheet units; the one place they are converted to SI."""
    ug = 1e-6 * G0
    gyro = SensorSpec(
        scale_factor=gyro_sf_pct / 100.0,
        bias=gyro_bias_deg_h * DEG / HOUR,
        noise_density=gyro_noise_deg_s_rthz * DEG,
        bias_instability=gyro_bi_deg_h * DEG / HOUR,
        bias_corr_time_s=bias_corr_time_s,
        random_walk=gyro_rrw_deg_h_rth * DEG / HOUR / np.sqrt(HOUR),
        misalignment=misalignment_mrad * 1e-3,
        quantization=gyro_lsb_deg_s * DEG,
    )
    accel = SensorSpec(
        scale_factor=accel_sf_pct / 100.0,
        bias=accel_bias_ug * ug,
        noise_density=accel_noise_ug_rthz * ug,
        bias_instability=accel_bi_ug * ug,
        bias_corr_time_s=bias_corr_time_s,
        random_walk=accel_rw_ug_rth * ug / np.sqrt(HOUR),
        misalignment=misalignment_mrad * 1e-3,
        quantization=accel_lsb_mg * 1e-3 * G0,
    )
    return Grade(name, gyro, accel, rate_hz, warmup_s, source)


# Sources and the reasoning behind each value: docs/conventions.md, "Sensor grades".
GRADES = {
    "paper": _grade(
        "paper",
        "Seed paper, Table 3, simulated IMU column",
        gyro_sf_pct=5.0,
        gyro_bias_deg_h=100.0,
        gyro_noise_deg_s_rthz=0.1,
        accel_sf_pct=1.0,
        accel_bias_ug=1000.0,
        accel_noise_ug_rthz=500.0,
    ),
    "consumer": _grade(
        "consumer",
        "Consumer MEMS (phone/wearable class, e.g. TDK ICM-42688, Bosch BMI088 datasheets)",
        gyro_sf_pct=1.0,
        gyro_bias_deg_h=500.0,
        gyro_noise_deg_s_rthz=0.01,
        accel_sf_pct=0.5,
        accel_bias_ug=10000.0,
        accel_noise_ug_rthz=150.0,
        gyro_bi_deg_h=20.0,
        gyro_rrw_deg_h_rth=30.0,
        accel_bi_ug=100.0,
        accel_rw_ug_rth=300.0,
        bias_corr_time_s=100.0,
        misalignment_mrad=5.0,
        gyro_lsb_deg_s=0.061,
        accel_lsb_mg=0.244,
    ),
    "industrial": _grade(
        "industrial",
        "Industrial MEMS (e.g. Analog Devices ADIS16465 class datasheets)",
        gyro_sf_pct=0.1,
        gyro_bias_deg_h=10.0,
        gyro_noise_deg_s_rthz=0.0025,
        accel_sf_pct=0.1,
        accel_bias_ug=500.0,
        accel_noise_ug_rthz=50.0,
        gyro_bi_deg_h=2.0,
        gyro_rrw_deg_h_rth=3.0,
        accel_bi_ug=10.0,
        accel_rw_ug_rth=30.0,
        bias_corr_time_s=300.0,
        misalignment_mrad=1.0,
        gyro_lsb_deg_s=1e-4,
        accel_lsb_mg=0.01,
    ),
    "tactical": _grade(
        "tactical",
        "Tactical IMU (e.g. Honeywell HG1700 class; Groves 2013, sec. 4.4)",
        gyro_sf_pct=0.015,
        gyro_bias_deg_h=1.0,
        gyro_noise_deg_s_rthz=0.002,
        accel_sf_pct=0.03,
        accel_bias_ug=100.0,
        accel_noise_ug_rthz=30.0,
        gyro_bi_deg_h=0.2,
        gyro_rrw_deg_h_rth=0.3,
        accel_bi_ug=5.0,
        accel_rw_ug_rth=3.0,
        bias_corr_time_s=600.0,
        misalignment_mrad=0.2,
        gyro_lsb_deg_s=1e-5,
        accel_lsb_mg=0.001,
    ),
}


def get_grade(grade):
    """A Grade from its name, or the Grade itself."""
    if isinstance(grade, Grade):
        return grade
    return GRADES[require_choice("grade", grade, tuple(GRADES))]


def check_terms(grade, terms):
    """The error terms as a tuple, if each is known and the grade gives it a magnitude."""
    terms = tuple(terms)
    for term in terms:
        require_choice("terms", term, TERMS)
    for term in set(terms) & set(EXTRA_TERMS):
        field_name = {"rate_random_walk": "random_walk"}.get(term, term)
        if getattr(grade.gyro, field_name) == 0.0 and getattr(grade.accel, field_name) == 0.0:
            raise InputError(
                f"terms = {term!r}: grade {grade.name!r} defines no {term}; its source: "
                f"{grade.source}"
            )
    return terms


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


def allan_deviation(x, rate_hz, taus):
    """Overlapping Allan deviation of rate samples x (N,) or (N, k) at averaging times taus, s.

    IEEE Std 952-1997, annex C: sigma^2(tau) = < (theta[k+2m] - 2 theta[k+m] + theta[k])^2 >
    / (2 tau^2), with theta the integral of x and m = tau * rate.
    """
    x = np.asarray(x, dtype=float)
    theta = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)]) / rate_hz
    out = []
    for tau in np.atleast_1d(taus):
        m = int(round(tau * rate_hz))
        if m < 1 or 2 * m >= len(theta):
            raise InputError(f"taus: tau = {tau} s needs 1 <= tau*rate and 2 tau < record length")
        d = theta[2 * m :] - 2.0 * theta[m:-m] + theta[: -2 * m]
        out.append(np.sqrt(np.mean(d**2, axis=0) / (2.0 * (m / rate_hz) ** 2)))
    return np.array(out)
