"""The seed paper's three ConvNet depths (its Table 2) as 1-D convolutions over time: the
methods that train and run them.

Table 2 gives 3x3 kernels and 2x2 pools, the layout of an image. The network's input is a
window of INS positions: W epochs by 3 ENU axes. A 2x2 pool halves the 3-wide axis
dimension at the first pool, and the deep net's four pools would need it to be at least 16
wide; a 3x3 kernel would mix East, North and Up as if they were neighbouring pixels, when
their order is arbitrary. So the axes are the input channels (every filter sees all three,
as every filter of an image net sees all colour channels) and kernel 3 and pool 2 run over
time: the same filter counts, widths, depths and receptive-field growth as Table 2, on the
one dimension that has neighbours. Table 2's softmax output is for classification; the
paper outputs positions, so the output layer is linear (3 units) and the loss is the MSE of
the standardised positions. docs/methods.md lists every other reading of the paper.

The networks and their trainer are torch code, in insbench.learned.network; the methods
import it when they train or predict, so they load, check their parameters and count their
weights (from Table 2's widths) without torch, which takes seconds to import.
"""

from ..validation import require_choice, require_count, require_positive, require_range
from .architectures import architecture
from .features import FEATURES, N_AXES, WindowMethod
from .precision import check_precision, resolve_precision
from .ridge import RidgeWindow
from .rows import make_rows

# bfloat16 where the CPU runs it natively (insbench.learned.precision): the depths it is
# faster for (one thread, paper protocol, AMX, CPU s per epoch: deep 4.8 -> 2.2, medium
# 0.77 -> 0.56) and whose paired comparison showed the results moving by less than their
# seed-to-seed spread (docs/results.md); the shallow net's products are too small for the
# casts to pay (0.11 -> 0.13).
BF16_DEPTHS = ("medium", "deep")


def count_parameters(depth, window, n_in=N_AXES, n_out=N_AXES):
    """Learned parameters of ``build_network(depth, window, n_in, n_out)``
    (insbench.learned.network), from Table 2's widths; depth and window are checked as
    build_network checks them."""
    arch, window = architecture(depth, window)
    return arch.n_params(window, n_in, n_out)


class ConvNet(WindowMethod):
    """A Table 2 ConvNet on windows of free-INS positions; the rows fix the depth
    (``regressor``).

    Parameters
    ----------
    window : int
        Epochs per input window, ending at the corrected epoch (64).
    features : {"absolute", "relative"}
        The paper's mapping (INS positions -> positions) or the translation-invariant one
        (window minus its last sample -> correction); see insbench.learned.features.
    max_epochs : int
        Training passes at most (60).
    patience : int
        Passes without a better validation loss before stopping (5).
    batch_size : int
        Windows per Adam step (64).
    learning_rate : float
        Adam step size (1e-3).
    val_fraction : float
        Latest share of the training windows held out for early stopping (0.2).
    precision : {"auto", "float32", "bfloat16"}
        Precision of the training's forward passes ("bfloat16": autocast with float32
        weights); "auto": bfloat16 for the BF16_DEPTHS on a CPU with native bfloat16, else
        float32 (insbench.learned.precision). Prediction runs in float32.
    random_state : int
        Seed of the weight initialisation and the shuffling.
    n_threads : int
        torch intra-op threads for fit and predict.
    """

    def __init__(
        self,
        window=64,
        features="absolute",
        max_epochs=60,
        patience=5,
        batch_size=64,
        learning_rate=1e-3,
        val_fraction=0.2,
        precision="auto",
        random_state=0,
        n_threads=1,
    ):
        self.window = window
        self.features = features
        self.max_epochs = max_epochs
        self.patience = patience
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.val_fraction = val_fraction
        self.precision = precision
        self.random_state = random_state
        self.n_threads = n_threads
        # Checked here, not at fit, so a bad suite entry fails before any run starts.
        self._n_params = count_parameters(self.regressor, window)
        require_choice("features", features, FEATURES)
        check_precision(precision)
        for key in ("max_epochs", "patience", "batch_size", "n_threads"):
            require_count(key, getattr(self, key))
        require_count("random_state", random_state, 0)
        require_positive("learning_rate", learning_rate)
        require_range("val_fraction", val_fraction, 0.0, 1.0, closed=False)

    @property
    def n_params(self):
        return self._n_params

    @property
    def training_precision(self):
        """The precision fit trains in: the setting, with "auto" resolved on this machine."""
        return resolve_precision(self.precision, self.regressor in BF16_DEPTHS)

    def _fit_scaled(self, x, y):
        import torch

        from .network import build_network, torch_threads, train_network

        with torch_threads(self.n_threads), torch.random.fork_rng(devices=[]):
            # fork_rng keeps the seeding local: other torch users in the process are unaffected.
            torch.manual_seed(self.random_state)
            self.net_ = build_network(self.regressor, self.window)
            record = train_network(
                self.net_,
                x,
                y,
                max_epochs=self.max_epochs,
                patience=self.patience,
                batch_size=self.batch_size,
                learning_rate=self.learning_rate,
                val_fraction=self.val_fraction,
                seed=self.random_state,
                precision=self.training_precision,
            )
        return {**record, "n_params": self.n_params}

    def _predict_scaled(self, x):
        from .network import predict_network, torch_threads

        with torch_threads(self.n_threads):
            out, ms = predict_network(self.net_, x)
        return out, {"infer_ms_per_window": ms}


# convnet-shallow, -medium, -deep and ridge: the paper protocol's rows.
make_rows("window", {"convnet": ConvNet, "ridge": RidgeWindow}, globals())
