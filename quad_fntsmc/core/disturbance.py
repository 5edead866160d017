"""Disturbance models for the plant: constant, sinusoidal, mean wind, turbulence and 1-cosine gusts.

:class:`Disturbance` is a frozen, validated description (Python side); :meth:`Disturbance.as_array`
packs it into a flat float64 ``dist`` array of fixed size :data:`DIST_SIZE` (a batch is a
``(N, DIST_SIZE)`` array), evaluated inside the integrator by the compiled
:func:`eval_disturbance`.

Units and where each part acts
------------------------------
* **Force/torque part, in acceleration units** (as algorithm.md 6.2 specifies ``d_t``, ``d_a``):
  ``a_dist(t) = accel_const + accel_amp * sin(accel_freq * t + accel_phase)`` [m/s^2] world ENU
  and ``alpha_dist(t) = alpha_const + alpha_amp * sin(alpha_freq * t + alpha_phase)`` [rad/s^2]
  body FLU, per axis, with *absolute* time ``t`` [s]. Both are zero for ``t < t_start``.
  :func:`quad_fntsmc.core.dynamics.derivative` converts them with the **true** vehicle's mass and
  inertia (``F = m a_dist``, ``tau = I alpha_dist``), so a scenario written in accelerations acts
  identically whatever the vehicle, and the controller's nominal model does not enter.
  A cosine is a sine with phase ``pi/2`` (:meth:`Disturbance.section_6_2` builds the 6.2 set).
* **Wind** [m/s] world ENU, acting *only* through drag (air-relative velocity ``v - v_wind``),
  at every time (``t_start`` does not gate it):
  ``v_wind(t, p) = wind_mean + gust(t, p) + sum of discrete 1-cosine gusts``.

Turbulence model (Dryden-like, sum of sinusoids)
------------------------------------------------
Continuous turbulence follows the *Dryden* spectral form of MIL-F-8785C (also MIL-HDBK-1797),
approximated by :data:`GUST_K` plane waves per world axis ``j``::

    gust_j(t, p) = sum_k a_jk sin(W_jk (V t - e_jk . p) + phi_jk)

``W_jk`` [rad/m] are spatial frequencies drawn stratified log-uniformly in
``[0.05/L_j, 20/L_j]`` (``L_j = gust_length``), ``phi_jk`` uniform phases, ``e_jk`` random unit
travel directions, all from ``numpy.random.default_rng(seed)`` (deterministic per seed).
Amplitudes follow the Dryden PSD, ``a_jk = sqrt(2 Phi_j(W_jk) dW_jk)``, with the longitudinal form
``Phi(W) = sigma^2 (2L/pi) / (1 + (L W)^2)`` for the horizontal axes x, y and the transverse form
``Phi(W) = sigma^2 (L/pi) (1 + 3 (L W)^2) / (1 + (L W)^2)^2`` for the vertical axis z, then
rescaled so that ``sum_k a_jk^2 / 2 = sigma_j^2`` exactly (``sigma_j = gust_intensity``, the rms
[m/s]). ``V`` [m/s] is the speed at which the field sweeps past the vehicle (Taylor's frozen
turbulence): ``gust_speed`` if given, else ``max(|wind_mean|, 1 m/s)``; a vehicle at rest sees
temporal frequencies ``W V``, a moving one sees them Doppler-shifted through ``e . p``. This is a
"Dryden-like" engineering approximation (same rms and spectral shape, one intensity and length per
axis, world axes instead of the mean-wind axes), not the shaping-filter form of the standard.

Discrete gusts follow the MIL-F-8785C "1-cosine" shape, full cycle:
``v(t) = peak/2 (1 - cos(2 pi (t - t0)/duration))`` for ``t0 <= t <= t0 + duration``, zero outside
(peak value ``peak`` [m/s] at mid-duration). At most :data:`MAX_GUST_EVENTS` events.

``dist`` layout (indices below; all float64)
--------------------------------------------
``D_T_START`` t_start [s]; ``D_ACC_C``, ``D_ACC_AMP``, ``D_ACC_FREQ``, ``D_ACC_PHASE`` (3 each,
[m/s^2], [m/s^2], [rad/s], [rad]); ``D_ALP_C``, ``D_ALP_AMP``, ``D_ALP_FREQ``, ``D_ALP_PHASE``
(3 each, [rad/s^2], [rad/s^2], [rad/s], [rad]); ``D_WIND`` mean wind (3) [m/s]; ``D_GUST_SPEED``
V [m/s] (0 = no turbulence); ``D_N_EVENTS`` number of 1-cosine events; ``D_GUST`` turbulence
table, ``GUST_K`` rows per axis (axis-major), each row ``(a [m/s], W [rad/m], phi [rad],
e_x, e_y, e_z)``; ``D_EVENTS`` event table, rows ``(t0 [s], duration [s], peak_x, peak_y, peak_z
[m/s])``. An all-zero array means no disturbance.
"""

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

from quad_fntsmc.core.config import dataclass_from_mapping
from quad_fntsmc.core.mathutil import JIT
from quad_fntsmc.errors import ConfigError

GUST_K = 8
"""Sinusoids per axis in the turbulence approximation."""
MAX_GUST_EVENTS = 8
"""Maximum number of discrete 1-cosine gusts in one :class:`Disturbance`."""
GUST_ROW = 6
EVENT_ROW = 5

D_T_START = 0
_AC, _AA, _AF, _AP = 1, 4, 7, 10     # accel: const, amp, freq, phase (first index of 3)
_LC, _LA, _LF, _LP = 13, 16, 19, 22  # alpha: const, amp, freq, phase
_WM = 25                             # mean wind
D_ACC_C = slice(_AC, _AC + 3)
D_ACC_AMP = slice(_AA, _AA + 3)
D_ACC_FREQ = slice(_AF, _AF + 3)
D_ACC_PHASE = slice(_AP, _AP + 3)
D_ALP_C = slice(_LC, _LC + 3)
D_ALP_AMP = slice(_LA, _LA + 3)
D_ALP_FREQ = slice(_LF, _LF + 3)
D_ALP_PHASE = slice(_LP, _LP + 3)
D_WIND = slice(_WM, _WM + 3)
D_GUST_SPEED = 28
D_N_EVENTS = 29
_GUST0 = 30
D_GUST = slice(_GUST0, _GUST0 + 3 * GUST_K * GUST_ROW)
_EVENT0 = _GUST0 + 3 * GUST_K * GUST_ROW
D_EVENTS = slice(_EVENT0, _EVENT0 + MAX_GUST_EVENTS * EVENT_ROW)
DIST_SIZE = _EVENT0 + MAX_GUST_EVENTS * EVENT_ROW
"""Length of a ``dist`` array (fixed, so a batch is ``(N, DIST_SIZE)``)."""

_GUST_BAND = (0.05, 20.0)   # spatial-frequency band, in units of 1/L

# name -> (low, high, description); vectors are 3 values, each in range
VECTOR_FIELDS = {
    'accel_const': (-1e3, 1e3, 'constant acceleration disturbance [m/s^2], world ENU'),
    'alpha_const': (-1e4, 1e4, 'constant angular acceleration disturbance [rad/s^2], body FLU'),
    'accel_amp': (-1e3, 1e3, 'sinusoidal acceleration amplitude [m/s^2], world ENU'),
    'accel_freq': (0.0, 1e4, 'sinusoidal acceleration frequency [rad/s]'),
    'accel_phase': (-1e3, 1e3, 'sinusoidal acceleration phase [rad]'),
    'alpha_amp': (-1e4, 1e4, 'sinusoidal angular acceleration amplitude [rad/s^2], body FLU'),
    'alpha_freq': (0.0, 1e4, 'sinusoidal angular acceleration frequency [rad/s]'),
    'alpha_phase': (-1e3, 1e3, 'sinusoidal angular acceleration phase [rad]'),
    'wind_mean': (-100.0, 100.0, 'mean wind velocity [m/s], world ENU'),
    'gust_intensity': (0.0, 50.0, 'turbulence rms per axis [m/s] (scalar or 3)'),
    'gust_length': (0.1, 1e4, 'turbulence length scale per axis [m] (scalar or 3)'),
}
_OPEN_LOW = {'gust_length'}


def _bad_range(name, value, lo, hi, desc):
    lb = '(' if name in _OPEN_LOW else '['
    return f'Disturbance.{name}: {value!r} is outside {lb}{lo:g}, {hi:g}] ({desc})'


def _check_scalar(name, value, lo, hi, desc, lo_open=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        msg = f'Disturbance.{name}: {value!r} is not a number ({desc})'
        raise ConfigError(msg) from None
    if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
        lb = '(' if lo_open else '['
        msg = f'Disturbance.{name}: {value!r} is outside {lb}{lo:g}, {hi:g}] ({desc})'
        raise ConfigError(msg)
    return v


@dataclass(frozen=True)
class Disturbance:
    """A validated combination of disturbance models (all default to zero = no disturbance).

    Attributes (vectors are 3 values or a scalar broadcast to 3; see the module docstring):
        t_start: force/torque disturbances act only for ``t >= t_start`` [s] (wind always acts).
        accel_const: constant acceleration [m/s^2], world ENU (applied as ``m_true * a``).
        alpha_const: constant angular acceleration [rad/s^2], body FLU (applied as ``I_true a``).
        accel_amp, accel_freq, accel_phase: ``amp sin(freq t + phase)`` per world axis
            [m/s^2], [rad/s], [rad].
        alpha_amp, alpha_freq, alpha_phase: the same for the body angular acceleration
            [rad/s^2], [rad/s], [rad].
        wind_mean: mean wind [m/s], world ENU (acts through drag only).
        gust_intensity: Dryden-like turbulence rms per axis [m/s], 0 = no turbulence.
        gust_length: turbulence length scale per axis [m].
        gust_speed: speed [m/s] at which the frozen turbulence sweeps past the vehicle; None =
            ``max(|wind_mean|, 1 m/s)``.
        gust_events: discrete 1-cosine gusts, a sequence of ``(t0 [s], duration [s], peak (3,)
            [m/s])``, at most :data:`MAX_GUST_EVENTS`.
        seed: integer seed of the turbulence phases, frequencies and directions.
    """

    t_start: float = 0.0
    accel_const: tuple = (0.0, 0.0, 0.0)
    alpha_const: tuple = (0.0, 0.0, 0.0)
    accel_amp: tuple = (0.0, 0.0, 0.0)
    accel_freq: tuple = (0.0, 0.0, 0.0)
    accel_phase: tuple = (0.0, 0.0, 0.0)
    alpha_amp: tuple = (0.0, 0.0, 0.0)
    alpha_freq: tuple = (0.0, 0.0, 0.0)
    alpha_phase: tuple = (0.0, 0.0, 0.0)
    wind_mean: tuple = (0.0, 0.0, 0.0)
    gust_intensity: tuple = (0.0, 0.0, 0.0)
    gust_length: tuple = (20.0, 20.0, 20.0)
    gust_speed: object = None
    gust_events: tuple = ()
    seed: int = 0

    def __post_init__(self):
        """Validate every field (raises ConfigError naming it); store vectors as float tuples."""
        v = _check_scalar('t_start', self.t_start, 0.0, 1e7, 'disturbance start time [s]')
        object.__setattr__(self, 't_start', v)
        for name, (lo, hi, desc) in VECTOR_FIELDS.items():
            raw = getattr(self, name)
            try:
                arr = np.asarray(raw, dtype=np.float64)
            except (TypeError, ValueError):
                msg = f'Disturbance.{name}: {raw!r} is not 3 numbers ({desc})'
                raise ConfigError(msg) from None
            if arr.ndim == 0:
                arr = np.full(3, float(arr))
            if arr.shape != (3,):
                msg = f'Disturbance.{name}: expected a scalar or 3 values, got shape {arr.shape}'
                raise ConfigError(msg)
            for x in arr:
                if not math.isfinite(x) or x < lo or x > hi or (name in _OPEN_LOW and x == lo):
                    msg = _bad_range(name, float(x), lo, hi, desc)
                    raise ConfigError(msg)
            object.__setattr__(self, name, tuple(float(x) for x in arr))
        if self.gust_speed is not None:
            v = _check_scalar('gust_speed', self.gust_speed, 0.0, 200.0,
                              'turbulence convection speed [m/s]', lo_open=True)
            object.__setattr__(self, 'gust_speed', v)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or not 0 <= int(self.seed) < 2 ** 63:
            msg = f'Disturbance.seed: {self.seed!r} is not an integer in [0, 2^63)'
            raise ConfigError(msg)
        object.__setattr__(self, 'seed', int(self.seed))
        events = self.gust_events if self.gust_events is not None else ()
        try:
            events = list(events)
        except TypeError:
            msg = (f'Disturbance.gust_events: {self.gust_events!r} is not a list of '
                   f'(t0, duration, peak)')
            raise ConfigError(msg) from None
        if len(events) > MAX_GUST_EVENTS:
            msg = (f'Disturbance.gust_events: {len(events)} events, at most {MAX_GUST_EVENTS} '
                   f'allowed')
            raise ConfigError(msg)
        clean = []
        for i, ev in enumerate(events):
            where = f'gust_events[{i}]'
            try:
                t0, dur, peak = ev
            except (TypeError, ValueError):
                msg = f'Disturbance.{where}: {ev!r} is not (t0 [s], duration [s], peak (3,) [m/s])'
                raise ConfigError(msg) from None
            t0 = _check_scalar(f'{where}.t0', t0, 0.0, 1e7, 'gust start [s]')
            dur = _check_scalar(f'{where}.duration', dur, 0.0, 1e4, 'gust duration [s]',
                                lo_open=True)
            try:
                pk = np.broadcast_to(np.asarray(peak, dtype=np.float64), (3,))
            except (TypeError, ValueError):
                msg = f'Disturbance.{where}.peak: {peak!r} is not 3 numbers (gust peak [m/s])'
                raise ConfigError(msg) from None
            for x in pk:
                if not math.isfinite(x) or abs(x) > 100.0:
                    msg = (f'Disturbance.{where}.peak: {float(x)!r} is outside [-100, 100] '
                           f'(gust peak [m/s])')
                    raise ConfigError(msg)
            clean.append((t0, dur, tuple(float(x) for x in pk)))
        object.__setattr__(self, 'gust_events', tuple(clean))

    # ----- construction helpers -----------------------------------------------------------
    @classmethod
    def from_mapping(cls, values):
        """Build from a mapping (e.g. YAML); unknown keys raise ConfigError."""
        return dataclass_from_mapping(cls, values)

    def to_mapping(self):
        """Plain mapping of the fields (lists instead of tuples, for YAML / JSON)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == 'gust_events':
                v = [[t0, d, list(p)] for t0, d, p in v]
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out

    @classmethod
    def section_6_2(cls, t_start=10.0, **extra):
        """The algorithm.md 6.2 test set, per axis as written (no NED->ENU flip).

        ``d_t = [0.8 sin 0.8t, 0.8 cos 0.8t, 0.5 sin t]`` m/s^2 and
        ``d_a = [3 sin 2t, 3 cos 2t, sin t]`` rad/s^2, acting from ``t_start`` [s].
        """
        h = 0.5 * math.pi
        return cls(t_start=t_start,
                   accel_amp=(0.8, 0.8, 0.5), accel_freq=(0.8, 0.8, 1.0),
                   accel_phase=(0.0, h, 0.0),
                   alpha_amp=(3.0, 3.0, 1.0), alpha_freq=(2.0, 2.0, 1.0),
                   alpha_phase=(0.0, h, 0.0), **extra)

    # ----- packing --------------------------------------------------------------------------
    def effective_gust_speed(self):
        """The turbulence convection speed V [m/s] actually used."""
        if self.gust_speed is not None:
            return self.gust_speed
        return max(float(np.linalg.norm(self.wind_mean)), 1.0)

    def gust_table(self):
        """Turbulence table, shape (3, GUST_K, 6): rows (a [m/s], W [rad/m], phi, e_x, e_y, e_z).

        Deterministic for a given ``seed`` (numpy ``default_rng(seed)``).
        """
        rng = np.random.default_rng(self.seed)
        table = np.zeros((3, GUST_K, GUST_ROW))
        for j in range(3):
            sigma = self.gust_intensity[j]
            length = self.gust_length[j]
            edges = np.geomspace(_GUST_BAND[0] / length, _GUST_BAND[1] / length, GUST_K + 1)
            u = rng.random(GUST_K)
            w = edges[:-1] * (edges[1:] / edges[:-1]) ** u
            dw = np.diff(edges)
            lw2 = (length * w) ** 2
            if j < 2:
                psd = (2.0 * length / math.pi) / (1.0 + lw2)
            else:
                psd = (length / math.pi) * (1.0 + 3.0 * lw2) / (1.0 + lw2) ** 2
            amp = np.sqrt(2.0 * psd * dw)
            amp *= math.sqrt(2.0) / math.sqrt(np.sum(amp ** 2))   # sum a^2/2 = 1
            phase = rng.uniform(0.0, 2.0 * math.pi, GUST_K)
            e = rng.normal(size=(GUST_K, 3))
            e /= np.linalg.norm(e, axis=1, keepdims=True)
            table[j, :, 0] = sigma * amp
            table[j, :, 1] = w
            table[j, :, 2] = phase
            table[j, :, 3:6] = e
        return table

    def as_array(self):
        """Flat float64 ``dist`` array of length :data:`DIST_SIZE` (layout in the module doc)."""
        d = np.zeros(DIST_SIZE)
        d[D_T_START] = self.t_start
        d[D_ACC_C] = self.accel_const
        d[D_ACC_AMP] = self.accel_amp
        d[D_ACC_FREQ] = self.accel_freq
        d[D_ACC_PHASE] = self.accel_phase
        d[D_ALP_C] = self.alpha_const
        d[D_ALP_AMP] = self.alpha_amp
        d[D_ALP_FREQ] = self.alpha_freq
        d[D_ALP_PHASE] = self.alpha_phase
        d[D_WIND] = self.wind_mean
        if any(s > 0.0 for s in self.gust_intensity):
            d[D_GUST_SPEED] = self.effective_gust_speed()
            d[D_GUST] = self.gust_table().ravel()
        d[D_N_EVENTS] = len(self.gust_events)
        for i, (t0, dur, pk) in enumerate(self.gust_events):
            k = _EVENT0 + i * EVENT_ROW
            d[k] = t0
            d[k + 1] = dur
            d[k + 2:k + 5] = pk
        return d


NO_DISTURBANCE = Disturbance()
"""The empty disturbance (``NO_DISTURBANCE.as_array()`` is all zeros)."""


@numba.njit(**JIT)
def eval_disturbance(dist, t, pos, accel_world_out, alpha_body_out, wind_world_out):
    """Evaluate the packed disturbance ``dist`` at time t [s] and world position pos [m].

    Writes (all (3,) arrays):
        accel_world_out: disturbance acceleration [m/s^2], world ENU (zero for t < t_start);
            the caller multiplies by the true mass to get the force.
        alpha_body_out: disturbance angular acceleration [rad/s^2], body FLU (zero for
            t < t_start); the caller multiplies by the true inertia to get the torque.
        wind_world_out: wind velocity [m/s], world ENU (mean + turbulence + 1-cosine gusts).
    """
    eval_forcing(dist, t, accel_world_out, alpha_body_out)
    eval_wind(dist, t, pos, wind_world_out)


@numba.njit(**JIT)
def eval_forcing(dist, t, accel_world_out, alpha_body_out):
    """The force/torque part of :func:`eval_disturbance` (accelerations, zero before t_start)."""
    on = t >= dist[D_T_START]
    for j in range(3):
        a = 0.0
        al = 0.0
        if on:
            a = dist[_AC + j]
            amp = dist[_AA + j]
            if amp != 0.0:
                a += amp * math.sin(dist[_AF + j] * t + dist[_AP + j])
            al = dist[_LC + j]
            amp = dist[_LA + j]
            if amp != 0.0:
                al += amp * math.sin(dist[_LF + j] * t + dist[_LP + j])
        accel_world_out[j] = a
        alpha_body_out[j] = al


@numba.njit(**JIT)
def eval_wind(dist, t, pos, wind_world_out):
    """The wind part of :func:`eval_disturbance`: mean + turbulence + 1-cosine gusts [m/s]."""
    for j in range(3):
        wind_world_out[j] = dist[_WM + j]
    vg = dist[D_GUST_SPEED]
    if vg > 0.0:
        vt = vg * t
        for j in range(3):
            s = 0.0
            for k in range(GUST_K):
                r = _GUST0 + (j * GUST_K + k) * GUST_ROW
                amp = dist[r]
                if amp != 0.0:
                    ep = dist[r + 3] * pos[0] + dist[r + 4] * pos[1] + dist[r + 5] * pos[2]
                    s += amp * math.sin(dist[r + 1] * (vt - ep) + dist[r + 2])
            wind_world_out[j] += s
    n = int(dist[D_N_EVENTS])
    for i in range(n):
        r = _EVENT0 + i * EVENT_ROW
        t0 = dist[r]
        dur = dist[r + 1]
        if dur > 0.0 and t >= t0 and t <= t0 + dur:
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t - t0) / dur))
            wind_world_out[0] += shape * dist[r + 2]
            wind_world_out[1] += shape * dist[r + 3]
            wind_world_out[2] += shape * dist[r + 4]
