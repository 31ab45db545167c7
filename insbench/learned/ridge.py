"""ridge: a linear control for the ConvNets.

scikit-learn's Ridge on the same windows, targets and normaliser as the ConvNets
(insbench.learned.features), the window flattened to 3 W numbers. If a ConvNet does not beat it,
depth bought nothing on that scenario.

scikit-learn (seconds to import) is imported where the model is fitted, so the method loads
and instantiates without it.
"""

import time

from ..validation import require_choice, require_count, require_positive
from .features import FEATURES, MAX_WINDOW, N_AXES, WindowMethod


class RidgeWindow(WindowMethod):
    """Ridge regression of the position (or correction) at an epoch on the INS window ending
    there (the paper protocol's ``ridge``).

    Parameters
    ----------
    window : int
        Epochs per input window (64, as the ConvNets).
    features : {"absolute", "relative"}
        As the ConvNets; see insbench.learned.features.
    alpha : float
        L2 penalty on the standardised inputs (1.0).
    """

    def __init__(self, window=64, features="absolute", alpha=1.0):
        self.window = window
        self.features = features
        self.alpha = alpha
        require_count("window", window, maximum=MAX_WINDOW)
        require_choice("features", features, FEATURES)
        require_positive("alpha", alpha)

    @property
    def n_params(self):
        """Coefficients (3 W inputs x 3 outputs) and the 3 intercepts."""
        return N_AXES * self.window * N_AXES + N_AXES

    def _fit_scaled(self, x, y):
        from sklearn.linear_model import Ridge

        wall0, cpu0 = time.perf_counter(), time.process_time()
        self.model_ = Ridge(alpha=self.alpha).fit(x.reshape(len(x), -1), y)
        return {
            "train_wall_s": time.perf_counter() - wall0,
            "train_cpu_s": time.process_time() - cpu0,
            "n_train": len(x),
            "n_params": self.n_params,
        }

    def _predict_scaled(self, x):
        start = time.perf_counter()
        out = self.model_.predict(x.reshape(len(x), -1))
        return out, {"infer_ms_per_window": 1e3 * (time.perf_counter() - start) / max(len(x), 1)}
