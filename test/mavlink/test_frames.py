"""ENU/FLU <-> NED/FRD conversions: hand-derived numbers, rotation matrices, round trips."""

import math

import numpy as np
import pytest

from quad_fntsmc.mavlink import frames as F

D = math.radians
S = math.sqrt(0.5)
P_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
Q_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def rot_xyzw(x, y, z, w):
    """Body->world rotation matrix of a quaternion (x, y, z, w), normalised (test's own copy)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rot_wxyz(w, x, y, z):
    return rot_xyzw(x, y, z, w)


def euler_of(r):
    """ZYX (roll, pitch, yaw) [rad] of a rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return (math.atan2(r[2, 1], r[2, 2]), math.asin(max(-1.0, min(1.0, -r[2, 0]))),
            math.atan2(r[1, 0], r[0, 0]))


def quat_of_euler(roll, pitch, yaw):
    """(x, y, z, w) of ZYX Euler angles [rad]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def quat_mul(a, b):
    """Hamilton product of (x, y, z, w) quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


# --- hand-derived poses ----------------------------------------------------------------------

def test_heading_east_is_yaw_90_deg_in_ned():
    w, x, y, z = F.quat_enu_flu_to_ned_frd(0.0, 0.0, 0.0, 1.0)  # identity: nose east, level
    assert (w, x, y, z) == pytest.approx((S, 0.0, 0.0, S), abs=1e-15)
    roll, pitch, yaw = euler_of(rot_wxyz(w, x, y, z))
    assert (roll, pitch, yaw) == pytest.approx((0.0, 0.0, D(90)), abs=1e-12)
    assert F.yaw_enu_to_ned(0.0) == pytest.approx(D(90), abs=1e-15)


def test_yaw_30_roll_10_pose_has_the_hand_derived_mavlink_quaternion():
    # ENU: nose 30 deg north of east, rolled 10 deg; half angles 5 and 15 deg
    c5, s5, c15, s15 = math.cos(D(5)), math.sin(D(5)), math.cos(D(15)), math.sin(D(15))
    q_enu = (s5 * c15, s5 * s15, c5 * s15, c5 * c15)
    assert q_enu == pytest.approx(quat_of_euler(D(10), 0.0, D(30)), abs=1e-15)
    # NED: the same roll, heading 60 deg east of north; half angles 5 and 30 deg
    expected = (0.862729915662821, 0.07547908730517333, 0.043577871373829076,
                0.4980973490458727)
    q_ned = F.quat_enu_flu_to_ned_frd(*q_enu)
    assert q_ned == pytest.approx(expected, abs=1e-12)
    r = rot_wxyz(*q_ned)
    # nose (FRD x) in NED: north cos 60, east sin 60, level
    assert r[:, 0] == pytest.approx([0.5, math.sqrt(3) / 2, 0.0], abs=1e-12)
    # right wing (FRD y) points down by sin 10 deg: a positive FRD roll, right side down
    assert r[2, 1] == pytest.approx(math.sin(D(10)), abs=1e-12)
    assert euler_of(r) == pytest.approx((D(10), 0.0, D(60)), abs=1e-12)
    assert F.euler_enu_flu_to_ned_frd(D(10), 0.0, D(30)) == pytest.approx(
        (D(10), 0.0, D(60)), abs=1e-12)


def test_nose_up_is_positive_mavlink_pitch():
    q_enu = quat_of_euler(0.0, D(-10), 0.0)     # a positive FLU pitch would put the nose down
    nose_enu = rot_xyzw(*q_enu)[:, 0]
    assert nose_enu[2] == pytest.approx(math.sin(D(10)), abs=1e-12)  # nose above the horizon
    roll, pitch, yaw = euler_of(rot_wxyz(*F.quat_enu_flu_to_ned_frd(*q_enu)))
    assert (roll, pitch, yaw) == pytest.approx((0.0, D(10), D(90)), abs=1e-12)
    assert F.euler_enu_flu_to_ned_frd(0.0, D(-10), 0.0)[1] == pytest.approx(D(10))


def test_body_rates_flu_to_frd_signs():
    assert F.flu_to_frd(0.5, 0.0, 0.0) == (0.5, -0.0, -0.0)   # roll rate: same sign
    assert F.flu_to_frd(0.0, 0.2, 0.0)[1] == -0.2              # pitch rate: flipped
    assert F.flu_to_frd(0.0, 0.0, 0.3)[2] == -0.3              # CCW seen from above -> r < 0
    assert F.frd_to_flu(0.1, -0.2, -0.3) == (0.1, 0.2, 0.3)


def test_body_rate_conversion_matches_the_attitude_conversion():
    """Rotate an ENU pose by a FLU body rate for dt, convert both poses to NED, recover the FRD
    rate by finite differences: it must be flu_to_frd of the FLU rate."""
    rate_flu = np.array([0.4, -0.7, 1.1])
    dt = 1e-6
    q0 = quat_of_euler(D(10), D(-20), D(30))
    angle = np.linalg.norm(rate_flu) * dt
    axis = rate_flu / np.linalg.norm(rate_flu)
    dq = (*(axis * math.sin(angle / 2)), math.cos(angle / 2))
    q1 = quat_mul(q0, dq)                      # body-frame increment: q (x) exp(w dt / 2)
    r0 = rot_wxyz(*F.quat_enu_flu_to_ned_frd(*q0))
    r1 = rot_wxyz(*F.quat_enu_flu_to_ned_frd(*q1))
    skew = r0.T @ (r1 - r0) / dt               # R0^T dR/dt = [w_frd]x
    rate_frd = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    assert rate_frd == pytest.approx(F.flu_to_frd(*rate_flu), abs=1e-5)
    assert rate_frd[2] < 0.0                   # positive FLU yaw rate -> negative FRD yaw rate


def test_positions_and_velocities_swap_to_ned():
    # 3 m east, 4 m north, 5 m up; moving 1 m/s east and climbing 2 m/s
    assert F.enu_to_ned(3.0, 4.0, 5.0) == (4.0, 3.0, -5.0)
    assert F.local_position_ned_to_enu(4.0, 3.0, -5.0, 0.0, 1.0, -2.0) == (
        3.0, 4.0, 5.0, 1.0, 0.0, 2.0)


def test_yaw_conversion_is_wrapped_to_minus_pi_pi():
    assert F.yaw_enu_to_ned(D(90)) == pytest.approx(0.0, abs=1e-15)   # north
    assert F.yaw_enu_to_ned(D(180)) == pytest.approx(D(-90))           # west
    assert F.yaw_enu_to_ned(D(-90)) == pytest.approx(math.pi)          # south: +pi, not -pi
    assert F.yaw_ned_to_enu(D(-170)) == pytest.approx(D(-100))         # 260 wrapped
    for a in np.linspace(-10.0, 10.0, 41):
        b = F.yaw_enu_to_ned(a)
        assert -math.pi < b <= math.pi
        assert math.cos(b) == pytest.approx(math.sin(a), abs=1e-12)


def test_tilt_angle():
    assert F.tilt_angle(*quat_of_euler(D(10), 0.0, D(77))) == pytest.approx(D(10), abs=1e-12)
    q = quat_of_euler(D(30), D(40), D(-120))
    expected = math.acos(math.cos(D(30)) * math.cos(D(40)))
    assert F.tilt_angle(*q) == pytest.approx(expected, abs=1e-12)
    w, x, y, z = F.quat_enu_flu_to_ned_frd(*q)
    assert F.tilt_angle(x, y, z, w) == pytest.approx(expected, abs=1e-12)
    assert F.tilt_angle(*(2.0 * np.array(q))) == pytest.approx(expected, abs=1e-12)
    assert F.tilt_angle(1.0, 0.0, 0.0, 0.0) == pytest.approx(math.pi)  # upside down
    assert F.tilt_angle(0.0, 0.0, 0.0, 0.0) == 0.0


def test_message_helpers():
    q = quat_of_euler(D(5), D(-15), D(200))
    w, x, y, z = F.quat_enu_flu_to_ned_frd(*q)
    out = F.attitude_quaternion_to_enu_flu(w, x, y, z, 0.1, 0.2, 0.3)
    assert out[:4] == pytest.approx(q, abs=1e-15)
    assert out[4:] == (0.1, -0.2, -0.3)
    qt, p_, q_, r_ = F.attitude_target_to_ned_frd(*q, 0.1, 0.2, 0.3)
    assert isinstance(qt, list) and qt == pytest.approx([w, x, y, z], abs=1e-15)
    assert (p_, q_, r_) == (0.1, -0.2, -0.3)
    sp = F.position_target_enu_to_ned(1, 2, 3, 4, 5, 6, 7, 8, 9, 0.0, 0.5)
    assert sp[:9] == (2, 1, -3, 5, 4, -6, 8, 7, -9)
    assert sp[9] == pytest.approx(D(90)) and sp[10] == -0.5


# --- matrices and round trips for random inputs ----------------------------------------------

def test_quaternion_conversion_is_the_matrix_conjugation():
    rng = np.random.default_rng(1)
    for q in rng.normal(size=(200, 4)):
        r_enu = rot_xyzw(*q)
        r_ned = rot_wxyz(*F.quat_enu_flu_to_ned_frd(*q))
        assert r_ned == pytest.approx(P_NED_ENU @ r_enu @ Q_FLU_FRD, abs=1e-12)


def test_euler_conversion_agrees_with_the_quaternion_conversion():
    rng = np.random.default_rng(2)
    for roll, pitch, yaw in rng.uniform([-3, -1.4, -3], [3, 1.4, 3], size=(200, 3)):
        q_ned = F.quat_enu_flu_to_ned_frd(*quat_of_euler(roll, pitch, yaw))
        assert euler_of(rot_wxyz(*q_ned)) == pytest.approx(
            F.euler_enu_flu_to_ned_frd(roll, pitch, yaw), abs=1e-9)
        assert F.euler_ned_frd_to_enu_flu(*F.euler_enu_flu_to_ned_frd(roll, pitch, yaw)) == \
            pytest.approx((roll, pitch, yaw), abs=1e-12)


def test_round_trips_to_1e_12():
    rng = np.random.default_rng(3)
    v = rng.normal(scale=100.0, size=(1000, 3))
    q = rng.normal(size=(1000, 4))
    for a, b in zip(v, q):
        assert F.ned_to_enu(*F.enu_to_ned(*a)) == pytest.approx(tuple(a), abs=1e-12)
        assert F.frd_to_flu(*F.flu_to_frd(*a)) == pytest.approx(tuple(a), abs=1e-12)
        back = F.quat_ned_frd_to_enu_flu(*F.quat_enu_flu_to_ned_frd(*b))
        assert back == pytest.approx(tuple(b), abs=1e-12)          # sign included
    assert np.abs(F.ned_to_enu_array(F.enu_to_ned_array(v)) - v).max() <= 1e-12
    assert np.abs(F.frd_to_flu_array(F.flu_to_frd_array(v)) - v).max() <= 1e-12
    q_back = F.quat_ned_frd_to_enu_flu_array(F.quat_enu_flu_to_ned_frd_array(q))
    assert np.abs(q_back - q).max() <= 1e-12
    yaw = rng.uniform(-math.pi, math.pi, 1000)
    assert max(abs(F.yaw_ned_to_enu(F.yaw_enu_to_ned(a)) - a) for a in yaw) <= 1e-12


def test_array_versions_match_the_scalar_versions():
    rng = np.random.default_rng(4)
    v = rng.normal(size=(50, 3))
    q = rng.normal(size=(50, 4))
    assert F.enu_to_ned_array(v) == pytest.approx(np.array([F.enu_to_ned(*a) for a in v]))
    assert F.flu_to_frd_array(v) == pytest.approx(np.array([F.flu_to_frd(*a) for a in v]))
    assert F.quat_enu_flu_to_ned_frd_array(q) == pytest.approx(
        np.array([F.quat_enu_flu_to_ned_frd(*a) for a in q]))
    w = F.quat_enu_flu_to_ned_frd_array(q)
    assert F.quat_ned_frd_to_enu_flu_array(w) == pytest.approx(
        np.array([F.quat_ned_frd_to_enu_flu(*a) for a in w]))
    assert F.flu_to_frd_array(v) is not v and v[0, 1] == F.frd_to_flu_array(v)[0, 1] * -1
