"""Discrete differentiator for sampled angles (the rig measures angles only).

    y_k = (tau * y_{k-1} + (x_k - x_{k-1})) / (tau + Ts)

is the backward-Euler discretisation of the filtered derivative s / (tau s + 1);
with tau = 0 it is the plain backward difference (x_k - x_{k-1}) / Ts.  The first
sample has no predecessor and gives y_0 = 0.
"""
from __future__ import annotations

import numpy as np

__all__ = ["Differentiator"]


class Differentiator:
    """Vector filtered backward difference; state is (x_prev, y_prev, started)."""

    def __init__(self, n: int, ts: float, tau: float = 0.0):
        self.n, self.ts, self.tau = n, float(ts), float(tau)
        self.reset()

    def reset(self) -> None:
        self.x_prev = np.zeros(self.n)
        self.y = np.zeros(self.n)
        self.started = False

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, float)
        if self.started:
            self.y = (self.tau * self.y + (x - self.x_prev)) / (self.tau + self.ts)
        else:
            self.y = np.zeros(self.n)
            self.started = True
        self.x_prev = x.copy()
        return self.y

    def get_state(self) -> dict:
        return {"x_prev": self.x_prev.tolist(), "y": self.y.tolist(), "started": self.started}

    def set_state(self, s: dict) -> None:
        self.x_prev = np.array(s["x_prev"], float)
        self.y = np.array(s["y"], float)
        self.started = bool(s["started"])
