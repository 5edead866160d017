"""Core speed figures (not a test): median microseconds per controller update and the
single-vehicle simulator's real-time factor. Run: python benchmarks/bench_core.py

Targets (issue 2, this 2-core machine): fntsmc_rbfnn update <= 50 us median through the Python
API; one vehicle with 1 kHz RK4 physics and 500 Hz control >= 20x real time.
"""

import statistics
import time

import numpy as np

from quad_fntsmc.core import Reference, State, make_controller
from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import CONTROLLER_NAMES
from quad_fntsmc.core.scenarios import get_scenario


def bench_update(name, n=20000):
    """Median and p99 microseconds of ``ctrl.update`` (Python API, inputs built once per call)."""
    ctrl = make_controller(name)
    rng = np.random.default_rng(0)
    states = [State(position=rng.normal(0, 0.1, 3), velocity=rng.normal(0, 0.1, 3),
                    angular_velocity=rng.normal(0, 0.1, 3)) for _ in range(64)]
    ref = Reference(position=(0.0, 0.0, 1.0))
    for k in range(200):
        ctrl.update(k * 0.002, states[k % 64], ref)
    times = []
    for k in range(n):
        st = states[k % 64]
        t0 = time.perf_counter_ns()
        ctrl.update(0.4 + k * 0.002, st, ref)
        times.append(time.perf_counter_ns() - t0)
    times.sort()
    return statistics.median(times) / 1e3, times[int(0.99 * n)] / 1e3


def bench_rtf(scenario='helix_disturbed', controller='fntsmc_rbfnn', repeats=5):
    """Best-of real-time factor of one 1 kHz physics / 500 Hz control flight (no logging)."""
    sc = get_scenario(scenario)
    sim.run(sc, controller, log=False)
    best = min(sim.run(sc, controller, log=False).metrics['wall_time_s'] for _ in range(repeats))
    return sc.duration / best


def main():
    """Print the figures as a markdown table."""
    print('| controller | update median [us] | update p99 [us] | sim real-time factor |')
    print('|---|---|---|---|')
    for name in CONTROLLER_NAMES:
        med, p99 = bench_update(name)
        print(f'| {name} | {med:.1f} | {p99:.1f} | {bench_rtf(controller=name):.0f}x |')
    print('\n(helix_disturbed, 30 s: 1 kHz RK4 physics, 500 Hz position and attitude control)')


if __name__ == '__main__':
    main()
