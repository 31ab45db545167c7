"""A road vehicle as built: where its IMU sits, how it is mounted, how the body moves on its
suspension and how its tyres slip.

The non-holonomic constraint (no lateral, no vertical velocity) holds at the rear axle's
centre in the vehicle's road frame, up to the tyres' slip; the IMU is elsewhere and turned.
The motion is built in that order (Gillespie 1992, ch. 5-6; Groves 2013, sec. 15.4.1):

    road frame r: x along the axle's velocity heading and the road grade, z up
    vehicle (sprung body) v = r turned by the slip yaw   k_slip a_lat   (nose into the turn,
                                          the axle's velocity outward of x: the rear
                                          tyres' slip angle carries the lateral force)
                              and the suspension's roll  k_roll a_lat   (outward of the turn)
                                           and pitch      -k_pitch a_x  (squat, dive)
    IMU b = v turned by the mounting C_vb, at the lever arm r_v from the rear axle's centre:
        v_imu^n = v_axle^n + d/dt (C_nv r_v) = v_axle^n + C_nv (omega_nv^v x r_v)

a_x the longitudinal and a_lat the lateral (centripetal) acceleration. The suspension is
quasi-static (the body's attitude follows the accelerations without its own dynamics); the
road's vibration is the IMU's ``vibration`` term. Every constant is drawn per vehicle, so the
training vehicles differ from the scored one, and a user measures the mounting with an error.
"""

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .seeding import rng

# Per-vehicle ranges (uniform): passenger cars.
LEVER_ARM_RANGE_M = ((0.3, 2.0), (-0.4, 0.4), (0.2, 0.9))  # IMU from the rear axle: x, y, z
MOUNTING_RANGE_DEG = 2.0  # each of the IMU's roll, pitch, yaw to the vehicle: in +-2 deg
SLIP_RANGE_DEG_PER_MPS2 = (0.1, 0.4)  # rear axle side slip (1-4 deg/g cornering compliance)
ROLL_RANGE_DEG_PER_MPS2 = (0.3, 0.7)  # roll gradient, 3-7 deg/g
PITCH_RANGE_DEG_PER_MPS2 = (0.1, 0.3)  # pitch gradient, 1-3 deg/g
# What a user's survey of the installation gets wrong (1 sigma): a tape measure, and the
# mounting angles from levelling at rest (roll, pitch) and from the vehicle's axis (yaw).
LEVER_ARM_ERROR_M = 0.03
MOUNTING_ERROR_DEG = (0.5, 0.5, 1.0)


@dataclass(frozen=True)
class Mounting:
    """Where an IMU sits in its vehicle: ``lever_arm_m`` (3,) from the rear axle's centre in
    the vehicle frame (x forward, y left, z up), m; ``euler_vb`` (3,) the IMU axes' roll,
    pitch and yaw in the vehicle frame, rad (C_vb = Rz Ry Rx)."""

    lever_arm_m: tuple = (0.0, 0.0, 0.0)
    euler_vb: tuple = (0.0, 0.0, 0.0)

    @cached_property
    def mat_vb(self):
        """C_vb (3, 3): IMU axes to the vehicle's."""
        from ..nav.rotation import mat_from_euler_array

        return mat_from_euler_array(np.asarray(self.euler_vb, dtype=float)[None])[0]

    @cached_property
    def lever_arm_b(self):
        """The lever arm in the IMU's axes, r^b = C_bv r^v (3,), m."""
        return self.mat_vb.T @ np.asarray(self.lever_arm_m, dtype=float)

    def to_dict(self):
        """JSON-able: the lever arm, m, and the mounting angles, deg."""
        return {
            "lever_arm_m": list(self.lever_arm_m),
            "euler_vb_deg": np.rad2deg(self.euler_vb).tolist(),
        }


@dataclass(frozen=True)
class Car:
    """A road vehicle's build: its IMU's mounting and its body's response, per m/s^2 of
    acceleration, in rad: tyre side slip, suspension roll and pitch."""

    mounting: Mounting = Mounting()
    slip_rad_per_mps2: float = 0.0
    roll_rad_per_mps2: float = 0.0
    pitch_rad_per_mps2: float = 0.0

    def to_dict(self):
        """JSON-able: the mounting and the gradients, deg per m/s^2."""
        return {
            **self.mounting.to_dict(),
            "slip_deg_per_mps2": float(np.rad2deg(self.slip_rad_per_mps2)),
            "roll_deg_per_mps2": float(np.rad2deg(self.roll_rad_per_mps2)),
            "pitch_deg_per_mps2": float(np.rad2deg(self.pitch_rad_per_mps2)),
        }


IDEAL_CAR = Car()  # the IMU at the rear axle, aligned, rigid, without slip: NHC holds exactly


def draw_car(seed):
    """A vehicle from the root seed's 'vehicle' stream."""
    gen = rng(seed, "vehicle")
    arm = tuple(float(gen.uniform(lo, hi)) for lo, hi in LEVER_ARM_RANGE_M)
    euler = tuple(np.deg2rad(gen.uniform(-MOUNTING_RANGE_DEG, MOUNTING_RANGE_DEG, 3)).tolist())
    slip, roll, pitch = (
        np.deg2rad(gen.uniform(*r))
        for r in (SLIP_RANGE_DEG_PER_MPS2, ROLL_RANGE_DEG_PER_MPS2, PITCH_RANGE_DEG_PER_MPS2)
    )
    return Car(Mounting(arm, euler), float(slip), float(roll), float(pitch))


def measured_mounting(car, seed):
    """The mounting as a user surveyed it: the car's own plus errors of LEVER_ARM_ERROR_M
    and MOUNTING_ERROR_DEG from the root seed's 'survey' stream."""
    gen = rng(seed, "survey")
    arm = np.asarray(car.mounting.lever_arm_m) + LEVER_ARM_ERROR_M * gen.standard_normal(3)
    turn = np.deg2rad(MOUNTING_ERROR_DEG) * gen.standard_normal(3)
    euler = np.asarray(car.mounting.euler_vb) + turn
    return Mounting(tuple(arm.tolist()), tuple(euler.tolist()))


def car_motion(t, speed, course, gamma, car):
    """The IMU's motion of a car whose rear axle follows a plan.

    The accelerations are differentiated on the grid (second order), so the body's attitude
    and the lever arm's velocity are as smooth as the plan.

    Parameters
    ----------
    t : (N,) array
        Sample times, s, uniformly spaced.
    speed : (N,) array
        The rear axle's speed, m/s.
    course : (N,) array
        Its velocity's heading, rad, counter-clockwise from East.
    gamma : (N,) array
        The road's grade (flight-path angle of the axle's velocity), rad.
    car : Car
        The build.

    Returns
    -------
    vel_enu : (N, 3) array
        The IMU's velocity, ENU, m/s.
    euler : (N, 3) array
        The IMU's roll, pitch, yaw, rad (C_nb = Rz Ry Rx).
    """
    from ..nav.rotation import euler_from_mat_array, mat_from_euler_array

    dt = t[1] - t[0]
    course_rate = np.gradient(np.unwrap(course), dt)
    a_lat = speed * np.cos(gamma) * course_rate
    a_x = np.gradient(speed, dt)
    euler_nv = np.stack(
        [
            car.roll_rad_per_mps2 * a_lat,
            -gamma - car.pitch_rad_per_mps2 * a_x,
            course + car.slip_rad_per_mps2 * a_lat,
        ],
        axis=1,
    )
    vel_axle = speed[:, None] * np.stack(
        [np.cos(gamma) * np.cos(course), np.cos(gamma) * np.sin(course), np.sin(gamma)], axis=1
    )
    mat_nv = mat_from_euler_array(euler_nv)
    vel_enu = vel_axle
    arm = np.asarray(car.mounting.lever_arm_m, dtype=float)
    if arm.any():
        vel_enu = vel_axle + np.gradient(mat_nv @ arm, dt, axis=0)
    mat_nb = mat_nv @ car.mounting.mat_vb
    return vel_enu, euler_from_mat_array(mat_nb)
