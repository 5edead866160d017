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
LAYOUTS = 32
"""Message layouts kept per cache (a stream of ever new layouts cannot grow the caches): the
graph sends every message of a stream with the same frames, names and lengths, so a layout is
laid out once, as a template to write into and a Struct to read with (field by field
otherwise, and for any payload whose bytes outside its values differ)."""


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
    if len(buf) < 12 or buf[0] != 0 or buf[1] not in (0, 1):
        return _Reader(buf).stamp_ns()      # raises the reader's CdrError
    sec, nanosec = _STAMP['<' if buf[1] == 1 else '>'].unpack_from(buf, 4)
    return sec * 1_000_000_000 + nanosec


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
# ----- a Header and n doubles: WrenchStamped, Vector3Stamped ------------------------------------
_STAMPED_ENCODE = {}    # (frame_id, n) -> (template, offset of the doubles, Struct)
_STAMPED_DECODE = {}    # (length, n) -> (order byte, offset, bytes 12..offset, frame, Struct)


def _encode_stamped(stamp_ns, frame_id, values):
    """A std_msgs/Header then ``values`` (doubles), into a template per frame id and count."""
    key = (frame_id, len(values))
    layout = _STAMPED_ENCODE.get(key)
    if layout is None:
        w = _Writer()
        w.header(0, frame_id)
        w._align(8)
        at = len(w.out)
        w.out += bytes(8 * len(values))
        if len(_STAMPED_ENCODE) >= LAYOUTS:
            _STAMPED_ENCODE.clear()
        layout = _STAMPED_ENCODE[key] = (bytes(w.out), at, _doubles('<', len(values)))
    template, at, st = layout
    buf = bytearray(template)
    STAMP_LE.pack_into(buf, 4, *divmod(int(stamp_ns), 1_000_000_000))
    st.pack_into(buf, at, *values)
    return bytes(buf)


def _decode_stamped(buf, n):
    """(stamp ns, frame_id, n doubles) of a Header then n doubles: one ``unpack_from`` for a
    payload whose bytes before the doubles are those of the last one of its length."""
    layout = _STAMPED_DECODE.get((len(buf), n))
    if layout is not None and buf[1] == layout[0] and buf[12:layout[1]] == layout[2]:
        sec, nanosec = _STAMP['<' if layout[0] == 1 else '>'].unpack_from(buf, 4)
        return sec * 1_000_000_000 + nanosec, layout[3], layout[4].unpack_from(buf, layout[1])
    r = _Reader(buf)
    stamp, frame = r.header()
    r._align(8)
    at = r.pos
    values = r.doubles(n)
    if r.pos == len(buf):
        if len(_STAMPED_DECODE) >= LAYOUTS:
            _STAMPED_DECODE.clear()
        _STAMPED_DECODE[(len(buf), n)] = (buf[1], at, bytes(buf[12:at]), frame,
                                          _doubles(r.order, n))
    return stamp, frame, values


def encode_wrench_stamped(stamp_ns, frame_id, force, torque):
    """geometry_msgs/WrenchStamped."""
    return _encode_stamped(stamp_ns, frame_id, (*force, *torque))


def decode_wrench_stamped(buf):
    """geometry_msgs/WrenchStamped -> (stamp ns, frame_id, (fx, fy, fz, tx, ty, tz))."""
    return _decode_stamped(buf, 6)


def encode_vector3_stamped(stamp_ns, frame_id, vector):
    """geometry_msgs/Vector3Stamped."""
    return _encode_stamped(stamp_ns, frame_id, tuple(vector))


def decode_vector3_stamped(buf):
    """geometry_msgs/Vector3Stamped -> (stamp ns, frame_id, (x, y, z))."""
    return _decode_stamped(buf, 3)


def encode_float64(value):
    """std_msgs/Float64."""
    w = _Writer()
    w.doubles((value,))
    return w.bytes()


# ----- trajectory_msgs/MultiDOFJointTrajectory ---------------------------------------------------
# The graph sends every MultiDOFJointTrajectory of a stream with the same frame, joint names and
# sequence lengths, so its layout is laid out once (a template and the offsets of the values;
# :data:`LAYOUTS` of them at most) and a message is one copy and a few ``pack_into`` /
# one ``unpack_from``: several times cheaper than the field-by-field writer and reader, which
# still do every other message (and raise CdrError for a malformed one).
_ENCODE_LAYOUTS = {}
_DECODE_LAYOUTS = {}
_WIDTHS = (7, 6, 6)      # doubles per transform, velocity, acceleration


def _encode_layout(frame_id, joint_names, counts):
    """(template bytes, ((offset, Struct) of each non-empty block), time_from_start offset)."""
    w = _Writer()
    w.header(0, frame_id)
    w.u32(len(joint_names))
    for name in joint_names:
        w.string(name)
    w.u32(1)
    blocks = []
    for n, width in zip(counts, _WIDTHS):
        w.u32(n)
        if n:
            w._align(8)
            blocks.append((len(w.out), _doubles('<', n * width)))
            w.out += bytes(8 * n * width)
        else:
            blocks.append(None)
    w._align(4)
    at = len(w.out)
    w.out += bytes(8)
    return bytes(w.out), tuple(blocks), at


def encode_multidof(stamp_ns, frame_id, joint_names, transforms, velocities, accelerations,
                    time_from_start_ns=0):
    """A MultiDOFJointTrajectory with one point; ``transforms`` are 7-tuples (translation,
    rotation x y z w), ``velocities`` / ``accelerations`` 6-tuples (linear, angular)."""
    seqs = (transforms, velocities, accelerations)
    key = (frame_id, tuple(joint_names), len(transforms), len(velocities), len(accelerations))
    layout = _ENCODE_LAYOUTS.get(key)
    if layout is None:
        if len(_ENCODE_LAYOUTS) >= LAYOUTS:
            _ENCODE_LAYOUTS.clear()
        layout = _ENCODE_LAYOUTS[key] = _encode_layout(frame_id, key[1], key[2:])
    template, blocks, tfs_at = layout
    buf = bytearray(template)
    STAMP_LE.pack_into(buf, 4, *divmod(int(stamp_ns), 1_000_000_000))
    for block, seq, width in zip(blocks, seqs, _WIDTHS):
        if block is not None:
            values = [x for item in seq for x in item]
            if len(values) != len(seq) * width:
                msg = f'MultiDOFJointTrajectory: items of {width} values expected, got {seq!r}'
                raise CdrError(msg)
            block[1].pack_into(buf, block[0], *values)
    STAMP_LE.pack_into(buf, tfs_at, *divmod(int(time_from_start_ns), 1_000_000_000))
    return bytes(buf)


def decode_multidof(buf):
    """MultiDOFJointTrajectory -> (stamp ns, frame_id, joint names, first point or None).

    The point is (transforms, velocities, accelerations, time_from_start ns): lists of 7- / 6- /
    6-tuples and an int.
    """
    layout = _DECODE_LAYOUTS.get(len(buf))
    if layout is not None and buf[1] == layout[0] and buf[12:layout[1]] == layout[2]:
        _order, at, _prefix, st, counts, frame, names = layout
        values = st.unpack_from(buf, at)     # count, its doubles, count, ..., tfs sec, nsec
        points, k = [], 0
        for n, width in zip(counts, _WIDTHS):
            if values[k] != n:
                break
            points.append([values[k + 1 + i * width:k + 1 + (i + 1) * width] for i in range(n)])
            k += 1 + n * width
        else:
            sec, nanosec = _STAMP['<' if layout[0] == 1 else '>'].unpack_from(buf, 4)
            return (sec * 1_000_000_000 + nanosec, frame, list(names),
                    (*points, values[k] * 1_000_000_000 + values[k + 1]))
    return _decode_multidof(buf)


def _decode_multidof(buf):
    """Field by field (:func:`decode_multidof`); learns the layout of a one-point message that
    ends where its point does."""
    r = _Reader(buf)
    stamp, frame = r.header()
    names = [r.string() for _ in range(r.count(5))]
    n_points = r.count(16)
    point = None
    if n_points:
        r._align(4)
        at = r.pos
        marks, seqs = [], []
        for element, width in zip((56, 48, 48), _WIDTHS):
            r._align(4)
            count_at = r.pos
            n = r.count(element)
            if n:
                r._align(8)
            marks.append((count_at, r.pos, n))
            seqs.append([r.doubles(width) for _ in range(n)])
        r._align(4)
        tfs_at = r.pos
        point = (*seqs, r.stamp_ns())
        if n_points == 1 and r.pos == len(buf):
            _learn_multidof(buf, r.order, at, marks, tfs_at, frame, names)
    return stamp, frame, names, point


def _learn_multidof(buf, order, at, marks, tfs_at, frame, names):
    """Keep the layout of ``buf`` for :func:`decode_multidof`: everything before the first
    count (header, names, point count) as a prefix to compare, the rest as one Struct."""
    fmt, pos, counts = [order], at, []
    for count_at, data_at, n in marks:
        fmt.append('x' * (count_at - pos) + 'I')
        fmt.append('x' * (data_at - count_at - 4))
        width = _WIDTHS[len(counts)]
        fmt.append(f'{n * width}d')
        pos = data_at + 8 * n * width
        counts.append(n)
    fmt.append('x' * (tfs_at - pos) + 'iI')
    st = struct.Struct(''.join(fmt))
    if at + st.size != len(buf):
        return
    if len(_DECODE_LAYOUTS) >= LAYOUTS:
        _DECODE_LAYOUTS.clear()
    _DECODE_LAYOUTS[len(buf)] = (buf[1], at, bytes(buf[12:at]), st, tuple(counts), frame,
                                 tuple(names))
