"""FJEDR dynamics, eqs. (1)-(4) of the paper.

State vector of an n-joint plant, in this order (5n entries)::

    x = [theta (n), dtheta (n), theta_m (n), dtheta_m (n), i_a (n)]

theta/dtheta: link angle (rad) / rate (rad/s); theta_m/dtheta_m: motor angle (rad) /
rate (rad/s) on the motor side of the transmission r; i_a: armature current (A).

    D(theta) ddtheta + C dtheta + g(theta) = K (r theta_m - theta)        (1)
    J ddtheta_m + B dtheta_m + r K (r theta_m - theta) = Km i_a           (2)
    La di_a + Ra i_a + Kb dtheta_m + phi(t) = sat(u)                      (3)
    sat(u) = u - dzn(u, u_max)                                            (4)
"""
from __future__ import annotations

import math

import numpy as np

from .params import DisturbanceParams, MeasurementParams, PlantParams
from .rigid import make_rigid

__all__ = ["Plant", "sat", "dzn", "unpack", "STATE_NAMES", "make_disturbance", "measure"]

STATE_NAMES = ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")
"""Names of the five per-joint state blocks, in state-vector order."""


def sat(u, u_max):
    """Hard saturation, eq. (4): clip every u_i to [-u_max_i, u_max_i] (V)."""
    u_max = np.asarray(u_max)
    return np.minimum(np.maximum(u, -u_max), u_max)


def dzn(u, u_max):
    """Dead-zone part of the saturation: dzn(u) = u - sat(u), eq. (4)."""
    return np.asarray(u) - sat(np.asarray(u), u_max)


def unpack(x, n: int):
    """Split a state vector into (theta, dtheta, theta_m, dtheta_m, i_a)."""
    x = np.asarray(x)
    return x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:4 * n], x[4 * n:5 * n]


class Plant:
    """An n-joint FJEDR: parameters plus the pure right-hand side of eqs. (1)-(3)."""

    def __init__(self, params: PlantParams):
        self.params = params
        self.n = params.n
        self.rigid = make_rigid(params)
        if self.rigid.n != self.n:
            raise ValueError(f"{params.source}: n = {self.n} but the rigid model has {self.rigid.n} joints")
        for key in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra", "u_max"):
            setattr(self, key, params.vec(key))
        # a rigid model may solve eq. (1) in closed form (the single link does)
        closed_form = getattr(self.rigid, "link_acceleration", None)
        if closed_form is not None:
            self.link_acceleration = closed_form
        # and may split off the part of it that is nonlinear at rest (the integrator's N)
        self.nonlinear_acceleration = getattr(self.rigid, "nonlinear_acceleration", None)

    # ------------------------------------------------------------------ dynamics
    def link_acceleration(self, theta, dtheta, tau_s):
        """ddtheta from eq. (1) for the spring torque ``tau_s`` = K (r theta_m - theta) (N*m)."""
        rg = self.rigid
        rhs = tau_s - rg.C(theta, dtheta) @ dtheta - rg.g(theta)
        if self.n == 1:
            return rhs / rg.D(theta)[0, 0]
        return np.linalg.solve(rg.D(theta), rhs)

    def rhs(self, x, u_applied, phi=0.0):
        """dx/dt for the applied (already saturated) voltage ``u_applied`` (V) and disturbance ``phi`` (V)."""
        n = self.n
        th, dth, thm, dthm, ia = unpack(x, n)
        tau_s = self.K * (self.r * thm - th)                      # spring torque, link side (N*m)
        ddth = self.link_acceleration(th, dth, tau_s)
        ddthm = (self.Km * ia - self.B * dthm - self.r * tau_s) / self.J
        dia = (u_applied - phi - self.Ra * ia - self.Kb * dthm) / self.La
        return np.concatenate((dth, ddth, dthm, ddthm, dia))

    def spring_torque(self, x):
        """K (r theta_m - theta), N*m on the link side."""
        th, _, thm, _, _ = unpack(x, self.n)
        return self.K * (self.r * thm - th)

    def energy(self, x):
        """Total stored energy (J): link and motor kinetic, spring, gravity, magnetic (La i_a^2 / 2)."""
        th, dth, thm, dthm, ia = unpack(x, self.n)
        tw = self.r * thm - th
        return float(0.5 * dth @ self.rigid.D(th) @ dth + 0.5 * np.sum(self.J * dthm**2)
                     + 0.5 * np.sum(self.K * tw**2) + self.rigid.potential(th) + 0.5 * np.sum(self.La * ia**2))

    def equilibrium(self, theta):
        """State at rest at link angle ``theta``: spring holds gravity, current holds the spring.

        The voltage that holds it is ``Ra * i_a`` (returned second).
        """
        th = np.asarray(theta, float) * np.ones(self.n)
        tau = self.rigid.g(th)
        thm = (th + tau / self.K) / self.r
        ia = self.r * tau / self.Km
        z = np.zeros(self.n)
        return np.concatenate((th, z, thm, z, ia)), self.Ra * ia


# ---------------------------------------------------------------------- disturbance
def make_disturbance(p: DisturbanceParams, n: int):
    """phi(t) (V, shape (n,)) of eq. (3); deterministic for a given seed.

    ``noise`` is band-limited: a sum of 64 sinusoids of random phase, frequencies
    uniform in (0, frequency] Hz, scaled to a standard deviation of ``amplitude``.
    """
    a, f = p.amplitude, p.frequency
    if p.kind == "none" or a == 0.0:
        zero = np.zeros(n)
        return lambda t: zero
    if p.kind == "constant":
        c = np.full(n, a)
        return lambda t: c
    if p.kind == "sinusoid":
        return lambda t: np.full(n, a * math.sin(2 * math.pi * f * t))
    if p.kind == "step":
        return lambda t: np.full(n, a if t >= p.t0 else 0.0)
    rng = np.random.default_rng(p.seed)
    m = 64
    freqs = 2 * math.pi * rng.uniform(0.0, f, size=(n, m))
    phases = rng.uniform(0.0, 2 * math.pi, size=(n, m))
    amp = a * math.sqrt(2.0 / m)
    return lambda t: amp * np.sin(freqs * t + phases).sum(axis=1)


# ---------------------------------------------------------------------- sensors
def measure(theta, theta_m, p: MeasurementParams, k: int):
    """Measured (theta, theta_m) at sample ``k``: white noise then quantisation.

    The noise of sample k is drawn from a generator seeded with (seed, k), so a
    measurement depends only on the sample index: runs are repeatable and an FMU
    needs no random-generator state.
    """
    th, thm = np.asarray(theta, float), np.asarray(theta_m, float)
    if p.noise_std > 0.0:
        # per joint (last axis): plants stacked on a leading axis (fjedr.batch) get the same noise
        w = np.random.default_rng((p.seed, k)).standard_normal((2, th.shape[-1])) * p.noise_std
        th, thm = th + w[0], thm + w[1]
    if p.quantum > 0.0:
        th, thm = np.round(th / p.quantum) * p.quantum, np.round(thm / p.quantum) * p.quantum
    return th, thm
