"""Fixed-step integration of one plant over one communication interval.

The voltage (and the disturbance) are held constant over the interval, as a
zero-order hold or a co-simulation master does.  The scheme is the fourth-order
exponential time-differencing Runge-Kutta method (ETDRK4, Cox & Matthews) with a
constant linear part:

    dx/dt = A x + N(x),   A = df/dx at rest (theta = 0, no current),
    N(x) = f(x, u, phi) - A x.

Why: the stiff parts of an FJEDR are linear.  The electrical pole -Ra/La (69 us on
the Quanser SRV02) and the motor/spring coupling of eqs. (2)-(3) enter ``A``
exactly and are integrated by the matrix exponential, whatever the step.  In fact
eqs. (2)-(3) and d(theta)/dt = dtheta are linear with constant coefficients, so N is
zero in every row but the link accelerations of eq. (1); the held voltage and
disturbance are a constant forcing b, integrated exactly (h phi_1(hA) b).  What is
left in N is the rigid-body nonlinearity (gravity, the variation of D(theta),
Coriolis), which is slow.  So the substep is set by the flexible mode, not by
La/Ra: ``h <= SUBSTEP_PER_PERIOD * 2 pi / omega_max`` where omega_max is the largest
modulus among the eigenvalues of A that are not the n electrical poles (and h is at
most the communication interval).  A classical RK4 would instead need
h < 2.8 La/Ra for stability alone.

The phi-functions e^{hA}, phi_1..phi_3 are computed once per substep length by
one matrix exponential of an augmented matrix and cached.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from .plant import Plant

__all__ = ["Integrator", "SUBSTEP_PER_PERIOD", "jacobian", "linear_part"]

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


def linear_part(plant: Plant) -> np.ndarray:
    """A of dx/dt = A x + N(x): eqs. (2)-(3) exactly, eq. (1) linearised at rest (theta = 0).

    Only the link-acceleration rows (eq. 1) are approximate; N makes up the difference.
    """
    n = plant.n
    J, K, r, La = plant.J, plant.K, plant.r, plant.La
    A = np.zeros((5 * n, 5 * n))
    th, dth, thm, dthm, ia = (slice(b * n, (b + 1) * n) for b in range(5))
    eye = np.eye(n)
    A[th, dth] = eye
    A[thm, dthm] = eye

    def accel(y):
        return plant.link_acceleration(y[:n], y[n:2 * n], K * (r * y[2 * n:3 * n] - y[:n]))

    A[dth, :3 * n] = jacobian(accel, np.zeros(3 * n))
    A[dthm, th] = np.diag(r * K / J)
    A[dthm, thm] = np.diag(-r * r * K / J)
    A[dthm, dthm] = np.diag(-plant.B / J)
    A[dthm, ia] = np.diag(plant.Km / J)
    A[ia, dthm] = np.diag(-plant.Kb / La)
    A[ia, ia] = np.diag(-plant.Ra / La)
    return A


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
        self.A = linear_part(plant)
        eig = np.linalg.eigvals(self.A)
        electrical = np.sort(np.abs(eig))[-n:]           # the n fastest poles are the -Ra/La ones
        slow = np.abs(eig)[np.abs(eig) < electrical.min() * (1 - 1e-9)]
        self.omega_max = float(slow.max()) if slow.size else 1.0
        self.h_max = substep_per_period * 2 * math.pi / self.omega_max
        self._link = slice(n, 2 * n)
        self._A_link = self.A[self._link].copy()
        self._cache: dict[float, tuple] = {}
        self._plans: dict[float, tuple] = {}
        self._neg_u_max = -plant.u_max

    def substeps(self, dt: float) -> int:
        """Number of equal substeps used for an interval of length dt (s)."""
        return max(1, math.ceil(dt / self.h_max - 1e-9))

    def _coefficients(self, h: float):
        c = self._cache.get(h)
        if c is None:
            E, p1, p2, p3 = _phi_functions(h * self.A)
            E2, q1, _, _ = _phi_functions(0.5 * h * self.A)
            Q = 0.5 * h * q1
            F1, F2, F3 = h * (p1 - 3 * p2 + 4 * p3), 2 * h * (p2 - 2 * p3), h * (4 * p3 - p2)
            L = self._link
            # columns acting on the link-acceleration residual, and the constant-forcing maps
            c = (E, E2, Q[:, L], F1[:, L], F2[:, L], F3[:, L], Q, h * p1)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[h] = c
        return c

    def _plan(self, dt: float):
        """(substep count, coefficients, forcing maps) for an interval dt, cached per dt."""
        plan = self._plans.get(dt)
        if plan is None:
            m = self.substeps(dt)
            E, E2, Ql, F1l, F2l, F3l, Q, Hp1 = self._coefficients(dt / m)
            # b is zero but in the current rows: only those columns of Q and h phi_1 act on it
            i_a = slice(4 * self.plant.n, None)
            plan = (m, (E, E2, Ql, F1l, F2l, F3l), Q[:, i_a], Hp1[:, i_a])
            if len(self._plans) > 64:
                self._plans.clear()
            self._plans[dt] = plan
        return plan

    def residual(self, y):
        """N(y) in the link-acceleration rows: eq. (1) minus its linear part ``A[dtheta rows] @ y``."""
        plant, n = self.plant, self.plant.n
        th = y[:n]
        tau_s = plant.K * (plant.r * y[2 * n:3 * n] - th)
        return plant.link_acceleration(th, y[n:2 * n], tau_s) - self._A_link.dot(y)

    def step(self, x, dt: float, u, phi=0.0):
        """State after ``dt`` seconds from ``x`` with voltage command ``u`` held (saturated here, eq. 4).

        ``M.dot(v)`` is ``M @ v`` (the same BLAS call) with less dispatch overhead.
        """
        x = np.asarray(x, float)
        if dt <= 0:
            return x.copy()
        plant = self.plant
        m, (E, E2, Ql, F1l, F2l, F3l), Q_ia, Hp1_ia = self._plan(dt)
        u_sat = np.minimum(np.maximum(np.asarray(u, float), self._neg_u_max), plant.u_max)  # sat, eq. (4)
        b = (u_sat - phi) / plant.La
        Qb, Hb = Q_ia.dot(b), Hp1_ia.dot(b)
        N = self.residual
        for _ in range(m):
            Nx = N(x)
            E2x = E2.dot(x) + Qb
            a = E2x + Ql.dot(Nx)
            Na = N(a)
            Nb = N(E2x + Ql.dot(Na))
            c = E2.dot(a) + Ql.dot(2 * Nb - Nx) + Qb
            Nc = N(c)
            x = E.dot(x) + F1l.dot(Nx) + F2l.dot(Na + Nb) + F3l.dot(Nc) + Hb
        return x
