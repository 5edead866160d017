"""Quadrotor plant: X-frame mixer and 6-DOF rigid-body model with first-order rotors, RK4.

Per-vehicle compiled kernels on flat float64 arrays: ``x`` is the plant state (layout.py: P, V,
Q (x, y, z, w) body->world, W body rates, ROTOR speeds), ``veh`` is
:meth:`VehicleParams.as_array` (index map :data:`quad_fntsmc.core.vehicle.VEH`; the plant's *true*
parameters), ``dist`` is :meth:`Disturbance.as_array` (:mod:`quad_fntsmc.core.disturbance`).
Frames: world ENU, body FLU; SI units.

Model (:func:`derivative`)::

    p' = v
    m v' = -m g e3 + R (T e3) - R K_t R^T (v - v_wind) + m a_dist
    q'  = 1/2 q (x) (w, 0)
    I w' = tau - w x I w - w x h - K_r w + I alpha_dist,   h = J_r sum_i s_i W_i e3
    W_i' = (W_cmd,i - W_i) / tau_up   if W_cmd,i > W_i   else   / tau_down

with rotor thrusts ``f_i = k_f W_i^2`` mapped to ``[T, tau]`` by the allocation matrix of
:meth:`VehicleParams.allocation` (rotor numbering and spin ``s_i`` of :mod:`vehicle`), ``K_t``
body-axis linear drag on the air-relative velocity, ``K_r`` rotational drag, ``h`` the rotors'
angular momentum (gyroscopic torque ``-w x h``). The disturbance accelerations ``a_dist`` (world)
and ``alpha_dist`` (body) are converted with the *true* mass and inertia here. A zero rotor time
constant means the rotor follows its command instantly. There is no ground model.

In :func:`rk4_step` the wind velocity is sampled once per step (at t + dt/2, at the step's start
position) and held over the four stages: the Dryden turbulence has its energy below ~10 rad/s, far
below a 1 kHz step, and the gust sum is the costliest part of the model. Force/torque
disturbances are evaluated at every stage (exact RK4).
"""

import math

import numba
import numpy as np

from quad_fntsmc.core import layout as L
from quad_fntsmc.core.disturbance import eval_forcing, eval_wind
from quad_fntsmc.core.mathutil import JIT
from quad_fntsmc.core.vehicle import ROTOR_SPIN, ROTOR_XY, TWR_ODD, VEH

_M = VEH['mass']
_IXX = VEH['ixx']
_IYY = VEH['iyy']
_IZZ = VEH['izz']
_ARM = VEH['arm_length']
_KF = VEH['k_f']
_CM = VEH['c_m']
_WMAX = VEH['omega_max']
_WMIN = VEH['omega_min']
_TUP = VEH['tau_up']
_TDN = VEH['tau_down']
_JR = VEH['rotor_inertia']
_KTX = VEH['kt_x']
_KRX = VEH['kr_x']
_G = VEH['gravity']

_P0 = L.P.start
_V0 = L.V.start
_Q0 = L.Q.start
_W0 = L.W.start
_R0 = L.ROTOR.start
_NX = L.STATE_SIZE

MIX_ROTOR = 1
"""mix() bit: the exact allocation of the request violated a rotor thrust limit."""
MIX_YAW = 2
"""mix() bit: the yaw torque was reduced (or could not be produced at all, c_m = 0)."""
MIX_THRUST = 4
"""mix() bit: the collective thrust was shifted to keep the roll/pitch torque, or lowered to
make room for the yaw torque at the top of the rotor range (:data:`YAW_MARGIN`)."""
MIX_ROLLPITCH = 8
"""mix() bit: the roll/pitch torque was scaled down (it alone exceeds the rotor range)."""
MIX_INVALID = 16
"""mix() bit: a non-finite request; every rotor was commanded to omega_min."""
YAW_MARGIN = 0.15
"""At most this fraction of the rotor thrust range ``f_max - f_min`` is taken off every rotor
(off the collective) to make room for the yaw torque where the top of the range binds; PX4's
mixer does the same (its minimum yaw margin, 15 % of the output range). Only lowered, never
raised, and only for yaw: at full throttle the yaw authority does not drop to zero."""
YAW_THRUST_FLOOR = TWR_ODD
"""The collective is not lowered for yaw below this many times the vehicle's weight (1.5: the
thrust-to-weight below which ``VehicleParams`` warns of too little margin to tilt and hold
altitude). A vehicle whose loops' thrust cap is near its weight (the 30 % heavy one of
figure8_wind: thrust-to-weight 1.48, 0.9 cap = 1.33 weights) keeps the old priority, thrust over
yaw: its loops need that thrust to hold altitude (docs/mixer.md)."""


@numba.njit(**JIT)
def yaw_margin(fmin, fmax, base, weight):
    """Per-rotor thrust [N] the collective may give up for yaw: :data:`YAW_MARGIN` of the range
    ``[fmin, fmax]`` [N], and no more than keeps the per-rotor collective ``base`` [N] above its
    share of :data:`YAW_THRUST_FLOOR` x ``weight`` [N]; never below 0."""
    return max(min(YAW_MARGIN * (fmax - fmin), base - 0.25 * YAW_THRUST_FLOOR * weight), 0.0)


@numba.njit(**JIT)
def yaw_fit(f0, f1, f2, f3, y0, y1, y2, y3, fmin, fmax, dmax):
    """``(lam, d)``: the largest yaw fraction ``lam`` in [0, 1] and the least per-rotor thrust
    reduction ``d`` in [0, ``dmax``] [N] with every ``f_i - d + lam y_i`` in [fmin, fmax].

    ``f`` [N] are the rotor thrusts already placed (thrust and roll/pitch), ``y`` [N] the yaw
    pattern of the request. ``lam`` is bounded by the top of the range raised by ``dmax`` (the
    rotors the yaw pushes up), by its bottom (those it pushes down) and by the range's width (the
    two together, once the collective is lowered); ``d`` is how far the top then overshoots.
    Both are continuous in the request; ``dmax = 0`` is the old yaw scaling, bit for bit.
    """
    lam = 1.0
    top = -1e300
    for i in range(4):
        f = f0 if i == 0 else (f1 if i == 1 else (f2 if i == 2 else f3))
        y = y0 if i == 0 else (y1 if i == 1 else (y2 if i == 2 else y3))
        if y > 0.0:
            lam = min(lam, (fmax + dmax - f) / y)
        elif y < 0.0:
            lam = min(lam, (fmin - f) / y)
        if dmax <= 0.0:
            continue                # the old yaw scaling, bit for bit
        for j in range(4):
            g = f0 if j == 0 else (f1 if j == 1 else (f2 if j == 2 else f3))
            z = y0 if j == 0 else (y1 if j == 1 else (y2 if j == 2 else y3))
            if y > z:
                lam = min(lam, (fmax - fmin - (f - g)) / (y - z))
    lam = max(lam, 0.0)
    for i in range(4):
        f = f0 if i == 0 else (f1 if i == 1 else (f2 if i == 2 else f3))
        y = y0 if i == 0 else (y1 if i == 1 else (y2 if i == 2 else y3))
        top = max(top, f + lam * y)
    return lam, min(max(top - fmax, 0.0), dmax)

# work-array layout of rk4_step / _deriv
_WK_K = 0                    # 4 stage derivatives, 4 * _NX
_WK_X = 4 * _NX              # stage state, _NX
_WK_D = 5 * _NX              # disturbance eval outputs, 9
WORK_SIZE = 5 * _NX + 9
"""Length of the scratch array of :func:`rk4_step_work`."""


# ----- allocation ---------------------------------------------------------------------------
@numba.njit(**JIT)
def allocation(veh, out):
    """Write the 4x4 allocation matrix A ([T, tau_x, tau_y, tau_z] = A f, f rotor thrusts [N]).

    Same matrix as :meth:`VehicleParams.allocation`: row 0 ones, row 1 ``a y_i``, row 2
    ``-a x_i``, row 3 ``-c_m s_i`` (``a`` arm [m], rotor unit directions ``ROTOR_XY``).
    """
    a = veh[_ARM]
    c = veh[_CM]
    for i in range(4):
        out[0, i] = 1.0
        out[1, i] = a * ROTOR_XY[i, 1]
        out[2, i] = -a * ROTOR_XY[i, 0]
        out[3, i] = -c * ROTOR_SPIN[i]


@numba.njit(**JIT)
def _inv_coef(veh, i):
    """Row i of A^-1: f_i = c0 T + c1 tau_x + c2 tau_y + c3 tau_z (rows of A are orthogonal)."""
    a = veh[_ARM]
    c = veh[_CM]
    sx = 0.0
    sy = 0.0
    sz = 0.0
    for j in range(4):
        sx += (a * ROTOR_XY[j, 1]) ** 2
        sy += (a * ROTOR_XY[j, 0]) ** 2
        sz += (c * ROTOR_SPIN[j]) ** 2
    c1 = a * ROTOR_XY[i, 1] / sx
    c2 = -a * ROTOR_XY[i, 0] / sy
    c3 = -c * ROTOR_SPIN[i] / sz if sz > 0.0 else 0.0
    return 0.25, c1, c2, c3


@numba.njit(**JIT)
def allocation_inverse(veh, out):
    """Write A^-1 (4x4) into ``out``: f = A^-1 [T, tau_x, tau_y, tau_z].

    The rows of the X-frame allocation are mutually orthogonal, so ``A^-1 = A^T diag(1/|row|^2)``.
    With ``c_m = 0`` the yaw row vanishes and its column of the (pseudo-)inverse is zero.
    """
    for i in range(4):
        c0, c1, c2, c3 = _inv_coef(veh, i)
        out[i, 0] = c0
        out[i, 1] = c1
        out[i, 2] = c2
        out[i, 3] = c3


@numba.njit(**JIT)
def mix(veh, thrust, torque, omega_cmd):
    """X-frame mixer with PX4-like saturation priority; writes rotor speed commands [rad/s].

    Args:
        veh: true vehicle array (VEH layout).
        thrust: collective thrust request [N] along body +z.
        torque: torque request (3,) [N m] body FLU.
        omega_cmd: output (4,), rotor speed commands [rad/s] in [omega_min, omega_max].

    The request is inverted exactly (``f = A^-1 [T, tau]``, ``omega = sqrt(f/k_f)``) when every
    rotor thrust lies in ``[k_f omega_min^2, k_f omega_max^2]``. Otherwise, in priority order
    roll/pitch torque > collective thrust > yaw torque:

    1. if the roll/pitch + thrust part fits, the yaw torque is added with the largest factor in
       [0, 1] that keeps every rotor in range, the collective thrust lowered (never raised) by up
       to :data:`YAW_MARGIN` of the rotor range where the top binds, not below
       :data:`YAW_THRUST_FLOOR` weights (:func:`yaw_fit`, :func:`yaw_margin`; PX4's mixer keeps
       the same yaw margin at full throttle); roll/pitch exact;
    2. else yaw is dropped and the collective thrust is shifted by the least amount that fits the
       roll/pitch pattern; if that pattern alone is wider than the rotor range, the roll/pitch
       torque is scaled to the range (its direction kept) and the thrust is the one value that
       fits; then as much yaw as fits around that is added back, by the same rule.

    Returns a bitmask: 0 = exact; :data:`MIX_ROTOR` (1) the exact solution violated a rotor
    limit, :data:`MIX_YAW` (2) yaw torque reduced, :data:`MIX_THRUST` (4) thrust shifted,
    :data:`MIX_ROLLPITCH` (8) roll/pitch scaled, :data:`MIX_INVALID` (16) non-finite request
    (rotors at omega_min). Never writes NaN.
    """
    kf = veh[_KF]
    wmin = veh[_WMIN]
    wmax = veh[_WMAX]
    fmin = kf * wmin * wmin
    fmax = kf * wmax * wmax
    tx = torque[0]
    ty = torque[1]
    tz = torque[2]
    if not (math.isfinite(thrust) and math.isfinite(tx) and math.isfinite(ty)
            and math.isfinite(tz)):
        for i in range(4):
            omega_cmd[i] = wmin
        return MIX_INVALID
    base = 0.0
    rp0 = rp1 = rp2 = rp3 = 0.0
    yw0 = yw1 = yw2 = yw3 = 0.0
    # unrolled per-rotor pieces (no arrays)
    for i in range(4):
        c0, c1, c2, c3 = _inv_coef(veh, i)
        base = c0 * thrust
        r = c1 * tx + c2 * ty
        y = c3 * tz
        if i == 0:
            rp0, yw0 = r, y
        elif i == 1:
            rp1, yw1 = r, y
        elif i == 2:
            rp2, yw2 = r, y
        else:
            rp3, yw3 = r, y
    sat = 0
    c_m_zero = veh[_CM] <= 0.0
    if c_m_zero and tz != 0.0:
        sat |= MIX_YAW
    lo = min(min(rp0 + yw0, rp1 + yw1), min(rp2 + yw2, rp3 + yw3))
    hi = max(max(rp0 + yw0, rp1 + yw1), max(rp2 + yw2, rp3 + yw3))
    lam = 1.0
    if base + lo < fmin or base + hi > fmax:
        sat |= MIX_ROTOR
        rlo = min(min(rp0, rp1), min(rp2, rp3))
        rhi = max(max(rp0, rp1), max(rp2, rp3))
        if not (base + rlo >= fmin and base + rhi <= fmax):
            # roll/pitch + thrust infeasible: shift thrust, scale roll/pitch if needed
            spread = rhi - rlo
            if spread > fmax - fmin:
                k = (fmax - fmin) / spread
                rp0 *= k
                rp1 *= k
                rp2 *= k
                rp3 *= k
                rlo *= k
                sat |= MIX_ROLLPITCH
                nb = fmin - rlo
            else:
                nb = base
                if nb + rlo < fmin:
                    nb = fmin - rlo
                if nb + rhi > fmax:
                    nb = fmax - rhi
            if nb != base:
                sat |= MIX_THRUST
            base = nb
        # largest yaw fraction that fits around the (possibly shifted) thrust/roll/pitch part,
        # the collective lowered by up to YAW_MARGIN of the range where the top binds
        lam, d = yaw_fit(base + rp0, base + rp1, base + rp2, base + rp3, yw0, yw1, yw2, yw3,
                         fmin, fmax, yaw_margin(fmin, fmax, base, veh[_M] * veh[_G]))
        if d > 0.0:
            base -= d
            sat |= MIX_THRUST
        if lam < 1.0 and tz != 0.0:
            sat |= MIX_YAW
    for i in range(4):
        if i == 0:
            f = base + rp0 + lam * yw0
        elif i == 1:
            f = base + rp1 + lam * yw1
        elif i == 2:
            f = base + rp2 + lam * yw2
        else:
            f = base + rp3 + lam * yw3
        f = min(max(f, fmin), fmax)           # rounding guard only
        w = math.sqrt(f / kf)
        omega_cmd[i] = min(max(w, wmin), wmax)
    return sat


@numba.njit(**JIT)
def rotor_wrench(veh, omega, out):
    """Write ``[T [N], tau_x, tau_y, tau_z [N m]]`` produced by rotor speeds omega (4,) [rad/s]."""
    kf = veh[_KF]
    a = veh[_ARM]
    c = veh[_CM]
    t = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(4):
        f = kf * omega[i] * omega[i]
        t += f
        mx += a * ROTOR_XY[i, 1] * f
        my -= a * ROTOR_XY[i, 0] * f
        mz -= c * ROTOR_SPIN[i] * f
    out[0] = t
    out[1] = mx
    out[2] = my
    out[3] = mz


def achieved_wrench(veh, omega):
    """Collective thrust T [N] and body torque (3,) [N m] produced by rotor speeds omega [rad/s]."""
    out = np.empty(4)
    rotor_wrench(np.asarray(veh, dtype=np.float64), np.asarray(omega, dtype=np.float64), out)
    return float(out[0]), out[1:4].copy()


# ----- rigid body -------------------------------------------------------------------------
@numba.njit(**JIT)
def _deriv(t, x, veh, omega_cmd, dist, xdot, dwork):
    """:func:`derivative` with a caller-provided scratch dwork (9,) for the disturbance.

    ``dwork[6:9]`` must hold the wind velocity [m/s] to use (the caller evaluates it).
    """
    m = veh[_M]
    ixx = veh[_IXX]
    iyy = veh[_IYY]
    izz = veh[_IZZ]
    kf = veh[_KF]
    a = veh[_ARM]
    c = veh[_CM]
    wmin = veh[_WMIN]
    wmax = veh[_WMAX]
    tup = veh[_TUP]
    tdn = veh[_TDN]
    # rotors: effective speeds (tau = 0 -> the rotor follows its clamped command instantly)
    thrust = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    hz = 0.0
    for i in range(4):
        cmd = min(max(omega_cmd[i], wmin), wmax)
        wi = x[_R0 + i]
        tau = tup if cmd > wi else tdn
        if tau > 0.0:
            xdot[_R0 + i] = (cmd - wi) / tau
        else:
            wi = cmd
            xdot[_R0 + i] = 0.0
        f = kf * wi * wi
        thrust += f
        mx += a * ROTOR_XY[i, 1] * f
        my -= a * ROTOR_XY[i, 0] * f
        mz -= c * ROTOR_SPIN[i] * f
        hz += ROTOR_SPIN[i] * wi
    hz *= veh[_JR]
    # rotation matrix body->world (tolerates a slightly non-unit q inside RK4 stages)
    qx = x[_Q0]
    qy = x[_Q0 + 1]
    qz = x[_Q0 + 2]
    qw = x[_Q0 + 3]
    n = qx * qx + qy * qy + qz * qz + qw * qw
    s = 2.0 / n if n > 0.0 else 0.0
    r00 = 1.0 - s * (qy * qy + qz * qz)
    r01 = s * (qx * qy - qz * qw)
    r02 = s * (qx * qz + qy * qw)
    r10 = s * (qx * qy + qz * qw)
    r11 = 1.0 - s * (qx * qx + qz * qz)
    r12 = s * (qy * qz - qx * qw)
    r20 = s * (qx * qz - qy * qw)
    r21 = s * (qy * qz + qx * qw)
    r22 = 1.0 - s * (qx * qx + qy * qy)
    # disturbance (accelerations) and wind
    acc = dwork[0:3]
    alp = dwork[3:6]
    wind = dwork[6:9]
    eval_forcing(dist, t, acc, alp)
    # translational
    vax = x[_V0] - wind[0]
    vay = x[_V0 + 1] - wind[1]
    vaz = x[_V0 + 2] - wind[2]
    bx = -veh[_KTX] * (r00 * vax + r10 * vay + r20 * vaz)       # body drag force
    by = -veh[_KTX + 1] * (r01 * vax + r11 * vay + r21 * vaz)
    bz = -veh[_KTX + 2] * (r02 * vax + r12 * vay + r22 * vaz) + thrust
    im = 1.0 / m
    xdot[_P0] = x[_V0]
    xdot[_P0 + 1] = x[_V0 + 1]
    xdot[_P0 + 2] = x[_V0 + 2]
    xdot[_V0] = (r00 * bx + r01 * by + r02 * bz) * im + acc[0]
    xdot[_V0 + 1] = (r10 * bx + r11 * by + r12 * bz) * im + acc[1]
    xdot[_V0 + 2] = (r20 * bx + r21 * by + r22 * bz) * im + acc[2] - veh[_G]
    # attitude kinematics: q' = 1/2 q (x) (w, 0), (x, y, z, w) order
    p = x[_W0]
    q = x[_W0 + 1]
    r = x[_W0 + 2]
    xdot[_Q0] = 0.5 * (qw * p + qy * r - qz * q)
    xdot[_Q0 + 1] = 0.5 * (qw * q + qz * p - qx * r)
    xdot[_Q0 + 2] = 0.5 * (qw * r + qx * q - qy * p)
    xdot[_Q0 + 3] = -0.5 * (qx * p + qy * q + qz * r)
    # rotational: I w' = tau - w x (I w + h e3) - K_r w + I alpha
    lx = ixx * p
    ly = iyy * q
    lz = izz * r + hz
    cx = q * lz - r * ly
    cy = r * lx - p * lz
    cz = p * ly - q * lx
    xdot[_W0] = (mx - cx - veh[_KRX] * p) / ixx + alp[0]
    xdot[_W0 + 1] = (my - cy - veh[_KRX + 1] * q) / iyy + alp[1]
    xdot[_W0 + 2] = (mz - cz - veh[_KRX + 2] * r) / izz + alp[2]


@numba.njit(**JIT)
def derivative(t, x, veh, omega_cmd, dist, xdot):
    """Write the state derivative dx/dt (STATE_SIZE,) at time t [s] into ``xdot``.

    Args:
        t: time [s] (disturbances are functions of absolute time).
        x: state (STATE_SIZE,): P [m], V [m/s] world ENU, Q (x,y,z,w) body->world, W [rad/s]
            body FLU, ROTOR speeds [rad/s].
        veh: true vehicle array (VEH layout).
        omega_cmd: rotor speed commands (4,) [rad/s], clamped to [omega_min, omega_max].
        dist: disturbance array (DIST_SIZE,), accelerations converted here with the true m, I.
        xdot: output (STATE_SIZE,).

    With a zero rotor time constant the rotor's effective speed is its command (its derivative is
    0; :func:`rk4_step` then sets the state to the command).
    """
    dwork = np.empty(9)
    eval_wind(dist, t, x[_P0:_P0 + 3], dwork[6:9])
    _deriv(t, x, veh, omega_cmd, dist, xdot, dwork)


@numba.njit(**JIT)
def rk4_step_work(t, dt, x, veh, omega_cmd, dist, x_out, work):
    """:func:`rk4_step` with a caller-provided scratch ``work`` (WORK_SIZE,): no allocation."""
    k1 = work[_WK_K:_WK_K + _NX]
    k2 = work[_WK_K + _NX:_WK_K + 2 * _NX]
    k3 = work[_WK_K + 2 * _NX:_WK_K + 3 * _NX]
    k4 = work[_WK_K + 3 * _NX:_WK_K + 4 * _NX]
    xs = work[_WK_X:_WK_X + _NX]
    dw = work[_WK_D:_WK_D + 9]
    h2 = 0.5 * dt
    # wind: sampled once per physics step at mid-step (zero-order hold on the physics grid; the
    # turbulence has no energy near the 1 kHz step rate) - the forcing terms stay per stage
    eval_wind(dist, t + h2, x[_P0:_P0 + 3], dw[6:9])
    _deriv(t, x, veh, omega_cmd, dist, k1, dw)
    for i in range(_NX):
        xs[i] = x[i] + h2 * k1[i]
    _deriv(t + h2, xs, veh, omega_cmd, dist, k2, dw)
    for i in range(_NX):
        xs[i] = x[i] + h2 * k2[i]
    _deriv(t + h2, xs, veh, omega_cmd, dist, k3, dw)
    for i in range(_NX):
        xs[i] = x[i] + dt * k3[i]
    _deriv(t + dt, xs, veh, omega_cmd, dist, k4, dw)
    h6 = dt / 6.0
    for i in range(_NX):          # element-wise: x_out may be x
        x_out[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    # unit quaternion
    n = math.sqrt(x_out[_Q0] ** 2 + x_out[_Q0 + 1] ** 2 + x_out[_Q0 + 2] ** 2
                  + x_out[_Q0 + 3] ** 2)
    if n > 0.0:
        for i in range(4):
            x_out[_Q0 + i] /= n
    else:
        x_out[_Q0] = 0.0
        x_out[_Q0 + 1] = 0.0
        x_out[_Q0 + 2] = 0.0
        x_out[_Q0 + 3] = 1.0
    # rotor speeds: instant rotors take their command, all clamped to the limits
    wmin = veh[_WMIN]
    wmax = veh[_WMAX]
    for i in range(4):
        cmd = min(max(omega_cmd[i], wmin), wmax)
        w = x_out[_R0 + i]
        tau = veh[_TUP] if cmd > x[_R0 + i] else veh[_TDN]
        if tau <= 0.0:
            w = cmd
        x_out[_R0 + i] = min(max(w, wmin), wmax)


@numba.njit(**JIT)
def rk4_step(t, dt, x, veh, omega_cmd, dist, x_out):
    """One classical RK4 step of dt [s] from state x at time t [s], constant rotor command.

    Writes the new state into ``x_out`` (may be ``x`` itself): quaternion renormalised, rotor
    speeds clamped to [omega_min, omega_max] (a rotor with a zero time constant in the direction
    of its command ends exactly at the command). Allocates one small scratch array; hot loops can
    use :func:`rk4_step_work` with a preallocated one.
    """
    work = np.empty(WORK_SIZE)
    rk4_step_work(t, dt, x, veh, omega_cmd, dist, x_out, work)


def hover_state(veh, pos=(0.0, 0.0, 0.0), yaw=0.0):
    """A state at rest at ``pos`` [m] with heading ``yaw`` [rad] and rotors at hover speed [rad/s].

    Hover speed: ``sqrt(m g / (4 k_f))``, clamped to the rotor limits.
    """
    veh = np.asarray(veh, dtype=np.float64)
    x = np.zeros(_NX)
    x[_P0:_P0 + 3] = pos
    x[_Q0 + 2] = math.sin(0.5 * yaw)
    x[_Q0 + 3] = math.cos(0.5 * yaw)
    wh = math.sqrt(veh[_M] * veh[_G] / (4.0 * veh[_KF]))
    x[_R0:_R0 + 4] = min(max(wh, veh[_WMIN]), veh[_WMAX])
    return x
