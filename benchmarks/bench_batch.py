#!/usr/bin/env python3
"""Throughput of the batched simulator: vehicle-steps per second at N = 1, 100, 1000.

Not a test: prints a table. Each vehicle flies ``figure8_wind`` (1.95 kg true vehicle, 1.5 kg
controller model, 3 m/s wind with Dryden-like gusts) for 20 s: 1 kHz RK4 physics, controller
``fntsmc_rbfnn`` at 500 Hz (both halves), every vehicle with its own sampled mass, inertia, wind
and seeds (``evaluation.montecarlo.sample_runs``). One ``sim.simulate_batch`` call per N (numba
``prange`` over vehicles, all cores); the first call's compilation is excluded (warm-up).
A vehicle-step = one physics step of one vehicle with the controller in the loop (diverged
vehicles stop early, so steps are counted from each run's simulated time).

Target (issue 4): >= 1,000,000 vehicle-steps/s at N = 1000 (1000 runs of 20 s in <= 20 s).

``--breakdown`` adds where the time goes at N = 200: each controller, no wind/gusts, one thread.

Usage: ``python benchmarks/bench_batch.py [--sizes 1,100,1000] [--duration 20] [--breakdown]``.
"""

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numba  # noqa: E402

from quad_fntsmc.core.disturbance import Disturbance  # noqa: E402
from quad_fntsmc.core.scenarios import get_scenario  # noqa: E402
from quad_fntsmc.evaluation import montecarlo as mc  # noqa: E402

TARGET = 1e6
SCENARIO = 'figure8_wind'


def measure(n, controller='fntsmc_rbfnn', duration=20.0, wind=True, repeat=1):
    """Best-of-``repeat`` (vehicle-steps/s, wall [s], steps) for n vehicles in one batch call."""
    sc = get_scenario(SCENARIO)
    sc = sc.with_(duration=duration, metric_start=min(sc.metric_start, 0.5 * duration))
    s = mc.sample_runs(sc, n, seed=1)
    dists = s.disturbances if wind else [Disturbance()] * n
    if not wind:
        sc = replace(sc, disturbance=Disturbance())
    best = None
    for _ in range(repeat):
        metrics, wall = mc.fly_batch(sc, controller, s.vehicles, dists, list(s.noise_seed),
                                     chunk=n)
        steps = mc.vehicle_steps(metrics, sc.physics_rate_hz)
        if best is None or steps / wall > best[0]:
            best = (steps / wall, wall, steps)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--sizes', default='1,100,1000')
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--controller', default='fntsmc_rbfnn')
    ap.add_argument('--breakdown', action='store_true')
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    measure(2, args.controller, 1.0)
    print(f'warm-up (numba compile or cache load): {time.perf_counter() - t0:.1f} s')
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'{SCENARIO}, {args.duration:g} s flights, 1 kHz physics, {args.controller} at 500 '
          f'Hz; {numba.get_num_threads()} numba threads, {os.cpu_count()} CPUs, load average '
          f'{load:.2f} (other jobs on the machine make these figures pessimistic)')
    print(f'{"N":>6s} {"wall [s]":>9s} {"vehicle-steps/s":>16s} {"x real time":>12s}')
    rows = {}
    for n in [int(x) for x in args.sizes.split(',')]:
        rate, wall, steps = measure(n, args.controller, args.duration, repeat=3 if n == 1 else 1)
        rows[n] = rate
        print(f'{n:6d} {wall:9.2f} {rate:16,.0f} {rate / 1000.0:12.0f}')
    if 1000 in rows:
        ok = rows[1000] >= TARGET
        print(f'target >= {TARGET:,.0f} vehicle-steps/s at N = 1000: '
              f'{"met" if ok else "NOT met"} ({rows[1000] / TARGET:.0%} of target; 1000 runs of '
              f'20 s take {1000 * 20000 / rows[1000]:.1f} s)')
    if args.breakdown:
        n = 200
        print(f'\nbreakdown at N = {n} ({args.duration:g} s flights):')
        for c in ('fntsmc_rbfnn', 'fntsmc', 'pid', 'se3'):
            print(f'  {c:14s} wind+gusts   {measure(n, c, args.duration)[0]:12,.0f} steps/s')
        print(f'  {"fntsmc_rbfnn":14s} no wind      '
              f'{measure(n, "fntsmc_rbfnn", args.duration, wind=False)[0]:12,.0f} steps/s')
        threads = numba.get_num_threads()
        numba.set_num_threads(1)
        print(f'  {"fntsmc_rbfnn":14s} 1 thread     '
              f'{measure(n, "fntsmc_rbfnn", args.duration)[0]:12,.0f} steps/s')
        numba.set_num_threads(threads)
    return 0


if __name__ == '__main__':
    sys.exit(main())
