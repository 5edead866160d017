"""ROS domain ids held with a lock file, so that concurrent test runs and benchmarks on one
machine never share a DDS domain (use with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)."""

import fcntl
import os
import tempfile
from pathlib import Path

DOMAINS = range(1, 101)
"""The ids handed out (ROS 2 allows 0-232 on Linux; 1-100 leave room for other users)."""


def lock_domain_id(lock_dir=None, start=None):
    """(domain id, open lock handle): the first free id of :data:`DOMAINS` from ``start``
    (default: from the pid), held while the handle stays open. RuntimeError when all are taken.
    The lock files are ``quad_fntsmc-ros-domain-N.lock`` in ``lock_dir`` (the temp dir)."""
    lock_dir = Path(lock_dir or tempfile.gettempdir())
    start = os.getpid() if start is None else int(start)
    n = len(DOMAINS)
    for k in range(n):
        domain = DOMAINS[(start + k) % n]
        handle = open(lock_dir / f'quad_fntsmc-ros-domain-{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain, handle
    msg = f'no free ROS domain id in {DOMAINS.start}..{DOMAINS.stop - 1}'
    raise RuntimeError(msg)
