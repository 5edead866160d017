"""What RViz and Foxglove show of the vehicle without any configuration of ours, from either
plant backend: the ``odom`` -> ``base_link`` transform on ``/tf`` (as robot_localization and
MAVROS publish it), a ``visualization_msgs/Marker`` of the vehicle (``~/marker``, an arrow along
the body x axis) and the flown track as a ``nav_msgs/Path`` (``~/track``, bounded).

They are published on a wall timer at ``visuals.rate_hz`` from the newest odometry, never on the
stream itself (the plant publishes odometry up to every step; RViz needs tens of Hz), and the
marker and track only while subscribed. ``tf2_msgs`` is not among the PyPI ROS wheels: where it
does not import, ``/tf`` is off and the node says so once.
"""

import collections
import math

from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import Marker

from quad_fntsmc.nodes import conversions as C, qos
from quad_fntsmc.nodes.common import audience_publisher, wall_timer
from quad_fntsmc.nodes.params import declare

TRACK_STEP_M = 0.02
"""A new track pose once the vehicle moved this far [m]."""


def _tf_message_class():
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        return None
    return TFMessage


class Visuals:
    """The plant's visual streams (see the module docstring); ``update`` takes each odometry."""

    def __init__(self, node):
        self.node = node
        self.rate_hz = declare(node, 'visuals.rate_hz', 20.0, '/tf, ~/marker and ~/track rate '
                               '[Hz of wall time]; 0 = none of them', 0.0, 200.0, read_only=True)
        want_tf = declare(node, 'visuals.tf', True, 'broadcast odom -> base_link on /tf (needs '
                          'tf2_msgs, present on any full ROS 2 install)', read_only=True)
        self.track_length = declare(node, 'visuals.track_length', 1000, 'poses kept in ~/track '
                                    '(the oldest go first)', 1, 100000, read_only=True)
        self.latest = None
        self.track = collections.deque(maxlen=self.track_length)
        self.tf_pub = None
        if not self.rate_hz:
            return
        tf_class = _tf_message_class() if want_tf else None
        if want_tf and tf_class is None:
            node.get_logger().info('/tf is off: tf2_msgs does not import here (the PyPI ROS '
                                   'wheels lack it; a full ROS 2 install has it)')
        elif tf_class is not None:
            self.tf_class = tf_class
            self.tf_pub = node.create_publisher(tf_class, '/tf', QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=100,
                reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
        self.marker_pub, self.marker_audience = audience_publisher(
            node, Marker, '~/marker', qos.stream_publisher())
        self.track_pub, self.track_audience = audience_publisher(
            node, Path, '~/track', qos.stream_publisher())
        wall_timer(node, 1.0 / self.rate_hz, self._publish)

    def update(self, x, stamp_ns):
        """The newest state array (core.layout P, V, Q, W) and its stamp: cheap, per message."""
        self.latest = (x, stamp_ns)

    def _publish(self):
        if self.latest is None:
            return
        x, stamp_ns = self.latest
        px, py, pz, qx, qy, qz, qw = (float(v) for v in (*x[0:3], *x[6:10]))
        stamp = C.time_msg(stamp_ns * 1e-9)
        if self.tf_pub is not None:
            tf = TransformStamped()
            tf.header.stamp, tf.header.frame_id, tf.child_frame_id = stamp, C.WORLD_FRAME, \
                C.BODY_FRAME
            t, r = tf.transform.translation, tf.transform.rotation
            t.x, t.y, t.z, r.x, r.y, r.z, r.w = px, py, pz, qx, qy, qz, qw
            self.tf_pub.publish(self.tf_class(transforms=[tf]))
        if self.marker_audience.count:
            self.marker_pub.publish(self._marker(stamp, (px, py, pz), (qx, qy, qz, qw)))
        last = self.track[-1].pose.position if self.track else None
        if last is None or math.dist((last.x, last.y, last.z), (px, py, pz)) >= TRACK_STEP_M:
            pose = PoseStamped()
            pose.header.stamp, pose.header.frame_id = stamp, C.WORLD_FRAME
            p, o = pose.pose.position, pose.pose.orientation
            p.x, p.y, p.z, o.x, o.y, o.z, o.w = px, py, pz, qx, qy, qz, qw
            self.track.append(pose)
        if self.track_audience.count:
            path = Path()
            path.header.stamp, path.header.frame_id = stamp, C.WORLD_FRAME
            path.poses = list(self.track)
            self.track_pub.publish(path)

    def _marker(self, stamp, position, quaternion):
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp, C.WORLD_FRAME
        m.ns, m.id, m.type, m.action = 'vehicle', 0, Marker.ARROW, Marker.ADD
        p, o = m.pose.position, m.pose.orientation
        p.x, p.y, p.z = position
        o.x, o.y, o.z, o.w = quaternion
        m.scale.x, m.scale.y, m.scale.z = 0.5, 0.08, 0.08        # [m]: length, shaft, head
        m.color.r, m.color.g, m.color.b, m.color.a = 0.1, 0.5, 1.0, 1.0
        m.frame_locked = False
        return m
