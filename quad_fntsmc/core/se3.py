"""Geometric tracking control on SE(3): Lee, Leok & McClamroch, CDC 2010, in ENU / FLU.

The paper is NED with thrust along -b3 (``f = -(−kx ex − kv ev − m g e3 + m xdd_d) · R e3``).
With z up and thrust along +b3 the same law reads, per unit mass (gains in s^-2, s^-1):

    e_x = x - x_d,  e_v = v - v_d
    A   = -kx e_x - kv e_v + g e3 + a_d            (desired specific force; F = m A)
    b3d = A / |A|,  b1d = (cos psi_d, sin psi_d, 0),  b2d = b3d x b1d / |.|,  R_d = [b2d x b3d, b2d, b3d]
    f   = m A . (R e3)                               (thrust projected on the current body axis)

and the attitude law per unit inertia (kR in rad/s^2 per rad, kW in rad/s^2 per rad/s; M = J alpha):

    e_R = 1/2 vee(R_d^T R - R^T R_d),  e_W = W - R^T R_d W_d
    M   = J(-kR e_R - kW e_W) + W x J W - J (hat(W) R^T R_d W_d - R^T R_d Wdot_d)

Feasibility: ``A - g e3`` goes through :func:`setpoint.limit_acceleration` (tilt, thrust bounds)
before b3d is formed; f is clipped to the thrust range (the paper's f can go negative when the body
axis points away from A; a rotor cannot). M is clipped to ``torque_limit`` x the vehicle maximum.

Choice for W_d, Wdot_d [documented]: computed in the position half by differential flatness,
not by numerical differentiation of measured signals in the attitude half. The closed-form map
``R_d(A, psi)`` is evaluated along the Taylor expansion ``A(t+s) = A + Adot s + Addot s^2 / 2``,
``psi(t+s) = psi + psi_dot s + psi_ddot s^2 / 2`` at ``s = 0, +-h`` (h = 1 ms of *trajectory* time,
not of sampled data) and ``W_d = vee(R_d^T Rdot_d)``, ``Wdot_d = vee(skew(R_d^T Rddot_d))`` from
the central differences - exact to O(h^2) with no noise amplification. As in the authors' group
implementation (FDCL), ``Adot = j_d - kx e_v - kv e_a`` and ``Addot = s_d - kx e_a - kv e_j`` with
the acceleration and jerk predicted from the model (``a = (f/m) R e3 - g e3``,
``j = (fdot R e3 + f R hat(W) e3)/m``, measured W), so only the reference jerk/snap and the
gyro enter - no differentiated position or velocity. When the acceleration is clamped, the feedback
parts are dropped (the clamp is not differentiable) and only j_d, s_d are used. ``omega_ff = 0``
turns the feed-forward off (W_d = Wdot_d = 0).

pinfo: PI_UP = A - g e3 after the clamp, PI_SAT, the rest 0 (no estimator). out: O_FHAT, O_S,
O_WNORM = 0; O_S holds e_R (the paper's attitude error) for logging.
"""

import math

import numba
import numpy as np

from quad_fntsmc.core import layout as L, schedule
from quad_fntsmc.core.gains import GainGroup, GainSpec, validate_gains
from quad_fntsmc.core.mathutil import JIT, all_finite, clamp, quat_to_euler, quat_to_rot, rot_to_quat
from quad_fntsmc.core.setpoint import (check_thrust_fractions, limit_acceleration, safe_attsp,
                                       safe_output)
from quad_fntsmc.errors import ConfigError


POSITION_GROUPS = {
    'position': GainGroup('position', (
        GainSpec('kx', 0.0, 200.0, 'position gain per unit mass [s^-2] (paper kx/m)'),
        GainSpec('kv', 0.0, 100.0, 'velocity gain per unit mass [s^-1] (paper kv/m)'),
        GainSpec('omega_ff', 0.0, 1.0, '1: W_d, Wdot_d from flatness; 0: none', integer=True),
    )),
    'limits': GainGroup('limits', (
        GainSpec('tilt_max_deg', 0.0, 89.0, 'maximum tilt of b3d [deg]', low_open=True),
        GainSpec('thrust_min', 0.0, 1.0, 'minimum collective thrust, fraction of the maximum'),
        GainSpec('thrust_max', 0.0, 1.0, 'maximum collective thrust, fraction of the maximum',
                 low_open=True),
    ), check=check_thrust_fractions),
    'schedule': schedule.POSITION_GROUP,
}

ATTITUDE_GROUPS = {
    'attitude': GainGroup('attitude', (
        GainSpec('k_r', 0.0, 5000.0, 'attitude gain per unit inertia (x, y, z) [rad/s^2 per rad]',
                 size=3, low_open=True),
        GainSpec('k_w', 0.0, 500.0, 'rate gain per unit inertia (x, y, z) [rad/s^2 per rad/s]',
                 size=3, low_open=True),
        GainSpec('torque_limit', 0.0, 1.0, "torque clip, fraction of the vehicle's per-axis maximum",
                 low_open=True),
    )),
    'schedule': schedule.ATTITUDE_GROUP,
}

# position params
PP_KX = 0
PP_KV = 1
PP_FF = 2
PP_TILT = 3
PP_AMIN = 4
PP_AMAX = 5
PP_MASS = 6
PP_G = 7
POSITION_PARAM_SIZE = 8
POSITION_MEM_SIZE = 1     # only the first-call flag: the law is static

# attitude params
AP_KR = 0       # 3
AP_KW = 3       # 3
AP_J = 6        # 3
AP_TMAX = 9     # 3
AP_FMAX = 12
AP_HOVER = 13
ATTITUDE_PARAM_SIZE = 14
ATTITUDE_MEM_SIZE = 1

FLAT_H = 1e-3
"""Trajectory-time step [s] of the central differences of the closed-form R_d(A, psi)."""


def pack_position(gains, vehicle):
    """Pack validated position gains + the nominal vehicle into the flat params vector."""
    g = validate_gains(POSITION_GROUPS, gains)
    pos, lim = g['position'], g['limits']
    p = np.zeros(POSITION_PARAM_SIZE)
    p[PP_KX], p[PP_KV], p[PP_FF] = pos['kx'], pos['kv'], pos['omega_ff']
    p[PP_TILT] = math.radians(lim['tilt_max_deg'])
    p[PP_AMIN] = lim['thrust_min'] * vehicle.thrust_max / vehicle.mass
    p[PP_AMAX] = lim['thrust_max'] * vehicle.thrust_max / vehicle.mass
    if p[PP_AMAX] <= 1.05 * vehicle.gravity:
        msg = (f"limits.thrust_max ({lim['thrust_max']:g}) leaves {p[PP_AMAX]:.3g} m/s^2, not "
               f"above 1.05 g for this vehicle (thrust/weight {vehicle.thrust_to_weight:.3g})")
        raise ConfigError(msg)
    p[PP_MASS] = vehicle.mass
    p[PP_G] = vehicle.gravity
    return p


def pack_attitude(gains, vehicle):
    """Pack validated attitude gains + the nominal vehicle into the flat params vector."""
    g = validate_gains(ATTITUDE_GROUPS, gains)['attitude']
    p = np.zeros(ATTITUDE_PARAM_SIZE)
    p[AP_KR:AP_KR + 3] = g['k_r']
    p[AP_KW:AP_KW + 3] = g['k_w']
    p[AP_J:AP_J + 3] = vehicle.inertia
    p[AP_TMAX:AP_TMAX + 3] = g['torque_limit'] * vehicle.torque_max()
    p[AP_FMAX] = vehicle.thrust_max
    p[AP_HOVER] = vehicle.hover_thrust
    return p


# ------------------------------------------------------------------ helpers


@numba.njit(**JIT)
def desired_rotation(a0, a1, a2, yaw, rd):
    """Lee 2010 R_d = [b2d x b3d, b2d, b3d] with b3d = A/|A|, b2d = b3d x b1d / |.|.

    b1d = (cos yaw, sin yaw, 0). Returns False (rd untouched) if A = 0 or b3d is parallel to b1d.
    """
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if not n > 0.0:
        return False
    z0, z1, z2 = a0 / n, a1 / n, a2 / n
    c, s = math.cos(yaw), math.sin(yaw)
    # b2 = b3 x b1d, b1d = (c, s, 0)
    y0 = -z2 * s
    y1 = z2 * c
    y2 = z0 * s - z1 * c
    m = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    if not m > 1e-9:
        return False
    y0, y1, y2 = y0 / m, y1 / m, y2 / m
    x0 = y1 * z2 - y2 * z1
    x1 = y2 * z0 - y0 * z2
    x2 = y0 * z1 - y1 * z0
    rd[0, 0], rd[1, 0], rd[2, 0] = x0, x1, x2
    rd[0, 1], rd[1, 1], rd[2, 1] = y0, y1, y2
    rd[0, 2], rd[1, 2], rd[2, 2] = z0, z1, z2
    return True


@numba.njit(**JIT)
def attitude_error(r, rd, er):
    """e_R = 1/2 vee(R_d^T R - R^T R_d) into er (3,); returns Psi = 1/2 tr(I - R_d^T R)."""
    m = rd.T @ r
    er[0] = 0.5 * (m[2, 1] - m[1, 2])
    er[1] = 0.5 * (m[0, 2] - m[2, 0])
    er[2] = 0.5 * (m[1, 0] - m[0, 1])
    return 0.5 * (3.0 - (m[0, 0] + m[1, 1] + m[2, 2]))


# ------------------------------------------------------------------ position half
@numba.njit(**JIT)
def position_step(dt, meas, ref, params, mem, attsp, pinfo):
    """One position tick (Lee 2010 translational law, ENU): writes attsp and pinfo."""
    mass = params[PP_MASS]
    g = params[PP_G]
    if not (all_finite(meas) and all_finite(ref) and math.isfinite(dt)):
        safe_attsp(meas, mass, g, attsp, pinfo)
        return
    kx, kv = params[PP_KX], params[PP_KV]
    q = meas[6:10].copy()
    r = np.empty((3, 3))
    quat_to_rot(q, r)
    ex = np.empty(3)
    ev = np.empty(3)
    u = np.empty(3)
    for i in range(3):
        ex[i] = meas[i] - ref[i]
        ev[i] = meas[3 + i] - ref[3 + i]
        u[i] = -kx * ex[i] - kv * ev[i] + ref[6 + i]
    ul = np.empty(3)
    sat = limit_acceleration(u, g, params[PP_TILT], params[PP_AMIN], params[PP_AMAX], ul)
    a = np.empty(3)
    a[0], a[1], a[2] = ul[0], ul[1], ul[2] + g
    b3 = r[:, 2].copy()
    fs = a[0] * b3[0] + a[1] * b3[1] + a[2] * b3[2]        # specific thrust A . R e3
    fs = clamp(fs, params[PP_AMIN], params[PP_AMAX])
    yaw = ref[L.RYAW]
    rd0 = np.empty((3, 3))
    ok = desired_rotation(a[0], a[1], a[2], yaw, rd0)

    wd = np.zeros(3)
    wdd = np.zeros(3)
    if ok and params[PP_FF] != 0.0:
        # derivatives of A (FDCL form, model-predicted acceleration / jerk, measured W)
        w = meas[10:13]
        acc = np.empty(3)
        for i in range(3):
            acc[i] = fs * b3[i] - (g if i == 2 else 0.0)
        ea = np.empty(3)
        for i in range(3):
            ea[i] = acc[i] - ref[6 + i]
        ad = np.empty(3)
        for i in range(3):
            ad[i] = ref[9 + i]
            if sat == 0:
                ad[i] += -kx * ev[i] - kv * ea[i]
        # fdot = d/dt (A . b3) = Adot . b3 + A . (R hat(W) e3);  R hat(W) e3 = R (w1, -w0, 0)
        rw = np.empty(3)
        for i in range(3):
            rw[i] = r[i, 0] * w[1] - r[i, 1] * w[0]
        fdot = 0.0
        for i in range(3):
            fdot += ad[i] * b3[i] + a[i] * rw[i]
        add = np.empty(3)
        for i in range(3):
            jerk = fdot * b3[i] + fs * rw[i]
            add[i] = ref[12 + i]
            if sat == 0:
                add[i] += -kx * ea[i] - kv * (jerk - ref[9 + i])
        h = FLAT_H
        rp = np.empty((3, 3))
        rm = np.empty((3, 3))
        yd, ydd = ref[L.RYAW_RATE], ref[L.RYAW_ACC]
        okp = desired_rotation(a[0] + ad[0] * h + 0.5 * add[0] * h * h,
                               a[1] + ad[1] * h + 0.5 * add[1] * h * h,
                               a[2] + ad[2] * h + 0.5 * add[2] * h * h,
                               yaw + yd * h + 0.5 * ydd * h * h, rp)
        okm = desired_rotation(a[0] - ad[0] * h + 0.5 * add[0] * h * h,
                               a[1] - ad[1] * h + 0.5 * add[1] * h * h,
                               a[2] - ad[2] * h + 0.5 * add[2] * h * h,
                               yaw - yd * h + 0.5 * ydd * h * h, rm)
        if okp and okm:
            m1 = rd0.T @ ((rp - rm) / (2.0 * h))
            m2 = rd0.T @ ((rp - 2.0 * rd0 + rm) / (h * h))
            wd[0] = 0.5 * (m1[2, 1] - m1[1, 2])
            wd[1] = 0.5 * (m1[0, 2] - m1[2, 0])
            wd[2] = 0.5 * (m1[1, 0] - m1[0, 1])
            wdd[0] = 0.5 * (m2[2, 1] - m2[1, 2])
            wdd[1] = 0.5 * (m2[0, 2] - m2[2, 0])
            wdd[2] = 0.5 * (m2[1, 0] - m2[0, 1])

    qd = np.empty(4)
    if ok:
        rot_to_quat(rd0, qd)
    if not (ok and all_finite(qd) and all_finite(wd) and all_finite(wdd) and math.isfinite(fs)):
        safe_attsp(meas, mass, g, attsp, pinfo)
        return
    attsp[L.SP_THRUST] = mass * fs
    for i in range(4):
        attsp[L.SP_Q.start + i] = qd[i]
    for i in range(3):
        attsp[L.SP_W.start + i] = wd[i]
        attsp[L.SP_WDOT.start + i] = wdd[i]
    attsp[L.SP_VALID] = 1.0
    pinfo[:] = 0.0
    for i in range(3):
        pinfo[L.PI_UP.start + i] = ul[i]
    pinfo[L.PI_SAT] = 1.0 if sat != 0 else 0.0
    mem[0] = 1.0


# ------------------------------------------------------------------ attitude half
@numba.njit(**JIT)
def attitude_step(dt, meas, attsp, params, mem, out):
    """One attitude tick (Lee 2010 rotational law): writes out (16,)."""
    hover = params[AP_HOVER]
    if not (all_finite(meas) and all_finite(attsp) and math.isfinite(dt)):
        safe_output(hover, out)
        return
    r = np.empty((3, 3))
    rd = np.empty((3, 3))
    quat_to_rot(meas[6:10].copy(), r)
    qd = attsp[L.SP_Q].copy()
    quat_to_rot(qd, rd)
    w = meas[10:13].copy()
    wd = attsp[L.SP_W].copy()
    wdd = attsp[L.SP_WDOT].copy()
    er = np.empty(3)
    attitude_error(r, rd, er)
    rtrd = r.T @ rd
    wdb = rtrd @ wd              # R^T R_d W_d
    wddb = rtrd @ wdd            # R^T R_d Wdot_d
    ew = w - wdb
    j = params[AP_J:AP_J + 3]
    jw = j * w
    # hat(W) R^T R_d W_d
    hw = np.empty(3)
    hw[0] = w[1] * wdb[2] - w[2] * wdb[1]
    hw[1] = w[2] * wdb[0] - w[0] * wdb[2]
    hw[2] = w[0] * wdb[1] - w[1] * wdb[0]
    tau = np.empty(3)
    tau[0] = w[1] * jw[2] - w[2] * jw[1]
    tau[1] = w[2] * jw[0] - w[0] * jw[2]
    tau[2] = w[0] * jw[1] - w[1] * jw[0]
    for i in range(3):
        alpha = -params[AP_KR + i] * er[i] - params[AP_KW + i] * ew[i] - (hw[i] - wddb[i])
        tau[i] += j[i] * alpha
    satflag = 0.0
    for i in range(3):
        tm = params[AP_TMAX + i]
        if tau[i] > tm:
            tau[i] = tm
            satflag = 1.0
        elif tau[i] < -tm:
            tau[i] = -tm
            satflag = 1.0
    thrust = attsp[L.SP_THRUST]
    if thrust > params[AP_FMAX]:
        thrust = params[AP_FMAX]
        satflag = 1.0
    elif thrust < 0.0:
        thrust = 0.0
        satflag = 1.0
    if not (all_finite(tau) and all_finite(er)):
        safe_output(hover, out)
        return
    out[:] = 0.0
    out[L.O_THRUST] = thrust
    for i in range(3):
        out[L.O_TORQUE.start + i] = tau[i]
        out[L.O_S.start + i] = er[i]
    out[L.O_VALID] = 1.0 if attsp[L.SP_VALID] != 0.0 else 0.0
    out[L.O_SAT] = satflag
    quat_to_euler(qd, out[L.O_ATT_D])
    mem[0] = 1.0


__all__ = ['POSITION_GROUPS', 'ATTITUDE_GROUPS', 'POSITION_MEM_SIZE', 'ATTITUDE_MEM_SIZE',
           'POSITION_PARAM_SIZE', 'ATTITUDE_PARAM_SIZE', 'pack_position', 'pack_attitude',
           'position_step', 'attitude_step', 'desired_rotation', 'attitude_error', 'FLAT_H']
