"""Pieces the nodes share: the common parameters, the Jazzy main() idiom, the executor choice,
input decoding with counters, a controller's side streams, the lockstep answer cache."""

import os
import signal
import sys
import threading

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future
from std_msgs.msg import Float64

from quad_fntsmc.core.scenarios import SCENARIO_NAMES, get_scenario
from quad_fntsmc.errors import ConfigError, LinkError
from quad_fntsmc.nodes import conversions as C, qos
from quad_fntsmc.nodes.cdr import CdrError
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
    reads an attribute instead of asking DDS (``get_subscription_count``) on every message."""

    def __init__(self):
        self.count = 0

    def __call__(self, status):
        self.count = status.current_count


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
"""After the context shuts down (Ctrl-C, SIGTERM, ``rclpy.shutdown``), the process exits within
this wall time even if a teardown step hangs (seen once in CI: a node that had to be SIGKILLed)."""


def _exit_after_shutdown(name):
    def arm():
        def force():
            print(f'[{name}] teardown did not finish {SHUTDOWN_GRACE_S:g} s after shutdown: '
                  'exiting', file=sys.stderr, flush=True)
            os._exit(0)
        timer = threading.Timer(SHUTDOWN_GRACE_S, force)
        timer.daemon = True
        timer.start()
    return arm


def _sigint_without_keyboard_interrupt():
    """Once rclpy is up, SIGINT only shuts the context down (rclpy's own handler does that).

    Python's default handler would also raise KeyboardInterrupt at whatever bytecode runs next in
    the main thread. Inside a ctypes callback (numba compiling kernels through llvmlite, seen in
    CI on a cold cache) that exception is printed as 'Exception ignored' with a traceback and
    lost. rclpy chains to the Python handler it finds at init, so this one is installed first and
    raises only until rclpy has been initialised (call the returned function then).
    """
    ros_has_it = threading.Event()

    def handler(signum, frame):
        if not ros_has_it.is_set():
            raise KeyboardInterrupt
    signal.signal(signal.SIGINT, handler)
    return ros_has_it.set


def run(node_cls, args=None):
    """Jazzy main(): init, spin, clean shutdown; a ConfigError exits 1 with its message."""
    handed_over = (_sigint_without_keyboard_interrupt()
                   if threading.current_thread() is threading.main_thread() else None)
    rclpy.init(args=args)
    if handed_over is not None:
        handed_over()
    rclpy.get_default_context().on_shutdown(_exit_after_shutdown(node_cls.__name__))
    node = None
    code = 0
    try:
        node = node_cls()
        rclpy.spin(node, executor=make_executor())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        print(f'[{node_cls.__name__}] configuration error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except LinkError as exc:
        print(f'[{node_cls.__name__}] link error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except rclpy.exceptions.ParameterException as exc:
        print(f'[{node_cls.__name__}] parameter error: {exc}', file=sys.stderr, flush=True)
        code = 1
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 0
    except Exception:               # noqa: BLE001 - a callback racing the signal-handler shutdown
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
