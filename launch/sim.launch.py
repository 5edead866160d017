"""The quad_fntsmc node graph on a full ROS 2 install: ``ros2 launch quad_fntsmc sim.launch.py``.

Starts the nodes of :class:`quad_fntsmc.graph.Graph` (the same description ``quad-fntsmc
launch`` uses: which nodes run for the command level, and their per-run parameters) with the
package's ``config/quad_fntsmc.yaml`` and the launch arguments below, e.g.

    ros2 launch quad_fntsmc sim.launch.py scenario:=helix_disturbed controller:=fntsmc_rbfnn \
        lockstep:=true namespace:=uav1
    ros2 launch quad_fntsmc sim.launch.py backend:=mavlink level:=attitude \
        plant_params_file:=my_autopilot.yaml

Without ROS 2 launch (a pip/venv install) use ``quad-fntsmc launch`` instead: same nodes, same
parameters, plus supervision, the scripted MAVLink mission and the tracking figures.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from quad_fntsmc.graph import Graph

PACKAGE = 'quad_fntsmc'
ARGUMENTS = (
    ('params_file', None, 'parameters of every node (YAML)'),
    ('plant_params_file', '', 'a further params file, e.g. the MAVLink backend settings'),
    ('namespace', '', 'namespace of the graph, e.g. uav1'),
    ('scenario', '', "named scenario (core.scenarios); '' = the params file values"),
    ('controller', 'fntsmc_rbfnn', 'fntsmc_rbfnn | fntsmc | pid | se3'),
    ('lockstep', 'false', 'step the graph in lockstep on /clock (backend sim)'),
    ('backend', 'sim', 'sim | mavlink'),
    ('level', 'wrench', 'wrench | attitude | rates'),
    ('use_sim_time', 'false', 'rclpy sim-time clocks in the nodes other than the plant'),
    ('duration_s', '0.0', 'plant stops after this sim time [s] (0 = never)'),
    ('record', 'false', 'also run ros2 bag record (needs rosbag2)'),
    ('compose', 'false', 'run the nodes in one process on one executor (the composed '
     'executable): the same nodes, topics and parameters'),
)
"""(name, default (None: the package's params file), description) of every launch argument."""


def _true(text):
    return text.strip().lower() in ('1', 'true', 'yes', 'on')


def _nodes(context):
    """The Node actions of the graph, resolved from the launch arguments."""
    arg = {name: LaunchConfiguration(name).perform(context) for name, _d, _t in ARGUMENTS}
    graph = Graph(scenario=arg['scenario'] or None, controller=arg['controller'],
                  lockstep=_true(arg['lockstep']), backend=arg['backend'], level=arg['level'],
                  duration_s=float(arg['duration_s']), use_sim_time=_true(arg['use_sim_time']))
    files = [arg['params_file']]
    if _true(arg['compose']):
        return [_composed(graph, files + ([arg['plant_params_file']] if
                                          arg['plant_params_file'] else []), arg['namespace'])]
    actions = []
    for spec in graph.nodes():
        extra = [arg['plant_params_file']] if spec.name == 'plant' and \
            arg['plant_params_file'] else []
        actions.append(Node(package=PACKAGE, executable=spec.name, name=spec.name,
                            namespace=arg['namespace'], output='screen', emulate_tty=True,
                            parameters=files + extra + [graph.parameters(spec.name)]))
    return actions


def _composed(graph, files, namespace):
    """One ``composed`` process: each node's launch parameters in a params file of its own
    ``/**/<node>`` sections (a parameter dict of the action would reach every node of the
    process); no ``name``, which would rename every node of the process."""
    import tempfile

    import yaml
    overrides = {f'/**/{spec.name}': {'ros__parameters': graph.parameters(spec.name)}
                 for spec in graph.nodes()}
    with tempfile.NamedTemporaryFile('w', prefix='quad_fntsmc_composed_', suffix='.yaml',
                                     delete=False) as f:
        yaml.safe_dump(overrides, f, sort_keys=False)
    names = ','.join(spec.name for spec in graph.nodes())
    return Node(package=PACKAGE, executable='composed', namespace=namespace, output='screen',
                emulate_tty=True, arguments=['--nodes', names],
                parameters=files + [f.name])


def generate_launch_description():
    """Launch arguments, then the graph's nodes."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config',
                                  'quad_fntsmc.yaml')
    arguments = [DeclareLaunchArgument(name, default_value=default_params if d is None else d,
                                       description=text) for name, d, text in ARGUMENTS]
    recorder = ExecuteProcess(cmd=['ros2', 'bag', 'record', '--all', '--use-sim-time'],
                              output='screen', condition=IfCondition(LaunchConfiguration('record')))
    return LaunchDescription(arguments + [OpaqueFunction(function=_nodes), recorder])
