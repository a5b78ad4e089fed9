"""Many ETDRK4 runs of one model kind at once: the simulation behind the grey-box fit.

The fit simulates the same log for several parameter sets (the finite differences of
the Jacobian) from several initial states (the multiple-shooting segments).  Each
parameter set has its own :class:`fjedr.integrate.Integrator` plan (stage and update
matrices for the sample time); here the stages are applied to a state array of shape
(P parameter sets, S segments, 5n) with one batched product per stage, and N (the part
of eq. (1) that is nonlinear) is evaluated for all of them together:

* single link: N = (m g0 lc / D) (theta - sin theta), as
  :meth:`fjedr.rigid.SingleLink.nonlinear_acceleration`;
* planar two-link: the closed form of eq. (1) of :class:`fjedr.rigid.Planar2Link`, batched
  (:func:`planar_link_acceleration`), minus the linear part ``A[dtheta rows] y`` as in
  :meth:`fjedr.integrate.Integrator.residual`.

All parameter sets use the same substep count (:func:`plans`), so a parameter step of a
finite difference never changes the discretisation.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.integrate import Integrator
from ..core.params import PlantParams
from ..core.plant import Plant
from .structure import base_of

__all__ = ["plans", "simulate_segments", "planar_link_acceleration", "substeps_for"]


def substeps_for(p: PlantParams, ts: float) -> int:
    """ETDRK4 substeps per sample the integrator would use for ``p``, with 20 % margin (parameters move in a fit)."""
    it = Integrator(Plant(p))
    return max(1, math.ceil(1.2 * ts / it.h_max - 1e-9))


def planar_link_acceleration(theta, dtheta, tau, coef):
    """ddtheta of eq. (1) for the planar two-link, batched over leading axes.

    theta, dtheta, tau: (..., 2) in rad, rad/s, N*m; coef: (..., 5) base parameters
    (a, b, d, g1, g2) of :class:`fjedr.rigid.Planar2Link` (kg*m^2 and N*m), broadcast.
    """
    a, b, d, g1, g2 = (coef[..., k] for k in range(5))
    q2, dq1, dq2 = theta[..., 1], dtheta[..., 0], dtheta[..., 1]
    c2, s2 = b * np.cos(q2), b * np.sin(q2)
    s1, s12 = np.sin(theta[..., 0]), np.sin(theta[..., 0] + q2)
    D11, D12 = a + 2 * c2, d + c2
    r1 = tau[..., 0] + s2 * (dq2 * dq1 + (dq1 + dq2) * dq2) - g1 * s1 - g2 * s12
    r2 = tau[..., 1] - s2 * dq1 * dq1 - g2 * s12
    det = D11 * d - D12 * D12
    return np.stack(((d * r1 - D12 * r2) / det, (D11 * r2 - D12 * r1) / det), axis=-1)


class _Plans:
    """Stacked integrator plans of P parameter sets of one kind (see the module docstring)."""

    def __init__(self, params: list[PlantParams], ts: float, m: int):

        self.n = n = params[0].n
        self.kind = params[0].kind
        integs = [Integrator(Plant(p)) for p in params]
        for it in integs:
            it.h_max = ts / m             # the same substep count for every member
        plans = [it.plan(ts) for it in integs]
        self.m = m
        self.stages = [np.stack([pl[1][s] for pl in plans]) for s in range(4)]   # (P, rows, width)
        self.widths = [G.shape[2] for G in self.stages]
        self.Y_new = np.stack([pl[2] for pl in plans])
        self.La = np.stack([it.plant.La for it in integs])                       # (P, n)
        self.u_max = np.stack([it.plant.u_max for it in integs])
        base = np.stack([base_of(p) for p in params])
        if self.kind == "single_link":
            self.coef = (base[:, 1] / base[:, 0])[:, None, None]                 # m g0 lc / D, (P, 1, 1)
        else:
            self.coef = base[:, None, :]                                           # (P, 1, 5)

    def N(self, Sy):
        """N of eq. (1) for the stage products Sy (P, S, rows)."""
        n = self.n
        if self.kind == "single_link":
            th = Sy[..., :n]
            return self.coef * (th - np.sin(th))
        acc = planar_link_acceleration(Sy[..., :n], Sy[..., n:2 * n], Sy[..., 2 * n:3 * n], self.coef)
        return acc - Sy[..., 3 * n:4 * n]


def plans(params: list[PlantParams], ts: float, m: int) -> _Plans:
    """Stacked ETDRK4 plans of ``params`` (same kind) for sample time ``ts`` (s), ``m`` substeps each."""
    return _Plans(params, ts, m)


def simulate_segments(pl: _Plans, X0, U, record: int | None = None):
    """Run every (parameter set, segment) pair over its own voltage sequence.

    Parameters
    ----------
    pl : from :func:`plans` (P parameter sets)
    X0 : (P, S, 5n) initial states, state order of :mod:`fjedr.plant`
    U : (S, L, n) voltage per segment and sample (V), held over each sample and saturated (eq. 4)
    record : int, optional
        Record the outputs of the first ``record`` samples only (default: all L).

    Returns
    -------
    Y : (P, S, L, 2n) theta and theta_m at the start of each sample (rad), row 0 = X0
    X_end : (P, S, 5n) state after the L samples
    """
    n, m = pl.n, pl.m
    x = np.array(X0, float)
    P, S, _ = x.shape
    L = U.shape[1]
    record = L if record is None else record
    Y = np.empty((P, S, record, 2 * n))
    z = np.zeros((P, S, 10 * n))
    sat_u = np.minimum(np.maximum(U[None], -pl.u_max[:, None, None, :]), pl.u_max[:, None, None, :])
    b_all = sat_u / pl.La[:, None, None, :]                                     # (P, S, L, n)
    stages, widths, Y_new = pl.stages, pl.widths, pl.Y_new
    for k in range(L):
        if k < record:
            Y[:, :, k, :n] = x[..., :n]
            Y[:, :, k, n:] = x[..., 2 * n:3 * n]
        z[..., 5 * n:6 * n] = b_all[:, :, k]
        for _ in range(m):
            z[..., :5 * n] = x
            for s in range(4):
                Sy = np.matmul(z[..., :widths[s]], stages[s].transpose(0, 2, 1))
                z[..., (6 + s) * n:(7 + s) * n] = pl.N(Sy)
            x = np.matmul(z, Y_new.transpose(0, 2, 1))
    return Y, x
