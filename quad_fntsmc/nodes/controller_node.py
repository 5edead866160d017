"""What the position and attitude controller nodes share (one class, two subclasses).

Parameters (``controller``, ``rate_hz``, ``vehicle.*``, the run-time settings, the gains),
the core controller half, the watchdogs and their clock (``StampClock`` in lockstep), counters,
the output, side-stream and diagnostics publishers, the ``odom`` + second-input subscriptions
(raw CDR), the real-time loop timer and the diagnostics report. A subclass names its half and
its streams in class attributes and implements ``_on_odom``, ``_on_input``, ``_on_timer``,
``_update_mode`` and ``_step``.
"""

from nav_msgs.msg import Odometry
from rclpy.node import Node
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_fntsmc.core.controllers import CONTROLLER_NAMES
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.nodes import diagnostics as D, qos
from quad_fntsmc.nodes.common import (CACHE, DIAGNOSTICS_PERIOD_S, SideStreams, declare_common,
                                      remember, wall_timer)
from quad_fntsmc.nodes.failsafe import ModeLog, RateMeter, StampClock, Watchdog, WatchdogClock
from quad_fntsmc.nodes.params import (GainParameters, Settings, declare, declare_vehicle,
                                      warn_unknown_overrides)

ADAPT_SETTING = ('adapt', True, 'online estimation (RBFNN adaptation) enabled', None, None)
CLOCK_STALL_SETTING = ('clock_stall_s', 1.0, 'sim clock not advancing for this wall time -> '
                       'inputs stale [s]', 0.01, 60.0)
"""Run-time settings both controller nodes have (their ``RUNTIME`` entries)."""


def timeout_setting(name, stream, failsafe):
    """The run-time setting ``name`` [s]: ``stream`` older than this -> ``failsafe``."""
    return (name, 0.5, f'{stream} older than this -> {failsafe} [s] (node time)', 0.001, 60.0)


def land_setting(when):
    """``land_thrust_factor``: the descent thrust ``when`` (a failsafe), of the hover thrust."""
    return ('land_thrust_factor', 0.9, f'{when} thrust as a fraction of the nominal hover thrust '
            '[-]', 0.0, 1.0)


BACKLOG = 256
"""Lockstep: at most this many unanswered inputs of one kind are kept (the oldest goes first)."""


class ControllerNode(Node):
    """Base of the two controller nodes (see the module docstring)."""

    RUNTIME = ()            # run-time settings: (name, default, description, min, max)
    MAKE = None             # staticmethod: (name, vehicle, gains, rate_hz) -> core half
    RATE = None             # (scenario attribute, default [Hz], description, max [Hz])
    OUTPUT = None           # (message type, topic)
    FRAME = None            # frame of the side streams
    INPUT = None            # (topic, name): name gives <name>_timeout_s and <name>_age_s
    MODES = None            # the failsafe-mode enum (its NOMINAL is the initial mode)
    TRIGGER = 'timer'       # default of the ``trigger`` parameter

    def __init__(self, node_name, **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        self.lockstep, scenario = declare_common(self)
        name = declare(self, 'controller', 'fntsmc_rbfnn',
                       f'controller, one of {", ".join(CONTROLLER_NAMES)}', read_only=True)
        attr, default, text, rate_max = self.RATE
        self.rate_hz = declare(self, 'rate_hz', getattr(scenario, attr) if scenario else default,
                               text, 1.0, rate_max, read_only=True)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.trigger = declare(self, 'trigger', self.TRIGGER, "real time: run the loop on each "
                               "odometry message ('odom', at most rate_hz; the rate_hz timer "
                               "takes over when odometry stops, for the failsafes) or on the "
                               "rate_hz timer ('timer'); lockstep: on the steps", read_only=True)
        if self.trigger not in ('odom', 'timer'):
            msg = f"trigger: {self.trigger!r} is not one of ['odom', 'timer']"
            raise ConfigError(msg)
        self.last_run_ns = self.last_stamp_ns = None
        self._declare_extra()
        vehicle = declare_vehicle(self, scenario.controller_vehicle if scenario
                                  else VehicleParams())
        self.cfg = Settings(self, self.RUNTIME)
        self.ctrl = self.MAKE(name, vehicle, None, self.rate_hz)
        self.gain_params = GainParameters(self, self.ctrl)
        warn_unknown_overrides(self)
        self.hover = vehicle.hover_thrust
        self.clock = StampClock(self.cfg.clock_stall_s) if self.lockstep else \
            WatchdogClock(self, self.cfg.clock_stall_s)
        input_topic, self.input_name = self.INPUT
        self.odom_wd = Watchdog(self.cfg.odom_timeout_s)
        self.input_wd = Watchdog(self._input_timeout_s())
        self.mode = ModeLog(self, self.MODES.NOMINAL)
        self.state = None
        self.dropped = self.malformed = self.invalid = self.stale = 0
        self.odom_stamp_ns = None
        self.rate = RateMeter()
        self.odoms, self.inputs, self.done = {}, {}, {}
        self.pub = self.create_publisher(*self.OUTPUT, qos.stream_publisher())
        self.side = SideStreams(self, self.FRAME)
        self.diag_pub = D.publisher(self)
        sub_qos = qos.stream_subscriber(self.lockstep)
        self.create_subscription(Odometry, 'odom', self._on_odom, sub_qos, raw=True)
        self.create_subscription(MultiDOFJointTrajectory, input_topic, self._on_input, sub_qos,
                                 raw=True)
        if not self.lockstep:
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
        wall_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)

    # ----- lockstep bookkeeping ----------------------------------------------------------------
    def _keep(self, store, ns, value):
        """Lockstep: keep an input stamped ``ns`` in ``store`` (``odoms`` or ``inputs``); False
        when that step is answered already (the cached answer goes out again instead: a re-sent
        input never re-runs the loop), or when it is odometry older than the last answered step
        (counted in ``stale``)."""
        if ns in self.done:
            self.pub.publish(self.done[ns])
            return False
        if store is self.odoms and self.done and ns < max(self.done):
            # odometry of a step before the last one answered, and not among the answers kept:
            # steps run in order, so it can never be answered; kept, it blocked every later step
            # (the loop waits for the oldest odometry's input, which had been forgotten)
            self.stale += 1
            return False
        store[ns] = value
        if len(store) > BACKLOG:
            store.pop(min(store))
        return True

    def _answer(self, stamp_ns, msg):
        """Lockstep: ``msg`` answers step ``stamp_ns``: cache it for re-sends, forget the
        odometry up to that step and the inputs before the one that stands at it (which may
        stand for the next steps too)."""
        remember(self.done, stamp_ns, msg, CACHE)
        for k in [k for k in self.odoms if k <= stamp_ns]:
            del self.odoms[k]
        stood = max((k for k in self.inputs if k <= stamp_ns), default=None)
        for k in [k for k in self.inputs if stood is not None and k < stood]:
            del self.inputs[k]

    def _new_odom(self, stamp):
        """Real time: False for a (decoded, valid) odometry stamped as the previous one, counted
        in ``stale``: a repeated sample (a source or bridge stuck on its last one, a source that
        does not stamp) is no new odometry, so it neither updates the state, nor feeds the
        watchdog, nor runs the loop, and when nothing else comes the odometry failsafe takes over
        after ``odom_timeout_s`` (as the MAVLink bridge drops a repeated sample of the autopilot).
        Before, such a stream kept the watchdog fed while the loop triggered on odometry never
        ran (its rate limit saw no time pass) nor its timer (odometry fresh): no output at all,
        state NOMINAL. An earlier stamp is a new sample (a source that restarted). Lockstep:
        always True (a re-sent step is answered from the cache)."""
        if self.lockstep:
            return True
        if stamp == self.odom_stamp_ns:
            self.stale += 1
            return False
        self.odom_stamp_ns = stamp
        return True

    def _declare_extra(self):
        """Hook: node-specific parameters (declared before the unknown-override check)."""

    def _run_on_odom(self, stamp):
        """Real time, ``trigger: odom``: True when this odometry (stamped ``stamp`` [ns]) runs
        the loop: as PX4's rate loop runs on each gyro sample, the output answers it (stamped
        with it) instead of waiting up to a period for the timer; rate-limited on the odometry
        stamps, which keep the source's spacing when the delivery bunches up."""
        if self.lockstep or self.trigger != 'odom':
            return False
        since = None if self.last_stamp_ns is None else stamp - self.last_stamp_ns
        if since is None or since < 0 or since >= 0.75 * self.period_ns:     # < 0: source reset
            self.last_run_ns = self.get_clock().now().nanoseconds
            self.last_stamp_ns = stamp
            return True
        return False

    def _timer_due(self, ns):
        """Real time: True when the ``rate_hz`` timer runs the loop at node time ``ns``: always
        with ``trigger: timer``; with ``odom`` only once the odometry is stale (older than
        ``odom_timeout_s``), so the failsafes act when it stops. Between two late samples the
        loop does not run on the old state: that would give nothing new, and a step stamped with
        node time between two stamped with the source's time sends the loop's clock back."""
        if self.trigger == 'odom' and self.odom_wd.fresh(self._now()):
            return False
        self.last_run_ns = ns
        return True

    def _input_timeout_s(self):
        return getattr(self.cfg, f'{self.input_name}_timeout_s')

    def _now(self):
        """Watchdog time [s], with the watchdogs' settings refreshed (they change at run time)."""
        self.odom_wd.timeout_s = self.cfg.odom_timeout_s
        self.input_wd.timeout_s = self._input_timeout_s()
        self.clock.stall_s = self.cfg.clock_stall_s
        return self.clock.now()

    def _level(self, mode):
        """Diagnostics level of a failsafe mode."""
        return D.OK if mode == self.MODES.NOMINAL else D.WARN

    def _publish_diagnostics(self):
        mode = self._update_mode()
        now = self.clock.now()
        values = {'state': mode.value, 'controller': self.ctrl.name,
                  'loop_rate_hz': self.rate.read(self.clock.node_time()),
                  'odom_age_s': self.odom_wd.age(now),
                  f'{self.input_name}_age_s': self.input_wd.age(now),
                  'dropped_nonfinite': self.dropped, 'dropped_malformed': self.malformed,
                  'dropped_stale': self.stale, 'invalid_outputs': self.invalid,
                  'updates': self.rate.total, 'clock_stalled': self.clock.stalled,
                  'schedule_ratio': self.ctrl.schedule['ratio']}
        self.diag_pub.publish(D.diagnostic_array(self, self._level(mode), mode.value, values))
