"""Scenarios and protocols: from a scenario spec and a seed to the episodes methods see.

Protocol ``paper`` (the seed paper's): one trajectory; free INS from the true initial state;
positions at ``position_rate_hz`` (1 Hz: 3000 epochs for 3000 s); the first
``train_fraction`` of the epochs train, the rest are scored (``split = 'temporal'``), or
every other epoch trains (``split = 'interleaved'``: the leaky reading, flagged). The GNSS
fixes of the training epochs are every method's aiding and training targets alike; with
``gnss_sigma_h_m = gnss_sigma_v_m = 0`` they are the paper's noise-free reference positions.

Protocol ``outage`` (the field's): one GNSS-aided run (3600 s); after ``convergence_s``,
outages of the lengths ``outage_s``, cycled, each followed by at least ``aided_gap_s`` of
aiding, every start delayed by a draw from [0, ``outage_jitter_s``] of the run's 'outages'
stream. An outage (t_s, t_s + L] withholds the fixes of its epochs; those epochs are scored.
Learned methods train on ``n_train_runs`` other runs of the same family and grade with their
reference trajectories (``train = 'cross'``) or on the scored run's own aided spans
(``train = 'within'``: leaky, flagged). docs/protocol.md has the whole protocol.

The strapdown (numba) is imported where a run is simulated, so Scenario and its checks load
without it: the command line builds its options and refuses bad values from them at once.
"""

import functools
import itertools
from dataclasses import dataclass, fields, replace

import numpy as np

from ..nav.solution import NavSolution
from ..sim.gnss import GnssFixes, make_fixes
from ..sim.grades import (
    GROUND_ONLY_TERMS,
    SIDE_SLIP_DEG_PER_MPS2,
    check_terms,
    check_unmodelled,
    get_grade,
)
from ..sim.imu import ImuData, corrupt, ideal_imu
from ..sim.seeding import rng, root_seed, training_root
from ..sim.trajectory import FAMILIES, Trajectory, make_trajectory
from ..validation import (
    InputError,
    require_choice,
    require_count,
    require_memory,
    require_positive,
    require_range,
    run_memory_bytes,
)
from .api import Episode, Privileged, in_outage, outage_index

PROTOCOLS = ("paper", "outage")
SPLITS = ("temporal", "interleaved")
TRAIN_READINGS = ("cross", "within")
DEFAULT_DURATION_S = {"paper": 3000.0, "outage": 3600.0}
MAX_TRAIN_RUNS = 64
# Fields only one protocol reads: left out of the other's records and keys, so a change to one
# protocol's defaults re-keys none of the other's results.
PROTOCOL_FIELDS = {
    "paper": ("train_fraction", "split"),
    "outage": ("convergence_s", "outage_s", "aided_gap_s", "outage_jitter_s", "train",
               "n_train_runs"),
}  # fmt: skip


@dataclass(frozen=True)
class Scenario:
    """What a run simulates; every field has the seed paper's value as its default (the
    outage fields the field's usual values), and the sensor errors are every term the grade's
    datasheet defines (Table 3's, for the paper). ``unmodelled`` opts in to errors outside the
    filters' model (``grades.UNMODELLED_TERMS``, or 'all'; none by default), read by both
    protocols. ``train_fraction`` and ``split`` belong to the paper protocol;
    ``convergence_s`` to ``n_train_runs`` to the outage protocol."""

    protocol: str = "paper"
    family: str = "paper"
    grade: str = "paper"
    duration_s: float | None = None  # None: the protocol's, 3000 s (paper) or 3600 s (outage)
    imu_rate_hz: float = 100.0
    position_rate_hz: float = 1.0
    train_fraction: float = 0.5
    split: str = "temporal"
    gnss_sigma_h_m: float = 1.5
    gnss_sigma_v_m: float = 3.0
    terms: tuple | None = None  # None: every term the grade defines
    unmodelled: tuple = ()  # unmodelled error terms, in UNMODELLED_TERMS order
    convergence_s: float = 300.0
    outage_s: tuple = (10.0, 30.0, 60.0, 120.0, 300.0)
    aided_gap_s: float = 120.0
    outage_jitter_s: float = 60.0
    train: str = "cross"
    n_train_runs: int = 8

    def __post_init__(self):
        require_choice("protocol", self.protocol, PROTOCOLS)
        require_choice("family", self.family, tuple(FAMILIES))
        grade = get_grade(self.grade)
        require_choice("split", self.split, SPLITS)
        require_choice("train", self.train, TRAIN_READINGS)
        if self.duration_s is None:
            object.__setattr__(self, "duration_s", DEFAULT_DURATION_S[self.protocol])
        object.__setattr__(self, "duration_s", require_positive("duration_s", self.duration_s))
        require_positive("imu_rate_hz", self.imu_rate_hz)
        require_positive("position_rate_hz", self.position_rate_hz)
        require_range("train_fraction", self.train_fraction, 0.0, 1.0, closed=False)
        require_range("gnss_sigma_h_m", self.gnss_sigma_h_m, 0.0, 1e3)
        require_range("gnss_sigma_v_m", self.gnss_sigma_v_m, 0.0, 1e3)
        object.__setattr__(self, "terms", check_terms(grade, self.terms))
        object.__setattr__(self, "unmodelled", check_unmodelled(self.unmodelled))
        vehicle = FAMILIES[self.family].vehicle
        for term in self.unmodelled:
            if term in GROUND_ONLY_TERMS and vehicle != "ground":
                raise InputError(
                    f"unmodelled = {term!r}: family {self.family!r} is not a ground vehicle "
                    f"({vehicle}); {', '.join(GROUND_ONLY_TERMS)} model a vehicle on wheels "
                    "(road vibration, tyre side slip) and apply to ground families only"
                )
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
        if self.protocol == "outage":
            self._check_outages()
            return
        n = self.n_epochs
        n_train = len(self.split_indices()[0])
        if n < 4 or not 1 <= n_train < n:
            raise InputError(
                f"duration_s = {self.duration_s}: gives {n} position epochs at "
                f"{self.position_rate_hz} Hz, {n_train} of them training with train_fraction = "
                f"{self.train_fraction}; at least 4 epochs and one each side of the split needed"
            )

    def _check_outages(self):
        epoch = 1.0 / self.position_rate_hz
        lengths = self.outage_s
        if isinstance(lengths, (int, float)) or not lengths:
            raise InputError(f"outage_s = {lengths!r}: must be a non-empty list of lengths, s")
        for length in lengths:
            require_positive("outage_s", length)
            if abs(length / epoch - round(length / epoch)) > 1e-9:
                raise InputError(
                    f"outage_s = {length!r}: must be a whole number of position epochs "
                    f"({epoch:g} s at {self.position_rate_hz:g} Hz)"
                )
        object.__setattr__(self, "outage_s", tuple(float(x) for x in lengths))
        convergence = require_range("convergence_s", self.convergence_s, 0.0, np.inf)
        if convergence >= self.duration_s:
            raise InputError(f"convergence_s = {convergence:g}: must be shorter than duration_s "
                             f"= {self.duration_s:g}")  # fmt: skip
        require_range("aided_gap_s", self.aided_gap_s, epoch, np.inf)
        require_range("outage_jitter_s", self.outage_jitter_s, 0.0, np.inf)
        object.__setattr__(self, "n_train_runs", require_count(
            "n_train_runs", self.n_train_runs, 1, "training runs held in memory",
            maximum=MAX_TRAIN_RUNS))  # fmt: skip
        # The latest the first outage can end: its start may be delayed by the whole jitter.
        latest_end = self.convergence_s + self.outage_jitter_s + epoch + self.outage_s[0]
        if latest_end > self.duration_s:
            raise InputError(
                f"duration_s = {self.duration_s:g}: too short to hold one outage; convergence_s "
                f"+ outage_jitter_s + one epoch + outage_s[0] = {latest_end:g} s"
            )

    def outage_intervals(self, root):
        """Outages (n, 2) of a run as (start, end) times, s: the fixes of the epochs in
        (start, end] are withheld. Starts are on the epoch grid, drawn from the 'outages'
        stream of the run's seed tree; the first after ``convergence_s``, each next one at
        least ``aided_gap_s`` after the previous end, the lengths ``outage_s`` in turn until the
        next one no longer fits."""
        epoch = 1.0 / self.position_rate_hz
        gen = rng(root, "outages")
        out, earliest = [], self.convergence_s
        for length in itertools.cycle(self.outage_s):
            start = np.ceil((earliest + gen.uniform(0.0, self.outage_jitter_s)) / epoch - 1e-9)
            start = max(start, 1.0) * epoch  # the fix at the start epoch is the last one given
            if start + length > self.duration_s + 1e-9:
                break
            out.append((start, start + length))
            earliest = start + length + self.aided_gap_s
        return np.array(out, dtype=float).reshape(-1, 2)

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
    def reading(self):
        """How the training data relate to the scored epochs: the paper protocol's split, or
        the outage protocol's training reading ('cross' or 'within')."""
        return self.train if self.protocol == "outage" else self.split

    @property
    def leaky(self):
        """True where training data interleave with the scored epochs: the paper protocol's
        interleaved split, the outage protocol's 'within' reading."""
        if self.protocol == "outage":
            return self.train == "within"
        return self.split == "interleaved"

    def to_dict(self):
        """The fields its protocol reads, as JSON-ready values (lists for tuples)."""
        other = {f for p, names in PROTOCOL_FIELDS.items() if p != self.protocol for f in names}
        # Without unmodelled terms the field is left out, so the ids of results from before it
        # existed stay unchanged.
        other |= set() if self.unmodelled else {"unmodelled"}
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in other}
        return out | {k: list(v) for k, v in out.items() if isinstance(v, tuple)}


@dataclass(frozen=True)
class Run:
    """One realised run (scenario x seed). Holds the truth; methods only get ``episodes``."""

    scenario: Scenario
    seed: int  # the run's label in the suite
    traj: Trajectory  # at the IMU rate
    meas: ImuData  # measured
    epochs: np.ndarray  # indices into traj of the position epochs
    train_idx: np.ndarray  # positions in epochs: training (paper) or aided (outage) epochs
    test_idx: np.ndarray  # positions in epochs: the scored ones
    fixes: GnssFixes  # at every epoch (only those at train_idx are ever handed out)
    ins: NavSolution  # free INS at the epochs
    root: int  # root of the seed tree: the seed, or the seed mixed with the suite's salt
    outages: np.ndarray  # (n, 2) start and end times, s (outage protocol; empty otherwise)
    salt: str | None = None  # the suite's salt: it seeds the cross-training runs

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

    @property
    def outage_of(self):
        """Index (M,) of the outage each scored epoch lies in (outage protocol)."""
        return outage_index(self.epoch_t[self.test_idx], self.outages)

    @property
    def outage_lengths(self):
        """The nominal length of each outage (n,), s: ``outage_s`` in turn."""
        return np.resize(np.asarray(self.scenario.outage_s), len(self.outages))

    def outage_distance(self):
        """Distance travelled in each outage (n,), m, along the truth at the IMU rate."""
        step = np.linalg.norm(np.diff(self.traj.enu, axis=0), axis=1)
        travelled = np.concatenate([[0.0], np.cumsum(step)])
        at = np.searchsorted(self.traj.t, self.outages - 1e-9)
        return travelled[at[:, 1]] - travelled[at[:, 0]]

    def episodes(self, reference=False, training=True):
        """(train, test): the training Episode (paper protocol) or training set, a tuple of
        Episodes (outage protocol; empty unless ``training``, as simulating the cross-training
        runs costs time only learned methods need), and the test Episode; the privileged
        block only for reference methods."""
        sc = self.scenario
        # The drawn error constants stay with the harness (and the privileged block).
        imu = replace(self.meas, errors=None)
        common = _known(self, leaky=sc.leaky)
        t = self.epoch_t
        aided_fixes = self.fixes.subset(self.train_idx)
        privileged = None
        if sc.protocol == "outage":
            if reference:
                starts = tuple(self.traj.state_at(self._sample(t_s)) for t_s in self.outages[:, 0])
                privileged = Privileged(starts[0], self.meas.errors, starts)
            test = Episode(t[self.test_idx], self.ins, imu, fixes=aided_fixes,
                           outages=self.outages, privileged=privileged, **common)  # fmt: skip
            if not training:
                return (), test
            if sc.train == "cross":
                return training_runs(sc, self.salt), test
            aided = ~in_outage(self.traj.t, self.outages)
            within = Episode(t[self.train_idx], self.ins, imu, fixes=aided_fixes,
                             reference_traj=self.traj.select(aided), **common)  # fmt: skip
            return (within,), test

        t_train_end = t[self.train_idx[-1]]
        n_seen = self.train_idx[-1] + 1
        train = Episode(
            t=t[self.train_idx],
            ins=self.ins.select(slice(0, n_seen)),
            imu=imu if sc.leaky else imu.span(-np.inf, t_train_end),
            fixes=aided_fixes,
            **common,
        )
        if reference:
            k0 = self.epochs[self.test_idx[0]]
            privileged = Privileged(self.traj.state_at(k0), self.meas.errors)
        # The test span may be aided by every fix of the training span (the paper's EKF is).
        test = Episode(t[self.test_idx], self.ins, imu, fixes=aided_fixes,
                       privileged=privileged, **common)  # fmt: skip
        return train, test

    def causal_view(self, test, k):
        """The test episode of the outage protocol as it stood at the end of outage k: fixes up
        to its start, IMU and free INS up to its end, its epochs, the outages up to it. A
        causal method estimates those epochs exactly as it did from the whole episode."""
        t_s, t_e = self.outages[k]
        fixes = test.fixes.subset(test.fixes.t <= t_s + 1e-9)
        ins = test.ins.select(test.ins.t <= t_e + 1e-9)
        privileged = test.privileged and replace(
            test.privileged, outage_states=test.privileged.outage_states[: k + 1]
        )
        return replace(test, t=test.t[test.outage_index == k], ins=ins, fixes=fixes,
                       imu=test.imu.span(-np.inf, t_e), outages=self.outages[: k + 1],
                       privileged=privileged)  # fmt: skip

    def _sample(self, t):
        return int(np.searchsorted(self.traj.t, t - 1e-9))


def _known(run, leaky):
    """Episode fields a user of the IMU knows: its initial state, the ENU origin, the
    datasheet with the terms a suite switched off zeroed, and the kind of vehicle."""
    sc = run.scenario
    return dict(
        initial_state=run.traj.initial_state(),
        origin_lla=run.traj.origin_lla,
        grade=get_grade(sc.grade).active(sc.terms),
        vehicle=FAMILIES[sc.family].vehicle,
        leaky=leaky,
    )


def _simulate(scenario, root):
    """Trajectory, measured IMU, position epochs, fixes and free INS of one seed tree."""
    from ..nav.strapdown import mechanize

    sc = scenario
    grade = get_grade(sc.grade)
    slip = SIDE_SLIP_DEG_PER_MPS2 if "side_slip" in sc.unmodelled else 0.0
    # Table 3's warm-up: the IMU is powered and left still before the vehicle moves.
    traj = make_trajectory(sc.family, sc.duration_s, sc.imu_rate_hz, root,
                           stationary_s=grade.warmup_s, side_slip_deg_per_mps2=slip)  # fmt: skip
    speed = np.linalg.norm(traj.vel_enu[1:], axis=1)  # at the IMU samples, traj.t[1:]
    meas = corrupt(ideal_imu(traj), grade, root, terms=sc.terms, unmodelled=sc.unmodelled,
                   speed_mps=speed)  # fmt: skip
    epochs = sc.step * np.arange(1, sc.n_epochs + 1)
    nav = mechanize(meas, traj.initial_state(), traj.origin_lla)
    fixes = make_fixes(traj.t[epochs], traj.enu[epochs], root, sc.gnss_sigma_h_m, sc.gnss_sigma_v_m)
    return traj, meas, epochs, fixes, nav.select(epochs)


def build_run(scenario, seed, salt=None):
    """Simulate one run of a scenario: trajectory, IMU errors, free INS, fixes, split or
    outages.

    Every draw comes from the seed tree rooted at ``root_seed(seed, salt)``: a suite salt
    hides the seed from the methods (insbench.sim.seeding).
    """
    sc = scenario
    root = root_seed(seed, salt)
    traj, meas, epochs, fixes, ins = _simulate(sc, root)
    if sc.protocol == "outage":
        outages = sc.outage_intervals(root)
        scored = in_outage(traj.t[epochs], outages)
        train_idx, test_idx = np.flatnonzero(~scored), np.flatnonzero(scored)
        fixes = replace(fixes, available=fixes.available & ~scored)
    else:
        outages = np.zeros((0, 2))
        train_idx, test_idx = sc.split_indices()
    return Run(sc, int(seed), traj, meas, epochs, train_idx, test_idx, fixes, ins, root,
               outages, salt)  # fmt: skip


@functools.lru_cache(maxsize=1)
def training_runs(scenario, salt=None):
    """The cross-training set of an outage scenario: ``n_train_runs`` aided runs of its
    family and grade from the training seed stream (insbench.sim.seeding.training_root), each
    with its own IMU unit, every fix, and its reference trajectory at the IMU rate, as a
    dataset's reference system gives it. Simulated once per scenario in a process."""
    out = []
    for k in range(scenario.n_train_runs):
        traj, meas, epochs, fixes, ins = _simulate(scenario, training_root(k, salt))
        run = Run(scenario, -1, traj, meas, epochs, np.arange(len(epochs)), np.arange(0),
                  fixes, ins, training_root(k, salt), np.zeros((0, 2)), salt)  # fmt: skip
        out.append(Episode(traj.t[epochs], ins, replace(meas, errors=None), fixes=fixes,
                           reference_traj=traj, **_known(run, leaky=False)))  # fmt: skip
    return tuple(out)
