"""Geometric SE(3) baseline (quad_fntsmc/core/se3.py, Lee, Leok & McClamroch 2010): checks.

The plant is a tiny self-contained rigid body (ideal thrust along body +z, ideal torque, RK4 at
1 kHz, control at 500 Hz), so these tests depend only on the controller under test.
"""

import math

import numpy as np
import pytest

from quad_fntsmc.core import layout as L
from quad_fntsmc.core import se3
from quad_fntsmc.core.gains import validate_gains
from quad_fntsmc.core.mathutil import euler_to_quat, quat_to_rot
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError
from rigid_body import gain_defaults, hover_ref, merged_gains, packed, rk4  # test/core helper

VEH = VehicleParams()
DT_PHYS = 1e-3
CTRL_EVERY = 2            # 500 Hz control


def defaults():
    return gain_defaults('se3')


def merged(over=None):
    return merged_gains('se3', over)


def packs(over=None, vehicle=VEH):
    return packed(se3, 'se3', vehicle, over)


def state(p=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    x = np.zeros(13)
    x[0:3] = p
    euler_to_quat(*rpy, x[6:10])
    x[10:13] = w
    return x


def fly(x0, ref_fn, duration, over=None, dist_acc=(0.0, 0.0, 0.0), clip_torque=True):
    """Closed loop; returns (t, states (n, 13), outputs (n, 16), attsp (n, 12))."""
    pp, ap = packs(over)
    pmem = np.zeros(se3.POSITION_MEM_SIZE)
    amem = np.zeros(se3.ATTITUDE_MEM_SIZE)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    out = np.zeros(L.OUT_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[L.ADAPT] = 1.0
    dt = DT_PHYS * CTRL_EVERY
    x = np.array(x0, dtype=float)
    n = int(round(duration / dt))
    ts, xs, outs, sps = np.zeros(n), np.zeros((n, 13)), np.zeros((n, 16)), np.zeros((n, 12))
    tmax = VEH.torque_max() if clip_torque else np.full(3, np.inf)
    dist_acc = np.asarray(dist_acc, dtype=float)
    for k in range(n):
        t = k * dt
        meas[:13] = x
        se3.position_step(dt, meas, ref_fn(t), pp, pmem, attsp, pinfo)
        se3.attitude_step(dt, meas, attsp, ap, amem, out)
        f = min(max(out[L.O_THRUST], 0.0), VEH.thrust_max)
        tau = np.clip(out[L.O_TORQUE], -tmax, tmax)
        ts[k], xs[k], outs[k], sps[k] = t, x, out, attsp
        for _ in range(CTRL_EVERY):
            x = rk4(x, DT_PHYS, f, tau, VEH, dist_acc)
    return ts, xs, outs, sps


def rot(q):
    r = np.empty((3, 3))
    quat_to_rot(np.asarray(q, dtype=float).copy(), r)
    return r


# ------------------------------------------------------------------ closed loop
def test_hover_offset_converges():
    # GIVEN a 1 m offset on every axis WHEN hovering at (0, 0, 1) THEN |e| < 1 cm after 3 s
    ts, xs, outs, _ = fly(state((1.0, -1.0, 0.0)), lambda t: hover_ref(), 5.0)
    err = np.linalg.norm(xs[:, 0:3] - np.array([0.0, 0.0, 1.0]), axis=1)
    assert err[0] == pytest.approx(math.sqrt(3.0))
    assert np.all(err[ts >= 3.0] < 0.01)
    assert np.all(outs[:, L.O_VALID] == 1.0) and np.all(np.isfinite(outs))


def test_step_overshoot_bounded():
    ts, xs, _, _ = fly(state((0.0, 0.0, 1.0)), lambda t: hover_ref((1.0, 0.0, 1.0)), 5.0)
    x = xs[:, 0]
    assert x.max() - 1.0 < 0.10              # 6.3 % with the defaults (45 deg tilt clamp)
    assert np.all(np.abs(x[ts >= 2.5] - 1.0) < 0.01)
    assert np.all(np.abs(xs[:, 2] - 1.0) < 0.10)


def test_tracks_a_circle_with_flatness_feedforward():
    # circle r = 1 m at 1 rad/s (a = 1 m/s^2): after 3 s the error is below 2 mm with the
    # W_d / Wdot_d feed-forward, and clearly larger without it
    def ref_fn(t):
        ref = hover_ref()
        c, s = math.cos(t), math.sin(t)
        ref[L.RP] = (c, s, 1.0)
        ref[L.RV] = (-s, c, 0.0)
        ref[L.RA] = (-c, -s, 0.0)
        ref[L.RJ] = (s, -c, 0.0)
        ref[L.RS] = (c, s, 0.0)
        return ref
    x0 = state((1.0, 0.0, 1.0))
    x0[3:6] = (0.0, 1.0, 0.0)
    errs = {}
    for ff in (1, 0):
        ts, xs, _, _ = fly(x0, ref_fn, 8.0, over={'position': {'position': {'omega_ff': ff}}})
        e = np.linalg.norm(xs[:, 0:3] - np.array([ref_fn(t)[0:3] for t in ts]), axis=1)
        errs[ff] = e[ts >= 3.0].max()
    assert errs[1] < 2e-3
    assert errs[0] > 2.0 * errs[1]


def test_flatness_rates_match_numerical_derivative():
    # at zero tracking error, W_d must equal vee(R_d^T dR_d/dt) along the reference
    pp, _ = packs()
    def ref_fn(t):
        ref = hover_ref(yaw=0.3 * t)
        ref[L.RP] = (math.sin(t), math.sin(2 * t) / 2, 1.0)
        ref[L.RV] = (math.cos(t), math.cos(2 * t), 0.0)
        ref[L.RA] = (-math.sin(t), -2 * math.sin(2 * t), 0.0)
        ref[L.RJ] = (-math.cos(t), -4 * math.cos(2 * t), 0.0)
        ref[L.RS] = (math.sin(t), 8 * math.sin(2 * t), 0.0)
        ref[L.RYAW_RATE] = 0.3
        return ref
    def sp_at(t, q0):
        ref = ref_fn(t)
        meas = np.zeros(L.MEAS_SIZE)
        meas[0:6] = ref[0:6]
        q = q0
        attsp = np.zeros(L.ATTSP_SIZE)
        for _ in range(4):      # attitude at the setpoint (zero attitude error), rates at W_d
            meas[6:10] = q
            meas[10:13] = attsp[L.SP_W]
            se3.position_step(0.002, meas, ref, pp, np.zeros(1), attsp, np.zeros(L.PINFO_SIZE))
            q = attsp[L.SP_Q].copy()
        return attsp.copy()
    h = 1e-4
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    for t in (0.4, 1.3, 2.2):
        a0, ap_, am = sp_at(t, q0), sp_at(t + h, q0), sp_at(t - h, q0)
        r0 = rot(a0[L.SP_Q])
        m = r0.T @ (rot(ap_[L.SP_Q]) - rot(am[L.SP_Q])) / (2 * h)
        w_num = np.array([m[2, 1], m[0, 2], m[1, 0]])
        np.testing.assert_allclose(a0[L.SP_W], w_num, atol=1e-6)
        np.testing.assert_allclose(a0[L.SP_WDOT], (ap_[L.SP_W] - am[L.SP_W]) / (2 * h), atol=1e-4)


def test_attitude_error_decreases_monotonically_from_150_deg():
    # almost-global property (Lee 2010 Prop. 1, Psi < 2): zero position gains (hover reference,
    # so R_d is level), a 150 deg initial roll; Psi = 1/2 tr(I - R_d^T R) never increases and
    # ends below 1e-6, with the real torque limits in place
    over = {'position': {'position': {'kx': 0.0, 'kv': 0.0}}}
    ts, xs, outs, sps = fly(state((0.0, 0.0, 1.0), rpy=(math.radians(150.0), 0.0, 0.0)),
                            lambda t: hover_ref(), 2.0, over=over)
    psi = np.array([0.5 * np.trace(np.eye(3) - rot(sp[L.SP_Q]).T @ rot(x[6:10]))
                    for x, sp in zip(xs, sps)])
    assert psi[0] == pytest.approx(1.0 - math.cos(math.radians(150.0)), abs=1e-9)   # 1.866
    assert np.all(np.diff(psi) <= 1e-12)
    assert psi[-1] < 1e-6
    assert outs[:, L.O_SAT].max() == 1.0      # the torque limit was active on the way


def test_attitude_error_hand_example():
    # R = Rx(90 deg), R_d = I: R_d^T R - R^T R_d = 2 hat(e_x)  ->  e_R = (1, 0, 0)
    r = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    er = np.zeros(3)
    psi = se3.attitude_error(r, np.eye(3), er)
    np.testing.assert_allclose(er, (1.0, 0.0, 0.0), atol=1e-15)
    assert psi == pytest.approx(1.0)
    # R = Rz(30 deg), R_d = Rx(20 deg): e_R = 1/2 vee(R_d^T R - R^T R_d), worked out by hand:
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    cd, sd = math.cos(math.radians(20)), math.sin(math.radians(20))
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rd = np.array([[1.0, 0.0, 0.0], [0.0, cd, -sd], [0.0, sd, cd]])
    # M = R_d^T R = [[c, -s, 0], [cd s, cd c, sd], [-sd s, -sd c, cd]]
    expect = 0.5 * np.array([-sd * c - sd, 0.0 + sd * s, cd * s + s])
    se3.attitude_error(r, rd, er)
    np.testing.assert_allclose(er, expect, atol=1e-15)


def test_torque_law_matches_paper_formula():
    # M = J(-kR e_R - kW e_W) + W x J W - J(hat(W) R^T R_d W_d - R^T R_d Wdot_d), random case
    rng = np.random.default_rng(5)
    _, ap = packs({'attitude': {'attitude': {'torque_limit': 1.0}}})
    ap[se3.AP_TMAX:se3.AP_TMAX + 3] = 1e9            # no clip for this algebra check
    kr, kw = np.array(defaults()['attitude']['attitude']['k_r']), \
        np.array(defaults()['attitude']['attitude']['k_w'])
    j = np.array(VEH.inertia)
    for _ in range(20):
        q, qd = rng.normal(size=4), rng.normal(size=4)
        q /= np.linalg.norm(q)
        qd /= np.linalg.norm(qd)
        w, wd, wdd = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        meas = np.zeros(L.MEAS_SIZE)
        meas[6:10], meas[10:13] = q, w
        attsp = np.zeros(L.ATTSP_SIZE)
        attsp[L.SP_Q], attsp[L.SP_W], attsp[L.SP_WDOT] = qd, wd, wdd
        attsp[L.SP_THRUST], attsp[L.SP_VALID] = 10.0, 1.0
        out = np.zeros(L.OUT_SIZE)
        se3.attitude_step(0.002, meas, attsp, ap, np.zeros(1), out)
        r, rd = rot(q), rot(qd)
        m = rd.T @ r - r.T @ rd
        er = 0.5 * np.array([m[2, 1], m[0, 2], m[1, 0]])
        ew = w - r.T @ rd @ wd
        expect = (j * (-kr * er - kw * ew) + np.cross(w, j * w)
                  - j * (np.cross(w, r.T @ rd @ wd) - r.T @ rd @ wdd))
        np.testing.assert_allclose(out[L.O_TORQUE], expect, rtol=1e-10, atol=1e-12)


def test_thrust_is_projected_on_body_axis():
    # f = m A . R e3: body tilted 60 deg while A = g e3 (hover, at the reference) -> f = m g / 2
    pp, _ = packs()
    meas = np.zeros(L.MEAS_SIZE)
    meas[0:3] = (0.0, 0.0, 1.0)
    euler_to_quat(math.radians(60.0), 0.0, 0.0, meas[6:10])
    attsp = np.zeros(L.ATTSP_SIZE)
    se3.position_step(0.002, meas, hover_ref(), pp, np.zeros(1), attsp, np.zeros(L.PINFO_SIZE))
    assert attsp[L.SP_THRUST] == pytest.approx(0.5 * VEH.hover_thrust, rel=1e-12)
    np.testing.assert_allclose(attsp[L.SP_Q], (0.0, 0.0, 0.0, 1.0), atol=1e-12)


def test_gains_scale_with_vehicle():
    small = VehicleParams(mass=0.5, inertia=(0.004, 0.004, 0.007), arm_length=0.12)
    for veh in (VEH, small):
        pp, _ = se3.pack_position(defaults()['position'], veh), None
        meas = np.zeros(L.MEAS_SIZE)
        meas[6:10] = (0.0, 0.0, 0.0, 1.0)
        attsp = np.zeros(L.ATTSP_SIZE)
        # 0.1 m below the reference: specific thrust g + kx 0.1
        se3.position_step(0.002, meas, hover_ref((0.0, 0.0, 0.1)), pp, np.zeros(1), attsp,
                          np.zeros(L.PINFO_SIZE))
        kx = defaults()['position']['position']['kx']
        assert attsp[L.SP_THRUST] == pytest.approx(veh.mass * (veh.gravity + 0.1 * kx))


def test_limits_respected_on_random_inputs():
    rng = np.random.default_rng(11)
    pp, ap = packs()
    lim = defaults()['position']['limits']
    tilt_max = math.radians(lim['tilt_max_deg'])
    tq = VEH.torque_max() * defaults()['attitude']['attitude']['torque_limit']
    for _ in range(2000):
        meas = np.zeros(L.MEAS_SIZE)
        meas[0:6] = rng.normal(0, 5, 6)
        q = rng.normal(size=4)
        meas[6:10] = q / np.linalg.norm(q)
        meas[10:13] = rng.normal(0, 5, 3)
        meas[L.ADAPT] = 1.0
        ref = rng.normal(0, 5, L.REF_SIZE)
        attsp = np.zeros(L.ATTSP_SIZE)
        pinfo = np.zeros(L.PINFO_SIZE)
        out = np.zeros(L.OUT_SIZE)
        se3.position_step(0.004, meas, ref, pp, np.zeros(1), attsp, pinfo)
        se3.attitude_step(0.002, meas, attsp, ap, np.zeros(1), out)
        assert np.all(np.isfinite(attsp)) and np.all(np.isfinite(out))
        assert attsp[L.SP_VALID] == 1.0 and out[L.O_VALID] == 1.0
        bz = rot(attsp[L.SP_Q])[:, 2]
        assert math.acos(min(bz[2], 1.0)) <= tilt_max + 1e-9
        assert lim['thrust_min'] * VEH.thrust_max - 1e-9 <= attsp[L.SP_THRUST] \
            <= lim['thrust_max'] * VEH.thrust_max + 1e-9
        assert np.all(np.abs(out[L.O_TORQUE]) <= tq + 1e-12)


@pytest.mark.parametrize('where', ['meas', 'ref', 'attsp'])
@pytest.mark.parametrize('bad', [math.nan, -math.inf])
def test_nonfinite_input_flags_invalid_and_keeps_mem(where, bad):
    pp, ap = packs()
    meas = np.zeros(L.MEAS_SIZE)
    meas[0:3] = (0.1, 0.2, 1.0)
    meas[6:10] = (0.0, 0.0, 0.0, 1.0)
    ref = hover_ref()
    pmem, amem = np.zeros(1), np.zeros(1)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    out = np.zeros(L.OUT_SIZE)
    if where == 'meas':
        meas[10] = bad
    elif where == 'ref':
        ref[L.RJ.start] = bad
    se3.position_step(0.002, meas, ref, pp, pmem, attsp, pinfo)
    assert np.all(np.isfinite(attsp)) and np.all(np.isfinite(pinfo))
    if where != 'attsp':
        assert attsp[L.SP_VALID] == 0.0
        assert attsp[L.SP_THRUST] == pytest.approx(VEH.hover_thrust)
        np.testing.assert_array_equal(pmem, 0.0)
    else:
        assert attsp[L.SP_VALID] == 1.0
        attsp[L.SP_WDOT.start] = bad
    if where == 'ref':
        return
    se3.attitude_step(0.002, meas, attsp, ap, amem, out)
    assert out[L.O_VALID] == 0.0
    assert out[L.O_THRUST] == pytest.approx(VEH.hover_thrust)
    np.testing.assert_array_equal(out[L.O_TORQUE], 0.0)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(amem, 0.0)


def test_default_gains_validate():
    g = defaults()
    validate_gains(se3.POSITION_GROUPS, g['position'])
    validate_gains(se3.ATTITUDE_GROUPS, g['attitude'])


@pytest.mark.parametrize('half, group, gain, value, needle', [
    ('position', 'position', 'kx', -1.0, 'position.kx'),
    ('position', 'position', 'omega_ff', 2, 'position.omega_ff'),
    ('position', 'limits', 'thrust_max', 0.0, 'limits.thrust_max'),
    ('position', 'limits', 'thrust_min', 0.95, 'limits.thrust_min'),
    ('attitude', 'attitude', 'k_r', [1.0, 0.0, 1.0], 'attitude.k_r'),
    ('attitude', 'attitude', 'k_w', [1.0, 2.0], 'attitude.k_w'),
    ('attitude', 'attitude', 'torque_limit', 1.5, 'attitude.torque_limit'),
])
def test_bad_gain_raises_config_error_naming_it(half, group, gain, value, needle):
    g = merged({half: {group: {gain: value}}})
    pack = se3.pack_position if half == 'position' else se3.pack_attitude
    with pytest.raises(ConfigError, match=needle.replace('.', r'\.')):
        pack(g[half], VEH)
