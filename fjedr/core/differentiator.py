"""Discrete differentiator for sampled angles (the rig measures angles only).

    y_k = (tau * y_{k-1} + (x_k - x_{k-1})) / (tau + Ts)

is the backward-Euler discretisation of the filtered derivative s / (tau s + 1);
with tau = 0 it is the plain backward difference (x_k - x_{k-1}) / Ts.  The first
sample has no predecessor: callers use y_0 = 0.
"""
from __future__ import annotations

__all__ = ["filtered_derivative"]


def filtered_derivative(x, x_prev, y_prev, tau: float, ts: float):
    """Backward-Euler discretisation of s/(tau s + 1): y = (tau y_prev + x - x_prev) / (tau + ts)."""
    return (tau * y_prev + (x - x_prev)) / (tau + ts)
