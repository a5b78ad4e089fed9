"""Reference trajectories theta_d(t) with their first two derivatives.

Every reference is a callable ``ref(t) -> (theta_d, dtheta_d, ddtheta_d)``
returning three arrays of shape (n,) in rad, rad/s, rad/s^2.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .params import ParamError, joint_vector, param

__all__ = ["ReferenceParams", "make_reference", "paper_sinusoid", "quintic"]


@dataclasses.dataclass(frozen=True)
class ReferenceParams:
    """Built-in reference generator; defaults give the paper's theta_d = 1 - 0.5 sin(0.4 pi t)."""

    kind: str = param("-", "reference shape", rule="text", default="sinusoid",
                      choices=("sinusoid", "quintic", "external"))
    offset: tuple = param("rad", "sinusoid offset", vector="broadcast", default=1.0)
    amplitude: tuple = param("rad", "sinusoid amplitude (theta_d = offset - amplitude*sin(2 pi f t))",
                             vector="broadcast", default=0.5)
    frequency: tuple = param("Hz", "sinusoid frequency f (paper: 0.2 Hz, i.e. 0.4 pi rad/s)",
                             rule="nonnegative", vector="broadcast", default=0.2)
    q0: tuple = param("rad", "quintic start angle", vector="broadcast", default=0.0)
    q1: tuple = param("rad", "quintic end angle", vector="broadcast", default=1.0)
    t0: float = param("s", "quintic start time", rule="nonnegative", default=0.0)
    t1: float = param("s", "quintic end time", rule="positive", default=2.0)


def _vector(x, n):
    """x as a float array: per joint (:func:`~fjedr.core.params.joint_vector`) if n is given, else as it is."""
    return np.asarray(x, float) if n is None else joint_vector(x, n)


def paper_sinusoid(offset, amplitude, frequency, n: int | None = None):
    """theta_d = offset - amplitude sin(w t), w = 2 pi frequency (paper, section 5).

    With ``n`` the parameters are broadcast to n joints once, so every call returns shape (n,).
    """
    c, a = _vector(offset, n), _vector(amplitude, n)
    w = 2.0 * math.pi * _vector(frequency, n)
    neg_a_w, a_w_w = -a * w, a * w * w  # constant factors of dtheta_d and ddtheta_d

    def ref(t: float):
        wt = w * t
        s = np.sin(wt)
        return c - a * s, neg_a_w * np.cos(wt), a_w_w * s

    return ref


def quintic(q0, q1, t0: float, t1: float, n: int | None = None):
    """Rest-to-rest quintic q0 -> q1 over [t0, t1], constant outside (``n``: see :func:`paper_sinusoid`)."""
    q0, q1 = _vector(q0, n), _vector(q1, n)
    T = t1 - t0
    if T <= 0:
        raise ParamError(None, "reference.t1", t1, "must be > reference.t0")
    d = q1 - q0

    def ref(t: float):
        s = min(max((t - t0) / T, 0.0), 1.0)
        p = 10 * s**3 - 15 * s**4 + 6 * s**5
        dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        ddp = (60 * s - 180 * s**2 + 120 * s**3) / T**2
        return q0 + d * p, d * dp, d * ddp

    return ref


def make_reference(p: ReferenceParams, n: int | None = None):
    """The callable for a built-in reference (``kind = "external"`` has none: returns None).

    With ``n`` it always returns arrays of shape (n,).
    """
    if p.kind == "sinusoid":
        return paper_sinusoid(p.offset, p.amplitude, p.frequency, n)
    if p.kind == "quintic":
        return quintic(p.q0, p.q1, p.t0, p.t1, n)
    return None
