"""insbench: a reproducible benchmark for learned correction of MEMS inertial navigation errors.

Public API::

    import insbench as ib
    traj = ib.make_trajectory(family="land", duration_s=3000.0, rate_hz=100.0, seed=0)
    imu = ib.ideal_imu(traj)
    meas = ib.corrupt(imu, grade="paper", seed=0)
    nav = ib.mechanize(meas, traj.initial_state())

The navigation kernels (rotations, the earth model, the strapdown) are public in
``insbench.nav``; docs/architecture.md maps the subpackages.

Each name is imported from its module on first use (PEP 562), so ``import insbench`` costs
nothing until a name is read, and reading one loads only what it needs: the command line and
worker processes import this package, and numba, scipy.signal and the methods' libraries
take seconds to import.
"""

import importlib

__version__ = "0.1.0"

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


def __getattr__(name):
    if name in ("enu_to_lla", "lla_to_enu", "normal_gravity", "radii"):
        from .nav import earth as source
    elif name in ("NavSolution", "NavState"):
        from .nav import solution as source
    elif name == "mechanize":
        from .nav import strapdown as source
    elif name in (
        "Episode",
        "Estimate",
        "Method",
        "NotApplicable",
        "NotFittedError",
        "Privileged",
        "check_fitted",
    ):
        from .protocol import api as source
    elif name == "score":
        from .protocol import metrics as source
    elif name in ("available_methods", "make_method", "register_method"):
        from .protocol import registry as source
    elif name in ("Run", "Scenario", "build_run"):
        from .protocol import scenario as source
    elif name == "allan_deviation":
        from .sim import allan as source
    elif name in ("GnssFixes", "make_fixes"):
        from .sim import gnss as source
    elif name in ("GRADES", "Grade", "SensorSpec", "get_grade"):
        from .sim import grades as source
    elif name in ("ImuData", "ImuErrors", "compensate", "corrupt", "ideal_imu"):
        from .sim import imu as source
    elif name in ("DEFAULT_ORIGIN_LLA", "FAMILIES", "Trajectory", "make_trajectory", "stationary"):
        from .sim import trajectory as source
    elif name == "InputError":
        from . import validation as source
    elif name in ("nav", "protocol", "sim", "validation"):
        # The subpackages behind the names: attributes of the package, as when it imported
        # them all.
        return importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = globals()[name] = getattr(source, name)
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
