"""Gain, phase and delay margins and the sensitivity peak of a loop given as a realisation.

Continuous (s = j w) or sampled (z = exp(j w dt)); the frequency response is evaluated exactly
from (A, B, C, D) and crossings are refined by root finding on it.
"""
from __future__ import annotations

import math

import numpy as np


def frequency_response(A, B, C, D, s):
    """C (sI - A)^-1 B + D at complex points s, shape (len(s), ny, nu)."""
    return _Response(A, B, C, D)(s)


class _Response:
    """Frequency response of a realisation, with one eigendecomposition of A reused for all s.

    C (sI - A)^-1 B = (C V) diag(1 / (s - lambda)) (V^-1 B) when A = V diag(lambda) V^-1
    is well conditioned (cond(V) < 1e8); otherwise a linear solve per point.
    """

    def __init__(self, A, B, C, D):
        self.A, self.B, self.C, self.D = A, B.astype(complex), C, D
        self.m = A.shape[0]
        self.diag = False
        if self.m:
            lam, V = np.linalg.eig(A)
            if np.linalg.cond(V) < 1e8:
                self.lam, self.CV, self.VB = lam, C @ V, np.linalg.solve(V, B)
                self.diag = True

    def __call__(self, s):
        s = np.atleast_1d(s)
        if self.m == 0:
            return np.broadcast_to(self.D, (len(s),) + self.D.shape).astype(complex)
        if self.diag:
            g = 1.0 / (s[:, None] - self.lam[None, :])
            return np.einsum("ik,sk,kj->sij", self.CV, g, self.VB) + self.D
        M = s[:, None, None] * np.eye(self.m) - self.A
        X = np.linalg.solve(M, np.broadcast_to(self.B, (len(s),) + self.B.shape))
        return self.C @ X + self.D


def loop_margins(A, B, C, D, dt: float | None = None, omega=None) -> dict:
    """Gain, phase and delay margins and the sensitivity peak of a loop L given as (A, B, C, D).

    L is the return ratio with the negative-feedback convention (closed loop
    1 + L).  SISO: the classical margins.  MIMO (n inputs = n outputs): loop-at-a-
    time margins per channel (the others closed), worst over channels, and Ms the
    peak of the largest singular value of (I + L)^-1.

    The frequency response is evaluated exactly from the realisation on a dense
    logarithmic grid (continuous: 1e-3 rad/s .. 20 x the fastest pole, discrete: up
    to pi/dt with z = exp(j w dt)); crossings are refined by bisection on the exact
    response.  ``dm`` (s) is the smallest (phase margin mod 360 deg) / crossover
    frequency over all gain crossings: the pure delay that reaches -1.

    The margins describe a stable closed loop; ``closed_loop_stable`` says whether
    it is (eigenvalues of A - B (I + D)^-1 C), and ``dm`` is 0 when it is not.

    Returns
    -------
    dict: gm (abs), gm_db, pm (deg), dm (s), Ms, wgc, wpc, wms (rad/s), closed_loop_stable, per_channel
    """
    A, B, C, D = (np.atleast_2d(np.asarray(x, float)) for x in (A, B, C, D))
    n = B.shape[1]
    fast = np.max(np.abs(np.linalg.eigvals(A))) if A.size else 1.0
    if omega is None:
        if dt is None:
            omega = np.logspace(-3, math.log10(max(20 * fast, 1e3)), 2000)
        else:
            omega = np.logspace(-3, math.log10(math.pi / dt), 2000)
    omega = np.asarray(omega, float)

    def s_of(w):
        w = np.atleast_1d(w)
        return 1j * w if dt is None else np.exp(1j * w * dt)

    # closed loop u_in = -L u_in: A - B (I + D)^-1 C
    Acl = A - B @ np.linalg.solve(np.eye(n) + D, C) if A.size else A
    ecl = np.linalg.eigvals(Acl) if A.size else np.zeros(0)
    stable = bool(np.all(ecl.real < 0)) if dt is None else bool(np.all(np.abs(ecl) < 1))
    resp = _Response(A, B, C, D)

    ms, wms = _sensitivity_peak(resp, s_of, n, omega)
    out = {"Ms": ms, "wms": wms, "closed_loop_stable": stable}
    chans = _channel_margins(resp, s_of, n, omega, stable)
    worst = {
        "gm": min(chans, key=lambda c: abs(math.log(c["gm"])) if np.isfinite(c["gm"]) and c["gm"] > 0
                  else math.inf)["gm"],
        "pm": min((c["pm"] for c in chans), key=abs),
        "dm": min(c["dm"] for c in chans),
    }
    best = min(chans, key=lambda c: c["dm"])
    out.update(worst)
    out["gm_db"] = 20 * math.log10(out["gm"]) if np.isfinite(out["gm"]) and out["gm"] > 0 else math.inf
    out["wgc"], out["wpc"] = best["wgc"], best["wpc"]
    out["per_channel"] = chans
    return out


def _sensitivity_peak(resp, s_of, n: int, omega: np.ndarray) -> tuple[float, float]:
    """Ms, the peak of the largest singular value of (I + L)^-1 on the grid, refined near it; and where it is."""

    def smax(w):
        Lx = resp(s_of(w))
        if n == 1:
            return 1.0 / np.abs(1.0 + Lx[:, 0, 0])
        return np.linalg.svd(np.linalg.inv(np.eye(n) + Lx), compute_uv=False)[:, 0]

    sv = smax(omega)
    i_ms = int(np.argmax(sv))
    ms, wms = float(sv[i_ms]), float(omega[i_ms])
    if 0 < i_ms < omega.size - 1:   # refine the peak between the neighbouring grid points
        from scipy.optimize import minimize_scalar

        r = minimize_scalar(lambda lw: -float(smax(10.0 ** lw)[0]),
                            bounds=(math.log10(omega[i_ms - 1]), math.log10(omega[i_ms + 1])), method="bounded",
                            options={"xatol": 1e-10})
        if -r.fun > ms:
            ms, wms = float(-r.fun), float(10.0 ** r.x)
    return ms, wms


def _channel_margins(resp, s_of, n: int, omega: np.ndarray, stable: bool) -> list[dict]:
    """Loop-at-a-time margins per channel, the other loops closed (SISO: the classical margins)."""
    chans = []
    for i in range(n):
        if n == 1:
            Li = lambda w: resp(s_of(w))[:, 0, 0]  # noqa: E731
        else:
            E = np.eye(n)
            E[i, i] = 0.0
            # other loops closed: L_i = [L (I + E L)^-1]_ii
            def Li(w, i=i, E=E):
                Lx = resp(s_of(w))
                return (Lx @ np.linalg.inv(np.eye(n) + E @ Lx))[:, i, i]
        chans.append(_siso_margins(Li, omega, stable))
    return chans


def _bisect(f, a, b):
    """Root of f in [a, b] (a sign change), to 1e-10 relative in frequency."""
    from scipy.optimize import brentq

    return brentq(f, a, b, xtol=1e-14, rtol=1e-10)


def _siso_margins(Lf, omega, stable: bool = True) -> dict:
    L = Lf(omega)
    mag = np.abs(L)
    # gain crossings |L| = 1
    pms, wgcs = [], []
    g = mag - 1.0
    for k in np.nonzero(np.sign(g[:-1]) != np.sign(g[1:]))[0]:
        w = _bisect(lambda x: float(np.abs(Lf(x))[0] - 1.0), omega[k], omega[k + 1])
        pm = (math.degrees(float(np.angle(Lf(w))[0])) + 180.0 + 180.0) % 360.0 - 180.0
        pms.append(pm)
        wgcs.append(w)
    # phase crossings: Im L changes sign with Re L < 0
    gms, wpcs = [], []
    im = L.imag
    for k in np.nonzero((np.sign(im[:-1]) != np.sign(im[1:])))[0]:
        if L.real[k] >= 0 and L.real[k + 1] >= 0:
            continue
        w = _bisect(lambda x: float(Lf(x)[0].imag), omega[k], omega[k + 1])
        Lw = Lf(w)[0]
        if Lw.real < 0:
            gms.append(1.0 / abs(Lw) if abs(Lw) > 0 else math.inf)
            wpcs.append(w)
    if gms:
        i = int(np.argmin(np.abs(np.log(gms))))
        gm, wpc = gms[i], wpcs[i]
    else:
        gm, wpc = math.inf, math.nan
    if pms:
        i = int(np.argmin(np.abs(pms)))
        pm, wgc = pms[i], wgcs[i]
        dms = [math.radians(p % 360.0) / w for p, w in zip(pms, wgcs)]
        dm = min(dms) if stable else 0.0
    else:
        pm, wgc, dm = math.inf, math.nan, math.inf
    return {"gm": float(gm), "pm": float(pm), "dm": float(dm), "wgc": float(wgc), "wpc": float(wpc),
            "all_pm": [float(p) for p in pms], "all_wgc": [float(w) for w in wgcs],
            "all_gm": [float(x) for x in gms], "all_wpc": [float(w) for w in wpcs]}
