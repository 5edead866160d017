"""colcon builds the package (ament_python) into the layout `ros2 run` expects; each node starts.

One module-scoped colcon build into ``tmp_path``; the source tree is never written to
(``--build-base``, ``--install-base`` and ``--log-base`` all point into the temporary directory).
The installed nodes are run from ``<install>/quad_fntsmc/lib/quad_fntsmc/<node>`` with the
install's ``site-packages`` first on ``PYTHONPATH`` under an isolated ROS domain
(``ROS_DOMAIN_ID`` picked from the pid and locked, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
"""

import ast
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = 'quad_fntsmc'
NODE_MODULES = {
    'trajectory': 'trajectory_node',
    'position_controller': 'position_controller_node',
    'attitude_controller': 'attitude_controller_node',
    'plant': 'plant_node',
    'composed': 'composed',     # the four above in one process
}
START_TIMEOUT_S = 60.0  # a cold numba cache compiles the kernels on the first start
ALIVE_S = 3.0
STOP_TIMEOUT_S = 15.0


def _venv_tool(name):
    """The tool next to this interpreter (the venv's), else the one on PATH."""
    candidate = Path(sys.executable).parent / name
    if candidate.exists():
        return str(candidate)
    return shutil.which(name)




def _clean_env():
    """The environment without anything that could point colcon or Python at another install."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(('COLCON_', 'AMENT_', 'PYTHONPATH', 'ROS_', 'RMW_'))}
    env['PYTHONNOUSERSITE'] = '1'
    env['PYTHONUNBUFFERED'] = '1'
    env['PATH'] = str(Path(sys.executable).parent) + os.pathsep + env.get('PATH', '')
    return env


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    """Build the package once with the venv's colcon; yield ``<install-base>/quad_fntsmc``."""
    colcon = _venv_tool('colcon')
    if colcon is None:
        pytest.skip('colcon not installed (pip install colcon-common-extensions)')
    base = tmp_path_factory.mktemp('colcon')
    env = _clean_env()
    env['COLCON_HOME'] = str(base / 'colcon_home')  # ignore the user's colcon defaults/mixins
    cmd = [colcon, '--log-base', str(base / 'log'), 'build',
           '--base-paths', str(REPO),
           '--build-base', str(base / 'build'),
           '--install-base', str(base / 'install'),
           '--packages-select', PACKAGE,
           '--event-handlers', 'console_direct-']
    proc = subprocess.run(cmd, cwd=base, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f'colcon build failed:\n{proc.stdout}\n{proc.stderr}'
    prefix = base / 'install' / PACKAGE
    assert prefix.is_dir(), f'no {prefix} after colcon build:\n{proc.stdout}'
    return prefix


def _site_packages(prefix):
    found = sorted(prefix.glob('lib/python3*/site-packages'))
    assert found, f'no lib/python3*/site-packages under {prefix}'
    return found[0]


@pytest.fixture(scope='module')
def node_env(install, ros_domain_id):
    """Environment that runs the installed package in an isolated ROS domain."""
    env = _clean_env()
    env['PYTHONPATH'] = str(_site_packages(install))
    env['AMENT_PREFIX_PATH'] = str(install)
    env['ROS_DOMAIN_ID'] = str(ros_domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    return env


def _setup_py_nodes():
    """``name -> module:function`` of the node console scripts in setup.py (parsed, not run)."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'NODES' for t in node.targets):
            specs = ast.literal_eval(node.value)
            return dict((part.strip() for part in s.split('=', 1)) for s in specs)
    msg = 'setup.py has no NODES list'
    raise AssertionError(msg)


def test_setup_py_declares_every_node():
    nodes = _setup_py_nodes()
    assert set(nodes) == set(NODE_MODULES)
    for name, module in NODE_MODULES.items():
        assert nodes[name] == f'{PACKAGE}.nodes.{module}:main'


@pytest.mark.parametrize('node', sorted(NODE_MODULES))
def test_node_executable_installed(install, node):
    exe = install / 'lib' / PACKAGE / node
    assert exe.is_file(), f'{exe} missing: setup.cfg must send scripts to $base/lib/{PACKAGE}'
    assert os.access(exe, os.X_OK), f'{exe} is not executable'


def test_ament_index_and_share_installed(install):
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    share = install / 'share' / PACKAGE
    assert (share / 'package.xml').is_file()
    installed = sorted(p.name for p in (share / 'config').glob('*.yaml'))
    in_source = sorted(p.name for p in (REPO / 'config').glob('*.yaml'))
    assert in_source, 'config/*.yaml missing from the source tree'
    assert installed == in_source
    assert (share / 'config' / 'quad_fntsmc.yaml').is_file()
    launch = sorted(p.name for p in (share / 'launch').glob('*.launch.py'))
    assert 'sim.launch.py' in launch


def test_python_package_installed_completely(install, node_env):
    """Every sub-package (core, nodes) is installed and imported from the install."""
    probe = ('import importlib, json, quad_fntsmc, quad_fntsmc.core, quad_fntsmc.nodes;'
             'print(json.dumps([quad_fntsmc.__file__, quad_fntsmc.core.__file__]))')
    proc = subprocess.run([sys.executable, '-c', probe], env=node_env, cwd=install,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    site = str(_site_packages(install))
    for path in json.loads(proc.stdout.strip().splitlines()[-1]):
        assert path is not None and path.startswith(site), f'{path} not imported from {site}'
    for node, module in NODE_MODULES.items():
        assert (_site_packages(install) / PACKAGE / 'nodes' / f'{module}.py').is_file(), node


def _graph_has_other_node(probe):
    """True once a node other than the probe is in the graph (the domain is ours alone)."""
    return any(n != probe.get_name() for n, _ns in probe.get_node_names_and_namespaces())


@pytest.fixture(scope='module')
def graph_probe(node_env):
    """An rclpy node in a private context on the test's domain, to see the started nodes."""
    rclpy = pytest.importorskip('rclpy')
    saved = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(node_env['ROS_DOMAIN_ID']))
    probe = rclpy.create_node('colcon_layout_probe', context=context)
    yield probe
    probe.destroy_node()
    rclpy.try_shutdown(context=context)
    if saved is None:
        os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
    else:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = saved


@pytest.mark.parametrize('node', sorted(NODE_MODULES))
def test_installed_node_starts_and_stops_on_sigint(install, node_env, graph_probe, node, tmp_path):
    module = REPO / PACKAGE / 'nodes' / f'{NODE_MODULES[node]}.py'
    if not module.exists():
        pytest.skip(f'{module.name} not written yet')
    exe = install / 'lib' / PACKAGE / node
    params = install / 'share' / PACKAGE / 'config' / 'quad_fntsmc.yaml'
    log = tmp_path / f'{node}.log'
    with open(log, 'w') as out:
        proc = subprocess.Popen([str(exe), '--ros-args', '--params-file', str(params)],
                                env=node_env, cwd=tmp_path, stdout=out, stderr=subprocess.STDOUT)
    try:
        # started = it shows up in the ROS graph (and then stays alive), or simply stays alive
        deadline = time.monotonic() + START_TIMEOUT_S
        seen_at = None
        while time.monotonic() < deadline:
            assert proc.poll() is None, (
                f'{node} exited with {proc.returncode}:\n{log.read_text()[-3000:]}')
            if seen_at is None and _graph_has_other_node(graph_probe):
                seen_at = time.monotonic()
            if seen_at is not None and time.monotonic() - seen_at >= ALIVE_S:
                break
            time.sleep(0.1)
        assert seen_at is not None, (
            f'{node} never appeared in the ROS graph within {START_TIMEOUT_S:.0f} s:\n'
            f'{log.read_text()[-3000:]}')
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            rc = None
        assert rc is not None, (f'{node} still running {STOP_TIMEOUT_S:g} s after SIGINT:\n'
                                f'{log.read_text()[-3000:]}')
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert rc in (0, -signal.SIGINT), f'{node} exited with {rc} on SIGINT:\n{text[-3000:]}'
    assert 'Traceback' not in text, f'{node} printed a traceback on SIGINT:\n{text[-3000:]}'
