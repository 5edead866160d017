"""Watching the node graph from the launcher: raw topic capture, rosbag2 output, figures, plot.

The launcher subscribes with ``raw=True``: a callback only stores the serialized CDR bytes, which
are written unchanged to the bag (a rosbag2 stores exactly the rmw serialized message) and
decoded once at the end with the ``rosbags`` type store (``Stores.ROS2_JAZZY``). The figures are
computed by :func:`quad_fntsmc.core.sim.compute_metrics` on per-control-step arrays joined on the
``ground_truth/odom`` stamps, so they mean the same as ``quad-fntsmc sim``'s.

Topic names, types and stamps follow ``docs/interfaces.md``.

**The** ``--record`` **bag survives the launcher's death** (:class:`BagStream`). It is a rosbag2,
metadata version 8, sqlite3 storage, written by rosbags' own ``Writer`` while the run goes on
(``ros2 bag info`` / ``play`` open it). Every ``FLUSH_PERIOD_S`` (0.5 s, from the monitor's spin
loop) the bag catches up with the capture, so a SIGKILL (or an OOM kill, a segfault) loses at most
the messages of the last 0.5 s plus one flush, and the bag on disk is readable by rosbags'
``Reader`` at every instant: the bag has two storage files, ``NAME.db3`` and ``NAME.alt.db3``, and
``metadata.yaml`` always lists exactly one of them, one that is not being written. The messages the
*other* file lacks are written into it (in chunks during the period); a flush finishes that,
commits, and then replaces ``metadata.yaml`` (a temporary file renamed over it) with rosbags' own
metadata of that file; the next flush does the same with the first one. A normal end (also Ctrl-C,
SIGTERM, a dead node) completes and closes ``NAME.db3`` with rosbags (the same topics, counts and
stamps as a bag written at once by :func:`write_bag`; bag timestamps are the capture's: a header
stamp, else the latest sim time) and deletes ``NAME.alt.db3``. Costs: every message is written
twice, the disk holds two copies until the end; in a real-time flight on a 2-core machine a flush
takes 50-100 ms of the monitor's thread (half of it rosbags' pure-Python YAML of ``metadata.yaml``)
and the recording about a third of that thread. Not covered: a power loss or kernel crash (no
fsync). A reader opened during the run sees a consistent file until the next flush only (then that
file is written again): copy the bag, or read it after the run. Why not one file: rosbags reads
sqlite3 with ``immutable=1`` (no journal recovery), so a kill inside a commit leaves pages it reads
as a malformed database (6 kills of 40 with ~2 MB commits); and rosbags' MCAP reader needs the
footer, which its MCAP writer writes only at close (a killed MCAP file does not open).
"""

import functools
import importlib
import math
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quad_fntsmc.errors import ConfigError
from quad_fntsmc.nodes import cdr     # struct only: no rclpy

_STAMP = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')


@dataclass(frozen=True)
class Stream:
    """One topic the launcher watches.

    Attributes:
        key: short name used in :class:`Capture`; topic: name relative to the namespace;
        msgtype: ROS 2 type name; stamped: the message starts with a ``std_msgs/Header`` whose
        stamp is sim time (the bag timestamp is then that stamp); metrics: needed for the
        figures (always subscribed), else only recorded with ``--record``.
    """

    key: str
    topic: str
    msgtype: str
    stamped: bool = True
    metrics: bool = True


STREAMS = (
    Stream('ground_truth', 'ground_truth/odom', 'nav_msgs/msg/Odometry'),
    Stream('reference', 'reference', 'trajectory_msgs/msg/MultiDOFJointTrajectory'),
    Stream('attitude_setpoint', 'attitude_setpoint', 'trajectory_msgs/msg/MultiDOFJointTrajectory'),
    Stream('wrench', 'wrench_cmd', 'geometry_msgs/msg/WrenchStamped'),
    Stream('rates', 'rates_cmd', 'trajectory_msgs/msg/MultiDOFJointTrajectory'),
    Stream('fhat_position', 'position_controller/rbfnn/estimate',
           'geometry_msgs/msg/Vector3Stamped'),
    Stream('fhat_attitude', 'attitude_controller/rbfnn/estimate',
           'geometry_msgs/msg/Vector3Stamped'),
    Stream('clock', '/clock', 'rosgraph_msgs/msg/Clock', stamped=False, metrics=False),
    Stream('odom', 'odom', 'nav_msgs/msg/Odometry', metrics=False),
    Stream('weight_norm_position', 'position_controller/rbfnn/weight_norm', 'std_msgs/msg/Float64',
           stamped=False, metrics=False),
    Stream('weight_norm_attitude', 'attitude_controller/rbfnn/weight_norm', 'std_msgs/msg/Float64',
           stamped=False, metrics=False),
    # diagnostics are stamped with the wall clock: the bag uses the latest sim time instead
    Stream('diagnostics', 'diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', stamped=False,
           metrics=False),
)


TRUTH = ('ground_truth', 'odom')
"""What a run is scored against: the simulator's true state (``ground_truth/odom``) or, over an
autopilot that has no ground truth, its own estimate (``odom``)."""


def _check_truth(truth):
    if truth not in TRUTH:
        msg = f'truth: {truth!r} is not one of {list(TRUTH)}'
        raise ConfigError(msg)


def streams(record, truth='ground_truth'):
    """The streams to subscribe: the figures' ones (with the ``truth`` stream), plus the
    record-only ones when ``record``."""
    _check_truth(truth)
    return tuple(s for s in STREAMS if s.metrics or record or s.key == truth)


def message_class(msgtype):
    """The rclpy message class of ``pkg/msg/Name``."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def cdr_stamp_ns(data):
    """The first ``builtin_interfaces/Time`` of a CDR message (a Header's stamp, a Clock) [ns]."""
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


class Capture:
    """Raw messages per stream, as ``(bag_timestamp_ns, wall_ns, bytes)``, plus the sim clock.

    ``sim_ns`` follows ``/clock`` and the stamps of the ``truth`` stream (the plant's time).
    """

    def __init__(self, stream_list, truth='ground_truth'):
        self.streams = {s.key: s for s in stream_list}
        self.time_keys = ('clock', truth)
        self.messages = {s.key: [] for s in stream_list}
        self.sim_ns = None
        self.first_sim_ns = None
        self.first_wall_ns = None
        self.last_wall_ns = None
        self.bytes = 0
        self.undecodable = {}
        """Stream key -> messages skipped because they did not decode (``build_log``)."""

    def add(self, key, data, wall_ns):
        """Store one message (called from the subscription callback: keep it cheap)."""
        stream = self.streams[key]
        stamp = cdr_stamp_ns(data) if (stream.stamped or key == 'clock') else None
        if key in self.time_keys and stamp is not None:
            if self.sim_ns is None or stamp > self.sim_ns:
                self.sim_ns = stamp
            if self.first_sim_ns is None:
                self.first_sim_ns, self.first_wall_ns = stamp, wall_ns
            self.last_wall_ns = wall_ns
        if stamp is None:
            stamp = self.sim_ns if self.sim_ns is not None else 0
        self.messages[key].append((max(int(stamp), 0), wall_ns, bytes(data)))
        self.bytes += len(data)

    def counts(self):
        """Messages received per stream key."""
        return {k: len(v) for k, v in self.messages.items()}

    def command_timing(self, command='wrench'):
        """What the capture saw of the loop that answers the plant: ``{'rate_hz', 'p50_ms',
        'p99_ms', 'max_ms', 'samples'}`` or None (no answered step). The latency of a command
        is its time minus the time of the ``truth`` message it answers (the plant publishes both
        at once; the attitude loop stamps its command with the odometry it used); the rate is
        the commands' rate. A message's time is the ``wall_ns`` it was added with: its publish
        time for ``--compose`` (the launcher's monitor is handed it in-process), its arrival in
        the monitor after a DDS hop otherwise."""
        truth = {stamp: wall for stamp, wall, _d in self.messages.get(self.time_keys[1], ())}
        arrivals = [(wall, truth.get(stamp)) for stamp, wall, _d in self.messages.get(command, ())]
        lat = np.array([w - t for w, t in arrivals if t is not None and w >= t]) * 1e-6
        if lat.size < 2:
            return None
        walls = [w for w, _t in arrivals]
        span_s = (walls[-1] - walls[0]) * 1e-9
        return {'rate_hz': (len(walls) - 1) / span_s if span_s > 0 else None,
                'p50_ms': float(np.percentile(lat, 50)), 'p99_ms': float(np.percentile(lat, 99)),
                'max_ms': float(lat.max()), 'samples': int(lat.size)}


# ---------------------------------------------------------------------------------------------
def typestore():
    """The rosbags type store of ROS 2 Jazzy."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def bag_path(directory, scenario, stamp):
    """Where ``--record DIR`` writes: DIR itself if it does not exist, else a new folder inside."""
    directory = Path(directory)
    if not directory.exists():
        return directory
    if not directory.is_dir():
        msg = f'--record {directory}: exists and is not a directory'
        raise ConfigError(msg)
    base = directory / f'quad_fntsmc_{scenario or "run"}_{stamp}'
    path, n = base, 1
    while path.exists():
        path, n = Path(f'{base}_{n}'), n + 1
    return path


def write_bag(path, capture, namespace):
    """Write every captured message to a rosbag2 (sqlite3, version 8) at ``path``; return path.

    Topics are the absolute names (``/uav1/ground_truth/odom``); the messages are the CDR bytes
    as received, in time order per topic. At once, at the end: the launcher streams its bag
    with :class:`BagStream` instead (the same bag, readable while the run goes on).
    """
    from rosbags.rosbag2 import Writer
    store = typestore()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with Writer(path, version=8) as writer:
        for key, stream in capture.streams.items():
            msgs = capture.messages[key]
            if not msgs:
                continue
            conn = writer.add_connection(absolute_topic(namespace, stream.topic), stream.msgtype,
                                         typestore=store)
            for stamp, _wall, data in msgs:
                writer.write(conn, stamp, data)
    return path


FLUSH_PERIOD_S = 0.5
"""Wall time between the starts of two flushes of a :class:`BagStream` [s]. A killed launcher
loses what arrived after the start of the last completed flush: less than this plus a flush."""


class BagStream:
    """The ``--record`` bag at ``path``, written while the run goes on (module docstring).

    Created with an empty bag on disk (a ``metadata.yaml`` from the start); :meth:`flush` is
    called often from the thread that fills ``capture`` (cheap unless a period has passed);
    :meth:`close` completes the bag and returns its path. Topics are the absolute names
    (``/uav1/ground_truth/odom``); messages are the CDR bytes as received, with the capture's
    bag timestamps, in arrival order per topic; a topic is in the bag once it has a message.
    """

    FILES = ('.db3', '.alt.db3')
    """Suffixes of the two storage files after the bag's name (the first is rosbags' name)."""
    CHUNK_BYTES = 256 * 1024
    """A :meth:`flush` that is not due writes into the unlisted file once this much is pending
    (the writing is spread over the period, in chunks; a due one finishes it and switches)."""

    def __init__(self, path, capture, namespace, period_s=FLUSH_PERIOD_S):
        from rosbags.rosbag2 import Writer
        self.path = Path(path)
        self.capture, self.namespace, self.period_s = capture, namespace, float(period_s)
        self.flushes = 0
        self.closed = False
        self._store = typestore()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # rosbags' Writer refuses an existing path: both are made before the directory
        self._sides = [_Side(Writer(self.path, version=8), self.path / f'{self.path.name}{x}')
                       for x in self.FILES]
        self.path.mkdir(mode=0o755)
        for side in self._sides:
            side.open()
        self._sides[0].checkpoint()
        self._listed = 0  # the side metadata.yaml lists: never written until the other is
        self._due = time.monotonic() + self.period_s

    @property
    def listed_file(self):
        """The storage file ``metadata.yaml`` lists now."""
        return self._sides[self._listed].file

    def flush(self, force=False):
        """Write the captured messages the unlisted file lacks into it once ``CHUNK_BYTES`` are
        pending; when ``period_s`` has passed since the last switch began (or ``force``), write
        them all, commit and make ``metadata.yaml`` list that file. Returns True when it
        switched. Cheap when there is nothing to do: call it often."""
        if self.closed:
            return False
        now = time.monotonic()
        due = force or now >= self._due
        side = 1 - self._listed
        if due or self.capture.bytes - self._sides[side].bytes >= self.CHUNK_BYTES:
            self._sides[side].catch_up(self.capture, self.namespace, self._store)
        if not due:
            return False
        self._due = now + self.period_s
        self._sides[side].checkpoint()
        self._listed = side
        self.flushes += 1
        return True

    def close(self):
        """Complete and close ``NAME.db3`` (rosbags' ``Writer.close``: its metadata row and
        ``metadata.yaml``), delete ``NAME.alt.db3``; returns the bag path. Idempotent."""
        if self.closed:
            return self.path
        if self._listed == 0:  # the file completed last must not be the listed one
            self.flush(force=True)
        main, alt = self._sides
        main.catch_up(self.capture, self.namespace, self._store)
        main.writer.close()
        self.closed = True
        alt.writer.abort()
        alt.file.unlink(missing_ok=True)
        return self.path


class _Side:
    """One storage file of a :class:`BagStream`, with rosbags' ``Writer`` over it and how far
    into each stream of the capture it has been written."""

    def __init__(self, writer, file):
        self.writer, self.file = writer, file
        self.written = {}  # stream key -> messages written
        self.bytes = 0  # capture.bytes when it last caught up
        self.connections = {}  # stream key -> rosbags Connection

    def open(self):
        """What ``Writer.open`` does, with our file name."""
        self.writer.storage = _storage_class()(self.file)

    def catch_up(self, capture, namespace, store):
        """Write the messages of ``capture`` this file does not have yet."""
        self.bytes = capture.bytes
        for key, stream in capture.streams.items():
            msgs = capture.messages[key]
            start, end = self.written.get(key, 0), len(msgs)
            if start == end:
                continue
            conn = self.connections.get(key)
            if conn is None:
                conn = self.connections[key] = self.writer.add_connection(
                    absolute_topic(namespace, stream.topic), stream.msgtype, typestore=store)
            write = self.writer.write
            for i in range(start, end):
                stamp, _wall, data = msgs[i]
                write(conn, stamp, data)
            self.written[key] = end

    def checkpoint(self):
        """Commit, then replace ``metadata.yaml`` with this file's: rosbags' ``Writer.close``
        writes it (from the writer's counts, atomically) while a stand-in storage only commits;
        the real one stays open."""
        storage = self.writer.storage
        self.writer.storage = _CommitOnClose(storage)
        try:
            self.writer.close()
        finally:
            self.writer.storage = storage


class _CommitOnClose:
    """Stands in for a sqlite3 storage during ``Writer.close``: commits instead of closing."""

    def __init__(self, storage):
        self.path, self._storage = storage.path, storage

    def close(self, _version, _metadata):
        self._storage.conn.commit()


@functools.lru_cache(maxsize=1)
def _storage_class():
    """rosbags' sqlite3 storage writer on a file named by the caller (rosbags names the file
    after the bag directory, a :class:`BagStream` has two), no fsync and the rollback journal
    in memory: only a file that ``metadata.yaml`` does not list is ever written, and what a
    killed process wrote is in the page cache. (rosbags is imported here: an optional extra.)"""
    import sqlite3

    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

    class Storage(Sqlite3Writer):
        def __init__(self, path):  # Sqlite3Writer.__init__ with the file name given
            self.path = Path(path)
            self.conn = sqlite3.connect(f'file:{self.path}', uri=True)
            self.conn.execute('PRAGMA journal_mode=MEMORY')
            self.conn.execute('PRAGMA synchronous=OFF')
            self.conn.executescript(self.SQLITE_SCHEMA)
            self.cursor = self.conn.cursor()

    return Storage


def absolute_topic(namespace, topic):
    """``/ns/topic`` for a relative topic, the topic itself when it is absolute."""
    if topic.startswith('/'):
        return topic
    ns = (namespace or '').strip('/')
    return f'/{ns}/{topic}' if ns else f'/{topic}'


def read_bag_counts(path):
    """``{topic: message count}`` of a rosbag2 (used by the tests and for a quick look)."""
    from rosbags.rosbag2 import Reader
    with Reader(path) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


# ---------------------------------------------------------------------------------------------
def _decode(capture, key, fields):
    """Decode one stream into ``t`` [s] and the arrays ``fields`` (name -> fn(msg) -> values).

    A message that does not decode (a truncated or corrupted payload: rosbags raises one of
    several errors) or lacks a field (an empty trajectory) is skipped and counted in
    ``capture.undecodable[key]``: one bad message never costs the run its figures.
    """
    store = typestore()
    stream = capture.streams.get(key)
    msgs = capture.messages.get(key, []) if stream is not None else []
    fast = _FAST.get(stream.msgtype) if stream is not None else None
    stamps = []
    out = {name: [] for name in fields}
    for stamp, _wall, data in msgs:
        values = None
        if fast is not None:
            try:
                got = fast(data)
                values = {name: got[name] for name in fields}
            except (ValueError, IndexError, KeyError, TypeError, struct.error):
                values = None           # rosbags decides (and counts it if it fails too)
        if values is None:
            try:
                msg = store.deserialize_cdr(data, stream.msgtype)
                values = {name: fn(msg) for name, fn in fields.items()}
                for name, v in values.items():
                    np.asarray(v, dtype=float)      # a field that is not numbers: skipped too
            except Exception:  # noqa: BLE001 - any decoding failure of network input is a skip
                capture.undecodable[key] = capture.undecodable.get(key, 0) + 1
                continue
        stamps.append(stamp * 1e-9)
        for name, v in values.items():
            out[name].append(v)
    t = np.asarray(stamps, dtype=float)
    order = np.argsort(t, kind='stable')
    arrays = {name: np.asarray(vals, dtype=float)[order] if vals else None
              for name, vals in out.items()}
    return t[order], arrays


def _fast_odometry(data):
    pose = cdr.decode_odometry(data)[3]
    return {'position': pose[:3], 'quaternion': pose[3:]}


def _fast_trajectory(data):
    _stamp, _frame, names, (tfs, vels, accs, hold_ns) = cdr.decode_multidof(data)

    def joint(name, vectors):
        i = names.index(name) if name in names else len(vectors)
        return vectors[i][:3] if i < len(vectors) else (0.0, 0.0, 0.0)
    sec, nanosec = divmod(hold_ns, 1_000_000_000)
    return {'position': tfs[0][:3], 'velocity': joint(names[0], vels),
            'acceleration': joint(names[0], accs), 'jerk': joint(JERK_SNAP_JOINT, vels),
            'snap': joint(JERK_SNAP_JOINT, accs), 'hold': sec + nanosec * 1e-9,
            'quaternion_d': tfs[0][3:], 'thrust': tfs[0][2]}


def _fast_wrench(data):
    w = cdr.decode_wrench_stamped(data)[2]
    return {'thrust': w[2], 'torque': w[3:]}


def _fast_vector3(data):
    return {'v': cdr.decode_vector3_stamped(data)[2]}


_FAST = {'nav_msgs/msg/Odometry': _fast_odometry,
         'trajectory_msgs/msg/MultiDOFJointTrajectory': _fast_trajectory,
         'geometry_msgs/msg/WrenchStamped': _fast_wrench,
         'geometry_msgs/msg/Vector3Stamped': _fast_vector3}
"""The figures' fields straight from the CDR bytes (``nodes.cdr``, tens of times cheaper than a
rosbags message per sample; the same values, read with the field paths of :func:`build_log`).
A payload they cannot read goes to rosbags, which decides."""


def _v3(v):
    return (v.x, v.y, v.z)


def _quat(q):
    return (q.x, q.y, q.z, q.w)


def _hold_index(t_src, t):
    """For each time in ``t``: index of the latest ``t_src`` sample at or before it (-1: none)."""
    return np.searchsorted(t_src, t + 1e-9, side='right') - 1


def _held(t_src, values, t, width):
    """Zero-order hold of ``values`` (None: no samples -> NaN) at the times ``t``."""
    shape = (t.size,) if width == 1 else (t.size, width)
    if values is None:
        return np.full(shape, np.nan)
    idx = _hold_index(t_src, t)
    out = values[np.clip(idx, 0, None)].astype(float).reshape(shape)
    out[idx < 0] = np.nan
    return out


JERK_SNAP_JOINT = 'jerk_snap'
"""The reference's optional second joint (docs/interfaces.md; ``nodes.conversions`` writes it)."""


def held_reference(t_src, ref, t):
    """Reference position [m] at the times ``t``: the standing sample (the latest at or before)
    carried forward by its own velocity, acceleration, jerk and snap for at most its hold
    (``time_from_start``; 0: a plain zero-order hold). The trajectory node publishes in lockstep
    one sample per position period (interfaces.md), and the offline simulator's figures use the
    trajectory at every step; this rebuilds it between the samples."""
    pos = _held(t_src, ref['position'], t, 3)
    if ref['position'] is None:
        return pos
    idx = np.clip(_hold_index(t_src, t), 0, None)
    dt = np.minimum(t - t_src[idx], ref['hold'][idx])[:, None]
    return pos + dt * (ref['velocity'][idx] + dt / 2 * (ref['acceleration'][idx] + dt / 3 * (
        ref['jerk'][idx] + dt / 4 * ref['snap'][idx])))


def _point_joint(m, name, field):
    """``field`` ('velocities' | 'accelerations') linear vector of joint ``name`` (zero if
    absent) of the first point of a MultiDOFJointTrajectory."""
    vectors = getattr(m.points[0], field)
    i = list(m.joint_names).index(name) if name in m.joint_names else len(vectors)
    return _v3(vectors[i].linear) if i < len(vectors) else (0.0, 0.0, 0.0)


def attitude_error(q, qd):
    """Rotation angle [rad] between the unit quaternions (rows) ``q`` and ``qd``."""
    dot = np.abs(np.sum(q * qd, axis=1))
    norm = np.linalg.norm(q, axis=1) * np.linalg.norm(qd, axis=1)
    with np.errstate(invalid='ignore', divide='ignore'):
        d = np.where(norm > 0, dot / norm, 1.0)
    return 2.0 * np.arccos(np.minimum(d, 1.0))


def _translation_z(m):
    return m.points[0].transforms[0].translation.z


COMMAND_THRUST = {'wrench': ('wrench', lambda m: m.wrench.force.z),
                  'attitude': ('attitude_setpoint', _translation_z),
                  'rates': ('rates', _translation_z)}
"""Per command level (docs/interfaces.md): the stream whose thrust [N] the plant is flown with
and how to read it. Only ``wrench`` carries a torque; at the other levels it is the inner
loop's (an autopilot's, or the sim backend's) and is not on the graph."""


def _command(capture, level):
    """(t [s], thrust (n,) [N], torque (n, 3) [N m] or None) of the command stream of
    ``level``."""
    if level not in COMMAND_THRUST:
        msg = f'level: {level!r} is not one of {list(COMMAND_THRUST)}'
        raise ConfigError(msg)
    key, thrust = COMMAND_THRUST[level]
    fields = {'thrust': thrust}
    if level == 'wrench':
        fields['torque'] = lambda m: _v3(m.wrench.torque)
    t, cmd = _decode(capture, key, fields)
    return t, cmd['thrust'], cmd.get('torque')


def build_log(capture, t0_s=0.0, duration_s=None, level='wrench', truth='ground_truth'):
    """Per-control-step arrays joined on the stamps of the ``truth`` stream (sim-log names):
    ``ground_truth/odom`` of a simulator, or ``odom`` (the autopilot's estimate) over MAVLink.

    Every other stream is sampled with a zero-order hold at each true-state stamp (in lockstep
    the stamps are identical, so this is an exact join); the reference is carried forward from
    its standing sample by its derivatives (``held_reference``). ``level`` (``wrench``,
    ``attitude``, ``rates``: what the plant was commanded with) picks the thrust [N]: from
    ``wrench_cmd``, ``attitude_setpoint`` or ``rates_cmd`` (translation.z); the torque [N m] is
    known only at ``wrench`` (NaN otherwise). ``t`` [s] is relative to ``t0_s``; samples before
    the first reference/command or at/after ``duration_s`` [s] are dropped.
    """
    _check_truth(truth)
    t_gt, gt = _decode(capture, truth, {
        'position': lambda m: _v3(m.pose.pose.position),
        'quaternion': lambda m: _quat(m.pose.pose.orientation)})
    t_ref, ref = _decode(capture, 'reference', {
        'position': lambda m: _v3(m.points[0].transforms[0].translation),
        'velocity': lambda m: _point_joint(m, m.joint_names[0], 'velocities'),
        'acceleration': lambda m: _point_joint(m, m.joint_names[0], 'accelerations'),
        'jerk': lambda m: _point_joint(m, JERK_SNAP_JOINT, 'velocities'),
        'snap': lambda m: _point_joint(m, JERK_SNAP_JOINT, 'accelerations'),
        'hold': lambda m: m.points[0].time_from_start.sec +
        m.points[0].time_from_start.nanosec * 1e-9})
    t_sp, sp = _decode(capture, 'attitude_setpoint', {
        'quaternion_d': lambda m: _quat(m.points[0].transforms[0].rotation)})
    t_cmd, thrust, torque = _command(capture, level)
    t_fp, fp = _decode(capture, 'fhat_position', {'v': lambda m: _v3(m.vector)})
    t_fa, fa = _decode(capture, 'fhat_attitude', {'v': lambda m: _v3(m.vector)})
    _, unique = np.unique(t_gt, return_index=True)  # a re-published step counts once
    t_gt = t_gt[unique]
    gt = {k: None if v is None else v[unique] for k, v in gt.items()}
    log = {'position': _held(t_gt, gt['position'], t_gt, 3),
           'quaternion': _held(t_gt, gt['quaternion'], t_gt, 4),
           'position_ref': held_reference(t_ref, ref, t_gt),
           'quaternion_d': _held(t_sp, sp['quaternion_d'], t_gt, 4),
           'thrust': _held(t_cmd, thrust, t_gt, 1),
           'torque': _held(t_cmd, torque, t_gt, 3),
           'fhat_position': _held(t_fp, fp['v'], t_gt, 3),
           'fhat_attitude': _held(t_fa, fa['v'], t_gt, 3)}
    t = t_gt - t0_s
    keep = np.isfinite(log['position_ref'][:, 0]) & np.isfinite(log['thrust'])
    if duration_s is not None:
        keep &= t < duration_s - 1e-9
    log = {k: v[keep] for k, v in log.items()}
    log['t'] = t[keep]
    qd = log['quaternion_d']
    have_qd = np.isfinite(qd).all(axis=1) if qd.size else np.zeros(0, dtype=bool)
    log['attitude_error'] = np.where(have_qd, attitude_error(log['quaternion'],
                                                             np.nan_to_num(qd)), 0.0)
    return log


def mixer_saturation(vehicle, thrust, torque):
    """Per-sample saturation of the plant's mixer (true vehicle) for the commanded wrenches."""
    from quad_fntsmc.core import dynamics
    veh = vehicle.as_array()
    omega = np.zeros(4)
    sat = np.zeros(thrust.size, dtype=bool)
    for i in range(thrust.size):
        sat[i] = dynamics.mix(veh, float(thrust[i]), np.ascontiguousarray(torque[i]), omega) != 0
    return sat


def figures(log, vehicle, metric_start=5.0, failed=False):
    """The ``sim`` figures (``core.sim.METRIC_KEYS``) of a joined log; ``failed``: a node died.

    Without a torque in the log (levels ``attitude`` and ``rates``: NaN) the torque total
    variation [N m/s] and the mixer's ``saturated_fraction`` are unknown: NaN (JSON null), not
    a number made up from a zero torque."""
    from quad_fntsmc.core.sim import DIVERGE_M, compute_metrics
    if log['t'].size == 0:
        return {'rmse_position_m': math.nan, 'max_position_error_m': math.nan,
                'rmse_attitude_rad': math.nan, 'thrust_tv_n_per_s': math.nan,
                'torque_tv_nm_per_s': math.nan, 'saturated_fraction': math.nan,
                'diverged': True}
    torque_known = bool(np.isfinite(log['torque']).all())
    log['saturated'] = mixer_saturation(vehicle, log['thrust'], log['torque']) if torque_known \
        else np.full(log['t'].size, np.nan)
    err = np.linalg.norm(log['position'] - log['position_ref'], axis=1)
    diverged = bool(failed or not np.all(np.isfinite(log['position']))
                    or np.any(err > DIVERGE_M))
    out = compute_metrics(log['t'], log['position'], log['position_ref'],
                          log['attitude_error'], log['thrust'],
                          log['torque'], log['saturated'] if torque_known else None,
                          metric_start=metric_start, diverged=diverged)
    if not torque_known:
        out['torque_tv_nm_per_s'] = out['saturated_fraction'] = math.nan
    return out


def plot(log, path, title=''):
    """Position vs reference, error norm, thrust and torque over time, as a PNG at ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    t = log['t']
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for i, (axis, color) in enumerate(zip('xyz', ('C0', 'C1', 'C2'))):
        axes[0].plot(t, log['position'][:, i], color=color, label=axis)
        axes[0].plot(t, log['position_ref'][:, i], color=color, ls='--', lw=0.8)
    axes[0].set_ylabel('position [m]\n(dashed: reference)')
    axes[0].legend(loc='upper right', ncol=3)
    axes[1].plot(t, np.linalg.norm(log['position'] - log['position_ref'], axis=1), color='k')
    axes[1].set_ylabel('|error| [m]')
    axes[2].plot(t, log['thrust'], color='C3')
    axes[2].set_ylabel('thrust [N]')
    for i, axis in enumerate('xyz'):
        axes[3].plot(t, log['torque'][:, i], lw=0.8, label=axis)
    axes[3].set_ylabel('torque [N m]')
    axes[3].set_xlabel('sim time [s]')
    axes[3].legend(loc='upper right', ncol=3)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
