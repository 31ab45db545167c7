"""Windows of free-INS positions, their targets and the normaliser, for window regressors.

The seed paper maps INS positions to reference positions. A window regressor reads, for each
epoch it corrects, the last ``window`` INS ENU positions ending at that epoch (never a later
one) and outputs the position at that epoch:

- ``features = "absolute"`` (the paper's mapping): input the raw window, target the aiding
  fix itself.
- ``features = "relative"`` (translation invariant): input the window minus its last sample,
  target the correction ``fix - ins`` at that epoch; the estimate adds it back to the INS.

Windows that would reach back before the first INS epoch are left-padded with that first
epoch (edge padding), so every epoch of a span gets a window of full length without looking
ahead. Inputs and targets are standardised per ENU axis with statistics of the training
windows and targets alone; predicting never refits them.

``WindowMethod`` holds the fit / predict plumbing shared by every regressor on these windows
(the ConvNets and ridge), so they differ only in the model that maps normalised windows to
normalised targets.
"""

import numpy as np

from ..protocol.api import Estimate, Method, check_fitted
from ..validation import InputError, require_choice

FEATURES = ("absolute", "relative")
N_AXES = 3  # East, North, Up: the channels of a window and the outputs
MAX_WINDOW = 4096  # epochs: over an hour at 1 Hz; longer windows only fill memory


def window_indices(ins_index, window):
    """Indices into the INS series of the window ending at each epoch.

    Parameters
    ----------
    ins_index : (M,) int
        Index into the INS series of each epoch to correct.
    window : int
        Window length W, epochs.

    Returns
    -------
    (M, W) int
        Row m holds ``ins_index[m] - W + 1 ... ins_index[m]``, clipped at 0: epochs before the
        start of the INS repeat its first sample.
    """
    offsets = np.arange(1 - window, 1)
    return np.maximum(np.asarray(ins_index)[:, None] + offsets, 0)


def make_windows(episode, window, features="absolute"):
    """Input windows of an episode's epochs and the reference each estimate is relative to.

    Parameters
    ----------
    episode : Episode
        Any span; only ``episode.ins`` up to each epoch is read.
    window : int
        Window length W, epochs.
    features : {"absolute", "relative"}

    Returns
    -------
    windows : (M, W, 3) float64, m
        INS ENU positions, oldest first; minus the last sample for ``"relative"``.
    base : (M, 3) float64, m
        What the regressor's output is added to: zeros for ``"absolute"`` (the output is the
        position), the INS position at the epoch for ``"relative"`` (the output is a
        correction).
    """
    require_choice("features", features, FEATURES)
    enu = np.asarray(episode.ins.enu, dtype=np.float64)
    windows = enu[window_indices(episode.ins_index, window)]
    last = windows[:, -1, :]
    if features == "absolute":
        return windows, np.zeros_like(last)
    return windows - last[:, None, :], last.copy()


def training_set(episode, window, features="absolute"):
    """Windows and targets of a training episode's epochs that have a fix.

    Parameters
    ----------
    episode : Episode
        Training episode (``episode.fixes`` set).
    window : int
        Window length W, epochs.
    features : {"absolute", "relative"}

    Returns
    -------
    windows : (M', W, 3) float64, m
        As :func:`make_windows`, for the M' epochs whose fix is available, in time order.
    targets : (M', 3) float64, m
        Fix minus ``base``: the fix itself (absolute) or the correction fix - INS (relative).
    """
    if episode.fixes is None:
        raise InputError("training episode: has no fixes, nothing to learn positions from")
    windows, base = make_windows(episode, window, features)
    keep = np.asarray(episode.fixes.available, dtype=bool)
    if not keep.any():
        raise InputError("training episode: no epoch has an available fix")
    targets = np.asarray(episode.fixes.enu, dtype=np.float64) - base
    return windows[keep], targets[keep]


class Normaliser:
    """Per-channel standardisation of windows and targets, fitted on training data only.

    Attributes (after ``fit``)
    --------------------------
    input_mean_, input_std_ : (C,)
        Mean and standard deviation of every sample of every training window, per input
        channel (one scale per channel, as a convolution over time expects): per ENU axis, m,
        for the paper's windows.
    target_mean_, target_std_ : (k,)
        The same for the training targets.
    """

    def fit(self, windows, targets, target_scale=None):
        """Fit on training windows (M, W, C) and targets (M, k); returns self. With a
        ``target_scale`` (k,) the targets are zero-mean by assumption and only divided by it
        (a residual whose variance is learned, its mean fixed at zero)."""
        windows = np.asarray(windows, dtype=np.float64)
        samples = windows.reshape(-1, windows.shape[-1])
        self.input_mean_, self.input_std_ = samples.mean(axis=0), _safe_std(samples)
        targets = np.asarray(targets, dtype=np.float64)
        if target_scale is None:
            self.target_mean_, self.target_std_ = targets.mean(axis=0), _safe_std(targets)
        else:
            self.target_mean_ = np.zeros(targets.shape[1])
            self.target_std_ = np.asarray(target_scale, dtype=np.float64)
        return self

    def inputs(self, windows):
        """Standardised windows, same shape as given, dimensionless."""
        return (windows - self.input_mean_) / self.input_std_

    def targets(self, targets):
        """Standardised targets (M, k), dimensionless."""
        return (targets - self.target_mean_) / self.target_std_

    def inverse_targets(self, scaled):
        """Targets (M, k), in their units, from standardised ones."""
        return np.asarray(scaled, dtype=np.float64) * self.target_std_ + self.target_mean_


CONSTANT_STD = 1e-9  # below any physical channel's spread (metres, m/s, rad/s, degC)


def _safe_std(x):
    """Standard deviation per column; 1 where a column is constant to rounding (the last
    sample of a relative window; a land vehicle's lateral velocity in exact references), so
    standardising it leaves its rounding noise as it is instead of blowing it up to unit
    spread."""
    std = x.std(axis=0)
    return np.where(std > CONSTANT_STD, std, 1.0)


class WindowMethod(Method):
    """Base of methods that regress the position at an epoch on the INS window ending there.

    Subclasses set ``window`` and ``features`` in ``__init__`` and implement
    ``_fit_scaled(x, y)`` (standardised windows (M, W, 3) and targets (M, 3), returns a dict
    of training records) and ``_predict_scaled(x)`` (returns standardised outputs (M, 3) and
    a dict of inference records). The paper protocol's mapping: the outage protocol has no
    reading of it (its learned methods are built for that protocol, docs/methods.md).
    """

    protocols = ("paper",)
    learns = True
    role = "learned"

    def fit(self, train):
        """Build the training windows, fit the normaliser on them and the model; returns self."""
        windows, targets = training_set(train, self.window, self.features)
        self.normaliser_ = Normaliser().fit(windows, targets)
        self.train_info_ = self._fit_scaled(
            self.normaliser_.inputs(windows), self.normaliser_.targets(targets)
        )
        return self

    def predict(self, test):
        """ENU positions (M, 3) m at test.t from the INS windows ending there."""
        check_fitted(self, "normaliser_")
        windows, base = make_windows(test, self.window, self.features)
        scaled, info = self._predict_scaled(self.normaliser_.inputs(windows))
        enu = base + self.normaliser_.inverse_targets(scaled)
        return Estimate(enu=enu, info={**self.train_info_, **info})

    def _fit_scaled(self, x, y):
        raise NotImplementedError

    def _predict_scaled(self, x):
        raise NotImplementedError
