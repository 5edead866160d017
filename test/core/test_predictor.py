"""core.predictor: exact kinematics over the dead time, and what it is for: a loop that a dead
time destabilises flies again on the predicted state."""

import collections
import math

import numpy as np
import pytest

from quad_fntsmc.core.autopilot import InnerLoopPlant
from quad_fntsmc.core.controllers import make_position_controller
from quad_fntsmc.core.predictor import StatePredictor
from quad_fntsmc.core.sim import Plant
from quad_fntsmc.core.trajectory import Circle
from quad_fntsmc.core.types import Reference, State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError


def test_constant_command_is_exact():
    pred = StatePredictor(lag_s=0.05)
    a = np.array([0.3, -0.2, 1.0])
    pred.record(-1.0, a)
    p0, v0 = np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, -0.4])
    p, v = pred.predict(0.0, p0, v0, 0.12)
    np.testing.assert_allclose(p, p0 + v0 * 0.12 + 0.5 * a * 0.12 ** 2, atol=1e-15)
    np.testing.assert_allclose(v, v0 + a * 0.12, atol=1e-15)


def test_a_command_acts_only_after_the_dead_time():
    pred = StatePredictor(lag_s=0.05)
    pred.record(0.0, [0.0, 0.0, 0.0])
    pred.record(0.02, [2.0, 0.0, 0.0])        # acts from 0.07
    pred.record(0.04, [0.0, 0.0, -1.0])       # acts from 0.09
    p, v = pred.predict(0.0, np.zeros(3), np.zeros(3), 0.1)
    # x: 2 m/s^2 over [0.07, 0.09], then coasting 0.01 s; z: -1 over [0.09, 0.1]
    assert v[0] == pytest.approx(0.04, abs=1e-15)
    assert p[0] == pytest.approx(0.5 * 2.0 * 0.02 ** 2 + 0.04 * 0.01, abs=1e-15)
    assert v[2] == pytest.approx(-0.01, abs=1e-15)
    assert p[2] == pytest.approx(-0.5 * 0.01 ** 2, abs=1e-15)


def test_horizon_is_clamped_and_bad_input_changes_nothing():
    pred = StatePredictor(lag_s=0.1, max_horizon_s=0.2)
    pred.record(0.0, [1.0, 0.0, 0.0])
    p, v = pred.predict(0.0, np.zeros(3), np.ones(3), 5.0)     # a stalled input: 0.2 s, not 5
    assert pred.horizon(0.0, 5.0) == 0.2 and pred.horizon(1.0, 0.5) == 1.0
    np.testing.assert_allclose(p, [0.2 + 0.5 * 0.1 ** 2, 0.2, 0.2], atol=1e-15)
    with pytest.raises(ValueError, match='non-finite'):
        pred.record(0.5, [math.nan, 0.0, 0.0])
    np.testing.assert_allclose(pred.predict(0.0, np.zeros(3), np.ones(3), 5.0)[0], p)
    pred.record(-3.0, [0.0, 0.0, 0.0])        # clock went back: the history starts over
    np.testing.assert_allclose(pred.predict(0.0, np.zeros(3), np.zeros(3), 0.2)[0], 0.0)
    for bad in (-0.1, math.nan, '0.1'):
        with pytest.raises(ConfigError, match='lag_s'):
            StatePredictor(lag_s=bad)


def _delayed_pd(predict, delay=0.1, kp=100.0, kd=20.0, T=6.0):
    """A double integrator under a PD loop at 100 Hz whose command acts ``delay`` [s] late;
    returns |position error| at the end, starting 1 m off."""
    pred = StatePredictor(lag_s=delay, max_horizon_s=1.0)
    p, v, dt, sub = np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.01, 10
    queue = collections.deque([np.zeros(3)] * int(round(delay / dt)))
    for k in range(int(T / dt)):
        t = k * dt
        pm, vm = pred.predict(t, p, v, t + delay) if predict else (p, v)
        u = -kp * pm - kd * vm
        pred.record(t, u)
        queue.append(u)
        a = queue.popleft()
        for _ in range(sub):
            p = p + v * (dt / sub) + 0.5 * a * (dt / sub) ** 2
            v = v + a * (dt / sub)
    return float(np.linalg.norm(p))


def test_prediction_restores_a_loop_the_dead_time_destabilises():
    """PD at 10 rad/s with 100 ms of dead time: diverges as it is; on the predicted state it
    converges as if there were no delay."""
    assert _delayed_pd(predict=False) > 10.0
    assert _delayed_pd(predict=True) < 1e-6


def _circle_over_inner_loop(predict_lag, delay_s=0.04, gamma=20.0, T=12.0):
    """The fntsmc_rbfnn position loop at 50 Hz over the sim's autopilot-like inner loop, each
    setpoint applied ``delay_s`` late: RMSE [m] on the 2 m/s circle after 4 s (the node's
    prediction as position_controller_node does it: state and reference at the effect time)."""
    v = VehicleParams()
    plant = Plant(v, None, None, 0, 1000.0, None)
    inner = InnerLoopPlant(plant, v)
    ctrl = make_position_controller('fntsmc_rbfnn', v, None, 50.0)
    ctrl.set_gains({'rbfnn': {'gamma': [gamma] * 3}})
    traj = Circle(center=(0.0, 0.0, 1.0), radius=1.5, omega=2.0 / 1.5, ramp=2.0)
    pred = StatePredictor(predict_lag)
    dt, phys = 0.02, 0.002
    lag_steps = int(round(delay_s / phys))
    queue, sp, errs = collections.deque(), None, []
    for k in range(int(T / dt)):
        t = k * dt
        st, ref = plant.measure(), Reference.from_array(traj.sample(t))
        if predict_lag:
            p, vel = pred.predict(t, st.position, st.velocity, t + predict_lag)
            st = State(p, vel, st.quaternion, st.angular_velocity)
            ref = ref.advanced(predict_lag)
        new, info = ctrl.update(t, st, ref)
        pred.record(t, info.u_p + info.fhat)
        queue.extend([new] + [None] * (int(dt / phys) - 1))
        for _ in range(int(dt / phys)):
            item = queue.popleft() if len(queue) > lag_steps else None
            sp = item if item is not None else sp
            if sp is not None:
                inner.step('attitude', sp, phys)
        if t > 4.0:
            errs.append(np.linalg.norm(plant.state.position - traj.sample(t + dt)[0:3]))
    return math.sqrt(float(np.mean(np.square(errs))))


def test_prediction_keeps_the_adaptive_position_loop_stable_under_delay():
    """40 ms between setpoint and autopilot, default learning rate: the plain loop oscillates
    (decimetres); predicting over the 40 ms keeps it at centimetres (measured 65 cm vs 1.8 cm)."""
    plain = _circle_over_inner_loop(predict_lag=0.0)
    predicted = _circle_over_inner_loop(predict_lag=0.04)
    assert plain > 0.2, plain
    assert predicted < 0.03, predicted
