"""The report: sections, figures, README markers, and the finite-time picture's numbers."""

import numpy as np
import pytest

from quad_fntsmc.core.config import find_config_file
from quad_fntsmc.evaluation import front as fr
from quad_fntsmc.evaluation import report
from quad_fntsmc.evaluation import tune as tn


def test_finite_time_faster_than_linear_surface():
    """Same reaching law: the terminal surface reaches 1e-6 m well before the linear one, and
    the linear one decays at its exponential rate beta."""
    t, lin = report.double_integrator('linear', duration=10.0, dt=1e-3)
    _, ft = report.double_integrator('fntsmc', sigma=1e-4, duration=10.0, dt=1e-3)
    t_lin = t[np.argmax(lin < 1e-6)]
    t_ft = t[np.argmax(ft < 1e-6)]
    assert lin.min() < 1e-6 and ft.min() < 1e-6
    assert t_ft < 0.6 * t_lin
    sel = (t > 6.0) & (t < 8.0)
    slope = np.polyfit(t[sel], np.log(lin[sel]), 1)[0]
    assert slope == pytest.approx(-1.5, rel=0.05)


def test_report_writes_sections_figures_and_readme(tmp_path):
    tuned = tmp_path / 'tuned.yaml'
    veh = find_config_file('vehicle_0p5kg.yaml')
    tn.write_tuned_yaml(tuned, 'fntsmc_rbfnn', None, tn.load_vehicle(veh),
                        header='scenarios: hover')
    readme = tmp_path / 'README.md'
    readme.write_text('intro\n<!-- results:begin -->\nold\n<!-- results:end -->\noutro\n')
    out = tmp_path / 'docs' / 'results'
    md = report.generate(out, runs=3, seed=1, tuned_runs=2, tuned=tuned, vehicle=veh,
                         readme=readme, duration=4.0, progress=False, finite_dt=1e-3,
                         range_runs=4, front_seeds=2)
    assert md == tmp_path / 'docs' / 'results.md'
    text = md.read_text()
    for section in report.SECTIONS:
        assert section in text, section
    for png in ('mc_figure8_wind.png', 'vehicle_range.png', 'network_estimate.png',
                'finite_time.png', 'chattering.png', 'front.png', 'tuned_vs_default.png'):
        assert (out / png).stat().st_size > 10000, png
        assert f'(results/{png})' in text
    for c in ('fntsmc_rbfnn', 'fntsmc', 'pid', 'se3'):
        assert f'| {c} |' in text
        for s in ('helix_disturbed', 'helix_noise'):
            assert f'| {s} | {c} |' in text, (s, c)
    assert '--range-runs 4 --front-seeds 2`' in text
    assert 'Runs per point: helix_disturbed 1, helix_noise 2' in text
    assert (out / 'front.csv').read_text().count('\nhelix_noise,pid,') == len(
        fr.knob_grid('pid'))
    assert '[mixer.md](mixer.md)' in text and 'Issue 10, item 7. Where' not in text
    assert (report.REPO / 'docs' / report.MIXER_DOC).is_file()
    new = readme.read_text()
    assert new.startswith('intro\n<!-- results:begin -->\n') and new.endswith(
        '<!-- results:end -->\noutro\n')
    assert 'old' not in new and 'Monte Carlo' in new and 'Vehicle range' in new
    assert 'Accuracy–chattering front' in new and "seed's claim" in new
    assert '| all | fntsmc_rbfnn | 4 | 0 |' in text      # 4 vehicles, none diverged
