"""Typed value objects of the public API (frames and units on every field).

World frame ENU, body frame FLU, quaternion ``(x, y, z, w)`` rotating body vectors into the world
frame, SI units. Each object converts to and from the flat kernel arrays of :mod:`.layout`.
"""

from dataclasses import dataclass, field

import numpy as np

from quad_fntsmc.core import layout as L

_F64 = np.dtype(np.float64)
_ND = np.ndarray
_new = object.__new__
_IDENTITY_Q = np.array([0.0, 0.0, 0.0, 1.0])
_ZEROS3 = np.zeros(3)
_S3, _S4 = (3,), (4,)


def _vec(value, n):
    """``value`` as a new float64 array of shape ``(n,)`` (anything ``np.array`` takes and that
    holds ``n`` values once flattened); ConfigError otherwise.

    The common case, a float64 array of shape ``(n,)``, is one copy and no other allocation; every
    other input takes the general conversion (same values, same errors).
    """
    if type(value) is _ND and value.dtype is _F64 and value.shape == (n,):
        return value.copy()
    arr = np.array(value, dtype=np.float64)
    if arr.shape != (n,):
        arr = arr.reshape(-1)
        if arr.shape != (n,):
            from quad_fntsmc.errors import ConfigError
            msg = f'expected {n} values, got {arr.size}'
            raise ConfigError(msg)
    return arr


def _put(c, a, n, value):
    """``c[a:a + n] = value`` as ``_vec(value, n)`` would convert it (same values, same errors),
    without a temporary for the common case, a float64 array of shape ``(n,)``."""
    if type(value) is _ND and value.dtype is _F64 and value.shape == (n,):
        c[a:a + n] = value
    else:
        c[a:a + n] = _vec(value, n)


class _Default:
    """The default of a vector field of :class:`State` / :class:`Reference` (None is refused,
    as any value that is not three or four numbers)."""

    __slots__ = ()

    def __repr__(self):
        return 'default'


_DEFAULT = _Default()


class _Packed:
    """Vector fields kept as views of one private float64 array ``_c`` (the kernels' layout), made
    on first access: an object built per control step costs one array and the field copies into
    it, and the kernels take ``_c`` as it is. Subclasses name their views in ``_VIEWS`` (fields
    without a class-level default; an instance built without ``_c`` holds its fields itself)."""

    __slots__ = ()
    _VIEWS = {}

    def __getattr__(self, name):
        """A vector field, first read: its view of ``_c`` (kept)."""
        sl = self._VIEWS.get(name)
        d = self.__dict__
        if sl is None or '_c' not in d:
            raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')
        v = d[name] = d['_c'][sl]
        return v

    def __getstate__(self):
        """Pickle and copy: the fields' views are left out, and made again from ``_c``."""
        d = self.__dict__
        if '_c' not in d:           # built with its fields (Command's own __init__)
            return dict(d)
        return {k: v for k, v in d.items() if k not in self._VIEWS}


@dataclass(frozen=True, init=False)
class State(_Packed):
    """Rigid-body state of the vehicle.

    Attributes:
        position: [m] world ENU.
        velocity: [m/s] world ENU.
        quaternion: (x, y, z, w), body FLU -> world ENU.
        angular_velocity: [rad/s] body FLU.

    Each field is a float64 array of its length, a view of one private array of the first 13
    entries of the kernels' measurement layout (``layout.P``, ``V``, ``Q``, ``W``).
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    _VIEWS = {'position': L.P, 'velocity': L.V, 'quaternion': L.Q, 'angular_velocity': L.W}

    def __init__(self, position=_DEFAULT, velocity=_DEFAULT, quaternion=_DEFAULT,
                 angular_velocity=_DEFAULT):
        """Copy every field into the private array (anything ``np.array`` takes that holds the
        field's count of values once flattened; ConfigError otherwise). Left out: zeros, the
        identity quaternion."""
        p = _ZEROS3 if position is _DEFAULT else position
        v = _ZEROS3 if velocity is _DEFAULT else velocity
        q = _IDENTITY_Q if quaternion is _DEFAULT else quaternion
        w = _ZEROS3 if angular_velocity is _DEFAULT else angular_velocity
        if not (type(p) is _ND and type(v) is _ND and type(q) is _ND and type(w) is _ND
                and p.shape == _S3 and v.shape == _S3 and q.shape == _S4 and w.shape == _S3
                and p.dtype is _F64 and v.dtype is _F64 and q.dtype is _F64
                and w.dtype is _F64):
            p, v, q, w = _vec(p, 3), _vec(v, 3), _vec(q, 4), _vec(w, 3)
        c = np.concatenate((p, v, q, w))        # one copy of them all
        self.__dict__['_c'] = c     # frozen: write the instance dict, as object.__setattr__ does

    def is_finite(self):
        """True when every field is finite and the quaternion is not zero."""
        c = self._c
        return bool(np.isfinite(c).all() and c[6:10].any())

    def to_meas(self, adapt=True, out=None):
        """The kernel measurement array (layout.MEAS_SIZE); ``adapt`` enables online estimation."""
        m = np.empty(L.MEAS_SIZE) if out is None else out
        m[0:13] = self._c
        m[L.ADAPT] = 1.0 if adapt else 0.0
        return m

    @classmethod
    def from_array(cls, x):
        """From a plant state or measurement array (first 13 entries)."""
        x = np.asarray(x, dtype=np.float64)
        if cls is State and x.ndim == 1 and x.shape[0] >= 13:
            # one private copy of the 13 entries (the values the constructor would store,
            # without its per-field conversion)
            s = _new(cls)
            s.__dict__['_c'] = x[:13].copy()
            return s
        return cls(x[L.P], x[L.V], x[L.Q], x[L.W])     # the constructor copies


@dataclass(frozen=True, init=False)
class Reference(_Packed):
    """A trajectory sample (flat outputs and their derivatives).

    Attributes:
        position [m], velocity [m/s], acceleration [m/s^2], jerk [m/s^3], snap [m/s^4]: world ENU.
        yaw [rad] (ENU, from +x towards +y), yaw_rate [rad/s], yaw_acc [rad/s^2].

    The vectors are float64 arrays, views of one private array in the kernels' reference layout
    (``layout.REF_SIZE``, the scalars at ``RYAW``, ``RYAW_RATE``, ``RYAW_ACC`` too); the scalars
    are floats.
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    jerk: np.ndarray = field(default_factory=lambda: np.zeros(3))
    snap: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    yaw_rate: float = 0.0
    yaw_acc: float = 0.0

    _VIEWS = {'position': L.RP, 'velocity': L.RV, 'acceleration': L.RA, 'jerk': L.RJ,
              'snap': L.RS}

    def __init__(self, position=_DEFAULT, velocity=_DEFAULT, acceleration=_DEFAULT,
                 jerk=_DEFAULT, snap=_DEFAULT, yaw=0.0, yaw_rate=0.0, yaw_acc=0.0):
        """Copy the vectors into the private array (as :class:`State`; left out: zeros) and
        store the scalars as floats."""
        c = np.empty(L.REF_SIZE)
        for a, value in ((0, position), (3, velocity), (6, acceleration), (9, jerk),
                         (12, snap)):
            if value is _DEFAULT:
                c[a:a + 3] = 0.0
            else:
                _put(c, a, 3, value)
        d = self.__dict__       # frozen: write the instance dict, as object.__setattr__ does
        d['yaw'] = c[L.RYAW] = float(yaw)
        d['yaw_rate'] = c[L.RYAW_RATE] = float(yaw_rate)
        d['yaw_acc'] = c[L.RYAW_ACC] = float(yaw_acc)
        d['_c'] = c

    def to_array(self, out=None):
        """The kernel reference array (layout.REF_SIZE)."""
        if out is None:
            return self._c.copy()
        out[:L.REF_SIZE] = self._c
        return out

    def advanced(self, dt):
        """The sample carried ``dt`` [s] forward (or back) along its own derivatives (Taylor to
        the snap; yaw wrapped): a consumer whose clock falls between two samples evaluates the
        reference at its own time instead of jumping a sample period at a time."""
        p, v, a, j, s = self.position, self.velocity, self.acceleration, self.jerk, self.snap
        h = dt * dt
        yaw = self.yaw + self.yaw_rate * dt + 0.5 * self.yaw_acc * h
        return Reference(p + dt * (v + dt / 2 * (a + dt / 3 * (j + dt / 4 * s))),
                         v + dt * (a + dt / 2 * (j + dt / 3 * s)), a + dt * (j + dt / 2 * s),
                         j + dt * s, s, (yaw + np.pi) % (2 * np.pi) - np.pi,
                         self.yaw_rate + self.yaw_acc * dt, self.yaw_acc)

    @classmethod
    def from_array(cls, r):
        """From a kernel reference array (e.g. ``trajectory.sample(t)``)."""
        r = np.asarray(r, dtype=np.float64)
        if cls is Reference and r.ndim == 1 and r.shape[0] >= L.REF_SIZE:
            # one private copy of the sample (the values the constructor would store, without
            # its per-field conversion)
            c = r[:L.REF_SIZE].copy()
            s = _new(cls)
            s.__dict__.update(_c=c, yaw=c.item(L.RYAW), yaw_rate=c.item(L.RYAW_RATE),
                              yaw_acc=c.item(L.RYAW_ACC))
            return s
        return cls(r[L.RP], r[L.RV], r[L.RA], r[L.RJ], r[L.RS],     # the constructor copies
                   r[L.RYAW], r[L.RYAW_RATE], r[L.RYAW_ACC])


@dataclass(frozen=True)
class AttitudeSetpoint:
    """Position loop -> attitude loop.

    Attributes:
        thrust: collective thrust [N] along body +z.
        quaternion: desired attitude (x, y, z, w), body -> world.
        body_rate: desired body rate feed-forward [rad/s] FLU.
        body_accel: desired body angular acceleration feed-forward [rad/s^2] FLU.
        valid: False when the position loop could not compute an executable setpoint.
    """

    thrust: float = 0.0
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    body_rate: np.ndarray = field(default_factory=lambda: np.zeros(3))
    body_accel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    valid: bool = True

    def __post_init__(self):
        """Normalise field types."""
        d = self.__dict__       # frozen: write the instance dict, as object.__setattr__ does
        d['thrust'] = float(d['thrust'])
        d['quaternion'] = _vec(d['quaternion'], 4)
        d['body_rate'] = _vec(d['body_rate'], 3)
        d['body_accel'] = _vec(d['body_accel'], 3)
        d['valid'] = bool(d['valid'])

    def to_array(self, out=None):
        """The kernel attitude-setpoint array (layout.ATTSP_SIZE)."""
        a = np.empty(L.ATTSP_SIZE) if out is None else out
        a[L.SP_THRUST] = self.thrust
        a[L.SP_Q] = self.quaternion
        a[L.SP_W] = self.body_rate
        a[L.SP_WDOT] = self.body_accel
        a[L.SP_VALID] = 1.0 if self.valid else 0.0
        return a

    @classmethod
    def from_array(cls, a):
        """From a kernel attitude-setpoint array."""
        a = np.asarray(a, dtype=np.float64)
        return cls(a[L.SP_THRUST], a[L.SP_Q], a[L.SP_W], a[L.SP_WDOT],     # the constructor copies
                   a[L.SP_VALID] > 0.5)


@dataclass(frozen=True)
class PositionInfo:
    """Diagnostics of one position-loop update.

    Attributes:
        u_p: virtual control (commanded acceleration, gravity excluded) [m/s^2] ENU.
        fhat: network estimate of the lumped position disturbance [m/s^2] (zeros without one).
        s: sliding variable per axis (zeros for controllers without one).
        weight_norm: norm of the position networks' weights.
        saturated: u_p was clamped by the tilt or thrust limit.
    """

    u_p: np.ndarray
    fhat: np.ndarray
    s: np.ndarray
    weight_norm: float
    saturated: bool

    @classmethod
    def from_array(cls, p):
        """From a kernel position-info array."""
        p = np.asarray(p, dtype=np.float64)
        return cls(p[L.PI_UP].copy(), p[L.PI_FHAT].copy(), p[L.PI_S].copy(),
                   float(p[L.PI_WNORM]), bool(p[L.PI_SAT] > 0.5))


@dataclass(frozen=True)
class Command(_Packed):
    """Controller output: what the mixer or the autopilot receives.

    Attributes:
        thrust: collective thrust [N] along body +z (FLU).
        torque: [N m] body FLU.
        valid: False when the inputs were invalid (NaN/inf); thrust and torque are then safe
            finite values and the caller must fail safe.
        saturated: the command was clipped to the vehicle's limits.
        attitude_d: desired roll, pitch, yaw [rad] (ZYX).
        fhat: attitude-channel disturbance estimate [rad/s^2] (zeros without a network).
        s: attitude sliding variable (zeros for controllers without one).
        weight_norm: norm of the attitude networks' weights.
    """

    thrust: float
    torque: np.ndarray
    valid: bool
    saturated: bool = False
    attitude_d: np.ndarray = field(default_factory=lambda: np.zeros(3))
    fhat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    weight_norm: float = 0.0

    _VIEWS = {'torque': L.O_TORQUE, 'attitude_d': L.O_ATT_D, 'fhat': L.O_FHAT, 's': L.O_S}

    @classmethod
    def from_array(cls, o):
        """From a kernel output array."""
        o = np.array(o, dtype=np.float64)      # one private copy: the vectors are views of it
        return cls(float(o[L.O_THRUST]), o[L.O_TORQUE], bool(o[L.O_VALID] > 0.5),
                   bool(o[L.O_SAT] > 0.5), o[L.O_ATT_D], o[L.O_FHAT], o[L.O_S],
                   float(o[L.O_WNORM]))


def command_from_out(o):
    """``Command.from_array(o)`` for a new float64 kernel output array ``o`` (layout.OUT_SIZE,
    1-D) that the Command may keep: its vectors are views of ``o`` (made on first read), no
    copy. Same fields and values; built without the dataclass ``__init__`` (Command has no
    ``__post_init__``)."""
    c = _new(Command)
    c.__dict__.update(_c=o, thrust=o.item(L.O_THRUST), valid=o.item(L.O_VALID) > 0.5,
                      saturated=o.item(L.O_SAT) > 0.5, weight_norm=o.item(L.O_WNORM))
    return c


@dataclass(frozen=True)
class RatesCommand:
    """Attitude half -> an autopilot's rate loop: thrust and body-rate command.

    Attributes:
        thrust: collective thrust [N] along body +z (FLU).
        body_rate: body-rate command (3,) [rad/s] FLU.
        valid: False when the inputs were invalid (NaN/inf); the thrust is then the nominal
            hover thrust, the rates are zero and the caller must fail safe.
        saturated: the thrust or a rate was clipped to its limit.
    """

    thrust: float
    body_rate: np.ndarray
    valid: bool
    saturated: bool = False

    def __post_init__(self):
        """Normalise field types."""
        object.__setattr__(self, 'thrust', float(self.thrust))
        object.__setattr__(self, 'body_rate', _vec(self.body_rate, 3))
        object.__setattr__(self, 'valid', bool(self.valid))
        object.__setattr__(self, 'saturated', bool(self.saturated))

    @classmethod
    def from_array(cls, r):
        """From a kernel rates-output array (layout.RATES_OUT_SIZE)."""
        r = np.asarray(r, dtype=np.float64)
        return cls(float(r[L.R_THRUST]), r[L.R_RATE].copy(), bool(r[L.R_VALID] > 0.5),
                   bool(r[L.R_SAT] > 0.5))
