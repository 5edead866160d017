"""Lockstep at every command level: the graph flies the sim backend's inner loop at ``attitude``
and ``rates`` as it flies the mixer at ``wrench``, step for step as the same loop run in one
process (so reproducibly); a refused combination fails clearly.

The loops run at the scenarios' rates (position and reference 500 Hz, as ``quad-fntsmc launch``
has them). The figures come from the launcher's own join (``recording.build_log`` with the
level), so its level-aware thrust and unknown torque are checked on real traffic too.
"""

import math
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from trajectory_msgs.msg import MultiDOFJointTrajectory

from conftest import CONFIG, write_params

from quad_fntsmc import recording
from quad_fntsmc.core.autopilot import InnerLoopPlant
from quad_fntsmc.core.controllers import make_attitude_controller, make_position_controller
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.core.sim import Plant
from quad_fntsmc.core.types import AttitudeSetpoint, Reference
from quad_fntsmc.nodes.conversions import setpoint_from_cdr, state_from_odometry_cdr

GRAPH = """
/**:
  ros__parameters:
    lockstep: true
    use_sim_time: false
    scenario: {scenario}
/**/plant:
  ros__parameters:
    level: {level}
    duration_s: {duration}
    exit_on_finish: true
    lockstep_wait_subscribers: 1    # the probe must see every step
/**/position_controller:
  ros__parameters:
    controller: {controller}
/**/attitude_controller:
  ros__parameters:
    controller: {controller}
    output: {output}
"""

STREAMS = {'ground_truth': (Odometry, 'ground_truth/odom'),
           'reference': (MultiDOFJointTrajectory, 'reference'),
           'attitude_setpoint': (MultiDOFJointTrajectory, 'attitude_setpoint'),
           'wrench': (WrenchStamped, 'wrench_cmd'),
           'rates': (MultiDOFJointTrajectory, 'rates_cmd')}
"""Capture key (``recording.STREAMS``) -> (type, topic) of what the probe records."""
UPSTREAM = {'wrench': ('reference', 'attitude_setpoint', 'wrench'),
            'attitude': ('reference', 'attitude_setpoint'),
            'rates': ('reference', 'attitude_setpoint', 'rates')}
"""The streams of each level besides ground truth (as ``launcher.UPSTREAM_STREAMS``)."""

DURATION_S = 8.0
RATE_HZ = 500.0         # the scenarios' control rate: steps per sim second

RMSE_BOUND_M = {
    # helix position RMSE [m] over t >= 5 s, about 3 x the measured 0.35 / 0.38 / 0.73 mm at
    # wrench / attitude / rates (max error 0.35 / 0.38 / 1.85 mm)
    ('wrench', 'helix'): 1e-3, ('attitude', 'helix'): 1e-3, ('rates', 'helix'): 2e-3,
}


def offline(level, scenario, duration_s=DURATION_S, controller='fntsmc_rbfnn'):
    """{stamp ns: true position (3,) [m]} of the graph's loop run in one process: the core
    halves and the sim backend's InnerLoopPlant (default ``inner.*``) stepped as the lockstep
    protocol steps them (position loop and reference at the scenario's position rate)."""
    sc = get_scenario(scenario)
    plant = Plant(sc.vehicle, sc.disturbance, sc.noise, sc.seed, sc.physics_rate_hz,
                  sc.initial_state)
    inner = InnerLoopPlant(plant, sc.controller_vehicle)
    pos = make_position_controller(controller, sc.controller_vehicle, None, sc.position_rate_hz)
    att = make_attitude_controller(controller, sc.controller_vehicle, None, sc.control_rate_hz)
    dt_ns = int(round(1e9 / sc.control_rate_hz))
    every = int(round(sc.control_rate_hz / sc.position_rate_hz))
    n = int(round(duration_s * sc.control_rate_hz))
    refs = sc.trajectory.sample(np.arange(0, n, every) * dt_ns * 1e-9)
    out = {}
    for k in range(n):
        t = k * dt_ns * 1e-9
        state = plant.measure()
        out[k * dt_ns] = plant.state.position
        if k % every == 0:
            sp, _info = pos.update(t, state, Reference.from_array(refs[k // every]))
        if level == 'wrench':
            cmd = att.update(t, state, sp)
            plant.step(cmd.thrust, cmd.torque, dt_ns * 1e-9)
        elif level == 'rates':
            cmd = att.rates(t, state, sp)
            inner.step('rates', AttitudeSetpoint(cmd.thrust, sp.quaternion, cmd.body_rate),
                       dt_ns * 1e-9)
        else:
            inner.step('attitude', sp, dt_ns * 1e-9)
    return out


def fly(launch, probe, tmp_path, level, scenario, tag='', controller='fntsmc_rbfnn',
        duration_s=DURATION_S):
    """Fly ``scenario`` in lockstep at ``level`` for ``duration_s`` [s] of sim time; returns
    (log of ``recording.build_log``, {stamp ns: true position (3,) [m]}, {capture key: raw
    messages}). The graph's nodes are stopped before it returns."""
    ns = f'/lv_{level}_{scenario}{tag}'
    upstream = UPSTREAM[level]
    for key in upstream:
        probe.record(STREAMS[key][0], f'{ns}/{STREAMS[key][1]}', raw=True)
    params = write_params(tmp_path, GRAPH.format(
        scenario=scenario, level=level, duration=duration_s, controller=controller,
        output='rates' if level == 'rates' else 'wrench'), f'{ns.strip("/")}.yaml')
    modules = ['trajectory_node', 'position_controller_node'] + \
        ([] if level == 'attitude' else ['attitude_controller_node']) + ['plant_node']
    nodes = [launch(m, ns, (CONFIG, params)) for m in modules]
    # the plant holds step 0 until ground_truth/odom has a subscriber, then re-sends it, and
    # the other nodes answer the re-sent step with its references and commands again: with
    # ground truth subscribed last, the probe sees every message of every stream
    assert probe.wait_for(lambda: all(probe.matched(f'{ns}/{STREAMS[k][1]}')
                                      for k in upstream), 60.0)
    time.sleep(0.3)     # a reader matches a writer a little before the writer matches it
    probe.record(Odometry, f'{ns}/ground_truth/odom', raw=True)
    n_steps = int(round(duration_s * RATE_HZ))
    try:
        assert nodes[-1].wait(120.0) == 0, nodes[-1].output()[-3000:]
        assert probe.wait_for(lambda: len(probe.get(f'{ns}/ground_truth/odom')) >= n_steps,
                              10.0)
    finally:
        for node in nodes:
            node.proc.send_signal(signal.SIGINT)
        for node in nodes:
            node.stop()
    msgs = {key: probe.get(f'{ns}/{topic}') for key, (_t, topic) in STREAMS.items()}
    cap = recording.Capture(recording.streams(record=False))
    for key, raw in msgs.items():
        for data in raw:
            cap.add(key, data, 0)
    truth = {stamp: state.position for stamp, state in
             map(state_from_odometry_cdr, probe.get(f'{ns}/ground_truth/odom'))}
    assert sorted(truth) == [k * 2_000_000 for k in range(n_steps)]   # every step, once
    return recording.build_log(cap, duration_s=duration_s, level=level), truth, msgs


def check_rates_stream(msgs, truth):
    """``rates_cmd``: one per step, stamped with it, standing for it only (time_from_start 0),
    carrying the attitude of the setpoint it answers and a thrust within 1 % of the
    setpoint's (clipped to the vehicle's limits only). Returns the largest body-rate command
    [rad/s]."""
    rates = dict(map(setpoint_from_cdr, msgs['rates']))
    setpoints = dict(map(setpoint_from_cdr, msgs['attitude_setpoint']))
    assert sorted(rates) == sorted(truth)
    for stamp, (cmd, hold_ns) in rates.items():
        sp = setpoints[stamp][0]
        assert hold_ns == 0 and np.array_equal(cmd.quaternion, sp.quaternion), stamp
        assert abs(cmd.thrust - sp.thrust) <= 0.01 * sp.thrust, (stamp, cmd.thrust, sp.thrust)
    return max(float(np.abs(cmd.body_rate).max()) for cmd, _h in rates.values())


@pytest.mark.parametrize('level', ['wrench', 'attitude', 'rates'])
def test_level_flies_as_the_loop_in_one_process(launch, probe, tmp_path, level):
    """Every step's true position is the in-process loop's (to 1e-9 m: lockstep at each level
    is reproducible, nothing is timed by the wall clock); position RMSE and max error of the
    helix over [5, 8) s within their bounds; the figures have the thrust of the level's command
    stream and, below ``wrench``, no torque (NaN: not on the graph)."""
    scenario = 'helix'
    log, truth, msgs = fly(launch, probe, tmp_path, level, scenario)
    model = offline(level, scenario)
    dev = max(float(np.linalg.norm(model[k] - truth[k])) for k in truth)
    assert dev < 1e-9, dev
    assert log['t'].size == DURATION_S * RATE_HZ
    sc = get_scenario(scenario)
    fig = recording.figures(log, sc.vehicle, metric_start=5.0)
    assert fig['diverged'] is False, fig
    assert fig['rmse_position_m'] < RMSE_BOUND_M[level, scenario], fig
    assert fig['max_position_error_m'] < 3.0 * RMSE_BOUND_M[level, scenario], fig
    hover = sc.vehicle.hover_thrust
    assert np.all(np.abs(log['thrust'][log['t'] >= 5.0] - hover) < 0.1 * hover)
    assert math.isfinite(fig['thrust_tv_n_per_s'])
    if level == 'wrench':
        assert math.isfinite(fig['torque_tv_nm_per_s']) and 0 <= fig['saturated_fraction'] <= 1
    else:
        assert math.isnan(fig['torque_tv_nm_per_s']) and math.isnan(fig['saturated_fraction'])
    if level == 'rates':
        assert check_rates_stream(msgs, truth) > 0.01


def _publish_for(pubs, seconds, period=0.01):
    """Publish ``(publisher, make(stamp ns) -> bytes)`` pairs every ``period`` [s] of wall
    time for ``seconds`` [s], stamped with the wall clock."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for pub, make in pubs:
            pub.publish(make(time.time_ns()))
        time.sleep(period)


def test_rates_output_failsafes_in_real_time(launch, probe):
    """``output: rates`` in real time: NOMINAL answers each odometry with the core rates law
    (thrust and attitude of the setpoint, a positive roll rate towards its roll); setpoint
    stale -> LEVEL_DESCENT (level at the current yaw, land thrust); odometry stale ->
    BLIND_DESCENT (zero rates, land thrust), reported in diagnostics; never NaN."""
    from diagnostic_msgs.msg import DiagnosticArray
    from quad_fntsmc.core.types import State
    from quad_fntsmc.core.vehicle import VehicleParams
    from quad_fntsmc.nodes import conversions as C
    ns = '/lv_fs'
    probe.record(MultiDOFJointTrajectory, f'{ns}/rates_cmd', raw=True)
    probe.record(DiagnosticArray, f'{ns}/diagnostics')
    node = launch('attitude_controller_node', ns, (CONFIG,), {'output': 'rates'})
    odom_pub = probe.node.create_publisher(Odometry, f'{ns}/odom', 10)
    sp_pub = probe.node.create_publisher(MultiDOFJointTrajectory, f'{ns}/attitude_setpoint', 10)
    assert probe.wait_for(lambda: odom_pub.get_subscription_count() and
                          sp_pub.get_subscription_count() and
                          probe.matched(f'{ns}/rates_cmd'), 60.0), node.output()[-2000:]
    time.sleep(0.3)
    yaw = 0.3
    state = State((0.0, 0.0, 1.0), quaternion=C.yaw_quaternion(yaw))
    roll_q = np.array([math.sin(0.05), 0.0, 0.0, math.cos(0.05)])     # 0.1 rad roll
    sp = AttitudeSetpoint(14.0, roll_q)
    odom = (odom_pub, lambda ns: C.odometry_cdr(state, ns))
    setpoint = (sp_pub, lambda ns: C.setpoint_cdr(sp, ns, 10_000_000))
    _publish_for([odom, setpoint], 1.0)
    nominal = [v for _s, v in map(setpoint_from_cdr, probe.get(f'{ns}/rates_cmd'))]
    _publish_for([odom], 1.5)                     # setpoint_timeout_s 0.5
    descent = [v for _s, v in map(setpoint_from_cdr, probe.get(f'{ns}/rates_cmd'))]
    time.sleep(1.5)                                 # odom_timeout_s 0.5: the timer runs it
    blind = [v for _s, v in map(setpoint_from_cdr, probe.get(f'{ns}/rates_cmd'))]
    assert len(nominal) > 20 and all(v is not None for v in blind), len(nominal)
    cmd, hold = nominal[-1]
    assert hold == 0 and cmd.thrust == 14.0 and np.allclose(cmd.quaternion, roll_q)
    assert cmd.body_rate[0] > 0.05, cmd.body_rate
    land = 0.9 * VehicleParams().hover_thrust
    cmd = descent[-1][0]
    assert cmd.thrust == pytest.approx(land) and np.allclose(cmd.quaternion, state.quaternion)
    assert np.abs(cmd.body_rate).max() < 0.05, cmd.body_rate
    assert len(blind) > len(descent) + 50     # the rate_hz timer goes on without odometry
    cmd = blind[-1][0]
    assert cmd.thrust == pytest.approx(land) and not np.any(cmd.body_rate)
    assert np.allclose(cmd.quaternion, state.quaternion)
    diag = probe.diagnostics(f'{ns}/diagnostics', 'attitude_controller')
    assert diag is not None and diag['state'] == 'BLIND_DESCENT', diag
    assert diag['invalid_outputs'] == '0' and diag['level'] == 1     # WARN


def test_rates_output_refused_for_se3(launch):
    """se3's attitude half commands torque only: ``output: rates`` stops the node at start-up,
    non-zero, with the core's reason naming se3."""
    node = launch('attitude_controller_node', '/lv_se3', (CONFIG,),
                  {'controller': 'se3', 'output': 'rates'})
    assert node.wait(60.0) != 0
    out = node.output()
    assert 'configuration error' in out and 'se3 has no rate output' in out, out[-2000:]
