"""A node's main() on SIGINT or SIGTERM: exit 0, promptly, without a traceback, also when the
signal lands while Python code runs inside a C callback (as numba's compiler calls back through
llvmlite); a node stuck in C at its stop prints where and exits 1."""

import signal
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.usefixtures('ros_env')

NODE = r'''
import ctypes, sys, time
from rclpy.node import Node
from quad_fntsmc.nodes.common import run

libc = ctypes.CDLL(None)
CMP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p)


def slow_compare(a, b):
    time.sleep(0.002)                     # Python code running inside a C callback
    return 0


class Busy(Node):
    def __init__(self):
        super().__init__('busy')
        self.create_timer(0.01, self.work)

    def work(self):
        print('inside C callback', flush=True)
        items = (ctypes.c_int * 100)()      # ~1 s of comparisons
        libc.qsort(items, 100, ctypes.sizeof(ctypes.c_int), CMP(slow_compare))


sys.exit(run(Busy))
'''


def _start(code, ros_env, log, ready, settle_s=0.3):
    """A node process running ``code``, once its output shows ``ready`` (and ``settle_s`` more)."""
    with log.open('w') as out:
        proc = subprocess.Popen([sys.executable, '-c', code], env=ros_env, stdout=out,
                                stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 20.0
        while ready not in log.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.02)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    time.sleep(settle_s)
    return proc


def _stop(proc, signum, timeout_s):
    """(exit code, seconds from ``signum`` to the exit); the process is killed if it outlives
    ``timeout_s``."""
    try:
        sent = time.monotonic()
        proc.send_signal(signum)
        rc = proc.wait(timeout=timeout_s)
        return rc, time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sigint_inside_a_c_callback_exits_cleanly(ros_env, tmp_path):
    log = tmp_path / 'busy.log'
    proc = _start(NODE, ros_env, log, 'inside C callback', settle_s=0.1)
    rc, took = _stop(proc, signal.SIGINT, 5.0)
    text = log.read_text()
    assert rc == 0, text
    assert 'Traceback' not in text and 'KeyboardInterrupt' not in text, text
    # the callback in progress finishes (~1 s of comparisons), then spin sees the shut-down context
    assert took < 2.0, f'{took:.2f} s to exit:\n{text}'


QUIET = r"""
import sys
from rclpy.node import Node
from quad_fntsmc.nodes.common import run


class Quiet(Node):
    def __init__(self):
        super().__init__('quiet')
        self.create_timer(0.01, lambda: None)
        print('spinning', flush=True)


sys.exit(run(Quiet))
"""

STUCK = r"""
import ctypes, sys
from rclpy.node import Node
from quad_fntsmc.nodes.common import run

libc = ctypes.CDLL(None)                        # releases the GIL, as rclpy's blocking calls do
mutex = ctypes.create_string_buffer(64)         # zeroed: PTHREAD_MUTEX_INITIALIZER (glibc)


class Stuck(Node):
    def __init__(self):
        super().__init__('stuck')
        self.create_timer(0.01, self.stuck_in_c)

    def stuck_in_c(self):
        print('stuck', flush=True)
        libc.pthread_mutex_lock(mutex)
        libc.pthread_mutex_lock(mutex)      # a deadlock in C that no signal interrupts


sys.exit(run(Stuck))
"""


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_node_ends_at_once_on_either_signal(ros_env, tmp_path, signum):
    """Teardown and exit take well under a second: the interpreter's final garbage collection
    (0.8 s quiet, over 2 s under load) is skipped, as are its rclpy handle destructors."""
    log = tmp_path / 'quiet.log'
    rc, took = _stop(_start(QUIET, ros_env, log, 'spinning'), signum, 10.0)
    assert rc == 0, log.read_text()
    assert took < 0.5, f'{took:.2f} s to exit'


def test_a_node_stuck_in_c_prints_where_and_exits(ros_env, tmp_path):
    """The shutdown watchdog is armed from the signal's delivery, not by the stuck main thread:
    exit 1 about SHUTDOWN_GRACE_S after SIGINT, the stuck callback named in the stacks."""
    from quad_fntsmc.nodes.common import SHUTDOWN_GRACE_S
    log = tmp_path / 'stuck.log'
    rc, took = _stop(_start(STUCK, ros_env, log, 'stuck'), signal.SIGINT, SHUTDOWN_GRACE_S + 10.0)
    text = log.read_text()
    assert rc == 1, text
    assert SHUTDOWN_GRACE_S - 0.1 < took < SHUTDOWN_GRACE_S + 1.5, f'{took:.2f} s'
    assert 'Timeout' in text and 'in stuck_in_c' in text, text


COMPILING = r"""
import sys
import numba
from rclpy.node import Node
from quad_fntsmc.nodes.common import run


def kernel(x):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i] - 0.5 * x[i]
    return s


class Compiling(Node):
    '''A first run on an empty kernel cache: one callback compiling for many seconds.'''

    def __init__(self):
        super().__init__('compiling')
        self.create_timer(0.01, self.compile_kernels)

    def compile_kernels(self):
        print('compiling', flush=True)
        for _ in range(200):                # ~0.1-0.3 s each: longer than any stop may take
            numba.njit(cache=False)(kernel).compile('float64(float64[:])')


sys.exit(run(Compiling))
"""


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_node_compiling_its_kernels_stops_within_2_s(ros_env, tmp_path, signum):
    """A stop signal in a numba compile (a first run after an install or a core edit): exit 0
    within 2 s (about COMPILE_STOP_S), not the watchdog's exit 1 once the compile is done."""
    from quad_fntsmc.nodes.common import COMPILE_STOP_S
    log = tmp_path / 'compiling.log'
    rc, took = _stop(_start(COMPILING, ros_env, log, 'compiling', settle_s=0.5), signum, 15.0)
    text = log.read_text()
    assert rc == 0, text
    assert 'stopped while compiling kernels' in text, text
    assert COMPILE_STOP_S - 0.05 < took < 2.0, f'{took:.2f} s to exit:\n{text}'


TEARDOWN_DEADLOCK = r"""
import ctypes, sys
from rclpy.node import Node
from quad_fntsmc.nodes.common import run

pylib = ctypes.PyDLL(None)                      # PyDLL: the call keeps the GIL
mutex = ctypes.create_string_buffer(64)         # zeroed: PTHREAD_MUTEX_INITIALIZER (glibc)


class DeadlocksInTeardown(Node):
    '''What Fast DDS 2.14.5 did in 1 of 11 SIGTERM stops of the graph (stress_lifecycle --dump):
    a deadlock in C inside destroy_node, with the GIL held, so no Python thread runs again.'''

    def __init__(self):
        super().__init__('deadlocks_in_teardown')
        self.create_timer(0.01, lambda: None)
        print('spinning', flush=True)

    def destroy_node(self):
        print('tearing down', flush=True)
        pylib.pthread_mutex_lock(mutex)
        pylib.pthread_mutex_lock(mutex)


sys.exit(run(DeadlocksInTeardown))
"""


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_teardown_deadlocked_holding_the_gil_ends_with_exit_0(ros_env, tmp_path, signum):
    """The teardown is bounded by a C timer (``nodes.exit_timer``): exit 0 about TEARDOWN_S after
    it began, its output flushed, not the shutdown watchdog's exit 1 at SHUTDOWN_GRACE_S (which
    is what happened before: the stop-signal thread waited for the GIL)."""
    from quad_fntsmc.nodes.common import SHUTDOWN_GRACE_S, TEARDOWN_S
    log = tmp_path / 'teardown.log'
    rc, took = _stop(_start(TEARDOWN_DEADLOCK, ros_env, log, 'spinning'), signum,
                     SHUTDOWN_GRACE_S + 10.0)
    text = log.read_text()
    assert rc == 0, text
    assert 'tearing down' in text and 'Timeout' not in text, text
    assert TEARDOWN_S - 0.05 < took < 2.0, f'{took:.2f} s to exit:\n{text}'


def test_exit_timer_ends_the_process_with_its_code_and_only_when_due():
    """``exit_after(0.3, 7)`` under a GIL-holding C deadlock: exit 7 after 0.3 s; a process that
    ends first keeps its own exit code."""
    stuck = ('import ctypes, time\nfrom quad_fntsmc.nodes.exit_timer import exit_after\n'
             't = time.monotonic()\nassert exit_after({delay}, 7)\n'
             'print("armed", flush=True)\n'
             'm = ctypes.create_string_buffer(64)\nlib = ctypes.PyDLL(None)\n'
             '{body}\n')
    deadlock = 'lib.pthread_mutex_lock(m); lib.pthread_mutex_lock(m)'
    sent = time.monotonic()
    out = subprocess.run([sys.executable, '-c', stuck.format(delay=0.3, body=deadlock)],
                         capture_output=True, text=True, timeout=30)
    took = time.monotonic() - sent
    assert out.returncode == 7 and out.stdout == 'armed\n', out
    assert took > 0.3, took
    out = subprocess.run([sys.executable, '-c', stuck.format(delay=5.0, body='raise SystemExit(3)')],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 3, out
