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
from numba import types
from numba.extending import overload

from quad_fntsmc.core import fntsmc, layout as L, pid, schedule, se3
from quad_fntsmc.core.config import find_config_file, load_yaml
from quad_fntsmc.core.gains import validate_gains
from quad_fntsmc.core.mathutil import JIT
from quad_fntsmc.core.types import (AttitudeSetpoint, Command, PositionInfo, RatesCommand,
                                    Reference, State, command_from_out)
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
class Kind:
    """A controller kind (:data:`KIND`) that the compiled kernels see as a constant.

    Passed for ``kind`` to :func:`position_step`, :func:`attitude_step`,
    :func:`attitude_rates_step`, :func:`cascade_step` or ``sim.simulate_one``, numba types it as
    ``Literal[int]``: the kernel is compiled with that controller's half only (a plain int
    compiles every controller's branch: a cold hover sim compiled 45 CPU s instead of 25, see
    README, Start-up). Same values either way.
    """

    __slots__ = ('value', '_numba_type_')

    def __init__(self, value):
        self.value = int(value)
        self._numba_type_ = types.IntegerLiteral(self.value)

    def __index__(self):
        return self.value

    __int__ = __index__

    def __repr__(self):
        return f'Kind({self.value})'


KERNEL_KIND = {name: Kind(KIND['fntsmc_rbfnn'] if name == 'fntsmc' else k)
               for name, k in KIND.items()}
"""The :class:`Kind` to pass to the kernels for each controller name (``fntsmc`` runs the
``fntsmc_rbfnn`` code with the networks off by its gains: one compiled kernel for both)."""


def _family(kind):
    return pid if kind == 2 else (se3 if kind == 3 else fntsmc)


def position_step_of(kind, dt, meas, ref, params, mem, attsp, pinfo):
    """:func:`position_step` for compiled callers, without a compiled level of its own (numba
    compiles every ``njit`` level on its own, callees included: one level less is less
    compilation). From Python (or with ``NUMBA_DISABLE_JIT``) it dispatches at run time."""
    _family(int(kind)).position_step(dt, meas, ref, params, mem, attsp, pinfo)


def attitude_step_of(kind, dt, meas, attsp, params, mem, out):
    """:func:`attitude_step` for compiled callers (see :func:`position_step_of`)."""
    _family(int(kind)).attitude_step(dt, meas, attsp, params, mem, out)


def attitude_rates_step_of(kind, dt, meas, attsp, params, mem, rout):
    """:func:`attitude_rates_step` for compiled callers (see :func:`position_step_of`)."""
    if int(kind) == 3:
        rout[:] = 0.0
    else:
        _family(int(kind)).attitude_rates_step(dt, meas, attsp, params, mem, rout)


# a literal kind (Kind) compiles its controller's half alone, any other integer every branch
@overload(position_step_of, prefer_literal=True, inline='always')
def _ol_position_step_of(kind, dt, meas, ref, params, mem, attsp, pinfo):
    if isinstance(kind, types.IntegerLiteral):
        step = _family(kind.literal_value).position_step

        def one(kind, dt, meas, ref, params, mem, attsp, pinfo):
            step(dt, meas, ref, params, mem, attsp, pinfo)
        return one

    def every(kind, dt, meas, ref, params, mem, attsp, pinfo):
        if kind == 2:
            pid.position_step(dt, meas, ref, params, mem, attsp, pinfo)
        elif kind == 3:
            se3.position_step(dt, meas, ref, params, mem, attsp, pinfo)
        else:
            fntsmc.position_step(dt, meas, ref, params, mem, attsp, pinfo)
    return every


@overload(attitude_step_of, prefer_literal=True, inline='always')
def _ol_attitude_step_of(kind, dt, meas, attsp, params, mem, out):
    if isinstance(kind, types.IntegerLiteral):
        step = _family(kind.literal_value).attitude_step

        def one(kind, dt, meas, attsp, params, mem, out):
            step(dt, meas, attsp, params, mem, out)
        return one

    def every(kind, dt, meas, attsp, params, mem, out):
        if kind == 2:
            pid.attitude_step(dt, meas, attsp, params, mem, out)
        elif kind == 3:
            se3.attitude_step(dt, meas, attsp, params, mem, out)
        else:
            fntsmc.attitude_step(dt, meas, attsp, params, mem, out)
    return every


@overload(attitude_rates_step_of, prefer_literal=True, inline='always')
def _ol_attitude_rates_step_of(kind, dt, meas, attsp, params, mem, rout):
    if isinstance(kind, types.IntegerLiteral):
        if kind.literal_value == 3:
            def none(kind, dt, meas, attsp, params, mem, rout):
                for k in range(L.RATES_OUT_SIZE):
                    rout[k] = 0.0
            return none
        step = _family(kind.literal_value).attitude_rates_step

        def one(kind, dt, meas, attsp, params, mem, rout):
            step(dt, meas, attsp, params, mem, rout)
        return one

    def every(kind, dt, meas, attsp, params, mem, rout):
        if kind == 2:
            pid.attitude_rates_step(dt, meas, attsp, params, mem, rout)
        elif kind == 3:
            for k in range(L.RATES_OUT_SIZE):
                rout[k] = 0.0
        else:
            fntsmc.attitude_rates_step(dt, meas, attsp, params, mem, rout)
    return every


@numba.njit(**JIT)
def position_step(kind, dt, meas, ref, params, mem, attsp, pinfo):
    """Run the position half of controller ``kind`` (see :data:`KIND`, :class:`Kind`)."""
    position_step_of(kind, dt, meas, ref, params, mem, attsp, pinfo)


@numba.njit(**JIT)
def attitude_step(kind, dt, meas, attsp, params, mem, out):
    """Run the attitude half of controller ``kind`` (see :data:`KIND`, :class:`Kind`)."""
    attitude_step_of(kind, dt, meas, attsp, params, mem, out)


@numba.njit(**JIT)
def attitude_rates_step(kind, dt, meas, attsp, params, mem, rout):
    """Run the rates output of the attitude half of controller ``kind`` (fntsmc family or pid;
    se3 has none: invalid output, zero rates, thrust 0)."""
    attitude_rates_step_of(kind, dt, meas, attsp, params, mem, rout)


# the cascade's work array: the halves' kernel buffers and the cascade's setpoint and info, one
# float64 array (offsets below) so that one compiled call runs a whole cascade step
W_PMEAS = 0
W_REF = W_PMEAS + L.MEAS_SIZE
W_PSP = W_REF + L.REF_SIZE
W_PINFO = W_PSP + L.ATTSP_SIZE
W_AMEAS = W_PINFO + L.PINFO_SIZE
W_ASP = W_AMEAS + L.MEAS_SIZE
W_AOUT = W_ASP + L.ATTSP_SIZE
W_SP = W_AOUT + L.OUT_SIZE
W_INFO = W_SP + L.ATTSP_SIZE
W_CLOCK_P = W_INFO + L.PINFO_SIZE
W_CLOCK_A = W_CLOCK_P + 2
W_CTL = W_CLOCK_A + 2
W_SIZE = W_CTL + 3
"""After the buffers: each half's clock (``_Half._clock``: last finite t [s], NaN before the
first; nominal dt [s]), then the three offsets into the cascade's ``ctl`` array (position params,
position memory, attitude params, attitude memory, back to back) where the position memory,
the attitude params and the attitude memory begin."""


@numba.njit(**JIT)
def _fill_meas(meas, sv, adapt):
    """meas[P, V, Q, W] = sv (a State's 13 values); meas[ADAPT] = adapt."""
    for k in range(13):
        meas[k] = sv[k]
    meas[L.ADAPT] = adapt


@numba.njit(**JIT)
def _clock_dt(work, i, t):
    """dt [s] of a half at ``t`` [s] from its clock ``work[i:i + 2]``
    (last finite t, NaN before the first; nominal dt); the clock keeps ``t`` when finite."""
    t_prev = work[i]
    if np.isnan(t_prev) or not np.isfinite(t):
        dt = work[i + 1]
    else:
        dt = min(max(t - t_prev, DT_MIN), DT_MAX)
    if np.isfinite(t):
        work[i] = t
    return dt


@numba.njit(**JIT)
def cascade_step(kind, run_position, t, adapt, sv, rv, work, ctl):
    """One step at ``t`` [s] of a cascade of controller ``kind`` on the work array (``W_*``
    offsets), as the halves' own ``update`` calls would run it, in one call.

    ``sv``: the state's 13 values (layout P, V, Q, W: a State's private array), ``rv``: the
    reference (layout.REF_SIZE: a Reference's), ``adapt``: 1.0 / 0.0; ``ctl``: the halves'
    params and memory back to back (offsets at ``W_CTL``). When ``run_position``, the position
    half steps on its own clock (``W_CLOCK_P``) and its setpoint and info are copied to the
    cascade's (W_SP, W_INFO). The attitude half then steps on its clock (``W_CLOCK_A``) on the
    cascade's setpoint (valid flag as 1.0 / 0.0, as AttitudeSetpoint carries it) into W_AOUT.
    """
    o1 = int(work[W_CTL])
    o2 = int(work[W_CTL + 1])
    o3 = int(work[W_CTL + 2])
    pmeas = work[W_PMEAS:W_PMEAS + L.MEAS_SIZE]
    psp = work[W_PSP:W_PSP + L.ATTSP_SIZE]
    pinfo = work[W_PINFO:W_PINFO + L.PINFO_SIZE]
    ameas = work[W_AMEAS:W_AMEAS + L.MEAS_SIZE]
    asp = work[W_ASP:W_ASP + L.ATTSP_SIZE]
    aout = work[W_AOUT:W_AOUT + L.OUT_SIZE]
    sp = work[W_SP:W_SP + L.ATTSP_SIZE]
    info = work[W_INFO:W_INFO + L.PINFO_SIZE]
    if run_position:
        _fill_meas(pmeas, sv, adapt)
        dt_p = _clock_dt(work, W_CLOCK_P, t)
        position_step_of(kind, dt_p, pmeas, rv, ctl[:o1], ctl[o1:o2], psp, pinfo)
        for k in range(L.ATTSP_SIZE):
            sp[k] = psp[k]
        for k in range(L.PINFO_SIZE):
            info[k] = pinfo[k]
    _fill_meas(ameas, sv, adapt)
    for k in range(L.ATTSP_SIZE):
        asp[k] = sp[k]
    asp[L.SP_VALID] = 1.0 if sp[L.SP_VALID] > 0.5 else 0.0
    dt_a = _clock_dt(work, W_CLOCK_A, t)
    attitude_step_of(kind, dt_a, ameas, asp, ctl[o2:o3], ctl[o3:], aout)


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
        self._clock = np.array([np.nan, self.dt_nominal])
        """Time base: the last finite t [s] of an update (NaN before the first) and the nominal
        dt [s] (a cascade's work array holds it, see ``W_CLOCK_P``)."""
        self._module = _MODULES[name]
        self.groups = groups(name, self.half)
        self._defaults = load_default_gains(name)[self.half]
        self.gains = self.effective_gains = self.schedule = None
        self.params = None
        self.mem = None
        self.set_gains(gains or {})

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
        if self.params is not None and self.params.shape == params.shape:
            self.params[:] = params     # in place: a cascade's kernel reads a view of it
            params = self.params
        self.gains, self.effective_gains, self.schedule, self.params = valid, effective, info, \
            params
        if self.mem is None:
            self.mem = np.zeros(mem_size)

    def reset(self):
        """Forget all internal state (weights, filters, integrators) and the time base."""
        self.mem[:] = 0.0
        self._t_prev = None

    @property
    def _t_prev(self):
        """The last finite t [s] of an update, None before the first."""
        t = self._clock.item(0)
        return None if math.isnan(t) else t

    @_t_prev.setter
    def _t_prev(self, t):
        self._clock[0] = np.nan if t is None else t

    def _dt(self, t):
        """dt [s] of an update at ``t`` [s] (the cascade's kernel computes it the same way)."""
        return _clock_dt(self._clock, 0, float(t))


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
        self._module.position_step(self._dt(t), self._meas, self._ref, self.params, self.mem,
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
        self._module.attitude_step(self._dt(t), self._meas, self._attsp, self.params, self.mem,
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
        self._module.attitude_rates_step(self._dt(t), self._meas, self._attsp, self.params,
                                         self.mem, self._rout)
        return RatesCommand.from_array(self._rout)


class CascadeController:
    """Position half + attitude half, as one controller (``update(t, state, ref) -> Command``).

    The position half runs at ``position_rate_hz`` (every call when None), the attitude half at
    every call. ``setpoint`` (AttitudeSetpoint) and ``info`` (PositionInfo) are the position
    half's latest outputs (None before the first update; ``reset`` clears ``setpoint``).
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
        # the halves' kernel buffers become views of one work array (cascade_step runs on it)
        self._work = w = np.zeros(W_SIZE)
        pos, att = self.position, self.attitude
        pos._meas, pos._ref = w[W_PMEAS:W_REF], w[W_REF:W_PSP]
        pos._attsp, pos._pinfo = w[W_PSP:W_PINFO], w[W_PINFO:W_AMEAS]
        att._meas, att._attsp, att._out = w[W_AMEAS:W_ASP], w[W_ASP:W_AOUT], w[W_AOUT:W_SP]
        for half, at in ((pos, W_CLOCK_P), (att, W_CLOCK_A)):
            w[at:at + 2] = half._clock
            half._clock = w[at:at + 2]
        # the halves' params and memory become views of one array (set_gains and reset write
        # them in place)
        parts = (pos.params, pos.mem, att.params, att.mem)
        self._ctl = ctl = np.concatenate(parts)
        ends = np.cumsum([p.size for p in parts])
        w[W_CTL:W_CTL + 3] = ends[:3]
        pos.params, pos.mem = ctl[:ends[0]], ctl[ends[0]:ends[1]]
        att.params, att.mem = ctl[ends[1]:ends[2]], ctl[ends[2]:]
        # setpoint / info: an object (set by assignment or the general path) or the work array
        # (W_SP / W_INFO, written by cascade_step; the object is built on first access); the
        # cascade reads its outputs by slicing self._work, never through views kept aside
        self._sp_obj = self._info_obj = None
        self._sp_in_work = self._info_in_work = False

    @property
    def vehicle(self):
        """The controller's nominal vehicle."""
        return self.position.vehicle

    @property
    def setpoint(self):
        """The position half's latest AttitudeSetpoint (None before the first update)."""
        if self._sp_obj is None and self._sp_in_work:
            self._sp_obj = AttitudeSetpoint.from_array(self._work[W_SP:W_INFO])
        return self._sp_obj

    @setpoint.setter
    def setpoint(self, value):
        self._sp_obj = value
        self._sp_in_work = False

    @property
    def info(self):
        """The position half's latest PositionInfo (None before the first update)."""
        if self._info_obj is None and self._info_in_work:
            self._info_obj = PositionInfo.from_array(self._work[W_INFO:W_CLOCK_P])
        return self._info_obj

    @info.setter
    def info(self, value):
        self._info_obj = value
        self._info_in_work = False

    def reset(self):
        """Forget all internal state."""
        self.position.reset()
        self.attitude.reset()
        self._t_next_pos = None
        self.setpoint = None

    def update(self, t, state, ref, adapt=True):
        """One control step at time ``t`` [s]; returns the Command (check ``.valid``).

        A State and a Reference (exact types) take one compiled call (cascade_step) on
        preallocated buffers; anything else goes through the halves' ``update``. Same values.
        """
        due = (self._sp_obj is None and not self._sp_in_work) or self._pos_period is None or \
            t >= self._t_next_pos - 1e-9
        if type(state) is not State or type(ref) is not Reference or \
                not (due or self._sp_in_work):
            return self._update_halves(t, state, ref, adapt, due)
        # the kind as a plain int: numba's dispatch types it in C, a Kind object costs 4 us
        # more per call (the first update then compiles every controller's branch, once)
        cascade_step(self.position.kind, due, float(t), 1.0 if adapt else 0.0, state._c,
                     ref._c, self._work, self._ctl)
        if due:
            self._sp_obj = self._info_obj = None
            self._sp_in_work = self._info_in_work = True
            if self._pos_period is not None:
                self._t_next_pos = (t if self._t_next_pos is None else self._t_next_pos) + \
                    self._pos_period
        return command_from_out(self._work[W_AOUT:W_SP].copy())

    def _update_halves(self, t, state, ref, adapt, due):
        """The general path of :meth:`update`: the halves' own ``update`` (any duck-typed
        state / reference / setpoint)."""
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
