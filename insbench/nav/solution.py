"""Navigation states and solutions: what the strapdown outputs and a trajectory is.

Plain dataclasses, importable without compiling anything: the kernels behind their derived
ENU positions and Euler angles are imported when first read, so the modules that only name
these types (the Method API, the scenarios) start up without numba.
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..validation import read_only


@dataclass(frozen=True)
class NavState:
    """One navigation state: time s, lla (lat rad, lon rad, h m), vel_enu m/s, quat_nb."""

    t: float
    lla: np.ndarray
    vel_enu: np.ndarray
    quat_nb: np.ndarray


@dataclass(frozen=True)
class NavSolution:
    """A navigation solution sampled at times t (N,).

    Attributes
    ----------
    t : (N,) s
    lla : (N, 3) latitude rad, longitude rad, height m
    vel_enu : (N, 3) m/s
    quat_nb : (N, 4) scalar-first, body -> ENU
    origin_lla : (3,) origin of the ENU positions
    enu : (N, 3) m from the origin (derived)
    euler : (N, 3) roll, pitch, yaw rad (derived)
    """

    t: np.ndarray
    lla: np.ndarray
    vel_enu: np.ndarray
    quat_nb: np.ndarray
    origin_lla: np.ndarray

    def __post_init__(self):
        for name in ("t", "lla", "vel_enu", "quat_nb", "origin_lla"):
            object.__setattr__(self, name, read_only(np.asarray(getattr(self, name), dtype=float)))

    @cached_property
    def enu(self):
        from .earth import lla_to_enu

        return read_only(lla_to_enu(self.lla, self.origin_lla))

    @cached_property
    def euler(self):
        from .rotation import euler_from_quat_array

        return read_only(euler_from_quat_array(self.quat_nb))

    def __len__(self):
        return len(self.t)

    def state_at(self, k):
        """The NavState at epoch index k."""
        return NavState(
            float(self.t[k]), self.lla[k].copy(), self.vel_enu[k].copy(), self.quat_nb[k].copy()
        )

    def initial_state(self):
        """The NavState at the first epoch."""
        return self.state_at(0)

    def at(self, t):
        """The epochs at times t, which must be sample times of this solution."""
        t = np.asarray(t, dtype=float)
        tol = 1e-6 * np.min(np.diff(self.t)) if len(self.t) > 1 else 1e-9
        idx = np.clip(np.searchsorted(self.t, t - tol), 0, len(self.t) - 1)
        if np.any(np.abs(self.t[idx] - t) > tol):
            raise ValueError("at: requested times are not sample times of this solution")
        return self.select(idx)

    def indices(self, t):
        """Index of each of the times t (M,) among this solution's sample times, -1 where it
        has none (a reference with gaps)."""
        t = np.asarray(t, dtype=float)
        k = np.minimum(np.searchsorted(self.t, t - 1e-9), len(self.t) - 1)
        return np.where(np.abs(self.t[k] - t) < 1e-6, k, -1)

    def select(self, index):
        """A NavSolution of the epochs at index (integer array, slice or mask)."""
        return NavSolution(
            self.t[index],
            self.lla[index],
            self.vel_enu[index],
            self.quat_nb[index],
            self.origin_lla,
        )
