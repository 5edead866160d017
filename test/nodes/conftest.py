"""Fixtures for the node-graph tests: an isolated ROS domain, node processes, a probe node.

The domain id comes from test/conftest.py (pid-derived, locked with a file so concurrent runs never
share a domain); discovery is LOCALHOST. Both are
set in ``os.environ`` before ``rclpy.init`` and passed to every node process. The numba cache is
warmed once per session so the node processes load compiled kernels instead of compiling.
"""

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'quad_fntsmc.yaml'


LOG_DIR = None
"""Where NodeProcess logs go: a folder of this session's pytest basetemp (pytest keeps the last
three sessions' and removes older ones), set by ``_node_logs``; the system temp dir outside a
session."""


@pytest.fixture(scope='session', autouse=True)
def _node_logs(tmp_path_factory):
    global LOG_DIR
    LOG_DIR = tmp_path_factory.mktemp('node_logs')
    yield
    LOG_DIR = None


@pytest.fixture(scope='session')
def ros_env(ros_domain_id):
    """Environment of the test process and of every node process (isolated DDS domain)."""
    os.environ['ROS_DOMAIN_ID'] = str(ros_domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env = dict(os.environ)
    parts = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    env.update(PYTHONUNBUFFERED='1', PYTHONPATH=os.pathsep.join([str(REPO), *parts]))
    yield env


@pytest.fixture(scope='session')
def warm_core():
    """Compile / load the numba kernels once (the node processes then hit the cache)."""
    from quad_fntsmc.core import sim
    from quad_fntsmc.core.controllers import CONTROLLER_NAMES
    from quad_fntsmc.core.scenarios import get_scenario
    sc = get_scenario('hover').with_(duration=0.1, metric_start=0.0)
    for name in CONTROLLER_NAMES:
        sim.run(sc, name, log=False)
    plant = sim.Plant()
    plant.step(plant.vehicle.hover_thrust, (0.0, 0.0, 0.0), 0.002)
    plant.measure()


@pytest.fixture(scope='session')
def rclpy_context(ros_env):
    """rclpy initialised once in the test process (after the domain is set)."""
    import rclpy
    rclpy.init()
    yield
    rclpy.try_shutdown()


class NodeProcess:
    """One node as ``python -m quad_fntsmc.nodes.<module>``, output captured to a file."""

    def __init__(self, module, env, namespace='/', params_files=(), params=None, cwd=REPO):
        self.module = module
        self.log = tempfile.NamedTemporaryFile('w+', prefix=f'{module}-', suffix='.log',
                                               dir=LOG_DIR, delete=False)
        argv = [sys.executable, '-m', f'quad_fntsmc.nodes.{module}', '--ros-args',
                '-r', f'__ns:={namespace}']
        for f in params_files:
            argv += ['--params-file', str(f)]
        for key, value in (params or {}).items():
            argv += ['-p', f'{key}:={_fmt(value)}']
        self.argv = argv
        self.proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=self.log,
                                     stderr=subprocess.STDOUT, text=True)

    def output(self):
        """Everything the process printed so far."""
        return Path(self.log.name).read_text()

    def wait(self, timeout):
        """Exit code (raises subprocess.TimeoutExpired)."""
        return self.proc.wait(timeout)

    def stop(self):
        """SIGINT, then SIGKILL if it does not exit."""
        if self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)


def _fmt(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return value if value else "''"
    return repr(value) if not isinstance(value, (list, tuple)) else \
        '[' + ','.join(repr(float(v)) for v in value) + ']'


@pytest.fixture
def launch(ros_env, warm_core):
    """``launch(module, namespace, params_files, params)`` -> NodeProcess; all stopped at the end."""
    procs = []

    def start(module, namespace='/', params_files=(CONFIG,), params=None):
        p = NodeProcess(module, ros_env, namespace, params_files, params)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.stop()
    for p in procs:
        p.log.close()


class Probe:
    """A test-side node spun in a background thread; records messages per topic."""

    def __init__(self, name='probe'):
        import rclpy
        from quad_fntsmc.nodes.executor import LeanExecutor
        self.node = rclpy.create_node(name)
        self.lock = threading.Lock()
        self.msgs = {}
        self.subs = {}
        self.executor = LeanExecutor()      # rclpy's own loses lockstep messages under load
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.05)

    def record(self, msg_type, topic, qos=None, raw=False):
        """Record every message on ``topic`` (RELIABLE, depth 20000 by default); ``raw`` keeps
        the serialized bytes (cheap enough to keep up with a lockstep graph)."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        qos = qos or QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE)
        self.msgs.setdefault(topic, [])

        def cb(msg, topic=topic):
            with self.lock:
                self.msgs[topic].append(msg)
        self.subs[topic] = self.node.create_subscription(msg_type, topic, cb, qos, raw=raw)

    def matched(self, topic):
        """True when the recording subscription on ``topic`` has a matched publisher."""
        return self.subs[topic].get_publisher_count() > 0

    def get(self, topic):
        """A copy of the messages received on ``topic``."""
        with self.lock:
            return list(self.msgs.get(topic, []))

    def wait_for(self, predicate, timeout, period=0.05):
        """Poll ``predicate()`` until true (returns True) or ``timeout`` [s] (returns False)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(period)
        return bool(predicate())

    def call(self, srv_type, name, request, timeout=10.0):
        """Call service ``name`` and return its response (asserts it answers in time)."""
        client = self.node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=timeout), name
        future = client.call_async(request)
        assert self.wait_for(future.done, timeout), f'{name}: no answer within {timeout} s'
        return future.result()

    def diagnostics(self, topic, name_part, since=0):
        """The newest diagnostics (``diagnostics.parse`` dict) of the node whose name contains
        ``name_part``, recorded on ``topic`` (from its ``since``-th message on); None if none."""
        from quad_fntsmc.nodes import diagnostics as D
        for msg in reversed(self.get(topic)[since:]):
            d = D.parse(msg)
            if name_part in d['name']:
                return d
        return None

    def close(self):
        """Stop spinning and destroy the node."""
        self._stop = True
        self.thread.join(2.0)
        self.executor.remove_node(self.node)
        self.node.destroy_node()


@pytest.fixture
def probe(rclpy_context):
    """A Probe, destroyed at the end of the test."""
    p = Probe(f'probe_{os.getpid()}_{int(time.monotonic() * 1000) % 100000}')
    yield p
    p.close()


def write_params(tmp_path, text, name='params.yaml'):
    """Write a params file and return its path."""
    path = Path(tmp_path) / name
    path.write_text(text)
    return path


NODES = ('trajectory_node', 'position_controller_node', 'attitude_controller_node', 'plant_node')

# real time at reduced rates (2 CPU cores run 4-8 node processes)
REALTIME = """
/**:
  ros__parameters:
    lockstep: false
    use_sim_time: false
/**/attitude_controller:
  ros__parameters:
    rate_hz: 250.0
/**/position_controller:
  ros__parameters:
    rate_hz: 50.0
/**/plant:
  ros__parameters:
    control_rate_hz: 250.0
    physics_rate_hz: 1000.0
    publish_clock: false
/**/trajectory:
  ros__parameters:
    rate_hz: 50.0
    kind: {kind}
"""


def start_graph(launch, tmp_path, ns, kind='hover', extra=''):
    """The four nodes of the real-time graph in ``ns`` (REALTIME + the ``extra`` params file
    text on top), started with the ``launch`` fixture; {module: NodeProcess}."""
    name = ns.strip('/')
    files = [CONFIG, write_params(tmp_path, REALTIME.format(kind=kind), f'{name}.yaml')]
    if extra:
        files.append(write_params(tmp_path, extra, f'{name}_extra.yaml'))
    return {m: launch(m, ns, files) for m in NODES}
