"""PX4-style cascaded PID baseline (quad_fntsmc/core/pid.py): closed-loop and unit checks.

The plant is a tiny self-contained rigid body (ideal thrust along body +z, ideal torque, RK4 at
1 kHz, control at 500 Hz), so these tests depend only on the controller under test.
"""

import math

import numpy as np
import pytest

from quad_fntsmc.core import layout as L
from quad_fntsmc.core import pid
from quad_fntsmc.core.gains import validate_gains
from quad_fntsmc.core.mathutil import euler_to_quat, quat_to_rot
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError
from rigid_body import gain_defaults, hover_ref, merged_gains, packed, rk4  # test/core helper

VEH = VehicleParams()
DT_PHYS = 1e-3
CTRL_EVERY = 2            # 500 Hz control


def defaults():
    return gain_defaults('pid')


def merged(over=None):
    return merged_gains('pid', over)


def packs(over=None, vehicle=VEH):
    return packed(pid, 'pid', vehicle, over)


def fly(x0, ref_fn, duration, over=None, dist_acc=(0.0, 0.0, 0.0), plant=VEH, nominal=VEH):
    """Closed loop; returns (t, states (n, 13), outputs (n, 16), attsp (n, 12), pos mem)."""
    pp, ap = packs(over, nominal)
    pmem = np.zeros(pid.POSITION_MEM_SIZE)
    amem = np.zeros(pid.ATTITUDE_MEM_SIZE)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    out = np.zeros(L.OUT_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[L.ADAPT] = 1.0
    dt = DT_PHYS * CTRL_EVERY
    x = np.array(x0, dtype=float)
    n = int(round(duration / dt))
    ts, xs, outs, sps = np.zeros(n), np.zeros((n, 13)), np.zeros((n, 16)), np.zeros((n, 12))
    tmax = VEH.torque_max()
    dist_acc = np.asarray(dist_acc, dtype=float)
    for k in range(n):
        t = k * dt
        meas[:13] = x
        pid.position_step(dt, meas, ref_fn(t), pp, pmem, attsp, pinfo)
        pid.attitude_step(dt, meas, attsp, ap, amem, out)
        f = min(max(out[L.O_THRUST], 0.0), plant.thrust_max)
        tau = np.clip(out[L.O_TORQUE], -tmax, tmax)
        ts[k], xs[k], outs[k], sps[k] = t, x, out, attsp
        for _ in range(CTRL_EVERY):
            x = rk4(x, DT_PHYS, f, tau, plant, dist_acc)
    return ts, xs, outs, sps, pmem


def state(p=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)):
    x = np.zeros(13)
    x[0:3] = p
    euler_to_quat(*rpy, x[6:10])
    return x


# ------------------------------------------------------------------ closed loop
def test_hover_offset_converges():
    # GIVEN a 1 m offset on every axis WHEN hovering at (0, 0, 1) THEN |e| < 1 cm after 6 s
    ts, xs, outs, _, _ = fly(state((1.0, -1.0, 0.0)), lambda t: hover_ref(), 8.0)
    err = np.linalg.norm(xs[:, 0:3] - np.array([0.0, 0.0, 1.0]), axis=1)
    assert err[0] == pytest.approx(math.sqrt(3.0))
    assert np.all(err[ts >= 6.0] < 0.01)
    assert np.all(outs[:, L.O_VALID] == 1.0)
    assert np.all(np.isfinite(outs))


def test_step_overshoot_bounded():
    # 1 m step in x from hover: overshoot below 5 % and within 2 cm of the target after 4 s
    ts, xs, _, _, _ = fly(state((0.0, 0.0, 1.0)), lambda t: hover_ref((1.0, 0.0, 1.0)), 8.0)
    x = xs[:, 0]
    assert x.max() - 1.0 < 0.05
    assert np.all(np.abs(x[ts >= 4.0] - 1.0) < 0.02)
    assert np.all(np.abs(xs[:, 2] - 1.0) < 0.05)     # altitude held during the manoeuvre


def test_integrator_removes_constant_disturbance():
    # constant 1.5 m/s^2 force disturbance in x and -1 m/s^2 in z (a 10 % thrust deficit):
    # zero steady-state error (< 2 mm after 15 s), integrator equal to minus the disturbance
    d = np.array([1.5, 0.0, -1.0])
    ts, xs, _, _, pmem = fly(state((0.0, 0.0, 1.0)), lambda t: hover_ref(), 20.0, dist_acc=d)
    err = np.linalg.norm(xs[:, 0:3] - np.array([0.0, 0.0, 1.0]), axis=1)
    assert err.max() > 0.02                      # the disturbance really pushed the vehicle
    assert np.all(err[ts >= 15.0] < 2e-3)
    np.testing.assert_allclose(pmem[pid.PM_INT:pid.PM_INT + 3], -d, atol=0.02)


def test_mass_mismatch_removed_by_integrator():
    # plant 20 % heavier than the controller believes: the z integrator takes the slack
    heavy = VEH.scaled(1.2, 1.2)
    ts, xs, _, _, _ = fly(state((0.0, 0.0, 1.0)), lambda t: hover_ref(), 15.0, plant=heavy)
    assert np.all(np.abs(xs[ts >= 10.0, 2] - 1.0) < 2e-3)


def test_anti_windup_bounds_integrator_under_saturation():
    # a 30 m step saturates tilt (45 deg) and the velocity limit for seconds; the horizontal
    # integrator stays bounded by tracking anti-windup, far below int_max_xy
    ts, xs, _, sps, pmem = fly(state((0.0, 0.0, 1.0)), lambda t: hover_ref((30.0, 0.0, 1.0)), 4.0)
    pp, _ = packs()
    mem = np.zeros(pid.POSITION_MEM_SIZE)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[6:10] = (0.0, 0.0, 0.0, 1.0)
    meas[L.ADAPT] = 1.0
    # held saturated for 10 s at rest (a stuck vehicle): integrator must stop, not ramp
    for _ in range(5000):
        pid.position_step(0.002, meas, hover_ref((30.0, 0.0, 30.0)), pp, mem, attsp, pinfo)
        assert pinfo[L.PI_SAT] == 1.0
    integ = mem[pid.PM_INT:pid.PM_INT + 3]
    assert abs(integ[2]) < 1e-9               # vertical: pushing into the thrust limit -> frozen
    # horizontal: tracking anti-windup (gain 2/kp) drives the integrator *against* the error
    # (towards ul - kp e / 2), so it never winds up towards +int_max as a plain integrator would
    # (ki * e * t = 20 * 12 m/s * 10 s >> 9.8)
    assert -9.80665 - 1e-12 <= integ[0] <= 0.0
    assert abs(integ[1]) < 1e-9
    tilt = np.arccos(np.clip([_bz(sp)[2] for sp in sps], -1, 1))
    assert tilt.max() <= math.radians(45.0) + 1e-9


def test_adapt_zero_freezes_integrators():
    pp, ap = packs()
    pmem = np.zeros(pid.POSITION_MEM_SIZE)
    amem = np.zeros(pid.ATTITUDE_MEM_SIZE)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    out = np.zeros(L.OUT_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[6:10] = (0.0, 0.0, 0.0, 1.0)
    meas[10:13] = (0.3, -0.2, 0.1)
    for _ in range(100):
        pid.position_step(0.002, meas, hover_ref((0.05, 0.05, 0.05)), pp, pmem, attsp, pinfo)
        pid.attitude_step(0.002, meas, attsp, ap, amem, out)
    assert np.all(pmem[pid.PM_INT:pid.PM_INT + 3] == 0.0)
    assert np.all(amem[pid.AM_INT:pid.AM_INT + 3] == 0.0)
    meas[L.ADAPT] = 1.0
    pid.position_step(0.002, meas, hover_ref((0.05, 0.05, 0.05)), pp, pmem, attsp, pinfo)
    pid.attitude_step(0.002, meas, attsp, ap, amem, out)
    assert pinfo[L.PI_SAT] == 0.0
    assert np.all(pmem[pid.PM_INT:pid.PM_INT + 3] > 0.0)
    assert np.all(amem[pid.AM_INT:pid.AM_INT + 3] != 0.0)


# ------------------------------------------------------------------ unit checks
def _bz(attsp):
    r = np.empty((3, 3))
    quat_to_rot(attsp[L.SP_Q].copy(), r)
    return r[:, 2]


def test_hover_setpoint_exact():
    pp, ap = packs()
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    out = np.zeros(L.OUT_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[0:3] = (0.0, 0.0, 1.0)
    euler_to_quat(0.0, 0.0, 0.7, meas[6:10])
    meas[L.ADAPT] = 1.0
    pid.position_step(0.002, meas, hover_ref(yaw=0.7), pp, np.zeros(10), attsp, pinfo)
    assert attsp[L.SP_THRUST] == pytest.approx(1.5 * 9.80665)
    assert attsp[L.SP_VALID] == 1.0
    np.testing.assert_allclose(attsp[L.SP_Q], meas[6:10], atol=1e-12)
    pid.attitude_step(0.002, meas, attsp, ap, np.zeros(10), out)
    np.testing.assert_allclose(out[L.O_TORQUE], 0.0, atol=1e-12)
    assert out[L.O_ATT_D.start + 2] == pytest.approx(0.7)


def test_thrust_vector_and_yaw_feedforward():
    # acceleration feed-forward 2 m/s^2 along +x: body z tilts towards +x by atan(2/g)
    pp, _ = packs()
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[6:10] = (0.0, 0.0, 0.0, 1.0)
    ref = hover_ref((0.0, 0.0, 0.0))
    ref[L.RA] = (2.0, 0.0, 0.0)
    ref[L.RYAW_RATE] = 0.5
    pid.position_step(0.002, meas, ref, pp, np.zeros(10), attsp, pinfo)
    bz = _bz(attsp)
    g = 9.80665
    np.testing.assert_allclose(bz, np.array([2.0, 0.0, g]) / math.hypot(2.0, g), atol=1e-12)
    assert attsp[L.SP_THRUST] == pytest.approx(1.5 * math.hypot(2.0, g))
    # yaw-rate feed-forward = world z in the desired body frame times 0.5 rad/s
    # yaw-rate feed-forward = world z in the desired body frame (-sin th, 0, cos th) x 0.5 rad/s
    np.testing.assert_allclose(attsp[L.SP_W], 0.5 * np.array([-2.0, 0.0, g]) / math.hypot(2.0, g),
                               atol=1e-12)
    np.testing.assert_allclose(pinfo[L.PI_UP], (2.0, 0.0, 0.0), atol=1e-12)


def test_attitude_p_gain_and_yaw_weight():
    # small roll error 0.01 rad -> roll-rate setpoint 6.5 * 0.01 (MC_ROLL_P);
    # small yaw error 0.01 rad -> yaw-rate setpoint kp_yaw * 0.01 (the yaw weight cancels)
    q = np.array([0.0, 0.0, 0.0, 1.0])
    kp = np.array([6.5, 6.5, 2.8 / 0.4])
    out = np.zeros(3)
    qd = np.zeros(4)
    euler_to_quat(0.01, 0.0, 0.0, qd)
    pid.attitude_rate_setpoint(q, qd, kp, 0.4, out)
    np.testing.assert_allclose(out, (0.065, 0.0, 0.0), atol=1e-6)
    euler_to_quat(0.0, 0.0, 0.01, qd)
    pid.attitude_rate_setpoint(q, qd, kp, 0.4, out)
    np.testing.assert_allclose(out, (0.0, 0.0, 0.028), atol=1e-6)
    # a large combined error: the reduced attitude (tilt) is corrected first, yaw with weight 0.4
    euler_to_quat(0.0, 0.0, 1.0, qd)
    pid.attitude_rate_setpoint(q, qd, np.ones(3), 0.4, out)
    assert out[2] == pytest.approx(2.0 * math.sin(0.4 * 0.5), rel=1e-9)


def test_rate_pid_torque_scales_with_inertia():
    # the same gains give torques proportional to the nominal inertia (gains are per unit inertia)
    small = VehicleParams(mass=0.5, inertia=(0.004, 0.004, 0.007), arm_length=0.12)
    for veh in (VEH, small):
        _, ap = packs(vehicle=veh)
        meas = np.zeros(L.MEAS_SIZE)
        meas[6:10] = (0.0, 0.0, 0.0, 1.0)
        attsp = np.zeros(L.ATTSP_SIZE)
        attsp[L.SP_Q] = (0.0, 0.0, 0.0, 1.0)
        attsp[L.SP_THRUST] = veh.hover_thrust
        attsp[L.SP_W] = (0.1, 0.0, 0.0)
        attsp[L.SP_VALID] = 1.0
        out = np.zeros(L.OUT_SIZE)
        pid.attitude_step(0.002, meas, attsp, ap, np.zeros(10), out)
        kp_rp = defaults()['attitude']['rate']['kp_rp']
        assert out[L.O_TORQUE.start] == pytest.approx(veh.inertia[0] * kp_rp * 0.1, rel=1e-9)


def test_limits_respected_on_random_inputs():
    rng = np.random.default_rng(3)
    pp, ap = packs()
    tilt_max = math.radians(defaults()['position']['limits']['tilt_max_deg'])
    tq = VEH.torque_max()
    lim = defaults()['position']['limits']
    for _ in range(2000):
        meas = np.zeros(L.MEAS_SIZE)
        meas[0:6] = rng.normal(0, 5, 6)
        q = rng.normal(size=4)
        meas[6:10] = q / np.linalg.norm(q)
        meas[10:13] = rng.normal(0, 5, 3)
        meas[L.ADAPT] = 1.0
        ref = rng.normal(0, 5, L.REF_SIZE)
        pmem = np.zeros(pid.POSITION_MEM_SIZE)
        pmem[0] = 1.0
        pmem[1:] = rng.normal(0, 3, pid.POSITION_MEM_SIZE - 1)
        amem = np.zeros(pid.ATTITUDE_MEM_SIZE)
        amem[0] = 1.0
        amem[1:] = rng.normal(0, 10, pid.ATTITUDE_MEM_SIZE - 1)
        attsp = np.zeros(L.ATTSP_SIZE)
        pinfo = np.zeros(L.PINFO_SIZE)
        out = np.zeros(L.OUT_SIZE)
        pid.position_step(0.004, meas, ref, pp, pmem, attsp, pinfo)
        pid.attitude_step(0.002, meas, attsp, ap, amem, out)
        assert np.all(np.isfinite(attsp)) and np.all(np.isfinite(out))
        assert attsp[L.SP_VALID] == 1.0 and out[L.O_VALID] == 1.0
        bz = _bz(attsp)
        assert math.acos(min(bz[2], 1.0)) <= tilt_max + 1e-9
        assert lim['thrust_min'] * VEH.thrust_max - 1e-9 <= attsp[L.SP_THRUST] \
            <= lim['thrust_max'] * VEH.thrust_max + 1e-9
        assert np.all(np.abs(out[L.O_TORQUE]) <= tq + 1e-12)
        assert np.all(np.abs(pmem[pid.PM_INT:pid.PM_INT + 3]) <= 9.80665 + 1e-12)


@pytest.mark.parametrize('where', ['meas', 'ref', 'attsp'])
@pytest.mark.parametrize('bad', [math.nan, math.inf])
def test_nonfinite_input_flags_invalid_and_keeps_mem(where, bad):
    pp, ap = packs()
    meas = np.zeros(L.MEAS_SIZE)
    meas[0:3] = (0.1, 0.2, 1.0)
    meas[6:10] = (0.0, 0.0, 0.0, 1.0)
    meas[L.ADAPT] = 1.0
    ref = hover_ref()
    pmem = np.zeros(pid.POSITION_MEM_SIZE)
    amem = np.zeros(pid.ATTITUDE_MEM_SIZE)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    out = np.zeros(L.OUT_SIZE)
    for _ in range(10):                        # build some state first
        pid.position_step(0.002, meas, ref, pp, pmem, attsp, pinfo)
        pid.attitude_step(0.002, meas, attsp, ap, amem, out)
    p0, a0 = pmem.copy(), amem.copy()
    if where == 'meas':
        meas[4] = bad
    elif where == 'ref':
        ref[L.RYAW] = bad
    else:
        attsp[L.SP_Q.start] = bad
    if where != 'attsp':
        pid.position_step(0.002, meas, ref, pp, pmem, attsp, pinfo)
        assert attsp[L.SP_VALID] == 0.0
        assert attsp[L.SP_THRUST] == pytest.approx(VEH.hover_thrust)
        assert np.all(np.isfinite(attsp)) and np.all(np.isfinite(pinfo))
        np.testing.assert_array_equal(pmem, p0)
        if where == 'ref':
            return
        attsp[L.SP_Q.start] = bad            # meas is bad: the attitude half must refuse too
    pid.attitude_step(0.002, meas, attsp, ap, amem, out)
    assert out[L.O_VALID] == 0.0
    assert out[L.O_THRUST] == pytest.approx(VEH.hover_thrust)
    np.testing.assert_array_equal(out[L.O_TORQUE], 0.0)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(amem, a0)


def test_default_gains_validate_and_pack_sizes():
    g = defaults()
    validate_gains(pid.POSITION_GROUPS, g['position'])
    validate_gains(pid.ATTITUDE_GROUPS, g['attitude'])
    pp, ap = packs()
    assert pp.shape == (pid.POSITION_PARAM_SIZE,) and ap.shape == (pid.ATTITUDE_PARAM_SIZE,)
    assert pp[pid.PP_AMAX] == pytest.approx(g['position']['limits']['thrust_max'] * 28.2656 / 1.5)


@pytest.mark.parametrize('half, group, gain, value, needle', [
    ('position', 'velocity', 'kp_xy', -1.0, 'velocity.kp_xy'),
    ('position', 'velocity', 'kp_xy', 0.0, 'velocity.kp_xy'),
    ('position', 'limits', 'tilt_max_deg', 95.0, 'limits.tilt_max_deg'),
    ('position', 'limits', 'thrust_min', 0.95, 'limits.thrust_min'),
    ('attitude', 'attitude', 'yaw_weight', 1.5, 'attitude.yaw_weight'),
    ('attitude', 'rate', 'gyro_comp', 0.5, 'rate.gyro_comp'),
    ('attitude', 'rate', 'kd_rp', math.nan, 'rate.kd_rp'),
])
def test_bad_gain_raises_config_error_naming_it(half, group, gain, value, needle):
    g = merged({half: {group: {gain: value}}})
    pack = pid.pack_position if half == 'position' else pid.pack_attitude
    with pytest.raises(ConfigError, match=needle.replace('.', r'\.')):
        pack(g[half], VEH)


def test_unreachable_thrust_limit_raises():
    weak = VehicleParams(omega_max=600.0)         # T/W ~ 0.57: cannot hover
    with pytest.raises(ConfigError, match=r'limits\.thrust_max'):
        pid.pack_position(defaults()['position'], weak)
