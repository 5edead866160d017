"""The ``mavlink`` plant backend: a real autopilot (PX4 or ArduPilot) behind the plant's topics.

A thin ROS wrapper of :class:`quad_fntsmc.mavlink.bridge.Bridge` (docs/mavlink.md): the
``mavlink.*`` parameters build its configuration, its odometry and status come out as ``odom``
and ``~/status``, the graph's setpoints of the chosen level (``attitude`` or ``rates``) go to it,
and its flight logic is offered as services, each answering with the autopilot's reason when
it refuses:

- ``~/arm`` (std_srvs/SetBool: true arm, false disarm);
- ``~/takeoff`` (std_srvs/Trigger: the autopilot's own take-off to ``mavlink.takeoff_altitude_m``);
- ``~/track`` (std_srvs/Trigger: fly the graph's setpoints; ArduPilot GUIDED, PX4 OFFBOARD);
- ``~/hold``, ``~/land`` (std_srvs/Trigger: stop streaming, the autopilot holds / lands).

The link runs in its own threads (receive, heartbeat, watchdog); a service runs its flight step
in a thread of its own (``nodes.common.in_thread``), one step at a time, so waiting for an
acknowledgement never holds up the setpoint stream on the node's executor.
"""

import math
import threading

import numpy as np
from std_srvs.srv import SetBool, Trigger

from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.mavlink.bridge import Bridge, BridgeConfig
from quad_fntsmc.mavlink.link import LinkConfig
from quad_fntsmc.nodes import diagnostics as D
from quad_fntsmc.nodes.backends import Capabilities, Level, Report
from quad_fntsmc.nodes.common import in_thread
from quad_fntsmc.nodes.params import declare, declare_vehicle

LINK_PARAMS = (
    ('url', 'udpin:127.0.0.1:14550', 'pymavlink connection URL (udpin:HOST:PORT, udpout:, '
     'tcp:HOST:PORT, /dev/ttyACM0,921600); listening on anything but loopback needs '
     'allow_remote', None, None),
    ('source_system', 255, 'our MAVLink system id', 1, 255),
    ('source_component', 191, 'our MAVLink component id (191: onboard computer)', 1, 255),
    ('target_system', 0, "the autopilot's system id (0: the first autopilot heartbeat's)", 0, 255),
    ('target_component', 1, "the autopilot's component id", 1, 255),
    ('signing_key_file', '', 'MAVLink 2 signing key file (64 hex characters or 32 bytes); '
     "'' = no signing. With a key, unsigned or wrongly signed input is refused", None, None),
    ('allow_unsigned', False, 'with signing on, accept unsigned input too', None, None),
    ('allow_remote', False, 'allow listening on a non-loopback address', None, None),
)
BRIDGE_PARAMS = (
    ('autopilot', 'auto', "'auto' (from the heartbeat), 'ardupilot' or 'px4' (checked)", None,
     None),
    ('connect_timeout_s', 10.0, 'open the link, see a heartbeat, read parameters [s]', 0.1, 600.0),
    ('stream_rate_hz', 50.0, 'position and attitude stream rate requested [Hz]', 1.0, 1000.0),
    ('heartbeat_timeout_s', 3.5, "the autopilot's heartbeat (1 Hz) older than this -> "
     'LINK_LOST [s]', 0.05, 60.0),
    ('stream_timeout_s', 0.5, 'the position stream older than this -> LINK_LOST [s]', 0.02,
     60.0),
    ('setpoint_timeout_s', 0.5, 'our setpoint older than this while tracking -> failsafe_action '
     '[s]', 0.02, 60.0),
    ('failsafe_action', 'hold', "what the autopilot does when our setpoints stop: 'hold' or "
     "'land'", None, None),
    ('hover_thrust', 0.0, 'hover throttle in (0, 1); 0 = read MOT_THST_HOVER / MPC_THR_HOVER',
     0.0, 0.999),
    ('tilt_max_deg', 0.0, 'tilt limit [deg]; 0 = read ANGLE_MAX / MPC_TILTMAX_AIR', 0.0, 89.0),
    ('set_guid_options', False, 'ArduPilot: set GUID_OPTIONS bit 3 (real thrust) when it is not '
     'set; false = refuse with what to set', None, None),
    ('takeoff_altitude_m', 5.0, 'take-off height above the take-off point [m]', 0.5, 500.0),
    ('command_timeout_s', 1.5, 'wait this long for each COMMAND_ACK [s]', 0.1, 30.0),
)
"""(name, default, description, low, high) of the ``mavlink.*`` parameters."""


class MavlinkBackend:
    """An autopilot over MAVLink (see the module docstring)."""

    name = 'mavlink'
    capabilities = Capabilities(levels=frozenset({Level.ATTITUDE, Level.RATES}), stepped=False,
                                owns_clock=False, ground_truth=False)
    def __init__(self, node, scenario):
        self.node = node
        vehicle = declare_vehicle(node, scenario.controller_vehicle if scenario
                                  else VehicleParams())
        link = {name: _declare(node, name, *spec) for name, *spec in LINK_PARAMS}
        bridge = {name: _declare(node, name, *spec) for name, *spec in BRIDGE_PARAMS}
        tilt_deg = bridge.pop('tilt_max_deg')
        self.config = BridgeConfig(link=LinkConfig(**link), mass_kg=vehicle.mass,
                                   gravity=vehicle.gravity, tilt_max_rad=math.radians(tilt_deg),
                                   **bridge)
        self.config.validate()
        self.bridge = None
        self.port = None
        self._busy = threading.Lock()

    # ----- Backend ---------------------------------------------------------------------------
    def configure(self, port, level):
        """Connect to the autopilot (LinkError / ConfigError with the reason) and offer the
        flight-logic services."""
        from dataclasses import replace
        self.port = port
        node = self.node
        self.bridge = Bridge(replace(self.config, level=level.value), self,
                             now_ns=lambda: node.get_clock().now().nanoseconds)
        self.bridge.connect()
        node.create_service(SetBool, '~/arm', self._srv_arm)
        for name, method in (('takeoff', self.bridge.takeoff), ('track', self.bridge.track),
                             ('hold', self.bridge.hold), ('land', self.bridge.land)):
            node.create_service(Trigger, f'~/{name}', self._service(method))

    def command(self, stamp_ns, command, hold_ns):
        """Forward the graph's setpoint (the bridge streams it only while tracking)."""
        if self.bridge is not None:
            self.bridge.setpoint(command, stamp_ns)

    def noise_variances(self):
        """Unknown: the autopilot's estimate comes without its covariance (zeros)."""
        return np.zeros(6), np.zeros(6)

    def report(self):
        """ERROR while the link is lost or after a failsafe or takeover; WARN before ready."""
        if self.bridge is None:
            return Report(D.WARN, 'CONNECTING', {'url': self.config.link.url})
        s = self.bridge.status()
        if not s['link_ok'] or s['state'] in ('FAILSAFE', 'TAKEN_OVER', 'LINK_LOST'):
            level = D.ERROR
        elif not s['ready'] and not s['armed']:
            level = D.WARN
        else:
            level = D.OK
        return Report(level, s['state'], s)

    def shutdown(self):
        """Stop streaming and close the link."""
        if self.bridge is not None:
            self.bridge.close()

    # ----- BridgeSink ------------------------------------------------------------------------
    def odometry(self, x, stamp_ns):
        """An odometry sample from the autopilot's estimate."""
        self.port.publish_odometry(x, stamp_ns)

    def status(self, values):
        """The vehicle status changed."""
        self.port.publish_status(values)

    def log(self, level, text):
        """Bridge and autopilot (STATUSTEXT) lines into the node's log."""
        logger = self.node.get_logger()
        # one call site per severity: rclpy's logger refuses a site whose severity changes
        if level == 'error':
            logger.error(text)
        elif level == 'warn':
            logger.warning(text)
        elif level == 'debug':
            logger.debug(text)
        else:
            logger.info(text)

    # ----- services --------------------------------------------------------------------------
    async def _srv_arm(self, request, response):
        return await self._respond(self.bridge.arm if request.data else self.bridge.disarm,
                                   response)

    def _service(self, method):
        async def callback(_request, response):
            return await self._respond(method, response)
        return callback

    async def _respond(self, method, response):
        outcome = await in_thread(self.node, self._one_at_a_time, method)
        response.success, response.message = outcome.ok, outcome.message
        return response

    def _one_at_a_time(self, method):
        with self._busy:
            return method()


def _declare(node, name, default, text, low, high):
    return declare(node, f'mavlink.{name}', default, text, low, high, read_only=True)
