"""convnet-{shallow,medium,deep}-coast and ridge-coast: the ``ekf`` coasting through an outage,
corrected by a learned prediction of the position error it has accumulated since the outage
started (the outage-bridging literature's reading: a network that maps the INS solution
during an outage to its error, trained on outages cut into recorded runs).

Input at an outage epoch: the last ``window`` epochs of the coasting solution up to it (the
start state repeats before the outage), per epoch the position relative to the outage start
(3, ENU m), the velocity (3, ENU m/s), the time since the start (s), and the mean measured
angular rate and specific force (6, body axes) and temperature (degC; 0 where the IMU reports
none) over the epoch: 14 channels. The temperature is there because a temperature-driven bias
is what the filter's constant-bias model gets wrong in a way a regressor could learn. Output: the
coasting filter's ENU position error there (m) and its variance; the estimate is the coasting
position minus the predicted error, its covariance the predicted variance.

Training outages: in each cross-training run, outages of ``horizon_s`` (the longest the
protocol scores) after ``convergence_s``, each after at least 120 s of aiding with a start
jitter of up to 60 s, in ``placements`` independent placements; the ``ekf`` runs through them
with their fixes withheld, and the training run's reference trajectory gives the error every
``sample_s`` s of each outage. An error at time tau into a long outage is the error at tau of
any shorter one from the same start, so one horizon trains every length.

The navigation kernels (numba) are imported where the filter coasts, so the methods load and
instantiate without them.
"""

from dataclasses import replace

import numpy as np

from insbench.filters.coasting import coasting

from ..protocol.api import Estimate, NotApplicable, in_outage
from ..validation import require_count, require_positive, require_range
from .architectures import ARCHITECTURES
from .gaussian import OutageLearner
from .rows import make_rows

N_CHANNELS = 14
AGE = 6  # the channel of the time since the outage began
MIN_AGE_SCALE_M = 1e-3  # the age scale's floor: errors under a millimetre are not resolved
_last_set = {}  # the last training set built, with the training runs it was built from
_GAP_S, _JITTER_S = 120.0, 60.0  # the outage protocol's defaults (docs/protocol.md)


def coast_windows(episode, enu, vel, rows, first, window):
    """Input windows (M, window, 14) at every outage epoch (the rows but each outage's start),
    in row order, from the coasting solution of ``coasting``."""
    imu = episode.imu
    n = np.searchsorted(imu.t, rows + 1e-9)  # samples up to each row's time
    temperature = np.zeros(len(imu)) if imu.temperature is None else imu.temperature
    sums = [
        np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
        for x in (imu.gyro, imu.accel, temperature[:, None])
    ]
    out = []
    for j in range(len(first) - 1):
        a, b = first[j], first[j + 1]
        # Each row's IMU mean covers the samples since the previous row; the start row's the
        # same number of samples before it.
        lo = np.concatenate([[2 * n[a] - n[a + 1] if b > a + 1 else n[a] - 1], n[a : b - 1]])
        lo = np.clip(lo, 0, None)
        width = np.maximum(n[a:b] - lo, 1)[:, None]
        means = [(s[n[a:b]] - s[lo]) / width for s in sums]
        channels = np.concatenate(
            [enu[a:b] - enu[a], vel[a:b], (rows[a:b] - rows[a])[:, None], *means], axis=1
        )
        idx = np.maximum(np.arange(1, b - a)[:, None] + np.arange(1 - window, 1), 0)
        out.append(channels[idx])
    return np.concatenate(out) if out else np.zeros((0, window, N_CHANNELS))


class CoastError(OutageLearner):
    """``ekf`` coasting minus a learned prediction of its error; the rows fix the regressor.

    Parameters
    ----------
    window : int
        Epochs of the coasting solution per input window (32).
    horizon_s : float
        Length of the training outages, s (300).
    sample_s : float
        Spacing of the training samples inside each training outage, s (5).
    placements : int
        Independent outage placements per training run (2).
    convergence_s : float
        Aiding before the first training outage, s (300).
    max_epochs, patience, batch_size, learning_rate : int, int, int, float
        The ConvNets' training: 30, 3, 64, 1e-3 (early stopping decides).
    precision : {"auto", "float32", "bfloat16"}
        Precision of the ConvNets' training forward passes (bf16 autocast with float32
        weights, or float32); "auto": float32 on every CPU (insbench.learned.precision).
    val_fraction : float
        Share of the training samples, from the last training runs, held out (0.2).
    random_state, n_threads : int
        Seed of the placements, the initialisation and the shuffling; torch threads.
    """

    n_in, n_out = N_CHANNELS, 3
    # float32: under bf16 their errors moved by more than the seed-to-seed spread in 51 of
    # 120 paired cells (docs/results.md), so the speed-up is not kept for them.
    bf16_models = ()

    def __init__(
        self,
        window=32,
        horizon_s=300.0,
        sample_s=5.0,
        placements=2,
        convergence_s=300.0,
        max_epochs=30,
        patience=3,
        batch_size=64,
        learning_rate=1e-3,
        val_fraction=0.2,
        precision="auto",
        random_state=0,
        n_threads=1,
    ):
        self._set_sampling(window, horizon_s, sample_s, placements, convergence_s)
        self.max_epochs, self.patience, self.batch_size = max_epochs, patience, batch_size
        self.learning_rate, self.val_fraction = learning_rate, val_fraction
        self.precision, self.random_state, self.n_threads = precision, random_state, n_threads
        self._check_training(
            max_epochs, patience, batch_size, learning_rate, val_fraction, None, precision
        )

    def _set_sampling(self, window, horizon_s, sample_s, placements, convergence_s):
        self.window = require_count(
            "window", window, ARCHITECTURES["deep"].min_window, "the deep net's four pools"
        )
        self.horizon_s = require_positive("horizon_s", horizon_s)
        self.sample_s = require_positive("sample_s", sample_s)
        self.placements = require_count("placements", placements)
        self.convergence_s = require_range("convergence_s", convergence_s, 0.0, np.inf)

    def training_outages(self, episode, gen):
        """Outages (n, 2) of horizon_s in a training run, starting on its epoch grid."""
        out, earliest = [], episode.t[0] + self.convergence_s
        while True:
            k = np.searchsorted(episode.t, earliest + gen.uniform(0.0, _JITTER_S) - 1e-9)
            if k >= len(episode.t) or episode.t[k] + self.horizon_s > episode.t[-1] + 1e-9:
                return np.array(out, dtype=float).reshape(-1, 2)
            out.append((episode.t[k], episode.t[k] + self.horizon_s))
            earliest = out[-1][1] + _GAP_S

    def training_set(self, train):
        """Windows at every sample_s of each training outage and the coasting filter's ENU
        error (M, 3) m there, against the run's reference trajectory. The four -coast methods
        of a run build the same set (the filter runs through every training outage): it is
        kept for the next one."""
        key = (
            self.window,
            self.horizon_s,
            self.sample_s,
            self.placements,
            self.convergence_s,
            self.random_state,
        )
        if _last_set.get("key") != key or _last_set.get("train") is not train:
            _last_set.clear()
            _last_set.update(key=key, train=train, data=self._training_set(train))
        return _last_set["data"]

    def _training_set(self, train):
        if any(len(ep.reference_traj) != len(ep.imu) + 1 for ep in train):
            raise NotApplicable(
                f"{self.name}: cuts its own outages into whole training runs with a reference "
                "throughout; the 'within' reading's reference has gaps"
            )
        xs, ys = [], []
        for k, ep in enumerate(train):
            for p in range(self.placements):
                outages = self.training_outages(
                    ep, np.random.default_rng([self.random_state, k, p])
                )
                withheld = in_outage(ep.fixes.t, outages)
                aided = replace(
                    ep, fixes=replace(ep.fixes, available=ep.fixes.available & ~withheld)
                )
                enu, vel, rows, first, epochs = coasting(aided, outages)
                x = coast_windows(aided, enu, vel, rows, first, self.window)
                ref = ep.reference_traj
                truth = ref.enu[np.searchsorted(ref.t, rows[epochs] - 1e-9)]
                since = rows[epochs] - np.repeat(outages[:, 0], np.diff(first) - 1)
                steps = since / self.sample_s
                keep = np.abs(steps - np.round(steps)) < 1e-6
                xs.append(x[keep])
                ys.append((enu[epochs] - truth)[keep])
        return np.concatenate(xs), np.concatenate(ys)

    def _fit_on(self, x, y, set_s=np.nan):
        """Fit the age scale, the regressor on the errors in its units, and the shrinkage on
        the validation tail.

        The coasting error grows from centimetres at 1 s to kilometres at 300 s: standardised
        globally, the short outages' targets are all but zero and the loss is the long ones'.
        So each target is divided by the typical error at its age into the outage (the RMS
        per axis of the training errors at that age, ``age_scale``), and the prediction,
        multiplied back, is shrunk towards zero (no correction) by the factor per axis in
        [0, 1] that minimises the squared error on the validation tail: a model without skill
        there corrects nothing.
        """
        age = x[:, -1, AGE]
        self.age_s_, self.age_scale_ = age_table(age, y)
        scale = self.scale_at(age)
        super()._fit_on(x, y / scale, set_s)
        n_val = max(1, int(round(self.val_fraction * len(x))))
        guess, _ = self.predict_targets(x[-n_val:])
        truth = y[-n_val:] / scale[-n_val:]
        fit = np.sum(truth * guess, axis=0) / np.maximum(np.sum(guess**2, axis=0), 1e-300)
        self.shrink_ = np.clip(fit, 0.0, 1.0)
        self.train_info_ = {**self.train_info_, "shrink": self.shrink_.tolist()}

    def scale_at(self, age):
        """The typical coasting error (M, 3) m at ages (M,) s into an outage: the age table
        interpolated, and linear in the age below its first entry (a velocity error's)."""
        age = np.asarray(age, dtype=float)
        out = np.column_stack(
            [np.interp(age, self.age_s_, self.age_scale_[:, j]) for j in range(3)]
        )
        early = age < self.age_s_[0]
        out[early] = self.age_scale_[0] * (age[early] / self.age_s_[0])[:, None]
        return np.maximum(out, MIN_AGE_SCALE_M)

    def model_state(self):
        import torch

        return {
            **super().model_state(),
            "coast": {
                "age_s": torch.from_numpy(self.age_s_),
                "age_scale": torch.from_numpy(self.age_scale_),
                "shrink": torch.from_numpy(self.shrink_),
            },
        }

    def load_model_state(self, state):
        self.age_s_, self.age_scale_, self.shrink_ = (
            state["coast"][k].numpy() for k in ("age_s", "age_scale", "shrink")
        )
        return super().load_model_state(state)

    def predict(self, test):
        enu, vel, rows, first, epochs = _coasting_once(test)
        x = coast_windows(test, enu, vel, rows, first, self.window)
        scaled, var = self.predict_targets(x)
        scale = self.scale_at(x[:, -1, AGE])
        error = self.shrink_ * scaled * scale
        cov = np.zeros((len(var), 3, 3))
        cov[:, range(3), range(3)] = var * scale**2
        return Estimate(enu=enu[epochs] - error, cov=cov, info=dict(self.train_info_))


def age_table(age, error):
    """The RMS per axis (K, 3) m of the training errors (M, 3) at each of the K distinct
    ages (M,) s they were sampled at, and those ages (K,), sorted."""
    ages, which = np.unique(np.round(age, 6), return_inverse=True)
    rms = np.sqrt(np.array([np.mean(error[which == k] ** 2, axis=0) for k in range(len(ages))]))
    return ages, rms


# The coasting solutions of the last two episodes predicted on, most recent last: the test
# episode and the causality audit's cut of it, so the four -coast methods of a run share one.
_recent = []


def _coasting_once(test):
    for k, (episode, out) in enumerate(_recent):
        if episode is test:
            _recent.append(_recent.pop(k))
            return out
    _recent.append((test, coasting(test, test.outages)))
    del _recent[:-2]
    return _recent[-1][1]


class RidgeCoastError(CoastError):
    """``CoastError`` with the linear control, ridge on the flattened window; alpha given, or
    chosen on the validation tail when None."""

    def __init__(
        self,
        window=32,
        horizon_s=300.0,
        sample_s=5.0,
        placements=2,
        convergence_s=300.0,
        alpha=None,
        val_fraction=0.2,
        random_state=0,
        n_threads=1,
    ):
        self._set_sampling(window, horizon_s, sample_s, placements, convergence_s)
        self.alpha, self.val_fraction = alpha, val_fraction
        self.random_state, self.n_threads = random_state, n_threads
        self._check_training(None, None, None, None, val_fraction, alpha)


# ridge-coast, convnet-shallow-coast, -medium-coast, -deep-coast.
make_rows("coast", {"convnet": CoastError, "ridge": RidgeCoastError}, globals())
