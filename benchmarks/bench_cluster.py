#!/usr/bin/env python3
"""Monte Carlo on Dask (issue 13): vehicle-steps/s in-process against ``--cluster local:2``, the
overhead per chunk, and the chunk size below which shipping a chunk costs more than it saves.

Not a test: prints tables. Every run flies ``figure8_wind`` (1 kHz RK4 physics, fntsmc_rbfnn at
500 Hz, each run its own sampled mass, inertia, wind and seeds) through
``montecarlo.fly_batch``, the path of ``quad-fntsmc montecarlo``:

- in-process: ``sim.simulate_batch`` in chunks of 100 runs with numba's default threads (one per
  core);
- ``local:2``: a LocalCluster of 2 worker processes x 1 thread, each flying its chunks' rows one
  after the other (``sim.simulate_one``, no numba threads), chunks sized to the workers
  (``executor.DaskExecutor.default_chunk``), wall time from the first submit to the last result.

Both give the same rows (checked here too). The flights are 2 s by default (``--duration``) so
that N = 10,000 takes under a minute per mode on two free cores: a chunk then computes 12x less
than with the scenario's 25 s, so the overhead's share is 12x larger than in a real Monte Carlo
(pessimistic for local:2).

Two measures, because the machine is shared: vehicle-steps per wall second (what a user sees,
at the mercy of the other jobs' load) and per CPU second (this process, which holds the
LocalCluster's scheduler, plus every worker process; the nannies' few heartbeats left out).

Overhead per chunk: 200 chunks of one 4 ms flight (hover, 2 control steps): CPU beyond the
flying per chunk, wall per chunk, and the bytes a chunk moves (its rows; the reference table
once per call). Break-even: a chunk of c runs is worth shipping
when c x (one run's flying time) exceeds that overhead; the sweep flies 256 runs of 1 s at
several chunk sizes to show it.

Target (issue 13): ``local:2`` within 15 % of in-process at N = 10,000.

Usage: ``python benchmarks/bench_cluster.py [--runs 10000] [--duration 2] [--skip-sweep]``.
"""

import argparse
import math
import os
import pickle
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numba  # noqa: E402

from quad_fntsmc.core.scenarios import get_scenario  # noqa: E402
from quad_fntsmc.evaluation import executor as ex  # noqa: E402
from quad_fntsmc.evaluation import montecarlo as mc  # noqa: E402

TARGET = 0.15
SCENARIO = 'figure8_wind'
CONTROLLER = 'fntsmc_rbfnn'


def _scenario(duration):
    sc = get_scenario(SCENARIO)
    return sc.with_(duration=duration, metric_start=min(sc.metric_start, 0.5 * duration))


def _cpu_s():
    """CPU time [s] (user + system, every thread) of this process."""
    t = os.times()
    return t.user + t.system


def cpu_now(executor):
    """CPU seconds used so far by this process (client; a LocalCluster's scheduler runs in it
    too) plus, on a cluster, every worker process."""
    total = _cpu_s()
    if isinstance(executor, ex.DaskExecutor):
        total += sum(executor.client.run(_cpu_s).values())
    return total


def fly(executor, n, duration, chunk=None, seed=1):
    """(metrics, wall [s], vehicle-steps, CPU [s]) of n sampled runs."""
    sc = _scenario(duration)
    s = mc.sample_runs(sc, n, seed=seed)
    c0 = cpu_now(executor)
    t0 = time.perf_counter()
    metrics, _ = mc.fly_batch(sc, CONTROLLER, s.vehicles, s.disturbances, list(s.noise_seed),
                              chunk=chunk, executor=executor)
    wall = time.perf_counter() - t0          # end to end, the same clock for both modes
    cpu = cpu_now(executor) - c0
    return metrics, wall, mc.vehicle_steps(metrics, sc.physics_rate_hz), cpu


def overhead(dask, chunks=200):
    """CPU [s] spent per chunk beyond flying it (client + scheduler + workers) and wall [s] per
    chunk, from ``chunks`` chunks of one 4 ms hover flight each."""
    sc = get_scenario('hover').with_(duration=0.004, metric_start=0.0)
    n = chunks
    c0 = cpu_now(dask)
    t0 = time.perf_counter()
    mc.fly_batch(sc, 'pid', [sc.vehicle] * n, [sc.disturbance] * n, list(range(n)), chunk=1,
                 executor=dask)
    wall = time.perf_counter() - t0
    cpu = cpu_now(dask) - c0
    return (cpu - dask.last_run['kernel_s']) / n, wall / n


def chunk_bytes(runs, duration):
    """Pickled bytes of a chunk of ``runs`` rows and of a call's shared part (reference)."""
    sc = _scenario(duration)
    s = mc.sample_runs(sc, runs, seed=1)
    b = mc.prepare_batch(sc, CONTROLLER, s.vehicles, s.disturbances, list(s.noise_seed))
    rows = len(pickle.dumps(b.rows(0, runs), protocol=5))
    return rows, len(pickle.dumps(b.shared(), protocol=5))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=10_000)
    ap.add_argument('--duration', type=float, default=2.0, help='flight [s]')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--skip-sweep', action='store_true')
    args = ap.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    inproc = ex.InProcess()
    t0 = time.perf_counter()
    fly(inproc, 4, 0.5)
    print(f'in-process warm-up (numba compile or cache load): {time.perf_counter() - t0:.1f} s')
    t0 = time.perf_counter()
    with ex.DaskExecutor(f'local:{args.workers}', timeout_s=120.0) as dask:
        print(f'local:{args.workers} start + worker warm-up: {time.perf_counter() - t0:.1f} s')
        print(f'{SCENARIO}, {args.duration:g} s flights, 1 kHz physics, {CONTROLLER} at 500 Hz; '
              f'{os.cpu_count()} CPUs, load average {load:.2f} at the start (the machine is '
              f'shared with other jobs: figures are pessimistic and noisy)')
        print(f'in-process: simulate_batch, {numba.get_num_threads()} numba threads, chunks of '
              f'{ex.INPROCESS_CHUNK}; local:{args.workers}: {dask.threads} worker processes x '
              f'1 thread, simulate_one per row, chunks of {dask.default_chunk(args.runs)}')
        n = args.runs
        m_in, w_in, steps, c_in = fly(inproc, n, args.duration)
        m_d, w_d, steps_d, c_d = fly(dask, n, args.duration)
        st = dask.last_run
        same = m_in == m_d
        r_in, r_d = steps / w_in, steps_d / w_d
        print(f'\n{"mode":12s} {"N":>7s} {"chunks":>7s} {"wall [s]":>9s} '
              f'{"vehicle-steps/s":>16s} {"CPU [s]":>8s} {"steps/CPU-s":>12s}')
        for name, k, w, r, c, stp in (
                ('in-process', math.ceil(n / ex.INPROCESS_CHUNK), w_in, r_in, c_in, steps),
                (f'local:{args.workers}', st['chunks'], w_d, r_d, c_d, steps_d)):
            print(f'{name:12s} {n:7d} {k:7d} {w:9.2f} {r:16,.0f} {c:8.1f} {stp / c:12,.0f}')
        gap = 1.0 - r_d / r_in
        gap_cpu = 1.0 - (steps_d / c_d) / (steps / c_in)
        print(f'rows identical: {same}; wall: local:{args.workers} {abs(gap):.1%} '
              f'{"slower" if gap > 0 else "faster"} than in-process; per CPU-second '
              f'{abs(gap_cpu):.1%} {"less" if gap_cpu > 0 else "more"}; the workers flew '
              f'{st["kernel_s"]:.1f} s of {w_d * st["threads"]:.1f} worker-seconds '
              f'({st["kernel_s"] / (w_d * st["threads"]):.1%} busy)')
        print(f'target: within {TARGET:.0%} of in-process at N = {n}: wall '
              f'{"met" if gap <= TARGET else "NOT met"}, per CPU-second '
              f'{"met" if gap_cpu <= TARGET else "NOT met"}')

        lost, per_wall = overhead(dask)
        rows1, shared = chunk_bytes(1, args.duration)
        rows100, _ = chunk_bytes(100, args.duration)
        run_s = c_in / n / args.duration               # CPU per run per second of flight
        print(f'\noverhead per chunk: {1e3 * lost:.1f} ms of CPU beyond the flying (client, '
              f'scheduler, workers), {1e3 * per_wall:.1f} ms wall per chunk with '
              f'{dask.threads} workers (200 chunks of a 4 ms flight)')
        print(f'data per chunk: {rows1 / 1e3:.1f} kB + {(rows100 - rows1) / 99 / 1e3:.2f} kB '
              f'per run in, {8 * 15} B per run back; once per call: the reference table, '
              f'{shared / 1e6:.2f} MB for {args.duration:g} s ({shared / 1e6 / args.duration:.2f}'
              f' MB per second of flight)')
        print(f'one run costs {1e3 * run_s:.1f} ms of CPU per second of flight (in-process); '
              f'break-even chunk = overhead / run cost: '
              + ', '.join(f'{lost / (run_s * d):.2f} runs of {d:g} s' for d in (1, 5, 25)))

        if not args.skip_sweep:
            n = 256
            m_ref, w_ref, s_ref, c_ref = fly(inproc, n, 1.0)
            print(f'\nsweep: {n} runs of 1 s; in-process {s_ref / w_ref:,.0f} vehicle-steps/s, '
                  f'{s_ref / c_ref:,.0f} per CPU-s')
            print(f'{"chunk":>6s} {"chunks":>7s} {"vehicle-steps/s":>16s} {"vs in-process":>14s} '
                  f'{"steps/CPU-s":>12s} {"vs in-process":>14s}')
            for c in (1, 2, 4, 8, 32, 128):
                m, w, stp, cpu = fly(dask, n, 1.0, chunk=c)
                assert m == m_ref
                print(f'{c:6d} {math.ceil(n / c):7d} {stp / w:16,.0f} '
                      f'{(stp / w) / (s_ref / w_ref):14.0%} {stp / cpu:12,.0f} '
                      f'{(stp / cpu) / (s_ref / c_ref):14.0%}')
    load = os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan')
    print(f'\nload average at the end: {load:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
