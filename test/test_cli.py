"""The `quad-fntsmc sim` command: JSON contract, plot, errors."""

import json
import subprocess
import sys

from quad_fntsmc.core.sim import METRIC_KEYS


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'quad_fntsmc.cli', *args], capture_output=True,
                          text=True, timeout=300)


def test_sim_json_has_every_key_and_meets_the_target(tmp_path):
    png = tmp_path / 'hd.png'
    res = _cli('sim', '--scenario', 'helix_disturbed', '--controller', 'fntsmc_rbfnn', '--json',
               '--plot', str(png))
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in (*METRIC_KEYS, 'scenario', 'controller', 'sim_time_s', 'wall_time_s'):
        assert key in out
    assert out['scenario'] == 'helix_disturbed'
    assert out['rmse_position_m'] <= 0.010
    assert out['sim_time_s'] == 30.0
    assert png.stat().st_size > 20000


def test_sim_list_names_every_scenario():
    res = _cli('sim', '--list')
    assert res.returncode == 0
    for name in ('hover', 'step', 'circle', 'helix', 'figure8', 'waypoints', 'helix_disturbed',
                 'helix_noise', 'figure8_wind'):
        assert name in res.stdout


def test_bad_names_fail_with_a_reason():
    res = _cli('sim', '--scenario', 'nope')
    assert res.returncode == 2
    assert "unknown scenario 'nope'" in res.stderr
    res = _cli('sim', '--controller', 'lqr')
    assert res.returncode == 2
    assert "unknown controller 'lqr'" in res.stderr
