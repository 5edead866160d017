#!/usr/bin/env python3
"""Cost of one controller step through the public API, side by side with RotorPy's SE3Control.

Not a test: prints a markdown table. For each controller name it times
``make_controller(name, vehicle).update(t, State(...), Reference(...))`` with the State and the
Reference built in the call, as a caller does (``State(x, v, q, w)`` from the arrays of a state
dict, ``Reference.from_array`` of a trajectory sample), and ``update`` on State / Reference
objects built beforehand, so that the construction cost shows. When RotorPy is importable,
``rotorpy.controllers.quadrotor_control.SE3Control.update(t, state, flat_output)`` (its
Crazyflie parameters, the flat-output dict built in the call from the same sample) runs in the
same loop, interleaved with ours by blocks of BLOCK calls, so both see the same load; our
controllers then use the same vehicle (``bench_rotorpy.nominal_vehicle``). Without RotorPy our
figures are printed alone (install it with ``pip install rotorpy`` or the ``benchmark`` extra:
``pip install -e .[benchmark]``).

Each figure is the median and the 90th percentile [us] over ``--calls`` timed calls
(``time.perf_counter_ns`` around each call, after a warm-up); the inputs cycle through 64
states near a 1 m circle and 64 samples of it. ``ratio`` = our median (built per call) / RotorPy's
median. Target (issue 11, item 4): ratio <= 0.15.

Usage: ``python benchmarks/bench_api.py [--calls 10000] [--controllers fntsmc_rbfnn,se3]``.
"""

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quad_fntsmc.core import Reference, State, make_controller  # noqa: E402
from quad_fntsmc.core.controllers import CONTROLLER_NAMES  # noqa: E402
from quad_fntsmc.core.trajectory import make_trajectory  # noqa: E402
from quad_fntsmc.core.vehicle import VehicleParams  # noqa: E402

RATE_HZ = 500.0
"""Control rate [Hz]: t advances by 1 / RATE_HZ per call."""
N_INPUTS = 64
"""Distinct states and reference samples the calls cycle through."""
WARMUP = 500
"""Untimed calls of each function before timing."""
BLOCK = 10
"""Calls of one function in a row: the functions take turns by blocks (order rotated every block),
so all see the same machine load while each runs warm, as in a control loop (one call right
after a RotorPy call would pay for the caches RotorPy evicted)."""
TARGET = 0.15
"""Issue 11, item 4: our median (built per call) / RotorPy's median."""


def _rotorpy():
    """(SE3Control, quad_params) or None when RotorPy does not import."""
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.vehicles.crazyflie_params import quad_params
    except ImportError:
        return None
    return SE3Control, quad_params


def _inputs(seed=0):
    """N_INPUTS state dicts (x [m], v [m/s], q (x, y, z, w), w [rad/s]) near a 1 m circle and
    N_INPUTS kernel reference arrays (trajectory samples, layout.REF_SIZE)."""
    rng = np.random.default_rng(seed)
    traj = make_trajectory('circle', center=(0.0, 0.0, 1.0), radius=1.0, omega=1.9, ramp=1.0)
    refs = [traj.sample(2.0 + k / RATE_HZ) for k in range(N_INPUTS)]
    states = []
    for r in refs:
        q = np.array([*rng.normal(0.0, 0.05, 3), 1.0])
        states.append({'x': r[0:3] + rng.normal(0.0, 0.02, 3),
                       'v': r[3:6] + rng.normal(0.0, 0.05, 3),
                       'q': q / np.linalg.norm(q), 'w': rng.normal(0.0, 0.2, 3)})
    return states, refs


def _stats(ns):
    """(median, p90) [us] of a list of durations [ns]."""
    a = np.asarray(ns, dtype=np.float64) / 1e3
    return float(np.median(a)), float(np.percentile(a, 90))


def bench(name, vehicle, calls, rotorpy=None):
    """Timings of one controller: {'built': (median, p90), 'prebuilt': ..., 'rotorpy': ...} [us]
    ('rotorpy' only when ``rotorpy`` = (SE3Control, quad_params) is given)."""
    states, refs = _inputs()
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')     # the Crazyflie's odd inertia (see nominal_vehicle)
        mine = make_controller(name, vehicle, rate_hz=RATE_HZ)
        mine_pre = make_controller(name, vehicle, rate_hz=RATE_HZ)
    pre = [(State(s['x'], s['v'], s['q'], s['w']), Reference.from_array(r))
           for s, r in zip(states, refs)]
    theirs = rotorpy[0](dict(rotorpy[1])) if rotorpy is not None else None
    flat_keys = ('x', 'x_dot', 'x_ddot', 'x_dddot', 'x_ddddot')

    def ours_built(k):
        s, r = states[k % N_INPUTS], refs[k % N_INPUTS]
        return mine.update(k / RATE_HZ, State(s['x'], s['v'], s['q'], s['w']),
                           Reference.from_array(r))

    def ours_prebuilt(k):
        st, rf = pre[k % N_INPUTS]
        return mine_pre.update(k / RATE_HZ, st, rf)

    def rotorpy_se3(k):
        s, r = states[k % N_INPUTS], refs[k % N_INPUTS]
        flat = {key: r[3 * i:3 * i + 3] for i, key in enumerate(flat_keys)}
        flat['yaw'], flat['yaw_dot'], flat['yaw_ddot'] = r[15], r[16], r[17]
        return theirs.update(k / RATE_HZ, s, flat)

    funcs = {'built': ours_built, 'prebuilt': ours_prebuilt}
    if theirs is not None:
        funcs['rotorpy'] = rotorpy_se3
    for k in range(WARMUP):
        for f in funcs.values():
            f(k)
    times = {key: [] for key in funcs}
    clock = time.perf_counter_ns
    items = list(funcs.items())
    for b, k0 in enumerate(range(WARMUP, WARMUP + calls, BLOCK)):
        for key, f in items[b % len(items):] + items[:b % len(items)]:
            out = times[key]
            for k in range(k0, k0 + BLOCK):
                t0 = clock()
                f(k)
                out.append(clock() - t0)
    return {key: _stats(v) for key, v in times.items()}


def main(argv=None):
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--calls', type=int, default=10000, help='timed calls per function')
    ap.add_argument('--controllers', default=','.join(CONTROLLER_NAMES))
    a = ap.parse_args(argv)
    rotorpy = _rotorpy()
    if rotorpy is None:
        vehicle = VehicleParams()
        print('rotorpy is not installed: timing our controllers alone (default vehicle). '
              'Install it with `pip install rotorpy` or the benchmark extra: '
              '`pip install -e .[benchmark]`.\n')
    else:
        from bench_rotorpy import nominal_vehicle
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            vehicle = nominal_vehicle(dict(rotorpy[1]))
        print("RotorPy's Crazyflie (our controllers on the same nominal vehicle), interleaved "
              f'with SE3Control.update by blocks of {BLOCK} calls.\n')
    load = os.getloadavg()[0]
    print(f'{a.calls} timed calls each, {RATE_HZ:g} Hz, load average {load:.2f} '
          f'({os.cpu_count()} cores); times [us]\n')
    head = '| controller | update, built per call: median | p90 | update, prebuilt: median | p90 |'
    rule = '|---|---:|---:|---:|---:|'
    if rotorpy is not None:
        head += ' RotorPy SE3Control.update: median | p90 | ratio |'
        rule += '---:|---:|---:|'
    print(head)
    print(rule, flush=True)
    for name in a.controllers.split(','):
        t = bench(name, vehicle, a.calls, rotorpy)
        row = (f'| {name} | {t["built"][0]:.1f} | {t["built"][1]:.1f} | '
               f'{t["prebuilt"][0]:.1f} | {t["prebuilt"][1]:.1f} |')
        if 'rotorpy' in t:
            row += (f' {t["rotorpy"][0]:.1f} | {t["rotorpy"][1]:.1f} | '
                    f'{t["built"][0] / t["rotorpy"][0]:.3f} |')
        print(row, flush=True)
    print(f'\nload average after: {os.getloadavg()[0]:.2f}'
          + (f'; target ratio <= {TARGET:g}' if rotorpy is not None else ''))


if __name__ == '__main__':
    main()
