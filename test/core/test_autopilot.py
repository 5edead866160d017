"""Autopilot-like inner loop of the simulator (core/autopilot.py): numbers, schedule, lockstep."""

import math

import numpy as np
import pytest

from quad_fntsmc.core import autopilot as A
from quad_fntsmc.core import layout as L
from quad_fntsmc.core import sim
from quad_fntsmc.core.mathutil import euler_to_quat, quat_to_euler
from quad_fntsmc.core.types import AttitudeSetpoint, Command
from quad_fntsmc.errors import ConfigError
from rigid_body import gain_defaults  # test/core helper

DT = 0.002                                   # step duration: a 500 Hz controller node
PID = gain_defaults('pid')['attitude']
KP_ROLL = PID['attitude']['kp_roll']         # 10 1/s: attitude time constant 0.1 s
KP_RATE = PID['rate']['kp_rp']               # 35 1/s: rate-loop time constant ~ 29 ms


def _loop(**kw):
    plant = sim.Plant(noise=kw.pop('noise', None), seed=kw.pop('seed', 0))
    return A.InnerLoopPlant(plant, **kw)


def _hover(ip):
    return AttitudeSetpoint(ip.plant.vehicle.hover_thrust)


def _quat(roll=0.0, pitch=0.0, yaw=0.0):
    q = np.zeros(4)
    euler_to_quat(roll, pitch, yaw, q)
    return q


def _roll_response(lag_s, settle=0.5, t_end=0.8):
    """Hover level for ``settle`` s, then a 0.2 rad roll step; (t after the step, roll)."""
    ip = _loop(input_lag_s=lag_s)
    for _ in range(round(settle / DT)):
        ip.step('attitude', _hover(ip), DT)
    sp = AttitudeSetpoint(ip.plant.vehicle.hover_thrust, _quat(0.2))
    e = np.zeros(3)
    roll = []
    for _ in range(round(t_end / DT)):
        ip.step('attitude', sp, DT)
        quat_to_euler(ip.x[L.Q], e)
        roll.append(e[0])
    return (np.arange(len(roll)) + 1) * DT, np.array(roll)


def _first(t, mask):
    assert mask.any()
    return float(t[np.argmax(mask)])


def test_hover_holds_altitude_and_level():
    ip = _loop()
    for _ in range(round(5.0 / DT)):
        ip.step('attitude', _hover(ip), DT)
        assert abs(ip.x[2]) < 0.01
    assert ip.t == pytest.approx(5.0, abs=1e-12)
    e = np.zeros(3)
    quat_to_euler(ip.x[L.Q], e)
    assert np.all(np.abs(e) < 1e-9)
    assert np.linalg.norm(ip.x[L.P]) < 0.01


def test_roll_step_attitude_level_time_constant_and_overshoot():
    """PX4 P attitude: roll_dot = kp (roll_d - roll) with a perfect rate loop, so 63 % at
    1/kp = 0.1 s and 90 % at ln(10)/kp = 0.23 s; the rate loop (kp_rp 35 1/s) and the rotors add
    at most ~2/kp_rp. Measured: 63 % at 0.108 s, 90 % at 0.162 s (the rate integrator speeds the
    tail), overshoot 0 %."""
    t, roll = _roll_response(0.0)
    t63 = _first(t, roll >= 0.632 * 0.2)
    t90 = _first(t, roll >= 0.9 * 0.2)
    assert 0.8 / KP_ROLL <= t63 <= 1.0 / KP_ROLL + 2.0 / KP_RATE
    assert t90 <= math.log(10.0) / KP_ROLL + 2.0 / KP_RATE
    assert roll.max() <= 1.10 * 0.2
    assert abs(roll[-1] - 0.2) < 0.002


def test_input_lag_delays_the_response_by_its_time_constant():
    """A 0.15 s first-order input lag moves the 63 % point later by ~0.15 s (measured 0.146 s;
    two first-order lags in series add their delays to first order)."""
    t, fast = _roll_response(0.0)
    _, slow = _roll_response(0.15)
    delay = _first(t, slow >= 0.632 * 0.2) - _first(t, fast >= 0.632 * 0.2)
    assert delay == pytest.approx(0.15, rel=0.30)
    assert slow.max() <= 1.10 * 0.2


def test_rates_level_tracks_a_roll_rate_command():
    """1 rad/s roll-rate command at hover thrust: within 5 % after 0.2 s (measured 3.3 %), no
    cross-axis rate; the quaternion of the setpoint is ignored."""
    ip = _loop()
    sp = AttitudeSetpoint(ip.plant.vehicle.hover_thrust, _quat(yaw=2.0), body_rate=(1.0, 0, 0))
    w = []
    for _ in range(round(0.5 / DT)):
        ip.step('rates', sp, DT)
        w.append(ip.x[L.W].copy())
    w = np.array(w)
    t = (np.arange(len(w)) + 1) * DT
    late = t >= 0.2
    assert np.all(np.abs(w[late, 0] - 1.0) <= 0.05)
    assert np.all(np.abs(w[:, 1:]) < 1e-9)


@pytest.mark.parametrize('rate_hz, step_s', [(400.0, 0.002), (400.0, 0.001), (250.0, 0.002),
                                             (300.0, 0.004), (1000.0, 0.002)])
def test_inner_loop_ticks_at_its_rate(rate_hz, step_s):
    """Over 1 s of 1 kHz physics the inner loop ticks exactly rate_hz times, whatever the step
    duration; the plant bookkeeping is the one of Plant.step."""
    ip = _loop(rate_hz=rate_hz)
    n = round(1.0 / step_s)
    for _ in range(n):
        ip.step('attitude', _hover(ip), step_s)
    assert ip.ticks == round(rate_hz)
    assert ip.steps == n and ip.plant.physics_steps == 1000 and ip.t == pytest.approx(1.0)


def test_tick_schedule_is_2_or_3_physics_steps_at_400_hz():
    """Stepping one physics step (1 ms) at a time shows where the ticks fall: ceil(2.5 k)."""
    ip = _loop()
    ticks = []
    for i in range(40):
        before = ip.ticks
        ip.step('attitude', _hover(ip), 0.001)
        if ip.ticks > before:
            ticks.append(i)
    assert ticks[:6] == [0, 3, 5, 8, 10, 13]
    assert set(np.diff(ticks)) == {2, 3} and len(ticks) == 16


def test_step_advances_like_plant_step_noise_index_included():
    """Physics steps, t, steps and the measurement noise index advance as one Plant.step call."""
    noise = sim.SensorNoise(position=0.01)
    ip = _loop(noise=noise, seed=3)
    ref = sim.Plant(noise=noise, seed=3)
    for k in range(7):
        dur = (0.002, 0.003, 0.001)[k % 3]
        ip.step('attitude', _hover(ip), dur)
        ref.step(ref.vehicle.hover_thrust, np.zeros(3), dur)
        assert (ip.steps, ip.plant.physics_steps, ip.t) == (ref.steps, ref.physics_steps, ref.t)
        d_ip = ip.measure_array()[L.P] - ip.x[L.P]
        d_ref = ref.measure_array()[L.P] - ref.x[L.P]
        np.testing.assert_array_equal(d_ip, d_ref)


def test_wrench_level_is_plant_step():
    ip = _loop()
    ref = sim.Plant()
    cmd = Command(ip.plant.vehicle.hover_thrust * 1.1, np.array([0.01, -0.02, 0.003]), True)
    for _ in range(50):
        sat = ip.step('wrench', cmd, DT)
        assert sat == ref.step(cmd.thrust, cmd.torque, DT)
    np.testing.assert_array_equal(ip.x, ref.x)
    assert ip.ticks == 0


def _mixed_flight(ip):
    xs = []
    for k in range(300):
        rpy = (0.1 * math.sin(0.05 * k), -0.05, 0.3)
        sp = AttitudeSetpoint(ip.plant.vehicle.hover_thrust * 1.02, _quat(*rpy),
                              body_rate=(0.0, 0.1, 0.0))
        ip.step('attitude' if k < 200 else 'rates', sp, DT)
        xs.append(ip.x.copy())
    return np.array(xs)


def test_deterministic():
    a = _mixed_flight(_loop(input_lag_s=0.05, noise=sim.SensorNoise(0.01), seed=1))
    b = _mixed_flight(_loop(input_lag_s=0.05, noise=sim.SensorNoise(0.01), seed=1))
    assert np.array_equal(a, b)
    ip = _loop(input_lag_s=0.05)
    first = _mixed_flight(ip)
    ip.reset()
    assert ip.ticks == 0 and ip.steps == 0 and ip.t == 0.0
    assert np.array_equal(_mixed_flight(ip), first)


@pytest.mark.parametrize('level, field', [('attitude', 'thrust'), ('attitude', 'quaternion'),
                                          ('rates', 'body_rate'), ('attitude', 'zero_q')])
def test_nan_setpoint_raises_and_changes_nothing(level, field):
    """A bad setpoint raises ConfigError; the plant and the inner loop are exactly as before
    (the next steps equal those of a twin that never saw it)."""
    ip, twin = _loop(input_lag_s=0.05), _loop(input_lag_s=0.05)
    sp = AttitudeSetpoint(ip.plant.vehicle.hover_thrust, _quat(0.1), body_rate=(0.2, 0.0, 0.0))
    for _ in range(11):
        ip.step(level, sp, DT)
        twin.step(level, sp, DT)
    bad = {'thrust': AttitudeSetpoint(math.nan, sp.quaternion),
           'quaternion': AttitudeSetpoint(sp.thrust, (0.0, math.inf, 0.0, 1.0)),
           'body_rate': AttitudeSetpoint(sp.thrust, body_rate=(math.nan, 0.0, 0.0)),
           'zero_q': AttitudeSetpoint(sp.thrust, (0.0, 0.0, 0.0, 0.0))}[field]
    x0, t0, steps0, ticks0 = ip.x.copy(), ip.t, ip.steps, ip.ticks
    with pytest.raises(ConfigError, match='must be finite'):
        ip.step(level, bad, DT)
    assert np.array_equal(ip.x, x0) and (ip.t, ip.steps, ip.ticks) == (t0, steps0, ticks0)
    for _ in range(20):
        ip.step(level, sp, DT)
        twin.step(level, sp, DT)
    np.testing.assert_array_equal(ip.x, twin.x)


def test_rates_level_ignores_a_nan_quaternion():
    ip = _loop()
    sp = AttitudeSetpoint(ip.plant.vehicle.hover_thrust, (math.nan, 0.0, 0.0, 1.0))
    ip.step('rates', sp, DT)
    assert np.all(np.isfinite(ip.x))


def test_bad_arguments():
    plant = sim.Plant()
    with pytest.raises(ConfigError, match='rate_hz'):
        A.InnerLoopPlant(plant, rate_hz=2000.0)
    with pytest.raises(ConfigError, match='input_lag_s'):
        A.InnerLoopPlant(plant, input_lag_s=-0.1)
    with pytest.raises(ConfigError, match='plant must be'):
        A.InnerLoopPlant(object())
    with pytest.raises(ConfigError, match='rate.kp_rp'):
        A.InnerLoopPlant(plant, gains={'rate': {'kp_rp': -1.0}})
    ip = A.InnerLoopPlant(plant)
    with pytest.raises(ConfigError, match='level'):
        ip.step('torque', _hover(ip), DT)
    with pytest.raises(ConfigError, match='duration_s'):
        ip.step('attitude', _hover(ip), math.nan)
    assert A.LEVELS == ('wrench', 'attitude', 'rates')


def test_gains_override_changes_the_attitude_time_constant():
    """kp_roll 5 instead of 10: the 63 % point moves from ~0.1 s to ~0.2 s."""
    ip = _loop(gains={'attitude': {'kp_roll': 5.0}})
    sp = AttitudeSetpoint(ip.plant.vehicle.hover_thrust, _quat(0.2))
    e = np.zeros(3)
    roll = []
    for _ in range(300):
        ip.step('attitude', sp, DT)
        quat_to_euler(ip.x[L.Q], e)
        roll.append(e[0])
    t63 = _first((np.arange(300) + 1) * DT, np.array(roll) >= 0.632 * 0.2)
    assert 0.8 / 5.0 <= t63 <= 1.0 / 5.0 + 2.0 / KP_RATE
