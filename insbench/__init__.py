"""insbench: a reproducible benchmark for learned correction of MEMS inertial navigation errors.

Public API::

    import insbench as ib
    traj = ib.make_trajectory(family="land", duration_s=3000.0, rate_hz=100.0, seed=0)
    imu = ib.ideal_imu(traj)
    meas = ib.corrupt(imu, grade="paper", seed=0)
    nav = ib.mechanize(meas, traj.initial_state())
"""

from .earth import enu_to_lla, lla_to_enu, normal_gravity, radii
from .gnss import GnssFixes, make_fixes
from .imu import (
    GRADES,
    Grade,
    ImuData,
    ImuErrors,
    SensorSpec,
    allan_deviation,
    compensate,
    corrupt,
    get_grade,
    ideal_imu,
)
from .methods import (
    Episode,
    Estimate,
    Method,
    Privileged,
    available_methods,
    make_method,
    register_method,
)
from .metrics import score
from .scenario import Run, Scenario, build_run
from .strapdown import NavSolution, NavState, mechanize
from .trajectory import DEFAULT_ORIGIN_LLA, FAMILIES, Trajectory, make_trajectory, stationary
from .validation import InputError

__version__ = "0.1.0"

__all__ = [
    "Episode",
    "Estimate",
    "GnssFixes",
    "Method",
    "Privileged",
    "Run",
    "Scenario",
    "available_methods",
    "build_run",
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
