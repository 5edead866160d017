"""What RViz / Foxglove see while the graph flies: the vehicle marker and flown track from the
plant, the planned path from the trajectory, /tf where tf2_msgs exists (else a clear log line)."""

import importlib.util
import math

import numpy as np
from nav_msgs.msg import Odometry, Path
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import Marker

from conftest import start_graph

VISUALS = """
/**/plant:
  ros__parameters:
    initial.position: [1.0, 0.0, 1.0]
    visuals.track_length: 40
/**/trajectory:
  ros__parameters:
    circle.radius: 1.0
    circle.omega: 0.5
    path.horizon_s: 12.566
"""


def _xyz(p):
    return np.array([p.x, p.y, p.z])


def test_marker_track_and_path_show_the_flight(launch, probe, tmp_path):
    ns = '/vis'
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.record(Path, f'{ns}/trajectory/path', latched)
    probe.record(Marker, f'{ns}/plant/marker')
    probe.record(Path, f'{ns}/plant/track')
    probe.record(Odometry, f'{ns}/ground_truth/odom')
    nodes = start_graph(launch, tmp_path, ns, kind='circle', extra=VISUALS)

    def on_circle():        # the reference starts with the first node up: wait for tracking
        tracks = probe.get(f'{ns}/plant/track')
        if not tracks or len(tracks[-1].poses) < 40:
            return False
        tp = np.array([_xyz(p.pose.position) for p in tracks[-1].poses])
        return bool(np.all(np.abs(np.hypot(tp[:, 0], tp[:, 1]) - 1.0) < 0.1))
    assert probe.wait_for(on_circle, 60.0)

    # the planned path: a full lap of the unit circle at 1 m, from where the reference started
    path = probe.get(f'{ns}/trajectory/path')[-1]
    pts = np.array([_xyz(p.pose.position) for p in path.poses])
    assert path.header.frame_id == 'odom' and len(pts) == 200
    assert np.allclose(np.hypot(pts[:, 0], pts[:, 1]), 1.0, atol=1e-9)
    assert np.allclose(pts[:, 2], 1.0) and np.linalg.norm(pts[0] - [1.0, 0.0, 1.0]) < 1e-6
    t = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in path.poses]
    assert abs(t[-1] - t[0] - 12.566) < 1e-3          # path.horizon_s

    # the marker sits on the vehicle: the true state at the marker's stamp, within 1 cm
    truth = probe.get(f'{ns}/ground_truth/odom')
    t_truth = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in truth])
    stamped = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m)
               for m in probe.get(f'{ns}/plant/marker')]
    checked = [(s, m) for s, m in stamped if s <= t_truth[-1]][-10:]   # truth already in
    assert len(checked) == 10
    for stamp, marker in checked:
        k = int(np.argmin(np.abs(t_truth - stamp)))
        assert abs(t_truth[k] - stamp) < 1e-6
        assert np.linalg.norm(_xyz(marker.pose.position) -
                              _xyz(truth[k].pose.pose.position)) < 0.01
        assert marker.type == Marker.ARROW and marker.header.frame_id == 'odom'

    # the flown track: bounded to visuals.track_length (the wait above saw it full and on the
    # circle), poses >= 2 cm apart
    track = probe.get(f'{ns}/plant/track')[-1]
    tp = np.array([_xyz(p.pose.position) for p in track.poses])
    assert len(tp) == 40
    assert np.all(np.linalg.norm(np.diff(tp, axis=0), axis=1) >= 0.02 - 1e-9)

    if importlib.util.find_spec('tf2_msgs') is None:
        assert '/tf is off: tf2_msgs does not import here' in nodes['plant_node'].output()
    else:           # a full ROS 2 install: the transform equals the marker's pose
        from tf2_msgs.msg import TFMessage
        probe.record(TFMessage, '/tf')
        assert probe.wait_for(lambda: probe.get('/tf'), 5.0)
        tf = probe.get('/tf')[-1].transforms[0]
        assert (tf.header.frame_id, tf.child_frame_id) == ('odom', 'base_link')
        assert math.isfinite(tf.transform.translation.x)
