"""Gains scheduled from the vehicle: loop bandwidths that respect the actuator lag and loop rate.

The YAML gains are the 1.5 kg reference vehicle's, per unit mass and inertia. A slower actuator
(a 30 g brushed micro's 72 ms rotors, a 5 kg heavy's 60-100 ms ones) or a slower loop leaves
those bandwidths too little phase, and the attitude loop oscillates. So each half multiplies its
configured gains by powers of a bandwidth ratio ``r`` in (0, 1] (the derivation is in
docs/scheduling.md):

- **Attitude:** ``r_a`` is the largest ratio at which the linearised roll/pitch loop keeps the
  phase margin ``schedule.phase_margin_deg`` (25 deg) over the actuator lag (the mean rotor time
  constant) and the sample delay (1.5 control periods). The loop is the law's linear part on a
  double integrator (:func:`loop_gains`), ``L(s) = (Ka s^2 + Kd s + Kp) / (s^2 (tau s + 1))
  e^(-d s)``. The reference's own loops have 26-36 deg (fntsmc), 29-38 (se3) and 46-54 (pid)
  at 250-1000 Hz, so they keep r_a = 1: their gains, and their figures, are unchanged.
- **Position:** its inner loop is the attitude loop, whose closed-loop lag scales as 1/r_a
  (everything in it is scaled by r_a), so the position loop keeps its phase at ``r_p = r_a``.
  The reference pair is 6.9x apart where algorithm.md P9 asks 5x; the position loop keeps
  that spare (:func:`cascade_spare`, 1.386) while the attitude loop slows: ``r_p = min(1,
  1.386 r_a)``, and the scheduled pair still meets P9. Over an autopilot the inner loop is not
  ours: ``schedule.inner_lag_s`` declares its lag, and ``r_p = min(1, REFERENCE_INNER_LAG_S /
  inner_lag_s)``.

A gain with time exponent ``n`` (its unit holds 1/s^n at fixed error amplitude: k1 [1/s] n = 1,
an acceleration-per-error gain n = 2) is multiplied by ``r^n``; that is the whole loop slowed by
1/r in time, so every damping ratio and the finite-time shape are kept. The network follows: its
learning rate Gamma acts as an integral gain on s, so it scales with r^2. Its adaptation
normalisation s_norm scales with 1/r instead: under a fixed physical disturbance d (a mass
error), s settles at d / k1, which grows as 1/r. The reaching power k2 s^[rho] has n = 2 - rho.

The position half's thrust floor ``limits.thrust_min`` is also kept at the specific thrust it
gives at a thrust-to-weight of 2 (:data:`THRUST_FLOOR_TWR`).

``schedule.enabled: 0`` uses the gains as configured. No rclpy here.
"""

import functools
import math

import numpy as np

from quad_fntsmc.core.gains import GainGroup, GainSpec, validate_gains

PHASE_MARGIN_DEG = 25.0
"""Default phase margin [deg] of the attitude loop; the reference loop has 26 deg at 250 Hz."""
REFERENCE_INNER_LAG_S = 0.045
"""[s] closed-loop lag of the reference attitude loop as its position loop sees it: the group
delay 2 zeta / omega_n of its command filter (0.9, 40 rad/s); the attitude loop tracks the
filtered command with no first-order lag of its own (a type-2 loop with the rate feed-forward)."""
OWN_ATTITUDE_RATE_HZ = 500.0
"""[Hz] rate at which the position half estimates the attitude loop under it (it does not know
the attitude half's rate; 250 vs 1000 Hz moves r_a by under 15 % for 5-100 ms rotors)."""
THRUST_FLOOR_TWR = 2.0
"""The position half's ``limits.thrust_min`` is a fraction of the maximum thrust meant for a
thrust-to-weight of 2 (0.3 g of specific thrust at 0.15); on a stronger vehicle it is scaled by
2 / T/W, so the floor stays 0.3 g: at T/W 5, 0.15 of the maximum is 0.75 g, and a vehicle 25 %
lighter than its model could not descend (nor learn its mass error: the clamp freezes the
channel's adaptation)."""
SAMPLE_DELAY_PERIODS = 1.5
"""Sample delay of a discrete loop [periods]: one period of computation plus half a period of
zero-order hold."""

ATTITUDE_GROUP = GainGroup('schedule', (
    GainSpec('enabled', 0.0, 1.0, 'scale the gains from the vehicle and the loop rate (1) or use '
             'them as configured (0); docs/scheduling.md', integer=True),
    GainSpec('phase_margin_deg', 0.0, 89.0, 'phase margin of the linearised roll/pitch loop over '
             'the mean rotor time constant and 1.5 control periods of delay [deg]',
             low_open=True),
))
POSITION_GROUP = GainGroup('schedule', (
    GainSpec('enabled', 0.0, 1.0, 'scale the gains with the inner loop (1) or use them as '
             'configured (0); docs/scheduling.md', integer=True),
    GainSpec('inner_lag_s', 0.0, 5.0, "closed-loop lag of the inner (attitude) loop [s]; 0 = "
             "this package's attitude loop on the nominal vehicle (bandwidth ratio r_a), else a "
             'declared figure, e.g. an autopilot\'s (r = min(1, 0.045 s / inner_lag_s))'),
))

# (group, gain) -> time exponent n (the gain is multiplied by r**n); 'k2': n = 2 - rho
_FNTSMC = {('fntsmc', 'beta'): 1, ('fntsmc', 'k1'): 1, ('fntsmc', 'k2'): 'k2',
           ('fntsmc', 'k_s'): 2, ('fntsmc', 'eps_b'): 1, ('rbfnn', 'gamma'): 2,
           ('rbfnn', 's_norm'): -1}
EXPONENTS = {
    'fntsmc': {'position': _FNTSMC,
               'attitude': {**_FNTSMC, ('command_filter', 'omega_n'): 1,
                            ('rate_output', 'beta'): 1}},
    'pid': {'position': {('position', 'kp_xy'): 1, ('position', 'kp_z'): 1,
                         ('velocity', 'kp_xy'): 1, ('velocity', 'kp_z'): 1,
                         ('velocity', 'ki_xy'): 2, ('velocity', 'ki_z'): 2},
            'attitude': {('attitude', 'kp_roll'): 1, ('attitude', 'kp_pitch'): 1,
                         ('attitude', 'kp_yaw'): 1, ('rate', 'kp_rp'): 1, ('rate', 'ki_rp'): 2,
                         ('rate', 'kp_yaw'): 1, ('rate', 'ki_yaw'): 2}},
    'se3': {'position': {('position', 'kx'): 2, ('position', 'kv'): 1},
            'attitude': {('attitude', 'k_r'): 2, ('attitude', 'k_w'): 1}},
}
"""Per controller family and half: the scheduled gains and their time exponents."""

FAMILY = {'fntsmc_rbfnn': 'fntsmc', 'fntsmc': 'fntsmc', 'pid': 'pid', 'se3': 'se3'}


def loop_gains(family, attitude_gains):
    """(Ka [-], Kd [1/s], Kp [1/s^2]) per roll/pitch axis (each (2,)) of the linear part of an
    attitude law: angular acceleration = -(Ka s^2 + Kd s + Kp) e.

    fntsmc: inside the sigma patch s = e_dot + lambda e with lambda = beta kappa1, and
    s_dot = -k1 s, so Ka = 0, Kd = lambda + k1, Kp = lambda k1. pid: the rate loop's D on the
    angular acceleration, its P on the attitude P: Ka = kd_rate, Kd = kp_rate,
    Kp = kp_rate kp_att. se3: Ka = 0, Kd = k_w, Kp = k_r.
    """
    g = attitude_gains
    zero = np.zeros(2)
    if family == 'fntsmc':
        f = g['fntsmc']
        al = np.asarray(f['alpha'], float)[:2]
        lam = np.asarray(f['beta'], float)[:2] * (2.0 - al) * np.asarray(f['sigma'],
                                                                          float)[:2] ** (al - 1.0)
        k1 = np.asarray(f['k1'], float)[:2]
        return zero, lam + k1, lam * k1
    if family == 'pid':
        kd = np.full(2, float(g['rate']['kp_rp']))
        return (np.full(2, float(g['rate']['kd_rp'])), kd,
                kd * np.array([g['attitude']['kp_roll'], g['attitude']['kp_pitch']], float))
    return (zero, np.asarray(g['attitude']['k_w'], float)[:2],
            np.asarray(g['attitude']['k_r'], float)[:2])


def phase_margin(ka, kd, kp, lag_s, delay_s):
    """(phase margin [rad], crossover [rad/s]) of
    ``L(s) = (ka s^2 + kd s + kp) / (s^2 (lag s + 1)) e^(-delay s)``.

    The crossover solves |L| = 1 exactly: with x = w^2,
    ``lag^2 x^3 + (1 - ka^2) x^2 + (2 ka kp - kd^2) x - kp^2 = 0``; the highest positive root.
    """
    roots = np.roots([lag_s * lag_s, 1.0 - ka * ka, 2.0 * ka * kp - kd * kd, -kp * kp])
    xs = [r.real for r in roots if abs(r.imag) <= 1e-9 * max(1.0, abs(r)) and r.real > 0]
    if not xs:              # |L| >= 1 at every frequency (ka >= 1 without lag): no margin
        return -math.pi, math.inf
    w = math.sqrt(max(xs))
    return math.atan2(kd * w, kp - ka * w * w) - math.atan(w * lag_s) - w * delay_s, w


def bandwidth_ratio(ka, kd, kp, lag_s, delay_s, margin_rad):
    """The largest r in (0, 1] whose loop ``(ka, r kd, r^2 kp)`` keeps ``margin_rad``
    (bisection: the margin falls as r grows, the crossover rising against the lag and delay)."""
    if phase_margin(ka, kd, kp, lag_s, delay_s)[0] >= margin_rad:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if phase_margin(ka, mid * kd, mid * mid * kp, lag_s, delay_s)[0] >= margin_rad:
            lo = mid
        else:
            hi = mid
    return max(lo, 1e-3)


def actuator_lag(vehicle):
    """[s] time constant of a differential thrust: the mean rotor time constant (two rotors
    spin up while two spin down)."""
    return 0.5 * (vehicle.tau_up + vehicle.tau_down)


def attitude_ratio(family, attitude_gains, vehicle, rate_hz):
    """``(r_a, margin [rad], crossover [rad/s])``: the attitude bandwidth ratio and the
    scheduled loop's margin and crossover (roll/pitch, the smaller ratio of the two)."""
    margin = math.radians(attitude_gains['schedule']['phase_margin_deg'])
    lag = actuator_lag(vehicle)
    delay = SAMPLE_DELAY_PERIODS / rate_hz
    ka, kd, kp = loop_gains(family, attitude_gains)
    ratios = [bandwidth_ratio(ka[i], kd[i], kp[i], lag, delay, margin) for i in range(2)]
    i = int(np.argmin(ratios))
    r = ratios[i]
    pm, wc = phase_margin(ka[i], r * kd[i], r * r * kp[i], lag, delay)
    return r, pm, wc


def position_ratio(name, position_gains, vehicle):
    """The position bandwidth ratio r_p (module doc)."""
    lag = position_gains['schedule']['inner_lag_s']
    if lag > 0:
        return min(1.0, REFERENCE_INNER_LAG_S / lag)
    r_a, att = _own_attitude(name, vehicle)
    return float(min(1.0, cascade_spare(FAMILY[name], position_gains, att) * r_a))


def cascade_spare(family, position_gains, attitude_gains):
    """How much faster than the attitude/position bandwidth ratio of algorithm.md P9 (5x) the
    configured fntsmc pair is (>= 1; 1.386 for the defaults, whose patch gains beta kappa1 are
    6.9x apart): the position loop keeps that spare while the attitude loop slows, so
    r_p = min(1, spare r_a) and the scheduled pair still meets P9. 1 for pid and se3."""
    if family != 'fntsmc':
        return 1.0
    from quad_fntsmc.core.fntsmc import CASCADE_RATIO, bandwidths
    pk1, pbk = bandwidths(position_gains['fntsmc'])
    ak1, abk = bandwidths(attitude_gains['fntsmc'])
    spare = min(ak1[:2].min() / pk1.max(), abk[:2].min() / pbk.max()) / CASCADE_RATIO
    return float(max(1.0, spare))


@functools.lru_cache(maxsize=256)
def _own_attitude(name, vehicle):
    """(r_a, validated default attitude gains) of controller ``name`` on ``vehicle`` at 500 Hz."""
    from quad_fntsmc.core.controllers import groups, load_default_gains
    att = validate_gains(groups(name, 'attitude'), load_default_gains(name)['attitude'])
    return attitude_ratio(FAMILY[name], att, vehicle, OWN_ATTITUDE_RATE_HZ)[0], att


def scale(family, half, gains, r):
    """A copy of the validated ``gains`` of one half with each scheduled gain times r^n."""
    out = {g: dict(v) for g, v in gains.items()}
    for (group, gain), n in EXPONENTS[family][half].items():
        if n == 'k2':
            n = 2.0 - np.asarray(gains[group]['rho'], float)
        value = np.asarray(gains[group][gain], float) * r ** np.asarray(n, float)
        out[group][gain] = float(value) if value.ndim == 0 else value
    return out


def apply(name, half, gains, vehicle, rate_hz):
    """``(effective gains, info)`` of one half of controller ``name``: the validated configured
    ``gains`` scheduled for ``vehicle`` (nominal) at ``rate_hz`` [Hz].

    ``info`` has ``ratio`` (r); the attitude half's also ``phase_margin_deg`` and
    ``crossover_rad_s`` of the scheduled roll/pitch loop, the position half's
    ``thrust_min_factor`` (:data:`THRUST_FLOOR_TWR`).
    """
    family = FAMILY[name]
    if not gains['schedule']['enabled']:
        return gains, {'ratio': 1.0}
    if half == 'attitude':
        r, pm, wc = attitude_ratio(family, gains, vehicle, rate_hz)
        info = {'ratio': r, 'phase_margin_deg': math.degrees(pm), 'crossover_rad_s': wc}
        return (gains if r == 1.0 else scale(family, half, gains, r)), info
    r = position_ratio(name, gains, vehicle)
    floor = min(1.0, THRUST_FLOOR_TWR / vehicle.thrust_to_weight)
    out = gains if r == 1.0 else scale(family, half, gains, r)
    if floor < 1.0:
        out = {g: dict(v) for g, v in out.items()}
        out['limits']['thrust_min'] = gains['limits']['thrust_min'] * floor
    return out, {'ratio': r, 'thrust_min_factor': floor}
