"""Scenarios and protocols: from a scenario spec and a seed to the episodes methods see.

Protocol ``paper`` (the seed paper's): one trajectory; free INS from the true initial state;
positions at ``position_rate_hz`` (1 Hz: 3000 epochs for 3000 s); the first
``train_fraction`` of the epochs train, the rest are scored (``split = 'temporal'``), or
every other epoch trains (``split = 'interleaved'``: the leaky reading, flagged). The GNSS
fixes of the training epochs are every method's aiding and training targets alike; with
``gnss_sigma_h_m = gnss_sigma_v_m = 0`` they are the paper's noise-free reference positions.
"""

from dataclasses import dataclass, fields, replace

import numpy as np

from ..nav.strapdown import NavSolution, mechanize
from ..sim.gnss import GnssFixes, make_fixes
from ..sim.grades import check_terms, get_grade
from ..sim.imu import ImuData, corrupt, ideal_imu
from ..sim.seeding import root_seed
from ..sim.trajectory import FAMILIES, Trajectory, make_trajectory
from ..validation import (
    InputError,
    require_choice,
    require_memory,
    require_positive,
    require_range,
    run_memory_bytes,
)
from .api import Episode, Privileged

PROTOCOLS = ("paper",)
SPLITS = ("temporal", "interleaved")


@dataclass(frozen=True)
class Scenario:
    """What a run simulates; every field has the seed paper's value as its default, and the
    sensor errors are every term the grade's datasheet defines (Table 3's, for the paper)."""

    protocol: str = "paper"
    family: str = "paper"
    grade: str = "paper"
    duration_s: float = 3000.0
    imu_rate_hz: float = 100.0
    position_rate_hz: float = 1.0
    train_fraction: float = 0.5
    split: str = "temporal"
    gnss_sigma_h_m: float = 1.5
    gnss_sigma_v_m: float = 3.0
    terms: tuple | None = None  # None: every term the grade defines

    def __post_init__(self):
        require_choice("protocol", self.protocol, PROTOCOLS)
        require_choice("family", self.family, tuple(FAMILIES))
        grade = get_grade(self.grade)
        require_choice("split", self.split, SPLITS)
        require_positive("duration_s", self.duration_s)
        require_positive("imu_rate_hz", self.imu_rate_hz)
        require_positive("position_rate_hz", self.position_rate_hz)
        require_range("train_fraction", self.train_fraction, 0.0, 1.0, closed=False)
        require_range("gnss_sigma_h_m", self.gnss_sigma_h_m, 0.0, 1e3)
        require_range("gnss_sigma_v_m", self.gnss_sigma_v_m, 0.0, 1e3)
        object.__setattr__(self, "terms", check_terms(grade, self.terms))
        require_memory(
            f"duration_s = {self.duration_s} at imu_rate_hz = {self.imu_rate_hz} "
            f"({self.n_samples:.3g} IMU samples)",
            run_memory_bytes(self.n_samples),
        )
        ratio = self.imu_rate_hz / self.position_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise InputError(
                f"position_rate_hz = {self.position_rate_hz}: must divide imu_rate_hz = "
                f"{self.imu_rate_hz} into a whole number of samples"
            )
        n = self.n_epochs
        n_train = len(self.split_indices()[0])
        if n < 4 or not 1 <= n_train < n:
            raise InputError(
                f"duration_s = {self.duration_s}: gives {n} position epochs at "
                f"{self.position_rate_hz} Hz, {n_train} of them training with train_fraction = "
                f"{self.train_fraction}; at least 4 epochs and one each side of the split needed"
            )

    def split_indices(self):
        """(train, scored) positions in the epoch list: the first round(train_fraction * K)
        epochs and the rest (temporal), or the even and the odd epochs (interleaved)."""
        n = self.n_epochs
        if self.split == "temporal":
            n_train = int(round(self.train_fraction * n))
            return np.arange(n_train), np.arange(n_train, n)
        return np.arange(0, n, 2), np.arange(1, n, 2)

    @property
    def n_samples(self):
        """IMU samples of a run (a float: it is checked against memory before it is used)."""
        return float(self.duration_s) * float(self.imu_rate_hz)

    @property
    def n_epochs(self):
        """Position epochs of a run: one per 1/position_rate_hz after the start."""
        return int(round(self.duration_s * self.imu_rate_hz)) // self.step

    @property
    def step(self):
        """IMU samples per position epoch."""
        return int(round(self.imu_rate_hz / self.position_rate_hz))

    @property
    def leaky(self):
        return self.split == "interleaved"

    def to_dict(self):
        """The fields as JSON-ready values (``terms`` as a list)."""
        return {f.name: getattr(self, f.name) for f in fields(self)} | {"terms": list(self.terms)}


@dataclass(frozen=True)
class Run:
    """One realised run (scenario x seed). Holds the truth; methods only get ``episodes``."""

    scenario: Scenario
    seed: int  # the run's label in the suite
    traj: Trajectory  # at the IMU rate
    meas: ImuData  # measured
    epochs: np.ndarray  # indices into traj of the position epochs
    train_idx: np.ndarray  # positions in epochs
    test_idx: np.ndarray
    fixes: GnssFixes  # at every epoch (only the training ones are ever handed out)
    ins: NavSolution  # free INS at the epochs
    root: int  # root of the seed tree: the seed, or the seed mixed with the suite's salt

    @property
    def epoch_t(self):
        """Times of the position epochs (K,), s."""
        return self.traj.t[self.epochs]

    @property
    def epoch_truth_enu(self):
        """True ENU positions at the position epochs (K, 3), m."""
        return self.traj.enu[self.epochs]

    @property
    def truth_enu(self):
        """True ENU positions at the scored epochs (for the scorer only)."""
        return self.epoch_truth_enu[self.test_idx]

    def episodes(self, reference=False):
        """(train, test) Episodes; the privileged block only for reference methods."""
        sc = self.scenario
        # The datasheet with the terms a suite switched off zeroed: what a user knows.
        grade = get_grade(sc.grade).active(sc.terms)
        t = self.epoch_t
        t_train_end = t[self.train_idx[-1]]
        # The drawn error constants stay with the harness (and the privileged block).
        imu = replace(self.meas, errors=None)
        common = dict(
            initial_state=self.traj.initial_state(),
            origin_lla=self.traj.origin_lla,
            grade=grade,
            leaky=sc.leaky,
        )
        n_seen = self.train_idx[-1] + 1
        train = Episode(
            t=t[self.train_idx],
            ins=self.ins.select(slice(0, n_seen)),
            imu=imu if sc.leaky else imu.span(-np.inf, t_train_end),
            fixes=self.fixes.subset(self.train_idx),
            **common,
        )
        privileged = None
        if reference:
            k0 = self.epochs[self.test_idx[0]]
            privileged = Privileged(self.traj.state_at(k0), self.meas.errors)
        test = Episode(
            t=t[self.test_idx],
            ins=self.ins,
            imu=imu,
            privileged=privileged,
            **common,
        )
        return train, test


def build_run(scenario, seed, salt=None):
    """Simulate one run of a scenario: trajectory, IMU errors, free INS, fixes, split.

    Every draw comes from the seed tree rooted at ``root_seed(seed, salt)``: a suite salt
    hides the seed from the methods (insbench.sim.seeding).
    """
    sc = scenario
    grade = get_grade(sc.grade)
    root = root_seed(seed, salt)
    # Table 3's warm-up: the IMU is powered and left still before the vehicle moves.
    traj = make_trajectory(
        sc.family, sc.duration_s, sc.imu_rate_hz, root, stationary_s=grade.warmup_s
    )
    meas = corrupt(ideal_imu(traj), grade, root, terms=sc.terms)
    epochs = sc.step * np.arange(1, sc.n_epochs + 1)
    nav = mechanize(meas, traj.initial_state(), traj.origin_lla)
    train_idx, test_idx = sc.split_indices()
    fixes = make_fixes(traj.t[epochs], traj.enu[epochs], root, sc.gnss_sigma_h_m, sc.gnss_sigma_v_m)
    return Run(
        sc, int(seed), traj, meas, epochs, train_idx, test_idx, fixes, nav.select(epochs), root
    )
