"""The ``sim`` plant backend: ``core.sim.Plant`` stepped by the plant node, in real time or in
lockstep (docs/interfaces.md, Time and the lockstep protocol).

Levels: ``wrench`` drives the plant's mixer directly; ``attitude`` and ``rates`` fly it through an
autopilot-like inner loop (``core.autopilot.InnerLoopPlant``: the project's PX4-style P-attitude
and PID-rate halves at ``inner.rate_hz`` with a first-order ``inner.input_lag_s``), so the graph
above it runs as it would over an autopilot.

Real time: a wall timer at ``control_rate_hz`` applies the latest command for the wall time
elapsed (whole control periods, at most ``MAX_CATCH_UP``); the vehicle is held at its initial
state until the first command arrives. Lockstep: step k is published, the backend waits for the
command that stands at t_k (a wrench stamped t_k; a setpoint stamped t_k or earlier and held past
t_k by its ``time_from_start``), integrates one control period and publishes step k + 1. The
backend owns ``/clock`` (``publish_clock``), ``ground_truth/odom``, the re-send of an unanswered
step and the hold of step 0 for ``lockstep_wait_subscribers``.
"""

import time

import numpy as np
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock

from quad_fntsmc.core.disturbance import VECTOR_FIELDS, Disturbance
from quad_fntsmc.core.sim import Plant, SensorNoise
from quad_fntsmc.core.types import State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.nodes import cdr, conversions as C, diagnostics as D, qos
from quad_fntsmc.nodes.backends import Capabilities, Level, Report
from quad_fntsmc.nodes.common import audience_publisher, standing, wall_timer
from quad_fntsmc.nodes.conversions import quaternion_yaw, yaw_quaternion
from quad_fntsmc.nodes.params import as_python, declare, declare_vehicle, descriptor

NOISE = {'position': 'position noise std [m]', 'velocity': 'velocity noise std [m/s]',
         'attitude': 'attitude noise std [rad] (small rotation per body axis)',
         'angular_velocity': 'body-rate noise std [rad/s]'}
AUDIENCE_SETTLE_S = 0.2
"""Lockstep: step 0 is held this long after the awaited subscribers have matched."""
MAX_CATCH_UP = 10
"""Real time: at most this many control periods are integrated in one late timer tick."""
KEEP_COMMANDS = 20
"""Lockstep: how many commands (by stamp) are kept to find the one standing at a step."""


class SimBackend:
    """Simulated vehicle: true vehicle, disturbances, sensor noise, initial state, stepping."""

    name = 'sim'
    capabilities = Capabilities(levels=frozenset(Level), stepped=True, owns_clock=True,
                                ground_truth=True)

    def __init__(self, node, scenario):
        self.node = node
        self.lockstep = node.lockstep
        sc = scenario
        self.control_rate_hz = declare(node, 'control_rate_hz',
                                       sc.control_rate_hz if sc else 500.0,
                                       'step / odometry rate [Hz]', 1.0, 5000.0, read_only=True)
        physics = declare(node, 'physics_rate_hz', sc.physics_rate_hz if sc else 1000.0,
                          'physics (RK4) rate [Hz], a whole multiple of control_rate_hz',
                          1.0, 100000.0, read_only=True)
        ratio = physics / self.control_rate_hz
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            msg = f'physics_rate_hz / control_rate_hz = {ratio:g} must be a whole number >= 1'
            raise ConfigError(msg)
        self.publish_clock = declare(node, 'publish_clock', True, 'publish /clock (one plant per '
                                     'graph; required in lockstep)', read_only=True)
        clock_rate = declare(node, 'clock_rate_hz', 0.0, '/clock rate [Hz of sim time]: '
                             'published at the first step on or after each 1/clock_rate_hz '
                             '(as gazebo_ros publish_rate); 0 = every step', 0.0, 5000.0,
                             read_only=True)
        self.duration_s = declare(node, 'duration_s', float(sc.duration) if sc else 0.0,
                                  'stop after this sim time [s] (0 = run forever)', 0.0, 1e7,
                                  read_only=True)
        self.exit_on_finish = declare(node, 'exit_on_finish', False,
                                      'exit (code 0) when duration_s is reached', read_only=True)
        self.resend_s = declare(node, 'lockstep_resend_s', 0.5, 'lockstep: re-publish the step '
                                'when no command came within this wall time [s]', 0.01, 60.0)
        self.wait_subscribers = declare(
            node, 'lockstep_wait_subscribers', 0, 'lockstep: hold step 0 until ground_truth/odom '
            'has this many subscribers (a monitor or recorder that must see every step)', 0, 100,
            read_only=True)
        self.inner_rate_hz = declare(node, 'inner.rate_hz', 400.0, 'levels attitude / rates: '
                                     'rate of the autopilot-like inner loop [Hz]', 1.0, 10000.0,
                                     read_only=True)
        self.inner_lag_s = declare(node, 'inner.input_lag_s', 0.0, 'levels attitude / rates: '
                                   'first-order lag of the inner loop on its setpoint [s] (as '
                                   "ArduPilot's ATC_INPUT_TC)", 0.0, 5.0, read_only=True)
        if self.lockstep and not self.publish_clock:
            msg = 'lockstep: true needs publish_clock: true (the plant drives /clock)'
            raise ConfigError(msg)
        vehicle = declare_vehicle(node, sc.vehicle if sc else VehicleParams())
        self.controller_vehicle = sc.controller_vehicle if sc else vehicle
        dist = sc.disturbance if sc else Disturbance()
        noise = sc.noise if sc else SensorNoise()
        init = sc.initial_state if sc else State()
        seed = declare(node, 'seed', int(sc.seed) if sc else 0,
                       'sensor-noise seed (counter-based: same seed, same noise)', 0, 2 ** 31 - 1,
                       read_only=True)
        self.noise = SensorNoise(**{k: declare(node, f'noise.{k}', float(getattr(noise, k)), text,
                                               0.0, 100.0, read_only=True)
                                    for k, text in NOISE.items()})
        pos = _array(node, 'initial.position', init.position, 'initial position [m] ENU')
        vel = _array(node, 'initial.velocity', init.velocity, 'initial velocity [m/s] ENU')
        yaw = declare(node, 'initial.yaw', float(quaternion_yaw(init.quaternion)),
                      'initial yaw [rad] ENU (level attitude)', -10.0, 10.0, read_only=True)
        self.initial = State(pos, vel, yaw_quaternion(yaw), np.zeros(3))
        self.plant = Plant(vehicle, _disturbance(node, dist), self.noise, seed, physics,
                           self.initial)
        self.stepper = None
        self.level = None
        self.port = None
        self.dt_ns = int(round(1e9 / self.control_rate_hz))
        self.clock_period_ns = int(round(1e9 / clock_rate)) if clock_rate > 0 else 0
        self.clock_due_ns = self.clock_tick_ns = None
        self.n_total = int(round(self.duration_s * self.control_rate_hz)) if self.duration_s else 0
        self.k = 0
        self.state = 'WAITING'
        self.latest = None              # the newest command (real time)
        self.latest_ns = None
        self.held = {}                  # lockstep: {stamp ns: (command, hold ns)}
        self.resends = self.n_sat = 0
        self.audience_since = None
        self.wall0 = self.progress_wall = time.monotonic()
        self.step_ns = None             # the stamp of the current (published) step
        self.last_tick_ns = None
        self.truth_writer = C.OdometryWriter()
        self.clock_pub = self.truth_pub = self.truth_audience = None

    # ----- Backend ---------------------------------------------------------------------------
    def configure(self, port, level):
        """Set up the stepping for ``level`` and publish step 0 (lockstep) or start the timer."""
        self.port, self.level = port, level
        if level == Level.WRENCH:
            self.stepper = self._step_wrench
        else:
            from quad_fntsmc.core.autopilot import InnerLoopPlant
            inner = InnerLoopPlant(self.plant, self.controller_vehicle, self.inner_rate_hz,
                                   self.inner_lag_s)
            self.stepper = lambda cmd, dt: inner.step(level.value, cmd, dt)
        node = self.node
        if self.publish_clock:
            self.clock_pub = node.create_publisher(Clock, '/clock', qos.clock_publisher())
        self.truth_pub, self.truth_audience = audience_publisher(
            node, Odometry, 'ground_truth/odom', qos.stream_publisher())
        port.publish_status({'backend': self.name, 'armed': True, 'mode': 'SIM',
                             'level': level.value, 'estimator_ok': True})
        if self.lockstep:
            wall_timer(node, min(self.resend_s, 0.1), self._check_resend)
            self._publish_step()
        else:
            wall_timer(node, 1.0 / self.control_rate_hz, self._on_timer)

    def command(self, stamp_ns, command, hold_ns):
        """Keep ``command``; in lockstep, run every step it (or an earlier one) stands for."""
        self.latest, self.latest_ns = command, stamp_ns
        if not self.lockstep or self.state == 'FINISHED':
            return
        self.held[stamp_ns] = (command, hold_ns)
        while len(self.held) > KEEP_COMMANDS:
            self.held.pop(min(self.held))
        self._run_standing()

    def noise_variances(self):
        """(pose variances (6,), twist variances (6,)) for the odometry covariance."""
        n = self.noise
        return (np.r_[np.full(3, n.position ** 2), np.full(3, n.attitude ** 2)],
                np.r_[np.full(3, n.velocity ** 2), np.full(3, n.angular_velocity ** 2)])

    def report(self):
        """State (WAITING / RUNNING / FINISHED), steps, sim time, real-time factor, counters."""
        wall = time.monotonic() - self.wall0
        t = self.k * self.dt_ns * 1e-9
        values = {'steps': self.k, 'sim_time_s': t,
                  'real_time_factor': t / wall if wall > 0 else 0.0,
                  'command_stamp_s': self.latest_ns * 1e-9 if self.latest_ns is not None
                  else float('nan'),
                  'lockstep_resends': self.resends,
                  'saturated_fraction': self.n_sat / max(self.plant.steps, 1),
                  'lockstep': self.lockstep}
        level = D.OK if self.state != 'WAITING' else D.WARN
        return Report(level, self.state, values)

    def shutdown(self):
        """Nothing runs outside the node's executor."""

    # ----- stepping --------------------------------------------------------------------------
    def _run_standing(self):
        """Lockstep: advance through every step a held command stands for."""
        while self.state != 'FINISHED':
            cmd = standing(self.held, self.k * self.dt_ns)
            if cmd is None or self._holding():
                return      # step 0 is answered: the resend timer starts once the audience is in
            self._advance(cmd)
            if self.state != 'FINISHED':
                self._publish_step()

    def _step_wrench(self, command, duration_s):
        return self.plant.step(command.thrust, command.torque, duration_s)

    def _stamp_ns(self):
        if self.publish_clock:
            return self.k * self.dt_ns
        return self.node.get_clock().now().nanoseconds

    def _holding(self):
        """Lockstep step 0 waits for ``lockstep_wait_subscribers`` on ground truth, and then for
        AUDIENCE_SETTLE_S more: the writer sees a reader before the reader has matched it."""
        if self.k != 0 or self.wait_subscribers == 0:
            return False
        if self.truth_audience.count < self.wait_subscribers:
            self.audience_since = None
            return True
        if self.audience_since is None:
            self.audience_since = time.monotonic()
        return time.monotonic() - self.audience_since < AUDIENCE_SETTLE_S

    def _on_timer(self):
        # real time: integrate the wall time since the last tick (whole control periods, at most
        # MAX_CATCH_UP), so physics keeps pace with the controllers' clocks under CPU load
        if self.state == 'FINISHED':
            return
        now = time.monotonic_ns()
        n = 1 if self.last_tick_ns is None else \
            min(max(int(round((now - self.last_tick_ns) / self.dt_ns)), 1), MAX_CATCH_UP)
        self.last_tick_ns = (now if self.last_tick_ns is None else self.last_tick_ns) + \
            n * self.dt_ns if n < MAX_CATCH_UP else now
        if self.latest is not None:
            self._advance(self.latest, n)
        if self.state != 'FINISHED':
            if self.latest is None:
                self.k += n          # held on the ground: time runs, the vehicle does not move
            self._publish_step()

    def _advance(self, command, n=1):
        sat = self.stepper(command, n * self.dt_ns * 1e-9)
        self.n_sat += int(bool(sat))
        self.k += n
        self.state = 'RUNNING'
        self.progress_wall = time.monotonic()
        if self.n_total and self.k >= self.n_total:
            self.state = 'FINISHED'
            self.node.get_logger().info(
                f'finished: {self.k} steps, sim time {self.k * self.dt_ns * 1e-9:.3f} s, '
                f'wall {time.monotonic() - self.wall0:.2f} s')
            self.node.publish_diagnostics()
            if self.exit_on_finish:
                raise SystemExit(0)

    def _publish_step(self):
        if not C.finite(self.plant.x):
            self.node.get_logger().error('plant state is not finite: stopping',
                                         throttle_duration_sec=2.0)
            self.state = 'FINISHED'
            return
        self.step_ns = self._stamp_ns()
        self._send()

    def _send(self, resend=False):
        # the controllers' input first: it starts the next step; the rest is built after it
        # (ground truth only for a subscriber; a re-send is always of the current, unchanged step)
        ns = self.step_ns
        self.port.publish_odometry(self.plant.measure_array(), ns)
        clock_ns = None if self.clock_pub is None else self._clock_stamp(ns, resend)
        if clock_ns is not None:
            self.clock_pub.publish(cdr.encode_clock(clock_ns))
        if self.truth_audience.count:
            self.truth_pub.publish(self.truth_writer(self.plant.x, ns))

    def _clock_stamp(self, ns, resend):
        """The /clock stamp that goes out with step ``ns``, or None: every step, else the first
        one on or after each ``clock_rate_hz`` period; a re-sent step repeats the last tick (the
        trajectory answers a repeated tick by re-sending its references)."""
        if not self.clock_period_ns:
            return ns
        if self.clock_due_ns is None or ns >= self.clock_due_ns or ns < self.clock_tick_ns:
            self.clock_tick_ns = ns     # the first step, a due one, or time went back
            self.clock_due_ns = ns - ns % self.clock_period_ns + self.clock_period_ns
            return ns
        return self.clock_tick_ns if resend else None

    def _check_resend(self):
        if self.k == 0 and self.state == 'WAITING' and standing(self.held, 0) is not None and \
                not self._holding():
            self._send(resend=True)  # step 0 once more, for the subscriber that just matched
            self._run_standing()
            return
        if self.state != 'FINISHED' and self.step_ns is not None and \
                time.monotonic() - self.progress_wall > self.resend_s:
            self.resends += 1
            self.progress_wall = time.monotonic()
            self._send(resend=True)


def _array(node, name, default, text):
    """A read-only 3-vector parameter (finite numbers, ConfigError otherwise)."""
    node.declare_parameter(name, [float(v) for v in default],
                           descriptor(text + ', 3 values', read_only=True, dynamic_typing=True))
    value = as_python(node.get_parameter(name).value)
    if np.shape(value) != (3,) or not np.all(np.isfinite(value)):
        msg = f'{name}: expected 3 finite numbers, got {value!r}'
        raise ConfigError(msg)
    return value


def _disturbance(node, default):
    """The ``disturbance.*`` parameters (read-only) as a core Disturbance."""
    values = {'t_start': declare(node, 'disturbance.t_start', float(default.t_start),
                                 'force/torque disturbances act from this time [s]',
                                 0.0, 1e7, read_only=True),
              'seed': declare(node, 'disturbance.seed', int(default.seed),
                              'turbulence seed', 0, 2 ** 31 - 1, read_only=True)}
    for name, (_, _, text) in VECTOR_FIELDS.items():
        value = [float(v) for v in getattr(default, name)]
        node.declare_parameter(f'disturbance.{name}', value,
                               descriptor(f'{text}, 3 values', read_only=True,
                                          dynamic_typing=True))
        values[name] = as_python(node.get_parameter(f'disturbance.{name}').value)
    gs = declare(node, 'disturbance.gust_speed', float(default.gust_speed or 0.0),
                 'turbulence convection speed [m/s], 0 = max(|wind_mean|, 1 m/s)', 0.0, 200.0,
                 read_only=True)
    values['gust_speed'] = gs if gs > 0.0 else None
    values['gust_events'] = default.gust_events
    try:
        return Disturbance(**values)
    except ConfigError as exc:
        msg = f'disturbance.*: {exc}'
        raise ConfigError(msg) from None
