"""The named scenarios: vehicle truth, the controller's model of it, disturbances, noise, reference.

``helix_disturbed`` is the check of algorithm.md 6.2 in ENU: the 1.5 kg reference vehicle with
drag, a controller whose mass and inertia are 10 % low, the listed force and torque disturbances
from t = 10 s, helix P_d = [cos 0.5t, sin 0.5t, 1 + 0.1t] m from rest at the origin.
"""

import math
from dataclasses import dataclass, field, replace

from quad_fntsmc.core.disturbance import Disturbance
from quad_fntsmc.core.trajectory import make_trajectory
from quad_fntsmc.core.types import State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError

_HELIX = {'center': (0.0, 0.0), 'z0': 1.0, 'radius': 1.0, 'omega': 0.5, 'climb_rate': 0.1}
_FAST_R, _FAST_V, _FAST_RAMP = 1.5, 2.0, 2.0        # [m], [m/s], [s]
_FAST_LAP = 2.0 * math.pi * _FAST_R / _FAST_V       # [s]

# algorithm.md 6.2: d_t = [0.8 sin 0.8t, 0.8 cos 0.8t, 0.5 sin t] m/s^2,
#                   d_a = [3 sin 2t, 3 cos 2t, sin t] rad/s^2, from t = 10 s
_DIST_6_2 = dict(accel_amp=(0.8, 0.8, 0.5), accel_freq=(0.8, 0.8, 1.0),
                 accel_phase=(0.0, math.pi / 2, 0.0), alpha_amp=(3.0, 3.0, 1.0),
                 alpha_freq=(2.0, 2.0, 1.0), alpha_phase=(0.0, math.pi / 2, 0.0), t_start=10.0)


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one simulated flight.

    Attributes:
        name, description: identification.
        vehicle: the plant's true parameters; controller_vehicle: what the controller believes.
        disturbance: external disturbances and wind; noise: sensor noise (``sim.SensorNoise``).
        trajectory_kind, trajectory_params: the reference (``trajectory.make_trajectory``).
        duration: [s]; physics/control/position rates [Hz]; metric_start: [s] figures from here.
        initial_state: the vehicle's state at t = 0 (rotors at hover speed); seed: noise/gusts.
    """

    name: str
    description: str
    trajectory_kind: str
    trajectory_params: dict
    duration: float = 30.0
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    controller_vehicle: VehicleParams = None
    disturbance: Disturbance = field(default_factory=Disturbance)
    noise: object = None
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 500.0
    position_rate_hz: float = 500.0
    metric_start: float = 5.0
    initial_state: State = field(default_factory=State)
    seed: int = 0

    def __post_init__(self):
        """Fill defaults that depend on other fields and validate durations and rates."""
        from quad_fntsmc.core.sim import SensorNoise
        if self.controller_vehicle is None:
            object.__setattr__(self, 'controller_vehicle', self.vehicle)
        if self.noise is None:
            object.__setattr__(self, 'noise', SensorNoise())
        for name in ('duration', 'physics_rate_hz', 'control_rate_hz', 'position_rate_hz'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                msg = f'Scenario {self.name}: {name} = {v!r} must be a positive number'
                raise ConfigError(msg)
        if not (math.isfinite(self.metric_start) and 0 <= self.metric_start < self.duration):
            msg = (f'Scenario {self.name}: metric_start = {self.metric_start!r} must be in '
                   f'[0, duration = {self.duration:g}) [s]')
            raise ConfigError(msg)
        self.trajectory  # noqa: B018 - build once to validate the parameters

    @property
    def trajectory(self):
        """The reference trajectory object (``sample(t) -> (18,)``)."""
        return make_trajectory(self.trajectory_kind, **self.trajectory_params)

    def with_(self, **changes):
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def _noise(**kw):
    from quad_fntsmc.core.sim import SensorNoise
    return SensorNoise(**kw)


def _build():
    iris = VehicleParams()
    low = iris.scaled(0.9, 0.9)
    heavy = iris.scaled(1.3, 1.3)
    hover_point = State(position=(0.0, 0.0, 1.0))
    sc = [
        Scenario('hover', 'take off from the origin to hover at 1 m, exact model',
                 'hover', {'position': (0.0, 0.0, 1.0)}, duration=15.0),
        Scenario('step', 'hover at 1 m, then a 1 m step in x, y and z at t = 2 s',
                 'step', {'p_from': (0.0, 0.0, 1.0), 'p_to': (1.0, 1.0, 2.0), 't_step': 2.0},
                 duration=15.0, initial_state=hover_point),
        Scenario('circle', 'circle of radius 1 m at 1 rad/s, 1 m up, from rest at its start',
                 'circle', {'center': (0.0, 0.0, 1.0), 'radius': 1.0, 'omega': 1.0},
                 duration=20.0, initial_state=State(position=(1.0, 0.0, 1.0))),
        Scenario('helix', 'algorithm.md 6.2 helix, exact model, no disturbance',
                 'helix', dict(_HELIX), duration=30.0),
        Scenario('figure8', 'Lissajous figure eight, 1.5 x 0.75 m at 0.8 rad/s, 1 m up',
                 'figure8', {'center': (0.0, 0.0, 1.0), 'amp_x': 1.5, 'amp_y': 0.75, 'omega': 0.8},
                 duration=25.0, initial_state=hover_point),
        Scenario('waypoints', 'minimum-snap through a 2 m square at 1.5 m, 1 m/s mean speed',
                 'waypoints', {'waypoints': [(0.0, 0.0, 1.0), (2.0, 0.0, 1.5), (2.0, 2.0, 1.5),
                                             (0.0, 2.0, 1.5), (0.0, 0.0, 1.0)],
                               'speed': 1.0, 't0': 1.0},
                 duration=20.0, initial_state=hover_point),
        Scenario('helix_disturbed', 'algorithm.md 6.2: helix, controller model -10 %, drag, '
                 'force and torque disturbances from t = 10 s',
                 'helix', dict(_HELIX), duration=30.0, vehicle=iris, controller_vehicle=low,
                 disturbance=Disturbance(**_DIST_6_2)),
        Scenario('helix_noise', 'helix_disturbed with sensor noise (5 mm, 2 cm/s, 0.2 deg, '
                 '0.5 deg/s) and 250 Hz control',
                 'helix', dict(_HELIX), duration=30.0, vehicle=iris, controller_vehicle=low,
                 disturbance=Disturbance(**_DIST_6_2),
                 noise=_noise(position=0.005, velocity=0.02, attitude=math.radians(0.2),
                              angular_velocity=math.radians(0.5)),
                 control_rate_hz=250.0, position_rate_hz=250.0, seed=1),
        Scenario('figure8_wind', 'figure eight in a 3 m/s wind with gusts; the vehicle is 30 % '
                 'heavier (mass and inertia) than the controller believes',
                 'figure8', {'center': (0.0, 0.0, 1.0), 'amp_x': 1.5, 'amp_y': 0.75, 'omega': 0.8},
                 duration=25.0, vehicle=heavy, controller_vehicle=iris,
                 disturbance=Disturbance(wind_mean=(3.0, 1.0, 0.0), gust_intensity=1.0,
                                         gust_length=50.0, seed=7),
                 initial_state=hover_point, seed=2),
        Scenario('circle_fast', 'circle of radius 1.5 m at 2 m/s, 5 m up, the speed ramped in '
                 'over 2 s, two laps; figures skip the first half lap (the circle of the MAVLink '
                 'benchmark, benchmarks/bench_sitl_circle.py)',
                 'circle', {'center': (0.0, 0.0, 5.0), 'radius': _FAST_R,
                            'omega': _FAST_V / _FAST_R, 'ramp': _FAST_RAMP},
                 duration=11.5, metric_start=_FAST_RAMP / 2 + _FAST_LAP / 2,
                 initial_state=State(position=(_FAST_R, 0.0, 5.0))),
    ]
    return {s.name: s for s in sc}


SCENARIOS = _build()
SCENARIO_NAMES = tuple(SCENARIOS)


def get_scenario(name):
    """The scenario called ``name``; ConfigError listing the known names otherwise."""
    try:
        return SCENARIOS[name]
    except KeyError:
        msg = f'unknown scenario {name!r}; known: {", ".join(SCENARIO_NAMES)}'
        raise ConfigError(msg) from None
