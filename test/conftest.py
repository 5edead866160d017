"""Session-wide fixtures: one isolated ROS 2 domain id for every test that starts nodes."""

import fcntl
import os
import tempfile
from pathlib import Path

import pytest


def lock_domain_id(lock_dir):
    """A ROS domain id in 1..100 from the pid, held with a file lock so runs don't share it."""
    start = os.getpid() % 100
    for k in range(100):
        domain = (start + k) % 100 + 1
        handle = open(Path(lock_dir) / f'quad_fntsmc-ros-domain-{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain, handle
    msg = 'no free ROS domain id in 1..100'
    raise RuntimeError(msg)


@pytest.fixture(scope='session')
def ros_domain_id():
    """This test run's ROS_DOMAIN_ID (locked for the session; use with LOCALHOST discovery)."""
    domain, handle = lock_domain_id(tempfile.gettempdir())
    yield domain
    handle.close()
