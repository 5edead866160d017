#!/usr/bin/env python3
"""Soak of the real-time node graph (issue 10, item 5): figures per node over an hour. Not in CI.

Usage::

    python benchmarks/soak.py --minutes 60                  # the soak (about 61 min of wall time)
    python benchmarks/soak.py --minutes 3 --sample-s 20     # a quick check of the script itself
    options: --sample-s 60  --plot soak.png  --json FILE  --namespace /soak  --controller NAME
             --params FILE  --warmup-s 30  --figure8-s 30  --hover-s 30  --goal-every-s 6
             --domain ID  --echo (the nodes' output on stderr)

The four nodes (trajectory, position_controller, attitude_controller, plant with the ``sim``
backend) run as separate processes with the launcher's commands (``quad_fntsmc.launcher``:
``config/quad_fntsmc.yaml``, the launch overrides, ``-r __ns:=NAMESPACE``) in REAL TIME (the
params file's ``lockstep: false``: loops on the wall clock at the configured rates, 500 Hz
attitude and plant, 100 Hz position and reference without a scenario). DDS is isolated as in the
other benchmarks: a ROS domain of its own (``--domain``, default 102 + pid % 100) and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. An in-process rclpy probe (own context, the nodes'
executor, raw CDR subscriptions, BEST_EFFORT with a 1000-deep history on the streams as the
nodes' own, RELIABLE on diagnostics and ``/rosout``) flies the graph and measures it.

Flight: the vehicle takes off to the hover point (``hover.position``, [0, 0, 1] m) during
``--warmup-s`` (not measured), then loops: ``kind: figure8`` for ``--figure8-s`` (a parameter set
on ``trajectory/set_parameters``: the trajectory node runs a minimum-jerk transfer onto it), then
``kind: hover`` for ``--hover-s`` with a ``goal_pose`` (PoseStamped, frame ``odom``) jump every
``--goal-every-s`` through GOALS (1.1-2.3 m apart, yaw +-1 rad; transfers at ``goal.max_speed``).
The default cycle (60 s) equals the default sample period, so every sample covers one cycle.

Every ``--sample-s`` seconds (and at the end) one sample is taken; interval figures cover the
time since the previous sample. Per node:

- ``rss_mib`` [MiB]: resident set size (psutil if installed, else ``/proc/<pid>/status`` VmRSS);
- ``cpu_pct`` [% of one core]: user + system CPU time over the interval / its wall time;
- ``threads``, ``fds`` [-]: thread count and open file descriptors (leak indicators);
- ``loop_rate_hz`` [Hz]: achieved rate over the interval. Trajectory and the controllers: the
  increase of the ``updates`` counter of their ``diagnostics`` over the increase of its header
  stamp (a 0.5 s ``loop_rate_hz`` window of 50 ticks is quantised to +-2 %, too coarse for a
  1 % target). Plant: the ``odom`` messages the probe received per second of the plant's
  diagnostics stamps (the plant's diagnostics carry no loop rate nor a count of odometry sent;
  see ``odom_skipped``). An odometry message the probe lost counts as not sent here; the
  probe's ``odom_unseen`` bounds how often that happened;
- ``lat_p50_ms``, ``lat_p99_ms`` [ms]: median and 99th percentile over the interval of the
  arrival time at the probe of the node's output minus its header stamp (one clock: every node
  stamps with the system clock in real time). attitude_controller: ``wrench_cmd`` minus the
  stamp it carries, which is that of the ``odom`` it answers (``trigger: odom``; only wrenches
  whose stamp matches a received odometry stamp count): the odometry-to-wrench latency, plant
  publish -> attitude loop -> probe. position_controller: ``attitude_setpoint`` (stamped at the
  start of its timer step: compute + transport), trajectory: ``reference`` (same), plant:
  ``odom`` (transport to the probe only). All include the probe's own scheduling delay;
- ``nan`` [-]: cumulative since the warm-up: messages with a NaN/inf field in the node's output
  stream as decoded by the probe, plus the node's own ``dropped_nonfinite`` (non-finite inputs it
  dropped; the trajectory's counter also counts goals in a wrong frame);
- ``drops`` [-]: cumulative: ``dropped_malformed`` (+ ``dropped_stale``, odometry with a stamp
  repeated or older than an answered step, and ``invalid_outputs``, core outputs replaced by the
  failsafe output, of the controllers) from diagnostics, plus payloads the probe could not
  decode;
- ``fs_entries`` [-]: cumulative failsafe entries, the controllers' ``failsafe A -> B`` log
  lines on ``/rosout`` with B not NOMINAL (catches a failsafe shorter than the 0.5 s
  diagnostics period); ``fs_reports`` [-]: cumulative diagnostics reports of a non-nominal state
  (controllers: level not OK; plant: ``state`` not RUNNING; trajectory: level not OK);
- plant only: ``odom_skipped`` [-] cumulative control steps integrated without an odometry
  message (a timer tick late by >= 1.5 periods integrates several periods at once:
  diagnostics ``steps`` minus odometry received), ``sim_rtf`` [-] sim time / wall time;
- position_controller only: ``track_rms_m``, ``track_max_m`` [m]: |reference position - latest
  odometry position| at each reference the probe receives (includes the reference's up to one
  period lead; a health figure of the adaptive loops, no target).

The probe process gets a table too (RSS, CPU: its share of the machine) with ``odom_unseen``
[-]: cumulative wrenches whose stamp is not among the odometry stamps the probe received (an
odometry the probe lost or got after the next sample; they are left out of the latency), and
``load_1min`` [-]: the machine's 1-minute load average (real-time figures depend on it: run
the soak on an otherwise idle machine).

At the end: one table per node (first and last value, least-squares slope per hour) and the
targets, PASS/FAIL each:

- RSS growth: slope <= 5 MiB/h per node;
- loop rate: every interval within 1 % of the node's nominal rate (``rate_hz`` /
  ``control_rate_hz`` read from the nodes' parameters);
- odometry-to-wrench p99 latency not rising: slope <= 10 % of the median p99 per hour. Why
  10 %: the p99 of a 60 s interval is set by scheduling hiccups; on an idle machine it should
  scatter by sigma ~ 10 % between intervals. The standard error of a least-squares slope over
  60 samples spread evenly over 1 h is sigma / sqrt(60 / 12) = 0.45 sigma per hour, ~4.5 %/h, so
  a 10 %/h bound is ~2.2 standard errors: a drift of that size is caught, noise seldom fails it.
  The standard error is printed with the slope: when it is near the bound the run was too
  noisy to tell (a loaded machine; a short run, whose slope is extrapolated to an hour);
- 0 failsafes (``fs_entries`` and ``fs_reports``) and 0 NaN (``nan``) in every node;
- every node alive to the end and stopped cleanly (exit 0, SIGINT or SIGTERM).

It writes a plot (matplotlib, Agg) of the figures over time to ``--plot`` and the raw samples as
JSON to ``--json``. The graph is stopped (SIGINT, then SIGTERM / SIGKILL after a grace) at the
end, when a node dies, and on Ctrl-C / SIGTERM, which still print the tables of the samples so
far (a last partial sample is taken). Exit codes: 0 every target met, 1 a target failed (or a
node died), 130 interrupted with no target failed.
"""

import argparse
import array
import json
import math
import os
import re
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quad_fntsmc import launcher  # noqa: E402
from quad_fntsmc.nodes import cdr  # noqa: E402

NODE_NAMES = ('trajectory', 'position_controller', 'attitude_controller', 'plant')
OUTPUT_STREAM = {'trajectory': 'reference', 'position_controller': 'attitude_setpoint',
                 'attitude_controller': 'wrench_cmd', 'plant': 'odom'}
"""The stream each node publishes (watched for NaN, latency and rate)."""
RATE_PARAMETER = {'trajectory': 'rate_hz', 'position_controller': 'rate_hz',
                  'attitude_controller': 'rate_hz', 'plant': 'control_rate_hz'}
GOALS = ((1.0, 0.5, 1.5, 0.5), (-1.0, 0.5, 1.0, -0.5), (-0.5, -1.0, 2.0, 1.0),
         (0.0, 0.0, 1.0, 0.0))
"""goal_pose jumps of the hover phase: x, y, z [m] ENU, yaw [rad]."""
RSS_SLOPE_MAX_MIB_H = 5.0
RATE_TOLERANCE = 0.01
P99_SLOPE_MAX_FRACTION_H = 0.10
STARTUP_TIMEOUT_S = 120.0
STOP_GRACE_S = 5.0
EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130
FIGURES = {
    # name: (unit, format)
    'rss_mib': ('MiB', '.2f'), 'cpu_pct': ('%core', '.1f'), 'threads': ('-', '.0f'),
    'fds': ('-', '.0f'), 'loop_rate_hz': ('Hz', '.3f'), 'lat_p50_ms': ('ms', '.3f'),
    'lat_p99_ms': ('ms', '.3f'), 'nan': ('-', '.0f'), 'drops': ('-', '.0f'),
    'fs_entries': ('-', '.0f'), 'fs_reports': ('-', '.0f'), 'odom_skipped': ('-', '.0f'),
    'sim_rtf': ('-', '.4f'), 'track_rms_m': ('m', '.4f'), 'track_max_m': ('m', '.4f'),
    'odom_unseen': ('-', '.0f'), 'load_1min': ('-', '.2f'),
}
PROCESS_FIGURES = ('rss_mib', 'cpu_pct', 'threads', 'fds')


def _log(msg):
    print(f'soak: {msg}', file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
# process figures
class ProcStats:
    """RSS [MiB], CPU [% of one core] since the previous read, threads and fds of one pid."""

    def __init__(self, pid):
        self.pid = pid
        self.tick = os.sysconf('SC_CLK_TCK')
        self.last = None        # (cpu s, wall s)
        try:
            import psutil
            self.ps = psutil.Process(pid)
        except Exception:  # noqa: BLE001 - psutil not installed, or the pid gone
            self.ps = None

    def _cpu_s(self):
        if self.ps is not None:
            t = self.ps.cpu_times()
            return t.user + t.system
        fields = Path(f'/proc/{self.pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / self.tick    # utime, stime

    def _rss_threads(self):
        if self.ps is not None:
            return self.ps.memory_info().rss / 2 ** 20, self.ps.num_threads()
        rss = threads = math.nan
        for line in Path(f'/proc/{self.pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                rss = int(line.split()[1]) / 1024.0
            elif line.startswith('Threads:'):
                threads = int(line.split()[1])
        return rss, threads

    def read(self):
        """{rss_mib, cpu_pct, threads, fds}; NaN for what cannot be read (a dead process)."""
        out = dict.fromkeys(PROCESS_FIGURES, math.nan)
        try:
            cpu, wall = self._cpu_s(), time.monotonic()
            out['rss_mib'], out['threads'] = self._rss_threads()
            out['fds'] = len(os.listdir(f'/proc/{self.pid}/fd'))
        except (OSError, ValueError, IndexError):
            return out
        except Exception:  # noqa: BLE001 - psutil.NoSuchProcess and friends
            return out
        if self.last is not None and wall > self.last[1]:
            out['cpu_pct'] = 100.0 * (cpu - self.last[0]) / (wall - self.last[1])
        self.last = (cpu, wall)
        return out


# ---------------------------------------------------------------------------------------------
# the probe
class Probe:
    """rclpy node in the graph's namespace: watches the streams (raw CDR), diagnostics and
    ``/rosout``; switches the trajectory and publishes goal poses."""

    def __init__(self, namespace):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from nav_msgs.msg import Odometry
        from rcl_interfaces.msg import Log
        from rcl_interfaces.srv import GetParameters, SetParameters
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        from quad_fntsmc.nodes.common import make_executor
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('soak_probe', namespace=namespace, context=self.context,
                                      enable_rosout=False)

        def qos(depth, reliable=True):
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                              reliability=ReliabilityPolicy.RELIABLE if reliable else
                              ReliabilityPolicy.BEST_EFFORT,
                              durability=DurabilityPolicy.VOLATILE)
        # the streams BEST_EFFORT, as the nodes' own stream subscriptions: a reliable probe
        # makes the (starved) publishers retransmit to it; a deep history instead
        stream = qos(1000, reliable=False)
        self.streams = tuple(OUTPUT_STREAM.values())
        self.arrival = {k: array.array('q') for k in self.streams}   # this interval [ns]
        self.stamp = {k: array.array('q') for k in self.streams}
        self.count = dict.fromkeys(self.streams, 0)     # since start (not reset)
        self.nan = dict.fromkeys(self.streams, 0)       # since measuring
        self.bad = dict.fromkeys(self.streams, 0)       # undecodable, since measuring
        self.last_pos = None
        self.track = [0.0, 0, 0.0]                      # sum sq, n, max (this interval)
        self.diag = {}              # node -> latest (stamp ns, values, level, odom count)
        self.reports = dict.fromkeys(NODE_NAMES, 0)     # non-nominal diagnostics, measuring
        self.entries = dict.fromkeys(NODE_NAMES, 0)     # failsafe entries (rosout), measuring
        self.warnings = dict.fromkeys(NODE_NAMES, 0)    # WARN+ log lines, measuring
        self.first_logs = []
        self.measuring_since_ns = None                  # wall ns
        node = self.node
        node.create_subscription(Odometry, 'odom', self._on_odom, stream, raw=True)
        node.create_subscription(WrenchStamped, 'wrench_cmd', self._on_wrench, stream, raw=True)
        node.create_subscription(MultiDOFJointTrajectory, 'attitude_setpoint',
                                 lambda d: self._on_multidof('attitude_setpoint', d), stream,
                                 raw=True)
        node.create_subscription(MultiDOFJointTrajectory, 'reference',
                                 lambda d: self._on_multidof('reference', d), stream, raw=True)
        node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diag, qos(50))
        node.create_subscription(Log, '/rosout', self._on_log, qos(500))
        self.goal_pub = node.create_publisher(PoseStamped, 'goal_pose', qos(10))
        self.set_client = node.create_client(SetParameters, 'trajectory/set_parameters')
        self.get_clients = {n: node.create_client(GetParameters, f'{n}/get_parameters')
                            for n in NODE_NAMES}
        self.executor = make_executor(self.context)
        self.executor.add_node(node)

    # ----- callbacks (cheap: they run for every message) ---------------------------------------
    def _keep(self, key, stamp):
        self.arrival[key].append(time.time_ns())
        self.stamp[key].append(stamp)
        self.count[key] += 1

    def _on_odom(self, data):
        try:
            stamp, _f, _c, pose, twist = cdr.decode_odometry(data)
        except cdr.CdrError:
            self.bad['odom'] += 1
            return
        self._keep('odom', stamp)
        if not math.isfinite(sum(pose) + sum(twist)):
            self.nan['odom'] += 1
            return
        self.last_pos = pose[:3]

    def _on_wrench(self, data):
        try:
            stamp, _f, w = cdr.decode_wrench_stamped(data)
        except cdr.CdrError:
            self.bad['wrench_cmd'] += 1
            return
        self._keep('wrench_cmd', stamp)
        if not math.isfinite(sum(w)):
            self.nan['wrench_cmd'] += 1

    def _on_multidof(self, key, data):
        try:
            stamp, _f, _n, point = cdr.decode_multidof(data)
        except cdr.CdrError:
            self.bad[key] += 1
            return
        self._keep(key, stamp)
        if point is None or not point[0]:
            self.bad[key] += 1
            return
        tf, vels, accs, _hold = point
        if not math.isfinite(sum(sum(v) for v in (*tf, *vels, *accs))):
            self.nan[key] += 1
            return
        if key == 'reference' and self.last_pos is not None:
            e = math.dist(tf[0][:3], self.last_pos)
            self.track[0] += e * e
            self.track[1] += 1
            self.track[2] = max(self.track[2], e)

    def _on_diag(self, msg):
        for st in msg.status:
            name = st.name.rstrip('/').split('/')[-1]
            if name not in NODE_NAMES:
                continue
            values = {kv.key: kv.value for kv in st.values}
            level = int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) else \
                int(st.level)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.diag[name] = (stamp, values, level, self.count['odom'])
            if self.measuring_since_ns is None:
                continue
            nominal = values.get('state') == 'RUNNING' if name == 'plant' else level == 0
            if not nominal:
                self.reports[name] += 1

    def _on_log(self, msg):
        name = msg.name.split('.')[-1]
        if name not in NODE_NAMES or self.measuring_since_ns is None:
            return
        if msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec < self.measuring_since_ns:
            return
        level = int.from_bytes(msg.level, 'little') if isinstance(msg.level, bytes) else \
            int(msg.level)
        if level >= 30:     # WARN, ERROR, FATAL
            self.warnings[name] += 1
            if len(self.first_logs) < 20:
                self.first_logs.append(f'[{name}] {msg.msg}')
        m = re.search(r'failsafe (\w+) -> (\w+)', msg.msg)
        if m and m.group(2) != 'NOMINAL':
            self.entries[name] += 1

    # ----- control -----------------------------------------------------------------------------
    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def start_measuring(self):
        """Counters from here on; the interval buffers restart."""
        self.measuring_since_ns = time.time_ns()
        for k in self.streams:
            self.nan[k] = self.bad[k] = 0
        for n in NODE_NAMES:
            self.reports[n] = self.entries[n] = self.warnings[n] = 0
        self.take_interval()

    def take_interval(self):
        """The interval's (arrival, stamp) arrays per stream and tracking figures; restarts."""
        out = {k: (np.frombuffer(self.arrival[k], dtype=np.int64).copy(),
                   np.frombuffer(self.stamp[k], dtype=np.int64).copy()) for k in self.streams}
        for k in self.streams:
            self.arrival[k] = array.array('q')
            self.stamp[k] = array.array('q')
        track = self.track
        self.track = [0.0, 0, 0.0]
        return out, track

    def get_parameter(self, node, name, timeout_s=10.0):
        """A node's double/int parameter, or None."""
        from rcl_interfaces.srv import GetParameters
        client = self.get_clients[node]
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready() and time.monotonic() < deadline:
            self.spin_for(0.05)
        if not client.service_is_ready():
            return None
        future = client.call_async(GetParameters.Request(names=[name]))
        while not future.done() and time.monotonic() < deadline:
            self.spin_for(0.02)
        if not future.done() or not future.result().values:
            return None
        v = future.result().values[0]
        return float(v.double_value if v.type == 3 else v.integer_value)

    def set_kind(self, kind):
        """Ask the trajectory node for ``kind`` (asynchronous); returns the future or None."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        if not self.set_client.service_is_ready():
            return None
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=kind)
        return self.set_client.call_async(
            SetParameters.Request(parameters=[Parameter(name='kind', value=value)]))

    def publish_goal(self, x, y, z, yaw):
        from geometry_msgs.msg import PoseStamped
        msg = PoseStamped()
        msg.header.frame_id = 'odom'
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        self.goal_pub.publish(msg)

    def close(self):
        import rclpy
        try:
            self.executor.shutdown()
        except Exception:  # noqa: BLE001 - best effort at teardown
            pass
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# ---------------------------------------------------------------------------------------------
# the flight
class Pattern:
    """figure8 for ``figure8_s``, then hover for ``hover_s`` with a goal every ``goal_every_s``,
    in a loop."""

    def __init__(self, probe, figure8_s, hover_s, goal_every_s):
        self.probe = probe
        self.figure8_s, self.hover_s, self.goal_every_s = figure8_s, hover_s, goal_every_s
        self.t0 = self.phase = self.next_goal = None
        self.goal_index = 0
        self.pending = []
        self.stats = {'switches': 0, 'switch_failed': 0, 'goals': 0}

    def poll(self, now):
        if self.t0 is None:
            self.t0 = now
        tc = (now - self.t0) % (self.figure8_s + self.hover_s)
        phase = 'figure8' if tc < self.figure8_s else 'hover'
        if phase != self.phase:
            future = self.probe.set_kind(phase)
            if future is None:
                self.stats['switch_failed'] += 1
                _log(f'trajectory/set_parameters not ready: kind {phase} not set')
            else:
                self.pending.append((phase, future))
            self.phase = phase
            self.stats['switches'] += 1
            self.next_goal = now + self.goal_every_s
        elif phase == 'hover' and now >= self.next_goal:
            self.probe.publish_goal(*GOALS[self.goal_index % len(GOALS)])
            self.goal_index += 1
            self.stats['goals'] += 1
            self.next_goal += self.goal_every_s
        for item in [p for p in self.pending if p[1].done()]:
            self.pending.remove(item)
            results = item[1].result().results
            if not results or not results[0].successful:
                self.stats['switch_failed'] += 1
                reason = results[0].reason if results else 'no result'
                _log(f'kind {item[0]} rejected: {reason}')


# ---------------------------------------------------------------------------------------------
# sampling
def _percentiles(values):
    if values.size == 0:
        return math.nan, math.nan
    return float(np.percentile(values, 50)), float(np.percentile(values, 99))


class Sampler:
    """Turns the probe's data and the processes' figures into one sample per call."""

    def __init__(self, probe, stats, t0, plant_rate_hz):
        self.probe, self.stats, self.t0 = probe, stats, t0
        self.plant_rate_hz = plant_rate_hz
        self.prev_diag = dict(probe.diag)
        self.base_counters = {n: self._counters(n) for n in NODE_NAMES}
        self.odom_skipped = 0
        self.tail_odom = np.zeros(0, dtype=np.int64)    # the last odom stamps (matching)
        self.matched = [0, 0]                           # wrenches matched / seen
        self.unseen = 0         # wrenches answering an odometry the probe did not receive
        self.samples = []

    def _counters(self, name):
        """(nonfinite, drops) cumulative in the node's latest diagnostics."""
        d = self.probe.diag.get(name)
        if d is None:
            return 0, 0
        v = d[1]

        def num(key):
            try:
                return int(float(v.get(key, 0)))
            except ValueError:
                return 0
        return num('dropped_nonfinite'), (num('dropped_malformed') + num('dropped_stale')
                                          + num('invalid_outputs'))

    def sample(self, first=False):
        probe = self.probe
        now = time.monotonic()
        streams, track = probe.take_interval()
        s = {'t_s': now - self.t0, 'wall_time': time.time(), 'nodes': {}}
        for name in (*NODE_NAMES, 'probe'):
            s['nodes'][name] = self.stats[name].read()
            if first:
                s['nodes'][name]['cpu_pct'] = math.nan     # no interval yet
        odom_arr, odom_st = streams['odom']
        for name in NODE_NAMES:
            f = s['nodes'][name]
            key = OUTPUT_STREAM[name]
            arr, st = streams[key]
            if name == 'attitude_controller':
                known = np.concatenate([self.tail_odom, odom_st])
                ok = np.isin(st, known)
                self.matched[0] += int(ok.sum())
                self.matched[1] += int(ok.size)
                self.unseen += int(ok.size - ok.sum())
                arr, st = arr[ok], st[ok]
            lat = (arr - st) * 1e-6
            f['lat_p50_ms'], f['lat_p99_ms'] = _percentiles(lat) if not first else \
                (math.nan, math.nan)
            f['loop_rate_hz'] = math.nan if first else self._rate(name)
            nonfinite, drops = self._counters(name)
            base = self.base_counters[name]
            f['nan'] = probe.nan[key] + nonfinite - base[0]
            f['drops'] = probe.bad[key] + drops - base[1]
            f['fs_entries'] = probe.entries[name]
            f['fs_reports'] = probe.reports[name]
        self.tail_odom = odom_st[-50:]
        plant = s['nodes']['plant']
        plant['sim_rtf'] = math.nan
        d0, d1 = self.prev_diag.get('plant'), probe.diag.get('plant')
        if not first and d0 is not None and d1 is not None and d1[0] > d0[0]:
            try:
                steps = int(d1[1]['steps']) - int(d0[1]['steps'])
                self.odom_skipped += max(steps - (d1[3] - d0[3]), 0)
                if self.plant_rate_hz:
                    plant['sim_rtf'] = steps / self.plant_rate_hz / ((d1[0] - d0[0]) * 1e-9)
            except (KeyError, ValueError):
                pass
        plant['odom_skipped'] = self.odom_skipped
        s['nodes']['probe']['odom_unseen'] = self.unseen
        s['nodes']['probe']['load_1min'] = os.getloadavg()[0]
        pos = s['nodes']['position_controller']
        pos['track_rms_m'] = math.sqrt(track[0] / track[1]) if track[1] else math.nan
        pos['track_max_m'] = track[2] if track[1] else math.nan
        s['messages'] = {k: int(v[0].size) for k, v in streams.items()}
        self.prev_diag = dict(probe.diag)
        self.samples.append(s)
        return s

    def _rate(self, name):
        d0, d1 = self.prev_diag.get(name), self.probe.diag.get(name)
        if d0 is None or d1 is None or d1[0] <= d0[0]:
            return math.nan
        dt = (d1[0] - d0[0]) * 1e-9
        if name == 'plant':
            return (d1[3] - d0[3]) / dt
        try:
            return (int(d1[1]['updates']) - int(d0[1]['updates'])) / dt
        except (KeyError, ValueError):
            return math.nan


# ---------------------------------------------------------------------------------------------
# report
def _series(samples, node, key):
    t = np.array([s['t_s'] for s in samples]) / 3600.0
    y = np.array([s['nodes'][node].get(key, math.nan) for s in samples], dtype=float)
    return t, y


def _fit(t, y):
    """(first, last, slope per hour, its standard error) of the finite points."""
    ok = np.isfinite(y)
    t, y = t[ok], y[ok]
    if y.size == 0:
        return math.nan, math.nan, math.nan, math.nan
    if y.size < 2 or np.ptp(t) <= 0:
        return float(y[0]), float(y[-1]), math.nan, math.nan
    slope, icpt = np.polyfit(t, y, 1)
    se = math.nan
    if y.size > 2:
        resid = y - (slope * t + icpt)
        se = math.sqrt(float(resid @ resid) / (y.size - 2) / float(((t - t.mean()) ** 2).sum()))
    return float(y[0]), float(y[-1]), float(slope), se


def evaluate(samples, nominal, exits, alive_failure):
    """Rows per node [(figure, first, last, slope, target text, verdict)] and the checks
    [(node, target, verdict, detail)]."""
    tables, checks = {}, []
    for node in (*NODE_NAMES, 'probe'):
        keys = [k for k in FIGURES if samples and k in samples[0]['nodes'][node]]
        rows = []
        for key in keys:
            t, y = _series(samples, node, key)
            first, last, slope, se = _fit(t, y)
            target, verdict, detail = '', None, ''
            if node == 'probe':
                pass
            elif key == 'rss_mib':
                target = f'slope <= {RSS_SLOPE_MAX_MIB_H:g}/h'
                verdict = bool(slope <= RSS_SLOPE_MAX_MIB_H) if math.isfinite(slope) else None
                detail = f'slope {slope:+.3f} MiB/h (se {se:.3f})'
            elif key == 'loop_rate_hz':
                nom = nominal.get(node)
                target = f'{nom:g} +-{RATE_TOLERANCE:.0%}' if nom else ''
                finite = y[np.isfinite(y)]
                if nom and finite.size:
                    worst = float(finite[np.argmax(np.abs(finite - nom))])
                    verdict = bool(np.all(np.abs(finite - nom) <= RATE_TOLERANCE * nom))
                    detail = f'worst interval {worst:.3f} Hz ({(worst / nom - 1):+.2%})'
            elif key == 'lat_p99_ms' and node == 'attitude_controller':
                finite = y[np.isfinite(y)]
                med = float(np.median(finite)) if finite.size else math.nan
                bound = P99_SLOPE_MAX_FRACTION_H * med
                target = f'slope <= {bound:.3f}/h'
                verdict = bool(slope <= bound) if math.isfinite(slope) else None
                detail = f'slope {slope:+.4f} ms/h (se {se:.4f}), median p99 {med:.3f} ms'
            elif key in ('nan', 'fs_entries', 'fs_reports'):
                target = '0'
                verdict = bool(np.nanmax(y) == 0) if np.isfinite(y).any() else None
                detail = f'{int(np.nanmax(y)) if np.isfinite(y).any() else "?"}'
            rows.append((key, first, last, slope, target, verdict))
            if target:
                checks.append((node, key, verdict, detail))
        tables[node] = rows
    for node in NODE_NAMES:
        code = exits.get(node)
        ok = code is not None and launcher.stopped_cleanly(code) and alive_failure != node
        checks.append((node, 'alive, clean stop', ok,
                       'died during the run' if alive_failure == node else
                       launcher.describe_exit(code)))
    return tables, checks


def _fmt(value, spec):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    return format(value, spec)


def print_report(tables, checks, meta):
    print(f'\nsoak of the real-time node graph: {meta["samples"]} samples over '
          f'{meta["measured_s"] / 60:.1f} min (every {meta["sample_s"]:g} s; controller '
          f'{meta["controller"]}; namespace {meta["namespace"]}; ROS domain {meta["domain"]}; '
          f'{meta["cpus"]} CPUs, load {meta["load_start"]:.2f} -> {meta["load_end"]:.2f})')
    if meta['measured_s'] < 1800:
        print(f'(a {meta["measured_s"] / 60:.1f}-minute run: the slopes per hour are '
              'extrapolated from it; the 60-minute run gives the verdict)')
    for node, rows in tables.items():
        nom = meta['nominal'].get(node)
        pid = meta['pids'].get(node)
        head = f'\n{node} (pid {pid}' + (f', nominal {nom:g} Hz)' if nom else ')')
        print(head)
        print(f'| {"figure":14s} | {"unit":5s} | {"first":>10s} | {"last":>10s} | '
              f'{"slope /h":>10s} | {"target":>18s} | {"result":6s} |')
        print(f'|{"-" * 16}|{"-" * 7}|{"-" * 12}|{"-" * 12}|{"-" * 12}|{"-" * 20}|{"-" * 8}|')
        for key, first, last, slope, target, verdict in rows:
            unit, spec = FIGURES[key]
            res = '' if not target else ('PASS' if verdict else ('n/a' if verdict is None
                                                                 else 'FAIL'))
            print(f'| {key:14s} | {unit:5s} | {_fmt(first, spec):>10s} | {_fmt(last, spec):>10s}'
                  f' | {_fmt(slope, "+.3f"):>10s} | {target:>18s} | {res:6s} |')
    print('\ntargets')
    for node, key, verdict, detail in checks:
        res = 'PASS' if verdict else ('N/A ' if verdict is None else 'FAIL')
        print(f'  {res}  {node:20s} {key:18s} {detail}')


def plot(samples, nominal, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 2, figsize=(13, 10), sharex=True)
    t = np.array([s['t_s'] for s in samples]) / 60.0
    colors = dict(zip((*NODE_NAMES, 'probe'), ('C0', 'C1', 'C2', 'C3', 'C7')))

    def series(node, key):
        return np.array([s['nodes'][node].get(key, math.nan) for s in samples], dtype=float)
    ax = axes[0, 0]
    for node in (*NODE_NAMES, 'probe'):
        ax.plot(t, series(node, 'rss_mib'), 'o-', ms=3, color=colors[node], label=node)
    ax.set_ylabel('RSS [MiB]')
    ax.legend(fontsize=7)
    ax = axes[0, 1]
    for node in (*NODE_NAMES, 'probe'):
        ax.plot(t, series(node, 'cpu_pct'), 'o-', ms=3, color=colors[node], label=node)
    ax.set_ylabel('CPU [% of one core]')
    ax = axes[1, 0]
    for node in NODE_NAMES:
        if nominal.get(node):
            ax.plot(t, 100.0 * (series(node, 'loop_rate_hz') / nominal[node] - 1.0), 'o-',
                    ms=3, color=colors[node], label=f'{node} ({nominal[node]:g} Hz)')
    ax.axhspan(-100 * RATE_TOLERANCE, 100 * RATE_TOLERANCE, color='0.9')
    ax.set_ylabel('loop rate - nominal [%]')
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    for node in NODE_NAMES:
        ax.plot(t, series(node, 'lat_p99_ms'), 'o-', ms=3, color=colors[node],
                label=f'{node} p99')
        ax.plot(t, series(node, 'lat_p50_ms'), 'x--', ms=3, color=colors[node], lw=0.8)
    ax.set_ylabel('output latency [ms] (o p99, x p50)')
    ax.set_yscale('log')
    ax.legend(fontsize=7)
    ax = axes[2, 0]
    for node in NODE_NAMES:
        for key, style in (('nan', 'o-'), ('drops', 's--'), ('fs_entries', '^-'),
                           ('fs_reports', 'v:')):
            y = series(node, key)
            if np.nanmax(y, initial=0) > 0:
                ax.plot(t, y, style, ms=3, color=colors[node], label=f'{node} {key}')
    ax.set_ylabel('counters since warm-up [-]')
    if ax.lines:
        ax.legend(fontsize=7, loc='upper left')
    twin = ax.twinx()
    twin.plot(t, series('plant', 'odom_skipped'), 'd:', ms=3, color='k', lw=1.0)
    twin.set_ylabel('plant odom_skipped (dotted) [-]')
    ax.set_xlabel('time [min]')
    ax = axes[2, 1]
    ax.plot(t, series('position_controller', 'track_rms_m'), 'o-', ms=3, label='rms')
    ax.plot(t, series('position_controller', 'track_max_m'), 's--', ms=3, label='max')
    ax.set_ylabel('|reference - odometry| [m]')
    ax.set_yscale('log')
    twin = axes[0, 1].twinx()
    twin.plot(t, series('probe', 'load_1min'), 'k:', lw=1.0)
    twin.set_ylabel('load average, 1 min (dotted) [-]')
    ax.legend(fontsize=7)
    ax.set_xlabel('time [min]')
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    fig.suptitle('soak of the real-time node graph (figures per sample interval)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
def _start_graph(cfg, scratch, echo):
    launcher.warm_numba_cache(cfg)
    overrides = launcher.write_overrides(cfg, scratch)
    children = [launcher.Child(name, launcher.node_command(cfg, name, module,
                                                           overrides_file=overrides))
                for name, module in cfg.graph().nodes()]
    group = launcher.ProcessGroup(children, env=launcher.child_env(), echo=echo)
    group.start()
    return group


def _dead(group):
    dead = group.first_exited()
    if dead is not None:
        _log(f'node {dead.name} exited ({launcher.describe_exit(dead.returncode)}); last '
             'output:\n  ' + '\n  '.join(dead.tail))
    return dead


def build_parser():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--minutes', type=float, default=60.0, help='measured time [min]')
    p.add_argument('--sample-s', type=float, default=60.0, help='sample period [s]')
    p.add_argument('--warmup-s', type=float, default=30.0,
                   help='take-off and settling before the measurement [s]')
    p.add_argument('--figure8-s', type=float, default=30.0, help='figure8 phase [s]')
    p.add_argument('--hover-s', type=float, default=30.0, help='hover phase [s]')
    p.add_argument('--goal-every-s', type=float, default=6.0,
                   help='a goal_pose jump this often in the hover phase [s]')
    p.add_argument('--plot', default='soak.png', metavar='PATH',
                   help="plot (PNG; '' for none)")
    p.add_argument('--json', metavar='PATH', help='write the raw samples as JSON')
    p.add_argument('--namespace', default='/soak', help='namespace of the graph')
    p.add_argument('--controller', help='controller of both loops (default: the params file)')
    p.add_argument('--params', metavar='FILE', help='params file (default: the package\'s)')
    p.add_argument('--domain', type=int, help='ROS_DOMAIN_ID (default: 102 + pid %% 100)')
    p.add_argument('--echo', action='store_true', help="the nodes' output on stderr")
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.minutes <= 0 or args.sample_s <= 0:
        _log('--minutes and --sample-s must be positive')
        return 2
    os.environ['ROS_DOMAIN_ID'] = str(args.domain if args.domain is not None
                                      else 102 + os.getpid() % 100)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    measure_s = args.minutes * 60.0
    launch_args = ['--namespace', args.namespace, '--duration',
                   str(args.warmup_s + measure_s + 3600.0)]
    launch_args += ['--controller', args.controller] if args.controller else []
    launch_args += ['--params', args.params] if args.params else []
    cfg = launcher.resolve_config(launcher.build_parser().parse_args(launch_args))
    if cfg.lockstep:
        _log('the params file sets lockstep: true; the soak runs in real time only')
        return 2
    load_start = os.getloadavg()[0]
    probe = Probe(cfg.namespace)
    stats = {'probe': ProcStats(os.getpid())}
    group = None
    sampler = None
    failure = None
    interrupted = False
    nominal = {}
    pattern = Pattern(probe, args.figure8_s, args.hover_s, args.goal_every_s)
    exits = {}
    t_start = None
    with launcher._Interrupt() as interrupt, \
            tempfile.TemporaryDirectory(prefix='soak_') as scratch:
        try:
            _log(f'starting the graph (namespace {cfg.namespace}, domain '
                 f'{os.environ["ROS_DOMAIN_ID"]}, controller {cfg.controller})')
            group = _start_graph(cfg, scratch, args.echo)
            for child in group.children:
                stats[child.name] = ProcStats(child.pid)
            deadline = time.monotonic() + STARTUP_TIMEOUT_S
            while interrupt.signum is None and failure is None:
                probe.spin_for(0.1)
                if _dead(group) is not None:
                    failure = group.first_exited().name
                elif probe.count['wrench_cmd'] > 50 and \
                        probe.diag.get('plant', (0, {}))[1].get('state') == 'RUNNING':
                    break
                elif time.monotonic() > deadline:
                    failure = 'startup'
                    _log(f'no wrench_cmd / running plant within {STARTUP_TIMEOUT_S:g} s')
            if failure is None and interrupt.signum is None:
                for node in NODE_NAMES:
                    nominal[node] = probe.get_parameter(node, RATE_PARAMETER[node])
                _log(f'graph running; nominal rates {nominal}; warm-up {args.warmup_s:g} s')
                t_end = time.monotonic() + args.warmup_s
                while interrupt.signum is None and time.monotonic() < t_end:
                    probe.spin_for(0.1)
                    if _dead(group) is not None:
                        failure = group.first_exited().name
                        break
            if failure is None and interrupt.signum is None:
                for s in stats.values():
                    s.read()
                probe.start_measuring()
                t_start = time.monotonic()
                sampler = Sampler(probe, stats, t_start, nominal.get('plant'))
                sampler.sample(first=True)
                n_samples = max(int(math.ceil(measure_s / args.sample_s - 1e-9)), 1)
                next_i = 1
                _log(f'measuring {args.minutes:g} min, a sample every {args.sample_s:g} s')
                while True:
                    pattern.poll(time.monotonic())
                    probe.spin_for(0.05)
                    if interrupt.signum is not None:
                        break
                    if _dead(group) is not None:
                        failure = group.first_exited().name
                        break
                    if time.monotonic() - t_start >= min(next_i * args.sample_s, measure_s):
                        s = sampler.sample()
                        _progress(s)
                        next_i += 1
                        if next_i > n_samples:
                            break
        finally:
            if interrupt.signum is not None:
                interrupted = True
                _log(f'{signal.Signals(interrupt.signum).name}: stopping the graph')
            try:
                if sampler is not None and sampler.samples and \
                        time.monotonic() - t_start - sampler.samples[-1]['t_s'] > 1.0:
                    _progress(sampler.sample())      # the partial interval
            except Exception as exc:  # noqa: BLE001 - the graph is stopped whatever happens
                _log(f'last sample failed: {exc!r}')
            stop_s = None
            if group is not None:
                t_stop = time.monotonic()
                exits = group.stop(grace_s=STOP_GRACE_S)
                stop_s = time.monotonic() - t_stop
                _log(f'graph stopped in {stop_s:.2f} s: ' + ', '.join(
                    f'{n} {launcher.describe_exit(c)}' for n, c in exits.items()))
                for child in group.children:
                    if not launcher.stopped_cleanly(child.returncode):
                        _log(f'{child.name} did not stop cleanly; its last output:\n  ' +
                             '\n  '.join(list(child.tail)[-10:]))
            probe.close()
    samples = sampler.samples if sampler is not None else []
    meta = {'samples': len(samples), 'measured_s': samples[-1]['t_s'] if samples else 0.0,
            'sample_s': args.sample_s, 'controller': cfg.controller,
            'namespace': cfg.namespace, 'domain': os.environ['ROS_DOMAIN_ID'],
            'cpus': os.cpu_count(), 'load_start': load_start, 'load_end': os.getloadavg()[0],
            'nominal': nominal, 'pids': {**({c.name: c.pid for c in group.children}
                                            if group else {}), 'probe': os.getpid()},
            'exit_codes': exits, 'stop_s': stop_s, 'pattern': pattern.stats,
            'interrupted': interrupted, 'failure': failure, 'args': vars(args)}
    if sampler is not None:
        meta['wrench_stamp_matched'] = sampler.matched
        meta['warnings_logged'] = dict(probe.warnings)
        meta['first_warnings'] = probe.first_logs
    if len(samples) < 2:
        _log('no complete sample interval: nothing to report')
        return EXIT_INTERRUPTED if interrupted and failure is None else EXIT_FAILED
    alive_failure = failure if failure in NODE_NAMES else None
    tables, checks = evaluate(samples, nominal, exits, alive_failure)
    print_report(tables, checks, meta)
    m = sampler.matched
    print(f'\nflight: {pattern.stats["switches"]} trajectory switches '
          f'({pattern.stats["switch_failed"]} failed), {pattern.stats["goals"]} goal_pose jumps;'
          f' wrench stamps matching an odometry stamp: {m[0]} of {m[1]}; WARN+ log lines since '
          f'the warm-up: {meta["warnings_logged"]}')
    for line in meta['first_warnings'][:10]:
        print(f'  {line}')
    if args.plot:
        try:
            plot(samples, nominal, args.plot)
            print(f'plot: {args.plot}')
        except Exception as exc:  # noqa: BLE001 - the tables are out already
            _log(f'plot failed: {exc}')
    if args.json:
        doc = {'meta': meta, 'checks': [dict(zip(('node', 'figure', 'pass', 'detail'), c))
                                        for c in checks], 'samples': samples}
        Path(args.json).write_text(json.dumps(_finite(doc), indent=1, default=str))
        print(f'json: {args.json}')
    failed = failure is not None or any(v is False for _n, _k, v, _d in checks)
    print(f'\n{"FAIL" if failed else "PASS"}' + (' (interrupted)' if interrupted else ''))
    if failed:
        return EXIT_FAILED
    return EXIT_INTERRUPTED if interrupted else EXIT_OK


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _progress(s):
    n = s['nodes']
    parts = [f't {s["t_s"] / 60:6.2f} min']
    for name, short in (('trajectory', 'traj'), ('position_controller', 'pos'),
                        ('attitude_controller', 'att'), ('plant', 'plant')):
        f = n[name]
        parts.append(f'{short} {f["rss_mib"]:.1f} MiB {f["cpu_pct"]:.0f}% '
                     f'{f["loop_rate_hz"]:.2f} Hz')
    a = n['attitude_controller']
    parts.append(f'odom->wrench p50 {a["lat_p50_ms"]:.3f} p99 {a["lat_p99_ms"]:.3f} ms')
    parts.append(f'track max {n["position_controller"]["track_max_m"]:.3f} m')
    parts.append(f'load {n["probe"]["load_1min"]:.1f}')
    _log(' | '.join(parts))


if __name__ == '__main__':
    sys.exit(main())
