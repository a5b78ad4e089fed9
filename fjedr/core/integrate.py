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

With E = e^{hA}, E2 = e^{hA/2}, Q = (h/2) phi_1(hA/2) and b the forcing, one substep
from x is

    a  = E2 x + Q (N(x) + b)
    b' = E2 x + Q (N(a) + b)
    c  = E2 a + Q (2 N(b') - N(x) + b)
    x+ = E x + F1 N(x) + F2 (N(a) + N(b')) + F3 N(c) + h phi_1(hA) b

with F1 = h (phi_1 - 3 phi_2 + 4 phi_3), F2 = 2 h (phi_2 - 2 phi_3), F3 = h (4 phi_3 - phi_2)
of hA.  The phi-functions come from one matrix exponential of an augmented matrix.

Evaluation: every stage value is linear in z = [x, b_i, N(x), N(a), N(b'), N(c)], where
b_i = (sat(u) - phi) / La is b in the current rows (its other rows are zero), and each
stage needs only the entries of z filled before it.  So each stage is one product of a
precomputed matrix with the leading part of z, then one evaluation of N, stored in z; x+ is
one more product.  N only needs a few linear functions S y of the stage value y (theta,
dtheta, the spring torque and A y in the link rows; for a rigid model that splits off the
nonlinear part of eq. (1) in closed form, such as the single link, just theta), so the
stage matrices are S times the stage maps.  They are built once per interval length dt
and cached.
"""
from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.linalg import expm

from .limits import MAX_SUBSTEPS, LimitError
from .params import ParamError
from .plant import Plant

__all__ = ["Integrator", "SUBSTEP_PER_PERIOD", "ERROR_TOLERANCE", "IntegrationAccuracyWarning", "jacobian",
           "linear_part"]

SUBSTEP_PER_PERIOD = 1.0 / 40.0
"""Substep as a fraction of the shortest non-electrical period 2 pi / omega_max."""


ERROR_TOLERANCE = 1e-5
"""Tolerance (rad, largest |theta| entry of the substeps' local errors summed over an interval) on the
error estimate.

The estimate is the difference between the ETDRK4 result and the second-order ETD2 value
built from the same stages: a pessimistic bound, measured 30-1000 times the true error
against Radau (rtol 1e-11).  On the shipped models with their tuned presets it stayed below
1.6e-7 rad (true errors < 1.2e-9 rad).  It warns on the paper's gains on two_link_planar (the
command jumps between +-24 V: estimates up to 7.3e-5 rad, true errors up to 4.8e-7 rad per
interval) and with u_max = 1000 V on single_link_rig (2.4e-5 rad from theta = 1 rad,
dtheta = 200 rad/s, true error 8.9e-8 rad; 1.2e-4 rad along a run with the paper's gains,
true error 2.2e-6 rad)."""


class IntegrationAccuracyWarning(UserWarning):
    """An interval whose error estimate exceeds :data:`ERROR_TOLERANCE`."""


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
    Where the plant splits off the nonlinear part of eq. (1) in closed form
    (``plant.nonlinear_acceleration``, zero with its slope at rest), those rows are the
    Jacobian of the remainder, which is linear: A x + N(x) is then f to rounding with
    N = that nonlinear part.
    """
    n = plant.n
    J, K, r, La = plant.J, plant.K, plant.r, plant.La
    A = np.zeros((5 * n, 5 * n))
    th, dth, thm, dthm, ia = (slice(b * n, (b + 1) * n) for b in range(5))
    eye = np.eye(n)
    A[th, dth] = eye
    A[thm, dthm] = eye

    def accel(y):
        a = plant.link_acceleration(y[:n], y[n:2 * n], K * (r * y[2 * n:3 * n] - y[:n]))
        return a if plant.nonlinear_acceleration is None else a - plant.nonlinear_acceleration(y[:n])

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
    """ETDRK4 integrator of a :class:`~fjedr.core.plant.Plant` over communication intervals.

    :meth:`step` works in buffers owned by the integrator: one instance must not be
    stepped from two threads at once.
    """

    def __init__(self, plant: Plant, substep_per_period: float = SUBSTEP_PER_PERIOD):
        self.plant = plant
        n = plant.n
        with np.errstate(all="ignore"):
            self.A = linear_part(plant)
        if not np.all(np.isfinite(self.A)):
            # e.g. a link mass of 1e307 kg: every value is a finite number, their products are not
            raise ParamError(plant.params.source or plant.params.name, "rigid, joint", "(see the file)",
                             "the dynamics linearised at rest have non-finite coefficients: the values are not a "
                             "physical plant")
        eig = np.linalg.eigvals(self.A)
        electrical = np.sort(np.abs(eig))[-n:]           # the n fastest poles are the -Ra/La ones
        slow = np.abs(eig)[np.abs(eig) < electrical.min() * (1 - 1e-9)]
        self.omega_max = float(slow.max()) if slow.size else 1.0
        self.h_max = substep_per_period * 2 * math.pi / self.omega_max
        # S: what N needs of a state y (module docstring), and N as a function of S y (into out=)
        self._N = plant.nonlinear_acceleration
        if self._N is None:
            zero = np.zeros((n, n))
            tau_s = np.hstack((-np.diag(plant.K), zero, np.diag(plant.K * plant.r), zero, zero))
            self._S = np.vstack((np.eye(2 * n, 5 * n), tau_s, self.A[n:2 * n]))
            self._N = self._residual_of_link_rows
        else:
            self._S = np.eye(n, 5 * n)
        # z = [x, b_i, N(x), N(a), N(b'), N(c)]; the stage giving N(x) reads x, the one giving
        # N(a) also b_i and N(x), and so on: each reads the entries filled before it
        self._z = np.zeros(10 * n)
        self._z_x, self._z_b = self._z[:5 * n], self._z[5 * n:6 * n]
        self._z_in = [self._z[:5 * n]] + [self._z[:(6 + k) * n] for k in range(1, 4)]
        self._z_N = [self._z[(6 + k) * n:(7 + k) * n] for k in range(4)]
        self._Sy = np.empty(self._S.shape[0])
        self._plans: dict[float, tuple] = {}
        self._err = np.zeros(n)
        self.error_estimate_max = 0.0
        """Largest error estimate of an interval so far, rad in theta (see :data:`ERROR_TOLERANCE`)."""
        self.intervals_over_tolerance = 0
        """Intervals whose error estimate exceeded :data:`ERROR_TOLERANCE` (the first one warns)."""
        self._neg_u_max = -plant.u_max

    def substeps(self, dt: float) -> int:
        """Number of equal substeps used for an interval of length dt (s).

        Raises :class:`~fjedr.core.limits.LimitError` beyond :data:`~fjedr.core.limits.MAX_SUBSTEPS`
        (or for a non-finite dt) instead of looping for hours.
        """
        if not math.isfinite(dt):
            raise LimitError(self.plant.params.source or self.plant.params.name, "interval", dt,
                             "must be a finite number of seconds")
        m = max(1, math.ceil(dt / self.h_max - 1e-9))
        if m > MAX_SUBSTEPS:
            raise LimitError(self.plant.params.source or self.plant.params.name, "substeps per interval", m,
                             f"exceeds the limit of {MAX_SUBSTEPS} (interval {dt:.6g} s over the substep "
                             f"{self.h_max:.3g} s = 1/40 of the fastest flexible-mode period; "
                             "use a shorter interval)")
        return m

    def plan(self, dt: float):
        """(substep count, the four stage matrices, the update matrix) for an interval dt, cached per dt."""
        plan = self._plans.get(dt)
        if plan is None:
            n = self.plant.n
            m = self.substeps(dt)
            h = dt / m
            E, p1, p2, p3 = _phi_functions(h * self.A)
            E2, q1, _, _ = _phi_functions(0.5 * h * self.A)
            Q = 0.5 * h * q1
            F1, F2, F3 = h * (p1 - 3 * p2 + 4 * p3), 2 * h * (p2 - 2 * p3), h * (4 * p3 - p2)
            link, i_a = slice(n, 2 * n), slice(4 * n, 5 * n)
            # N acts on the link rows only, b on the current rows only
            Qn, Qb, Hb = Q[:, link], Q[:, i_a], h * p1[:, i_a]
            zero = np.zeros((5 * n, n))
            # Y_s: the stage value s as a map of the leading part of z (module docstring)
            Y_a = np.hstack((E2, Qb, Qn))
            Y_b = np.hstack((E2, Qb, zero, Qn))
            Y_c = np.hstack((E2 @ E2, E2 @ Qb + Qb, E2 @ Qn - Qn, zero, 2 * Qn))   # E2 a + ...
            Y_new = np.hstack((E, Hb, F1[:, link], F2[:, link], F2[:, link], F3[:, link]))
            stages = [self._S] + [self._S @ Y for Y in (Y_a, Y_b, Y_c)]
            # error estimate: x+ minus the second-order ETD2 value E x + h phi_1 (N(x) + b) + h phi_2 (N(c) - N(x))
            # from the same stages, in the theta rows
            Y_err = np.hstack((np.zeros((n, 6 * n)), (F1 - h * p1 + h * p2)[:n, link], F2[:n, link],
                               F2[:n, link], (F3 - h * p2)[:n, link]))
            plan = (m, stages, Y_new, Y_err)
            if len(self._plans) > 64:
                self._plans.clear()
            self._plans[dt] = plan
        return plan

    def _residual_of_link_rows(self, Sy, out=None):
        """N in the link rows from S y = [theta, dtheta, spring torque, A[dtheta rows] y]."""
        n = self.plant.n
        ddtheta = self.plant.link_acceleration(Sy[:n], Sy[n:2 * n], Sy[2 * n:3 * n])
        return np.subtract(ddtheta, Sy[3 * n:], out=out)

    def residual(self, y):
        """N(y) in the link-acceleration rows: eq. (1) minus its linear part ``A[dtheta rows] @ y``."""
        return self._N(self._S.dot(np.asarray(y, float)))

    def step(self, x, dt: float, u, phi=0.0):
        """State after ``dt`` seconds from ``x`` with voltage command ``u`` held (saturated here, eq. 4).

        ``M.dot(v, out)`` is ``M @ v`` (the same BLAS call) with less dispatch overhead.
        """
        x = np.asarray(x, float)
        if dt <= 0:
            return x.copy()
        plant = self.plant
        m, stages, Y_new, Y_err = self.plan(dt)
        b, Sy, N = self._z_b, self._Sy, self._N
        err = self._err
        err.fill(0.0)
        np.minimum(np.maximum(u, self._neg_u_max, out=b), plant.u_max, out=b)  # sat, eq. (4)
        np.subtract(b, phi, out=b)
        np.divide(b, plant.La, out=b)  # not 1/La folded into Q: a phi beyond float range gives inf here
        for _ in range(m):
            self._z_x[...] = x
            for G, z_in, z_N in zip(stages, self._z_in, self._z_N):
                G.dot(z_in, out=Sy)
                N(Sy, out=z_N)
            x = Y_new.dot(self._z)
            err += Y_err.dot(self._z)  # local errors of the substeps, signed: they add up as the global one does
        err = float(np.abs(err).max())
        if err > self.error_estimate_max:
            self.error_estimate_max = err
        if err > ERROR_TOLERANCE:
            self.intervals_over_tolerance += 1
            if self.intervals_over_tolerance == 1:
                warnings.warn(IntegrationAccuracyWarning(
                    f"{self.plant.params.name}: the integrator's error estimate of one {dt:.6g} s interval is "
                    f"{err:.3g} rad in theta, above the tolerance {ERROR_TOLERANCE:g} rad (warned once per "
                    "integrator; see intervals_over_tolerance): the voltage or state is so large that the "
                    "rigid-body nonlinearity changes within a substep; use a smaller substep_per_period"),
                    stacklevel=2)
        return x
