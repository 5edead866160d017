"""The MAVLink bridge: one autopilot (PX4 or ArduPilot) as the plant of the node graph.

No ROS here: the ``mavlink`` plant backend (``nodes/backends/mavlink.py``) wraps a
:class:`Bridge` and gives it a :class:`BridgeSink` for what goes back into the graph.

In: LOCAL_POSITION_NED + ATTITUDE_QUATERNION (or ODOMETRY, where the autopilot sends it) become
one odometry sample per new position sample (de-duplicated by ``time_boot_ms``), in ENU/FLU,
stamped by mapping the autopilot's boot time onto the sink's clock (:class:`BootClock`);
HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, EKF_STATUS_REPORT and GPS_RAW_INT become the vehicle
status (armed, mode, landed, estimator and position validity); STATUSTEXT goes to the log.

Out: SET_ATTITUDE_TARGET in NED/FRD (type_mask 0: attitude + body-rate feed-forward + thrust, or
ATTITUDE_IGNORE for the ``rates`` level), one per setpoint of the graph, only while tracking;
thrust [N] normalised through the autopilot's hover throttle (:meth:`Flavour.normalised_thrust`);
the commanded tilt clipped to the autopilot's own limit. Our HEARTBEAT at 1 Hz (the link).

Failsafes (:meth:`Bridge.check`, run by a watchdog thread at ``WATCHDOG_HZ``):

- heartbeat older than ``heartbeat_timeout_s`` or position stream older than
  ``stream_timeout_s``: LINK_LOST, latched; odometry is no
  longer published (the controllers' odometry watchdogs take over) and nothing is streamed; when
  the link comes back odometry flows again, but streaming only restarts on an explicit
  :meth:`Bridge.track`;
- our setpoint older than ``setpoint_timeout_s`` while the autopilot's samples still arrive, or
  not executable, while tracking: streaming stops and the autopilot is commanded into its own
  hold (or land) mode; old setpoints are never re-sent;
- any mode but the offboard mode while tracking (once the switch to it is confirmed: an RC
  takeover, the autopilot's own failsafe): streaming stops, the change is respected, never
  fought.

Flight logic (blocking, with timeouts, each returning an :class:`Outcome` with the autopilot's
reason on refusal): :meth:`wait_ready`, :meth:`arm`, :meth:`disarm`, :meth:`takeoff`,
:meth:`track`, :meth:`hold`, :meth:`land`, :meth:`wait_disarmed`.
"""

import collections
import math
import statistics
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Mapping, Optional, Protocol

import numpy as np

from quad_fntsmc.errors import ConfigError, LinkError
from quad_fntsmc.mavlink import frames
from quad_fntsmc.mavlink.flavours import ARDUPILOT, Flavour, flavour_of
from quad_fntsmc.mavlink.link import Link, LinkConfig

WATCHDOG_HZ = 20.0
STATUS_STREAM_HZ = 2.0
ATTITUDE_MAX_AGE_MS = 100
"""An odometry sample pairs a position with an attitude at most this much older [ms]."""
GUID_OPTIONS_THRUST_BIT = 8
"""ArduCopter GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate."""
LATENCY_WINDOW = 250
"""Setpoint latencies kept for the status figures (5 s at the 50 Hz stream)."""
PX4_STREAM_LEAD_S = 1.2
"""PX4: setpoints go out this long before the switch to OFFBOARD (its docs ask for > 1 s of
proof of life)."""

# message ids and enums (common.xml), named here so the bridge reads without pymavlink's module
MSG = {'HEARTBEAT': 0, 'SYS_STATUS': 1, 'GPS_RAW_INT': 24, 'ATTITUDE_QUATERNION': 31,
       'LOCAL_POSITION_NED': 32, 'GLOBAL_POSITION_INT': 33, 'EKF_STATUS_REPORT': 193,
       'HOME_POSITION': 242, 'EXTENDED_SYS_STATE': 245, 'ODOMETRY': 331}
CMD_ARM_DISARM, CMD_DO_SET_MODE, CMD_NAV_TAKEOFF, CMD_NAV_LAND = 400, 176, 22, 21
CMD_REQUEST_MESSAGE = 512
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_MODE_FLAG_SAFETY_ARMED = 128
EKF_POS_HORIZ_ABS, EKF_PRED_POS_HORIZ_ABS, EKF_UNINITIALIZED = 16, 512, 1024
LANDED_STATES = {0: 'UNDEFINED', 1: 'ON_GROUND', 2: 'IN_AIR', 3: 'TAKEOFF', 4: 'LANDING'}
TYPE_MASK_ATTITUDE = 0               # attitude + body rates (feed-forward) + thrust
TYPE_MASK_RATES = 128                # ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD = 1, 12
LEVELS = ('attitude', 'rates')


@dataclass(frozen=True)
class BridgeConfig:
    """Settings of one bridge (the ``mavlink.*`` parameters of the plant node).

    Attributes:
        link: the MAVLink link (URL, ids, signing).
        autopilot: 'auto' (from the heartbeat), 'ardupilot' or 'px4' (checked against it).
        level: 'attitude' or 'rates' (what SET_ATTITUDE_TARGET carries).
        mass_kg, gravity: the nominal vehicle the position loop commands thrust for [kg, m/s^2].
        hover_thrust: hover throttle in (0, 1); 0 = read it from the autopilot.
        tilt_max_rad: tilt limit; 0 = read it from the autopilot.
        connect_timeout_s: open + first heartbeat + parameters.
        stream_rate_hz: LOCAL_POSITION_NED / ATTITUDE_QUATERNION (/ ODOMETRY) rate requested.
        heartbeat_timeout_s: the autopilot's heartbeat (1 Hz) older than this -> LINK_LOST.
        stream_timeout_s: the position stream older than this -> LINK_LOST.
        setpoint_timeout_s: our setpoint older than this while tracking -> failsafe_action.
        failsafe_action: 'hold' or 'land'.
        set_guid_options: ArduPilot: set GUID_OPTIONS bit 3 when it is not set (else refuse).
        takeoff_altitude_m: default take-off height above the take-off point [m].
        command_timeout_s: wait for a COMMAND_ACK this long (per try).
    """

    link: LinkConfig = field(default_factory=LinkConfig)
    autopilot: str = 'auto'
    level: str = 'attitude'
    mass_kg: float = 1.5
    gravity: float = 9.80665
    hover_thrust: float = 0.0
    tilt_max_rad: float = 0.0
    connect_timeout_s: float = 10.0
    stream_rate_hz: float = 50.0
    heartbeat_timeout_s: float = 3.5
    stream_timeout_s: float = 0.5
    setpoint_timeout_s: float = 0.5
    failsafe_action: str = 'hold'
    set_guid_options: bool = False
    takeoff_altitude_m: float = 5.0
    command_timeout_s: float = 1.5

    def validate(self):
        """ConfigError naming the first setting that cannot work."""
        self.link.validate()
        if self.level not in LEVELS:
            msg = f'level: the MAVLink bridge takes {list(LEVELS)}, not {self.level!r}'
            raise ConfigError(msg)
        if self.failsafe_action not in ('hold', 'land'):
            msg = f"failsafe_action: {self.failsafe_action!r} is not one of ['hold', 'land']"
            raise ConfigError(msg)
        if not 0.0 <= self.hover_thrust < 1.0:
            msg = (f'hover_thrust: {self.hover_thrust:g} is outside (0, 1) (0 = read it from '
                   'the autopilot)')
            raise ConfigError(msg)
        for name in ('mass_kg', 'gravity', 'connect_timeout_s', 'stream_rate_hz',
                     'heartbeat_timeout_s', 'stream_timeout_s', 'setpoint_timeout_s',
                     'command_timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                msg = f'{name}: {value!r} must be a positive number'
                raise ConfigError(msg)
        return self


@dataclass(frozen=True)
class Outcome:
    """The result of one flight-logic step: ``ok`` and a message (the autopilot's reason)."""

    ok: bool
    message: str


class BridgeSink(Protocol):
    """Where the bridge puts what it learns (the plant node, or a test)."""

    def odometry(self, x, stamp_ns: int) -> None:
        """State array x (13,): P, V world ENU, Q (x, y, z, w) FLU->ENU, W body FLU."""

    def status(self, values: Mapping) -> None:
        """The vehicle status changed (or its periodic refresh)."""

    def log(self, level: str, text: str) -> None:
        """A line for the log: level 'debug' | 'info' | 'warn' | 'error'."""


class BootClock:
    """Map the autopilot's ``time_boot_ms`` onto a local clock [ns], monotonically.

    The target offset is the smallest (receive time - boot time) seen, the floor of the
    transport delay, allowed to creep up by ``DRIFT`` per unit of boot time (clock drift; no
    faster, so that a receiver that lags for a while under load does not drag the map with it).
    The offset in use moves toward it by at most ``SLEW`` per unit of boot time, so consecutive
    stamps keep the autopilot's own spacing to within 1 % and do not go back: a controller that
    takes its dt from the stamps never sees a jump.

    A sample received more than ``JUMP_NS`` late is a late reception (a stalled receiver, a
    loaded machine): it changes nothing, as the floor ignores it. Only when every sample stays
    that late for ``LATE_RESTART_MS`` of boot time and of local time has the boot clock lost
    time (a paused autopilot; a backlog read in one burst spans boot time only), and the map
    restarts at the floor of those samples: the stamps step forward. A sample that arrives more
    than ``JUMP_NS`` early, or a boot time that goes back (a reboot, a SITL speed change),
    restarts the map at once: the stamps step back.
    """

    DRIFT = 1e-4
    SLEW = 0.01
    JUMP_NS = 250_000_000
    LATE_RESTART_MS = 1000

    def __init__(self):
        self.offset_ns = self.target_ns = None
        self._last_boot_ms = None
        self._late = None      # the first late sample's boot ms and local ns, the late floor

    def stamp(self, boot_ms: int, received_ns: int) -> int:
        """Local time [ns] of boot time ``boot_ms``, updating the map with this reception."""
        sample = received_ns - boot_ms * 1_000_000
        last = self._last_boot_ms
        restart = None
        if self.offset_ns is None or boot_ms < last or sample < self.offset_ns - self.JUMP_NS:
            restart = sample
        elif sample > self.offset_ns + self.JUMP_NS:
            since_ms, since_ns, floor = self._late or (boot_ms, received_ns, sample)
            self._late = since_ms, since_ns, min(floor, sample)
            # as long in both clocks: a backlog read in one burst spans boot time, not local
            if min(boot_ms - since_ms, (received_ns - since_ns) // 1_000_000) >= \
                    self.LATE_RESTART_MS:
                restart = self._late[2]
        else:
            self._late = None
        if restart is not None:
            self.offset_ns = self.target_ns = restart
            self._late = None
        else:
            elapsed_ns = (boot_ms - last) * 1_000_000
            self.target_ns = min(self.target_ns + self.DRIFT * elapsed_ns, sample)
            limit = self.SLEW * elapsed_ns
            self.offset_ns += min(max(self.target_ns - self.offset_ns, -limit), limit)
        self._last_boot_ms = boot_ms
        return int(boot_ms * 1_000_000 + self.offset_ns)


@dataclass
class VehicleState:
    """What the bridge knows of the vehicle (guarded by the bridge lock)."""

    armed: bool = False
    mode: str = ''
    system_status: int = 0
    landed: str = 'UNDEFINED'
    prearm_ok: bool = False
    ekf_ok: Optional[bool] = None          # ArduPilot EKF_STATUS_REPORT; None: not reported
    gps_fix: Optional[int] = None
    position_valid: bool = False
    heartbeat_wall: Optional[float] = None
    position_wall: Optional[float] = None
    position_boot_ms: Optional[int] = None
    attitude: Optional[tuple] = None       # (boot ms, q ENU/FLU (x, y, z, w), rates FLU)
    position: Optional[np.ndarray] = None  # latest P, V ENU (6,)
    home_amsl_m: Optional[float] = None


class Bridge:
    """One autopilot behind a MAVLink link (see the module docstring)."""

    def __init__(self, config: BridgeConfig, sink: BridgeSink,
                 now_ns: Callable[[], int] = time.time_ns):
        self.config = config.validate()
        self.sink = sink
        self.now_ns = now_ns
        self.link = Link(config.link, log=lambda text: sink.log('warn', text))
        self.flavour: Optional[Flavour] = None
        self.clock = BootClock()
        self.vehicle = VehicleState()
        self.lock = threading.RLock()
        self.state = 'DISCONNECTED'       # -> CONNECTED -> TRACKING -> ... (see status())
        self.reason = ''
        self.tracking = False
        self.link_lost = False
        self.use_odometry_msg = False
        self.hover = config.hover_thrust
        self.tilt_max = config.tilt_max_rad
        self.last_setpoint_wall = None
        self.latency_s = collections.deque(maxlen=LATENCY_WINDOW)
        self.entering = False           # tracking, but the offboard mode is not confirmed yet
        self.stream_since = None        # when the first setpoint of this tracking went out
        self.counts = {'setpoints_in': 0, 'setpoints_sent': 0, 'setpoints_dropped': 0,
                       'tilt_clipped': 0, 'odometry': 0, 'duplicates': 0, 'link_losses': 0}
        self._stop = threading.Event()
        self._watchdog = None
        self._last_status = None

    # ----- connection ------------------------------------------------------------------------
    def connect(self):
        """Open the link, find the autopilot, request streams, read its hover throttle and tilt
        limit (ArduPilot: check GUID_OPTIONS), start the watchdog. LinkError / ConfigError with
        the reason; nothing is left running on failure."""
        cfg = self.config
        deadline = time.monotonic() + cfg.connect_timeout_s
        try:
            self.link.open(timeout_s=cfg.connect_timeout_s)
            heartbeat = self.link.wait_heartbeat(timeout_s=max(deadline - time.monotonic(), 0.1))
            self.flavour = flavour_of(heartbeat.autopilot, cfg.autopilot)
            with self.lock:
                v = self.vehicle
                v.mode, v.armed = self.flavour.mode_name(heartbeat.custom_mode), heartbeat.armed
                v.heartbeat_wall = time.monotonic()
            self.link.start(self._on_message)
            self._request_streams()
            self._read_parameters()
        except Exception:
            self.link.close()
            raise
        with self.lock:
            self.state = 'CONNECTED'
        self.sink.log('info', f'connected to {self.flavour.name} at {cfg.link.url} (system '
                              f'{self.link.target[0]}), hover throttle {self.hover:.3f}, tilt '
                              f'limit {math.degrees(self.tilt_max):.1f} deg')
        self._watchdog = threading.Thread(target=self._watch, name='mavlink-watchdog',
                                          daemon=True)
        self._watchdog.start()

    def close(self):
        """Stop streaming and the threads, close the link (idempotent)."""
        self._stop.set()
        with self.lock:
            self.tracking = False
        if self._watchdog is not None:
            self._watchdog.join(timeout=1.0)
        self.link.close()

    def _request_streams(self):
        rate = self.config.stream_rate_hz
        for name in ('LOCAL_POSITION_NED', 'ATTITUDE_QUATERNION'):
            result = self.link.set_message_interval(MSG[name], rate)
            if not result.accepted:
                msg = f'the autopilot refused the {name} stream at {rate:g} Hz: {_reason(result)}'
                raise LinkError(msg)
        optional = ['SYS_STATUS', 'EXTENDED_SYS_STATE', 'GPS_RAW_INT', 'HOME_POSITION']
        optional += ['EKF_STATUS_REPORT'] if self.flavour is ARDUPILOT else ['ODOMETRY']
        for name in optional:
            hz = rate if name == 'ODOMETRY' else STATUS_STREAM_HZ
            result = self.link.set_message_interval(MSG[name], hz)
            if not result.accepted:
                self.sink.log('debug', f'{name} stream not available: {_reason(result)}')

    def _read_parameters(self):
        fl = self.flavour
        if not self.hover:
            value = self.link.param_read(fl.hover_param)
            if value is None:
                msg = (f'could not read {fl.hover_param} from the autopilot; set '
                       'mavlink.hover_thrust')
                raise LinkError(msg)
            if not 0.0 < value < 1.0:
                msg = f'{fl.hover_param} = {value:g} on the autopilot is outside (0, 1)'
                raise ConfigError(msg)
            self.hover = float(value)
        if not self.tilt_max:
            value = self.link.param_read(fl.tilt_param)
            self.tilt_max = math.radians(35.0) if value is None else float(value) * fl.tilt_scale
        if fl is ARDUPILOT:
            self._check_guid_options()

    def _check_guid_options(self):
        value = self.link.param_read('GUID_OPTIONS')
        if value is None:
            msg = 'could not read GUID_OPTIONS from the autopilot'
            raise LinkError(msg)
        options = int(value)
        if options & GUID_OPTIONS_THRUST_BIT:
            return
        if not self.config.set_guid_options:
            msg = (f'GUID_OPTIONS = {options} on the autopilot: bit 3 (value 8) must be set, or '
                   'GUIDED reads the SET_ATTITUDE_TARGET thrust as a climb rate; set it on the '
                   f'autopilot (param set GUID_OPTIONS {options | GUID_OPTIONS_THRUST_BIT}) or '
                   'let the bridge set it (mavlink.set_guid_options: true)')
            raise ConfigError(msg)
        echoed = self.link.param_set('GUID_OPTIONS', options | GUID_OPTIONS_THRUST_BIT)
        if echoed is None or not int(echoed) & GUID_OPTIONS_THRUST_BIT:
            msg = f'setting GUID_OPTIONS to {options | GUID_OPTIONS_THRUST_BIT} failed ' \
                  f'(the autopilot answered {echoed})'
            raise LinkError(msg)
        self.sink.log('info', f'GUID_OPTIONS {options} -> {int(echoed)} (real thrust)')

    # ----- inbound ---------------------------------------------------------------------------
    def _on_message(self, msg):
        handler = self._HANDLERS.get(msg.get_type())
        if handler is not None:
            handler(self, msg)

    def _on_heartbeat(self, msg):
        with self.lock:
            v = self.vehicle
            mode = self.flavour.mode_name(msg.custom_mode)
            armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            changed = mode != v.mode or armed != v.armed
            previous = v.mode
            v.mode, v.armed, v.system_status = mode, armed, msg.system_status
            v.heartbeat_wall = time.monotonic()
            # every heartbeat, not only a change: once in the offboard mode, any other mode
            # while tracking is someone else's (a pilot's RC, the autopilot's own failsafe)
            if self.tracking and not self.entering and mode != self.flavour.offboard_mode:
                self._stop_tracking(f'mode changed {previous} -> {mode} by the pilot or the '
                                    'autopilot: streaming stopped (not fought)', 'TAKEN_OVER')
        if changed:
            self.sink.log('info', f'autopilot {"armed" if armed else "disarmed"}, mode {mode}')
            self._publish_status()

    def _on_sys_status(self, msg):
        with self.lock:
            self.vehicle.prearm_ok = bool(msg.onboard_control_sensors_health &
                                          MAV_SYS_STATUS_PREARM_CHECK)

    def _on_extended_sys_state(self, msg):
        with self.lock:
            self.vehicle.landed = LANDED_STATES.get(msg.landed_state, 'UNDEFINED')

    def _on_ekf_status(self, msg):
        flags = msg.flags
        with self.lock:
            self.vehicle.ekf_ok = bool(flags & EKF_POS_HORIZ_ABS and flags & EKF_PRED_POS_HORIZ_ABS
                                       and not flags & EKF_UNINITIALIZED)

    def _on_gps_raw(self, msg):
        with self.lock:
            self.vehicle.gps_fix = int(msg.fix_type)

    def _on_home(self, msg):
        with self.lock:
            self.vehicle.home_amsl_m = msg.altitude * 1e-3

    def _on_statustext(self, msg):
        severity = int(msg.severity)
        level = 'error' if severity <= 3 else ('warn' if severity == 4 else 'info')
        text = msg.text if isinstance(msg.text, str) else msg.text.decode('utf-8', 'replace')
        self.sink.log(level, f'autopilot: {text.rstrip(chr(0))}')

    def _on_attitude(self, msg):
        q = frames.quat_ned_frd_to_enu_flu(msg.q1, msg.q2, msg.q3, msg.q4)
        w = frames.frd_to_flu(msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not math.isfinite(sum(q) + sum(w)):
            return
        with self.lock:
            self.vehicle.attitude = (msg.time_boot_ms, q, w)

    def _on_local_position(self, msg):
        p_v = frames.local_position_ned_to_enu(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        self._position_sample(msg.time_boot_ms, p_v, None)

    def _on_odometry(self, msg):
        if msg.frame_id != MAV_FRAME_LOCAL_NED or msg.child_frame_id != MAV_FRAME_BODY_FRD:
            return
        q = frames.quat_ned_frd_to_enu_flu(*msg.q)
        w = frames.frd_to_flu(msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        v_body = frames.frd_to_flu(msg.vx, msg.vy, msg.vz)
        v_world = _rotate(q, v_body)
        p = frames.ned_to_enu(msg.x, msg.y, msg.z)
        self.use_odometry_msg = True
        self._position_sample(msg.time_usec // 1000, (*p, *v_world), (q, w), odometry=True)

    def _position_sample(self, boot_ms, p_v, attitude, odometry=False):
        """One position sample (ODOMETRY carries its attitude; LOCAL_POSITION_NED pairs with the
        latest ATTITUDE_QUATERNION): publish it once, unless the link is lost."""
        if self.use_odometry_msg and not odometry:
            return
        received = self.now_ns()
        with self.lock:
            v = self.vehicle
            if v.position_boot_ms is not None and boot_ms == v.position_boot_ms:
                self.counts['duplicates'] += 1
                return
            v.position_boot_ms, v.position_wall = boot_ms, time.monotonic()
            v.position = np.array(p_v, dtype=float)
            v.position_valid = math.isfinite(float(v.position.sum()))
            if attitude is None:
                if v.attitude is None or abs(boot_ms - v.attitude[0]) > ATTITUDE_MAX_AGE_MS:
                    return
                attitude = v.attitude[1:]
            if self.link_lost or not v.position_valid:
                return
            stamp = self.clock.stamp(boot_ms, received)
            x = np.concatenate((v.position, attitude[0], attitude[1]))
            self.counts['odometry'] += 1
        self.sink.odometry(x, stamp)

    _HANDLERS = {'HEARTBEAT': _on_heartbeat, 'SYS_STATUS': _on_sys_status,
                 'EXTENDED_SYS_STATE': _on_extended_sys_state,
                 'EKF_STATUS_REPORT': _on_ekf_status, 'GPS_RAW_INT': _on_gps_raw,
                 'HOME_POSITION': _on_home, 'STATUSTEXT': _on_statustext,
                 'ATTITUDE_QUATERNION': _on_attitude, 'LOCAL_POSITION_NED': _on_local_position,
                 'ODOMETRY': _on_odometry}

    # ----- outbound --------------------------------------------------------------------------
    def setpoint(self, setpoint, stamp_ns=None):
        """A setpoint of the graph (core AttitudeSetpoint: thrust [N], q_d ENU/FLU (x, y, z, w),
        body rate FLU [rad/s]; for the ``rates`` level the rate is the command), computed for the
        odometry sample stamped ``stamp_ns`` (the sink's clock; None: unknown). Its age here is
        the graph's latency on top of the link's, reported in :meth:`status`. Sent on only while
        tracking; a non-executable one stops the stream (failsafe)."""
        with self.lock:
            self.counts['setpoints_in'] += 1
            self.last_setpoint_wall = time.monotonic()
            if stamp_ns is not None:
                self.latency_s.append((self.now_ns() - stamp_ns) * 1e-9)
            if not self.tracking:
                return
            msg = self._attitude_target(setpoint)
            if msg is None:
                self._failsafe('the setpoint is not executable (non-finite or negative thrust)')
                return
            self.link.send(msg)
            self.counts['setpoints_sent'] += 1
            if self.stream_since is None:
                self.stream_since = time.monotonic()

    def _attitude_target(self, sp):
        """The SET_ATTITUDE_TARGET message of ``sp`` (None if it is not executable)."""
        thrust = float(sp.thrust)
        q = np.asarray(sp.quaternion, dtype=float)
        rate = np.asarray(sp.body_rate, dtype=float)
        if not (math.isfinite(thrust + float(q.sum()) + float(rate.sum())) and thrust >= 0.0):
            return None
        rates_level = self.config.level == 'rates'
        if rates_level:
            att = self.vehicle.attitude
            tilt = frames.tilt_angle(*att[1]) if att is not None else 0.0
            q_ned = (1.0, 0.0, 0.0, 0.0)
        else:
            norm = float(np.linalg.norm(q))
            if norm < 1e-6:
                return None
            q = _clip_tilt(q / norm, self.tilt_max)
            if q is None:
                return None
            if q[4]:
                self.counts['tilt_clipped'] += 1
            q, tilt = q[:4], frames.tilt_angle(*q[:4])
            q_ned = frames.quat_enu_flu_to_ned_frd(*q)
        rate_frd = frames.flu_to_frd(*rate)
        cfg = self.config
        value = self.flavour.normalised_thrust(thrust, cfg.mass_kg * cfg.gravity, self.hover,
                                               tilt)
        boot_ms = self.vehicle.position_boot_ms or 0
        return self.link.mav.set_attitude_target_encode(
            int(boot_ms) & 0xFFFFFFFF, self.link.target[0], self.link.target[1],
            TYPE_MASK_RATES if rates_level else TYPE_MASK_ATTITUDE,
            [float(c) for c in q_ned], *[float(c) for c in rate_frd], float(value))

    # ----- watchdog --------------------------------------------------------------------------
    def _watch(self):
        period = 1.0 / WATCHDOG_HZ
        next_status = time.monotonic()
        while not self._stop.wait(period):
            self.check()
            if time.monotonic() >= next_status:
                next_status += 1.0
                self._publish_status(force=True)

    def check(self, now=None):
        """Apply the link-loss and setpoint watchdogs (see the module docstring)."""
        now = time.monotonic() if now is None else now
        cfg = self.config
        event = None
        with self.lock:
            v = self.vehicle
            hb_age = math.inf if v.heartbeat_wall is None else now - v.heartbeat_wall
            pos_age = math.inf if v.position_wall is None else now - v.position_wall
            hb_lost = hb_age > cfg.heartbeat_timeout_s
            lost = hb_lost or (v.position_wall is not None and pos_age > cfg.stream_timeout_s)
            if lost and not self.link_lost:
                self.link_lost = True
                self.counts['link_losses'] += 1
                what, age, limit = ('heartbeat', hb_age, cfg.heartbeat_timeout_s) if hb_lost \
                    else ('position stream', pos_age, cfg.stream_timeout_s)
                self.reason = f'no {what} for {age:.2f} s (> {limit:g} s)'
                self._stop_tracking(f'link lost: {self.reason}', 'LINK_LOST')
                event = ('error', f'LINK_LOST: {self.reason}; the controllers fail safe, '
                                  'nothing resumes on its own')
            elif not lost and self.link_lost:
                self.link_lost = False
                event = ('warn', f'link back after: {self.reason}; odometry flows again, '
                                 'streaming stays off until track is called')
            elif self.tracking and self.last_setpoint_wall is not None and \
                    now - self.last_setpoint_wall > cfg.setpoint_timeout_s and \
                    pos_age < cfg.setpoint_timeout_s:
                # the autopilot's samples still come, ours do not: the graph's failure (when
                # both stop, our setpoints stopped with the odometry: the link's, above)
                self._failsafe(f'no setpoint for {now - self.last_setpoint_wall:.2f} s '
                               f'(> {cfg.setpoint_timeout_s:g} s)')
        if event is not None:
            self.sink.log(*event)
            self._publish_status()

    def _failsafe(self, why):
        """Stop streaming and hand control to the autopilot's hold or land mode (lock held)."""
        mode = self.flavour.hold_mode if self.config.failsafe_action == 'hold' else \
            self.flavour.land_mode
        self._stop_tracking(f'{why}: streaming stopped, autopilot -> {mode}', 'FAILSAFE')
        threading.Thread(target=self._set_mode_logged, args=(mode,), daemon=True).start()

    def _set_mode_logged(self, mode):
        try:
            outcome = self.set_mode(mode)
        except LinkError as exc:            # the link closed or died meanwhile
            outcome = Outcome(False, f'mode {mode}: {exc}')
        self.sink.log('warn' if outcome.ok else 'error', f'failsafe: {outcome.message}')
        self._publish_status()

    def _stop_tracking(self, why, state):
        """(lock held) Stop forwarding setpoints; remember why."""
        was = self.tracking
        self.tracking = self.entering = False
        self.state, self.reason = state, why
        if was:
            self.sink.log('error' if state != 'HOLDING' else 'info', why)

    # ----- status ----------------------------------------------------------------------------
    def status(self):
        """The vehicle and bridge status as plain values (for ``~/status`` and diagnostics).

        Only copies are taken under the lock: the receive thread waits for it with every sample,
        so nothing slow may run there (numpy's first ``median`` imports ``numpy.ma``: 0.5 s on
        a loaded machine, which once stalled the odometry the moment tracking began)."""
        with self.lock:
            v = self.vehicle
            now = time.monotonic()
            latency = sorted(self.latency_s)
            values = {
                'backend': 'mavlink', 'autopilot': self.flavour.name if self.flavour else '',
                'state': self.state, 'reason': self.reason, 'armed': v.armed,
                'mode': v.mode, 'landed': v.landed, 'ready': self._ready(),
                'prearm_ok': v.prearm_ok,
                'estimator_ok': v.ekf_ok if v.ekf_ok is not None else v.position_valid,
                'position_valid': v.position_valid, 'link_ok': not self.link_lost,
                'tracking': self.tracking, 'level': self.config.level,
                'hover_thrust': self.hover, 'tilt_max_rad': self.tilt_max,
                'heartbeat_age_s': math.inf if v.heartbeat_wall is None
                else now - v.heartbeat_wall,
                'position_age_s': math.inf if v.position_wall is None
                else now - v.position_wall,
                **self.counts, **{f'link_{k}': n for k, n in self.link.counters.items()}}
        # odometry stamp -> its setpoint here [s], over the last LATENCY_WINDOW setpoints
        values['latency_p50_s'] = statistics.median(latency) if latency else math.nan
        values['latency_max_s'] = latency[-1] if latency else math.nan
        return values

    def _publish_status(self, force=False):
        values = self.status()
        key = {k: values[k] for k in ('state', 'armed', 'mode', 'landed', 'ready', 'link_ok',
                                      'tracking', 'estimator_ok')}
        if force or key != self._last_status:
            self._last_status = key
            self.sink.status(values)

    def _ready(self):
        """(lock held) The estimator and pre-arm checks allow arming."""
        v = self.vehicle
        gps_ok = v.gps_fix is None or v.gps_fix >= 3
        ekf_ok = v.ekf_ok if v.ekf_ok is not None else True
        return bool(v.prearm_ok and ekf_ok and gps_ok and v.position_valid)

    # ----- flight logic ----------------------------------------------------------------------
    def _command(self, command, params, what):
        result = self.link.command_long(command, params, timeout_s=self.config.command_timeout_s)
        if result.accepted:
            return Outcome(True, f'{what}: accepted')
        return Outcome(False, f'{what} refused: {_reason(result)}')

    def wait_ready(self, timeout_s):
        """Wait until the autopilot can arm (estimator converged, pre-arm checks passed)."""
        if self._wait(self._ready, timeout_s):
            return Outcome(True, 'ready')
        s = self.status()
        return Outcome(False, f'not ready after {timeout_s:g} s (pre-arm {s["prearm_ok"]}, '
                              f'estimator {s["estimator_ok"]}, position {s["position_valid"]})')

    def set_mode(self, name, timeout_s=3.0):
        """Command mode ``name`` and wait for the heartbeat to show it."""
        try:
            params = self.flavour.set_mode_params(name)
        except ConfigError as exc:
            return Outcome(False, str(exc))
        outcome = self._command(CMD_DO_SET_MODE, params, f'mode {name}')
        if not outcome.ok:
            return outcome
        if self._wait(lambda: self.vehicle.mode == name, timeout_s):
            return Outcome(True, f'mode {name}')
        return Outcome(False, f'mode {name} acknowledged, but the heartbeat still says '
                              f'{self.vehicle.mode} after {timeout_s:g} s')

    def arm(self):
        """Arm (COMMAND_ACK checked; a refusal carries the autopilot's reason)."""
        outcome = self._command(CMD_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0), 'arm')
        if outcome.ok and not self._wait(lambda: self.vehicle.armed, 3.0):
            return Outcome(False, 'arm acknowledged, but the heartbeat does not show armed')
        return outcome

    def disarm(self):
        """Disarm (refused in the air by the autopilot)."""
        return self._command(CMD_ARM_DISARM, (0, 0, 0, 0, 0, 0, 0), 'disarm')

    def takeoff(self, altitude_m=None):
        """Arm if needed and take off with the autopilot's own controller to ``altitude_m`` above
        the take-off point (ArduPilot: in GUIDED, at once after arming, before DISARM_DELAY runs
        out; PX4: NAV_TAKEOFF to the home altitude + ``altitude_m``). Returns once accepted;
        :meth:`wait_altitude` waits for the height."""
        alt = self.config.takeoff_altitude_m if altitude_m is None else float(altitude_m)
        fl = self.flavour
        if fl is ARDUPILOT and self.vehicle.mode != 'GUIDED':
            outcome = self.set_mode('GUIDED')
            if not outcome.ok:
                return outcome
        if not self.vehicle.armed:
            outcome = self.arm()
            if not outcome.ok:
                return outcome
        if fl is ARDUPILOT:
            return self._command(CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, alt), f'take-off to {alt:g} m')
        home = self.vehicle.home_amsl_m
        if home is None:
            self.link.command_long(CMD_REQUEST_MESSAGE, (MSG['HOME_POSITION'], 0, 0, 0, 0, 0, 0))
            self._wait(lambda: self.vehicle.home_amsl_m is not None, 2.0)
            home = self.vehicle.home_amsl_m
        if home is None:
            return Outcome(False, 'take-off: no HOME_POSITION from the autopilot')
        return self._command(CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, home + alt),
                             f'take-off to {alt:g} m')

    def wait_altitude(self, height_m, timeout_s, tolerance=0.9):
        """Wait until the vehicle is ``tolerance`` x ``height_m`` above the origin (ENU z)."""
        ok = self._wait(lambda: self.vehicle.position is not None and
                        self.vehicle.position[2] >= tolerance * height_m, timeout_s)
        z = self.vehicle.position[2] if self.vehicle.position is not None else math.nan
        return Outcome(ok, f'height {z:.2f} m' + ('' if ok else f' after {timeout_s:g} s'))

    def track(self, timeout_s=3.0):
        """Start flying the graph's setpoints: they must be arriving; ArduPilot in GUIDED,
        PX4: stream first, then OFFBOARD."""
        fl = self.flavour
        if self.link_lost:
            return Outcome(False, f'track refused: the link is lost ({self.reason})')
        if not self.vehicle.armed:
            return Outcome(False, 'track refused: the vehicle is not armed')
        if not self._wait(self._setpoints_fresh, timeout_s):
            return Outcome(False, f'track refused: no setpoint from the graph within '
                                  f'{timeout_s:g} s')
        with self.lock:
            # PX4 wants the stream before the switch; ArduPilot ignores it outside GUIDED
            self.tracking = self.entering = fl.stream_before_mode
            self.stream_since = None
            if self.tracking:
                self.state, self.reason = 'TRACKING', f'streaming before {fl.offboard_mode}'
        if fl.stream_before_mode and not self._wait(
                lambda: self.stream_since is not None and
                time.monotonic() - self.stream_since >= PX4_STREAM_LEAD_S,
                PX4_STREAM_LEAD_S + timeout_s):
            with self.lock:
                self._stop_tracking(f'the stream stopped before {fl.offboard_mode} '
                                    f'({self.reason})', 'CONNECTED')
            return Outcome(False, f'track: {self.reason}')
        if self.vehicle.mode != fl.offboard_mode:
            outcome = self.set_mode(fl.offboard_mode)
            if not outcome.ok:
                with self.lock:
                    self._stop_tracking(outcome.message, 'CONNECTED')
                return outcome
        with self.lock:
            if fl.stream_before_mode and not self.tracking:
                return Outcome(False, f'track: the stream stopped before {fl.offboard_mode} '
                                      f'({self.reason})')
            self.tracking, self.entering = True, False
            self.state, self.reason = 'TRACKING', ''
        self._publish_status()
        return Outcome(True, f'tracking in {fl.offboard_mode}')

    def _setpoints_fresh(self):
        t = self.last_setpoint_wall
        return t is not None and time.monotonic() - t < self.config.setpoint_timeout_s

    def hold(self):
        """Stop streaming; the autopilot holds position in its own hold mode."""
        with self.lock:
            self._stop_tracking('hold requested', 'HOLDING')
        return self.set_mode(self.flavour.hold_mode)

    def land(self):
        """Stop streaming; the autopilot lands (and disarms on the ground)."""
        with self.lock:
            self._stop_tracking('land requested', 'LANDING')
        return self.set_mode(self.flavour.land_mode)

    def wait_disarmed(self, timeout_s):
        """Wait until the autopilot has disarmed (after landing)."""
        ok = self._wait(lambda: not self.vehicle.armed, timeout_s)
        return Outcome(ok, 'disarmed' if ok else f'still armed after {timeout_s:g} s')

    def _wait(self, predicate, timeout_s, period=0.05):
        end = time.monotonic() + timeout_s
        while True:
            with self.lock:
                if predicate():
                    return True
            if time.monotonic() >= end or self._stop.is_set():
                return False
            time.sleep(period)


def _rotate(q, v):
    """Vector ``v`` rotated by unit quaternion ``q`` (x, y, z, w)."""
    x, y, z, w = q
    tx, ty, tz = 2.0 * (y * v[2] - z * v[1]), 2.0 * (z * v[0] - x * v[2]), 2.0 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + y * tz - z * ty, v[1] + w * ty + z * tx - x * tz,
            v[2] + w * tz + x * ty - y * tx)


def _clip_tilt(q, tilt_max):
    """``q`` (x, y, z, w) with its tilt limited to ``tilt_max`` [rad]: (x, y, z, w, clipped).

    The body z axis is turned back toward the vertical about the horizontal axis perpendicular
    to it (the smallest rotation), so the heading is kept; None if ``q`` is not finite."""
    tilt = frames.tilt_angle(*q)
    if not math.isfinite(tilt):
        return None
    if tilt <= tilt_max or tilt_max <= 0.0:
        return (*q, False)
    x, y, z, w = q
    bx, by = 2.0 * (x * z + w * y), 2.0 * (y * z - w * x)     # body z axis in the world (x, y)
    h = math.hypot(bx, by)
    if h < 1e-12:
        return (*q, False)
    ax, ay = by / h, -bx / h                                  # axis of b3 x e3, normalised
    half = 0.5 * (tilt - tilt_max)
    s, c = math.sin(half), math.cos(half)
    px, py = ax * s, ay * s                                   # (px, py, 0, c) * (x, y, z, w)
    return (c * x + px * w + py * z, c * y - px * z + py * w, c * z + px * y - py * x,
            c * w - px * x - py * y, True)


def _reason(result):
    """The autopilot's reason of a refused command: MAV_RESULT name and its STATUSTEXT."""
    return f'{result.result_name}: {result.text}' if result.text else result.result_name


def replace_config(config, **changes):
    """A copy of a BridgeConfig with ``changes`` (validated again)."""
    return replace(config, **changes).validate()
