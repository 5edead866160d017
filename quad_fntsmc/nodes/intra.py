"""In-process hand-over between the nodes of one process (``nodes.composed``), as rclcpp's
intra-process communication does it for component containers.

A message published by a node of the process to a topic that another node of the process
subscribes is handed to that subscription here, as the same object (a CDR ``bytes`` payload or
a message; converted with rclpy's serializer when one side is raw and the other is not), instead
of going through DDS and a wait set. The publish still goes to DDS for every subscriber in other
processes (``ros2 topic echo``, a recorder, the launcher's monitor). The process's DDS
participant must not also deliver it to its own readers: the composed Fast DDS profile sets
``fastdds.ignore_local_endpoints`` (``config/fastdds_udp*_composed.xml``), so the local
readers and writers stay in the ROS graph (``ros2 topic info`` counts them) but are never
matched with each other, while messages from other processes still arrive through DDS.

The hand-overs run from the executor, never inside ``publish`` (every callback runs to
completion before the next one starts, as with DDS): a publish with local subscribers triggers
the bus's guard condition, and its callback runs the waiting hand-overs, those that they queue
in turn too, for up to :data:`SLICE_S` of wall time; then it triggers itself again and the
executor serves its timers, services and DDS messages before it goes on. That works with any
rclpy executor, and it is one wait-set pass per slice where DDS costs one per message.

What a subscription gets is what DDS would give it: messages in publish order; only from a
publisher whose QoS is compatible with it (``rclpy.qos.qos_check_compatible``, as DDS matching
decides); at most the subscription's KEEP_LAST depth waiting, older ones dropped (a reader's
history). A subscription created with a message-info callback
gets a dict like rclpy's (source and received timestamps: the publish time, wall clock ns).
A message object handed over is shared by every local subscriber and the publisher, as rclcpp
hands out a const shared pointer: callbacks read it, they do not change it.
"""

import collections
import time

from rclpy.qos import DurabilityPolicy, QoSCompatibility, QoSProfile, qos_check_compatible
from rclpy.serialization import deserialize_message, serialize_message

READERS_PERIOD_S = 0.05
"""A publisher asks DDS for its matched subscribers in other processes at most this often (a
few microseconds a call); a subscriber that appears gets the stream this much later at most."""
SLICE_S = 0.005
"""Wall time the hand-overs run for before the executor serves its other entities (a lockstep
chain never runs dry: each step's wrench brings the next odometry)."""


class _Local:
    """One subscription of the process, as the bus sees it."""

    __slots__ = ('subscription', 'topic', 'msg_type', 'raw', 'callback', 'with_info', 'qos',
                 'inbox')

    def __init__(self, subscription, msg_type, callback, qos, raw):
        self.subscription = subscription
        self.topic = subscription.topic_name
        self.msg_type = msg_type
        self.raw = bool(raw)
        self.callback = callback
        self.with_info = (subscription._callback_type is
                          subscription.CallbackType.WithMessageInfo)
        self.qos = qos
        self.inbox = collections.deque(maxlen=max(1, int(qos.depth)))


class LocalBus:
    """The subscriptions of the process's nodes and the hand-overs waiting to run."""

    def __init__(self):
        self._by_topic = {}                  # topic -> [_Local]
        self._ready = collections.deque()    # one _Local per hand-over, in publish order
        self._compatible = {}                # (publisher id, _Local id) -> bool
        self._guard = None
        self._signalled = False
        self._audiences = {}                 # topic -> [(publisher id, qos, type, Audience)]
        self.handed_over = 0
        """Hand-overs run so far (deliveries to a local callback)."""

    def start(self, node):
        """Create the guard condition that runs the hand-overs, on ``node`` (a node of the
        process); what was published before runs now."""
        self._guard = node.create_guard_condition(self._run_slice)
        self._signal()

    def _signal(self):
        if self._ready and not self._signalled and self._guard is not None:
            self._signalled = True
            self._guard.trigger()

    # ----- nodes' entities ----------------------------------------------------------------
    def add_subscription(self, subscription, msg_type, callback, qos, raw):
        """Register ``subscription`` (created on a node of the process) for local hand-overs."""
        qos = qos if isinstance(qos, QoSProfile) else QoSProfile(depth=int(qos))
        local = _Local(subscription, msg_type, callback, qos, raw)
        self._by_topic.setdefault(local.topic, []).append(local)
        self._compatible.clear()
        self._count_audience(local.topic)

    def remove_subscription(self, subscription):
        """Forget ``subscription`` (destroyed); its waiting hand-overs are dropped."""
        for topic, locals_ in list(self._by_topic.items()):
            kept = [s for s in locals_ if s.subscription is not subscription]
            if kept:
                self._by_topic[topic] = kept
            else:
                del self._by_topic[topic]
        kept = [s for s in self._ready if s.subscription is not subscription]
        self._ready.clear()         # in place: the publishers hold this deque
        self._ready.extend(kept)
        self._compatible.clear()
        for topic in list(self._audiences):
            self._count_audience(topic)

    def remove_publisher(self, publisher):
        """Forget the Audience of ``publisher`` (destroyed)."""
        for topic, entries in list(self._audiences.items()):
            self._audiences[topic] = [e for e in entries if e[0] != id(publisher)]

    def _count_audience(self, topic):
        for key, qos, msg_type, audience in self._audiences.get(topic, ()):
            audience.set_local(sum(self._matches(key, qos, msg_type, local)
                                   for local in self._by_topic.get(topic, ())))

    def wrap_publisher(self, publisher, qos, audience=None):
        """Make ``publisher.publish`` also hand each message to the process's subscriptions of
        its topic (looked up at each publish: a subscription may come later). It goes to DDS
        only while a subscriber in another process is matched (a volatile sample with no reader
        is dropped by DDS anyway; a TRANSIENT_LOCAL one is always written, for late joiners; the
        count is asked every :data:`READERS_PERIOD_S`).
        ``audience``: the publisher's :class:`~quad_fntsmc.nodes.common.Audience`, whose count
        then includes the subscriptions of this process."""
        qos = qos if isinstance(qos, QoSProfile) else QoSProfile(depth=int(qos))
        to_dds = publisher.publish
        readers = publisher.get_subscription_count
        durable = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        topic = publisher.topic_name
        msg_type = publisher.msg_type
        key = id(publisher)
        by_topic, ready = self._by_topic, self._ready
        if audience is not None:
            self._audiences.setdefault(topic, []).append((key, qos, msg_type, audience))
            self._count_audience(topic)

        outside = [0, 0.0]     # subscribers in other processes, asked again from this time

        def publish(msg):
            now = time.monotonic()
            if now >= outside[1]:
                outside[0], outside[1] = readers(), now + READERS_PERIOD_S
            if durable or outside[0]:
                to_dds(msg)
            locals_ = by_topic.get(topic)
            if locals_:
                stamp_ns = time.time_ns()
                for local in locals_:
                    if self._matches(key, qos, msg_type, local):
                        local.inbox.append((msg, stamp_ns))
                        ready.append(local)
                self._signal()
        publisher.publish = publish
        return publisher

    def _matches(self, key, qos, msg_type, local):
        pair = (key, id(local))
        ok = self._compatible.get(pair)
        if ok is None:
            ok = local.msg_type is msg_type and qos_check_compatible(
                qos, local.qos)[0] != QoSCompatibility.ERROR
            self._compatible[pair] = ok
        return ok

    # ----- the executor's side ------------------------------------------------------------
    def pending(self):
        """True while hand-overs wait."""
        return bool(self._ready)

    def _run_slice(self):
        self._signalled = False
        try:
            self.run(SLICE_S)
        finally:
            self._signal()

    def run(self, max_s):
        """Run waiting hand-overs, those queued by the callbacks too, until none is left or
        ``max_s`` of wall time has passed (the executor then polls DDS, timers and services)."""
        ready = self._ready
        end = time.monotonic() + max_s
        while ready:
            local = ready.popleft()
            if not local.inbox:
                continue            # dropped by the depth of its history
            msg, stamp_ns = local.inbox.popleft()
            raw = isinstance(msg, bytes)
            if raw != local.raw:
                msg = serialize_message(msg) if local.raw else \
                    deserialize_message(msg, local.msg_type)
            self.handed_over += 1
            if local.with_info:
                local.callback(msg, {'source_timestamp': stamp_ns,
                                     'received_timestamp': stamp_ns})
            else:
                local.callback(msg)
            if time.monotonic() >= end:
                return


def composed_class(node_cls, bus):
    """A subclass of ``node_cls`` whose publishers and subscriptions go through ``bus`` as well
    as DDS (the class keeps its name: its logger and error messages read the same)."""

    class Composed(node_cls):
        def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
            pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
            events = kwargs.get('event_callbacks')
            audience = getattr(events, 'matched', None)
            return bus.wrap_publisher(pub, qos_profile, audience if hasattr(
                audience, 'set_local') else None)

        def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
            sub = super().create_subscription(msg_type, topic, callback, qos_profile, **kwargs)
            bus.add_subscription(sub, msg_type, callback, qos_profile, kwargs.get('raw', False))
            return sub

        def destroy_subscription(self, subscription):
            bus.remove_subscription(subscription)
            return super().destroy_subscription(subscription)

        def destroy_publisher(self, publisher):
            bus.remove_publisher(publisher)
            return super().destroy_publisher(publisher)

    Composed.__name__ = Composed.__qualname__ = node_cls.__name__
    Composed.__doc__ = node_cls.__doc__
    return Composed
