"""last-fix: hold the last training fix. A corrector with no sensor model at all.

On a span without aiding, any method whose output stays near the training positions (a
regression net extrapolating, for one) inherits this "the vehicle stays near where it was"
prior. Beating raw INS is then no evidence of correcting INS errors; beating last-fix is.
"""

import numpy as np

import insbench as ib


class LastFix(ib.Method):
    """The last available training fix, at every test epoch."""

    name = "last-fix"

    def fit(self, train):
        ok = train.fixes.available
        if not ok.any():
            raise ib.InputError("last-fix: the training episode has no available fix")
        self.fix_t_ = train.fixes.t[ok]
        self.fix_enu_ = train.fixes.enu[ok]
        return self

    def predict(self, test):
        ib.check_fitted(self, "fix_t_")
        # The latest fix at or before each test epoch (the first fix before the first one).
        idx = np.clip(np.searchsorted(self.fix_t_, test.t, side="right") - 1, 0, None)
        return ib.Estimate(enu=self.fix_enu_[idx])
