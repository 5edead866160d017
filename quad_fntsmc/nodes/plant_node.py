"""plant node: the vehicle. Wrench commands in; odometry, ground truth and /clock out.

The backend is chosen by the ``backend`` parameter (``sim_backend.BACKENDS``; ``mavlink`` is
refused until the MAVLink issue lands). Real time: a wall timer at ``control_rate_hz`` applies the
latest ``wrench_cmd`` for one control period; the vehicle is held at its initial state until the
first command arrives. Lockstep: step k is published, the plant waits for ``wrench_cmd`` stamped
t_k, integrates one control period and publishes step k + 1 (docs/interfaces.md, lockstep).
"""

import time

from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from quad_fntsmc.nodes import cdr, conversions as C, diagnostics as D, qos
from quad_fntsmc.nodes.common import (DIAGNOSTICS_PERIOD_S, audience_publisher, declare_common,
                                      run, wall_timer)
from quad_fntsmc.nodes.params import declare, warn_unknown_overrides
from quad_fntsmc.nodes.sim_backend import BACKENDS, make_backend
from quad_fntsmc.errors import ConfigError


AUDIENCE_SETTLE_S = 0.2
"""Lockstep: step 0 is held this long after the awaited subscribers have matched."""
MAX_CATCH_UP = 10
"""Real time: at most this many control periods are integrated in one late timer tick."""


class PlantNode(Node):
    """Simulated (or, later, bridged) vehicle."""

    def __init__(self, **node_kwargs):
        super().__init__('plant', **node_kwargs)
        self.lockstep, scenario = declare_common(self)
        backend = declare(self, 'backend', 'sim', f'vehicle backend, one of {sorted(BACKENDS)}',
                          read_only=True)
        sc = scenario
        self.control_rate_hz = declare(self, 'control_rate_hz',
                                       sc.control_rate_hz if sc else 500.0,
                                       'step / odometry rate [Hz]', 1.0, 5000.0, read_only=True)
        physics = declare(self, 'physics_rate_hz', sc.physics_rate_hz if sc else 1000.0,
                          'physics (RK4) rate [Hz], a whole multiple of control_rate_hz',
                          1.0, 100000.0, read_only=True)
        ratio = physics / self.control_rate_hz
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            msg = f'physics_rate_hz / control_rate_hz = {ratio:g} must be a whole number >= 1'
            raise ConfigError(msg)
        self.publish_clock = declare(self, 'publish_clock', True, 'publish /clock (one plant per '
                                     'graph; required in lockstep)', read_only=True)
        clock_rate = declare(self, 'clock_rate_hz', 0.0, '/clock rate [Hz of sim time]: '
                             'published at the first step on or after each 1/clock_rate_hz '
                             '(as gazebo_ros publish_rate); 0 = every step', 0.0, 5000.0,
                             read_only=True)
        self.duration_s = declare(self, 'duration_s', float(sc.duration) if sc else 0.0,
                                  'stop after this sim time [s] (0 = run forever)', 0.0, 1e7,
                                  read_only=True)
        self.exit_on_finish = declare(self, 'exit_on_finish', False,
                                      'exit (code 0) when duration_s is reached', read_only=True)
        self.resend_s = declare(self, 'lockstep_resend_s', 0.5, 'lockstep: re-publish the step '
                                'when no wrench_cmd came within this wall time [s]', 0.01, 60.0)
        self.wait_subscribers = declare(
            self, 'lockstep_wait_subscribers', 0, 'lockstep: hold step 0 until ground_truth/odom '
            'has this many subscribers (a monitor or recorder that must see every step)', 0, 100,
            read_only=True)
        if self.lockstep and not self.publish_clock:
            msg = 'lockstep: true needs publish_clock: true (the plant drives /clock)'
            raise ConfigError(msg)
        self.backend = make_backend(backend, self, scenario, physics)
        warn_unknown_overrides(self)
        self.dt_ns = int(round(1e9 / self.control_rate_hz))
        self.clock_period_ns = int(round(1e9 / clock_rate)) if clock_rate > 0 else 0
        self.clock_due_ns = self.clock_tick_ns = None
        self.n_total = int(round(self.duration_s * self.control_rate_hz)) if self.duration_s else 0
        self.k = 0
        self.state = 'WAITING'
        self.wrench = None
        self.wrench_ns = None
        self.dropped = self.malformed = self.resends = self.n_sat = 0
        self.audience_since = None
        pose_var, twist_var = self.backend.noise_variances()
        self.odom_writer = C.OdometryWriter(C.diagonal_covariance(pose_var),
                                            C.diagonal_covariance(twist_var))
        self.truth_writer = C.OdometryWriter()
        self.wall0 = time.monotonic()
        self.progress_wall = time.monotonic()
        self.step_msgs = None
        self.last_tick_ns = None
        self.clock_pub = self.create_publisher(Clock, '/clock', qos.clock_publisher()) \
            if self.publish_clock else None
        self.odom_pub = self.create_publisher(Odometry, 'odom', qos.stream_publisher())
        self.truth_pub, self.truth_audience = audience_publisher(
            self, Odometry, 'ground_truth/odom', qos.stream_publisher())
        self.diag_pub = D.publisher(self)
        self.create_subscription(WrenchStamped, 'wrench_cmd', self._on_wrench,
                                 qos.stream_subscriber(self.lockstep), raw=True)
        if self.lockstep:
            wall_timer(self, min(self.resend_s, 0.1), self._check_resend)
            self._publish_step()
        else:
            wall_timer(self, 1.0 / self.control_rate_hz, self._on_timer)
        wall_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)

    # ----- time ------------------------------------------------------------------------------
    def _stamp_ns(self):
        if self.publish_clock:
            return self.k * self.dt_ns
        return self.get_clock().now().nanoseconds

    # ----- stepping --------------------------------------------------------------------------
    def _on_wrench(self, buf):
        try:
            stamp, w = C.wrench_from_cdr(buf)
        except cdr.CdrError:
            self.malformed += 1
            return
        if w is None:
            self.dropped += 1
            return
        self.wrench, self.wrench_ns = w, stamp
        if self.lockstep and self.state != 'FINISHED' and self.wrench_ns == self.k * self.dt_ns:
            if self._holding():
                return      # step 0 is answered; the resend timer starts once the audience is in
            self._advance()
            if self.state != 'FINISHED':
                self._publish_step()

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
        if self.wrench is not None:
            self._advance(n)
        if self.state != 'FINISHED':
            if self.wrench is None:
                self.k += n          # held on the ground: time runs, the vehicle does not move
            self._publish_step()

    def _advance(self, n=1):
        thrust, torque = self.wrench
        self.backend.step(thrust, torque, n * self.dt_ns * 1e-9)
        self.n_sat += int(bool(self.backend.saturated))
        self.k += n
        self.state = 'RUNNING'
        self.progress_wall = time.monotonic()
        if self.n_total and self.k >= self.n_total:
            self.state = 'FINISHED'
            self.get_logger().info(f'finished: {self.k} steps, sim time {self.k * self.dt_ns * 1e-9:.3f} s,'
                                   f' wall {time.monotonic() - self.wall0:.2f} s')
            self._publish_diagnostics()
            if self.exit_on_finish:
                raise SystemExit(0)

    def _publish_step(self):
        ns = self._stamp_ns()
        odom = self.odom_writer(self.backend.measure_array(), ns)
        if odom is None or not C.finite(self.backend.truth_array()):
            self.get_logger().error('plant state is not finite: stopping', throttle_duration_sec=2.0)
            self.state = 'FINISHED'
            return
        self.step_msgs = (ns, odom)
        self._send()

    def _send(self, resend=False):
        # the controllers' input first: it starts the next step; the rest is built after it
        # (ground truth only for a subscriber; a re-send is always of the current, unchanged step)
        ns, odom = self.step_msgs
        self.odom_pub.publish(odom)
        clock_ns = None if self.clock_pub is None else self._clock_stamp(ns, resend)
        if clock_ns is not None:
            self.clock_pub.publish(cdr.encode_clock(clock_ns))
        if self.truth_audience.count:
            self.truth_pub.publish(self.truth_writer(self.backend.truth_array(), ns))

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
        if self.k == 0 and self.wrench_ns == 0 and self.state == 'WAITING' and \
                not self._holding():
            self._send(resend=True)  # step 0 once more, for the subscriber that just matched
            self._advance()
            if self.state != 'FINISHED':
                self._publish_step()
            return
        if self.state != 'FINISHED' and self.step_msgs is not None and \
                time.monotonic() - self.progress_wall > self.resend_s:
            self.resends += 1
            self.progress_wall = time.monotonic()
            self._send(resend=True)

    def _publish_diagnostics(self):
        wall = time.monotonic() - self.wall0
        t = self.k * self.dt_ns * 1e-9
        level = D.OK if self.state != 'WAITING' else D.WARN
        values = {'state': self.state, 'backend': self.backend.name, 'steps': self.k,
                  'sim_time_s': t, 'real_time_factor': t / wall if wall > 0 else 0.0,
                  'wrench_stamp_s': self.wrench_ns * 1e-9 if self.wrench_ns is not None
                  else float('nan'), 'dropped_nonfinite': self.dropped,
                  'dropped_malformed': self.malformed,
                  'lockstep_resends': self.resends,
                  'saturated_fraction': self.n_sat / max(self.backend.steps, 1),
                  'lockstep': self.lockstep}
        self.diag_pub.publish(D.diagnostic_array(self, level, self.state, values))


def main(args=None):
    """Entry point ``ros2 run quad_fntsmc plant``."""
    raise SystemExit(run(PlantNode, args))


if __name__ == '__main__':
    main()
