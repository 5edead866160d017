"""Message <-> core value-object conversions, in one place (frames: docs/interfaces.md).

World ``odom`` is ENU, body ``base_link`` is FLU, quaternions (x, y, z, w) body -> world, SI units.
Every ``*_from_msg`` returns ``None`` when a field is NaN/inf (the caller drops and counts it);
every ``*_msg`` builder is only called with finite values (the nodes guard before publishing).
"""

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (Quaternion, Transform, Twist, Vector3, Vector3Stamped,
                               WrenchStamped)
from nav_msgs.msg import Odometry
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from quad_fntsmc.core.types import AttitudeSetpoint, Reference, State

WORLD_FRAME = 'odom'
BODY_FRAME = 'base_link'
JERK_SNAP_JOINT = 'jerk_snap'


# ----- time ------------------------------------------------------------------------------------
def time_msg(t_s):
    """builtin_interfaces/Time from seconds (rounded to the nanosecond)."""
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_ns(stamp):
    """Nanoseconds of a builtin_interfaces/Time (exact integer: used as the lockstep key)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_s(stamp):
    """Seconds of a builtin_interfaces/Time."""
    return stamp_ns(stamp) * 1e-9


# ----- small geometry helpers ---------------------------------------------------------------
def rotation_matrix(q):
    """Rotation matrix body -> world of quaternion q = (x, y, z, w) (normalised here)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def yaw_quaternion(yaw):
    """(x, y, z, w) of a rotation by ``yaw`` [rad] about world +z."""
    return np.array([0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)])


def quaternion_yaw(q):
    """ZYX yaw [rad] of quaternion q = (x, y, z, w) (ENU, from +x towards +y)."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _v3(v):
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _arr3(v):
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _quat(q):
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _arr4(q):
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def finite(*arrays):
    """True when every value of every argument is finite."""
    return all(bool(np.all(np.isfinite(np.asarray(a, dtype=np.float64)))) for a in arrays)


# ----- odometry ------------------------------------------------------------------------------
def odometry_msg(state, t_s, pose_var=0.0, twist_var=0.0):
    """nav_msgs/Odometry (REP-105) of a core State: twist in base_link FLU (State v is ENU)."""
    msg = Odometry()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = BODY_FRAME
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in state.position)
    p.orientation = _quat(state.quaternion)
    v_body = rotation_matrix(state.quaternion).T @ state.velocity
    msg.twist.twist.linear = _v3(v_body)
    msg.twist.twist.angular = _v3(state.angular_velocity)
    msg.pose.covariance = _diag6(pose_var)
    msg.twist.covariance = _diag6(twist_var)
    return msg


def _diag6(var):
    var = np.broadcast_to(np.asarray(var, dtype=np.float64), (6,))
    cov = np.zeros(36)
    cov[::7] = var
    return cov


def state_from_odometry(msg):
    """Core State (velocity rotated into world ENU) or None if a field is NaN/inf or q is zero."""
    p = msg.pose.pose.position
    pos = np.array([p.x, p.y, p.z])
    q = _arr4(msg.pose.pose.orientation)
    v_body = _arr3(msg.twist.twist.linear)
    w = _arr3(msg.twist.twist.angular)
    if not finite(pos, q, v_body, w) or np.linalg.norm(q) < 1e-9:
        return None
    q = q / np.linalg.norm(q)
    return State(pos, rotation_matrix(q) @ v_body, q, w)


# ----- reference -----------------------------------------------------------------------------
def reference_msg(ref, t_s):
    """trajectory_msgs/MultiDOFJointTrajectory (one point, joints base_link + jerk_snap)."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = WORLD_FRAME
    msg.joint_names = [BODY_FRAME, JERK_SNAP_JOINT]
    pt = MultiDOFJointTrajectoryPoint()
    pt.transforms = [Transform(translation=_v3(ref.position), rotation=_quat(yaw_quaternion(ref.yaw))),
                     Transform()]
    pt.velocities = [Twist(linear=_v3(ref.velocity), angular=Vector3(z=float(ref.yaw_rate))),
                     Twist(linear=_v3(ref.jerk))]
    pt.accelerations = [Twist(linear=_v3(ref.acceleration), angular=Vector3(z=float(ref.yaw_acc))),
                        Twist(linear=_v3(ref.snap))]
    msg.points = [pt]
    return msg


def reference_from_msg(msg):
    """Core Reference from the first point (jerk/snap from joint ``jerk_snap`` if present)."""
    if not msg.points or not msg.points[0].transforms:
        return None
    pt = msg.points[0]
    tf = pt.transforms[0]
    pos = _arr3(tf.translation)
    q = _arr4(tf.rotation)
    vel = _arr3(pt.velocities[0].linear) if pt.velocities else np.zeros(3)
    yaw_rate = pt.velocities[0].angular.z if pt.velocities else 0.0
    acc = _arr3(pt.accelerations[0].linear) if pt.accelerations else np.zeros(3)
    yaw_acc = pt.accelerations[0].angular.z if pt.accelerations else 0.0
    jerk, snap = np.zeros(3), np.zeros(3)
    names = list(msg.joint_names)
    if JERK_SNAP_JOINT in names:
        i = names.index(JERK_SNAP_JOINT)
        if len(pt.velocities) > i:
            jerk = _arr3(pt.velocities[i].linear)
        if len(pt.accelerations) > i:
            snap = _arr3(pt.accelerations[i].linear)
    if not finite(pos, q, vel, acc, jerk, snap, [yaw_rate, yaw_acc]) or np.linalg.norm(q) < 1e-9:
        return None
    return Reference(pos, vel, acc, jerk, snap, quaternion_yaw(q / np.linalg.norm(q)),
                     yaw_rate, yaw_acc)


# ----- attitude setpoint -------------------------------------------------------------------
def setpoint_msg(sp, t_s):
    """MultiDOFJointTrajectory of an AttitudeSetpoint: rotation = q_d, translation = (0, 0, T)."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = WORLD_FRAME
    msg.joint_names = [BODY_FRAME]
    pt = MultiDOFJointTrajectoryPoint()
    pt.transforms = [Transform(translation=Vector3(z=float(sp.thrust)),
                               rotation=_quat(sp.quaternion))]
    pt.velocities = [Twist(angular=_v3(sp.body_rate))]
    pt.accelerations = [Twist(angular=_v3(sp.body_accel))]
    msg.points = [pt]
    return msg


def setpoint_from_msg(msg):
    """Core AttitudeSetpoint, or None if malformed / non-finite / negative thrust."""
    if not msg.points or not msg.points[0].transforms:
        return None
    pt = msg.points[0]
    thrust = pt.transforms[0].translation.z
    q = _arr4(pt.transforms[0].rotation)
    rate = _arr3(pt.velocities[0].angular) if pt.velocities else np.zeros(3)
    accel = _arr3(pt.accelerations[0].angular) if pt.accelerations else np.zeros(3)
    if not finite([thrust], q, rate, accel) or thrust < 0.0 or np.linalg.norm(q) < 1e-9:
        return None
    return AttitudeSetpoint(thrust, q / np.linalg.norm(q), rate, accel, True)


# ----- wrench ----------------------------------------------------------------------------------
def wrench_msg(thrust, torque, t_s):
    """geometry_msgs/WrenchStamped in base_link: force.z = thrust [N], torque [N m] FLU."""
    msg = WrenchStamped()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = BODY_FRAME
    msg.wrench.force.z = float(thrust)
    msg.wrench.torque = _v3(torque)
    return msg


def wrench_from_msg(msg):
    """(thrust [N], torque (3,) [N m]) or None if non-finite."""
    thrust = msg.wrench.force.z
    torque = _arr3(msg.wrench.torque)
    if not finite([thrust], torque):
        return None
    return float(thrust), torque


def vector3_msg(v, t_s, frame):
    """geometry_msgs/Vector3Stamped."""
    msg = Vector3Stamped()
    msg.header.stamp = time_msg(t_s)
    msg.header.frame_id = frame
    msg.vector = _v3(v)
    return msg
