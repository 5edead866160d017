"""An autopilot-like inner loop for the simulator: fly the plant at the attitude or rates level.

A companion computer commanding PX4 or ArduPilot does not send rotor commands: it sends an
attitude + thrust setpoint (the autopilot's attitude loop runs) or body rates + thrust (only its
rate loop runs). :class:`InnerLoopPlant` puts such an inner loop between a command level and a
:class:`~quad_fntsmc.core.sim.Plant`, built from this project's own PX4-style halves
(:mod:`quad_fntsmc.core.pid`, gains from ``config/gains_pid.yaml``'s ``attitude`` section):

- ``'wrench'``: thrust + torque straight to the plant's mixer (``Plant.step``, no inner loop);
- ``'attitude'``: :func:`pid.attitude_step` (quaternion P + SP_W feed-forward -> rate PID);
- ``'rates'``: :func:`pid.rate_control` towards the commanded body rate (no attitude P and no
  rate limit, as PX4's rate controller takes an offboard rate setpoint).

The inner loop ticks at ``rate_hz`` on its own schedule in physics time (tick k at physics step
``ceil(k P / R)``, P/R the physics / inner-loop rate as a fraction of integers: with 1 kHz
physics and 400 Hz the ticks are 3, 2, 3, 2, ... steps apart), on the **true** state (the
autopilot's own estimate), and mixes its thrust and torque into rotor commands that are held
until its next tick. An optional first-order ``input_lag_s`` (link + scheduling delay) acts on
the incoming setpoint before the inner loop sees it: thrust and body rate low-passed, the
quaternion slerped towards the command, exact per tick (fraction ``1 - exp(-dt/lag)``).

One :meth:`InnerLoopPlant.step` call advances the plant exactly as one ``Plant.step`` call of the
same duration does (physics steps, ``t``, ``steps`` = the noise index), so a lockstep graph at
these levels stays reproducible. Cost: 22 us per 2 ms step at the attitude level, 20 us at the
rates level (1 kHz physics, 400 Hz inner loop, default vehicle, best of 7 x 5000 steps, measured
once on the 2-CPU development machine); a bare ``Plant.step`` of 2 ms costs 11 us there. The
remainder is kernel dispatch (setpoint, tick, mix, one or two advances) and Python bookkeeping.
"""

import math
from fractions import Fraction

import numba
import numpy as np

from quad_fntsmc.core import layout as L
from quad_fntsmc.core import pid
from quad_fntsmc.core.controllers import make_attitude_controller
from quad_fntsmc.core.mathutil import JIT, all_finite
from quad_fntsmc.core.setpoint import safe_output
from quad_fntsmc.core.sim import Plant
from quad_fntsmc.errors import ConfigError

LEVELS = ('wrench', 'attitude', 'rates')
"""Command levels of :meth:`InnerLoopPlant.step`."""
LEVEL_ATTITUDE = 1
LEVEL_RATES = 2
_CODES = {'attitude': LEVEL_ATTITUDE, 'rates': LEVEL_RATES}

# lag-filter state (the setpoint the inner loop sees)
F_INIT = 0                  # 0 after reset -> the first tick starts at the command
F_THRUST = 1                # [N]
F_Q = 2                     # quaternion (4) (x, y, z, w) body->world
F_RATE = 6                  # body rate (3) [rad/s] FLU
FILTER_SIZE = 9

_SLERP_LINEAR = 0.9995
"""Above this |q1 . q2| slerp is replaced by normalised linear interpolation (sin(theta) ~ 0)."""


@numba.njit(**JIT)
def _slerp_towards(filt, cmd, a):
    """Move the quaternion filt[F_Q] the fraction a in (0, 1) of the way to cmd[SP_Q] (the
    shorter way round); result normalised."""
    q0 = L.SP_Q.start
    d = 0.0
    for i in range(4):
        d += filt[F_Q + i] * cmd[q0 + i]
    sgn = 1.0
    if d < 0.0:
        sgn = -1.0
        d = -d
    if d > _SLERP_LINEAR:
        w0 = 1.0 - a
        w1 = a
    else:
        th = math.acos(d)
        s = math.sin(th)
        w0 = math.sin((1.0 - a) * th) / s
        w1 = math.sin(a * th) / s
    n = 0.0
    for i in range(4):
        v = w0 * filt[F_Q + i] + w1 * sgn * cmd[q0 + i]
        filt[F_Q + i] = v
        n += v * v
    n = math.sqrt(n)
    for i in range(4):
        filt[F_Q + i] /= n


@numba.njit(**JIT)
def _lag(dt, lag_s, cmd, filt):
    """First-order lag (time constant lag_s [s], exact over dt [s]) of the setpoint cmd (attsp
    layout) into filt; the first call (filt[F_INIT] == 0) or lag_s == 0 copies it."""
    a = 1.0 if lag_s <= 0.0 or filt[F_INIT] == 0.0 else 1.0 - math.exp(-dt / lag_s)
    if a >= 1.0:
        filt[F_THRUST] = cmd[L.SP_THRUST]
        for i in range(4):
            filt[F_Q + i] = cmd[L.SP_Q.start + i]
        for i in range(3):
            filt[F_RATE + i] = cmd[L.SP_W.start + i]
    else:
        filt[F_THRUST] += a * (cmd[L.SP_THRUST] - filt[F_THRUST])
        _slerp_towards(filt, cmd, a)
        for i in range(3):
            filt[F_RATE + i] += a * (cmd[L.SP_W.start + i] - filt[F_RATE + i])
    filt[F_INIT] = 1.0


@numba.njit(**JIT)
def inner_tick(level, dt, x, cmd, lag_s, filt, params, mem, meas, attsp, out):
    """One inner-loop tick on the true state x: writes out (16,) (thrust, torque), updates the
    lag filter filt (FILTER_SIZE,) and the pid attitude memory mem.

    level: LEVEL_ATTITUDE or LEVEL_RATES; dt [s] since the previous tick; cmd (12,) the incoming
    setpoint (attsp layout; at the rates level SP_W is the commanded rate, SP_Q is ignored);
    params: packed pid attitude params; meas (14,), attsp (12,): scratch.
    """
    for i in range(13):
        meas[i] = x[i]
    meas[L.ADAPT] = 1.0              # armed and flying: the rate integrators run
    _lag(dt, lag_s, cmd, filt)
    if level == LEVEL_RATES:         # no attitude target: track the measured one (bumpless)
        for i in range(4):
            filt[F_Q + i] = x[L.Q.start + i]
    attsp[L.SP_THRUST] = filt[F_THRUST]
    for i in range(4):
        attsp[L.SP_Q.start + i] = filt[F_Q + i]
    for i in range(3):
        attsp[L.SP_W.start + i] = filt[F_RATE + i]
        attsp[L.SP_WDOT.start + i] = 0.0
    attsp[L.SP_VALID] = 1.0
    if level == LEVEL_ATTITUDE:
        pid.attitude_step(dt, meas, attsp, params, mem, out)
    elif all_finite(meas):
        pid.rate_control(dt, meas, attsp[L.SP_W], attsp, params, mem, out)
    else:
        safe_output(params[pid.AP_HOVER], out)


@numba.njit(**JIT)
def _set_command(cmd, thrust, r0, r1, r2, qx, qy, qz, qw):
    """Write thrust [N], body rate [rad/s] and the normalised quaternion into cmd (attsp layout);
    False (cmd untouched) when a value is not finite or the quaternion is zero."""
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    if not (math.isfinite(thrust + r0 + r1 + r2) and math.isfinite(n2) and n2 > 0.0):
        return False
    n = math.sqrt(n2)
    cmd[L.SP_THRUST] = thrust
    q0 = L.SP_Q.start
    cmd[q0] = qx / n
    cmd[q0 + 1] = qy / n
    cmd[q0 + 2] = qz / n
    cmd[q0 + 3] = qw / n
    w0 = L.SP_W.start
    cmd[w0] = r0
    cmd[w0 + 1] = r1
    cmd[w0 + 2] = r2
    return True


class InnerLoopPlant:
    """A :class:`~quad_fntsmc.core.sim.Plant` flown through an autopilot-like inner loop.

    Args:
        plant: the Plant (true vehicle, disturbance, noise); this object steps it.
        vehicle: nominal VehicleParams the inner loop's gains are packed with (default
            ``plant.vehicle``).
        rate_hz: inner-loop rate [Hz], at most the physics rate.
        input_lag_s: time constant [s] of the first-order lag on the incoming setpoint (0: none).
        gains: overrides ``{group: {gain: value}}`` of the pid attitude gains
            (``config/gains_pid.yaml``, section ``attitude``).

    ``step(level, setpoint, duration_s)`` (see :data:`LEVELS`); ``t``, ``steps``,
    ``saturated``, ``x``, ``state``, ``measure()``, ``measure_array()`` are the plant's;
    ``ticks`` counts inner-loop ticks since :meth:`reset`.
    """

    def __init__(self, plant, vehicle=None, rate_hz=400.0, input_lag_s=0.0, gains=None):
        if not isinstance(plant, Plant):
            msg = f'plant must be a core.sim.Plant, got {type(plant).__name__}'
            raise ConfigError(msg)
        rate_hz = float(rate_hz)
        physics_hz = 1.0 / plant.dt
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= physics_hz * (1.0 + 1e-12)):
            msg = f'rate_hz: {rate_hz!r} must be in (0, {physics_hz:g}] (the physics rate) [Hz]'
            raise ConfigError(msg)
        input_lag_s = float(input_lag_s)
        if not (math.isfinite(input_lag_s) and input_lag_s >= 0.0):
            msg = f'input_lag_s: {input_lag_s!r} must be finite and >= 0 [s]'
            raise ConfigError(msg)
        self.plant = plant
        self.vehicle = vehicle if vehicle is not None else plant.vehicle
        self.rate_hz = rate_hz
        self.input_lag_s = input_lag_s
        ratio = min(Fraction(rate_hz * plant.dt).limit_denominator(1_000_000), Fraction(1))
        self._num, self._den = ratio.numerator, ratio.denominator    # ticks per physics step
        self._half = make_attitude_controller('pid', self.vehicle, gains, rate_hz)
        self.gains = self._half.gains
        self._cmd = np.zeros(L.ATTSP_SIZE)
        self._filt = np.zeros(FILTER_SIZE)
        self._meas = np.zeros(L.MEAS_SIZE)
        self._attsp = np.zeros(L.ATTSP_SIZE)
        self._out = np.zeros(L.OUT_SIZE)
        self._torque = self._out[L.O_TORQUE]        # view: the mixer's torque input
        self._restart()
        self.ticks = 0

    def _restart(self):
        """Forget the inner loop's state (integrators, filters, lag, tick time)."""
        self._half.reset()
        self._filt[:] = 0.0
        self._last_tick = None
        self._sat = 0
        self._level = None

    def reset(self, state=None):
        """Reset the plant (to ``state``, default at rest at the origin) and the inner loop."""
        self.plant.reset(state)
        self._restart()
        self.ticks = 0

    # schedule ----------------------------------------------------------------------------------
    def _next_tick(self, i):
        """The first physics step index >= i at which the inner loop ticks (exact integers)."""
        k = ((i - 1) * self._num) // self._den + 1
        return -((-k * self._den) // self._num)

    # setpoint ----------------------------------------------------------------------------------
    def _load(self, level, sp):
        """Validate the setpoint of ``level`` (an AttitudeSetpoint) into the command array.

        Plain floats and one kernel call: numpy's reductions cost ~10 us each at this size."""
        thrust = float(sp.thrust)
        r0, r1, r2 = sp.body_rate.tolist()
        qx, qy, qz, qw = sp.quaternion.tolist() if level == 'attitude' else (0.0, 0.0, 0.0, 1.0)
        if not _set_command(self._cmd, thrust, r0, r1, r2, qx, qy, qz, qw):
            what = 'thrust, body_rate and quaternion' if level == 'attitude' else \
                'thrust and body_rate'
            msg = (f'InnerLoopPlant.step({level!r}): {what} must be finite (quaternion not '
                   f'zero), got thrust {thrust!r}, body_rate {[r0, r1, r2]!r}, quaternion '
                   f'{[qx, qy, qz, qw]!r}')
            raise ConfigError(msg)

    def step(self, level, setpoint, duration_s):
        """Fly ``duration_s`` [s] at command ``level``; returns the mixer's sat bits.

        ``'wrench'``: ``setpoint`` has ``thrust`` [N] and ``torque`` (3,) [N m] (a Command);
        ``'attitude'``: an AttitudeSetpoint (thrust [N], quaternion, body_rate feed-forward
        [rad/s]); ``'rates'``: an AttitudeSetpoint whose body_rate is the commanded rate [rad/s,
        FLU] and thrust the thrust (quaternion ignored). The sat bits are those of the ticks in
        this call OR-ed (the held command's when none ticked). Entering the attitude or rates
        level from another level (or after reset) restarts the inner loop, as an autopilot does
        on a mode change; between attitude and rates its state carries over. Raises ConfigError
        (nothing changed) on an unknown level, a non-finite setpoint or duration.
        """
        if level not in LEVELS:
            msg = f'level: {level!r} is not one of {", ".join(LEVELS)}'
            raise ConfigError(msg)
        duration_s = float(duration_s)
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            msg = f'duration_s: {duration_s!r} must be a positive number [s]'
            raise ConfigError(msg)
        if level == 'wrench':
            sat = self.plant.step(setpoint.thrust, setpoint.torque, duration_s)
            self._level = level
            return sat
        self._load(level, setpoint)
        if self._level not in _CODES:
            self._restart()
        self._level = level
        return self._fly(_CODES[level], self.plant.physics_count(duration_s))

    def _fly(self, code, n):
        """Integrate n physics steps, ticking the inner loop on schedule; counts one step."""
        p = self.plant
        half = self._half
        i = p.physics_steps
        end = i + n
        bits = 0
        ticked = False
        nxt = self._next_tick(i)
        while i < end:
            if i == nxt:
                last = self._last_tick
                dt = 1.0 / self.rate_hz if last is None else (i - last) * p.dt
                inner_tick(code, dt, p.x, self._cmd, self.input_lag_s, self._filt, half.params,
                           half.mem, self._meas, self._attsp, self._out)
                self._sat = p.mix(self._out[L.O_THRUST], self._torque)
                bits |= self._sat
                ticked = True
                self._last_tick = i
                self.ticks += 1
                nxt = self._next_tick(i + 1)
            m = (nxt if nxt < end else end) - i
            p.advance(m)
            i += m
        p.end_step(bits if ticked else self._sat)
        return bits if ticked else self._sat

    # delegation --------------------------------------------------------------------------------
    @property
    def t(self):
        """Simulation time [s] (the plant's)."""
        return self.plant.t

    @property
    def steps(self):
        """Step calls since reset (the noise index)."""
        return self.plant.steps

    @property
    def saturated(self):
        """The last step's mixer saturated."""
        return self.plant.saturated

    @property
    def x(self):
        """The plant state array (layout.STATE_SIZE, live)."""
        return self.plant.x

    @property
    def state(self):
        """The true state (State)."""
        return self.plant.state

    def measure(self):
        """The measured (noisy) state (State)."""
        return self.plant.measure()

    def measure_array(self):
        """The measured state as the kernel array (a buffer reused by the next call)."""
        return self.plant.measure_array()
