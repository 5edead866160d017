"""Frame conversions between the project's ROS frames and MAVLink's, in one place.

Inside the project everything is ROS REP-103: world **ENU** (x east, y north, z up), body **FLU**
(x forward, y left, z up), quaternions ``(x, y, z, w)`` rotating body vectors into the world, SI
units. MAVLink uses world **NED** (x north, y east, z down), body **FRD** (x forward, y right,
z down) and writes quaternions ``(w, x, y, z)`` (ATTITUDE_QUATERNION ``q1..q4``,
SET_ATTITUDE_TARGET ``q``). Every ENU/NED and FLU/FRD conversion of the MAVLink edge lives here.

The two constant rotations (both half turns, so each is its own inverse)::

    R_NED<-ENU = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]   pi about (x + y)/sqrt(2): swap x/y, negate z
    R_FLU<-FRD = diag(1, -1, -1)                     pi about body x: negate y and z

and the attitude conversion ``R_ned_frd = R_NED<-ENU R_enu_flu R_FLU<-FRD``, i.e. in quaternions
``q_ned_frd = q_ENU->NED * q_enu_flu * q_FRD->FLU`` with ``q_ENU->NED = (1, 1, 0, 0)/sqrt(2)`` and
``q_FRD->FLU = (1, 0, 0, 0)`` in ``(x, y, z, w)``. Consequences worth remembering:

- heading east is yaw 0 in ENU and yaw +90 deg in NED: ``yaw_ned = pi/2 - yaw_enu``;
- roll is the same number in FLU and FRD (right side down is positive in FRD; in FLU a positive
  roll about x also lifts the left side); **pitch changes sign**: nose up is a negative FLU pitch
  (a positive rotation about y = left turns x towards -z) and a positive FRD pitch;
- body rates: ``p`` is the same, ``q`` and ``r`` change sign (a positive FLU yaw rate turns
  counter-clockwise seen from above, a positive FRD yaw rate clockwise).

The scalar functions are the per-message ones: plain float arithmetic, tuples out, no numpy
(about 1 us each on a slow CPU). The ``*_array`` functions take numpy arrays of shape
``(..., 3)`` or ``(..., 4)`` for logs and batches. Angles are in rad, positions in m,
velocities in m/s, accelerations in m/s^2, rates in rad/s. Quaternion inputs need not be
normalised: the attitude conversion is an orthogonal linear map of the four components (sums
and differences scaled by 1/sqrt(2)), so it keeps the norm and the sign, and its inverse is the
same formula: round trips are exact up to rounding.
"""

import math

import numpy as np

_S = math.sqrt(0.5)
_TWO_PI = 2.0 * math.pi
_HALF_PI = 0.5 * math.pi

# ---------------------------------------------------------------------------------------------
# Vectors


def enu_to_ned(x, y, z):
    """World ENU vector (position [m], velocity [m/s], acceleration [m/s^2]) -> NED."""
    return y, x, -z


def ned_to_enu(x, y, z):
    """World NED vector -> ENU (the same swap: the rotation is its own inverse)."""
    return y, x, -z


def flu_to_frd(x, y, z):
    """Body FLU vector (angular rate [rad/s], force [N], torque [N m]) -> FRD."""
    return x, -y, -z


def frd_to_flu(x, y, z):
    """Body FRD vector -> FLU."""
    return x, -y, -z


def enu_to_ned_array(v):
    """ENU vectors ``(..., 3)`` -> NED (a new float64 array)."""
    v = np.asarray(v, dtype=np.float64)
    return np.stack((v[..., 1], v[..., 0], -v[..., 2]), axis=-1)


ned_to_enu_array = enu_to_ned_array
"""NED vectors ``(..., 3)`` -> ENU (the same swap)."""


def flu_to_frd_array(v):
    """FLU body vectors ``(..., 3)`` -> FRD (a new float64 array)."""
    out = np.array(v, dtype=np.float64)
    out[..., 1:] *= -1.0
    return out


frd_to_flu_array = flu_to_frd_array
"""FRD body vectors ``(..., 3)`` -> FLU."""

# ---------------------------------------------------------------------------------------------
# Attitude


def quat_enu_flu_to_ned_frd(x, y, z, w):
    """ROS body(FLU)->world(ENU) quaternion ``(x, y, z, w)`` -> MAVLink ``(w, x, y, z)`` FRD->NED.

    ``q_ENU->NED * q * q_FRD->FLU`` multiplied out (see the module docstring), then negated as a
    whole (the same rotation) so that the identity maps to ``(w, x, y, z) = (s, 0, 0, s)``,
    s = sqrt(1/2): yaw +90 deg in NED, the nose pointing east.
    """
    return _S * (w + z), _S * (x + y), _S * (x - y), _S * (w - z)


def quat_ned_frd_to_enu_flu(w, x, y, z):
    """MAVLink FRD->NED quaternion ``(w, x, y, z)`` (``q1..q4``) -> ROS ``(x, y, z, w)`` FLU->ENU.

    The exact inverse of :func:`quat_enu_flu_to_ned_frd` (the same map with the component order
    swapped), so a round trip returns the input, sign included.
    """
    return _S * (x + y), _S * (x - y), _S * (w - z), _S * (w + z)


def quat_enu_flu_to_ned_frd_array(q):
    """ROS quaternions ``(..., 4)`` (x, y, z, w) -> MAVLink ``(..., 4)`` (w, x, y, z) FRD->NED."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _S * np.stack((w + z, x + y, x - y, w - z), axis=-1)


def quat_ned_frd_to_enu_flu_array(q):
    """MAVLink quaternions ``(..., 4)`` (w, x, y, z) -> ROS ``(..., 4)`` (x, y, z, w) FLU->ENU."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return _S * np.stack((x + y, x - y, w - z, w + z), axis=-1)


def wrap_pi(a):
    """Angle [rad] wrapped to (-pi, pi] (pure Python: the edge does not load the numba core)."""
    return a - _TWO_PI * math.ceil((a - math.pi) / _TWO_PI)


def yaw_enu_to_ned(yaw):
    """Heading [rad]: ENU yaw (0 = east, counter-clockwise) -> NED yaw (0 = north, clockwise)."""
    return wrap_pi(_HALF_PI - yaw)


def yaw_ned_to_enu(yaw):
    """Heading [rad]: NED yaw -> ENU yaw, in (-pi, pi]."""
    return wrap_pi(_HALF_PI - yaw)


def euler_ned_frd_to_enu_flu(roll, pitch, yaw):
    """ZYX Euler angles [rad] of MAVLink (ATTITUDE) -> of the ROS frames.

    Roll is unchanged, pitch changes sign (nose up: > 0 in FRD, < 0 in FLU), yaw is mirrored
    about north-east. Exact for the ZYX convention both sides use (checked in the tests).
    """
    return roll, -pitch, wrap_pi(_HALF_PI - yaw)


def euler_enu_flu_to_ned_frd(roll, pitch, yaw):
    """ZYX Euler angles [rad] of the ROS frames -> MAVLink's (inverse of the above)."""
    return roll, -pitch, wrap_pi(_HALF_PI - yaw)


def tilt_angle(x, y, z, w):
    """Tilt [rad] in [0, pi] of quaternion ``(x, y, z, w)``: angle between body and world z axes.

    The same number for an ENU/FLU quaternion and its NED/FRD counterpart (both frame pairs
    share the vertical axis); for a MAVLink quaternion pass ``tilt_angle(q2, q3, q4, q1)``.
    Need not be normalised; the zero quaternion gives 0.
    """
    n = x * x + y * y + z * z + w * w
    if n <= 0.0:
        return 0.0
    # R[2, 2] = 1 - 2 (x^2 + y^2) / |q|^2 is the cosine of the tilt; clamp rounding outside [-1, 1]
    c = 1.0 - 2.0 * (x * x + y * y) / n
    return math.acos(-1.0 if c < -1.0 else (1.0 if c > 1.0 else c))

# ---------------------------------------------------------------------------------------------
# Message-shaped helpers the bridge calls per message (flat float tuples in and out)


def local_position_ned_to_enu(x, y, z, vx, vy, vz):
    """LOCAL_POSITION_NED ``x, y, z`` [m], ``vx, vy, vz`` [m/s] -> ENU ``(x, y, z, vx, vy, vz)``."""
    return y, x, -z, vy, vx, -vz


def attitude_quaternion_to_enu_flu(q1, q2, q3, q4, rollspeed, pitchspeed, yawspeed):
    """ATTITUDE_QUATERNION fields -> ``(qx, qy, qz, qw, wx, wy, wz)`` in ROS frames.

    ``q1..q4`` is the FRD->NED quaternion (w, x, y, z); the speeds [rad/s] are FRD body rates.
    Returns the FLU->ENU quaternion (x, y, z, w) and the FLU body rates [rad/s].
    """
    return (_S * (q2 + q3), _S * (q2 - q3), _S * (q1 - q4), _S * (q1 + q4),
            rollspeed, -pitchspeed, -yawspeed)


def attitude_target_to_ned_frd(qx, qy, qz, qw, wx, wy, wz):
    """ROS attitude setpoint -> SET_ATTITUDE_TARGET ``(q, body_roll_rate, body_pitch_rate,
    body_yaw_rate)``.

    ``(qx, qy, qz, qw)`` is the FLU->ENU setpoint quaternion, ``wx, wy, wz`` FLU body rates
    [rad/s]. ``q`` comes back as the list ``[w, x, y, z]`` pymavlink's encoder takes.
    """
    return ([_S * (qw + qz), _S * (qx + qy), _S * (qx - qy), _S * (qw - qz)], wx, -wy, -wz)


def position_target_enu_to_ned(x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate):
    """ENU setpoint -> SET_POSITION_TARGET_LOCAL_NED ``(x, y, z, vx, vy, vz, afx, afy, afz, yaw,
    yaw_rate)``.

    Positions [m], velocities [m/s], accelerations [m/s^2] are swapped to NED; ``yaw`` [rad] is
    mirrored (``pi/2 - yaw``); ``yaw_rate`` [rad/s] about the world vertical changes sign (up
    versus down).
    """
    return y, x, -z, vy, vx, -vz, ay, ax, -az, wrap_pi(_HALF_PI - yaw), -yaw_rate
