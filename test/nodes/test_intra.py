"""nodes/intra.py: the in-process hand-over of a composed process, on stand-in publishers and
subscriptions (what it hands over, in which order, to whom, and when)."""

from types import SimpleNamespace

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription
from std_msgs.msg import Float64, String

from quad_fntsmc.nodes import composed, intra


class Guard:
    def __init__(self):
        self.triggered = 0

    def trigger(self):
        self.triggered += 1


class Bus:
    """A LocalBus with a stand-in node: ``publisher(...)``, ``subscribe(...)``, ``spin()``."""

    def __init__(self):
        self.bus = intra.LocalBus()
        self.guard = Guard()
        self.sent = []      # what reached "DDS"
        self.readers = 1    # subscribers in other processes that "DDS" matched
        self.bus.start(SimpleNamespace(create_guard_condition=self._guard))

    def _guard(self, callback):
        self.run_slice = callback
        return self.guard

    def publisher(self, topic, msg_type=Float64, qos=10, audience=None):
        pub = SimpleNamespace(topic_name=topic, msg_type=msg_type,
                              publish=lambda msg: self.sent.append((topic, msg)),
                              get_subscription_count=lambda: self.readers)
        return self.bus.wrap_publisher(pub, qos, audience)

    def subscribe(self, topic, callback, msg_type=Float64, qos=10, raw=False, info=False):
        kind = Subscription.CallbackType
        sub = SimpleNamespace(topic_name=topic, CallbackType=kind,
                              _callback_type=kind.WithMessageInfo if info else kind.MessageOnly)
        self.bus.add_subscription(sub, msg_type, callback, qos, raw)
        return sub

    def spin(self):
        """What the executor does on the guard: run the slices while any is pending."""
        n = 0
        while self.bus.pending():
            self.run_slice()
            n += 1
        return n


def test_a_publish_reaches_dds_and_each_local_subscription_once_from_the_executor():
    b = Bus()
    got_a, got_b = [], []
    b.subscribe('/x', got_a.append)
    b.subscribe('/x', got_b.append)
    b.subscribe('/y', lambda m: pytest.fail('another topic'))
    pub = b.publisher('/x')
    msg = Float64(data=2.5)
    pub.publish(msg)
    assert b.sent == [('/x', msg)]                 # DDS still gets it (other processes)
    assert got_a == [] and got_b == []             # never inside publish
    assert b.guard.triggered == 1
    pub.publish(Float64(data=3.5))
    assert b.guard.triggered == 1                  # one wake-up for what waits
    b.spin()
    assert [m.data for m in got_a] == [2.5, 3.5] == [m.data for m in got_b]
    assert got_a[0] is msg                         # the same object, no copy
    assert b.bus.handed_over == 4


def test_raw_and_message_sides_are_converted_by_rclpys_serializer():
    b = Bus()
    raw_got, msg_got = [], []
    b.subscribe('/x', raw_got.append, raw=True)
    b.subscribe('/x', msg_got.append)
    b.publisher('/x').publish(Float64(data=1.25))
    b.publisher('/x').publish(serialize_message(Float64(data=-4.0)))
    b.spin()
    assert [deserialize_message(r, Float64).data for r in raw_got] == [1.25, -4.0]
    assert [m.data for m in msg_got] == [1.25, -4.0]


def test_callbacks_that_publish_run_after_the_current_one_in_publish_order():
    """A chain (odometry -> setpoint -> wrench -> odometry ...) never nests: each callback
    returns before the one it fed starts, and the slice ends after SLICE_S of wall time."""
    b = Bus()
    depth, log = [0], []
    out = b.publisher('/b')

    def on_a(msg):
        depth[0] += 1
        log.append(('a', msg.data, depth[0]))
        out.publish(Float64(data=msg.data * 10))
        depth[0] -= 1

    b.subscribe('/a', on_a)
    b.subscribe('/b', lambda m: log.append(('b', m.data, depth[0])))
    a = b.publisher('/a')
    a.publish(Float64(data=1.0))
    a.publish(Float64(data=2.0))
    b.spin()
    assert log == [('a', 1.0, 1), ('a', 2.0, 1), ('b', 10.0, 0), ('b', 20.0, 0)]

    # an endless chain: one slice returns after about SLICE_S and asks for the next one
    loop = b.publisher('/loop')
    b.subscribe('/loop', lambda m: loop.publish(m))
    loop.publish(Float64(data=0.0))
    before = b.guard.triggered
    import time
    t = time.monotonic()
    b.run_slice()
    took = time.monotonic() - t
    assert intra.SLICE_S <= took < intra.SLICE_S + 0.05
    assert b.bus.pending() and b.guard.triggered == before + 1


def test_depth_and_qos_as_dds_would_have_them():
    b = Bus()
    kept, reliable = [], []
    b.subscribe('/x', kept.append, qos=QoSProfile(
        depth=2, reliability=ReliabilityPolicy.BEST_EFFORT))
    b.subscribe('/x', reliable.append, qos=QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE))
    best_effort = b.publisher('/x', qos=QoSProfile(
        depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    for k in range(5):
        best_effort.publish(Float64(data=float(k)))
    b.spin()
    assert [m.data for m in kept] == [3.0, 4.0]    # KEEP_LAST 2: the older ones dropped
    assert reliable == []                          # best effort -> reliable: no match in DDS
    assert len(b.sent) == 5


def test_a_wrong_type_a_destroyed_subscription_and_message_info():
    b = Bus()
    strings, infos, gone = [], [], []
    b.subscribe('/x', strings.append, msg_type=String)
    b.subscribe('/x', lambda m, i: infos.append(i), info=True)
    sub = b.subscribe('/x', gone.append)
    pub = b.publisher('/x')
    pub.publish(Float64(data=1.0))
    b.bus.remove_subscription(sub)
    b.spin()
    assert strings == [] and gone == []
    assert len(infos) == 1 and infos[0]['source_timestamp'] > 0
    pub.publish(Float64(data=2.0))              # the others still get what comes after
    b.spin()
    assert len(infos) == 2 and gone == []


def test_dds_is_written_only_for_other_processes_and_audiences_count_local_readers(monkeypatch):
    from rclpy.qos import DurabilityPolicy
    from quad_fntsmc.nodes.common import Audience
    monkeypatch.setattr(intra, 'READERS_PERIOD_S', 0.0)     # ask DDS at every publish
    b = Bus()
    b.readers = 0
    audience = Audience()
    volatile = b.publisher('/x', audience=audience)
    latched = b.publisher('/s', qos=QoSProfile(depth=1,
                                               durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert audience.count == 0
    sub = b.subscribe('/x', lambda m: None)
    b.subscribe('/x', lambda m: None, msg_type=String)         # another type: not reached
    assert audience.count == 1
    volatile.publish(Float64(data=1.0))
    latched.publish(Float64(data=2.0))
    assert [t for t, _m in b.sent] == ['/s']                 # no reader outside: not written
    b.readers = 1
    audience(SimpleNamespace(current_count=1))                 # DDS matched one outside
    volatile.publish(Float64(data=3.0))
    assert [t for t, _m in b.sent] == ['/s', '/x'] and audience.count == 2
    b.bus.remove_subscription(sub)
    assert audience.count == 1


def test_composed_arguments():
    assert composed.split_args(['--ros-args', '-r', '__ns:=/a']) == (
        'trajectory,position_controller,attitude_controller,plant', ['--ros-args', '-r', '__ns:=/a'])
    assert composed.split_args(['--nodes', 'plant,trajectory']) == ('plant,trajectory', [])
    classes = composed.node_classes('plant,trajectory')
    assert [c.__name__ for c in classes] == ['TrajectoryNode', 'PlantNode']  # start order
    for bad in ('plant,plant', 'plant,autopilot', ''):
        with pytest.raises(ValueError, match='at most once'):
            composed.node_classes(bad)
    with pytest.raises(ValueError, match='unknown argument'):
        composed.split_args(['--verbose'])
