"""PX4-style cascaded PID baseline (mc_pos_control PositionControl + mc_att_control + mc_rate_control).

Structure follows PX4 (read, not copied; ENU/FLU instead of NED/FRD):

Position half (PX4 ``PositionControl::_positionControl`` / ``_velocityControl`` /
``_accelerationControl`` + ``ControlMath::thrustToAttitude``)
    ``v_sp = Kp (p_ref - p) + v_ref`` with the horizontal norm limited so that the feed-forward keeps
    priority (``ControlMath::constrainXY``) and the vertical part limited to [-v_down, v_up];
    ``a = a_ref + Kv_p (v_sp - v) + i - Kv_d dv/dt`` (D on the low-passed measured velocity
    derivative); ``a`` is clamped by :func:`setpoint.limit_acceleration` (vertical priority, tilt,
    thrust). Anti-windup as PX4: the vertical integrator stops when the vertical command saturates
    in the direction of the error; the horizontal integrator uses tracking anti-windup with gain
    ``2 / Kv_p`` on the clipped part (Rundqwist 1990); the vertical integrator is bounded (PX4: g).
    The attitude setpoint has body +z along ``a + g e3`` and the reference yaw
    (PX4 ``bodyzToAttitude``); thrust = nominal mass x specific thrust; SP_W is the yaw-rate
    feed-forward ``R_d^T e3 yaw_rate``.
Attitude half (PX4 ``AttitudeControl::update`` + ``RateControl::update``)
    Brescianini et al. 2013 reduced/full attitude: the shortest rotation aligning the thrust axis
    is followed fully, the remaining yaw rotation with weight ``yaw_weight``; the P gain on the
    quaternion error gives a body-rate setpoint (+ SP_W feed-forward), limited per axis. Rate PID:
    ``alpha = Kp e_w + i - Kd dw/dt + Kff w_sp`` (D on the measured angular acceleration, low-passed
    like PX4's IMU_DGYRO_CUTOFF), the integrator gain is faded as PX4 does for large rate errors
    (factor ``max(0, 1 - (e/400 deg/s)^2)``), clamped to ``int_lim``, and stops growing in the
    direction of a saturated torque. ``torque = J alpha (+ w x J w if gyro_comp)``, clipped.
Rates output (:func:`attitude_rates_step`, for an autopilot's rate loop)
    the same clamped body-rate setpoint (:func:`rate_setpoint`) and the thrust, without the PID.

All gains are per unit mass / inertia (accelerations), so one set flies any vehicle given its nominal
:class:`~quad_fntsmc.core.vehicle.VehicleParams`. Defaults: ``config/gains_pid.yaml``.

pinfo: PI_UP the clamped commanded acceleration, PI_FHAT = minus the velocity integrator (its
estimate of the constant acceleration disturbance), PI_SAT, PI_S / PI_WNORM = 0. out: O_FHAT = minus
the rate integrator [rad/s^2], O_S / O_WNORM = 0.
"""

import math

import numba
import numpy as np

from quad_fntsmc.core import layout as L, schedule
from quad_fntsmc.core.gains import GainGroup, GainSpec
from quad_fntsmc.core.mathutil import (GRAVITY, JIT, all_finite, clamp, quat_mul, quat_to_euler,
                                      quat_to_rot, rot_to_quat)
from quad_fntsmc.core.setpoint import (check_thrust_fractions, limit_acceleration, safe_attsp,
                                       safe_output)
from quad_fntsmc.errors import ConfigError

# ------------------------------------------------------------------ gain schema
_INF = 1e6


POSITION_GROUPS = {
    'position': GainGroup('position', (
        GainSpec('kp_xy', 0.0, 20.0, 'horizontal position P [m/s per m] (PX4 MPC_XY_P)'),
        GainSpec('kp_z', 0.0, 20.0, 'vertical position P [m/s per m] (PX4 MPC_Z_P)'),
    )),
    'velocity': GainGroup('velocity', (
        GainSpec('kp_xy', 0.0, 50.0, 'horizontal velocity P [m/s^2 per m/s] (MPC_XY_VEL_P_ACC)',
                 low_open=True),
        GainSpec('kp_z', 0.0, 50.0, 'vertical velocity P [m/s^2 per m/s] (MPC_Z_VEL_P_ACC)',
                 low_open=True),
        GainSpec('ki_xy', 0.0, 50.0, 'horizontal velocity I [m/s^2 per m] (MPC_XY_VEL_I_ACC)'),
        GainSpec('ki_z', 0.0, 50.0, 'vertical velocity I [m/s^2 per m] (MPC_Z_VEL_I_ACC)'),
        GainSpec('kd_xy', 0.0, 10.0, 'horizontal velocity D [m/s^2 per m/s^2] (MPC_XY_VEL_D_ACC)'),
        GainSpec('kd_z', 0.0, 10.0, 'vertical velocity D [m/s^2 per m/s^2] (MPC_Z_VEL_D_ACC)'),
        GainSpec('int_max_xy', 0.0, 50.0, 'horizontal integrator bound [m/s^2]'),
        GainSpec('int_max_z', 0.0, 50.0, 'vertical integrator bound [m/s^2] (PX4: g)'),
        GainSpec('d_cutoff_hz', 0.0, 500.0, 'velocity-derivative low-pass [Hz] (MPC_VELD_LP)',
                 low_open=True),
    )),
    'limits': GainGroup('limits', (
        GainSpec('vel_max_xy', 0.0, 50.0, 'horizontal velocity setpoint limit [m/s]', low_open=True),
        GainSpec('vel_max_up', 0.0, 50.0, 'climb velocity limit [m/s]', low_open=True),
        GainSpec('vel_max_down', 0.0, 50.0, 'descent velocity limit [m/s]', low_open=True),
        GainSpec('tilt_max_deg', 0.0, 89.0, 'maximum tilt [deg] (MPC_TILTMAX_AIR)', low_open=True),
        GainSpec('thrust_min', 0.0, 1.0, 'minimum collective thrust, fraction of the maximum'),
        GainSpec('thrust_max', 0.0, 1.0, 'maximum collective thrust, fraction of the maximum',
                 low_open=True),
    ), check=check_thrust_fractions),
    'schedule': schedule.POSITION_GROUP,
}

ATTITUDE_GROUPS = {
    'attitude': GainGroup('attitude', (
        GainSpec('kp_roll', 0.0, 50.0, 'roll angle P [rad/s per rad] (MC_ROLL_P)'),
        GainSpec('kp_pitch', 0.0, 50.0, 'pitch angle P [rad/s per rad] (MC_PITCH_P)'),
        GainSpec('kp_yaw', 0.0, 50.0, 'yaw angle P [rad/s per rad] (MC_YAW_P)'),
        GainSpec('yaw_weight', 0.0, 1.0, 'yaw weight of the reduced/full attitude (MC_YAW_WEIGHT)'),
        GainSpec('rate_max_rp', 0.0, 50.0, 'roll/pitch rate setpoint limit [rad/s]', low_open=True),
        GainSpec('rate_max_yaw', 0.0, 50.0, 'yaw rate setpoint limit [rad/s]', low_open=True),
    )),
    'rate': GainGroup('rate', (
        GainSpec('kp_rp', 0.0, 500.0, 'roll/pitch rate P [rad/s^2 per rad/s]', low_open=True),
        GainSpec('ki_rp', 0.0, 2000.0, 'roll/pitch rate I [rad/s^2 per rad]'),
        GainSpec('kd_rp', 0.0, 5.0, 'roll/pitch rate D [rad/s^2 per rad/s^2]'),
        GainSpec('ff_rp', 0.0, 500.0, 'roll/pitch rate feed-forward [rad/s^2 per rad/s]'),
        GainSpec('int_lim_rp', 0.0, 1000.0, 'roll/pitch rate integrator limit [rad/s^2]'),
        GainSpec('kp_yaw', 0.0, 500.0, 'yaw rate P [rad/s^2 per rad/s]', low_open=True),
        GainSpec('ki_yaw', 0.0, 2000.0, 'yaw rate I [rad/s^2 per rad]'),
        GainSpec('kd_yaw', 0.0, 5.0, 'yaw rate D [rad/s^2 per rad/s^2]'),
        GainSpec('ff_yaw', 0.0, 500.0, 'yaw rate feed-forward [rad/s^2 per rad/s]'),
        GainSpec('int_lim_yaw', 0.0, 1000.0, 'yaw rate integrator limit [rad/s^2]'),
        GainSpec('d_cutoff_hz', 0.0, 1000.0, 'angular-acceleration low-pass [Hz] (IMU_DGYRO_CUTOFF)',
                 low_open=True),
        GainSpec('gyro_comp', 0.0, 1.0, '1: add w x J w to the torque, 0: plain PID', integer=True),
        GainSpec('torque_limit', 0.0, 1.0, "torque clip, fraction of the vehicle's per-axis maximum",
                 low_open=True),
    )),
    'schedule': schedule.ATTITUDE_GROUP,
}

# ------------------------------------------------------------------ packed layouts
# position params
PP_KP = 0            # 3: position P (x, y, z)
PP_KV = 3            # 3: velocity P
PP_KI = 6            # 3: velocity I
PP_KD = 9            # 3: velocity D
PP_INT_MAX = 12      # 3: integrator bound per axis
PP_VXY = 15          # horizontal velocity limit
PP_VUP = 16
PP_VDN = 17
PP_TILT = 18         # [rad]
PP_AMIN = 19         # minimum specific thrust [m/s^2]
PP_AMAX = 20         # maximum specific thrust [m/s^2]
PP_MASS = 21
PP_G = 22
PP_DCUT = 23         # [Hz]
POSITION_PARAM_SIZE = 24

# position mem
PM_INIT = 0
PM_INT = 1           # 3: velocity integrator [m/s^2]
PM_VPREV = 4         # 3: previous measured velocity
PM_ADOT = 7          # 3: low-passed velocity derivative
POSITION_MEM_SIZE = 10

# attitude params
AP_KP = 0            # 3: attitude P (yaw already divided by the yaw weight, as PX4)
AP_YAWW = 3
AP_RMAX = 4          # 3
AP_RKP = 7           # 3
AP_RKI = 10          # 3
AP_RKD = 13          # 3
AP_RFF = 16          # 3
AP_RILIM = 19        # 3
AP_DCUT = 22
AP_GYRO = 23
AP_J = 24            # 3: nominal inertia
AP_TMAX = 27         # 3: torque limit [N m]
AP_FMAX = 30         # thrust limit [N]
AP_HOVER = 31        # hover thrust [N]
ATTITUDE_PARAM_SIZE = 32

# attitude mem
AM_INIT = 0
AM_INT = 1           # 3: rate integrator [rad/s^2]
AM_WPREV = 4         # 3
AM_WDOT = 7          # 3: low-passed angular acceleration
ATTITUDE_MEM_SIZE = 10

_I_FADE_RATE = math.radians(400.0)   # PX4 RateControl: I fades out for rate errors near 400 deg/s


def _thrust_limits_acc(lim, vehicle):
    amin = lim['thrust_min'] * vehicle.thrust_max / vehicle.mass
    amax = lim['thrust_max'] * vehicle.thrust_max / vehicle.mass
    if amax <= vehicle.gravity * 1.05:
        msg = (f"limits.thrust_max ({lim['thrust_max']:g}) leaves {amax:.3g} m/s^2, not above "
               f"1.05 g for this vehicle (thrust/weight {vehicle.thrust_to_weight:.3g})")
        raise ConfigError(msg)
    return amin, amax


def pack_position(gains, vehicle):
    """Pack validated position gains + the nominal vehicle into the flat params vector."""
    from quad_fntsmc.core.gains import validate_gains
    g = validate_gains(POSITION_GROUPS, gains)
    pos, vel, lim = g['position'], g['velocity'], g['limits']
    p = np.zeros(POSITION_PARAM_SIZE)
    p[PP_KP:PP_KP + 3] = (pos['kp_xy'], pos['kp_xy'], pos['kp_z'])
    p[PP_KV:PP_KV + 3] = (vel['kp_xy'], vel['kp_xy'], vel['kp_z'])
    p[PP_KI:PP_KI + 3] = (vel['ki_xy'], vel['ki_xy'], vel['ki_z'])
    p[PP_KD:PP_KD + 3] = (vel['kd_xy'], vel['kd_xy'], vel['kd_z'])
    p[PP_INT_MAX:PP_INT_MAX + 3] = (vel['int_max_xy'], vel['int_max_xy'], vel['int_max_z'])
    p[PP_VXY], p[PP_VUP], p[PP_VDN] = lim['vel_max_xy'], lim['vel_max_up'], lim['vel_max_down']
    p[PP_TILT] = math.radians(lim['tilt_max_deg'])
    p[PP_AMIN], p[PP_AMAX] = _thrust_limits_acc(lim, vehicle)
    p[PP_MASS] = vehicle.mass
    p[PP_G] = vehicle.gravity
    p[PP_DCUT] = vel['d_cutoff_hz']
    return p


def pack_attitude(gains, vehicle):
    """Pack validated attitude gains + the nominal vehicle into the flat params vector."""
    from quad_fntsmc.core.gains import validate_gains
    g = validate_gains(ATTITUDE_GROUPS, gains)
    att, rate = g['attitude'], g['rate']
    p = np.zeros(ATTITUDE_PARAM_SIZE)
    yw = att['yaw_weight']
    kyaw = att['kp_yaw'] / yw if yw > 1e-4 else att['kp_yaw']   # PX4 setProportionalGain
    p[AP_KP:AP_KP + 3] = (att['kp_roll'], att['kp_pitch'], kyaw)
    p[AP_YAWW] = yw
    p[AP_RMAX:AP_RMAX + 3] = (att['rate_max_rp'], att['rate_max_rp'], att['rate_max_yaw'])
    for off, key in ((AP_RKP, 'kp'), (AP_RKI, 'ki'), (AP_RKD, 'kd'), (AP_RFF, 'ff'),
                     (AP_RILIM, 'int_lim')):
        p[off:off + 3] = (rate[key + '_rp'], rate[key + '_rp'], rate[key + '_yaw'])
    p[AP_DCUT] = rate['d_cutoff_hz']
    p[AP_GYRO] = rate['gyro_comp']
    p[AP_J:AP_J + 3] = vehicle.inertia
    p[AP_TMAX:AP_TMAX + 3] = rate['torque_limit'] * vehicle.torque_max()
    p[AP_FMAX] = vehicle.thrust_max
    p[AP_HOVER] = vehicle.hover_thrust
    return p


# ------------------------------------------------------------------ small compiled helpers


@numba.njit(**JIT)
def _qnormalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n > 0.0:
        for i in range(4):
            q[i] /= n
    else:
        q[0], q[1], q[2], q[3] = 0.0, 0.0, 0.0, 1.0


@numba.njit(**JIT)
def _lowpass_alpha(fc, dt):
    return 1.0 - math.exp(-2.0 * math.pi * fc * dt)


@numba.njit(**JIT)
def _constrain_xy(v0x, v0y, v1x, v1y, vmax):
    """PX4 ControlMath::constrainXY: |v0 s + v1| <= vmax keeping v1 (feed-forward) first."""
    sx, sy = v0x + v1x, v0y + v1y
    if sx * sx + sy * sy <= vmax * vmax:
        return sx, sy
    n1 = math.sqrt(v1x * v1x + v1y * v1y)
    if n1 >= vmax:
        return v1x / n1 * vmax, v1y / n1 * vmax
    # solve |v1 + s v0| = vmax for s in [0, 1]
    a = v0x * v0x + v0y * v0y
    b = 2.0 * (v0x * v1x + v0y * v1y)
    c = n1 * n1 - vmax * vmax
    s = (-b + math.sqrt(max(b * b - 4.0 * a * c, 0.0))) / (2.0 * a) if a > 0.0 else 0.0
    s = clamp(s, 0.0, 1.0)
    return v1x + s * v0x, v1y + s * v0y


@numba.njit(**JIT)
def bodyz_to_attitude(bz0, bz1, bz2, yaw, r, q):
    """Rotation (body->world) with body +z along the unit vector bz and heading ``yaw``.

    PX4 ``ControlMath::bodyzToAttitude`` in ENU: x_b = y_C x z_b with y_C = (-sin, cos, 0) the
    heading's left axis, flipped when upside down; y_b = z_b x x_b. Writes r (3x3) and q.
    """
    yc0, yc1 = -math.sin(yaw), math.cos(yaw)
    # x = y_C x z
    x0 = yc1 * bz2
    x1 = -yc0 * bz2
    x2 = yc0 * bz1 - yc1 * bz0
    if bz2 < 0.0:
        x0, x1, x2 = -x0, -x1, -x2
    if abs(bz2) < 1e-6:
        x0, x1, x2 = 0.0, 0.0, 1.0
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    y0 = bz1 * x2 - bz2 * x1
    y1 = bz2 * x0 - bz0 * x2
    y2 = bz0 * x1 - bz1 * x0
    r[0, 0], r[1, 0], r[2, 0] = x0, x1, x2
    r[0, 1], r[1, 1], r[2, 1] = y0, y1, y2
    r[0, 2], r[1, 2], r[2, 2] = bz0, bz1, bz2
    rot_to_quat(r, q)


# ------------------------------------------------------------------ position half
@numba.njit(**JIT)
def position_step(dt, meas, ref, params, mem, attsp, pinfo):
    """One position-loop tick: writes attsp (12,) and pinfo (11,); updates mem (10,)."""
    mass = params[PP_MASS]
    g = params[PP_G]
    if not (all_finite(meas) and all_finite(ref) and math.isfinite(dt)):
        safe_attsp(meas, mass, g, attsp, pinfo)
        return
    first = mem[PM_INIT] == 0.0
    adapt = meas[L.ADAPT] != 0.0
    dt_ok = dt > 0.0

    # velocity derivative (D on measurement, low-passed)
    adot = np.empty(3)
    for i in range(3):
        if first or not dt_ok:
            adot[i] = 0.0 if first else mem[PM_ADOT + i]
        else:
            raw = (meas[3 + i] - mem[PM_VPREV + i]) / dt
            adot[i] = mem[PM_ADOT + i] + _lowpass_alpha(params[PP_DCUT], dt) * (
                raw - mem[PM_ADOT + i])
    integ = np.empty(3)
    for i in range(3):
        integ[i] = 0.0 if first else mem[PM_INT + i]

    # position P -> velocity setpoint (feed-forward keeps priority in the horizontal limit)
    vpx = params[PP_KP] * (ref[0] - meas[0])
    vpy = params[PP_KP + 1] * (ref[1] - meas[1])
    vpz = params[PP_KP + 2] * (ref[2] - meas[2])
    vsx, vsy = _constrain_xy(vpx, vpy, ref[3], ref[4], params[PP_VXY])
    vsz = clamp(vpz + ref[5], -params[PP_VDN], params[PP_VUP])
    verr = np.empty(3)
    verr[0] = vsx - meas[3]
    verr[1] = vsy - meas[4]
    verr[2] = vsz - meas[5]

    # velocity PID -> acceleration
    u = np.empty(3)
    for i in range(3):
        u[i] = (ref[6 + i] + params[PP_KV + i] * verr[i] + integ[i]
                - params[PP_KD + i] * adot[i])
    ul = np.empty(3)
    sat = limit_acceleration(u, g, params[PP_TILT], params[PP_AMIN], params[PP_AMAX], ul)

    # anti-windup (PX4 _velocityControl), then integrate
    ez = verr[2]
    if (sat & 2) != 0 and ((ul[2] < u[2] and ez > 0.0) or (ul[2] > u[2] and ez < 0.0)):
        ez = 0.0
    exy0, exy1 = verr[0], verr[1]
    if (sat & 1) != 0:
        arw = 2.0 / params[PP_KV]
        exy0 -= (u[0] - ul[0]) * arw
        exy1 -= (u[1] - ul[1]) * arw
    if adapt and dt_ok:
        e3 = (exy0, exy1, ez)
        for i in range(3):
            lim = params[PP_INT_MAX + i]
            integ[i] = clamp(integ[i] + params[PP_KI + i] * e3[i] * dt, -lim, lim)

    # thrust vector -> attitude (PX4 thrustToAttitude)
    az = ul[2] + g
    n = math.sqrt(ul[0] * ul[0] + ul[1] * ul[1] + az * az)
    r = np.empty((3, 3))
    q = np.empty(4)
    bodyz_to_attitude(ul[0] / n, ul[1] / n, az / n, ref[L.RYAW], r, q)
    yr = ref[L.RYAW_RATE]

    ok = math.isfinite(n) and n > 0.0 and all_finite(q) and all_finite(integ) and all_finite(adot)
    if not ok:
        safe_attsp(meas, mass, g, attsp, pinfo)
        return
    attsp[L.SP_THRUST] = mass * n
    for i in range(4):
        attsp[L.SP_Q.start + i] = q[i]
    for i in range(3):     # yaw-rate feed-forward: world z expressed in the desired body frame
        attsp[L.SP_W.start + i] = r[2, i] * yr
        attsp[L.SP_WDOT.start + i] = 0.0
    attsp[L.SP_VALID] = 1.0
    pinfo[:] = 0.0
    for i in range(3):
        pinfo[L.PI_UP.start + i] = ul[i]
        pinfo[L.PI_FHAT.start + i] = -integ[i]
    pinfo[L.PI_SAT] = 1.0 if sat != 0 else 0.0

    mem[PM_INIT] = 1.0
    for i in range(3):
        mem[PM_INT + i] = integ[i]
        mem[PM_VPREV + i] = meas[3 + i]
        mem[PM_ADOT + i] = adot[i]


# ------------------------------------------------------------------ attitude half
@numba.njit(**JIT)
def attitude_rate_setpoint(q, qd, kp, yaw_w, out):
    """PX4 AttitudeControl (Brescianini 2013): body-rate setpoint ``kp * 2 imag(q^-1 qd_mix)``.

    q, qd unit quaternions (x, y, z, w) body->world; kp (3,) with the yaw gain already divided by
    the yaw weight. Writes out (3,) [rad/s], without feed-forward or limits.
    """
    r = np.empty((3, 3))
    rd = np.empty((3, 3))
    quat_to_rot(q, r)
    quat_to_rot(qd, rd)
    ez0, ez1, ez2 = r[0, 2], r[1, 2], r[2, 2]
    ed0, ed1, ed2 = rd[0, 2], rd[1, 2], rd[2, 2]
    # shortest rotation ez -> ezd (world frame)
    c0 = ez1 * ed2 - ez2 * ed1
    c1 = ez2 * ed0 - ez0 * ed2
    c2 = ez0 * ed1 - ez1 * ed0
    d = ez0 * ed0 + ez1 * ed1 + ez2 * ed2
    qred = np.empty(4)
    if math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) < 1e-5 and d < 0.0:
        # 180 deg: any axis orthogonal to ez
        a0, a1, a2 = abs(ez0), abs(ez1), abs(ez2)
        if a0 < a1:
            if a0 < a2:
                c0, c1, c2 = 0.0, ez2, -ez1       # x-axis most orthogonal
            else:
                c0, c1, c2 = ez1, -ez0, 0.0
        elif a1 < a2:
            c0, c1, c2 = -ez2, 0.0, ez0
        else:
            c0, c1, c2 = ez1, -ez0, 0.0
        qred[0], qred[1], qred[2], qred[3] = c0, c1, c2, 0.0
    else:
        qred[0], qred[1], qred[2], qred[3] = c0, c1, c2, d + 1.0
    _qnormalize(qred)
    qdr = np.empty(4)
    if abs(qred[0]) > 1.0 - 1e-5 or abs(qred[1]) > 1.0 - 1e-5:
        for i in range(4):
            qdr[i] = qd[i]      # roll or pitch of 180 deg: full attitude control
    else:
        quat_mul(qred, q, qdr)     # reduced attitude, absolute
    # q_mix = qdr^-1 * qd (pure yaw rotation in the body frame), weighted by yaw_w
    qinv = np.empty(4)
    qinv[0], qinv[1], qinv[2], qinv[3] = -qdr[0], -qdr[1], -qdr[2], qdr[3]
    qmix = np.empty(4)
    quat_mul(qinv, qd, qmix)
    if qmix[3] < 0.0:
        for i in range(4):
            qmix[i] = -qmix[i]
    w = clamp(qmix[3], -1.0, 1.0)
    z = clamp(qmix[2], -1.0, 1.0)
    yq = np.empty(4)
    yq[0], yq[1] = 0.0, 0.0
    yq[2] = math.sin(yaw_w * math.asin(z))
    yq[3] = math.cos(yaw_w * math.acos(w))
    qmixd = np.empty(4)
    quat_mul(qdr, yq, qmixd)
    # error quaternion qe = q^-1 * qmixd, canonical (w >= 0)
    qi = np.empty(4)
    qi[0], qi[1], qi[2], qi[3] = -q[0], -q[1], -q[2], q[3]
    qe = np.empty(4)
    quat_mul(qi, qmixd, qe)
    s = 2.0 if qe[3] >= 0.0 else -2.0
    for i in range(3):
        out[i] = s * qe[i] * kp[i]


@numba.njit(**JIT)
def rate_setpoint(meas, attsp, params, qd, rsp):
    """PX4 attitude P + SP_W feed-forward, clamped to the rate limits: writes rsp (3,) [rad/s].

    The rate setpoint :func:`attitude_step` gives its rate PID and :func:`attitude_rates_step`
    gives an autopilot. meas (14,), attsp (12,) finite; writes the normalised SP_Q into qd (4,).
    """
    q = np.empty(4)
    for i in range(4):
        q[i] = meas[L.Q.start + i]
        qd[i] = attsp[L.SP_Q.start + i]
    _qnormalize(q)
    _qnormalize(qd)
    attitude_rate_setpoint(q, qd, params[AP_KP:AP_KP + 3], params[AP_YAWW], rsp)
    for i in range(3):
        rsp[i] = clamp(rsp[i] + attsp[L.SP_W.start + i], -params[AP_RMAX + i],
                       params[AP_RMAX + i])


@numba.njit(**JIT)
def rate_control(dt, meas, rsp, attsp, params, mem, out):
    """PX4 RateControl (see module doc) towards the rate setpoint rsp (3,) [rad/s] + thrust.

    Writes out (16,) (O_ATT_D left 0), updates mem (10,); thrust = SP_THRUST clipped to
    [0, T_max], O_VALID from SP_VALID. Returns False (safe output, mem untouched) when the result
    is not finite. meas, rsp, attsp finite (the caller checks).
    """
    hover = params[AP_HOVER]
    first = mem[AM_INIT] == 0.0
    adapt = meas[L.ADAPT] != 0.0
    dt_ok = dt > 0.0
    w = meas[L.W]
    wdot = np.empty(3)
    integ = np.empty(3)
    for i in range(3):
        integ[i] = 0.0 if first else mem[AM_INT + i]
        if first:
            wdot[i] = 0.0
        elif not dt_ok:
            wdot[i] = mem[AM_WDOT + i]
        else:
            raw = (w[i] - mem[AM_WPREV + i]) / dt
            wdot[i] = mem[AM_WDOT + i] + _lowpass_alpha(params[AP_DCUT], dt) * (
                raw - mem[AM_WDOT + i])

    err = np.empty(3)
    alpha = np.empty(3)
    for i in range(3):
        err[i] = rsp[i] - w[i]
        alpha[i] = (params[AP_RKP + i] * err[i] + integ[i] - params[AP_RKD + i] * wdot[i]
                    + params[AP_RFF + i] * rsp[i])
    j0, j1, j2 = params[AP_J], params[AP_J + 1], params[AP_J + 2]
    tau = np.empty(3)
    tau[0] = j0 * alpha[0]
    tau[1] = j1 * alpha[1]
    tau[2] = j2 * alpha[2]
    if params[AP_GYRO] != 0.0:       # + w x J w
        tau[0] += w[1] * j2 * w[2] - w[2] * j1 * w[1]
        tau[1] += w[2] * j0 * w[0] - w[0] * j2 * w[2]
        tau[2] += w[0] * j1 * w[1] - w[1] * j0 * w[0]
    satflag = 0.0
    for i in range(3):
        tm = params[AP_TMAX + i]
        e = err[i]
        if tau[i] > tm:
            tau[i] = tm
            satflag = 1.0
            e = min(e, 0.0)
        elif tau[i] < -tm:
            tau[i] = -tm
            satflag = 1.0
            e = max(e, 0.0)
        if adapt and dt_ok:
            f = e / _I_FADE_RATE
            f = max(0.0, 1.0 - f * f)
            lim = params[AP_RILIM + i]
            integ[i] = clamp(integ[i] + f * params[AP_RKI + i] * e * dt, -lim, lim)
    thrust = attsp[L.SP_THRUST]
    if thrust > params[AP_FMAX]:
        thrust = params[AP_FMAX]
        satflag = 1.0
    elif thrust < 0.0:
        thrust = 0.0
        satflag = 1.0

    if not (all_finite(tau) and all_finite(integ) and all_finite(wdot) and math.isfinite(thrust)):
        safe_output(hover, out)
        return False
    out[:] = 0.0
    out[L.O_THRUST] = thrust
    for i in range(3):
        out[L.O_TORQUE.start + i] = tau[i]
        out[L.O_FHAT.start + i] = -integ[i]
    out[L.O_VALID] = 1.0 if attsp[L.SP_VALID] != 0.0 else 0.0   # still tracks a safe setpoint
    out[L.O_SAT] = satflag

    mem[AM_INIT] = 1.0
    for i in range(3):
        mem[AM_INT + i] = integ[i]
        mem[AM_WPREV + i] = w[i]
        mem[AM_WDOT + i] = wdot[i]
    return True


@numba.njit(**JIT)
def attitude_step(dt, meas, attsp, params, mem, out):
    """One attitude + rate tick: writes out (16,); updates mem (10,)."""
    if not (all_finite(meas) and all_finite(attsp) and math.isfinite(dt)):
        safe_output(params[AP_HOVER], out)
        return
    qd = np.empty(4)
    rsp = np.empty(3)
    rate_setpoint(meas, attsp, params, qd, rsp)
    if rate_control(dt, meas, rsp, attsp, params, mem, out):
        quat_to_euler(qd, out[L.O_ATT_D])


@numba.njit(**JIT)
def attitude_rates_step(dt, meas, attsp, params, mem, rout):
    """Rates output for an autopilot's rate loop: writes rout (6,) = the rsp of attitude_step.

    R_RATE = :func:`rate_setpoint` [rad/s, FLU] (R_SAT when a rate limit clipped it);
    R_THRUST = SP_THRUST clipped to [0, T_max] [N]; R_VALID from SP_VALID. Stateless: mem is
    not used (the rate PID is the autopilot's). Non-finite meas/attsp/dt -> R_VALID = 0, zero
    rates, nominal hover thrust.
    """
    for k in range(L.RATES_OUT_SIZE):
        rout[k] = 0.0
    if not (all_finite(meas) and all_finite(attsp) and math.isfinite(dt)):
        rout[L.R_THRUST] = params[AP_HOVER]
        return
    qd = np.empty(4)
    rsp = np.empty(3)
    rate_setpoint(meas, attsp, params, qd, rsp)
    sat = False
    for i in range(3):
        rout[L.R_RATE.start + i] = rsp[i]
        if abs(rsp[i]) >= params[AP_RMAX + i]:
            sat = True
    thrust = attsp[L.SP_THRUST]
    if thrust > params[AP_FMAX] or thrust < 0.0:
        thrust = clamp(thrust, 0.0, params[AP_FMAX])
        sat = True
    rout[L.R_THRUST] = thrust
    rout[L.R_VALID] = 1.0 if attsp[L.SP_VALID] != 0.0 else 0.0
    rout[L.R_SAT] = 1.0 if sat else 0.0


__all__ = ['POSITION_GROUPS', 'ATTITUDE_GROUPS', 'POSITION_MEM_SIZE', 'ATTITUDE_MEM_SIZE',
           'POSITION_PARAM_SIZE', 'ATTITUDE_PARAM_SIZE', 'pack_position', 'pack_attitude',
           'position_step', 'attitude_step', 'attitude_rates_step', 'rate_setpoint',
           'rate_control', 'bodyz_to_attitude', 'attitude_rate_setpoint', 'GRAVITY']
