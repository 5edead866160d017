"""The node graph flying ArduPilot's own ArduCopter SITL through the MAVLink backend.

Skipped unless ``ARDUPILOT_SITL`` names the binary (``.ci/run`` points it at the copy on the CI
machine). One SITL for the session (``ardupilot_sitl``), at speed 1 after its estimator is ready.
The tests run in this order on the same vehicle: the launcher's whole mission (take-off, the
circle, landing), then a graph of our own that flies a circle, loses our setpoints and loses the
link (the SITL is killed: it must come last).
"""

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

from conftest import CONFIG, NodeProcess, Probe, write_params

from quad_fntsmc.graph import AUTOPILOT_POSITION_PARAMS

NS = '/apm'
GRAPH = """
/**:
  ros__parameters:
    lockstep: false
    use_sim_time: false
/**/trajectory:
  ros__parameters:
    rate_hz: 50.0
    kind: circle
    circle.radius: 1.5
    circle.omega: {omega}
    circle.ramp: 2.0
    start_on_request: true
    anchor: odom
/**/position_controller:
  ros__parameters:
    rate_hz: 50.0
    trigger: odom
{autopilot}
/**/plant:
  ros__parameters:
    backend: mavlink
    level: attitude
    mavlink.url: {url}
"""
SPEED = 2.0
RADIUS = 1.5


def status(probe):
    msgs = probe.get(f'{NS}/plant/status')
    if not msgs:
        return None
    return {kv.key: kv.value for kv in msgs[-1].values}


def test_launcher_flies_the_mission_and_scores_it(ardupilot_sitl, ros_env, warm_core):
    """``quad-fntsmc launch --backend mavlink``: waits for the estimator, arms, takes off, flies
    circle_fast (R 1.5 m, 2 m/s) relative to the take-off hover point, lands and disarms, and
    prints the sim's JSON figures, scored on the autopilot's estimate: RMSE below 2.5 cm (the
    benchmark: ~1.5 cm), no torque figure (the autopilot's own), ~50 Hz samples."""
    proc = subprocess.run(
        [sys.executable, '-m', 'quad_fntsmc.launcher', '--backend', 'mavlink', '--mavlink-url',
         ardupilot_sitl.url, '--scenario', 'circle_fast', '--namespace', '/apm_launch',
         '--json', '--quiet'], env=ros_env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-4000:]
    out = json.loads(proc.stdout)
    log = proc.stderr
    for step in ('waiting for the autopilot', 'take-off to 5 m: accepted', 'tracking in GUIDED',
                 'plant/land: mode LAND', 'mission: landed'):
        assert step in log, (step, log[-4000:])
    assert out['diverged'] is False and out['rmse_position_m'] < 0.025, out
    assert out['torque_tv_nm_per_s'] is None and out['saturated_fraction'] is None
    assert out['sim_time_s'] == pytest.approx(11.5, abs=0.3)        # the scenario's duration
    assert out['samples'] > 40 * out['sim_time_s'], out['samples']
    assert 'error' not in out and all(n['exit_code'] == 0 for n in out['nodes']), out


@pytest.fixture(scope='module')
def flight(ardupilot_sitl, ros_env, warm_core, rclpy_context, tmp_path_factory):
    """The graph (plant on the SITL, trajectory, position controller) and a probe recording
    its topics, for the whole module: the tests fly one vehicle in turn."""
    params = write_params(tmp_path_factory.mktemp('apm'),
                          GRAPH.format(omega=SPEED / RADIUS, url=ardupilot_sitl.url,
                                       autopilot='\n'.join(
                                           f'    {k}: {v}' for k, v in
                                           AUTOPILOT_POSITION_PARAMS.items())))
    probe = Probe(f'apm_probe_{os.getpid()}')
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.record(DiagnosticStatus, f'{NS}/plant/status', latched)
    probe.record(Odometry, f'{NS}/odom', QoSProfile(depth=5000,
                                                    reliability=ReliabilityPolicy.RELIABLE))
    probe.record(MultiDOFJointTrajectory, f'{NS}/reference')
    probe.record(DiagnosticArray, f'{NS}/diagnostics')
    nodes = {m: NodeProcess(m, ros_env, NS, (CONFIG, params)) for m in
             ('plant_node', 'trajectory_node', 'position_controller_node')}
    flight = {'probe': probe, 'nodes': nodes, 'params': params, 'sitl': ardupilot_sitl,
              'env': ros_env}
    yield flight
    for proc in flight['nodes'].values():
        proc.stop()
    probe.close()


def test_takeoff_and_circle(flight):
    """Take off with ArduPilot's own controller, then fly the circle (R 1.5 m, 2 m/s) with the
    FNTSMC + RBFNN position loop over SET_ATTITUDE_TARGET: RMSE on the autopilot's estimate
    below 2.5 cm (the benchmark: ~1.5 cm)."""
    probe, nodes = flight['probe'], flight['nodes']
    assert probe.wait_for(lambda: (status(probe) or {}).get('ready') == 'true', 60.0), \
        (status(probe), nodes['plant_node'].output()[-2000:])

    res = probe.call(Trigger, f'{NS}/plant/takeoff', Trigger.Request(), timeout=20.0)
    assert res.success, res.message
    def height():
        msgs = probe.get(f'{NS}/odom')
        return msgs[-1].pose.pose.position.z if msgs else 0.0
    assert probe.wait_for(lambda: height() > 4.8, 30.0), (height(), status(probe)['reason'],
                                                          nodes['plant_node'].output()[-3000:])
    time.sleep(1.0)
    res = probe.call(Trigger, f'{NS}/trajectory/start', Trigger.Request())
    assert res.success, res.message
    res = probe.call(Trigger, f'{NS}/plant/track', Trigger.Request(), timeout=10.0)
    assert res.success, res.message
    assert status(probe)['tracking'] == 'true' and status(probe)['mode'] == 'GUIDED'
    lap = 2 * math.pi * RADIUS / SPEED
    time.sleep(1.0 + 2 * lap + 0.5)       # half of the 2 s ramp is lost time, then two laps

    refs = probe.get(f'{NS}/reference')
    t_ref = np.array([r.header.stamp.sec + r.header.stamp.nanosec * 1e-9 for r in refs])
    p_ref = np.array([[r.points[0].transforms[0].translation.x,
                       r.points[0].transforms[0].translation.y,
                       r.points[0].transforms[0].translation.z] for r in refs])
    odom = probe.get(f'{NS}/odom')
    t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in odom])
    p = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z]
                  for m in odom])
    window = (t >= t_ref[0] + 1.0 + lap / 2) & (t <= t_ref[-1])
    ref_at = np.stack([np.interp(t[window], t_ref, p_ref[:, i]) for i in range(3)], axis=1)
    err = np.linalg.norm(p[window] - ref_at, axis=1)
    rmse = float(np.sqrt(np.mean(err ** 2)))
    assert window.sum() > 40 * lap, window.sum()            # ~50 Hz odometry over 1.5 laps
    assert rmse < 0.025, rmse
    # the circle starts where the vehicle hovered after its take-off (anchor: odom)
    assert np.linalg.norm(p_ref[0] - p[np.searchsorted(t, t_ref[0])]) < 0.1


def test_lost_setpoints_hand_control_to_brake(flight):
    """Our setpoints stop (the position controller dies): within the 0.5 s setpoint timeout
    the bridge stops streaming and puts ArduPilot in BRAKE; nothing resumes on its own."""
    probe = flight['probe']
    if (status(probe) or {}).get('tracking') != 'true':
        pytest.skip('needs the flight of test_takeoff_and_circle')
    flight['nodes']['position_controller_node'].stop()
    t_stop = time.monotonic()
    assert probe.wait_for(lambda: status(probe)['mode'] == 'BRAKE', 3.0), status(probe)
    assert time.monotonic() - t_stop < 2.0
    s = status(probe)
    assert s['state'] == 'FAILSAFE' and s['tracking'] == 'false', s
    assert 'no setpoint' in s['reason']



def test_killed_autopilot_is_a_lost_link(flight):
    """The SITL dies mid-air: within the 0.5 s stream timeout the plant reports LINK_LOST
    (diagnostics ERROR), odometry stops, and the position controller fails safe (BLIND_HOLD,
    then BLIND_LAND)."""
    probe = flight['probe']
    if (status(probe) or {}).get('armed') != 'true':
        pytest.skip('needs the flight of test_takeoff_and_circle')
    diag = f'{NS}/diagnostics'
    seen = len(probe.get(diag))     # the stopped controller's last diagnostics said NOMINAL
    flight['nodes']['position_controller_node'] = NodeProcess(
        'position_controller_node', flight['env'], NS, (CONFIG, flight['params']))
    ardupilot_sitl = flight['sitl']

    def restarted():
        return (probe.diagnostics(diag, 'position_controller', since=seen) or {}).get('state')
    assert probe.wait_for(lambda: restarted() == 'NOMINAL', 30.0), restarted()
    ardupilot_sitl.kill()
    t_kill = time.monotonic()
    assert probe.wait_for(lambda: (status(probe) or {}).get('state') == 'LINK_LOST', 3.0), \
        status(probe)
    lost_after = time.monotonic() - t_kill
    assert lost_after < 0.5 + 0.3, lost_after
    # BLIND_HOLD, and BLIND_LAND after its hold_time_s (2 s): a loaded machine may show the later
    assert probe.wait_for(lambda: restarted() in ('BLIND_HOLD', 'BLIND_LAND'), 3.0), restarted()
    plant = probe.diagnostics(diag, '/plant')
    assert probe.wait_for(lambda: (probe.diagnostics(diag, '/plant') or {}).get('level') == 2,
                          2.0), plant
    n = len(probe.get(f'{NS}/odom'))
    time.sleep(0.5)
    assert len(probe.get(f'{NS}/odom')) == n                  # no odometry from a dead link
