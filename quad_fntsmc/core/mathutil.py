"""Small compiled math helpers shared by every kernel (quaternions, signed powers, RNG).

All functions are ``numba.njit`` compiled and also callable from plain Python.
Quaternions are ``(x, y, z, w)``, rotating body vectors into the world frame.
"""

import math

import numba
import numpy as np

JIT = {'cache': True, 'nogil': True, 'fastmath': False}
"""Options every kernel in the core is compiled with."""

GRAVITY = 9.80665
"""Standard gravity [m/s^2]; in ENU it acts along -z."""


@numba.njit(**JIT)
def sig(x, a):
    """Signed power ``x^[a] = |x|^a sign(x)`` (seed eq. 3), finite for every finite x."""
    if x > 0.0:
        return x ** a
    if x < 0.0:
        return -((-x) ** a)
    return 0.0


@numba.njit(**JIT)
def clamp(x, lo, hi):
    """Clamp the scalar x to [lo, hi]."""
    return lo if x < lo else (hi if x > hi else x)


@numba.njit(**JIT)
def wrap_pi(a):
    """Wrap a finite angle [rad] to (-pi, pi]."""
    return a - 2.0 * math.pi * math.ceil((a - math.pi) / (2.0 * math.pi))


@numba.njit(**JIT)
def all_finite(a):
    """True when every entry of the 1-D array a is finite."""
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return False
    return True


@numba.njit(**JIT)
def quat_mul(a, b, out):
    """Hamilton product out = a * b of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a[0], a[1], a[2], a[3]
    bx, by, bz, bw = b[0], b[1], b[2], b[3]
    out[0] = aw * bx + ax * bw + ay * bz - az * by
    out[1] = aw * by - ax * bz + ay * bw + az * bx
    out[2] = aw * bz + ax * by - ay * bx + az * bw
    out[3] = aw * bw - ax * bx - ay * by - az * bz


@numba.njit(**JIT)
def quat_to_rot(q, r):
    """Write the rotation matrix (body->world) of quaternion q=(x,y,z,w) into the 3x3 array r."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n > 0.0 else 0.0
    r[0, 0] = 1.0 - s * (y * y + z * z)
    r[0, 1] = s * (x * y - z * w)
    r[0, 2] = s * (x * z + y * w)
    r[1, 0] = s * (x * y + z * w)
    r[1, 1] = 1.0 - s * (x * x + z * z)
    r[1, 2] = s * (y * z - x * w)
    r[2, 0] = s * (x * z - y * w)
    r[2, 1] = s * (y * z + x * w)
    r[2, 2] = 1.0 - s * (x * x + y * y)


@numba.njit(**JIT)
def rot_to_quat(r, q):
    """Write the unit quaternion (x,y,z,w) of rotation matrix r into q (w >= 0)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        w = 0.25 * s
        x = (r[2, 1] - r[1, 2]) / s
        y = (r[0, 2] - r[2, 0]) / s
        z = (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2.0
        w = (r[2, 1] - r[1, 2]) / s
        x = 0.25 * s
        y = (r[0, 1] + r[1, 0]) / s
        z = (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2.0
        w = (r[0, 2] - r[2, 0]) / s
        x = (r[0, 1] + r[1, 0]) / s
        y = 0.25 * s
        z = (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2.0
        w = (r[1, 0] - r[0, 1]) / s
        x = (r[0, 2] + r[2, 0]) / s
        y = (r[1, 2] + r[2, 1]) / s
        z = 0.25 * s
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    q[0], q[1], q[2], q[3] = x, y, z, w


@numba.njit(**JIT)
def quat_to_euler(q, e):
    """Write ZYX Euler angles (roll, pitch, yaw) [rad] of q=(x,y,z,w) into e (3,).

    ENU/FLU: R = Rz(yaw) Ry(pitch) Rx(roll). Pitch is clamped to [-pi/2, pi/2].
    """
    x, y, z, w = q[0], q[1], q[2], q[3]
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n > 0.0:
        x, y, z, w = x / n, y / n, z / n, w / n
    e[0] = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    e[1] = math.asin(clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    e[2] = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@numba.njit(**JIT)
def euler_to_quat(roll, pitch, yaw, q):
    """Write the quaternion (x,y,z,w) of ZYX Euler angles [rad] into q."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q[0] = sr * cp * cy - cr * sp * sy
    q[1] = cr * sp * cy + sr * cp * sy
    q[2] = cr * cp * sy - sr * sp * cy
    q[3] = cr * cp * cy + sr * sp * sy


@numba.njit(**JIT)
def splitmix64(state):
    """One step of the splitmix64 generator: returns (new_state, 64-bit output) as uint64."""
    state = (state + numba.uint64(0x9E3779B97F4A7C15)) & numba.uint64(0xFFFFFFFFFFFFFFFF)
    z = state
    z = ((z ^ (z >> numba.uint64(30))) * numba.uint64(0xBF58476D1CE4E5B9)) & numba.uint64(
        0xFFFFFFFFFFFFFFFF)
    z = ((z ^ (z >> numba.uint64(27))) * numba.uint64(0x94D049BB133111EB)) & numba.uint64(
        0xFFFFFFFFFFFFFFFF)
    z = z ^ (z >> numba.uint64(31))
    return state, z


@numba.njit(**JIT)
def gauss(seed, stream, index):
    """A standard normal sample that depends only on (seed, stream, index) - counter-based.

    Deterministic whatever the batch size, thread count or call order: the same vehicle seed gives
    the same noise sequence alone or in a batch.
    """
    s = numba.uint64(seed) * numba.uint64(0x100000001B3) ^ (numba.uint64(stream) << numba.uint64(40))
    s = s ^ numba.uint64(index)
    s, a = splitmix64(s)
    s, b = splitmix64(s)
    u1 = (float(a >> numba.uint64(11)) + 1.0) * (1.0 / 9007199254740993.0)
    u2 = float(b >> numba.uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def as_vec(value, n, name):
    """Return ``value`` as a float64 array of length n (a scalar is broadcast)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        from quad_fntsmc.errors import ConfigError
        msg = f'{name}: expected a scalar or {n} values, got shape {arr.shape}'
        raise ConfigError(msg)
    return arr
