"""The vehicle-range Monte Carlo (evaluation/vehicle_range.py): samples over 25 g - 5 kg, and the
default gains, scheduled, fly every one of them."""

import math

import numpy as np
import pytest

from quad_fntsmc.core.controllers import make_controller
from quad_fntsmc.evaluation import vehicle_range as vr


def test_samples_cover_the_range_and_reproduce():
    samples = vr.sample_range(200, seed=3)
    mass = np.array([s.nominal.mass for s in samples])
    tau = np.array([s.nominal.tau_up for s in samples])
    twr = np.array([s.nominal.thrust_to_weight for s in samples])
    assert vr.MASS_KG[0] <= mass.min() < 0.04 and 3.5 < mass.max() <= vr.MASS_KG[1]
    assert vr.TAU_S[0] <= tau.min() < 0.015 and 0.09 < tau.max() <= vr.TAU_S[1]
    assert twr.min() >= vr.TWR[0] - 1e-9 and twr.max() <= vr.TWR[1] + 1e-9
    assert {s.rate_hz for s in samples} == set(vr.RATES_HZ)
    assert {s.mass_class for s in samples} == {name for name, _, _ in vr.CLASSES}
    mismatched = [s for s in samples if s.index % 2]
    assert all(s.true.mass == pytest.approx(s.nominal.mass * s.mismatch) for s in mismatched)
    assert all(s.true is s.nominal for s in samples if not s.index % 2)
    # sample i does not depend on how many are drawn
    again = vr.sample_range(20, seed=3)
    assert [s.nominal for s in again] == [s.nominal for s in samples[:20]]


def test_scaled_vehicle_micro_end_matches_a_crazyflie():
    v = vr.scaled_vehicle(0.03, 0.072, 1.95)
    assert v.thrust_to_weight == pytest.approx(1.95)
    assert 0.05 < v.arm_length < 0.08              # Crazyflie 0.043 m (a shorter arm than scale)
    assert 2000 < v.omega_max < 2400               # Crazyflie 2500 rad/s
    assert max(v.drag_force) / v.mass < 1.0        # its own drag, not the reference's


def test_default_gains_fly_every_sampled_vehicle():
    """24 vehicles, half mismatched by up to 30 %: fntsmc_rbfnn flies every one, with the same
    default gains, scheduled (the report flies 300: docs/results.md). The pid baseline, with
    the same scheduling, tracks most of them within a few cm; it loses vehicle 11 (4.6 kg,
    84 ms rotors, 28 % lighter than its model), which the report counts."""
    samples = vr.sample_range(24, seed=vr_seed())
    rows = vr.fly(samples, ('fntsmc_rbfnn', 'pid'))
    summary = vr.summarise(rows)
    s = summary[('all', 'fntsmc_rbfnn')]
    assert s['runs'] == 24 and s['diverged'] == 0, s
    assert s['max_cm'] < 5.0, s
    assert summary[('all', 'pid')]['median_cm'] < 3.0, summary[('all', 'pid')]
    assert s['median_cm'] < summary[('all', 'pid')]['median_cm']
    # the slow-rotor vehicles were scheduled (the test is not only of easy ones)
    slow = [s for s in samples if s.nominal.tau_up > 0.06]
    assert slow
    for s in slow:
        c = make_controller('fntsmc_rbfnn', s.nominal, rate_hz=s.rate_hz)
        assert c.attitude.schedule['ratio'] < 0.7
    assert math.isfinite(summary[('all', 'fntsmc_rbfnn')]['median_cm'])


def vr_seed():
    """The report's seed, so the test flies the report's first vehicles."""
    from quad_fntsmc.evaluation.report import RANGE_SEED
    return RANGE_SEED
