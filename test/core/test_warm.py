"""``quad-fntsmc warm`` leaves a cache that the commands then only load, and a kernel compiled
for one controller touches no other controller's code (numba dispatcher stats, subprocesses)."""

import json
import subprocess
import sys

# what a command runs after the warm step, with other arguments than the warm step's (another
# scenario, logging on, the scenario's vehicles and disturbance, other rates): each kernel must
# be a cache hit, none compiled; prints the dispatcher stats of the core as JSON
_AFTER_WARM = '''
import gc, json
import numpy as np
from numba.core.registry import CPUDispatcher
from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import make_attitude_controller, make_position_controller
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.core.types import Reference, State
sc = get_scenario('helix_disturbed').with_(duration=6.0)
sim.run(sc, 'fntsmc_rbfnn', log=True)
pos = make_position_controller('fntsmc_rbfnn', sc.controller_vehicle, rate_hz=500.0)
att = make_attitude_controller('fntsmc_rbfnn', sc.controller_vehicle, rate_hz=500.0)
plant = sim.Plant(sc.vehicle, sc.disturbance, seed=3)
for k in range(3):
    s = plant.measure()
    sp, _ = pos.update(0.002 * k, s, Reference(position=(0.1, 0.0, 1.0)))
    cmd = att.update(0.002 * k, s, sp)
    plant.step(cmd.thrust, cmd.torque, 0.002)
out = {}
for o in gc.get_objects():
    if isinstance(o, CPUDispatcher) and o.py_func.__module__.startswith('quad_fntsmc'):
        name = o.py_func.__module__ + '.' + o.py_func.__qualname__
        out[name] = [sum(o.stats.cache_hits.values()), sum(o.stats.cache_misses.values())]
print(json.dumps(out))
'''

# a pid flight: simulate_one compiled (or loaded) for pid alone
_PID_ONLY = '''
import json
from quad_fntsmc.core import fntsmc, se3, sim
from quad_fntsmc.core.scenarios import get_scenario
sim.run(get_scenario('hover').with_(duration=6.0), 'pid', log=False)
touched = [f'{m.__name__}.{f}' for m in (fntsmc, se3)
           for f in ('position_step', 'attitude_step') if getattr(m, f).stats.cache_hits or
           getattr(m, f).stats.cache_misses or getattr(m, f).signatures]
print(json.dumps({'touched': touched,
                  'kinds': [str(sig[0]) for sig in sim.simulate_one.signatures]}))
'''


def _python(*args):
    res = subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    return res


def test_after_warm_the_sim_and_the_node_kernels_are_cache_hits():
    res = _python('-m', 'quad_fntsmc.cli', 'warm')
    assert 'kernels ready after' in res.stderr
    stats = json.loads(_python('-c', _AFTER_WARM).stdout)
    compiled = {name: s for name, s in stats.items() if s[1]}
    assert compiled == {}
    for name in ('sim.simulate_one', 'fntsmc.position_step', 'fntsmc.attitude_step',
                 'dynamics.mix', 'sim._advance', 'sim.measure'):
        assert stats[f'quad_fntsmc.core.{name}'][0] >= 1, name


def test_a_pid_flight_compiles_no_other_controller():
    out = json.loads(_python('-c', _PID_ONLY).stdout)
    assert out['touched'] == []
    assert out['kinds'] == ['Literal[int](2)']


def test_warm_rejects_an_unknown_controller():
    res = subprocess.run([sys.executable, '-m', 'quad_fntsmc.cli', 'warm', '--controller',
                          'nope'], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    assert "unknown controller(s) ['nope']" in res.stderr


def test_the_compiled_dispatch_runs_from_python_too():
    """position_step_of & co. (compiled callers' dispatch) also run as plain Python, as they do
    under NUMBA_DISABLE_JIT: the family's kernel for a Kind or an int, se3 without rates."""
    import numpy as np

    from quad_fntsmc.core import layout as L, pid
    from quad_fntsmc.core.controllers import (KERNEL_KIND, Kind, attitude_rates_step_of,
                                              make_position_controller, position_step_of)
    from quad_fntsmc.core.types import Reference, State
    ctrl = make_position_controller('pid')
    meas = State(position=(0.1, 0.0, 1.0)).to_meas(True)
    ref = Reference(position=(0.0, 0.0, 1.0)).to_array(np.zeros(L.REF_SIZE))
    outs = []
    for step, kind in ((pid.position_step, None), (position_step_of, KERNEL_KIND['pid']),
                       (position_step_of, 2)):
        attsp, pinfo, mem = np.zeros(L.ATTSP_SIZE), np.zeros(L.PINFO_SIZE), ctrl.mem * 0.0
        args = (0.01, meas, ref, ctrl.params, mem, attsp, pinfo)
        if kind is None:
            step(*args)
        else:
            step(kind, *args)
        outs.append(np.concatenate([attsp, pinfo]))
    assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], outs[2])
    rout = np.ones(L.RATES_OUT_SIZE)
    attitude_rates_step_of(Kind(3), 0.002, meas, np.zeros(L.ATTSP_SIZE), np.zeros(1),
                           np.zeros(1), rout)
    assert not rout.any()
