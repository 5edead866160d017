"""trajectory node: publishes the reference (docs/interfaces.md, ``reference``).

The trajectory is ``kind`` with the parameters ``<kind>.<name>`` (the keyword arguments of
``core.trajectory.make_trajectory``). Changing them at run time is validated first and rebuilt
atomically: a minimum-jerk transfer from the current reference state to the new trajectory's
start, then the new trajectory. ``goal_pose`` starts a minimum-jerk transfer to the pose,
``waypoints`` a minimum-snap trajectory through the path, both from the current reference state.
Trajectory time starts at the first published sample (in lockstep: the first ``/clock``, t = 0).
With ``start_on_request`` nothing is published until ``~/start`` (std_srvs/Trigger) is called;
with ``anchor: odom`` the trajectory is then flown relative to where the vehicle is (its first
sample moved onto the vehicle's position and yaw), as over an autopilot after its take-off.
The path ahead is published as ``~/path`` (nav_msgs/Path, latched) whenever the source changes.
"""

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_fntsmc.core import layout as L
from quad_fntsmc.core.trajectory import MinJerkTransfer, Waypoints, make_trajectory
from quad_fntsmc.core.types import Reference
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.nodes import cdr, conversions as C, diagnostics as D, qos
from quad_fntsmc.nodes.common import DIAGNOSTICS_PERIOD_S, declare_common, run, wall_timer
from quad_fntsmc.nodes.failsafe import RateMeter
from quad_fntsmc.nodes.params import as_python, declare, descriptor

KIND_PARAMS = {
    'hover': {'position': [0.0, 0.0, 1.0], 'yaw': 0.0},
    'step': {'p_from': [0.0, 0.0, 1.0], 'p_to': [1.0, 0.0, 1.0], 't_step': 1.0, 'smoothing': 0.0,
             'yaw': 0.0},
    'circle': {'center': [0.0, 0.0, 1.0], 'radius': 1.0, 'omega': 0.5, 'phase': 0.0,
               'yaw_mode': 'fixed', 'yaw': 0.0, 'ramp': 0.0},
    'helix': {'center': [0.0, 0.0], 'z0': 1.0, 'radius': 1.0, 'omega': 0.5, 'climb_rate': 0.1,
              'phase': 0.0, 'yaw_mode': 'fixed', 'yaw': 0.0, 'ramp': 0.0},
    'figure8': {'center': [0.0, 0.0, 1.0], 'amp_x': 1.0, 'amp_y': 0.5, 'amp_z': 0.0,
                'omega': 0.5, 'yaw_mode': 'fixed', 'yaw': 0.0, 'ramp': 0.0},
    'waypoints': {'waypoints': [0.0, 0.0, 1.0, 1.0, 0.0, 1.0], 'durations': None, 'speed': 1.0,
                  'min_segment_time': 0.5, 'yaws': None, 'yaw': 0.0},
}
"""Configurable kinds and their parameters (defaults as in core.trajectory; None = empty array;
``waypoints.waypoints`` is flat x0, y0, z0, x1, ... [m])."""
PATH_POINTS = 200
"""Poses of ``~/path``."""
AHEAD_BLOCK = 64
"""Lockstep: samples of the trajectory taken at once, one reference period apart (``_ahead``)."""
WORLD_FRAMES = {C.WORLD_FRAME, 'map'}
"""The frames a ``goal_pose`` or ``waypoints`` may be in (also empty; ``map`` is taken as
``odom``, there is no TF lookup); others are dropped."""


class _Switch:
    """A transfer piece until ``after.t0``, then ``after`` (both core trajectories); ``t`` [s]
    a time or an array of times (``~/path``)."""

    def __init__(self, transfer, after):
        self.transfer, self.after = transfer, after

    @property
    def t0(self):
        return self.transfer.t0

    def sample(self, t):
        if np.ndim(t) == 0:
            return self.transfer.sample(t) if t < self.after.t0 else self.after.sample(t)
        t = np.asarray(t, dtype=float)
        out = np.array(self.after.sample(t), dtype=float)
        before = t < self.after.t0
        if before.any():
            out[before] = self.transfer.sample(t[before])
        return out


class _Anchored:
    """A trajectory moved by ``offset`` [m] and turned in yaw by ``yaw_offset`` [rad] (its
    shape stays in the world frame)."""

    def __init__(self, trajectory, offset, yaw_offset):
        self.trajectory, self.offset, self.yaw_offset = trajectory, offset, yaw_offset

    @property
    def t0(self):
        return self.trajectory.t0

    def sample(self, t):
        r = self.trajectory.sample(t)
        r[..., L.RP] += self.offset
        r[..., L.RYAW] = (r[..., L.RYAW] + self.yaw_offset + math.pi) % (2 * math.pi) - math.pi
        return r


class TrajectoryNode(Node):
    """Reference publisher; trajectory from parameters, goal poses and paths."""

    def __init__(self, **node_kwargs):
        super().__init__('trajectory', **node_kwargs)
        self.lockstep, scenario = declare_common(self)
        self.rate_hz = declare(self, 'rate_hz', scenario.position_rate_hz if scenario else 100.0,
                               'reference rate [Hz], that of the position loop (lockstep: one '
                               'sample per period of sim time from the first /clock tick)', 1.0,
                               2000.0, read_only=True)
        self.period_ns = int(round(1e9 / self.rate_hz))
        self.goal_speed = declare(self, 'goal.max_speed', 1.0, 'peak speed of goal_pose transfers'
                                  ' and parameter-change transfers [m/s]', 0.01, 20.0)
        self.goal_yaw_rate = declare(self, 'goal.max_yaw_rate', 1.0, 'peak yaw rate of transfers'
                                     ' [rad/s]', 0.01, 20.0)
        self.path_speed = declare(self, 'path.speed', 1.0, 'mean speed along a waypoints path'
                                  ' [m/s] (time allocation)', 0.01, 20.0)
        self.lookahead = declare(self, 'lockstep_lookahead_steps', 4, 'lockstep: publish the '
                                 'references up to this many /clock tick spacings past each tick '
                                 '(off the critical path of a step; 0 = at the tick, which needs '
                                 '/clock on every step)', 0, 100, read_only=True)
        self.start_on_request = declare(self, 'start_on_request', False, 'publish nothing until '
                                        '~/start is called (real time only)', read_only=True)
        self.anchor = declare(self, 'anchor', 'none', "'odom': at ~/start, move the trajectory "
                              "onto the vehicle's position and yaw (from odom); 'none': as "
                              'given', read_only=True)
        self.path_horizon_s = declare(self, 'path.horizon_s', 20.0, '~/path covers this much of '
                                      'the trajectory ahead [s]', 0.0, 3600.0)
        if self.anchor not in ('none', 'odom'):
            msg = f"anchor: {self.anchor!r} is not one of ['none', 'odom']"
            raise ConfigError(msg)
        if self.lockstep and self.start_on_request:
            msg = 'start_on_request: lockstep starts with the first /clock tick; set it false'
            raise ConfigError(msg)
        self.offset = None               # (position [m], yaw [rad]) of anchor: odom
        self.vehicle = None              # latest odometry (x, y, z, yaw)
        self._pending = None
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self._declare_trajectory(scenario)
        self.trajectory = self._build(self._config())       # validates the params file
        self.source = None
        self._block = None      # lockstep: (source, first ns, samples, period ns), _ahead
        self.t0 = None
        self.t_last_ns = None
        self.tick_ns = None          # lockstep: the last /clock stamp [ns]
        self.spacing_ns = None       # lockstep: the smallest /clock tick spacing seen [ns]
        self.next_ns = None          # lockstep: the stamp of the next reference [ns]
        self.sent = {}               # lockstep: the last references sent {stamp: CDR bytes}
        self.current = None
        self.dropped = 0
        self.rate = RateMeter()
        self.pub = self.create_publisher(MultiDOFJointTrajectory, 'reference',
                                         qos.stream_publisher())
        self.diag_pub = D.publisher(self)
        self.path_pub = self.create_publisher(Path, '~/path', qos.status_publisher())
        self.create_subscription(PoseStamped, 'goal_pose', self._on_goal, qos.command_subscriber())
        if self.start_on_request:
            self.create_service(Trigger, '~/start', self._srv_start)
        if self.anchor == 'odom':
            self.create_subscription(Odometry, 'odom', self._on_odom,
                                     qos.stream_subscriber(False), raw=True)
        self.create_subscription(Path, 'waypoints', self._on_path, qos.command_subscriber())
        if self.lockstep:
            self.create_subscription(Clock, '/clock', self._on_clock, 10, raw=True)
        else:
            self.create_timer(1.0 / self.rate_hz, self._on_timer)
        wall_timer(self, DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)

    # ----- parameters --------------------------------------------------------------------------
    def _declare_trajectory(self, scenario):
        defaults = {k: dict(v) for k, v in KIND_PARAMS.items()}
        kind = 'hover'
        if scenario is not None and scenario.trajectory_kind in defaults:
            kind = scenario.trajectory_kind
            for name, value in scenario.trajectory_params.items():
                if name in defaults[kind]:
                    defaults[kind][name] = np.asarray(value, dtype=float).reshape(-1).tolist() \
                        if not isinstance(value, (int, float, str)) else value
        self.declare_parameter('kind', kind, descriptor(
            f'trajectory kind, one of {sorted(KIND_PARAMS)}; its parameters are <kind>.<name>'))
        for k, params in defaults.items():
            for name, value in params.items():
                text = f'{k} trajectory parameter {name!r} (core.trajectory, SI units, ENU)'
                if value is None:
                    self.declare_parameter(f'{k}.{name}', Parameter.Type.DOUBLE_ARRAY,
                                           descriptor(text))
                elif isinstance(value, str):
                    self.declare_parameter(f'{k}.{name}', value, descriptor(text))
                else:
                    value = [float(v) for v in value] if isinstance(value, list) else float(value)
                    self.declare_parameter(f'{k}.{name}', value,
                                           descriptor(text, dynamic_typing=True))

    def _config(self, overrides=None):
        """(kind, params) from the current parameter values and ``overrides`` {name: value}."""
        overrides = overrides or {}

        def get(name):
            if name in overrides:
                return overrides[name]
            try:
                return self.get_parameter(name).value
            except ParameterUninitializedException:     # an optional array not given (None)
                return None
        kind = get('kind')
        if kind not in KIND_PARAMS:
            msg = f'kind: {kind!r} is not one of {sorted(KIND_PARAMS)}'
            raise ConfigError(msg)
        params = {}
        for name in KIND_PARAMS[kind]:
            value = get(f'{kind}.{name}')
            if value is None:
                continue
            value = as_python(value)
            if name == 'waypoints':
                value = np.asarray(value, dtype=float)
                if value.size % 3:
                    msg = f'{kind}.waypoints: {value.size} values is not a multiple of 3 (x, y, z)'
                    raise ConfigError(msg)
                value = value.reshape(-1, 3)
            params[name] = value
        return kind, params

    @staticmethod
    def _build(config, t0=0.0):
        kind, params = config
        try:
            return make_trajectory(kind, **params, t0=t0)
        except (ConfigError, TypeError, ValueError) as exc:
            msg = f'trajectory {kind}: {exc}'
            raise ConfigError(msg) from None

    def _on_set(self, params):
        mine = {p.name: p.value for p in params if p.name == 'kind' or
                p.name.split('.')[0] in KIND_PARAMS}
        if not mine or not hasattr(self, 'trajectory'):
            return SetParametersResult(successful=True)
        try:
            config = self._config(mine)
            self._build(config)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = config
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        for p in params:
            if p.name in ('goal.max_speed', 'goal.max_yaw_rate', 'path.speed'):
                setattr(self, {'goal.max_speed': 'goal_speed', 'goal.max_yaw_rate':
                               'goal_yaw_rate', 'path.speed': 'path_speed'}[p.name], p.value)
        if self._pending is None:
            return
        config, self._pending = self._pending, None
        if self.current is None:
            self.trajectory = self._build(config)
            return
        t = self.t_last_ns * 1e-9
        start = self._anchored(self._build(config)).sample(0.0)
        transfer = self._transfer(start[L.RP], start[L.RYAW], t)
        self.trajectory = self._anchored(self._build(config, t0=t + transfer.duration))
        self._set_source(_Switch(transfer, self.trajectory))
        self.get_logger().info(f'trajectory changed to {config[0]}, transfer '
                               f'{transfer.duration:.2f} s')

    def _transfer(self, goal, yaw, t):
        return MinJerkTransfer.from_reference(self.current, goal, float(yaw), t0=t,
                                              max_speed=self.goal_speed,
                                              max_yaw_rate=self.goal_yaw_rate)

    # ----- inputs --------------------------------------------------------------------------
    def _on_goal(self, msg):
        p = msg.pose.position
        goal = np.array([p.x, p.y, p.z])
        q = C._arr4(msg.pose.orientation)
        if not C.within(goal, q) or msg.header.frame_id not in ('', *WORLD_FRAMES):
            self.dropped += 1
            why = 'a non-finite or absurd value' if not C.within(goal, q) else \
                f'frame {msg.header.frame_id!r} is not odom/map'
            self.get_logger().warning(f'goal_pose dropped: {why}')
            return
        if self.current is None:
            self.get_logger().warning('goal_pose before the first reference: ignored')
            return
        yaw = C.quaternion_yaw(q) if np.linalg.norm(q) > 1e-9 else self.current[L.RYAW]
        try:
            transfer = self._transfer(goal, yaw, self.t_last_ns * 1e-9)
        except ConfigError as exc:
            # the transfer's own checks (a goal beyond its workspace): before, the ConfigError
            # left the callback and ended the node
            self.dropped += 1
            self.get_logger().warning(f'goal_pose rejected: {exc}')
            return
        self._set_source(transfer)
        self.get_logger().info(f'goal_pose {goal.round(3).tolist()} yaw {yaw:.2f}: transfer '
                               f'{self.source.duration:.2f} s')

    def _on_path(self, msg):
        pts = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z]
                        for s in msg.poses]).reshape(-1, 3)
        quats = np.array([C._arr4(s.pose.orientation) for s in msg.poses]).reshape(-1, 4)
        frames = {msg.header.frame_id, *(s.header.frame_id for s in msg.poses)} - {''}
        if len(pts) == 0 or not C.within(pts, quats) or self.current is None or \
                not frames <= WORLD_FRAMES:
            self.dropped += 1
            self.get_logger().warning(f'waypoints dropped (empty, non-finite, absurd, before '
                                      f'start or frames {sorted(frames)} not odom/map)')
            return
        yaws = [C.quaternion_yaw(q) if np.linalg.norm(q) > 1e-9 else self.current[L.RYAW]
                for q in quats]
        try:
            self._set_source(Waypoints.from_reference(self.current, pts, yaws=yaws,
                                                      t0=self.t_last_ns * 1e-9,
                                                      speed=self.path_speed))
        except ConfigError as exc:
            self.dropped += 1
            self.get_logger().warning(f'waypoints rejected: {exc}')
            return
        self.get_logger().info(f'waypoints: {len(pts)} points, {self.source.duration:.2f} s')

    # ----- output --------------------------------------------------------------------------
    def _on_clock(self, buf):
        try:
            t_ns = cdr.decode_clock(buf)
        except cdr.CdrError:
            self.dropped += 1
            return
        # one reference per period (1/rate_hz) from the first tick, each standing one period,
        # published up to `lookahead` tick spacings past this tick: a step's reference waits
        # at the position controller before its odometry arrives (the plant publishes odometry
        # before /clock, and /clock perhaps not on every step: plant clock_rate_hz). The
        # spacing is the smallest seen (a lost tick does not widen it); before the second tick
        # it is taken as one reference period
        prev, self.tick_ns = self.tick_ns, t_ns
        if prev is not None and 0 < t_ns - prev <= 10 ** 9:
            self.spacing_ns = min(self.spacing_ns or t_ns - prev, t_ns - prev)
        span = self.lookahead * (self.spacing_ns or self.period_ns)
        if prev is not None and t_ns <= prev:
            # a repeated tick: the plant re-sends a step nobody answered. The references from
            # the one that stands at it on go out once more (one of them may have been lost),
            # and one span more of them (the stalled step may lie past the last one)
            stood = [k for k in self.sent if k <= t_ns]
            if stood:
                for k in sorted(k for k in self.sent if k >= max(stood)):
                    self.pub.publish(self.sent[k])
                self._publish_until(self.next_ns - self.period_ns + max(span, self.period_ns))
                return
        if self.next_ns is None or (prev is not None and t_ns <= prev) or \
                t_ns > self.next_ns + span:
            self.next_ns = t_ns   # the first tick, a jump or a restart: the grid starts here
            self.sent.clear()
        self._publish_until(t_ns + span)
        stood = max((k for k in self.sent if k <= t_ns), default=t_ns)
        for k in [k for k in self.sent if k < stood]:
            del self.sent[k]      # kept: the one that stands at this tick and the ones ahead

    def _publish_until(self, horizon_ns):
        """Lockstep: publish the references due up to ``horizon_ns``, each standing a period."""
        while self.next_ns <= horizon_ns:
            msg = self._publish(self.next_ns, self.period_ns, self._ahead(self.next_ns))
            if msg is not None:
                self.sent[self.next_ns] = msg
            self.next_ns += self.period_ns

    def _on_timer(self):
        if not self.start_on_request or self.offset is not None:
            self._publish(self.get_clock().now().nanoseconds, self.period_ns)

    # ----- start on request, anchor, path ----------------------------------------------------
    def _on_odom(self, buf):
        try:
            _stamp, state = C.state_from_odometry_cdr(buf)
        except cdr.CdrError:
            self.dropped += 1
            return
        if state is None:
            self.dropped += 1
            return
        self.vehicle = (*state.position, C.quaternion_yaw(state.quaternion))

    def _srv_start(self, _request, response):
        if self.offset is not None:
            response.success, response.message = False, 'already started'
            return response
        if self.anchor == 'odom' and self.vehicle is None:
            response.success, response.message = False, 'no odometry yet to anchor the ' \
                                                        'trajectory at'
            return response
        start = self._build(self._config()).sample(0.0)
        if self.anchor == 'odom':
            x, y, z, yaw = self.vehicle
            self.offset = (np.array([x, y, z]) - start[L.RP], yaw - start[L.RYAW])
        else:
            self.offset = (np.zeros(3), 0.0)
        where = np.round(start[L.RP] + self.offset[0], 3).tolist()
        self.get_logger().info(f'trajectory {self.get_parameter("kind").value} started at {where}')
        response.success, response.message = True, f'started at {where}'
        return response

    def _anchored(self, trajectory):
        if self.offset is None or not np.any(self.offset[0]) and not self.offset[1]:
            return trajectory
        return _Anchored(trajectory, *self.offset)

    def _set_source(self, source):
        self.source = source
        if not self.path_horizon_s:
            return      # latched: sent whether or not anyone listens yet
        t0 = self.t_last_ns * 1e-9 if self.t_last_ns is not None else source.t0
        t = t0 + np.linspace(0.0, self.path_horizon_s, PATH_POINTS)
        r = np.atleast_2d(source.sample(t))
        self.path_pub.publish(C.path_msg(r[:, L.RP], r[:, L.RYAW], t, C.WORLD_FRAME))

    def _ahead(self, t_ns):
        """Lockstep: the source's sample at ``t_ns`` from a block of :data:`AHEAD_BLOCK`
        samples one period apart, sampled at once (one vectorised call costs about what one
        sample does); a new block from ``t_ns`` when it is not on the block's grid or the
        source changed. None before the first source."""
        if self.source is None:
            return None
        block = self._block
        if block is not None and block[0] is self.source and block[3] == self.period_ns:
            k, off = divmod(t_ns - block[1], self.period_ns)
            if off == 0 and 0 <= k < len(block[2]):
                return block[2][k]
        t = (t_ns + self.period_ns * np.arange(AHEAD_BLOCK, dtype=np.int64)) * 1e-9
        self._block = (self.source, t_ns, self.source.sample(t), self.period_ns)
        return self._block[2][0]

    def _publish(self, t_ns, hold_ns, sample=None):
        """Publish the sample at ``t_ns`` (``sample``: the source's, already taken) standing
        ``hold_ns``; returns the CDR bytes (None: not finite, dropped)."""
        t = t_ns * 1e-9
        if self.source is None:
            self.t0 = t
            self.trajectory = self._anchored(self._build(self._config(), t0=t))
            self._set_source(self.trajectory)
            sample = None
        if t_ns == self.t_last_ns:
            r = self.current
        else:
            r = self.source.sample(t) if sample is None else sample
        if not C.finite(r):
            self.dropped += 1
            return None
        self.current, self.t_last_ns = r, t_ns
        self.rate.tick(t)
        msg = C.reference_cdr(Reference.from_array(r), t_ns, hold_ns)
        self.pub.publish(msg)
        return msg

    def _publish_diagnostics(self):
        # lockstep: time is the plant's /clock ticks, whether or not use_sim_time is set
        t = (self.tick_ns if self.lockstep and self.tick_ns is not None else
             self.get_clock().now().nanoseconds) * 1e-9
        values = {'kind': self.get_parameter('kind').value, 'loop_rate_hz': self.rate.read(t),
                  'updates': self.rate.total, 'dropped_nonfinite': self.dropped,
                  'trajectory_time_s': (t - self.t0) if self.t0 is not None else math.nan,
                  'source': type(self.source).__name__}
        self.diag_pub.publish(D.diagnostic_array(self, D.OK, 'NOMINAL', values))


def main(args=None):
    """Entry point ``ros2 run quad_fntsmc trajectory``."""
    raise SystemExit(run(TrajectoryNode, args))


if __name__ == '__main__':
    main()
