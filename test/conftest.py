"""Session-wide fixtures: one isolated ROS 2 domain id for every test that starts nodes; SIGINT
as at a terminal."""

import signal

import pytest

from quad_fntsmc.domain import lock_domain_id


def pytest_configure(config):
    """Ctrl-C as at a terminal: a pytest started in the background by a shell without job control
    (``cmd &`` in a script, ``nohup``) inherits SIGINT *ignored*, and so does every child it
    starts; the tests that press Ctrl-C (on a Dask client, on a node's or the emulator's
    command line) would then see nothing happen. A handled signal is reset to its default in a
    child at exec, so each child gets Python's KeyboardInterrupt again."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope='session')
def ros_domain_id():
    """This test run's ROS_DOMAIN_ID (locked for the session; use with LOCALHOST discovery)."""
    domain, handle = lock_domain_id()
    yield domain
    handle.close()


SITL_PORT = 14600
"""Main MAVLink port of the session's ArduPilot SITL (its side port is one above)."""


@pytest.fixture(scope='session')
def ardupilot_sitl(ros_domain_id):
    """One ArduCopter SITL for the session, estimator ready, at speed 1; skipped with the reason
    unless ``ARDUPILOT_SITL`` names the binary (and ``ARDUPILOT_DEFAULTS`` its defaults file).
    GUID_OPTIONS 8 (real thrust) is a default of this instance; SITL instance = domain id, so
    two runs on one machine never share ports."""
    from quad_fntsmc.errors import ConfigError
    from quad_fntsmc.mavlink.sitl import ArduPilotSitl
    instance = ros_domain_id % 50
    try:
        sitl = ArduPilotSitl(port=SITL_PORT + 10 * instance, instance=instance,
                             params={'GUID_OPTIONS': 8})
    except ConfigError as exc:
        pytest.skip(f'no ArduPilot SITL: {exc}')
    sitl.start()
    yield sitl
    sitl.stop()
