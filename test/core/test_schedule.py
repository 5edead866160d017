"""Gains scheduled from the vehicle (core/schedule.py): the reference keeps its gains, a slow
actuator gets the phase margin back, and the 30 g micro with 72 ms rotors flies."""

import math
import warnings

import numpy as np
import pytest

from quad_fntsmc.core import fntsmc, schedule, sim
from quad_fntsmc.core.controllers import CONTROLLER_NAMES, make_controller
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.core.vehicle import VehicleParams, VehicleWarning
from quad_fntsmc.errors import ConfigError

MICRO = get_scenario('micro_figure8').vehicle


def slow(vehicle, tau):
    """``vehicle`` with both rotor time constants ``tau`` [s]."""
    return VehicleParams(**{**vehicle.to_mapping(), 'tau_up': tau, 'tau_down': tau})


@pytest.mark.parametrize('controller', CONTROLLER_NAMES)
@pytest.mark.parametrize('rate_hz', [250.0, 500.0, 1000.0])
def test_reference_vehicle_keeps_its_gains(controller, rate_hz):
    c = make_controller(controller, VehicleParams(), rate_hz=rate_hz)
    for half in (c.position, c.attitude):
        assert half.schedule['ratio'] == 1.0
        assert half.effective_gains is half.gains
    # the reference loop clears the margin with a few degrees to spare, not by a hair's breadth
    assert c.attitude.schedule['phase_margin_deg'] > 25.5


def test_phase_margin_matches_a_frequency_sweep():
    for ka, kd, kp in ((0.0, 46.4, 471.0), (0.3, 35.0, 350.0)):     # fntsmc, pid
        lag, delay = 0.072, 0.003
        pm, wc = schedule.phase_margin(ka, kd, kp, lag, delay)
        w = np.linspace(1.0, 200.0, 400001)
        s = 1j * w
        loop = (ka * s * s + kd * s + kp) / (s * s * (1 + s * lag)) * np.exp(-s * delay)
        i = np.argmin(np.abs(np.abs(loop) - 1.0))
        assert wc == pytest.approx(w[i], rel=1e-4)
        assert pm == pytest.approx(np.angle(loop[i]) + math.pi, abs=1e-4)
        # the unscheduled loops on the micro: little margin left (the D term of pid helps)
        assert math.degrees(pm) < (5.0 if ka == 0 else 15.0)


@pytest.mark.parametrize('tau', [0.005, 0.03, 0.072, 0.1])
def test_attitude_ratio_restores_the_margin(tau):
    c = make_controller('fntsmc_rbfnn', slow(MICRO, tau), rate_hz=500.0)
    info = c.attitude.schedule
    if info['ratio'] < 1.0:
        assert info['phase_margin_deg'] == pytest.approx(25.0, abs=0.01)
    else:
        assert info['phase_margin_deg'] >= 25.0
    # the position loop keeps the reference pair's spare over the 5x cascade rule (1.386x)
    spare = schedule.cascade_spare('fntsmc', c.position.gains, c.attitude.gains)
    assert spare == pytest.approx(1.386, abs=0.001)
    assert c.position.schedule['ratio'] == pytest.approx(min(1.0, spare * info['ratio']),
                                                         rel=0.05)
    fntsmc.check_cascade(c.position.effective_gains, c.attitude.effective_gains, ratio=4.9)
    # slower rotors, smaller ratio; the micro's 72 ms rotors leave about 0.42
    if tau == 0.072:
        assert 0.38 < info['ratio'] < 0.46


def test_scaled_gains_are_the_loop_slowed_in_time():
    c = make_controller('fntsmc_rbfnn', MICRO, rate_hz=500.0)
    r = c.attitude.schedule['ratio']
    _, kd0, kp0 = schedule.loop_gains('fntsmc', c.attitude.gains)
    _, kd, kp = schedule.loop_gains('fntsmc', c.attitude.effective_gains)
    np.testing.assert_allclose(kd, r * kd0)
    np.testing.assert_allclose(kp, r * r * kp0)
    cfg, eff = c.attitude.gains, c.attitude.effective_gains
    assert eff['command_filter']['omega_n'] == pytest.approx(r * cfg['command_filter']['omega_n'])
    np.testing.assert_allclose(eff['rbfnn']['gamma'], r * r * np.asarray(cfg['rbfnn']['gamma']))
    np.testing.assert_allclose(eff['rbfnn']['s_norm'], np.asarray(cfg['rbfnn']['s_norm']) / r)
    rho = np.asarray(cfg['fntsmc']['rho'])
    np.testing.assert_allclose(eff['fntsmc']['k2'],
                               np.asarray(cfg['fntsmc']['k2']) * r ** (2 - rho))
    np.testing.assert_allclose(eff['fntsmc']['alpha'], cfg['fntsmc']['alpha'])   # shape kept


def test_declared_inner_lag_sets_the_position_ratio():
    for lag, expect in ((0.01, 1.0), (0.045, 1.0), (0.09, 0.5), (0.15, 0.3)):
        c = make_controller('fntsmc_rbfnn', gains={'position': {'schedule': {'inner_lag_s': lag}}})
        assert c.position.schedule['ratio'] == pytest.approx(expect)


def test_schedule_off_uses_the_gains_as_written():
    off = {'position': {'schedule': {'enabled': 0}}, 'attitude': {'schedule': {'enabled': 0}}}
    c = make_controller('fntsmc_rbfnn', MICRO, gains=off)
    assert c.attitude.schedule['ratio'] == c.position.schedule['ratio'] == 1.0
    assert c.attitude.effective_gains is c.attitude.gains


@pytest.mark.parametrize('gains', [{'attitude': {'schedule': {'phase_margin_deg': 0.0}}},
                                   {'attitude': {'schedule': {'phase_margin_deg': 95.0}}},
                                   {'attitude': {'schedule': {'enabled': 2}}},
                                   {'position': {'schedule': {'inner_lag_s': -0.1}}}])
def test_bad_schedule_values_are_refused(gains):
    c = make_controller('fntsmc_rbfnn', MICRO)
    before = c.attitude.params.copy(), c.position.params.copy()
    with pytest.raises(ConfigError, match='schedule'):
        make_controller('fntsmc_rbfnn', MICRO, gains=gains)
    half = c.attitude if 'attitude' in gains else c.position
    with pytest.raises(ConfigError, match='schedule'):
        half.set_gains(gains[half.half])
    np.testing.assert_array_equal(c.attitude.params, before[0])
    np.testing.assert_array_equal(c.position.params, before[1])


@pytest.mark.parametrize('scenario', ['micro_circle', 'micro_figure8'])
def test_micro_with_72ms_rotors_flies_within_3cm(scenario):
    sc = get_scenario(scenario)
    assert sc.vehicle.tau_up == sc.vehicle.tau_down == 0.072
    assert sc.control_rate_hz == 500.0
    m = sim.run(sc, 'fntsmc_rbfnn', log=False).metrics
    assert not m['diverged']
    assert m['rmse_position_m'] < 0.03, m
    # and the schedule is what flies it: the reference's gains as written do not
    off = {'position': {'schedule': {'enabled': 0}}, 'attitude': {'schedule': {'enabled': 0}}}
    m_off = sim.run(sc.with_(vehicle=sc.vehicle, duration=10.0), 'fntsmc_rbfnn', gains=off,
                    log=False).metrics
    assert m_off['diverged'] or m_off['rmse_position_m'] > 0.3, m_off


def test_micro_given_only_mass_and_inertia_gets_its_own_drag():
    ref = VehicleParams()
    with pytest.warns(VehicleWarning, match='tau_up and tau_down not given for a 0.03 kg'):
        v = VehicleParams(mass=0.03, inertia=(1.43e-5, 1.43e-5, 2.86e-5))
    # rotor drag is proportional to thrust: the same deceleration per m/s as the reference's
    assert np.asarray(v.drag_force) / v.mass == pytest.approx(np.asarray(ref.drag_force) / ref.mass)
    assert max(v.drag_force) / v.mass < 1.0       # not the reference's 8 m/s^2 per m/s on 30 g
    assert v.rotor_inertia == pytest.approx(ref.rotor_inertia * 0.02)
    assert v.drag_torque[0] == pytest.approx(ref.drag_torque[0] * 0.02)
    # with the arm given as well, rotor inertia and rotational drag follow it (x mass x arm^2)
    with pytest.warns(VehicleWarning):
        w = VehicleParams(mass=0.03, inertia=(1.43e-5, 1.43e-5, 2.86e-5), arm_length=0.043)
    assert w.rotor_inertia == pytest.approx(ref.rotor_inertia * 0.02 * (0.043 / 0.25) ** 2)
    # given rotor time constants: no warning
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        VehicleParams(mass=0.03, inertia=(1.43e-5, 1.43e-5, 2.86e-5), arm_length=0.043,
                      k_f=2.3e-8, omega_max=2500.0, tau_up=0.072, tau_down=0.072)


def test_reference_defaults_are_unchanged():
    v = VehicleParams()
    assert (v.drag_force, v.drag_torque, v.rotor_inertia, v.tau_up, v.tau_down) == \
        ((0.25, 0.25, 0.30), (0.01, 0.01, 0.015), 3.0e-5, 0.0125, 0.025)


@pytest.mark.parametrize('kwargs,match', [
    ({'drag_force': (3.0, 3.0, 3.0)}, 'decelerates 2 m/s'),
    ({'k_f': 3.0e-6}, 'thrust-to-weight 0.987'),
])
def test_odd_vehicle_warns_but_is_accepted(kwargs, match):
    with pytest.warns(VehicleWarning, match=match):
        v = VehicleParams(**kwargs)
    assert getattr(v, next(iter(kwargs))) is not None


def test_with_given_rescales_what_was_left_at_the_default():
    ref = VehicleParams()
    v = ref.with_given({'mass': 0.75})
    assert v.drag_force == pytest.approx(tuple(d / 2 for d in ref.drag_force))
    assert v.rotor_inertia == pytest.approx(ref.rotor_inertia / 2)
    kept = ref.with_given({'mass': 0.75, 'drag_force': [0.1, 0.1, 0.1]})
    assert kept.drag_force == (0.1, 0.1, 0.1)
    assert kept.rotor_inertia == pytest.approx(ref.rotor_inertia / 2)
