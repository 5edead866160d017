"""The quad_fntsmc node graph on a full ROS 2 install: ``ros2 launch quad_fntsmc sim.launch.py``.

Starts trajectory, position_controller, attitude_controller and plant (docs/interfaces.md) with
the package's ``config/quad_fntsmc.yaml`` and the launch arguments below, e.g.

    ros2 launch quad_fntsmc sim.launch.py scenario:=helix_disturbed controller:=fntsmc_rbfnn \
        lockstep:=true namespace:=uav1

Without ROS 2 launch (a pip/venv install) use ``quad-fntsmc launch`` instead: same nodes, same
parameters, plus supervision and the tracking figures.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'quad_fntsmc'
NODES = ('trajectory', 'position_controller', 'attitude_controller', 'plant')
"""Executables (setup.py console scripts); each node's default name is the executable's."""


def generate_launch_description():
    """Launch arguments, then the four nodes."""
    default_params = os.path.join(get_package_share_directory(PACKAGE), 'config',
                                  'quad_fntsmc.yaml')
    params_file = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    scenario = LaunchConfiguration('scenario')
    controller = LaunchConfiguration('controller')
    lockstep = LaunchConfiguration('lockstep')
    use_sim_time = LaunchConfiguration('use_sim_time')
    duration = LaunchConfiguration('duration_s')
    record = LaunchConfiguration('record')

    arguments = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='parameters of every node (YAML)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the graph, e.g. uav1'),
        DeclareLaunchArgument('scenario', default_value='',
                              description="named scenario (core.scenarios); '' = the params "
                                          'file values'),
        DeclareLaunchArgument('controller', default_value='fntsmc_rbfnn',
                              description='fntsmc_rbfnn | fntsmc | pid | se3'),
        DeclareLaunchArgument('lockstep', default_value='false',
                              description='step the graph in lockstep on /clock'),
        DeclareLaunchArgument('use_sim_time', default_value=lockstep,
                              description='nodes other than the plant follow /clock '
                                          '(default: = lockstep)'),
        DeclareLaunchArgument('duration_s', default_value='0.0',
                              description='plant stops after this sim time [s] (0 = never)'),
        DeclareLaunchArgument('record', default_value='false',
                              description='also run ros2 bag record (needs rosbag2)'),
    ]

    # strings stay strings ('' would otherwise be parsed as YAML null)
    scenario_value = ParameterValue(scenario, value_type=str)
    controller_value = ParameterValue(controller, value_type=str)
    common = {'lockstep': lockstep, 'use_sim_time': use_sim_time, 'scenario': scenario_value}
    per_node = {
        'trajectory': {},
        'position_controller': {'controller': controller_value},
        'attitude_controller': {'controller': controller_value},
        'plant': {'use_sim_time': False, 'publish_clock': lockstep, 'duration_s': duration},
    }
    with_scenario = PythonExpression(["'", scenario, "' != ''"])
    nodes = []
    for name in NODES:
        overrides = {**common, **per_node[name]}
        if name != 'trajectory':
            nodes.append(Node(package=PACKAGE, executable=name, name=name, namespace=namespace,
                              output='screen', emulate_tty=True,
                              parameters=[params_file, overrides]))
            continue
        # with a scenario the trajectory comes from it (kind 'scenario'), else from the file
        nodes.append(Node(package=PACKAGE, executable=name, name=name, namespace=namespace,
                          output='screen', emulate_tty=True,
                          parameters=[params_file, {**overrides, 'kind': 'scenario'}],
                          condition=IfCondition(with_scenario)))
        nodes.append(Node(package=PACKAGE, executable=name, name=name, namespace=namespace,
                          output='screen', emulate_tty=True,
                          parameters=[params_file, overrides],
                          condition=UnlessCondition(with_scenario)))
    recorder = ExecuteProcess(cmd=['ros2', 'bag', 'record', '--all', '--use-sim-time'],
                              output='screen', condition=IfCondition(record))
    return LaunchDescription(arguments + nodes + [recorder])
