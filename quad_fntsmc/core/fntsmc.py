"""FNTSMC position and attitude laws with the per-channel RBFNN estimator (algorithm.md 3, 4).

Controllers ``fntsmc_rbfnn`` (network on) and ``fntsmc`` (same law, ``rbfnn.enabled = 0`` in both
halves, see :data:`VARIANT_OVERRIDES`). Frames: world ENU, body FLU, SI. All gains are per unit
mass / inertia (the position law is in m/s^2, the attitude law in rad/s^2, ``tau = I_bar (...)``),
so the same defaults fit any vehicle; only the packed nominal vehicle differs.

Position half (algorithm.md 3.3, per axis i in x, y, z)::

    e = P - P_d,  e_dot = v - P_d_dot,  s = e_dot + beta theta(e)                        (8)
    u_p = P_d_ddot - beta theta'(e) e_dot - F_hat - k1 s - k2 s^[rho] - k_s tanh(s/eps_b)   (C1)

then :func:`setpoint.limit_acceleration` (tilt, thrust limits; P6) and
:func:`setpoint.acceleration_to_attsp` (ENU eq. 2, psi_d = ref[RYAW]). ``SP_W`` is the body rate
[rad/s, FLU] of the commanded attitude q_d, for an attitude half that takes a rate feed-forward
(an autopilot's attitude loop, the pid half): ``omega = 2 Im(conj(q_prev) q_d) / dt`` over the
shorter rotation, low-passed with time constant ``rate_feedforward.tau`` (0 when
``rate_feedforward.enabled`` is 0, and on the first call). ``SP_WDOT`` is 0 ("unknown"). This
module's attitude half ignores both: it derives Theta_d_dot, Theta_d_ddot from its own command
filter, so the feed-forward leaves the wrench-level loop unchanged.

Attitude half (algorithm.md 3.4 "exact kinematics" option, per axis roll, pitch, yaw)::

    Theta from the quaternion (ZYX), Theta_d raw from SP_Q -> command filter (3.5 b)
    e = Theta - Theta_d (yaw wrapped, P10),  e_dot = W(Theta) Omega - Theta_d_dot
    u_Theta = ff Theta_d_ddot - beta theta'(e) e_dot - F_hat - k1 s - k2 s^[rho] - k_s tanh(s/eps_b)
    tau = I_bar W^-1 (u_Theta - W_dot Omega) + Omega x I_bar Omega

Rates output (:func:`attitude_rates_step`, for an autopilot's rate loop): the same command filter
and error, and the body rate that keeps the attitude on the manifold of eq. (8)::

    Theta_dot_cmd = Theta_d_dot - beta_r theta(e),   Omega_cmd = W(Theta)^-1 Theta_dot_cmd

clipped per axis to ``rate_output.rate_max``. With perfect rate tracking s = 0 holds exactly:
finite-time sliding to the sigma band, then exponential at the rate beta_r kappa1 [1/s].

Choice: the exact Euler kinematics (Theta_dot = W Omega) instead of (C2) with Theta_dot = Omega,
because the cascade commands up to 35 deg tilt where the small-angle form loses ~20 % of gain and
couples the axes; Omega x I Omega is compensated explicitly so -Gamma(Omega) is dropped (3.4).
F_hat therefore estimates the lumped disturbance in Euler-acceleration coordinates (rad/s^2).

Normalised adaptation [PROPOSED, ours]: each net learns from ``s / (1 + (s/s_norm)^2)`` instead
of ``s`` in the update of algorithm.md 4 (a normalised-gradient law). Near the manifold
(|s| << s_norm) it is the plain law; in a large transient (a reference that starts moving while
the vehicle is at rest, |s| ~ 1 m/s) the learning rate stays bounded, so the net does not absorb
the reaching transient as a "disturbance". Without it, 20 % of the 1000 figure8_wind Monte Carlo
runs (heavier vehicle, wind) flew away; with it, none (docs/results.md).

Adaptation freeze (P8): a channel's net does not learn while that channel is clamped (position:
bitmask of limit_acceleration, 1 -> x and y, 2 -> z; attitude: per-axis torque clip or the mixer
feasibility reduction) or while meas[ADAPT] == 0 or the incoming setpoint is invalid.
"""

import math

import numba
import numpy as np

from quad_fntsmc.core import layout as L, rbf, schedule
from quad_fntsmc.core.dynamics import yaw_fit, yaw_margin
from quad_fntsmc.core.gains import GainGroup, GainSpec
from quad_fntsmc.core.manifold import kappa, theta_k, theta_prime_k
from quad_fntsmc.core.mathutil import JIT, all_finite, sig, wrap_pi
from quad_fntsmc.core.setpoint import (acceleration_to_attsp, check_thrust_fractions,
                                       limit_acceleration)
from quad_fntsmc.errors import ConfigError

# ---------------------------------------------------------------------------------------------
# params layout (both halves share the first COMMON_SIZE entries; 3-vectors are per axis)
K_ALPHA = 0      # alpha (3) [-]
K_BETA = 3       # beta (3) [1/s * unit^(1-alpha)]
K_SIGMA = 6      # sigma (3) [m or rad]
K_KAP1 = 9       # kappa1 (3) derived
K_KAP2 = 12      # kappa2 (3) derived
K_K1 = 15        # k1 (3) [1/s]
K_K2 = 18        # k2 (3)
K_RHO = 21       # rho (3)
K_KS = 24        # k_s (3) [m/s^2 or rad/s^2]
K_EPS = 27       # eps_b (3) [m/s or rad/s]
R_EN = 30        # rbfnn enabled (0/1)
R_N = 31         # node count
R_B = 32         # node width (normalised units)
R_C1 = 33        # input scale of e (3)
R_C2 = 36        # input scale of e_dot (3)
R_GAM = 39       # learning rate Gamma (3)
R_SIGW = 42      # leakage sigma_w (3) [1/s]
R_WMAX = 45      # weight norm bound (3)
R_SNORM = 48     # adaptation normalisation s_n (3) [m/s or rad/s]
COMMON_SIZE = 51
# position half
PP_MASS = 51     # nominal mass [kg]
PP_G = 52        # gravity [m/s^2]
PP_TILT = 53     # tilt limit [rad]
PP_AMIN = 54     # minimum specific thrust [m/s^2]
PP_AMAX = 55     # maximum specific thrust [m/s^2]
PP_HOVER = 56    # nominal hover thrust [N]
PP_RFF_EN = 57   # body-rate feed-forward enabled (0/1)
PP_RFF_TAU = 58  # body-rate feed-forward low-pass time constant [s]
POSITION_PARAM_SIZE = 59
# attitude half
PA_INERTIA = 51  # nominal Ixx, Iyy, Izz [kg m^2]
PA_WN = 54       # command filter natural frequency [rad/s]
PA_ZETA = 55     # command filter damping [-]
PA_FF = 56       # scale of the Theta_d_ddot feed-forward [0, 1]
PA_TAU = 57      # torque limits (3) [N m]
PA_AINV = 60     # nominal allocation inverse (4x4 row major): f = Ainv [T, tau]
PA_FMIN = 76     # rotor thrust min [N]
PA_FMAX = 77     # rotor thrust max [N]
PA_HOVER = 78    # nominal hover thrust [N]
PA_TMAX = 79     # collective thrust max [N]
PA_RBETA = 80    # rates output: manifold gain beta_r (3)
PA_RMAX = 83     # rates output: body-rate limits (3) [rad/s]
ATTITUDE_PARAM_SIZE = 86

# mem layout
M_INIT = 0                      # 0 at reset -> first call
M_W = 1                         # position: weights 3 x N_MAX
M_QPREV = M_W + 3 * rbf.N_MAX   # position: previous commanded quaternion q_d (4)
M_WFF = M_QPREV + 4             # position: low-passed body rate of q_d (3) [rad/s]
POSITION_MEM_SIZE = M_WFF + 3
MA_XF = 1                       # attitude: filter state Theta_d (3)
MA_VF = 4                       # attitude: filter state Theta_d_dot (3)
MA_W = 7                        # attitude: weights 3 x N_MAX
ATTITUDE_MEM_SIZE = MA_W + 3 * rbf.N_MAX

O_ATT_D0 = L.O_ATT_D.start
O_FHAT0 = L.O_FHAT.start
O_S0 = L.O_S.start
MQ0 = L.Q.start
SP_Q0 = L.SP_Q.start
SP_W0 = L.SP_W.start
SP_WDOT0 = L.SP_WDOT.start
R_RATE0 = L.R_RATE.start


# ---------------------------------------------------------------------------------------------
# kernels
@numba.njit(**JIT)
def _channel(i, e, e_dot, acc_ff, params, mem, woff):
    """Sliding variable s (8) and virtual control of channel i (C1/C2 without model terms).

    Returns (u, s, f_hat): ``u = acc_ff - beta theta'(e) e_dot - F_hat - k1 s - k2 s^[rho]
    - k_s tanh(s/eps_b)`` [m/s^2 or rad/s^2].
    """
    al = params[K_ALPHA + i]
    be = params[K_BETA + i]
    sg = params[K_SIGMA + i]
    ka1 = params[K_KAP1 + i]
    ka2 = params[K_KAP2 + i]
    s = e_dot + be * theta_k(e, al, sg, ka1, ka2)
    f_hat = 0.0
    if params[R_EN] > 0.5:
        f_hat = rbf.output(e, e_dot, params[R_C1 + i], params[R_C2 + i], int(params[R_N]),
                           params[R_B], mem, woff)
    u = (acc_ff - be * theta_prime_k(e, al, sg, ka1, ka2) * e_dot - f_hat
         - params[K_K1 + i] * s - params[K_K2 + i] * sig(s, params[K_RHO + i]))
    ks = params[K_KS + i]
    if ks > 0.0:
        u -= ks * math.tanh(s / params[K_EPS + i])
    return u, s, f_hat


@numba.njit(**JIT)
def _learn(i, e, e_dot, s, dt, params, mem, woff):
    """RBFNN update of channel i (algorithm.md 4); returns the channel's squared weight norm."""
    n = int(params[R_N])
    sn = params[R_SNORM + i]
    s = s / (1.0 + (s / sn) * (s / sn))      # normalised gradient: bounded rate in transients
    w = rbf.update(e, e_dot, s, dt, params[R_C1 + i], params[R_C2 + i], n, params[R_B],
                   params[R_GAM + i], params[R_SIGW + i], params[R_WMAX + i], mem, woff)
    return w * w


@numba.njit(**JIT)
def _euler(q0, q1, q2, q3):
    """ZYX (roll, pitch, yaw) [rad] of quaternion (x, y, z, w), as mathutil.quat_to_euler."""
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if n > 0.0:
        q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
    else:
        q0, q1, q2, q3 = 0.0, 0.0, 0.0, 1.0
    roll = math.atan2(2.0 * (q3 * q0 + q1 * q2), 1.0 - 2.0 * (q0 * q0 + q1 * q1))
    x = 2.0 * (q3 * q1 - q2 * q0)
    x = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
    pitch = math.asin(x)
    yaw = math.atan2(2.0 * (q3 * q2 + q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    return roll, pitch, yaw


FF_DT_MIN = 1e-3
"""Smallest dt [s] the rate feed-forward differentiates over."""


@numba.njit(**JIT)
def _rate_feedforward(dt, attsp, params, mem):
    """Write attsp[SP_W]: the low-passed body rate [rad/s, FLU] of the commanded q_d (SP_Q).

    ``omega = 2 Im(conj(q_prev) q_d) / dt`` with q_d's sign flipped when ``q_prev . q_d < 0`` (the
    shorter rotation: q and -q are one attitude), then ``w += (1 - exp(-dt/tau)) (omega - w)``.
    First call (mem[M_INIT] == 0) or dt < FF_DT_MIN: no new rate (0 on the first call; a
    caller whose clock repeated or went back gets the clamped minimum dt, and dividing a real
    step's rotation by it would spike the rate). The memory
    is kept up to date while the feed-forward is disabled (SP_W = 0), so enabling it in flight
    does not start from a stale q_prev.
    """
    x, y, z, w = attsp[SP_Q0], attsp[SP_Q0 + 1], attsp[SP_Q0 + 2], attsp[SP_Q0 + 3]
    if mem[M_INIT] == 0.0:
        for i in range(3):
            mem[M_WFF + i] = 0.0
    else:
        px, py, pz, pw = mem[M_QPREV], mem[M_QPREV + 1], mem[M_QPREV + 2], mem[M_QPREV + 3]
        if px * x + py * y + pz * z + pw * w < 0.0:
            x, y, z, w = -x, -y, -z, -w
        if dt >= FF_DT_MIN:
            # vector part of conj(q_prev) * q_d = (omega dt / 2) to first order
            k = 2.0 / dt
            a = 1.0 - math.exp(-dt / params[PP_RFF_TAU])
            om0 = k * (pw * x - px * w - py * z + pz * y)
            om1 = k * (pw * y - py * w - pz * x + px * z)
            om2 = k * (pw * z - pz * w - px * y + py * x)
            mem[M_WFF] += a * (om0 - mem[M_WFF])
            mem[M_WFF + 1] += a * (om1 - mem[M_WFF + 1])
            mem[M_WFF + 2] += a * (om2 - mem[M_WFF + 2])
    mem[M_QPREV] = x
    mem[M_QPREV + 1] = y
    mem[M_QPREV + 2] = z
    mem[M_QPREV + 3] = w
    on = params[PP_RFF_EN] > 0.5
    for i in range(3):
        attsp[SP_W0 + i] = mem[M_WFF + i] if on else 0.0


@numba.njit(**JIT)
def _invalid_setpoint(ref, params, attsp, pinfo):
    """SP_VALID = 0: level at the reference yaw (0 if not finite), nominal hover thrust, zero
    rates; pinfo zeroed."""
    yaw = ref[L.RYAW]
    if not math.isfinite(yaw):
        yaw = 0.0
    attsp[L.SP_THRUST] = params[PP_HOVER]
    attsp[SP_Q0] = 0.0
    attsp[SP_Q0 + 1] = 0.0
    attsp[SP_Q0 + 2] = math.sin(0.5 * yaw)
    attsp[SP_Q0 + 3] = math.cos(0.5 * yaw)
    for k in range(3):
        attsp[SP_W0 + k] = 0.0
        attsp[SP_WDOT0 + k] = 0.0
    attsp[L.SP_VALID] = 0.0
    for k in range(L.PINFO_SIZE):
        pinfo[k] = 0.0


@numba.njit(**JIT)
def position_step(dt, meas, ref, params, mem, attsp, pinfo):
    """Position half of FNTSMC(+RBFNN): writes attsp (12,) and pinfo (11,); see module doc.

    dt [s]; meas (14,) P, V, Q, W, ADAPT; ref (18,); params (POSITION_PARAM_SIZE,);
    mem (POSITION_MEM_SIZE,). SP_W is the body-rate feed-forward of :func:`_rate_feedforward`,
    SP_WDOT = 0. Non-finite meas/ref/dt, or finite ones so large that the law's output overflows
    (a velocity of 1e308) -> SP_VALID = 0, level hover setpoint at the nominal hover thrust, zero
    rates, mem untouched.
    """
    ok = all_finite(meas) and all_finite(ref) and math.isfinite(dt)
    if not ok:
        _invalid_setpoint(ref, params, attsp, pinfo)
        return
    g = params[PP_G]
    n = int(params[R_N])
    enabled = params[R_EN] > 0.5
    # (C1) per axis, u_p into pinfo[PI_UP] (scratch, no allocation)
    for i in range(3):
        e = meas[i] - ref[i]
        ed = meas[3 + i] - ref[3 + i]
        u, s, fh = _channel(i, e, ed, ref[6 + i], params, mem, M_W + i * rbf.N_MAX)
        pinfo[i] = u
        pinfo[3 + i] = fh
        pinfo[7 + i] = s
    if not (math.isfinite(pinfo[0]) and math.isfinite(pinfo[1]) and math.isfinite(pinfo[2])):
        _invalid_setpoint(ref, params, attsp, pinfo)    # before the clamp makes inf * 0 = NaN
        return
    up = pinfo[L.PI_UP]
    sat = limit_acceleration(up, g, params[PP_TILT], params[PP_AMIN], params[PP_AMAX], up)
    acceleration_to_attsp(up, g, ref[L.RYAW], params[PP_MASS], attsp)
    _rate_feedforward(dt, attsp, params, mem)
    for k in range(3):
        attsp[SP_WDOT0 + k] = 0.0
    attsp[L.SP_VALID] = 1.0
    pinfo[L.PI_SAT] = 1.0 if sat != 0 else 0.0
    # adaptation (after the clamp, so a clamped channel is frozen - P8)
    w2 = 0.0
    adapt = meas[L.ADAPT] > 0.5 and enabled and dt > 0.0
    for i in range(3):
        off = M_W + i * rbf.N_MAX
        frozen = (sat & 1) != 0 if i < 2 else (sat & 2) != 0
        if adapt and not frozen:
            e = meas[i] - ref[i]
            ed = meas[3 + i] - ref[3 + i]
            w2 += _learn(i, e, ed, pinfo[7 + i], dt, params, mem, off)
        else:
            w2 += rbf.norm2(n, mem, off)
    pinfo[L.PI_WNORM] = math.sqrt(w2)
    mem[M_INIT] = 1.0


@numba.njit(**JIT)
def _mix_scale(params, t0, t1, t2, b0, b1, b2, b3):
    """Largest lambda in [0, 1] with f = base + lambda Ainv[:,1:4] (t0,t1,t2) in [fmin, fmax].

    ``base`` is the rotor thrust vector (4 scalars) already committed.
    """
    fmin = params[PA_FMIN]
    fmax = params[PA_FMAX]
    lam = 1.0
    for r in range(4):
        a = PA_AINV + 4 * r
        d = params[a + 1] * t0 + params[a + 2] * t1 + params[a + 3] * t2
        base = b0 if r == 0 else (b1 if r == 1 else (b2 if r == 2 else b3))
        if d > 1e-12:
            lim = (fmax - base) / d
        elif d < -1e-12:
            lim = (fmin - base) / d
        else:
            continue
        if lim < lam:
            lam = lim
    return 0.0 if lam < 0.0 else lam


@numba.njit(**JIT)
def _command_filter(dt, rd0, rd1, rd2, params, mem):
    """Advance the Theta_d command filter (3.5 b) towards the raw desired angles rd [rad].

    Second order (omega_n, zeta), backward-Euler discretisation (stable for any dt); yaw wraps.
    Updates Theta_d (mem[MA_XF]) and Theta_d_dot (mem[MA_VF]); the first call (mem[M_INIT] == 0)
    starts at rd with zero rate. Returns Theta_d_ddot (3 scalars) [rad/s^2].
    """
    wn = params[PA_WN]
    ze = params[PA_ZETA]
    if mem[M_INIT] == 0.0:
        mem[MA_XF] = rd0
        mem[MA_XF + 1] = rd1
        mem[MA_XF + 2] = rd2
        mem[MA_VF] = 0.0
        mem[MA_VF + 1] = 0.0
        mem[MA_VF + 2] = 0.0
    den = 1.0 + 2.0 * ze * wn * dt + wn * wn * dt * dt
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    for i in range(3):
        r = rd0 if i == 0 else (rd1 if i == 1 else rd2)
        x = mem[MA_XF + i]
        v = mem[MA_VF + i]
        dx = r - x
        if i == 2:
            dx = wrap_pi(dx)
        v = (v + dt * wn * wn * dx) / den
        x = x + dt * v
        dx -= dt * v
        acc = wn * wn * dx - 2.0 * ze * wn * v
        if i == 2:
            x = wrap_pi(x)
        mem[MA_XF + i] = x
        mem[MA_VF + i] = v
        if i == 0:
            a0 = acc
        elif i == 1:
            a1 = acc
        else:
            a2 = acc
    return a0, a1, a2


@numba.njit(**JIT)
def _euler_trig(ph, th):
    """(sin phi, cos phi, sin theta, cos theta) with cos theta kept >= 0.01 (W^-1 stays finite
    near +-90 deg pitch)."""
    cth = math.cos(th)
    if cth < 1e-2:
        cth = 1e-2
    return math.sin(ph), math.cos(ph), math.sin(th), cth


@numba.njit(**JIT)
def _body_rate_of(sph, cph, sth, cth, v0, v1, v2):
    """Omega = W(Theta)^-1 Theta_dot [rad/s, FLU] of ZYX Euler rates v (the inverse of the exact
    kinematics Theta_dot = W(Theta) Omega); trig values from :func:`_euler_trig`."""
    return v0 - sth * v2, cph * v1 + sph * cth * v2, -sph * v1 + cph * cth * v2


@numba.njit(**JIT)
def _thrust_passthrough(thrust, params):
    """The collective thrust [N] clipped to [4 f_min, T_max] of the nominal vehicle, and whether
    it was clipped."""
    tmin = 4.0 * params[PA_FMIN]
    if thrust > params[PA_TMAX]:
        return params[PA_TMAX], True
    if thrust < tmin:
        return tmin, True
    return thrust, False


@numba.njit(**JIT)
def attitude_step(dt, meas, attsp, params, mem, out):
    """Attitude half of FNTSMC(+RBFNN): writes out (16,); see module doc.

    dt [s]; meas (14,); attsp (12,) from a position half; params (ATTITUDE_PARAM_SIZE,);
    mem (ATTITUDE_MEM_SIZE,). Non-finite meas/attsp/dt -> O_VALID = 0, thrust = attsp thrust if
    finite (else nominal hover), zero torque, mem untouched. An attsp flagged invalid (finite) is
    executed but the output is flagged invalid and adaptation is frozen.
    """
    ok = all_finite(meas) and all_finite(attsp) and math.isfinite(dt)
    if not ok:
        th = attsp[L.SP_THRUST]
        if not math.isfinite(th):
            th = params[PA_HOVER]
        th = min(max(th, 0.0), params[PA_TMAX])
        for k in range(L.OUT_SIZE):
            out[k] = 0.0
        out[L.O_THRUST] = th
        out[L.O_VALID] = 0.0
        out[L.O_SAT] = 0.0
        return
    n = int(params[R_N])
    enabled = params[R_EN] > 0.5
    # measured and raw desired Euler angles (ZYX)
    ph, th, ps = _euler(meas[6], meas[7], meas[8], meas[9])
    rd0, rd1, rd2 = _euler(attsp[1], attsp[2], attsp[3], attsp[4])
    a0, a1, a2 = _command_filter(dt, rd0, rd1, rd2, params, mem)
    # exact Euler kinematics Theta_dot = W(Theta) Omega
    p, q, rr = meas[10], meas[11], meas[12]
    sph, cph, sth, cth = _euler_trig(ph, th)
    tth = sth / cth
    phd = p + sph * tth * q + cph * tth * rr
    thd = cph * q - sph * rr
    psd = (sph * q + cph * rr) / cth
    # W_dot Omega
    c2 = cth * cth
    wd0 = (cph * phd * tth + sph * thd / c2) * q + (-sph * phd * tth + cph * thd / c2) * rr
    wd1 = -sph * phd * q - cph * phd * rr
    wd2 = ((cph * phd / cth + sph * sth * thd / c2) * q
           + (-sph * phd / cth + cph * sth * thd / c2) * rr)
    ff = params[PA_FF]
    u0 = 0.0
    u1 = 0.0
    u2 = 0.0
    for i in range(3):
        meas_a = ph if i == 0 else (th if i == 1 else ps)
        rate = phd if i == 0 else (thd if i == 1 else psd)
        acc = a0 if i == 0 else (a1 if i == 1 else a2)
        e = meas_a - mem[MA_XF + i]
        if i == 2:
            e = wrap_pi(e)
        ed = rate - mem[MA_VF + i]
        u, s, fh = _channel(i, e, ed, ff * acc, params, mem, MA_W + i * rbf.N_MAX)
        out[O_ATT_D0 + i] = mem[MA_XF + i]
        out[O_FHAT0 + i] = fh
        out[O_S0 + i] = s
        if i == 0:
            u0 = u
        elif i == 1:
            u1 = u
        else:
            u2 = u
    # tau = I W^-1 (u - W_dot Omega) + Omega x I Omega
    om0, om1, om2 = _body_rate_of(sph, cph, sth, cth, u0 - wd0, u1 - wd1, u2 - wd2)
    ix, iy, iz = params[PA_INERTIA], params[PA_INERTIA + 1], params[PA_INERTIA + 2]
    t0 = ix * om0 + (iz - iy) * q * rr
    t1 = iy * om1 + (ix - iz) * rr * p
    t2 = iz * om2 + (iy - ix) * p * q
    # per-axis torque clip
    satmask = 0
    lim0, lim1, lim2 = params[PA_TAU], params[PA_TAU + 1], params[PA_TAU + 2]
    if t0 > lim0 or t0 < -lim0:
        t0 = lim0 if t0 > 0.0 else -lim0
        satmask |= 1
    if t1 > lim1 or t1 < -lim1:
        t1 = lim1 if t1 > 0.0 else -lim1
        satmask |= 2
    if t2 > lim2 or t2 < -lim2:
        t2 = lim2 if t2 > 0.0 else -lim2
        satmask |= 4
    # thrust passthrough (clipped to the nominal collective range) and mixer feasibility:
    # rotor thrusts f = Ainv [T, tau] within [fmin, fmax]; roll/pitch keep priority over yaw
    thrust, clipped = _thrust_passthrough(attsp[L.SP_THRUST], params)
    if clipped:
        satmask |= 8
    b0 = params[PA_AINV + 0] * thrust
    b1 = params[PA_AINV + 4] * thrust
    b2 = params[PA_AINV + 8] * thrust
    b3 = params[PA_AINV + 12] * thrust
    lam = _mix_scale(params, t0, t1, 0.0, b0, b1, b2, b3)
    if lam < 1.0:
        t0 *= lam
        t1 *= lam
        satmask |= 3
    b0 += params[PA_AINV + 1] * t0 + params[PA_AINV + 2] * t1
    b1 += params[PA_AINV + 5] * t0 + params[PA_AINV + 6] * t1
    b2 += params[PA_AINV + 9] * t0 + params[PA_AINV + 10] * t1
    b3 += params[PA_AINV + 13] * t0 + params[PA_AINV + 14] * t1
    # yaw: as much as the plant's mixer makes room for (dynamics.mix lowers the collective by up
    # to YAW_MARGIN of the rotor range where the top binds, not below YAW_THRUST_FLOOR weights);
    # the thrust is left to it. The yaw adaptation freezes where the yaw needs that room at all
    fmin, fmax = params[PA_FMIN], params[PA_FMAX]
    if _mix_scale(params, 0.0, 0.0, t2, b0, b1, b2, b3) < 1.0:
        satmask |= 4
        lam, _ = yaw_fit(b0, b1, b2, b3, params[PA_AINV + 3] * t2, params[PA_AINV + 7] * t2,
                         params[PA_AINV + 11] * t2, params[PA_AINV + 15] * t2, fmin, fmax,
                         yaw_margin(fmin, fmax, params[PA_AINV + 0] * thrust,
                                    params[PA_HOVER]))
        t2 *= lam
    out[L.O_THRUST] = thrust
    out[1] = t0
    out[2] = t1
    out[3] = t2
    valid = attsp[L.SP_VALID] > 0.5
    out[L.O_VALID] = 1.0 if valid else 0.0
    out[L.O_SAT] = 1.0 if satmask != 0 else 0.0
    # adaptation, frozen per clipped channel (P8)
    adapt = meas[L.ADAPT] > 0.5 and enabled and valid and dt > 0.0
    w2 = 0.0
    for i in range(3):
        off = MA_W + i * rbf.N_MAX
        if adapt and (satmask & (1 << i)) == 0:
            meas_a = ph if i == 0 else (th if i == 1 else ps)
            rate = phd if i == 0 else (thd if i == 1 else psd)
            e = meas_a - mem[MA_XF + i]
            if i == 2:
                e = wrap_pi(e)
            ed = rate - mem[MA_VF + i]
            w2 += _learn(i, e, ed, out[O_S0 + i], dt, params, mem, off)
        else:
            w2 += rbf.norm2(n, mem, off)
    out[L.O_WNORM] = math.sqrt(w2)
    mem[M_INIT] = 1.0


@numba.njit(**JIT)
def attitude_rates_step(dt, meas, attsp, params, mem, rout):
    """Rates output of the attitude half, for an autopilot's rate loop: writes rout (6,).

    dt [s]; meas (14,); attsp (12,); params (ATTITUDE_PARAM_SIZE,); mem (ATTITUDE_MEM_SIZE,),
    shared with :func:`attitude_step` (switching outputs keeps the command filter). The command
    filter gives Theta_d, Theta_d_dot; ``e = Theta - Theta_d`` (yaw wrapped);
    ``Theta_dot_cmd = Theta_d_dot - beta_r theta(e)`` puts the attitude on s = 0 of eq. (8);
    ``R_RATE = W(Theta)^-1 Theta_dot_cmd`` [rad/s, FLU] clipped to +-rate_max per axis;
    ``R_THRUST`` = SP_THRUST clipped to [4 f_min, T_max] [N]; R_SAT when either was clipped.

    The RBFNN is neither evaluated nor trained: it estimates an acceleration-level disturbance
    (rad/s^2) that only a torque can cancel, and below this output the autopilot's rate loop
    (PID with integrator) rejects that disturbance itself. An attsp flagged invalid (finite) is
    executed with R_VALID = 0. Non-finite meas/attsp/dt -> R_VALID = 0, zero rates, nominal hover
    thrust, mem untouched.
    """
    if not (all_finite(meas) and all_finite(attsp) and math.isfinite(dt)):
        for k in range(L.RATES_OUT_SIZE):
            rout[k] = 0.0
        rout[L.R_THRUST] = params[PA_HOVER]
        return
    ph, th, ps = _euler(meas[MQ0], meas[MQ0 + 1], meas[MQ0 + 2], meas[MQ0 + 3])
    rd0, rd1, rd2 = _euler(attsp[SP_Q0], attsp[SP_Q0 + 1], attsp[SP_Q0 + 2], attsp[SP_Q0 + 3])
    _command_filter(dt, rd0, rd1, rd2, params, mem)
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    for i in range(3):
        e = (ph if i == 0 else (th if i == 1 else ps)) - mem[MA_XF + i]
        if i == 2:
            e = wrap_pi(e)
        th_e = theta_k(e, params[K_ALPHA + i], params[K_SIGMA + i], params[K_KAP1 + i],
                       params[K_KAP2 + i])
        v = mem[MA_VF + i] - params[PA_RBETA + i] * th_e
        if i == 0:
            v0 = v
        elif i == 1:
            v1 = v
        else:
            v2 = v
    sph, cph, sth, cth = _euler_trig(ph, th)
    om0, om1, om2 = _body_rate_of(sph, cph, sth, cth, v0, v1, v2)
    sat = False
    for i in range(3):
        om = om0 if i == 0 else (om1 if i == 1 else om2)
        lim = params[PA_RMAX + i]
        if om > lim or om < -lim:
            om = lim if om > 0.0 else -lim
            sat = True
        rout[R_RATE0 + i] = om
    thrust, clipped = _thrust_passthrough(attsp[L.SP_THRUST], params)
    rout[L.R_THRUST] = thrust
    rout[L.R_VALID] = 1.0 if attsp[L.SP_VALID] > 0.5 else 0.0
    rout[L.R_SAT] = 1.0 if (sat or clipped) else 0.0
    mem[M_INIT] = 1.0


# ---------------------------------------------------------------------------------------------
# gain schema
_BIG = 1e6


def _fntsmc_group(half, unit, angle):
    e_unit = 'rad' if angle else 'm'
    axes = '[roll, pitch, yaw]' if angle else '[x, y, z]'
    return GainGroup('fntsmc', (
        GainSpec('alpha', 0.5, 1.0, f'terminal exponent alpha of seed eq. (8)-(9), per axis {axes}'
                 ' [-] (algorithm.md 2.3: must be > 0.5)', size=3, low_open=True, high_open=True),
        GainSpec('beta', 0.0, _BIG, f'manifold gain beta, eq. (8), per axis {axes} '
                 f'[{e_unit}^(1-alpha)/s]', size=3, low_open=True),
        GainSpec('sigma', 0.0, 10.0, f'half-width of the C1 patch, eq. (9) [{e_unit}]', size=3,
                 low_open=True),
        GainSpec('k1', 0.0, _BIG, 'linear reaching gain k1, algorithm.md 3.2 [1/s]', size=3,
                 low_open=True),
        GainSpec('k2', 0.0, _BIG, f'power reaching gain k2, algorithm.md 3.2 [{unit}^(1-rho)]',
                 size=3, low_open=True),
        GainSpec('rho', 0.0, 1.0, 'reaching exponent rho, algorithm.md 3.2 [-]', size=3,
                 low_open=True, high_open=True),
        GainSpec('k_s', 0.0, _BIG, f'robust tanh term gain, (C1)/(C2) [{unit}]', size=3),
        GainSpec('eps_b', 0.0, _BIG, f'boundary layer of the tanh term [{e_unit}/s]', size=3,
                 low_open=True),
    ))


def _rbfnn_group(unit, angle):
    e_unit = 'rad' if angle else 'm'
    return GainGroup('rbfnn', (
        GainSpec('enabled', 0.0, 1.0, 'use the RBFNN estimate (1) or not (0, controller "fntsmc")',
                 integer=True),
        GainSpec('nodes', 3.0, float(rbf.N_MAX), 'Gaussian nodes per channel [-]', integer=True),
        GainSpec('width', 0.0, 10.0, 'node width b in normalised input units [-]',
                 low_open=True),
        GainSpec('scale_e', 0.0, _BIG, f'input scale c1 of the error [{e_unit}]', size=3,
                 low_open=True),
        GainSpec('scale_edot', 0.0, _BIG, f'input scale c2 of the error rate [{e_unit}/s]',
                 size=3, low_open=True),
        GainSpec('gamma', 0.0, _BIG, f'learning rate Gamma [{unit} per ({e_unit}/s) per s]',
                 size=3, low_open=True),
        GainSpec('sigma_w', 0.0, _BIG, 'sigma-modification leakage [1/s]', size=3),
        GainSpec('w_max', 0.0, _BIG, f'weight norm bound (projection) [{unit}]', size=3,
                 low_open=True),
        GainSpec('s_norm', 0.0, _BIG, f'adaptation normalisation: learn from s/(1+(s/s_norm)^2) '
                 f'[{e_unit}/s]', size=3, low_open=True),
    ))



POSITION_GROUPS = {
    'fntsmc': _fntsmc_group('position', 'm/s^2', False),
    'rbfnn': _rbfnn_group('m/s^2', False),
    'rate_feedforward': GainGroup('rate_feedforward', (
        GainSpec('enabled', 0.0, 1.0, 'write the body rate of the commanded attitude as the SP_W '
                 'feed-forward (1) or zeros (0)', integer=True),
        GainSpec('tau', 0.0, 1.0, 'low-pass time constant of that body rate [s]', low_open=True),
    )),
    'limits': GainGroup('limits', (
        GainSpec('tilt_max', 0.0, 1.4, 'maximum tilt of the thrust vector from vertical [rad]',
                 low_open=True),
        GainSpec('thrust_min', 0.0, 1.0, 'minimum collective thrust, fraction of the nominal '
                 'maximum thrust [-]', high_open=True),
        GainSpec('thrust_max', 0.0, 1.0, 'maximum collective thrust, fraction of the nominal '
                 'maximum thrust [-]', low_open=True),
    ), check_thrust_fractions),
    'schedule': schedule.POSITION_GROUP,
}
"""Position-half gain groups (3-vectors per axis [x, y, z])."""

ATTITUDE_GROUPS = {
    'fntsmc': _fntsmc_group('attitude', 'rad/s^2', True),
    'rbfnn': _rbfnn_group('rad/s^2', True),
    'command_filter': GainGroup('command_filter', (
        GainSpec('omega_n', 0.0, 1000.0, 'natural frequency of the Theta_d filter [rad/s]',
                 low_open=True),
        GainSpec('zeta', 0.0, 5.0, 'damping ratio of the Theta_d filter [-]', low_open=True),
        GainSpec('ff_scale', 0.0, 1.0, 'scale of the Theta_d_ddot feed-forward (P5) [-]'),
    )),
    'limits': GainGroup('limits', (
        GainSpec('torque', 0.0, 1.0, 'torque limit per axis [roll, pitch, yaw], fraction of the '
                 'nominal vehicle torque_max() [-]', size=3, low_open=True),
    )),
    'rate_output': GainGroup('rate_output', (
        GainSpec('beta', 0.0, _BIG, 'manifold gain beta_r of the rates output, Theta_dot_cmd = '
                 'Theta_d_dot - beta_r theta(e), per axis [roll, pitch, yaw] [rad^(1-alpha)/s]',
                 size=3, low_open=True),
        GainSpec('rate_max', 0.0, 50.0, 'body-rate command limit of the rates output per axis '
                 '[rad/s]', size=3, low_open=True),
    )),
    'schedule': schedule.ATTITUDE_GROUP,
}
"""Attitude-half gain groups (3-vectors per axis [roll, pitch, yaw])."""

VARIANT_OVERRIDES = {
    'fntsmc_rbfnn': {},
    'fntsmc': {'position': {'rbfnn': {'enabled': 0}}, 'attitude': {'rbfnn': {'enabled': 0}}},
}
"""Overrides (merged onto config/gains_fntsmc.yaml) that give each controller of this module."""

CASCADE_RATIO = 5.0
"""Attitude/position bandwidth ratio required by :func:`check_cascade` (algorithm.md P9)."""


def bandwidths(grp):
    """(k1, beta kappa1) per axis [1/s] of a validated ``fntsmc`` group: the reaching rate and the
    linear sliding rate inside the sigma patch."""
    al = np.asarray(grp['alpha'], float)
    sg = np.asarray(grp['sigma'], float)
    k1 = (2.0 - al) * sg ** (al - 1.0)
    return np.asarray(grp['k1'], float), np.asarray(grp['beta'], float) * k1


def check_cascade(pos_gains, att_gains, ratio=CASCADE_RATIO):
    """Raise ConfigError unless the attitude loop is ``ratio`` x faster than the position loop.

    Compares like with like (algorithm.md P9): the roll/pitch reaching gain k1 against the
    largest position k1, and the roll/pitch patch gain beta kappa1 (the linear sliding rate inside
    the sigma band [1/s]) against the largest position beta kappa1. Takes the validated nested
    mappings ``{group: {gain: value}}`` of each half.
    """
    pk1, pbk = bandwidths(pos_gains['fntsmc'])
    ak1, abk = bandwidths(att_gains['fntsmc'])
    if ak1[:2].min() < ratio * pk1.max():
        msg = (f'attitude.fntsmc.k1 (roll/pitch min {ak1[:2].min():g} 1/s) must be >= '
               f'{ratio:g} x position.fntsmc.k1 (max {pk1.max():g} 1/s) (cascade, P9)')
        raise ConfigError(msg)
    if abk[:2].min() < ratio * pbk.max():
        msg = (f'attitude.fntsmc.beta*kappa1 (roll/pitch min {abk[:2].min():g} 1/s) must be >= '
               f'{ratio:g} x position.fntsmc.beta*kappa1 (max {pbk.max():g} 1/s): raise '
               f'attitude beta or lower attitude sigma (cascade, P9)')
        raise ConfigError(msg)


def _pack_common(gains, p):
    f = gains['fntsmc']
    al = np.asarray(f['alpha'], float)
    sg = np.asarray(f['sigma'], float)
    p[K_ALPHA:K_ALPHA + 3] = al
    p[K_BETA:K_BETA + 3] = f['beta']
    p[K_SIGMA:K_SIGMA + 3] = sg
    for i in range(3):
        p[K_KAP1 + i], p[K_KAP2 + i] = kappa(al[i], sg[i])
    p[K_K1:K_K1 + 3] = f['k1']
    p[K_K2:K_K2 + 3] = f['k2']
    p[K_RHO:K_RHO + 3] = f['rho']
    p[K_KS:K_KS + 3] = f['k_s']
    p[K_EPS:K_EPS + 3] = f['eps_b']
    r = gains['rbfnn']
    p[R_EN] = float(r['enabled'])
    p[R_N] = float(r['nodes'])
    p[R_B] = r['width']
    p[R_C1:R_C1 + 3] = r['scale_e']
    p[R_C2:R_C2 + 3] = r['scale_edot']
    p[R_GAM:R_GAM + 3] = r['gamma']
    p[R_SIGW:R_SIGW + 3] = r['sigma_w']
    p[R_WMAX:R_WMAX + 3] = r['w_max']
    p[R_SNORM:R_SNORM + 3] = r['s_norm']


def _validated(groups, gains):
    from quad_fntsmc.core.gains import validate_gains
    return validate_gains(groups, gains)


def pack_position(gains, vehicle):
    """Packed params (POSITION_PARAM_SIZE,) from position gains and the nominal VehicleParams.

    ``gains`` is ``{group: {gain: value}}`` for :data:`POSITION_GROUPS` (validated here again,
    which is idempotent). Raises ConfigError if the nominal hover thrust is not inside the thrust
    limits.
    """
    gains = _validated(POSITION_GROUPS, gains)
    p = np.zeros(POSITION_PARAM_SIZE)
    _pack_common(gains, p)
    lim = gains['limits']
    g = vehicle.gravity
    m = vehicle.mass
    p[PP_MASS] = m
    p[PP_G] = g
    p[PP_TILT] = lim['tilt_max']
    p[PP_AMIN] = lim['thrust_min'] * vehicle.thrust_max / m
    p[PP_AMAX] = lim['thrust_max'] * vehicle.thrust_max / m
    p[PP_HOVER] = vehicle.hover_thrust
    p[PP_RFF_EN] = float(gains['rate_feedforward']['enabled'])
    p[PP_RFF_TAU] = gains['rate_feedforward']['tau']
    if not (p[PP_AMIN] < g < p[PP_AMAX]):
        msg = (f'position.limits.thrust_min/thrust_max ({lim["thrust_min"]:g}, '
               f'{lim["thrust_max"]:g} of {vehicle.thrust_max:.3g} N) must bracket the nominal '
               f'hover thrust {vehicle.hover_thrust:.3g} N')
        raise ConfigError(msg)
    return p


def pack_attitude(gains, vehicle):
    """Packed params (ATTITUDE_PARAM_SIZE,) from attitude gains and the nominal VehicleParams."""
    gains = _validated(ATTITUDE_GROUPS, gains)
    p = np.zeros(ATTITUDE_PARAM_SIZE)
    _pack_common(gains, p)
    cf = gains['command_filter']
    p[PA_INERTIA:PA_INERTIA + 3] = vehicle.inertia
    p[PA_WN] = cf['omega_n']
    p[PA_ZETA] = cf['zeta']
    p[PA_FF] = cf['ff_scale']
    p[PA_TAU:PA_TAU + 3] = np.asarray(gains['limits']['torque']) * vehicle.torque_max()
    p[PA_AINV:PA_AINV + 16] = np.linalg.inv(vehicle.allocation()).ravel()
    p[PA_FMIN] = vehicle.rotor_thrust_min
    p[PA_FMAX] = vehicle.rotor_thrust_max
    p[PA_HOVER] = vehicle.hover_thrust
    p[PA_TMAX] = vehicle.thrust_max
    p[PA_RBETA:PA_RBETA + 3] = gains['rate_output']['beta']
    p[PA_RMAX:PA_RMAX + 3] = gains['rate_output']['rate_max']
    return p


def position_info(mem, params):
    """Readable view of a position mem: {'init', 'weights' (3, N), 'body_rate_ff' (3,) [rad/s]}
    (copies)."""
    n = int(params[R_N])
    w = np.array([mem[M_W + i * rbf.N_MAX: M_W + i * rbf.N_MAX + n] for i in range(3)])
    return {'init': bool(mem[M_INIT]), 'weights': w,
            'body_rate_ff': mem[M_WFF:M_WFF + 3].copy()}


def attitude_info(mem, params):
    """Readable view of an attitude mem: filter state and weights (copies)."""
    n = int(params[R_N])
    w = np.array([mem[MA_W + i * rbf.N_MAX: MA_W + i * rbf.N_MAX + n] for i in range(3)])
    return {'init': bool(mem[M_INIT]), 'theta_d': mem[MA_XF:MA_XF + 3].copy(),
            'theta_d_dot': mem[MA_VF:MA_VF + 3].copy(), 'weights': w}
