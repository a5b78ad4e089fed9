"""Fixed-step integration of one plant over one communication interval.

The voltage (and the disturbance) are held constant over the interval, as a
zero-order hold or a co-simulation master does.  The scheme is the fourth-order
exponential time-differencing Runge-Kutta method (ETDRK4, Cox & Matthews) with a
constant linear part:

    dx/dt = A x + N(x),   A = df/dx at rest (theta = 0, no current),
    N(x) = f(x, u, phi) - A x.

Why: the stiff parts of an FJEDR are linear.  The electrical pole -Ra/La (69 us on
the Quanser SRV02) and the motor/spring coupling of eqs. (2)-(3) enter ``A``
exactly and are integrated by the matrix exponential, whatever the step.  What is
left in N is the rigid-body nonlinearity (gravity, the variation of D(theta),
Coriolis), which is slow.  So the substep is set by the flexible mode, not by
La/Ra: ``h <= SUBSTEP_PER_PERIOD * 2 pi / omega_max`` where omega_max is the largest
modulus among the eigenvalues of A that are not the electrical poles (and is at
most the communication interval).  A classical RK4 would instead need
h < 2.8 La/Ra for stability alone.

The phi-functions e^{hA}, phi_1..phi_3 are computed once per substep length by
one matrix exponential of an augmented matrix and cached.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from .plant import Plant, sat

__all__ = ["Integrator", "SUBSTEP_PER_PERIOD", "jacobian"]

SUBSTEP_PER_PERIOD = 1.0 / 40.0
"""Substep as a fraction of the shortest non-electrical period 2 pi / omega_max."""


def jacobian(f, x0, eps: float = 1e-6):
    """Central finite-difference Jacobian of f at x0 (exact to rounding where f is linear)."""
    x0 = np.asarray(x0, float)
    cols = []
    for j in range(x0.size):
        dx = np.zeros_like(x0)
        dx[j] = eps
        cols.append((f(x0 + dx) - f(x0 - dx)) / (2 * eps))
    return np.array(cols).T


def _phi_functions(hA):
    """e^{hA}, phi_1(hA), phi_2(hA), phi_3(hA) from one exponential of a block matrix."""
    m = hA.shape[0]
    M = np.zeros((4 * m, 4 * m))
    M[:m, :m] = hA
    eye = np.eye(m)
    M[:m, m:2 * m] = eye
    M[m:2 * m, 2 * m:3 * m] = eye
    M[2 * m:3 * m, 3 * m:] = eye
    E = expm(M)
    return E[:m, :m], E[:m, m:2 * m], E[:m, 2 * m:3 * m], E[:m, 3 * m:]


class Integrator:
    """ETDRK4 integrator of a :class:`~fjedr.plant.Plant` over communication intervals."""

    def __init__(self, plant: Plant, substep_per_period: float = SUBSTEP_PER_PERIOD):
        self.plant = plant
        n = plant.n
        zero_u = np.zeros(n)
        self.A = jacobian(lambda x: plant.rhs(x, zero_u), np.zeros(5 * n))
        eig = np.linalg.eigvals(self.A)
        electrical = np.sort(np.abs(eig))[-n:]           # the n fastest poles are the -Ra/La ones
        slow = np.abs(eig)[np.abs(eig) < electrical.min() * (1 - 1e-9)]
        self.omega_max = float(slow.max()) if slow.size else 1.0
        self.h_max = substep_per_period * 2 * math.pi / self.omega_max
        self._cache: dict[float, tuple] = {}

    def substeps(self, dt: float) -> int:
        """Number of equal substeps used for an interval of length dt (s)."""
        return max(1, math.ceil(dt / self.h_max - 1e-9))

    def _coefficients(self, h: float):
        c = self._cache.get(h)
        if c is None:
            E, p1, p2, p3 = _phi_functions(h * self.A)
            E2, q1, _, _ = _phi_functions(0.5 * h * self.A)
            c = (E, E2, 0.5 * h * q1, h * (p1 - 3 * p2 + 4 * p3), 2 * h * (p2 - 2 * p3), h * (4 * p3 - p2))
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[h] = c
        return c

    def step(self, x, dt: float, u, phi=0.0):
        """State after ``dt`` seconds from ``x`` with voltage command ``u`` held (saturated here, eq. 4)."""
        x = np.asarray(x, float)
        if dt <= 0:
            return x.copy()
        ua = sat(np.asarray(u, float), self.plant.u_max)
        phi = np.asarray(phi, float)
        m = self.substeps(dt)
        E, E2, Q, F1, F2, F3 = self._coefficients(dt / m)
        A, rhs = self.A, self.plant.rhs

        def N(y):
            return rhs(y, ua, phi) - A @ y

        for _ in range(m):
            Nx = N(x)
            a = E2 @ x + Q @ Nx
            Na = N(a)
            b = E2 @ x + Q @ Na
            Nb = N(b)
            c = E2 @ a + Q @ (2 * Nb - Nx)
            Nc = N(c)
            x = E @ x + F1 @ Nx + F2 @ (Na + Nb) + F3 @ Nc
        return x
