"""The navigation maths: rotations, the WGS-84 earth model and the ENU/LLA strapdown.

A public module for methods and plugins that need the numerical kernels: the rotation and
earth functions are numba-compiled scalar functions (quaternions and vectors as tuples or
arrays, scalar-first quaternions), callable from plain Python and from a method's own
``@njit`` code. Conventions (frames, units, signs) are in docs/conventions.md.
"""

from .earth import (
    OMEGA_IE,
    earth_rate_enu,
    ecef_to_lla,
    enu_to_lla,
    lla_to_ecef,
    lla_to_enu,
    local_enu_offset,
    metres_per_radian,
    normal_gravity,
    radii,
    transport_rate_enu,
)
from .rotation import (
    euler_from_quat,
    euler_from_quat_array,
    quat_conj,
    quat_from_euler,
    quat_from_euler_array,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    quat_rotate,
    rotate_array,
    rotvec_from_quat,
)
from .strapdown import NavSolution, NavState, mechanize, mechanize_arrays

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
    "radii",
    "rotate_array",
    "rotvec_from_quat",
    "transport_rate_enu",
]
