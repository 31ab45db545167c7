"""insbench: a reproducible benchmark for learned correction of MEMS inertial navigation errors.

Public API::

    import insbench as ib
    traj = ib.make_trajectory(family="land", duration_s=3000.0, rate_hz=100.0, seed=0)
    imu = ib.ideal_imu(traj)
    meas = ib.corrupt(imu, grade="paper", seed=0)
    nav = ib.mechanize(meas, traj.initial_state())

The navigation kernels (rotations, the earth model, the strapdown) are public in
``insbench.nav``; docs/architecture.md maps the subpackages.
"""

__version__ = "0.1.0"

from .nav.earth import enu_to_lla, lla_to_enu, normal_gravity, radii
from .nav.solution import NavSolution, NavState
from .nav.strapdown import mechanize
from .protocol.api import (
    Episode,
    Estimate,
    Method,
    NotApplicable,
    NotFittedError,
    Privileged,
    check_fitted,
)
from .protocol.metrics import score
from .protocol.registry import available_methods, make_method, register_method
from .protocol.scenario import Run, Scenario, build_run
from .sim.allan import allan_deviation
from .sim.gnss import GnssFixes, make_fixes
from .sim.grades import GRADES, Grade, SensorSpec, get_grade
from .sim.imu import ImuData, ImuErrors, compensate, corrupt, ideal_imu
from .sim.trajectory import DEFAULT_ORIGIN_LLA, FAMILIES, Trajectory, make_trajectory, stationary
from .validation import InputError

__all__ = [
    "Episode",
    "Estimate",
    "GnssFixes",
    "Method",
    "NotApplicable",
    "NotFittedError",
    "Privileged",
    "Run",
    "Scenario",
    "available_methods",
    "build_run",
    "check_fitted",
    "make_fixes",
    "make_method",
    "register_method",
    "score",
    "DEFAULT_ORIGIN_LLA",
    "FAMILIES",
    "GRADES",
    "Grade",
    "ImuData",
    "ImuErrors",
    "InputError",
    "NavSolution",
    "NavState",
    "SensorSpec",
    "Trajectory",
    "allan_deviation",
    "compensate",
    "corrupt",
    "enu_to_lla",
    "get_grade",
    "ideal_imu",
    "lla_to_enu",
    "make_trajectory",
    "mechanize",
    "normal_gravity",
    "radii",
    "stationary",
]
