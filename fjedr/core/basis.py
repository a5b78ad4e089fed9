"""Fourier basis of the function approximation technique (FAT), eqs. (11)-(12), (18)-(19).

The paper approximates every unknown entry of D_i, C_i, g_i and the residual
eta by a weighted sum of the first ``beta`` terms of a Fourier series in time
(section 5: "the five first terms of Fourier series")::

    z(t) = [1, sin(w t), cos(w t), sin(2 w t), cos(2 w t), ...]   (first beta terms)

z is dimensionless; ``omega`` (w) is the fundamental in rad/s.  The paper does
not print w; the default 0.4*pi rad/s is the frequency of its reference
theta_d = 1 - 0.5 sin(0.4 pi t), so one basis period equals one reference period.
"""
from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["fourier_basis", "fourier_basis_dot", "basis_at", "harmonics", "DEFAULT_BETA", "DEFAULT_OMEGA"]

DEFAULT_BETA = 5
"""Number of basis terms (paper, section 5)."""
DEFAULT_OMEGA = 0.4 * math.pi
"""Fundamental frequency of the basis in rad/s (the paper's reference frequency)."""


@functools.lru_cache(maxsize=64)
def harmonics(beta: int, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """Angular frequency and phase of every basis term, so that z = sin(kw*t + phase).

    Returns
    -------
    kw : ndarray, shape (beta,)
        [0, w, w, 2w, 2w, ...] in rad/s.
    phase : ndarray, shape (beta,)
        [pi/2, 0, pi/2, 0, pi/2, ...] in rad (cos x = sin(x + pi/2)).

    The arrays are cached and shared: do not modify them.
    """
    if isinstance(beta, bool) or not isinstance(beta, (int, np.integer)) or beta < 1:
        raise ValueError(f"beta must be an integer >= 1, got {beta!r}")
    if not (math.isfinite(omega) and omega > 0):
        raise ValueError(f"omega must be a finite number > 0 (rad/s), got {omega!r}")
    idx = np.arange(beta)
    kw = ((idx + 1) // 2) * float(omega)
    phase = np.where(idx % 2 == 1, 0.0, 0.5 * math.pi)
    kw.setflags(write=False)
    phase.setflags(write=False)
    return kw, phase


def fourier_basis(t: float, beta: int = DEFAULT_BETA, omega: float = DEFAULT_OMEGA) -> np.ndarray:
    """Basis vector z(t) of the first ``beta`` Fourier terms (dimensionless).

    Parameters
    ----------
    t : float
        Time in s.
    beta : int
        Number of terms (>= 1).
    omega : float
        Fundamental frequency w in rad/s.

    Returns
    -------
    z : ndarray, shape (beta,)
        [1, sin(w t), cos(w t), sin(2 w t), cos(2 w t), ...].
    """
    return basis_at(t, *harmonics(beta, float(omega)))


def basis_at(t, kw: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """z(t) of eq. (11) from the :func:`harmonics` ``(kw, phase)`` a controller keeps (the one formula of z).

    ``t`` in s, a number -> shape (beta,), or an array of shape (T,) -> shape (T, beta).
    The constant term is exactly 1.
    """
    z = np.sin(np.multiply.outer(t, kw) + phase)
    z[..., 0] = 1.0
    return z


def fourier_basis_dot(t: float, beta: int = DEFAULT_BETA, omega: float = DEFAULT_OMEGA) -> np.ndarray:
    """Time derivative dz/dt of :func:`fourier_basis`, in 1/s.

    [0, w cos(w t), -w sin(w t), 2w cos(2 w t), -2w sin(2 w t), ...]
    """
    kw, phase = harmonics(beta, float(omega))
    return kw * np.cos(kw * t + phase)
