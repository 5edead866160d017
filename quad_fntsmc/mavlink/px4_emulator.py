"""A PX4 stand-in on loopback: :class:`Px4Emulator` (the tests' autopilot, and the CLI
``python -m quad_fntsmc.mavlink.px4_emulator --port 14540`` to try the PX4 path without PX4).

Our own code on pymavlink and the project's simulator; no PX4 code is copied. What it does:

Transport: like PX4 SITL's offboard link it sends UDP to ``127.0.0.1:client_port`` (the bridge
listens there with ``udpin:``) from a socket bound to an ephemeral loopback port, and reads the
client's replies on that socket. System ``system_id``, component 1, MAVLink 2.

Physics: the true vehicle is :class:`core.sim.Plant`, flown by :class:`core.autopilot.
InnerLoopPlant` (the project's PX4-style attitude P + rate PID at ``inner_rate_hz``), stepped in
real time (sim time = wall time since ``start``; late steps are caught up in whole steps, more
than ``LATE_S`` behind is logged). Ground: the vehicle never goes below z = 0; on contact the
vertical fall is stopped, the velocity, the body rates and the tilt are zeroed (it stands on its
legs); disarmed on the ground it is not integrated at all. The emulator's own modes fly a PX4-style
position controller (core ``pid``: position P -> velocity PID -> attitude + thrust) at
``POSITION_RATE_HZ`` along an acceleration-limited reference; OFFBOARD flies the client's
SET_ATTITUDE_TARGET (attitude level, or rates level with ATTITUDE_IGNORE). Normalised thrust u is
taken as linear in thrust: ``thrust = u / hover_thrust * m g`` (the vehicle's *true* hover throttle
is the constructor's ``hover_thrust``; the MPC_THR_HOVER parameter starts equal to it and is what
the autopilot *believes*: changing it does not change the vehicle).

Semantics (PX4's documented behaviour; sources: docs.px4.io offboard mode and parameter
reference, PX4-Autopilot ``commander_params.yaml``, ``HealthAndArmingChecks/checks/
offboardCheck.cpp``, ``failsafe/failsafe.cpp``, ``mavlink/mavlink_parameters.cpp``, MAVLink
common.xml; read for behaviour, no code copied):

- HEARTBEAT at 1 Hz (MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_PX4, custom_mode = main << 16 | sub << 24
  as ``px4_custom_mode.h``); boots disarmed in AUTO.LOITER on the ground. AUTO.TAKEOFF climbs at
  MPC_TKO_SPEED and then holds the take-off point in AUTO.LOITER; AUTO.LOITER holds where it was
  entered (the braking point when entered moving); AUTO.LAND descends at MPC_LAND_SPEED.
- COMMAND_LONG always answered with a COMMAND_ACK to the sender: ARM_DISARM (param2 21196 forces),
  DO_SET_MODE, NAV_TAKEOFF (param7 AMSL, NaN -> MIS_TAKEOFF_ALT above home), NAV_LAND,
  SET_MESSAGE_INTERVAL, REQUEST_MESSAGE; anything else UNSUPPORTED. Refusals carry a STATUSTEXT
  (at most 50 characters, one chunk) before the ack.
- Nothing but HEARTBEAT (and answers) until a stream is requested.
- OFFBOARD entry needs a live setpoint stream: the latest SET_ATTITUDE_TARGET within
  COM_OF_LOSS_T (PX4 ``offboardCheck.cpp``) and at least 2 within the last second (the offboard
  docs' ">= 2 Hz"; their "for more than a second before" is not enforced: the check in
  ``offboardCheck.cpp`` looks at recency only); SET_ATTITUDE_TARGET counts as proof of life in any mode and is obeyed only in
  OFFBOARD. In OFFBOARD, no setpoint for COM_OF_LOSS_T -> COM_OBL_RC_ACT at once (no
  COM_FAIL_ACT_T delay for the offboard fallback, PX4 ``failsafe.cpp``).
- Landing: ground contact for LNDMC_TRIG_TIME -> landed; disarm COM_DISARM_LAND after landing,
  or COM_DISARM_PRFLT after arming without a take-off (``commander_params.yaml``).
- Parameters as PX4's ``mavlink_parameters.cpp``: INT32 values bytewise in the float field, a
  PARAM_SET must carry the parameter's own type ("[pm] param types mismatch", nothing set), an
  unknown name gets no PARAM_VALUE, only an INFO STATUSTEXT "[pm] unknown param: NAME".

Not emulated (deliberately): an estimator (every value sent is the true state, converted with
:mod:`frames`; no noise, no EKF resets, no covariances), RC / manual control (POSCTL and ALTCTL
are reachable only through :meth:`Px4Emulator.takeover`, flown as Hold with centred sticks; MANUAL,
STABILIZED, ACRO, AUTO.MISSION, AUTO.READY not at all), missions, geofence, battery, RTL's climb
to RTL_RETURN_ALT (AUTO.RTL flies home at the current altitude, then lands), PX4's descent speeds
above MPC_LAND_ALT2 (it descends at MPC_LAND_SPEED all the way: right below 5 m), jerk-limited
smoothing (the auto reference is acceleration-limited only), the datalink-loss failsafe
(NAV_DLL_ACT, off by default in PX4), Terminate (COM_OBL_RC_ACT 6 disarms: motors off),
SET_POSITION_TARGET_*, COMMAND_INT (answered UNSUPPORTED), MAVLink signing, parameter saving.
"""

import argparse
import heapq
import itertools
import math
import random
import select
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from quad_fntsmc.mavlink import link as _link  # noqa: F401  (first: pymavlink speaks MAVLink 2)
from quad_fntsmc.mavlink import frames  # noqa: I001
from quad_fntsmc.mavlink.flavours import PX4, PX4_MODES

from pymavlink.dialects.v20 import ardupilotmega as dialect  # noqa: E402

from quad_fntsmc.core import layout as L  # noqa: E402
from quad_fntsmc.core.autopilot import InnerLoopPlant  # noqa: E402
from quad_fntsmc.core.controllers import make_position_controller  # noqa: E402
from quad_fntsmc.core.sim import Plant  # noqa: E402
from quad_fntsmc.core.types import AttitudeSetpoint, Command, Reference, State  # noqa: E402
from quad_fntsmc.core.vehicle import VehicleParams  # noqa: E402
from quad_fntsmc.errors import ConfigError, LinkError  # noqa: E402

D = dialect
POSITION_RATE_HZ = 100.0
"""Rate of the emulator's own position loop, land detector and failsafe checks [Hz]."""
LOOP_S = 0.002
"""The real-time loop wakes at least this often [s] (the latency of an offboard setpoint)."""
LATE_S = 0.05
"""More than this behind real time [s] is logged (rate-limited) and counted in ``late``."""
LOG_INTERVAL_S = 5.0
HEARTBEAT_S = 1.0
FORCE_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2: arm / disarm without the checks (PX4, MAVLink)."""
AUTO_ACC = 3.0
"""Acceleration limit of the auto-mode reference [m/s^2] (PX4 MPC_ACC_HOR default)."""
VEL_MAX_UP, VEL_MAX_DOWN = 3.0, 1.5
"""Hold-mode vertical speed limits [m/s] (PX4 MPC_Z_VEL_MAX_UP / _DN defaults)."""
TAKEOFF_M = 0.1
"""Height above ground [m] at which the land detector reports a take-off."""
TAKEOFF_DONE_M = 0.1
"""AUTO.TAKEOFF hands over to AUTO.LOITER when its reference has arrived and the vehicle is
within this of the take-off altitude [m]."""
HOME_REACHED_M = 0.5
"""AUTO.RTL starts descending this close to home, horizontally [m]."""
EARTH_RADIUS_M = 6371000.0
HOME_LAT_DEG, HOME_LON_DEG = 47.397742, 8.545594
"""PX4 SITL's default home (Zurich)."""
OFFBOARD_MIN_PER_S = 2
"""Setpoints needed within the last second to enter OFFBOARD (">= 2 Hz")."""

REAL32, INT32 = D.MAV_PARAM_TYPE_REAL32, D.MAV_PARAM_TYPE_INT32
PARAMS = {
    'COM_DISARM_LAND': (2.0, REAL32, 'disarm this long after landing [s] (<= 0: never)'),
    'COM_DISARM_PRFLT': (10.0, REAL32, 'disarm this long after arming without take-off [s]'),
    'COM_OBL_RC_ACT': (0, INT32, 'offboard loss action (OFFBOARD_LOSS_MODES)'),
    'COM_OF_LOSS_T': (1.0, REAL32, 'offboard setpoints older than this are lost [s]'),
    'LNDMC_TRIG_TIME': (1.0, REAL32, 'ground contact this long -> landed [s]'),
    'MAV_SYS_ID': (1, INT32, 'system id (read only here)'),
    'MIS_TAKEOFF_ALT': (2.5, REAL32, 'take-off height above home [m]'),
    'MPC_LAND_SPEED': (0.7, REAL32, 'descent speed of AUTO.LAND [m/s]'),
    'MPC_THR_HOVER': (0.5, REAL32, 'hover throttle the autopilot believes [0, 1]'),
    'MPC_TILTMAX_AIR': (45.0, REAL32, 'tilt limit of the own position loop [deg]'),
    'MPC_TKO_SPEED': (1.5, REAL32, 'climb speed of AUTO.TAKEOFF [m/s]'),
    'MPC_XY_CRUISE': (5.0, REAL32, 'horizontal speed of the auto modes [m/s]'),
}
"""Parameter table: name -> (PX4 default, MAV_PARAM_TYPE, meaning [unit])."""
OFFBOARD_LOSS_MODES = {0: 'AUTO.LOITER', 1: 'AUTO.LOITER', 2: 'AUTO.LOITER', 3: 'AUTO.RTL',
                       4: 'AUTO.LAND', 5: 'AUTO.LOITER', 6: 'disarm', 7: 'disarm'}
"""COM_OBL_RC_ACT -> what the emulator does (PX4 values: 0 Position, 1 Altitude,
2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm). The manual modes need sticks the
emulator has none of: it holds (PX4 >= 1.17 would run NAV_RCL_ACT, whose default is Return)."""
BEHAVIOUR = {'AUTO.LOITER': 'hold', 'POSCTL': 'hold', 'ALTCTL': 'hold',
             'AUTO.TAKEOFF': 'takeoff', 'AUTO.LAND': 'land', 'AUTO.RTL': 'rtl',
             'OFFBOARD': 'offboard'}
"""The modes the emulator flies and how (POSCTL/ALTCTL: centred sticks = hold)."""
COMMANDABLE = ('AUTO.LOITER', 'AUTO.TAKEOFF', 'AUTO.LAND', 'AUTO.RTL', 'OFFBOARD')
"""Modes DO_SET_MODE may select (the others need RC, which is not emulated)."""

MSG = {'HEARTBEAT': 0, 'SYS_STATUS': 1, 'GPS_RAW_INT': 24, 'ATTITUDE_QUATERNION': 31,
       'LOCAL_POSITION_NED': 32, 'HOME_POSITION': 242, 'EXTENDED_SYS_STATE': 245,
       'ODOMETRY': 331}
STREAMS = {31: 50.0, 32: 30.0, 331: 30.0, 1: 2.0, 245: 2.0, 242: 1.0, 24: 5.0}
"""Streamable message id -> default rate [Hz] (SET_MESSAGE_INTERVAL interval 0)."""
SENSORS = (D.MAV_SYS_STATUS_SENSOR_3D_GYRO | D.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
           D.MAV_SYS_STATUS_SENSOR_3D_MAG | D.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
           D.MAV_SYS_STATUS_SENSOR_GPS | D.MAV_SYS_STATUS_AHRS)
ATTITUDE_IGNORE, THROTTLE_IGNORE = 128, 64
RATE_IGNORE_BITS = (1, 2, 4)
CRIT, WARN, INFO = D.MAV_SEVERITY_CRITICAL, D.MAV_SEVERITY_WARNING, D.MAV_SEVERITY_INFO
_ZERO3 = np.zeros(3)


@dataclass(frozen=True)
class CommandRecord:
    """One COMMAND_LONG received: id, its 7 params, sim time [s], SET_ATTITUDE_TARGETs received
    before it (``setpoints``) and the MAV_RESULT it got."""

    command: int
    params: tuple
    time_s: float
    setpoints: int
    result: int


@dataclass(frozen=True)
class StatusText:
    """One STATUSTEXT sent: sim time [s], MAV_SEVERITY, text."""

    time_s: float
    severity: int
    text: str


# ---------------------------------------------------------------------------------------------
# Faults


class Faults:
    """Link faults, settable while running (each assignment is atomic and validated).

    drop_out, drop_in: probability in [0, 1] of losing a datagram we send / receive;
    duplicate: probability of sending a datagram twice; delay_s + uniform(0, jitter_s) [s]:
    the delay of everything we send (jitter reorders, as a network does); heartbeat=False stops
    our HEARTBEAT only; mute=True stops everything we send, datagrams in flight included (a dead
    autopilot, a cut cable). Random draws come from generators seeded by ``seed`` (one per
    direction), so a run is reproducible up to thread timing.
    """

    _DEFAULTS = {'drop_out': 0.0, 'drop_in': 0.0, 'duplicate': 0.0, 'delay_s': 0.0,
                 'jitter_s': 0.0, 'heartbeat': True, 'mute': False}

    def __init__(self, seed=0):
        for name, value in self._DEFAULTS.items():
            setattr(self, name, value)
        self.reseed(seed)

    def __setattr__(self, name, value):
        if name.startswith('_'):
            object.__setattr__(self, name, value)
            return
        if name not in self._DEFAULTS:
            msg = f'Faults has no {name!r}; known: {sorted(self._DEFAULTS)}'
            raise ConfigError(msg)
        object.__setattr__(self, name, _checked_fault(name, value))

    def reseed(self, seed):
        """Restart both random generators from ``seed``."""
        self._rng_out = random.Random(f'{seed}-out')
        self._rng_in = random.Random(f'{seed}-in')

    def clear(self):
        """Back to a perfect link (the generators keep their state)."""
        for name, value in self._DEFAULTS.items():
            setattr(self, name, value)

    def __repr__(self):
        return 'Faults(' + ', '.join(f'{k}={getattr(self, k)!r}' for k in self._DEFAULTS) + ')'


def _checked_fault(name, value):
    if name in ('heartbeat', 'mute'):
        if not isinstance(value, bool):
            msg = f'Faults.{name}: expected True or False, got {value!r}'
            raise ConfigError(msg)
        return value
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if name.endswith('_s'):
        if not (ok and value >= 0.0):
            msg = f'Faults.{name}: expected a finite time >= 0 [s], got {value!r}'
            raise ConfigError(msg)
    elif not (ok and 0.0 <= value <= 1.0):
        msg = f'Faults.{name}: expected a probability in [0, 1], got {value!r}'
        raise ConfigError(msg)
    return float(value)


# ---------------------------------------------------------------------------------------------
# Small pieces


class _Capture:
    """A 'file' for pymavlink's MAVLink.send: keeps the bytes instead of writing them."""

    def __init__(self):
        self.data = b''

    def write(self, data):
        self.data = bytes(data)


class _Profile:
    """Per-axis acceleration-limited reference towards a target point (the auto modes' path).

    ``p`` [m], ``v`` [m/s], ``a`` [m/s^2] world ENU; each axis approaches its target with the
    largest speed from which it can still stop there (v = sqrt(2 a d), at most ``vmax``).
    """

    def __init__(self):
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.a = np.zeros(3)

    def reset(self, p, v):
        """Start at position ``p`` [m] moving at ``v`` [m/s] (bumpless mode changes)."""
        self.p[:] = p
        self.v[:] = v
        self.a[:] = 0.0

    def braking_point(self):
        """Where each axis stops from its current speed at AUTO_ACC [m]."""
        return self.p + self.v * np.abs(self.v) / (2.0 * AUTO_ACC)

    def step(self, dt, target, vmax):
        """Advance ``dt`` [s] towards ``target`` (3,) [m] (an axis may be -inf: keep going) with
        per-axis speed limits ``vmax`` (3,) [m/s]; True once every axis has arrived."""
        dv_max = AUTO_ACC * dt
        arrived = True
        for i in range(3):
            e = target[i] - self.p[i]
            want = math.copysign(min(vmax[i], math.sqrt(2.0 * AUTO_ACC * abs(e))), e)
            v_new = self.v[i] + min(max(want - self.v[i], -dv_max), dv_max)
            p_new = self.p[i] + 0.5 * (self.v[i] + v_new) * dt
            if (target[i] - p_new) * e <= 0.0 and abs(v_new) <= 2.0 * dv_max:
                p_new, v_new = target[i], 0.0       # crossed the target slowly: snap onto it
            self.a[i] = (v_new - self.v[i]) / dt
            self.p[i], self.v[i] = p_new, v_new
            arrived = arrived and p_new == target[i] and v_new == 0.0
        return arrived


def _rotate(q, v):
    """Vector ``v`` (3,) rotated by the unit quaternion ``q`` (x, y, z, w)."""
    x, y, z, w = q
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + y * tz - z * ty, v[1] + w * ty + z * tx - x * tz,
            v[2] + w * tz + x * ty - y * tx)


def _yaw(q):
    """Heading [rad] (ZYX yaw) of quaternion ``q`` (x, y, z, w), in the quaternion's own frame."""
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _param_to_wire(value, ptype):
    """PX4's bytewise encoding: an INT32's bytes in the float field, a REAL32 as is."""
    if ptype == INT32:
        return struct.unpack('<f', struct.pack('<i', int(value)))[0]
    return float(value)


def _param_from_wire(raw, ptype):
    """Inverse of :func:`_param_to_wire`."""
    if ptype == INT32:
        return struct.unpack('<i', struct.pack('<f', raw))[0]
    return float(raw)


def _text(msg):
    text = msg.text if hasattr(msg, 'text') else msg.param_id
    return text.decode('utf-8', 'replace') if isinstance(text, bytes) else text


def _stderr_log(text):
    print(f'px4-emulator: {text}', file=sys.stderr, flush=True)


def _check_int(name, value, lo, hi):
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        msg = f'{name}: expected an integer in {lo}..{hi}, got {value!r}'
        raise ConfigError(msg)
    return value


def _check_number(name, value, lo, hi, unit, lo_open=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
        math.isfinite(value) and lo <= value <= hi and not (lo_open and value == lo)
    if not ok:
        bracket = '(' if lo_open else '['
        msg = f'{name}: expected a number in {bracket}{lo:g}, {hi:g}] {unit}, got {value!r}'
        raise ConfigError(msg)
    return float(value)


COUNTERS = ('received', 'set_attitude_target', 'invalid_setpoints', 'commands', 'heartbeats_in',
            'param_messages', 'sent', 'dropped_out', 'dropped_in', 'duplicated', 'delayed',
            'muted', 'send_errors', 'late', 'errors')
"""Keys of :attr:`Px4Emulator.counters` (datagrams for the link faults, messages otherwise)."""
CONTACT_M = 1e-3
"""At or below this height [m] the vehicle touches the ground."""
IDLE = Command(0.0, np.zeros(3), True)
"""Motors at zero thrust (disarmed, or landed in an auto mode)."""


class Px4Emulator:
    """An emulated PX4 multicopter on loopback UDP (see the module docstring); a context manager.

    Args (keyword only):
        client_port: the UDP port on 127.0.0.1 the client listens on (``udpin:127.0.0.1:PORT``).
        system_id: our MAVLink system id (component 1).
        rate_hz: physics rate [Hz], a whole multiple of POSITION_RATE_HZ.
        inner_rate_hz: the inner (attitude / rate) loop's rate [Hz], at most rate_hz.
        ready_after_s: the emulated estimator and pre-arm checks pass this long after start [s].
        home_amsl_m: home altitude above mean sea level [m] (home = the local origin).
        params: overrides of the parameter table (``PARAMS``) {name: value}.
        vehicle: the true vehicle (core VehicleParams; default VehicleParams()).
        hover_thrust: the vehicle's true hover throttle in (0, 1) (and MPC_THR_HOVER's start).
        seed: seed of the fault generators (``faults``).
        log: a callable taking one line (default: stderr).

    Nothing is opened or run before :meth:`start`. ``faults`` (:class:`Faults`) may be changed
    at any time. Observability: ``mode``, ``armed``, ``landed``, ``state``, ``position_enu``,
    ``velocity_enu``, ``time_s``, ``counters``, ``setpoint_count``, ``commands``
    (:class:`CommandRecord` list), ``statustexts`` (:class:`StatusText` list), ``param(name)``.
    """

    def __init__(self, *, client_port, system_id=1, rate_hz=1000.0, inner_rate_hz=400.0,
                 ready_after_s=2.0, home_amsl_m=488.0, params=None, vehicle=None,
                 hover_thrust=0.5, seed=0, log=None):
        self.client_port = _check_int('client_port', client_port, 1, 65535)
        self.system_id = _check_int('system_id', system_id, 1, 255)
        self.rate_hz = _check_number('rate_hz', rate_hz, 0.0, 1e5, '[Hz]', lo_open=True)
        ratio = self.rate_hz / POSITION_RATE_HZ
        if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
            msg = f'rate_hz: {rate_hz:g} Hz must be a whole multiple of {POSITION_RATE_HZ:g} Hz'
            raise ConfigError(msg)
        self._ctrl_every = int(round(ratio))
        self.inner_rate_hz = _check_number('inner_rate_hz', inner_rate_hz, 0.0, self.rate_hz,
                                           '[Hz] (at most rate_hz)', lo_open=True)
        self.ready_after_s = _check_number('ready_after_s', ready_after_s, 0.0, 1e6, '[s]')
        self.home_amsl_m = _check_number('home_amsl_m', home_amsl_m, -1e3, 1e4, '[m]')
        self.hover_thrust = _check_number('hover_thrust', hover_thrust, 0.0, 1.0, '',
                                          lo_open=True)
        if self.hover_thrust >= 1.0:        # no thrust left to climb or to steer with
            msg = f'hover_thrust: {hover_thrust!r} must be below 1'
            raise ConfigError(msg)
        self.vehicle = VehicleParams() if vehicle is None else vehicle
        if not isinstance(self.vehicle, VehicleParams):
            msg = f'vehicle: expected a core VehicleParams, got {type(self.vehicle).__name__}'
            raise ConfigError(msg)
        self._log = log or _stderr_log
        self.faults = Faults(seed)
        self._params = {name: entry[0] for name, entry in PARAMS.items()}
        self._params.update(MPC_THR_HOVER=self.hover_thrust, MAV_SYS_ID=self.system_id)
        for name, value in dict(params or {}).items():
            self._params[name] = self._checked_param(name, value)
        self._weight = self.vehicle.mass * self.vehicle.gravity
        self._plant = InnerLoopPlant(Plant(self.vehicle, physics_rate_hz=self.rate_hz),
                                     rate_hz=self.inner_rate_hz)
        self._ctrl = make_position_controller('pid', self.vehicle, self._tilt_gains(),
                                              POSITION_RATE_HZ)
        self._init_state()

    def _init_state(self):
        self._lock = threading.RLock()       # vehicle, mode, params, streams, records
        self._tx_lock = threading.Lock()     # MAVLink packing, the out generator, delayed queue
        self._mode, self._armed, self._landed = 'AUTO.LOITER', False, True
        self._contact_s = self._landed_at = self._armed_at = 0.0
        self._taken_off = self._flying = self._rtl_landing = False
        self._takeoff_z = self._params['MIS_TAKEOFF_ALT']
        self._profile, self._target, self._yaw_hold = _Profile(), np.zeros(3), 0.0
        self._steps = 0
        self._cmd = ('still', None)
        self._offboard_sp, self._last_sp, self._sp_times = None, -math.inf, []
        self._streams, self._next_heartbeat = {}, 0.0
        self._counters = dict.fromkeys(COUNTERS, 0)
        self._commands, self._statustexts = [], []
        self._delayed, self._delay_seq = [], itertools.count()
        self._tx_mav = D.MAVLink(_Capture(), srcSystem=self.system_id, srcComponent=1)
        self._rx_mav = self._new_parser()
        self._sock, self._port, self._threads, self._t0 = None, None, [], None
        self._stop, self._ran = threading.Event(), threading.Event()
        self._started = self._stopped = False
        self._log_state = {}

    def _new_parser(self):
        mav = D.MAVLink(None, srcSystem=self.system_id, srcComponent=1)
        mav.robust_parsing = True
        return mav

    def _tilt_gains(self):
        return {'limits': {'tilt_max_deg': float(self._params['MPC_TILTMAX_AIR'])}}

    # ----- lifetime --------------------------------------------------------------------------
    def start(self):
        """Load the compiled kernels, bind the socket, start the real-time loop and the receive
        loop; returns self once the loop runs (LinkError if it cannot)."""
        if self._started:
            msg = 'Px4Emulator.start() called twice'
            raise LinkError(msg)
        self._started = True
        self._warm_up()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(('127.0.0.1', 0))
        except OSError as exc:
            sock.close()
            msg = f'PX4 emulator: cannot bind a loopback UDP socket ({exc.strerror or exc})'
            raise LinkError(msg) from None
        sock.setblocking(False)
        self._sock, self._port = sock, sock.getsockname()[1]
        self._t0 = time.monotonic()
        self._threads = [threading.Thread(target=self._run, name='px4-emulator-sim', daemon=True),
                         threading.Thread(target=self._rx_loop, name='px4-emulator-rx',
                                          daemon=True)]
        for thread in self._threads:
            thread.start()
        if not self._ran.wait(5.0):
            self.stop()
            msg = 'PX4 emulator: the real-time loop did not start within 5 s'
            raise LinkError(msg)
        return self

    def _warm_up(self):
        """Call every kernel once (numba loads or compiles them on first use), then reset: the
        real-time loop must not stall on its first step."""
        dt = 1.0 / self.rate_hz
        hover = AttitudeSetpoint(thrust=self._weight)
        for level, sp in (('attitude', hover), ('rates', hover), ('wrench', IDLE)):
            self._plant.step(level, sp, dt)
        self._ctrl.update(0.0, State(), Reference())
        self._plant.reset()
        self._ctrl.reset()

    def stop(self):
        """Stop both loops and close the socket; idempotent, returns within about 1 s."""
        if self._stopped or not self._started:
            self._stopped = True
            return
        self._stopped = True
        self._stop.set()
        deadline = time.monotonic() + 0.9
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(max(0.0, deadline - time.monotonic()))
        if self._sock is not None:
            self._sock.close()

    def __enter__(self):
        return self.start() if not self._started else self

    def __exit__(self, *exc_info):
        self.stop()
        return False

    @property
    def running(self):
        """True between start() and stop()."""
        return self._started and not self._stopped

    @property
    def port(self):
        """Our own (ephemeral) UDP port on 127.0.0.1, None before start()."""
        return self._port

    # ----- observability ---------------------------------------------------------------------
    @property
    def mode(self):
        """The current PX4 mode name (flavours.PX4_MODES)."""
        with self._lock:
            return self._mode

    @property
    def armed(self):
        """True while armed."""
        with self._lock:
            return self._armed

    @property
    def landed(self):
        """The land detector's verdict (True on the ground)."""
        with self._lock:
            return self._landed

    @property
    def state(self):
        """The true state (core State: ENU / FLU, SI)."""
        with self._lock:
            return State.from_array(self._plant.x)

    @property
    def position_enu(self):
        """True position [m] world ENU (a copy)."""
        with self._lock:
            return self._plant.x[L.P].copy()

    @property
    def velocity_enu(self):
        """True velocity [m/s] world ENU (a copy)."""
        with self._lock:
            return self._plant.x[L.V].copy()

    @property
    def time_s(self):
        """Simulated time since start [s] (follows the wall clock)."""
        with self._lock:
            return self._steps / self.rate_hz

    @property
    def counters(self):
        """A snapshot {name: count} of ``COUNTERS``."""
        with self._lock, self._tx_lock:
            return dict(self._counters)

    @property
    def setpoint_count(self):
        """SET_ATTITUDE_TARGET messages received (valid or not, in any mode)."""
        with self._lock:
            return self._counters['set_attitude_target']

    @property
    def commands(self):
        """Every COMMAND_LONG received, oldest first (a copy of :class:`CommandRecord` s)."""
        with self._lock:
            return list(self._commands)

    @property
    def statustexts(self):
        """Every STATUSTEXT sent (before the faults), oldest first (:class:`StatusText` s)."""
        with self._lock:
            return list(self._statustexts)

    def param(self, name):
        """The value of parameter ``name`` (ConfigError if it is not in the table)."""
        with self._lock:
            if name not in self._params:
                msg = f'unknown parameter {name!r}; known: {sorted(PARAMS)}'
                raise ConfigError(msg)
            return self._params[name]

    def set_param(self, name, value):
        """Set parameter ``name`` as PX4's shell ``param set`` would (ConfigError if unknown)."""
        with self._lock:
            self._apply_param(name, self._checked_param(name, value))

    def takeover(self, mode):
        """An RC pilot switches to ``mode`` (a name of ``BEHAVIOUR``): at once, no checks."""
        if mode not in BEHAVIOUR:
            msg = f'takeover: the emulator cannot fly {mode!r}; it flies {sorted(BEHAVIOUR)}'
            raise ConfigError(msg)
        out = []
        with self._lock:
            if mode == 'AUTO.TAKEOFF':
                self._takeoff_z = self._params['MIS_TAKEOFF_ALT']
            self._set_mode(mode, out, why='RC')
        self._emit(out)

    # ----- parameters ------------------------------------------------------------------------
    def _checked_param(self, name, value):
        if name not in PARAMS:
            msg = f'params: unknown parameter {name!r}; known: {sorted(PARAMS)}'
            raise ConfigError(msg)
        ptype = PARAMS[name][1]
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
            math.isfinite(value) and (ptype == REAL32 or float(value).is_integer())
        if not ok:
            kind = 'an integer' if ptype == INT32 else 'a finite number'
            msg = f'params: {name} expects {kind}, got {value!r}'
            raise ConfigError(msg)
        return int(value) if ptype == INT32 else float(value)

    def _apply_param(self, name, value):
        """(lock held) Store a parameter and apply it where the emulator uses it at once."""
        self._params[name] = value
        if name == 'MPC_TILTMAX_AIR':
            try:
                self._ctrl.set_gains(self._tilt_gains())
            except ConfigError as exc:
                self._log(f'MPC_TILTMAX_AIR {value:g} not applied to the position loop: {exc}')

    def _param_value(self, name):
        ptype = PARAMS[name][1]
        index = sorted(PARAMS).index(name)
        return self._tx_mav.param_value_encode(name.encode(),
                                               _param_to_wire(self._params[name], ptype), ptype,
                                               len(PARAMS), index)

    # ----- the real-time loop ----------------------------------------------------------------
    def _run(self):
        while not self._stop.is_set():
            wall = time.monotonic()
            try:
                self._advance(int((wall - self._t0) * self.rate_hz))
                self._flush_delayed(time.monotonic())
            except Exception as exc:     # the loop must outlive a bug in one step
                with self._lock:
                    self._counters['errors'] += 1
                self._log_limited('loop', f'real-time loop error: {exc!r}')
            self._ran.set()
            wait = LOOP_S - (time.monotonic() - wall)
            with self._tx_lock:
                if self._delayed:
                    wait = min(wait, self._delayed[0][0] - time.monotonic())
            self._stop.wait(max(wait, 1e-4))

    def _advance(self, target):
        """Integrate up to physics step ``target`` in whole steps (the position loop, land
        detector and failsafes tick every ``_ctrl_every`` steps), then send what is due."""
        out = []
        with self._lock:
            behind = (target - self._steps) / self.rate_hz
            if behind > LATE_S:
                self._counters['late'] += 1
                self._log_limited('late', f'{behind * 1e3:.0f} ms behind real time; catching '
                                          'up in whole steps')
            while self._steps < target:
                if self._steps % self._ctrl_every == 0:
                    self._tick(out)
                n = min(target - self._steps, self._ctrl_every - self._steps % self._ctrl_every)
                self._integrate(n)
                self._steps += n
            self._telemetry(out)
        self._emit(out)

    def _tick(self, out):
        """(lock held) One position-loop period: land detector, timers, failsafes, mode."""
        t = self._steps / self.rate_hz
        self._detect_landing(t, out)
        if self._armed:
            self._auto_disarm(t, out)
        if self._armed and self._mode == 'OFFBOARD':
            self._watch_offboard(t, out)
        self._cmd = self._mode_command(t, out)

    def _integrate(self, n):
        """(lock held) ``n`` physics steps with the current command, then the ground."""
        level, sp = self._cmd
        if self._armed and self._mode == 'OFFBOARD' and self._offboard_sp is not None:
            level, sp = self._offboard_sp       # the newest setpoint, not the one of the tick
        if level == 'still':
            return
        self._plant.step(level, sp, n / self.rate_hz)
        self._ground()

    def _ground(self):
        """(lock held) Nothing goes below z = 0; resting on the ground it stands still, level."""
        x = self._plant.x
        if x[2] < 0.0:
            x[2] = 0.0
        if x[2] <= 0.0 and x[5] <= 0.0:
            x[L.V] = 0.0
            x[L.W] = 0.0
            half = 0.5 * _yaw(x[L.Q])
            x[L.Q] = (0.0, 0.0, math.sin(half), math.cos(half))

    # ----- modes -----------------------------------------------------------------------------
    def _mode_command(self, t, out):
        """(lock held) What the motors get until the next tick: ('still', None), a
        ('wrench', Command) or an ('attitude' | 'rates', AttitudeSetpoint)."""
        x = self._plant.x
        contact = x[2] <= CONTACT_M
        behaviour = BEHAVIOUR[self._mode]
        descending = behaviour == 'land' or (behaviour == 'rtl' and self._rtl_landing)
        if not self._armed or behaviour == 'offboard' or \
                (self._landed and behaviour != 'takeoff') or (descending and contact):
            self._flying = False
            if not self._armed:
                return ('still', None) if contact else ('wrench', IDLE)
            if behaviour == 'offboard' and self._offboard_sp is not None:
                return self._offboard_sp
            return ('wrench', IDLE)
        if not self._flying:                    # from idle or offboard: start afresh, bumpless
            self._flying = True
            self._ctrl.reset()
            self._profile.reset(x[L.P], x[L.V])
        ref = self._reference(behaviour, out)
        sp, _ = self._ctrl.update(t, State.from_array(x), ref)
        return ('attitude', sp)

    def _reference(self, behaviour, out):
        """(lock held) Advance the auto mode's reference one tick -> core Reference."""
        dt = 1.0 / POSITION_RATE_HZ
        cruise = self._params['MPC_XY_CRUISE']
        land = self._params['MPC_LAND_SPEED']
        prof = self._profile
        if behaviour == 'takeoff':
            arrived = prof.step(dt, self._target, (cruise, cruise, self._params['MPC_TKO_SPEED']))
            if arrived and abs(self._plant.x[2] - self._target[2]) < TAKEOFF_DONE_M:
                self._set_mode('AUTO.LOITER', out, hold=self._target.copy(), why='take-off done')
        elif behaviour == 'rtl' and not self._rtl_landing:
            if prof.step(dt, self._target, (cruise, cruise, VEL_MAX_DOWN)):
                self._rtl_landing = True
                self._target[2] = -math.inf
        elif behaviour in ('land', 'rtl'):
            prof.step(dt, self._target, (cruise, cruise, land))
        else:
            prof.step(dt, self._target, (cruise, cruise, VEL_MAX_DOWN))
        return Reference(position=prof.p, velocity=prof.v, acceleration=prof.a,
                         yaw=self._yaw_hold)

    def _set_mode(self, name, out, hold=None, why=''):
        """(lock held) Switch to mode ``name``; the auto modes' targets start from the current
        motion (hold: its braking point), unless ``hold`` [m] continues the reference there."""
        previous, self._mode = self._mode, name
        x = self._plant.x
        behaviour = BEHAVIOUR.get(name)
        if hold is not None:
            self._target[:] = hold
        else:
            self._yaw_hold = _yaw(x[L.Q])
            self._profile.reset(x[L.P], x[L.V])
            stop = x[L.P].copy() if self._landed else self._profile.braking_point()
            self._rtl_landing = False
            if behaviour == 'takeoff':
                self._target[:] = (x[0], x[1], self._takeoff_z)
            elif behaviour == 'land':
                self._target[:] = (stop[0], stop[1], -math.inf)
            elif behaviour == 'rtl':
                self._target[:] = (0.0, 0.0, max(float(x[2]), 0.0))
            else:
                self._target[:] = stop
        if previous != name:
            self._log_limited(f'mode {name}', f'mode {previous} -> {name}'
                                              + (f' ({why})' if why else ''), interval=0.0)

    def _detect_landing(self, t, out):
        """(lock held) Ground contact for LNDMC_TRIG_TIME -> landed; above TAKEOFF_M -> flying."""
        z = self._plant.x[2]
        if self._landed:
            if z > TAKEOFF_M:
                self._landed, self._contact_s = False, 0.0
                if self._armed:
                    self._taken_off = True
                    self._say(out, INFO, 'Takeoff detected')
        elif z <= CONTACT_M:
            self._contact_s += 1.0 / POSITION_RATE_HZ
            if self._contact_s >= self._params['LNDMC_TRIG_TIME'] - 1e-9:
                self._landed, self._landed_at = True, t
                self._say(out, INFO, 'Landing detected')
        else:
            self._contact_s = 0.0

    def _auto_disarm(self, t, out):
        """(lock held) COM_DISARM_LAND after landing, COM_DISARM_PRFLT without a take-off."""
        if not self._landed:
            return
        if self._taken_off:
            delay, since, why = self._params['COM_DISARM_LAND'], self._landed_at, 'landing'
        else:
            delay, since, why = (self._params['COM_DISARM_PRFLT'], self._armed_at,
                                 'auto preflight disarming')
        if delay > 0.0 and t - since >= delay - 1e-9:
            self._disarm(out, why)

    def _watch_offboard(self, t, out):
        """(lock held) OFFBOARD without a setpoint for COM_OF_LOSS_T -> COM_OBL_RC_ACT."""
        if t - self._last_sp <= self._params['COM_OF_LOSS_T']:
            return
        action = OFFBOARD_LOSS_MODES.get(int(self._params['COM_OBL_RC_ACT']), 'AUTO.LOITER')
        self._say(out, CRIT, f'Failsafe activated: no offboard -> {action}')
        if action == 'disarm':
            self._disarm(out, 'offboard loss')
            self._set_mode('AUTO.LOITER', out, why='offboard loss')
        else:
            self._set_mode(action, out, why='offboard loss')

    def _arm(self, force, out):
        """(lock held) Arm unless a check fails (PX4: pre-arm checks, mode requirements)."""
        if self._armed:
            return D.MAV_RESULT_ACCEPTED
        why = '' if force else self._arming_blocker()
        if why:
            self._say(out, CRIT, f'Arming denied: {why}')
            return D.MAV_RESULT_TEMPORARILY_REJECTED
        self._armed, self._armed_at, self._taken_off, self._flying = True, self._now(), False, False
        return D.MAV_RESULT_ACCEPTED

    def _arming_blocker(self):
        if not self._ready(self._now()):
            return 'position estimate not ready'
        if self._mode == 'AUTO.LAND':
            return 'Land mode does not allow arming'
        if self._mode == 'OFFBOARD' and not self._offboard_signal(self._now()):
            return 'no offboard signal'
        return ''

    def _disarm(self, out, why=None):
        """(lock held) Motors off; ``why`` (auto-disarm) is announced as PX4 does."""
        self._armed, self._flying = False, False
        if why:
            self._say(out, INFO, f'Disarmed by {why}')

    # ----- telemetry -------------------------------------------------------------------------
    def _now(self):
        """Sim time [s] of the wall clock (the receive side's clock)."""
        return 0.0 if self._t0 is None else time.monotonic() - self._t0

    def _ready(self, t):
        return t >= self.ready_after_s

    def _offboard_signal(self, t):
        """PX4's offboard proof of life: the last setpoint within COM_OF_LOSS_T, >= 2 Hz."""
        recent = sum(1 for s in self._sp_times if t - s <= 1.0)
        return t - self._last_sp <= self._params['COM_OF_LOSS_T'] and \
            recent >= OFFBOARD_MIN_PER_S

    def _telemetry(self, out):
        """(lock held) HEARTBEAT at 1 Hz and the requested streams, on sim time."""
        t = self._steps / self.rate_hz
        if t >= self._next_heartbeat:
            if self.faults.heartbeat:
                out.append(self._heartbeat())
            self._next_heartbeat = max(self._next_heartbeat + HEARTBEAT_S, t)
        for msg_id, entry in self._streams.items():
            if t >= entry[1]:
                out.append(self._message(msg_id, t))
                entry[1] += entry[0]
                if entry[1] <= t:                  # after a stall: no burst
                    entry[1] = t + entry[0]

    def _heartbeat(self):
        base = D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self._armed:
            base |= D.MAV_MODE_FLAG_SAFETY_ARMED
        status = D.MAV_STATE_ACTIVE if self._armed else D.MAV_STATE_STANDBY
        return self._tx_mav.heartbeat_encode(D.MAV_TYPE_QUADROTOR, D.MAV_AUTOPILOT_PX4, base,
                                             PX4.custom_mode(self._mode), status)

    def _message(self, msg_id, t):
        """(lock held) Message ``msg_id`` of the true state at sim time ``t`` [s]."""
        x = self._plant.x
        q, w = tuple(x[L.Q]), tuple(x[L.W])
        ms, us = int(t * 1e3), int(t * 1e6)
        mav = self._tx_mav
        if msg_id == MSG['ATTITUDE_QUATERNION']:
            return mav.attitude_quaternion_encode(ms, *frames.quat_enu_flu_to_ned_frd(*q),
                                                  *frames.flu_to_frd(*w))
        if msg_id == MSG['LOCAL_POSITION_NED']:
            return mav.local_position_ned_encode(ms, *frames.enu_to_ned(*x[L.P]),
                                                 *frames.enu_to_ned(*x[L.V]))
        if msg_id == MSG['ODOMETRY']:
            return self._odometry(us, x, q, w)
        if msg_id == MSG['SYS_STATUS']:
            present = SENSORS | D.MAV_SYS_STATUS_PREARM_CHECK
            health = present if self._ready(t) else SENSORS
            return mav.sys_status_encode(present, present, health, 0, 16200, -1, -1,
                                         0, 0, 0, 0, 0, 0)
        if msg_id == MSG['EXTENDED_SYS_STATE']:
            return mav.extended_sys_state_encode(D.MAV_VTOL_STATE_UNDEFINED, self._landed_state())
        if msg_id == MSG['HOME_POSITION']:
            return mav.home_position_encode(int(round(HOME_LAT_DEG * 1e7)),
                                            int(round(HOME_LON_DEG * 1e7)),
                                            int(round(self.home_amsl_m * 1e3)), 0.0, 0.0, 0.0,
                                            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, us)
        return self._gps_raw(us, x, t)

    def _odometry(self, us, x, q, w):
        """ODOMETRY: pose in LOCAL_NED, velocity and rates in BODY_FRD, covariance unknown."""
        inverse = (-q[0], -q[1], -q[2], q[3])
        v_body = frames.flu_to_frd(*_rotate(inverse, x[L.V]))
        unknown = [math.nan] + [0.0] * 20
        return self._tx_mav.odometry_encode(
            us, D.MAV_FRAME_LOCAL_NED, D.MAV_FRAME_BODY_FRD, *frames.enu_to_ned(*x[L.P]),
            list(frames.quat_enu_flu_to_ned_frd(*q)), *v_body, *frames.flu_to_frd(*w),
            unknown, unknown, 0, D.MAV_ESTIMATOR_TYPE_NAIVE, 100)

    def _gps_raw(self, us, x, t):
        """GPS_RAW_INT of the true position on a flat earth around home (fix 3 once ready)."""
        lat = HOME_LAT_DEG + math.degrees(x[1] / EARTH_RADIUS_M)
        lon = HOME_LON_DEG + math.degrees(x[0] / (EARTH_RADIUS_M *
                                                  math.cos(math.radians(HOME_LAT_DEG))))
        ready = self._ready(t)
        fix = D.GPS_FIX_TYPE_3D_FIX if ready else D.GPS_FIX_TYPE_NO_FIX
        speed_cm = int(round(100.0 * math.hypot(x[3], x[4])))
        return self._tx_mav.gps_raw_int_encode(
            us, fix, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round((self.home_amsl_m + x[2]) * 1e3)), 80, 120, min(speed_cm, 65534), 65535,
            12 if ready else 0)

    def _landed_state(self):
        if self._landed:
            return D.MAV_LANDED_STATE_ON_GROUND
        behaviour = BEHAVIOUR.get(self._mode)
        if behaviour == 'takeoff':
            return D.MAV_LANDED_STATE_TAKEOFF
        if behaviour == 'land' or (behaviour == 'rtl' and self._rtl_landing):
            return D.MAV_LANDED_STATE_LANDING
        return D.MAV_LANDED_STATE_IN_AIR

    def _say(self, out, severity, text):
        """(lock held) Queue a STATUSTEXT (one chunk: at most 50 characters) and record it."""
        text = text[:50]
        self._statustexts.append(StatusText(self._now(), severity, text))
        out.append(self._tx_mav.statustext_encode(severity, text.encode()))

    # ----- sending, with the faults ----------------------------------------------------------
    def _emit(self, messages):
        """Pack and send ``messages`` (lock not held) through the outgoing faults."""
        if not messages:
            return
        faults = self.faults
        with self._tx_lock:
            for msg in messages:
                self._tx_mav.send(msg)             # packs (sequence number) into _Capture
                self._route(self._tx_mav.file.data, faults)

    def _route(self, data, faults):
        """(tx lock held) Drop, duplicate, delay one datagram as ``faults`` say."""
        rng = faults._rng_out
        if faults.drop_out and rng.random() < faults.drop_out:
            self._counters['dropped_out'] += 1
            return
        copies = 2 if faults.duplicate and rng.random() < faults.duplicate else 1
        self._counters['duplicated'] += copies - 1
        for _ in range(copies):
            delay = faults.delay_s + (rng.uniform(0.0, faults.jitter_s) if faults.jitter_s else 0.0)
            if delay > 0.0:
                heapq.heappush(self._delayed, (time.monotonic() + delay, next(self._delay_seq),
                                               data))
                self._counters['delayed'] += 1
            else:
                self._sendto(data)

    def _sendto(self, data):
        """(tx lock held) One datagram to the client, unless muted."""
        if self.faults.mute:
            self._counters['muted'] += 1
            return
        try:
            self._sock.sendto(data, ('127.0.0.1', self.client_port))
            self._counters['sent'] += 1
        except OSError as exc:               # e.g. closed by stop(); nothing listens is no error
            self._counters['send_errors'] += 1
            self._log_limited('send', f'send failed: {exc!r}')

    def _flush_delayed(self, now):
        with self._tx_lock:
            while self._delayed and self._delayed[0][0] <= now:
                self._sendto(heapq.heappop(self._delayed)[2])

    def _log_limited(self, kind, text, interval=LOG_INTERVAL_S):
        now = time.monotonic()
        last, suppressed = self._log_state.get(kind, (-math.inf, 0))
        if now - last < interval:
            self._log_state[kind] = (last, suppressed + 1)
            return
        self._log_state[kind] = (now, 0)
        more = f' ({suppressed} more since the last report)' if suppressed else ''
        try:
            self._log(f'{text}{more}')
        except Exception:                     # a broken logger must not stop the emulator
            pass

    # ----- receiving -------------------------------------------------------------------------
    def _rx_loop(self):
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._sock], [], [], 0.1)
                if not ready:
                    continue
                data = self._sock.recv(65536)
            except (OSError, ValueError):         # stop() closed the socket, or a transient error
                if self._stop.is_set():
                    return
                with self._lock:
                    self._counters['errors'] += 1
                self._stop.wait(0.01)
                continue
            faults = self.faults
            if faults.drop_in and faults._rng_in.random() < faults.drop_in:
                with self._lock:
                    self._counters['dropped_in'] += 1
                continue
            for msg in self._parse(data):
                self._dispatch(msg)

    def _parse(self, data):
        """The messages of one datagram (garbage and bad CRCs dropped, as PX4 does)."""
        try:
            msgs = self._rx_mav.parse_buffer(data) or []
        except Exception:                     # robust parsing should not raise; never trust that
            msgs = []
        if self._rx_mav.buf_len() > 0:            # a datagram holds whole frames: drop the rest
            self._rx_mav = self._new_parser()
        return [m for m in msgs if m.get_type() not in ('BAD_DATA', 'UNKNOWN')]

    def _dispatch(self, msg):
        handler = self._HANDLERS.get(msg.get_type())
        try:
            with self._lock:
                self._counters['received'] += 1
            out = handler(self, msg) if handler is not None else []
        except Exception as exc:                  # one bad message must not stop the receiver
            with self._lock:
                self._counters['errors'] += 1
            self._log_limited('handler', f'handling {msg.get_type()} failed: {exc!r}')
            return
        self._emit(out)

    def _for_us(self, msg):
        return msg.target_system in (0, self.system_id) and msg.target_component in (0, 1)

    def _on_heartbeat(self, msg):
        with self._lock:
            self._counters['heartbeats_in'] += 1
        return []

    def _on_set_attitude_target(self, msg):
        if not self._for_us(msg):
            return []
        with self._lock:
            self._counters['set_attitude_target'] += 1
            setpoint = self._offboard_setpoint(msg)
            if setpoint is None:
                self._counters['invalid_setpoints'] += 1
                return []
            t = self._now()
            self._last_sp, self._offboard_sp = t, setpoint
            self._sp_times.append(t)
            if len(self._sp_times) > 256:
                del self._sp_times[:128]
        return []

    def _offboard_setpoint(self, msg):
        """(lock held) SET_ATTITUDE_TARGET -> ('attitude' | 'rates', AttitudeSetpoint) in ENU/FLU
        and newtons, or None when not executable (non-finite, zero quaternion)."""
        mask = int(msg.type_mask)
        rates = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
        for i, bit in enumerate(RATE_IGNORE_BITS):
            if mask & bit:
                rates[i] = 0.0
        if mask & THROTTLE_IGNORE:        # keep the previous thrust
            thrust = self._offboard_sp[1].thrust if self._offboard_sp is not None else 0.0
        else:
            u = min(max(float(msg.thrust), 0.0), 1.0) if math.isfinite(msg.thrust) else math.nan
            thrust = u / self.hover_thrust * self._weight       # linear, as PX4 assumes
        level, q = 'rates', (0.0, 0.0, 0.0, 1.0)
        if not mask & ATTITUDE_IGNORE:
            level, q = 'attitude', frames.quat_ned_frd_to_enu_flu(*msg.q)
        norm = math.sqrt(sum(c * c for c in q))
        rate_flu = frames.frd_to_flu(*rates)
        if not (math.isfinite(thrust + norm + sum(rate_flu)) and norm > 1e-6):
            return None
        return level, AttitudeSetpoint(thrust, [c / norm for c in q], rate_flu)

    def _on_command_long(self, msg):
        if not self._for_us(msg):
            return []
        params = tuple(float(getattr(msg, f'param{i}')) for i in range(1, 8))
        out = []
        with self._lock:
            self._counters['commands'] += 1
            handler = self._COMMANDS.get(msg.command)
            result = handler(self, params, out) if handler else D.MAV_RESULT_UNSUPPORTED
            self._commands.append(CommandRecord(msg.command, params, self._now(),
                                                self._counters['set_attitude_target'], result))
        out.append(self._tx_mav.command_ack_encode(msg.command, result, 0, 0,
                                                   msg.get_srcSystem(), msg.get_srcComponent()))
        return out

    def _on_command_int(self, msg):
        if not self._for_us(msg):
            return []
        return [self._tx_mav.command_ack_encode(msg.command, D.MAV_RESULT_UNSUPPORTED, 0, 0,
                                                msg.get_srcSystem(), msg.get_srcComponent())]

    def _on_param_request_read(self, msg):
        if not self._for_us(msg):
            return []
        names = sorted(PARAMS)
        with self._lock:
            self._counters['param_messages'] += 1
            if msg.param_index >= 0:
                name = names[msg.param_index] if msg.param_index < len(names) else None
            else:
                name = _text(msg).rstrip('\0')
            return [self._param_value(name)] if name in PARAMS else []

    def _on_param_request_list(self, msg):
        if not self._for_us(msg):
            return []
        with self._lock:
            self._counters['param_messages'] += 1
            return [self._param_value(name) for name in sorted(PARAMS)]

    def _on_param_set(self, msg):
        """As PX4's mavlink_parameters.cpp: unknown name or a different type -> an INFO
        STATUSTEXT and nothing set, no PARAM_VALUE; else set (bytewise) and echo."""
        if not self._for_us(msg):
            return []
        name = _text(msg).rstrip('\0')
        out = []
        with self._lock:
            self._counters['param_messages'] += 1
            if name not in PARAMS:
                self._say(out, INFO, f'[pm] unknown param: {name}')
            elif msg.param_type != PARAMS[name][1]:
                self._say(out, INFO, f'[pm] param types mismatch param: {name}')
            else:
                self._apply_param(name, _param_from_wire(msg.param_value, msg.param_type))
                out.append(self._param_value(name))
        return out

    _HANDLERS = {'HEARTBEAT': _on_heartbeat, 'SET_ATTITUDE_TARGET': _on_set_attitude_target,
                 'COMMAND_LONG': _on_command_long, 'COMMAND_INT': _on_command_int,
                 'PARAM_REQUEST_READ': _on_param_request_read,
                 'PARAM_REQUEST_LIST': _on_param_request_list, 'PARAM_SET': _on_param_set}

    # ----- commands (lock held; each returns the MAV_RESULT, reasons go to ``out``) ----------
    def _cmd_arm_disarm(self, p, out):
        force = p[1] == FORCE_MAGIC
        if p[0] == 1.0:
            return self._arm(force, out)
        if p[0] != 0.0:
            return D.MAV_RESULT_DENIED
        if self._armed and not force and not self._landed:
            self._say(out, CRIT, 'Disarming denied: not landed')
            return D.MAV_RESULT_TEMPORARILY_REJECTED
        if self._armed:
            self._disarm(out)
        return D.MAV_RESULT_ACCEPTED

    def _cmd_set_mode(self, p, out):
        """DO_SET_MODE: param1 base mode (custom bit), param2 main mode, param3 sub mode."""
        if not int(p[0]) & D.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or not (
                0 <= p[1] <= 255 and 0 <= p[2] <= 255):
            return D.MAV_RESULT_DENIED
        name = PX4.mode_name(int(p[1]) << 16 | int(p[2]) << 24)
        if name not in PX4_MODES:
            return D.MAV_RESULT_DENIED
        if name == self._mode:
            return D.MAV_RESULT_ACCEPTED
        if name not in COMMANDABLE:
            why = 'no manual control' if name not in ('AUTO.MISSION', 'AUTO.READY') \
                else 'not emulated'
            self._say(out, CRIT, f'Switching to {name} denied: {why}')
            return D.MAV_RESULT_TEMPORARILY_REJECTED
        if name == 'OFFBOARD' and not self._offboard_signal(self._now()):
            self._say(out, CRIT, 'Switching to Offboard denied: no offboard signal')
            return D.MAV_RESULT_TEMPORARILY_REJECTED
        if name == 'AUTO.TAKEOFF':
            self._takeoff_z = self._params['MIS_TAKEOFF_ALT']
        self._set_mode(name, out, why='commanded')
        return D.MAV_RESULT_ACCEPTED

    def _cmd_takeoff(self, p, out):
        """NAV_TAKEOFF: param7 = altitude AMSL [m] (NaN: MIS_TAKEOFF_ALT above home); climbs
        where it is (param5/6 latitude/longitude are not used)."""
        if not self._armed:
            self._say(out, CRIT, 'Takeoff denied: vehicle not armed')
            return D.MAV_RESULT_TEMPORARILY_REJECTED
        z = self._params['MIS_TAKEOFF_ALT'] if math.isnan(p[6]) else p[6] - self.home_amsl_m
        if not math.isfinite(z):
            return D.MAV_RESULT_DENIED
        self._takeoff_z = z
        self._set_mode('AUTO.TAKEOFF', out, why='NAV_TAKEOFF')
        return D.MAV_RESULT_ACCEPTED

    def _cmd_land(self, p, out):
        self._set_mode('AUTO.LAND', out, why='NAV_LAND')
        return D.MAV_RESULT_ACCEPTED

    def _cmd_message_interval(self, p, out):
        """SET_MESSAGE_INTERVAL: param1 message id, param2 interval [us] (-1 stop, 0 default)."""
        msg_id, interval_us = int(p[0]), p[1]
        if msg_id not in STREAMS:
            return D.MAV_RESULT_UNSUPPORTED
        if interval_us == -1.0:
            self._streams.pop(msg_id, None)
            return D.MAV_RESULT_ACCEPTED
        if not (math.isfinite(interval_us) and interval_us >= 0.0):
            return D.MAV_RESULT_DENIED
        period = 1.0 / STREAMS[msg_id] if interval_us == 0.0 else interval_us * 1e-6
        period = max(period, 1.0 / self.rate_hz)
        entry = self._streams.get(msg_id)
        if entry is None:
            self._streams[msg_id] = [period, self._steps / self.rate_hz]
        else:
            entry[0] = period
        return D.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, p, out):
        msg_id = int(p[0])
        if msg_id not in STREAMS:
            return D.MAV_RESULT_UNSUPPORTED
        out.append(self._message(msg_id, self._steps / self.rate_hz))
        return D.MAV_RESULT_ACCEPTED

    _COMMANDS = {D.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
                 D.MAV_CMD_DO_SET_MODE: _cmd_set_mode, D.MAV_CMD_NAV_TAKEOFF: _cmd_takeoff,
                 D.MAV_CMD_NAV_LAND: _cmd_land,
                 D.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_message_interval,
                 D.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message}


# ---------------------------------------------------------------------------------------------
# Command line


def _param_arg(text):
    name, sep, value = text.partition('=')
    if not sep:
        msg = f'expected NAME=VALUE, got {text!r}'
        raise argparse.ArgumentTypeError(msg)
    try:
        number = float(value)
    except ValueError:
        msg = f'{name}: {value!r} is not a number'
        raise argparse.ArgumentTypeError(msg) from None
    if name in PARAMS and PARAMS[name][1] == INT32 and number.is_integer():
        number = int(number)
    return name, number


def main(argv=None):
    """``python -m quad_fntsmc.mavlink.px4_emulator --port 14540``: run until Ctrl-C."""
    parser = argparse.ArgumentParser(
        prog='python -m quad_fntsmc.mavlink.px4_emulator',
        description='An emulated PX4 quadrotor (no estimator, the true state is sent) that '
                    'sends MAVLink 2 to 127.0.0.1:PORT like PX4 SITL\'s offboard link; connect '
                    'the bridge with udpin:127.0.0.1:PORT.')
    parser.add_argument('--port', type=int, default=14540, help='client UDP port (14540)')
    parser.add_argument('--system-id', type=int, default=1)
    parser.add_argument('--ready-after', type=float, default=2.0,
                        help='seconds until the pre-arm checks pass (2)')
    parser.add_argument('--home-amsl', type=float, default=488.0, help='home altitude [m]')
    parser.add_argument('--hover-thrust', type=float, default=0.5,
                        help='the vehicle\'s hover throttle = MPC_THR_HOVER (0.5)')
    parser.add_argument('--param', type=_param_arg, action='append', default=[],
                        metavar='NAME=VALUE', help=f'parameter override; known: {sorted(PARAMS)}')
    args = parser.parse_args(argv)
    try:
        emulator = Px4Emulator(client_port=args.port, system_id=args.system_id,
                               ready_after_s=args.ready_after, home_amsl_m=args.home_amsl,
                               hover_thrust=args.hover_thrust, params=dict(args.param))
        emulator.start()
    except (ConfigError, LinkError) as exc:
        print(f'px4-emulator: {exc}', file=sys.stderr)
        return 2
    _stderr_log(f'sending to 127.0.0.1:{args.port} from port {emulator.port} (system '
                f'{args.system_id}); Ctrl-C stops')
    shown = 0
    try:
        while True:
            time.sleep(0.2)
            texts = emulator.statustexts
            for item in texts[shown:]:
                _stderr_log(f'STATUSTEXT {item.text}')
            shown = len(texts)
    except KeyboardInterrupt:
        pass
    finally:
        emulator.stop()
    return 0


if __name__ == '__main__':
    sys.exit(main())
