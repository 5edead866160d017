"""The algorithm core imports no ROS, no message types and no MAVLink (AST scan)."""

import ast
from pathlib import Path

FORBIDDEN = ('rclpy', 'std_msgs', 'geometry_msgs', 'nav_msgs', 'sensor_msgs', 'trajectory_msgs',
             'diagnostic_msgs', 'builtin_interfaces', 'rosgraph_msgs', 'rcl_interfaces',
             'pymavlink', 'launch', 'launch_ros', 'rosbags')
CORE = Path(__file__).resolve().parents[1] / 'quad_fntsmc' / 'core'


def _imports(path):
    tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_core_is_pure():
    files = sorted(CORE.glob('*.py'))
    assert len(files) >= 10
    bad = [(f.name, m) for f in files for m in _imports(f) if m.split('.')[0] in FORBIDDEN]
    assert bad == []


def test_the_scan_sees_a_forbidden_import(tmp_path):
    probe = tmp_path / 'probe.py'
    probe.write_text('import numpy\nfrom rclpy.node import Node\n')
    assert 'rclpy.node' in list(_imports(probe))
