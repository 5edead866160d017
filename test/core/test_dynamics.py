"""Plant model: mixer, 6-DOF derivative and RK4 integrator (numbers, not smoke)."""

import math

import numpy as np
import pytest

from quad_fntsmc.core import dynamics as D
from quad_fntsmc.core import layout as L
from quad_fntsmc.core.disturbance import Disturbance
from quad_fntsmc.core.mathutil import GRAVITY, euler_to_quat, quat_to_rot
from quad_fntsmc.core.vehicle import VehicleParams

NODIST = Disturbance().as_array()


def clean_vehicle(**kw):
    """A vehicle without drag or rotor gyroscopics unless asked."""
    base = dict(drag_force=(0.0, 0.0, 0.0), drag_torque=(0.0, 0.0, 0.0), rotor_inertia=0.0)
    base.update(kw)
    return VehicleParams(**base)


def state(pos=(0, 0, 0), vel=(0, 0, 0), rpy=(0, 0, 0), rates=(0, 0, 0), rotors=(0, 0, 0, 0)):
    x = np.zeros(L.STATE_SIZE)
    x[L.P] = pos
    x[L.V] = vel
    euler_to_quat(*rpy, x[L.Q])
    x[L.W] = rates
    x[L.ROTOR] = rotors
    return x


def simulate(x, veh, cmd, dist, dt, n, t0=0.0):
    x = x.copy()
    for k in range(n):
        D.rk4_step(t0 + k * dt, dt, x, veh, cmd, dist, x)
    return x


def rot(q):
    r = np.empty((3, 3))
    quat_to_rot(q, r)
    return r


# ----- allocation / mixer -----------------------------------------------------------------
def test_allocation_matches_vehicle_params_and_inverse_is_exact():
    vp = VehicleParams(arm_length=0.3, c_m=0.02)
    veh = vp.as_array()
    a = np.empty((4, 4))
    D.allocation(veh, a)
    np.testing.assert_array_equal(a, vp.allocation())
    ai = np.empty((4, 4))
    D.allocation_inverse(veh, ai)
    np.testing.assert_allclose(ai, np.linalg.inv(vp.allocation()), rtol=1e-14, atol=1e-14)


def test_mix_round_trips_unsaturated_requests_exactly():
    vp = VehicleParams()
    veh = vp.as_array()
    rng = np.random.default_rng(1)
    w = np.empty(4)
    for _ in range(200):
        thrust = rng.uniform(8.0, 20.0)
        torque = rng.uniform(-1, 1, 3) * np.array([0.3, 0.3, 0.05])
        assert D.mix(veh, thrust, torque, w) == 0
        t_got, tau_got = D.achieved_wrench(veh, w)
        assert t_got == pytest.approx(thrust, rel=1e-12)
        np.testing.assert_allclose(tau_got, torque, rtol=0, atol=1e-12)


def test_mix_hover_gives_equal_rotor_speeds():
    vp = VehicleParams()
    w = np.empty(4)
    assert D.mix(vp.as_array(), vp.hover_thrust, np.zeros(3), w) == 0
    expect = math.sqrt(vp.hover_thrust / 4 / vp.k_f)   # 1.5*9.80665/4/5.84e-6 -> 793.5 rad/s
    np.testing.assert_allclose(w, expect, rtol=1e-14)
    assert expect == pytest.approx(793.54, abs=0.01)


def test_mix_sacrifices_only_yaw_when_only_yaw_is_infeasible():
    vp = VehicleParams()
    veh = vp.as_array()
    w = np.empty(4)
    torque = np.array([0.3, -0.2, 1.0])          # yaw 1 N m needs 4.2 N per rotor: too much
    sat = D.mix(veh, vp.hover_thrust, torque, w)
    assert sat == D.MIX_ROTOR | D.MIX_YAW
    t_got, tau_got = D.achieved_wrench(veh, w)
    assert t_got == pytest.approx(vp.hover_thrust, rel=1e-12)
    np.testing.assert_allclose(tau_got[:2], torque[:2], atol=1e-12)
    assert 0.1 < tau_got[2] < 1.0                   # as much yaw as fits, same sign
    f = vp.k_f * w ** 2
    # the binding rotor sits exactly on a limit
    assert min(abs(f.min() - vp.rotor_thrust_min), abs(f.max() - vp.rotor_thrust_max)) < 1e-12
    # the kept yaw is the largest that fits: hand computation
    ai = np.linalg.inv(vp.allocation())
    base = ai @ np.array([vp.hover_thrust, 0.3, -0.2, 0.0])
    yaw = ai[:, 3]
    lam = min(((vp.rotor_thrust_max - b) / y if y > 0 else (vp.rotor_thrust_min - b) / y)
              for b, y in zip(base, yaw))
    assert tau_got[2] == pytest.approx(lam * 1.0, rel=1e-12)


def test_mix_shifts_thrust_to_keep_roll_pitch_at_full_throttle():
    vp = VehicleParams()
    veh = vp.as_array()
    w = np.empty(4)
    torque = np.array([0.5, 0.2, 0.1])
    sat = D.mix(veh, vp.thrust_max, torque, w)
    assert sat == D.MIX_ROTOR | D.MIX_THRUST          # this yaw still fits around the shift
    t_got, tau_got = D.achieved_wrench(veh, w)
    np.testing.assert_allclose(tau_got, torque, atol=1e-12)
    # least thrust shift: the roll/pitch pattern's highest rotor would sit on its limit
    assert np.all(w <= vp.omega_max)
    ai = np.linalg.inv(vp.allocation())
    rp = ai[:, 1:3] @ torque[:2]
    assert t_got == pytest.approx(4 * (vp.rotor_thrust_max - rp.max()), rel=1e-12)  # 24.31 N
    # opposite yaw would push the top rotor further: the collective gives way for it (within
    # YAW_MARGIN of the range: 0.42 N per rotor here); the old mixer dropped this yaw whole
    sat = D.mix(veh, vp.thrust_max, np.array([0.5, 0.2, -0.1]), w)
    assert sat == D.MIX_ROTOR | D.MIX_THRUST
    t_got2, tau_got = D.achieved_wrench(veh, w)
    give = (rp + ai[:, 3] * -0.1).max() - rp.max()
    assert 0.0 < give < D.YAW_MARGIN * vp.rotor_thrust_max
    assert t_got2 == pytest.approx(t_got - 4 * give, rel=1e-12)
    np.testing.assert_allclose(tau_got, [0.5, 0.2, -0.1], atol=1e-12)


def test_mix_scales_roll_pitch_keeping_direction_when_alone_infeasible():
    vp = VehicleParams()
    veh = vp.as_array()
    w = np.empty(4)
    torque = np.array([4.0, -3.0, 0.2])
    sat = D.mix(veh, vp.hover_thrust, torque, w)
    assert sat & D.MIX_ROLLPITCH and sat & D.MIX_ROTOR
    t_got, tau_got = D.achieved_wrench(veh, w)
    k = tau_got[0] / 4.0
    assert 0.0 < k < 1.0
    assert tau_got[1] == pytest.approx(-3.0 * k, rel=1e-12)
    f = vp.k_f * w ** 2
    assert f.min() == pytest.approx(vp.rotor_thrust_min, abs=1e-12)
    assert f.max() == pytest.approx(vp.rotor_thrust_max, rel=1e-12)


def test_mix_respects_rotor_limits_for_any_request():
    vp = VehicleParams(omega_min=150.0)
    veh = vp.as_array()
    rng = np.random.default_rng(2)
    w = np.empty(4)
    n_sat = 0
    for _ in range(500):
        thrust = rng.uniform(-10, 60)
        torque = rng.uniform(-5, 5, 3)
        sat = D.mix(veh, thrust, torque, w)
        assert np.all(w >= 150.0) and np.all(w <= 1100.0)
        n_sat += sat != 0
    assert n_sat > 400


def test_mix_raises_zero_thrust_to_minimum_rotor_speed():
    vp = VehicleParams(omega_min=200.0)
    w = np.empty(4)
    sat = D.mix(vp.as_array(), 0.0, np.zeros(3), w)
    assert sat == D.MIX_ROTOR | D.MIX_THRUST
    np.testing.assert_allclose(w, 200.0, rtol=1e-14)


def test_mix_non_finite_request_is_flagged_and_safe():
    vp = VehicleParams(omega_min=100.0)
    w = np.full(4, 7.0)
    assert D.mix(vp.as_array(), float('nan'), np.zeros(3), w) == D.MIX_INVALID
    np.testing.assert_array_equal(w, 100.0)
    assert D.mix(vp.as_array(), 10.0, np.array([0.0, np.inf, 0.0]), w) == D.MIX_INVALID


def test_mix_without_yaw_authority_reports_yaw():
    vp = VehicleParams(c_m=0.0)
    veh = vp.as_array()
    w = np.empty(4)
    assert D.mix(veh, vp.hover_thrust, np.array([0.1, 0.0, 0.2]), w) == D.MIX_YAW
    t_got, tau_got = D.achieved_wrench(veh, w)
    assert t_got == pytest.approx(vp.hover_thrust, rel=1e-12)
    np.testing.assert_allclose(tau_got, [0.1, 0.0, 0.0], atol=1e-12)


# ----- rigid body -------------------------------------------------------------------------
def test_hover_equilibrium_is_still_for_one_second():
    vp = clean_vehicle()
    veh = vp.as_array()
    w = np.empty(4)
    assert D.mix(veh, vp.hover_thrust, np.zeros(3), w) == 0
    x0 = state(pos=(1.0, -2.0, 3.0), rpy=(0, 0, 0.7), rotors=w)
    x = simulate(x0, veh, w, NODIST, 1e-3, 1000)
    np.testing.assert_allclose(x[L.P], x0[L.P], atol=1e-9)
    np.testing.assert_allclose(x[L.V], 0.0, atol=1e-9)
    np.testing.assert_allclose(x[L.W], 0.0, atol=1e-9)
    np.testing.assert_allclose(x[L.Q], x0[L.Q], atol=1e-9)


def test_hover_state_helper_balances_gravity():
    vp = VehicleParams()
    veh = vp.as_array()
    x = D.hover_state(veh, pos=(0, 0, 2), yaw=0.3)
    xd = np.empty(L.STATE_SIZE)
    D.derivative(0.0, x, veh, x[L.ROTOR].copy(), NODIST, xd)
    np.testing.assert_allclose(xd[:13], 0.0, atol=1e-12)


def test_free_fall_accelerates_at_minus_g_whatever_the_attitude():
    vp = clean_vehicle()
    veh = vp.as_array()
    xd = np.empty(L.STATE_SIZE)
    x = state(rpy=(0.4, -0.3, 1.0), vel=(0.0, 0.0, 0.0))
    D.derivative(0.0, x, veh, np.zeros(4), NODIST, xd)
    np.testing.assert_allclose(xd[L.V], [0.0, 0.0, -GRAVITY], atol=1e-15)
    x1 = simulate(x, veh, np.zeros(4), NODIST, 1e-3, 1000)
    np.testing.assert_allclose(x1[L.P], [0.0, 0.0, -0.5 * GRAVITY], atol=1e-12)
    np.testing.assert_allclose(x1[L.V], [0.0, 0.0, -GRAVITY], atol=1e-12)


def test_thrust_acts_along_body_z():
    vp = clean_vehicle()
    veh = vp.as_array()
    w = np.full(4, 900.0)
    x = state(rpy=(0.3, 0.0, 0.0), rotors=w)   # roll +0.3 about x tilts body z towards -y
    xd = np.empty(L.STATE_SIZE)
    D.derivative(0.0, x, veh, w, NODIST, xd)
    acc_t = 4 * vp.k_f * 900.0 ** 2 / vp.mass
    np.testing.assert_allclose(xd[L.V], [0.0, -acc_t * math.sin(0.3),
                                         acc_t * math.cos(0.3) - GRAVITY], rtol=1e-13)


def test_pure_roll_torque_gives_tau_over_ixx():
    vp = clean_vehicle()
    veh = vp.as_array()
    w = np.empty(4)
    assert D.mix(veh, vp.hover_thrust, np.array([0.4, 0.0, 0.0]), w) == 0
    xd = np.empty(L.STATE_SIZE)
    D.derivative(0.0, state(rotors=w), veh, w, NODIST, xd)
    np.testing.assert_allclose(xd[L.W], [0.4 / vp.inertia[0], 0.0, 0.0], atol=1e-12)
    assert xd[L.W][0] == pytest.approx(13.7339, rel=1e-4)
    np.testing.assert_allclose(xd[L.V], 0.0, atol=1e-12)


def test_body_rates_compose_on_the_right():
    """q' = 1/2 q (x) w: a body-x rate with yaw 90 deg rotates about world y."""
    vp = clean_vehicle()
    veh = vp.as_array()
    p = 0.3
    x = state(rpy=(0.0, 0.0, math.pi / 2), rates=(p, 0.0, 0.0))
    x1 = simulate(x, veh, np.zeros(4), NODIST, 1e-3, 1000)
    expect = np.empty(4)
    euler_to_quat(0.3, 0.0, math.pi / 2, expect)      # R = Rz(90) Rx(0.3)
    np.testing.assert_allclose(rot(x1[L.Q]), rot(expect), atol=1e-12)


def test_rotor_first_order_response():
    vp = clean_vehicle(tau_up=0.0125, tau_down=0.025)
    veh = vp.as_array()
    dt = 1e-4
    x = state(rotors=(300.0,) * 4)
    up = simulate(x, veh, np.full(4, 800.0), NODIST, dt, 125)       # t = tau_up
    np.testing.assert_allclose(up[L.ROTOR], 300.0 + 500.0 * (1 - math.exp(-1)), rtol=1e-9)
    x = state(rotors=(800.0,) * 4)
    down = simulate(x, veh, np.full(4, 300.0), NODIST, dt, 250)     # t = tau_down
    np.testing.assert_allclose(down[L.ROTOR], 800.0 - 500.0 * (1 - math.exp(-1)), rtol=1e-9)


def test_instant_rotors_follow_command_without_division_by_zero():
    vp = clean_vehicle(tau_up=0.0, tau_down=0.0)
    veh = vp.as_array()
    x = state(rotors=(300.0,) * 4)
    cmd = np.array([900.0, 800.0, 700.0, 2000.0])          # last one above omega_max
    xd = np.empty(L.STATE_SIZE)
    D.derivative(0.0, x, veh, cmd, NODIST, xd)
    np.testing.assert_array_equal(xd[L.ROTOR], 0.0)
    clamped = np.minimum(cmd, vp.omega_max)
    assert xd[5] == pytest.approx(vp.k_f * np.sum(clamped ** 2) / vp.mass - GRAVITY, rel=1e-13)
    x1 = simulate(x, veh, cmd, NODIST, 1e-3, 1)
    np.testing.assert_array_equal(x1[L.ROTOR], clamped)


def test_quaternion_stays_unit_and_aliasing_is_safe():
    vp = VehicleParams()
    veh = vp.as_array()
    cmd = np.array([900.0, 700.0, 820.0, 760.0])
    x = state(rates=(2.0, -1.0, 0.5), rotors=(800.0,) * 4)
    x_sep = x.copy()
    out = np.empty(L.STATE_SIZE)
    for k in range(2000):
        D.rk4_step(k * 1e-3, 1e-3, x, veh, cmd, NODIST, x)
        D.rk4_step(k * 1e-3, 1e-3, x_sep, veh, cmd, NODIST, out)
        x_sep[:] = out
        assert abs(np.linalg.norm(x[L.Q]) - 1.0) < 1e-14
    np.testing.assert_array_equal(x, x_sep)
    assert np.all(np.isfinite(x))


def test_torque_free_body_conserves_momentum_and_energy():
    vp = clean_vehicle(inertia=(0.02, 0.03, 0.045))
    veh = vp.as_array()
    inertia = np.array(vp.inertia)
    x = state(rpy=(0.2, -0.1, 0.5), rates=(1.5, 0.4, -2.0))
    r0 = rot(x[L.Q])
    l0 = r0 @ (inertia * x[L.W])
    e0 = 0.5 * np.sum(inertia * x[L.W] ** 2)
    x1 = simulate(x, veh, np.zeros(4), NODIST, 1e-3, 10000)
    l1 = rot(x1[L.Q]) @ (inertia * x1[L.W])
    e1 = 0.5 * np.sum(inertia * x1[L.W] ** 2)
    assert abs(np.linalg.norm(l1) / np.linalg.norm(l0) - 1) < 1e-6
    assert abs(e1 / e0 - 1) < 1e-6
    np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-6 * np.linalg.norm(l0))  # world vector
    assert np.linalg.norm(x1[L.W] - x[L.W]) > 0.1           # it really tumbled


def test_gyroscopic_torque_matches_hand_computation():
    jr = 3e-5
    vp_g = clean_vehicle(rotor_inertia=jr)
    vp_0 = clean_vehicle(rotor_inertia=0.0)
    rotors = np.array([500.0, 400.0, 300.0, 200.0])
    x = state(rates=(0.5, -0.3, 0.2), rotors=rotors)
    xd_g = np.empty(L.STATE_SIZE)
    xd_0 = np.empty(L.STATE_SIZE)
    D.derivative(0.0, x, vp_g.as_array(), rotors, NODIST, xd_g)
    D.derivative(0.0, x, vp_0.as_array(), rotors, NODIST, xd_0)
    h = jr * (500 + 400 - 300 - 200)          # rotors 1, 2 CCW (+z), 3, 4 CW: 0.012 N m s
    # -w x (0, 0, h) = (-q h, p h, 0) = (0.3 h, 0.5 h, 0)
    expect = np.array([0.3 * h, 0.5 * h, 0.0]) / np.array(vp_g.inertia)
    np.testing.assert_allclose(xd_g[L.W] - xd_0[L.W], expect, rtol=1e-12, atol=1e-15)
    assert expect[0] == pytest.approx(0.0036 / 0.029125, rel=1e-12)


def test_rotational_drag_and_euler_coupling_by_hand():
    vp = VehicleParams(rotor_inertia=0.0)
    veh = vp.as_array()
    ixx, iyy, izz = vp.inertia
    p, q, r = 0.5, -0.3, 0.2
    x = state(rates=(p, q, r))
    xd = np.empty(L.STATE_SIZE)
    D.derivative(0.0, x, veh, np.zeros(4), NODIST, xd)
    kr = vp.drag_torque
    expect = [(-(izz - iyy) * q * r - kr[0] * p) / ixx,
              (-(ixx - izz) * r * p - kr[1] * q) / iyy,
              (-(iyy - ixx) * p * q - kr[2] * r) / izz]
    np.testing.assert_allclose(xd[L.W], expect, rtol=1e-13, atol=1e-16)


def test_terminal_velocity_under_constant_force_uses_body_axis_drag():
    vp = VehicleParams(gravity=0.0, drag_force=(0.25, 0.5, 0.3), rotor_inertia=0.0,
                       drag_torque=(0.0, 0.0, 0.0))
    veh = vp.as_array()
    dist = Disturbance(accel_const=(0.4, 0.0, 0.0)).as_array()   # F = m a = 0.6 N
    # level: world x = body x
    x = simulate(state(), veh, np.zeros(4), dist, 0.01, 15000)
    assert x[3] == pytest.approx(1.5 * 0.4 / 0.25, rel=1e-8)     # 2.4 m/s
    # yawed 90 deg: world x = body -y, so K_t,y applies
    x = simulate(state(rpy=(0, 0, math.pi / 2)), veh, np.zeros(4), dist, 0.01, 8000)
    assert x[3] == pytest.approx(1.5 * 0.4 / 0.5, rel=1e-8)      # 1.2 m/s
    np.testing.assert_allclose(x[4:6], 0.0, atol=1e-10)


def test_steady_wind_on_vehicle_at_rest_gives_drag_force():
    vp = VehicleParams(rotor_inertia=0.0)
    veh = vp.as_array()
    dist = Disturbance(wind_mean=(3.0, -2.0, 1.0)).as_array()
    xd = np.empty(L.STATE_SIZE)
    D.derivative(0.0, state(), veh, np.zeros(4), dist, xd)
    force = xd[L.V] * vp.mass + np.array([0, 0, vp.mass * GRAVITY])
    np.testing.assert_allclose(force, [0.25 * 3.0, -0.25 * 2.0, 0.30 * 1.0], rtol=1e-13)
    # moving with the wind: no drag
    D.derivative(0.0, state(vel=(3.0, -2.0, 1.0)), veh, np.zeros(4), dist, xd)
    np.testing.assert_allclose(xd[L.V], [0, 0, -GRAVITY], atol=1e-15)


def test_disturbance_acts_through_true_mass_and_inertia():
    vp = clean_vehicle().scaled(2.0, 3.0)
    veh = vp.as_array()
    dist = Disturbance(accel_const=(0.5, -0.2, 0.1), alpha_const=(2.0, -1.0, 0.5)).as_array()
    xd = np.empty(L.STATE_SIZE)
    D.derivative(0.0, state(), veh, np.zeros(4), dist, xd)
    np.testing.assert_allclose(xd[L.V], [0.5, -0.2, 0.1 - GRAVITY], rtol=1e-14)
    np.testing.assert_allclose(xd[L.W], [2.0, -1.0, 0.5], rtol=1e-14)


def test_rk4_is_fourth_order_on_a_smooth_maneuver():
    vp = VehicleParams(tau_up=0.05, tau_down=0.05)
    veh = vp.as_array()
    dist = Disturbance(accel_amp=(0.5, 0.3, 0.2), accel_freq=(2.0, 3.0, 1.0),
                       alpha_amp=(1.0, 2.0, 0.5), alpha_freq=(3.0, 1.0, 2.0),
                       wind_mean=(2.0, 1.0, 0.0)).as_array()
    cmd = np.array([820.0, 760.0, 800.0, 780.0])
    x0 = state(vel=(1.0, 0.5, 0.0), rpy=(0.1, -0.2, 0.3), rates=(1.0, -0.5, 0.8),
               rotors=(700.0, 750.0, 720.0, 740.0))
    t_end = 1.0

    def run(dt):
        return simulate(x0, veh, cmd, dist, dt, int(round(t_end / dt)))

    ref = run(1.25e-4)
    e1 = np.linalg.norm(run(4e-3) - ref)
    e2 = np.linalg.norm(run(2e-3) - ref)
    assert e1 > 1e-9                                     # a real maneuver, measurable error
    assert 12.0 < e1 / e2 < 20.0


def test_rk4_step_work_matches_rk4_step():
    vp = VehicleParams()
    veh = vp.as_array()
    dist = Disturbance.section_6_2(t_start=0.0, gust_intensity=0.8, wind_mean=(2.0, 0.0, 0.0),
                                   seed=9).as_array()
    cmd = np.array([900.0, 700.0, 820.0, 760.0])
    x = state(rates=(0.4, -0.2, 0.1), rotors=(800.0,) * 4)
    a = np.empty(L.STATE_SIZE)
    b = np.empty(L.STATE_SIZE)
    work = np.full(D.WORK_SIZE, np.nan)           # stale scratch content must not matter
    D.rk4_step(0.3, 1e-3, x, veh, cmd, dist, a)
    D.rk4_step_work(0.3, 1e-3, x, veh, cmd, dist, b, work)
    np.testing.assert_array_equal(a, b)
    assert np.linalg.norm(a[L.W] - x[L.W]) > 1e-4


def _old_mix_yaw(vp, thrust, torque):
    """The mixer before issue 10 where thrust + roll/pitch fit: thrust and roll/pitch exact, the
    yaw scaled by the largest factor that keeps every rotor in range (thrust outranks yaw)."""
    ai = np.linalg.inv(vp.allocation())
    f = ai @ np.array([thrust, torque[0], torque[1], 0.0])
    y = ai[:, 3] * torque[2]
    lam = min([1.0] + [((vp.rotor_thrust_max - fi) / yi if yi > 0 else
                        (vp.rotor_thrust_min - fi) / yi) for fi, yi in zip(f, y) if yi != 0])
    return thrust, max(lam, 0.0) * torque[2]


def test_mix_keeps_a_minimum_yaw_authority_at_full_throttle():
    """Issue 10: thrust outranked yaw, so with every rotor at its top the yaw torque was zero.
    The collective now gives up to YAW_MARGIN (15 %, PX4's) of the rotor range per rotor for the
    yaw: the whole request while it fits in that margin, else the margin's worth, 30 % of the
    vehicle's largest yaw torque (0.254 of 0.848 N m); reported as MIX_THRUST (+ MIX_YAW when
    the yaw is still cut)."""
    vp = VehicleParams()
    veh = vp.as_array()
    w = np.empty(4)
    rng_f = vp.rotor_thrust_max - vp.rotor_thrust_min
    yaw_max = 2.0 * vp.c_m * rng_f                # 4 c_m (range / 2): at mid-throttle
    floor = 2.0 * D.YAW_MARGIN * yaw_max          # 4 c_m (margin x range)
    assert yaw_max == pytest.approx(0.848, abs=1e-3) and floor == pytest.approx(0.254, abs=1e-3)
    for tz in (0.05, 0.2, -0.3, 1.0, 5.0):
        sat = D.mix(veh, vp.thrust_max, np.array([0.0, 0.0, tz]), w)
        t_got, tau_got = D.achieved_wrench(veh, w)
        _, old_yaw = _old_mix_yaw(vp, vp.thrust_max, (0.0, 0.0, tz))
        assert old_yaw == 0.0                                   # the old mixer: no yaw at all
        want = math.copysign(min(abs(tz), floor), tz)
        assert tau_got[2] == pytest.approx(want, rel=1e-9)      # yaw authority >= the minimum
        give = vp.thrust_max - t_got
        assert give == pytest.approx(abs(want) / vp.c_m, rel=1e-9)   # just what the yaw needs
        assert give <= D.YAW_MARGIN * 4 * rng_f * (1 + 1e-12)   # bounded: 4.24 N of 28.3 N
        np.testing.assert_allclose(tau_got[:2], 0.0, atol=1e-9)
        assert sat & D.MIX_ROTOR and sat & D.MIX_THRUST
        assert bool(sat & D.MIX_YAW) == (abs(tz) > floor)
    # with roll/pitch at full throttle: roll/pitch exact, the thrust gives no more than the bound
    rng = np.random.default_rng(5)
    ai = np.linalg.inv(vp.allocation())
    n_give = 0
    for _ in range(400):
        thrust = rng.uniform(0.85, 1.0) * vp.thrust_max
        torque = rng.uniform(-1, 1, 3) * np.array([0.3, 0.3, 0.8])
        sat = D.mix(veh, thrust, torque, w)
        t_got, tau_got = D.achieved_wrench(veh, w)
        if sat == 0:                      # the yaw itself lowers the top rotor: exact, as before
            assert t_got == pytest.approx(thrust, rel=1e-12)
            continue
        rp = ai[:, 1:3] @ torque[:2]
        shifted = min(thrust, 4 * (vp.rotor_thrust_max - rp.max()))   # the roll/pitch shift
        margin = min(D.YAW_MARGIN * rng_f, shifted / 4 - D.YAW_THRUST_FLOOR * vp.hover_thrust / 4)
        assert margin > 0.4 * D.YAW_MARGIN * rng_f
        np.testing.assert_allclose(tau_got[:2], torque[:2], atol=1e-9)
        assert shifted - 4 * margin - 1e-9 <= t_got <= shifted + 1e-9
        assert abs(tau_got[2]) <= abs(torque[2]) + 1e-9 and tau_got[2] * torque[2] >= -1e-12
        assert abs(tau_got[2]) >= min(abs(torque[2]), 4 * vp.c_m * margin) - 1e-9
        if t_got < shifted - 1e-9:
            assert sat & D.MIX_THRUST
            n_give += 1
    assert n_give > 100


@pytest.mark.filterwarnings('ignore:VehicleParams. thrust-to-weight')
@pytest.mark.parametrize('mass', [1.95, 1.757])
def test_mix_keeps_thrust_over_yaw_on_a_vehicle_without_headroom(mass):
    """The collective is not lowered for yaw below YAW_THRUST_FLOOR (1.5) weights: the 30 %
    heavy vehicle of figure8_wind (thrust-to-weight 1.48; 1.64 for its lightest Monte Carlo
    sample) gets the old mixer's answer at the loops' cap (0.9 of its maximum) and, for the
    heavy one, even at full throttle; the light one gives only down to the floor. With a floor of
    sqrt(2) weights that sample gave 0.27 N per rotor and se3 lost it (0.06 -> 4.3 m RMSE)."""
    vp = VehicleParams(mass=mass)
    veh = vp.as_array()
    w = np.empty(4)
    floor_rotor = D.YAW_THRUST_FLOOR * vp.hover_thrust / 4
    for thrust in (0.9 * vp.thrust_max, vp.thrust_max):
        for tz in (0.05, 0.3, -1.0):
            sat = D.mix(veh, thrust, np.array([0.0, 0.0, tz]), w)
            t_got, tau_got = D.achieved_wrench(veh, w)
            t_old, yaw_old = _old_mix_yaw(vp, thrust, (0.0, 0.0, tz))
            if thrust / 4 <= floor_rotor:                      # the old mixer, whole
                assert t_got == pytest.approx(t_old, rel=1e-12)
                assert tau_got[2] == pytest.approx(yaw_old, rel=1e-9, abs=1e-12)
                assert sat == (0 if yaw_old == tz else D.MIX_ROTOR | D.MIX_YAW)
            else:                                              # down to the floor, no lower
                assert t_got >= D.YAW_THRUST_FLOOR * vp.hover_thrust * (1 - 1e-12)
                assert abs(tau_got[2]) > abs(yaw_old) and sat & D.MIX_THRUST
    assert (0.9 * vp.thrust_max < D.YAW_THRUST_FLOOR * vp.hover_thrust
            and (vp.thrust_max < D.YAW_THRUST_FLOOR * vp.hover_thrust) == (mass == 1.95))


def test_mix_is_the_old_mixer_where_the_yaw_fits_or_the_bottom_binds():
    """A request that fits is inverted exactly and not flagged (as before); where the yaw meets
    the bottom of the range (low throttle) the thrust is never raised for it: the old mixer's
    answer, bit for bit in the wrench."""
    vp = VehicleParams()
    veh = vp.as_array()
    w = np.empty(4)
    rng = np.random.default_rng(6)
    ai = np.linalg.inv(vp.allocation())
    n_low = 0
    for _ in range(400):
        thrust = rng.uniform(1.0, 27.0)
        torque = rng.uniform(-1, 1, 3) * np.array([0.3, 0.3, 0.9])
        f = ai @ np.array([thrust, *torque])
        sat = D.mix(veh, thrust, torque, w)
        t_got, tau_got = D.achieved_wrench(veh, w)
        if f.min() >= vp.rotor_thrust_min and f.max() <= vp.rotor_thrust_max:
            assert sat == 0
            np.testing.assert_allclose(vp.k_f * w ** 2, f, rtol=1e-13, atol=1e-13)
        elif thrust < 0.5 * vp.thrust_max and sat == D.MIX_ROTOR | D.MIX_YAW:
            n_low += 1
            t_old, yaw_old = _old_mix_yaw(vp, thrust, torque)
            assert t_got == pytest.approx(t_old, rel=1e-12)
            assert tau_got[2] == pytest.approx(yaw_old, rel=1e-9, abs=1e-12)
    assert n_low > 20


def test_mix_yaw_margin_is_continuous_in_the_request():
    """No switching: the thrust given and the yaw kept move by O(step) as the request sweeps
    through the point where the top of the range starts to bind (no chattering source)."""
    vp = VehicleParams()
    veh = vp.as_array()
    w = np.empty(4)
    prev = None
    for tz in np.linspace(0.0, 0.6, 6001):
        D.mix(veh, 0.92 * vp.thrust_max, np.array([0.2, -0.1, tz]), w)
        t_got, tau_got = D.achieved_wrench(veh, w)
        if prev is not None:
            assert abs(t_got - prev[0]) < 5e-4 / vp.c_m and abs(tau_got[2] - prev[1]) < 2e-4
        prev = (t_got, tau_got[2])
