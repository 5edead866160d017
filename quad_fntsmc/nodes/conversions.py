"""Message <-> core value-object conversions, in one place (frames: docs/interfaces.md).

World ``odom`` is ENU, body ``base_link`` is FLU, quaternions (x, y, z, w) body -> world, SI units.
The high-rate streams are handled in serialized form (:mod:`quad_fntsmc.nodes.cdr`): every
``*_from_cdr`` returns ``(stamp ns, value)`` with value ``None`` when a field is NaN/inf or
beyond :data:`MAX_ABS` (the caller drops and counts it) and raises
:class:`~quad_fntsmc.nodes.cdr.CdrError` for a malformed payload; every ``*_cdr`` builder is
only called with finite values (the nodes guard before publishing) and returns the bytes to
publish.
"""

import math

import numpy as np
from builtin_interfaces.msg import Time

from quad_fntsmc.core import layout as L
from quad_fntsmc.core.types import AttitudeSetpoint, Reference, State
from quad_fntsmc.nodes import cdr

WORLD_FRAME = 'odom'
BODY_FRAME = 'base_link'
JERK_SNAP_JOINT = 'jerk_snap'
MAX_ABS = 1e9
"""Largest magnitude an inbound field may have (SI units). No quantity of the graph's streams
comes near it (positions of an Earth-sized frame are 1e7 m; velocities, accelerations, jerk,
snap, rates, thrust and torque are orders of magnitude below), so a larger value is garbage (a
corrupted message, a unit or type mix-up) and is dropped as a NaN is. It also keeps the core's
arithmetic away from overflow: an odometry velocity of 1e308, finite, made the position half's
internal terms inf and left NaN in its memory (its rate feed-forward filter), so every later
output was invalid; a quaternion of components past ~1e154 overflowed its norm and reached the
core as (0, 0, 0, 0)."""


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
    x, y, z, w = q.tolist() if type(q) is np.ndarray else q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _arr3(v):
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _arr4(q):
    return np.array([q.x, q.y, q.z, q.w], dtype=np.float64)


def finite(*arrays):
    """True when every value of every argument (scalars, arrays, nested sequences) is finite.

    One float sum per argument (a NaN or inf anywhere makes it non-finite): a few hundred ns for
    the small vectors of the hot paths, against microseconds for ``np.isfinite(a).all()``.
    Values so large that their sum overflows (beyond ~1e307) count as not finite too."""
    for a in arrays:
        kind = type(a)
        if kind is float:
            if not math.isfinite(a):
                return False
        elif kind is np.ndarray and a.dtype.kind == 'f':
            if not math.isfinite(sum(a.ravel().tolist())):
                return False
        elif not math.isfinite(sum(np.ravel(np.asarray(a, dtype=np.float64)).tolist())):
            return False
    return True


# ----- odometry ------------------------------------------------------------------------------
def diagonal_covariance(var):
    """36 row-major values with ``var`` (scalar or 6 values) on the diagonal."""
    var = np.broadcast_to(np.asarray(var, dtype=np.float64), (6,))
    cov = np.zeros(36)
    cov[::7] = var
    return tuple(cov.tolist())


ZERO_COVARIANCE = diagonal_covariance(0.0)


def odometry_cdr(state, stamp_ns, pose_covariance=ZERO_COVARIANCE,
                 twist_covariance=ZERO_COVARIANCE):
    """nav_msgs/Odometry (REP-105) of a core State: twist in base_link FLU (State v is ENU)."""
    return OdometryWriter(pose_covariance, twist_covariance)(state.to_meas(), stamp_ns)


class OdometryWriter:
    """nav_msgs/Odometry (REP-105) bytes of core.layout state arrays (twist in base_link FLU,
    the array's velocity is world ENU): frames and covariances are laid out once; a call writes
    the stamp and the 13 pose/twist values into a copy (about a microsecond; the plant calls it
    every step)."""

    def __init__(self, pose_covariance=ZERO_COVARIANCE, twist_covariance=ZERO_COVARIANCE):
        self._buf = bytearray(cdr.encode_odometry(0, WORLD_FRAME, BODY_FRAME, (0.0,) * 7,
                                                  pose_covariance, (0.0,) * 6, twist_covariance))
        self._stamp_at, self._pose_at, self._twist_at = cdr.odometry_offsets(self._buf)

    def __call__(self, x, stamp_ns):
        """The bytes for state array ``x`` (P, V world, Q, W) at ``stamp_ns``; None if a value is
        not finite."""
        px, py, pz, vx, vy, vz, qx, qy, qz, qw, wx, wy, wz = x[:13].tolist()
        # body velocity = conj(q) * v * q: v + w t + q_v x t, q_v = -(qx, qy, qz), t = 2 q_v x v
        tx = 2.0 * (vy * qz - vz * qy)
        ty = 2.0 * (vz * qx - vx * qz)
        tz = 2.0 * (vx * qy - vy * qx)
        bx = vx + qw * tx - (qy * tz - qz * ty)
        by = vy + qw * ty - (qz * tx - qx * tz)
        bz = vz + qw * tz - (qx * ty - qy * tx)
        if not math.isfinite(px + py + pz + qx + qy + qz + qw + bx + by + bz + wx + wy + wz):
            return None
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        cdr.STAMP_LE.pack_into(self._buf, self._stamp_at, sec, nanosec)
        cdr.POSE_LE.pack_into(self._buf, self._pose_at, px, py, pz, qx, qy, qz, qw)
        cdr.TWIST_LE.pack_into(self._buf, self._twist_at, bx, by, bz, wx, wy, wz)
        return bytes(self._buf)


def _all_finite(values):
    """Finite floats within +-MAX_ABS (a tuple of floats: one sum, one max, one min; a NaN fails
    the sum, which max and min may pass over)."""
    return math.isfinite(sum(values)) and max(values) <= MAX_ABS and min(values) >= -MAX_ABS


def within(*arrays):
    """:func:`finite`, and every value within +-MAX_ABS (an inbound message's fields)."""
    return finite(*arrays) and all(
        float(np.max(np.abs(np.asarray(a, dtype=np.float64)), initial=0.0)) <= MAX_ABS
        for a in arrays)


_LAST_ODOMETRY = [None, None]
"""The last payload :func:`state_from_odometry_cdr` decoded and its result: the nodes of one
process (``nodes/intra.py``) are handed the same ``bytes`` object, decoded once."""


def state_from_odometry_cdr(buf):
    """(stamp ns, core State with velocity rotated into world ENU); State None if a field is
    NaN/inf or beyond +-MAX_ABS, or the quaternion is zero. (The State is immutable: the same
    one is returned for the same payload object.)"""
    if buf is _LAST_ODOMETRY[0]:
        return _LAST_ODOMETRY[1]
    result = _state_from_odometry_cdr(buf)
    if type(buf) is bytes:
        _LAST_ODOMETRY[:] = buf, result
    return result


def _state_from_odometry_cdr(buf):
    stamp, _frame, _child, pose, twist = cdr.decode_odometry(buf)
    px, py, pz, qx, qy, qz, qw = pose
    bx, by, bz, wx, wy, wz = twist
    if not math.isfinite(px + py + pz + qx + qy + qz + qw + bx + by + bz + wx + wy + wz) or \
            max(max(pose), max(twist)) > MAX_ABS or min(min(pose), min(twist)) < -MAX_ABS:
        return stamp, None
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if norm < 1e-9:
        return stamp, None
    if abs(norm - 1.0) > 1e-12:     # a unit quaternion passes bit for bit (lockstep = offline)
        qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    # world velocity = q * v_body * conj(q): v + w t + q_v x t with t = 2 q_v x v
    tx, ty, tz = 2.0 * (qy * bz - qz * by), 2.0 * (qz * bx - qx * bz), 2.0 * (qx * by - qy * bx)
    return stamp, State.from_array(np.array((px, py, pz, bx + qw * tx + qy * tz - qz * ty,
                                             by + qw * ty + qz * tx - qx * tz,
                                             bz + qw * tz + qx * ty - qy * tx,
                                             qx, qy, qz, qw, wx, wy, wz)))


# ----- reference -----------------------------------------------------------------------------
def reference_cdr(ref, stamp_ns, hold_ns=0):
    """MultiDOFJointTrajectory (one point, joints base_link + jerk_snap) of a core Reference;
    time_from_start = ``hold_ns``, how long after its stamp the sample stands (until the next
    one; 0 = unknown)."""
    (px, py, pz, vx, vy, vz, ax, ay, az, jx, jy, jz, sx, sy, sz, yaw, yaw_rate,
     yaw_acc) = ref.to_array().tolist()[:L.REF_SIZE]
    qz, qw = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    return cdr.encode_multidof(
        stamp_ns, WORLD_FRAME, (BODY_FRAME, JERK_SNAP_JOINT),
        ((px, py, pz, 0.0, 0.0, qz, qw), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)),
        ((vx, vy, vz, 0.0, 0.0, yaw_rate), (jx, jy, jz, 0.0, 0.0, 0.0)),
        ((ax, ay, az, 0.0, 0.0, yaw_acc), (sx, sy, sz, 0.0, 0.0, 0.0)),
        time_from_start_ns=hold_ns)


def reference_from_cdr(buf):
    """(stamp ns, core Reference) from the first point (jerk/snap from joint ``jerk_snap`` if
    present); Reference None if malformed (no point/transform), non-finite, beyond +-MAX_ABS or
    q is zero."""
    stamp, held = reference_held_from_cdr(buf)
    return stamp, None if held is None else held[0]


def reference_held_from_cdr(buf):
    """(stamp ns, (core Reference, hold ns = time_from_start)) as :func:`reference_from_cdr`;
    the value is None where that Reference is."""
    stamp, _frame, names, point = cdr.decode_multidof(buf)
    if point is None or not point[0]:
        return stamp, None
    transforms, vels, accs, hold_ns = point
    tf = transforms[0]
    vel = vels[0] if vels else (0.0,) * 6
    acc = accs[0] if accs else (0.0,) * 6
    jerk = snap = (0.0,) * 6
    if JERK_SNAP_JOINT in names:
        i = names.index(JERK_SNAP_JOINT)
        jerk = vels[i] if len(vels) > i else jerk
        snap = accs[i] if len(accs) > i else snap
    if not all(_all_finite(x) for x in (tf, vel, acc, jerk, snap)):
        return stamp, None
    q = tf[3:]
    if math.sqrt(sum(c * c for c in q)) < 1e-9:
        return stamp, None
    return stamp, (Reference.from_array(np.array((*tf[:3], *vel[:3], *acc[:3], *jerk[:3],
                                                  *snap[:3], quaternion_yaw(q), vel[5],
                                                  acc[5]))), hold_ns)


# ----- attitude setpoint -------------------------------------------------------------------
def setpoint_cdr(sp, stamp_ns, hold_ns=0):
    """MultiDOFJointTrajectory of an AttitudeSetpoint: rotation = q_d, translation = (0, 0, T),
    velocities[0].angular = body rate, accelerations[0].angular = body acceleration,
    time_from_start = ``hold_ns``, how long after its stamp the setpoint stands (lockstep: until
    the position loop's next period; 0 = one step)."""
    qx, qy, qz, qw = sp.quaternion.tolist()
    rx, ry, rz = sp.body_rate.tolist()
    ax, ay, az = sp.body_accel.tolist()
    return cdr.encode_multidof(
        stamp_ns, WORLD_FRAME, (BODY_FRAME,),
        ((0.0, 0.0, float(sp.thrust), qx, qy, qz, qw),), ((0.0, 0.0, 0.0, rx, ry, rz),),
        ((0.0, 0.0, 0.0, ax, ay, az),), time_from_start_ns=hold_ns)


def setpoint_from_cdr(buf):
    """(stamp ns, (core AttitudeSetpoint, hold ns)); value None if malformed, non-finite, beyond
    +-MAX_ABS, negative thrust or a zero quaternion."""
    stamp, _frame, _names, point = cdr.decode_multidof(buf)
    if point is None or not point[0]:
        return stamp, None
    transforms, vels, accs, hold_ns = point
    tf = transforms[0]
    rate = vels[0][3:] if vels else (0.0,) * 3
    accel = accs[0][3:] if accs else (0.0,) * 3
    thrust = tf[2]
    if not (_all_finite(tf) and _all_finite(rate) and _all_finite(accel)) or thrust < 0.0:
        return stamp, None
    q = np.array(tf[3:])
    norm = math.sqrt(float(q @ q))
    if norm < 1e-9:
        return stamp, None
    return stamp, (AttitudeSetpoint(thrust, q / norm, np.array(rate), np.array(accel), True),
                   max(int(hold_ns), 0))


# ----- wrench ----------------------------------------------------------------------------------
def wrench_cdr(thrust, torque, stamp_ns):
    """geometry_msgs/WrenchStamped in base_link: force.z = thrust [N], torque [N m] FLU."""
    return cdr.encode_wrench_stamped(stamp_ns, BODY_FRAME, (0.0, 0.0, float(thrust)),
                                     (float(torque[0]), float(torque[1]), float(torque[2])))


def wrench_from_cdr(buf):
    """(stamp ns, (thrust [N], torque (3,) [N m])); value None if non-finite or beyond
    +-MAX_ABS."""
    stamp, _frame, w = cdr.decode_wrench_stamped(buf)
    if not _all_finite(w):
        return stamp, None
    return stamp, (w[2], np.array(w[3:]))


# ----- side streams ----------------------------------------------------------------------------
def vector3_cdr(v, stamp_ns, frame):
    """geometry_msgs/Vector3Stamped."""
    return cdr.encode_vector3_stamped(stamp_ns, frame, (float(v[0]), float(v[1]), float(v[2])))


def float64_cdr(value):
    """std_msgs/Float64."""
    return cdr.encode_float64(float(value))


# ----- visualisation -------------------------------------------------------------------------
def path_msg(positions, yaws, times_s, frame):
    """nav_msgs/Path of positions (n, 3) [m] with yaw-only orientations (n,) [rad], each pose
    stamped with its time [s]."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    msg = Path()
    msg.header.frame_id = frame
    msg.header.stamp = time_msg(float(times_s[0]))
    for p, yaw, t in zip(positions.tolist(), np.asarray(yaws).tolist(),
                         np.asarray(times_s).tolist()):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.header.stamp = time_msg(t)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
        pose.pose.orientation.z, pose.pose.orientation.w = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
        msg.poses.append(pose)
    return msg
