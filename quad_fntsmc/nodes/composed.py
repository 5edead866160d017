"""composed: several nodes of the graph in one process, on one executor.

``ros2 run quad_fntsmc composed [--nodes trajectory,position_controller,...] --ros-args ...``
constructs the named nodes (default: all four, in the graph's start order, ``graph.NODES``) from
their own classes, with the parameters the ROS arguments give (a params file's ``/**/<node>``
sections reach their node by name, as in separate processes), and spins them on one
executor: the same names, topics, services and parameters as the separate processes, so
``ros2 node list``, ``ros2 param`` and a recorder see the same graph. What changes is the cost
of a hand-over: a message between two nodes of this process goes through Fast DDS's
intra-process path and the same wait set, with no DDS thread and no process wake-up on the way
(``quad-fntsmc launch --compose``; figures in the README, Speed).
"""

import importlib
import sys

from quad_fntsmc.graph import NODES
from quad_fntsmc.nodes.common import run

CLASSES = {
    'trajectory': 'TrajectoryNode',
    'position_controller': 'PositionControllerNode',
    'attitude_controller': 'AttitudeControllerNode',
    'plant': 'PlantNode',
}
"""The node class of each node name in its module (``graph.NODES``)."""


def node_classes(names):
    """The node classes of ``names`` (a comma-separated string or a sequence), in the graph's
    start order; ValueError naming an unknown or repeated one."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(',') if n.strip()]
    names = list(names)
    known = [spec.name for spec in NODES]
    unknown = [n for n in names if n not in known]
    if unknown or not names or len(set(names)) != len(names):
        msg = (f'--nodes {",".join(names)!r}: give each of {", ".join(known)} at most once '
               f'(unknown: {", ".join(unknown) or "none"})')
        raise ValueError(msg)
    modules = {spec.name: spec.module for spec in NODES}
    return [getattr(importlib.import_module(f'quad_fntsmc.nodes.{modules[n]}'), CLASSES[n])
            for n in known if n in names]


def split_args(argv):
    """(node names, the rest of argv for rclpy) of ``[--nodes A,B] [--ros-args ...]``."""
    argv = list(argv)
    names = ','.join(spec.name for spec in NODES)
    ros = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    own, rest = argv[:ros], argv[ros:]
    i = 0
    while i < len(own):
        if own[i] == '--nodes' and i + 1 < len(own):
            names = own[i + 1]
            i += 2
        elif own[i].startswith('--nodes='):
            names = own[i].split('=', 1)[1]
            i += 1
        else:
            msg = f'composed: unknown argument {own[i]!r} (usage: [--nodes A,B,...] --ros-args ...)'
            raise ValueError(msg)
    return names, rest


def main(args=None):
    """Entry point ``ros2 run quad_fntsmc composed``."""
    argv = sys.argv[1:] if args is None else list(args)
    try:
        names, ros_args = split_args(argv)
        classes = node_classes(names)
    except ValueError as exc:
        print(f'[composed] {exc}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    raise SystemExit(run(classes, [sys.argv[0], *ros_args]))


if __name__ == '__main__':
    main()
