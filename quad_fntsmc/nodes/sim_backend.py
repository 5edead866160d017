"""The ``sim`` plant backend: ``core.sim.Plant`` configured from parameters or a scenario.

A backend is what the plant node steps: ``reset()``, ``step(thrust, torque, duration_s)``,
``truth()`` / ``measure()`` (core States), ``truth_array()`` / ``measure_array()`` (the same as
``core.layout`` arrays), ``noise_variances()`` and the attributes ``t`` [s] (physics time since
the start), ``steps`` and ``saturated``.
"""

import numpy as np

from quad_fntsmc.core.disturbance import VECTOR_FIELDS, Disturbance
from quad_fntsmc.core.sim import Plant, SensorNoise
from quad_fntsmc.core.types import State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.nodes.conversions import quaternion_yaw, yaw_quaternion
from quad_fntsmc.nodes.params import as_python, declare, declare_vehicle, descriptor

NOISE = {'position': 'position noise std [m]', 'velocity': 'velocity noise std [m/s]',
         'attitude': 'attitude noise std [rad] (small rotation per body axis)',
         'angular_velocity': 'body-rate noise std [rad/s]'}


class SimBackend:
    """Simulated vehicle (true vehicle, disturbances, sensor noise, initial state)."""

    name = 'sim'

    def __init__(self, node, scenario, physics_rate_hz):
        vehicle = declare_vehicle(node, scenario.vehicle if scenario else VehicleParams())
        dist = scenario.disturbance if scenario else Disturbance()
        noise = scenario.noise if scenario else SensorNoise()
        init = scenario.initial_state if scenario else State()
        seed = declare(node, 'seed', int(scenario.seed) if scenario else 0,
                       'sensor-noise seed (counter-based: same seed, same noise)', 0, 2 ** 31 - 1,
                       read_only=True)
        noise = SensorNoise(**{k: declare(node, f'noise.{k}', float(getattr(noise, k)), text,
                                          0.0, 100.0, read_only=True)
                               for k, text in NOISE.items()})
        pos = self._array(node, 'initial.position', init.position, 'initial position [m] ENU')
        vel = self._array(node, 'initial.velocity', init.velocity, 'initial velocity [m/s] ENU')
        yaw = declare(node, 'initial.yaw', float(quaternion_yaw(init.quaternion)),
                      'initial yaw [rad] ENU (level attitude)', -10.0, 10.0, read_only=True)
        self.initial = State(pos, vel, yaw_quaternion(yaw), np.zeros(3))
        self.plant = Plant(vehicle, self._disturbance(node, dist), noise, seed, physics_rate_hz,
                           self.initial)
        self.noise = noise

    @staticmethod
    def _array(node, name, default, text):
        node.declare_parameter(name, [float(v) for v in default],
                               descriptor(text + ', 3 values', read_only=True,
                                          dynamic_typing=True))
        value = as_python(node.get_parameter(name).value)
        if np.shape(value) != (3,) or not np.all(np.isfinite(value)):
            msg = f'{name}: expected 3 finite numbers, got {value!r}'
            raise ConfigError(msg)
        return value

    @staticmethod
    def _disturbance(node, default):
        values = {'t_start': declare(node, 'disturbance.t_start', float(default.t_start),
                                     'force/torque disturbances act from this time [s]',
                                     0.0, 1e7, read_only=True),
                  'seed': declare(node, 'disturbance.seed', int(default.seed),
                                  'turbulence seed', 0, 2 ** 31 - 1, read_only=True)}
        for name, (_, _, text) in VECTOR_FIELDS.items():
            value = [float(v) for v in getattr(default, name)]
            node.declare_parameter(f'disturbance.{name}', value,
                                   descriptor(f'{text}, 3 values', read_only=True,
                                              dynamic_typing=True))
            values[name] = as_python(node.get_parameter(f'disturbance.{name}').value)
        gs = declare(node, 'disturbance.gust_speed', float(default.gust_speed or 0.0),
                     'turbulence convection speed [m/s], 0 = max(|wind_mean|, 1 m/s)', 0.0, 200.0,
                     read_only=True)
        values['gust_speed'] = gs if gs > 0.0 else None
        values['gust_events'] = default.gust_events
        try:
            return Disturbance(**values)
        except ConfigError as exc:
            msg = f'disturbance.*: {exc}'
            raise ConfigError(msg) from None

    # ----- backend interface ------------------------------------------------------------------
    @property
    def t(self):
        return self.plant.t

    @property
    def steps(self):
        return self.plant.steps

    @property
    def saturated(self):
        return self.plant.saturated

    def reset(self):
        self.plant.reset(self.initial)

    def step(self, thrust, torque, duration_s):
        return self.plant.step(thrust, torque, duration_s)

    def truth(self):
        return self.plant.state

    def measure(self):
        return self.plant.measure()

    def truth_array(self):
        """The true state as the kernel array (``core.layout``; the plant's own, do not modify)."""
        return self.plant.x

    def measure_array(self):
        """The measured state as the kernel array (a buffer reused by the next call)."""
        return self.plant.measure_array()

    def noise_variances(self):
        """(pose variances (6,), twist variances (6,)) for the odometry covariance."""
        n = self.noise
        return (np.r_[np.full(3, n.position ** 2), np.full(3, n.attitude ** 2)],
                np.r_[np.full(3, n.velocity ** 2), np.full(3, n.angular_velocity ** 2)])


def _mavlink_refused(node, scenario, physics_rate_hz):
    msg = ("backend: 'mavlink' is not available yet (it arrives with the MAVLink issue); "
           "use backend: 'sim'")
    raise ConfigError(msg)


BACKENDS = {'sim': SimBackend, 'mavlink': _mavlink_refused}
"""Backend name -> factory ``(node, scenario, physics_rate_hz) -> backend``."""


def make_backend(name, node, scenario, physics_rate_hz):
    """The backend called ``name``; ConfigError for unknown or unavailable backends."""
    factory = BACKENDS.get(name)
    if factory is None:
        msg = f'backend: {name!r} is not one of {sorted(BACKENDS)}'
        raise ConfigError(msg)
    return factory(node, scenario, physics_rate_hz)

