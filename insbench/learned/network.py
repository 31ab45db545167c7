"""The Table 2 networks as torch modules, and their trainer: the torch code of the ConvNet
methods (insbench.learned.convnet, insbench.learned.gaussian), which import it when they train
or predict.

The layers run channels-last, (batch, time, channels): a convolution is then one matrix
product of the K time-shifted copies of its input with a (K C_in, C_out) weight, which on
the developers' AMX machine trains the deep net about 20 % faster than ``nn.Conv1d``
(oneDNN) does, and 1.7x faster in float32 on an AMD EPYC (AVX2). It is the same operation
with the same parameter count and default initialisation.
"""

import copy
import time
from contextlib import contextmanager

import numpy as np
import torch
from torch import nn

from ..validation import InputError, require_choice
from .architectures import KERNEL, POOL, architecture
from .features import N_AXES
from .precision import TRAINED

INFERENCE_BATCH = 256  # windows per forward pass when predicting; no gradients, so large


@contextmanager
def autocast(precision):
    """The block's forward passes in the training precision (insbench.learned.precision:
    bfloat16 autocast with float32 master weights, optimiser state and loss; "float32": a
    no-op)."""
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bfloat16"):
        yield


class TimeConv(nn.Linear):
    """1-D convolution over time, kernel KERNEL, stride 1, zero "same" padding, on
    channels-last input (batch, time, c_in) -> (batch, time, c_out).

    The weight (c_out, KERNEL * c_in) holds kernel tap j in columns j c_in ... (j+1) c_in - 1;
    nn.Linear's default initialisation draws it with fan-in KERNEL * c_in, as nn.Conv1d does.
    """

    def __init__(self, c_in, c_out):
        super().__init__(KERNEL * c_in, c_out)

    def forward(self, x):
        length, half = x.shape[1], KERNEL // 2
        padded = nn.functional.pad(x, (0, 0, half, half))
        taps = torch.cat([padded[:, j : j + length] for j in range(KERNEL)], dim=2)
        return super().forward(taps)


class TimePool(nn.Module):
    """Max over non-overlapping runs of POOL time steps, channels-last; a trailing odd step
    is dropped, as MaxPool1d's floor mode does."""

    def forward(self, x):
        batch, length, channels = x.shape
        steps = length // POOL
        return x[:, : steps * POOL].reshape(batch, steps, POOL, channels).amax(dim=2)


def build_network(depth, window, n_in=N_AXES, n_out=N_AXES):
    """The Table 2 network of a depth for windows of W epochs.

    Parameters
    ----------
    depth : {"shallow", "medium", "deep"}
    window : int
        Window length W, epochs; at least ``2 ** (number of pools)`` (4, 4, 16).
    n_in, n_out : int
        Input channels and outputs: 3 and 3 for the paper's ENU windows and positions; the
        outage protocol's IMU windows have more channels, and its Gaussian heads output a
        mean and a log-variance per axis.

    Returns
    -------
    torch.nn.Sequential
        Maps (batch, W, n_in) standardised windows (oldest epoch first) to (batch, n_out)
        standardised outputs. Convolutions use same padding, so only the pools shorten the
        time axis (by floor division).
    """
    arch, window = architecture(depth, window)
    layers, channels, length = [], n_in, window
    for block in arch.conv_blocks:
        for filters in block:
            layers += [TimeConv(channels, filters), nn.ReLU()]
            channels = filters
        layers.append(TimePool())
        length //= POOL
    layers.append(nn.Flatten())
    width = channels * length
    for units in arch.fc:
        layers += [nn.Linear(width, units), nn.ReLU()]
        width = units
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


@contextmanager
def torch_threads(n_threads):
    """Run the block with n_threads intra-op threads, then restore the previous count (the
    setting is process-wide and a worker may run other methods afterwards)."""
    before = torch.get_num_threads()
    torch.set_num_threads(int(n_threads))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def to_tensor(x):
    """Windows (M, W, C) or targets (M, k) -> contiguous float32 tensor of the same shape
    (windows are already channels-last)."""
    return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))


LOG_VAR_RANGE = (-12.0, 8.0)  # standardised units: sigma from 0.25 % to 55 target sigmas


def gaussian_nll(out, y):
    """Mean Gaussian negative log-likelihood, constant dropped, of targets y (batch, k) under
    the outputs (batch, 2 k): k means, then k log-variances (clamped to LOG_VAR_RANGE so one
    confident outlier cannot send the loss to infinity). Kendall & Gal (2017), eq. (5);
    the loss TLIO trains its displacement covariance with."""
    k = y.shape[1]
    log_var = out[:, k:].clamp(*LOG_VAR_RANGE)
    return 0.5 * (log_var + (y - out[:, :k]) ** 2 * torch.exp(-log_var)).mean()


VARIANCE_DECADES = 3.0  # AI-IMU's bound: a learned variance within 10^(+-3) of its base


def bounded_log_var(out):
    """Natural log-variances, in units of the base variance, from a variance head's raw
    outputs u: log10 var = 3 tanh(u / 3) (Brossard et al. 2020, sec. IV: beta = 3)."""
    return np.log(10.0) * VARIANCE_DECADES * torch.tanh(out / VARIANCE_DECADES)


def zero_mean_nll(out, y):
    """Mean Gaussian negative log-likelihood, constant dropped, of zero-mean targets y
    (batch, k) in units of their base sigma under a variance head's k raw outputs: a
    pseudo-measurement's noise, whose mean the constraint fixes at zero (AI-IMU)."""
    log_var = bounded_log_var(out)
    return 0.5 * (log_var + y**2 * torch.exp(-log_var)).mean()


LOSSES = {"mse": nn.functional.mse_loss, "nll": gaussian_nll, "zero_mean_nll": zero_mean_nll}


def _mean_loss(net, x, y, loss, precision="float32"):
    """Mean loss of net on (x, y), evaluated in inference batches."""
    total = 0.0
    with torch.inference_mode():
        for start in range(0, len(x), INFERENCE_BATCH):
            sl = slice(start, start + INFERENCE_BATCH)
            with autocast(precision):
                out = net(x[sl])
            total += loss(out.float(), y[sl]).item() * len(y[sl])
    return total / len(x)


def make_optimiser(net, learning_rate):
    """Adam on net's parameters. The fused CPU kernel updates each tensor in one pass; the
    default multi-tensor one spends a quarter of the deep net's step in separate sqrt and
    div passes over its 11 M parameters."""
    return torch.optim.Adam(net.parameters(), lr=learning_rate, fused=True)


def train_epoch(
    net, optimiser, x, y, order, batch_size, loss=nn.functional.mse_loss, precision="float32"
):
    """One pass of minibatch steps over tensors x (M, W, C), y (M, k) in the given order
    (M,) of sample indices, forward passes in ``precision`` (TRAINED); returns the mean
    training loss of the pass and leaves net in eval mode."""
    net.train()
    total = 0.0
    for batch in torch.from_numpy(np.asarray(order)).split(batch_size):
        optimiser.zero_grad(set_to_none=True)
        with autocast(precision):
            out = net(x[batch])
        loss_value = loss(out.float(), y[batch])
        loss_value.backward()
        optimiser.step()
        total += loss_value.item() * len(batch)
    net.eval()
    return total / len(order)


def train_network(
    net,
    x,
    y,
    *,
    max_epochs,
    patience,
    batch_size=64,
    learning_rate=1e-3,
    val_fraction=0.2,
    seed=0,
    loss="mse",
    precision="float32",
):
    """Fit net to standardised windows and targets with Adam and early stopping.

    The last ``val_fraction`` of the samples (the latest epochs: the data are in time order)
    is held out for validation; the rest is shuffled every epoch. Training stops after
    ``patience`` epochs without a new best validation loss, or at ``max_epochs``, and the
    weights of the best epoch are restored.

    Parameters
    ----------
    net : torch.nn.Module
        float32 network mapping (batch, W, C) to (batch, k) ("mse") or (batch, 2 k) ("nll");
        trained in place.
    x : (M, W, C) array
        Standardised windows, in time order.
    y : (M, k) array
        Standardised targets.
    max_epochs, patience : int
        Passes over the training part at most; passes without improvement before stopping.
    batch_size : int
        Windows per Adam step.
    learning_rate : float
        Adam step size.
    val_fraction : float
        Share of the samples, taken from the end, used for validation (at least one).
    seed : int
        Seed of the shuffling.
    loss : {"mse", "nll", "zero_mean_nll"}
        Mean squared error (the paper's), the Gaussian negative log-likelihood of a mean
        and log-variance head (``gaussian_nll``), or of a variance head (``zero_mean_nll``).
    precision : {"float32", "bfloat16"}
        Precision of the forward passes, training and validation (insbench.learned.precision);
        the weights, the optimiser and the loss stay float32.

    Returns
    -------
    dict
        ``train_wall_s`` and ``train_cpu_s`` (wall and process CPU time of the loop, s),
        ``epochs_run``, ``best_epoch`` (1-based), ``initial_val_loss`` (before the first
        step), ``best_val_loss`` (the loss on standardised targets), ``val_loss`` and
        ``train_loss`` (per epoch; the training loss is the mean over the pass's steps),
        ``n_train`` and ``n_val`` (windows).
    """
    n = len(x)
    n_val = max(1, int(round(val_fraction * n)))
    if n - n_val < 1:
        raise InputError(
            f"training episode: {n} window(s) with a fix; need at least 2 to hold out a "
            f"validation tail of val_fraction = {val_fraction}"
        )
    loss_fn = LOSSES[require_choice("loss", loss, tuple(LOSSES))]
    require_choice("precision", precision, TRAINED)
    x, y = to_tensor(x), to_tensor(y)
    x_fit, y_fit, x_val, y_val = x[:-n_val], y[:-n_val], x[-n_val:], y[-n_val:]
    shuffle = np.random.default_rng(seed)
    optimiser = make_optimiser(net, learning_rate)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    initial = _mean_loss(net, x_val, y_val, loss_fn, precision)
    # The untrained weights are no candidate: the best *trained* epoch is restored, so a run
    # never scores a random initialisation (validation worse than at the start shows in
    # best_val_loss > initial_val_loss instead).
    best, best_state, best_epoch, history, train_loss = np.inf, None, 0, [], []
    for epoch in range(1, max_epochs + 1):
        order = shuffle.permutation(len(x_fit))
        train_loss.append(
            train_epoch(net, optimiser, x_fit, y_fit, order, batch_size, loss_fn, precision)
        )
        history.append(_mean_loss(net, x_val, y_val, loss_fn, precision))
        if history[-1] < best:
            best, best_epoch = history[-1], epoch
            best_state = copy.deepcopy(net.state_dict())
        elif epoch - best_epoch >= patience:
            break
    net.load_state_dict(best_state)
    return {
        "train_wall_s": time.perf_counter() - wall0,
        "train_cpu_s": time.process_time() - cpu0,
        "epochs_run": len(history),
        "best_epoch": best_epoch,
        "initial_val_loss": initial,
        "best_val_loss": best,
        "val_loss": history,
        "train_loss": train_loss,
        "n_train": len(x_fit),
        "n_val": n_val,
    }


def predict_network(net, x):
    """Outputs (M, k) float64 of net for standardised windows x (M, W, C), in float32, and
    the inference time per window, ms (wall, batches of INFERENCE_BATCH).

    Several windows run in batches padded to INFERENCE_BATCH: every product then has the
    same shape, so a window's output does not depend on how many windows follow it (a matrix
    product's blocking, and so its rounding, depends on its shape). That keeps a prediction
    on a prefix of an episode bit-identical to the same epochs' prediction on the whole. A
    single window (the filter's pseudo-measurement at one epoch) always runs alone, which is
    as invariant and 256 times cheaper (``predict_single``).
    """
    x = to_tensor(x)
    n = len(x)
    pad = -n % INFERENCE_BATCH if n > 1 else 0
    if pad:
        x = torch.cat([x, x.new_zeros((pad, *x.shape[1:]))])
    net.eval()
    start = time.perf_counter()
    with torch.inference_mode():
        out = torch.cat([net(chunk) for chunk in x.split(INFERENCE_BATCH)])[:n]
    ms = 1e3 * (time.perf_counter() - start) / max(n, 1)
    return out.numpy().astype(np.float64), ms


def predict_single(net, x):
    """Outputs (1, k) float64 of net for one window x (1, W, C) in float32: the filter's
    pseudo-measurement, once a second of an outage, where ``predict_network``'s batching and
    timing cost a tenth of the forward pass (medium net, AMD EPYC, one thread)."""
    net.eval()
    with torch.inference_mode():
        return net(to_tensor(x)).numpy().astype(np.float64)
