"""The CDR reader/writer against rclpy's own serializer: random values, any frame ids and sequence
lengths, both directions; malformed payloads raise CdrError."""

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_fntsmc.nodes import cdr

FRAMES = [('odom', 'base_link'), ('', ''), ('map', 'uav1/base_link'), ('é', 'x' * 37)]


@pytest.mark.parametrize('frame,child', FRAMES)
def test_odometry_both_ways(frame, child):
    rng = np.random.default_rng(len(frame) + 7 * len(child))
    pose, twist = rng.normal(size=7), rng.normal(size=6)
    pcov, tcov = rng.normal(size=36), rng.normal(size=36)
    stamp = 1_234_567_891_011
    msg = deserialize_message(cdr.encode_odometry(stamp, frame, child, pose, pcov, twist, tcov),
                              Odometry)
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    assert (msg.header.frame_id, msg.child_frame_id) == (frame, child)
    assert [p.x, p.y, p.z, o.x, o.y, o.z, o.w] == pose.tolist()
    assert np.array_equal(msg.pose.covariance, pcov) and np.array_equal(msg.twist.covariance, tcov)
    assert msg.twist.twist.angular.z == twist[5]
    got = cdr.decode_odometry(serialize_message(msg))
    assert got == (stamp, frame, child, tuple(pose), tuple(twist))


@pytest.mark.parametrize('n_names,n_tf,n_vel,n_acc', [(2, 2, 2, 1), (1, 1, 0, 0), (0, 3, 3, 3)])
def test_multidof_both_ways(n_names, n_tf, n_vel, n_acc):
    rng = np.random.default_rng(n_names * 100 + n_tf)
    names = [f'joint_{i}' * (i + 1) for i in range(n_names)]
    tfs = [tuple(rng.normal(size=7)) for _ in range(n_tf)]
    vels = [tuple(rng.normal(size=6)) for _ in range(n_vel)]
    accs = [tuple(rng.normal(size=6)) for _ in range(n_acc)]
    raw = cdr.encode_multidof(5_000_000_123, 'odom', names, tfs, vels, accs,
                              time_from_start_ns=2_000_000_001)
    msg = deserialize_message(raw, MultiDOFJointTrajectory)
    assert list(msg.joint_names) == names and len(msg.points) == 1
    pt = msg.points[0]
    assert [(t.translation.x, t.rotation.w) for t in pt.transforms] == [(t[0], t[6]) for t in tfs]
    assert [v.angular.z for v in pt.velocities] == [v[5] for v in vels]
    assert len(pt.accelerations) == n_acc
    assert (pt.time_from_start.sec, pt.time_from_start.nanosec) == (2, 1)
    stamp, frame, got_names, point = cdr.decode_multidof(serialize_message(msg))
    assert (stamp, frame, got_names) == (5_000_000_123, 'odom', names)
    assert point == (tfs, vels, accs, 2_000_000_001)


@pytest.mark.parametrize('n_names,n_tf,n_vel,n_acc', [(2, 2, 2, 1), (1, 1, 0, 0), (0, 3, 3, 3),
                                                     (2, 1, 1, 1)])
def test_multidof_layouts_laid_out_once_decode_and_encode_as_field_by_field(
        n_names, n_tf, n_vel, n_acc, monkeypatch):
    """The cached-layout fast paths: every message of a known layout (rclpy's serializer and
    ours; other values, stamps and frames of the same length) decodes exactly as the
    field-by-field reader; a message of another layout of the same length falls back to it."""
    rng = np.random.default_rng(7 + n_tf)
    cdr._DECODE_LAYOUTS.clear()
    names = [f'j{i}' * (i + 2) for i in range(n_names)]
    for k in range(4):
        tfs = [tuple(rng.normal(size=7)) for _ in range(n_tf)]
        vels = [tuple(rng.normal(size=6)) for _ in range(n_vel)]
        accs = [tuple(rng.normal(size=6)) for _ in range(n_acc)]
        frame = ('odom', 'map_')[k % 2]
        ours = cdr.encode_multidof(k * 1_000_000_007, frame, names, tfs, vels, accs,
                                   time_from_start_ns=k * 3)
        msg = deserialize_message(ours, MultiDOFJointTrajectory)
        # rclpy's own bytes leave their padding unspecified: a layout of ours does not match
        # them byte for byte, they go field by field (and teach their layout)
        for payload in (ours, ours, serialize_message(msg)):
            fast, slow = cdr.decode_multidof(payload), cdr._decode_multidof(payload)
            assert fast == slow == (k * 1_000_000_007, frame, names, (tfs, vels, accs, k * 3))
    assert len(cdr._DECODE_LAYOUTS) == 1
    slow = cdr._decode_multidof(ours)                          # learns ours again
    monkeypatch.setattr(cdr, '_decode_multidof', lambda b: pytest.fail('not the fast path'))
    assert cdr.decode_multidof(ours) == slow
    monkeypatch.undo()
    # the same length, another layout: the counts differ, field by field decides
    if n_vel and n_acc == 1 and n_vel == 1:
        other = cdr.encode_multidof(1, 'odom', names, tfs, [], [accs[0], accs[0]])
        if len(other) == len(ours):
            assert cdr.decode_multidof(other)[3][1:3] == ([], [accs[0], accs[0]])
    with pytest.raises(cdr.CdrError):
        cdr.encode_multidof(0, 'odom', names, [(0.0,) * 6] * max(n_tf, 1), [], [])


def test_stamped_doubles_layouts(monkeypatch):
    """WrenchStamped / Vector3Stamped through their cached layouts: rclpy reads ours, and a
    second payload of a known layout decodes without the field-by-field reader, to the same."""
    from geometry_msgs.msg import Vector3Stamped, WrenchStamped
    cdr._STAMPED_DECODE.clear()
    for k, frame in enumerate(('base_link', 'odom', 'base_link')):
        raw = cdr.encode_wrench_stamped(k * 10 ** 9 + 5, frame, (1.0, 2.0, k + 0.5),
                                        (-1.0, 0.25, 3.0))
        msg = deserialize_message(raw, WrenchStamped)
        assert (msg.header.frame_id, msg.wrench.force.z, msg.wrench.torque.x) == (
            frame, k + 0.5, -1.0)
        want = (k * 10 ** 9 + 5, frame, (1.0, 2.0, k + 0.5, -1.0, 0.25, 3.0))
        assert cdr.decode_wrench_stamped(raw) == want
        assert cdr.decode_wrench_stamped(serialize_message(msg)) == want
    with monkeypatch.context() as m:
        m.setattr(cdr, '_Reader', lambda b: pytest.fail('not the fast path'))
        assert cdr.decode_wrench_stamped(raw) == want
    v = deserialize_message(cdr.encode_vector3_stamped(7, 'odom', (1.0, -2.0, 3.5)),
                            Vector3Stamped)
    assert (v.header.stamp.nanosec, v.header.frame_id, v.vector.y) == (7, 'odom', -2.0)


def test_clock_and_empty_trajectory():
    msg = deserialize_message(cdr.encode_clock(3_000_000_007), Clock)
    assert (msg.clock.sec, msg.clock.nanosec) == (3, 7)
    assert cdr.decode_clock(serialize_message(msg)) == 3_000_000_007
    assert cdr.decode_multidof(serialize_message(MultiDOFJointTrajectory())) == (0, '', [], None)


def test_big_endian_payload_is_read():
    """XCDR1 big endian (encapsulation 00 00): same values."""
    import struct
    body = struct.pack('>iI', 2, 5) + struct.pack('>I', 1) + b'\x00' + b'\x00' * 3 + \
        struct.pack('>I', 1) + b'\x00' + b'\x00' * 3 + struct.pack('>85d', *range(85))
    stamp, frame, child, pose, twist = cdr.decode_odometry(b'\x00\x00\x00\x00' + body)
    assert stamp == 2_000_000_005 and frame == child == ''
    assert pose == tuple(float(i) for i in range(7)) and twist[0] == 43.0


@pytest.mark.parametrize('payload', [
    b'', b'\x00\x01', b'\x07\x01\x00\x00' + bytes(800),      # bad encapsulation
    b'\x00\x01\x00\x00',                                      # no body
    b'\x00\x01\x00\x00' + bytes(8) + b'\xff\xff\xff\x7f',     # string longer than the payload
])
def test_malformed_payloads_raise(payload):
    with pytest.raises(cdr.CdrError):
        cdr.decode_odometry(payload)
    with pytest.raises(cdr.CdrError):
        cdr.decode_multidof(payload)


def test_truncated_messages_raise():
    odom = serialize_message(Odometry())
    for cut in (1, 8, 300, len(odom) - 4):
        with pytest.raises(cdr.CdrError):
            cdr.decode_odometry(odom[:-cut])
    traj = cdr.encode_multidof(0, 'odom', ['a'], [(0.0,) * 7], [(0.0,) * 6], [])
    for cut in (1, 4, 30):
        with pytest.raises(cdr.CdrError):
            cdr.decode_multidof(traj[:-cut])


# ---------------------------------------------------------------------------------------------
# fuzzing (issue 10): whatever the bytes, a decoder returns or raises CdrError, nothing else
from hypothesis import given, settings, strategies as st  # noqa: E402

_DECODERS = (cdr.decode_odometry, cdr.decode_multidof, cdr.decode_wrench_stamped,
             cdr.decode_clock, cdr.decode_header_stamp)


def _valid_payloads():
    return [serialize_message(Odometry()), serialize_message(Clock()),
            cdr.encode_wrench_stamped(5, 'base_link', (1.0, 2.0, 3.0), (0.1, 0.2, 0.3)),
            cdr.encode_multidof(7, 'odom', ['base_link', 'jerk_snap'], [(0.0,) * 7] * 2,
                                [(1.0,) * 6] * 2, [(2.0,) * 6] * 2)]


def _decode_or_cdr_error(payload):
    for decode in _DECODERS:
        try:
            decode(payload)
        except cdr.CdrError:
            pass


FUZZ = settings(max_examples=300, deadline=None, derandomize=True)


@FUZZ
@given(st.binary(max_size=1200))
def test_random_bytes_decode_or_raise_cdr_error(payload):
    _decode_or_cdr_error(payload)
    _decode_or_cdr_error(b'\x00\x01\x00\x00' + payload)       # past the encapsulation check


@FUZZ
@given(data=st.data())
def test_truncated_and_bit_flipped_payloads_decode_or_raise_cdr_error(data):
    payload = bytearray(data.draw(st.sampled_from(_valid_payloads())))
    cut = data.draw(st.integers(0, len(payload)))
    _decode_or_cdr_error(bytes(payload[:cut]))
    # flips anywhere, and more often in the first 48 bytes: the header, its frame id and the
    # first lengths and names, where a flip changes how the rest is read
    for _ in range(data.draw(st.integers(1, 8))):
        top = data.draw(st.sampled_from([len(payload), min(48, len(payload))]))
        i = data.draw(st.integers(0, top - 1))
        payload[i] ^= 1 << data.draw(st.integers(0, 7))
    _decode_or_cdr_error(bytes(payload))


@FUZZ
@given(count=st.integers(2 ** 20, 2 ** 32 - 1), where=st.sampled_from([8, 12, 16, 20, 24]))
def test_huge_counts_are_refused_not_allocated(count, where):
    """A corrupted string or sequence length must not make the decoder build a list of
    billions: the count is checked against the bytes left first."""
    import struct
    payload = bytearray(cdr.encode_multidof(7, 'odom', ['a'], [(0.0,) * 7], [(0.0,) * 6], []))
    payload[where:where + 4] = struct.pack('<I', count)
    _decode_or_cdr_error(bytes(payload))
