"""Disturbance models: exact values, turbulence statistics, determinism, validation."""

import math

import numpy as np
import pytest

from quad_fntsmc.core import disturbance as DI
from quad_fntsmc.core.disturbance import DIST_SIZE, Disturbance, eval_disturbance
from quad_fntsmc.errors import ConfigError


def ev(dist, t, pos=(0.0, 0.0, 0.0)):
    a = np.empty(3)
    al = np.empty(3)
    w = np.empty(3)
    eval_disturbance(dist, float(t), np.asarray(pos, dtype=np.float64), a, al, w)
    return a, al, w


def wind_series(dist, ts, pos=(0.0, 0.0, 0.0)):
    return np.array([ev(dist, t, pos)[2] for t in ts])


def test_default_is_no_disturbance():
    d = Disturbance().as_array()
    assert d.shape == (DIST_SIZE,) and d.dtype == np.float64
    np.testing.assert_array_equal(d, 0.0)
    np.testing.assert_array_equal(DI.NO_DISTURBANCE.as_array(), 0.0)
    for t in (0.0, 5.0, 1e4):
        for out in ev(d, t, (1.0, 2.0, 3.0)):
            np.testing.assert_array_equal(out, 0.0)


def test_constant_parts_and_t_start():
    d = Disturbance(t_start=2.0, accel_const=(0.1, -0.2, 0.3),
                    alpha_const=(1.0, 2.0, -3.0)).as_array()
    a, al, _ = ev(d, 1.999)
    np.testing.assert_array_equal(a, 0.0)
    np.testing.assert_array_equal(al, 0.0)
    for t in (2.0, 7.5):
        a, al, _ = ev(d, t)
        np.testing.assert_array_equal(a, [0.1, -0.2, 0.3])
        np.testing.assert_array_equal(al, [1.0, 2.0, -3.0])


def test_section_6_2_set_is_expressed_exactly():
    d = Disturbance.section_6_2(t_start=10.0).as_array()
    a, al, w = ev(d, 9.99)
    np.testing.assert_array_equal(a, 0.0)
    np.testing.assert_array_equal(al, 0.0)
    for t in (10.0, 12.345, 29.9):
        a, al, w = ev(d, t)
        np.testing.assert_allclose(a, [0.8 * math.sin(0.8 * t), 0.8 * math.cos(0.8 * t),
                                       0.5 * math.sin(t)], rtol=0, atol=1e-14)
        np.testing.assert_allclose(al, [3 * math.sin(2 * t), 3 * math.cos(2 * t), math.sin(t)],
                                   rtol=0, atol=1e-14)
        np.testing.assert_array_equal(w, 0.0)


def test_sinusoid_uses_absolute_time_and_adds_to_constant():
    d = Disturbance(t_start=1.0, accel_const=(0.2, 0, 0), accel_amp=(0.5, 0, 0),
                    accel_freq=(3.0, 0, 0), accel_phase=(0.25, 0, 0)).as_array()
    a, _, _ = ev(d, 1.7)
    assert a[0] == pytest.approx(0.2 + 0.5 * math.sin(3.0 * 1.7 + 0.25), abs=1e-15)


def test_wind_is_not_gated_by_t_start():
    d = Disturbance(t_start=100.0, wind_mean=(4.0, -1.0, 0.5)).as_array()
    _, _, w = ev(d, 0.0, (10.0, 3.0, -2.0))
    np.testing.assert_array_equal(w, [4.0, -1.0, 0.5])


def test_one_minus_cosine_gust_shape():
    d = Disturbance(wind_mean=(1.0, 0.0, 0.0),
                    gust_events=[(5.0, 2.0, (3.0, -2.0, 1.0))]).as_array()
    peak = np.array([3.0, -2.0, 1.0])
    np.testing.assert_allclose(ev(d, 4.99)[2], [1.0, 0, 0], atol=0)
    np.testing.assert_allclose(ev(d, 5.0)[2], [1.0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(ev(d, 5.5)[2], [1.0, 0, 0] + 0.5 * peak, atol=1e-14)
    np.testing.assert_allclose(ev(d, 6.0)[2], [1.0, 0, 0] + peak, atol=1e-14)
    np.testing.assert_allclose(ev(d, 7.0)[2], [1.0, 0, 0], atol=1e-14)
    np.testing.assert_array_equal(ev(d, 7.01)[2], [1.0, 0, 0])


def test_two_gust_events_add():
    d = Disturbance(gust_events=[(1.0, 2.0, (1.0, 0, 0)), (1.5, 1.0, (2.0, 0, 0))]).as_array()
    # t = 2.0: event 1 at its peak (1.0), event 2 at its peak (2.0)
    assert ev(d, 2.0)[2][0] == pytest.approx(3.0, abs=1e-14)


def test_gust_amplitudes_carry_the_requested_variance():
    dis = Disturbance(gust_intensity=(1.0, 2.0, 0.5), gust_length=(5.0, 10.0, 3.0), seed=7)
    table = dis.gust_table()
    var = np.sum(table[:, :, 0] ** 2, axis=1) / 2
    np.testing.assert_allclose(var, [1.0, 4.0, 0.25], rtol=1e-12)
    # Dryden band [0.05/L, 20/L] [rad/m]
    for j, length in enumerate((5.0, 10.0, 3.0)):
        assert table[j, :, 1].min() >= 0.05 / length and table[j, :, 1].max() <= 20.0 / length
    np.testing.assert_allclose(np.linalg.norm(table[:, :, 3:6], axis=2), 1.0, rtol=1e-12)
    # amplitudes follow the Dryden PSD: a^2 / (2 dW) proportional to Phi(W) in every bin
    for j, length in enumerate((5.0, 10.0, 3.0)):
        edges = np.geomspace(0.05 / length, 20.0 / length, DI.GUST_K + 1)
        w = table[j, :, 1]
        assert np.all((w >= edges[:-1]) & (w <= edges[1:]))      # one frequency per bin
        lw2 = (length * w) ** 2
        if j < 2:   # longitudinal form
            phi = 2 * length / math.pi / (1 + lw2)
        else:       # transverse form
            phi = length / math.pi * (1 + 3 * lw2) / (1 + lw2) ** 2
        ratio = table[j, :, 0] ** 2 / (2 * np.diff(edges)) / phi
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)


def test_gust_rms_matches_intensity_over_a_long_window():
    sigma = 1.5
    dis = Disturbance(wind_mean=(5.0, 0.0, 0.0), gust_intensity=sigma, gust_length=5.0, seed=3)
    assert dis.effective_gust_speed() == 5.0
    d = dis.as_array()
    ts = np.arange(0.0, 4000.0, 0.05)
    w = wind_series(d, ts) - np.array([5.0, 0.0, 0.0])
    rms = np.sqrt(np.mean(w ** 2, axis=0))
    np.testing.assert_allclose(rms, sigma, rtol=0.2)
    assert np.all(np.abs(w.mean(axis=0)) < 0.2 * sigma)


def test_gusts_deterministic_per_seed_and_different_across_seeds():
    def arr(seed):
        return Disturbance(gust_intensity=1.0, gust_length=4.0, gust_speed=3.0,
                           seed=seed).as_array()
    np.testing.assert_array_equal(arr(11), arr(11))
    ts = np.linspace(0.0, 20.0, 201)
    s11 = wind_series(arr(11), ts)
    s12 = wind_series(arr(12), ts)
    assert np.sqrt(np.mean((s11 - s12) ** 2)) > 0.3


def test_gust_speed_scales_time():
    """A frozen field swept past a fixed point twice as fast: w(t; 2V) = w(2t; V)."""
    slow = Disturbance(gust_intensity=1.0, gust_length=4.0, gust_speed=2.0, seed=5).as_array()
    fast = Disturbance(gust_intensity=1.0, gust_length=4.0, gust_speed=4.0, seed=5).as_array()
    for t in (0.3, 1.7, 12.0):
        np.testing.assert_allclose(ev(fast, t)[2], ev(slow, 2 * t)[2], rtol=1e-12, atol=1e-12)


def test_gusts_depend_on_position():
    d = Disturbance(gust_intensity=1.0, gust_length=4.0, gust_speed=3.0, seed=1).as_array()
    w0 = ev(d, 1.0, (0.0, 0.0, 0.0))[2]
    w1 = ev(d, 1.0, (2.0, 0.0, 0.0))[2]
    assert np.linalg.norm(w1 - w0) > 0.05
    # the force/torque parts are untouched by turbulence
    a, al, _ = ev(d, 1.0)
    np.testing.assert_array_equal(a, 0.0)
    np.testing.assert_array_equal(al, 0.0)


def test_default_gust_speed():
    assert Disturbance(gust_intensity=1.0).effective_gust_speed() == 1.0
    assert Disturbance(gust_intensity=1.0, wind_mean=(3.0, 4.0, 0.0)).effective_gust_speed() == 5.0
    assert Disturbance(gust_intensity=1.0, gust_speed=7.0).as_array()[DI.D_GUST_SPEED] == 7.0
    assert Disturbance(gust_speed=7.0).as_array()[DI.D_GUST_SPEED] == 0.0   # no turbulence


def test_mapping_round_trip_and_batch_shape():
    dis = Disturbance.section_6_2(wind_mean=(1.0, 2.0, 0.0), gust_intensity=0.5,
                                  gust_events=[(3.0, 1.0, (1.0, 0.0, 0.0))], seed=4)
    again = Disturbance.from_mapping(dis.to_mapping())
    assert again == dis
    np.testing.assert_array_equal(again.as_array(), dis.as_array())
    batch = np.stack([Disturbance(seed=s, gust_intensity=1.0).as_array() for s in range(3)])
    assert batch.shape == (3, DIST_SIZE)


@pytest.mark.parametrize('kwargs, field', [
    ({'gust_intensity': float('nan')}, 'gust_intensity'),
    ({'gust_intensity': -0.1}, 'gust_intensity'),
    ({'gust_length': 0.0}, 'gust_length'),
    ({'accel_freq': (1.0, -1.0, 0.0)}, 'accel_freq'),
    ({'alpha_amp': (1.0, float('inf'), 0.0)}, 'alpha_amp'),
    ({'wind_mean': (1.0, 2.0)}, 'wind_mean'),
    ({'wind_mean': 'abc'}, 'wind_mean'),
    ({'t_start': -1.0}, 't_start'),
    ({'gust_speed': 0.0}, 'gust_speed'),
    ({'seed': -1}, 'seed'),
    ({'seed': 1.5}, 'seed'),
    ({'gust_events': [(1.0, 0.0, (1, 0, 0))]}, 'gust_events[0].duration'),
    ({'gust_events': [(1.0, 1.0, (1, float('nan'), 0))]}, 'gust_events[0].peak'),
    ({'gust_events': [(1.0, 1.0)]}, 'gust_events[0]'),
    ({'gust_events': [(1.0, 1.0, (1, 0, 0))] * 9}, 'gust_events'),
])
def test_validation_names_the_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        Disturbance(**kwargs)
    assert f'Disturbance.{field}' in str(err.value)


def test_validation_message_gives_range():
    with pytest.raises(ConfigError, match=r'gust_intensity: -0\.1 is outside \[0, 50\]'):
        Disturbance(gust_intensity=-0.1)


def test_unknown_mapping_key():
    with pytest.raises(ConfigError, match='gust_intensty'):
        Disturbance.from_mapping({'gust_intensty': 1.0})
