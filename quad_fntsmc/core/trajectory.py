"""Reference trajectories: closed-form samples in the 18-entry reference layout.

Every trajectory follows the :class:`Trajectory` protocol: ``sample(t)`` takes a time [s] (a float
or a 1-D array) and returns ``(18,)`` or ``(len(t), 18)`` float64 laid out as
:data:`quad_fntsmc.core.layout` ``RP, RV, RA, RJ, RS, RYAW, RYAW_RATE, RYAW_ACC`` (world ENU, SI;
yaw wrapped to [-pi, pi)). All derivatives are analytic. A trajectory starts at ``t0``: it is
evaluated at ``t - t0``; before ``t0`` it holds its initial point with zero derivatives, and after
``t0 + duration`` its sample is constant (``duration`` is ``inf`` for periodic/unbounded ones).

Trajectories are plain data: ``to_mapping()`` gives ``{'kind': ..., <parameters>}`` and
:func:`from_mapping` / :func:`make_trajectory` rebuild them (parameters validated, ConfigError
naming the parameter and its allowed range).

Minimum-snap waypoints follow Mellinger & Kumar (ICRA 2011) and Richter, Bry & Roy (ISRR 2013):
per axis, degree-7 segments minimising the integral of squared snap subject to waypoint positions,
boundary derivatives and continuity of derivatives 1..4 at interior knots, solved as one
equality-constrained QP (KKT system). The optimum is then C^6 at interior knots (Euler-Lagrange
natural conditions), which the tests check.
"""

import inspect
import math
from math import factorial
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quad_fntsmc.core import layout as L
from quad_fntsmc.errors import ConfigError

__all__ = ['Trajectory', 'Hover', 'Step', 'Circle', 'Helix', 'Figure8', 'Waypoints',
           'MinJerkTransfer', 'KINDS', 'make_trajectory', 'from_mapping', 'wrap_angle']

_NDER = 5  # position + 4 derivatives (vel, acc, jerk, snap)
_POS_LIM = 1e4  # [m]
_T_LIM = 1e10  # [s], enough for t0 in ROS/epoch seconds
_YAW_LIM = 2.0 * math.pi
_YAW_MODES = ('fixed', 'tangent')


class Trajectory(Protocol):
    """What the simulator and the trajectory node need from a trajectory."""

    kind: ClassVar[str]
    t0: float

    @property
    def duration(self) -> float:
        """Time after ``t0`` from which the sample is constant [s] (inf if never)."""

    def sample(self, t: ArrayLike) -> NDArray[np.float64]:
        """Reference at time(s) ``t`` [s]: shape (18,) or (len(t), 18)."""

    def to_mapping(self) -> dict[str, Any]:
        """Plain-data description ``{'kind': ..., **parameters}``."""


def wrap_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Wrap angle(s) [rad] into [-pi, pi)."""
    return (np.asarray(a, dtype=np.float64) + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------- parameter validation

def _range_text(lo: float, hi: float, lo_open: bool) -> str:
    return f'{"(" if lo_open else "["}{lo:g}, {hi:g}]'


def _num(owner: str, name: str, value: Any, lo: float, hi: float, desc: str,
         lo_open: bool = False) -> float:
    """Return ``value`` as a finite float inside [lo, hi] (or (lo, hi]), else ConfigError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        allowed = _range_text(lo, hi, lo_open)
        msg = f'{owner}.{name}: {value!r} is not a number ({desc}, allowed {allowed})'
        raise ConfigError(msg) from None
    if not (math.isfinite(v) and lo <= v <= hi) or (lo_open and v == lo):
        msg = f'{owner}.{name}: {v!r} is outside {_range_text(lo, hi, lo_open)} ({desc})'
        raise ConfigError(msg)
    return v


def _arr(owner: str, name: str, value: Any, shape: tuple, lo: float, hi: float, desc: str,
         lo_open: bool = False) -> NDArray[np.float64]:
    """Return ``value`` as a finite float64 array of ``shape`` (-1 = any length, a flat list of
    the right total size is reshaped), each element in the range, else ConfigError."""
    try:
        arr = np.array(value, dtype=np.float64)
        if len(shape) == 2 and arr.ndim == 1 and arr.size % shape[1] == 0:
            arr = arr.reshape(-1, shape[1])
    except (TypeError, ValueError):
        msg = f'{owner}.{name}: {value!r} is not an array of numbers ({desc})'
        raise ConfigError(msg) from None
    if arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape)):
        want = ' x '.join('N' if s == -1 else str(s) for s in shape)
        msg = f'{owner}.{name}: expected {want} numbers, got shape {arr.shape} ({desc})'
        raise ConfigError(msg)
    bad = ~np.isfinite(arr) | (arr < lo) | (arr > hi) | ((arr == lo) if lo_open else False)
    if np.any(bad):
        v = arr[bad].flat[0]
        msg = f'{owner}.{name}: element {v!r} is outside {_range_text(lo, hi, lo_open)} ({desc})'
        raise ConfigError(msg)
    return arr


def _choice(owner: str, name: str, value: Any, options: tuple) -> str:
    if value not in options:
        msg = f'{owner}.{name}: {value!r} is not one of {list(options)}'
        raise ConfigError(msg)
    return str(value)


def _plain(v: Any) -> Any:
    """numpy -> plain Python (lists of floats) for ``to_mapping``."""
    return v.tolist() if isinstance(v, np.ndarray) else v


# ---------------------------------------------------------------- base class

class _Base:
    """Shared ``sample`` (time offset, hold before t0, yaw wrap) and mapping round trip.

    Subclasses set ``kind``, store their validated parameters in ``self._params`` and implement
    ``_eval(tau) -> (n, 18)`` for local times ``tau >= 0`` [s].
    """

    kind: ClassVar[str] = ''
    t0: float
    _params: dict[str, Any]

    def _set_t0(self, t0: Any) -> None:
        self.t0 = _num(type(self).__name__, 't0', t0, -_T_LIM, _T_LIM, 'start time [s]')

    @property
    def duration(self) -> float:
        """Time after ``t0`` from which the sample is constant [s] (inf if never)."""
        return math.inf

    @property
    def t_end(self) -> float:
        """Absolute time from which the sample is constant [s]."""
        return self.t0 + self.duration

    def sample(self, t: ArrayLike) -> NDArray[np.float64]:
        """Reference at time(s) ``t`` [s] (float or 1-D array): shape (18,) or (len(t), 18)."""
        ta = np.asarray(t, dtype=np.float64)
        if ta.ndim > 1:
            msg = f'{type(self).__name__}.sample: t must be a scalar or 1-D, got shape {ta.shape}'
            raise ValueError(msg)
        tau = ta.reshape(-1) - self.t0
        before = tau < 0.0
        out = self._eval(np.where(before, 0.0, tau))
        if before.any():
            out[before, L.RV.start:L.RS.stop] = 0.0
            out[before, L.RYAW_RATE:] = 0.0
        out[:, L.RYAW] = wrap_angle(out[:, L.RYAW])
        return out[0] if ta.ndim == 0 else out

    def _eval(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError

    def to_mapping(self) -> dict[str, Any]:
        """Plain-data description ``{'kind': ..., **parameters, 't0': ...}``."""
        m = {'kind': self.kind}
        m.update({k: _plain(v) for k, v in self._params.items()})
        m['t0'] = self.t0
        return m

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any]) -> 'Trajectory':
        """Inverse of :meth:`to_mapping` (the ``kind`` key is optional but must match)."""
        params = dict(mapping)
        kind = params.pop('kind', cls.kind)
        if kind != cls.kind:
            msg = f'{cls.__name__}.from_mapping: kind {kind!r} is not {cls.kind!r}'
            raise ConfigError(msg)
        return make_trajectory(cls.kind, **params)

    def __repr__(self) -> str:
        return f'{type(self).__name__}({self.to_mapping()})'


def _stack(n: int, derivs: NDArray[np.float64], yaw: Any, yaw_rate: Any = 0.0,
           yaw_acc: Any = 0.0) -> NDArray[np.float64]:
    """Assemble (n, 18) from position derivatives (n, 5, 3) and yaw terms."""
    out = np.empty((n, L.REF_SIZE))
    out[:, :15] = derivs.reshape(n, 15)
    out[:, L.RYAW] = yaw
    out[:, L.RYAW_RATE] = yaw_rate
    out[:, L.RYAW_ACC] = yaw_acc
    return out


# ---------------------------------------------------------------- hover and step

class Hover(_Base):
    """Hold ``position`` [m] ENU and ``yaw`` [rad]."""

    kind = 'hover'

    def __init__(self, *, position: ArrayLike = (0.0, 0.0, 1.0), yaw: float = 0.0,
                 t0: float = 0.0) -> None:
        o = 'Hover'
        self._params = {
            'position': _arr(o, 'position', position, (3,), -_POS_LIM, _POS_LIM, '[m] ENU'),
            'yaw': _num(o, 'yaw', yaw, -_YAW_LIM, _YAW_LIM, '[rad]')}
        self._set_t0(t0)

    @property
    def duration(self) -> float:
        """Constant from the start: 0 s."""
        return 0.0

    def _eval(self, tau):
        d = np.zeros((tau.size, _NDER, 3))
        d[:, 0] = self._params['position']
        return _stack(tau.size, d, self._params['yaw'])


def _smoothstep9_table() -> NDArray[np.float64]:
    """(5, 10): row k holds the u^j coefficients of d^k s / du^k (see :func:`_smoothstep9`)."""
    c = np.zeros(10)
    c[5:] = (126.0, -420.0, 540.0, -315.0, 70.0)
    rows = [np.pad(np.polynomial.polynomial.polyder(c, k), (0, k)) if k else c
            for k in range(_NDER)]
    return np.array(rows)


_SMOOTH9 = _smoothstep9_table()
_SMOOTH9_INTEGRAL = np.polynomial.polynomial.polyint(_SMOOTH9[0])
"""u^j coefficients of the integral of the smoothstep from 0 (it reaches 1/2 at u = 1)."""


def _smoothstep9(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """s(u) = 126u^5 - 420u^6 + 540u^7 - 315u^8 + 70u^9 and its 4 derivatives, shape (n, 5).

    s(0) = 0, s(1) = 1, derivatives 1..4 vanish at both ends (snap-continuous step).
    """
    out = np.zeros((u.size, _NDER))
    for coef in _SMOOTH9.T[::-1]:  # Horner, elementwise: identical for any len(u)
        out = out * u[:, None] + coef
    return out


class Step(_Base):
    """Position step from ``p_from`` to ``p_to`` [m] at ``t_step`` [s] (local time).

    ``smoothing`` = 0 gives an ideal step (all derivatives zero, the position jumps at
    ``t_step``); ``smoothing`` > 0 [s] blends over [t_step, t_step + smoothing] with a degree-9
    polynomial whose derivatives 1..4 vanish at both ends. Yaw is held at ``yaw`` [rad].
    """

    kind = 'step'

    def __init__(self, *, p_from: ArrayLike = (0.0, 0.0, 1.0), p_to: ArrayLike = (1.0, 0.0, 1.0),
                 t_step: float = 1.0, smoothing: float = 0.0, yaw: float = 0.0,
                 t0: float = 0.0) -> None:
        o = 'Step'
        self._params = {
            'p_from': _arr(o, 'p_from', p_from, (3,), -_POS_LIM, _POS_LIM, '[m] ENU'),
            'p_to': _arr(o, 'p_to', p_to, (3,), -_POS_LIM, _POS_LIM, '[m] ENU'),
            't_step': _num(o, 't_step', t_step, 0.0, 1e6, 'step time after t0 [s]'),
            'smoothing': _num(o, 'smoothing', smoothing, 0.0, 1e3, 'blend time [s], 0 = ideal'),
            'yaw': _num(o, 'yaw', yaw, -_YAW_LIM, _YAW_LIM, '[rad]')}
        self._set_t0(t0)

    @property
    def duration(self) -> float:
        """``t_step + smoothing`` [s]."""
        return self._params['t_step'] + self._params['smoothing']

    def _eval(self, tau):
        p = self._params
        delta = p['p_to'] - p['p_from']
        ts, sm = p['t_step'], p['smoothing']
        if sm == 0.0:
            s = np.zeros((tau.size, _NDER))
            s[:, 0] = tau >= ts
        else:
            u = np.clip((tau - ts) / sm, 0.0, 1.0)
            s = _smoothstep9(u) / sm ** np.arange(_NDER)
            s[(tau < ts) | (tau > ts + sm), 1:] = 0.0
        d = s[:, :, None] * delta
        d[:, 0] += p['p_from']
        return _stack(tau.size, d, p['yaw'])


# ---------------------------------------------------------------- circle, helix, figure 8

def _sinusoids(tau, amp, freq, phase) -> NDArray[np.float64]:
    """Per axis amp * sin(freq t + phase) and 4 derivatives, shape (n, 5, 3).

    d^k/dt^k sin(f t + phi) = f^k sin(f t + phi + k pi/2).
    """
    k = np.arange(_NDER)
    ang = (tau[:, None, None] * freq + phase) + (0.5 * math.pi) * k[:, None]
    return np.sin(ang) * (amp * freq ** k[:, None])


def _tangent_yaw(d: NDArray[np.float64]):
    """Heading of the horizontal velocity and its analytic rate and acceleration.

    psi = atan2(vy, vx); with N = vx ay - vy ax, D = vx^2 + vy^2:
    psi' = N / D, psi'' = (vx jy - vy jx) / D - N * 2 (vx ax + vy ay) / D^2.
    Needs a horizontal speed that never vanishes (checked by the constructors).
    """
    vx, vy = d[:, 1, 0], d[:, 1, 1]
    ax, ay = d[:, 2, 0], d[:, 2, 1]
    jx, jy = d[:, 3, 0], d[:, 3, 1]
    den = vx * vx + vy * vy
    num = vx * ay - vy * ax
    rate = num / den
    acc = (vx * jy - vy * jx) / den - rate * 2.0 * (vx * ax + vy * ay) / den
    return np.arctan2(vy, vx), rate, acc


class _Periodic(_Base):
    """Sum of per-axis sinusoids + centre + linear climb; yaw fixed or along the velocity;
    ``ramp`` > 0 [s] eases the motion in from rest (a smooth time warp, :func:`_time_warp`)."""

    _amp: NDArray[np.float64]
    _freq: NDArray[np.float64]
    _phase: NDArray[np.float64]
    _offset: NDArray[np.float64]
    _climb: float = 0.0

    def _yaw_params(self, o: str, yaw_mode: str, yaw: float) -> None:
        self._params['yaw_mode'] = _choice(o, 'yaw_mode', yaw_mode, _YAW_MODES)
        desc = "fixed yaw, or offset from the velocity heading in 'tangent' mode [rad]"
        self._params['yaw'] = _num(o, 'yaw', yaw, -_YAW_LIM, _YAW_LIM, desc)

    def _ramp_param(self, o: str, ramp: float) -> None:
        self._params['ramp'] = _num(o, 'ramp', ramp, 0.0, 1e3, 'time over which the speed '
                                    'ramps in from rest [s] (0 = full speed from t0)')
        if self._params['ramp'] > 0.0 and self._params['yaw_mode'] == 'tangent':
            msg = f"{o}.ramp: a ramp starts from rest, where 'tangent' yaw is undefined; use " \
                  "yaw_mode 'fixed' or ramp 0"
            raise ConfigError(msg)

    def _eval(self, tau):
        ramp = self._params.get('ramp', 0.0)
        warp = _time_warp(tau, ramp) if ramp > 0.0 and tau.min() < ramp else None
        s = tau - 0.5 * ramp if warp is None else warp[:, 0]   # past the ramp: a plain shift
        d = _sinusoids(s, self._amp, self._freq, self._phase)
        d[:, 0] += self._offset
        d[:, 0, 2] += self._climb * s
        d[:, 1, 2] += self._climb
        if warp is not None:
            d = _chain(d, warp)
        yaw = self._params['yaw']
        if self._params['yaw_mode'] == 'fixed':
            return _stack(tau.size, d, yaw)
        psi, rate, acc = _tangent_yaw(d)
        return _stack(tau.size, d, psi + yaw, rate, acc)


def _warp_table() -> NDArray[np.float64]:
    """(11, 5): column 0 holds the u^j coefficients of the smoothstep's integral, columns 1..4
    those of the smoothstep and its first three derivatives (one Horner pass evaluates all)."""
    table = np.zeros((11, _NDER))
    table[:, 0] = _SMOOTH9_INTEGRAL
    table[:10, 1:] = _SMOOTH9[:_NDER - 1].T
    return table


_WARP = _warp_table()


def _time_warp(tau: NDArray[np.float64], ramp: float) -> NDArray[np.float64]:
    """Warped time s(tau) and its 4 derivatives, shape (n, 5): ds/dtau rises from 0 to 1 over
    [0, ramp] along the degree-9 smoothstep (so a periodic path starts from rest, snap-smooth),
    then s = tau - ramp / 2 (the smoothstep integrates to 1/2)."""
    u = np.minimum(tau / ramp, 1.0)[:, None]
    out = np.zeros((tau.size, _NDER))
    for coef in _WARP[::-1]:      # Horner, elementwise: identical for any len(tau)
        out = out * u + coef
    out *= _WARP_SCALE(ramp)
    late = tau > ramp
    if late.any():
        out[late] = (0.0, 1.0, 0.0, 0.0, 0.0)
        out[late, 0] = tau[late] - 0.5 * ramp
    return out


def _WARP_SCALE(ramp: float) -> NDArray[np.float64]:
    """Scale of the warp columns: s = ramp * integral, then d^k s/dtau^k = S^(k-1)(u) / ramp^(k-1)."""
    return np.array([ramp, 1.0, 1.0 / ramp, ramp ** -2, ramp ** -3])


def _chain(d: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Derivatives of f(s(tau)) from those of f at s, ``d`` (n, 5, 3), and of s, ``w`` (n, 5)
    (Faa di Bruno up to the fourth order, as one (n, 5, 5) matrix applied to ``d``; summed
    elementwise, so a sample is the same alone or in a batch)."""
    w1, w2, w3 = w[:, 1], w[:, 2], w[:, 3]
    b = np.zeros((w.shape[0], _NDER, _NDER))
    b[:, 0, 0] = 1.0
    b[:, 1:, 1] = w[:, 1:]
    b[:, 2, 2] = w1 * w1
    b[:, 3, 2] = 3.0 * w1 * w2
    b[:, 3, 3] = w1 * w1 * w1
    b[:, 4, 2] = 3.0 * w2 * w2 + 4.0 * w1 * w3
    b[:, 4, 3] = 6.0 * w1 * w1 * w2
    b[:, 4, 4] = b[:, 2, 2] * b[:, 2, 2]
    return (b[:, :, :, None] * d[:, None, :, :]).sum(axis=2)   # elementwise, not BLAS


def _circle_terms(self: _Periodic, o: str, radius: Any, omega: Any, phase: Any) -> None:
    p = self._params
    p['radius'] = _num(o, 'radius', radius, 0.0, 1e3, '[m]', lo_open=True)
    p['omega'] = _num(o, 'omega', omega, -20.0, 20.0,
                      'angular speed [rad/s], > 0 counter-clockwise')
    p['phase'] = _num(o, 'phase', phase, -_YAW_LIM, _YAW_LIM, 'angle at t0 from +x [rad]')
    r, w, ph = p['radius'], p['omega'], p['phase']
    self._amp = np.array([r, r, 0.0])
    self._freq = np.array([w, w, 0.0])
    self._phase = np.array([ph + 0.5 * math.pi, ph, 0.0])


def _check_tangent(self: _Periodic, o: str, moving: bool, need: str) -> None:
    if self._params['yaw_mode'] == 'tangent' and not moving:
        msg = f"{o}.yaw_mode: 'tangent' needs a horizontal velocity that never vanishes ({need})"
        raise ConfigError(msg)


class Circle(_Periodic):
    """Horizontal circle: p = center + radius [cos th, sin th, 0], th = omega t + phase.

    ``yaw_mode`` 'fixed' holds ``yaw`` [rad]; 'tangent' points along the velocity (+ ``yaw`` as an
    offset), yaw rate = omega, yaw acceleration 0.
    """

    kind = 'circle'

    def __init__(self, *, center: ArrayLike = (0.0, 0.0, 1.0), radius: float = 1.0,
                 omega: float = 0.5, phase: float = 0.0, yaw_mode: str = 'fixed',
                 yaw: float = 0.0, ramp: float = 0.0, t0: float = 0.0) -> None:
        o = 'Circle'
        self._params = {'center': _arr(o, 'center', center, (3,), -_POS_LIM, _POS_LIM, '[m] ENU')}
        _circle_terms(self, o, radius, omega, phase)
        self._yaw_params(o, yaw_mode, yaw)
        self._ramp_param(o, ramp)
        _check_tangent(self, o, self._params['omega'] != 0.0, 'omega != 0')
        self._offset = self._params['center']
        self._set_t0(t0)


class Helix(_Periodic):
    """Climbing circle: p = [cx + r cos th, cy + r sin th, z0 + climb_rate t], th = w t + phase.

    The defaults are the project's reference helix P_d = [cos 0.5t, sin 0.5t, 1 + 0.1t] (ENU,
    algorithm.md 6.2 flown up instead of NED down) with psi_d = 0: from rest at the origin the
    initial error is 1 m in x and 1 m in z.
    """

    kind = 'helix'

    def __init__(self, *, center: ArrayLike = (0.0, 0.0), z0: float = 1.0, radius: float = 1.0,
                 omega: float = 0.5, climb_rate: float = 0.1, phase: float = 0.0,
                 yaw_mode: str = 'fixed', yaw: float = 0.0, ramp: float = 0.0,
                 t0: float = 0.0) -> None:
        o = 'Helix'
        p = self._params = {
            'center': _arr(o, 'center', center, (2,), -_POS_LIM, _POS_LIM, 'axis x, y [m] ENU'),
            'z0': _num(o, 'z0', z0, -_POS_LIM, _POS_LIM, 'height at t0 [m] ENU')}
        _circle_terms(self, o, radius, omega, phase)
        p['climb_rate'] = _num(o, 'climb_rate', climb_rate, -10.0, 10.0,
                               'vertical speed [m/s], > 0 up')
        self._yaw_params(o, yaw_mode, yaw)
        self._ramp_param(o, ramp)
        _check_tangent(self, o, p['omega'] != 0.0, 'omega != 0')
        self._offset = np.array([p['center'][0], p['center'][1], p['z0']])
        self._climb = p['climb_rate']
        self._set_t0(t0)


class Figure8(_Periodic):
    """Lissajous figure 8: x = A sin(w t), y = B sin(2 w t), z = z0 + C sin(2 w t), + center.

    Neural-Fly's figure 8 (x = 1.25 sin t, z = 0.75 sin 2t) is ``amp_x=1.25, amp_y=0,
    amp_z=0.75, omega=1``. 'tangent' yaw needs amp_x > 0, amp_y > 0 and omega != 0.
    """

    kind = 'figure8'

    def __init__(self, *, center: ArrayLike = (0.0, 0.0, 1.0), amp_x: float = 1.0,
                 amp_y: float = 0.5, amp_z: float = 0.0, omega: float = 0.5,
                 yaw_mode: str = 'fixed', yaw: float = 0.0, ramp: float = 0.0,
                 t0: float = 0.0) -> None:
        o = 'Figure8'
        p = self._params = {
            'center': _arr(o, 'center', center, (3,), -_POS_LIM, _POS_LIM, '[m] ENU')}
        for name, v in (('amp_x', amp_x), ('amp_y', amp_y), ('amp_z', amp_z)):
            p[name] = _num(o, name, v, 0.0, 1e3, 'amplitude [m]')
        p['omega'] = _num(o, 'omega', omega, -20.0, 20.0, 'x angular frequency [rad/s]')
        self._yaw_params(o, yaw_mode, yaw)
        self._ramp_param(o, ramp)
        _check_tangent(self, o, p['omega'] != 0.0 and p['amp_x'] > 0.0 and p['amp_y'] > 0.0,
                       'amp_x > 0, amp_y > 0, omega != 0')
        w = p['omega']
        self._amp = np.array([p['amp_x'], p['amp_y'], p['amp_z']])
        self._freq = np.array([w, 2.0 * w, 2.0 * w])
        self._phase = np.zeros(3)
        self._offset = p['center']
        self._set_t0(t0)


# ---------------------------------------------------------------- piecewise polynomials

def _deriv_row(k: int, u: float, n: int) -> NDArray[np.float64]:
    """Row r with r @ c = d^k/du^k sum_j c_j u^j at u (n coefficients)."""
    row = np.zeros(n)
    for j in range(k, n):
        row[j] = factorial(j) / factorial(j - k) * u ** (j - k)
    return row


def _cost_matrix(order: int, n: int) -> NDArray[np.float64]:
    """H with c^T H c = int_0^1 (d^order p / du^order)^2 du."""
    h = np.zeros((n, n))
    for i in range(order, n):
        for j in range(order, n):
            h[i, j] = (factorial(i) / factorial(i - order) * factorial(j) / factorial(j - order)
                       / (i + j - 2 * order + 1))
    return h


def _spline_system(durations, order):
    """Constraint matrix A (m x 2*order*M) of the min-derivative spline, in normalised time.

    Unknowns: per segment i the 2*order coefficients of p_i(u), u = (t - t_i) / T_i in [0, 1].
    Rows, in this order: positions at both ends of every segment (2M); start derivatives
    1..order-1 times T_0^k (order-1); end derivatives 1..order-1 times T_{M-1}^k (order-1);
    continuity of derivatives 1..order at each interior knot, scaled by T_i^k (order*(M-1)).
    Returns A and the block-diagonal cost matrix Qc: c^T Qc c = mean(T)^(2 order - 1) times
    sum_i T_i^(1 - 2 order) c_i^T H c_i, the integral of the squared ``order``-th derivative
    (scaled by mean(T)^(2 order - 1) for conditioning).
    """
    m_seg, n = len(durations), 2 * order
    rows = []

    def put(entries):
        r = np.zeros(n * m_seg)
        for seg, vec in entries:
            r[seg * n:(seg + 1) * n] += vec
        rows.append(r)

    for i in range(m_seg):
        put([(i, _deriv_row(0, 0.0, n))])
        put([(i, _deriv_row(0, 1.0, n))])
    for k in range(1, order):
        put([(0, _deriv_row(k, 0.0, n))])
    for k in range(1, order):
        put([(m_seg - 1, _deriv_row(k, 1.0, n))])
    for i in range(m_seg - 1):
        ratio = durations[i] / durations[i + 1]
        for k in range(1, order + 1):
            put([(i, _deriv_row(k, 1.0, n)), (i + 1, -ratio ** k * _deriv_row(k, 0.0, n))])
    h = _cost_matrix(order, n)
    tm = float(np.mean(durations))
    qc = np.zeros((n * m_seg, n * m_seg))
    for i, ti in enumerate(durations):
        qc[i * n:(i + 1) * n, i * n:(i + 1) * n] = h * (tm / ti) ** (2 * order - 1)
    return np.array(rows), qc


def _spline_rhs(points, durations, order, start, end):
    """Right-hand side (m x D) matching :func:`_spline_system`'s rows."""
    m_seg = len(durations)
    k = np.arange(1, order)[:, None]
    zeros = np.zeros((order * (m_seg - 1), points.shape[1]))
    pos = np.stack([points[:-1], points[1:]], axis=1).reshape(2 * m_seg, -1)
    return np.vstack([pos, start * durations[0] ** k, end * durations[-1] ** k, zeros])


def min_derivative_spline(points: ArrayLike, durations: ArrayLike, order: int,
                          start: ArrayLike | None = None,
                          end: ArrayLike | None = None) -> NDArray[np.float64]:
    """Minimum-``order``-derivative spline through ``points`` (KKT solve of the QP).

    Args:
        points: (M+1, D) waypoint values.
        durations: (M,) segment durations [s], > 0.
        order: derivative to minimise (4 = snap, degree 7; 3 = jerk, degree 5).
        start: (order-1, D) derivatives 1..order-1 at the first point (default zeros).
        end: (order-1, D) derivatives 1..order-1 at the last point (default zeros).

    Returns:
        (M, 2*order, D) coefficients of p_i(u) = sum_j c_ij u^j, u = (t - t_i) / T_i.
    """
    pts = np.asarray(points, dtype=np.float64)
    dur = np.asarray(durations, dtype=np.float64)
    zero = np.zeros((order - 1, pts.shape[1]))
    st = zero if start is None else np.asarray(start, dtype=np.float64)
    en = zero if end is None else np.asarray(end, dtype=np.float64)
    a, qc = _spline_system(dur, order)
    b = _spline_rhs(pts, dur, order, st, en)
    nv, nc = a.shape[1], a.shape[0]
    kkt = np.zeros((nv + nc, nv + nc))
    kkt[:nv, :nv] = 2.0 * qc
    kkt[:nv, nv:] = a.T
    kkt[nv:, :nv] = a
    rhs = np.vstack([np.zeros((nv, pts.shape[1])), b])
    sol = np.linalg.solve(kkt, rhs)
    return sol[:nv].reshape(len(dur), 2 * order, pts.shape[1])


class _PiecewisePoly:
    """Evaluate a spline in normalised segment time, with real-time derivatives 0..4.

    Before the first knot it holds the first point and after the last knot the last point,
    both with zero derivatives.
    """

    def __init__(self, knots: NDArray[np.float64], coeffs: NDArray[np.float64]) -> None:
        self.knots = knots
        self.coeffs = coeffs
        dur = np.diff(knots)
        m_seg, n, dim = coeffs.shape
        self._n = n
        # dc[i, k, j, d]: coefficient of u^j in d^k p_i / dt^k
        dc = np.zeros((m_seg, _NDER, n, dim))
        for k in range(_NDER):
            for j in range(k, n):
                dc[:, k, j - k] = coeffs[:, j] * (factorial(j) / factorial(j - k))
            dc[:, k] /= dur[:, None, None] ** k
        self._dc = dc
        self._t = knots[:-1]
        self._dur = dur

    def __call__(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """Derivatives 0..4 at local times ``tau`` [s], shape (n, 5, D)."""
        seg = np.clip(np.searchsorted(self.knots, tau, side='right') - 1, 0, len(self._dur) - 1)
        u = np.clip((tau - self._t[seg]) / self._dur[seg], 0.0, 1.0)
        powers = u[:, None] ** np.arange(self._n)
        out = np.einsum('nj,nkjd->nkd', powers, self._dc[seg])
        out[(tau < self.knots[0]) | (tau > self.knots[-1]), 1:] = 0.0
        return out


def _joint_poly(knots, pos_coeffs, yaw_coeffs) -> _PiecewisePoly:
    """One spline for x, y, z and yaw (yaw coefficients zero-padded to the position degree)."""
    pad = pos_coeffs.shape[1] - yaw_coeffs.shape[1]
    yaw = np.pad(yaw_coeffs, ((0, 0), (0, pad), (0, 0)))
    return _PiecewisePoly(knots, np.concatenate([pos_coeffs, yaw], axis=2))


def _joint_eval(poly: _PiecewisePoly, tau) -> NDArray[np.float64]:
    d = poly(tau)
    return _stack(tau.size, d[:, :, :3], d[:, 0, 3], d[:, 1, 3], d[:, 2, 3])


# ---------------------------------------------------------------- waypoints (minimum snap)

def _unwrap_from(yaw0: float, yaws: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw sequence starting at ``yaw0`` turning the short way to each next value [rad]."""
    steps = wrap_angle(np.diff(np.concatenate([[yaw0], yaws])))
    return yaw0 + np.concatenate([[0.0], np.cumsum(steps)])


class Waypoints(_Base):
    """Minimum-snap trajectory through N >= 2 waypoints, then hold at the last one.

    Per axis degree-7 segments minimising the integral of squared snap; the start has
    velocity ``v0``, acceleration ``a0``, jerk ``j0`` (default rest), the end is at rest.
    Segment ``durations`` [s] (N-1 values) or, if empty, distance / ``speed`` (mean speed [m/s])
    floored at ``min_segment_time`` [s]. Yaw: ``yaws`` (N values, short way between them) with a
    minimum-jerk degree-5 spline starting at yaw rate/acc ``yaw_rate0``/``yaw_acc0``; empty
    ``yaws`` holds ``yaw``.
    """

    kind = 'waypoints'

    def __init__(self, *, waypoints: ArrayLike, durations: ArrayLike = (), speed: float = 1.0,
                 min_segment_time: float = 0.5, yaws: ArrayLike = (), yaw: float = 0.0,
                 v0: ArrayLike = (0.0, 0.0, 0.0), a0: ArrayLike = (0.0, 0.0, 0.0),
                 j0: ArrayLike = (0.0, 0.0, 0.0), yaw_rate0: float = 0.0,
                 yaw_acc0: float = 0.0, t0: float = 0.0) -> None:
        o = 'Waypoints'
        p = self._params = {
            'waypoints': _arr(o, 'waypoints', waypoints, (-1, 3), -_POS_LIM, _POS_LIM, '[m] ENU'),
            'speed': _num(o, 'speed', speed, 0.0, 50.0, 'mean speed for time allocation [m/s]',
                          True),
            'min_segment_time': _num(o, 'min_segment_time', min_segment_time, 0.0, 1e3,
                                     'shortest allocated segment [s]', True),
            'yaw': _num(o, 'yaw', yaw, -_YAW_LIM, _YAW_LIM, 'yaw when yaws is empty [rad]'),
            'v0': _arr(o, 'v0', v0, (3,), -100.0, 100.0, 'start velocity [m/s]'),
            'a0': _arr(o, 'a0', a0, (3,), -1e3, 1e3, 'start acceleration [m/s^2]'),
            'j0': _arr(o, 'j0', j0, (3,), -1e4, 1e4, 'start jerk [m/s^3]'),
            'yaw_rate0': _num(o, 'yaw_rate0', yaw_rate0, -100.0, 100.0, 'start yaw rate [rad/s]'),
            'yaw_acc0': _num(o, 'yaw_acc0', yaw_acc0, -1e4, 1e4,
                             'start yaw acceleration [rad/s^2]')}
        wp = p['waypoints']
        if len(wp) < 2:
            msg = f'{o}.waypoints: need at least 2 waypoints (N x 3 [m]), got {len(wp)}'
            raise ConfigError(msg)
        p['durations'] = self._durations(o, durations, wp)
        p['yaws'] = _arr(o, 'yaws', yaws, (-1,), -_YAW_LIM, _YAW_LIM, 'yaw per waypoint [rad]')
        if p['yaws'].size not in (0, len(wp)):
            msg = (f'{o}.yaws: expected 0 or {len(wp)} values (one per waypoint), '
                   f'got {p["yaws"].size}')
            raise ConfigError(msg)
        self._set_t0(t0)
        self._build()

    def _durations(self, o: str, durations: ArrayLike, wp: NDArray[np.float64]):
        dur = _arr(o, 'durations', durations, (-1,), 0.0, 1e4, 'segment durations [s]', True)
        if dur.size == 0:
            dist = np.linalg.norm(np.diff(wp, axis=0), axis=1)
            return np.maximum(dist / self._params['speed'], self._params['min_segment_time'])
        if dur.size != len(wp) - 1:
            msg = f'{o}.durations: expected {len(wp) - 1} values (N - 1 segments), got {dur.size}'
            raise ConfigError(msg)
        return dur

    def _build(self) -> None:
        p = self._params
        dur = p['durations']
        knots = np.concatenate([[0.0], np.cumsum(dur)])
        start = np.stack([p['v0'], p['a0'], p['j0']])
        self.coeffs = min_derivative_spline(p['waypoints'], dur, 4, start)
        yaws = p['yaws'] if p['yaws'].size else np.full(len(dur) + 1, p['yaw'])
        yaw_u = _unwrap_from(yaws[0], yaws[1:])[:, None]
        ystart = np.array([[p['yaw_rate0']], [p['yaw_acc0']]])
        self._poly = _joint_poly(knots, self.coeffs, min_derivative_spline(yaw_u, dur, 3, ystart))

    @property
    def duration(self) -> float:
        """Sum of the segment durations [s]."""
        return float(self._poly.knots[-1])

    @property
    def knots(self) -> NDArray[np.float64]:
        """Local times of the waypoints [s] (0 = first waypoint, add ``t0`` for absolute)."""
        return self._poly.knots

    def _eval(self, tau):
        return _joint_eval(self._poly, tau)

    @classmethod
    def from_reference(cls, ref: ArrayLike, waypoints: ArrayLike, *, yaws: ArrayLike = (),
                       t0: float = 0.0, **params: Any) -> 'Waypoints':
        """Start at the reference sample ``ref`` (18,): its position is the first waypoint and
        its velocity/acceleration/jerk and yaw rate/acc are the start derivatives.

        ``waypoints`` (N x 3) are the points after the current one; ``yaws`` (0 or N values)
        likewise (empty: hold the current yaw). Other ``params`` as for the constructor.
        """
        r = _arr('Waypoints.from_reference', 'ref', ref, (L.REF_SIZE,), -np.inf, np.inf,
                 'reference sample (18,)')
        wp = _arr('Waypoints', 'waypoints', waypoints, (-1, 3), -_POS_LIM, _POS_LIM, '[m] ENU')
        y = np.asarray(yaws, dtype=np.float64).reshape(-1)
        y_all = np.concatenate([[r[L.RYAW]], y if y.size else np.full(len(wp), r[L.RYAW])])
        return cls(waypoints=np.vstack([r[L.RP], wp]), yaws=y_all, v0=r[L.RV], a0=r[L.RA],
                   j0=r[L.RJ], yaw_rate0=r[L.RYAW_RATE], yaw_acc0=r[L.RYAW_ACC], t0=t0,
                   **params)


# ---------------------------------------------------------------- minimum-jerk transfer

_QUINTIC_INV = np.linalg.inv(np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]]))


def _quintic(p0, v0, a0, p1, duration):
    """Coefficients (..., 6, D) in u = t / T of the quintic from (p0, v0, a0) to (p1, 0, 0).

    ``duration`` may be an array of candidate T [s] (leading axis).
    """
    T = np.asarray(duration, dtype=np.float64)[..., None]
    c0 = np.broadcast_to(p0, np.broadcast_shapes(T.shape, np.shape(p0)))
    c1, c2 = v0 * T, 0.5 * a0 * T * T
    rhs = np.stack([p1 - c0 - c1 - c2, -c1 - 2.0 * c2, -2.0 * c2], axis=-2)
    c345 = np.einsum('ij,...jd->...id', _QUINTIC_INV, rhs)
    return np.concatenate([np.stack([c0, c1, c2], axis=-2), c345], axis=-2)


class MinJerkTransfer(_Base):
    """Quintic per axis from a reference state (p0, v0, a0) to rest at ``goal`` [m].

    Yaw goes from (``yaw0``, ``yaw_rate0``, ``yaw_acc0``) to ``goal_yaw`` the short way, over the
    same time. ``duration`` [s] > 0 fixes the time; ``duration`` = 0 picks the shortest time
    (>= ``min_duration``) with peak speed <= ``max_speed`` [m/s] (or <= |v0| if that is larger) and
    rest-to-rest yaw rate <= ``max_yaw_rate`` [rad/s]. Use :meth:`from_reference` with the current
    reference sample when a new goal arrives mid-flight.
    """

    kind = 'min_jerk_transfer'

    def __init__(self, *, goal: ArrayLike, goal_yaw: float = 0.0,
                 p0: ArrayLike = (0.0, 0.0, 0.0), v0: ArrayLike = (0.0, 0.0, 0.0),
                 a0: ArrayLike = (0.0, 0.0, 0.0), yaw0: float = 0.0, yaw_rate0: float = 0.0,
                 yaw_acc0: float = 0.0, duration: float = 0.0, max_speed: float = 1.0,
                 max_yaw_rate: float = 1.0, min_duration: float = 0.5, t0: float = 0.0) -> None:
        o = 'MinJerkTransfer'
        p = self._params = {
            'goal': _arr(o, 'goal', goal, (3,), -_POS_LIM, _POS_LIM, '[m] ENU'),
            'goal_yaw': _num(o, 'goal_yaw', goal_yaw, -_YAW_LIM, _YAW_LIM, '[rad]'),
            'p0': _arr(o, 'p0', p0, (3,), -_POS_LIM, _POS_LIM, 'start position [m] ENU'),
            'v0': _arr(o, 'v0', v0, (3,), -100.0, 100.0, 'start velocity [m/s]'),
            'a0': _arr(o, 'a0', a0, (3,), -1e3, 1e3, 'start acceleration [m/s^2]'),
            'yaw0': _num(o, 'yaw0', yaw0, -_YAW_LIM, _YAW_LIM, 'start yaw [rad]'),
            'yaw_rate0': _num(o, 'yaw_rate0', yaw_rate0, -100.0, 100.0, 'start yaw rate [rad/s]'),
            'yaw_acc0': _num(o, 'yaw_acc0', yaw_acc0, -1e4, 1e4,
                             'start yaw acceleration [rad/s^2]'),
            'duration': _num(o, 'duration', duration, 0.0, 1e4,
                             'transfer time [s], 0 = from max_speed'),
            'max_speed': _num(o, 'max_speed', max_speed, 0.0, 50.0, 'speed limit [m/s]', True),
            'max_yaw_rate': _num(o, 'max_yaw_rate', max_yaw_rate, 0.0, 100.0,
                                 'yaw rate limit [rad/s]', True),
            'min_duration': _num(o, 'min_duration', min_duration, 0.0, 1e3,
                                 'shortest automatic duration [s]', True)}
        self._set_t0(t0)
        if p['duration'] == 0.0:
            p['duration'] = self._auto_duration()
        T = p['duration']
        yaw1 = _unwrap_from(p['yaw0'], np.array([p['goal_yaw']]))[1]
        yc = _quintic(np.array([p['yaw0']]), np.array([p['yaw_rate0']]),
                      np.array([p['yaw_acc0']]), np.array([yaw1]), T)
        pc = _quintic(p['p0'], p['v0'], p['a0'], p['goal'], T)
        self._poly = _joint_poly(np.array([0.0, T]), pc[None], yc[None])

    def _auto_duration(self) -> float:
        """Shortest T on a 2 % geometric grid meeting the speed limit (else the least peak)."""
        p = self._params
        dist = float(np.linalg.norm(p['goal'] - p['p0']))
        dyaw = abs(float(wrap_angle(p['goal_yaw'] - p['yaw0'])))
        # 1.875 = peak / mean speed of a rest-to-rest quintic; a start velocity towards the
        # goal can allow shorter times than the rest-to-rest value, so search from a quarter
        t_lo = max(p['min_duration'], 0.25 * 1.875 * dist / p['max_speed'],
                   1.875 * dyaw / p['max_yaw_rate'])
        cand = t_lo * 1.02 ** np.arange(300)
        c = _quintic(p['p0'], p['v0'], p['a0'], p['goal'], cand)  # (K, 6, 3)
        u = np.linspace(0.0, 1.0, 201)
        dpow = np.arange(1, 6) * u[:, None] ** np.arange(5)  # (U, 5): d/du u^j, j = 1..5
        vel = np.einsum('uj,kjd->kud', dpow, c[:, 1:]) / cand[:, None, None]
        peak = np.linalg.norm(vel, axis=-1).max(axis=1)
        limit = max(p['max_speed'], float(np.linalg.norm(p['v0']))) * (1.0 + 1e-9)
        ok = np.flatnonzero(peak <= limit)
        return float(cand[ok[0]] if ok.size else cand[np.argmin(peak)])

    @property
    def duration(self) -> float:
        """Transfer time [s]."""
        return self._params['duration']

    def _eval(self, tau):
        return _joint_eval(self._poly, tau)

    @classmethod
    def from_reference(cls, ref: ArrayLike, goal: ArrayLike, goal_yaw: float, *,
                       t0: float = 0.0, **params: Any) -> 'MinJerkTransfer':
        """Transfer from the reference sample ``ref`` (18,) (pos/vel/acc, yaw/rate/acc)."""
        r = _arr('MinJerkTransfer.from_reference', 'ref', ref, (L.REF_SIZE,), -np.inf, np.inf,
                 'reference sample (18,)')
        return cls(goal=goal, goal_yaw=goal_yaw, p0=r[L.RP], v0=r[L.RV], a0=r[L.RA],
                   yaw0=float(wrap_angle(r[L.RYAW])), yaw_rate0=r[L.RYAW_RATE],
                   yaw_acc0=r[L.RYAW_ACC], t0=t0, **params)


# ---------------------------------------------------------------- factory

KINDS: dict[str, type] = {c.kind: c for c in
                          (Hover, Step, Circle, Helix, Figure8, Waypoints, MinJerkTransfer)}
"""Trajectory kind name -> class."""


def make_trajectory(kind: str, **params: Any) -> Trajectory:
    """Build a trajectory of ``kind`` from keyword parameters (see each class for names/units).

    Raises:
        ConfigError: unknown kind, unknown/missing parameter, or a value outside its range.
    """
    cls = KINDS.get(kind)
    if cls is None:
        msg = f'trajectory kind: {kind!r} is not one of {sorted(KINDS)}'
        raise ConfigError(msg)
    sig = inspect.signature(cls.__init__)
    known = [n for n in sig.parameters if n != 'self']
    unknown = sorted(set(params) - set(known))
    if unknown:
        msg = f'{cls.__name__}: unknown parameter(s) {unknown}; allowed: {known}'
        raise ConfigError(msg)
    missing = [n for n in known if sig.parameters[n].default is inspect.Parameter.empty
               and n not in params]
    if missing:
        msg = f'{cls.__name__}: missing required parameter(s) {missing}'
        raise ConfigError(msg)
    return cls(**params)


def from_mapping(mapping: dict[str, Any]) -> Trajectory:
    """Build a trajectory from ``{'kind': ..., **parameters}`` (inverse of ``to_mapping``)."""
    params = dict(mapping)
    if 'kind' not in params:
        msg = f"trajectory mapping: missing 'kind' (one of {sorted(KINDS)})"
        raise ConfigError(msg)
    return make_trajectory(params.pop('kind'), **params)
