"""Per-call costs that used to be timed unit tests (moved here: a timing assertion flakes on a
loaded machine; test_trajectory's failed once at load 12). Run: python benchmarks/bench_micro.py

Prints the best-of-5 cost of: one trajectory sample per trajectory kind (target < 500 us), the
per-message MAVLink frame helpers (target < 5 us each), and one position + attitude step of the
compiled FNTSMC halves called from Python (target < 20 us, two Python -> numba dispatches).
"""

import timeit

import numpy as np

from quad_fntsmc.core import fntsmc as F, layout as L, trajectory as tj
from quad_fntsmc.core.controllers import make_controller
from quad_fntsmc.mavlink import frames

TRAJECTORIES = [
    ('hover', {'position': [1.0, 2.0, 3.0], 'yaw': 0.3}),
    ('step', {'p_to': [1, -2, 3], 't_step': 1.0, 'smoothing': 2.0, 'yaw': -1}),
    ('circle', {'radius': 1.5, 'omega': -1.2, 'yaw_mode': 'tangent'}),
    ('helix', {}),
    ('figure8', {}),
]
FRAME_CALLS = ['frames.local_position_ned_to_enu(1.0, 2.0, 3.0, 4.0, 5.0, 6.0)',
               'frames.attitude_quaternion_to_enu_flu(0.9, 0.1, 0.2, 0.3, 0.1, 0.2, 0.3)',
               'frames.attitude_target_to_ned_frd(0.1, 0.2, 0.3, 0.9, 0.1, 0.2, 0.3)']


def best_us(fn, number):
    """Best of 5 repeats, microseconds per call."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def fntsmc_pair():
    """One position_step + attitude_step on the default fntsmc_rbfnn halves near hover."""
    c = make_controller('fntsmc_rbfnn')
    pp, pa = c.position.params, c.attitude.params
    pm, am = np.zeros(F.POSITION_MEM_SIZE), np.zeros(F.ATTITUDE_MEM_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[0:3] = (0.1, -0.1, 1.0)
    meas[9] = 1.0               # quaternion w
    meas[L.ADAPT] = 1.0
    ref = np.zeros(L.REF_SIZE)
    ref[2] = 1.0
    attsp, pinfo, out = np.zeros(L.ATTSP_SIZE), np.zeros(L.PINFO_SIZE), np.zeros(L.OUT_SIZE)

    def step():
        F.position_step(0.002, meas, ref, pp, pm, attsp, pinfo)
        F.attitude_step(0.002, meas, attsp, pa, am, out)
    step()
    return step


def main():
    rows = []
    for kind, params in TRAJECTORIES:
        traj = tj.make_trajectory(kind, **params)
        rows.append((f'trajectory {kind}.sample(t)', best_us(lambda: traj.sample(1.234), 200),
                     500.0))
    env = {'frames': frames}
    for stmt in FRAME_CALLS:
        name = stmt.split('(')[0]
        rows.append((name, min(timeit.repeat(stmt, globals=env, number=2000, repeat=5)) / 2000
                     * 1e6, 5.0))
    rows.append(('fntsmc position_step + attitude_step', best_us(fntsmc_pair(), 5000), 20.0))
    width = max(len(r[0]) for r in rows)
    print(f'{"call":<{width}}  best [us]  target [us]')
    for name, us, target in rows:
        print(f'{name:<{width}}  {us:9.2f}  {target:8.1f}  {"PASS" if us < target else "FAIL"}')


if __name__ == '__main__':
    main()
