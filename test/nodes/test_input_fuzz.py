"""Fuzzing the ROS inputs of running node processes (issue 10, item 3).

The four nodes run as processes (``NodeProcess``), each alone in a namespace of its own, started
once for the module; this process plays every input each of them subscribes to and records
every output. A bad input goes in, then (flow control: one message in flight, so the nodes'
5-deep best-effort readers never overflow) a good *marker* input whose answer shows that the node
has taken everything before it: a controller (``trigger: odom``) answers each new odometry with
an output stamped with it; the lockstep trajectory answers a ``/clock`` tick that restarts its
grid with the reference stamped with it; the real-time plant steps on its own (its odometry of
a step after a command). Checked:

* the process is still running after every input;
* no output message of any node (every one received, every float field) is NaN/inf;
* the counters of its ``diagnostics`` (``dropped_nonfinite``, ``dropped_malformed``,
  ``dropped_stale``, ``invalid_outputs``) move by exactly the number of inputs of each kind
  sent, and an input that must be accepted is (a controller answers it, the trajectory
  republishes its path, the plant's vehicle keeps hovering on it);
* what the accepted inputs command stays what they say (the controllers' outputs near hover,
  the trajectory's references inside the goals' box): garbage that leaked through would show;
* an input that stays bad past its timeout puts the controller into its documented failsafe
  (docs/interfaces.md, "Failsafes"), with the failsafe's numbers, and good input brings it back.

Documented leniency, asserted as such: the stream decoders accept any ``frame_id`` /
``child_frame_id`` (docs/architecture.md, test_conversions: a MAVROS-like odometry is read),
any stamp on a reference or setpoint, a stamp earlier than the previous one on odometry (a
source that restarted), unnormalised quaternions (normalised) and NaN in a field the node does
not read (covariances, unread joints); ``goal_pose`` / ``waypoints`` outside ``odom``/``map``
are dropped.
"""

import array
import collections
import concurrent.futures
import itertools
import math
import os
import threading
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import (PoseStamped, Transform, Twist, Vector3Stamped,
                               WrenchStamped)
from hypothesis import HealthCheck, Phase, given, settings, strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker

from conftest import CONFIG, NodeProcess, Probe, write_params

from quad_fntsmc.core.types import Reference
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.nodes import cdr, conversions as C, diagnostics as D, qos

MS = 1_000_000
PERIOD_NS = 10 * MS
"""The controllers' loops run at 100 Hz (``trigger: odom``: at most one output per 7.5 ms of
odometry stamps; in a failsafe the loop's timer publishes at that rate)."""
TICK_NS = 10 * MS
"""The trajectory's reference period (100 Hz)."""
MAX_TICK_NS = (2**31 - 2) * 10**9
"""The latest stamp a builtin_interfaces/Time holds (int32 seconds)."""
PLANT_PERIOD_NS = 10 * MS
"""The plant steps at 100 Hz."""
HOVER = VehicleParams().hover_thrust
LAND = 0.9 * HOVER          # land_thrust_factor in the params file
ODOM_TIMEOUT_S = 0.5
HOLD_TIME_S = 0.4
BOX_M = 50.0
"""Accepted goals and waypoints lie inside +-BOX_M (the references must stay near it)."""

PARAMS = f"""
/**:
  ros__parameters:
    lockstep: false
    use_sim_time: false
/**/position_controller:
  ros__parameters:
    rate_hz: 100.0
    trigger: odom
    hold_time_s: {HOLD_TIME_S}
/**/attitude_controller:
  ros__parameters:
    rate_hz: 100.0
/**/plant:
  ros__parameters:
    control_rate_hz: 100.0
    physics_rate_hz: 1000.0
    publish_clock: false
/**/trajectory:
  ros__parameters:
    lockstep: true
    anchor: odom
    rate_hz: 100.0
"""
"""Real time (the position loop on each odometry, so that it answers every one), except the
trajectory: lockstep, stepped by this process's ``/clock`` (its raw ``/clock`` input exists
only in lockstep); ``anchor: odom`` gives it its raw ``odom`` input."""

NODES = {'pos': ('position_controller_node', '/fz_pos', 'position_controller'),
         'att': ('attitude_controller_node', '/fz_att', 'attitude_controller'),
         'plant': ('plant_node', '/fz_plant', 'plant'),
         'traj': ('trajectory_node', '/fz_traj', 'trajectory')}
"""key: (module, namespace, node name)."""
OUTPUTS = {
    'pos': [(MultiDOFJointTrajectory, 'attitude_setpoint'),
            (Vector3Stamped, 'position_controller/rbfnn/estimate'),
            (Vector3Stamped, 'position_controller/sliding_surface'),
            (Float64, 'position_controller/rbfnn/weight_norm')],
    'att': [(WrenchStamped, 'wrench_cmd'), (Vector3Stamped, 'attitude_controller/rbfnn/estimate'),
            (Vector3Stamped, 'attitude_controller/sliding_surface'),
            (Float64, 'attitude_controller/rbfnn/weight_norm')],
    'plant': [(Odometry, 'odom'), (Odometry, 'ground_truth/odom'), (Marker, 'plant/marker'),
              (Path, 'plant/track')],
    'traj': [(MultiDOFJointTrajectory, 'reference'), (Path, 'trajectory/path')],
}
"""Every output topic with float fields (relative to the node's namespace); subscribing to the
side streams makes the nodes publish them. (``diagnostics`` and ``plant/status`` are strings.)"""
INPUTS = {'pos': [(Odometry, 'odom'), (MultiDOFJointTrajectory, 'reference')],
          'att': [(Odometry, 'odom'), (MultiDOFJointTrajectory, 'attitude_setpoint')],
          'plant': [(WrenchStamped, 'wrench_cmd')],
          'traj': [(Odometry, 'odom'), (PoseStamped, 'goal_pose'), (Path, 'waypoints'),
                   (Clock, '/clock')]}
"""Every topic each node subscribes to in this configuration."""
COUNTERS = {'pos': ('dropped_nonfinite', 'dropped_malformed', 'dropped_stale', 'invalid_outputs'),
            'att': ('dropped_nonfinite', 'dropped_malformed', 'dropped_stale', 'invalid_outputs'),
            'plant': ('dropped_nonfinite', 'dropped_malformed'),
            'traj': ('dropped_nonfinite',)}
COUNTER_OF = {'nonfinite': 'dropped_nonfinite', 'malformed': 'dropped_malformed',
              'stale': 'dropped_stale'}
"""How each kind of drop is counted (the trajectory has one counter for all of them)."""

NAN, INF = math.nan, math.inf
FUZZ = dict(deadline=None, derandomize=True, database=None, phases=[Phase.generate],
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
"""No shrinking: the nodes keep their state between examples, so a failure is reported as the
example that met it, not as a smaller one replayed against a node in another state."""


# ----- messages ------------------------------------------------------------------------------
def _time(ns):
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def _duration(ns):
    return Duration(sec=ns // 10**9, nanosec=ns % 10**9)


def _stamp(msg):
    return C.stamp_ns(msg.header.stamp)


def good_odom(stamp):
    m = Odometry()
    m.header.stamp, m.header.frame_id, m.child_frame_id = _time(stamp), 'odom', 'base_link'
    m.pose.pose.position.z = 1.0
    m.pose.pose.orientation.w = 1.0
    return m


def _transform(z=0.0):
    t = Transform()
    t.translation.z = z
    t.rotation.w = 1.0
    return t


def good_reference(stamp, hold_ns=TICK_NS):
    """Hover at (0, 0, 1), yaw 0, with the jerk_snap joint (as the trajectory sends it)."""
    m = MultiDOFJointTrajectory()
    m.header.stamp, m.header.frame_id = _time(stamp), 'odom'
    m.joint_names = ['base_link', 'jerk_snap']
    p = MultiDOFJointTrajectoryPoint()
    p.transforms, p.velocities, p.accelerations = [_transform(1.0), _transform()], \
        [Twist(), Twist()], [Twist(), Twist()]
    p.time_from_start = _duration(hold_ns)
    m.points = [p]
    return m


def good_setpoint(stamp, hold_ns=TICK_NS):
    """Level, hover thrust."""
    m = MultiDOFJointTrajectory()
    m.header.stamp, m.header.frame_id = _time(stamp), 'odom'
    m.joint_names = ['base_link']
    p = MultiDOFJointTrajectoryPoint()
    p.transforms, p.velocities, p.accelerations = [_transform(HOVER)], [Twist()], [Twist()]
    p.time_from_start = _duration(hold_ns)
    m.points = [p]
    return m


def good_wrench(stamp):
    m = WrenchStamped()
    m.header.stamp, m.header.frame_id = _time(stamp), 'base_link'
    m.wrench.force.z = HOVER
    return m


def good_goal(x=0.0, y=0.0, z=1.0):
    m = PoseStamped()
    m.header.frame_id = 'odom'
    m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
    m.pose.orientation.w = 1.0
    return m


def _parts(path):
    out = []
    for token in path.split('.'):
        name, *index = token.replace(']', '').split('[')
        out += [name, *(int(i) for i in index)]
    return out


def assign(msg, path, value):
    """Set the field ``path`` (e.g. ``points[0].velocities[1].linear.x``) of ``msg``."""
    *parents, last = _parts(path)
    obj = msg
    for p in parents:
        obj = obj[p] if isinstance(p, int) else getattr(obj, p)
    if isinstance(last, int):
        obj[last] = value
    else:
        setattr(obj, last, value)


def _xyz(prefix, axes='xyz'):
    return [f'{prefix}.{a}' for a in axes]


def _twist(prefix):
    return _xyz(f'{prefix}.linear') + _xyz(f'{prefix}.angular')


def _tf(prefix):
    return _xyz(f'{prefix}.translation') + _xyz(f'{prefix}.rotation', 'xyzw')


ODOM_READ = _xyz('pose.pose.position') + _xyz('pose.pose.orientation', 'xyzw') + \
    _twist('twist.twist')
ODOM_UNREAD = [f'pose.covariance[{i}]' for i in range(36)] + \
    [f'twist.covariance[{i}]' for i in range(36)]
ODOM_Q = _xyz('pose.pose.orientation', 'xyzw')
REF_READ = _tf('points[0].transforms[0]') + [
    f for j in (0, 1) for f in _twist(f'points[0].velocities[{j}]') +
    _twist(f'points[0].accelerations[{j}]')]
REF_UNREAD = _tf('points[0].transforms[1]')
REF_Q = _xyz('points[0].transforms[0].rotation', 'xyzw')
SP_READ = _tf('points[0].transforms[0]') + _xyz('points[0].velocities[0].angular') + \
    _xyz('points[0].accelerations[0].angular')
SP_UNREAD = _xyz('points[0].velocities[0].linear') + _xyz('points[0].accelerations[0].linear')
WRENCH_READ = _xyz('wrench.force') + _xyz('wrench.torque')
GOAL_READ = _xyz('pose.position') + _xyz('pose.orientation', 'xyzw')
"""The float fields each decoder reads (a bad value there drops the message) and the ones it
does not read (a bad value there changes nothing)."""
BAD = [NAN, INF, -INF, 1e30, -1e300, 1.7976931348623157e308, -1e12, 1e154]
"""The sweeps put these into the fields in turn (absurd: |x| >= 1e12; conversions.MAX_ABS)."""

bad_value = st.sampled_from([NAN, INF, -INF]) | st.floats(
    1e12, 1.7976931348623157e308).flatmap(lambda v: st.sampled_from([v, -v]))
frame_text = st.text(st.characters(blacklist_characters='\x00'), max_size=40)
q_scale = st.floats(1e-6, 1e6).flatmap(lambda v: st.sampled_from([v, -v]))
past_s = st.integers(1, 10**9)
future_s = st.integers(1, 3 * 10**8)         # an int32 second count from now (2026) on


# ----- recording -------------------------------------------------------------------------------
def nonfinite_fields(msg, path=''):
    """Paths of every NaN/inf float in ``msg`` (every field, recursively)."""
    out = []
    for name in msg.get_fields_and_field_types():
        _collect(getattr(msg, name), f'{path}.{name}' if path else name, out)
    return out


def _collect(value, path, out):
    if isinstance(value, float):
        if not math.isfinite(value):
            out.append(path)
    elif hasattr(value, 'get_fields_and_field_types'):
        out += nonfinite_fields(value, path)
    elif isinstance(value, (np.ndarray, array.array)):        # float arrays and sequences
        a = np.asarray(value)
        if a.dtype.kind == 'f' and not np.isfinite(a).all():
            out += [f'{path}[{i}]' for i in np.flatnonzero(~np.isfinite(a))]
    elif isinstance(value, list):                              # sequences of messages
        for i, item in enumerate(value):
            _collect(item, f'{path}[{i}]', out)


class Output:
    """Every message on one output topic. Kept as received (raw bytes, the stamp read off the
    header): under load a callback that deserialized and walked every message left this process
    behind the nodes, whose reliable publishers then blocked. :meth:`check` deserializes (rclpy)
    and checks every field of what came since the last check."""

    def __init__(self, node, msg_type, topic):
        self.topic, self.msg_type = topic, msg_type
        self.header = 'header' in msg_type.get_fields_and_field_types()
        self.cond = threading.Condition()
        self.raw = []                       # serialized messages, in arrival order
        self.objs = []                      # the deserialized ones (as far as asked for)
        self.checked = 0
        self.by_stamp = collections.Counter()
        self.newest = -2**63                # the latest stamp
        self.bad = []
        self.sub = node.create_subscription(
            msg_type, topic, self._on_msg,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE), raw=True)

    def _on_msg(self, data):
        stamp = cdr.decode_header_stamp(data) if self.header else None
        with self.cond:
            self.raw.append(data)
            if stamp is not None:
                self.by_stamp[stamp] += 1
                self.newest = max(self.newest, stamp)
            self.cond.notify_all()

    def __len__(self):
        with self.cond:
            return len(self.raw)

    def wait(self, predicate, timeout=5.0):
        with self.cond:
            return self.cond.wait_for(predicate, timeout)

    def count(self, stamp):
        with self.cond:
            return self.by_stamp[stamp]

    def since(self, index):
        """The messages from the ``index``-th on (deserialized)."""
        with self.cond:
            raw = self.raw[len(self.objs):]
        self.objs += [deserialize_message(b, self.msg_type) for b in raw]
        return self.objs[index:]

    def check(self):
        """Every float field of every message since the last check; returns the bad ones."""
        msgs = self.since(self.checked)
        self.checked += len(msgs)
        self.bad += [f for f in (nonfinite_fields(m) for m in msgs) if f]
        return self.bad


class Rig:
    """The node processes, this process's publishers and recordings, and the counters each
    node must report (``expected``)."""

    def __init__(self, probe, procs):
        self.probe, self.procs = probe, procs
        node = probe.node
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {(k, topic): node.create_publisher(t, self.topic(k, topic), qos)
                     for k, inputs in INPUTS.items() for t, topic in inputs}
        self.out = {(k, topic): Output(node, t, self.topic(k, topic))
                    for k, outputs in OUTPUTS.items() for t, topic in outputs}
        for k in NODES:
            probe.record(DiagnosticArray, self.diag_topic(k))
        self.expected = {k: dict.fromkeys(COUNTERS[k], 0) for k in NODES}
        self.synced = dict.fromkeys(NODES, True)
        self.clock_ns = 0               # the latest odometry stamp issued
        self.issued = {'pos': set(), 'att': set()}      # every odometry stamp issued
        self.last_input_ns = 0          # the latest reference / setpoint stamp
        self.lock = threading.Lock()    # (the failsafe test runs both controllers at once)
        self.odom_stamp = {'pos': None, 'att': None}    # a controller's last accepted odometry
        self.tick_ns = None             # the trajectory's last marker tick
        self.max_tick = None            # the latest tick sent
        self.marker_wall = {}           # wall time [ns] at a controller's last marker

    @staticmethod
    def topic(key, topic):
        return topic if topic.startswith('/') else f'{NODES[key][1]}/{topic}'

    @staticmethod
    def diag_topic(key):
        return f'{NODES[key][1]}/diagnostics'

    def pub(self, key, topic):
        return self.pubs[key, topic]

    # ----- readiness ---------------------------------------------------------------------------
    def wait_ready(self, timeout):
        end = time.monotonic() + timeout

        def matched():
            return all(p.get_subscription_count() > 0 for p in self.pubs.values()) and \
                all(o.sub.get_publisher_count() > 0 for o in self.out.values()) and \
                all(self.probe.get(self.diag_topic(k)) for k in NODES)
        while not matched():
            for k in NODES:
                self.alive(k)
            assert time.monotonic() < end, {t: (p.get_subscription_count())
                                            for t, p in self.pubs.items()}
            time.sleep(0.1)
        time.sleep(0.3)     # a writer sees a reader before the reader has matched it

    def alive(self, key):
        proc = self.procs[key]
        assert proc.proc.poll() is None, \
            f'{key} exited with {proc.proc.returncode}:\n{proc.output()[-4000:]}'

    def assert_outputs_finite(self):
        """No output message received so far has a non-finite field."""
        bad = {o.topic: o.check()[:3] for o in self.out.values() if o.check()}
        assert not bad, f'non-finite output fields: {bad}'

    # ----- counters ----------------------------------------------------------------------------
    def diagnostics(self, key):
        return self.probe.diagnostics(self.diag_topic(key), NODES[key][2])

    def counters(self, key):
        d = self.diagnostics(key)
        return None if d is None else {c: int(d[c]) for c in COUNTERS[key]}

    def begin(self, key):
        """Start of a test that counts exactly: resynchronise ``expected`` with the node if an
        earlier test stopped before it had checked its own counts."""
        if not self.synced[key]:
            n = len(self.probe.get(self.diag_topic(key)))
            assert self.probe.wait_for(lambda: len(self.probe.get(self.diag_topic(key))) >= n + 3,
                                       10.0)
            self.expected[key] = self.counters(key)
        self.synced[key] = False

    def drop(self, key, kind):
        if kind != 'accepted':
            name = 'dropped_nonfinite' if key == 'traj' else COUNTER_OF[kind]
            self.expected[key][name] += 1

    def check_counters(self, key, timeout=6.0):
        """The node's diagnostics report exactly the drops sent (they come at 2 Hz)."""
        want = self.expected[key]
        self.probe.wait_for(lambda: self.counters(key) == want, timeout)
        assert self.counters(key) == want, (key, self.diagnostics(key))
        self.synced[key] = True

    # ----- the controllers ---------------------------------------------------------------------
    def stamp(self, key):
        """A new odometry stamp for ``key``: node time, but at least a loop period after the
        previous one (a controller answers at most one odometry per 0.75 period of stamps; so
        these may run ahead of the wall clock), never the last accepted one's."""
        with self.lock:
            s = max(time.time_ns(), self.clock_ns + PERIOD_NS)
            if s == self.odom_stamp[key]:
                s += 1
            self.clock_ns = s
            self.issued[key].add(s)
        return s

    def now(self):
        """A stamp for anything else: node time."""
        s = time.time_ns()
        self.last_input_ns = s
        return s

    def output(self, key):
        return self.out[key, OUTPUTS[key][0][1]]

    def feed_input(self, key):
        """A good reference / setpoint (keeps the input watchdog fresh)."""
        s = self.now()
        if key == 'pos':
            self.pub('pos', 'reference').publish(good_reference(s))
        else:
            self.pub('att', 'attitude_setpoint').publish(good_setpoint(s))

    def marker(self, key, tries=4):
        """A good odometry with a new stamp; returns once the node has answered it."""
        out = self.output(key)
        for _ in range(tries):
            s = self.stamp(key)
            before = out.count(s)
            self.marker_wall[key] = time.time_ns()
            self.pub(key, 'odom').publish(good_odom(s))
            self.odom_stamp[key] = s
            if out.wait(lambda: out.count(s) > before, 2.0):
                return
            self.alive(key)
        raise AssertionError(f'{key}: no answer to {tries} odometry messages')

    def odom_answered(self, key, msg, expect):
        """Send odometry ``msg``; an accepted one must be answered (an output with its stamp),
        a dropped one not (checked after a marker's answer: everything before it is taken)."""
        out = self.output(key)
        s = _stamp(msg)
        before = out.count(s)
        self.pub(key, 'odom').publish(msg)
        if expect == 'accepted':
            assert out.wait(lambda: out.count(s) > before, 5.0), (key, 'accepted odometry '
                                                                   'not answered', msg)
            self.odom_stamp[key] = s
        else:
            self.marker(key)
            assert out.count(s) == before, (key, f'{expect} odometry answered', msg)

    def prime(self, key, state='NOMINAL', timeout=10.0):
        """Good inputs until the node answers and reports ``state``."""
        end = time.monotonic() + timeout
        while True:
            self.feed_input(key)
            self.marker(key)
            d = self.diagnostics(key)
            if d is not None and d['state'] == state and \
                    float(d['odom_age_s']) < ODOM_TIMEOUT_S:
                return
            assert time.monotonic() < end, (key, d)
            time.sleep(0.02)

    # ----- the trajectory ----------------------------------------------------------------------
    def tick(self):
        """A marker ``/clock`` tick; returns once the reference stamped with it has come.

        The first call sends two ticks 1 ns apart: the trajectory's smallest tick spacing, and
        so its lookahead, is then nil (4 x 1 ns), and each marker, 10 reference periods past
        every tick sent so far, restarts its grid there: it answers with exactly one reference,
        stamped with the tick. (Ticks one period on are not always answered by a new sample:
        after a repeated tick the trajectory has published a period further.) Past the int32
        seconds of a stamp the markers start again at 10 ms, also a restart (a tick earlier than
        the previous one, with no reference sent before it)."""
        out = self.output('traj')
        if self.tick_ns is None:
            for t in (TICK_NS, TICK_NS + 1):
                self.pub('traj', '/clock').publish(Clock(clock=_time(t)))
            self.max_tick = TICK_NS + 1
        t = self.max_tick + 10 * TICK_NS
        if t > MAX_TICK_NS:
            t = TICK_NS
        self.tick_ns = self.max_tick = t
        before = out.count(t)
        self.pub('traj', '/clock').publish(Clock(clock=_time(t)))
        assert out.wait(lambda: out.count(t) > before, 5.0), 'the trajectory did not answer a tick'
        self.alive('traj')

    def fuzz_tick(self, t):
        """Note a tick sent by a test (the next marker must lie past it)."""
        if t <= MAX_TICK_NS:
            self.max_tick = max(self.max_tick, t)

    # ----- the plant ---------------------------------------------------------------------------
    def plant_steps(self, since_ns):
        """Wait for the plant's odometry of a step a period after ``since_ns`` (wall time; the
        plant stamps with its node clock): its executor has run since, and taken what was sent
        before. (Counting messages instead let a backlog in this process's reader pass for
        progress, and a burst of commands overflowed the plant's 5-deep reader.)"""
        out = self.out['plant', 'odom']
        assert out.wait(lambda: out.newest >= since_ns + PLANT_PERIOD_NS, 5.0), \
            'the plant stopped publishing odometry'
        self.alive('plant')


@pytest.fixture(scope='module')
def rig(ros_env, warm_core, rclpy_context, tmp_path_factory):
    params = write_params(tmp_path_factory.mktemp('fuzz'), PARAMS)
    procs = {k: NodeProcess(module, ros_env, ns, (CONFIG, params))
             for k, (module, ns, _) in NODES.items()}
    probe = None
    try:
        probe = Probe(f'fuzz_probe_{os.getpid()}')
        r = Rig(probe, procs)
        r.wait_ready(90.0)
        yield r
    finally:
        if probe is not None:
            probe.close()
        for p in procs.values():
            p.stop()
            p.log.close()


def tilt_deg(q):
    return math.degrees(2.0 * math.asin(min(1.0, math.hypot(q.x, q.y) /
                                            math.sqrt(q.x**2 + q.y**2 + q.z**2 + q.w**2))))


def sane_setpoint(msg):
    """A position-loop output for a vehicle hovering at its hover reference."""
    tf = msg.points[0].transforms[0]
    return tilt_deg(tf.rotation) < 10.0 and 0.7 * HOVER < tf.translation.z < 1.3 * HOVER


def sane_wrench(msg):
    """An attitude-loop output for a level vehicle with a level hover setpoint."""
    w = msg.wrench
    return 0.7 * HOVER < w.force.z < 1.3 * HOVER and \
        max(abs(w.torque.x), abs(w.torque.y), abs(w.torque.z)) < 0.05


# ----- the controllers: fields ---------------------------------------------------------------
@st.composite
def odom_case(draw):
    """(edits [(path, value)], frames or None, stamp kind, expected) of one odometry."""
    kind = draw(st.sampled_from(['read', 'unread', 'zero_q', 'scaled_q', 'frames', 'stamp',
                                 'mixed']))
    edits, frames, stamp, expect = [], None, ('new',), 'accepted'
    if kind in ('read', 'mixed'):
        fields = draw(st.lists(st.sampled_from(ODOM_READ), min_size=1, max_size=4, unique=True))
        edits, expect = [(f, draw(bad_value)) for f in fields], 'nonfinite'
    elif kind == 'unread':
        fields = draw(st.lists(st.sampled_from(ODOM_UNREAD), min_size=1, max_size=8, unique=True))
        edits = [(f, draw(bad_value)) for f in fields]
    elif kind == 'zero_q':
        edits, expect = [(f, 0.0) for f in ODOM_Q], 'nonfinite'
    elif kind == 'scaled_q':
        edits = [('pose.pose.orientation.w', draw(q_scale))]
    if kind in ('frames', 'mixed'):
        frames = (draw(frame_text), draw(frame_text))
    if kind in ('stamp', 'mixed'):
        stamp = draw(st.sampled_from([('repeat',)]) | st.tuples(st.just('past'), past_s) |
                     st.tuples(st.just('future'), future_s) |
                     st.tuples(st.just('older'), st.integers(1, 10**8)))
        if kind == 'stamp' and stamp == ('repeat',):
            expect = 'stale'
    return edits, frames, stamp, expect


def build_odom(rig, key, case):
    edits, frames, stamp, _ = case
    last = rig.odom_stamp[key]
    s = {'new': lambda: rig.stamp(key), 'repeat': lambda: last,
         'past': lambda: last - stamp[1] * 10**9, 'future': lambda: last + stamp[1] * 10**9,
         'older': lambda: last - stamp[1]}[stamp[0]]()
    msg = good_odom(s)
    if frames is not None:
        msg.header.frame_id, msg.child_frame_id = frames
    for path, value in edits:
        assign(msg, path, value)
    return msg


@st.composite
def input_case(draw, key):
    """(edits, frame and joint names or None, stamp kind, hold ns or None, structure, expected)
    of one reference (``pos``) or attitude setpoint (``att``)."""
    read, unread, qf = (REF_READ, REF_UNREAD, REF_Q) if key == 'pos' else \
        (SP_READ, SP_UNREAD, REF_Q)
    kinds = ['read', 'unread', 'zero_q', 'scaled_q', 'frames', 'stamp', 'empty', 'mixed']
    kind = draw(st.sampled_from(kinds + (['thrust'] if key == 'att' else [])))
    edits, names, stamp, hold, structure, expect = [], None, ('new',), None, None, 'accepted'
    if kind in ('read', 'mixed'):
        # (mixed: other joint names, so only joint 0 is read for sure; jerk_snap is by name)
        fields = draw(st.lists(st.sampled_from(read if kind == 'read' else read[:19]),
                               min_size=1, max_size=4, unique=True))
        edits, expect = [(f, draw(bad_value)) for f in fields], 'nonfinite'
    elif kind == 'unread':
        fields = draw(st.lists(st.sampled_from(unread), min_size=1, max_size=4, unique=True))
        edits = [(f, draw(bad_value)) for f in fields]
    elif kind == 'zero_q':
        edits, expect = [(f, 0.0) for f in qf], 'nonfinite'
    elif kind == 'scaled_q':
        edits = [(qf[3], draw(q_scale))]
    elif kind == 'thrust':              # a setpoint's thrust must not be negative
        edits, expect = [(SP_READ[2], -draw(st.floats(1e-9, 1e6)))], 'nonfinite'
    elif kind == 'empty':
        structure, expect = draw(st.sampled_from(['no_point', 'no_transform'])), 'nonfinite'
    if kind in ('frames', 'mixed'):
        joints = ['base_link', 'jerk_snap'] if key == 'pos' else ['base_link']
        names = (draw(frame_text), draw(st.lists(frame_text, max_size=3) | st.just(joints[:1])))
    if kind in ('stamp', 'mixed'):
        # far from node time, and (reference) standing for as long as the stamp is off, moving:
        # the position loop must not carry it that far (reference_timeout_s at most)
        stamp = draw(st.sampled_from([('repeat',)]) | st.tuples(st.just('past'), past_s) |
                     st.tuples(st.just('future'), future_s))
        hold = draw(st.integers(0, 2**31 - 1)) * 10**9
    return edits, names, stamp, hold, structure, expect


def build_input(rig, key, case):
    edits, names, stamp, hold, structure, _ = case
    s = {'new': rig.now, 'repeat': lambda: rig.last_input_ns,
         'past': lambda: rig.now() - stamp[1] * 10**9,
         'future': lambda: rig.now() + stamp[1] * 10**9}[stamp[0]]()
    msg = good_reference(s) if key == 'pos' else good_setpoint(s)
    if hold is not None:
        msg.points[0].time_from_start = _duration(hold)
        if key == 'pos':
            msg.points[0].velocities[0].linear.x = 0.05
    if names is not None:
        msg.header.frame_id, msg.joint_names = names
    if structure == 'no_point':
        msg.points = []
    elif structure == 'no_transform':
        msg.points[0].transforms = []
    for path, value in edits:
        assign(msg, path, value)
    return msg


def _controller_fields(rig, key, examples):
    """The sweep (every field the node reads and does not read, each with a bad value) and
    ``examples`` hypothesis cases; returns the number of inputs sent."""
    input_topic = INPUTS[key][1][1]
    out = rig.output(key)
    rig.begin(key)
    rig.prime(key)
    start = len(out)
    sent = collections.Counter()

    def odom(msg, expect):
        rig.feed_input(key)
        rig.odom_answered(key, msg, expect)
        rig.drop(key, expect)
        sent['odom'] += 1

    def input_msg(msg, expect):
        rig.pub(key, input_topic).publish(msg)
        rig.drop(key, expect)
        rig.marker(key)
        sent[input_topic] += 1

    read = REF_READ if key == 'pos' else SP_READ
    unread = REF_UNREAD if key == 'pos' else SP_UNREAD
    for i, path in enumerate(ODOM_READ):
        odom(build_odom(rig, key, ([(path, BAD[i % len(BAD)])], None, ('new',), '')),
             'nonfinite')
    odom(build_odom(rig, key, ([(path, BAD[i % len(BAD)]) for i, path in enumerate(ODOM_UNREAD)],
                               None, ('new',), '')), 'accepted')       # all at once
    for i, path in enumerate(read + unread):
        case = ([(path, BAD[i % len(BAD)])], None, ('new',), None, None, '')
        input_msg(build_input(rig, key, case), 'nonfinite' if path in read else 'accepted')
    # each other kind once for sure: quaternions, frames, stamps (the hypothesis cases draw
    # them too, not necessarily all)
    q, qi = [(f, 0.0) for f in ODOM_Q], [(f, 0.0) for f in REF_Q]
    for edits, frames, stamp, expect in [
            (q, None, ('new',), 'nonfinite'), ([(ODOM_Q[3], -1e-6)], None, ('new',), 'accepted'),
            ([(ODOM_Q[3], 2.0)], ('map', 'uav1/base_link'), ('new',), 'accepted'),
            ([], ('', ''), ('repeat',), 'stale'), ([], None, ('older', MS), 'accepted'),
            ([], None, ('past', 1000), 'accepted'), ([], None, ('future', 1000), 'accepted'),
            ([], None, ('repeat',), 'stale')]:
        odom(build_odom(rig, key, (edits, frames, stamp, '')), expect)
    for edits, names, stamp, hold, structure, expect in [
            (qi, None, ('new',), None, None, 'nonfinite'),
            ([(REF_Q[3], 1e6)], ('map', ['x']), ('new',), None, None, 'accepted'),
            ([], None, ('new',), None, 'no_point', 'nonfinite'),
            ([], None, ('past', 1000), 2000 * 10**9, None, 'accepted'),
            ([], None, ('future', 1000), 2000 * 10**9, None, 'accepted'),
            ([], None, ('repeat',), None, None, 'accepted')]:
        input_msg(build_input(rig, key, (edits, names, stamp, hold, structure, '')), expect)

    @settings(max_examples=examples, **FUZZ)
    @given(case=st.one_of(odom_case().map(lambda c: ('odom', c)),
                          input_case(key).map(lambda c: ('input', c))))
    def run(case):
        target, c = case
        if target == 'odom':
            odom(build_odom(rig, key, c), c[-1])
        else:
            input_msg(build_input(rig, key, c), c[-1])
        rig.alive(key)

    run()
    rig.assert_outputs_finite()
    sane = sane_setpoint if key == 'pos' else sane_wrench
    outputs = out.since(start)
    wild = [m for m in outputs if not sane(m)]
    assert not wild, (len(wild), len(outputs), wild[:2])
    rig.check_counters(key)
    n = sum(sent.values())
    assert n == len(ODOM_READ) + 1 + len(read) + len(unread) + 8 + 6 + examples, n
    return n


def test_position_controller_fields(rig):
    """position_controller, ``odom`` and ``reference``: 126 inputs, each followed by a marker
    odometry. The 13 odometry fields it reads and the 38 reference fields (31 read, 7 of the
    joint transform it does not read) each once with NaN, +-inf or an absurd value, and the 72
    covariances at once; a zero and two unnormalised quaternions, other frame ids, odometry
    stamped as the previous one (stale), 1 ms earlier, 1000 s in the past and the future,
    references stamped 1000 s off and standing 2000 s, one without a point (14); then 60
    hypothesis cases (several bad fields, any frame ids and joint names, stamps, quaternions,
    holds up to 68 years). A dropped odometry is never answered, an accepted one always; the
    counters match; every setpoint stays within 10 deg of level and 30 % of hover thrust
    (before, the reference stamped 1000 s off was carried 50 m: the tilt limit)."""
    assert _controller_fields(rig, 'pos', 60) == 126


def test_attitude_controller_fields(rig):
    """attitude_controller, ``odom`` and ``attitude_setpoint``: 107 inputs as for the position
    loop (the setpoint's 13 read and 6 unread fields; negative thrust among the hypothesis
    cases). Odometry repeating the previous stamp is dropped as stale and counted (before, it
    stopped the loop: no output, state NOMINAL); every wrench stays near hover thrust with
    torques under 0.05 N m."""
    assert _controller_fields(rig, 'att', 60) == 107


# ----- the plant -----------------------------------------------------------------------------
@st.composite
def wrench_case(draw):
    kind = draw(st.sampled_from(['read', 'frames', 'stamp', 'mixed']))
    edits, frame, stamp, expect = [], None, None, 'accepted'
    if kind in ('read', 'mixed'):
        fields = draw(st.lists(st.sampled_from(WRENCH_READ), min_size=1, max_size=3, unique=True))
        edits, expect = [(f, draw(bad_value)) for f in fields], 'nonfinite'
    if kind in ('frames', 'mixed'):
        frame = draw(frame_text)
    if kind in ('stamp', 'mixed'):
        stamp = draw(st.integers(-2**62, 2**62))
    return edits, frame, stamp, expect


def test_plant_wrench_fields(rig):
    """plant (sim, level wrench), ``wrench_cmd``: the 6 wrench fields each once with NaN,
    +-inf or an absurd value, then 60 hypothesis cases (several bad fields, any frame id, any
    stamp): 66 inputs, each followed by a plant step. The counters match, and the vehicle,
    commanded hover thrust by every accepted command, stays where it started (a leaked absurd
    thrust would have it climb at full thrust)."""
    rig.begin('plant')
    pub, truth = rig.pub('plant', 'wrench_cmd'), rig.out['plant', 'ground_truth/odom']
    pub.publish(good_wrench(rig.now()))
    rig.plant_steps(time.time_ns())
    start = len(truth)
    sent = [0]

    def send(msg, expect):
        t = time.time_ns()
        pub.publish(msg)
        rig.drop('plant', expect)
        rig.plant_steps(t)
        sent[0] += 1
        if sent[0] % (qos.STREAM_DEPTH - 1) == 0:
            plant_took_everything(rig, pub)

    for i, path in enumerate(WRENCH_READ):
        msg = good_wrench(rig.now())
        assign(msg, path, BAD[i % len(BAD)])
        send(msg, 'nonfinite')

    @settings(max_examples=60, **FUZZ)
    @given(case=wrench_case())
    def run(case):
        edits, frame, stamp, expect = case
        msg = good_wrench(rig.now() if stamp is None else stamp)
        if frame is not None:
            msg.header.frame_id = frame
        for path, value in edits:
            assign(msg, path, value)
        send(msg, expect)

    run()
    plant_took_everything(rig, pub)
    assert sent[0] == len(WRENCH_READ) + 60 == 66
    rig.assert_outputs_finite()
    positions = [np.array([m.pose.pose.position.x, m.pose.pose.position.y,
                           m.pose.pose.position.z]) for m in truth.since(start)]
    assert len(positions) > 100
    drift = max(np.linalg.norm(p - positions[0]) for p in positions)
    assert drift < 0.05, drift
    rig.check_counters('plant')


_PLANT_MARKERS = itertools.count(1001)


def plant_took_everything(rig, pub):
    """Flow control for the plant's 5-deep best-effort command reader. The plant's own odometry
    step after a send shows that its executor ran, not that the sample had reached its reader:
    under load the DDS receive thread lags, samples piled up, and 4 of 66 were lost once at load
    12. So every STREAM_DEPTH - 1 inputs a marker command with a stamp of its own (1001 s,
    1002 s, ...) follows them; its stamp in the diagnostics (``command_stamp_s``, at 2 Hz) shows
    that the plant has taken it and everything before it: at most STREAM_DEPTH samples are ever
    in flight."""
    stamp_s = next(_PLANT_MARKERS)
    pub.publish(good_wrench(stamp_s * 10**9))
    assert rig.probe.wait_for(lambda: (rig.diagnostics('plant') or {}).get(
        'command_stamp_s') == D.format_value(float(stamp_s)), 5.0), rig.diagnostics('plant')
    rig.alive('plant')


# ----- the trajectory ------------------------------------------------------------------------
@st.composite
def goal_case(draw):
    """(PoseStamped, expected)."""
    kind = draw(st.sampled_from(['good', 'read', 'far', 'frame', 'q']))
    inside = st.floats(-BOX_M, BOX_M)
    msg = good_goal(draw(inside), draw(inside), draw(st.floats(0.0, BOX_M)))
    msg.header.frame_id = draw(st.sampled_from(['', 'odom', 'map']))
    expect = 'accepted'
    if kind == 'read':
        for f in draw(st.lists(st.sampled_from(GOAL_READ), min_size=1, max_size=3, unique=True)):
            assign(msg, f, draw(bad_value))
        expect = 'nonfinite'
    elif kind == 'far':                  # finite, beyond the transfer's 10 km: it crashed the node
        assign(msg, draw(st.sampled_from(GOAL_READ[:3])),
               draw(st.floats(1.0001e4, 1e9).flatmap(lambda v: st.sampled_from([v, -v]))))
        expect = 'nonfinite'
    elif kind == 'frame':
        msg.header.frame_id = draw(frame_text.filter(lambda f: f not in ('', 'odom', 'map')))
        expect = 'nonfinite'
    elif kind == 'q':                     # zero (current yaw kept), unnormalised, any rotation
        q = draw(st.sampled_from([(0.0, 0.0, 0.0, 0.0)]) |
                 st.tuples(*[st.floats(-1e6, 1e6)] * 4))
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = q
    return msg, expect


@st.composite
def path_case(draw):
    """(Path, expected)."""
    n = draw(st.integers(0, 4))
    inside = st.floats(-BOX_M, BOX_M)
    msg = Path()
    msg.header.frame_id = draw(st.sampled_from(['', 'odom', 'map']))
    for _ in range(n):
        p = good_goal(draw(inside), draw(inside), draw(st.floats(0.0, BOX_M)))
        p.header.frame_id = draw(st.sampled_from(['', 'odom', 'map']))
        msg.poses.append(p)
    expect = 'accepted' if n else 'nonfinite'
    kind = draw(st.sampled_from(['good', 'read', 'far', 'frame', 'pose_frame']))
    if n and kind == 'read':
        pose = draw(st.sampled_from(msg.poses))
        assign(pose, draw(st.sampled_from(GOAL_READ)), draw(bad_value))
        expect = 'nonfinite'
    elif n and kind == 'far':
        assign(draw(st.sampled_from(msg.poses)), draw(st.sampled_from(GOAL_READ[:3])),
               draw(st.floats(1.0001e4, 1e9)))
        expect = 'nonfinite'
    elif kind == 'frame':
        msg.header.frame_id = draw(frame_text.filter(lambda f: f not in ('', 'odom', 'map')))
        expect = 'nonfinite'
    elif n and kind == 'pose_frame':
        draw(st.sampled_from(msg.poses)).header.frame_id = draw(
            frame_text.filter(lambda f: f not in ('', 'odom', 'map')))
        expect = 'nonfinite'
    return msg, expect


def test_trajectory_inputs(rig):
    """trajectory (lockstep, anchor: odom), ``goal_pose``, ``waypoints``, ``odom`` and
    ``/clock``: the 7 goal fields each once with a bad value, then 40 hypothesis cases (goals
    and paths with bad or far fields, frames other than odom/map on the message or a pose, any
    quaternion; odometry as for the controllers; ticks in the past, the future, repeated and out
    of order): 47 inputs, each followed by a marker tick. Every goal or path accepted
    republishes ``trajectory/path``, no dropped one does; the counter matches; every reference
    stays inside the accepted goals' box (a goal 10 km off ended the node before)."""
    rig.begin('traj')
    path_out, ref_out = rig.out['traj', 'trajectory/path'], rig.output('traj')
    for _ in range(3):
        rig.tick()
    start = len(ref_out)
    accepted_paths = [len(path_out)]
    sent = [0]

    def command(topic, msg, expect):
        n = len(path_out)
        rig.pub('traj', topic).publish(msg)
        rig.drop('traj', expect)
        rig.tick()
        if expect == 'accepted':
            accepted_paths[0] += 1
            assert path_out.wait(lambda: len(path_out) > n, 5.0), (topic, 'not taken', msg)
        sent[0] += 1

    for i, path in enumerate(GOAL_READ):
        msg = good_goal()
        assign(msg, path, BAD[i % len(BAD)])
        command('goal_pose', msg, 'nonfinite')

    def odom(case):
        edits, frames, _, _ = case
        msg = good_odom(rig.now())
        if frames is not None:
            msg.header.frame_id, msg.child_frame_id = frames
        for path, value in edits:
            assign(msg, path, value)
        rig.pub('traj', 'odom').publish(msg)
        rig.drop('traj', 'nonfinite' if case[-1] == 'nonfinite' else 'accepted')  # no stamps
        rig.tick()

    def clock(kind, amount):
        t = {'repeat': rig.tick_ns, 'past': rig.tick_ns - amount,
             'future': rig.tick_ns + amount, 'older': rig.tick_ns - amount % TICK_NS}[kind]
        rig.pub('traj', '/clock').publish(Clock(clock=_time(t)))
        rig.fuzz_tick(t)
        rig.tick()

    @settings(max_examples=40, **FUZZ)
    @given(case=st.one_of(goal_case().map(lambda c: ('goal_pose', c)),
                          path_case().map(lambda c: ('waypoints', c)),
                          odom_case().map(lambda c: ('odom', c)),
                          st.tuples(st.sampled_from(['repeat', 'past', 'future', 'older']),
                                    st.integers(1, 10**16)).map(lambda c: ('clock', c))))
    def run(case):
        target, c = case
        if target == 'odom':
            odom(c)
        elif target == 'clock':
            clock(*c)
        else:
            command(target, *c)
        sent[0] += target in ('odom', 'clock')
        rig.alive('traj')

    run()
    assert sent[0] == len(GOAL_READ) + 40 == 47
    rig.assert_outputs_finite()
    assert path_out.wait(lambda: len(path_out) == accepted_paths[0], 3.0), \
        (len(path_out), accepted_paths[0])
    for msg in ref_out.since(start):
        tf, v = msg.points[0].transforms[0].translation, msg.points[0].velocities[0].linear
        assert max(abs(tf.x), abs(tf.y), abs(tf.z - BOX_M / 2)) < BOX_M + 10.0, tf
        assert math.sqrt(v.x**2 + v.y**2 + v.z**2) < 20.0, v
    rig.check_counters('traj')


# ----- failsafes -------------------------------------------------------------------------------
def _bad_odom_kinds(rig, key):
    """Odometry that must not count as fresh: (kind, builder of a message or bytes), cycled."""
    frozen = good_odom(rig.odom_stamp[key])        # the last good one again, stamp and all

    def field(path, value):
        def build():
            m = good_odom(rig.stamp(key))
            assign(m, path, value)
            return m
        return build
    return [('nonfinite', field('pose.pose.position.x', NAN)),
            ('nonfinite', field('twist.twist.linear.y', 1e30)),
            ('nonfinite', lambda: build_odom(rig, key, ([(f, 0.0) for f in ODOM_Q], None,
                                                        ('new',), ''))),
            ('malformed', lambda: serialize_message(good_odom(rig.stamp(key)))[:-8]),
            ('stale', lambda: frozen)]


def _bad_input_kinds(rig, key):
    build = good_reference if key == 'pos' else good_setpoint

    def field(path, value):
        def make():
            m = build(rig.now())
            assign(m, path, value)
            return m
        return make

    def empty():
        m = build(rig.now())
        m.points = []
        return m
    return [('nonfinite', field('points[0].transforms[0].translation.x', INF)),
            ('nonfinite', field('points[0].accelerations[0].angular.z', -1e300)),
            ('nonfinite', field('points[0].transforms[0].rotation.w', 0.0) if key == 'att' else
             field('points[0].velocities[1].linear.x', NAN)),
            ('nonfinite', empty),
            ('malformed', lambda: serialize_message(build(rig.now()))[:-8])]


def _play(rig, key, topic, kinds, seconds, between):
    """Send the bad inputs ``kinds`` in turn for ``seconds`` (``between()`` after each);
    returns how many of each kind went out."""
    sent = collections.Counter()
    end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < end:
        kind, make = kinds[i % len(kinds)]
        rig.pub(key, topic).publish(make())
        sent[kind] += 1
        between()
        i += 1
    return sent


def _counted_after(rig, key, t_ns):
    """The node's counters in its first diagnostics stamped 50 ms after ``t_ns`` (wall time:
    everything sent before has been taken); they become the reference of the next test."""
    topic = rig.diag_topic(key)

    def report():
        for m in reversed(rig.probe.get(topic)):
            if _stamp(m) > t_ns + 50 * MS:
                return D.parse(m)
        return None
    assert rig.probe.wait_for(lambda: report() is not None, 5.0), key
    rig.expected[key] = {c: int(report()[c]) for c in COUNTERS[key]}
    rig.synced[key] = True
    return rig.expected[key]


def _check_drops(rig, key, before, sent):
    """Every kind sent was counted, at least once and at most as often as sent (these phases
    run without flow control; the exact counts are the field tests')."""
    after = _counted_after(rig, key, time.time_ns())
    for kind in ('nonfinite', 'malformed', 'stale'):
        name = COUNTER_OF[kind]
        if sent[kind]:
            assert 1 <= after[name] - before[name] <= sent[kind], (key, name, after, before,
                                                                   sent)


def _states_since(rig, key, index):
    """The diagnostics of ``key`` from its ``index``-th on."""
    return [D.parse(m) for m in rig.probe.get(rig.diag_topic(key))[index:]]


def _failsafes(rig, key):
    out, input_topic = rig.output(key), INPUTS[key][1][1]
    rig.begin(key)
    rig.prime(key)
    before = dict(rig.expected[key])

    # 1. odometry bad (non-finite, absurd, zero quaternion, truncated, frozen: the last good
    # sample repeated) past odom_timeout_s; the reference / setpoint stays good. The last good
    # odometry reached the node between t_sent and t_good (when its answer was here)
    t_sent, t_good = rig.marker_wall[key], time.time_ns()
    k = len(out)
    phase = ODOM_TIMEOUT_S + (HOLD_TIME_S + 0.5 if key == 'pos' else 0.5)
    sent = _play(rig, key, 'odom', _bad_odom_kinds(rig, key), phase,
                 lambda: (rig.feed_input(key), time.sleep(0.008)))
    # (by stamp: the failsafe outputs of the idle time before this test may still arrive, and
    # the answer to the last good odometry, whose stamp may run ahead of the wall clock)
    blind = [m for m in out.since(k) if _stamp(m) > t_good and _stamp(m) not in rig.issued[key]]
    assert len(blind) >= 20, (key, len(blind))      # the rate_hz timer runs the failsafe
    first = (_stamp(blind[0]) - t_sent) * 1e-9, (_stamp(blind[0]) - t_good) * 1e-9
    assert first[0] > ODOM_TIMEOUT_S - 0.002 and first[1] < ODOM_TIMEOUT_S + 0.6, (key, first)
    if key == 'pos':
        # BLIND_HOLD: level at the last yaw (0), hover thrust; after hold_time_s BLIND_LAND
        for m in blind:
            tf = m.points[0].transforms[0]
            q, r = tf.rotation, m.points[0].velocities[0].angular
            assert (q.x, q.y, q.z, q.w, r.x, r.y, r.z) == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
            assert math.isclose(tf.translation.z, HOVER) or math.isclose(tf.translation.z, LAND)
        thrusts = [m.points[0].transforms[0].translation.z for m in blind]
        n_hold = sum(math.isclose(t, HOVER) for t in thrusts)
        assert 0 < n_hold < len(thrusts), thrusts
        assert all(math.isclose(t, HOVER) for t in thrusts[:n_hold]), thrusts    # then LAND
        held = (_stamp(blind[n_hold]) - _stamp(blind[0])) * 1e-9
        assert HOLD_TIME_S - 0.05 < held < HOLD_TIME_S + 0.6, held
        state, level = 'BLIND_LAND', 2          # ERROR
    else:
        # BLIND_DESCENT: zero torque, land thrust
        for m in blind:
            w = m.wrench
            assert (w.force.x, w.force.y, w.torque.x, w.torque.y, w.torque.z) == (0.0,) * 5
            assert math.isclose(w.force.z, LAND), w
        state, level = 'BLIND_DESCENT', 1       # WARN
    _check_drops(rig, key, before, sent)        # (odometry still stale: the state holds)
    d = rig.diagnostics(key)
    assert (d['state'], d['level']) == (state, level), d

    # 2. odometry good again (each one answered), the reference / setpoint bad past its timeout
    rig.prime(key)
    before = dict(rig.expected[key])
    k, i = len(out), len(rig.probe.get(rig.diag_topic(key)))
    sent = _play(rig, key, input_topic, _bad_input_kinds(rig, key), 1.5,
                 lambda: rig.marker(key))
    state = 'HOLD' if key == 'pos' else 'LEVEL_DESCENT'
    age = f'{"reference" if key == "pos" else "setpoint"}_age_s'
    reports = [d for d in _states_since(rig, key, i) if d['state'] == state]
    assert reports, (key, state, [(d['state'], d[age]) for d in _states_since(rig, key, i)])
    assert all(float(d[age]) > 0.5 and d['level'] == 1 for d in reports), reports
    outputs = out.since(k)
    if key == 'pos':
        # HOLD at the last reference (where the vehicle is): a hover setpoint
        assert all(sane_setpoint(m) for m in outputs)
    else:
        # LEVEL_DESCENT: level at the current yaw, land thrust, through the attitude law
        late = [m.wrench for m in outputs[-20:]]
        assert all(abs(w.force.z - LAND) < 0.02 * HOVER and
                   max(abs(w.torque.x), abs(w.torque.y), abs(w.torque.z)) < 0.05
                   for w in late), late[-3:]
    _check_drops(rig, key, before, sent)

    # 3. good input: NOMINAL again
    rig.prime(key, timeout=3.0)
    rig.assert_outputs_finite()
    rig.alive(key)


def test_controller_failsafes(rig):
    """Both controllers at once (two threads, two processes). position_controller: 1.4 s of bad
    odometry (NaN, 1e30, zero quaternion, truncated, and the last good sample repeated: about
    90 messages) -> BLIND_HOLD 0.5 s after the last good one (level, hover thrust, from the
    loop's timer), BLIND_LAND hold_time_s later (0.9 x hover, diagnostics ERROR); 1.5 s of bad
    references (inf, -1e300, NaN jerk, no point, truncated: about 150) -> HOLD at the last good
    one; good input -> NOMINAL. attitude_controller: 1.0 s of bad odometry (the same kinds,
    about 100 messages) -> BLIND_DESCENT 0.5 s after the last good one (zero torque, 0.9 x
    hover); 1.5 s of bad setpoints (inf, -1e300, zero quaternion, no point, truncated: about
    100) -> LEVEL_DESCENT (level, 0.9 x hover through the attitude law); good input -> NOMINAL.
    Each kind of bad input is counted (at least once, at most as often as sent: no flow control
    here). Before, the repeated samples alone kept the odometry fresh: no failsafe, and no
    output at all."""
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        for done in [pool.submit(_failsafes, rig, key) for key in ('pos', 'att')]:
            done.result()


# ----- raw payloads --------------------------------------------------------------------------
LE = b'\x00\x01\x00\x00'
S0 = 1_700_000_000 * 10**9
"""The stamp of the valid payloads the corrupted ones are made of (a flipped one that decodes
is old odometry, or, the second time, a repeated one)."""
VALID = {
    'odom': [serialize_message(good_odom(S0))],
    'reference': [serialize_message(good_reference(S0)),
                  C.reference_cdr(Reference([1.0, 2.0, 3.0], [0.1, 0.0, 0.0]), S0, TICK_NS)],
    'attitude_setpoint': [serialize_message(good_setpoint(S0))],
    'wrench_cmd': [serialize_message(good_wrench(S0)), C.wrench_cdr(HOVER, (0.0, 0.0, 0.1), S0)],
    '/clock': [serialize_message(Clock(clock=_time(S0)))],
}
"""Serialized by rclpy, and for two topics by the nodes' own writer too."""
DECODE = {'odom': C.state_from_odometry_cdr, 'reference': C.reference_held_from_cdr,
          'attitude_setpoint': C.setpoint_from_cdr, 'wrench_cmd': C.wrench_from_cdr,
          '/clock': lambda b: (cdr.decode_clock(b), ())}


MAX_SIZE = {'/clock': 12}
"""rosgraph_msgs/Clock is a bounded type: rmw_fastrtps refuses to publish a longer payload
(RCLError at the publisher, or, seen once, sends nothing), so none reaches the node."""


@st.composite
def payload(draw, topic):
    """Random bytes (with or without a CDR encapsulation header), or a valid payload truncated
    or with 1-8 bits flipped (more often in the first 48 bytes: header, frame id, lengths)."""
    kind = draw(st.sampled_from(['random', 'headed', 'truncated', 'flipped', 'flipped']))
    size = MAX_SIZE.get(topic, 400)
    if kind == 'random':        # (never empty: a 0-byte payload does not reach another process)
        return draw(st.binary(min_size=1, max_size=size))
    if kind == 'headed':
        return LE + draw(st.binary(max_size=size - 4))
    base = bytearray(draw(st.sampled_from(VALID[topic])))
    if kind == 'truncated':
        return bytes(base[:draw(st.integers(1, len(base) - 1))])
    for _ in range(draw(st.integers(1, 8))):
        top = draw(st.sampled_from([len(base), min(48, len(base))]))
        base[draw(st.integers(0, top - 1))] ^= 1 << draw(st.integers(0, 7))
    return bytes(base)


def delivered(data):
    """``data`` as a node in another process receives it: Fast DDS pads a serialized payload
    with zeros to a multiple of 4 bytes (b'\\x00\\x01' arrives as a bare CDR header)."""
    return data + bytes(-len(data) % 4)


def classify(rig, key, topic, data):
    """What the node must do with ``data``, as its own decoder reads it (test_cdr checks that
    decoder against rclpy): 'malformed', 'nonfinite', 'stale' or 'accepted'."""
    try:
        stamp, value = DECODE[topic](delivered(data))
    except cdr.CdrError:
        return 'malformed'
    if value is None:
        return 'nonfinite'
    if topic == 'odom' and key in rig.odom_stamp:
        if stamp == rig.odom_stamp[key]:
            return 'stale'
        rig.odom_stamp[key] = stamp
    return 'accepted'


RAW = [('pos', 'odom'), ('pos', 'reference'), ('att', 'odom'), ('att', 'attitude_setpoint'),
       ('plant', 'wrench_cmd'), ('traj', 'odom'), ('traj', '/clock')]
"""Every subscription read by the CDR decoder (``raw=True``) in this configuration."""
RAW_EXAMPLES = 30


@pytest.mark.parametrize('key,topic', RAW, ids=[f'{k}-{t.strip("/")}' for k, t in RAW])
def test_raw_payloads(rig, key, topic):
    """Raw serialized payloads published as bytes on each topic the CDR decoder reads: 30 per
    topic (210 in all), random, truncated and bit-flipped, each followed by a marker. The node
    stays up, counts each one as its decoder classifies it (malformed, non-finite, a repeated
    odometry stamp), and publishes nothing non-finite whatever an accepted one said."""
    rig.begin(key)
    if key in ('pos', 'att'):
        rig.prime(key)
    kinds = collections.Counter()
    flow = {'pos': lambda: rig.marker('pos'), 'att': lambda: rig.marker('att'),
            'traj': rig.tick, 'plant': None}[key]

    @settings(max_examples=RAW_EXAMPLES, **FUZZ)
    @given(data=payload(topic))
    def run(data):
        kind = classify(rig, key, topic, data)
        t = time.time_ns()
        rig.pub(key, topic).publish(data)
        if topic == '/clock' and kind == 'accepted':
            rig.fuzz_tick(cdr.decode_clock(delivered(data)))
        rig.drop(key, kind)
        kinds[kind] += 1
        if flow is None:
            rig.plant_steps(t)
            n = sum(kinds.values())
            if n % (qos.STREAM_DEPTH - 1) == 0:
                plant_took_everything(rig, rig.pub(key, topic))
        else:
            if key in ('pos', 'att'):
                rig.feed_input(key)
            flow()

    run()
    if flow is None:
        plant_took_everything(rig, rig.pub(key, topic))
    assert sum(kinds.values()) >= RAW_EXAMPLES, kinds
    assert kinds['malformed'] > 0, kinds
    rig.assert_outputs_finite()
    rig.check_counters(key)
