"""Sensor grades: the datasheet error magnitudes of an IMU, converted to SI in one place.

A grade is what a user knows of an IMU: its datasheet (or the seed paper's Table 3). Datasheet
units (deg/h, ug, deg/s/rtHz, %) are converted to SI in ``_grade`` and nowhere else; the
error model (insbench.sim.imu) draws one unit's constants from these magnitudes.
"""

from dataclasses import dataclass, replace

import numpy as np

from ..validation import InputError, require_choice

G0 = 9.80665  # standard gravity, m/s^2: the "g" of datasheet micro-g
DEG = np.pi / 180.0
HOUR = 3600.0

PAPER_TERMS = ("scale_factor", "bias", "noise")
EXTRA_TERMS = ("bias_instability", "rate_random_walk", "misalignment", "quantization")
TERMS = PAPER_TERMS + EXTRA_TERMS
# The SensorSpec field that holds each term's magnitude.
TERM_FIELD = {
    "scale_factor": "scale_factor",
    "bias": "bias",
    "noise": "noise_density",
    "bias_instability": "bias_instability",
    "rate_random_walk": "random_walk",
    "misalignment": "misalignment",
    "quantization": "quantization",
}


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

    def defines(self, term):
        """True if the datasheet gives the term a magnitude (on either triad)."""
        field_name = TERM_FIELD[term]
        return getattr(self.gyro, field_name) != 0.0 or getattr(self.accel, field_name) != 0.0

    @property
    def terms(self):
        """Every error term the datasheet defines: what a unit of this grade is simulated with
        unless a suite switches terms off."""
        return tuple(term for term in TERMS if self.defines(term))

    def active(self, terms):
        """The grade as a filter knows it when only ``terms`` are simulated: the magnitudes of
        the other terms are zero (a user who switched a term off knows it is off)."""
        off = {TERM_FIELD[term]: 0.0 for term in TERMS if term not in terms}
        return replace(self, gyro=replace(self.gyro, **off), accel=replace(self.accel, **off))


def _grade(
    name,
    source,
    *,
    gyro_sf_pct,
    gyro_bias_deg_h,
    accel_sf_pct,
    accel_bias_ug,
    accel_noise_ug_rthz,
    gyro_noise_deg_s_rthz=None,
    gyro_arw_deg_rth=None,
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
    """A Grade from datasheet units; the one place they are converted to SI. The gyro noise is
    given either as a density, deg/s/sqrt(Hz), or as an angle random walk, deg/sqrt(h)
    (1 deg/sqrt(h) = 1/60 deg/s/sqrt(Hz))."""
    if (gyro_noise_deg_s_rthz is None) == (gyro_arw_deg_rth is None):
        raise ValueError(f"grade {name!r}: give exactly one of the gyro noise density and ARW")
    if gyro_arw_deg_rth is not None:
        gyro_noise_deg_s_rthz = gyro_arw_deg_rth / np.sqrt(HOUR)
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
    # Table 3 with its gyro noise "0.1 deg/s/rtHz" read as 0.1 deg/rt(h): the unit may be a typo
    # (6 deg/rt(h) is worse than a phone's gyro). A sensitivity row, not the paper's reading.
    "paper-hr": _grade(
        "paper-hr",
        "Seed paper, Table 3, gyro noise read as 0.1 deg/rt(h) instead of 0.1 deg/s/rtHz",
        gyro_sf_pct=5.0,
        gyro_bias_deg_h=100.0,
        gyro_arw_deg_rth=0.1,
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


def check_terms(grade, terms=None):
    """The error terms as a tuple, if each is known and the grade gives it a magnitude; None
    means every term the grade defines."""
    if terms is None:
        return grade.terms
    terms = tuple(terms)
    for term in terms:
        require_choice("terms", term, TERMS)
    for term in sorted(set(terms) & set(EXTRA_TERMS)):
        if not grade.defines(term):
            raise InputError(
                f"terms = {term!r}: grade {grade.name!r} defines no {term}; its source: "
                f"{grade.source}"
            )
    return terms
