"""Tests for quad_fntsmc.core.trajectory: contract, analytic derivatives, min-snap optimality."""

import json
import math

import numpy as np
import pytest
from scipy.linalg import null_space

from quad_fntsmc.core import layout as L
from quad_fntsmc.core import trajectory as tj
from quad_fntsmc.errors import ConfigError

WAYPOINTS = [[0.0, 0.0, 1.0], [1.0, 0.5, 1.5], [2.0, -0.5, 1.0], [1.0, -1.0, 2.0], [0.0, 0.0, 1.0]]

# (label, kind, params, times where the trajectory is smooth, local time, t0 not included)
CASES = [
    ('hover', 'hover', {'position': [1.0, 2.0, 3.0], 'yaw': 0.3}),
    ('step_ideal', 'step', {'p_from': [0, 0, 1], 'p_to': [1, -2, 3], 't_step': 1.0}),
    ('step_smooth', 'step', {'p_to': [1, -2, 3], 't_step': 1.0, 'smoothing': 2.0, 'yaw': -1}),
    ('circle_fixed', 'circle', {'radius': 2.0, 'omega': 0.8, 'phase': 0.3, 'yaw': 1.0}),
    ('circle_tangent', 'circle', {'radius': 1.5, 'omega': -1.2, 'yaw_mode': 'tangent'}),
    ('helix_default', 'helix', {}),
    ('helix_tangent', 'helix', {'omega': 1.0, 'climb_rate': -0.2, 'yaw_mode': 'tangent',
                                'yaw': 0.5}),
    ('figure8', 'figure8', {'amp_x': 1.5, 'amp_y': 0.7, 'omega': 0.9}),
    ('figure8_tangent', 'figure8', {'amp_x': 1.5, 'amp_y': 0.7, 'amp_z': 0.2, 'omega': 0.9,
                                    'yaw_mode': 'tangent'}),
    ('figure8_neuralfly', 'figure8', {'amp_x': 1.25, 'amp_y': 0.0, 'amp_z': 0.75, 'omega': 1.0}),
    ('circle_ramp', 'circle', {'radius': 1.5, 'omega': 1.3, 'ramp': 2.0, 'yaw': 0.2}),
    ('helix_ramp', 'helix', {'omega': 1.0, 'climb_rate': 0.3, 'ramp': 1.5}),
    ('figure8_ramp', 'figure8', {'amp_x': 1.5, 'amp_y': 0.7, 'amp_z': 0.2, 'omega': 0.9,
                                 'ramp': 3.0}),
    ('waypoints', 'waypoints', {'waypoints': WAYPOINTS, 'speed': 1.0,
                                'yaws': [0.0, 1.0, 3.0, -3.0, 0.0]}),
    ('waypoints_moving_start', 'waypoints', {'waypoints': WAYPOINTS, 'durations': [1, 2, 1.5, 3],
                                             'v0': [0.5, 0.2, 0.0], 'a0': [0.0, 1.0, -0.5],
                                             'j0': [0.1, 0, 0], 'yaw_rate0': 0.4}),
    ('transfer', 'min_jerk_transfer', {'goal': [2.0, 1.0, 1.5], 'goal_yaw': -3.0, 'p0': [0, 0, 1],
                                       'v0': [0.5, -0.3, 0.1], 'a0': [0.2, 0.4, -1.0],
                                       'yaw0': 3.0, 'yaw_rate0': 0.2, 'max_speed': 1.0}),
]
IDS = [c[0] for c in CASES]


def _make(case, t0=0.0):
    _, kind, params = case
    return tj.make_trajectory(kind, **params, t0=t0)


def _smooth_times(traj, t0):
    """Times inside the smooth part (no steps, start or end of motion closer than 1e-3 s)."""
    end = traj.duration if math.isfinite(traj.duration) else 12.0
    t = t0 + np.linspace(0.0, end + 1.0, 397)[1:] + 1.234e-3
    bad = np.abs(t - t0 - end) < 1e-3
    if traj.kind == 'step':
        ts = traj.to_mapping()['t_step']
        bad |= np.abs(t - t0 - ts) < 1e-3
    return t[~bad]


# ---------------------------------------------------------------- contract

@pytest.mark.parametrize('case', CASES, ids=IDS)
def test_contract_shapes_scalar_vs_vector(case):
    traj = _make(case, t0=0.7)
    t = np.linspace(-1.0, 15.0, 101)
    table = traj.sample(t)
    assert table.shape == (101, L.REF_SIZE) and table.dtype == np.float64
    assert np.all(np.isfinite(table))
    rows = np.array([traj.sample(float(ti)) for ti in t])
    assert rows.shape == table.shape
    np.testing.assert_allclose(rows, table, rtol=0, atol=1e-14)
    assert np.all((table[:, L.RYAW] >= -math.pi) & (table[:, L.RYAW] < math.pi))


@pytest.mark.parametrize('case', CASES, ids=IDS)
def test_mapping_round_trip_is_plain_data(case):
    traj = _make(case, t0=1.5)
    m = traj.to_mapping()
    assert json.loads(json.dumps(m)) == m
    again = tj.from_mapping(m)
    assert again.to_mapping() == m
    t = np.linspace(0.0, 20.0, 53)
    np.testing.assert_array_equal(again.sample(t), traj.sample(t))
    assert type(again).from_mapping(m).to_mapping() == m


@pytest.mark.parametrize('case', CASES, ids=IDS)
def test_hold_before_t0_and_after_end(case):
    t0 = 2.0
    traj = _make(case, t0=t0)
    first = traj.sample(t0)
    before = traj.sample(np.array([-5.0, 0.0, t0 - 1e-9]))
    for row in before:
        np.testing.assert_array_equal(row[L.RP], first[L.RP])
        assert row[L.RYAW] == first[L.RYAW]
        assert not np.any(row[L.RV.start:L.RS.stop]) and not np.any(row[L.RYAW_RATE:])
    if math.isfinite(traj.duration):
        late = traj.sample(traj.t_end + np.array([1e-9, 1.0, 100.0]))
        np.testing.assert_array_equal(late, np.broadcast_to(late[0], late.shape))
        assert not np.any(late[:, L.RV.start:L.RS.stop])


# ---------------------------------------------------------------- analytic derivatives

# Central differences with h = 1e-4 s: truncation h^2/6 |f'''| <= 1.7e-9 |f'''| and round-off
# ~ eps |f| / h ~ 1e-12 |f|. Over the test cases |f'''| (up to the 6th derivative of position)
# stays below ~100 in the channel's units, so 1e-6 (relative to the channel's magnitude, plus
# 1e-7 absolute) leaves a margin of >5x over the worst case while catching any wrong factor.
H = 1e-4


def _fd_pairs():
    d = [(L.RP, L.RV), (L.RV, L.RA), (L.RA, L.RJ), (L.RJ, L.RS)]
    return d + [(L.RYAW, L.RYAW_RATE), (L.RYAW_RATE, L.RYAW_ACC)]


@pytest.mark.parametrize('case', CASES, ids=IDS)
def test_finite_differences_match_analytic_derivatives(case):
    t0 = 0.4
    traj = _make(case, t0=t0)
    t = _smooth_times(traj, t0)
    plus, minus, mid = traj.sample(t + H), traj.sample(t - H), traj.sample(t)
    for f, df in _fd_pairs():
        diff = plus[:, f] - minus[:, f]
        if f == L.RYAW:
            diff = tj.wrap_angle(diff)
        fd = diff / (2 * H)
        scale = 1.0 + np.max(np.abs(mid[:, df]))
        np.testing.assert_allclose(fd, mid[:, df], rtol=0, atol=1e-6 * scale + 1e-7,
                                   err_msg=f'{case[0]}: channel {df}')


# ---------------------------------------------------------------- closed-form kinds

def test_helix_default_is_the_reference_helix():
    traj = tj.make_trajectory('helix')
    t = np.linspace(0.0, 30.0, 61)
    s = traj.sample(t)
    np.testing.assert_allclose(s[:, L.RP], np.c_[np.cos(0.5 * t), np.sin(0.5 * t), 1 + 0.1 * t],
                               atol=1e-14)
    np.testing.assert_allclose(s[:, L.RV], np.c_[-0.5 * np.sin(0.5 * t), 0.5 * np.cos(0.5 * t),
                                                 np.full_like(t, 0.1)], atol=1e-14)
    np.testing.assert_allclose(s[:, L.RS], np.c_[0.0625 * np.cos(0.5 * t),
                                                 0.0625 * np.sin(0.5 * t), 0 * t], atol=1e-14)
    assert not np.any(s[:, L.RYAW:])
    # vehicle at rest at the origin: 1 m error in x and z
    np.testing.assert_allclose(traj.sample(0.0)[L.RP] - np.zeros(3), [1.0, 0.0, 1.0], atol=1e-15)
    assert traj.duration == math.inf


def test_circle_tangent_yaw_follows_velocity():
    traj = tj.Circle(center=[1, 2, 3], radius=2.0, omega=0.5, phase=1.0, yaw_mode='tangent')
    t = np.linspace(0.0, 20.0, 41)
    s = traj.sample(t)
    th = 0.5 * t + 1.0
    expected = np.c_[1 + 2 * np.cos(th), 2 + 2 * np.sin(th), 3 + 0 * t]
    np.testing.assert_allclose(s[:, L.RP], expected, atol=1e-13)
    heading = np.arctan2(s[:, 4], s[:, 3])
    np.testing.assert_allclose(tj.wrap_angle(s[:, L.RYAW] - heading), 0.0, atol=1e-12)
    np.testing.assert_allclose(s[:, L.RYAW_RATE], 0.5, atol=1e-12)
    np.testing.assert_allclose(s[:, L.RYAW_ACC], 0.0, atol=1e-12)


@pytest.mark.parametrize('kind', ['circle', 'helix', 'figure8'])
def test_ramp_starts_at_rest_and_then_runs_the_path_half_a_ramp_late(kind):
    ramp = 2.0
    eased, plain = tj.make_trajectory(kind, ramp=ramp), tj.make_trajectory(kind)
    start = eased.sample(0.0)
    np.testing.assert_allclose(start[L.RV.start:L.RS.stop], 0.0, atol=1e-15)   # at rest
    np.testing.assert_allclose(start[L.RP], plain.sample(0.0)[L.RP], atol=1e-15)
    t = np.linspace(ramp, ramp + 20.0, 101)
    np.testing.assert_allclose(eased.sample(t), plain.sample(t - ramp / 2), atol=1e-12)
    speed = np.linalg.norm(eased.sample(np.linspace(0.0, ramp, 201))[:, L.RV], axis=1)
    assert speed[-1] == pytest.approx(np.linalg.norm(plain.sample(ramp / 2)[L.RV]), rel=1e-9)
    if kind != 'figure8':                             # constant path speed: it rises smoothly
        assert np.all(np.diff(speed) >= -1e-12)


def test_ramp_refuses_tangent_yaw():
    with pytest.raises(ConfigError, match='Circle.ramp'):
        tj.Circle(omega=1.0, yaw_mode='tangent', ramp=1.0)


def test_figure8_neuralfly_formula():
    traj = tj.Figure8(center=[0, 0, 1], amp_x=1.25, amp_y=0.0, amp_z=0.75, omega=1.0)
    t = np.linspace(0.0, 10.0, 21)
    s = traj.sample(t)
    expected = np.c_[1.25 * np.sin(t), 0 * t, 1 + 0.75 * np.sin(2 * t)]
    np.testing.assert_allclose(s[:, L.RP], expected, atol=1e-14)
    np.testing.assert_allclose(s[:, 8], -3.0 * np.sin(2 * t), atol=1e-13)  # z acceleration


def test_step_ideal_and_smoothed():
    ideal = tj.Step(p_from=[0, 0, 1], p_to=[2, 0, 1], t_step=1.0)
    s = ideal.sample([0.0, 0.999999, 1.0, 5.0])
    np.testing.assert_array_equal(s[:, 0], [0.0, 0.0, 2.0, 2.0])
    assert not np.any(s[:, L.RV.start:])
    smooth = tj.Step(p_from=[0, 0, 1], p_to=[2, 0, 1], t_step=1.0, smoothing=2.0)
    s = smooth.sample([1.0, 2.0, 3.0])
    np.testing.assert_allclose(s[:, 0], [0.0, 1.0, 2.0], atol=1e-14)
    np.testing.assert_allclose(s[[0, 2], 3:15], 0.0, atol=1e-12)  # vel..snap vanish at both ends
    assert smooth.duration == 3.0


# ---------------------------------------------------------------- minimum snap

def _seg_deriv(coeffs, durations, i, k, u):
    """d^k p_i / dt^k at normalised time u, from the segment coefficients (M, 8, 3)."""
    c = np.polynomial.polynomial.polyder(coeffs[i], k) if k else coeffs[i]
    return np.polynomial.polynomial.polyval(u, c) / durations[i] ** k


@pytest.fixture
def minsnap():
    return tj.Waypoints(waypoints=WAYPOINTS, durations=[1.0, 2.0, 1.5, 3.0], yaws=[0, 1, 2, 1, 0])


def test_minsnap_passes_through_waypoints(minsnap):
    s = minsnap.sample(minsnap.knots)
    np.testing.assert_allclose(s[:, L.RP], WAYPOINTS, rtol=0, atol=1e-9)
    np.testing.assert_allclose(s[:, L.RYAW], [0, 1, 2, 1, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(minsnap.knots, [0.0, 1.0, 3.0, 4.5, 7.5])


def test_minsnap_continuity_and_natural_optimality_conditions(minsnap):
    c, dur = minsnap.coeffs, np.diff(minsnap.knots)
    for i in range(len(dur) - 1):
        for k in range(7):
            left, right = _seg_deriv(c, dur, i, k, 1.0), _seg_deriv(c, dur, i + 1, k, 0.0)
            # 0..4 are constraints; 5 and 6 are the Euler-Lagrange conditions of the optimum
            tol = 1e-6 if k <= 4 else 1e-6 * (1 + np.max(np.abs(left)))
            np.testing.assert_allclose(left, right, rtol=0, atol=tol, err_msg=f'knot {i} k {k}')


def test_minsnap_rest_at_both_ends(minsnap):
    s = minsnap.sample([0.0, minsnap.duration])
    np.testing.assert_allclose(s[:, L.RV.start:L.RJ.stop], 0.0, atol=1e-10)
    np.testing.assert_allclose(s[:, L.RYAW_RATE:], 0.0, atol=1e-10)


def _cost(coeffs, dur):
    a, qc = tj._spline_system(dur, 4)
    x = coeffs.reshape(-1, 3)
    return np.einsum('id,ij,jd->', x, qc, x), a


def test_minsnap_is_optimal_against_feasible_perturbations(minsnap):
    dur = np.diff(minsnap.knots)
    c = minsnap.coeffs
    flat = c.reshape(-1, 3)
    cost, a = _cost(c, dur)
    basis = null_space(a)
    assert basis.shape[1] == 2 * (len(dur) - 1)  # two free derivatives (5, 6) per interior knot
    rng = np.random.default_rng(12345678)
    for _ in range(20):
        step = basis @ rng.normal(size=(basis.shape[1], 3)) * 1e-2
        perturbed = (flat + step).reshape(c.shape)
        np.testing.assert_allclose(a @ (flat + step), a @ flat, atol=1e-9)  # still feasible
        assert _cost(perturbed, dur)[0] > cost


def test_minsnap_cost_matches_numeric_integral(minsnap):
    dur = np.diff(minsnap.knots)
    cost, _ = _cost(minsnap.coeffs, dur)
    analytic = cost / np.mean(dur) ** 7  # _spline_system scales the cost by mean(T)^7
    t = np.linspace(0.0, minsnap.duration, 200001)
    snap = minsnap.sample(t)[:, L.RS]
    numeric = np.trapezoid(np.sum(snap ** 2, axis=1), t)
    np.testing.assert_allclose(numeric, analytic, rtol=1e-6)


def test_two_waypoints_give_the_single_segment_solution():
    p0, p1, T = np.array([0.0, 1.0, 1.0]), np.array([3.0, -1.0, 2.0]), 2.5
    traj = tj.Waypoints(waypoints=[p0, p1], durations=[T])
    t = np.linspace(0.0, T, 11)
    u = t / T
    s = 35 * u ** 4 - 84 * u ** 5 + 70 * u ** 6 - 20 * u ** 7
    np.testing.assert_allclose(traj.sample(t)[:, L.RP], p0 + np.outer(s, p1 - p0), atol=1e-12)


def test_time_allocation_from_speed():
    traj = tj.Waypoints(waypoints=[[0, 0, 0], [3, 4, 0], [3, 4, 0.1]], speed=2.0,
                        min_segment_time=0.5)
    np.testing.assert_allclose(np.diff(traj.knots), [2.5, 0.5])
    assert traj.to_mapping()['durations'] == [2.5, 0.5]


def test_waypoints_from_reference_state():
    ref = tj.Circle(radius=1.0, omega=0.7, yaw_mode='tangent').sample(2.0)
    traj = tj.Waypoints.from_reference(ref, [[2, 0, 1], [0, 2, 2]], yaws=[0.0, 1.0], speed=1.0,
                                       t0=10.0)
    s = traj.sample(10.0)
    np.testing.assert_allclose(s[:L.RS.start], ref[:L.RS.start], atol=1e-10)
    np.testing.assert_allclose(s[L.RYAW:], [ref[L.RYAW], ref[L.RYAW_RATE], ref[L.RYAW_ACC]],
                               atol=1e-10)
    end = traj.sample(traj.t_end)
    np.testing.assert_allclose(end[L.RP], [0, 2, 2], atol=1e-9)
    assert end[L.RYAW] == pytest.approx(1.0, abs=1e-9)


# ---------------------------------------------------------------- minimum-jerk transfer

def test_transfer_matches_start_and_ends_at_rest():
    ref = tj.Figure8(amp_x=1.5, amp_y=0.7, omega=0.9, yaw_mode='tangent').sample(1.1)
    goal = np.array([3.0, -1.0, 2.0])
    traj = tj.MinJerkTransfer.from_reference(ref, goal, goal_yaw=2.5, duration=4.0, t0=5.0)
    start = traj.sample(5.0)
    np.testing.assert_allclose(start[:L.RJ.start], ref[:L.RJ.start], atol=1e-12)
    np.testing.assert_allclose(start[L.RYAW:], ref[L.RYAW:], atol=1e-12)
    end = traj.sample(9.0)
    np.testing.assert_allclose(end[L.RP], goal, atol=1e-12)
    np.testing.assert_allclose(end[L.RV.start:L.RJ.start], 0.0, atol=1e-12)
    assert end[L.RYAW] == pytest.approx(2.5, abs=1e-12)
    assert end[L.RYAW_RATE] == pytest.approx(0.0, abs=1e-12)
    assert traj.duration == 4.0


def test_transfer_auto_duration_respects_max_speed_and_turns_short_way():
    traj = tj.MinJerkTransfer(goal=[4, 0, 1], p0=[0, 0, 1], v0=[0.3, 0.3, 0], yaw0=3.0,
                              goal_yaw=-3.0, max_speed=1.5)
    t = np.linspace(0.0, traj.duration, 2001)
    s = traj.sample(t)
    speed = np.linalg.norm(s[:, L.RV], axis=1)
    assert speed.max() <= 1.5 * (1 + 1e-3)
    assert speed.max() >= 1.5 / 1.02 ** 2  # near the shortest time on the 2 % grid
    assert np.all(np.abs(tj.wrap_angle(s[:, L.RYAW] - math.pi)) <= 0.3 + 1e-12)  # via +-pi


# ---------------------------------------------------------------- bad parameters

BAD = [
    ('hover', {'position': [0, 0]}, 'position'),
    ('hover', {'position': [0, float('nan'), 1]}, 'position'),
    ('hover', {'yaw': float('inf')}, 'yaw'),
    ('step', {'smoothing': -1.0}, 'smoothing'),
    ('step', {'t_step': 'soon'}, 't_step'),
    ('circle', {'radius': 0.0}, 'radius'),
    ('circle', {'omega': 100.0}, 'omega'),
    ('circle', {'yaw_mode': 'velocity'}, 'yaw_mode'),
    ('circle', {'omega': 0.0, 'yaw_mode': 'tangent'}, 'yaw_mode'),
    ('helix', {'center': [0, 0, 1]}, 'center'),
    ('helix', {'climb_rate': float('nan')}, 'climb_rate'),
    ('figure8', {'amp_y': 0.0, 'yaw_mode': 'tangent'}, 'yaw_mode'),
    ('figure8', {'amp_x': -1.0}, 'amp_x'),
    ('waypoints', {'waypoints': [[0, 0, 1]]}, 'waypoints'),
    ('waypoints', {'waypoints': [[0, 0, 1], [1, 1]]}, 'waypoints'),
    ('waypoints', {'waypoints': WAYPOINTS, 'durations': [1, 2]}, 'durations'),
    ('waypoints', {'waypoints': WAYPOINTS, 'durations': [1, 2, 0, 1]}, 'durations'),
    ('waypoints', {'waypoints': WAYPOINTS, 'yaws': [0, 1]}, 'yaws'),
    ('waypoints', {'waypoints': WAYPOINTS, 'speed': 0.0}, 'speed'),
    ('waypoints', {}, 'waypoints'),
    ('min_jerk_transfer', {'goal': [1, 2, float('inf')]}, 'goal'),
    ('min_jerk_transfer', {'goal': [1, 2, 3], 'duration': -1.0}, 'duration'),
    ('min_jerk_transfer', {'goal': [1, 2, 3], 'max_speed': 0.0}, 'max_speed'),
    ('circle', {'radius_m': 1.0}, 'radius_m'),
    ('circle', {'t0': float('nan')}, 't0'),
]


@pytest.mark.parametrize(('kind', 'params', 'name'), BAD)
def test_bad_parameters_raise_config_error_naming_them(kind, params, name):
    with pytest.raises(ConfigError, match=name):
        tj.make_trajectory(kind, **params)


def test_unknown_kind_lists_the_kinds():
    with pytest.raises(ConfigError, match='figure8'):
        tj.make_trajectory('spiral')
    with pytest.raises(ConfigError, match='kind'):
        tj.from_mapping({'radius': 1.0})


def test_range_is_in_the_message():
    with pytest.raises(ConfigError, match=r'Circle\.radius: .*\(0, 1000\]'):
        tj.Circle(radius=-2.0)
