"""The accuracy–chattering front: gain families, the equal-error interpolation, the sweep, the
statement and the section."""

import math

import numpy as np
import pytest

from quad_fntsmc.core import sim
from quad_fntsmc.core.controllers import load_default_gains, validate_controller_gains
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.errors import ConfigError
from quad_fntsmc.evaluation import front as fr


def _same(a, b):
    if isinstance(a, dict):
        return set(a) == set(b) and all(_same(a[k], b[k]) for k in a)
    return np.array_equal(np.asarray(a, float), np.asarray(b, float))


@pytest.mark.parametrize('controller', fr.CONTROLLERS)
def test_family_validates_is_monotone_and_passes_through_the_defaults(controller):
    grid = fr.knob_grid(controller)
    assert grid[0] == pytest.approx(fr.LAMBDA_MIN)
    assert np.all(np.diff(grid) > 0) and 1.0 in grid
    assert grid[-1] == pytest.approx(fr.lambda_max(controller))
    assert _same(validate_controller_gains(controller, fr.family_gains(controller, 1.0)),
                 validate_controller_gains(controller))
    full = [fr.validated_family(controller, lam) for lam in grid]      # raises if outside
    for half, group, names in fr.SCALED[controller]:
        base = load_default_gains(controller)[half][group]
        for name in names:
            vals = np.array([np.atleast_1d(g[half][group][name]).max() for g in full])
            if np.atleast_1d(base[name]).max() > 0:
                assert np.all(np.diff(vals) > 0), (half, group, name)
            else:
                assert np.all(vals == 0), (half, group, name)
    if controller.startswith('fntsmc'):
        for half, slope in fr.KS_SLOPE.items():
            ks = np.array([g[half]['fntsmc']['k_s'][0] for g in full])
            assert np.all(ks[grid <= 1.0] == 0.0)
            assert np.all(np.diff(ks[grid >= 1.0]) > 0)
            assert ks[-1] == pytest.approx(slope * (grid[-1] - 1.0))


def test_knob_range_is_the_validated_range():
    """pid's ki_xy (20, at most 50) and se3's kx (30, at most 200) cap their knobs; one step
    further is rejected by the gain validation."""
    assert fr.lambda_max('pid') == pytest.approx(2.5)
    assert fr.lambda_max('se3') == pytest.approx(200.0 / 30.0)
    assert fr.lambda_max('fntsmc') == fr.LAMBDA_MAX
    for c in ('pid', 'se3'):
        with pytest.raises(ConfigError):
            fr.validated_family(c, fr.lambda_max(c) * 1.01)
    with pytest.raises(ConfigError):
        fr.family_gains('pid', 0.0)


def test_chattering_at_known_curves():
    knob = np.array([1.0, 4.0, 16.0])
    rmse = 1.0 / knob
    tv = knob.copy()
    # crossing inside the first segment: log-RMSE half-way -> u = 0.5, knob 2, tv (1 + 4) / 2
    r = fr.chattering_at(knob, rmse, tv, 0.5)
    assert r['reached'] and r['tv'] == pytest.approx(2.5) and r['knob'] == pytest.approx(2.0)
    # a point exactly at the target is a candidate
    r = fr.chattering_at(knob, rmse, tv, 0.25)
    assert r['reached'] and r['tv'] == pytest.approx(4.0)
    # cannot reach: best RMSE and its knob reported, TV NaN
    r = fr.chattering_at(knob, rmse, tv, 0.01)
    assert not r['reached'] and math.isnan(r['tv'])
    assert r['best_rmse'] == pytest.approx(1 / 16) and r['best_knob'] == 16.0
    # an unstable middle point breaks the curve: no crossing across it, the far point counts
    r = fr.chattering_at(knob, rmse, tv, 0.5, stable=[True, False, True])
    assert r['reached'] and r['tv'] == pytest.approx(16.0) and r['knob'] == 16.0
    r = fr.chattering_at(knob, rmse, tv, 0.5, stable=[True, False, False])
    assert not r['reached'] and r['best_rmse'] == 1.0
    # U-shaped RMSE with TV falling: the least-TV candidate wins, not the first crossing
    r = fr.chattering_at([1.0, 2.0, 4.0], [1.0, 0.1, 1.0], [5.0, 3.0, 1.0], 0.1 ** 0.5)
    assert r['reached'] and r['tv'] == pytest.approx(2.0) and r['knob'] == pytest.approx(
        2.0 ** 1.5)


def test_seeds_only_where_the_scenario_is_random():
    assert fr.scenario_seeds(get_scenario('helix_disturbed'), 5) == [0]
    assert fr.scenario_seeds(get_scenario('helix_noise'), 3) == [1, 2, 3]
    with pytest.raises(ConfigError):
        fr.sweep(scenarios=('helix_noise',), seeds=0)


def test_tv_rises_with_the_robustness_gain_under_noise():
    """helix_noise, 4 s: raising k2 (and k_s above 1) raises both TVs of the FNTSMC variants and
    lowers their RMSE; pid's ki, kd raise its torque TV."""
    curves, _ = fr.sweep(scenarios=('helix_noise',), seeds=2, duration=4.0,
                         knobs={c: [0.25, 1.0, 2.0] for c in fr.CONTROLLERS})
    for c in ('fntsmc_rbfnn', 'fntsmc'):
        cv = curves[('helix_noise', c)]
        assert np.all(cv.stable) and cv.runs == 2
        assert np.all(np.diff(cv.thrust_tv) > 0) and np.all(np.diff(cv.torque_tv) > 0), c
        assert np.all(np.diff(cv.rmse) < 0), c
        assert cv.thrust_tv[-1] > 1.5 * cv.thrust_tv[0]
    pid = curves[('helix_noise', 'pid')]
    assert np.all(np.diff(pid.torque_tv) > 0) and np.all(np.diff(pid.rmse) < 0)


def test_sweep_default_point_is_the_default_run():
    """The lam = 1 point of a one-seed sweep equals sim.run with the default gains (1e-9)."""
    sc = get_scenario('helix_noise').with_(duration=3.0, metric_start=1.5)
    curves, _ = fr.sweep(scenarios=('helix_noise',), controllers=('se3',), seeds=1,
                         duration=3.0, knobs={'se3': [0.5, 1.0]})
    cv = curves[('helix_noise', 'se3')]
    m = sim.run(sc, 'se3', log=False, seed=sc.seed).metrics
    assert cv.default('rmse') == pytest.approx(m['rmse_position_m'], rel=1e-9)
    assert cv.default('torque_tv') == pytest.approx(m['torque_tv_nm_per_s'], rel=1e-9)
    assert cv.rmse[0] != pytest.approx(cv.rmse[1], rel=1e-3)


def _curves(pid_tv):
    """Synthetic fronts on one scenario: reference 10 mm at TV 100 by default; pid reaches
    10 mm at knob 2 with TV ``pid_tv``; fntsmc and se3 never get below 20 mm."""
    knob = np.array([0.5, 1.0, 2.0, 4.0])

    def cv(c, rmse, tv):
        tv = np.asarray(tv, float)
        return fr.Curve('s', c, knob, np.asarray(rmse) * 1e-3, tv, 2 * tv, np.zeros(4, int), 1)
    return {('s', 'fntsmc_rbfnn'): cv('fntsmc_rbfnn', [12, 10, 9, 8], [80, 100, 150, 200]),
            ('s', 'fntsmc'): cv('fntsmc', [90, 60, 40, 20], [50, 60, 90, 120]),
            ('s', 'pid'): cv('pid', [30, 20, 10, 5], [pid_tv / 2, pid_tv / 1.5, pid_tv, 400]),
            ('s', 'se3'): cv('se3', [80, 50, 30, 25], [40, 50, 70, 90])}


@pytest.mark.parametrize('pid_tv, verdict', [(150.0, 'least'), (60.0, 'beaten'),
                                             (98.0, 'least')])
def test_statement_follows_the_numbers(pid_tv, verdict):
    curves = _curves(pid_tv)
    eq = fr.equal_error(curves, scenarios=('s',))
    assert eq['s']['target'] == pytest.approx(0.010)
    assert eq['s']['pid']['thrust_tv']['tv'] == pytest.approx(pid_tv)
    assert not eq['s']['se3']['thrust_tv']['reached']
    text, verdicts = fr.statement(curves, eq, scenarios=('s',))
    assert verdicts == {'s': verdict}
    assert 'se3 cannot reach it (best 25 mm' in text
    assert 'fntsmc cannot reach it (best 20 mm' in text
    assert f'pid needs thrust TV {pid_tv:.3g} N/s (x{pid_tv / 100:.2f})' in text
    if verdict == 'least':
        assert 'supports the seed\'s claim on s' in text and 'does not' not in text
    else:
        assert 'does not support the seed\'s claim' in text
        assert 'pid (thrust TV x0.60, torque TV x0.60)' in text


def test_section_and_plot(tmp_path):
    curves = _curves(150.0)
    eq = fr.equal_error(curves, scenarios=('s',))
    png = tmp_path / 'results' / 'front.png'
    png.parent.mkdir()
    fr.plot(curves, eq, png, scenarios=('s',))
    assert png.stat().st_size > 10000
    fr.write_csv(curves, png.parent / 'front.csv')
    lines = (png.parent / 'front.csv').read_text().splitlines()
    assert len(lines) == 1 + 4 * 4 and lines[1].startswith('s,fntsmc_rbfnn,0.5,1,0,12,')
    md = '\n'.join(fr.section(curves, eq, 1.0, png, 'front.csv', scenarios=('s',)))
    assert md.startswith('## Accuracy–chattering front')
    assert 'lam = 1: the default gains' in md and '(results/front.png)' in md
    for c in fr.CONTROLLERS:
        assert f'| s | {c} |' in md and f'- {c}: {fr.KNOB_TEXT[c]}' in md
    assert '| s | pid | 20.00 | 100 | 200 | 4/4 | 2 | 150 | 300 |' in md
    assert '| s | se3 | 50.00 | 50 | 100 | 4/4 | cannot (best 25 mm) | - | - |' in md
