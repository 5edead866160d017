"""QoS profiles of the node graph (docs/interfaces.md, QoS).

Publishers are RELIABLE with a small KEEP_LAST depth: a reliable publisher matches both reliable
and best-effort subscribers, so ``ros2 topic echo`` and ``ros2 bag record`` work with their
defaults. Stream subscribers are BEST_EFFORT in real time (they also accept a best-effort sensor
source, e.g. a PX4/MAVROS bridge) and RELIABLE in lockstep, where no step may be lost.
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)

STREAM_DEPTH = 5
PUBLISHER_DEPTH = 50
"""Publisher history: a reliable reader that falls behind (rosbag, a probe on a loaded machine,
a lockstep burst) gets the samples from here; a small depth made it lose them."""


def stream_publisher():
    """Odometry, reference, setpoint, wrench, estimates: RELIABLE, KEEP_LAST 50, VOLATILE."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PUBLISHER_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def stream_subscriber(lockstep):
    """Subscriber side of a stream: BEST_EFFORT (sensor-data-like), KEEP_LAST 5 in real time;
    RELIABLE, KEEP_LAST 50 in lockstep, where no step may be lost and the trajectory sends its
    references ahead in bursts (a shallow reader history drops the older ones of a burst)."""
    if lockstep:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PUBLISHER_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


def command_subscriber():
    """User commands (goal_pose, waypoints): RELIABLE, KEEP_LAST 10 (``ros2 topic pub`` default)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def clock_publisher():
    """``/clock``: RELIABLE, KEEP_LAST 1."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def diagnostics_publisher():
    """``diagnostics``: RELIABLE, KEEP_LAST 10."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def status_publisher():
    """``~/status`` (the vehicle state, published on change): RELIABLE, KEEP_LAST 1,
    TRANSIENT_LOCAL, so a late subscriber gets the current state at once."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
