"""The controller registry and the Python API around the compiled controller halves.

``make_controller(name, vehicle)`` returns a cascade (position half + attitude half) with
``update(t, state, ref) -> Command``; ``make_position_controller`` and
``make_attitude_controller`` return the halves alone, as the ROS nodes use them; an attitude half
also has ``rates(t, state, setpoint) -> RatesCommand`` (thrust + body rates for an autopilot's
rate loop; fntsmc family and pid, see :data:`RATE_OUTPUT_NAMES`). Names:

- ``fntsmc_rbfnn``: FNTSMC position and attitude loops with the online RBFNN estimators;
- ``fntsmc``: the same laws and gains with the networks switched off;
- ``pid``: PX4-style cascaded PID; ``se3``: Lee et al.'s geometric controller.

Default gains come from ``config/gains_<family>.yaml``; ``gains=`` overrides any subset. Each
``update`` takes its own ``dt`` from ``t`` (the first call uses the nominal period), clamped to
[DT_MIN, DT_MAX].
"""

import math

import numba
import numpy as np

from quad_fntsmc.core import fntsmc, layout as L, pid, schedule, se3
from quad_fntsmc.core.config import find_config_file, load_yaml
from quad_fntsmc.core.gains import validate_gains
from quad_fntsmc.core.mathutil import JIT
from quad_fntsmc.core.types import AttitudeSetpoint, Command, PositionInfo, RatesCommand
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError

CONTROLLER_NAMES = ('fntsmc_rbfnn', 'fntsmc', 'pid', 'se3')
KIND = {'fntsmc_rbfnn': 0, 'fntsmc': 1, 'pid': 2, 'se3': 3}
"""Integer id of each controller inside the compiled kernels."""

_MODULES = {'fntsmc_rbfnn': fntsmc, 'fntsmc': fntsmc, 'pid': pid, 'se3': se3}
_GAIN_FILES = {'fntsmc_rbfnn': 'gains_fntsmc.yaml', 'fntsmc': 'gains_fntsmc.yaml',
               'pid': 'gains_pid.yaml', 'se3': 'gains_se3.yaml'}
_FORCED = {'fntsmc': fntsmc.VARIANT_OVERRIDES['fntsmc']}
"""Gains a controller name pins (``fntsmc`` is ``fntsmc_rbfnn`` with the networks off)."""

HALVES = ('position', 'attitude')
DT_MIN = 1e-4
"""Smallest dt [s] an update integrates with (also used when t does not advance)."""
DT_MAX = 0.05
"""Largest dt [s]: a longer gap (a stall) is not integrated as one huge step."""


# ---------------------------------------------------------------------------------------------
# compiled dispatch: one entry point per half, selected by the controller kind
@numba.njit(**JIT)
def position_step(kind, dt, meas, ref, params, mem, attsp, pinfo):
    """Run the position half of controller ``kind`` (see :data:`KIND`)."""
    if kind == 2:
        pid.position_step(dt, meas, ref, params, mem, attsp, pinfo)
    elif kind == 3:
        se3.position_step(dt, meas, ref, params, mem, attsp, pinfo)
    else:
        fntsmc.position_step(dt, meas, ref, params, mem, attsp, pinfo)


@numba.njit(**JIT)
def attitude_step(kind, dt, meas, attsp, params, mem, out):
    """Run the attitude half of controller ``kind`` (see :data:`KIND`)."""
    if kind == 2:
        pid.attitude_step(dt, meas, attsp, params, mem, out)
    elif kind == 3:
        se3.attitude_step(dt, meas, attsp, params, mem, out)
    else:
        fntsmc.attitude_step(dt, meas, attsp, params, mem, out)


@numba.njit(**JIT)
def attitude_rates_step(kind, dt, meas, attsp, params, mem, rout):
    """Run the rates output of the attitude half of controller ``kind`` (fntsmc family or pid;
    se3 has none: invalid output, zero rates, thrust 0)."""
    if kind == 2:
        pid.attitude_rates_step(dt, meas, attsp, params, mem, rout)
    elif kind == 3:
        for k in range(L.RATES_OUT_SIZE):
            rout[k] = 0.0
    else:
        fntsmc.attitude_rates_step(dt, meas, attsp, params, mem, rout)


RATE_OUTPUT_NAMES = ('fntsmc_rbfnn', 'fntsmc', 'pid')
"""Controllers whose attitude half has a rates output (:meth:`AttitudeController.rates`)."""


# ---------------------------------------------------------------------------------------------
def _check_name(name):
    if name not in KIND:
        msg = f'unknown controller {name!r}; known: {", ".join(CONTROLLER_NAMES)}'
        raise ConfigError(msg)


def _merge(base, over):
    """Nested merge of mappings (``over`` wins); arrays and scalars are replaced whole."""
    out = dict(base)
    for key, value in (over or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def load_default_gains(name):
    """Default gains of controller ``name`` as ``{'position': {...}, 'attitude': {...}}``."""
    _check_name(name)
    path = find_config_file(_GAIN_FILES[name])
    data = load_yaml(path)
    for half in HALVES:
        if not isinstance(data.get(half), dict):
            msg = f'{path}: missing section {half!r}'
            raise ConfigError(msg)
    return _merge({h: data[h] for h in HALVES}, _FORCED.get(name))


def groups(name, half):
    """The gain groups (name -> GainGroup) of one half of controller ``name``."""
    _check_name(name)
    mod = _MODULES[name]
    return mod.POSITION_GROUPS if half == 'position' else mod.ATTITUDE_GROUPS


def validate_controller_gains(name, gains=None):
    """Validated complete gains ``{'position': ..., 'attitude': ...}`` (defaults + overrides)."""
    _check_name(name)
    gains = dict(gains or {})
    unknown = sorted(set(gains) - set(HALVES))
    if unknown:
        msg = f'{name}: unknown gain section(s) {unknown}; expected position/attitude'
        raise ConfigError(msg)
    merged = _merge(load_default_gains(name), _merge(gains, _FORCED.get(name)))
    out = {half: validate_gains(groups(name, half), merged[half]) for half in HALVES}
    check = getattr(_MODULES[name], 'check_cascade', None)
    if check is not None:
        check(out['position'], out['attitude'])
    return out


class _Half:
    """Common machinery of a controller half: gains, packed params, memory, dt from t."""

    half = ''

    def __init__(self, name, vehicle=None, gains=None, rate_hz=500.0):
        _check_name(name)
        self.name = name
        self.kind = KIND[name]
        self.vehicle = vehicle if vehicle is not None else VehicleParams()
        if not isinstance(self.vehicle, VehicleParams):
            msg = f'vehicle must be a VehicleParams, got {type(self.vehicle).__name__}'
            raise ConfigError(msg)
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            msg = f'rate_hz: {rate_hz!r} must be a positive number [Hz]'
            raise ConfigError(msg)
        self.dt_nominal = 1.0 / rate_hz
        self._module = _MODULES[name]
        self.groups = groups(name, self.half)
        self._defaults = load_default_gains(name)[self.half]
        self.gains = self.effective_gains = self.schedule = None
        self.params = None
        self.mem = None
        self.set_gains(gains or {})
        self._t_prev = None

    # gains ------------------------------------------------------------------------------------
    def validate(self, gains):
        """Validate ``gains`` (any subset, merged onto the current gains): returns the full set.

        Raises ConfigError with the reason; nothing is applied.
        """
        base = self.gains if self.gains is not None else self._defaults
        forced = (_FORCED.get(self.name) or {}).get(self.half)
        merged = _merge(_merge(base, gains), forced)
        return validate_gains(self.groups, merged)

    def set_gains(self, gains):
        """Validate then apply ``gains`` atomically (a bad set raises and changes nothing).

        ``gains`` holds the configured values; the packed ones are scheduled from the vehicle
        and the rate (core/schedule.py): ``effective_gains`` and ``schedule`` (ratio r, and for
        the attitude half its phase margin and crossover) say what runs.
        """
        valid = self.validate(gains)
        effective, info = schedule.apply(self.name, self.half, valid, self.vehicle,
                                         1.0 / self.dt_nominal)
        params = self._pack(effective)
        mem_size = self._mem_size()
        self.gains, self.effective_gains, self.schedule, self.params = valid, effective, info, \
            params
        if self.mem is None:
            self.mem = np.zeros(mem_size)

    def reset(self):
        """Forget all internal state (weights, filters, integrators) and the time base."""
        self.mem[:] = 0.0
        self._t_prev = None

    def _dt(self, t):
        t = float(t)
        if self._t_prev is None or not math.isfinite(t):
            dt = self.dt_nominal
        else:
            dt = min(max(t - self._t_prev, DT_MIN), DT_MAX)
        if math.isfinite(t):
            self._t_prev = t
        return dt


class PositionController(_Half):
    """Position half: ``update(t, state, ref) -> (AttitudeSetpoint, PositionInfo)``."""

    half = 'position'

    def _pack(self, gains):
        return self._module.pack_position(gains, self.vehicle)

    def _mem_size(self):
        return self._module.POSITION_MEM_SIZE

    def __init__(self, name, vehicle=None, gains=None, rate_hz=500.0):
        self._meas = np.zeros(L.MEAS_SIZE)
        self._ref = np.zeros(L.REF_SIZE)
        self._attsp = np.zeros(L.ATTSP_SIZE)
        self._pinfo = np.zeros(L.PINFO_SIZE)
        super().__init__(name, vehicle, gains, rate_hz)

    def update(self, t, state, ref, adapt=True):
        """One step at time ``t`` [s]: state and reference in, attitude setpoint out."""
        state.to_meas(adapt, self._meas)
        ref.to_array(self._ref)
        position_step(self.kind, self._dt(t), self._meas, self._ref, self.params, self.mem,
                      self._attsp, self._pinfo)
        return AttitudeSetpoint.from_array(self._attsp), PositionInfo.from_array(self._pinfo)


class AttitudeController(_Half):
    """Attitude half: ``update(t, state, attitude_setpoint) -> Command`` (thrust + torque), or
    ``rates(t, state, attitude_setpoint) -> RatesCommand`` (thrust + body rates, for an
    autopilot's rate loop). Both share the half's memory and time base."""

    half = 'attitude'

    def _pack(self, gains):
        return self._module.pack_attitude(gains, self.vehicle)

    def _mem_size(self):
        return self._module.ATTITUDE_MEM_SIZE

    def __init__(self, name, vehicle=None, gains=None, rate_hz=500.0):
        self._meas = np.zeros(L.MEAS_SIZE)
        self._attsp = np.zeros(L.ATTSP_SIZE)
        self._out = np.zeros(L.OUT_SIZE)
        self._rout = np.zeros(L.RATES_OUT_SIZE)
        super().__init__(name, vehicle, gains, rate_hz)

    def update(self, t, state, setpoint, adapt=True):
        """One step at time ``t`` [s]: state and attitude setpoint in, thrust + torque out."""
        state.to_meas(adapt, self._meas)
        setpoint.to_array(self._attsp)
        attitude_step(self.kind, self._dt(t), self._meas, self._attsp, self.params, self.mem,
                      self._out)
        return Command.from_array(self._out)

    def rates(self, t, state, setpoint, adapt=True):
        """One step at time ``t`` [s]: state and attitude setpoint in, thrust [N] + body-rate
        command [rad/s, FLU] out (check ``.valid``). Raises ConfigError for se3 (no rates output).
        """
        if self.name not in RATE_OUTPUT_NAMES:
            names = ', '.join(RATE_OUTPUT_NAMES[:-1]) + ' or ' + RATE_OUTPUT_NAMES[-1]
            msg = f'{self.name} has no rate output (use {names}); its attitude half commands torque'
            raise ConfigError(msg)
        state.to_meas(adapt, self._meas)
        setpoint.to_array(self._attsp)
        attitude_rates_step(self.kind, self._dt(t), self._meas, self._attsp, self.params,
                            self.mem, self._rout)
        return RatesCommand.from_array(self._rout)


class CascadeController:
    """Position half + attitude half, as one controller (``update(t, state, ref) -> Command``).

    The position half runs at ``position_rate_hz`` (every call when None), the attitude half at
    every call.
    """

    def __init__(self, name, vehicle=None, gains=None, rate_hz=500.0, position_rate_hz=None):
        gains = dict(gains or {})
        unknown = sorted(set(gains) - set(HALVES))
        if unknown:
            msg = f'{name}: unknown gain section(s) {unknown}; expected position/attitude'
            raise ConfigError(msg)
        self.name = name
        self.position = PositionController(name, vehicle, gains.get('position'),
                                           position_rate_hz or rate_hz)
        self.attitude = AttitudeController(name, vehicle, gains.get('attitude'), rate_hz)
        check = getattr(_MODULES[name], 'check_cascade', None)
        if check is not None:
            check(self.position.gains, self.attitude.gains)
        self._pos_period = None if position_rate_hz is None else 1.0 / position_rate_hz
        self._t_next_pos = None
        self.setpoint = None
        self.info = None

    @property
    def vehicle(self):
        """The controller's nominal vehicle."""
        return self.position.vehicle

    def reset(self):
        """Forget all internal state."""
        self.position.reset()
        self.attitude.reset()
        self._t_next_pos = None
        self.setpoint = None

    def update(self, t, state, ref, adapt=True):
        """One control step at time ``t`` [s]; returns the Command (check ``.valid``)."""
        due = self.setpoint is None or self._pos_period is None or t >= self._t_next_pos - 1e-9
        if due:
            self.setpoint, self.info = self.position.update(t, state, ref, adapt)
            if self._pos_period is not None:
                self._t_next_pos = (t if self._t_next_pos is None else self._t_next_pos) + \
                    self._pos_period
        return self.attitude.update(t, state, self.setpoint, adapt)


def make_controller(name, vehicle=None, gains=None, rate_hz=500.0, position_rate_hz=None):
    """A cascade controller by name (see module docstring); ``gains`` overrides the defaults."""
    return CascadeController(name, vehicle, gains, rate_hz, position_rate_hz)


def make_position_controller(name, vehicle=None, gains=None, rate_hz=100.0):
    """The position half alone (as the position_controller node runs it)."""
    return PositionController(name, vehicle, gains, rate_hz)


def make_attitude_controller(name, vehicle=None, gains=None, rate_hz=500.0):
    """The attitude half alone (as the attitude_controller node runs it)."""
    return AttitudeController(name, vehicle, gains, rate_hz)
