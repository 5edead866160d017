"""The default gains fly any 0.3-3 kg vehicle with thrust-to-weight >= 2 from VehicleParams alone."""

import pytest

from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import CONTROLLER_NAMES
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.core.vehicle import VehicleParams


def scaled_vehicle(mass, thrust_to_weight):
    """A geometrically scaled copy of the reference vehicle (length ~ m^1/3, inertia ~ m^5/3)."""
    ref = VehicleParams()
    k = mass / ref.mass
    omega_max = ref.omega_max
    k_f = thrust_to_weight * mass * ref.gravity / (4.0 * omega_max ** 2)
    return VehicleParams(mass=mass, inertia=tuple(i * k ** (5 / 3) for i in ref.inertia),
                         arm_length=ref.arm_length * k ** (1 / 3), k_f=k_f,
                         drag_force=tuple(d * k ** (2 / 3) for d in ref.drag_force),
                         drag_torque=tuple(d * k ** (4 / 3) for d in ref.drag_torque),
                         rotor_inertia=ref.rotor_inertia * k ** (5 / 3))


@pytest.mark.parametrize('controller', CONTROLLER_NAMES)
@pytest.mark.parametrize('mass,twr', [(0.3, 2.0), (0.5, 4.0), (1.0, 2.0), (3.0, 2.0)])
def test_default_gains_fly_the_vehicle_range(controller, mass, twr):
    v = scaled_vehicle(mass, twr)
    assert v.thrust_to_weight == pytest.approx(twr)
    sc = get_scenario('helix').with_(vehicle=v, controller_vehicle=v, duration=20.0)
    m = sim.run(sc, controller, log=False).metrics
    assert not m['diverged']
    # the sliding-mode loops hold ~1 cm on every size; the linear baselines lag more on the
    # heavy, sluggish end of the range but still fly it
    bound = 0.02 if controller.startswith('fntsmc') else 0.10
    assert m['rmse_position_m'] < bound, m


def test_readme_vehicle_flies_with_defaults():
    """The README example: a 0.5 kg vehicle with only mass and inertia given."""
    v = VehicleParams(mass=0.5, inertia=(3.65e-3, 3.68e-3, 7.03e-3))
    sc = get_scenario('helix_disturbed').with_(vehicle=v, controller_vehicle=v.scaled(0.9, 0.9))
    m = sim.run(sc, 'fntsmc_rbfnn', log=False).metrics
    assert not m['diverged']
    assert m['rmse_position_m'] < 0.02, m
