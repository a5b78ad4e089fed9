"""The sampled loop of a FAT preset linearised at rest: its stability margin and its disturbance gain.

:func:`rest_loop` linearises plant (at its equilibrium at a link angle) and the controller's step map
(:func:`fjedr.analysis.sampled.sampled_loop`) into one transition matrix; :func:`loop_decay` is its
worst decay rate (the margin `fjedr tune` keeps), :func:`disturbance_gain` the link error per volt of
a voltage disturbance phi(t) of eq. (3) at given frequencies.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.basis import basis_at
from ..core.controller import fat_controller
from ..core.params import ParamError, PlantParams, from_mapping, joint_vector
from ..core.plant import Plant
from ..core.reference import ReferenceParams
from .sampled import sampled_loop

__all__ = ["rest_thetas", "rest_loop", "loop_decay", "disturbance_gain"]


def rest_thetas(table: dict, n: int) -> list[np.ndarray]:
    """Link angles to linearise at: the extremes and the middle of the table's sinusoid reference."""

    ref = from_mapping(ReferenceParams, table.get("reference", {}), prefix="reference.", n=n)
    if ref.kind == "sinusoid":
        c, a = np.asarray(ref.offset, float), np.asarray(ref.amplitude, float)
        return [c - a, c, c + a]
    if ref.kind == "quintic":
        return [np.asarray(ref.q0, float), np.asarray(ref.q1, float)]
    return [np.zeros(n)]


def rest_loop(plant: PlantParams, table: dict, theta, ts: float = 0.01, delay: int = 0,
              weights: str = "adaptive") -> dict:
    """The sampled loop of ``table`` on ``plant`` linearised at rest at the link angle ``theta``.

    The plant is linearised at its equilibrium (:meth:`fjedr.core.plant.Plant.equilibrium`),
    the controller's step map with a constant reference there, after two samples
    (:func:`fjedr.analysis.sampled_loop`; ``weights = "adaptive"``: the weights as states,
    decoupled weight modes removed; ``"frozen"``: held).  Returns its dict (M, Phi,
    Gamma, ...).  Gains the controller refuses raise ParamError.
    """
    n = plant.n
    P = Plant(plant)
    th = joint_vector(theta, n)
    x0, u0 = P.equilibrium(th)
    m = 5 * n
    Ap = np.empty((m, m))
    for j in range(m):
        h = 1e-6 * max(1.0, abs(x0[j]))
        d = np.zeros(m)
        d[j] = h
        Ap[:, j] = (P.rhs(x0 + d, u0) - P.rhs(x0 - d, u0)) / (2 * h)
    Bp = np.zeros((m, n))
    Bp[4 * n:, :] = np.diag(1.0 / P.La)
    Cy = np.zeros((2 * n, m))
    Cy[np.arange(n), np.arange(n)] = 1.0
    Cy[n + np.arange(n), 2 * n + np.arange(n)] = 1.0
    t = dict(table)
    t["reference"] = {"kind": "sinusoid", "offset": th.tolist(), "amplitude": 0.0}
    ctrl = fat_controller(t, plant, ts)
    thm = x0[2 * n:3 * n]
    for _ in range(2):
        ctrl.step(0.0, th, thm)
    rec = {"t": 0.0, "state": ctrl.get_state(), "theta": th, "theta_m": thm, "dtheta": None}
    g = ctrl.gains
    z = basis_at(0.0, g.kw, g.phase)
    return sampled_loop(ctrl, rec, Ap, Bp, Cy, ts, weights=weights, z=z, delay=delay)


def disturbance_gain(plant: PlantParams, table: dict, frequencies, ts: float = 0.01, thetas=None,
                     delay: int = 0) -> np.ndarray:
    """|theta_j / phi| (rad/V) of the sampled loop at rest for a voltage disturbance phi(t) of eq. (3) at ``frequencies``.

    phi is the same on every joint, as in the plant (:class:`fjedr.core.params.DisturbanceParams`),
    and adds to the held command over each sample (the ZOH input Gamma of :func:`rest_loop`,
    weights frozen: the learning is far slower than 0.3-3 Hz).  Returns the largest gain
    over the angles ``thetas`` (default: those of :func:`loop_decay`), shape (len(frequencies), n).
    A sinusoid of amplitude A then gives a link error of about A |theta_j/phi| at that frequency
    (rms A |theta_j/phi| / sqrt 2) in the linear loop, on top of the tracking error.
    """
    n = plant.n
    worst = np.zeros((len(frequencies), n))
    for th in (thetas if thetas is not None else rest_thetas(table, n)):
        L = rest_loop(plant, table, th, ts, delay, weights="frozen")
        M, Gam = L["M"], L["Gamma"]
        B = np.zeros(M.shape[0], complex)
        B[:Gam.shape[0]] = Gam @ np.ones(n)
        for i, f in enumerate(frequencies):
            zf = np.exp(2j * math.pi * float(f) * ts)
            worst[i] = np.maximum(worst[i], np.abs(np.linalg.solve(zf * np.eye(M.shape[0]) - M, B)[:n]))
    return worst


def loop_decay(plant: PlantParams, table: dict, ts: float = 0.01, thetas=None, fast: float = 2.0,
               delay: int = 0) -> float:
    """Worst decay rate (1/s) of the sampled loop linearised at rest, with the weight dynamics.

    At each link angle of ``thetas`` (default :func:`rest_thetas`) the plant is
    linearised at its equilibrium (:meth:`fjedr.core.plant.Plant.equilibrium`) and
    discretised with a zero-order hold; the controller's own step map is
    linearised with the weights as states and a constant reference there
    (:func:`fjedr.analysis.sampled_loop`, decoupled weight modes removed).  The
    result is the smallest -Re(s), s = ln(lambda)/Ts, over the modes with
    |s| >= ``fast`` (the learning modes along z(t) are slower and are counted
    only if they grow faster than 1e-3 1/s).  Negative: unstable.  This is the margin the search
    keeps: the feedback through the quantised angles excites the poorly damped
    motor-on-spring mode, and a preset at an edge of stability fails on
    perturbed plants.  ``delay = 1``: the loop with one sample of command delay
    (:func:`fjedr.analysis.sampled_loop`).
    """

    worst = math.inf
    for th in (thetas if thetas is not None else rest_thetas(table, plant.n)):
        try:
            M = rest_loop(plant, table, th, ts, delay, weights="adaptive")["M"]
        except ParamError:
            return -math.inf
        ev = np.linalg.eigvals(M)
        ev = ev[np.abs(ev) > 1e-9]
        s = np.log(ev.astype(complex)) / ts
        big = s[np.abs(s) >= fast]
        d = -float(big.real.max()) if big.size else math.inf
        grow = float(s.real.max())
        # modes on the unit circle to rounding (sigma = 0 learning directions) are not growth
        worst = min(worst, d, -grow if grow > 1e-3 else math.inf)
    return worst
