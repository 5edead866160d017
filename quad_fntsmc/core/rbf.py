"""Per-channel RBF neural network estimator of the lumped uncertainty F (algorithm.md 4).

One SISO net per channel (x, y, z, roll, pitch, yaw). Inputs are the normalised error and error
rate ``x = [e / c1, e_dot / c2]`` (c1 [m or rad], c2 [m/s or rad/s]); N Gaussian nodes

    h_j(x) = exp(-||x - c_j||^2 / (2 b^2)),   c_j = [cbar_j, cbar_j],  cbar = linspace(-1, 1, N)

(centres on the diagonal of the normalised input square, common width b); output
``F_hat = W^T h`` [m/s^2 or rad/s^2]. Update (algorithm.md 4, sigma-modification):

    W <- W + dt * Gamma * (h s - sigma_w W),   then ||W|| <= W_max (norm projection)

Sign: with e = actual - desired the channel obeys ``s_dot = u + F - ...`` and the control contains
``-F_hat``, so ``s_dot = (F - F_hat) - k1 s - ...``; with ``V = s^2/2 + W~^T W~/(2 Gamma)``,
``W~ = W* - W``, the term ``s W~^T h`` cancels only for ``W_dot = +Gamma h s`` (algorithm.md 3.6).
The opposite sign makes F_hat *add* to the error (test_rbf checks the sign on a double integrator).

The weights live in the owning controller's ``mem`` array: channel weights are
``mem[off : off + N]`` (zeros at reset). No arrays are allocated here.
"""

import math

import numba

from quad_fntsmc.core.mathutil import JIT

N_MAX = 25
"""Largest node count; each channel reserves N_MAX weight slots in ``mem``."""


@numba.njit(**JIT)
def basis(j, n, b, x1, x2):
    """Gaussian node j of n (centre cbar_j = -1 + 2 j/(n-1) on both inputs, width b) at x."""
    c = -1.0 + 2.0 * j / (n - 1)
    d1 = x1 - c
    d2 = x2 - c
    return math.exp(-(d1 * d1 + d2 * d2) / (2.0 * b * b))


@numba.njit(**JIT)
def output(e, e_dot, c1, c2, n, b, mem, off):
    """F_hat = W^T h(e/c1, e_dot/c2) (algorithm.md 4) for the weights mem[off:off+n]."""
    x1 = e / c1
    x2 = e_dot / c2
    f = 0.0
    for j in range(n):
        f += mem[off + j] * basis(j, n, b, x1, x2)
    return f


@numba.njit(**JIT)
def update(e, e_dot, s, dt, c1, c2, n, b, gamma, sigma_w, w_max, mem, off):
    """One step ``W += dt Gamma (h s - sigma_w W)`` then norm projection onto ||W|| <= w_max.

    ``s`` is the channel's sliding variable, dt [s]. Returns the new weight norm. The caller
    freezes adaptation (saturated channel, meas[ADAPT] == 0) simply by not calling this.
    """
    x1 = e / c1
    x2 = e_dot / c2
    nrm2 = 0.0
    for j in range(n):
        w = mem[off + j]
        w += dt * gamma * (basis(j, n, b, x1, x2) * s - sigma_w * w)
        mem[off + j] = w
        nrm2 += w * w
    nrm = math.sqrt(nrm2)
    if nrm > w_max:
        k = w_max / nrm
        for j in range(n):
            mem[off + j] *= k
        nrm = w_max
    return nrm


@numba.njit(**JIT)
def norm2(n, mem, off):
    """Sum of squared weights of one channel (for the logged weight norm)."""
    acc = 0.0
    for j in range(n):
        acc += mem[off + j] * mem[off + j]
    return acc
