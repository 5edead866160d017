"""Gain tuning: search space inside every gain's range, cost never worse than the start,
YAML that the nodes and the core load back (issue 4, part 4)."""

import math

import numpy as np
import pytest
import yaml

from quad_fntsmc.core.controllers import groups, make_controller, validate_controller_gains
from quad_fntsmc.core.config import find_config_file
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.evaluation import tune as tn


def _in_range(spec, value):
    for v in np.atleast_1d(value):
        if not math.isfinite(v) or v < spec.low or v > spec.high:
            return False
        if (spec.low_open and v == spec.low) or (spec.high_open and v == spec.high):
            return False
    return True


@pytest.fixture(scope='module')
def tiny():
    """A small problem (one short scenario, two sampled runs), 16 evaluations (2 generations)."""
    problem = tn.make_problem('fntsmc_rbfnn', ['step'], samples=2, seed=3, duration=5.0)
    start_cost, _ = problem.cost(None)
    result = tn.tune(problem, budget=16, seed=1)
    return problem, start_cost, result


def test_transform_maps_into_every_interval():
    rng = np.random.default_rng(0)
    for name in ('fntsmc_rbfnn', 'pid', 'se3'):
        params = tn.parameter_space(name)
        assert params
        for p in params:
            spec = next(s for s in groups(name, p.half)[p.group].specs if s.name == p.gain)
            zs = np.concatenate([[p.z_low, p.z_high, p.z0], rng.uniform(p.z_low, p.z_high, 50)])
            for z in zs:
                assert _in_range(spec, p.to_value(z)), (name, p.name, z)
            x0 = np.atleast_1d(validate_controller_gains(name)[p.half][p.group][p.gain])[0]
            assert p.to_value(p.z0) == pytest.approx(x0, rel=1e-9)
    alpha = next(p for p in tn.parameter_space('fntsmc_rbfnn') if p.gain == 'alpha')
    assert alpha.scale == 'logit' and 0.5 < alpha.to_value(-1e3) < alpha.to_value(1e3) < 1.0


def test_tuning_never_worse_than_start_and_within_budget(tiny):
    problem, start_cost, res = tiny
    assert 8 < res.evaluations <= 16        # DE ran at least one generation
    assert res.start_cost == start_cost            # the start gains are candidate 0, exactly
    assert res.best_cost <= start_cost
    assert res.best_cost == min(h[1] for h in res.history)


def test_every_evaluated_candidate_is_in_range(tiny):
    _, _, res = tiny
    assert len(res.history) == res.evaluations
    for gains, cost, _ in res.history:
        for half in ('position', 'attitude'):
            for gname, grp in groups('fntsmc_rbfnn', half).items():
                for spec in grp.specs:
                    assert _in_range(spec, gains[half][gname][spec.name]), (half, gname,
                                                                            spec.name)
        if cost < tn.INVALID_COST:
            validate_controller_gains('fntsmc_rbfnn', gains)   # flown ones pass every check


def test_invalid_candidates_cost_the_penalty_and_are_not_flown():
    problem = tn.make_problem('fntsmc_rbfnn', ['hover'], samples=1, duration=2.0)
    bad = {'attitude': {'fntsmc': {'k1': [1.0, 1.0, 1.0]}}}     # breaks the cascade ratio
    costs = problem.evaluate([bad, {'position': {'fntsmc': {'beta': [-1.0, 1.0, 1.0]}}}])
    assert costs == [tn.INVALID_COST, tn.INVALID_COST]


def test_yaml_loads_back_and_reproduces_the_cost(tiny, tmp_path):
    problem, _, res = tiny
    path = tmp_path / 'gains.yaml'
    veh = tn.load_vehicle(find_config_file('vehicle_0p5kg.yaml'))
    tn.write_tuned_yaml(path, 'fntsmc_rbfnn', res.best_gains, veh, header='scenarios: step')
    loaded = tn.load_tuned(path, 'fntsmc_rbfnn')
    for half in ('position', 'attitude'):
        for gname, vals in res.best_gains[half].items():
            for k, v in vals.items():
                np.testing.assert_array_equal(np.asarray(loaded[half][gname][k]), np.asarray(v))
    ctrl = make_controller('fntsmc_rbfnn', veh, gains=loaded)
    assert ctrl.position.gains['fntsmc']['beta'] == pytest.approx(
        res.best_gains['position']['fntsmc']['beta'])
    cost, _ = problem.cost(loaded)
    assert cost == res.best_cost
    name, _, vehicle = tn.load_tuned_file(path)
    assert name == 'fntsmc_rbfnn' and vehicle == veh
    with pytest.raises(ConfigError, match='not'):
        tn.load_tuned(path, 'pid')


def test_yaml_is_a_ros2_params_file_with_node_parameter_names(tmp_path):
    path = tmp_path / 'g.yaml'
    tn.write_tuned_yaml(path, 'fntsmc_rbfnn', None)
    data = yaml.safe_load(path.read_text())
    assert set(data) == {'/**/position_controller', '/**/attitude_controller'}
    for half, key in (('position', '/**/position_controller'),
                      ('attitude', '/**/attitude_controller')):
        params = data[key]['ros__parameters']
        assert params.pop('controller') == 'fntsmc_rbfnn'
        expected = {f'{g}.{s.name}': s for g, grp in groups('fntsmc_rbfnn', half).items()
                    for s in grp.specs}
        assert set(params) == set(expected)        # names as nodes/params.GainParameters
        for name, value in params.items():
            spec = expected[name]
            if spec.integer:
                assert type(value) is int
            elif spec.size > 1:
                assert isinstance(value, list) and all(type(v) is float for v in value)
            else:
                assert type(value) is float


def test_cli_tune_writes_a_loadable_file(tmp_path, capsys):
    from quad_fntsmc import cli
    out = tmp_path / 'tuned.yaml'
    rc = cli.main(['tune', '--controller', 'pid', '--scenarios', 'hover', '--budget', '6',
                   '--samples', '1', '--duration', '3', '--out', str(out), '--no-progress'])
    assert rc == 0
    text = capsys.readouterr().out
    assert 'wrote' in text and out.is_file()
    gains = tn.load_tuned(out, 'pid')
    make_controller('pid', gains=gains)
