"""Lockstep: the four node processes, or the four nodes composed in one process
(``nodes.composed``), reproduce the offline simulator (core.sim.run)."""

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from trajectory_msgs.msg import MultiDOFJointTrajectory

from conftest import write_params

from quad_fntsmc.core import sim
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.nodes.conversions import reference_held_from_cdr, state_from_odometry_cdr
from quad_fntsmc.recording import held_reference

NODES = ('trajectory_node', 'position_controller_node', 'attitude_controller_node')

LOCKSTEP = """
/**:
  ros__parameters:
    lockstep: true
    scenario: {scenario}
    use_sim_time: true
/**/plant:
  ros__parameters:
    use_sim_time: false
    duration_s: {duration}
    exit_on_finish: true
    lockstep_wait_subscribers: 1    # the probe below must see every step
/**/position_controller:
  ros__parameters:
    rate_hz: {position_rate_hz}
/**/trajectory:
  ros__parameters:
    rate_hz: {position_rate_hz}   # one reference per position period
"""


@pytest.mark.parametrize('scenario,duration_s,position_rate_hz,composed', [
    ('helix_disturbed', 12.0, None, False),  # disturbances from t = 10 s, figures from t = 5 s
    ('helix', 8.0, 100.0, False),            # the position loop every 5th step: the setpoint stands
    ('helix_disturbed', 12.0, None, True),   # one process: the hand-overs of nodes/intra.py
])
def test_lockstep_graph_matches_offline_simulator(launch, probe, tmp_path, scenario, duration_s,
                                                  position_rate_hz, composed):
    """rmse_position_m through the graph is within 10 % of the offline run (same duration), and
    the flight is the offline one sample by sample."""
    ns = f'/ls_{scenario}{"_composed" if composed else ""}'
    sc = get_scenario(scenario).with_(duration=duration_s)
    if position_rate_hz:
        sc = sc.with_(position_rate_hz=position_rate_hz)
    probe.record(Odometry, f'{ns}/ground_truth/odom', raw=True)
    probe.record(MultiDOFJointTrajectory, f'{ns}/reference', raw=True)
    params = write_params(tmp_path, LOCKSTEP.format(duration=duration_s, scenario=scenario,
                                                    position_rate_hz=sc.position_rate_hz))
    from conftest import CONFIG
    if composed:
        # the plant holds step 0 until the probe has matched ground truth, and a moment more
        # (AUDIENCE_SETTLE_S): the process's endpoints are discovered together
        plant = launch('composed', ns, (CONFIG, params))
    else:
        for module in NODES:
            launch(module, ns, (CONFIG, params))
        # every reference is published in answer to the plant's /clock: once matched, none is
        # missed
        assert probe.wait_for(lambda: probe.matched(f'{ns}/reference'), 60.0)
        plant = launch('plant_node', ns, (CONFIG, params))
    assert plant.wait(180.0) == 0, plant.output()[-3000:]
    n_steps = int(round(duration_s * sc.control_rate_hz))
    n_refs = int(round(duration_s * sc.position_rate_hz))   # one per position period
    assert probe.wait_for(lambda: len(probe.get(f'{ns}/reference')) >= 0.95 * n_refs, 10.0), \
        (len(probe.get(f'{ns}/reference')), len(probe.get(f'{ns}/ground_truth/odom')))

    truth = {stamp: state.position for stamp, state in
             map(state_from_odometry_cdr, probe.get(f'{ns}/ground_truth/odom'))}
    held = dict(map(reference_held_from_cdr, probe.get(f'{ns}/reference')))
    assert sorted(held)[:n_refs] == [round(k * 1e9 / sc.position_rate_hz) for k in range(n_refs)]
    # the reference between its samples: carried forward by its derivatives (as the launcher's
    # figures), the trajectory at every step as the offline simulator has it
    t_ref = np.array(sorted(held)) * 1e-9
    ref = {name: np.array([getattr(held[k][0], name) for k in sorted(held)])
           for name in ('position', 'velocity', 'acceleration', 'jerk', 'snap')}
    ref['hold'] = np.array([held[k][1] for k in sorted(held)]) * 1e-9
    keys = sorted(k for k in truth if k >= 5_000_000_000)
    ref_pos = held_reference(t_ref, ref, np.array(keys) * 1e-9)
    err = np.linalg.norm(np.array([truth[k] for k in keys]) - ref_pos, axis=1)
    rmse_graph = float(np.sqrt(np.mean(np.square(err))))

    offline = sim.run(sc, 'fntsmc_rbfnn')
    rmse_offline = offline.metrics['rmse_position_m']
    n_expected = int(round((duration_s - 5.0) * sc.control_rate_hz))
    assert len(keys) >= 0.98 * n_expected, (len(keys), n_expected)
    # lockstep_wait_subscribers: the plant held step 0 until the probe had matched, so the
    # probe saw every step from the first one
    assert sorted(truth) == [k * int(round(1e9 / sc.control_rate_hz)) for k in range(n_steps)]
    assert abs(rmse_graph - rmse_offline) <= 0.1 * rmse_offline, (rmse_graph, rmse_offline)
    # same flight, sample by sample (the graph runs the same kernels on the same inputs)
    t_log = np.round(offline.log['t'] * 1e9).astype(np.int64)
    pos_log = dict(zip(t_log.tolist(), offline.log['position']))
    devs = [(k, np.linalg.norm(pos_log[k] - truth[k])) for k in sorted(truth) if k in pos_log]
    dev = max(d for _k, d in devs)
    first = next(((k, d) for k, d in devs if d > 1e-6), None)
    assert dev < 1e-3, (dev, first, len(truth), rmse_graph, rmse_offline)
