"""Message conversions (no ROS graph): frames, round trips, NaN rejection."""

import math

import numpy as np

from quad_fntsmc.core.types import AttitudeSetpoint, Reference, State
from quad_fntsmc.nodes import conversions as C


def _state():
    yaw = 0.7
    q = np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])
    return State([1.0, 2.0, 3.0], [1.0, 0.0, 0.5], q, [0.1, -0.2, 0.3])


def test_odometry_twist_is_in_base_link_and_round_trips():
    """REP-105: twist.linear is the body-frame (FLU) velocity; back to world ENU exactly."""
    s = _state()
    msg = C.odometry_msg(s, 1.25)
    assert msg.header.frame_id == 'odom' and msg.child_frame_id == 'base_link'
    v = msg.twist.twist.linear
    # world +x at yaw 0.7 seen from the body: (cos, -sin) in x/y
    assert np.allclose([v.x, v.y, v.z], [math.cos(0.7), -math.sin(0.7), 0.5])
    back = C.state_from_odometry(msg)
    assert np.allclose(back.velocity, s.velocity, atol=1e-15)
    assert np.array_equal(back.position, s.position)
    assert C.stamp_ns(msg.header.stamp) == 1_250_000_000


def test_reference_carries_jerk_and_snap():
    r = Reference([1, 2, 3], [0.1, 0.2, 0.3], [0.01, 0.02, 0.03], [1, 2, 3], [4, 5, 6], -2.0,
                  0.5, 0.05)
    back = C.reference_from_msg(C.reference_msg(r, 0.0))
    for name in ('position', 'velocity', 'acceleration', 'jerk', 'snap'):
        assert np.allclose(getattr(back, name), getattr(r, name))
    assert math.isclose(back.yaw, -2.0) and back.yaw_rate == 0.5 and back.yaw_acc == 0.05


def test_setpoint_round_trip_and_thrust_field():
    sp = AttitudeSetpoint(15.0, [0.0, 0.1, 0.0, math.sqrt(1 - 0.01)], [0.1, 0.2, 0.3],
                          [1.0, 2.0, 3.0], True)
    msg = C.setpoint_msg(sp, 0.0)
    assert msg.points[0].transforms[0].translation.z == 15.0
    back = C.setpoint_from_msg(msg)
    assert back.thrust == 15.0 and np.allclose(back.quaternion, sp.quaternion)
    assert np.allclose(back.body_rate, sp.body_rate) and np.allclose(back.body_accel, sp.body_accel)


def test_non_finite_inputs_are_rejected():
    msg = C.odometry_msg(_state(), 0.0)
    msg.twist.twist.angular.y = float('inf')
    assert C.state_from_odometry(msg) is None
    ref = C.reference_msg(Reference(), 0.0)
    ref.points[0].velocities[1].linear.x = float('nan')     # jerk
    assert C.reference_from_msg(ref) is None
    w = C.wrench_msg(10.0, [0.0, 0.0, 0.0], 0.0)
    w.wrench.torque.z = float('nan')
    assert C.wrench_from_msg(w) is None
    sp = C.setpoint_msg(AttitudeSetpoint(-1.0), 0.0)
    assert C.setpoint_from_msg(sp) is None                 # negative thrust
