"""Helpers the MAVLink tests share (imported as ``mavtest``: pytest puts this folder on the path)."""

import socket
import time


def free_port(kind=socket.SOCK_DGRAM):
    """A port nobody uses right now (bind port 0, read it, let go)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def wait_until(predicate, timeout_s=3.0, period=0.005):
    """Poll ``predicate()`` every ``period`` [s] until true (True) or ``timeout_s`` (its value)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()
