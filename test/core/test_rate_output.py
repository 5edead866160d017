"""Rates output of the attitude halves (thrust + body rates for an autopilot's rate loop)."""

import math

import numpy as np
import pytest

from quad_fntsmc.core import fntsmc as F
from quad_fntsmc.core import layout as L
from quad_fntsmc.core import pid
from quad_fntsmc.core.controllers import make_attitude_controller
from quad_fntsmc.core.manifold import theta
from quad_fntsmc.core.mathutil import euler_to_quat, quat_mul, quat_to_euler
from quad_fntsmc.core.types import AttitudeSetpoint, RatesCommand, State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError
from rigid_body import packed  # test/core helper

VEH = VehicleParams()


def _fntsmc_params(enabled=1):
    over = {'attitude': {'rbfnn': {'enabled': enabled}}}
    return packed(F, 'fntsmc', VEH, over)[1]


def _meas(rpy=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    meas = np.zeros(L.MEAS_SIZE)
    euler_to_quat(*rpy, meas[L.Q])
    meas[L.W] = w
    meas[L.ADAPT] = 1.0
    return meas


def _attsp(rpy=(0.0, 0.0, 0.0), thrust=VEH.hover_thrust, w=(0.0, 0.0, 0.0)):
    a = np.zeros(L.ATTSP_SIZE)
    a[L.SP_THRUST] = thrust
    euler_to_quat(*rpy, a[L.SP_Q])
    a[L.SP_W] = w
    a[L.SP_VALID] = 1.0
    return a


def test_default_patch_gains_are_px4_attitude_p():
    """beta_r kappa1 = 10 1/s roll/pitch (MC_ROLL_P, MC_PITCH_P as in gains_pid), 2.8 yaw."""
    pa = _fntsmc_params()
    bk = pa[F.PA_RBETA:F.PA_RBETA + 3] * pa[F.K_KAP1:F.K_KAP1 + 3]
    assert bk.tolist() == pytest.approx([10.0, 10.0, 2.8], rel=1e-12)
    assert pa[F.PA_RMAX:F.PA_RMAX + 3].tolist() == pytest.approx([8.0, 8.0, math.radians(200)])


@pytest.mark.parametrize('err', [1e-6, -3e-6, 2.5e-6])
def test_constant_roll_error_inside_patch_gives_linear_rate(err):
    """Level vehicle, constant roll setpoint err (the filter starts at it): p = beta kappa1 err
    to 1e-9, q = r = 0. The patch's quadratic part beta |kappa2| err^2 = 111 err^2 [rad/s] stays
    below 1e-9 for |err| <= 3e-6 rad (the full law is checked below)."""
    pa = _fntsmc_params()
    mem = np.zeros(F.ATTITUDE_MEM_SIZE)
    rout = np.zeros(L.RATES_OUT_SIZE)
    for _ in range(5):
        F.attitude_rates_step(0.002, _meas(), _attsp((err, 0.0, 0.0)), pa, mem, rout)
        assert rout[L.R_RATE.start] == pytest.approx(10.0 * err, rel=0, abs=1e-9)
        assert rout[L.R_RATE.start + 1:L.R_RATE.stop].tolist() == [0.0, 0.0]
        assert rout[L.R_VALID] == 1.0 and rout[L.R_SAT] == 0.0
        assert rout[L.R_THRUST] == VEH.hover_thrust


def test_rate_law_is_the_manifold_at_any_attitude():
    """Tilted, yawed vehicle, errors inside and outside the patch on every axis: the command is
    W(Theta)^-1 (-beta_r theta(e)) (constant setpoint: Theta_d_dot = 0)."""
    pa = _fntsmc_params()
    rpy = np.array([0.3, -0.25, 2.0])
    err = np.array([0.01, -0.3, 0.05])               # inside, outside, outside the 0.02 patch
    mem = np.zeros(F.ATTITUDE_MEM_SIZE)
    rout = np.zeros(L.RATES_OUT_SIZE)
    F.attitude_rates_step(0.002, _meas(rpy), _attsp(rpy - err), pa, mem, rout)
    beta = pa[F.PA_RBETA:F.PA_RBETA + 3]
    al, sg = pa[F.K_ALPHA:F.K_ALPHA + 3], pa[F.K_SIGMA:F.K_SIGMA + 3]
    euler_rate = np.array([-beta[i] * theta(err[i], al[i], sg[i]) for i in range(3)])
    ph, th = rpy[0], rpy[1]
    w_mat = np.array([[1.0, math.sin(ph) * math.tan(th), math.cos(ph) * math.tan(th)],
                      [0.0, math.cos(ph), -math.sin(ph)],
                      [0.0, math.sin(ph) / math.cos(th), math.cos(ph) / math.cos(th)]])
    expected = np.linalg.solve(w_mat, euler_rate)
    np.testing.assert_allclose(rout[L.R_RATE], expected, rtol=1e-12, atol=1e-14)


def _perfect_tracking(rpy_d, rpy0, t_end=1.5, dt=1e-3):
    """Integrate the attitude with Omega = the rates command (exact exponential map per step)."""
    pa = _fntsmc_params()
    mem = np.zeros(F.ATTITUDE_MEM_SIZE)
    rout = np.zeros(L.RATES_OUT_SIZE)
    meas = _meas(rpy0)
    sp = _attsp(rpy_d)
    e = np.zeros(3)
    errs = []
    for _ in range(int(round(t_end / dt))):
        quat_to_euler(meas[L.Q], e)
        err = e - np.asarray(rpy_d)
        err[2] = (err[2] + math.pi) % (2 * math.pi) - math.pi
        errs.append(err)
        F.attitude_rates_step(dt, meas, sp, pa, mem, rout)
        w = rout[L.R_RATE]
        n = np.linalg.norm(w)
        dq = np.r_[math.sin(0.5 * n * dt) * w / n, math.cos(0.5 * n * dt)] if n > 0 else \
            np.array([0.0, 0.0, 0.0, 1.0])
        q = np.empty(4)
        quat_mul(meas[L.Q].copy(), dq, q)
        meas[L.Q] = q / np.linalg.norm(q)
    return np.arange(len(errs)) * dt, np.array(errs), pa


def test_perfect_rate_tracking_converges_with_the_patch_time_constant():
    """Inside the patch each Euler error decays as exp(-t beta_r kappa1): the 1/e time of each
    axis equals 1/(beta_r kappa1) (0.1 s roll/pitch, 0.357 s yaw) within 5 %, decoupled at a
    tilted, yawed attitude (W^-1 is exact)."""
    base = np.array([0.3, -0.2, 1.0])
    e0 = np.array([2e-3, -1.5e-3, 1e-3])
    t, errs, pa = _perfect_tracking(base, base + e0)
    tau = 1.0 / (pa[F.PA_RBETA:F.PA_RBETA + 3] * pa[F.K_KAP1:F.K_KAP1 + 3])
    for i in range(3):
        rel = errs[:, i] / e0[i]
        t_e = t[np.argmax(rel <= math.exp(-1))]
        assert t_e == pytest.approx(tau[i], rel=0.05), (i, t_e, tau[i])
        assert rel.min() > -1e-3                               # no overshoot


def test_perfect_rate_tracking_slides_in_finite_time_outside_the_patch():
    """From 0.5 rad roll error: |e| reaches the 0.02 rad patch at the sliding time of eq. (8),
    t_s = (|e0|^(1-alpha) - sigma^(1-alpha)) / (beta (1 - alpha)) = 0.68 s, within 2 %."""
    from quad_fntsmc.core.manifold import sliding_time
    t, errs, pa = _perfect_tracking((0.0, 0.0, 0.0), (0.5, 0.0, 0.0))
    t_s = sliding_time(0.5, pa[F.K_ALPHA], pa[F.PA_RBETA], pa[F.K_SIGMA])
    t_hit = t[np.argmax(np.abs(errs[:, 0]) <= pa[F.K_SIGMA])]
    assert t_hit == pytest.approx(t_s, rel=0.02)


def test_rate_and_thrust_limits():
    mem = np.zeros(F.ATTITUDE_MEM_SIZE)
    rout = np.zeros(L.RATES_OUT_SIZE)
    # 3 rad yaw error: beta theta = 0.71 * 3^(5/7) = 1.56 rad/s, under the 3.49 limit; 2 rad roll
    # with beta 250 (~100 x the default) asks 400 rad/s: clipped to 8
    over = {'attitude': {'rbfnn': {'enabled': 0}, 'rate_output': {'beta': [250.0, 2.5, 0.7]}}}
    pa = packed(F, 'fntsmc', VEH, over)[1]
    F.attitude_rates_step(0.002, _meas(), _attsp((2.0, 0.0, 3.0)), pa, mem, rout)
    assert rout[L.R_RATE.start] == 8.0 and rout[L.R_SAT] == 1.0
    assert 0.0 < rout[L.R_RATE.start + 2] < math.radians(200)
    for thrust, expect in ((1e3, VEH.thrust_max), (-1.0, 4 * VEH.rotor_thrust_min)):
        mem = np.zeros(F.ATTITUDE_MEM_SIZE)
        F.attitude_rates_step(0.002, _meas(), _attsp(thrust=thrust), pa, mem, rout)
        assert rout[L.R_THRUST] == expect and rout[L.R_SAT] == 1.0


def test_network_does_not_change_the_rates_output():
    """fntsmc_rbfnn and fntsmc give the same rates (the network is not used at this level) and
    the weights stay untouched."""
    outs = []
    for enabled in (1, 0):
        pa = _fntsmc_params(enabled)
        mem = np.zeros(F.ATTITUDE_MEM_SIZE)
        rout = np.zeros(L.RATES_OUT_SIZE)
        rng = np.random.default_rng(2)
        rows = []
        for _ in range(200):
            F.attitude_rates_step(0.002, _meas(rng.normal(0, 0.2, 3), rng.normal(0, 1, 3)),
                                  _attsp(rng.normal(0, 0.2, 3)), pa, mem, rout)
            rows.append(rout.copy())
        assert np.all(mem[F.MA_W:] == 0.0)
        outs.append(np.array(rows))
    assert np.array_equal(outs[0], outs[1])


def _rate_pid_probe_params():
    """pid attitude params whose rate loop is a unit P: tau = J (rsp - w) on a fresh memory."""
    over = {'attitude': {'rate': {'kp_rp': 1.0, 'kp_yaw': 1.0, 'kd_rp': 0.0, 'kd_yaw': 0.0,
                                  'ki_rp': 0.0, 'ki_yaw': 0.0}}}
    return packed(pid, 'pid', VEH, over)[1]


def test_pid_rates_equal_the_rate_setpoint_of_attitude_step():
    """Random attitudes, setpoints, rates and feed-forwards: R_RATE equals the rsp that
    attitude_step's rate loop tracks (recovered from its torque, rsp = tau / J + w)."""
    pa = _rate_pid_probe_params()
    rng = np.random.default_rng(7)
    j = np.array(VEH.inertia)
    out = np.zeros(L.OUT_SIZE)
    rout = np.zeros(L.RATES_OUT_SIZE)
    for _ in range(500):
        q, qd = rng.normal(size=4), rng.normal(size=4)
        meas = np.zeros(L.MEAS_SIZE)
        meas[L.Q] = q / np.linalg.norm(q)
        meas[L.W] = rng.normal(0, 2, 3)
        meas[L.ADAPT] = 1.0
        attsp = np.zeros(L.ATTSP_SIZE)
        attsp[L.SP_THRUST] = rng.uniform(5, 20)
        attsp[L.SP_Q] = qd / np.linalg.norm(qd)
        attsp[L.SP_W] = rng.normal(0, 3, 3)
        attsp[L.SP_VALID] = 1.0
        pid.attitude_step(0.002, meas, attsp, pa, np.zeros(pid.ATTITUDE_MEM_SIZE), out)
        mem = np.zeros(pid.ATTITUDE_MEM_SIZE)
        pid.attitude_rates_step(0.002, meas, attsp, pa, mem, rout)
        assert out[L.O_SAT] == 0.0
        rsp = out[L.O_TORQUE] / j + meas[L.W]
        np.testing.assert_allclose(rout[L.R_RATE], rsp, rtol=0, atol=1e-12)
        assert rout[L.R_THRUST] == out[L.O_THRUST] and rout[L.R_VALID] == 1.0
        assert np.all(mem == 0.0)                       # stateless
        limits = pa[pid.AP_RMAX:pid.AP_RMAX + 3]
        assert np.all(np.abs(rout[L.R_RATE]) <= limits)
        assert rout[L.R_SAT] == float(np.any(np.abs(rout[L.R_RATE]) >= limits))


@pytest.mark.parametrize('family', ['fntsmc', 'pid'])
@pytest.mark.parametrize('where', ['meas', 'attsp', 'dt'])
def test_invalid_input_zero_rates_hover_thrust_mem_untouched(family, where):
    mod = F if family == 'fntsmc' else pid
    pa = _fntsmc_params() if family == 'fntsmc' else packed(pid, 'pid', VEH)[1]
    mem = np.zeros(mod.ATTITUDE_MEM_SIZE)
    rout = np.zeros(L.RATES_OUT_SIZE)
    meas, attsp = _meas((0.1, 0.0, 0.0), (0.2, 0.0, 0.0)), _attsp((0.0, 0.05, 0.3))
    for _ in range(10):
        mod.attitude_rates_step(0.002, meas, attsp, pa, mem, rout)
    mem0 = mem.copy()
    dt = 0.002
    if where == 'meas':
        meas[L.W.start] = math.nan
    elif where == 'attsp':
        attsp[L.SP_Q.start] = math.inf
    else:
        dt = math.nan
    mod.attitude_rates_step(dt, meas, attsp, pa, mem, rout)
    assert rout[L.R_VALID] == 0.0 and rout[L.R_RATE].tolist() == [0.0, 0.0, 0.0]
    assert rout[L.R_THRUST] == VEH.hover_thrust
    assert np.array_equal(mem, mem0)


def test_attitude_controller_rates_api():
    state = State(quaternion=_meas((0.1, -0.1, 0.2))[L.Q])
    sp = AttitudeSetpoint(VEH.hover_thrust, _attsp((0.0, 0.0, 0.25))[L.SP_Q])
    for name in ('fntsmc_rbfnn', 'fntsmc', 'pid'):
        ctrl = make_attitude_controller(name, VEH)
        cmd = ctrl.rates(0.0, state, sp)
        assert isinstance(cmd, RatesCommand) and cmd.valid and not cmd.saturated
        assert cmd.thrust == pytest.approx(VEH.hover_thrust)
        # rolled +0.1, pitched -0.1, yaw short by 0.05: rates back towards the setpoint
        assert cmd.body_rate[0] < 0.0 and cmd.body_rate[1] > 0.0 and cmd.body_rate[2] > 0.0
    bad = make_attitude_controller('fntsmc', VEH).rates(0.0, State(position=(math.nan, 0, 0)), sp)
    assert not bad.valid and bad.body_rate.tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ConfigError, match='se3 has no rate output .*fntsmc_rbfnn, fntsmc or pid'):
        make_attitude_controller('se3', VEH).rates(0.0, state, sp)
