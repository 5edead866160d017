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


DDS_PROFILES = {'': 'fastdds_udp.xml', 'SUBNET': 'fastdds_udp.xml',
                'LOCALHOST': 'fastdds_udp_localhost.xml'}
"""Fast DDS profile of the graph (``config/``) per ``ROS_AUTOMATIC_DISCOVERY_RANGE``: UDP only,
no shared-memory transport; on the loopback interface alone for LOCALHOST."""
PROFILES_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""Fast DDS 2.x (Jazzy) reads the first, 3.x the second."""
RANGE_VAR = 'ROS_AUTOMATIC_DISCOVERY_RANGE'


def dds_env(env, composed=False):
    """Point ``env`` (a mapping, e.g. ``os.environ`` before ``rclpy.init``) at the graph's Fast
    DDS profile (:data:`DDS_PROFILES`; ``composed``: its ``_composed`` variant, for a process
    that hands messages between its own nodes itself, ``nodes/intra.py``) and return it; left
    as it is when it already names a profiles file, or asks for a discovery range other than
    LOCALHOST / SUBNET / unset.

    Why: Fast DDS 2.14's shared-memory transport blocks a publish to a peer that was SIGKILLed,
    and a node's teardown, on that peer's port until its watchdog notices: 1 s, seen up to 5 s,
    with the GIL held, so the node neither runs its loop nor reacts to SIGINT meanwhile (py-spy:
    ``SharedMemTransport::push_discard``). Over UDP the same stops take 0.1-0.3 s, and the round
    trip costs the same here (``benchmarks/bench_rclpy_floor.py``). For LOCALHOST, rmw_fastrtps
    sets its own transports, shared memory among them, whatever the profile says; so the
    variable is dropped and the profile keeps UDP to the loopback interface instead (the same
    reach: nothing off this machine; peers that keep the variable still match).
    """
    wanted = env.get(RANGE_VAR, '').upper()
    if any(env.get(name) for name in PROFILES_VARS) or wanted not in DDS_PROFILES:
        return env
    path = _profile_path(DDS_PROFILES[wanted], composed)
    for name in PROFILES_VARS:
        env[name] = path
    env.pop(RANGE_VAR, None)
    return env


def _profile_path(name, composed):
    from quad_fntsmc.core.config import find_config_file
    if composed:
        name = name.replace('.xml', '_composed.xml')
    return str(find_config_file(name).resolve())


def ignores_local_endpoints(env):
    """True when ``env`` names one of the graph's ``_composed`` profiles (:func:`dds_env`): a
    participant that never matches its own readers with its own writers."""
    names = {_profile_path(name, True) for name in set(DDS_PROFILES.values())}
    return any(env.get(var) in names for var in PROFILES_VARS)
