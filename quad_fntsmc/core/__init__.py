"""Pure algorithm core of quad_fntsmc: no ROS, no MAVLink (numpy, scipy and numba only).

Stable API::

    from quad_fntsmc.core import VehicleParams, State, Reference, make_controller
    vehicle = VehicleParams(mass=0.5, inertia=(3.65e-3, 3.68e-3, 7.03e-3))
    ctrl = make_controller('fntsmc_rbfnn', vehicle)     # also 'fntsmc', 'pid', 'se3'
    cmd = ctrl.update(t, State(position=p, velocity=v, quaternion=q_xyzw, angular_velocity=w),
                      Reference(position=pd, velocity=vd, acceleration=ad, yaw=psi, yaw_rate=r))
    cmd.thrust   # [N] along body +z;  cmd.torque  # (3,) [N m] body FLU;  cmd.valid

World ENU, body FLU, quaternion (x, y, z, w) body->world, SI units.
"""

from quad_fntsmc.core import jitcache  # noqa: F401  (first: sets numba's cache folder)
from quad_fntsmc.core.types import AttitudeSetpoint, Command, PositionInfo, Reference, State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError

_LAZY = {
    'make_controller': 'quad_fntsmc.core.controllers',
    'make_position_controller': 'quad_fntsmc.core.controllers',
    'make_attitude_controller': 'quad_fntsmc.core.controllers',
    'CONTROLLER_NAMES': 'quad_fntsmc.core.controllers',
    'make_trajectory': 'quad_fntsmc.core.trajectory',
    'get_scenario': 'quad_fntsmc.core.scenarios',
    'SCENARIO_NAMES': 'quad_fntsmc.core.scenarios',
    'Disturbance': 'quad_fntsmc.core.disturbance',
    'SensorNoise': 'quad_fntsmc.core.sim',
    'Plant': 'quad_fntsmc.core.sim',
}

__all__ = ['AttitudeSetpoint', 'Command', 'ConfigError', 'PositionInfo', 'Reference', 'State',
           'VehicleParams', *_LAZY]


def __getattr__(name):
    """Import the compiled parts on first use (keeps ``import quad_fntsmc.core`` light)."""
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name]), name)
    msg = f'module {__name__!r} has no attribute {name!r}'
    raise AttributeError(msg)
