"""``--record`` survives a crash (issue 10, item 6): the bag on disk is readable at every instant.

:class:`quad_fntsmc.recording.BagStream` writes the bag while the run goes on, flushing every
``FLUSH_PERIOD_S`` (0.5 s) into the storage file that ``metadata.yaml`` does not list and then
listing it. Shown three ways: flush by flush against ``write_bag`` (no graph); a writer process
SIGKILLed at random moments, mostly inside a flush (no graph); and a real-time launch SIGKILLed
mid-flight, whose bag opens with rosbags and holds ground truth up to within 1 s of the kill.
"""

import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from quad_fntsmc import launcher, recording

pytest.importorskip('rosbags')
from rosbags.rosbag2 import Reader  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
STEP_NS = 2_000_000


# ---------------------------------------------------------------------------------------------
# without a graph
def _odom_template():
    store = recording.typestore()
    T = store.types
    h = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=0, nanosec=0),
                                 frame_id='odom')
    v3 = T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    pose = T['geometry_msgs/msg/Pose'](position=T['geometry_msgs/msg/Point'](x=0.0, y=0.0, z=1.0),
                                       orientation=T['geometry_msgs/msg/Quaternion'](
                                           x=0.0, y=0.0, z=0.0, w=1.0))
    twist = T['geometry_msgs/msg/Twist'](linear=v3, angular=v3)
    msg = T['nav_msgs/msg/Odometry'](
        header=h, child_frame_id='base_link',
        pose=T['geometry_msgs/msg/PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
        twist=T['geometry_msgs/msg/TwistWithCovariance'](twist=twist, covariance=np.zeros(36)))
    return store.serialize_cdr(msg, 'nav_msgs/msg/Odometry')


def _stamped(template, ns):
    data = bytearray(template)
    struct.pack_into('<iI', data, 4, ns // 10**9, ns % 10**9)  # the header stamp, after CDR's 4
    return bytes(data)


def _diagnostics():
    store = recording.typestore()
    T = store.types
    msg = T['diagnostic_msgs/msg/DiagnosticArray'](header=T['std_msgs/msg/Header'](
        stamp=T['builtin_interfaces/msg/Time'](sec=7, nanosec=0), frame_id=''), status=[])
    return store.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray')


def _bag_contents(path):
    """{topic: [bag timestamp]} of every message, each decoded; metadata counts must match."""
    store = recording.typestore()
    out = {}
    with Reader(path) as reader:
        for conn in reader.connections:
            stamps = [t for _c, t, data in reader.messages(connections=[conn])
                      if store.deserialize_cdr(data, conn.msgtype) is not None]
            assert len(stamps) == conn.msgcount, (conn.topic, len(stamps), conn.msgcount)
            out[conn.topic] = stamps
        assert reader.message_count == sum(len(v) for v in out.values())
    return out


def test_bag_stream_is_readable_after_every_flush_and_ends_as_write_bag(tmp_path):
    odom, diag = _odom_template(), _diagnostics()
    cap = recording.Capture(recording.streams(record=True))
    bag = recording.BagStream(tmp_path / 'bag', cap, '/uav1', period_s=3600.0)
    assert _bag_contents(tmp_path / 'bag') == {}  # an empty bag from the start
    k = 0
    for batch in range(5):
        for _ in range(100):
            cap.add('ground_truth', _stamped(odom, k * STEP_NS), k)
            k += 1
        if batch >= 2:
            cap.add('diagnostics', diag, k)  # unstamped: the latest sim time
        assert not bag.flush()  # not due
        listed_before = bag.listed_file
        assert bag.flush(force=True)
        assert bag.listed_file != listed_before
        got = _bag_contents(tmp_path / 'bag')
        assert got['/uav1/ground_truth/odom'] == [i * STEP_NS for i in range(k)]
        assert got.get('/uav1/diagnostics', []) == [(100 * (b + 1) - 1) * STEP_NS
                                                    for b in range(2, batch + 1)]
    for _ in range(7):  # after the last flush: close() writes them too
        cap.add('ground_truth', _stamped(odom, k * STEP_NS), k)
        k += 1
    assert bag.close() == tmp_path / 'bag'
    assert sorted(p.name for p in (tmp_path / 'bag').iterdir()) == ['bag.db3', 'metadata.yaml']
    reference = recording.write_bag(tmp_path / 'reference', cap, '/uav1')
    assert _bag_contents(tmp_path / 'bag') == _bag_contents(reference)
    assert recording.read_bag_counts(tmp_path / 'bag') == {'/uav1/ground_truth/odom': 507,
                                                          '/uav1/diagnostics': 3}


WRITER = r'''
import struct, sys, time
from quad_fntsmc import recording
template, diag = bytes.fromhex(sys.argv[3]), bytes.fromhex(sys.argv[4])
cap = recording.Capture(recording.streams(record=True))
bag = recording.BagStream(sys.argv[1], cap, '/', period_s=float(sys.argv[2]))
print('ready', flush=True)
k = 0
while True:
    for _ in range(400):
        data = bytearray(template)
        ns = k * 2_000_000
        struct.pack_into('<iI', data, 4, ns // 10**9, ns % 10**9)
        cap.add('ground_truth', bytes(data), 0)
        cap.add('diagnostics', diag, 0)
        k += 1
    bag.flush()
    time.sleep(0.005)
'''


def test_a_killed_writer_leaves_a_readable_bag(tmp_path):
    """SIGKILL at random moments of a writer that flushes every 50 ms (~1 MB per flush, most of
    its time inside a flush): the bag opens, its metadata counts are the file's, and it holds an
    unbroken prefix of what was captured."""
    rng = random.Random(6)
    args = ['0.05', _odom_template().hex(), _diagnostics().hex()]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    flushed = 0
    for run in range(10):
        path = tmp_path / f'bag{run}'
        proc = subprocess.Popen([sys.executable, '-c', WRITER, str(path), *args], env=env,
                                stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout.readline().strip() == 'ready'
            time.sleep(rng.uniform(0.2, 1.2))
        finally:
            proc.kill()
            proc.wait()
            proc.stdout.close()
        got = _bag_contents(path)
        gt = got.get('/ground_truth/odom', [])
        assert gt == [i * STEP_NS for i in range(len(gt))], run
        assert len(got.get('/diagnostics', [])) == len(gt), run
        flushed += bool(gt)
    assert flushed >= 8  # the kills came after at least one flush, mostly


# ---------------------------------------------------------------------------------------------
# a real-time launch, SIGKILLed mid-flight
def _nodes_written():
    return all((REPO / 'quad_fntsmc' / 'nodes' / f'{m}.py').exists() for _n, m in launcher.NODES)


@pytest.fixture(scope='module')
def ros_env(ros_domain_id):
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', PYTHONPATH=os.pathsep.join(
                   [str(REPO)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep)
                                  if p]))
    return env


class _Listed:
    """What the bag's ``metadata.yaml`` says now: when it was written (``mtime_ns``: the end of
    the last flush), the storage file it lists and its ground-truth count. It is replaced by a
    rename, so it is whole whenever it is read."""

    def __init__(self, bag):
        from ruamel.yaml import YAML
        path = bag / 'metadata.yaml'
        self.mtime_ns = path.stat().st_mtime_ns
        meta = YAML(typ='safe').load(path.read_text())['rosbag2_bagfile_information']
        self.file = bag / meta['relative_file_paths'][0]
        self.ground_truth = sum(t['message_count'] for t in meta['topics_with_message_count']
                                if t['topic_metadata']['name'] == '/ground_truth/odom')

    @classmethod
    def read(cls, bag):
        """The metadata now, None before there is any."""
        try:
            return cls(bag)
        except OSError:
            return None


def _listed_ground_truth_end(bag):
    """(the listed metadata, the newest ground-truth stamp of the file it lists) during the run,
    or None. The query is kept only if ``metadata.yaml`` is the same after it: a listed file is
    written again only after the next flush has listed the other one."""
    import sqlite3
    before = _Listed.read(bag)
    if before is None or not before.ground_truth:
        return None
    con = sqlite3.connect(f'file:{before.file}?mode=ro&immutable=1', uri=True)
    try:
        (end,) = con.execute(
            'SELECT timestamp FROM messages WHERE topic_id = (SELECT id FROM topics WHERE name '
            "= '/ground_truth/odom') ORDER BY timestamp DESC LIMIT 1").fetchone()
    except (sqlite3.Error, TypeError):  # TypeError: no row
        return None
    finally:
        con.close()
    after = _Listed.read(bag)
    return (before, end) if after is not None and after.mtime_ns == before.mtime_ns else None


KEEPING_PACE = dict(flushes=4, interval_s=0.75, behind_s=0.3)
"""The graph keeps pace when the last ``flushes`` flushes came at most ``interval_s`` apart and
each held ground truth at most ``behind_s`` older than its end."""

LOOP_HZ = 250.0
"""The attitude loop's and the plant's rate in the real-time flight [Hz] (hover's own: 500). At
500 Hz the graph, the launcher's recorder and pytest need more than this 2-core VM gives in its
slow state (a bare rclpy round trip 0.68 ms): the ground truth reached the recorder 0.3-2.2 s
late for the whole 240 s allowed (a full-suite run failed so). What is tested is the bag, not the
rate."""


def _params_at(path, hz):
    """The package's params file with the plant and the attitude loop at ``hz``, written to
    ``path``."""
    import yaml
    data = yaml.safe_load((REPO / 'config' / 'quad_fntsmc.yaml').read_text())
    data['/**/plant']['ros__parameters']['control_rate_hz'] = hz
    data['/**/attitude_controller']['ros__parameters']['rate_hz'] = hz
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.skipif(not _nodes_written(), reason='node modules not written yet')
def test_sigkilled_launcher_leaves_a_readable_bag(ros_env, tmp_path):
    """Real time: the plant stamps with the system clock, so the bag's last ground truth is
    compared with ``time.time_ns()`` at the kill.

    The test follows the flushes through ``metadata.yaml`` and the file it lists. At least 3 s
    into the flight, once the graph keeps pace (``KEEPING_PACE``: on a loaded machine the plant
    or the monitor can fall seconds behind, and what was never sent or received no recorder
    has), it waits a random part of a flush period and SIGKILLs the launcher's process group
    (its nodes have groups of their own and die by PR_SET_PDEATHSIG). Then the bag opens with
    rosbags, every message decodes, its counts are its metadata's and at least the last ones
    seen before the kill, and its ground truth reaches to within 1 s of the kill."""
    bag = tmp_path / 'bag'
    (tmp_path / 'tmp').mkdir()
    env = dict(ros_env, TMPDIR=str(tmp_path / 'tmp'))  # the launcher's scratch dir
    proc = subprocess.Popen(
        [sys.executable, '-m', 'quad_fntsmc.launcher', '--scenario', 'hover', '--duration', '600',
         '--params', str(_params_at(tmp_path / 'params.yaml', LOOP_HZ)),
         '--record', str(bag), '--quiet', '--startup-timeout', '240', '--stall-timeout', '60'],
        env=env, cwd=tmp_path, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True, process_group=0)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    children, flushes, rng = {}, [], random.Random()
    pace = KEEPING_PACE
    try:
        deadline = time.monotonic() + 420  # a numba cache rebuilt on a loaded machine: minutes
        while getattr(_Listed.read(bag), 'ground_truth', 0) == 0:
            assert proc.poll() is None, ''.join(lines[-40:])
            assert time.monotonic() < deadline, 'no flight in the bag: ' + ''.join(lines[-40:])
            time.sleep(0.1)
        children = launcher.node_processes(proc.pid)
        assert set(children) == {name for name, _m in launcher.NODES}, children
        flying_since, deadline = time.monotonic(), time.monotonic() + 240
        while True:
            assert proc.poll() is None, ''.join(lines[-40:])
            assert time.monotonic() < deadline, f'the graph never kept pace: {flushes[-8:]}'
            seen = _listed_ground_truth_end(bag)
            if seen is None or (flushes and seen[0].mtime_ns == flushes[-1][0]):
                time.sleep(0.02)
                continue
            flushes.append((seen[0].mtime_ns, seen[1]))
            last = flushes[-pace['flushes']:]
            if time.monotonic() - flying_since >= 3.0 and len(last) == pace['flushes'] and \
                    all(b[0] - a[0] <= pace['interval_s'] * 1e9 for a, b in zip(last, last[1:]))\
                    and all(m - g <= pace['behind_s'] * 1e9 for m, g in last):
                break
        listed = seen[0]
        time.sleep(rng.uniform(0.0, recording.FLUSH_PERIOD_S))
        kill_ns = time.time_ns()
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 15  # PR_SET_PDEATHSIG takes the nodes with it
        while time.monotonic() < deadline and not all(
            map(launcher.process_gone, children.values())):
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pid in children.values():
            if not launcher.process_gone(pid):
                os.kill(pid, signal.SIGKILL)
        reader.join(timeout=5)
    assert proc.returncode == -signal.SIGKILL
    for name, pid in children.items():
        assert launcher.process_gone(pid), f'{name} (pid {pid}) outlived the killed launcher'

    got = _bag_contents(bag)  # opens with rosbags, every message decodes, counts match
    gt = got['/ground_truth/odom']
    assert len(gt) >= listed.ground_truth  # nothing flushed before the kill is lost
    final = _Listed.read(bag)
    lag_s = (kill_ns - gt[-1]) * 1e-9
    report = (f'bag ends {lag_s:.3f} s before the kill: its last flush ended '
              f'{(kill_ns - final.mtime_ns) * 1e-9:.3f} s before the kill, with ground truth '
              f'{(final.mtime_ns - gt[-1]) * 1e-9:.3f} s older; {len(gt)} ground-truth messages, '
              f'{len(flushes)} flushes followed')
    assert lag_s <= 1.0, report
    assert (gt[-1] - gt[0]) * 1e-9 >= 2.5, 'the bag misses the start of the flight'
    for topic in ('/odom', '/reference', '/attitude_setpoint', '/wrench_cmd'):
        assert got.get(topic), (topic, sorted(got))
    store = recording.typestore()
    with Reader(bag) as reader:  # the stamp rule: ground truth at its header stamp
        conn = next(c for c in reader.connections if c.topic == '/ground_truth/odom')
        for _c, stamp, data in reader.messages(connections=[conn]):
            h = store.deserialize_cdr(data, conn.msgtype).header.stamp
            assert stamp == h.sec * 10**9 + h.nanosec
    print(report)
