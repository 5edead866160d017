"""Fill the kernel cache (core/jitcache.py) with what a command runs, before it runs.

numba compiles a kernel on its first call and caches it on disk: the first ``quad-fntsmc sim``
or ``launch`` on an empty cache spends most of its time compiling. ``scripts/setup.sh`` runs
``quad-fntsmc warm`` (:func:`warm`) so that the quick start's flight only loads them:

- :func:`graph`: the kernels of the node graph, called as the nodes call them (the position
  and attitude halves of one controller, the plant's mixer, integrator and measurement, and
  the inner loop at the ``attitude`` / ``rates`` levels);
- :func:`offline`: ``sim.simulate_one`` of one controller (every scenario and ``--plot`` share
  its signature).

Each call loads what is cached and compiles only what is missing (same code, same signatures as
the commands, so the commands hit the cache).
"""

import time

import numpy as np

from quad_fntsmc.core.controllers import (CONTROLLER_NAMES, RATE_OUTPUT_NAMES,
                                          make_attitude_controller, make_position_controller)
from quad_fntsmc.core.types import AttitudeSetpoint, Reference, State
from quad_fntsmc.core.vehicle import VehicleParams
from quad_fntsmc.errors import ConfigError


def graph(controller='fntsmc_rbfnn', vehicle=None, level='wrench'):
    """Call each node's kernels once: the halves of ``controller`` on ``vehicle`` (default
    VehicleParams) and the plant at command ``level`` (wrench, attitude or rates)."""
    from quad_fntsmc.core.sim import Plant
    vehicle = vehicle if vehicle is not None else VehicleParams()
    state = State(position=(0.0, 0.0, 1.0))
    sp, _info = make_position_controller(controller, vehicle).update(
        0.0, state, Reference(position=(0.0, 0.0, 1.0)))
    att = make_attitude_controller(controller, vehicle)
    att.update(0.0, state, sp)
    if controller in RATE_OUTPUT_NAMES:
        att.rates(0.0, state, sp)
    plant = Plant(vehicle=vehicle)
    hover = vehicle.hover_thrust
    if level == 'wrench':
        plant.step(hover, np.zeros(3), 0.002)
    else:
        from quad_fntsmc.core.autopilot import InnerLoopPlant
        InnerLoopPlant(plant, vehicle).step(level, AttitudeSetpoint(thrust=hover), 0.002)
    plant.measure()


def offline(controller='fntsmc_rbfnn'):
    """Fly a short hover in the offline simulator (``quad-fntsmc sim``'s kernel)."""
    from quad_fntsmc.core import sim
    from quad_fntsmc.core.scenarios import get_scenario
    scenario = get_scenario('hover')
    sim.run(scenario.with_(duration=scenario.metric_start + 0.1), controller, log=False)


def warm(controllers=('fntsmc_rbfnn',), offline_sim=True, node_graph=True, report=None):
    """:func:`graph` and :func:`offline` for each of ``controllers``; ``report(text)`` (e.g.
    print) gets one line per step with its wall time. Returns the total wall time [s]."""
    unknown = [c for c in controllers if c not in CONTROLLER_NAMES]
    if unknown:
        msg = f'unknown controller(s) {unknown}; known: {", ".join(CONTROLLER_NAMES)}'
        raise ConfigError(msg)
    t_all = time.perf_counter()
    for name in controllers:
        for what, on, fn in (('node graph', node_graph, graph), ('sim', offline_sim, offline)):
            if not on:
                continue
            t0 = time.perf_counter()
            fn(name)
            if report is not None:
                report(f'{name:14s} {what:10s} {time.perf_counter() - t0:6.1f} s')
    return time.perf_counter() - t_all
