"""One description of the node graph: ``quad-fntsmc launch`` and ``launch/sim.launch.py`` start
the same nodes with the same per-run parameters, for every command level.

``launch`` / ``launch_ros`` are not installable here, so the launch file runs against small
stand-ins that record what it asks for (the real classes take the same arguments).
"""

import importlib.util
import sys
import types
from pathlib import Path

import pytest

from quad_fntsmc import launcher
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.graph import NODES, Graph

REPO = Path(__file__).resolve().parents[1]


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorded):
    def perform(self, context):
        return context.launch_configurations[self.args[0]]


def _stub_modules():
    mods = {name: types.ModuleType(name) for name in (
        'launch', 'launch.actions', 'launch.conditions', 'launch.substitutions', 'launch_ros',
        'launch_ros.actions', 'ament_index_python', 'ament_index_python.packages')}
    mods['launch'].LaunchDescription = lambda entities: list(entities)
    for name in ('DeclareLaunchArgument', 'ExecuteProcess', 'OpaqueFunction'):
        setattr(mods['launch.actions'], name, type(name, (_Recorded,), {}))
    mods['launch.conditions'].IfCondition = _Recorded
    mods['launch.substitutions'].LaunchConfiguration = _LaunchConfiguration
    mods['launch_ros.actions'].Node = type('Node', (_Recorded,), {})
    mods['ament_index_python.packages'].get_package_share_directory = lambda pkg: f'/share/{pkg}'
    return mods


@pytest.fixture
def launch_file(monkeypatch):
    for name, module in _stub_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('sim_launch', REPO / 'launch' / 'sim.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(module, **args):
    entities = module.generate_launch_description()
    defaults = {e.args[0]: e.kwargs['default_value'] for e in entities
                if type(e).__name__ == 'DeclareLaunchArgument'}
    opaque = [e for e in entities if type(e).__name__ == 'OpaqueFunction']
    assert len(opaque) == 1
    context = types.SimpleNamespace(launch_configurations={**defaults, **args})
    return opaque[0].kwargs['function'](context)


@pytest.mark.parametrize('level', ['wrench', 'attitude', 'rates'])
@pytest.mark.parametrize('lockstep', [False, True])
def test_launch_file_and_launcher_start_the_same_graph(launch_file, level, lockstep):
    nodes = _run(launch_file, scenario='helix', controller='pid', level=level,
                 lockstep=str(lockstep).lower(), namespace='uav1', duration_s='30.0')
    cfg = launcher.RunConfig(params_file=Path('/x.yaml'), namespace='/uav1', scenario='helix',
                             controller='pid', duration_s=30.0 - launcher.PLANT_DURATION_MARGIN_S,
                             lockstep=lockstep, metric_start_s=5.0, vehicle=None, level=level)
    expected = {spec.name: launcher.node_parameters(cfg, spec.name)
                for spec in cfg.graph().nodes()}
    started = {n.kwargs['name']: n.kwargs['parameters'][-1] for n in nodes}
    assert started == expected
    assert ('attitude_controller' in started) == (level != 'attitude')
    for n in nodes:
        assert n.kwargs['executable'] == n.kwargs['name']
        assert n.kwargs['parameters'][0] == '/share/quad_fntsmc/config/quad_fntsmc.yaml'
        assert n.kwargs['namespace'] == 'uav1'
    for name, params in started.items():
        assert params['use_sim_time'] is False, name      # both agree; the plant owns /clock
        assert params['lockstep'] is lockstep
    assert started['trajectory']['kind'] == 'helix'
    assert started['plant']['level'] == level and started['plant']['backend'] == 'sim'
    assert started['plant']['publish_clock'] is lockstep
    if level != 'attitude':
        assert started['attitude_controller']['output'] == \
            ('rates' if level == 'rates' else 'wrench')


def test_every_node_is_a_setup_py_executable():
    text = (REPO / 'setup.py').read_text()
    for spec in NODES:
        assert f"'{spec.name} = quad_fntsmc.nodes.{spec.module}:main'" in text


def test_graph_refuses_an_unknown_level():
    with pytest.raises(ConfigError, match="level: 'torque' is not one of"):
        Graph(level='torque')


def test_mavlink_plant_parameters_have_no_simulator_settings():
    params = Graph(backend='mavlink', level='attitude',
                   plant={'mavlink.url': 'udpin:127.0.0.1:14551'}).parameters('plant')
    assert params['backend'] == 'mavlink' and params['mavlink.url'] == 'udpin:127.0.0.1:14551'
    for sim_only in ('publish_clock', 'lockstep_wait_subscribers', 'duration_s'):
        assert sim_only not in params


def test_over_an_autopilot_the_loops_run_on_its_stream():
    """backend mavlink: loops on each odometry at the stream rate; the trajectory waits for
    ~/start and is flown from where the vehicle hovers."""
    graph = Graph(backend='mavlink', level='rates', scenario='circle', stream_rate_hz=50.0)
    traj = graph.parameters('trajectory')
    assert traj['start_on_request'] is True and traj['anchor'] == 'odom'
    assert traj['rate_hz'] == 50.0 and traj['kind'] == 'circle'
    for node in ('position_controller', 'attitude_controller'):
        params = graph.parameters(node)
        assert params['trigger'] == 'odom' and params['rate_hz'] == 50.0
    assert graph.parameters('plant')['mavlink.stream_rate_hz'] == 50.0
    assert 'start_on_request' not in Graph(scenario='circle').parameters('trajectory')
    # over an autopilot the position loop predicts over its dead time, whatever the controller
    assert graph.parameters('position_controller')['predict_lag_s'] == 0.02
    assert Graph(backend='mavlink', level='attitude',
                 controller='pid').parameters('position_controller')['predict_lag_s'] == 0.02
    assert 'predict_lag_s' not in graph.parameters('attitude_controller')
    assert 'predict_lag_s' not in Graph(scenario='circle').parameters('position_controller')
    # a user's own setting wins
    mine = Graph(backend='mavlink', level='attitude', controllers={'predict_lag_s': 0.1})
    assert mine.parameters('position_controller')['predict_lag_s'] == 0.1
