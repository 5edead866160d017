"""A node's main() on SIGINT: exit 0, promptly, without a traceback, also when the signal lands
while Python code runs inside a C callback (as numba's compiler calls back through llvmlite)."""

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


def test_sigint_inside_a_c_callback_exits_cleanly(ros_env, tmp_path):
    log = tmp_path / 'busy.log'
    with log.open('w') as out:
        proc = subprocess.Popen([sys.executable, '-c', NODE], env=ros_env, stdout=out,
                                stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 20.0
        while 'inside C callback' not in log.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.02)
        time.sleep(0.1)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=5.0)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert rc == 0, text
    assert 'Traceback' not in text and 'KeyboardInterrupt' not in text, text
    # the callback in progress finishes (~1 s of comparisons), then spin sees the shut-down context
    assert took < 2.0, f'{took:.2f} s to exit:\n{text}'
