"""Message conversions (no ROS graph): frames, round trips through rclpy's own (de)serializer,
NaN rejection."""

import math

import numpy as np
from geometry_msgs.msg import Vector3Stamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_fntsmc.core.types import AttitudeSetpoint, Reference, State
from quad_fntsmc.nodes import conversions as C


def _state():
    yaw = 0.7
    q = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    return State([1.0, 2.0, 3.0], [1.0, 0.0, 0.5], q, [0.1, -0.2, 0.3])


def test_odometry_twist_is_in_base_link_and_round_trips():
    """REP-105: twist.linear is the body-frame (FLU) velocity; back to world ENU exactly."""
    s = _state()
    cov = C.diagonal_covariance([1, 2, 3, 4, 5, 6])
    msg = deserialize_message(C.odometry_cdr(s, 1_250_000_000, cov, cov), Odometry)
    assert msg.header.frame_id == 'odom' and msg.child_frame_id == 'base_link'
    assert msg.header.stamp.sec == 1 and msg.header.stamp.nanosec == 250_000_000
    v = msg.twist.twist.linear
    # world +x at yaw 0.7 seen from the body: (cos, -sin) in x/y
    assert np.allclose([v.x, v.y, v.z], [math.cos(0.7), -math.sin(0.7), 0.5])
    assert msg.pose.covariance[7] == 2.0 and msg.twist.covariance[35] == 6.0
    assert msg.pose.covariance[1] == 0.0
    stamp, back = C.state_from_odometry_cdr(serialize_message(msg))
    assert stamp == 1_250_000_000
    assert np.allclose(back.velocity, s.velocity, atol=1e-15)
    assert np.array_equal(back.position, s.position)
    assert np.allclose(back.quaternion, s.quaternion, atol=1e-15)


def test_odometry_from_another_publisher_is_read():
    """A MAVROS-like message (other frame ids, unnormalised quaternion) is accepted."""
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = 'map', 'uav1/base_link_frd_is_not_used'
    msg.pose.pose.position.x = 4.0
    msg.pose.pose.orientation.w = 2.0
    msg.twist.twist.linear.y = 1.5
    stamp, state = C.state_from_odometry_cdr(serialize_message(msg))
    assert stamp == 0 and state.position[0] == 4.0
    assert np.array_equal(state.quaternion, [0.0, 0.0, 0.0, 1.0])
    assert np.allclose(state.velocity, [0.0, 1.5, 0.0])


def test_reference_carries_jerk_and_snap():
    r = Reference([1, 2, 3], [0.1, 0.2, 0.3], [0.01, 0.02, 0.03], [1, 2, 3], [4, 5, 6], -2.0,
                  0.5, 0.05)
    raw = C.reference_cdr(r, 7)
    msg = deserialize_message(raw, MultiDOFJointTrajectory)
    assert list(msg.joint_names) == ['base_link', 'jerk_snap'] and len(msg.points) == 1
    assert msg.points[0].velocities[1].linear.x == 1.0       # jerk in joint 'jerk_snap'
    stamp, back = C.reference_from_cdr(serialize_message(msg))
    assert stamp == 7
    for name in ('position', 'velocity', 'acceleration', 'jerk', 'snap'):
        assert np.allclose(getattr(back, name), getattr(r, name))
    assert math.isclose(back.yaw, -2.0) and back.yaw_rate == 0.5 and back.yaw_acc == 0.05


def test_reference_without_jerk_joint_and_missing_points():
    """A plain one-joint trajectory (e.g. from a planner) is read with zero jerk/snap; a message
    with no point is rejected."""
    r = Reference([1, 2, 3], [0.1, 0.2, 0.3], [0.01, 0.02, 0.03], [1, 2, 3], [4, 5, 6], 0.3)
    msg = deserialize_message(C.reference_cdr(r, 0), MultiDOFJointTrajectory)
    msg.joint_names = ['base_link']
    pt = msg.points[0]
    pt.transforms, pt.velocities, pt.accelerations = pt.transforms[:1], pt.velocities[:1], []
    _stamp, back = C.reference_from_cdr(serialize_message(msg))
    assert np.allclose(back.velocity, r.velocity) and np.array_equal(back.jerk, np.zeros(3))
    assert np.array_equal(back.acceleration, np.zeros(3)) and math.isclose(back.yaw, 0.3)
    assert C.reference_from_cdr(serialize_message(MultiDOFJointTrajectory()))[1] is None


def test_setpoint_round_trip_and_thrust_field():
    sp = AttitudeSetpoint(15.0, [0.0, 0.1, 0.0, math.sqrt(1 - 0.01)], [0.1, 0.2, 0.3],
                          [1.0, 2.0, 3.0], True)
    msg = deserialize_message(C.setpoint_cdr(sp, 0, hold_ns=8_000_000), MultiDOFJointTrajectory)
    assert msg.points[0].transforms[0].translation.z == 15.0
    assert msg.points[0].accelerations[0].angular.z == 3.0
    assert msg.points[0].time_from_start.nanosec == 8_000_000     # how long it stands
    _stamp, (back, hold_ns) = C.setpoint_from_cdr(serialize_message(msg))
    assert hold_ns == 8_000_000
    assert back.thrust == 15.0 and np.allclose(back.quaternion, sp.quaternion)
    assert np.allclose(back.body_rate, sp.body_rate) and np.allclose(back.body_accel, sp.body_accel)


def test_wrench_and_side_streams():
    msg = deserialize_message(C.wrench_cdr(12.5, [0.1, -0.2, 0.3], 42), WrenchStamped)
    assert msg.header.frame_id == 'base_link' and msg.wrench.force.z == 12.5
    assert msg.wrench.force.x == 0.0 and msg.wrench.torque.y == -0.2
    stamp, (thrust, torque) = C.wrench_from_cdr(serialize_message(msg))
    assert stamp == 42 and thrust == 12.5 and np.array_equal(torque, [0.1, -0.2, 0.3])
    v = deserialize_message(C.vector3_cdr([1.0, 2.0, 3.0], 5, 'odom'), Vector3Stamped)
    assert v.header.frame_id == 'odom' and v.vector.z == 3.0
    assert deserialize_message(C.float64_cdr(0.25), Float64).data == 0.25


def test_non_finite_inputs_are_rejected():
    msg = deserialize_message(C.odometry_cdr(_state(), 0), Odometry)
    msg.twist.twist.angular.y = float('inf')
    assert C.state_from_odometry_cdr(serialize_message(msg))[1] is None
    msg = Odometry()
    msg.pose.pose.orientation.w = 0.0       # zero quaternion
    assert C.state_from_odometry_cdr(serialize_message(msg))[1] is None
    ref = deserialize_message(C.reference_cdr(Reference(), 0), MultiDOFJointTrajectory)
    ref.points[0].velocities[1].linear.x = float('nan')     # jerk
    assert C.reference_from_cdr(serialize_message(ref))[1] is None
    w = deserialize_message(C.wrench_cdr(10.0, [0.0, 0.0, 0.0], 0), WrenchStamped)
    w.wrench.torque.z = float('nan')
    assert C.wrench_from_cdr(serialize_message(w))[1] is None
    assert C.setpoint_from_cdr(C.setpoint_cdr(AttitudeSetpoint(-1.0), 0))[1] is None  # thrust < 0


def test_finite_rejects_any_nan_or_inf():
    good = (1.0, np.array([1.0, -2.0, 3.0]), [[0.5, 0.25], [1e6, -1e6]], np.zeros((2, 3)))
    assert C.finite(*good)
    for bad in (math.nan, math.inf, -math.inf):
        assert not C.finite(bad)
        for i in range(3):
            v = np.array([1.0, 2.0, 3.0])
            v[i] = bad
            assert not C.finite(*good, v)
        assert not C.finite([[0.0, bad]])
    assert not C.finite(np.array([math.inf, -math.inf]))     # inf - inf: NaN, still caught
