"""The sampled-data loop: ZOH plant closed with the linearised discrete step, at one sample and along the run."""
from __future__ import annotations

import math

import numpy as np

from .models import Models, basis_at
from .stepmap import discrete_controller_jacobian, reduce_weight_modes


def sampled_loop(ctrl, rec: dict, Ap, Bp, Cy, ts: float, weights: str = "frozen", z=None,
                 reduce: bool = True, delay: int = 0) -> dict:
    """The sampled-data loop at one sample: ZOH plant closed with the discrete step map.

    The plant linearised at the sample, (Ap, Bp, Cy) from voltage to the
    controller's inputs, is discretised with a zero-order hold at ``ts``
    (``control.sample_system``): x_{k+1} = Phi x_k + Gamma u_k.  The controller's
    step is linearised by :func:`discrete_controller_jacobian`.  With u_k = H_c c_k +
    H_y C x_k and c_{k+1} = F_c c_k + F_y C x_k the loop matrix on [x; c] is::

        M = [[Phi + Gamma H_y C, Gamma H_c], [F_y C, F_c]]

    ``reduce=False`` keeps the decoupled weight modes (adaptive FAT) in M.

    ``delay = 1`` is the loop as a Jacobi master or a Simulink co-simulation runs it:
    the command computed at t_k is applied over [t_{k+1}, t_{k+2}] (:func:`fjedr.sim.simulate`
    with ``delay=1``).  The held command w_k = u_{k-1} is then a state of the loop, on
    [x; w; c]::

        M = [[Phi, Gamma, 0], [H_y C, 0, H_c], [F_y C, 0, F_c]]

    Returns a dict with Phi, Gamma, F_c, F_y, H_c, H_y, M, ``u0`` (unclipped command
    of the step map), ``removed`` (eigenvalues of the removed weight modes, see
    :func:`reduce_weight_modes`) and ``spec`` (layout of c).
    """
    import control as ct

    n = ctrl.n
    Pd = ct.sample_system(ct.ss(Ap, Bp, Cy, np.zeros((Cy.shape[0], n))), ts, method="zoh")
    Phi, Gam = np.asarray(Pd.A, float), np.asarray(Pd.B, float)
    jac = discrete_controller_jacobian(ctrl, rec["state"], float(rec["t"]), rec["theta"], rec["theta_m"],
                                       rec.get("dtheta"), weights=weights)
    Fc, Fy, Hc, Hy = jac["F_c"], jac["F_y"], jac["H_c"], jac["H_y"]
    removed = np.zeros(0)
    if jac["W_slice"] is not None and reduce:
        Fc, Fy, Hc, _, removed = reduce_weight_modes(Fc, Fy, Hc, jac["W_slice"], z)
    if delay not in (0, 1):
        raise ValueError(f"delay = {delay!r}: must be 0 or 1 sample")
    if delay == 0:
        M = np.block([[Phi + Gam @ Hy @ Cy, Gam @ Hc], [Fy @ Cy, Fc]])
    else:
        nx, nc = Phi.shape[0], Fc.shape[0]
        M = np.block([[Phi, Gam, np.zeros((nx, nc))], [Hy @ Cy, np.zeros((n, n)), Hc],
                      [Fy @ Cy, np.zeros((nc, n)), Fc]])
    return {"Phi": Phi, "Gamma": Gam, "F_c": Fc, "F_y": Fy, "H_c": Hc, "H_y": Hy, "M": M, "u0": jac["u0"],
            "removed": removed, "spec": jac["spec"]}


def ltv_growth(models: Models, ctrl, records: dict, X, UA, ts: float, marks, weights: str = "frozen") -> dict:
    """Growth of perturbations along the run from the sampled loop linearised at EVERY sample.

    Frozen-time eigenvalues are necessary, not sufficient, for a time-varying loop
    (and can be pessimistic).  Here the loop matrices M_k of :func:`sampled_loop` at
    every sample k are multiplied in order: the transition matrix Phi(k1, k0) =
    M_{k1-1} ... M_{k0} of the linearised sampled loop along the actual trajectory.

    Returns
    -------
    dict
        ``window_t`` / ``window_growth``: the 2-norm of Phi over each window between
        consecutive analysis points ``marks`` (sample indices); ``lyapunov_rate``
        (1/s): the largest finite-time Lyapunov exponent over the whole run,
        ``lyapunov_rate_second_half`` over its second half (QR-renormalised
        products); ``total_growth_second_half`` = exp(rate * duration).
        Weight states (adaptive) are kept unreduced, so with sigma = 0 their
        neutral directions contribute exponents near 0.
    """
    import control as ct

    n = ctrl.n
    ks = sorted(records)
    marks = sorted(int(m) for m in marks)
    mid = ks[len(ks) // 2]
    Q = Qh = None
    logs = logs_h = None
    win, win_t, win_g = None, [], []
    next_marks = iter(marks[1:] + [ks[-1] + 1])
    boundary = next(next_marks)
    start = marks[0]
    for k in ks:
        if k < marks[0]:
            continue
        r = records[k]
        lin = ct.linearize(models.plant_sys, X[k], np.concatenate((UA[k], np.zeros(n))), t=r["t"])
        Cfull = np.asarray(lin.C, float)
        sd = sampled_loop(ctrl, r, np.asarray(lin.A, float), np.asarray(lin.B, float)[:, :n],
                          Cfull[:models.ctrl_sys.ninputs], ts, weights=weights,
                          z=basis_at(ctrl, r["t"]) if weights == "adaptive" else None, reduce=False)
        M = sd["M"]
        if Q is None:
            Q, logs = np.eye(M.shape[0]), np.zeros(M.shape[0])
            win = np.eye(M.shape[0])
        Q, R = np.linalg.qr(M @ Q)
        logs += np.log(np.maximum(np.abs(np.diag(R)), 1e-300))
        if k >= mid:
            if Qh is None:
                Qh, logs_h = np.eye(M.shape[0]), np.zeros(M.shape[0])
            Qh, Rh = np.linalg.qr(M @ Qh)
            logs_h += np.log(np.maximum(np.abs(np.diag(Rh)), 1e-300))
        win = M @ win
        if k + 1 >= boundary:
            win_t.append(float(start * ts))
            win_g.append(float(np.linalg.norm(win, 2)))
            win = np.eye(M.shape[0])
            start = boundary
            boundary = next(next_marks, ks[-1] + 1)
    T = (ks[-1] + 1 - marks[0]) * ts
    Th = (ks[-1] + 1 - mid) * ts
    rate = float(np.max(logs) / T)
    rate_h = float(np.max(logs_h) / Th) if logs_h is not None else math.nan
    return {"window_t": win_t, "window_growth": win_g, "lyapunov_rate": rate, "lyapunov_rate_second_half": rate_h,
            "total_growth_second_half": float(math.exp(min(rate_h * Th, 700.0))), "samples": len(ks)}
