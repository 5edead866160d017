"""The named scenarios: vehicle truth, the controller's model of it, disturbances, noise, reference.

Vehicle classes (:data:`VEHICLE_CLASSES`): ``micro`` (30 g, Crazyflie class, 72 ms rotors),
``small`` (0.5 kg, config/vehicle_0p5kg.yaml), ``reference`` (1.5 kg), ``heavy`` (5 kg, 80 ms
rotors). Each has ``<class>_circle``, ``<class>_figure8`` (nominal), ``<class>_figure8_wind``
(3 m/s wind with gusts) and ``<class>_figure8_mismatch`` (the vehicle 30 % heavier in mass and
inertia than the controller believes); ``reference_figure8_wind`` is wind alone, where the
older ``figure8_wind`` has wind and mismatch together. The reference shapes are flown with
their frequencies times sqrt(r_p), so the accelerations scale with the class's position
bandwidth ratio r_p (core/schedule.py): a vehicle whose loops are slower is asked for
proportionally gentler manoeuvres, not for smaller ones.

``helix_disturbed`` is the check of algorithm.md 6.2 in ENU: the 1.5 kg reference vehicle with
drag, a controller whose mass and inertia are 10 % low, the listed force and torque disturbances
from t = 10 s, helix P_d = [cos 0.5t, sin 0.5t, 1 + 0.1t] m from rest at the origin.
"""

import functools
import math
from dataclasses import dataclass, field, replace

from quad_fntsmc.core.config import find_config_file, load_yaml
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


def _micro():
    """The 30 g Crazyflie-class micro (issue 12; RotorPy's crazyflie_params, Izz within the
    triangle inequality): T/W 1.95, 72 ms rotors; drag and rotor inertia scaled (vehicle.py)."""
    return VehicleParams(mass=0.03, inertia=(1.43e-5, 1.43e-5, 2.86e-5), arm_length=0.043,
                         k_f=2.3e-8, c_m=0.034, omega_max=2500.0, tau_up=0.072, tau_down=0.072)


def _heavy():
    """A 5 kg heavy-lift quadrotor (1.3 m frame, 28-inch-class rotors): T/W 2, 80 ms rotors;
    drag and rotor inertia scaled (vehicle.py)."""
    k_f = 2.0 * 5.0 * 9.80665 / (4.0 * 700.0 ** 2)
    return VehicleParams(mass=5.0, inertia=(0.22, 0.22, 0.40), arm_length=0.45, k_f=k_f,
                         c_m=0.04, omega_max=700.0, tau_up=0.08, tau_down=0.08)


def _small():
    """The 0.5 kg quadrotor of config/vehicle_0p5kg.yaml (T/W 3.5)."""
    return VehicleParams.from_mapping(load_yaml(find_config_file('vehicle_0p5kg.yaml')))


VEHICLE_CLASSES = {'micro': _micro, 'small': _small, 'reference': VehicleParams, 'heavy': _heavy}
"""Name -> factory of the vehicle of each class."""

_CIRCLE = {'center': (0.0, 0.0, 1.0), 'radius': 1.0, 'omega': 1.0}
_FIGURE8 = {'center': (0.0, 0.0, 1.0), 'amp_x': 1.5, 'amp_y': 0.75, 'omega': 0.8}
_WIND = dict(wind_mean=(3.0, 1.0, 0.0), gust_intensity=1.0, gust_length=50.0, seed=7)


@functools.lru_cache(maxsize=1)
def _default_position_gains():
    """fntsmc_rbfnn's validated default position gains (read once: ``agile`` runs per sample
    of the vehicle-range Monte Carlo). Read only."""
    from quad_fntsmc.core.controllers import validate_controller_gains
    return validate_controller_gains('fntsmc_rbfnn')['position']


def agile(params, vehicle):
    """``params`` (circle or figure8) with omega times sqrt(r_p) of ``vehicle``."""
    from quad_fntsmc.core.schedule import position_ratio
    r = position_ratio('fntsmc_rbfnn', _default_position_gains(), vehicle)
    return {**params, 'omega': params['omega'] * math.sqrt(r)}


def _class_scenarios(name, vehicle):
    """The four scenarios of one vehicle class (module doc)."""
    hover_point = State(position=(0.0, 0.0, 1.0))
    circle = agile(_CIRCLE, vehicle)
    fig8 = agile(_FIGURE8, vehicle)
    what = (f'{vehicle.mass:g} kg {name} (T/W {vehicle.thrust_to_weight:.3g}, '
            f'{1e3 * vehicle.tau_up:.3g}/{1e3 * vehicle.tau_down:.3g} ms rotors)')
    base = dict(trajectory_kind='figure8', trajectory_params=fig8, duration=25.0,
                vehicle=vehicle, controller_vehicle=vehicle, initial_state=hover_point)
    return [
        Scenario(f'{name}_circle', f'{what}: circle of radius 1 m at {circle["omega"]:.2f} rad/s, '
                 '1 m up, from rest at its start', 'circle', circle, duration=20.0,
                 vehicle=vehicle, controller_vehicle=vehicle,
                 initial_state=State(position=(1.0, 0.0, 1.0))),
        Scenario(f'{name}_figure8', f'{what}: figure eight 1.5 x 0.75 m at '
                 f'{fig8["omega"]:.2f} rad/s, 1 m up', **base),
        Scenario(f'{name}_figure8_wind', f'{name}_figure8 in a 3 m/s wind with gusts',
                 **base, disturbance=Disturbance(**_WIND), seed=2),
        Scenario(f'{name}_figure8_mismatch', f'{name}_figure8 with the vehicle 30 % heavier '
                 '(mass and inertia) than the controller believes',
                 **{**base, 'vehicle': vehicle.scaled(1.3, 1.3)}),
    ]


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
                 'circle', dict(_CIRCLE), duration=20.0,
                 initial_state=State(position=(1.0, 0.0, 1.0))),
        Scenario('helix', 'algorithm.md 6.2 helix, exact model, no disturbance',
                 'helix', dict(_HELIX), duration=30.0),
        Scenario('figure8', 'Lissajous figure eight, 1.5 x 0.75 m at 0.8 rad/s, 1 m up',
                 'figure8', dict(_FIGURE8), duration=25.0, initial_state=hover_point),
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
                 'figure8', dict(_FIGURE8), duration=25.0, vehicle=heavy, controller_vehicle=iris,
                 disturbance=Disturbance(**_WIND),
                 initial_state=hover_point, seed=2),
        Scenario('circle_fast', 'circle of radius 1.5 m at 2 m/s, 5 m up, the speed ramped in '
                 'over 2 s, two laps; figures skip the first half lap (the circle of the MAVLink '
                 'benchmark, benchmarks/bench_sitl_circle.py)',
                 'circle', {'center': (0.0, 0.0, 5.0), 'radius': _FAST_R,
                            'omega': _FAST_V / _FAST_R, 'ramp': _FAST_RAMP},
                 duration=11.5, metric_start=_FAST_RAMP / 2 + _FAST_LAP / 2,
                 initial_state=State(position=(_FAST_R, 0.0, 5.0))),
    ]
    for name, make in VEHICLE_CLASSES.items():
        sc += _class_scenarios(name, make())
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
