"""The C1-patched nonsingular fast terminal sliding manifold, per scalar channel (algorithm.md 2).

Seed eq. (8): ``s = e_dot + beta * theta(e)`` with ``e = X1 - X1d`` [m or rad] and
``e_dot = X2 - X1d_dot`` [m/s or rad/s]. The switch function (seed eq. 9, algorithm.md 2.3) is

    theta(e) = e^[alpha] = |e|^alpha sign(e)            if |e| >= sigma
    theta(e) = kappa1 e + kappa2 e |e|                  if |e| <  sigma

with the *derived* coefficients (algorithm.md 2.3, value and slope match at e = +-sigma)

    kappa1 = (2 - alpha) sigma^(alpha - 1),   kappa2 = (alpha - 1) sigma^(alpha - 2).

``e |e|`` (= e^[2]), not ``e^2``: the seed's ``kappa2 X~^2`` is a dropped bracket (P4, P11); with
``e |e|`` theta is odd and C1 at both +sigma and -sigma (theta'' jumps there).

Implementation choice (algorithm.md 2.4, [PROPOSED]): the exact test ``s_bar == 0`` of eq. (9) is
dropped - it is never exactly true in floating point - and the branch is selected on
``|e| >= sigma`` only. Consequence: inside the sigma-band the sliding dynamics are exponential (rate >= beta
sigma^(alpha-1)) instead of exactly finite-time, i.e. "practical" finite time. The singular factor
``|e|^(alpha-1)`` is evaluated only for ``|e| >= sigma > 0`` (P3), so theta' is bounded by
``(2 - alpha) sigma^(alpha - 1)`` and finite for every finite e (including 0, denormals, 1e300).
"""

import math

import numba

from quad_fntsmc.core.mathutil import JIT, sig


@numba.njit(**JIT)
def kappa(alpha, sigma):
    """Patch coefficients (kappa1, kappa2) of algorithm.md 2.3 from alpha (-) and sigma [unit of e].

    ``kappa1 = (2 - alpha) sigma^(alpha-1)`` [unit^(alpha-1)], ``kappa2 = (alpha - 1)
    sigma^(alpha-2)`` [unit^(alpha-2)]: solve ``k1 s + k2 s^2 = s^alpha`` and ``k1 + 2 k2 s =
    alpha s^(alpha-1)`` at s = sigma. Derived, never tuned.
    """
    return (2.0 - alpha) * sigma ** (alpha - 1.0), (alpha - 1.0) * sigma ** (alpha - 2.0)


@numba.njit(**JIT)
def theta_k(e, alpha, sigma, kap1, kap2):
    """theta(e) of seed eq. (9) (algorithm.md 2.3) with precomputed kappas; odd, C1.

    Units: ``e^alpha`` in [unit of e]^alpha (the patch has the same unit through the kappas).
    """
    if abs(e) >= sigma:
        return sig(e, alpha)
    return kap1 * e + kap2 * e * abs(e)


@numba.njit(**JIT)
def theta_prime_k(e, alpha, sigma, kap1, kap2):
    """theta'(e) of algorithm.md 2.4: ``alpha |e|^(alpha-1)`` if |e| >= sigma else ``kappa1 + 2
    kappa2 |e|``. Bounded: 0 < theta' <= (2 - alpha) sigma^(alpha-1); |e|^(alpha-1) is never
    evaluated for |e| < sigma (P3)."""
    a = abs(e)
    if a >= sigma:
        return alpha * a ** (alpha - 1.0)
    return kap1 + 2.0 * kap2 * a


@numba.njit(**JIT)
def theta(e, alpha, sigma):
    """theta(e) of seed eq. (9) / algorithm.md 2.3 (kappas derived from alpha, sigma)."""
    k1, k2 = kappa(alpha, sigma)
    return theta_k(e, alpha, sigma, k1, k2)


@numba.njit(**JIT)
def theta_prime(e, alpha, sigma):
    """theta'(e) of algorithm.md 2.4 (kappas derived from alpha, sigma); bounded."""
    k1, k2 = kappa(alpha, sigma)
    return theta_prime_k(e, alpha, sigma, k1, k2)


@numba.njit(**JIT)
def surface(e, e_dot, alpha, beta, sigma):
    """Sliding variable ``s = e_dot + beta theta(e)`` (seed eq. 8) [unit of e per second]."""
    return e_dot + beta * theta(e, alpha, sigma)


def reaching_time_bound(s0, k1, k2, rho):
    """Reaching time [s] of ``s_dot = -k1 s - k2 s^[rho]`` from s(0)=s0 (algorithm.md 3.2).

    ``t_r = ln(1 + k1 |s0|^(1-rho) / k2) / (k1 (1 - rho))`` (exact for that reaching law, a bound
    when the lumped term is compensated up to a residual that the gains dominate).
    """
    return math.log1p(k1 * abs(s0) ** (1.0 - rho) / k2) / (k1 * (1.0 - rho))


def sliding_time(e, alpha, beta, sigma):
    """Time [s] to slide on s = 0 from |e| down to the sigma band (algorithm.md 3.6).

    ``t_s = (|e|^(1-alpha) - sigma^(1-alpha)) / (beta (1 - alpha))`` for |e| > sigma, else 0.
    """
    a = abs(e)
    if a <= sigma:
        return 0.0
    return (a ** (1.0 - alpha) - sigma ** (1.0 - alpha)) / (beta * (1.0 - alpha))
