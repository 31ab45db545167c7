"""GNSS position fixes: the truth at the position epochs plus white noise, with availability."""

from dataclasses import dataclass

import numpy as np

from ..validation import require_range
from .seeding import rng


@dataclass(frozen=True)
class GnssFixes:
    """Position fixes at times t (K,): ENU m (K, 3), 1-sigma noise per axis (3,) m, and
    an availability mask (K,) (False = no fix at that epoch)."""

    t: np.ndarray
    enu: np.ndarray
    sigma_enu: np.ndarray
    available: np.ndarray

    def __len__(self):
        return len(self.t)

    def subset(self, index):
        """The fixes at the given epoch indices or mask."""
        return GnssFixes(self.t[index], self.enu[index], self.sigma_enu, self.available[index])


def make_fixes(t, enu_true, seed, sigma_h_m=1.5, sigma_v_m=3.0, available=None):
    """Fixes of true ENU positions enu_true (K, 3) at times t (K,), noise from the 'gnss' stream.

    sigma 0 gives noise-free fixes (the seed paper's "reference positions").
    """
    sigma_h_m = require_range("gnss sigma_h_m", sigma_h_m, 0.0, 1e3)
    sigma_v_m = require_range("gnss sigma_v_m", sigma_v_m, 0.0, 1e3)
    sigma = np.array([sigma_h_m, sigma_h_m, sigma_v_m])
    noise = rng(seed, "gnss").standard_normal((len(t), 3)) * sigma
    mask = np.ones(len(t), dtype=bool) if available is None else np.asarray(available, dtype=bool)
    return GnssFixes(np.asarray(t, dtype=float), np.asarray(enu_true) + noise, sigma, mask)
