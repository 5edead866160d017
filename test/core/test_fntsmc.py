"""FNTSMC(+RBFNN) halves: equilibrium, limits, invalid input, determinism, gains, closed loops."""

import math
import pathlib

import numba
import numpy as np
import pytest
import yaml

from quad_fntsmc.core import dynamics as D
from quad_fntsmc.core import fntsmc as F
from quad_fntsmc.core import layout as L
from quad_fntsmc.core.gains import validate_gains
from quad_fntsmc.core.mathutil import euler_to_quat, quat_to_euler
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError

YAML = pathlib.Path(__file__).resolve().parents[2] / 'config' / 'gains_fntsmc.yaml'
VEH = VehicleParams()                    # truth of the attitude-loop test
NOM = VEH.scaled(0.9, 0.9)               # controller's nominal model (-10 %)


def _gains(half, **groups):
    y = yaml.load(YAML.read_text(), Loader=getattr(yaml, 'CSafeLoader', yaml.SafeLoader))[half]
    for grp, vals in groups.items():
        y[grp].update(vals)
    return y


def _packed(enabled=1, vehicle=NOM, pos=None, att=None):
    pg = validate_gains(F.POSITION_GROUPS, _gains('position', rbfnn={'enabled': enabled},
                                                  **(pos or {})))
    ag = validate_gains(F.ATTITUDE_GROUPS, _gains('attitude', rbfnn={'enabled': enabled},
                                                  **(att or {})))
    F.check_cascade(pg, ag)
    return F.pack_position(pg, vehicle), F.pack_attitude(ag, vehicle)


def _arrays():
    return (np.zeros(F.POSITION_MEM_SIZE), np.zeros(F.ATTITUDE_MEM_SIZE), np.zeros(L.ATTSP_SIZE),
            np.zeros(L.PINFO_SIZE), np.zeros(L.OUT_SIZE))


def _hover_meas(p=(0.0, 0.0, 1.0)):
    meas = np.zeros(L.MEAS_SIZE)
    meas[0:3] = p
    meas[9] = 1.0
    meas[L.ADAPT] = 1.0
    return meas


def test_sizes_and_defaults_pass_cascade_check():
    pp, pa = _packed()
    assert pp.shape == (F.POSITION_PARAM_SIZE,) and pa.shape == (F.ATTITUDE_PARAM_SIZE,)
    assert F.POSITION_MEM_SIZE == 83 and F.ATTITUDE_MEM_SIZE == 82
    # derived kappas packed, never tuned
    assert pp[F.K_KAP1] == pytest.approx((2 - 5 / 7) * 0.05 ** (5 / 7 - 1), rel=1e-15)
    assert pa[F.K_KAP2] == pytest.approx((5 / 7 - 1) * 0.02 ** (5 / 7 - 2), rel=1e-15)
    assert pa[F.PA_TAU:F.PA_TAU + 3] == pytest.approx(NOM.torque_max(), rel=1e-15)
    assert pp[F.PP_AMAX] == pytest.approx(0.9 * NOM.thrust_max / NOM.mass, rel=1e-15)


def test_hover_equilibrium_numbers():
    pp, pa = _packed()
    pm, am, attsp, pinfo, out = _arrays()
    meas = _hover_meas()
    ref = np.zeros(L.REF_SIZE)
    ref[0:3] = meas[0:3]
    for _ in range(3):
        F.position_step(0.002, meas, ref, pp, pm, attsp, pinfo)
        F.attitude_step(0.002, meas, attsp, pa, am, out)
    assert attsp[L.SP_THRUST] == pytest.approx(NOM.mass * NOM.gravity, rel=1e-15)
    assert attsp[L.SP_Q].tolist() == pytest.approx([0, 0, 0, 1], abs=1e-15)
    assert attsp[L.SP_VALID] == 1.0 and pinfo[L.PI_SAT] == 0.0
    assert out[L.O_THRUST] == pytest.approx(13.2390, rel=1e-4)
    assert out[L.O_TORQUE].tolist() == [0.0, 0.0, 0.0]
    assert out[L.O_VALID] == 1.0 and out[L.O_SAT] == 0.0
    assert pm[F.M_INIT] == 1.0 and am[F.M_INIT] == 1.0


def test_position_law_numbers_1m_x_error():
    """e_x = +1 m at rest: s = beta = 1.5, u_x = -k1 s - k2 s^rho = -3 - 1.5^rho."""
    pp, _ = _packed(enabled=0)
    pm, _, attsp, pinfo, _ = _arrays()
    meas = _hover_meas((1.0, 0.0, 1.0))
    ref = np.zeros(L.REF_SIZE)
    ref[2] = 1.0
    F.position_step(0.01, meas, ref, pp, pm, attsp, pinfo)
    assert pinfo[L.PI_S].tolist() == pytest.approx([1.5, 0.0, 0.0], abs=1e-15)
    ux = -3.0 - 1.5 ** pp[F.K_RHO]
    assert pinfo[L.PI_UP].tolist() == pytest.approx([ux, 0.0, 0.0], abs=1e-14)
    e = np.zeros(3)
    quat_to_euler(attsp[L.SP_Q], e)
    assert e[1] == pytest.approx(math.atan2(ux, NOM.gravity), rel=1e-12)   # pitch forward = -x
    assert attsp[L.SP_THRUST] == pytest.approx(NOM.mass * math.hypot(ux, NOM.gravity), rel=1e-14)


def test_outputs_within_limits_random_inputs():
    rng = np.random.default_rng(4)
    pp, pa = _packed()
    pm, am, attsp, pinfo, out = _arrays()
    ainv = np.linalg.inv(NOM.allocation())
    tilt_max = 0.6108652381980153
    tmin, tmax = 0.15 * NOM.thrust_max, 0.9 * NOM.thrust_max
    veh, w, n_give = NOM.as_array(), np.empty(4), 0
    for _ in range(3000):
        meas = np.zeros(L.MEAS_SIZE)
        meas[0:3] = rng.uniform(-5, 5, 3)
        meas[3:6] = rng.uniform(-5, 5, 3)
        euler_to_quat(*rng.uniform([-1, -1, -4], [1, 1, 4]), meas[6:10])
        meas[10:13] = rng.uniform(-6, 6, 3)
        meas[L.ADAPT] = float(rng.integers(0, 2))
        ref = rng.uniform(-5, 5, L.REF_SIZE)
        dt = float(rng.uniform(1e-4, 0.02))
        F.position_step(dt, meas, ref, pp, pm, attsp, pinfo)
        F.attitude_step(dt, meas, attsp, pa, am, out)
        assert np.all(np.isfinite(attsp)) and np.all(np.isfinite(out)) and np.all(np.isfinite(pm))
        q = attsp[L.SP_Q]
        tilt = math.acos(min(1.0, 1 - 2 * (q[0] ** 2 + q[1] ** 2)))
        assert tilt <= tilt_max + 1e-9
        assert tmin * (1 - 1e-12) <= attsp[L.SP_THRUST] <= tmax * (1 + 1e-12)
        tau = out[L.O_TORQUE]
        assert np.all(np.abs(tau) <= NOM.torque_max() * (1 + 1e-12))
        # feasible for the mixer once it lowers the collective by its yaw margin (issue 10):
        # at most YAW_MARGIN of the range per rotor, and the torque is then realised whole
        f = ainv @ np.r_[out[L.O_THRUST], tau]
        give = max(f.max() - NOM.rotor_thrust_max, 0.0)
        assert f.min() >= -1e-9 and give <= D.YAW_MARGIN * NOM.rotor_thrust_max * (1 + 1e-9)
        sat = D.mix(veh, out[L.O_THRUST], np.ascontiguousarray(tau), w)
        np.testing.assert_allclose(D.achieved_wrench(veh, w)[1], tau, rtol=0, atol=1e-9)
        assert not sat & D.MIX_ROLLPITCH
        n_give += give > 0.0
        assert pinfo[L.PI_WNORM] <= math.sqrt(3) * 30.0 + 1e-9
        assert out[L.O_WNORM] <= math.sqrt(3) * 300.0 + 1e-9
    assert n_give > 10


@pytest.mark.parametrize('index', [3, 4, 5])
@pytest.mark.parametrize('big', [1.7e308, -1.7e308])
def test_overflowing_finite_input_is_invalid_and_leaves_mem(index, big):
    """A finite measurement so large that the law's output overflows (a velocity of
    1.7e308: the clamp made inf * 0 = NaN of it, and the rate feed-forward kept that NaN in
    mem for good): the setpoint is the invalid level hover one, mem is untouched, and the next
    sane step is what it would have been without the absurd one."""
    pp, _ = _packed()
    pm, _, attsp, pinfo, _ = _arrays()
    meas = _hover_meas()
    ref = np.zeros(L.REF_SIZE)
    ref[0:3] = (0.3, 0.0, 1.2)
    for _ in range(20):
        F.position_step(0.002, meas, ref, pp, pm, attsp, pinfo)
    pm0 = pm.copy()
    twin, sp_twin, info_twin = pm.copy(), attsp.copy(), pinfo.copy()
    absurd = meas.copy()
    absurd[index] = big
    with np.errstate(over='ignore', invalid='ignore'):
        F.position_step(0.002, absurd, ref, pp, pm, attsp, pinfo)
    assert np.array_equal(pm, pm0)
    assert attsp[L.SP_VALID] == 0.0 and np.all(np.isfinite(attsp)) and np.all(np.isfinite(pinfo))
    assert attsp[L.SP_THRUST] == pytest.approx(NOM.hover_thrust, rel=1e-15)
    F.position_step(0.002, meas, ref, pp, pm, attsp, pinfo)
    F.position_step(0.002, meas, ref, pp, twin, sp_twin, info_twin)
    assert attsp[L.SP_VALID] == 1.0 and np.array_equal(attsp, sp_twin) and np.array_equal(pm, twin)


@pytest.mark.parametrize('where', ['meas', 'ref', 'attsp', 'dt'])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_nonfinite_input_invalid_safe_mem_unchanged(where, bad):
    pp, pa = _packed()
    pm, am, attsp, pinfo, out = _arrays()
    meas = _hover_meas()
    ref = np.zeros(L.REF_SIZE)
    ref[0:3] = (0.3, 0.0, 1.2)
    for _ in range(20):   # some history in mem
        F.position_step(0.002, meas, ref, pp, pm, attsp, pinfo)
        F.attitude_step(0.002, meas, attsp, pa, am, out)
    dt = 0.002
    m2, r2 = meas.copy(), ref.copy()
    if where == 'attsp':   # the position half sees clean input and runs normally
        F.position_step(dt, m2, r2, pp, pm, attsp, pinfo)
    pm0, am0 = pm.copy(), am.copy()
    if where == 'meas':
        m2[11] = bad
    elif where == 'ref':
        r2[4] = bad
    elif where == 'dt':
        dt = bad
    if where != 'attsp':
        F.position_step(dt, m2, r2, pp, pm, attsp, pinfo)
    else:
        attsp[2] = bad
    F.attitude_step(dt, m2, attsp, pa, am, out)
    assert np.array_equal(pm, pm0)
    assert np.all(np.isfinite(out)) and np.all(np.isfinite(pinfo))
    assert out[L.O_VALID] == 0.0
    if where == 'ref':
        # the attitude half saw finite input (the invalid, level hover setpoint): it executes it,
        # flags the output invalid and does not adapt
        assert np.array_equal(am[F.MA_W:], am0[F.MA_W:])
        assert np.all(np.abs(out[L.O_TORQUE]) <= NOM.torque_max())
        return
    assert np.array_equal(am, am0)
    assert out[L.O_TORQUE].tolist() == [0.0, 0.0, 0.0]
    if where == 'attsp':
        assert attsp[L.SP_VALID] == 1.0
        assert math.isfinite(out[L.O_THRUST]) and out[L.O_THRUST] > 0.0
    else:
        assert attsp[L.SP_VALID] == 0.0 and np.all(np.isfinite(attsp))
        assert attsp[L.SP_THRUST] == pytest.approx(NOM.hover_thrust, rel=1e-15)
        assert out[L.O_THRUST] == pytest.approx(NOM.hover_thrust, rel=1e-15)
    # nan thrust in attsp -> nominal hover thrust
    a2 = attsp.copy()
    a2[L.SP_THRUST] = math.nan
    F.attitude_step(0.002, meas, a2, pa, am, out)
    assert out[L.O_THRUST] == pytest.approx(NOM.hover_thrust, rel=1e-15)
    assert np.array_equal(am, am0)


def _fly_sequence(pp, pa, n=400):
    pm, am, attsp, pinfo, out = _arrays()
    rng = np.random.default_rng(11)
    res = []
    for _ in range(n):
        meas = _hover_meas(rng.normal(0, 0.3, 3) + [0, 0, 1])
        meas[3:6] = rng.normal(0, 0.3, 3)
        euler_to_quat(*rng.normal(0, 0.1, 3), meas[6:10])
        meas[10:13] = rng.normal(0, 0.5, 3)
        ref = np.zeros(L.REF_SIZE)
        ref[2] = 1.0
        F.position_step(0.002, meas, ref, pp, pm, attsp, pinfo)
        F.attitude_step(0.002, meas, attsp, pa, am, out)
        res.append(np.r_[attsp, pinfo, out])
    return np.array(res), pm, am


def test_deterministic():
    pp, pa = _packed()
    a, pm1, am1 = _fly_sequence(pp, pa)
    b, pm2, am2 = _fly_sequence(pp, pa)
    assert np.array_equal(a, b) and np.array_equal(pm1, pm2) and np.array_equal(am1, am2)


def test_first_call_initialises_filter_to_input_and_yaw_wraps():
    _, pa = _packed()
    _, am, attsp, _, out = _arrays()
    meas = _hover_meas()
    euler_to_quat(0.0, 0.0, -math.pi + 0.01, meas[6:10])
    attsp[L.SP_THRUST] = NOM.hover_thrust
    euler_to_quat(0.1, -0.05, math.pi - 0.01, attsp[L.SP_Q])
    attsp[L.SP_VALID] = 1.0
    F.attitude_step(0.002, meas, attsp, pa, am, out)
    assert out[L.O_ATT_D].tolist() == pytest.approx([0.1, -0.05, math.pi - 0.01], abs=1e-9)
    # yaw error (-pi + 0.01) - (pi - 0.01) is +0.02 rad after wrapping (not 0.02 - 2 pi):
    # s_yaw = beta theta(0.02) = 8 * 0.02^(5/7) (the rates are 0)
    assert out[L.O_S.start + 2] == pytest.approx(8.0 * 0.02 ** (5 / 7), rel=1e-9)
    assert out[L.O_TORQUE.start + 2] < 0.0   # unwrapped (-2 pi + 0.02) would give a positive one


@pytest.mark.parametrize('half,group,gain,value,text', [
    ('position', 'fntsmc', 'alpha', 1.0,
     'fntsmc.alpha: 1 is outside the allowed value range (0.5, 1)'),
    ('position', 'fntsmc', 'alpha', 0.5, 'fntsmc.alpha'),
    ('attitude', 'fntsmc', 'beta', -1.0, 'fntsmc.beta: -1'),
    ('position', 'fntsmc', 'sigma', math.nan, 'fntsmc.sigma: nan'),
    ('attitude', 'fntsmc', 'rho', 1.0, 'fntsmc.rho'),
    ('position', 'rbfnn', 'nodes', 2, 'rbfnn.nodes: 2 is outside the allowed whole number range'),
    ('position', 'rbfnn', 'nodes', 5.5, 'rbfnn.nodes'),
    ('attitude', 'rbfnn', 'gamma', 0.0, 'rbfnn.gamma'),
    ('attitude', 'command_filter', 'ff_scale', 1.5, 'command_filter.ff_scale'),
    ('attitude', 'command_filter', 'omega_n', 0.0, 'command_filter.omega_n'),
    ('position', 'limits', 'tilt_max', 2.0, 'limits.tilt_max'),
])
def test_gain_validation_names_the_gain(half, group, gain, value, text):
    groups = F.POSITION_GROUPS if half == 'position' else F.ATTITUDE_GROUPS
    y = _gains(half)
    y[group][gain] = value
    with pytest.raises(ConfigError, match=None) as exc:
        validate_gains(groups, y)
    assert text in str(exc.value)


def test_cross_checks():
    y = _gains('position', limits={'thrust_min': 0.9, 'thrust_max': 0.5})
    with pytest.raises(ConfigError, match='limits.thrust_min'):
        validate_gains(F.POSITION_GROUPS, y)
    # thrust limits that do not bracket hover (T/W 2.1 nominal; 0.4 of max < hover)
    g = validate_gains(F.POSITION_GROUPS, _gains('position', limits={'thrust_max': 0.4}))
    with pytest.raises(ConfigError, match='hover thrust'):
        F.pack_position(g, NOM)
    pg = validate_gains(F.POSITION_GROUPS, _gains('position'))
    ag = validate_gains(F.ATTITUDE_GROUPS, _gains('attitude', fntsmc={'k1': [5.0, 5.0, 5.0]}))
    with pytest.raises(ConfigError, match='attitude.fntsmc.k1'):
        F.check_cascade(pg, ag)
    ag = validate_gains(F.ATTITUDE_GROUPS, _gains('attitude', fntsmc={'sigma': [0.3] * 3}))
    with pytest.raises(ConfigError, match='beta\\*kappa1'):
        F.check_cascade(pg, ag)


@numba.njit(cache=True)
def _rigid_body_substeps(q, w, tau, t, h, sub, inertia, kr, dist):
    """``sub`` explicit Euler steps of ``h`` [s] of the body rates ``w`` and quaternion ``q``
    (x, y, z, w; in place) under torque ``tau`` [N m], gyroscopic and linear drag torque and,
    with ``dist``, the d_a of algorithm.md 6.2 [rad/s^2] (compiled: 120k substeps per loop)."""
    for j in range(sub):
        tt = t + j * h
        da = np.array([3 * math.sin(2 * tt), 3 * math.cos(2 * tt), math.sin(tt)]) if dist \
            else np.zeros(3)
        wd = (tau - np.cross(w, inertia * w) - kr * w) / inertia + da
        w += h * wd
        x, y, z, ww = q
        qd = 0.5 * np.array([ww * w[0] + y * w[2] - z * w[1], ww * w[1] + z * w[0] - x * w[2],
                             ww * w[2] + x * w[1] - y * w[0], -x * w[0] - y * w[1] - z * w[2]])
        q += h * qd
        q /= np.linalg.norm(q)


def _attitude_loop(enabled, t_end=12.0, dist=True):
    """Rigid body only: true inertia = nominal / 0.9, drag torque, d_a of algorithm.md 6.2 from
    t = 0, the 1 kHz attitude half tracking a smooth Euler reference; 10 physics substeps."""
    _, pa = _packed(enabled=enabled)
    _, am, attsp, _, out = _arrays()
    inertia = np.array(VEH.inertia)
    kr = np.array(VEH.drag_torque)
    q = np.array([0.0, 0.0, 0.0, 1.0])
    w = np.zeros(3)
    meas = _hover_meas()
    dt = 1e-3
    sub = 10
    h = dt / sub
    errs = np.zeros((int(t_end / dt), 6))
    e = np.zeros(3)
    for k in range(len(errs)):
        t = k * dt
        rd = (0.3 * math.sin(t), 0.2 * math.cos(1.3 * t) - 0.2, 0.5 * math.sin(0.5 * t))
        attsp[L.SP_THRUST] = NOM.hover_thrust
        euler_to_quat(*rd, attsp[L.SP_Q])
        attsp[L.SP_VALID] = 1.0
        meas[6:10] = q
        meas[10:13] = w
        F.attitude_step(dt, meas, attsp, pa, am, out)
        _rigid_body_substeps(q, w, out[L.O_TORQUE].copy(), t, h, sub, inertia, kr, dist)
        quat_to_euler(q, e)
        err = errs[k]
        err[:3] = e
        err[:3] -= rd
        err[3:] = e
        err[3:] -= out[L.O_ATT_D]
        err[2] = (err[2] + math.pi) % (2 * math.pi) - math.pi
        err[5] = (err[5] + math.pi) % (2 * math.pi) - math.pi
    late = np.arange(len(errs)) * dt >= 4.0
    rms = np.sqrt((errs[late] ** 2).mean(axis=0))
    return rms[3:], rms[:3]


def test_rigid_body_attitude_loop_network_helps():
    """RMSE over t >= 4 s [rad] against the filtered Theta_d (what the loop tracks) and against
    the raw reference (adds the command-filter lag ~ 2 zeta/omega_n * rate = 0.045 s)."""
    on, on_raw = _attitude_loop(1)
    off, off_raw = _attitude_loop(0)
    assert np.all(on < 1.2e-3), on          # measured 0.80 / 0.85 / 0.18 mrad
    assert np.all(on[:2] < 0.5 * off[:2]), (on, off)   # off: 2.37 / 2.51 / 0.29 mrad
    assert on[2] < off[2]
    assert np.all(on_raw < 0.015), on_raw
    clean, _ = _attitude_loop(0, dist=False)
    assert np.all(clean < 2e-3), clean


def test_closed_loop_helix_disturbed():
    """Full vehicle (core.sim, scenario helix_disturbed, algorithm.md 6.2): RMSE <= 10 mm with the
    network, >= 5x worse without it."""
    sim = pytest.importorskip('quad_fntsmc.core.sim')
    scen = pytest.importorskip('quad_fntsmc.core.scenarios')
    sc = scen.get_scenario('helix_disturbed')
    on = sim.run(sc, 'fntsmc_rbfnn', log=False).metrics
    off = sim.run(sc, 'fntsmc', log=False).metrics
    assert not on['diverged'] and not off['diverged']
    assert on['rmse_position_m'] <= 0.010
    assert off['rmse_position_m'] >= 5.0 * on['rmse_position_m']


# ------------------------------------------------------------------ body-rate feed-forward (SP_W)
def _track(ref_fn, n, dt, enabled=1, tau=None):
    """Position half on a vehicle exactly on its reference (e = e_dot = 0, no network), so u_p is
    the reference acceleration; returns the attsp rows (n, 12)."""
    ff = {'enabled': enabled}
    if tau is not None:
        ff['tau'] = tau
    pp, _ = _packed(enabled=0, pos={'rate_feedforward': ff})
    pm, _, attsp, pinfo, _ = _arrays()
    rows = np.zeros((n, L.ATTSP_SIZE))
    for k in range(n):
        ref = ref_fn(k * dt)
        meas = _hover_meas(ref[L.RP])
        meas[L.V] = ref[L.RV]
        F.position_step(dt, meas, ref, pp, pm, attsp, pinfo)
        rows[k] = attsp
    return rows


def _yaw_ramp(rate, yaw0=0.0):
    def ref_fn(t):
        ref = np.zeros(L.REF_SIZE)
        ref[2] = 1.0
        ref[L.RYAW] = (yaw0 + rate * t + math.pi) % (2 * math.pi) - math.pi
        ref[L.RYAW_RATE] = rate
        return ref
    return ref_fn


def test_rate_feedforward_of_a_yaw_ramp_is_its_rate_in_body_z():
    """Hover while the yaw reference ramps at 0.8 rad/s (100 Hz loop, tau 0.03 s): after 10 tau
    SP_W = (0, 0, 0.8) rad/s within 1 % (first-order formula error (r dt)^2/24 = 3e-6)."""
    dt, rate = 0.01, 0.8
    rows = _track(_yaw_ramp(rate), 100, dt)
    assert rows[0, L.SP_W].tolist() == [0.0, 0.0, 0.0]          # first call: rate 0
    late = rows[30:, L.SP_W]
    assert np.all(np.abs(late[:, 2] - rate) <= 0.01 * rate), late[:, 2]
    assert np.all(np.abs(late[:, :2]) <= 1e-12)
    assert np.all(rows[:, L.SP_WDOT] == 0.0)


def test_rate_feedforward_reaches_63_percent_after_one_tau():
    """Roll ramping at 1 rad/s from the first call (u_y = -g tan(w t) gives phi_d = w t at yaw 0),
    500 Hz, tau 0.03 s = 15 steps: the low-passed roll rate is (1 - 1/e) w at t = tau (exact
    discretisation) and crosses 63.2 % within one step of it."""
    dt, w, tau = 0.002, 1.0, 0.03

    def ref_fn(t):
        ref = np.zeros(L.REF_SIZE)
        ref[2] = 1.0
        ref[L.RA.start + 1] = -NOM.gravity * math.tan(w * t)
        return ref
    rows = _track(ref_fn, 40, dt, tau=tau)
    e = np.zeros(3)
    quat_to_euler(rows[20, L.SP_Q].copy(), e)
    assert e[0] == pytest.approx(20 * dt * w, rel=1e-9)         # the commanded roll ramps
    roll_rate = rows[:, L.SP_W.start]
    k_tau = round(tau / dt)
    assert roll_rate[k_tau] == pytest.approx((1 - math.exp(-1)) * w, rel=1e-4)
    k_cross = int(np.argmax(roll_rate >= (1 - math.exp(-1)) * w))
    assert abs(k_cross - k_tau) <= 1
    assert np.all(np.abs(rows[:, L.SP_W.start + 1:L.SP_W.stop]) <= 1e-9)


def test_rate_feedforward_disabled_is_exactly_zero():
    rows = _track(_yaw_ramp(0.8), 50, 0.01, enabled=0)
    assert np.all(rows[:, L.SP_W] == 0.0) and np.all(rows[:, L.SP_WDOT] == 0.0)


def test_rate_feedforward_sign_flip_of_q_d_gives_no_spike():
    """The yaw reference wraps from +pi to -pi: euler_to_quat's q_d changes sign between two
    calls (same attitude); the feed-forward stays at the ramp rate, no 2/dt spike."""
    dt, rate = 0.01, 1.0
    rows = _track(_yaw_ramp(rate, yaw0=math.pi - 0.6), 100, dt)
    q = rows[:, L.SP_Q]
    dots = np.sum(q[1:] * q[:-1], axis=1)
    assert dots.min() < -0.99                                # the flip happens (at t = 0.6 s)
    assert np.all(np.abs(rows[30:, L.SP_W.start + 2] - rate) <= 0.01 * rate)
    # the kernel alone: q_prev = identity, then -q of a 1e-3 rad roll -> +0.1 rad/s raw roll rate
    pp, _ = _packed()
    mem = np.zeros(F.POSITION_MEM_SIZE)
    attsp = np.zeros(L.ATTSP_SIZE)
    attsp[L.SP_Q] = (0.0, 0.0, 0.0, 1.0)
    F._rate_feedforward(0.01, attsp, pp, mem)
    mem[F.M_INIT] = 1.0
    attsp[L.SP_Q] = -np.array([math.sin(5e-4), 0.0, 0.0, math.cos(5e-4)])
    F._rate_feedforward(0.01, attsp, pp, mem)
    alpha = 1 - math.exp(-0.01 / 0.03)
    assert attsp[L.SP_W].tolist() == pytest.approx([alpha * 2 * math.sin(5e-4) / 0.01, 0, 0],
                                                   abs=1e-12)


def test_rate_feedforward_ignores_a_clock_that_repeats_or_goes_back():
    """A caller whose time repeated gets the clamped minimum dt (controllers.DT_MIN, 0.1 ms):
    dividing a real 10 ms rotation by it would give 100x the rate. The feed-forward keeps its
    value for that call instead, and the next regular step continues from the new attitude."""
    dt, rate = 0.01, 0.8
    rows = _track(_yaw_ramp(rate), 40, dt)
    pp, _ = _packed()
    pm, _, attsp, pinfo, _ = _arrays()
    for k in range(40):
        ref = _yaw_ramp(rate)(k * dt)
        meas = _hover_meas(ref[L.RP])
        step = 1e-4 if k == 35 else dt                      # one repeated clock reading
        F.position_step(step, meas, ref, pp, pm, attsp, pinfo)
        if k == 35:
            assert attsp[L.SP_W.start + 2] == pytest.approx(rows[34, L.SP_W.start + 2])
    assert attsp[L.SP_W.start + 2] == pytest.approx(rate, rel=0.02)
