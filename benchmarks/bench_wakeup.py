#!/usr/bin/env python3
"""The cost of one process waking another on this machine (not a test; prints a table).

Two processes pass one byte back and forth over pipes (3000 round trips), pinned to the same CPU
or to two different CPUs, and unpinned. A lockstep step is such a chain of hand-overs (plant ->
[position ->] attitude -> plant, each a DDS hop of two wake-ups): across the CPUs of a virtual
machine, a wake-up of an idle CPU is much dearer than one on the same CPU. This is why
``quad-fntsmc launch --lockstep`` places the step's chain on one CPU (``launcher.cpu_plan``).
Usage: ``python benchmarks/bench_wakeup.py``.
"""

import os
import sys
import time

import numpy as np

N = 3000


def round_trips(cpu_parent, cpu_child):
    """Round-trip times [us] of a pipe ping-pong (CPUs None = not pinned)."""
    r1, w1 = os.pipe()
    r2, w2 = os.pipe()
    pid = os.fork()
    if pid == 0:
        if cpu_child is not None:
            os.sched_setaffinity(0, {cpu_child})
        for _ in range(N):
            os.read(r1, 1)
            os.write(w2, b'x')
        os._exit(0)
    before = os.sched_getaffinity(0)
    if cpu_parent is not None:
        os.sched_setaffinity(0, {cpu_parent})
    times = np.empty(N)
    try:
        for i in range(N):
            t = time.perf_counter_ns()
            os.write(w1, b'x')
            os.read(r2, 1)
            times[i] = time.perf_counter_ns() - t
    finally:
        os.sched_setaffinity(0, before)
        os.waitpid(pid, 0)
        for fd in (r1, w1, r2, w2):
            os.close(fd)
    return times[100:] / 1e3


def main():
    """Print round trip p50 / p90 per placement."""
    if not hasattr(os, 'sched_setaffinity'):
        print('needs Linux (sched_setaffinity)')
        return 0
    cpus = sorted(os.sched_getaffinity(0))
    cases = [('unpinned', None, None), (f'same CPU ({cpus[0]})', cpus[0], cpus[0])]
    if len(cpus) > 1:
        cases.append((f'two CPUs ({cpus[0]}, {cpus[1]})', cpus[0], cpus[1]))
    print(f'| {"placement":22s} | {"round trip p50 [us]":>19s} | {"p90 [us]":>8s} |')
    print(f'|{"-" * 24}|{"-" * 21}|{"-" * 10}|')
    for label, a, b in cases:
        rt = round_trips(a, b)
        print(f'| {label:22s} | {np.median(rt):19.1f} | {np.percentile(rt, 90):8.1f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
