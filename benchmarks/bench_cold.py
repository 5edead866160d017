#!/usr/bin/env python3
"""Why a callback costs more in the node graph than in a loop: Python right after a sleep.

Times one odometry decode (``conversions.state_from_odometry_cdr``) as the first call after
sleeping 0.1 / 0.5 / 2 / 10 ms, then the next calls, and after a 2 ms busy wait instead of a
sleep (not a test; prints medians over 300 repetitions). Each lockstep step wakes every node on
its path after such a sleep. Usage: ``python benchmarks/bench_cold.py``.
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from quad_fntsmc.core.types import State  # noqa: E402
from quad_fntsmc.nodes import conversions as C  # noqa: E402

CALLS = 6
REPEATS = 300


def _row(label, pause):
    buf = C.odometry_cdr(State([1.0, 2.0, 3.0], [0.5, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0],
                               [0.0, 0.0, 0.0]), 5)
    times = np.empty((REPEATS, CALLS))
    for i in range(REPEATS):
        pause()
        for j in range(CALLS):
            t0 = time.perf_counter_ns()
            C.state_from_odometry_cdr(buf)
            times[i, j] = time.perf_counter_ns() - t0
    med = np.median(times, axis=0) / 1e3
    print(f'| {label:22s} | ' + ' | '.join(f'{v:6.1f}' for v in med) + ' |', flush=True)


def _spin(seconds):
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def main():
    print(f'| {"before the calls":22s} | ' + ' | '.join(f'call {j + 1}' for j in range(CALLS)) +
          ' |  (median us)')
    print('|' + '-' * 24 + '|' + '--------|' * CALLS)
    for ms in (0.1, 0.5, 2.0, 10.0):
        _row(f'sleep {ms:g} ms', lambda s=ms * 1e-3: time.sleep(s))
    _row('busy wait 2 ms', lambda: _spin(2e-3))
    return 0


if __name__ == '__main__':
    sys.exit(main())
