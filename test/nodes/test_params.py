"""Parameters: the params file matches the core defaults; bad values fail the node at start-up."""

import numpy as np
import pytest
import yaml

from conftest import CONFIG, write_params

from quad_fntsmc.core.controllers import (CONTROLLER_NAMES, load_default_gains,
                                          make_attitude_controller, make_position_controller)

SECTIONS = {'position': '/**/position_controller', 'attitude': '/**/attitude_controller'}


def _section(name):
    return yaml.safe_load(CONFIG.read_text())[name]['ros__parameters']


@pytest.mark.parametrize('half', sorted(SECTIONS))
def test_params_file_gains_equal_core_defaults(half):
    """Every gain of fntsmc_rbfnn is listed in config/quad_fntsmc.yaml with the default value."""
    params = _section(SECTIONS[half])
    assert params['gains_for'] == 'fntsmc_rbfnn'
    defaults = load_default_gains('fntsmc_rbfnn')[half]
    make = make_position_controller if half == 'position' else make_attitude_controller
    groups = make('fntsmc_rbfnn').groups
    listed = {k for k in params if k.split('.')[0] in groups}
    expected = {f'{g}.{s.name}' for g, grp in groups.items() for s in grp.specs}
    assert listed == expected
    for name in expected:
        group, gain = name.split('.')
        assert np.allclose(params[name], defaults[group][gain], rtol=0, atol=0), name


def test_params_file_sections_are_known_nodes():
    """The file has the common section and one per node, nothing else."""
    data = yaml.safe_load(CONFIG.read_text())
    assert set(data) == {'/**', '/**/trajectory', '/**/position_controller',
                         '/**/attitude_controller', '/**/plant'}


def test_every_controller_builds_from_its_defaults():
    """Each registered controller has default gains for both halves."""
    for name in CONTROLLER_NAMES:
        gains = load_default_gains(name)
        assert set(gains) == {'position', 'attitude'}


@pytest.mark.parametrize('module,section,entry,name', [
    ('position_controller_node', '/**/position_controller', 'fntsmc.alpha: [1.2, 0.7, 0.7]',
     'fntsmc.alpha'),
    ('attitude_controller_node', '/**/attitude_controller', 'limits.torque: [2.0, 1.0, 1.0]',
     'limits.torque'),
    ('position_controller_node', '/**/position_controller', 'limits.tilt_max: 3.0',
     'limits.tilt_max'),
    ('plant_node', '/**/plant', 'control_rate_hz: -5.0', 'control_rate_hz'),
    ('attitude_controller_node', '/**/attitude_controller', 'trigger: sometimes', 'trigger'),
    ('trajectory_node', '/**/trajectory', 'lockstep_lookahead_steps: -1',
     'lockstep_lookahead_steps'),
])
def test_bad_yaml_fails_node_with_parameter_name(launch, tmp_path, module, section, entry, name):
    """An out-of-range value in a params file: exit code != 0 and the name on stderr."""
    bad = write_params(tmp_path, f'{section}:\n  ros__parameters:\n    {entry}\n')
    proc = launch(module, '/badyaml', (CONFIG, bad))
    code = proc.wait(60.0)
    assert code != 0
    assert name in proc.output()


def test_unknown_backend_is_refused_clearly(launch):
    """An unknown backend: exit != 0 with the known ones named."""
    proc = launch('plant_node', '/mav', params={'backend': 'gazebo'})
    assert proc.wait(60.0) != 0
    assert "backend: 'gazebo' is not one of ['mavlink', 'sim']" in proc.output()


@pytest.mark.parametrize('params,reason', [
    ({'backend': 'mavlink', 'level': 'wrench'},
     "level: backend 'mavlink' does not accept 'wrench' commands (it has: attitude, rates)"),
    ({'backend': 'mavlink', 'level': 'attitude', 'lockstep': True},
     "lockstep: backend 'mavlink' streams in real time"),
    ({'level': 'torque'}, "level: 'torque' is not one of ['wrench', 'attitude', 'rates']"),
])
def test_plant_refuses_what_its_backend_cannot_do(rclpy_context, params, reason):
    """A level the backend does not have, or lockstep with an autopilot: refused at start-up
    with the reason, before anything connects."""
    from rclpy.parameter import Parameter

    from quad_fntsmc.errors import ConfigError
    from quad_fntsmc.nodes.plant_node import PlantNode
    with pytest.raises(ConfigError) as exc:
        PlantNode(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    assert reason in str(exc.value)
