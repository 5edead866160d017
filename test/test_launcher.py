"""``quad-fntsmc launch``: commands, recording, supervision (a node dies, Ctrl-C), figures, bag.

The graph tests run the real nodes as separate processes in an isolated ROS domain
(``ROS_DOMAIN_ID`` from the pid, locked; ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and are
skipped while a node module does not exist yet. The launch file cannot run here (no ``launch``
package): it is compiled and its executables are checked against setup.py.
"""

import ast
import json
import math
import os
import py_compile
import re
import signal
import subprocess
import sys
import threading
import time
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from quad_fntsmc import launcher, recording

REPO = Path(__file__).resolve().parents[1]
NODE_NAMES = [name for name, _module in launcher.NODES]
SIM_KEYS = ('scenario', 'controller', 'rmse_position_m', 'max_position_error_m',
            'rmse_attitude_rad', 'thrust_tv_n_per_s', 'torque_tv_nm_per_s', 'saturated_fraction',
            'diverged', 'sim_time_s', 'wall_time_s')
LAUNCH_KEYS = SIM_KEYS + ('real_time_factor', 'nodes', 'bag')
FAST_FAIL = ('--startup-timeout', '60', '--stall-timeout', '10')


def _nodes_written():
    return all((REPO / 'quad_fntsmc' / 'nodes' / f'{m}.py').exists() for _n, m in launcher.NODES)


needs_nodes = pytest.mark.skipif(not _nodes_written(), reason='node modules not written yet')


# ---------------------------------------------------------------------------------------------
# launch file and setup.py
def _literal_assignment(path, name):
    tree = ast.parse(Path(path).read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    msg = f'{path} has no {name} = ...'
    raise AssertionError(msg)


def test_launch_file_compiles(tmp_path):
    launch_file = REPO / 'launch' / 'sim.launch.py'
    py_compile.compile(str(launch_file), cfile=str(tmp_path / 'sim.launch.pyc'), doraise=True)
    assert "'config'" in launch_file.read_text() and 'quad_fntsmc.yaml' in launch_file.read_text()


def test_setup_py_installs_launch_and_config():
    text = (REPO / 'setup.py').read_text()
    assert "glob('launch/*.launch.py')" in text
    assert "glob('config/*.yaml')" in text


# ---------------------------------------------------------------------------------------------
# commands
def _cfg(**kw):
    from quad_fntsmc.core.vehicle import VehicleParams
    base = dict(params_file=Path('/x/quad_fntsmc.yaml'), namespace='/uav1', scenario='hover',
                controller='pid', duration_s=6.0, lockstep=True, metric_start_s=5.0,
                vehicle=VehicleParams(), trajectory_kind='hover')
    base.update(kw)
    return launcher.RunConfig(**base)


def test_node_command_lockstep():
    argv = launcher.node_command(_cfg(), 'plant', 'plant_node', python='py')
    assert argv[:4] == ['py', '-m', 'quad_fntsmc.nodes.plant_node', '--ros-args']
    assert argv[4:8] == ['--params-file', '/x/quad_fntsmc.yaml', '-r', '__ns:=/uav1']
    params = dict(a.split(':=') for a in argv[9::2])
    assert params['lockstep'] == 'true' and params['publish_clock'] == 'true'
    assert params['use_sim_time'] == 'false'  # the plant owns /clock
    assert params['scenario'] == 'hover'
    assert float(params['duration_s']) > 6.0
    traj = dict(a.split(':=') for a in launcher.node_command(_cfg(), 'trajectory', 'm')[9::2])
    assert traj['use_sim_time'] == 'false' and traj['kind'] == 'hover'     # /clock ticks
    pos = dict(a.split(':=') for a in launcher.node_command(_cfg(), 'position_controller',
                                                            'm')[9::2])
    # lockstep controllers take time from their inputs' stamps: no /clock subscription
    assert pos['controller'] == 'pid' and pos['use_sim_time'] == 'false'
    assert params['lockstep_wait_subscribers'] == '0'
    monitored = launcher.node_command(_cfg(), 'plant', 'plant_node', monitored=True)
    assert dict(a.split(':=') for a in monitored[9::2])['lockstep_wait_subscribers'] == '1'


def test_node_command_real_time_without_scenario():
    cfg = _cfg(lockstep=False, scenario=None, namespace='/', trajectory_kind=None)
    for name, module in launcher.NODES:
        argv = launcher.node_command(cfg, name, module)
        params = dict(a.split(':=') for a in argv[9::2])
        assert params['lockstep'] == 'false' and params['use_sim_time'] == 'false'
        assert 'scenario' not in params and 'kind' not in params
        assert argv[7] == '__ns:=/'
    plant = dict(a.split(':=') for a in launcher.node_command(cfg, 'plant', 'm')[9::2])
    assert plant['publish_clock'] == 'false'


def test_overrides_file_wins_over_node_specific_entries(tmp_path):
    """rcl applies ``-p`` as ``/**``: a node entry of the main file would beat it, ours must not."""
    rclpy = pytest.importorskip('rclpy')
    cfg = _cfg(params_file=tmp_path / 'main.yaml', lockstep=False)
    cfg.params_file.write_text('/**:\n  ros__parameters:\n    lockstep: true\n'
                               '/**/plant:\n  ros__parameters:\n    publish_clock: true\n'
                               '    duration_s: 99.0\n')
    over = launcher.write_overrides(cfg, tmp_path)
    argv = launcher.node_command(cfg, 'plant', 'plant_node', overrides_file=over)
    ros_args = argv[argv.index('--ros-args'):]
    context = rclpy.Context()
    rclpy.init(args=ros_args, context=context, domain_id=int(os.getpid() % 100 + 1))
    try:
        node = rclpy.create_node('plant', context=context, enable_rosout=False)
        node.declare_parameter('publish_clock', True)
        node.declare_parameter('duration_s', 0.0)
        node.declare_parameter('lockstep', True)
        assert node.get_parameter('publish_clock').value is False
        assert node.get_parameter('duration_s').value == pytest.approx(6.5)
        assert node.get_parameter('lockstep').value is False
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('given, expected', [('', '/'), ('/', '/'), ('uav1', '/uav1'),
                                             ('/uav1/', '/uav1'), ('a/b', '/a/b')])
def test_normalize_namespace(given, expected):
    assert launcher.normalize_namespace(given) == expected


def test_default_params_file_is_the_packages():
    if not (REPO / 'config' / 'quad_fntsmc.yaml').exists():
        pytest.skip('config/quad_fntsmc.yaml not written yet')
    assert launcher.find_params_file() == (REPO / 'config' / 'quad_fntsmc.yaml').resolve()


def test_bad_arguments_exit_2(capsys, tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    lockstep: false\n')
    assert launcher.main(['--scenario', 'no_such_scenario', '--params', str(params)]) == 2
    assert 'no_such_scenario' in capsys.readouterr().err
    assert launcher.main(['--params', '/no/such/file.yaml']) == 2
    assert launcher.main(['--params', str(params)]) == 2  # no scenario, no duration
    assert '--duration' in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# recording and figures without a graph (synthetic lockstep messages)
def _synthetic_capture(n=3000, dt=0.002):
    """A lockstep-like capture: hover at 1 m with a small known offset, serialized with rosbags."""
    store = recording.typestore()
    T = store.types
    Time, Header = T['builtin_interfaces/msg/Time'], T['std_msgs/msg/Header']
    V3, Q = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Quaternion']
    cap = recording.Capture(recording.streams(record=True))

    def header(k):
        ns = int(round(k * dt * 1e9))
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id='odom')

    P, Pose, PwC = T['geometry_msgs/msg/Point'], T['geometry_msgs/msg/Pose'], \
        T['geometry_msgs/msg/PoseWithCovariance']
    Tw, TwC = T['geometry_msgs/msg/Twist'], T['geometry_msgs/msg/TwistWithCovariance']
    Odom, Wrench, WS = T['nav_msgs/msg/Odometry'], T['geometry_msgs/msg/Wrench'], \
        T['geometry_msgs/msg/WrenchStamped']
    Tf, MDP, MDT = T['geometry_msgs/msg/Transform'], \
        T['trajectory_msgs/msg/MultiDOFJointTrajectoryPoint'], \
        T['trajectory_msgs/msg/MultiDOFJointTrajectory']
    Dur, Clock = T['builtin_interfaces/msg/Duration'], T['rosgraph_msgs/msg/Clock']
    zero = V3(x=0.0, y=0.0, z=0.0)
    ident = Q(x=0.0, y=0.0, z=0.0, w=1.0)
    tilt = Q(x=math.sin(0.005), y=0.0, z=0.0, w=math.cos(0.005))  # 0.01 rad about x
    cov = np.zeros(36)
    for k in range(n):
        h = header(k)
        ser = store.serialize_cdr
        cap.add('clock', ser(Clock(clock=h.stamp), 'rosgraph_msgs/msg/Clock'), k)
        odom = Odom(header=h, child_frame_id='base_link',
                    pose=PwC(pose=Pose(position=P(x=0.03, y=0.0, z=1.04), orientation=ident),
                             covariance=cov),
                    twist=TwC(twist=Tw(linear=zero, angular=zero), covariance=cov))
        cap.add('ground_truth', ser(odom, 'nav_msgs/msg/Odometry'), k)
        point = MDP(transforms=[Tf(translation=V3(x=0.0, y=0.0, z=1.0), rotation=ident)],
                    velocities=[Tw(linear=zero, angular=zero)],
                    accelerations=[Tw(linear=zero, angular=zero)],
                    time_from_start=Dur(sec=0, nanosec=0))
        ref = MDT(header=h, joint_names=['base_link'], points=[point])
        cap.add('reference', ser(ref, 'trajectory_msgs/msg/MultiDOFJointTrajectory'), k)
        sp_point = MDP(transforms=[Tf(translation=V3(x=0.0, y=0.0, z=14.7), rotation=tilt)],
                       velocities=[Tw(linear=zero, angular=zero)],
                       accelerations=[Tw(linear=zero, angular=zero)],
                       time_from_start=Dur(sec=0, nanosec=0))
        sp = MDT(header=h, joint_names=['base_link'], points=[sp_point])
        cap.add('attitude_setpoint', ser(sp, 'trajectory_msgs/msg/MultiDOFJointTrajectory'), k)
        thrust = 14.7 + (0.1 if k % 2 else -0.1)  # total variation 0.2 N per step
        w = WS(header=h, wrench=Wrench(force=V3(x=0.0, y=0.0, z=thrust),
                                       torque=V3(x=0.01, y=0.0, z=0.0)))
        cap.add('wrench', ser(w, 'geometry_msgs/msg/WrenchStamped'), k)
    return cap


def test_figures_from_a_capture_match_the_definitions():
    from quad_fntsmc.core.vehicle import VehicleParams
    cap = _synthetic_capture()
    log = recording.build_log(cap, duration_s=6.0)
    assert log['t'].size == 3000 and log['t'][0] == 0.0
    fig = recording.figures(log, VehicleParams(), metric_start=5.0)
    assert fig['rmse_position_m'] == pytest.approx(0.05, rel=1e-9)  # |(0.03, 0, 0.04)|
    assert fig['max_position_error_m'] == pytest.approx(0.05, rel=1e-9)
    assert fig['rmse_attitude_rad'] == pytest.approx(0.01, rel=1e-6)
    assert fig['thrust_tv_n_per_s'] == pytest.approx(0.2 / 0.002, rel=1e-6)
    assert fig['torque_tv_nm_per_s'] == pytest.approx(0.0, abs=1e-12)
    assert 0.0 <= fig['saturated_fraction'] <= 1.0
    assert fig['diverged'] is False
    short = recording.build_log(cap, duration_s=1.0)
    assert short['t'].size == 500


def test_figures_read_from_the_bytes_are_rosbags_figures(monkeypatch):
    """build_log reads the figures' fields from the CDR bytes (recording._FAST); with rosbags
    alone (the fast readers off) every array is the same, for rosbags' bytes and for ours (a
    reference with jerk, snap and hold, estimates), and so is what it counts as undecodable."""
    from quad_fntsmc.nodes import cdr
    rng = np.random.default_rng(3)
    ours = recording.Capture(recording.streams(record=True))
    for k in range(400):
        ns = k * 2_000_000
        r = rng.normal(size=18)
        ours.add('ground_truth', cdr.encode_odometry(ns, 'odom', 'base_link', (*r[:3], 0.0, 0.0,
                 math.sin(r[3]), math.cos(r[3])), (0.0,) * 36, tuple(r[4:10]), (0.0,) * 36), k)
        ours.add('reference', cdr.encode_multidof(
            ns, 'odom', ['base_link', 'jerk_snap'], [(*r[:3], 0, 0, 0, 1.0), (0.0,) * 6 + (1.0,)],
            [(*r[3:6], 0, 0, r[15]), (*r[9:12], 0, 0, 0)], [(*r[6:9], 0, 0, r[16]),
                                                              (*r[12:15], 0, 0, 0)],
            time_from_start_ns=1_999_999 + k), k)
        ours.add('attitude_setpoint', cdr.encode_multidof(
            ns, 'odom', ['base_link'], [(0, 0, 14.7 + r[0], 0, 0, math.sin(r[1]), math.cos(r[1]))],
            [(0.0,) * 6], [(0.0,) * 6]), k)
        ours.add('wrench', cdr.encode_wrench_stamped(ns, 'base_link', (0, 0, 14.0 + r[2]),
                                                     tuple(r[3:6])), k)
        ours.add('fhat_position', cdr.encode_vector3_stamped(ns, 'odom', tuple(r[6:9])), k)
        ours.add('fhat_attitude', cdr.encode_vector3_stamped(ns, 'base_link', tuple(r[9:12])), k)
    ours.add('reference', b'\x00\x01\x00\x00' + bytes(30), 400)      # undecodable both ways
    for cap in (ours, _synthetic_capture(n=400)):
        fast = recording.build_log(cap, duration_s=0.8)
        fast_bad = dict(cap.undecodable)
        cap.undecodable.clear()
        with monkeypatch.context() as m:
            m.setattr(recording, '_FAST', {})
            slow = recording.build_log(cap, duration_s=0.8)
        assert fast.keys() == slow.keys() and dict(cap.undecodable) == fast_bad
        for key in fast:
            assert np.array_equal(fast[key], slow[key], equal_nan=True), key
    assert fast_bad == {} and ours.undecodable == {'reference': 1}


def test_undecodable_messages_are_counted_and_skipped_not_fatal():
    """Issue 10: one undecodable payload on `reference` ended the launch with a rosbags
    SerdeError. Truncated, bit-flipped and random payloads on every decoded stream are now
    skipped and counted; the figures are those of the clean messages."""
    from quad_fntsmc.core.vehicle import VehicleParams
    clean = recording.figures(recording.build_log(_synthetic_capture(), duration_s=6.0),
                              VehicleParams(), metric_start=5.0)
    cap = _synthetic_capture()
    rng = np.random.default_rng(4)
    bad = {}
    for key in ('reference', 'attitude_setpoint', 'wrench', 'ground_truth'):
        msgs = cap.messages[key]
        for k in (100, 1500, 2999):                   # replace 3 messages of the stream
            stamp, wall, data = msgs[k]
            variants = (data[:len(data) // 2],                              # truncated
                        bytes(rng.integers(0, 256, len(data), dtype=np.uint8)),  # random
                        data[:4] + b'\xff' * (len(data) - 4))                # huge lengths
            msgs[k] = (stamp, wall, variants[k % 3])
        bad[key] = 3
    log = recording.build_log(cap, duration_s=6.0)
    assert cap.undecodable == bad
    fig = recording.figures(log, VehicleParams(), metric_start=5.0)
    assert log['t'].size == 3000 - 3            # the truth stream lost its 3 bad samples
    for k in ('rmse_position_m', 'max_position_error_m', 'rmse_attitude_rad'):
        assert fig[k] == pytest.approx(clean[k], rel=1e-9), k
    assert fig['diverged'] is False


def _multidof_stream(cap, key, n, thrust, rate=(0.0, 0.0, 0.0), dt=0.002):
    """Replace stream ``key`` of ``cap`` by n lockstep MultiDOFJointTrajectory messages laid out
    as ``attitude_setpoint`` / ``rates_cmd``: thrust(k) [N] in translation.z, 0.01 rad tilt
    about x, ``rate`` [rad/s] in velocities[0].angular."""
    store = recording.typestore()
    T = store.types
    V3, Tw = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Twist']
    tilt = T['geometry_msgs/msg/Quaternion'](x=math.sin(0.005), y=0.0, z=0.0, w=math.cos(0.005))
    zero = V3(x=0.0, y=0.0, z=0.0)
    cap.messages[key] = []
    for k in range(n):
        ns = int(round(k * dt * 1e9))
        h = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            sec=ns // 10**9, nanosec=ns % 10**9), frame_id='odom')
        point = T['trajectory_msgs/msg/MultiDOFJointTrajectoryPoint'](
            transforms=[T['geometry_msgs/msg/Transform'](
                translation=V3(x=0.0, y=0.0, z=thrust(k)), rotation=tilt)],
            velocities=[Tw(linear=zero, angular=V3(x=rate[0], y=rate[1], z=rate[2]))],
            accelerations=[Tw(linear=zero, angular=zero)],
            time_from_start=T['builtin_interfaces/msg/Duration'](sec=0, nanosec=0))
        msg = T['trajectory_msgs/msg/MultiDOFJointTrajectory'](header=h, joint_names=['base_link'],
                                                              points=[point])
        cap.add(key, store.serialize_cdr(msg, 'trajectory_msgs/msg/MultiDOFJointTrajectory'), k)


@pytest.mark.parametrize('level,key,swing', [('attitude', 'attitude_setpoint', 0.05),
                                             ('rates', 'rates', 0.02)])
def test_figures_below_wrench_take_the_levels_thrust_and_no_torque(level, key, swing):
    """At ``attitude`` / ``rates`` (no wrench_cmd on the graph) the thrust is the level's
    command stream's translation.z; the torque is unknown: NaN in the log, torque TV and mixer
    saturation NaN (JSON null); the tracking figures are those of the same flight at wrench."""
    from quad_fntsmc.core.vehicle import VehicleParams
    cap = _synthetic_capture()
    wrench_fig = recording.figures(recording.build_log(cap, duration_s=6.0), VehicleParams())
    cap.messages['wrench'] = []
    _multidof_stream(cap, key, 3000, lambda k: 14.7 + (swing if k % 2 else -swing),
                     rate=(0.1, 0.0, 0.0))
    log = recording.build_log(cap, duration_s=6.0, level=level)
    assert log['t'].size == 3000 and log['t'][0] == 0.0
    assert np.allclose(log['thrust'], 14.7 + np.where(np.arange(3000) % 2, swing, -swing))
    assert log['torque'].shape == (3000, 3) and np.isnan(log['torque']).all()
    fig = recording.figures(log, VehicleParams(), metric_start=5.0)
    assert fig['thrust_tv_n_per_s'] == pytest.approx(2 * swing / 0.002, rel=1e-6)
    assert math.isnan(fig['torque_tv_nm_per_s']) and math.isnan(fig['saturated_fraction'])
    for name in ('rmse_position_m', 'max_position_error_m', 'rmse_attitude_rad', 'diverged'):
        assert fig[name] == wrench_fig[name], name
    out = json.loads(json.dumps(launcher._finite_or_none(fig), allow_nan=False))
    assert out['torque_tv_nm_per_s'] is None and out['saturated_fraction'] is None


def test_build_log_level_default_and_refusal():
    """No level: the wrench join (the launcher's call as it is); a capture without wrench_cmd
    then has no sample (why the launcher must pass its level); an unknown level is refused."""
    from quad_fntsmc.core.vehicle import VehicleParams
    from quad_fntsmc.errors import ConfigError
    cap = _synthetic_capture(n=600)
    default, explicit = recording.build_log(cap), recording.build_log(cap, level='wrench')
    assert default.keys() == explicit.keys()
    assert all(np.array_equal(default[k], explicit[k], equal_nan=True) for k in default)
    assert np.allclose(default['torque'], [0.01, 0.0, 0.0])
    _multidof_stream(cap, 'rates', 600, lambda k: 14.7)
    cap.messages['wrench'] = []
    assert recording.build_log(cap)['t'].size == 0
    assert recording.figures(recording.build_log(cap), VehicleParams())['diverged'] is True
    assert recording.build_log(cap, level='rates')['t'].size == 600
    with pytest.raises(ConfigError, match="level: 'torque'"):
        recording.build_log(cap, level='torque')


def test_held_reference_rebuilds_the_trajectory_between_samples():
    """A helix sampled at 100 Hz (the lockstep reference of a 100 Hz position loop), read at
    500 Hz: the standing sample carried forward by its derivatives is the trajectory (the
    offline simulator's reference at every step) to < 1e-9 m; a plain hold would be ~4 mm off;
    past its hold a sample is not extrapolated further."""
    from quad_fntsmc.core import layout as L
    from quad_fntsmc.core.scenarios import get_scenario
    from quad_fntsmc.core.trajectory import make_trajectory
    sc = get_scenario('helix')
    traj = make_trajectory(sc.trajectory_kind, **sc.trajectory_params, t0=0.0)
    t_src = np.arange(200) * 0.01
    table = traj.sample(t_src)
    ref = {'position': table[:, L.RP], 'velocity': table[:, L.RV],
           'acceleration': table[:, L.RA], 'jerk': table[:, L.RJ], 'snap': table[:, L.RS],
           'hold': np.full(200, 0.01)}
    t = np.arange(1000) * 0.002
    exact = traj.sample(t)[:, L.RP]
    rebuilt = recording.held_reference(t_src, ref, t)
    assert np.max(np.linalg.norm(rebuilt - exact, axis=1)) < 1e-9
    held = ref['position'][np.arange(1000) // 5]
    assert np.max(np.linalg.norm(held - exact, axis=1)) > 3e-3
    ref['hold'][:] = 0.0            # no hold given: a zero-order hold
    assert np.array_equal(recording.held_reference(t_src, ref, t), held)
    ref['hold'][:] = 0.004          # held 4 ms: 6 and 8 ms after a sample read it at 4 ms
    late = recording.held_reference(t_src, ref, np.array([0.004, 0.006, 0.008]))
    assert np.array_equal(late[1], late[0]) and np.array_equal(late[2], late[0])


def test_bag_round_trip(tmp_path):
    cap = _synthetic_capture(n=50)
    path = recording.write_bag(tmp_path / 'bag', cap, '/uav1')
    counts = recording.read_bag_counts(path)
    assert counts['/uav1/ground_truth/odom'] == 50
    assert counts['/uav1/wrench_cmd'] == 50
    assert counts['/clock'] == 50
    from rosbags.rosbag2 import Reader
    store = recording.typestore()
    with Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic == '/uav1/ground_truth/odom']
        stamps = []
        for conn, stamp, data in reader.messages(connections=conns):
            msg = store.deserialize_cdr(data, conn.msgtype)
            assert msg.pose.pose.position.z == pytest.approx(1.04)
            assert stamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            stamps.append(stamp)
    assert stamps == sorted(stamps) and stamps[1] - stamps[0] == 2_000_000


def test_bag_path_never_overwrites(tmp_path):
    assert recording.bag_path(tmp_path / 'new', 'hover', 's') == tmp_path / 'new'
    inside = recording.bag_path(tmp_path, 'hover', 's')
    assert inside.parent == tmp_path and 'hover' in inside.name
    inside.mkdir()
    assert recording.bag_path(tmp_path, 'hover', 's') != inside


# ---------------------------------------------------------------------------------------------
# the real graph


@pytest.fixture(scope='module')
def ros_env(ros_domain_id):
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(ros_domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1', PYTHONPATH=os.pathsep.join(
                   [str(REPO)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep)
                                  if p]))
    return env


class LauncherProcess:
    """``python -m quad_fntsmc.launcher ARGS`` with its stderr collected line by line."""

    def __init__(self, args, env, cwd):
        self.proc = subprocess.Popen([sys.executable, '-m', 'quad_fntsmc.launcher', *args],
                                     env=env, cwd=cwd, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines = []
        self.out = []
        self._readers = [threading.Thread(target=self._read, args=(self.proc.stderr, self.lines),
                                          daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stdout, self.out),
                                          daemon=True)]
        for reader in self._readers:
            reader.start()

    @staticmethod
    def _read(stream, sink):
        for line in stream:
            sink.append(line.rstrip('\n'))

    def wait_for(self, pattern, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(re.search(pattern, line) for line in self.lines):
                return True
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        return any(re.search(pattern, line) for line in self.lines)

    def stderr(self):
        return '\n'.join(self.lines[-80:])

    def finish(self, timeout):
        """Wait for the exit (kill after ``timeout``); return stdout."""
        try:
            self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            for reader in self._readers:
                reader.join(timeout=5)
        return '\n'.join(self.out)


@needs_nodes
def test_lockstep_hover_json_record_and_plot(ros_env, tmp_path):
    bag = tmp_path / 'bag'
    png = tmp_path / 'hover.png'
    run = LauncherProcess(['--scenario', 'hover', '--lockstep', '--duration', '6', '--json',
                           '--record', str(bag), '--plot', str(png), '--quiet', *FAST_FAIL],
                          ros_env, tmp_path)
    out = run.finish(timeout=120)
    assert run.proc.returncode == 0, run.stderr()
    lines = [line for line in out.splitlines() if line.strip()]
    assert len(lines) == 1, out
    result = json.loads(lines[0])
    for key in LAUNCH_KEYS:
        assert key in result, key
    assert result['scenario'] == 'hover'
    for key in SIM_KEYS[2:8] + ('sim_time_s', 'wall_time_s', 'real_time_factor'):
        assert isinstance(result[key], float) and math.isfinite(result[key]), (key, result)
    assert result['diverged'] is False
    assert result['sim_time_s'] == pytest.approx(6.0, abs=0.01)
    assert result['rmse_position_m'] < 0.5  # hover at 1 m: settled by t = 5 s
    assert {n['name'] for n in result['nodes']} == set(NODE_NAMES)
    assert all(launcher.stopped_cleanly(n['exit_code']) for n in result['nodes']), result
    assert png.is_file() and png.stat().st_size > 10_000
    assert result['bag'] == str(bag)
    counts = recording.read_bag_counts(bag)
    for topic in ('/ground_truth/odom', '/odom', '/reference', '/attitude_setpoint',
                  '/wrench_cmd', '/clock', '/position_controller/rbfnn/estimate',
                  '/attitude_controller/rbfnn/estimate'):
        assert counts.get(topic, 0) > 0, (topic, counts)
    # lockstep: every step of the metric window [5, 6) s is in the bag (the monitor may miss the
    # first steps while it discovers the plant: see the 'warnings' of the result)
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == '/ground_truth/odom']
        window = {stamp for _c, stamp, _d in reader.messages(connections=conns)
                  if 5_000_000_000 <= stamp < 6_000_000_000}
    assert len(window) == 500
    assert result['samples'] >= 500 and isinstance(result['warnings'], list)


@needs_nodes
def test_composed_lockstep_is_the_offline_flight(ros_env, tmp_path):
    """``--compose``: the nodes in the launcher's process; its monitor and recorder see every
    step, and the figures are the offline simulator's (same kernels, same inputs)."""
    from quad_fntsmc.core import sim
    from quad_fntsmc.core.scenarios import get_scenario
    bag = tmp_path / 'bag'
    run = LauncherProcess(['--scenario', 'helix_disturbed', '--lockstep', '--compose',
                           '--duration', '8', '--json', '--quiet', '--record', str(bag),
                           *FAST_FAIL], ros_env, tmp_path)
    out = run.finish(timeout=120)
    assert run.proc.returncode == 0, run.stderr()
    result = json.loads(out.strip().splitlines()[-1])
    assert [n['name'] for n in result['nodes']] == [launcher.COMPOSED]
    assert result['nodes'][0]['exit_code'] == 0
    assert result['samples'] == 4000 and result['warnings'] == [], result
    offline = sim.run(get_scenario('helix_disturbed').with_(duration=8.0), 'fntsmc_rbfnn')
    assert result['rmse_position_m'] == pytest.approx(offline.metrics['rmse_position_m'],
                                                      rel=1e-6)
    counts = recording.read_bag_counts(bag)
    for topic in ('/ground_truth/odom', '/reference', '/attitude_setpoint', '/wrench_cmd'):
        assert counts.get(topic, 0) >= 4000, (topic, counts)


@needs_nodes
def test_composed_failures_are_reported_and_ctrl_c_stops_it(ros_env, tmp_path):
    """A node of the composed graph that refuses its parameters ends the run with its reason
    (exit 1); --compose over an autopilot is refused (exit 2); Ctrl-C stops a composed
    real-time run at once with the figures of what ran."""
    import yaml
    data = yaml.safe_load((REPO / 'config' / 'quad_fntsmc.yaml').read_text())
    data.setdefault('/**/position_controller', {})['ros__parameters'] = {
        'fntsmc.alpha': [1.5, 0.7, 0.7]}
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(data))
    run = LauncherProcess(['--scenario', 'hover', '--lockstep', '--compose', '--params', str(bad),
                           '--quiet', *FAST_FAIL], ros_env, tmp_path)
    run.finish(timeout=60)
    assert run.proc.returncode == launcher.EXIT_FAILED, run.stderr()
    assert "node 'composed' exited (exit code 1)" in run.stderr()
    assert 'fntsmc.alpha' in run.stderr()

    refused = subprocess.run([sys.executable, '-m', 'quad_fntsmc.launcher', '--sitl', 'ardupilot',
                              '--scenario', 'hover', '--compose'], env=ros_env,
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == launcher.EXIT_USAGE and '--compose' in refused.stderr

    run = LauncherProcess(['--scenario', 'hover', '--compose', '--duration', '600', '--quiet',
                           '--json', *FAST_FAIL], ros_env, tmp_path)
    try:
        assert run.wait_for('graph running', timeout=60), run.stderr()
        time.sleep(1.0)
        t = time.monotonic()
        run.proc.send_signal(signal.SIGINT)
        out = run.finish(timeout=30)
        took = time.monotonic() - t
    finally:
        if run.proc.poll() is None:
            run.proc.kill()
    assert run.proc.returncode == launcher.EXIT_INTERRUPTED, run.stderr()
    assert took < 2.0, took
    assert 'did not stop cleanly' not in run.stderr()
    result = json.loads(out.strip().splitlines()[-1])
    assert result['error'] == 'interrupted' and 'rmse_position_m' in result
    # the attitude loop answered the odometry in the same process, after it (none before the
    # first setpoint, some not on a loaded machine); how fast is benchmarks/bench_graph.py's
    timing = result['command_timing']
    assert timing['samples'] >= 0.5 * result['messages']['ground_truth'], (timing, result)
    assert 0.0 < timing['p50_ms'] <= timing['p99_ms'] <= timing['max_ms'], timing


@needs_nodes
def test_a_dead_node_stops_the_graph(ros_env, tmp_path):
    run = LauncherProcess(['--scenario', 'hover', '--lockstep', '--duration', '600', *FAST_FAIL],
                          ros_env, tmp_path)
    try:
        assert run.wait_for('graph running', timeout=70), run.stderr()
        children = launcher.node_processes(run.proc.pid)
        assert set(children) == set(NODE_NAMES), children
        os.kill(children['position_controller'], signal.SIGKILL)
        killed = time.monotonic()
        while time.monotonic() - killed < 30 and not all(
                map(launcher.process_gone, children.values())):
            time.sleep(0.01)
        stopped_s = time.monotonic() - killed
        run.finish(timeout=30)
    finally:
        if run.proc.poll() is None:
            run.proc.kill()
    # over Fast DDS shared memory, a publish to the killed peer or the teardown blocked the others
    # on its port for 1-5 s (quad_fntsmc.domain.dds_env); over UDP they stop in 0.1-0.3 s
    assert stopped_s < 1.5, f'the other nodes took {stopped_s:.2f} s to stop'
    assert run.proc.returncode == launcher.EXIT_FAILED, run.stderr()
    err = run.stderr()
    assert "node 'position_controller' exited (signal SIGKILL)" in err
    assert '--- last output of position_controller' in err
    for name, pid in children.items():
        assert launcher.process_gone(pid), f'{name} (pid {pid}) still running'


@needs_nodes
def test_ctrl_c_stops_every_node(ros_env, tmp_path):
    run = LauncherProcess(['--scenario', 'helix', '--duration', '600', *FAST_FAIL], ros_env,
                          tmp_path)
    try:
        assert run.wait_for('graph running', timeout=70), run.stderr()
        children = launcher.node_processes(run.proc.pid)
        assert set(children) == set(NODE_NAMES), children
        time.sleep(1.0)
        run.proc.send_signal(signal.SIGINT)
        out = run.finish(timeout=30)
    finally:
        if run.proc.poll() is None:
            run.proc.kill()
    assert run.proc.returncode == launcher.EXIT_INTERRUPTED, run.stderr()
    assert 'SIGINT: stopping the nodes' in run.stderr()
    assert 'rmse_position_m' in out  # figures of the part that ran
    for name, pid in children.items():
        assert launcher.process_gone(pid), f'{name} (pid {pid}) still running'
    err = run.stderr()
    assert 'did not stop cleanly' not in err, err      # whole, with a stuck node's stacks


@needs_nodes
def test_killed_launcher_leaves_no_orphans(ros_env, tmp_path):
    """SIGKILL cannot be handled: PR_SET_PDEATHSIG makes the nodes exit with the launcher."""
    run = LauncherProcess(['--scenario', 'hover', '--duration', '600', '--quiet', *FAST_FAIL],
                          ros_env, tmp_path)
    try:
        assert run.wait_for('graph running', timeout=70), run.stderr()
        children = launcher.node_processes(run.proc.pid)
        assert set(children) == set(NODE_NAMES), children
        run.proc.kill()
        run.finish(timeout=10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and not all(
            map(launcher.process_gone, children.values())):
            time.sleep(0.1)
    finally:
        for pid in children.values() if 'children' in locals() else ():
            if not launcher.process_gone(pid):
                os.kill(pid, signal.SIGKILL)
    for name, pid in children.items():
        assert launcher.process_gone(pid), f'{name} (pid {pid}) outlived the killed launcher'


def test_parser_accepts_the_documented_options():
    args = launcher.build_parser().parse_args(
        ['--params', 'f.yaml', '--namespace', 'uav1', '--scenario', 'helix', '--duration', '6',
         '--lockstep', '--record', 'd', '--json', '--plot', 'p.png', '--controller', 'pid'])
    assert isinstance(args, Namespace)
    assert (args.params, args.namespace, args.scenario, args.duration, args.lockstep,
            args.record, args.json, args.plot, args.controller) == (
        'f.yaml', 'uav1', 'helix', 6.0, True, 'd', True, 'p.png', 'pid')
