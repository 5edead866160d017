"""Our controllers on a simulator nobody here wrote: RotorPy's Crazyflie (30 g, 72 ms rotors).

    pip install rotorpy            # or: pip install -e .[benchmark]
    python benchmarks/bench_rotorpy.py [--speed 1.9] [--duration 12] [--rate 500]

RotorPy (``rotorpy.vehicles.multirotor.Multirotor``, its ``crazyflie_params``: rotor drag,
induced inflow, first-order motors with ``tau_m`` 72 ms) flies a 1 m circle at ``--speed`` m/s,
1 m up, from hover at its start with the speed ramped in over 1 s. Each of our controllers
(``make_controller``, the nominal vehicle from RotorPy's parameters, defaults as shipped)
commands collective thrust and body moments (RotorPy's ``cmd_ctbm``) every control period;
RotorPy integrates between. Each controller flies twice: with the gains scheduled from the
vehicle (the default, docs/scheduling.md) and with ``schedule.enabled: 0`` (the reference's
gains as written, what issue 12 flew). RotorPy's own SE3 controller, with its gains for this
vehicle, flies the same circle through ``cmd_motor_speeds`` for comparison.

Prints one row per run: RMSE and max position error after the first 2 s [cm], and whether the
vehicle fell (an error above 3 m or the ground). About 30 s of wall time per run.
"""

import argparse
import math
import sys
import time
import warnings

import numpy as np

from quad_fntsmc.core.controllers import CONTROLLER_NAMES, make_controller
from quad_fntsmc.core.trajectory import make_trajectory
from quad_fntsmc.core.types import Reference, State
from quad_fntsmc.core.vehicle import VehicleParams

SETTLE_S = 2.0
"""[s] figures skip the start (the ramp and the first turn)."""
FELL_M = 3.0
"""[m] an error above this, or the vehicle at the ground, ends the run as fallen."""


def _rotorpy():
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        sys.exit('bench_rotorpy needs RotorPy: pip install rotorpy (or the [benchmark] extra)')
    return Multirotor, quad_params, SE3Control


def nominal_vehicle(qp):
    """Our VehicleParams from RotorPy's parameters (Izz 2.86e-5: RotorPy's 2.89e-5 breaks the
    triangle inequality of a rigid body, Ixx + Iyy >= Izz)."""
    return VehicleParams(mass=qp['mass'], inertia=(qp['Ixx'], qp['Iyy'], 2.86e-5),
                         arm_length=float(np.linalg.norm(qp['rotor_pos']['r1'])),
                         k_f=qp['k_eta'], c_m=qp['k_m'] / qp['k_eta'],
                         omega_max=qp['rotor_speed_max'], tau_up=qp['tau_m'],
                         tau_down=qp['tau_m'])


def fly(controller, speed, duration, rate_hz, scheduled=True):
    """One run; returns (rmse [m], max error [m], fell, wall time [s])."""
    Multirotor, quad_params, SE3Control = _rotorpy()
    qp = dict(quad_params)
    traj = make_trajectory('circle', center=(0.0, 0.0, 1.0), radius=1.0, omega=speed, ramp=1.0)
    hover = math.sqrt(qp['mass'] * 9.81 / 4.0 / qp['k_eta'])
    state = {'x': np.array([1.0, 0.0, 1.0]), 'v': np.zeros(3), 'q': np.array([0, 0, 0, 1.0]),
             'w': np.zeros(3), 'wind': np.zeros(3), 'rotor_speeds': np.full(4, hover)}
    if controller == 'rotorpy_se3':
        quad = Multirotor(qp, initial_state=state, control_abstraction='cmd_motor_speeds')
        ctrl = SE3Control(qp)
    else:
        quad = Multirotor(qp, initial_state=state, control_abstraction='cmd_ctbm')
        off = {} if scheduled else {h: {'schedule': {'enabled': 0}}
                                    for h in ('position', 'attitude')}
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            ctrl = make_controller(controller, nominal_vehicle(qp), off, rate_hz=rate_hz)
    dt = 1.0 / rate_hz
    errs, fell = [], False
    t0 = time.perf_counter()
    for k in range(int(round(duration / dt))):
        t = k * dt
        r = traj.sample(t)
        if controller == 'rotorpy_se3':
            flat = {'x': r[0:3], 'x_dot': r[3:6], 'x_ddot': r[6:9], 'x_dddot': r[9:12],
                    'x_ddddot': r[12:15], 'yaw': r[15], 'yaw_dot': r[16], 'yaw_ddot': r[17]}
            cmd = ctrl.update(t, state, flat)
        else:
            c = ctrl.update(t, State(state['x'], state['v'], state['q'], state['w']),
                            Reference.from_array(r))
            cmd = {'cmd_thrust': c.thrust, 'cmd_moment': c.torque}
        state = quad.step(state, cmd, dt)
        e = float(np.linalg.norm(state['x'] - traj.sample(t + dt)[:3]))
        if not math.isfinite(e) or e > FELL_M or state['x'][2] < 0.01:
            fell = True
            break
        if t >= SETTLE_S:
            errs.append(e)
    wall = time.perf_counter() - t0
    if fell or not errs:
        return math.inf, math.inf, True, wall
    e = np.asarray(errs)
    return float(np.sqrt(np.mean(e * e))), float(e.max()), False, wall


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--speed', type=float, default=1.9, help='circle speed [m/s] (radius 1 m)')
    p.add_argument('--duration', type=float, default=12.0, help='flight time [s]')
    p.add_argument('--rate', type=float, default=500.0, help='control rate [Hz]')
    p.add_argument('--controllers', default=','.join(CONTROLLER_NAMES) + ',rotorpy_se3')
    a = p.parse_args(argv)
    print(f'RotorPy crazyflie_params, 1 m circle at {a.speed:g} m/s, {a.rate:g} Hz, '
          f'{a.duration:g} s, figures after {SETTLE_S:g} s\n')
    print('| controller | gains | RMSE [cm] | max [cm] | fell | wall [s] |')
    print('|---|---|---:|---:|---|---:|')
    for name in a.controllers.split(','):
        for scheduled in ((True,) if name == 'rotorpy_se3' else (True, False)):
            rmse, emax, fell, wall = fly(name, a.speed, a.duration, a.rate, scheduled)
            gains = "RotorPy's" if name == 'rotorpy_se3' else (
                'scheduled' if scheduled else 'as written')
            fig = ('-', '-') if fell else (f'{100 * rmse:.2f}', f'{100 * emax:.2f}')
            print(f'| {name} | {gains} | {fig[0]} | {fig[1]} | {"yes" if fell else "no"} | '
                  f'{wall:.0f} |', flush=True)


if __name__ == '__main__':
    main()
