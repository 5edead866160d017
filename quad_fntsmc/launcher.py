"""``quad-fntsmc launch``: the four nodes as separate processes, supervised, measured, recorded.

Each node runs as ``python -m quad_fntsmc.nodes.<module> --ros-args --params-file FILE
-r __ns:=NS -p ...`` (works from a source checkout and from an install). The launcher

- warms the numba cache first (the controller's halves and one plant step, as the nodes call
  them) so the four children load compiled kernels instead of compiling them at the same time;
- puts each child in its own process group (a terminal Ctrl-C reaches only the launcher, which
  then stops the children in order) with ``PR_SET_PDEATHSIG`` on Linux (a launcher killed
  outright still takes its children with it);
- supervises: when one node exits, the others get SIGINT, then SIGTERM and SIGKILL after a grace
  period; the dead node's name, exit status and last output lines are printed, exit code 1;
- watches the graph in-process (rclpy, raw subscriptions, :mod:`quad_fntsmc.recording`) until
  ``--duration`` seconds of *sim* time (plant stamps / ``/clock``) have passed;
- prints the figures of ``quad-fntsmc sim`` computed by the same function, optionally as one JSON
  object, and a plot (``--plot``); ``--record`` streams a rosbag2 to disk during the run (every
  0.5 s: a killed launcher leaves a readable bag, :class:`quad_fntsmc.recording.BagStream`).

Exit codes: 0 done, 1 a node died or the graph stalled, 2 bad arguments/config, 130 interrupted.
"""

import argparse
import collections
import contextlib
import datetime
import functools
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

from quad_fntsmc.errors import ConfigError, QuadFntsmcError
from quad_fntsmc.graph import NODES, Graph
from quad_fntsmc.heap import FrozenHeap

PARAMS_FILE = 'quad_fntsmc.yaml'
DEFAULT_CONTROLLER = 'fntsmc_rbfnn'
COMPOSED = 'composed'
"""The name of the one child process of ``--compose``."""
PLANT_DURATION_MARGIN_S = 0.5
"""The plant runs this much sim time past ``--duration`` (the launcher decides the end)."""
UPSTREAM_STREAMS = {'wrench': ('reference', 'attitude_setpoint', 'wrench'),
                    'attitude': ('reference', 'attitude_setpoint'),
                    'rates': ('reference', 'attitude_setpoint', 'rates')}
"""Per command level: the streams of trajectory and the controllers the monitor must see before
the plant starts."""
TAIL_LINES = 30
"""Lines of a node's output kept for the report when it dies."""

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


# ---------------------------------------------------------------------------------------------
# child processes
_DIE_WITH_PARENT = (
    'import ctypes, os, signal, sys\n'
    'try:\n'
    '    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)\n'
    'except (OSError, AttributeError):\n'
    '    pass\n'
    'if os.getppid() != int(sys.argv[1]):\n'
    '    os._exit(1)\n'
    'os.execv(sys.argv[2], sys.argv[2:])\n')
"""Tiny exec wrapper: ``PR_SET_PDEATHSIG`` (SIGKILL when the launcher dies, kept across exec),
then exec the node in the same process. SIGKILL, not SIGTERM: this only fires when the launcher
itself was killed outright, and a node that hangs on SIGTERM must not survive as an orphan.
Used instead of ``preexec_fn``, which is unsafe in a process that already runs threads (the DDS
threads of the monitor)."""


def _wrapped(argv):
    if not sys.platform.startswith('linux'):
        return list(argv)
    return [sys.executable, '-S', '-c', _DIE_WITH_PARENT, str(os.getpid()), *argv]


@dataclass
class Child:
    """One supervised node process; ``tail`` keeps its last output lines (stdout + stderr)."""

    name: str
    argv: Sequence[str]
    popen: Optional[subprocess.Popen] = None
    tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=TAIL_LINES))
    reader: Optional[threading.Thread] = None

    @property
    def pid(self):
        """Process id (None before start)."""
        return None if self.popen is None else self.popen.pid

    @property
    def returncode(self):
        """Exit code (negative: killed by that signal); None while running."""
        return None if self.popen is None else self.popen.poll()

    def alive(self):
        """True while the process runs."""
        return self.popen is not None and self.popen.poll() is None

    def signal(self, signum):
        """Send ``signum`` if the process still runs."""
        if self.alive():
            try:
                self.popen.send_signal(signum)
            except ProcessLookupError:
                pass


def _pump(child, echo):
    """Copy a child's output into its tail, and to our stderr with a ``[name]`` prefix."""
    stream = child.popen.stdout
    for raw in iter(stream.readline, b''):
        line = raw.decode('utf-8', 'replace').rstrip('\n')
        child.tail.append(line)
        if echo:
            try:
                sys.stderr.write(f'[{child.name}] {line}\n')
            except (OSError, ValueError):
                echo = False
    stream.close()


class ProcessGroup:
    """Start children, report the first one that exits, stop all of them cleanly.

    Stopping is SIGINT to every child (an rclpy node shuts down cleanly on it), SIGTERM after
    ``grace_s``, SIGKILL after ``kill_after_s`` more; every child is reaped.
    """

    def __init__(self, children, env=None, echo=True):
        self.children = list(children)
        self.env = env
        self.echo = echo

    def start(self, names=None):
        """Spawn the children called ``names`` (default: all not started yet), in order."""
        for child in self.children:
            if child.popen is not None or (names is not None and child.name not in names):
                continue
            child.popen = subprocess.Popen(
                _wrapped(child.argv), env=self.env, stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, process_group=0)
            child.reader = threading.Thread(target=_pump, args=(child, self.echo),
                                            name=f'pump-{child.name}', daemon=True)
            child.reader.start()

    def first_exited(self):
        """The first child (in start order) that is no longer running, or None."""
        for child in self.children:
            if child.popen is not None and child.popen.poll() is not None:
                return child
        return None

    def stop(self, grace_s=5.0, kill_after_s=2.0):
        """Stop every running child: SIGINT, then SIGTERM, then SIGKILL. Returns ``{name: rc}``."""
        running = [c for c in self.children if c.alive()]
        for child in running:
            child.signal(signal.SIGINT)
        self._wait(running, grace_s)
        for child in running:
            child.signal(signal.SIGTERM)
        self._wait(running, kill_after_s)
        for child in running:
            child.signal(signal.SIGKILL)
        for child in self.children:
            if child.popen is not None:
                child.popen.wait()
        for child in self.children:
            if child.reader is not None:
                child.reader.join(timeout=2.0)
        return {c.name: c.returncode for c in self.children}

    @staticmethod
    def _wait(children, timeout_s):
        deadline = time.monotonic() + timeout_s
        while any(c.alive() for c in children) and time.monotonic() < deadline:
            time.sleep(0.02)


def _print_tail(child):
    print(f'--- last output of {child.name} (pid {child.pid}, '
          f'{describe_exit(child.returncode)}) ---', file=sys.stderr)
    for line in child.tail:
        print(f'  {line}', file=sys.stderr)
    print('---', file=sys.stderr, flush=True)


def process_gone(pid):
    """True when process ``pid`` has exited (no such process, or a zombie: Linux ``/proc``)."""
    try:
        state = (Path('/proc') / str(pid) / 'stat').read_text().split(')')[-1].split()[0]
    except OSError:
        return True
    return state in ('Z', 'X')


def node_processes(parent_pid):
    """{node name: pid} of the node processes whose parent is ``parent_pid`` (a launcher; a scan
    of Linux ``/proc``)."""
    out = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            cmdline = (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
        except (OSError, ValueError):
            continue
        if int(stat[stat.rindex(')') + 2:].split()[1]) != parent_pid:
            continue
        for name, module in NODES:
            if f'quad_fntsmc.nodes.{module}' in cmdline:
                out[name] = int(entry.name)
    return out


def describe_exit(returncode):
    """``'exit code 3'`` or ``'signal SIGKILL'`` for a Popen return code."""
    if returncode is None:
        return 'still running'
    if returncode < 0:
        try:
            return f'signal {signal.Signals(-returncode).name}'
        except ValueError:
            return f'signal {-returncode}'
    return f'exit code {returncode}'


def stopped_cleanly(returncode):
    """A child that ended normally after our SIGINT: 0, or by SIGINT/SIGTERM."""
    return returncode in (0, -signal.SIGINT, -signal.SIGTERM)


# ---------------------------------------------------------------------------------------------
# configuration
@dataclass(frozen=True)
class RunConfig:
    """What one launch runs (resolved from the command line, the params file and the scenario)."""

    params_file: Path
    namespace: str
    scenario: Optional[str]
    controller: str
    duration_s: float
    lockstep: bool
    metric_start_s: float
    vehicle: object  # core.vehicle.VehicleParams of the plant (mixer saturation figure)
    trajectory_kind: Optional[str] = None  # the scenario's (overrides a kind in the params file)
    control_rate_hz: float = 500.0  # plant steps per sim second (lockstep completeness check)
    backend: str = 'sim'
    level: str = 'wrench'
    mavlink: tuple = ()  # backend mavlink: the plant's mavlink.* parameters, (name, value) pairs

    def graph(self, monitored=False):
        """The :class:`~quad_fntsmc.graph.Graph` this run starts (``monitored``: the launcher's
        monitor subscribes ``ground_truth/odom`` and must see the first lockstep step)."""
        return Graph(scenario=self.scenario, controller=self.controller, lockstep=self.lockstep,
                     backend=self.backend, level=self.level,
                     duration_s=self.duration_s + PLANT_DURATION_MARGIN_S,
                     trajectory_kind=self.trajectory_kind,
                     wait_subscribers=int(self.lockstep and monitored),
                     plant={f'mavlink.{k}': v for k, v in self.mavlink})


def normalize_namespace(ns):
    """``'uav1'`` -> ``'/uav1'``; ``''``/``'/'`` -> ``'/'``."""
    ns = (ns or '').strip()
    return '/' + ns.strip('/') if ns.strip('/') else '/'


def find_params_file(explicit=None):
    """The params file: ``explicit``, else the package's ``config/quad_fntsmc.yaml``.

    The package's file is looked up like every config file of the core
    (:func:`quad_fntsmc.core.config.config_dirs`): the source tree's ``config/``, then
    ``<prefix>/share/quad_fntsmc/config`` of the install this module lives in.
    """
    if explicit:
        path = Path(explicit).expanduser()
        if not path.is_file():
            msg = f'--params {path}: no such file'
            raise ConfigError(msg)
        return path.resolve()
    from quad_fntsmc.core.config import find_config_file
    return find_config_file(PARAMS_FILE).resolve()


def _node_section(data, node):
    """The ``ros__parameters`` of ``node`` in a params mapping (``/**`` for the common ones)."""
    for key, value in data.items():
        name = str(key).rstrip('/').split('/')[-1]
        if (name == node or key == node) and isinstance(value, dict):
            params = value.get('ros__parameters')
            if isinstance(params, dict):
                return params
    return {}


def resolve_config(args):
    """A :class:`RunConfig` from parsed arguments (ConfigError when something does not fit)."""
    from quad_fntsmc.core.config import load_yaml
    from quad_fntsmc.core.scenarios import get_scenario
    from quad_fntsmc.core.vehicle import VehicleParams
    params_file = find_params_file(args.params)
    data = load_yaml(params_file)
    common = _node_section(data, '**')
    scenario_name = args.scenario or common.get('scenario') or None
    scenario = get_scenario(scenario_name) if scenario_name else None
    controller = args.controller or _node_section(data, 'position_controller').get(
        'controller') or DEFAULT_CONTROLLER
    from quad_fntsmc.core.controllers import CONTROLLER_NAMES
    if controller not in CONTROLLER_NAMES:
        msg = f'--controller {controller!r}: known: {", ".join(CONTROLLER_NAMES)}'
        raise ConfigError(msg)
    if args.duration is not None:
        duration = args.duration
    elif scenario is not None:
        duration = scenario.duration
    else:
        duration = float(_node_section(data, 'plant').get('duration_s') or 0.0)
    if not (math.isfinite(duration) and duration > 0):
        msg = ('--duration: give a positive sim duration [s] (no scenario and no plant '
               'duration_s in the params file)')
        raise ConfigError(msg)
    lockstep = args.lockstep or bool(common.get('lockstep', False))
    from quad_fntsmc.graph import LEVELS
    backend = 'mavlink' if args.sitl else (args.backend or 'sim')
    level = args.level or _node_section(data, 'plant').get('level') or \
        ('attitude' if backend == 'mavlink' else 'wrench')
    if level not in LEVELS:
        msg = f'--level {level!r}: one of {", ".join(LEVELS)}'
        raise ConfigError(msg)
    mavlink = ()
    if backend == 'mavlink' and getattr(args, 'compose', False):
        msg = ('--compose: composes the simulated graph; over an autopilot the loops run at its '
               'stream rate, separate processes cost nothing there: drop --compose')
        raise ConfigError(msg)
    if backend == 'mavlink':
        if lockstep:
            msg = '--lockstep: an autopilot streams in real time; drop --lockstep'
            raise ConfigError(msg)
        mavlink = (('url', args.mavlink_url), ('autopilot', args.autopilot),
                   ('set_guid_options', bool(args.set_guid_options)),
                   ('takeoff_altitude_m', float(args.takeoff_altitude)))
    return RunConfig(
        params_file=params_file, namespace=normalize_namespace(args.namespace),
        scenario=scenario_name, controller=controller, duration_s=float(duration),
        lockstep=lockstep, metric_start_s=scenario.metric_start if scenario else 5.0,
        vehicle=scenario.vehicle if scenario else VehicleParams(),
        trajectory_kind=scenario.trajectory_kind if scenario else None,
        control_rate_hz=float(scenario.control_rate_hz if scenario else _node_section(
            data, 'plant').get('control_rate_hz', 500.0)), level=level, backend=backend,
        mavlink=mavlink)


def _fmt(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def node_parameters(cfg, node, monitored=False):
    """The ``-p`` overrides each node gets (:meth:`quad_fntsmc.graph.Graph.parameters`)."""
    return cfg.graph(monitored).parameters(node)


def write_overrides(cfg, directory, monitored=False):
    """A params file with every node's launch overrides; returns its path.

    Needed because rcl applies ``-p`` values as ``/**`` parameters, which a node-specific entry
    of the main params file (``/**/plant: publish_clock: true``) overrides. This file comes after
    the main one with ``/**/<node>`` entries, so its values win.
    """
    import yaml
    data = {f'/**/{node}': {'ros__parameters': node_parameters(cfg, node, monitored)}
            for node, _m in cfg.graph(monitored).nodes()}
    path = Path(directory) / 'launch_overrides.yaml'
    path.write_text('# written by quad-fntsmc launch\n' + yaml.safe_dump(data, sort_keys=False))
    return path


def node_command(cfg, node, module, python=None, overrides_file=None, monitored=False):
    """argv of one node process (the ``-p`` overrides are repeated in ``overrides_file``)."""
    argv = [python or sys.executable, '-m', f'quad_fntsmc.nodes.{module}', '--ros-args',
            '--params-file', str(cfg.params_file)]
    if overrides_file is not None:
        argv += ['--params-file', str(overrides_file)]
    argv += ['-r', f'__ns:={cfg.namespace}']
    for key, value in node_parameters(cfg, node, monitored).items():
        argv += ['-p', f'{key}:={_fmt(value)}']
    return argv


def composed_ros_args(cfg, overrides_file, quiet=False):
    """The ROS arguments of the graph's nodes composed in one process: each node's launch
    overrides reach it by name from ``overrides_file`` (a ``-p`` would reach every node of the
    process); ``quiet``: warnings and errors only."""
    args = ['--ros-args', '--params-file', str(cfg.params_file), '--params-file',
            str(overrides_file), '-r', f'__ns:={cfg.namespace}']
    return args + (['--log-level', 'warn'] if quiet else [])


def child_env():
    """Our environment, plus this package on PYTHONPATH (a source checkout run from anywhere)."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    parts = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p]
    if root not in parts:
        env['PYTHONPATH'] = os.pathsep.join([root, *parts])
    env['PYTHONUNBUFFERED'] = '1'
    return env


def warm_numba_cache(cfg):
    """Compile (or load from cache) the nodes' kernels once here so the children only load them
    (``core.warm.graph``: the controller's halves and the plant, as the nodes call them)."""
    import numpy as np
    from quad_fntsmc.core import warm
    try:
        warm.graph(cfg.controller, cfg.vehicle, cfg.level if cfg.backend == 'sim' else 'wrench')
        if cfg.scenario:
            from quad_fntsmc.core.scenarios import get_scenario
            get_scenario(cfg.scenario).trajectory.sample(np.array([0.0]))
    except Exception as exc:  # noqa: BLE001 - warming is best effort; the nodes report errors
        print(f'quad-fntsmc launch: warning: warming the kernels failed: {exc}',
              file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# --compose: the graph in this process
class InProcessChild(Child):
    """The graph's nodes composed in the launcher's process, reported as one child
    (:data:`COMPOSED`): its pid is the launcher's, its exit code 1 once a node failed."""

    code: Optional[int] = None

    @property
    def pid(self):
        """The launcher's pid."""
        return os.getpid()

    @property
    def returncode(self):
        """None while the nodes run; 0 once stopped, 1 once a node failed."""
        return self.code

    def alive(self):
        """True while the nodes run."""
        return self.code is None

    def signal(self, signum):
        """Nothing to signal: :meth:`InProcessGraph.stop` stops the nodes."""


class InProcessGraph:
    """``--compose``: the graph's nodes constructed in this process on the monitor's context,
    bus and executor (``nodes/intra.py``), with the ProcessGroup calls the run uses. The monitor
    spins them (:meth:`Monitor.spin_for`); a node's exception, at construction or in a callback,
    stops them and is reported with its traceback as the output of :data:`COMPOSED`."""

    def __init__(self, cfg, monitor):
        self.cfg, self.monitor = cfg, monitor
        self.child = InProcessChild(COMPOSED, ())
        self.children = [self.child]
        self.nodes = []
        monitor.graph = self

    def start(self, names=None):
        """Construct every node of the graph, in start order (the plant last), once."""
        if self.nodes or self.child.code is not None:
            return
        from quad_fntsmc.nodes.composed import node_classes
        from quad_fntsmc.nodes.intra import composed_class
        names = [name for name, _m in self.cfg.graph(monitored=True).nodes()]
        try:
            for cls in node_classes(names):
                node = composed_class(cls, self.monitor.bus)(context=self.monitor.context)
                self.nodes.append(node)
                self.monitor.executor.add_node(node)
        except Exception as exc:    # noqa: BLE001 - a node refused its parameters: reported
            self._failed(exc)

    def spin_once(self, executor, timeout_s):
        """One executor pass; False once the nodes failed (and were stopped)."""
        if self.child.code is not None:
            time.sleep(timeout_s)
            return False
        try:
            executor.spin_once(timeout_sec=timeout_s)
        except Exception as exc:    # noqa: BLE001 - a node's callback raised: reported
            self._failed(exc)
            return False
        return True

    def _failed(self, exc):
        import traceback
        self.child.tail.extend(traceback.format_exception(exc)[-TAIL_LINES:])
        self.stop(code=1)

    def first_exited(self):
        """The child once a node failed, else None."""
        return self.child if self.child.code is not None else None

    def stop(self, grace_s=None, kill_after_s=None, code=0):
        """Remove and destroy every node (the plant's backend first); ``{name: code}``."""
        while self.nodes:
            node = self.nodes.pop()
            try:
                self.monitor.executor.remove_node(node)
                node.destroy_node()
            except Exception as exc:   # noqa: BLE001 - reported, the others still stop
                self.child.tail.append(f'{type(node).__name__}: {exc}')
                code = 1
        if self.child.code is None:
            self.child.code = code
        return {COMPOSED: self.child.code}


# ---------------------------------------------------------------------------------------------
# in-process monitor
class Monitor:
    """An rclpy node (own context, no signal handlers) capturing the graph's topics raw."""

    def __init__(self, cfg, record, ros_args=None):
        import rclpy
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from quad_fntsmc import recording
        from quad_fntsmc.domain import dds_env, ignores_local_endpoints
        # the nodes' transport (UDP, no shared memory), before init; ``ros_args`` (--compose):
        # the graph's nodes join this context, and its participant leaves the hand-over between
        # them and to this monitor to nodes/intra.py
        dds_env(os.environ, composed=ros_args is not None)
        self.bus = None
        node_cls = Node
        if ros_args is not None:
            if not ignores_local_endpoints(os.environ):
                msg = ('--compose: a Fast DDS profiles file of your own is named '
                       '(FASTRTPS_DEFAULT_PROFILES_FILE); it would deliver each message twice '
                       'in the process: unset it, or run without --compose')
                raise ConfigError(msg)
            from quad_fntsmc.nodes.intra import LocalBus, composed_class
            self.bus = LocalBus()
            node_cls = composed_class(Node, self.bus)
        self.context = rclpy.Context()
        rclpy.init(args=None if ros_args is None else ['quad-fntsmc', *ros_args],
                   context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = node_cls('launch_monitor', namespace=cfg.namespace, context=self.context,
                             enable_rosout=False)
        # over an autopilot (no ground truth) the figures come from its estimate, odom
        self.truth = 'odom' if cfg.backend == 'mavlink' else 'ground_truth'
        self.capture = recording.Capture(recording.streams(record, self.truth), self.truth)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.subs = {}
        # composed: a message's time is when it was published (the hand-over's message info,
        # moved to the monotonic clock), not when its turn in the queue came; else its arrival
        self._wall_offset_ns = time.time_ns() - time.monotonic_ns()
        for key, stream in self.capture.streams.items():
            callback = (functools.partial(self._handed_over, key) if self.bus is not None else
                        lambda data, k=key: self.capture.add(k, data, time.monotonic_ns()))
            self.subs[key] = (self.node.create_subscription(
                recording.message_class(stream.msgtype), stream.topic, callback, qos, raw=True))
        self.executor = self._make_executor()
        self.executor.add_node(self.node)
        if self.bus is not None:
            self.bus.start(self.node)
        self.graph = None
        """--compose: the :class:`InProcessGraph` spun on this executor."""
        self.bag = None
        """A :class:`~quad_fntsmc.recording.BagStream` flushed while spinning (``--record``)."""

    def _handed_over(self, key, data, info):
        self.capture.add(key, data, info['source_timestamp'] - self._wall_offset_ns)

    def _make_executor(self):
        # the nodes' executor (rclpy's experimental EventsExecutor was seen spinning at 100 %
        # CPU and ignoring SIGTERM here, and the mission's service clients need a real one)
        from quad_fntsmc.nodes.common import make_executor
        return make_executor(self.context)

    def matched(self, keys):
        """True when every stream in ``keys`` has at least one matched publisher (composed:
        always; the nodes of this process hand their messages over directly)."""
        return self.bus is not None or all(self.subs[k].get_publisher_count() > 0
                                           for k in keys)

    def spin_for(self, seconds):
        """Process incoming messages for ``seconds`` of wall time (composed: and run the graph's
        nodes; an exception of theirs ends their :class:`InProcessGraph`, not the launcher)."""
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            if self.graph is None:
                self.executor.spin_once(timeout_sec=min(left, 0.05))
            elif not self.graph.spin_once(self.executor, min(left, 0.05)):
                return
            if self.bag is not None:
                self.bag.flush()

    def close(self):
        """Destroy the node (and the composed graph's) and shut the private context down."""
        import rclpy
        if self.graph is not None:
            self.graph.stop()
        try:
            self.executor.shutdown()
        except Exception:  # noqa: BLE001 - best effort at teardown
            pass
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# ---------------------------------------------------------------------------------------------
class _Interrupt:
    """SIGINT/SIGTERM handler for the run: first one stops the run, they never raise."""

    def __init__(self):
        self.signum = None
        self.count = 0
        self._saved = {}

    def __enter__(self):
        for signum in (signal.SIGINT, signal.SIGTERM):
            try:
                self._saved[signum] = signal.signal(signum, self._handle)
            except ValueError:  # not the main thread: leave the handlers alone
                pass
        return self

    def _handle(self, signum, _frame):
        self.signum = self.signum or signum
        self.count += 1

    def __exit__(self, *exc):
        for signum, handler in self._saved.items():
            signal.signal(signum, handler)
        return False


def build_parser():
    """Arguments of ``quad-fntsmc launch``."""
    p = argparse.ArgumentParser(
        prog='quad-fntsmc launch',
        description='Run the trajectory, position_controller, attitude_controller and plant '
                    'nodes as separate processes, supervise them and report the tracking figures.')
    p.add_argument('--params', metavar='FILE', help='params file (default: the package\'s '
                   'config/quad_fntsmc.yaml)')
    p.add_argument('--namespace', default='/', metavar='NS', help='namespace of the graph')
    p.add_argument('--scenario', metavar='NAME', help='named scenario (core.scenarios)')
    p.add_argument('--controller', metavar='NAME', help='fntsmc_rbfnn | fntsmc | pid | se3')
    p.add_argument('--duration', type=float, metavar='S',
                   help='sim time to run [s] (default: the scenario duration)')
    p.add_argument('--level', choices=('wrench', 'attitude', 'rates'),
                   help='what the plant is commanded with: wrench (the attitude loop here), '
                        "attitude or rates (an autopilot's loops, or the simulator's "
                        'autopilot-like inner loop, underneath)')
    p.add_argument('--backend', choices=('sim', 'mavlink'),
                   help='the plant: our simulator (default) or an autopilot over MAVLink')
    p.add_argument('--mavlink-url', default='udpin:127.0.0.1:14550', metavar='URL',
                   help='backend mavlink: pymavlink URL of the autopilot (udpin:HOST:PORT, '
                        'tcp:HOST:PORT, /dev/ttyACM0,921600)')
    p.add_argument('--autopilot', choices=('auto', 'px4', 'ardupilot'), default='auto',
                   help='backend mavlink: expected flavour (default: from its heartbeat)')
    p.add_argument('--sitl', choices=('ardupilot',),
                   help="start ArduPilot's ArduCopter SITL on loopback (ARDUPILOT_SITL names "
                        'the binary, ARDUPILOT_DEFAULTS its defaults file) and fly it')
    p.add_argument('--takeoff-altitude', type=float, default=5.0, metavar='M',
                   help='backend mavlink: take-off height above the take-off point [m]')
    p.add_argument('--set-guid-options', action='store_true',
                   help='backend mavlink, ArduPilot: let the bridge set GUID_OPTIONS bit 3 '
                        '(real thrust) when it is not set')
    p.add_argument('--lockstep', action='store_true',
                   help='step the graph in lockstep on /clock (as fast as it can go)')
    p.add_argument('--compose', action='store_true',
                   help="run every node in the launcher's process, on one executor with the "
                        'monitor (the same nodes, topics and parameters; no DDS hop between '
                        'them; simulator only)')
    p.add_argument('--record', metavar='DIR', help='write a rosbag2 of the graph\'s topics '
                   '(during the run: a killed launcher loses at most the last second)')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument('--plot', metavar='FILE.png', help='write a plot of the flight')
    p.add_argument('--quiet', action='store_true', help='do not echo the nodes\' output')
    p.add_argument('--startup-timeout', type=float, default=120.0, metavar='S',
                   help='wall time allowed until the first plant message [s]')
    p.add_argument('--stall-timeout', type=float, default=15.0, metavar='S',
                   help='wall time allowed without sim-time progress [s]')
    p.add_argument('--grace', type=float, default=5.0, metavar='S',
                   help='wall time a node gets to exit after SIGINT before SIGTERM [s]')
    return p


def _log(msg):
    print(f'quad-fntsmc launch: {msg}', file=sys.stderr, flush=True)


def _finite_or_none(value):
    """``value`` with every non-finite float (also inside lists/dicts) replaced by None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_none(v) for v in value]
    return value


def run(cfg, args):
    """Run the graph for ``cfg``; returns (exit code, result dict)."""
    if args.sitl:
        return _with_sitl(cfg, args)
    warm_numba_cache(cfg)
    scratch = tempfile.mkdtemp(prefix='quad_fntsmc_launch_')
    try:
        return _run(cfg, args, write_overrides(cfg, scratch, monitored=True))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _with_sitl(cfg, args):
    """``--sitl ardupilot``: the SITL on the port of ``--mavlink-url``, GUID_OPTIONS 8 (real
    thrust) among its defaults, estimator ready, at speed 1; then the run; then it stops."""
    from dataclasses import replace

    from quad_fntsmc.mavlink.link import parse_url
    from quad_fntsmc.mavlink.sitl import ArduPilotSitl
    kind, _host, port = parse_url(args.mavlink_url)
    if kind != 'udpin':
        msg = f'--sitl: --mavlink-url must be udpin:127.0.0.1:PORT, got {args.mavlink_url!r}'
        raise ConfigError(msg)
    sitl = ArduPilotSitl(port=port, params={'GUID_OPTIONS': 8})
    _log(f'starting ArduPilot SITL ({sitl.binary}) on 127.0.0.1:{port}')
    with sitl:
        _log(f'SITL estimator ready after {sitl.ready_after_s:.1f} s; flying at speed 1')
        args = argparse.Namespace(**{**vars(args), 'sitl': None})
        code, result = run(replace(cfg, backend='mavlink'), args)
    result['sitl'] = {'binary': sitl.binary, 'ready_after_s': sitl.ready_after_s}
    return code, result


class _SimRun:
    """A simulated graph: the plant starts last, once the monitor sees the others' streams (in
    lockstep it steps as soon as the controllers answer, and the monitor must not miss the first
    steps while it discovers the graph); the run ends at ``duration_s`` of sim time, or fails
    when sim time stalls or never starts."""

    def __init__(self, cfg, args, group, monitor):
        self.cfg, self.args, self.group, self.monitor = cfg, args, group, monitor
        self.wall_start = time.monotonic()
        self.plant_started = False
        self.last_sim, self.last_progress = None, time.monotonic()

    def start(self):
        self.group.start([c.name for c in self.group.children if c.name != 'plant'])

    def poll(self, now):
        """(done, failure text or None)."""
        cfg, args, capture = self.cfg, self.args, self.monitor.capture
        if not self.plant_started:
            if self.monitor.matched(UPSTREAM_STREAMS[cfg.level]) or \
                    now - self.wall_start > args.startup_timeout / 2:
                self.group.start(['plant'])
                self.plant_started = True
            return False, None
        sim = capture.sim_ns
        if sim is None:
            if now - self.wall_start > args.startup_timeout:
                return False, f'no ground_truth/odom from the plant within ' \
                              f'{args.startup_timeout:g} s'
            return False, None
        if self.last_sim is None:
            _log(f'graph running: first plant message after {now - self.wall_start:.1f} s')
        t0 = 0 if cfg.lockstep else capture.first_sim_ns
        if sim - t0 >= int(round(cfg.duration_s * 1e9)):
            self.monitor.spin_for(0.3)  # the last step's wrench/estimates
            return True, None
        if sim != self.last_sim:
            self.last_sim, self.last_progress = sim, now
        elif now - self.last_progress > args.stall_timeout:
            return False, f'sim time stalled at {(sim - t0) * 1e-9:.3f} s for ' \
                          f'{args.stall_timeout:g} s of wall time'
        return False, None

    def finish(self, interrupt):
        """Nothing to wind down before the nodes stop."""

    def window(self):
        """(t0 [s], duration [s]) of the figures, in the plant's time."""
        capture = self.monitor.capture
        t0 = 0.0 if self.cfg.lockstep or capture.first_sim_ns is None else \
            capture.first_sim_ns * 1e-9
        return t0, self.cfg.duration_s


class _MissionRun:
    """A graph over an autopilot: every node starts at once and :class:`~quad_fntsmc.mission.
    Mission` flies (take-off, the scenario for ``duration_s``, landing); the figures cover the
    tracking. Interrupted, the vehicle still lands before the nodes stop (a second Ctrl-C stops
    at once)."""

    def __init__(self, cfg, args, group, monitor):
        from quad_fntsmc.mission import Mission, MissionConfig
        self.cfg, self.group, self.monitor = cfg, group, monitor
        self.mission = Mission(monitor.node, MissionConfig(
            track_s=cfg.duration_s, takeoff_altitude_m=args.takeoff_altitude), _log)

    def start(self):
        self.group.start()
        self.mission.start()

    def poll(self, _now):
        if not self.mission.done.is_set():
            return False, None
        return True, self.mission.error

    def finish(self, interrupt):
        self.mission.stop()
        if not self.mission.done.is_set():
            _log('landing before the nodes stop (Ctrl-C again: stop at once)')
        signals = interrupt.count
        while not self.mission.done.is_set() and self.group.first_exited() is None and \
                interrupt.count <= max(signals, 1):
            self.monitor.spin_for(0.05)

    def window(self):
        m = self.mission
        if m.track_start_ns is None:
            return 0.0, 0.0
        return m.track_start_ns * 1e-9, (m.track_end_ns - m.track_start_ns) * 1e-9


def _run(cfg, args, overrides_file):
    from quad_fntsmc import recording
    if args.compose:
        monitor = Monitor(cfg, record=bool(args.record),
                          ros_args=composed_ros_args(cfg, overrides_file, args.quiet))
        group = InProcessGraph(cfg, monitor)
        children = group.children
    else:
        children = [Child(name, node_command(cfg, name, module, overrides_file=overrides_file,
                                             monitored=True))
                    for name, module in cfg.graph(monitored=True).nodes()]
        group = ProcessGroup(children, env=child_env(), echo=not args.quiet)
        monitor = Monitor(cfg, record=bool(args.record))
    capture = monitor.capture
    bag = bag_file = None
    if args.record:  # on disk from the start: a killed launcher leaves it readable
        stamp = datetime.datetime.now().strftime('%Y%m%d_%H%M%S')
        bag = monitor.bag = recording.BagStream(
            recording.bag_path(args.record, cfg.scenario, stamp), capture, cfg.namespace)
    driver = (_MissionRun if cfg.backend == 'mavlink' else _SimRun)(cfg, args, group, monitor)
    failure = None
    code = EXIT_OK
    wall_start = time.monotonic()
    with _Interrupt() as interrupt, FrozenHeap() as heap:
        try:
            driver.start()
            heap.freeze()   # the monitor's and (--compose) the nodes' set-up
            while True:
                monitor.spin_for(0.05)
                if interrupt.signum is not None:
                    _log(f'{signal.Signals(interrupt.signum).name}: stopping the nodes')
                    code = EXIT_INTERRUPTED
                    break
                dead = group.first_exited()
                if dead is not None:
                    failure, code = dead, EXIT_FAILED
                    break
                done, failure = driver.poll(time.monotonic())
                if failure:
                    code = EXIT_FAILED
                    break
                if done:
                    break
        finally:
            if isinstance(failure, Child):
                _log(f'node {failure.name!r} exited ({describe_exit(failure.returncode)}); '
                     'stopping the others')
            elif failure:
                _log(f'{failure}; stopping the nodes')
            driver.finish(interrupt)
            exit_codes = group.stop(grace_s=args.grace)
            try:
                monitor.spin_for(0.05)
            finally:
                monitor.close()
                if bag is not None:
                    bag_file = bag.close()
    if isinstance(failure, Child):
        _print_tail(failure)
    unclean = [c for c in children if c is not failure and not stopped_cleanly(c.returncode)]
    for child in unclean:
        _log(f'node {child.name!r} did not stop cleanly ({describe_exit(child.returncode)})')
        _print_tail(child)      # a node stuck at its stop printed its threads' stacks last
        if code == EXIT_OK:
            code = EXIT_FAILED

    # figures ----------------------------------------------------------------------------------
    t0_s, duration_s = driver.window()
    log = recording.build_log(capture, t0_s=t0_s, duration_s=duration_s, level=cfg.level,
                              truth=monitor.truth)
    metrics = recording.figures(log, cfg.vehicle, metric_start=cfg.metric_start_s,
                                failed=code != EXIT_OK)
    sim_time = float(log['t'][-1] + (log['t'][1] - log['t'][0])) if log['t'].size > 1 else 0.0
    wall = ((capture.last_wall_ns - capture.first_wall_ns) * 1e-9
            if capture.first_wall_ns is not None else 0.0)
    result = {'scenario': cfg.scenario, 'controller': cfg.controller}
    result.update({k: _finite_or_none(v) for k, v in metrics.items()})
    result['sim_time_s'] = sim_time
    result['wall_time_s'] = time.monotonic() - wall_start
    result['real_time_factor'] = (capture.sim_ns - capture.first_sim_ns) * 1e-9 / wall \
        if wall > 0 and capture.sim_ns is not None else None
    result['lockstep'] = cfg.lockstep
    result['samples'] = int(log['t'].size)
    warnings = []
    expected = int(round(cfg.duration_s * cfg.control_rate_hz)) if cfg.lockstep else 0
    if expected and log['t'].size < expected and code == EXIT_OK:
        first = float(log['t'][0]) if log['t'].size else cfg.duration_s
        warnings.append(f'{expected - log["t"].size} of {expected} control steps not seen '
                        f'(first at t = {first:.3f} s: the monitor discovered the plant late)')
        if first > cfg.metric_start_s:
            warnings.append('the figures miss part of their window (t >= metric_start)')
    for key, n in sorted(capture.undecodable.items()):
        warnings.append(f'{n} message(s) on {key} did not decode: skipped')
    for text in warnings:
        _log(f'warning: {text}')
    result['warnings'] = warnings
    result['messages'] = capture.counts()
    result['command_timing'] = capture.command_timing(
        'wrench' if cfg.level == 'wrench' else 'rates' if cfg.level == 'rates' else
        'attitude_setpoint')
    result['undecodable'] = dict(capture.undecodable)
    result['gc'] = heap.figures()
    result['nodes'] = [{'name': c.name, 'pid': c.pid, 'exit_code': exit_codes.get(c.name)}
                       for c in children]
    if isinstance(failure, Child):
        result['error'] = f'node {failure.name} exited ({describe_exit(failure.returncode)})'
    elif failure:
        result['error'] = failure
    elif code == EXIT_INTERRUPTED:
        result['error'] = 'interrupted'
    result['bag'] = None if bag_file is None else str(bag_file)
    if args.plot and log['t'].size > 1:
        title = f'{cfg.scenario or "launch"} - {cfg.controller} (node graph)'
        try:
            from quad_fntsmc.plotting import plot_flight
            plot_flight(log, args.plot, title)
        except ImportError:
            recording.plot(log, args.plot, title)
        result['plot'] = str(args.plot)
    return code, result


def _print_human(result):
    keys = ('scenario', 'controller', 'rmse_position_m', 'max_position_error_m',
            'rmse_attitude_rad', 'thrust_tv_n_per_s', 'torque_tv_nm_per_s', 'saturated_fraction',
            'diverged', 'sim_time_s', 'wall_time_s', 'real_time_factor', 'samples', 'bag', 'plot')
    for key in keys:
        if key not in result:
            continue
        value = result[key]
        if isinstance(value, float):
            value = f'{value:.6g}'
        print(f'{key:22s} {value}')
    nodes = ', '.join(f'{n["name"]} (pid {n["pid"]}, {describe_exit(n["exit_code"])})'
                      for n in result['nodes'])
    print(f'{"nodes":22s} {nodes}')
    if result.get('error'):
        print(f'{"error":22s} {result["error"]}')


@contextlib.contextmanager
def _stdout_to_stderr(active):
    """While active, file descriptor 1 points at stderr, so stdout carries only the JSON."""
    if not active:
        yield
        return
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:
        yield
        return
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def main(argv=None):
    """Entry point of ``quad-fntsmc launch`` (argv without the ``launch`` word)."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        cfg = resolve_config(args)
    except QuadFntsmcError as exc:
        print(f'quad-fntsmc launch: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    with _stdout_to_stderr(args.json):  # C-level logs (Fast DDS writes to fd 1) stay off it
        try:
            code, result = run(cfg, args)
        except ConfigError as exc:      # found at start-up (e.g. --compose with a profiles file)
            print(f'quad-fntsmc launch: error: {exc}', file=sys.stderr)
            return EXIT_USAGE
    if args.json:
        print(json.dumps(_finite_or_none(result), allow_nan=False), flush=True)
    else:
        _print_human(result)
    return code


if __name__ == '__main__':
    sys.exit(main())
