"""Closed-loop behaviour of the simulator and every controller (numbers, not smoke)."""

import math

import numpy as np
import pytest

from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import CONTROLLER_NAMES, make_controller
from quad_fntsmc.core.disturbance import Disturbance
from quad_fntsmc.core.scenarios import SCENARIO_NAMES, VEHICLE_CLASSES, get_scenario
from quad_fntsmc.core.types import Reference, State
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


def test_rates_must_divide():
    sc = get_scenario('hover').with_(control_rate_hz=300.0)
    with pytest.raises(ConfigError, match='whole number'):
        sim.run(sc, 'pid', log=False)


def test_unknown_names_are_refused():
    with pytest.raises(ConfigError, match='unknown scenario'):
        get_scenario('helixx')
    with pytest.raises(ConfigError, match='unknown controller'):
        make_controller('lqr')
