"""Numbers for the per-channel RBFNN (algorithm.md 4): basis, update sign, projection, learning."""

import math
import pathlib

import numpy as np
import pytest
import yaml

from quad_fntsmc.core import fntsmc as F
from quad_fntsmc.core import layout as L
from quad_fntsmc.core import rbf
from quad_fntsmc.core.gains import validate_gains
from quad_fntsmc.core.vehicle import VehicleParams

YAML = pathlib.Path(__file__).resolve().parents[2] / 'config' / 'gains_fntsmc.yaml'


def test_basis_numbers():
    # 5 nodes, b = 1, centres -1, -0.5, 0, 0.5, 1 on the diagonal: h_j(0) = exp(-c_j^2)
    h = [rbf.basis(j, 5, 1.0, 0.0, 0.0) for j in range(5)]
    assert h == pytest.approx([math.exp(-1), math.exp(-0.25), 1.0, math.exp(-0.25), math.exp(-1)],
                              rel=1e-15)
    # x = (1, -1): distance^2 to centre c is (1-c)^2 + (1+c)^2 = 2 + 2c^2
    assert rbf.basis(4, 5, 0.5, 1.0, -1.0) == pytest.approx(math.exp(-4.0 / 0.5), rel=1e-15)


def test_output_and_single_update_numbers():
    mem = np.zeros(30)
    off = 3
    # one step from W = 0: W_j = dt Gamma h_j s (positive sign: F_hat follows s)
    nrm = rbf.update(0.0, 0.0, 0.5, 0.01, 1.0, 1.0, 5, 1.0, 20.0, 0.0, 100.0, mem, off)
    h = np.array([rbf.basis(j, 5, 1.0, 0.0, 0.0) for j in range(5)])
    assert mem[off:off + 5] == pytest.approx(0.01 * 20.0 * 0.5 * h, rel=1e-15)
    assert nrm == pytest.approx(0.1 * np.linalg.norm(h), rel=1e-14)
    assert mem[:off].tolist() == [0.0] * 3 and not mem[off + 5:].any()
    f = rbf.output(0.0, 0.0, 1.0, 1.0, 5, 1.0, mem, off)
    assert f == pytest.approx(0.1 * float(h @ h), rel=1e-14) and f > 0.0
    # leakage only (s = 0): W <- W (1 - dt Gamma sigma_w)
    w0 = mem[off:off + 5].copy()
    rbf.update(0.0, 0.0, 0.0, 0.01, 1.0, 1.0, 5, 1.0, 20.0, 0.5, 100.0, mem, off)
    assert mem[off:off + 5] == pytest.approx(w0 * (1 - 0.01 * 20.0 * 0.5), rel=1e-14)


def test_norm_projection():
    mem = np.zeros(25)
    nrm = rbf.update(0.1, -0.2, 1e6, 0.01, 1.0, 1.0, 7, 1.0, 200.0, 0.0, 3.0, mem, 0)
    assert nrm == 3.0
    assert np.linalg.norm(mem[:7]) == pytest.approx(3.0, rel=1e-14)
    assert rbf.norm2(7, mem, 0) == pytest.approx(9.0, rel=1e-14)


def _params(enabled=1, rho=0.5, **rb):
    """Position params from the YAML with the law's constants these tests derive numbers from
    pinned: rho (table 5.2's 0.5) and no adaptation normalisation (s_norm huge) unless given."""
    y = yaml.safe_load(YAML.read_text())['position']
    y['rbfnn']['enabled'] = enabled
    y['rbfnn']['s_norm'] = 1e5
    y['fntsmc']['rho'] = rho
    y['rbfnn'].update(rb)
    g = validate_gains(F.POSITION_GROUPS, y)
    return F.pack_position(g, VehicleParams())


def _point_mass(params, dist, t_end, dt=1e-3, p0=(0.0, 0.0, 2.0), ref_fn=None, adapt=1.0,
                flip=False):
    """ë = u_p + d(t) (3-axis double integrator) closed by position_step; returns logs.

    ``flip`` runs the mirrored update W_dot = -Gamma (h s + sigma_w W) (packed Gamma and sigma_w
    negated behind the validator's back), used to show that the sign matters.
    """
    if flip:
        params = params.copy()
        params[F.R_GAM:F.R_GAM + 3] *= -1.0
        params[F.R_SIGW:F.R_SIGW + 3] *= -1.0
    mem = np.zeros(F.POSITION_MEM_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[9] = 1.0
    meas[L.ADAPT] = adapt
    ref = np.zeros(L.REF_SIZE)
    ref[0:3] = [0.0, 0.0, 2.0]
    p = np.array(p0, float)
    v = np.zeros(3)
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    n = int(round(t_end / dt))
    ts, fh, dd, err, wn = [], [], [], [], []
    for k in range(n):
        t = k * dt
        if ref_fn is not None:
            ref_fn(t, ref)
        meas[0:3] = p
        meas[3:6] = v
        F.position_step(dt, meas, ref, params, mem, attsp, pinfo)
        d = dist(t)
        u = pinfo[L.PI_UP] + d
        p += v * dt + 0.5 * u * dt * dt
        v += u * dt
        ts.append(t)
        fh.append(pinfo[L.PI_FHAT].copy())
        dd.append(d)
        err.append(p - ref[0:3])
        wn.append(pinfo[L.PI_WNORM])
    return np.array(ts), np.array(fh), np.array(dd), np.array(err), np.array(wn), mem


D_CONST = np.array([0.8, -0.5, 1.0])


# estimator-test gains: fast learning, no leakage (the defaults trade F_hat accuracy for
# robustness of the full cascade: Gamma = 20, sigma_w = 0.05, see the leakage test below)
FAST = dict(gamma=[200.0] * 3, sigma_w=[0.0] * 3)


def test_learns_constant_disturbance():
    """Constant d = (0.8, -0.5, 1.0) m/s^2 from t = 0 (Gamma = 200, sigma_w = 0): |F_hat - d| <=
    10 % |d| on every axis after a settling time of 5 s; position error 4x below network off."""
    t, fh, d, err, wn, _ = _point_mass(_params(1, **FAST), lambda t: D_CONST, 15.0)
    late = t >= 5.0
    rel = np.abs(fh[late] - d[late]) / np.abs(d[late])
    assert rel.max() <= 0.10
    assert rel[-1].max() <= 0.01
    _, _, _, err_off, _, _ = _point_mass(_params(0), lambda t: D_CONST, 15.0)
    assert np.all(np.abs(err[late]).max(axis=0) < 0.25 * np.abs(err_off[late]).max(axis=0))
    assert 0.0 < wn[-1] < 30.0


def test_learns_sinusoidal_disturbance():
    """d = (0.8 sin 0.8t, 0.8 cos 0.8t, 0.5 sin t) m/s^2 (algorithm.md 6.2), Gamma = 200,
    sigma_w = 0: after 5 s settling, |F_hat - d| <= 10 % of the amplitude on every axis."""
    amp = np.array([0.8, 0.8, 0.5])

    def dist(t):
        return np.array([0.8 * math.sin(0.8 * t), 0.8 * math.cos(0.8 * t), 0.5 * math.sin(t)])
    t, fh, d, err, _, _ = _point_mass(_params(1, **FAST), dist, 20.0)
    late = t >= 5.0
    worst = np.abs(fh[late] - d[late]).max(axis=0) / amp
    assert np.all(worst <= 0.10), worst
    assert np.abs(err[late]).max() < 1e-3    # [m]


def test_default_gains_leakage_equilibrium():
    """Default gains (sigma_w = 0.05): F_hat settles where the sigma-mod leakage balances the
    learning, ``W = h s / sigma_w`` so ``F_hat = |h|^2 s / sigma_w`` and ``d - F_hat = k1 s +
    k2 s^rho`` (s, e ~ 0, |h(0)|^2 = 1 + 2 e^-0.5 + 2 e^-2). Predicted and simulated agree to 3 %;
    the bias is ~20 % of d, the price of leakage."""
    t, fh, d, err, _, _ = _point_mass(_params(1), lambda t: D_CONST, 30.0)
    from scipy.optimize import brentq
    h2 = 1 + 2 * math.exp(-0.5) + 2 * math.exp(-2.0)
    for i, di in enumerate(D_CONST):
        f = lambda s: h2 * s / 0.05 + 2.0 * s + 1.0 * math.copysign(abs(s) ** 0.5, s) - di
        s = brentq(f, -abs(di), abs(di))
        pred = h2 * s / 0.05
        assert fh[-1, i] == pytest.approx(pred, rel=0.03)
        assert 0.15 < 1 - fh[-1, i] / di < 0.25


def test_update_sign_matters():
    """With the mirrored update (W_dot = -Gamma h s) the estimate runs away from d instead."""
    t, fh, d, err, wn, _ = _point_mass(_params(1), lambda t: D_CONST, 10.0, flip=True)
    late = t >= 5.0
    assert np.all(np.sign(fh[-1]) == -np.sign(D_CONST))   # estimate has the wrong sign
    assert np.abs(err[late]).max() > 0.2                  # and the error grows
    assert wn[-1] > 20.0                                  # weights run towards W_max = 30


def test_adapt_flag_zero_freezes():
    params = _params(1)
    *_, mem = _point_mass(params, lambda t: D_CONST, 1.0, adapt=0.0)
    assert not mem[F.M_W:F.M_QPREV].any()          # the weights (the feed-forward slots follow)


def test_clamped_channel_freezes():
    """A 10 m step in x clamps u_p horizontally (tilt limit): x and y nets do not learn, z does."""
    params = _params(1)
    mem = np.zeros(F.POSITION_MEM_SIZE)
    meas = np.zeros(L.MEAS_SIZE)
    meas[9] = 1.0
    meas[L.ADAPT] = 1.0
    meas[0] = 10.0
    meas[2] = 1.9
    ref = np.zeros(L.REF_SIZE)
    ref[2] = 2.0
    attsp = np.zeros(L.ATTSP_SIZE)
    pinfo = np.zeros(L.PINFO_SIZE)
    F.position_step(0.01, meas, ref, params, mem, attsp, pinfo)
    assert pinfo[L.PI_SAT] == 1.0
    n = rbf.N_MAX
    assert not mem[F.M_W:F.M_W + 2 * n].any()
    assert mem[F.M_W + 2 * n:F.M_W + 3 * n].any()
