"""Frequency responses of the loop broken at the plant voltage input, at one analysis point.

The analysis (``analyze``) stores, at the point of the largest spectral radius of the
sampled loop, the state-space matrices of L = -K P (``analysis["worst_loop"]``):
the continuous model and the sampled loop (ZOH plant at Ts with the discrete
controller step).  With the negative-feedback convention of the margins,

    S = (I + L)^-1      (input sensitivity),      T = L (I + L)^-1 = I - S,

evaluated on s = j omega (continuous) or z = exp(j omega Ts), omega < pi/Ts (sampled),
with python-control state-space systems.  For n > 1 the Nyquist curves are those of
the diagonal entries L_ii (loop-at-a-time, as the margins); |S| and |T| are the
largest singular values over the joints.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["loop_system", "loop_response", "sensitivities", "frequency_grid", "worst_point_responses"]


def loop_system(loop: dict, which: str, ts: float | None = None):
    """``control.StateSpace`` of L from ``analysis["worst_loop"]``; ``which`` = "continuous" or "sampled"."""
    import control as ct

    A, B, C, D = (np.atleast_2d(np.asarray(m, float)) for m in loop[which])
    return ct.ss(A, B, C, D, dt=(ts if which == "sampled" else 0))


def loop_response(sys, omega: np.ndarray) -> np.ndarray:
    """L at the frequencies ``omega`` (rad/s): complex array of shape (len(omega), n, n)."""
    w = np.asarray(omega, float)
    pts = np.exp(1j * w * sys.dt) if sys.isdtime(strict=True) else 1j * w
    L = np.asarray(sys(pts, squeeze=False), complex)   # (n, n, len)
    return np.moveaxis(L.reshape(sys.noutputs, sys.ninputs, w.size), -1, 0)


def sensitivities(L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest singular values of S = (I + L)^-1 and T = I - S at each frequency (shape (len,) each)."""
    n = L.shape[-1]
    S = np.linalg.inv(np.eye(n)[None] + L)
    T = np.eye(n)[None] - S
    return np.linalg.svd(S, compute_uv=False)[:, 0], np.linalg.svd(T, compute_uv=False)[:, 0]


def frequency_grid(ts: float, points: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """(continuous grid 1e-2 .. 1e4 rad/s, sampled grid 1e-2 rad/s .. just below pi/Ts)."""
    w = np.logspace(-2, 4, points)
    wd = np.logspace(-2, math.log10(0.999 * math.pi / ts), points)
    return w, wd


def worst_point_responses(analysis: dict, points: int = 600) -> dict | None:
    """L, |S| and |T| of the continuous model and the sampled loop at the analysis' worst point.

    Returns ``{"t", "ts", "continuous": {"omega", "L", "S", "T"}, "sampled": {...}}``
    (L of shape (len, n, n); S, T the largest singular values), or None when the
    analysis has no ``worst_loop``.
    """
    loop = analysis.get("worst_loop")
    if not loop:
        return None
    ts = float(loop["ts"])
    grids = dict(zip(("continuous", "sampled"), frequency_grid(ts, points)))
    out = {"t": float(loop["t"]), "ts": ts}
    for which, w in grids.items():
        L = loop_response(loop_system(loop, which, ts), w)
        S, T = sensitivities(L)
        out[which] = {"omega": w, "L": L, "S": S, "T": T}
    return out
