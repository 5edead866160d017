"""Closed-loop behaviour of the simulator and every controller (numbers, not smoke)."""

import dataclasses
import math

import numpy as np
import pytest

from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import CONTROLLER_NAMES, make_controller
from quad_fntsmc.core.disturbance import Disturbance
from quad_fntsmc.core.scenarios import SCENARIO_NAMES, VEHICLE_CLASSES, get_scenario
from quad_fntsmc.core.types import AttitudeSetpoint, Command, Reference, State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError


@pytest.fixture(scope='module')
def matrix():
    """Figures of every controller on every scenario (computed once)."""
    return {(c, s): sim.run(get_scenario(s), c, log=False).metrics
            for c in CONTROLLER_NAMES for s in SCENARIO_NAMES}


CLASS_SCENARIOS = tuple(s for s in SCENARIO_NAMES if s.split('_')[0] in VEHICLE_CLASSES)
"""The vehicle-class scenarios (30 g to 5 kg)."""
REFERENCE_SCENARIOS = tuple(s for s in SCENARIO_NAMES if s not in CLASS_SCENARIOS)


@pytest.mark.parametrize('scenario', CLASS_SCENARIOS)
def test_network_and_pid_fly_every_vehicle_class(matrix, scenario):
    """fntsmc_rbfnn flies every class scenario within 5 cm (measured 0.1-3.2 cm), pid within
    10 cm (0.4-5.8 cm). fntsmc (no network) and se3 have no integral action: the +30 % mass
    cases cost them 0.5-8 m (se3 on the reference saturates its thrust), so they are held to the
    nominal and wind cases' 1 m."""
    sc = get_scenario(scenario)
    for controller, bound in (('fntsmc_rbfnn', 0.05), ('pid', 0.10)):
        m = matrix[(controller, scenario)]
        assert not m['diverged'], (controller, m)
        assert m['rmse_position_m'] < bound, (controller, m)
    if sc.vehicle.mass == sc.controller_vehicle.mass:
        for controller in ('fntsmc', 'se3'):
            assert matrix[(controller, scenario)]['rmse_position_m'] < 1.0


@pytest.mark.parametrize('scenario', REFERENCE_SCENARIOS)
@pytest.mark.parametrize('controller', CONTROLLER_NAMES)
def test_every_controller_flies_every_scenario(matrix, controller, scenario):
    m = matrix[(controller, scenario)]
    assert not m['diverged']
    assert m['sim_time_s'] == pytest.approx(get_scenario(scenario).duration)
    # bounded tracking everywhere; the worst case is fntsmc without its network on the 30 %
    # heavier vehicle in wind (no integral action: ~0.6 m steady altitude error)
    assert m['rmse_position_m'] < 1.0
    assert all(math.isfinite(m[k]) for k in sim.METRIC_KEYS if k != 'diverged')


def test_helix_disturbed_network_target(matrix):
    """Issue 2: fntsmc_rbfnn <= 10 mm RMSE and at least 5x better than without the network."""
    with_nn = matrix[('fntsmc_rbfnn', 'helix_disturbed')]['rmse_position_m']
    without = matrix[('fntsmc', 'helix_disturbed')]['rmse_position_m']
    assert with_nn <= 0.010
    assert without >= 5.0 * with_nn


def test_network_estimate_tracks_true_lumped_disturbance():
    """After it settles, the position network's estimate follows the true lumped term."""
    res = sim.run(get_scenario('helix_disturbed'), 'fntsmc_rbfnn')
    t = res.log['t']
    sel = (t > 15.0) & (t < 29.0)
    true = res.log['disturbance_position'][sel]
    est = res.log['fhat_position'][sel]
    # smooth the finite-difference truth over 50 ms before comparing
    k = np.ones(25) / 25
    true_s = np.column_stack([np.convolve(true[:, i], k, mode='same') for i in range(3)])
    est, true_s = est[20:-20], true_s[20:-20]
    err = np.sqrt(np.mean((est - true_s) ** 2, axis=0))
    corr = [np.corrcoef(est[:, i], true_s[:, i])[0, 1] for i in range(3)]
    # the true term swings by +-0.8 m/s^2 (x, y) and 0.5 m/s^2 about -1 m/s^2 (z)
    assert np.all(err < 0.25), err
    assert np.all(np.array(corr) > 0.9), corr


def test_runs_are_deterministic_for_a_seed():
    sc = get_scenario('helix_noise').with_(duration=8.0)
    a = sim.run(sc, 'fntsmc_rbfnn', log=False, seed=3).metrics
    b = sim.run(sc, 'fntsmc_rbfnn', log=False, seed=3).metrics
    c = sim.run(sc, 'fntsmc_rbfnn', log=False, seed=4).metrics
    for key in sim.METRIC_KEYS:
        assert a[key] == b[key]
    assert a['rmse_position_m'] != c['rmse_position_m']


@pytest.mark.parametrize('controller', CONTROLLER_NAMES)
def test_batch_equals_single_to_1e9(controller):
    """Issue 4: the batched path and the single-vehicle path agree on the same settings."""
    sc = get_scenario('figure8_wind').with_(duration=7.0)
    base = sc.vehicle
    vehicles = [base.scaled(1.0 + 0.05 * i, 1.0 - 0.03 * i) for i in range(3)]
    dists = [Disturbance(wind_mean=(1.0 + i, -0.5 * i, 0.0), gust_intensity=0.5,
                         gust_length=30.0, seed=10 + i) for i in range(3)]
    seeds = [5, 6, 7]
    batch, _ = sim.run_batch(sc, controller, vehicles=vehicles, disturbances=dists, seeds=seeds)
    for i in range(3):
        single = sim.run(sc.with_(vehicle=vehicles[i], disturbance=dists[i]), controller,
                         log=False, seed=seeds[i]).metrics
        for key in sim.METRIC_KEYS:
            assert batch[i][key] == pytest.approx(single[key], rel=1e-9, abs=1e-12), key
    assert batch[0]['rmse_position_m'] != batch[2]['rmse_position_m']


def test_offline_figures_equal_figures_from_logs():
    """compute_metrics (used on recorded topics) defines the same figures as the kernel."""
    res = sim.run(get_scenario('step'), 'se3')
    log = res.log
    again = sim.compute_metrics(log['t'], log['position'], log['position_ref'],
                                log['attitude_error'], log['thrust'], log['torque'],
                                log['saturated'], metric_start=5.0)
    for key in sim.METRIC_KEYS:
        assert again[key] == pytest.approx(res.metrics[key], rel=1e-9, abs=1e-12), key


def test_plant_stepper_reproduces_the_simulator():
    """The plant node's stepper + the Python controller API = the compiled loop."""
    sc = get_scenario('helix_noise').with_(duration=3.0, metric_start=1.0)
    ref_res = sim.run(sc, 'fntsmc_rbfnn')
    plant = sim.Plant(sc.vehicle, sc.disturbance, sc.noise, sc.seed, sc.physics_rate_hz,
                      sc.initial_state)
    ctrl = make_controller('fntsmc_rbfnn', sc.controller_vehicle, None, sc.control_rate_hz,
                           sc.position_rate_hz)
    traj = sc.trajectory
    dt = 1.0 / sc.control_rate_hz
    pos = []
    for k in range(int(round(sc.duration / dt))):
        t = k * dt
        pos.append(plant.state.position)
        cmd = ctrl.update(t, plant.measure(), Reference.from_array(traj.sample(t)))
        assert cmd.valid
        plant.step(cmd.thrust, cmd.torque, dt)
    np.testing.assert_allclose(np.array(pos), ref_res.log['position'], rtol=0, atol=1e-9)


def test_error_converges_in_finite_time_with_fntsmc():
    """From a 1 m step the FNTSMC cascade is inside 1 cm within 3 s and stays there."""
    res = sim.run(get_scenario('step'), 'fntsmc_rbfnn')
    t, err = res.log['t'], np.linalg.norm(res.log['position'] - res.log['position_ref'], axis=1)
    after = t >= 2.0 + 3.0
    assert np.all(err[after] < 0.01)


def test_nan_state_gives_flagged_invalid_command_never_nan():
    ctrl = make_controller('fntsmc_rbfnn', VehicleParams())
    bad = State(position=(np.nan, 0.0, 0.0))
    cmd = ctrl.update(0.0, bad, Reference(position=(0.0, 0.0, 1.0)))
    assert not cmd.valid
    assert np.isfinite(cmd.thrust) and np.all(np.isfinite(cmd.torque))


@pytest.mark.parametrize('controller', CONTROLLER_NAMES)
@pytest.mark.parametrize('field', ['position', 'velocity', 'quaternion', 'angular_velocity',
                                   'reference'])
def test_non_finite_input_gives_flagged_invalid_command_never_nan(controller, field):
    ctrl = make_controller(controller, VehicleParams())
    ctrl.update(0.0, State(position=(0.0, 0.0, 1.0)), Reference(position=(0.0, 0.0, 1.0)))
    state = State(position=(0.0, 0.0, 1.0))
    ref = Reference(position=(0.0, 0.0, 1.0))
    if field == 'reference':
        ref = Reference(position=(0.0, 0.0, 1.0), yaw=np.inf)
    else:
        value = getattr(state, field).copy()
        value[1] = np.nan
        state = dataclasses.replace(state, **{field: value})
    cmd = ctrl.update(0.002, state, ref)
    assert not cmd.valid
    assert np.isfinite(cmd.thrust) and np.all(np.isfinite(cmd.torque))


class _StateLike(State):
    """A State by value but not by type: the cascade takes its halves' general path."""


def _bits(obj):
    """Every field of a dataclass value as (name, type, bytes): a bit-exact comparison."""
    return [(f.name, type(getattr(obj, f.name)), np.asarray(getattr(obj, f.name)).tobytes())
            for f in dataclasses.fields(obj)]


@pytest.mark.parametrize('controller', CONTROLLER_NAMES)
@pytest.mark.parametrize('position_rate_hz', [None, 100.0])
def test_cascade_update_equals_the_halves_path(controller, position_rate_hz):
    """update on a State and a Reference (one compiled call on preallocated buffers) returns, bit
    for bit, what the halves' own update calls return (the path any other state type takes),
    through NaN inputs, a reset, a repeated time, an assigned setpoint and mixed input types;
    setpoint and info are the position half's latest outputs."""
    rng = np.random.default_rng(3)
    fast = make_controller(controller, position_rate_hz=position_rate_hz)
    ref_ctrl = make_controller(controller, position_rate_hz=position_rate_hz)
    assert fast.setpoint is None and fast.info is None
    for k in range(400):
        t = 0.002 * k if k != 150 else 0.002 * (k - 1)
        x = rng.normal(0.0, 0.3, 13)
        x[6:10] /= np.linalg.norm(x[6:10])
        if k % 97 == 5:
            x[2] = np.nan
        r = rng.normal(0.0, 0.5, 18)
        adapt = k % 50 != 7
        if k == 200:
            fast.reset()
            ref_ctrl.reset()
        if k == 260:
            sp = ref_ctrl.setpoint
            sp = AttitudeSetpoint(1.1 * sp.thrust, sp.quaternion, sp.body_rate, sp.body_accel)
            fast.setpoint = ref_ctrl.setpoint = sp
        state_type = _StateLike if k % 40 in (11, 12, 13) else State
        a = fast.update(t, state_type(x[0:3], x[3:6], x[6:10], x[10:13]),
                        Reference.from_array(r), adapt)
        b = ref_ctrl.update(t, _StateLike(x[0:3], x[3:6], x[6:10], x[10:13]),
                            Reference.from_array(r), adapt)
        assert type(a) is Command and _bits(a) == _bits(b), k
        assert _bits(fast.setpoint) == _bits(ref_ctrl.setpoint), k
        assert _bits(fast.info) == _bits(ref_ctrl.info), k
    assert np.array_equal(fast.position.mem, ref_ctrl.position.mem)
    assert np.array_equal(fast.attitude.mem, ref_ctrl.attitude.mem)


@pytest.mark.parametrize('controller', CONTROLLER_NAMES)
def test_cascade_follows_gain_changes_of_its_halves(controller):
    """The cascade's compiled call reads its halves' params and clocks where set_gains and
    reset write them: after new gains on the position half (or a reset of the attitude half)
    the cascade path gives, bit for bit, what the halves' path gives, and differs from a
    cascade that kept the old gains."""
    new = ({'fntsmc': {'k2': [2.0, 2.0, 2.0]}} if controller.startswith('fntsmc') else
           {'velocity': {'kp_xy': 6.0}} if controller == 'pid' else
           {'position': {'kx': 20.0}})
    fast, slow, old = (make_controller(controller) for _ in range(3))
    rng = np.random.default_rng(7)
    as_old = []
    for k in range(60):
        x = rng.normal(0.0, 0.3, 13)
        x[6:10] /= np.linalg.norm(x[6:10])
        r = rng.normal(0.0, 0.5, 18)
        if k == 20:
            for c in (fast, slow):
                c.position.set_gains(new)
        if k == 40:
            for c in (fast, slow, old):
                c.attitude.reset()
        a = fast.update(0.002 * k, State.from_array(x), Reference.from_array(r))
        b = slow.update(0.002 * k, _StateLike(x[0:3], x[3:6], x[6:10], x[10:13]),
                        Reference.from_array(r))
        c = old.update(0.002 * k, State.from_array(x), Reference.from_array(r))
        assert _bits(a) == _bits(b), k
        as_old.append(_bits(a) == _bits(c))
    assert all(as_old[:20]) and sum(as_old[20:]) <= 20, as_old   # saturated steps may agree
    assert fast.attitude._t_prev == slow.attitude._t_prev == 0.002 * 59


def test_api_values_survive_pickle_copy_and_replace():
    """State and Reference keep their values, types and independence through pickle, copy,
    deepcopy and dataclasses.replace."""
    import copy
    import pickle
    s = State((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (0.0, 0.0, 0.6, 0.8), (7.0, 8.0, 9.0))
    r = Reference.from_array(np.arange(18.0))
    _ = s.position, r.velocity                     # fields already read, and not yet
    for value in (s, r):
        for twin in (pickle.loads(pickle.dumps(value)), copy.copy(value), copy.deepcopy(value),
                     dataclasses.replace(value)):
            assert type(twin) is type(value) and _bits(twin) == _bits(value)
    moved = dataclasses.replace(s, velocity=[0.0, 0.0, -1.0])
    assert moved.velocity.tolist() == [0.0, 0.0, -1.0] and moved.position.tolist() == [1, 2, 3]
    assert s.velocity.tolist() == [4.0, 5.0, 6.0]
    deep = copy.deepcopy(r)
    deep.position[0] = 99.0
    assert r.position[0] == 0.0
    assert r.advanced(0.0).to_array()[:15].tolist() == list(np.arange(15.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.position = np.zeros(3)
    with pytest.raises(AttributeError):
        s.acceleration


@pytest.mark.parametrize('make, error', [
    (lambda: State(position=(1.0, 2.0)), ConfigError),
    (lambda: State(quaternion=np.zeros(3)), ConfigError),
    (lambda: State(velocity=np.zeros((2, 2))), ConfigError),
    (lambda: State(angular_velocity=5.0), ConfigError),
    (lambda: State(position=None), ConfigError),
    (lambda: State(position=('a', 'b', 'c')), ValueError),
    (lambda: State(position=[1j, 0.0, 0.0]), TypeError),
    (lambda: State.from_array(np.zeros(10)), ConfigError),
    (lambda: Reference(jerk=np.zeros(4)), ConfigError),
    (lambda: Reference(snap=[[1.0, 2.0], [3.0]]), ValueError),
    (lambda: Reference(yaw='north'), ValueError),
    (lambda: Reference(yaw_rate=None), TypeError),
    (lambda: Reference(yaw=np.zeros(2)), TypeError),
    (lambda: Reference.from_array(np.zeros(12)), IndexError),
    (lambda: AttitudeSetpoint(quaternion=np.zeros(5)), ConfigError),
])
def test_api_values_refuse_bad_input(make, error):
    with pytest.raises(error):
        make()


def test_api_values_convert_and_copy_their_input():
    """Any array-like of the right length is stored as a float64 copy of its own: changing the
    caller's array afterwards changes nothing."""
    p, q = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 0.0, 1.0])
    s = State(p, [0, 0, 1], q.reshape(2, 2), np.arange(3, dtype=np.float32).reshape(3, 1))
    r = Reference.from_array(np.arange(20.0))
    x = np.arange(17.0)
    sx = State.from_array(x)
    p[0] = q[3] = x[0] = 99.0
    assert s.position.tolist() == [1.0, 2.0, 3.0] and s.quaternion.tolist() == [0, 0, 0, 1.0]
    assert s.velocity.tolist() == [0.0, 0.0, 1.0] and s.angular_velocity.tolist() == [0, 1, 2]
    assert sx.position.tolist() == [0.0, 1.0, 2.0] and sx.angular_velocity.tolist() == [10, 11, 12]
    assert r.snap.tolist() == [12.0, 13.0, 14.0] and (r.yaw, r.yaw_rate, r.yaw_acc) == (15, 16, 17)
    assert type(r.yaw) is float
    for value in (s, sx, r):
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            assert type(v) is float or (v.dtype == np.float64 and v.ndim == 1), f.name


def test_rates_must_divide():
    sc = get_scenario('hover').with_(control_rate_hz=300.0)
    with pytest.raises(ConfigError, match='whole number'):
        sim.run(sc, 'pid', log=False)


def test_unknown_names_are_refused():
    with pytest.raises(ConfigError, match='unknown scenario'):
        get_scenario('helixx')
    with pytest.raises(ConfigError, match='unknown controller'):
        make_controller('lqr')


def _climb_and_yaw():
    """A 5 m climb at once with a 1.5 rad yaw step at once: the loops ask for their thrust cap
    (0.9 of the maximum) with roll/pitch and a saturated yaw torque on top, so the old mixer,
    where thrust outranked yaw, left the yaw the 10 % above the cap."""
    return get_scenario('step').with_(
        trajectory_params={'p_from': (0.0, 0.0, 1.0), 'p_to': (0.0, 0.0, 6.0), 't_step': 0.0,
                           'yaw': 1.5},
        initial_state=State(position=(0.0, 0.0, 1.0)), duration=4.0, metric_start=0.0)


@pytest.mark.parametrize('controller,bound', [('fntsmc_rbfnn', 0.62), ('pid', 0.64),
                                              ('se3', 0.67)])
def test_climb_and_yaw_at_full_throttle_keeps_tracking_yaw(controller, bound):
    """Issue 10, item 7. Yaw RMS over the first 2.5 s was 0.662 (fntsmc_rbfnn), 0.686 (pid),
    0.718 rad (se3) with the old mixer; with the collective giving up to 15 % of the rotor range
    for yaw (dynamics.YAW_MARGIN, PX4's), not below 1.5 weights (YAW_THRUST_FLOOR; 1.5 kg,
    thrust-to-weight 1.92) 0.584, 0.595, 0.624 rad (bounds about halfway). The mixer flags it
    (saturated), the thrust it gives stays within the bound, and the climb is still made."""
    from scipy.spatial.transform import Rotation
    from quad_fntsmc.core import dynamics
    sc = _climb_and_yaw()
    log = sim.run(sc, controller).log
    t = log['t']
    yaw = Rotation.from_quat(log['quaternion']).as_euler('ZYX')[:, 0]
    early = t < 2.5
    assert np.sqrt(np.mean((yaw[early] - 1.5) ** 2)) < bound
    assert log['saturated'][early].mean() > 0.1
    veh = sc.vehicle.as_array()
    w = np.empty(4)
    bound_n = dynamics.YAW_MARGIN * 4 * (sc.vehicle.rotor_thrust_max - sc.vehicle.rotor_thrust_min)
    given = []
    for k in np.flatnonzero(early):
        dynamics.mix(veh, float(log['thrust'][k]), np.ascontiguousarray(log['torque'][k]), w)
        top = np.linalg.inv(sc.vehicle.allocation())[:, 1:3] @ log['torque'][k, :2]
        shifted = min(log['thrust'][k], 4 * (sc.vehicle.rotor_thrust_max - top.max()))
        given.append(shifted - dynamics.achieved_wrench(veh, w)[0])
    assert max(given) <= bound_n + 1e-9 and max(given) > 0.5 * bound_n
    assert log['thrust'][early].max() > 0.85 * sc.vehicle.thrust_max
    assert log['position'][-1, 2] > 5.9
