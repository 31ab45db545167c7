"""The navigation maths: rotations, the WGS-84 earth model and the ENU/LLA strapdown.

A public module for methods and plugins that need the numerical kernels: the rotation and
earth functions are numba-compiled scalar functions (quaternions and vectors as tuples or
arrays, scalar-first quaternions), callable from plain Python and from a method's own
``@njit`` code. Conventions (frames, units, signs) are in docs/conventions.md.

Each name is imported from its module on first use: importing numba takes half a second, and
most importers of the package need only its dataclasses (``insbench.nav.solution``).
"""

# The public names by the module that defines them; each module loads on first use (PEP 562).
_EARTH = (
    "OMEGA_IE",
    "earth_rate_enu",
    "ecef_to_lla",
    "enu_to_lla",
    "lla_to_ecef",
    "lla_to_enu",
    "local_enu_offset",
    "mat_enu_ecef",
    "metres_per_radian",
    "normal_gravity",
    "radii",
    "transport_rate_enu",
)
_ROTATION = (
    "euler_from_quat",
    "euler_from_quat_array",
    "quat_conj",
    "quat_from_euler",
    "quat_from_euler_array",
    "quat_from_rotvec",
    "quat_mul",
    "quat_normalize",
    "quat_rotate",
    "quat_slerp_array",
    "rotate_array",
    "rotvec_from_quat",
)

__all__ = [
    "OMEGA_IE",
    "NavSolution",
    "NavState",
    "earth_rate_enu",
    "ecef_to_lla",
    "enu_to_lla",
    "euler_from_quat",
    "euler_from_quat_array",
    "lla_to_ecef",
    "lla_to_enu",
    "local_enu_offset",
    "mat_enu_ecef",
    "mechanize",
    "mechanize_arrays",
    "metres_per_radian",
    "normal_gravity",
    "quat_conj",
    "quat_from_euler",
    "quat_from_euler_array",
    "quat_from_rotvec",
    "quat_mul",
    "quat_normalize",
    "quat_rotate",
    "quat_slerp_array",
    "radii",
    "rotate_array",
    "rotvec_from_quat",
    "transport_rate_enu",
]


def __getattr__(name):
    if name in ("NavSolution", "NavState"):
        from . import solution as source
    elif name in ("mechanize", "mechanize_arrays"):
        from . import strapdown as source
    elif name in _EARTH:
        from . import earth as source
    elif name in _ROTATION:
        from . import rotation as source
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = globals()[name] = getattr(source, name)
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
