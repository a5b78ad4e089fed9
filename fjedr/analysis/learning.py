"""The learning of g_hat as a linear internal-model loop (docs/derivation.md section 10).

With a sin/cos pair of the Fourier basis learning with one weight q, the law
dW/dt = -(1/q) z S of W_g gives g_hat_k(t) = -(1/q) int cos(k w (t - tau)) S(tau) dtau
(sin a sin b + cos a cos b = cos(a - b)): a linear time-invariant map with transfer
function -(1/q) s / (s^2 + (k w)^2), and -(1/q) / s for the constant term.  So the whole
W_g law is g_hat = -C(s) S with

    C(s) = c_0 / s + sum_{k >= 1} c_k s / (s^2 + (k w)^2),   c_k = 1 / q_k,

closed through the link loop with D_hat = C_hat = 0 and an ideal motor (theta_m = theta_md),
linearised at rest: S = -G(s) g_tilde, G(s) = (s + Lambda) / (D_i s^2 + K_D s + K_D Lambda + k_g),
k_g = d g_i / d theta.  The learning modes are the roots of 1 + G C = 0.
"""
from __future__ import annotations

import numpy as np

__all__ = ["learning_poles", "slowest_learning_decay"]

P = np.polynomial.polynomial


def learning_poles(gains, omega: float, D_i: float, K_D: float, Lambda: float, k_g: float = 0.0) -> np.ndarray:
    """Roots (1/s) of 1 + G(s) C(s) = 0 for learning gains c_k = 1/q_k of the harmonic orders k = 0, 1, ...

    ``gains[k]`` is the gain of order k (the constant term for k = 0, the pair sin/cos k omega t
    for k >= 1); D_i (s^2), K_D (s), Lambda (1/s) and k_g (rad/rad) as in the module docstring.
    """
    c = np.asarray(gains, float)
    if c.ndim != 1 or c.size < 1 or not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError(f"gains must be a list of finite numbers >= 0 (order 0, 1, ...), got {gains!r}")
    dens = [np.array([(k * omega) ** 2, 0.0, 1.0]) for k in range(1, c.size)]
    den_c = np.array([0.0, 1.0])
    for d in dens:
        den_c = P.polymul(den_c, d)
    num_c = np.zeros(1)
    for k in range(c.size):  # c_k times the product of the other factors of the denominator
        term = np.array([c[k]]) if k == 0 else P.polymul([0.0, c[k]], [0.0, 1.0])  # c_0 * 1 or c_k * s * s
        for j, d in enumerate(dens, start=1):
            if j != k:
                term = P.polymul(term, d)
        num_c = P.polyadd(num_c, term)
    num_g, den_g = np.array([Lambda, 1.0]), np.array([K_D * Lambda + k_g, K_D, D_i])
    char = P.polyadd(P.polymul(den_g, den_c), P.polymul(num_g, num_c))
    return np.roots(char[::-1])


def slowest_learning_decay(gains, omega: float, D_i: float, K_D: float, Lambda: float, k_g: float = 0.0) -> float:
    """-max Re of :func:`learning_poles` (1/s): the decay rate of the slowest learning mode (< 0: unstable)."""
    return float(-np.max(learning_poles(gains, omega, D_i, K_D, Lambda, k_g).real))
