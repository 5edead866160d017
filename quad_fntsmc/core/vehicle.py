"""Vehicle parameters: a validated, frozen description of one quadrotor (X frame, body FLU).

The default is the 1.5 kg reference quadrotor (PX4 Gazebo Iris values, design note
algorithm.md 5.1). Any mass, inertia, arm length and rotor limits can be given; everything
else is derived (allocation matrix, thrust and torque limits, hover thrust).

Rotor layout (body FLU, PX4 quad-X numbering): 1 front-right, 2 rear-left, 3 front-left,
4 rear-right, each ``arm_length`` from the centre at 45 degrees. Rotors 1 and 2 spin
counter-clockwise seen from above (+z FLU), rotors 3 and 4 clockwise.
"""

import math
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
        tau_up, tau_down: first-order rotor time constants [s].
        rotor_inertia: rotor inertia J_r for the gyroscopic torque [kg m^2].
        drag_force: linear drag coefficients K_t (body axes) [N s/m].
        drag_torque: rotational drag coefficients K_r [N m s/rad].
        gravity: [m/s^2].
    """

    mass: float = 1.5
    inertia: tuple = (0.029125, 0.029125, 0.055225)
    arm_length: float = 0.25
    k_f: float = 5.84e-6
    c_m: float = 0.06
    omega_max: float = 1100.0
    omega_min: float = 0.0
    tau_up: float = 0.0125
    tau_down: float = 0.025
    rotor_inertia: float = 3.0e-5
    drag_force: tuple = (0.25, 0.25, 0.30)
    drag_torque: tuple = (0.01, 0.01, 0.015)
    gravity: float = GRAVITY

    def __post_init__(self):
        """Validate every field; store vectors as tuples of floats."""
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
        """A copy with mass and inertia multiplied (model mismatch)."""
        return VehicleParams(**{**self.to_mapping(), 'mass': self.mass * mass_factor,
                                'inertia': tuple(i * inertia_factor for i in self.inertia)})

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
