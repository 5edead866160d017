"""The four nodes composed in one process (``nodes.composed``), in real time: from outside it is
the same graph (node names, topics with their publishers and subscribers, parameter services),
input from another process reaches it, each message is handed over once, and it stops at once.
Lockstep (sample by sample against the offline simulator): ``test_lockstep.py``."""

import math
import signal
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy

from conftest import CONFIG, REALTIME, write_params
from test_runtime import _param, latest_position, wait_near

NAMES = ('trajectory', 'position_controller', 'attitude_controller', 'plant')


def test_composed_graph_looks_and_flies_like_the_separate_processes(launch, probe, tmp_path):
    ns = '/cp1'
    truth = f'{ns}/ground_truth/odom'
    probe.record(Odometry, truth, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    probe.record(DiagnosticArray, f'{ns}/diagnostics')
    params = write_params(tmp_path, REALTIME.format(kind='hover'))
    proc = launch('composed', ns, (CONFIG, params))
    assert wait_near(probe, truth, np.array([0.0, 0.0, 1.0]), 0.05, 60.0), \
        (latest_position(probe, truth), proc.output()[-3000:])

    # the graph as ros2 node / topic list see it
    # (the node names come with the participant's ros_discovery_info, maybe after its streams)
    def nodes():
        return set(probe.node.get_node_names_and_namespaces())
    assert probe.wait_for(lambda: {(name, ns) for name in NAMES} <= nodes(), 10.0), nodes()
    topics = dict(probe.node.get_topic_names_and_types())
    for topic, kind in (('odom', 'nav_msgs/msg/Odometry'),
                        ('reference', 'trajectory_msgs/msg/MultiDOFJointTrajectory'),
                        ('attitude_setpoint', 'trajectory_msgs/msg/MultiDOFJointTrajectory'),
                        ('wrench_cmd', 'geometry_msgs/msg/WrenchStamped')):
        assert topics.get(f'{ns}/{topic}') == [kind], (topic, topics.get(f'{ns}/{topic}'))
    assert probe.node.count_publishers(f'{ns}/odom') == 1
    assert probe.node.count_subscribers(f'{ns}/odom') == 2          # both controllers
    assert probe.node.count_subscribers(f'{ns}/wrench_cmd') == 1    # the plant

    # each odometry message is handed to the attitude loop once: it answers each one (real
    # time), so a second delivery by DDS would double its rate (250 Hz in REALTIME)
    def attitude():
        return probe.diagnostics(f'{ns}/diagnostics', 'attitude_controller')
    assert probe.wait_for(lambda: attitude() is not None, 5.0)
    time.sleep(1.0)
    rate = float(attitude()['loop_rate_hz'])
    assert abs(rate - 250.0) < 0.05 * 250.0, rate
    assert attitude()['state'] == 'NOMINAL'

    # parameters through the services: a bad value refused whole, a good one read back
    srv = f'{ns}/position_controller/set_parameters'
    res = probe.call(SetParameters, srv,
                     SetParameters.Request(parameters=[_param('fntsmc.alpha', [1.5, 0.7, 0.7])]))
    assert not res.results[0].successful and 'fntsmc.alpha' in res.results[0].reason
    res = probe.call(SetParameters, srv,
                     SetParameters.Request(parameters=[_param('limits.tilt_max', 0.3)]))
    assert res.results[0].successful, res.results[0].reason
    got = probe.call(GetParameters, f'{ns}/position_controller/get_parameters',
                     GetParameters.Request(names=['limits.tilt_max', 'fntsmc.alpha']))
    assert math.isclose(got.values[0].double_value, 0.3)
    assert np.allclose(got.values[1].double_array_value, [5 / 7] * 3)

    # a command from another process reaches the composed trajectory node through DDS
    goal_pub = probe.node.create_publisher(PoseStamped, f'{ns}/goal_pose', 10)
    assert probe.wait_for(lambda: goal_pub.get_subscription_count() > 0, 15.0)
    time.sleep(0.2)
    goal = PoseStamped()
    goal.header.frame_id = 'odom'
    goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = 0.5, 0.5, 1.2
    goal.pose.orientation.w = 1.0
    goal_pub.publish(goal)
    target = np.array([0.5, 0.5, 1.2])
    assert wait_near(probe, truth, target, 0.05, 30.0, 0.5), latest_position(probe, truth)

    # one process, every node in it: exit 0 within 2 s of SIGINT (then of SIGTERM: below)
    t = time.monotonic()
    proc.proc.send_signal(signal.SIGINT)
    assert proc.wait(10.0) == 0, proc.output()[-3000:]
    assert time.monotonic() - t < 2.0, time.monotonic() - t


def test_composed_process_stops_on_sigterm_in_lockstep(launch, probe, tmp_path):
    ns = '/cp2'
    probe.record(Odometry, f'{ns}/ground_truth/odom', raw=True)
    params = write_params(tmp_path, """
/**:
  ros__parameters:
    lockstep: true
    scenario: hover
/**/plant:
  ros__parameters:
    duration_s: 600.0
    lockstep_wait_subscribers: 1
""")
    proc = launch('composed', ns, (CONFIG, params))
    assert probe.wait_for(lambda: len(probe.get(f'{ns}/ground_truth/odom')) > 500, 60.0), \
        proc.output()[-3000:]
    t = time.monotonic()
    proc.proc.send_signal(signal.SIGTERM)
    assert proc.wait(10.0) == 0, proc.output()[-3000:]
    assert time.monotonic() - t < 2.0, time.monotonic() - t
    assert 'Traceback' not in proc.output()
