"""Serialized (CDR) form of the graph's high-rate messages, read and written with ``struct``.

The nodes take their high-rate streams as raw bytes (``create_subscription(..., raw=True)``) and
publish bytes (``Publisher.publish(bytes)``), both public rclpy API, instead of having rclpy build
a Python message object for every sample and convert it back to C for every publish (rclpy: about
40 us to deserialize and 10 us to serialize one nav_msgs/Odometry when hot, several times that
right after a wake-up; here: 5 and 7 us). In the lockstep graph this took the real-time factor
from 0.68x to 0.91x (``benchmarks/bench_graph.py``). Whatever rclpy or any other DDS participant
publishes is accepted (any frame ids, any sequence lengths, either byte order); what is written
here reads back field for field through rclpy's ``deserialize_message``
(``test/nodes/test_cdr.py``; padding bytes are zero here, unspecified in Fast CDR's output).

Layout rules (OMG XCDR1, as ROS 2 uses it): a 4-byte encapsulation header (``00 01 00 00`` =
little endian), then the fields in declaration order, each primitive aligned to its own size
counted from the end of the header; a string is a uint32 length including the terminating NUL,
then the bytes; a sequence is a uint32 count, then the elements; fixed arrays have no count.

Every decoder raises :class:`CdrError` for a payload that is too short or inconsistent.
"""

import struct

_LE = b'\x00\x01\x00\x00'
"""Encapsulation header written here: CDR, little endian."""


class CdrError(ValueError):
    """A byte payload that is not a well-formed CDR message of the expected type."""


_U32 = {'<': struct.Struct('<I'), '>': struct.Struct('>I')}
_STAMP = {'<': struct.Struct('<iI'), '>': struct.Struct('>iI')}
_DOUBLES = {}


def _doubles(order, n):
    key = (order, n)
    s = _DOUBLES.get(key)
    if s is None:
        s = _DOUBLES[key] = struct.Struct(f'{order}{n}d')
    return s


class _Reader:
    """Sequential reader; ``pos`` is absolute in ``buf`` (alignment counts from offset 4)."""

    __slots__ = ('buf', 'pos', 'order')

    def __init__(self, buf):
        if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
            msg = 'not a CDR payload (bad encapsulation header)'
            raise CdrError(msg)
        self.buf = buf
        self.order = '<' if buf[1] == 1 else '>'
        self.pos = 4

    def _align(self, n):
        self.pos += -(self.pos - 4) % n

    def _unpack(self, st, align):
        self._align(align)
        try:
            values = st.unpack_from(self.buf, self.pos)
        except struct.error:
            msg = f'CDR payload truncated at byte {self.pos}'
            raise CdrError(msg) from None
        self.pos += st.size
        return values

    def u32(self):
        return self._unpack(_U32[self.order], 4)[0]

    def stamp_ns(self):
        sec, nanosec = self._unpack(_STAMP[self.order], 4)
        return sec * 1_000_000_000 + nanosec

    def string(self):
        n = self.u32()
        end = self.pos + n
        if n < 1 or end > len(self.buf):
            msg = f'CDR string of length {n} at byte {self.pos} does not fit'
            raise CdrError(msg)
        text = bytes(self.buf[self.pos:end - 1]).decode('utf-8', errors='replace')
        self.pos = end
        return text

    def doubles(self, n):
        return self._unpack(_doubles(self.order, n), 8)

    def count(self, element_size):
        n = self.u32()
        if n * element_size > len(self.buf) - self.pos:
            msg = f'CDR sequence of {n} elements at byte {self.pos} does not fit'
            raise CdrError(msg)
        return n

    def header(self):
        """std_msgs/Header: (stamp ns, frame_id)."""
        return self.stamp_ns(), self.string()


class _Writer:
    """Little-endian CDR writer (alignment counts from the end of the header)."""

    __slots__ = ('out',)

    def __init__(self):
        self.out = bytearray(_LE)

    def _align(self, n):
        pad = -(len(self.out) - 4) % n
        if pad:
            self.out += bytes(pad)

    def u32(self, value):
        self._align(4)
        self.out += _U32['<'].pack(value)

    def header(self, stamp_ns, frame_id):
        self._align(4)
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.out += _STAMP['<'].pack(sec, nanosec)
        self.string(frame_id)

    def string(self, text):
        data = text.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.out += data

    def doubles(self, values):
        self._align(8)
        self.out += _doubles('<', len(values)).pack(*values)

    def bytes(self):
        return bytes(self.out)


def decode_header_stamp(buf):
    """The ``header.stamp`` [ns] of any message that starts with a std_msgs/Header."""
    return _Reader(buf).stamp_ns()


# ----- builtin_interfaces / rosgraph_msgs ------------------------------------------------------
def encode_clock(stamp_ns):
    """rosgraph_msgs/Clock."""
    w = _Writer()
    w._align(4)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    w.out += _STAMP['<'].pack(sec, nanosec)
    return w.bytes()


def decode_clock(buf):
    """rosgraph_msgs/Clock -> stamp [ns]."""
    return _Reader(buf).stamp_ns()


# ----- nav_msgs/Odometry -------------------------------------------------------------------------
def encode_odometry(stamp_ns, frame_id, child_frame_id, pose, pose_covariance, twist,
                    twist_covariance):
    """nav_msgs/Odometry; ``pose`` = (px, py, pz, qx, qy, qz, qw), ``twist`` = (vx..wz),
    covariances 36 values row-major."""
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.string(child_frame_id)
    w.doubles((*pose, *pose_covariance, *twist, *twist_covariance))
    return w.bytes()


STAMP_LE = _STAMP['<']
POSE_LE = _doubles('<', 7)
TWIST_LE = _doubles('<', 6)


def odometry_offsets(buf):
    """Byte offsets (stamp, pose, twist) of a serialized Odometry (``pack_into`` targets)."""
    r = _Reader(buf)
    r.header()
    r.string()
    r._align(8)
    return 4, r.pos, r.pos + (7 + 36) * 8


_HEADER = {'<': struct.Struct('<iII'), '>': struct.Struct('>iII')}
_POSE = {'<': _doubles('<', 7), '>': _doubles('>', 7)}
_TWIST = {'<': _doubles('<', 6), '>': _doubles('>', 6)}
_ODOM_TAIL = (7 + 36 + 6 + 36) * 8


def decode_odometry(buf):
    """nav_msgs/Odometry -> (stamp ns, frame_id, child_frame_id, pose 7-tuple, twist 6-tuple).

    (Straight-line offsets instead of the general reader: this runs for every odometry sample.)
    """
    if len(buf) < 4 or buf[0] != 0 or buf[1] not in (0, 1):
        msg = 'not a CDR payload (bad encapsulation header)'
        raise CdrError(msg)
    order = '<' if buf[1] == 1 else '>'
    try:
        sec, nanosec, n = _HEADER[order].unpack_from(buf, 4)
        at = 16
        frames = []
        for i in range(2):
            if i:
                at += -(at - 4) % 4
                (n,) = _U32[order].unpack_from(buf, at)
                at += 4
            if n < 1 or at + n > len(buf):
                msg = f'CDR string of length {n} at byte {at} does not fit'
                raise CdrError(msg)
            frames.append(bytes(buf[at:at + n - 1]).decode('utf-8', errors='replace'))
            at += n
        at += -(at - 4) % 8
        if at + _ODOM_TAIL > len(buf):
            msg = f'CDR payload truncated: Odometry needs {at + _ODOM_TAIL} bytes, has {len(buf)}'
            raise CdrError(msg)
        pose = _POSE[order].unpack_from(buf, at)
        twist = _TWIST[order].unpack_from(buf, at + 43 * 8)
    except struct.error:
        msg = 'CDR payload truncated'
        raise CdrError(msg) from None
    return sec * 1_000_000_000 + nanosec, frames[0], frames[1], pose, twist


# ----- geometry_msgs ---------------------------------------------------------------------------
def encode_wrench_stamped(stamp_ns, frame_id, force, torque):
    """geometry_msgs/WrenchStamped."""
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.doubles((*force, *torque))
    return w.bytes()


def decode_wrench_stamped(buf):
    """geometry_msgs/WrenchStamped -> (stamp ns, frame_id, (fx, fy, fz, tx, ty, tz))."""
    r = _Reader(buf)
    stamp, frame = r.header()
    return stamp, frame, r.doubles(6)


def encode_vector3_stamped(stamp_ns, frame_id, vector):
    """geometry_msgs/Vector3Stamped."""
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.doubles(tuple(vector))
    return w.bytes()


def encode_float64(value):
    """std_msgs/Float64."""
    w = _Writer()
    w.doubles((value,))
    return w.bytes()


# ----- trajectory_msgs/MultiDOFJointTrajectory ---------------------------------------------------
def encode_multidof(stamp_ns, frame_id, joint_names, transforms, velocities, accelerations,
                    time_from_start_ns=0):
    """A MultiDOFJointTrajectory with one point; ``transforms`` are 7-tuples (translation,
    rotation x y z w), ``velocities`` / ``accelerations`` 6-tuples (linear, angular)."""
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.u32(len(joint_names))
    for name in joint_names:
        w.string(name)
    w.u32(1)
    for seq in (transforms, velocities, accelerations):
        w.u32(len(seq))
        for item in seq:
            w.doubles(item)
    w._align(4)
    sec, nanosec = divmod(int(time_from_start_ns), 1_000_000_000)
    w.out += _STAMP['<'].pack(sec, nanosec)
    return w.bytes()


def decode_multidof(buf):
    """MultiDOFJointTrajectory -> (stamp ns, frame_id, joint names, first point or None).

    The point is (transforms, velocities, accelerations, time_from_start ns): lists of 7- / 6- /
    6-tuples and an int.
    """
    r = _Reader(buf)
    stamp, frame = r.header()
    names = [r.string() for _ in range(r.count(5))]
    n_points = r.count(16)
    point = None
    if n_points:
        transforms = [r.doubles(7) for _ in range(r.count(56))]
        velocities = [r.doubles(6) for _ in range(r.count(48))]
        accelerations = [r.doubles(6) for _ in range(r.count(48))]
        point = (transforms, velocities, accelerations, r.stamp_ns())
    return stamp, frame, names, point
