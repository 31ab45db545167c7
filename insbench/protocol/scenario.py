"""Scenarios and runs: from a scenario spec and a seed to the episodes methods see.

A scenario names its protocol (``protocol``); the protocol object (``Scenario.rules``, from
insbench.protocol.protocols: insbench.protocol.paper, insbench.protocol.outage) says which
fields it reads, their defaults and checks, where the scored epochs of a run lie and what each
method sees. What both protocols share is here: the scenario and its checks, the simulation
of a run (or its recorded log), and the cross-training runs. docs/protocol.md has the whole
protocol.

What the simulator gives away is switched by ``ideal`` (REALISM): a realistic "vehicle" (a
car's lever arm, mounting, suspension and tyre slip on a rough, cambered road in a crosswind,
with its road's vibration; an aircraft's angle of attack, sideslip,
wind and turbulence), "gnss" (correlated errors, outliers, a miscalibrated reported sigma) and
"start" (the filters' initial state from an alignment, with its covariance). The outage
protocol is realistic by default; the paper protocol is the paper's ideal simulation.

The strapdown (numba) is imported where a run is simulated, so Scenario and its checks load
without it: the command line builds its options and refuses bad values from them at once.
"""

import functools
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..nav.solution import NavSolution, NavState
from ..sim.aero import SEVERITIES
from ..sim.gnss import GnssErrors, GnssFixes, make_fixes
from ..sim.grades import (
    G0,
    GROUND_ONLY_TERMS,
    check_terms,
    check_unmodelled,
    get_grade,
    grade_from_description,
)
from ..sim.imu import ImuData, corrupt, ideal_imu
from ..sim.road import draw_road
from ..sim.seeding import rng, root_seed, training_root
from ..sim.trajectory import FAMILIES, Trajectory, make_trajectory
from ..sim.vehicle import Mounting, draw_car, measured_mounting
from ..validation import (
    InputError,
    require_choice,
    require_memory,
    require_positive,
    require_range,
    run_memory_bytes,
)
from .api import Episode, NotApplicable, outage_index
from .outage import AUDITS, MAX_TRAIN_RUNS, TRAIN_READINGS
from .paper import PAPER, SPLITS
from .protocols import PROTOCOLS, get_protocol

# What `ideal` switches off, and the fields each realistic term reads (left out of the records
# and keys where the term is ideal, so the paper protocol's keys are unchanged by them).
REALISM = ("vehicle", "gnss", "start")
REALISM_FIELDS = {
    "vehicle": ("turbulence",),
    "gnss": ("gnss_corr_share", "gnss_corr_tau_s", "gnss_outlier_rate", "gnss_outlier_m"),
    "start": ("initial_heading_sigma_deg",),
}
# The ideal start is the true state: its sigmas (m, m/s, rad) only keep P positive definite.
IDEAL_START_SIGMA = np.repeat([1e-3, 1e-4, 1e-6], 3)
LEVEL_S = 1.0  # s of accelerometer data levelled when the vehicle does not start at rest
LEVEL_SPREAD_S = 10.0  # s over which a moving start's acceleration is measured for its sigma
REST_VELOCITY_SIGMA_MPS = 0.01  # a vehicle known to stand still
GNSS_VELOCITY_SIGMA_MPS = 0.1  # a receiver's Doppler velocity, per axis
PARKED_MPS = 0.05  # a route's reference slower than this at its start: the car is parked
# What a simulated IMU's errors are drawn from: its grade's datasheet, or on a log's route the
# log's own description of its IMU (run.toml [imu_errors]): the real log's simulated twin.
SENSORS = ("grade", "log")


@dataclass(frozen=True)
class Scenario:
    """What a run simulates; every field has the seed paper's value as its default (the
    outage fields the field's usual values), and the sensor errors are every term the grade's
    datasheet defines (Table 3's, for the paper). ``unmodelled`` opts in to errors outside the
    filters' model (``grades.UNMODELLED_TERMS``, or 'all'; none by default), read by both
    protocols; a realistic car carries 'vibration' whether listed or not. ``train_fraction``
    and ``split`` belong to the paper protocol; ``convergence_s`` to ``n_train_runs`` to the
    outage protocol."""

    protocol: str = "paper"
    family: str = "paper"  # a family of FAMILIES, or "log:PATH": a recorded log's route
    grade: str | None = None  # None: "paper", or a recorded log's own (run.toml)
    # SENSORS: the simulated errors are the grade's, or (on family "log:PATH") the log's own
    # IMU's; the filters assume the grade's datasheet either way.
    sensor: str = "grade"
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
    audit: str = "every"  # the causality audit's coverage (outage; outage.AUDITS)
    data: tuple = ()  # recorded log folders: run k is log k, its sensors and its reference
    train_data: tuple = ()  # the outage protocol's cross-training logs (or routes)
    ideal: tuple | bool | None = None  # REALISM terms kept ideal; None: the protocol's
    turbulence: str = "light"  # aircraft: Dryden severity (insbench.sim.aero)
    # A single-frequency receiver in open sky: of the fix error (gnss_sigma_*_m), most is the
    # residual ionosphere, troposphere, orbit and clock error wandering over ~100 s, the rest
    # code noise (a few decimetres after carrier smoothing; Groves 2013, sec. 9.4 and 10.3),
    # and an outlier in about 500 fixes (multipath taken for the signal).
    gnss_corr_share: float = 0.9  # share of the error variance that is Gauss-Markov
    gnss_corr_tau_s: float = 100.0
    gnss_outlier_rate: float = 0.002
    gnss_outlier_m: float = 20.0
    initial_heading_sigma_deg: float = 2.0  # an external heading at the start (magnetometer)

    def __post_init__(self):
        get_protocol(self.protocol)
        require_choice("split", self.split, SPLITS)
        require_choice("train", self.train, TRAIN_READINGS)
        require_choice("audit", self.audit, AUDITS)
        _resolve_logs(self)
        grade = get_grade(self.grade)
        self._check_sensor()
        require_positive("imu_rate_hz", self.imu_rate_hz)
        require_positive("position_rate_hz", self.position_rate_hz)
        require_range("train_fraction", self.train_fraction, 0.0, 1.0, closed=False)
        require_range("gnss_sigma_h_m", self.gnss_sigma_h_m, 0.0, 1e3)
        require_range("gnss_sigma_v_m", self.gnss_sigma_v_m, 0.0, 1e3)
        self._check_realism()
        terms = check_terms(grade, self.terms)
        if self.data and terms != check_terms(grade, None):
            raise InputError(
                f"terms = {list(self.terms)}: a recorded IMU has every error it "
                "has; terms select simulated errors (the datasheet the filters "
                "assume is the grade's whole)"
            )
        if self.sensor == "log" and terms != check_terms(grade, None):
            raise InputError(
                f"terms = {list(self.terms)}: with sensor = 'log' the IMU has the errors its "
                "log describes; terms select a grade's"
            )
        object.__setattr__(self, "terms", terms)
        object.__setattr__(self, "unmodelled", check_unmodelled(self.unmodelled))
        if self.data and self.unmodelled:
            raise InputError(
                f"unmodelled = {list(self.unmodelled)}: a recorded log's sensors "
                "have the errors they have; unmodelled terms are simulated only"
            )
        vehicle = self.vehicle
        for term in self.unmodelled:
            if term in GROUND_ONLY_TERMS and vehicle != "ground":
                raise InputError(
                    f"unmodelled = {term!r}: family {self.family!r} is not a ground vehicle "
                    f"({vehicle}); {', '.join(GROUND_ONLY_TERMS)} model a vehicle on wheels "
                    "(road vibration) and apply to ground families only"
                )
        ratio = self.imu_rate_hz / self.position_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise InputError(
                f"position_rate_hz = {self.position_rate_hz}: must divide imu_rate_hz = "
                f"{self.imu_rate_hz} into a whole number of samples"
            )
        if self.duration_s is None and self._route is not None:
            object.__setattr__(self, "duration_s", self._whole_epochs(self._route.duration_s))
        if self.duration_s is None and not self.data:
            object.__setattr__(self, "duration_s", self.rules.default_duration_s)
        if self.duration_s is not None:
            self._check_duration()
        self.rules.check(self)

    @property
    def rules(self):
        """The protocol object of ``protocol`` (insbench.protocol.protocols)."""
        return get_protocol(self.protocol)

    def _check_sensor(self):
        require_choice("sensor", self.sensor, SENSORS)
        if self.sensor != "log":
            return
        if self._route is None:
            raise InputError(
                f"sensor = 'log': simulates a log's own IMU on its route; family = "
                f"{self.family!r} is no route (family = 'log:PATH')"
            )
        if not self._route.imu_errors:
            raise InputError(
                f"sensor = 'log': the log {self.family.removeprefix('log:')} describes no IMU "
                "errors (run.toml [imu_errors], docs/data.md); the navego and broad importers "
                "write them"
            )

    @property
    def sensor_grade(self):
        """The Grade the simulated IMU's errors are drawn from: the grade, or with
        ``sensor = 'log'`` the route log's own description (insbench.sim.grades)."""
        if self.sensor != "log":
            return get_grade(self.grade)
        name = Path(self.family.removeprefix("log:")).name
        return grade_from_description(name, self._route.imu_errors, self._route.imu_rate_hz)

    def _check_realism(self):
        ideal = self.rules.default_ideal if self.ideal is None else self.ideal
        if isinstance(ideal, bool):
            ideal = REALISM if ideal else ()
        elif isinstance(ideal, str) or not all(isinstance(term, str) for term in ideal):
            raise InputError(
                f"ideal = {ideal!r}: must be true, false or a list of terms of "
                f"{', '.join(map(repr, REALISM))}"
            )
        for term in ideal:
            require_choice("ideal", term, REALISM)
        # A recorded log's motion, fixes and start are what they were; a route is the
        # recorded IMU's own motion.
        fixed = REALISM if self.data else ("vehicle",) if self._route is not None else ()
        if self.ideal is not None and not set(fixed) <= set(ideal):
            where = "recorded logs" if self.data else "a log's route"
            raise InputError(
                f"ideal = {self.ideal!r}: on {where} {', '.join(fixed)} cannot "
                "be simulated; leave ideal unset"
            )
        ideal = tuple(set(ideal) | set(fixed))
        object.__setattr__(self, "ideal", tuple(term for term in REALISM if term in ideal))
        require_choice("turbulence", self.turbulence, SEVERITIES)
        require_range("gnss_corr_share", self.gnss_corr_share, 0.0, 1.0)
        require_range("gnss_outlier_m", self.gnss_outlier_m, 0.0, 1e3)
        require_range("gnss_corr_tau_s", self.gnss_corr_tau_s, 1.0, 1e5)
        require_range("gnss_outlier_rate", self.gnss_outlier_rate, 0.0, 0.5)
        require_range("initial_heading_sigma_deg", self.initial_heading_sigma_deg, 0.0, 180.0)

    def realistic(self, term):
        """Whether the REALISM term ``term`` is simulated as it is (not ideal)."""
        return term not in self.ideal

    def gnss_errors(self):
        """The receiver's error model: its error of sigma ``gnss_sigma_*_m`` white where GNSS
        is ideal, else ``gnss_corr_share`` of its variance Gauss-Markov, with outliers and a
        miscalibrated reported sigma. A log's twin (``sensor = 'log'``) has the log's receiver:
        the sigmas its run.toml states, white where its fixes were made from the reference
        with white noise (gnss_synthetic: BROAD's aiding, KITTI's, EuRoC's)."""
        sigma_h, sigma_v = self.gnss_sigma_h_m, self.gnss_sigma_v_m
        twin = self._route if self.sensor == "log" else None
        if twin is not None:
            sigma_h, sigma_v = twin.gnss_sigma_h_m, twin.gnss_sigma_v_m
        if not self.realistic("gnss") or (twin is not None and twin.gnss_synthetic):
            return GnssErrors(sigma_h, sigma_v)
        white, corr = np.sqrt(1.0 - self.gnss_corr_share), np.sqrt(self.gnss_corr_share)
        return GnssErrors(
            white * sigma_h,
            white * sigma_v,
            corr * sigma_h,
            corr * sigma_v,
            self.gnss_corr_tau_s,
            self.gnss_outlier_rate,
            self.gnss_outlier_m,
            miscalibrated=True,
        )

    def _check_duration(self):
        object.__setattr__(self, "duration_s", require_positive("duration_s", self.duration_s))
        route = (self.family.removeprefix("log:"),) if self._route else ()
        infos = self._logs + ((self._route,) if self._route else ())
        for folder, info in zip(self.data + route, infos, strict=True):
            if self.duration_s > info.duration_s + 1e-9:
                raise InputError(
                    f"duration_s = {self.duration_s:g}: the log {folder} covers "
                    f"{info.duration_s:.6g} s"
                )
        require_memory(
            f"duration_s = {self.duration_s} at imu_rate_hz = {self.imu_rate_hz} "
            f"({self.n_samples:.3g} IMU samples)",
            run_memory_bytes(self.n_samples),
        )

    @property
    def vehicle(self):
        """'ground' or 'air': the family's, or the recorded logs'."""
        if self._logs:
            return self._logs[0].vehicle
        if self._route is not None:
            return self._route.vehicle
        return FAMILIES[self.family].vehicle

    @property
    def family_label(self):
        """The family as a plain name: the family, 'recorded' for recorded logs,
        'route-<log folder>' for a log's route, or 'twin-<log folder>' for its route with its
        own IMU (``sensor = 'log'``)."""
        if self._route is not None:
            kind = "twin" if self.sensor == "log" else "route"
            return f"{kind}-{Path(self.family.removeprefix('log:')).name}"
        return self.family

    @property
    def span_s(self):
        """A run's length, s: duration_s, or where recorded logs run whole, the longest."""
        return self.duration_s or max(info.duration_s for info in self._logs)

    @property
    def logs(self):
        """The LogInfos of the recorded logs the scenario scores on (empty when simulated)."""
        return self._logs

    @property
    def truth(self):
        """What the scorer compares with: 'simulated' truth, or a recorded log's
        'independent reference' or 'non-independent reference' (computed from this IMU),
        with ', synthetic GNSS' where the fixes were made from the reference."""
        if not self.data:
            return "simulated"
        independent = all(info.reference_independent for info in self._logs)
        kind = "independent reference" if independent else "non-independent reference"
        synthetic = any(info.gnss_synthetic for info in self._logs)
        return kind + (", synthetic GNSS" if synthetic else "")

    @property
    def truth_sigma_m(self):
        """The truth's own position accuracy, m: errors under it cannot be resolved (0 for
        simulated truth; the largest of the logs' stated reference sigmas)."""
        return max((info.reference_sigma_m for info in self._logs), default=0.0)

    def for_log(self, index):
        """The scenario as run on its recorded log ``index``: duration_s that log's length
        (floored to whole position epochs) unless set, every check made on it."""
        duration = self.duration_s or self._whole_epochs(self._logs[index].duration_s)
        return replace(self, data=(self.data[index],), duration_s=duration)

    def _whole_epochs(self, span_s):
        """A log's span, s, floored to whole position epochs."""
        return np.floor(span_s * self.position_rate_hz + 1e-9) / self.position_rate_hz

    @property
    def n_samples(self):
        """IMU samples of a run (a float: it is checked against memory before it is used)."""
        return float(self.span_s) * float(self.imu_rate_hz)

    @property
    def n_epochs(self):
        """Position epochs of a run: one per 1/position_rate_hz after the start."""
        return int(round(self.span_s * self.imu_rate_hz)) // self.step

    @property
    def step(self):
        """IMU samples per position epoch."""
        return int(round(self.imu_rate_hz / self.position_rate_hz))

    @property
    def reading(self):
        """How the training data relate to the scored epochs: the paper protocol's split, or
        the outage protocol's training reading ('cross' or 'within')."""
        return self.rules.reading(self)

    @property
    def leaky(self):
        """True where training data interleave with the scored epochs: the paper protocol's
        interleaved split, the outage protocol's 'within' reading."""
        return self.rules.leaky(self)

    @property
    def cross_trained(self):
        """True where learned methods train on runs other than the scored one, once per
        scenario: the outage protocol's 'cross' reading."""
        return self.rules.cross_trained(self)

    def unread(self):
        """The fields neither this scenario's protocol nor its simulation reads, each with why.

        Returns
        -------
        dict
            {field: reason}: the other protocols' fields, the settings of a REALISM term kept
            ideal, and ``turbulence`` but for an aircraft.
        """
        why = {
            name: f"only the {p.name} protocol reads it, this scenario's protocol is "
            f"{self.protocol}; allowed with protocol = {p.name}"
            for p in PROTOCOLS.values()
            if p is not self.rules
            for name in p.fields
            if name not in self.rules.fields
        }
        for term in self.ideal:
            for name in REALISM_FIELDS[term]:
                why[name] = (
                    f"{term} is ideal here (ideal = {', '.join(self.ideal)}), so nothing reads "
                    f"it; allowed where ideal leaves {term} out"
                )
        if self._route is None:
            why["sensor"] = (
                "only a log's route simulates the log's own IMU; allowed with family = 'log:PATH'"
            )
        elif self.sensor == "log":
            for name in ("gnss_sigma_h_m", "gnss_sigma_v_m"):
                why[name] = (
                    "a log's twin has the log's receiver (the sigmas its run.toml states); "
                    "allowed with sensor = 'grade'"
                )
        if self.vehicle != "air":
            why["turbulence"] = (
                f"family {self.family_label!r} is a {self.vehicle} vehicle, which no turbulence "
                "moves; allowed for air families"
            )
        return why

    def to_dict(self):
        """The fields its protocol reads, as JSON-ready values (lists for tuples)."""
        # Fields nothing reads here are left out of the records and keys: a change to one
        # protocol's defaults re-keys none of the other's results, and every term ideal is the
        # paper protocol's simulation from before `ideal` existed, whose ids stay unchanged.
        other = set(self.unread())
        # Without unmodelled terms (or with the every-outage audit) the field is left out, so
        # the ids of results from before it existed stay unchanged.
        other |= set() if self.unmodelled else {"unmodelled"}
        other |= {"audit"} if self.audit == "every" else set()
        other |= {"sensor"} if self.sensor == "grade" else set()  # routes' ids from before it
        other |= {name for name in ("data", "train_data") if not getattr(self, name)}
        other |= {"ideal"} if self.ideal == REALISM else set()
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in other}
        # A log is keyed on its content (run.toml's digest) and named by its folder's name, so
        # the same logs elsewhere (another clone, another machine) reuse their results.
        for name in ("data", "train_data"):
            if name in out:
                out[name] = [Path(folder).name for folder in out[name]]
        if self._route is not None:
            out["family"] = f"log:{Path(self.family.removeprefix('log:')).name}"
        if self.data:
            out["data_sha256"] = [info.digest for info in self._logs]
        if self.train_data:
            out["train_data_sha256"] = [info.digest for info in self._train_logs]
        if self._route is not None:
            out["route_sha256"] = self._route.digest
        return out | {k: list(v) for k, v in out.items() if isinstance(v, tuple)}

    def training_dict(self):
        """What a cross-trained model of the scenario depends on: ``to_dict`` without the
        scored recorded logs (and their lengths), so one model serves every scored log."""
        out = self.to_dict()
        out.pop("audit", None)  # what is audited after training changes no model
        if self.data:
            for name in ("data", "data_sha256", "duration_s"):
                out.pop(name, None)
        return out


@dataclass(frozen=True)
class Start:
    """What a run's methods start from: the initial state (NavState), its 1-sigma (9,) (ENU
    position m, ENU velocity m/s, attitude error about E, N, U rad), and the IMU's mounting
    in its vehicle as a user measured it (ground vehicles; None for aircraft)."""

    state: NavState
    sigma: np.ndarray
    mounting: Mounting | None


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
    start: Start  # what the methods start from: the aligned (or, ideal, the true) state
    salt: str | None = None  # the suite's salt: it seeds the cross-training runs
    gnss_stats: dict = field(default_factory=dict)  # what the fixes' errors were (simulated)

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
        """The nominal length of each outage (n,), s."""
        return np.round(np.diff(self.outages, axis=1)[:, 0], 9)

    def outage_distance(self):
        """Distance travelled in each outage (n,), m, along the truth at the IMU rate."""
        step = np.linalg.norm(np.diff(self.traj.enu, axis=0), axis=1)
        travelled = np.concatenate([[0.0], np.cumsum(step)])
        at = np.searchsorted(self.traj.t, self.outages - 1e-9)
        return travelled[at[:, 1]] - travelled[at[:, 0]]

    def facts(self):
        """What the simulation drew that a reader of the results may check (JSON-able, for
        the run record; never handed to a method): the fixes' actual error statistics, the
        vehicle's build or flight, the mounting the methods were told, and the start's
        errors."""
        from ..nav.earth import lla_to_enu
        from ..nav.rotation import quat_conj, quat_mul, rotvec_from_quat

        true = self.traj.initial_state()
        start = self.start.state
        turn = rotvec_from_quat(quat_mul(tuple(start.quat_nb), quat_conj(tuple(true.quat_nb))))
        out = {
            "gnss_errors": self.gnss_stats,
            "motion": self.traj.motion,
            "start_error": {
                "position_m": np.linalg.norm(lla_to_enu(start.lla[None], true.lla)).item(),
                "velocity_mps": float(np.linalg.norm(start.vel_enu - true.vel_enu)),
                "attitude_enu_deg": np.rad2deg(turn).tolist(),
            },
        }
        if self.start.mounting is not None:
            out["mounting_told"] = self.start.mounting.to_dict()
        if self.scenario.data or self.scenario._route is not None:
            out["standstill_allan"] = self._standstill_allan()
        return out

    def _standstill_allan(self):
        """The IMU's Allan deviation where the reference (a log's, or the route it drives)
        stands still: the same rest on a log and on its twin (insbench.data.standstill)."""
        from ..data.standstill import standstill_allan

        traj = self.traj
        reference = {"t": traj.t} | {f"vel_{a}": traj.vel_enu[:, i] for i, a in enumerate("enu")}
        reference |= {f"q{a}": traj.quat_nb[:, i] for i, a in enumerate("wxyz")}
        return standstill_allan(self.meas.t, self.meas.gyro, self.meas.accel, reference)

    def episodes(self, reference=False, training=True, draw=0):
        """(train, test): the training Episode (paper protocol) or training set, a tuple of
        Episodes (outage protocol; empty unless ``training``, as simulating the cross-training
        runs costs time only learned methods need; ``draw``: the training draw whose set it
        is), and the test Episode; the privileged block only for reference methods. Its
        protocol places them (``rules.episodes``)."""
        sc = self.scenario
        # The drawn error constants stay with the harness (and the privileged block).
        imu = replace(self.meas, errors=None)
        known = _known(sc, self.traj, self.start, leaky=sc.leaky)
        return sc.rules.episodes(self, imu, known, reference, training, draw)

    def training_set(self, draw=0):
        """The scenario's cross-training set of training draw ``draw`` (training_runs)."""
        return training_runs(self.scenario, self.salt, draw)

    def sample_index(self, t):
        """Index into ``traj`` of its first sample at or after time ``t``, s."""
        return int(np.searchsorted(self.traj.t, t - 1e-9))


def _resolve_logs(sc):
    """Make a scenario's log folders absolute and read their run.toml (cheap): the recorded
    runs' LogInfos (``_logs``), the route's (``_route``) and the training logs'
    (``_train_logs``); set the family ('recorded' for recorded runs) and the grade (the logs'
    own, or a twin's log's, where none is given)."""
    from ..data.native import LogError, read_info

    def infos(key, folders):
        if isinstance(folders, str | os.PathLike) or not all(
            isinstance(f, str | os.PathLike) and str(f) for f in folders
        ):
            raise InputError(f"{key} = {folders!r}: must be a list of log folders")
        paths = tuple(str(Path(f).expanduser().resolve()) for f in folders)
        if len(set(paths)) != len(paths):
            raise InputError(f"{key} = {list(map(str, folders))}: lists a log twice")
        try:
            return paths, tuple(read_info(p) for p in paths)
        except LogError as exc:
            raise InputError(f"{key}: {exc}") from None

    data, logs = infos("data", sc.data)
    train, train_logs = infos("train_data", sc.train_data)
    route, family = None, sc.family
    if isinstance(family, str) and family.startswith("log:"):
        if not family.removeprefix("log:"):
            raise InputError(
                "family = 'log:': name the log folder whose route drives the "
                "simulator, family = 'log:PATH'"
            )
        if data:
            raise InputError(
                f"family = {family!r} and data: a scenario runs on a log's "
                "recorded sensors (data) or its route (family), not both"
            )
        (path,), (route,) = infos("family", (family.removeprefix("log:"),))
        family = f"log:{path}"
    elif data:
        family = "recorded"
    else:
        require_choice("family", family, tuple(FAMILIES))
    scored = {info.digest: folder for folder, info in zip(data, logs, strict=True)}
    if route is not None:
        scored[route.digest] = family.removeprefix("log:")
    for folder, info in zip(train, train_logs, strict=True):
        if info.digest in scored:
            raise InputError(
                f"train_data: {folder} is the log {scored[info.digest]} that is "
                "scored; a method must be judged on logs it never saw"
            )
    if train and not sc.cross_trained:
        raise InputError(
            f"train_data = {list(sc.train_data)}: the cross-training logs of the "
            "outage protocol (protocol = 'outage', train = 'cross') only"
        )
    if sc.train == "sim":
        if not (data and train):
            raise InputError(
                "train = 'sim': trains on simulated twins of the train_data logs and scores "
                "recorded logs; give data = [...] and train_data = [...]"
            )
        for folder, info in zip(train, train_logs, strict=True):
            if not info.imu_errors:
                raise InputError(
                    f"train = 'sim': the training log {folder} describes no IMU errors (run.toml "
                    "[imu_errors], docs/data.md), so it has no simulated twin"
                )
    if train and not (data or route):
        raise InputError(
            f"train_data = {list(sc.train_data)}: trains on recorded logs or "
            "routes; give data = [...] or family = 'log:PATH' to score on"
        )
    for folder, info in zip(data, logs, strict=True):
        if sc.imu_rate_hz > 1.05 * info.imu_rate_hz:
            raise InputError(
                f"imu_rate_hz = {sc.imu_rate_hz:g}: the log {folder} was "
                f"recorded at {info.imu_rate_hz:.4g} Hz; resampling up would "
                "invent samples"
            )
    kinds = {info.vehicle for info in logs + train_logs + ((route,) if route else ())}
    if len(kinds) > 1:
        raise InputError(
            f"data, train_data: the logs mix vehicle kinds ({', '.join(sorted(kinds))}"
            "); a scenario scores and trains on one kind"
        )
    grades = {info.grade for info in logs}
    if sc.grade is None and len(grades) > 1:
        raise InputError(
            f"data: the logs state different grades ({', '.join(sorted(grades))}); "
            "set grade for the scenario"
        )
    # A log's twin tells its filters the grade the real log's are told (its run.toml's).
    twin = route is not None and sc.sensor == "log"
    grade = sc.grade or (logs[0].grade if logs else route.grade if twin else "paper")
    for key, value in (
        ("data", data),
        ("train_data", train),
        ("family", family),
        ("grade", grade),
        ("_logs", logs),
        ("_route", route),
        ("_train_logs", train_logs),
    ):
        object.__setattr__(sc, key, value)


def _known(sc, traj, start, leaky):
    """Episode fields a user of the IMU knows: the initial state and its sigma, the mounting,
    the ENU origin, the datasheet with the terms a suite switched off zeroed, and the kind of
    vehicle."""
    return dict(
        initial_state=start.state,
        initial_sigma=start.sigma,
        mounting=start.mounting,
        origin_lla=traj.origin_lla,
        grade=get_grade(sc.grade).active(sc.terms),
        vehicle=sc.vehicle,
        leaky=leaky,
    )


class _Inputs(NamedTuple):
    """A run's simulated or recorded inputs, before the protocol places its split or outages."""

    traj: Trajectory  # the truth at the IMU rate
    meas: ImuData
    epochs: np.ndarray  # indices into traj of the position epochs
    fixes: GnssFixes  # at every epoch
    ins: NavSolution  # free INS from the Start, at the epochs
    start: Start
    gnss_stats: dict


def _simulate(scenario, root):
    """The _Inputs of one seed tree: the family's trajectory, or a log's route, with the
    grade's errors and the scenario's realism."""
    from ..nav.strapdown import mechanize

    sc = scenario
    grade = get_grade(sc.grade)
    car = road = None
    if sc._route is not None:
        from ..data.recorded import route

        traj = route(sc.family.removeprefix("log:"), sc.imu_rate_hz, sc.duration_s)
        parked = np.linalg.norm(traj.vel_enu, axis=1) < PARKED_MPS
        rest_s = traj.t[int(np.argmin(parked))] - traj.t[0] if parked[0] else 0.0
    else:
        realistic = sc.realistic("vehicle")
        car = draw_car(root) if realistic and sc.vehicle == "ground" else None
        road = draw_road(root) if car is not None else None
        turbulence = sc.turbulence if realistic and sc.vehicle == "air" else None
        # Table 3's warm-up: the IMU is powered and left still before the vehicle moves.
        traj = make_trajectory(
            sc.family,
            sc.duration_s,
            sc.imu_rate_hz,
            root,
            stationary_s=grade.warmup_s,
            car=car,
            turbulence=turbulence,
            road=road,
        )
        rest_s = 0.0 if FAMILIES[sc.family].starts_moving else grade.warmup_s
    speed = np.linalg.norm(traj.vel_enu[1:], axis=1)  # at the IMU samples, traj.t[1:]
    # A realistic car carries its road's vibration, as rough as the road's class: the
    # vehicle's, not the sensor's; elsewhere 'vibration' is the opt-in unmodelled term.
    unmodelled, gain = sc.unmodelled, 1.0
    if road is not None:
        unmodelled, gain = check_unmodelled({*unmodelled, "vibration"}), road.vibration_gain
    meas = corrupt(
        ideal_imu(traj),
        sc.sensor_grade,
        root,
        terms=None if sc.sensor == "log" else sc.terms,  # a described IMU: all it describes
        unmodelled=unmodelled,
        speed_mps=speed,
        vibration_gain=gain,
    )
    epochs = sc.step * np.arange(1, sc.n_epochs + 1)
    fixes, stats = make_fixes(traj.t[epochs], traj.enu[epochs], root, sc.gnss_errors())
    mounting = None
    if sc.vehicle == "ground":
        mounting = measured_mounting(car, root) if car is not None else Mounting()
    start = _start(sc, traj, meas, fixes, grade.active(sc.terms), root, mounting, rest_s)
    nav = mechanize(meas, start.state, traj.origin_lla)
    return _Inputs(traj, meas, epochs, fixes, nav.select(epochs), start, stats)


def _start(sc, traj, meas, fixes, grade, root, mounting, rest_s):
    """The state the methods start from. Ideal: the true one. Realistic (an alignment, Groves
    2013, sec. 14.2 and 16.1.4): roll and pitch levelled from the mean specific force over the
    standstill of ``rest_s`` that the user makes (the warm-up of Table 3; or LEVEL_S of data
    where the vehicle starts moving, its accelerations then in the error), heading from an
    external source of sigma ``initial_heading_sigma_deg`` (a MEMS gyro cannot find north,
    and a crabbing aircraft's course is not its heading; the 'alignment' stream), velocity
    zero at rest or the receiver's Doppler velocity, position the first fix carried back to
    the start; the sigma says so."""
    true = traj.initial_state()
    if not sc.realistic("start"):
        return Start(true, IDEAL_START_SIGMA, mounting)
    from ..nav.earth import enu_to_lla
    from ..nav.rotation import quat_from_euler

    gen = rng(root, "alignment")
    at_rest = rest_s > 0.0
    n_level = max(int(round((rest_s if at_rest else LEVEL_S) * sc.imu_rate_hz)), 1)
    f_b = np.mean(meas.accel[:n_level], axis=0)
    roll = np.arctan2(f_b[1], f_b[2])  # f^b = C_bn (0, 0, g) = g (-sin p, cos p sin r, cos p cos r)
    pitch = np.arctan2(-f_b[0], np.hypot(f_b[1], f_b[2]))
    heading_sigma = np.deg2rad(sc.initial_heading_sigma_deg)
    yaw = traj.euler[0, 2] + heading_sigma * gen.standard_normal()
    vel_sigma = REST_VELOCITY_SIGMA_MPS if at_rest else GNSS_VELOCITY_SIGMA_MPS
    vel = np.zeros(3) if at_rest else true.vel_enu + vel_sigma * gen.standard_normal(3)
    first = int(np.argmax(fixes.available))
    enu = fixes.enu[first] - vel * (fixes.t[first] - true.t)
    lla = enu_to_lla(enu[None], traj.origin_lla)[0]
    # The levelling's error: the accelerometer's bias and misalignment (which turns gravity
    # into the level axes) and, moving, the vehicle's own acceleration, as large as the
    # specific force's spread over the first LEVEL_SPREAD_S (one second's mean does not
    # average a gust of a few seconds away).
    n_spread = int(round(LEVEL_SPREAD_S * sc.imu_rate_hz))
    spread = 0.0 if at_rest else np.linalg.norm(np.std(meas.accel[:n_spread], axis=0))
    bias = np.hypot(np.hypot(grade.accel.bias, grade.accel.bias_instability), spread)
    tilt = np.hypot(bias / G0, grade.accel.misalignment)
    sigma = np.concatenate(
        [fixes.sigma_enu[first], np.full(3, vel_sigma), [tilt, tilt, heading_sigma]]
    )
    state = NavState(true.t, lla, vel, np.array(quat_from_euler(roll, pitch, yaw)))
    return Start(state, sigma, mounting)


def _recorded(folder, scenario):
    """Reference, IMU, position epochs, fixes, Start (the reference's first state) and free
    INS of a recorded log."""
    from ..data.recorded import recorded_inputs
    from ..nav.strapdown import mechanize

    sc = scenario
    traj, meas, epochs, fixes = recorded_inputs(folder, sc.imu_rate_hz, sc.step, sc.duration_s)
    mounting = Mounting() if sc.vehicle == "ground" else None
    start = Start(traj.initial_state(), IDEAL_START_SIGMA, mounting)
    nav = mechanize(meas, start.state, traj.origin_lla)
    return _Inputs(traj, meas, epochs, fixes, nav.select(epochs), start, {})


def build_run(scenario, seed, salt=None):
    """Simulate one run of a scenario (trajectory, IMU errors, free INS, fixes, split or
    outages), or read it from its recorded log ``seed``.

    Every draw comes from the seed tree rooted at ``root_seed(seed, salt)``: a suite salt
    hides the seed from the methods (insbench.sim.seeding). A recorded log too short for the
    protocol raises NotApplicable: its run is skipped with that reason.
    """
    sc = scenario
    root = root_seed(seed, salt)
    if sc.data:
        if not 0 <= seed < len(sc.data):
            raise InputError(
                f"seed = {seed}: the scenario has {len(sc.data)} logs (seeds 0 to "
                f"{len(sc.data) - 1})"
            )
        try:
            sc = sc.for_log(seed)
        except InputError as exc:
            raise NotApplicable(
                f"log {sc.data[seed]}: {exc} (a short log needs the protocol's spans set to "
                "fit it: docs/data.md, 'Short logs')"
            ) from None
        inputs = _recorded(sc.data[0], sc)
    else:
        inputs = _simulate(sc, root)
    traj, epochs = inputs.traj, inputs.epochs
    outages, train_idx, test_idx, fixes = sc.rules.place(sc, root, traj.t[epochs], inputs.fixes)
    return Run(
        sc,
        int(seed),
        traj,
        inputs.meas,
        epochs,
        train_idx,
        test_idx,
        fixes,
        inputs.ins,
        root,
        outages,
        inputs.start,
        salt,
        inputs.gnss_stats,
    )


@functools.lru_cache(maxsize=1)
def training_runs(scenario, salt=None, draw=0):
    """The cross-training set of an outage scenario: ``n_train_runs`` aided runs of its
    family and grade from the training seed stream of training draw ``draw``
    (insbench.sim.seeding.training_root: each draw an independent set), each
    with its own IMU unit, every fix, and its reference trajectory at the IMU rate, as a
    dataset's reference system gives it; on recorded logs, one run per training log (its
    recorded sensors and reference), or with ``train = "sim"`` ``n_train_runs`` simulated
    twins of the training logs in turn (their routes, each IMU its log's own description);
    on a route, the runs are simulated on the training logs' routes in turn (the draws of
    recorded logs share them and differ in their models' initialisation only). Built once
    per scenario and draw in a process. A scenario on recorded logs or a route without
    training logs has none: learned methods are not applicable there (its own logs are
    scored, never trained on)."""
    sc = scenario
    if (sc.data or sc._route is not None) and not sc.train_data:
        raise NotApplicable(
            "the scenario runs on recorded logs and names no train_data: a "
            "learned method has nothing it may train on"
        )
    if sc.data and sc.train != "sim":
        return tuple(
            _training_log(replace(sc, data=(folder,), train_data=(), duration_s=None))
            for folder in sc.train_data
        )
    out = []
    for k in range(sc.n_train_runs):
        train_sc = sc
        if sc.train_data:
            # Trained on whole routes: no outage is placed, so the paper protocol's checks;
            # "sim": each the twin of a training log, the IMU its own description's.
            route = sc.train_data[k % len(sc.train_data)]
            train_sc = replace(
                sc,
                protocol=PAPER.name,
                family=f"log:{route}",
                train_data=(),
                data=(),
                duration_s=None,
                train="cross",
                sensor="log" if sc.train == "sim" else sc.sensor,
            )
        traj, meas, epochs, fixes, ins, start, _ = _simulate(train_sc, training_root(k, salt, draw))
        known = _known(sc, traj, start, leaky=False)
        # The reference is position, velocity and attitude: not the vehicle's build.
        out.append(
            Episode(
                traj.t[epochs],
                ins,
                replace(meas, errors=None),
                fixes=fixes,
                reference_traj=traj.select(slice(None)),
                **known,
            )
        )
    return tuple(out)


@functools.lru_cache(maxsize=MAX_TRAIN_RUNS)
def _training_log(scenario):
    """The training episode of the one recorded log of ``scenario`` (its whole length): read
    once per process, whichever scored log it trains for."""
    traj, meas, epochs, fixes, ins, start, _ = _recorded(scenario.data[0], scenario)
    return Episode(
        traj.t[epochs],
        ins,
        meas,
        fixes=fixes,
        reference_traj=traj,
        **_known(scenario, traj, start, leaky=False),
    )
