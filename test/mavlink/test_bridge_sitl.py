"""The bridge's checks and refusals against ArduPilot's own ArduCopter SITL (the session's, see
test/conftest.py; skipped with the reason unless ``ARDUPILOT_SITL`` names the binary). The
vehicle is left as found: on the ground, disarmed, GUID_OPTIONS 8."""

import pytest

from quad_fntsmc.errors import ConfigError
from quad_fntsmc.mavlink.bridge import Bridge, BridgeConfig
from quad_fntsmc.mavlink.link import Link, LinkConfig


class Sink:
    """A BridgeSink that keeps what the bridge logs."""

    def __init__(self):
        self.logs = []

    def odometry(self, x, stamp_ns):
        pass

    def status(self, values):
        pass

    def log(self, level, text):
        self.logs.append((level, text))


def set_param(sitl, name, value):
    link = Link(LinkConfig(url=sitl.url))
    try:
        link.open()
        link.wait_heartbeat(5.0)
        return link.param_set(name, value)
    finally:
        link.close()


@pytest.fixture
def bridge(ardupilot_sitl):
    made = []

    def factory(**settings):
        b = Bridge(BridgeConfig(link=LinkConfig(url=ardupilot_sitl.url), **settings), Sink())
        made.append(b)
        return b
    yield factory
    for b in made:
        b.close()


def test_guid_options_without_the_thrust_bit_is_refused_unless_allowed(ardupilot_sitl, bridge):
    """GUID_OPTIONS 0 (GUIDED would read our thrust as a climb rate): connecting is refused with
    what to set; with ``set_guid_options`` the bridge sets bit 3 and ArduPilot keeps it."""
    assert set_param(ardupilot_sitl, 'GUID_OPTIONS', 0) == 0
    refused = bridge()
    with pytest.raises(ConfigError, match=r'GUID_OPTIONS = 0 on the autopilot: bit 3 \(value 8\) '
                                          r'must be set.*param set GUID_OPTIONS 8'):
        refused.connect()
    refused.close()
    allowed = bridge(set_guid_options=True)
    allowed.connect()
    assert ('info', 'GUID_OPTIONS 0 -> 8 (real thrust)') in allowed.sink.logs
    assert allowed.link.param_read('GUID_OPTIONS') == 8


def test_a_refused_arm_carries_ardupilots_reason(bridge):
    """Arming in LAND is refused by ArduPilot: the outcome has its COMMAND_ACK result and the
    STATUSTEXT that says why, and the vehicle stays disarmed; in GUIDED it arms."""
    b = bridge()
    b.connect()
    assert b.wait_ready(60.0).ok
    assert b.set_mode('LAND').ok
    outcome = b.arm()
    assert not outcome.ok
    assert outcome.message == 'arm refused: FAILED: Arm: LAND mode not armable', outcome
    assert b.status()['armed'] is False
    assert b.set_mode('GUIDED').ok
    assert b.arm().ok and b.status()['armed'] is True
    assert b.disarm().ok
    assert b.wait_disarmed(3.0).ok
