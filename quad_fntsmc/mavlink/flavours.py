"""What differs between autopilots behind the same MAVLink messages: mode numbers, the mode
that obeys SET_ATTITUDE_TARGET, hold and land modes, parameter names, thrust semantics.

ArduCopter (ardupilot.org/copter, ``ArduCopter/mode.h``, ``GCS_Mavlink.cpp``): custom_mode is the
mode number (GUIDED 4, LAND 9, BRAKE 17, ...); SET_ATTITUDE_TARGET is obeyed in GUIDED only and
its thrust field is real normalised thrust only with ``GUID_OPTIONS`` bit 3; the throttle is then
divided by cos(tilt) (angle boost), so the bridge multiplies by it; hover throttle
``MOT_THST_HOVER``, tilt limit ``ANGLE_MAX`` [cdeg]. Hold = BRAKE (it ignores the sticks, unlike
LOITER, whose low throttle stick would descend).

PX4 (docs.px4.io, ``px4_custom_mode.h``, offboard docs): custom_mode = main_mode << 16 |
sub_mode << 24; OFFBOARD is entered only while a setpoint stream is alive (proof of life within
``COM_OF_LOSS_T``), so the stream starts before the mode switch; thrust is normalised
(hover ``MPC_THR_HOVER``), tilt limit ``MPC_TILTMAX_AIR`` [deg]; hold = AUTO.LOITER.
"""

import math
from dataclasses import dataclass
from typing import Optional

from quad_fntsmc.errors import ConfigError

ARDUCOPTER_MODES = {'STABILIZE': 0, 'ACRO': 1, 'ALT_HOLD': 2, 'AUTO': 3, 'GUIDED': 4,
                    'LOITER': 5, 'RTL': 6, 'CIRCLE': 7, 'LAND': 9, 'DRIFT': 11, 'SPORT': 13,
                    'FLIP': 14, 'AUTOTUNE': 15, 'POSHOLD': 16, 'BRAKE': 17, 'THROW': 18,
                    'AVOID_ADSB': 19, 'GUIDED_NOGPS': 20, 'SMART_RTL': 21, 'FLOWHOLD': 22,
                    'FOLLOW': 23, 'ZIGZAG': 24, 'SYSTEMID': 25, 'AUTOROTATE': 26,
                    'AUTO_RTL': 27}
"""ArduCopter mode name -> custom_mode."""

PX4_MODES = {'MANUAL': (1, 0), 'ALTCTL': (2, 0), 'POSCTL': (3, 0), 'AUTO.READY': (4, 1),
             'AUTO.TAKEOFF': (4, 2), 'AUTO.LOITER': (4, 3), 'AUTO.MISSION': (4, 4),
             'AUTO.RTL': (4, 5), 'AUTO.LAND': (4, 6), 'ACRO': (5, 0), 'OFFBOARD': (6, 0),
             'STABILIZED': (7, 0)}
"""PX4 mode name -> (main_mode, sub_mode) of px4_custom_mode.h."""

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1


@dataclass(frozen=True)
class Flavour:
    """One autopilot's conventions (see the module docstring).

    Attributes:
        name: 'ardupilot' | 'px4'.
        offboard_mode: the mode that obeys SET_ATTITUDE_TARGET; hold_mode, land_mode: where the
            bridge hands control back (hold: stop and keep position; land: descend and disarm).
        hover_param: the hover-throttle parameter [0, 1]; tilt_param, tilt_scale: the tilt limit
            parameter and its unit in rad.
        angle_boost: the autopilot divides the thrust field by cos(tilt).
        stream_before_mode: the setpoint stream must run before the mode switch (PX4).
    """

    name: str
    offboard_mode: str
    hold_mode: str
    land_mode: str
    hover_param: str
    tilt_param: str
    tilt_scale: float
    angle_boost: bool
    stream_before_mode: bool

    def mode_name(self, custom_mode: int) -> str:
        """The mode name of a HEARTBEAT's custom_mode ('MODE(n)' for an unknown one)."""
        if self.name == 'ardupilot':
            for name, number in ARDUCOPTER_MODES.items():
                if number == custom_mode:
                    return name
            return f'MODE({custom_mode})'
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or (s == 0 and main != 4)):
                return name
        return f'MODE({main}.{sub})'

    def set_mode_params(self, name: str) -> tuple:
        """The 7 params of MAV_CMD_DO_SET_MODE for mode ``name`` (ConfigError if unknown)."""
        if self.name == 'ardupilot':
            if name not in ARDUCOPTER_MODES:
                msg = f'ArduCopter has no mode {name!r}; known: {sorted(ARDUCOPTER_MODES)}'
                raise ConfigError(msg)
            return (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUCOPTER_MODES[name], 0, 0, 0, 0, 0)
        if name not in PX4_MODES:
            msg = f'PX4 has no mode {name!r}; known: {sorted(PX4_MODES)}'
            raise ConfigError(msg)
        main, sub = PX4_MODES[name]
        return (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub, 0, 0, 0, 0)

    def custom_mode(self, name: str) -> int:
        """The HEARTBEAT custom_mode of mode ``name``."""
        params = self.set_mode_params(name)
        if self.name == 'ardupilot':
            return int(params[1])
        return (int(params[1]) << 16) | (int(params[2]) << 24)

    def normalised_thrust(self, thrust_n: float, weight_n: float, hover: float,
                          tilt_rad: float) -> float:
        """The SET_ATTITUDE_TARGET thrust field for ``thrust_n`` [N] along body z: linear in
        thrust through the hover throttle (``hover`` at thrust = weight), times cos(tilt) where
        the autopilot boosts by 1/cos(tilt); clamped to [0, 1]."""
        value = thrust_n / weight_n * hover
        if self.angle_boost:
            value *= max(math.cos(tilt_rad), 0.0)
        return min(max(value, 0.0), 1.0)


ARDUPILOT = Flavour('ardupilot', offboard_mode='GUIDED', hold_mode='BRAKE',
                    land_mode='LAND', hover_param='MOT_THST_HOVER', tilt_param='ANGLE_MAX',
                    tilt_scale=math.radians(0.01), angle_boost=True, stream_before_mode=False)
PX4 = Flavour('px4', offboard_mode='OFFBOARD', hold_mode='AUTO.LOITER',
              land_mode='AUTO.LAND', hover_param='MPC_THR_HOVER', tilt_param='MPC_TILTMAX_AIR',
              tilt_scale=math.radians(1.0), angle_boost=False, stream_before_mode=True)
FLAVOURS = {'ardupilot': ARDUPILOT, 'px4': PX4}


def flavour_of(heartbeat_autopilot: str, wanted: Optional[str] = None) -> Flavour:
    """The flavour of an autopilot heartbeat ('ardupilot' | 'px4' | 'other', as
    ``link.Heartbeat.autopilot``); ``wanted`` ('ardupilot' | 'px4' | None/'auto') must match it
    (ConfigError naming both otherwise)."""
    found = FLAVOURS.get(heartbeat_autopilot)
    if wanted not in (None, '', 'auto'):
        if wanted not in FLAVOURS:
            msg = f"autopilot: {wanted!r} is not one of ['auto', 'ardupilot', 'px4']"
            raise ConfigError(msg)
        if found is not FLAVOURS[wanted]:
            msg = f'autopilot: expected {wanted}, but the heartbeat says {heartbeat_autopilot}'
            raise ConfigError(msg)
    if found is None:
        msg = ('autopilot: the heartbeat is neither ArduPilot nor PX4; the bridge speaks only '
               'those two')
        raise ConfigError(msg)
    return found
