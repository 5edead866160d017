"""Vehicle parameters: a validated, frozen description of one quadrotor (X frame, body FLU).

The default is the 1.5 kg reference quadrotor (PX4 Gazebo Iris values, design note
algorithm.md 5.1). Any mass, inertia, arm length and rotor limits can be given; everything
else is derived (allocation matrix, thrust and torque limits, hover thrust).

Fields left out are not copied from the reference but scaled from what was given
(:data:`SCALING`, docs/scheduling.md): drag is rotor drag, proportional to thrust, so the linear
drag scales with the mass and the rotational drag with mass x arm length^2; the rotor inertia
scales with mass x arm length^2 (rotor mass with the vehicle's, radius with the arm). Rotor time
constants do not follow from size (a 30 g brushed micro has 70 ms rotors, a 1.5 kg brushless
one 15-25 ms), so they keep the reference's values, with a :class:`VehicleWarning` when the mass
is far from the reference's. A set that is physically odd but possible (drag above 1 m/s^2 per
m/s, thrust-to-weight below 1.5) is accepted with a :class:`VehicleWarning`.

Rotor layout (body FLU, PX4 quad-X numbering): 1 front-right, 2 rear-left, 3 front-left,
4 rear-right, each ``arm_length`` from the centre at 45 degrees. Rotors 1 and 2 spin
counter-clockwise seen from above (+z FLU), rotors 3 and 4 clockwise.
"""

import math
import warnings
from dataclasses import dataclass, fields

import numpy as np

from quad_fntsmc.core.config import dataclass_from_mapping
from quad_fntsmc.core.mathutil import GRAVITY
from quad_fntsmc.errors import ConfigError

ROTOR_XY = np.array([[1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0]]) / math.sqrt(2.0)
"""Unit rotor directions in the body x-y plane (FLU), rows = rotors 1..4."""

ROTOR_SPIN = np.array([1.0, 1.0, -1.0, -1.0])
"""+1: the rotor spins counter-clockwise seen from above (angular velocity along body +z)."""

# (name, low, high, low_open, description) for each scalar field
SCALAR_RANGES = {
    'mass': (0.01, 1000.0, True, 'vehicle mass [kg]'),
    'arm_length': (0.01, 10.0, True, 'centre-to-rotor distance [m]'),
    'k_f': (0.0, 1.0, True, 'rotor thrust coefficient f = k_f w^2 [N/(rad/s)^2]'),
    'c_m': (0.0, 1.0, False, 'rotor drag torque per thrust [m]'),
    'omega_max': (1.0, 1e5, True, 'maximum rotor speed [rad/s]'),
    'omega_min': (0.0, 1e5, False, 'minimum rotor speed while armed [rad/s]'),
    'tau_up': (0.0, 10.0, False, 'rotor time constant spinning up [s] (0 = instant)'),
    'tau_down': (0.0, 10.0, False, 'rotor time constant spinning down [s] (0 = instant)'),
    'rotor_inertia': (0.0, 1.0, False, 'rotor + propeller inertia about its axis [kg m^2]'),
    'gravity': (0.0, 100.0, False, 'gravity [m/s^2], acting along world -z (ENU)'),
}
VECTOR_RANGES = {
    'inertia': (0.0, 1e4, True, 'principal moments of inertia Ixx, Iyy, Izz [kg m^2]'),
    'drag_force': (0.0, 1e3, False, 'linear drag, body-axis coefficients A_t = -K_t v_air [N s/m]'),
    'drag_torque': (0.0, 1e3, False, 'rotational drag A_r = -K_r w [N m s/rad]'),
}


class VehicleWarning(UserWarning):
    """A VehicleParams that is accepted but probably not what was meant (see the module doc)."""


REFERENCE = dict(mass=1.5, arm_length=0.25, tau_up=0.0125, tau_down=0.025,
                 rotor_inertia=3.0e-5, drag_force=(0.25, 0.25, 0.30),
                 drag_torque=(0.01, 0.01, 0.015))
"""The 1.5 kg reference vehicle's values that the scaled fields start from."""

SCALING = {'drag_force': (1, 0), 'drag_torque': (1, 2), 'rotor_inertia': (1, 2)}
"""Field left out -> (a, b): reference value x (mass ratio)^a x (arm-length ratio)^b."""

MASS_FAR = 4.0
"""A mass this many times above or below the reference's, with the rotor time constants left
out, warns (they keep the reference's 12.5 / 25 ms)."""
DRAG_ODD = 1.0
"""[1/s] a linear drag deceleration above this (drag_force / mass, m/s^2 per m/s) warns."""
TWR_ODD = 1.5
"""A thrust-to-weight ratio below this warns (little margin to hold altitude while tilting)."""


def _scaled(value, factor):
    """A scalar or 3-tuple field value times ``factor``, as a float or a tuple of floats."""
    out = np.asarray(value, dtype=np.float64) * factor
    return tuple(float(v) for v in out) if out.ndim else float(out)


@dataclass(frozen=True)
class VehicleParams:
    """A quadrotor's physical parameters, validated on construction (raises ConfigError).

    Attributes:
        mass: [kg].
        inertia: diagonal inertia (Ixx, Iyy, Izz) [kg m^2], body FLU.
        arm_length: centre-to-rotor distance [m] (X frame, rotors at 45 degrees).
        k_f: thrust coefficient, rotor thrust f = k_f * w^2 [N/(rad/s)^2].
        c_m: rotor drag torque per newton of thrust [m].
        omega_max, omega_min: rotor speed limits [rad/s].
        tau_up, tau_down: first-order rotor time constants [s] (left out: the reference's).
        rotor_inertia: rotor inertia J_r for the gyroscopic torque [kg m^2] (left out: scaled).
        drag_force: linear drag coefficients K_t (body axes) [N s/m] (left out: scaled).
        drag_torque: rotational drag coefficients K_r [N m s/rad] (left out: scaled).
        gravity: [m/s^2].
    """

    mass: float = 1.5
    inertia: tuple = (0.029125, 0.029125, 0.055225)
    arm_length: float = 0.25
    k_f: float = 5.84e-6
    c_m: float = 0.06
    omega_max: float = 1100.0
    omega_min: float = 0.0
    tau_up: float = None
    tau_down: float = None
    rotor_inertia: float = None
    drag_force: tuple = None
    drag_torque: tuple = None
    gravity: float = GRAVITY

    def __post_init__(self):
        """Fill the fields left out (module doc), validate every field, store vectors as tuples
        of floats, and warn about a set that is possible but odd."""
        self._fill_left_out()
        for name, (lo, hi, lo_open, desc) in SCALAR_RANGES.items():
            v = getattr(self, name)
            try:
                v = float(v)
            except (TypeError, ValueError):
                msg = f'VehicleParams.{name}: {v!r} is not a number ({desc})'
                raise ConfigError(msg) from None
            if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
                lb = '(' if lo_open else '['
                msg = f'VehicleParams.{name}: {v!r} is outside {lb}{lo:g}, {hi:g}] ({desc})'
                raise ConfigError(msg)
            object.__setattr__(self, name, v)
        for name, (lo, hi, lo_open, desc) in VECTOR_RANGES.items():
            raw = getattr(self, name)
            try:
                arr = np.broadcast_to(np.asarray(raw, dtype=np.float64), (3,))
            except (TypeError, ValueError):
                msg = f'VehicleParams.{name}: {raw!r} is not 3 numbers ({desc})'
                raise ConfigError(msg) from None
            for v in arr:
                if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
                    lb = '(' if lo_open else '['
                    msg = (f'VehicleParams.{name}: {v!r} is outside {lb}{lo:g}, {hi:g}] '
                           f'({desc})')
                    raise ConfigError(msg)
            object.__setattr__(self, name, tuple(float(v) for v in arr))
        if self.omega_min >= self.omega_max:
            msg = (f'VehicleParams.omega_min ({self.omega_min:g}) must be below omega_max '
                   f'({self.omega_max:g}) [rad/s]')
            raise ConfigError(msg)
        ixx, iyy, izz = self.inertia
        tol = 1 - 1e-9
        if ixx + iyy < izz * tol or ixx + izz < iyy * tol or iyy + izz < ixx * tol:
            msg = f'VehicleParams.inertia {self.inertia}: violates the triangle inequality'
            raise ConfigError(msg)
        self._warn_if_odd()

    def _fill_left_out(self):
        """Scale the left-out drag and rotor inertia (SCALING); keep the reference's rotor time
        constants, warning when the mass is far from the reference's."""
        given = {}
        for name in ('mass', 'arm_length'):
            try:
                given[name] = float(getattr(self, name))
            except (TypeError, ValueError):
                return          # validation names the bad field
            if not (math.isfinite(given[name]) and given[name] > 0):
                return
        km = given['mass'] / REFERENCE['mass']
        kl = given['arm_length'] / REFERENCE['arm_length']
        for name, (a, b) in SCALING.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, _scaled(REFERENCE[name], km ** a * kl ** b))
        left = [n for n in ('tau_up', 'tau_down') if getattr(self, n) is None]
        for name in left:
            object.__setattr__(self, name, REFERENCE[name])
        if left and not (1 / MASS_FAR <= km <= MASS_FAR):
            warnings.warn(f'VehicleParams: {" and ".join(left)} not given for a '
                          f'{given["mass"]:g} kg vehicle: using the 1.5 kg reference\'s '
                          f'{", ".join(f"{REFERENCE[n] * 1e3:g} ms" for n in left)}. Rotor time '
                          'constants range 5-100 ms with the motor type, and the gains are '
                          'scheduled from them (docs/scheduling.md): give the measured ones',
                          VehicleWarning, stacklevel=4)

    def _warn_if_odd(self):
        """A VehicleWarning for a possible but odd set: strong drag or little thrust margin."""
        drag = max(self.drag_force) / self.mass
        if drag > DRAG_ODD:
            warnings.warn(f'VehicleParams: drag_force {self.drag_force} N s/m on {self.mass:g} '
                          f'kg decelerates {drag:.3g} m/s^2 per m/s (above {DRAG_ODD:g}): is it '
                          'another vehicle\'s?', VehicleWarning, stacklevel=4)
        if self.gravity > 0 and self.thrust_to_weight < TWR_ODD:
            warnings.warn(f'VehicleParams: thrust-to-weight {self.thrust_to_weight:.3g} is below '
                          f'{TWR_ODD:g} (k_f {self.k_f:g}, omega_max {self.omega_max:g} rad/s, '
                          f'mass {self.mass:g} kg): little margin to tilt and hold altitude',
                          VehicleWarning, stacklevel=4)

    @classmethod
    def from_mapping(cls, values):
        """Build from a mapping (e.g. YAML); unknown keys raise ConfigError."""
        return dataclass_from_mapping(cls, values)

    def to_mapping(self):
        """Plain mapping of the public fields (for YAML / JSON)."""
        return {f.name: (list(getattr(self, f.name)) if isinstance(getattr(self, f.name), tuple)
                         else getattr(self, f.name))
                for f in fields(self) }

    def scaled(self, mass_factor=1.0, inertia_factor=1.0):
        """A copy with mass and inertia multiplied (model mismatch; every other field kept, and
        no VehicleWarning: a mismatched copy is meant to be off)."""
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', VehicleWarning)
            return VehicleParams(**{**self.to_mapping(), 'mass': self.mass * mass_factor,
                                    'inertia': tuple(i * inertia_factor for i in self.inertia)})

    def with_given(self, given):
        """A copy with the fields in ``given`` (a mapping) changed. A scaled field
        (:data:`SCALING`) that ``given`` leaves out follows a changed mass or arm length by the
        same rule as a field left out of the constructor, from this vehicle's value."""
        given = dict(given)
        values = {**self.to_mapping(), **given}
        try:
            km = float(values['mass']) / self.mass
            kl = float(values['arm_length']) / self.arm_length
        except (TypeError, ValueError):
            km = kl = 1.0       # validation names the bad field
        for name, (a, b) in SCALING.items():
            if name not in given and math.isfinite(km * kl) and km > 0 and kl > 0:
                values[name] = _scaled(getattr(self, name), km ** a * kl ** b)
        return VehicleParams.from_mapping(values)

    # ----- derived quantities -------------------------------------------------------------
    @property
    def rotor_thrust_max(self):
        """Maximum thrust of one rotor [N]."""
        return self.k_f * self.omega_max ** 2

    @property
    def rotor_thrust_min(self):
        """Minimum thrust of one rotor while armed [N]."""
        return self.k_f * self.omega_min ** 2

    @property
    def thrust_max(self):
        """Maximum collective thrust [N]."""
        return 4.0 * self.rotor_thrust_max

    @property
    def hover_thrust(self):
        """Collective thrust that balances gravity [N]."""
        return self.mass * self.gravity

    @property
    def thrust_to_weight(self):
        """Maximum thrust over weight."""
        return self.thrust_max / self.hover_thrust

    def allocation(self):
        """4x4 matrix A with [T, tau_x, tau_y, tau_z] = A @ f (rotor thrusts f [N], FLU)."""
        a = self.arm_length
        rows = np.empty((4, 4))
        rows[0] = 1.0
        rows[1] = a * ROTOR_XY[:, 1]          # tau_x = y_i f_i
        rows[2] = -a * ROTOR_XY[:, 0]         # tau_y = -x_i f_i
        rows[3] = -self.c_m * ROTOR_SPIN      # reaction torque opposes rotor spin
        return rows

    def torque_max(self):
        """Largest torque magnitude per body axis [N m]: two rotors at full, two at zero thrust."""
        f = self.rotor_thrust_max
        a = self.arm_length / math.sqrt(2.0)
        return np.array([2.0 * a * f, 2.0 * a * f, 2.0 * self.c_m * f])

    def as_array(self):
        """Flat float64 array for the kernels, layout in :data:`VEHICLE_FIELDS`."""
        return np.array([self.mass, *self.inertia, self.arm_length, self.k_f, self.c_m,
                         self.omega_max, self.omega_min, self.tau_up, self.tau_down,
                         self.rotor_inertia, *self.drag_force, *self.drag_torque, self.gravity])


VEHICLE_FIELDS = ('mass', 'ixx', 'iyy', 'izz', 'arm_length', 'k_f', 'c_m', 'omega_max',
                  'omega_min', 'tau_up', 'tau_down', 'rotor_inertia', 'kt_x', 'kt_y', 'kt_z',
                  'kr_x', 'kr_y', 'kr_z', 'gravity')
"""Layout of :meth:`VehicleParams.as_array` (index = position in this tuple)."""
VEHICLE_SIZE = len(VEHICLE_FIELDS)
VEH = {name: i for i, name in enumerate(VEHICLE_FIELDS)}
