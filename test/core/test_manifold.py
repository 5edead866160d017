"""Numbers for the C1-patched nonsingular manifold (algorithm.md 2.3-2.4) and its time bounds."""

import math
import pathlib

import numpy as np
import pytest
import yaml

from quad_fntsmc.core import fntsmc as F
from quad_fntsmc.core import layout as L
from quad_fntsmc.core.gains import validate_gains
from quad_fntsmc.core.manifold import (kappa, reaching_time_bound, sliding_time, surface, theta,
                                       theta_prime)
from quad_fntsmc.core.vehicle import VehicleParams

ALPHA = 5.0 / 7.0
SIGMA = 0.05
YAML = pathlib.Path(__file__).resolve().parents[2] / 'config' / 'gains_fntsmc.yaml'


def test_kappa_formulas_numbers():
    k1, k2 = kappa(ALPHA, SIGMA)
    assert k1 == pytest.approx((2 - ALPHA) * SIGMA ** (ALPHA - 1), rel=1e-15)
    assert k2 == pytest.approx((ALPHA - 1) * SIGMA ** (ALPHA - 2), rel=1e-15)
    # hand values: sigma^(alpha-1) = 0.05^(-2/7) = 2.35270...
    assert k1 == pytest.approx(1.2857142857142858 * 0.05 ** (-2.0 / 7.0), rel=1e-14)
    assert k1 == pytest.approx(3.025989, rel=1e-6)
    assert k2 == pytest.approx(-13.448839, rel=1e-6)
    # alpha -> 1 degenerates to the linear surface: kappa1 = 1, kappa2 = 0
    assert kappa(1.0, 0.3) == pytest.approx((1.0, 0.0), abs=1e-15)


@pytest.mark.parametrize('alpha,sigma', [(ALPHA, SIGMA), (0.6, 0.02), (0.9, 1.0), (0.51, 1e-3)])
def test_theta_c1_at_plus_minus_sigma(alpha, sigma):
    k1, k2 = kappa(alpha, sigma)
    for sgn in (1.0, -1.0):
        e = sgn * sigma
        patch_val = k1 * e + k2 * e * abs(e)
        term_val = math.copysign(abs(e) ** alpha, e)
        assert abs(patch_val - term_val) <= 1e-12 * max(1.0, abs(term_val))
        patch_slope = k1 + 2 * k2 * abs(e)
        term_slope = alpha * abs(e) ** (alpha - 1)
        assert abs(patch_slope - term_slope) <= 1e-12 * max(1.0, term_slope)
        # the implementation is continuous across the switch
        inside = theta(math.nextafter(e, 0.0), alpha, sigma)
        assert abs(inside - theta(e, alpha, sigma)) <= 1e-12 * max(1.0, abs(term_val))
        assert abs(theta_prime(math.nextafter(e, 0.0), alpha, sigma)
                   - theta_prime(e, alpha, sigma)) <= 1e-10 * term_slope
    # theta'' jumps at sigma: patch 2 kappa2, terminal alpha(alpha-1) sigma^(alpha-2)
    h = sigma * 1e-4
    dd_in = (theta_prime(sigma - h, alpha, sigma) - theta_prime(sigma - 2 * h, alpha, sigma)) / h
    dd_out = (theta_prime(sigma + 2 * h, alpha, sigma) - theta_prime(sigma + h, alpha, sigma)) / h
    assert dd_in == pytest.approx(2 * k2, rel=1e-6)
    assert dd_out == pytest.approx(alpha * (alpha - 1) * sigma ** (alpha - 2), rel=1e-3)
    jump = (alpha - 1) * (alpha - 2) * sigma ** (alpha - 2)
    assert dd_out - dd_in == pytest.approx(jump, rel=1e-3)
    assert abs(jump) > 0.1 * abs(k2)


def test_theta_odd_monotone_and_bounded_slope():
    es = np.concatenate([np.linspace(-3, 3, 2001), np.geomspace(1e-12, 10, 200)])
    bound = (2 - ALPHA) * SIGMA ** (ALPHA - 1)
    for e in es:
        assert theta(-e, ALPHA, SIGMA) == -theta(e, ALPHA, SIGMA)
        d = theta_prime(e, ALPHA, SIGMA)
        assert 0.0 < d <= bound * (1 + 1e-12)
        assert theta(e, ALPHA, SIGMA) * e >= 0.0
    # inside the band theta(e)/e = kappa1 + kappa2 |e| >= sigma^(alpha-1) (algorithm.md 2.3),
    # and the slope stays >= alpha sigma^(alpha-1)
    for e in np.linspace(1e-6, SIGMA, 101):
        assert theta(e, ALPHA, SIGMA) / e >= SIGMA ** (ALPHA - 1) * (1 - 1e-12)
        assert theta_prime(e, ALPHA, SIGMA) >= ALPHA * SIGMA ** (ALPHA - 1) * (1 - 1e-12)
    assert theta_prime(0.0, ALPHA, SIGMA) == pytest.approx(bound, rel=1e-15)
    assert theta(1.0, ALPHA, SIGMA) == 1.0
    assert theta(-8.0, 1.0 / 3.0 + 0.5, 0.1) == pytest.approx(-(8.0 ** (5.0 / 6.0)), rel=1e-14)


@pytest.mark.parametrize('e', [0.0, -0.0, 5e-324, -5e-324, 1e-310, 1e-300, -1e-300, 1e-20,
                               1e300, -1e300, 1.7e308])
def test_no_nan_inf_at_extremes(e):
    for ed in (0.0, 1.0, -3.0):
        s = surface(e, ed, ALPHA, 1.5, SIGMA)
        assert math.isfinite(s)
        assert math.isfinite(theta(e, ALPHA, SIGMA))
        d = theta_prime(e, ALPHA, SIGMA)
        assert math.isfinite(d) and d > 0.0
    if abs(e) < SIGMA:
        assert theta(e, ALPHA, SIGMA) == pytest.approx(kappa(ALPHA, SIGMA)[0] * e, abs=1e-300)


def test_time_bound_formulas_numbers():
    # t_r = ln(1 + k1 |s0|^(1-rho)/k2)/(k1 (1-rho)) with k1 = 2, k2 = 1, rho = 0.5, s0 = 1.5
    assert reaching_time_bound(1.5, 2.0, 1.0, 0.5) == pytest.approx(
        math.log(1 + 2 * math.sqrt(1.5)) / 1.0, rel=1e-15)
    assert reaching_time_bound(1.5, 2.0, 1.0, 0.5) == pytest.approx(1.23823, rel=1e-5)
    assert reaching_time_bound(0.0, 2.0, 1.0, 0.5) == 0.0
    # t_s = (|e|^(1-alpha) - sigma^(1-alpha)) / (beta (1-alpha)); from 1 m with beta = 1.5
    ts = sliding_time(1.0, ALPHA, 1.5, SIGMA)
    assert ts == pytest.approx((1 - SIGMA ** (2 / 7)) / (1.5 * 2 / 7), rel=1e-14)
    assert ts == pytest.approx(1.34192, rel=1e-5)  # algorithm.md 5.2: "~1.3 s"
    assert sliding_time(0.01, ALPHA, 1.5, SIGMA) == 0.0


def _position_params(enabled=0, rho=None):
    y = yaml.safe_load(YAML.read_text())['position']
    y['rbfnn']['enabled'] = enabled
    if rho is not None:
        y['fntsmc']['rho'] = rho
    g = validate_gains(F.POSITION_GROUPS, y)
    return F.pack_position(g, VehicleParams()), g


@pytest.mark.parametrize('rho,tight', [(0.5, 0.5), (None, 0.3)])
@pytest.mark.parametrize('axis,e0', [(0, 1.0), (1, -0.8), (2, 1.0), (2, -1.5), (0, 0.3)])
def test_double_integrator_reaches_sigma_band_within_bound(axis, e0, rho, tight):
    """ë = u_p exactly (point mass, exact model, network off): |e| < sigma within t_r + t_s.

    Start at rest with error e0 on one axis, so s0 = beta theta(e0) and |e| <= |e0| during the
    reaching phase (e_dot starts at 0 and keeps the sign that shrinks e), hence
    T = t_r(s0) + t_s(|e0|) bounds the time to the sigma band. dt = 1e-4 s, ZOH exact integration.
    With table 5.2's rho = 0.5 the bound is tight (reached after >= 50 % of it); with the
    default rho it is looser (the reaching bound grows like 1/(1 - rho)).
    """
    params, g = _position_params(0, rho)
    al = g['fntsmc']['alpha'][axis]
    be = g['fntsmc']['beta'][axis]
    sg = g['fntsmc']['sigma'][axis]
    s0 = be * theta(e0, al, sg)
    bound = (reaching_time_bound(s0, g['fntsmc']['k1'][axis], g['fntsmc']['k2'][axis],
                                 g['fntsmc']['rho'][axis]) + sliding_time(e0, al, be, sg))
    mem = np.zeros(F.POSITION_MEM_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[9] = 1.0
    meas[L.ADAPT] = 1.0
    ref = np.zeros(L.REF_SIZE)
    ref[0:3] = [0.0, 0.0, 2.0]
    p = np.array([0.0, 0.0, 2.0])
    p[axis] += e0
    v = np.zeros(3)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    dt = 1e-4
    t_in = None
    for k in range(int(3 * bound / dt)):
        meas[0:3] = p
        meas[3:6] = v
        F.position_step(dt, meas, ref, params, mem, attsp, pinfo)
        assert pinfo[L.PI_SAT] == 0.0
        u = pinfo[L.PI_UP]
        p += v * dt + 0.5 * u * dt * dt
        v += u * dt
        if t_in is None and abs(p[axis] - ref[axis]) < sg:
            t_in = (k + 1) * dt
    assert t_in is not None
    assert t_in <= 1.05 * bound
    assert t_in >= tight * bound    # the bound is not vacuous
    # once inside the band it stays there, and e decays further (exponential patch)
    assert abs(p[axis] - ref[axis]) < 0.2 * sg
