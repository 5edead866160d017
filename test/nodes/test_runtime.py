"""Real-time graph behaviour: gains at run time, failsafes, NaN input, goal pose, namespaces."""

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from trajectory_msgs.msg import MultiDOFJointTrajectory

from conftest import start_graph

from quad_fntsmc.mavlink.frames import tilt_angle


def latest_position(probe, topic):
    msgs = probe.get(topic)
    if not msgs:
        return None
    p = msgs[-1].pose.pose.position
    return np.array([p.x, p.y, p.z])


def wait_near(probe, topic, target, tol, timeout, hold=0.0):
    """Wait until the vehicle is within ``tol`` of ``target`` continuously for ``hold`` seconds."""
    end = time.monotonic() + timeout
    since = None
    while time.monotonic() < end:
        p = latest_position(probe, topic)
        if p is not None and np.linalg.norm(p - target) < tol:
            since = time.monotonic() if since is None else since
            if time.monotonic() - since >= hold:
                return True
        else:
            since = None
        time.sleep(0.05)
    return False


def _param(name, value):
    v = ParameterValue()
    if isinstance(value, list):
        v.type, v.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, value
    else:
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
    return ParameterMsg(name=name, value=v)


def test_hover_goal_pose_and_runtime_gains(launch, probe, tmp_path):
    """Take off, fly to a goal pose (< 5 cm), refuse a bad gain set, accept a good one."""
    ns = '/rt1'
    truth = f'{ns}/ground_truth/odom'
    probe.record(Odometry, truth, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    start_graph(launch, tmp_path, ns)
    assert wait_near(probe, truth, np.array([0.0, 0.0, 1.0]), 0.05, 60.0), latest_position(
        probe, truth)

    goal_pub = probe.node.create_publisher(PoseStamped, f'{ns}/goal_pose', 10)
    goal = PoseStamped()
    goal.header.frame_id = 'odom'
    goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = 1.0, -0.5, 1.5
    goal.pose.orientation.w = 1.0
    # a single message is only delivered once discovery has matched the trajectory node
    assert probe.wait_for(lambda: goal_pub.get_subscription_count() > 0, 15.0)
    time.sleep(0.2)
    goal_pub.publish(goal)
    target = np.array([1.0, -0.5, 1.5])
    assert wait_near(probe, truth, target, 0.05, 30.0, 1.0), latest_position(probe, truth)
    assert np.linalg.norm(latest_position(probe, truth) - target) < 0.05

    # out of range (alpha must be in (0.5, 1)): refused with a reason, flight unaffected
    srv = f'{ns}/position_controller/set_parameters'
    res = probe.call(SetParameters, srv,
               SetParameters.Request(parameters=[_param('fntsmc.alpha', [1.5, 0.7, 0.7])]))
    assert not res.results[0].successful
    assert 'fntsmc.alpha' in res.results[0].reason
    got = probe.call(GetParameters, f'{ns}/position_controller/get_parameters',
               GetParameters.Request(names=['fntsmc.alpha']))
    assert np.allclose(got.values[0].double_array_value, [5 / 7] * 3)
    time.sleep(1.0)
    assert np.linalg.norm(latest_position(probe, truth) - target) < 0.05

    # a valid change takes effect: a low tilt limit holds a long horizontal transfer to it.
    # The limit bounds the commanded attitude exactly; the vehicle's own tilt follows it with
    # the attitude loop's transient on top (offline, the same saturated transfer peaks at
    # 0.061-0.068 rad for a 0.05 rad command; in real time the delays of a loaded machine add
    # to it: 0.084 rad in a CI run, 0.138 at load 8), so the true tilt is bounded in the bulk,
    # and its peak only against a vehicle the limit does not hold (the default is 0.6 rad).
    res = probe.call(SetParameters, srv,
               SetParameters.Request(parameters=[_param('limits.tilt_max', 0.05)]))
    assert res.results[0].successful, res.results[0].reason
    got = probe.call(GetParameters, f'{ns}/position_controller/get_parameters',
               GetParameters.Request(names=['limits.tilt_max']))
    assert math.isclose(got.values[0].double_value, 0.05)
    tilts, commanded = [], []
    def tilt(q):
        return tilt_angle(q.x, q.y, q.z, q.w)
    probe.node.create_subscription(Odometry, truth, lambda m: tilts.append(
        tilt(m.pose.pose.orientation)), 10)
    probe.node.create_subscription(
        MultiDOFJointTrajectory, f'{ns}/attitude_setpoint', lambda m: commanded.append(
            tilt(m.points[0].transforms[0].rotation)), 10)
    goal.pose.position.x = -1.0
    goal_pub.publish(goal)
    time.sleep(3.0)
    assert len(commanded) > 100 and len(tilts) > 100, (len(commanded), len(tilts))
    assert 0.049 < max(commanded) <= 0.05 + 1e-9, max(commanded)       # reached, never passed
    assert np.percentile(tilts, 90) < 0.055, np.percentile(tilts, 90)
    assert max(tilts) < 0.25, max(tilts)


def test_failsafes_on_lost_odometry_and_nan_input(launch, probe, tmp_path):
    """Plant killed -> BLIND_HOLD then BLIND_LAND / BLIND_DESCENT; NaN odometry is dropped."""
    ns = '/rt2'
    truth = f'{ns}/ground_truth/odom'
    probe.record(Odometry, truth, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    probe.record(DiagnosticArray, f'{ns}/diagnostics')
    graph = start_graph(launch, tmp_path, ns)
    assert wait_near(probe, truth, np.array([0.0, 0.0, 1.0]), 0.05, 60.0, 1.0)

    bad = Odometry()
    bad.header.frame_id = 'odom'
    bad.pose.pose.position.x = float('nan')
    bad.pose.pose.orientation.w = 1.0
    pub = probe.node.create_publisher(Odometry, f'{ns}/odom', 10)
    assert probe.wait_for(lambda: pub.get_subscription_count() >= 2, 15.0)   # both controllers
    time.sleep(0.2)
    for _ in range(5):
        pub.publish(bad)
        time.sleep(0.05)
    assert probe.wait_for(lambda: (lambda d: d is not None and int(d['dropped_nonfinite']) >= 3)(
        probe.diagnostics(f'{ns}/diagnostics', 'position_controller')), 5.0)
    assert probe.wait_for(lambda: (lambda d: d is not None and int(d['dropped_nonfinite']) >= 3)(
        probe.diagnostics(f'{ns}/diagnostics', 'attitude_controller')), 5.0)
    assert probe.diagnostics(f'{ns}/diagnostics', 'attitude_controller')['state'] == 'NOMINAL'
    assert np.linalg.norm(latest_position(probe, truth) - [0.0, 0.0, 1.0]) < 0.1

    graph['plant_node'].stop()
    t_kill = time.monotonic()
    assert probe.wait_for(lambda: (lambda d: d is not None and d['state'] == 'BLIND_HOLD')(
        probe.diagnostics(f'{ns}/diagnostics', 'position_controller')), 3.0)
    assert probe.wait_for(lambda: (lambda d: d is not None and d['state'] == 'BLIND_DESCENT')(
        probe.diagnostics(f'{ns}/diagnostics', 'attitude_controller')), 3.0)
    assert time.monotonic() - t_kill < 3.0
    assert probe.wait_for(lambda: (lambda d: d is not None and d['state'] == 'BLIND_LAND')(
        probe.diagnostics(f'{ns}/diagnostics', 'position_controller')), 5.0)


def test_two_namespaced_vehicles_without_crosstalk(launch, probe, tmp_path):
    """/uav1 hovers at (0, 0, 1), /uav2 flies to another hover point, each tracks its own."""
    probe.record(Odometry, '/uav1/ground_truth/odom')
    probe.record(Odometry, '/uav2/ground_truth/odom')
    start_graph(launch, tmp_path, '/uav1')
    start_graph(launch, tmp_path, '/uav2', extra="""/**/trajectory:
  ros__parameters:
    hover.position: [2.0, 1.0, 1.5]
/**/plant:
  ros__parameters:
    initial.position: [2.0, 1.0, 0.0]
""")
    ok1 = wait_near(probe, '/uav1/ground_truth/odom', np.array([0.0, 0.0, 1.0]), 0.05, 90.0, 1.0)
    ok2 = wait_near(probe, '/uav2/ground_truth/odom', np.array([2.0, 1.0, 1.5]), 0.05, 60.0, 1.0)
    assert ok1 and ok2, (latest_position(probe, '/uav1/ground_truth/odom'),
                         latest_position(probe, '/uav2/ground_truth/odom'))
    time.sleep(1.0)
    p1 = latest_position(probe, '/uav1/ground_truth/odom')
    p2 = latest_position(probe, '/uav2/ground_truth/odom')
    assert np.linalg.norm(p1 - [0.0, 0.0, 1.0]) < 0.05 and np.linalg.norm(p2 - [2, 1, 1.5]) < 0.05
