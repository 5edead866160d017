"""plant node: the vehicle. Commands of one level in; odometry, status and diagnostics out.

A thin bridge over a backend (``nodes/backends``): ``backend`` picks it (``sim``: the simulator,
which also drives ``/clock`` and ``ground_truth/odom``; ``mavlink``: an autopilot), ``level`` the
command it is flown with: ``wrench`` (``wrench_cmd`` from attitude_controller), ``attitude``
(``attitude_setpoint`` from position_controller; no attitude node runs) or ``rates``
(``rates_cmd`` from attitude_controller with ``output: rates``). A level or lockstep that the
backend does not have is refused at start-up with the reason (docs/interfaces.md). What RViz
shows of the vehicle (``/tf``, ``~/marker``, ``~/track``) comes from ``nodes/visuals.py``.
"""

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_fntsmc.nodes import conversions as C, diagnostics as D, qos
from quad_fntsmc.nodes.backends import (BACKENDS, Level, Wrench, backend_class,
                                        check_capabilities, parse_level)
from quad_fntsmc.nodes.common import DIAGNOSTICS_PERIOD_S, declare_common, run, wall_timer
from quad_fntsmc.nodes.params import declare, warn_unknown_overrides
from quad_fntsmc.nodes.visuals import Visuals

COMMAND_TOPICS = {
    Level.WRENCH: (WrenchStamped, 'wrench_cmd'),
    Level.ATTITUDE: (MultiDOFJointTrajectory, 'attitude_setpoint'),
    Level.RATES: (MultiDOFJointTrajectory, 'rates_cmd'),
}
"""The command topic of each level (its layout: docs/interfaces.md)."""


def _wrench(buf):
    stamp, w = C.wrench_from_cdr(buf)
    return stamp, None if w is None else (Wrench(*w), 0)


DECODERS = {Level.WRENCH: _wrench, Level.ATTITUDE: C.setpoint_from_cdr,
            Level.RATES: C.setpoint_from_cdr}
"""buf -> (stamp ns, (command, hold ns) or None) per level (CdrError for a malformed one)."""


class PlantNode(Node):
    """The vehicle: a simulator or an autopilot behind one set of topics."""

    def __init__(self, **node_kwargs):
        super().__init__('plant', **node_kwargs)
        self.lockstep, scenario = declare_common(self)
        name = declare(self, 'backend', 'sim', f'vehicle backend, one of {sorted(BACKENDS)}',
                       read_only=True)
        self.level = parse_level(declare(
            self, 'level', 'wrench', 'command level: wrench (thrust + torque), attitude '
            '(attitude + thrust + rate feed-forward) or rates (body rates + thrust)',
            read_only=True))
        cls = backend_class(name)
        check_capabilities(name, cls.capabilities, self.level, self.lockstep)
        self.backend = cls(self, scenario)
        self.visuals = Visuals(self)
        warn_unknown_overrides(self)
        self.dropped = self.malformed = 0
        pose_var, twist_var = self.backend.noise_variances()
        self.odom_writer = C.OdometryWriter(C.diagonal_covariance(pose_var),
                                            C.diagonal_covariance(twist_var))
        self.odom_pub = self.create_publisher(Odometry, 'odom', qos.stream_publisher())
        self.status_pub = self.create_publisher(DiagnosticStatus, '~/status',
                                                qos.status_publisher())
        self.diag_pub = D.publisher(self)
        self.decode = DECODERS[self.level]
        msg_type, topic = COMMAND_TOPICS[self.level]
        self.create_subscription(msg_type, topic, self._on_command,
                                 qos.stream_subscriber(self.lockstep), raw=True)
        wall_timer(self, DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)
        # the backend connects / starts stepping in the first executor callback, not here: a
        # constructor never blocks (an autopilot may take its timeout to answer); a failure
        # there ends the node with the reason (nodes.common.run)
        self._configure_timer = wall_timer(self, 1e-3, self._configure)

    def _configure(self):
        self.destroy_timer(self._configure_timer)
        self.backend.configure(self, self.level)

    # ----- PlantPort -------------------------------------------------------------------------
    def publish_odometry(self, x, stamp_ns):
        """Publish ``odom`` of state array ``x`` at ``stamp_ns``; False if not finite."""
        msg = self.odom_writer(x, stamp_ns)
        if msg is None:
            return False
        self.odom_pub.publish(msg)
        self.visuals.update(x, stamp_ns)
        return True

    def publish_status(self, values):
        """Publish ``~/status`` (latched): one DiagnosticStatus of key/value strings."""
        status = DiagnosticStatus(level=D.OK, name=self.get_fully_qualified_name(),
                                  message=str(values.get('mode', '')),
                                  hardware_id=self.get_namespace())
        status.values = [KeyValue(key=str(k), value=D.format_value(v)) for k, v in values.items()]
        self.status_pub.publish(status)

    # ----- commands --------------------------------------------------------------------------
    def _on_command(self, buf):
        try:
            stamp, held = self.decode(buf)
        except C.cdr.CdrError:
            self.malformed += 1
            return
        if held is None:
            self.dropped += 1
            return
        self.backend.command(stamp, *held)

    def publish_diagnostics(self):
        """The backend's report plus the command counters."""
        rep = self.backend.report()
        values = {'state': rep.message, 'backend': self.backend.name, 'level': self.level.value,
                  **rep.values, 'dropped_nonfinite': self.dropped,
                  'dropped_malformed': self.malformed}
        self.diag_pub.publish(D.diagnostic_array(self, rep.level, rep.message, values))

    def destroy_node(self):
        """Stop the backend (threads, streams), then the node."""
        self.backend.shutdown()
        return super().destroy_node()


def main(args=None):
    """Entry point ``ros2 run quad_fntsmc plant``."""
    raise SystemExit(run(PlantNode, args))


if __name__ == '__main__':
    main()
