"""From a commanded acceleration to an executable attitude + thrust setpoint (shared by all loops).

``limit_acceleration`` is the feasibility clamp of algorithm.md P6 (vertical priority, then a tilt
limit on the horizontal part, then the thrust limit); ``acceleration_to_attsp`` turns the clamped
virtual control into thrust and attitude with the ENU form of seed eq. (2) (algorithm.md 1.3), which
is exact (no small-angle step).
"""

import math

import numba

from quad_fntsmc.core import layout as L
from quad_fntsmc.core.mathutil import JIT, clamp, euler_to_quat
from quad_fntsmc.errors import ConfigError


def check_thrust_fractions(v):
    """Cross-check of a ``limits`` gain group: thrust_min below thrust_max."""
    if v['thrust_min'] >= v['thrust_max']:
        msg = (f"limits.thrust_min ({v['thrust_min']:g}) must be below limits.thrust_max "
               f"({v['thrust_max']:g}) (fractions of the vehicle's maximum thrust)")
        raise ConfigError(msg)


@numba.njit(**JIT)
def safe_attsp(meas, mass, g, attsp, pinfo):
    """Invalid-input setpoint: hover thrust, level at the measured yaw (if finite), no rates,
    SP_VALID = 0; pinfo zeroed."""
    attsp[:] = 0.0
    attsp[L.SP_THRUST] = mass * g
    x, y, z, w = meas[6], meas[7], meas[8], meas[9]
    yaw = 0.0
    if math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w):
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        if not math.isfinite(yaw):
            yaw = 0.0
    attsp[L.SP_Q.start + 2] = math.sin(0.5 * yaw)
    attsp[L.SP_Q.start + 3] = math.cos(0.5 * yaw)
    attsp[L.SP_VALID] = 0.0
    pinfo[:] = 0.0


@numba.njit(**JIT)
def safe_output(hover, out):
    """Invalid-input output: hover thrust [N], zero torque, O_VALID = 0."""
    out[:] = 0.0
    out[L.O_THRUST] = hover
    out[L.O_VALID] = 0.0


@numba.njit(**JIT)
def limit_acceleration(u, g, tilt_max, thrust_min_acc, thrust_max_acc, out):
    """Clamp the virtual control u (commanded acceleration without gravity, ENU) [m/s^2].

    Writes the clamped u into ``out`` and returns a bitmask: 1 x/y clamped (tilt or thrust),
    2 z clamped. The total specific thrust ``|u + g e3|`` ends in
    [thrust_min_acc, thrust_max_acc] and its tilt from +z is at most ``tilt_max`` [rad].
    """
    sat = 0
    az = u[2] + g
    az_lo = max(thrust_min_acc, 1e-3)
    az_hi = thrust_max_acc
    if az < az_lo:
        az = az_lo
        sat |= 2
    elif az > az_hi:
        az = az_hi
        sat |= 2
    ux, uy = u[0], u[1]
    hmax = math.tan(tilt_max) * az
    h = math.sqrt(ux * ux + uy * uy)
    if h > hmax:
        k = hmax / h
        ux *= k
        uy *= k
        h = hmax
        sat |= 1
    # thrust limit: keep vertical, shrink horizontal first
    tot2 = az * az + h * h
    if tot2 > az_hi * az_hi:
        hlim = math.sqrt(max(az_hi * az_hi - az * az, 0.0))
        if h > 0.0:
            ux *= hlim / h
            uy *= hlim / h
        sat |= 1
    out[0] = ux
    out[1] = uy
    out[2] = az - g
    return sat


@numba.njit(**JIT)
def acceleration_to_attsp(u, g, yaw, mass, attsp):
    """Seed eq. (2) in ENU: thrust [N] and desired roll/pitch from a feasible virtual control u.

    ``T = m |u + g e3|``, ``phi_d = asin((u_x s_psi - u_y c_psi)/|u + g e3|)``,
    ``theta_d = atan2(u_x c_psi + u_y s_psi, u_z + g)``. Writes SP_THRUST and SP_Q of ``attsp``
    (rates and accelerations feed-forward are left to the caller) and returns (roll, pitch).
    """
    ax, ay, az = u[0], u[1], u[2] + g
    n = math.sqrt(ax * ax + ay * ay + az * az)
    cy, sy = math.cos(yaw), math.sin(yaw)
    roll = math.asin(clamp((ax * sy - ay * cy) / n, -1.0, 1.0)) if n > 0.0 else 0.0
    pitch = math.atan2(ax * cy + ay * sy, az)
    attsp[L.SP_THRUST] = mass * n
    euler_to_quat(roll, pitch, yaw, attsp[L.SP_Q])
    return roll, pitch
