"""Monte Carlo sampling, batched flights and the summary figures (issue 4, part 2)."""

import json
import math

import numpy as np
import pytest

from quad_fntsmc import cli
from quad_fntsmc.core import sim
from quad_fntsmc.core.scenarios import get_scenario
from quad_fntsmc.evaluation import montecarlo as mc

SHORT = get_scenario('figure8_wind').with_(duration=6.0, metric_start=2.0)


def test_sampling_is_reproducible_and_seed_dependent():
    a = mc.sample_runs(SHORT, 20, seed=5)
    b = mc.sample_runs(SHORT, 20, seed=5)
    c = mc.sample_runs(SHORT, 20, seed=6)
    for key in ('mass_factor', 'inertia_factor', 'wind_speed', 'wind_direction', 'dist_seed',
                'noise_seed'):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        assert not np.array_equal(getattr(a, key), getattr(c, key)), key
    assert [d.as_array().tolist() for d in a.disturbances] == \
        [d.as_array().tolist() for d in b.disturbances]
    # run i does not depend on how many runs are drawn
    d = mc.sample_runs(SHORT, 7, seed=5)
    np.testing.assert_array_equal(d.mass_factor, a.mass_factor[:7])
    np.testing.assert_array_equal(d.noise_seed, a.noise_seed[:7])


def test_sampled_uncertainties_stay_in_their_ranges():
    p, q, w = 0.15, 0.25, 4.0
    s = mc.sample_runs(SHORT, 400, seed=1, mass_error=p, inertia_error=q, wind=w)
    true = SHORT.vehicle
    masses = s.masses
    assert np.all(masses >= true.mass * (1 - p) - 1e-12)
    assert np.all(masses <= true.mass * (1 + p) + 1e-12)
    # the range is used (not a degenerate sampler): close to both ends with 400 draws
    assert masses.min() < true.mass * (1 - 0.9 * p) and masses.max() > true.mass * (1 + 0.9 * p)
    izz = np.array([v.inertia[2] for v in s.vehicles])
    assert np.all(np.abs(izz / true.inertia[2] - 1.0) <= q + 1e-12)
    wind = np.array([d.wind_mean for d in s.disturbances])
    assert np.all(np.hypot(wind[:, 0], wind[:, 1]) <= w + 1e-12)
    assert np.all(wind[:, 2] == 0.0)
    assert np.all(np.array(s.wind_speed) <= w)
    # the controller keeps the nominal model: only the plant is sampled
    assert s.scenario.controller_vehicle == SHORT.controller_vehicle
    assert len({d.seed for d in s.disturbances}) == 400


def test_paired_runs_share_samples_and_equal_single_runs():
    """Every controller flies the same sampled runs; row i == sim.run of run i (1e-9)."""
    res = mc.run_montecarlo(SHORT, ['fntsmc_rbfnn', 'pid'], 4, seed=3, chunk=3)
    s = res.samples
    for name in res.controllers:
        assert len(res.metrics[name]) == 4
        for i in range(4):
            single = sim.run(SHORT.with_(vehicle=s.vehicles[i], disturbance=s.disturbances[i]),
                             name, log=False, seed=int(s.noise_seed[i])).metrics
            for key in sim.METRIC_KEYS:
                assert res.metrics[name][i][key] == pytest.approx(single[key], rel=1e-9,
                                                                  abs=1e-12), (name, i, key)
    # same samples -> the runs differ between controllers only through the controller
    again = mc.run_montecarlo(SHORT, ['pid'], 4, seed=3)
    assert [m['rmse_position_m'] for m in again.metrics['pid']] == \
        [m['rmse_position_m'] for m in res.metrics['pid']]


def test_failure_rate_counts_diverged_runs():
    s = mc.sample_runs(SHORT, 5, seed=2)
    weak = s.vehicles[1]
    weak = type(weak).from_mapping({**weak.to_mapping(), 'k_f': weak.k_f * 0.3})
    assert weak.thrust_to_weight < 1.0
    vehicles = list(s.vehicles)
    vehicles[1] = weak
    metrics, _ = mc.fly_batch(SHORT, 'fntsmc_rbfnn', vehicles, s.disturbances,
                              list(s.noise_seed))
    assert metrics[1]['diverged'] and metrics[1]['sim_time_s'] < SHORT.duration
    assert not any(m['diverged'] for i, m in enumerate(metrics) if i != 1)
    summ = mc.summarise(metrics)
    assert summ['diverged'] == 1 and summ['failures'] >= 1
    assert summ['divergence_rate'] == pytest.approx(0.2)
    # RMSE statistics exclude the diverged run
    ok = [m['rmse_position_m'] for i, m in enumerate(metrics) if i != 1]
    assert summ['rmse_max_m'] == pytest.approx(max(ok))


def test_summary_threshold_and_statistics():
    base = {'rmse_attitude_rad': 0.0, 'thrust_tv_n_per_s': 1.0, 'torque_tv_nm_per_s': 0.1,
            'saturated_fraction': 0.0, 'diverged': False}
    rmse = [0.01 * (i + 1) for i in range(19)] + [0.9]
    metrics = [dict(base, rmse_position_m=r) for r in rmse]
    metrics.append(dict(base, rmse_position_m=0.05, diverged=True))
    s = mc.summarise(metrics, fail_rmse=0.5)
    assert s['runs'] == 21 and s['diverged'] == 1
    assert s['failures'] == 2                       # the 0.9 m run and the diverged one
    assert s['failure_rate'] == pytest.approx(2 / 21)
    assert s['rmse_median_m'] == pytest.approx(np.median(rmse))
    assert s['rmse_p95_m'] == pytest.approx(np.percentile(rmse, 95))
    assert s['rmse_max_m'] == pytest.approx(0.9)


def test_retarget_keeps_the_scenario_mismatch():
    from quad_fntsmc.evaluation.tune import load_vehicle
    from quad_fntsmc.core.config import find_config_file
    small = load_vehicle(find_config_file('vehicle_0p5kg.yaml'))
    sc = mc.retarget(get_scenario('figure8_wind'), small)
    assert sc.controller_vehicle == small
    assert sc.vehicle.mass == pytest.approx(0.5 * 1.3)
    assert sc.vehicle.inertia[2] == pytest.approx(small.inertia[2] * 1.3)
    assert 3.0 <= small.thrust_to_weight <= 4.0


def test_cli_montecarlo_json_and_plot(tmp_path, capsys):
    png = tmp_path / 'mc.png'
    rc = cli.main(['montecarlo', '--scenario', 'hover', '--controller', 'se3,pid', '--runs', '3',
                   '--seed', '4', '--mass-error', '5', '--wind', '1', '--json', '--no-progress',
                   '--plot', str(png)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out['controllers']) == {'se3', 'pid'}
    assert out['sampling']['runs'] == 3 and out['sampling']['mass_error'] == pytest.approx(0.05)
    lo, hi = out['sampling']['true_mass_kg']
    assert 1.5 * 0.95 - 1e-9 <= lo <= hi <= 1.5 * 1.05 + 1e-9
    for s in out['controllers'].values():
        assert s['runs'] == 3 and s['diverged'] == 0
        assert math.isfinite(s['rmse_p95_m'])
    assert png.is_file() and png.stat().st_size > 10000
    rc = cli.main(['montecarlo', '--controller', 'nope', '--runs', '2', '--no-progress'])
    assert rc == 2
