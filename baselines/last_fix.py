"""last-fix: hold the last fix. A corrector with no sensor model at all.

On a span without aiding (the paper protocol's scored span, an outage), any method whose output
stays near the last known positions (a regression net extrapolating, for one) inherits this
"the vehicle stays near where it was" prior. Beating raw INS is then no evidence of correcting
INS errors; beating last-fix is.
"""

import numpy as np

import insbench as ib


class LastFix(ib.Method):
    """The latest fix a method was given before each test epoch."""

    name = "last-fix"

    def predict(self, test):
        if test.fixes is None or not np.any(test.fixes.available):
            raise ib.InputError("last-fix: the episode has no available fix")
        ok = np.asarray(test.fixes.available, dtype=bool)
        fix_t, fix_enu = test.fixes.t[ok], test.fixes.enu[ok]
        # The latest fix at or before each test epoch (the first fix before the first one).
        idx = np.clip(np.searchsorted(fix_t, test.t, side="right") - 1, 0, None)
        return ib.Estimate(enu=fix_enu[idx])
