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

from ..errors import RunError
from .params import DisturbanceParams, MeasurementParams, ParamError, PlantParams
from .rigid import make_rigid

__all__ = ["Plant", "sat", "dzn", "unpack", "STATE_NAMES", "STATE_UNITS", "make_disturbance", "measure",
           "RunawayError", "plausible_state_bound", "ANGLE_BOUND", "RATE_FACTOR"]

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
            raise ParamError(params.source, "n", self.n, f"the rigid model ({params.kind}) has {self.rigid.n} joints")
        for key in ("K", "J", "B", "r", "Km", "Kb", "La", "Ra", "u_max"):
            setattr(self, key, params.vec(key))
        self._check_coefficients()
        self.state_bound = plausible_state_bound(params)
        """Largest plausible |x| per state entry (see :func:`plausible_state_bound`)."""
        # a rigid model may solve eq. (1) in closed form (the single link does)
        closed_form = getattr(self.rigid, "link_acceleration", None)
        if closed_form is not None:
            self.link_acceleration = closed_form
        # and may split off the part of it that is nonlinear at rest (the integrator's N)
        self.nonlinear_acceleration = getattr(self.rigid, "nonlinear_acceleration", None)

    def _check_coefficients(self) -> None:
        """Refuse parameters whose dynamics are not defined in floating point.

        Each value may be valid alone and the model still meaningless: a link with no
        inertia (single link ``lc = 0, I = 0``: D(theta) = 0) or a stiffness whose rate
        overflows (``K = [1e308]``: r^2 K / J = inf).  Raises one :class:`ParamError`
        naming the keys involved.
        """
        src = self.params.source
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            rates = {
                "joint.K, joint.r, joint.J (r^2 K / J, 1/s^2)": self.r * self.r * self.K / self.J,
                "joint.K, joint.r, joint.J (r K / J, 1/s^2)": self.r * self.K / self.J,
                "joint.Km, joint.J (Km / J)": self.Km / self.J,
                "joint.B, joint.J (B / J, 1/s)": self.B / self.J,
                "joint.Kb, joint.La (Kb / La)": self.Kb / self.La,
                "joint.Ra, joint.La (Ra / La, 1/s)": self.Ra / self.La,
                "joint.u_max, joint.La (u_max / La, A/s)": self.u_max / self.La,
            }
        for keys, v in rates.items():
            if not np.all(np.isfinite(v)):
                raise ParamError(src, keys.split(" (")[0], v, f"the rate {keys.split(' (')[1][:-1]} overflows "
                                 "floating point: the values are not a physical joint")
        try:
            D0 = np.asarray(self.rigid.D(np.zeros(self.n)), float)
            ok = bool(np.all(np.isfinite(D0)))
            if ok:
                np.linalg.cholesky(D0)
        except np.linalg.LinAlgError:
            ok = False
        if not ok or not np.all(np.isfinite(self.K / np.diag(D0))):
            raise ParamError(src, "rigid", D0, "the link inertia matrix D(theta) at theta = 0 must be finite and "
                             "positive definite (a single link needs I + m lc^2 > 0)")

    def check_state(self, t: float, x) -> None:
        """Raise :class:`RunawayError` if ``x`` at time ``t`` (s) is non-finite or beyond :attr:`state_bound`."""
        x = np.asarray(x)
        if np.all(np.abs(x) <= self.state_bound):  # False for NaN too
            return
        bad = int(np.flatnonzero(~(np.abs(x) <= self.state_bound))[0])
        name = f"{STATE_NAMES[bad // self.n]}[{bad % self.n + 1}]"
        unit = STATE_UNITS[bad // self.n]
        why = ("is not finite" if not np.isfinite(x[bad]) else
               f"exceeds the plausible bound {self.state_bound[bad]:.3g} {unit} of this model")
        state = ", ".join(f"{STATE_NAMES[j // self.n]}[{j % self.n + 1}]={x[j]:.4g}" for j in range(x.size))
        raise RunawayError(f"{self.params.name}: run stopped at t = {t:.6g} s: {name} = {x[bad]:.4g} {unit} {why} "
                           f"(state: {state})", t=t, x=x.copy())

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


# ---------------------------------------------------------------------- runaway
STATE_UNITS = ("rad", "rad/s", "rad", "rad/s", "A")
"""SI units of the five state blocks of :data:`STATE_NAMES`."""

ANGLE_BOUND = 1.0e4
"""Largest plausible |theta| in rad (about 1600 turns of the link; theta_m: this over r)."""

RATE_FACTOR = 100.0
"""How far beyond its no-load speed (rate) and stall current a plausible state may go."""


class RunawayError(RunError, ArithmeticError):
    """A run whose state became non-finite or implausible: the message names the time, the state and why.

    ``t`` (s) and ``x`` (the state vector) are kept as attributes.
    """

    def __init__(self, message: str, t: float, x):
        super().__init__(message)
        self.t, self.x = t, x


def plausible_state_bound(p: PlantParams) -> np.ndarray:
    """Per-model bound on |x| (5n entries, state order), beyond which a run is a runaway.

    With V = u_max + 4 |disturbance amplitude| (the largest voltage the motor sees):

    * |theta| <= ANGLE_BOUND, |theta_m| <= ANGLE_BOUND / r;
    * |dtheta_m| <= RATE_FACTOR * V / Kb  (no-load speed of the motor at V),
      |dtheta| <= r times that;
    * |i_a| <= RATE_FACTOR * V / Ra  (stall current at V).

    No physical run of the model comes near these (the motor's own electrics bound
    its speed and current); a diverging one passes them long before overflow.
    """
    j = p.joint
    r, Kb, Ra = (np.asarray(getattr(j, k), float) for k in ("r", "Kb", "Ra"))
    volts = np.asarray(j.u_max, float) + 4.0 * abs(p.disturbance.amplitude)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        speed_m = RATE_FACTOR * volts / Kb
        bound = np.concatenate((np.full(p.n, ANGLE_BOUND), r * speed_m, ANGLE_BOUND / r, speed_m,
                                RATE_FACTOR * volts / Ra))
    return np.where(np.isfinite(bound), bound, np.finfo(float).max)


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

    The link sensor rounds to multiples of ``p.quantum`` (rad, link side), the motor
    sensor to multiples of ``p.quantum_m`` (rad, motor side of r).

    The noise of sample k is drawn from a generator seeded with (seed, k), so a
    measurement depends only on the sample index: runs are repeatable and an FMU
    needs no random-generator state.
    """
    th, thm = np.asarray(theta, float), np.asarray(theta_m, float)
    if p.noise_std > 0.0:
        # per joint (last axis): plants stacked on a leading axis (fjedr.sim.batch) get the same noise
        w = np.random.default_rng((p.seed, k)).standard_normal((2, th.shape[-1])) * p.noise_std
        th, thm = th + w[0], thm + w[1]
    if p.quantum > 0.0:
        th = np.round(th / p.quantum) * p.quantum
    if p.quantum_m > 0.0:
        thm = np.round(thm / p.quantum_m) * p.quantum_m
    return th, thm
