"""The Method protocol: what a method sees (Episode) and returns (Estimate).

A method is scikit-learn shaped: parameters in ``__init__``, ``fit(train)`` then
``predict(test)``; insbench.protocol.registry finds methods by name. The harness builds
the episodes; a method never receives the truth of the span it is scored on: Episode has no
truth attribute, and only reference methods (``reference = True``, never ranked) receive the
``privileged`` block.
"""

import inspect
from dataclasses import dataclass

import numpy as np

from ..nav.strapdown import NavSolution, NavState
from ..sim.gnss import GnssFixes
from ..sim.grades import Grade
from ..sim.imu import ImuData, ImuErrors
from ..validation import InputError, read_only


class NotFittedError(InputError):
    """A method was asked to predict before it was fitted."""


def check_fitted(method, attribute):
    """Raise NotFittedError unless ``method`` has the attribute its fit sets."""
    if not hasattr(method, attribute):
        raise NotFittedError(f"{method.name}: predict called before fit")


@dataclass(frozen=True)
class Privileged:
    """What a reference method may read that no honest method can: the true state at the
    first epoch of its episode and the IMU error constants drawn for the run."""

    true_state: NavState  # at t[0] of the episode
    imu_errors: ImuErrors


@dataclass(frozen=True)
class Episode:
    """What a method may see of one span of a run.

    Attributes
    ----------
    t : (M,) s
        Epochs to fit on (training episode) or to estimate at (test episode).
    ins : NavSolution
        Free-running INS (mechanized from ``initial_state``) at every position epoch from
        the start of the run to the end of the span, so windows can reach back before t[0];
        ``ins_index`` locates the epochs t in it.
    imu : ImuData
        Measured IMU samples from the start of the run to the end of the span.
    initial_state : NavState
        The run's known initial state, from which the free INS starts.
    origin_lla : (3,)
        Origin of all ENU positions.
    grade : Grade
        The IMU's datasheet (error magnitudes and densities), as a user would know it.
    fixes : GnssFixes or None
        Aiding positions at the epochs t (training) or None (no aiding: scored spans).
    leaky : bool
        True where the split lets training epochs interleave with scored ones.
    privileged : Privileged or None
        Set only for reference methods.
    """

    t: np.ndarray
    ins: NavSolution
    imu: ImuData
    initial_state: NavState
    origin_lla: np.ndarray
    grade: Grade
    fixes: GnssFixes | None = None
    leaky: bool = False
    privileged: Privileged | None = None

    def __post_init__(self):
        for name in ("t", "origin_lla"):
            object.__setattr__(self, name, read_only(np.asarray(getattr(self, name), dtype=float)))

    @property
    def ins_index(self):
        """Indices into ``ins`` of the epochs t."""
        return np.searchsorted(self.ins.t, self.t)


@dataclass(frozen=True)
class Estimate:
    """A method's output: ENU positions (M, 3) m at the test epochs, optional covariance
    (M, 3, 3) m^2, and free-form diagnostics (timings, epochs run, ...)."""

    enu: np.ndarray
    cov: np.ndarray | None = None
    info: dict | None = None


class Method:
    """Base class of methods. Subclasses set ``name``, take their parameters as keyword
    arguments of ``__init__`` (stored under the same names), and override fit and predict."""

    name = "method"
    reference = False  # a privileged reference row (oracle): reported, never ranked

    def fit(self, train):
        """Learn from a training episode; returns self."""
        return self

    def predict(self, test):
        """Estimate positions at test.t; returns an Estimate."""
        raise NotImplementedError

    @property
    def n_params(self):
        """Number of learned parameters (0 for filters and fixed rules)."""
        return 0

    def get_config(self):
        """The constructor parameters, as scikit-learn's get_params."""
        sig = inspect.signature(type(self).__init__)
        return {k: getattr(self, k) for k in sig.parameters if k != "self" and hasattr(self, k)}
