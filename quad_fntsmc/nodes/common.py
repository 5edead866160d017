"""Pieces the nodes share: the common parameters, the Jazzy main() idiom, the executor choice,
input decoding with counters, a controller's side streams, the lockstep answer cache."""

import atexit
import faulthandler
import os
import signal
import sys
import threading
import time

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future
from std_msgs.msg import Float64

from quad_fntsmc.core.scenarios import SCENARIO_NAMES, get_scenario
from quad_fntsmc.domain import dds_env, ignores_local_endpoints
from quad_fntsmc.errors import ConfigError, LinkError
from quad_fntsmc.nodes import conversions as C, qos
from quad_fntsmc.nodes.cdr import CdrError
from quad_fntsmc.nodes.exit_timer import exit_after
from quad_fntsmc.nodes.params import declare

DIAGNOSTICS_PERIOD_S = 0.5
"""Diagnostics are published on a wall-clock timer (they still go out when /clock stalls)."""
CACHE = 20
"""Lockstep: how many stamps of each input / output are remembered (re-sends, reordering)."""
DUE_TOLERANCE_NS = 1000
"""Lockstep: a step within this of the next due time of a period is due (float periods)."""


def declare_common(node):
    """Declare ``lockstep`` and ``scenario``; returns (lockstep, Scenario or None)."""
    lockstep = declare(node, 'lockstep', False,
                       'lockstep simulation: nodes step on messages, not timers (see '
                       'docs/interfaces.md)', read_only=True)
    name = declare(node, 'scenario', '',
                   'named scenario providing defaults (vehicle, rates, trajectory, ...); '
                   f'empty = explicit parameters; one of {", ".join(SCENARIO_NAMES)}',
                   read_only=True)
    return bool(lockstep), (get_scenario(name) if name else None)


def decode_input(node, parse, buf):
    """``parse(buf)`` -> (stamp ns, value) of an inbound CDR payload, counted on the node: a
    malformed one in ``node.malformed`` (returns (None, None)), a non-finite one (value None) in
    ``node.dropped``; a good one advances the node's StampClock in lockstep."""
    try:
        stamp, value = parse(buf)
    except CdrError:
        node.malformed += 1
        return None, None
    if value is None:
        node.dropped += 1
    elif node.lockstep:
        node.clock.observe(stamp)
    return stamp, value


class Audience:
    """A publisher's matched-subscriber count, kept by its ``matched`` QoS event, so a hot path
    reads an attribute instead of asking DDS (``get_subscription_count``) on every message.
    ``count`` = the subscribers DDS matched plus those of the same process that
    ``nodes/intra.py`` hands messages to (``local``; DDS does not match those there)."""

    def __init__(self):
        self.count = self.matched = self.local = 0

    def __call__(self, status):
        self.matched = status.current_count
        self.count = self.matched + self.local

    def set_local(self, n):
        """The number of subscriptions of this process the publisher reaches."""
        self.local = int(n)
        self.count = self.matched + self.local


def audience_publisher(node, msg_type, topic, qos_profile):
    """(publisher, Audience) of a stream sent only while subscribed. It has the ``matched``
    event handler instead of rclpy's two default ones (incompatible QoS / type: the
    subscriber reports those on its side), one waitable per executor iteration instead of two."""
    audience = Audience()
    pub = node.create_publisher(msg_type, topic, qos_profile,
                                event_callbacks=PublisherEventCallbacks(
                                    matched=audience, use_default_callbacks=False))
    return pub, audience


class SideStreams:
    """A controller's side streams: ``~/rbfnn/estimate`` and ``~/sliding_surface``
    (Vector3Stamped in ``frame``), ``~/rbfnn/weight_norm`` (Float64); each is built and sent only
    while subscribed (a publish costs tens of microseconds of DDS work even with no reader)."""

    def __init__(self, node, frame):
        self.frame = frame
        self.estimate, self.estimate_audience = audience_publisher(
            node, Vector3Stamped, '~/rbfnn/estimate', qos.stream_publisher())
        self.surface, self.surface_audience = audience_publisher(
            node, Vector3Stamped, '~/sliding_surface', qos.stream_publisher())
        self.weight_norm, self.weight_norm_audience = audience_publisher(
            node, Float64, '~/rbfnn/weight_norm', qos.stream_publisher())

    def publish(self, out, stamp_ns):
        """``out``: a core output with ``fhat``, ``s``, ``weight_norm`` (None: nothing to send)."""
        if out is None or not (self.estimate_audience.count or self.surface_audience.count or
                               self.weight_norm_audience.count):
            return
        if not C.finite(out.fhat, out.s, out.weight_norm):
            return
        if self.estimate_audience.count:
            self.estimate.publish(C.vector3_cdr(out.fhat, stamp_ns, self.frame))
        if self.surface_audience.count:
            self.surface.publish(C.vector3_cdr(out.s, stamp_ns, self.frame))
        if self.weight_norm_audience.count:
            self.weight_norm.publish(C.float64_cdr(out.weight_norm))


def standing(held, t_ns):
    """Lockstep: of ``held`` {stamp ns: (value, hold ns)}, the value that stands at ``t_ns``:
    stamped ``t_ns``, or the latest earlier one whose hold reaches past ``t_ns``; else None."""
    if t_ns in held:
        return held[t_ns][0]
    before = [k for k in held if k < t_ns]
    if before:
        k = max(before)
        value, hold_ns = held[k]
        if t_ns < k + hold_ns:
            return value
    return None


def remember(cache, stamp_ns, msg, size):
    """Lockstep: keep ``msg`` as the answer to ``stamp_ns``, the newest ``size`` answers only."""
    cache[stamp_ns] = msg
    while len(cache) > size:
        cache.pop(min(cache))


async def in_thread(node, function, *args):
    """Await ``function(*args)`` run in a daemon thread: a service callback (``async def``) that
    has to wait, e.g. for an autopilot's COMMAND_ACK, leaves the node's executor free for its
    streams meanwhile. (rclpy's MultiThreadedExecutor would do that too, but in the MAVLink plant
    it held the GIL so long that the link's receive thread went 60-150 ms without reading,
    against 26-29 ms on this executor.)"""
    future = Future()
    executor = node.executor

    def work():
        try:
            future.set_result(function(*args))
        except Exception as exc:            # noqa: BLE001 - handed to the awaiting callback
            future.set_exception(exc)
        if executor is not None:
            executor.wake()
    threading.Thread(target=work, name=f'service-{function.__name__}', daemon=True).start()
    return await future


def wall_timer(node, period_s, callback):
    """A timer on the steady (wall) clock, independent of use_sim_time."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def make_executor(context=None, version=None):
    """The node executor: :class:`~quad_fntsmc.nodes.executor.LeanExecutor` by default, on the
    rclpy it was written for (``executor.supported``; ``version`` overrides the installed
    rclpy's, for tests); on another, rclpy's SingleThreadedExecutor with a warning on stderr.

    ``QUAD_FNTSMC_EXECUTOR=single`` selects rclpy's SingleThreadedExecutor. rclpy's
    experimental EventsExecutor is not offered: in Jazzy it stalled the lockstep graph, spun at
    100 % CPU and ignored SIGTERM here. A service that must wait (on an autopilot) awaits
    :func:`in_thread` instead of blocking.
    """
    from rclpy.executors import SingleThreadedExecutor

    from quad_fntsmc.nodes.executor import LeanExecutor, supported
    if os.environ.get('QUAD_FNTSMC_EXECUTOR', '') == 'single':
        return SingleThreadedExecutor(context=context)
    ok, reason = supported(version)
    if ok:
        ex = LeanExecutor(context=context)
        if all(hasattr(ex, name) for name in ('_guard', '_sigint_gc')):
            return ex
        ex.shutdown()
        reason = "rclpy's Executor lacks the _guard / _sigint_gc members it uses"
    print(f'[quad_fntsmc] warning: {reason}: using rclpy\'s SingleThreadedExecutor',
          file=sys.stderr, flush=True)
    return SingleThreadedExecutor(context=context)


SHUTDOWN_GRACE_S = 3.0
"""From the first SIGINT or SIGTERM (or a programmatic ``rclpy.shutdown``), a node process that
has not ended within this wall time prints every thread's stack and exits 1 (faulthandler's
watchdog, a C thread). Arming it takes the GIL for a moment: a thread stuck while holding the GIL
is left to the launcher's SIGKILL."""

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


COMPILE_STOP_S = 1.0
"""From a stop signal, a process still up this long (wall time) while another thread holds
numba's compiler lock exits 0 at once (:func:`_stop_if_compiling`)."""


def _arm_shutdown_watchdog():
    faulthandler.dump_traceback_later(SHUTDOWN_GRACE_S, exit=True)


def _compiler_busy():
    """True while a thread other than the caller holds numba's global compiler lock (compiling a
    kernel, or loading one from the cache); False when numba is not loaded or the lock is free."""
    mod = sys.modules.get('numba.core.compiler_lock')
    lock = getattr(getattr(mod, 'global_compiler_lock', None), '_lock', None)
    if lock is None or not lock.acquire(blocking=False):
        return lock is not None
    lock.release()
    return False


def _stop_if_compiling(signalled_at, poll_s=0.02, window_s=0.5):
    """Called by the stop-signal thread: a node compiling its kernels (the first run after an
    install or a core edit compiles for 10-30 s of CPU) cannot reach the end of its callback
    within the 2 s a stop may take, and a compile does not stop half-way. So if the process is
    still up ``COMPILE_STOP_S`` after the signal and, polled for ``window_s`` more, numba's
    compiler lock is held by another thread, the process ends here with code 0: output flushed,
    exit handlers and the ROS context's teardown skipped (the main thread is inside the
    compiler; the DDS participant then leaves its peers' graph by its lease, not at once). What
    was being compiled is not cached; the next start compiles it again. A process stuck
    anywhere else is left to the watchdog (:data:`SHUTDOWN_GRACE_S`, stacks printed, exit 1)."""
    delay = signalled_at + COMPILE_STOP_S - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    end = time.monotonic() + window_s
    while True:
        if _compiler_busy():
            print('[quad_fntsmc] stopped while compiling kernels: exiting without finishing '
                  'the compile (it is not cached)', file=sys.stderr)
            _flush_and_exit(0)
        if time.monotonic() >= end:
            return
        time.sleep(poll_s)


def _stop_signals_without_keyboard_interrupt():
    """Once rclpy is up, SIGINT and SIGTERM only shut the context down (rclpy's C handler does
    that, from a thread of its own, and chains to the handler it found at init).

    Python's default handler would also raise KeyboardInterrupt at whatever bytecode runs next in
    the main thread. Inside a ctypes callback (numba compiling kernels through llvmlite, seen in
    CI on a cold cache) that exception is printed as 'Exception ignored' with a traceback and
    lost. So the handlers installed here raise only until rclpy has been initialised (call the
    returned function then). Being Python handlers, they also make the interpreter write each
    signal to the wakeup fd, at delivery, whatever the main thread is doing: a thread reading it
    arms the shutdown watchdog. rclpy's own handler never calls the context's ``on_shutdown``
    callbacks, and the main thread may be the one that is stuck.
    """
    ros_has_it = threading.Event()

    def handler(signum, frame):
        if not ros_has_it.is_set():
            raise KeyboardInterrupt
    for signum in STOP_SIGNALS:
        signal.signal(signum, handler)
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

    def watch():
        while not any(b in STOP_SIGNALS for b in os.read(read_fd, 64)):
            pass
        signalled_at = time.monotonic()
        _arm_shutdown_watchdog()
        _stop_if_compiling(signalled_at)
    threading.Thread(target=watch, name='stop-signal-watch', daemon=True).start()
    return ros_has_it.set


TEARDOWN_S = 1.0
"""Wall time a node process's ROS teardown (its nodes, executor and context, the DDS
participant's deletion, the exit handlers) may take [s]; past it the process exits with its code
without the rest (:func:`_bound_teardown`). A clean teardown takes 0.05-0.3 s here."""


def _bound_teardown(code):
    """Called as the teardown begins: flush the output, then make sure the process ends with
    ``code`` within :data:`TEARDOWN_S` even if the teardown never returns.

    What it guards against is in the middleware, not here: Fast DDS 2.14.5 can deadlock while it
    deletes the participant (``nodes.exit_timer`` has the backtrace), inside
    ``Node.destroy_node``, with the GIL held, so no Python thread can end the process: the timer
    is a C one (:func:`quad_fntsmc.nodes.exit_timer.exit_after`). By then the node's work is done
    and its output flushed; what is skipped is the participant's goodbye, so its peers drop it by
    its lease (20 s) instead of at once. Without such a timer (not glibc Linux) the shutdown
    watchdog is left (:data:`SHUTDOWN_GRACE_S`, exit 1)."""
    _flush()
    exit_after(TEARDOWN_S, code)


def _end_process(code, context):
    """End a node's process with ``code`` once its node and executor are torn down.

    The exit handlers run and the output is flushed; the ROS context is destroyed (its DDS
    participant leaves the graph at once); the interpreter's own finalization is skipped. That
    finalization is a full garbage collection of everything numba, llvmlite, scipy and rclpy
    loaded, freeing rclpy's handles in whatever order it finds them: 0.8 s of a node's stop on the
    quiet machine and over 2 s under load (py-spy: ``gc_collect_main`` 2 s after the signal,
    ``benchmarks/stress_lifecycle.py --dump``), with nothing left in it to do.
    """
    atexit._run_exitfuncs()
    if context is not None:
        context.destroy()
    _flush_and_exit(code)


def _flush():
    """Flush stdout and stderr (a closed or broken stream is skipped)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


def _flush_and_exit(code):
    """:func:`_flush`, then ``os._exit(code)``."""
    _flush()
    os._exit(code)


def run(node_cls, args=None):
    """Jazzy main(): init, spin, clean shutdown; returns the exit code, 1 with its message on a
    ConfigError. ``node_cls``: a node class, or a sequence of them, constructed in that order
    and spun on one executor in this process (``nodes.composed``). Called from a process's main
    thread (a node's ``main``), it ends the process with that code itself
    (:func:`_end_process`). Fast DDS runs on our UDP-only profile unless the environment names a
    profiles file (:func:`quad_fntsmc.domain.dds_env`)."""
    classes = tuple(node_cls) if isinstance(node_cls, (list, tuple)) else (node_cls,)
    process_main = threading.current_thread() is threading.main_thread()
    nodes = []
    executor = context = bus = None
    current = classes[0]
    code = 0
    try:
        handed_over = _stop_signals_without_keyboard_interrupt() if process_main else None
        # UDP, no shared memory (quad_fntsmc.domain.dds_env says why); several nodes: the
        # profile whose participant leaves the hand-over between them to nodes/intra.py
        dds_env(os.environ, composed=len(classes) > 1)
        if len(classes) > 1 and ignores_local_endpoints(os.environ):
            from quad_fntsmc.nodes.intra import LocalBus, composed_class
            bus = LocalBus()
            classes = tuple(composed_class(cls, bus) for cls in classes)
        elif len(classes) > 1:
            print('[quad_fntsmc] warning: a profiles file of your own is in use: the composed '
                  'nodes talk to each other through DDS', file=sys.stderr, flush=True)
        rclpy.init(args=args)
        context = rclpy.get_default_context()
        if handed_over is not None:
            handed_over()
        context.on_shutdown(_arm_shutdown_watchdog)
        for current in classes:
            nodes.append(current())
        if bus is not None:
            bus.start(nodes[0])
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        while context.ok():
            executor.spin_once()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        print(f'[{current.__name__}] configuration error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except LinkError as exc:
        print(f'[{current.__name__}] link error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except rclpy.exceptions.ParameterException as exc:
        print(f'[{current.__name__}] parameter error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 0
    except Exception:               # noqa: BLE001 - a callback racing the signal-handler shutdown
        if rclpy.ok():
            raise
    finally:
        if process_main:
            _bound_teardown(code if sys.exc_info()[0] is None else 1)
        if executor is not None:
            for node in nodes:
                executor.remove_node(node)
        for node in reversed(nodes):
            node.destroy_node()
        if executor is not None:
            executor.shutdown()
        rclpy.try_shutdown()
    if process_main:
        _end_process(code, context)
    return code
