"""python-control models of the FJEDR loop and linearised checks along a trajectory.

Models (``control.nlsys``), with the signal names of the CSV columns and FMU
variables, 1-based as in FMI structured naming (``theta[1]``, ``u[2]``; python-control
matches ``theta`` to every ``theta[i]`` and ``theta[1:3]`` to a range of them):

* :func:`plant_nlsys` -- eqs. (1)-(3).  States ``theta[i], dtheta[i], theta_m[i],
  dtheta_m[i], i_a[i]`` (the order of :mod:`fjedr.plant`), inputs ``u[i]`` (V, the
  voltage at the motor terminals) and ``phi[i]`` (V, disturbance of eq. 3), outputs
  ``theta[i], theta_m[i], dtheta[i]``.  The saturation (4) is identity unless the
  parameter ``plant_saturate`` is true: the linear models are valid only where the
  command is inside +-u_max, and the analysis marks the samples where it is not.
* :func:`controller_nlsys` -- the continuous-time counterpart of a discrete
  controller (:class:`~fjedr.controller.FatController` or
  :class:`~fjedr.baseline.BaselineController`): inputs ``theta[i], theta_m[i]``
  (and ``dtheta[i]`` for a FAT controller with ``velocity = "measured"``), output
  ``u[i]``, the command before clipping.
* :func:`closed_loop` -- ``control.interconnect`` of the two by signal name.

Parameter keys are unique across blocks (``interconnect`` hands one dict to every
block): ``plant_saturate`` (bool) for the plant, ``ctrl_W`` (frozen packed FAT
weights, shape (n, 2n+2, beta)) for the FAT controller.

Continuous approximation of the discrete differentiators
-------------------------------------------------------
The controllers differentiate sampled angles with the backward-Euler filter
``y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + Ts)`` (:mod:`fjedr.differentiator`).
Expanding its transfer function (z - 1) / ((tau + Ts) z - tau) for small s Ts gives
``s / (tau_eq s + 1)`` with ``tau_eq = tau + Ts/2`` (:func:`tau_equivalent`): the
filter lag plus the half-sample lag of the backward difference (tau = 0: tau_eq =
Ts/2).  Each differentiator is one state, the low-passed signal ``w`` with
``tau_eq dw/dt = x - w`` and ``y = (x - w) / tau_eq``.  The continuous model
ignores the zero-order hold (another Ts/2 of lag at the plant input); the delay
margin of the continuous loop is therefore compared with Ts/2, and the check that
is exact for the implemented law is the sampled one (:func:`analyze`), which
linearises the discrete step map itself.

FAT weights
-----------
``weights="frozen"`` (default): the packed weights are parameters (``ctrl_W``) held at
the values the run reached at each analysis point; the controller is then linear in
its states and inputs at frozen time (the basis z(t) and the reference are
evaluated at the point's time).  ``weights="adaptive"``: the weights are states with
the update laws of :func:`fjedr.controller.weight_rates`.  At frozen time only the
component of each weight row along z(t) affects the loop; the beta - 1 orthogonal
components of every row are decoupled modes at ``-sigma/q`` (continuous) or
``1 - Ts sigma/q`` (sampled), i.e. at 0 / 1 with the paper's sigma = 0.  They are
removed exactly by a change of basis before eigenvalues and margins are computed
(:func:`reduce_weight_modes`), and reported separately.
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
import sys
import time as _time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .campaign import BOUNDS
from .params import PlantParams, load_plant
from .plant import Plant, make_disturbance, sat, unpack

__all__ = [
    "signal_names",
    "tau_equivalent",
    "plant_nlsys",
    "controller_nlsys",
    "closed_loop",
    "controller_op",
    "flatten_state",
    "discrete_controller_jacobian",
    "sampled_loop",
    "reduce_weight_modes",
    "loop_margins",
    "linearize_point",
    "ltv_growth",
    "paper_conditions",
    "analyze",
    "PlantFmu",
    "fmu_step_jacobian",
    "zoh_step_matrices",
    "entrywise_relative_error",
    "fmu_linearization_check",
    "fmu_params_mismatch",
    "to_jsonable",
]


# --------------------------------------------------------------------------- names
def signal_names(base: str, n: int) -> list[str]:
    """``[base[1], ..., base[n]]``: FMI structured names, shared with the CSV columns."""
    return [f"{base}[{i + 1}]" for i in range(n)]


def _weight_names(n: int, beta: int) -> list[str]:
    """State names of the packed weights W (n, 2n+2, beta), flattened in C order."""
    names = []
    for j in range(n):
        for c in range(2 * n + 2):
            for b in range(beta):
                if c < n:
                    names.append(f"W_D[{j + 1},{c + 1},{b + 1}]")
                elif c < 2 * n:
                    names.append(f"W_C[{j + 1},{c - n + 1},{b + 1}]")
                elif c == 2 * n:
                    names.append(f"W_g[{j + 1},{b + 1}]")
                else:
                    names.append(f"W_eta[{j + 1},{b + 1}]")
    return names


def tau_equivalent(tau: float, ts: float) -> float:
    """Time constant (s) of the continuous s/(tau_eq s + 1) matching the discrete differentiator.

    ``tau_eq = tau + ts/2``: first-order match in s*ts of the backward-Euler filter
    (z - 1) / ((tau + ts) z - tau) (see the module docstring).
    """
    return float(tau) + 0.5 * float(ts)


# --------------------------------------------------------------------------- plant
def plant_nlsys(plant, name: str = "plant"):
    """The FJEDR plant of eqs. (1)-(3) as a ``control.nlsys``.

    Parameters
    ----------
    plant : PlantParams or Plant or str
        Plant parameters, a built plant, or the name/path of a plant TOML file.
    name : str
        System name in interconnections.

    Returns
    -------
    control.NonlinearIOSystem
        States ``theta[i], dtheta[i], theta_m[i], dtheta_m[i], i_a[i]`` (rad, rad/s,
        rad, rad/s, A); inputs ``u[i]`` (V, terminal voltage) and ``phi[i]`` (V);
        outputs ``theta[i], theta_m[i], dtheta[i]``.  Parameter ``plant_saturate``
        (default False): apply sat() of eq. (4) to ``u`` (True for nonlinear
        simulation; the linearisation treats the saturation as identity).
    """
    import control as ct

    if isinstance(plant, (str, Path)):
        plant = load_plant(plant)
    if isinstance(plant, PlantParams):
        plant = Plant(plant)
    n = plant.n
    u_max = plant.u_max

    def updfcn(t, x, u, params):
        ua = u[:n]
        if params.get("plant_saturate", False):
            ua = sat(ua, u_max)
        return plant.rhs(x, ua, u[n:2 * n])

    def outfcn(t, x, u, params):
        th, dth, thm, _, _ = unpack(x, n)
        return np.concatenate((th, thm, dth))

    states = [s for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a") for s in signal_names(b, n)]
    sys = ct.nlsys(updfcn, outfcn, name=name, states=states,
                   inputs=signal_names("u", n) + signal_names("phi", n),
                   outputs=signal_names("theta", n) + signal_names("theta_m", n) + signal_names("dtheta", n),
                   params={"plant_saturate": False})
    sys.fjedr_plant = plant
    return sys


# --------------------------------------------------------------------------- controllers
def _kind(ctrl) -> str:
    name = type(ctrl).__name__
    if name == "FatController":
        return "fat"
    if name == "BaselineController":
        return "baseline"
    raise TypeError(f"no continuous-time model for a controller of type {name}")


def _reference_of(ctrl):
    ref = getattr(ctrl, "_ref", None) if _kind(ctrl) == "fat" else getattr(ctrl, "reference", None)
    return ref


def controller_nlsys(ctrl, weights: str = "frozen", reference: Callable | None = None, name: str = "ctrl"):
    """Continuous-time model of a discrete controller, as a ``control.nlsys``.

    Parameters
    ----------
    ctrl : FatController or BaselineController
        The discrete controller (its gains, sample time and reference are used).
    weights : {"frozen", "adaptive"}
        FAT only: weights as the parameter ``ctrl_W`` (frozen) or as states.
    reference : callable, optional
        ``ref(t) -> (theta_d, dtheta_d, ddtheta_d)``; default: the controller's own.
    name : str
        System name in interconnections.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``theta[i], theta_m[i]`` (+ ``dtheta[i]`` if the FAT controller
        measures velocity), output ``u[i]`` (V, unclipped command).

        Baseline states: ``x_I[i]`` (V, speed-loop integrator) and ``w_m[i]``
        (rad, low-pass of theta_m for its differentiator).  The anti-windup is not
        modelled (saturation is identity in the linear analysis).

        FAT states: ``w_v[i]`` (rad, low-pass of theta, if velocity is estimated),
        ``w_md[i]`` (rad, low-pass of theta_md), then the weights ``W_D[j,k,b]``,
        ``W_C[j,k,b]``, ``W_g[j,b]``, ``W_eta[j,b]`` if ``weights = "adaptive"``.
        Laws: eqs. (7), (13), (15), (19) via the pure functions of
        :mod:`fjedr.controller`, the differentiators as in :func:`tau_equivalent`.
    """
    import control as ct

    kind = _kind(ctrl)
    n, ts = ctrl.n, ctrl.ts
    ref = reference or _reference_of(ctrl)
    if ref is None:
        raise ValueError("the controller has an external reference: pass reference=callable")
    theta_n, thetam_n, u_n = signal_names("theta", n), signal_names("theta_m", n), signal_names("u", n)

    if kind == "baseline":
        tq = tau_equivalent(ctrl.params.tau_v, ts)
        kp, kv, Ti, r = ctrl.kp * np.ones(n), ctrl.kv * np.ones(n), ctrl.Ti * np.ones(n), ctrl.r

        def _law(t, x, u):
            x_I, w_m = x[:n], x[n:]
            th, thm = u[:n], u[n:2 * n]
            th_d, dth_d, _ = ref(t)
            w = r * (thm - w_m) / tq
            ew = np.asarray(dth_d) + kp * (np.asarray(th_d) - th) - w
            return x_I, w_m, thm, ew

        def updfcn(t, x, u, params):
            x_I, w_m, thm, ew = _law(t, x, u)
            return np.concatenate((kv / Ti * ew, (thm - w_m) / tq))

        def outfcn(t, x, u, params):
            x_I, _, _, ew = _law(t, x, u)
            return kv * ew + x_I

        sys = ct.nlsys(updfcn, outfcn, name=name, inputs=theta_n + thetam_n, outputs=u_n,
                       states=signal_names("x_I", n) + signal_names("w_m", n), params={})
        sys.fjedr_info = {"kind": kind, "tau_eq": {"theta_m": tq}, "weights": None, "n_filter": 2 * n}
        return sys

    from .controller import estimates, fictitious_control, voltage_control, weight_rates

    if weights not in ("frozen", "adaptive"):
        raise ValueError(f"weights must be 'frozen' or 'adaptive', got {weights!r}")
    g = ctrl.gains
    beta = g.beta
    measured = ctrl.params.velocity == "measured"
    tv, tm = tau_equivalent(ctrl.params.tau_v, ts), tau_equivalent(ctrl.params.tau_md, ts)
    nf = (0 if measured else n) + n
    wshape = (n, 2 * n + 2, beta)
    nw = int(np.prod(wshape)) if weights == "adaptive" else 0
    W_default = np.array(ctrl.W)

    def _law(t, x, u, params):
        th, thm = u[:n], u[n:2 * n]
        if measured:
            dth, w_md = u[2 * n:3 * n], x[:n]
        else:
            w_v, w_md = x[:n], x[n:2 * n]
            dth = (th - w_v) / tv
        W = x[nf:].reshape(wshape) if nw else np.asarray(params.get("ctrl_W", W_default), float)
        z = np.sin(g.kw * t + g.phase)
        z[0] = 1.0
        D_hat, C_hat, g_hat, eta_hat = estimates(W, z)
        th_d, dth_d, ddth_d = (np.broadcast_to(np.asarray(a, float), (n,)) for a in ref(t))
        theta_md, e, S, v, dv = fictitious_control(th, dth, th_d, dth_d, ddth_d, D_hat, C_hat, g_hat,
                                                   g.K_D, g.Lambda, g.r_inv)
        dtheta_md = (theta_md - w_md) / tm
        u_unsat, e_theta = voltage_control(thm, theta_md, dtheta_md, eta_hat, g.Kb_hat, g.alpha)
        return dict(z=z, W=W, dth=dth, S=S, v=v, dv=dv, e_theta=e_theta, dtheta_md=dtheta_md, u=u_unsat)

    def updfcn(t, x, u, params):
        s = _law(t, x, u, params)
        parts = [] if measured else [s["dth"]]
        parts.append(s["dtheta_md"])
        if nw:
            parts.append(weight_rates(s["z"], s["S"], s["v"], s["dv"], s["e_theta"], s["W"],
                                      g.inv_q, g.sigma).ravel())
        return np.concatenate(parts)

    def outfcn(t, x, u, params):
        return _law(t, x, u, params)["u"]

    states = ([] if measured else signal_names("w_v", n)) + signal_names("w_md", n)
    if nw:
        states += _weight_names(n, beta)
    inputs = theta_n + thetam_n + (signal_names("dtheta", n) if measured else [])
    sys = ct.nlsys(updfcn, outfcn, name=name, inputs=inputs, outputs=u_n, states=states,
                   params={"ctrl_W": W_default})
    sys.fjedr_info = {"kind": kind, "weights": weights, "n_filter": nf, "beta": beta,
                      "tau_eq": ({} if measured else {"theta": tv}) | {"theta_md": tm}}
    return sys


def closed_loop(plant_sys, ctrl_sys, name: str = "loop"):
    """``control.interconnect`` of plant and controller by signal name.

    External inputs ``phi[i]`` (V); outputs ``theta[i], theta_m[i], dtheta[i], u[i]``.
    State vector: the plant's 5n states, then the controller's.
    """
    import control as ct

    n = plant_sys.fjedr_plant.n
    outs = signal_names("theta", n) + signal_names("theta_m", n) + signal_names("dtheta", n)
    return ct.interconnect([plant_sys, ctrl_sys], name=name, inplist=signal_names("phi", n),
                           inputs=signal_names("phi", n),
                           outlist=[f"plant.{s}" for s in outs] + [f"ctrl.u[{i + 1}]" for i in range(n)],
                           outputs=outs + signal_names("u", n), check_unused=False)


def controller_op(ctrl, state: dict, diag: dict, theta, weights: str = "frozen"):
    """Continuous controller state and parameters matching a discrete state at a sample.

    ``state`` is ``ctrl.get_state()`` before the step, ``diag`` the diagnostics
    after it, ``theta`` the angles the step was given.  The low-pass states are
    ``w = x - tau_eq y`` so that the continuous derivative estimate equals the one
    the discrete controller computed; weights are those the step used.
    Returns ``(x_ctrl, params)``.
    """
    kind = _kind(ctrl)
    n, ts = ctrl.n, ctrl.ts
    if kind == "baseline":
        tq = tau_equivalent(ctrl.params.tau_v, ts)
        w = np.asarray(diag.get("w", np.zeros(n)), float)
        thm = np.asarray(diag["_theta_m"], float)
        return np.concatenate((np.asarray(state["x_I"], float), thm - tq * w / ctrl.r)), {}
    W = np.array(state["W"], float)
    tv, tm = tau_equivalent(ctrl.params.tau_v, ts), tau_equivalent(ctrl.params.tau_md, ts)
    parts = []
    if ctrl.params.velocity != "measured":
        parts.append(np.asarray(theta, float) - tv * np.asarray(diag["dtheta"], float))
    parts.append(np.asarray(diag["theta_md"], float) - tm * np.asarray(diag["dtheta_md"], float))
    if weights == "adaptive":
        parts.append(W.ravel())
    return np.concatenate(parts), {"ctrl_W": W}


# --------------------------------------------------------------------------- discrete step map
_NOT_STATE = frozenset({"last", "ts", "kind", "version"})


def flatten_state(state: dict, exclude=()) -> tuple[np.ndarray, list]:
    """Float leaves of a JSON-safe controller state as one vector.

    Keys in ``_NOT_STATE`` (diagnostics, sample time, tags) and in ``exclude`` are
    skipped, as are ints, bools and strings (counters, flags).  Returns the vector
    and a spec ``[(path, shape), ...]`` for :func:`_unflatten_into`.
    """
    vals, spec = [], []

    def walk(node, path):
        if isinstance(node, dict):
            for k in node:
                if k in _NOT_STATE or k in exclude:
                    continue
                walk(node[k], path + (k,))
        elif isinstance(node, (list, float)) and not isinstance(node, bool):
            a = np.asarray(node)
            if a.dtype.kind == "f" and a.size:
                spec.append((path, a.shape))
                vals.append(a.ravel())

    walk(state, ())
    return (np.concatenate(vals) if vals else np.zeros(0)), spec


def _unflatten_into(state: dict, spec, vec) -> dict:
    """A copy of ``state`` with the leaves of ``spec`` replaced by the entries of ``vec``.

    Only the dicts on the way to a replaced leaf are copied; other values are shared
    with ``state`` (set_state implementations copy what they keep).
    """
    out = dict(state)
    i = 0
    for path, shape in spec:
        size = int(np.prod(shape)) if shape else 1
        chunk = vec[i:i + size]
        i += size
        node = out
        for k in path[:-1]:
            if node[k] is (state_node := _get_path(state, path[:path.index(k) + 1])):
                node[k] = dict(state_node)
            node = node[k]
        node[path[-1]] = chunk.reshape(shape).tolist() if shape else float(chunk[0])
    return out


def _get_path(d, path):
    for k in path:
        d = d[k]
    return d


def _spec_slices(spec, key):
    """Index range of key ``key`` (first path element) in a flattened state."""
    i = 0
    for path, shape in spec:
        size = int(np.prod(shape)) if shape else 1
        if path[0] == key:
            return slice(i, i + size)
        i += size
    return None


def discrete_controller_jacobian(ctrl, state: dict, t: float, theta, theta_m, dtheta=None,
                                 weights: str = "frozen", eps: float = 1e-6):
    """Linearise the implemented discrete step map by central differences.

    The step at sample time ``t`` maps (controller state c_k, measured y_k) to
    (unclipped command u_k, state c_{k+1})::

        c_{k+1} = F_c c_k + F_y y_k,   u_k = H_c c_k + H_y y_k

    with y = [theta, theta_m] (+ dtheta if the controller takes it).  Each
    evaluation restores ``state`` with ``set_state`` on the controller and calls
    ``step``; the controller is left in ``state`` afterwards.  For FAT with
    ``weights="frozen"`` the weights are held at their value in ``state`` (not
    part of c).  Steps are ``eps * max(1, |value|)``.

    Returns
    -------
    dict with F_c, F_y, H_c, H_y (arrays), ``spec`` (state layout), ``c0``,
    ``u0`` (unclipped command at the point) and ``W_slice`` (weights in c, or None).
    """
    kind = _kind(ctrl)
    n = ctrl.n
    exclude = ("W",) if (kind == "fat" and weights == "frozen") else ()
    c0, spec = flatten_state(state, exclude)
    takes_dtheta = kind == "fat" and ctrl.params.velocity == "measured"
    y0 = np.concatenate([np.asarray(theta, float), np.asarray(theta_m, float)]
                        + ([np.asarray(dtheta, float)] if takes_dtheta else []))

    def f(c, y):
        ctrl.set_state(_unflatten_into(state, spec, c))
        ctrl.step(t, y[:n], y[n:2 * n], dtheta=y[2 * n:3 * n] if takes_dtheta else None)
        u = np.array(ctrl.diagnostics()["u_unsat"], float)
        c_next, _ = flatten_state(ctrl.get_state(), exclude)
        return np.concatenate((c_next, u))

    base = f(c0, y0)
    nc = c0.size
    cols_c, cols_y = [], []
    for j in range(nc):
        h = eps * max(1.0, abs(c0[j]))
        d = np.zeros(nc)
        d[j] = h
        cols_c.append((f(c0 + d, y0) - f(c0 - d, y0)) / (2 * h))
    for j in range(y0.size):
        h = eps * max(1.0, abs(y0[j]))
        d = np.zeros(y0.size)
        d[j] = h
        cols_y.append((f(c0, y0 + d) - f(c0, y0 - d)) / (2 * h))
    ctrl.set_state(state)
    Jc = np.array(cols_c).T.reshape(nc + n, nc)
    Jy = np.array(cols_y).T
    return {"F_c": Jc[:nc], "F_y": Jy[:nc], "H_c": Jc[nc:], "H_y": Jy[nc:], "c0": c0, "u0": base[nc:],
            "spec": spec, "W_slice": _spec_slices(spec, "W") if not exclude and kind == "fat" else None}


def _null_basis_transform(size: int, w_slice: slice, z: np.ndarray):
    """Orthogonal T and the kept columns: weight rows -> [z/|z|, orthonormal complement]."""
    beta = z.size
    zn = z / np.linalg.norm(z)
    # Householder-free orthonormal completion of zn
    Q, _ = np.linalg.qr(np.column_stack([zn, np.eye(beta)]))
    Q = Q[:, :beta]
    Q[:, 0] = zn  # fix the sign so the first column is +z/|z|
    T = np.eye(size)
    keep = np.ones(size, bool)
    for start in range(w_slice.start, w_slice.stop, beta):
        T[start:start + beta, start:start + beta] = Q
        keep[start + 1:start + beta] = False
    return T, keep


def reduce_weight_modes(A, B, C, w_slice: slice | None, z, D=None):
    """Remove the decoupled weight modes of a FAT realisation at frozen time.

    Every weight row W[j, c, :] enters the loop only through W[j, c, :] @ z(t), and
    its rate has the form z * (signal) + (sigma/q) W[j, c, :]: the beta - 1
    components orthogonal to z(t) are neither controllable nor observable and
    evolve alone.  An orthogonal change of basis per row ([z/|z|, complement])
    makes this block-diagonal; the function returns the realisation without them
    and the eigenvalues of the removed block.

    Parameters
    ----------
    A, B, C : arrays of a state-space realisation (B, C may be None)
    w_slice : slice of the weight states in the state vector (None: nothing to do)
    z : (beta,) basis at the frozen time

    Returns
    -------
    A_r, B_r, C_r, D, removed_eigs
    """
    if w_slice is None:
        return A, B, C, D, np.zeros(0)
    T, keep = _null_basis_transform(A.shape[0], w_slice, np.asarray(z, float))
    At = T.T @ A @ T
    removed = np.diag(At)[~keep].copy()
    Ar = At[np.ix_(keep, keep)]
    Br = None if B is None else (T.T @ B)[keep]
    Cr = None if C is None else (C @ T)[:, keep]
    return Ar, Br, Cr, D, removed


# --------------------------------------------------------------------------- margins
def _freqresp(A, B, C, D, s):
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
    out = {"Ms": ms, "wms": wms, "closed_loop_stable": stable}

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


# --------------------------------------------------------------------------- sampled loop
def sampled_loop(ctrl, rec: dict, Ap, Bp, Cy, ts: float, weights: str = "frozen", z=None,
                 reduce: bool = True) -> dict:
    """The sampled-data loop at one sample: ZOH plant closed with the discrete step map.

    The plant linearised at the sample, (Ap, Bp, Cy) from voltage to the
    controller's inputs, is discretised with a zero-order hold at ``ts``
    (``control.sample_system``): x_{k+1} = Phi x_k + Gamma u_k.  The controller's
    step is linearised by :func:`discrete_controller_jacobian`.  With u_k = H_c c_k +
    H_y C x_k and c_{k+1} = F_c c_k + F_y C x_k the loop matrix on [x; c] is::

        M = [[Phi + Gamma H_y C, Gamma H_c], [F_y C, F_c]]

    ``reduce=False`` keeps the decoupled weight modes (adaptive FAT) in M.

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
    M = np.block([[Phi + Gam @ Hy @ Cy, Gam @ Hc], [Fy @ Cy, Fc]])
    return {"Phi": Phi, "Gamma": Gam, "F_c": Fc, "F_y": Fy, "H_c": Hc, "H_y": Hy, "M": M, "u0": jac["u0"],
            "removed": removed, "spec": jac["spec"]}


# --------------------------------------------------------------------------- one point
@dataclasses.dataclass
class _Models:
    plant_sys: Any
    ctrl_sys: Any
    loop_sys: Any
    weights: str


def _ss_parts(sys):
    return (np.asarray(sys.A, float), np.asarray(sys.B, float), np.asarray(sys.C, float), np.asarray(sys.D, float))


def linearize_point(models: _Models, ctrl, rec: dict, x: np.ndarray, u_applied, phi, ts: float,
                    bode_omega=None) -> dict:
    """All linear checks at one sample of a run.

    Parameters
    ----------
    models : the plant, controller and closed-loop nlsys (see :func:`analyze`)
    ctrl : the discrete controller (its state is set and restored)
    rec : the recorded sample: ``t``, ``k``, ``state`` (before the step),
        ``diag`` (after it), ``theta``, ``theta_m``, ``dtheta`` (controller inputs)
    x : (5n,) plant state at the sample; u_applied, phi : (n,) V held over the interval

    Returns
    -------
    dict of numbers (see :func:`analyze`), plus ``_bode`` data if ``bode_omega`` is given.
    """
    import control as ct

    n = ctrl.n
    t = float(rec["t"])
    kind = _kind(ctrl)
    weights = models.weights if kind == "fat" else "frozen"
    # ---- continuous: plant and controller linearised separately, then the loop
    P = ct.linearize(models.plant_sys, x, np.concatenate((u_applied, phi)), t=t)
    Ap, Bp, Cp, _ = _ss_parts(P)
    Bp = Bp[:, :n]                                  # voltage inputs only
    xc, params = controller_op(ctrl, rec["state"], rec["diag"], rec["theta"], weights)
    uc = np.concatenate([rec["theta"], rec["theta_m"]] + ([rec["dtheta"]] if models.ctrl_sys.ninputs == 3 * n
                                                          else []))
    K = ct.linearize(models.ctrl_sys, xc, uc, t=t, params=params)
    Ak, Bk, Ck, Dk = _ss_parts(K)
    z = None
    w_slice = None
    removed_ct = np.zeros(0)
    if kind == "fat" and weights == "adaptive":
        g = ctrl.gains
        z = np.sin(g.kw * t + g.phase)
        z[0] = 1.0
        nf = models.ctrl_sys.fjedr_info["n_filter"]
        w_slice = slice(nf, Ak.shape[0])
        Ak, Bk, Ck, _, removed_ct = reduce_weight_modes(Ak, Bk, Ck, w_slice, z)
    Cy = Cp[: Bk.shape[1]]                            # theta, theta_m (, dtheta) rows
    # closed loop (plant input = controller output): the full linearised interconnection
    Acl = np.block([[Ap + Bp @ Dk @ Cy, Bp @ Ck], [Bk @ Cy, Ak]])
    eig_ct = np.linalg.eigvals(Acl)
    # cross-check with control.interconnect's own linearisation
    xl = np.concatenate((x, xc))
    Lsys = ct.linearize(models.loop_sys, xl, phi, t=t, params=params)
    A_ic = np.asarray(Lsys.A, float)
    if w_slice is not None:
        A_ic, _, _, _, _ = reduce_weight_modes(A_ic, None, None, slice(5 * n + w_slice.start, A_ic.shape[0]), z)
    eig_ic = np.linalg.eigvals(A_ic)
    # loop broken at the plant voltage input: L = -K P
    A_L = np.block([[Ap, np.zeros((Ap.shape[0], Ak.shape[0]))], [Bk @ Cy, Ak]])
    B_L = np.vstack([Bp, np.zeros((Ak.shape[0], n))])
    C_L = -np.hstack([Dk @ Cy, Ck])
    D_L = np.zeros((n, n))
    m_ct = loop_margins(A_L, B_L, C_L, D_L)
    # ---- sampled: ZOH plant with the discrete step map
    sd = sampled_loop(ctrl, rec, Ap, Bp, Cy, ts, weights, z)
    Phi, Gam, Fc, Fy, Hc, Hy, M = (sd[k_] for k_ in ("Phi", "Gamma", "F_c", "F_y", "H_c", "H_y", "M"))
    removed_dt = sd["removed"]
    eig_dt = np.linalg.eigvals(M)
    A_Ld = np.block([[Phi, np.zeros((Phi.shape[0], Fc.shape[0]))], [Fy @ Cy, Fc]])
    B_Ld = np.vstack([Gam, np.zeros((Fc.shape[0], n))])
    C_Ld = -np.hstack([Hy @ Cy, Hc])
    m_dt = loop_margins(A_Ld, B_Ld, C_Ld, D_L, dt=ts)
    for m in (m_ct, m_dt):
        if not m["closed_loop_stable"]:  # margins of an unstable loop are not margins
            m.update(gm=math.nan, gm_db=math.nan, pm=math.nan, Ms=math.nan, dm=0.0)
    i_ct = int(np.argmax(eig_ct.real))
    i_dt = int(np.argmax(np.abs(eig_dt)))
    out = {
        "t": t,
        "k": int(rec["k"]),
        "max_real_eig": float(eig_ct.real[i_ct]),
        "dominant_eig": [float(eig_ct[i_ct].real), float(eig_ct[i_ct].imag)],
        "max_real_eig_interconnect": float(eig_ic.real.max()),
        "spectral_radius": float(np.abs(eig_dt[i_dt])),
        "dominant_eig_sampled": [float(eig_dt[i_dt].real), float(eig_dt[i_dt].imag)],
        "loop_stable": m_ct["closed_loop_stable"], "loop_stable_sampled": m_dt["closed_loop_stable"],
        "gm": m_ct["gm"], "gm_db": m_ct["gm_db"], "pm": m_ct["pm"], "dm": m_ct["dm"], "Ms": m_ct["Ms"],
        "wgc": m_ct["wgc"],
        "gm_sampled": m_dt["gm"], "pm_sampled": m_dt["pm"], "dm_sampled": m_dt["dm"], "Ms_sampled": m_dt["Ms"],
        "wgc_sampled": m_dt["wgc"],
        "u_unsat": [float(v) for v in np.atleast_1d(rec["diag"]["u_unsat"])],
        "u_unsat_step_map": [float(v) for v in sd["u0"]],
        "removed_weight_modes": {"continuous_max_real": float(removed_ct.real.max()) if removed_ct.size else None,
                                 "sampled_max_abs": float(np.abs(removed_dt).max()) if removed_dt.size else None,
                                 "count": int(removed_ct.size)},
    }
    out["eigs"] = [[float(e.real), float(e.imag)] for e in eig_ct]          # pole maps of the report
    out["eigs_sampled"] = [[float(e.real), float(e.imag)] for e in eig_dt]
    out["_loop"] = {"continuous": [m.tolist() for m in (A_L, B_L, C_L, D_L)],
                    "sampled": [m.tolist() for m in (A_Ld, B_Ld, C_Ld, D_L)]}
    if bode_omega is not None:
        Lw = _freqresp(A_L, B_L, C_L, D_L, 1j * bode_omega)
        wd = bode_omega[bode_omega < math.pi / ts]
        Lwd = _freqresp(A_Ld, B_Ld, C_Ld, D_L, np.exp(1j * wd * ts))
        out["_bode"] = {"t": t, "omega": bode_omega.tolist(),
                        "mag": [np.abs(Lw[:, i, i]).tolist() for i in range(n)],
                        "phase_deg": [np.degrees(np.unwrap(np.angle(Lw[:, i, i]))).tolist() for i in range(n)],
                        "omega_sampled": wd.tolist(),
                        "mag_sampled": [np.abs(Lwd[:, i, i]).tolist() for i in range(n)],
                        "phase_deg_sampled": [np.degrees(np.unwrap(np.angle(Lwd[:, i, i]))).tolist()
                                              for i in range(n)]}
    return out


# --------------------------------------------------------------------------- recording a run
class _Recorder:
    """Wraps a controller in a run and keeps its state and inputs at chosen samples."""

    def __init__(self, ctrl, indices):
        self.ctrl, self.indices, self.k, self.records = ctrl, set(int(i) for i in indices), 0, {}

    @property
    def params(self):
        """The wrapped controller's parameters (``simulate`` records what they allow, e.g. V_tracking)."""
        return self.ctrl.params

    def reset(self):
        self.ctrl.reset()
        self.k = 0

    def step(self, t, theta, theta_m, dtheta=None, **kw):
        k = self.k
        rec = None
        if k in self.indices:
            rec = {"k": k, "t": float(t), "state": json.loads(json.dumps(self.ctrl.get_state())),
                   "theta": np.array(theta, float), "theta_m": np.array(theta_m, float),
                   "dtheta": None if dtheta is None else np.array(dtheta, float)}
        u = self.ctrl.step(t, theta, theta_m, dtheta=dtheta, **kw)
        if rec is not None:
            rec["diag"] = {k_: np.array(v, float) for k_, v in self.ctrl.diagnostics().items()}
            rec["diag"]["_theta_m"] = np.array(theta_m, float)
            self.records[k] = rec
        self.k += 1
        return u

    def diagnostics(self):
        return self.ctrl.diagnostics()


def ltv_growth(models: _Models, ctrl, records: dict, X, UA, ts: float, marks, weights: str = "frozen") -> dict:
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
                          z=_basis_at(ctrl, r["t"]) if weights == "adaptive" else None, reduce=False)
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


def _basis_at(ctrl, t):
    g = ctrl.gains
    z = np.sin(g.kw * t + g.phase)
    z[0] = 1.0
    return z


def _segments(time, mask) -> list[list[float]]:
    """[t_start, t_end] of the runs of True in ``mask`` (end = start of the next sample)."""
    segs = []
    dt = float(time[1] - time[0]) if time.size > 1 else 0.0
    k = 0
    while k < mask.size:
        if mask[k]:
            j = k
            while j + 1 < mask.size and mask[j + 1]:
                j += 1
            segs.append([float(time[k]), float(time[j] + dt)])
            k = j + 1
        else:
            k += 1
    return segs


# --------------------------------------------------------------------------- paper conditions
def _fit_time_basis(Z, F):
    """Least-squares weights of F (N, m) on the basis rows Z (N, beta); residuals."""
    Wf, *_ = np.linalg.lstsq(Z, F, rcond=None)
    return Wf, F - Z @ Wf


def paper_conditions(plant_params: PlantParams, ctrl, res, ts: float) -> dict:
    """The paper's own stability conditions for the gains and the plant, with numbers from a run.

    * P of eq. (27) and condition (28) (P positive definite);
    * A of (22)-(23) over the run (D_i = r^-1 K^-1 D(theta) of the true plant, its
      symmetric part for n > 1, and Kb_hat);
    * delta of (32);
    * the approximation errors: the "ideal" weights W* are taken as the least-squares
      fit, over the run, of the true D_i(theta(t)), C_i(theta(t), dtheta(t)),
      g_i(theta(t)) and eta(t) of (16) on the controller's basis z(t); eps_D, eps_C,
      eps_g, eps_eta are the residuals of that fit, and eps_1 = -(eps_D dv + eps_C v +
      eps_g) is the residual of (14) (v, dv from the true states);
    * the ultimate bound (38) on |[S; e_theta]| (infinite when delta = 0), against
      the value the run reached (max over its second half, true states);
    * which assumptions the run violates.
    """
    from .controller import p_matrix

    n = plant_params.n
    plant = Plant(plant_params)
    p = ctrl.params
    g = ctrl.gains
    out: dict = {}
    P = p_matrix(g.K_D, g.Kb_hat, g.alpha)
    eigP = np.linalg.eigvalsh(P)
    prod = g.K_D * g.Kb_hat * g.alpha
    out["P_eigenvalues"] = eigP.tolist()
    out["lambda_min_P"] = float(eigP.min())
    out["P_positive_definite"] = bool(eigP.min() > 0)
    out["condition_28"] = {"K_D*Kb_hat*alpha": prod.tolist(), "holds": bool(np.all(g.K_D > 0) and np.all(prod > 0.25))}

    t = res.time
    X = np.column_stack([res.joint(b, n) for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")])
    th, dth, thm, dthm, ia = (X[:, b * n:(b + 1) * n] for b in range(5))
    rK = plant.r * plant.K
    Dm = np.array([plant.rigid.D(x) for x in th])
    Cm = np.array([plant.rigid.C(a, b) for a, b in zip(th, dth)])
    gv = np.array([plant.rigid.g(x) for x in th])
    D_i, C_i, g_i = Dm / rK[None, :, None], Cm / rK[None, :, None], gv / rK[None, :]
    symD = 0.5 * (D_i + np.transpose(D_i, (0, 2, 1)))
    eD = np.linalg.eigvalsh(symD)
    lam_min_A = float(min(eD.min(), g.Kb_hat.min()))
    lam_max_A = float(max(eD.max(), g.Kb_hat.max()))
    out["lambda_min_A"], out["lambda_max_A"] = lam_min_A, lam_max_A
    out["D_i_range"] = [float(eD.min()), float(eD.max())]
    out["A_note"] = ("A = diag(D_i, Kb_hat) of (22)-(23) with the true D_i = r^-1 K^-1 D(theta) along the run"
                     + ("; for n > 1 the symmetric part of D_i (V of (21) holds only if r K is a multiple of I)"
                        if n > 1 else ""))
    qs = {"D": g.q_D, "C": g.q_C, "g": g.q_g, "eta": g.q_eta}
    sig = {"D": np.asarray(p.sigma_D, float) * np.ones(n), "C": np.asarray(p.sigma_C, float) * np.ones(n),
           "g": np.asarray(p.sigma_g, float) * np.ones(n), "eta": np.asarray(p.sigma_eta, float) * np.ones(n)}
    terms = {"P/A": float(eigP.min() / lam_max_A)}
    for key in qs:
        terms[f"sigma_{key}/lambda_max(Q_{key})"] = float(sig[key].min() / qs[key].max())
    delta = min(terms.values())
    out["delta_terms"] = terms
    out["delta"] = float(delta)

    # signals of the error equations from the true states
    ref = _reference_of(ctrl)
    R = [ref(x) for x in t]
    th_d = np.array([np.broadcast_to(r_[0], (n,)) for r_ in R])
    dth_d = np.array([np.broadcast_to(r_[1], (n,)) for r_ in R])
    ddth_d = np.array([np.broadcast_to(r_[2], (n,)) for r_ in R])
    e = th - th_d
    v = dth_d - g.Lambda * e
    dv = ddth_d - g.Lambda * (dth - dth_d)
    S = dth - v
    Z = np.sin(np.outer(t, g.kw) + g.phase)
    Z[:, 0] = 1.0
    # eta of (16), from the plant: L dI_a + R I_a - (Kb_hat - Kb) dtheta_m + phi + dzn(u)
    u_unsat = res.joint("u_unsat", n) if "u_unsat[1]" in res.columns else res.joint("u", n)
    u_app = res.joint("u_applied", n)
    phi_f = make_disturbance(plant_params.disturbance, n)
    Phi = np.array([phi_f(x) for x in t])
    dia = np.array([plant.rhs(xk, ua, ph)[4 * n:] for xk, ua, ph in zip(X, u_app, Phi)])
    comp = {"La*di_a": plant.La * dia, "Ra*i_a": plant.Ra * ia, "-(Kb_hat-Kb)*dtheta_m": -(g.Kb_hat - plant.Kb) * dthm,
            "phi": Phi, "dzn(u)": u_unsat - sat(u_unsat, plant.u_max)}
    eta = sum(comp.values())
    WD, eps_D = _fit_time_basis(Z, D_i.reshape(len(t), -1))
    WC, eps_C = _fit_time_basis(Z, C_i.reshape(len(t), -1))
    Wg, eps_g = _fit_time_basis(Z, g_i)
    We, eps_eta = _fit_time_basis(Z, eta)
    eps_D, eps_C = eps_D.reshape(-1, n, n), eps_C.reshape(-1, n, n)
    eps_1 = -(np.einsum("tjk,tk->tj", eps_D, dv) + np.einsum("tjk,tk->tj", eps_C, v) + eps_g)
    eps_norm = np.sqrt(np.sum(eps_1 ** 2, axis=1) + np.sum(eps_eta ** 2, axis=1))
    half = t >= 0.5 * t[-1]

    def r2(F, E):
        var = np.sum((F - F.mean(axis=0)) ** 2)
        return float(1.0 - np.sum(E ** 2) / var) if var > 0 else 1.0

    out["approximation"] = {
        "method": "least-squares fit of the true functions along the run on the controller's basis z(t)",
        "sup_eps_1": float(np.max(np.linalg.norm(eps_1, axis=1))),
        "sup_eps_eta": float(np.max(np.linalg.norm(eps_eta, axis=1))),
        "sup_eps": float(eps_norm.max()),
        "sup_eps_second_half": float(eps_norm[half].max()),
        "rms_eps": float(np.sqrt(np.mean(eps_norm ** 2))),
        "eta_fit_r2": r2(eta, eps_eta),
        "g_i_fit_r2": r2(g_i, eps_g),
        "eta_components_max_abs_V": {k_: float(np.max(np.abs(v_))) for k_, v_ in comp.items()},
        "max_abs_eta_V": float(np.max(np.abs(eta))),
    }
    # row norms of the ideal weights (per joint j), for the sigma terms of (34)-(38)
    def rows(Wf, per_row):  # Wf (beta, n*per_row) -> (n,) sums of squares
        return np.sum(Wf.reshape(Wf.shape[0], n, per_row) ** 2, axis=(0, 2))
    sig_term = float(np.sum(sig["D"] * rows(WD, n) + sig["C"] * rows(WC, n) + sig["g"] * rows(Wg, 1)
                            + sig["eta"] * rows(We, 1)))
    out["sigma_trace_term"] = sig_term
    if delta > 0:
        bound = (out["approximation"]["sup_eps"] / math.sqrt(delta * lam_min_A * eigP.min())
                 + math.sqrt(sig_term / (delta * lam_min_A)))
        why = ""
    else:
        bound = math.inf
        why = ("delta = 0 in (32) because " + ", ".join(k for k, v_ in terms.items() if v_ <= 0)
               + " = 0: with sigma = 0 (the paper's section 5 choice) (33)-(38) give no ultimate bound")
    theta_md = res.joint("theta_md", n) if "theta_md[1]" in res.columns else None
    if theta_md is not None:
        e_th = thm - theta_md
        ultimate = float(np.max(np.sqrt(np.sum(S[half] ** 2, axis=1) + np.sum(e_th[half] ** 2, axis=1))))
    else:
        ultimate = math.nan
    out["bound_38"] = bound
    out["bound_38_note"] = why
    out["run_ultimate_norm_S_e_theta"] = ultimate
    out["bound_38_holds_in_run"] = (bool(ultimate <= bound) if np.isfinite(ultimate) and np.isfinite(bound)
                                    else None)

    violations = []
    if delta <= 0:
        violations.append({"what": "sigma-modification off", "detail": why})
    max_dia = float(np.max(np.abs(dia)))
    violations.append({
        "what": "Assumption 2 (bounded dI_a)",
        "detail": (f"assumed, not implied by |u| <= u_max: dI_a = (sat(u) - Ra i_a - Kb dtheta_m - phi)/La is bounded "
                   f"only once i_a and dtheta_m are; the run reached |dI_a| = {max_dia:.4g} A/s "
                   f"(u_max/La = {float(np.max(plant.u_max / plant.La)):.4g} A/s), i.e. |La dI_a| up to "
                   f"{out['approximation']['eta_components_max_abs_V']['La*di_a']:.3g} V inside eta")})
    violations.append({
        "what": "eta of (16) is not a function of time alone",
        "detail": ("eta contains La dI_a, Ra I_a, (Kb_hat - Kb) dtheta_m and dzn(u) (maxima "
                   + ", ".join(f"{k_} {v_:.3g} V" for k_, v_ in out["approximation"]["eta_components_max_abs_V"].items())
                   + f"), all functions of the state and the command; the best fit on z(t) explains "
                   f"R^2 = {out['approximation']['eta_fit_r2']:.3f} of its variance and leaves "
                   f"sup|eps_eta| = {out['approximation']['sup_eps_eta']:.3g} V")})
    sat_frac = float(np.mean(np.any(np.abs(u_unsat) > plant.u_max * (1 + 1e-12), axis=1)))
    if sat_frac > 0:
        violations.append({"what": "saturation", "detail": (
            f"the unclipped command exceeds u_max in {sat_frac:.1%} of the samples: dzn(u) enters eta as a "
            f"discontinuous, command-dependent term")})
    if n > 1 and not np.allclose(rK, rK[0]):
        violations.append({"what": "Lyapunov function (21) for n > 1", "detail": (
            "S^T D_i S with D_i = r^-1 K^-1 D is not a quadratic form in a symmetric matrix unless r K is a "
            "multiple of I (here r K = " + ", ".join(f"{x:.3g}" for x in rK) + ")")})
    out["violations"] = violations
    return out


# --------------------------------------------------------------------------- FMU cross-check
FMU_CHECK_RTOL = 1e-4
"""Entry-wise relative tolerance of the FMU cross-check (:func:`fmu_linearization_check`)."""

FMU_CHECK_FLOOR = 1e-5
"""Absolute floor of the entry-wise comparison, as a fraction of the matrix's largest entry.

``python-control``'s ``linearize`` differentiates the plant's right-hand side by
forward differences with a step of 1e-6: its rounding error is about
2.2e-16 / 1e-6 = 2e-10 times the size of the right-hand side, i.e. of the largest
Jacobian entries in the same row.  An entry smaller than ``FMU_CHECK_FLOOR`` times
the largest entry of the matrix cannot be known to 1e-4 relative from that
reference, so it is compared against ``FMU_CHECK_FLOOR * max|J|`` instead of
itself (an absolute error of at most 1e-9 max|J| at the tolerance)."""

_FMU_TRUE_STATE = ("theta_true", "dtheta", "theta_m_true", "dtheta_m", "i_a")
"""Plant FMU outputs holding the true state, in the order of :data:`fjedr.plant.STATE_NAMES`."""


class PlantFmu:
    """A plant FMU loaded with fmpy whose state can be set to any plant state.

    The state is set through the FMU's own serialised state (JSON, see
    :mod:`fjedr.fmu_state`): ``serializeFMUstate`` once after initialisation, then
    for each evaluation the keys ``x`` (plant state), ``t``, ``k`` (time and sample
    index) and ``inputs`` (``u``, ``phi``) are replaced, the blob is handed back with
    ``deSerializeFMUstate`` / ``setFMUstate``, and ``doStep`` is called.  The new
    state is read from the true-state outputs ``theta_true, dtheta, theta_m_true,
    dtheta_m, i_a``.  Use as a context manager (the extracted copy is removed on close).
    """

    def __init__(self, path):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no plant FMU at {self.path}")
        self.md = read_model_description(str(self.path))
        self._dir = extract(str(self.path))
        vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.n = sum(1 for v in self.md.modelVariables if re.fullmatch(r"u\[\d+\]", v.name))
        if not self.n or "theta_true[1]" not in vr:
            raise ValueError(f"{self.path} is not an fjedr plant FMU (no u[i] inputs / theta_true[i] outputs)")
        self._out = [vr[f"{b}[{i + 1}]"] for b in _FMU_TRUE_STATE for i in range(self.n)]
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=f"fjedr_linear_check_{id(self)}")
        # A pythonfmu FMU runs its Python in this process: instantiating it puts its resources folder at the
        # front of sys.path and imports what it bundles (pythonfmu) from there.  Undo both, so that later
        # imports in this process (e.g. fjedr.fmu_build -> pythonfmu.builder) find the installed packages
        # and not a copy inside the extracted folder, which close() removes.
        path_before, mods_before = list(sys.path), set(sys.modules)
        self.fmu.instantiate()
        sys.path[:] = path_before
        for name in [m for m in sys.modules if m not in mods_before]:
            f = getattr(sys.modules[name], "__file__", None) or ""
            if f.startswith(str(self._dir)):
                del sys.modules[name]
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        st = self.fmu.getFMUstate()
        self._base = json.loads(bytes(self.fmu.serializeFMUstate(st)).decode("utf-8"))
        self.fmu.freeFMUstate(st)
        self.ts = float(self._base["params"]["Ts"])
        self.evaluations = 0

    @property
    def params(self) -> dict:
        """The FMU's parameter values (FMU names: ``joint.K``, ``rigid.m``, ...)."""
        return dict(self._base["params"])

    def set_state(self, x, u, t: float, phi=None) -> None:
        n = self.n
        s = dict(self._base)
        s["x"] = [float(v) for v in np.asarray(x, float)]
        s["t"] = float(t)
        s["k"] = int(round(t / self.ts))
        s["inputs"] = [float(v) for v in np.asarray(u, float)] + [float(v) for v in (np.zeros(n) if phi is None
                                                                                      else np.asarray(phi, float))]
        h = self.fmu.deSerializeFMUstate(json.dumps(s, allow_nan=False).encode("utf-8"))
        self.fmu.setFMUstate(h)
        self.fmu.freeFMUstate(h)

    def step(self, x, u, t: float, dt: float, comm_steps: int = 1, phi=None) -> np.ndarray:
        """Plant state after ``dt`` s from ``x`` at time ``t`` with ``u`` (V) held, in ``comm_steps`` doStep calls."""
        self.set_state(x, u, t, phi)
        h = dt / comm_steps
        tc = float(t)
        for _ in range(comm_steps):
            status = self.fmu.doStep(currentCommunicationPoint=tc, communicationStepSize=h)
            if status not in (None, 0):
                raise RuntimeError(f"{self.path.name}: doStep at t = {tc} returned status {status}")
            tc = tc + h
        self.evaluations += 1
        return np.array(self.fmu.getReal(self._out), float)

    def close(self) -> None:
        import shutil

        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def fmu_params_mismatch(plant_params: PlantParams, fmu_params: dict) -> list[str]:
    """Dynamics parameters (``rigid.*``, ``joint.*``) where a plant FMU differs from ``plant_params``."""
    bad = []
    for key, val in fmu_params.items():
        sect, _, field = key.partition(".")
        if sect not in ("rigid", "joint"):
            continue
        obj = plant_params.rigid if sect == "rigid" else plant_params.joint
        if not hasattr(obj, field):
            bad.append(f"{key} (not a parameter of the analysed plant)")
            continue
        mine = getattr(obj, field)
        if isinstance(val, str) or isinstance(mine, (str, Path)):
            if Path(str(mine)).name != Path(str(val)).name:
                bad.append(f"{key}: FMU {val!r}, plant {mine!r}")
            continue
        a, b = np.asarray(val, float), np.asarray(mine, float)
        if a.shape != np.broadcast(a, b).shape or not np.allclose(a, b, rtol=1e-12, atol=0.0):
            bad.append(f"{key}: FMU {val!r}, plant {mine!r}")
    return bad


def fmu_step_jacobian(plant_fmu, x, u, dt: float, t: float = 0.0, phi=None, comm_steps: int = 1,
                      rel_step: float = 1e-4) -> dict:
    """Discrete Jacobians of a plant FMU's step by central differences: x_{k+1} ~ Phi x_k + Gamma u_k.

    Parameters
    ----------
    plant_fmu : PlantFmu or path of a plant FMU
    x : (5n,) plant state; u : (n,) voltage (V), held over the step (must lie inside
        +-u_max, where the saturation (4) is the identity)
    dt : float
        Step length, s, covered by ``comm_steps`` equal ``doStep`` calls (1: what a
        master stepping at dt does; more: the FMU integrates with shorter substeps).
    t : float
        Time of the step (the built-in disturbance is evaluated there).
    phi : (n,) extra disturbance input of the FMU (default 0).
    rel_step : float
        Perturbation of entry j: ``rel_step * max(|x_j|, 1)`` (same for u).  The
        FMU step is smooth in x and u (fixed substeps, no events), so truncation
        (~ step^2) and rounding (~ 1e-16 |x| / step) are both below 1e-8 relative.

    Returns
    -------
    dict: ``Phi`` (5n, 5n), ``Gamma`` (5n, n), ``x_next`` (5n,), ``evaluations``.
    """
    own = not isinstance(plant_fmu, PlantFmu)
    fm = PlantFmu(plant_fmu) if own else plant_fmu
    try:
        x, u = np.asarray(x, float), np.asarray(u, float)
        n = fm.n
        if x.shape != (5 * n,) or u.shape != (n,):
            raise ValueError(f"x must have {5 * n} and u {n} entries for this FMU, got {x.shape} and {u.shape}")
        u_max = np.asarray(fm.params.get("joint.u_max", [math.inf] * n), float)
        hu = rel_step * np.maximum(np.abs(u), 1.0)
        if np.any(np.abs(u) + hu >= u_max):
            raise ValueError(f"u = {u.tolist()} is at or beyond +-u_max = {u_max.tolist()}: the step is not "
                             f"differentiable there (saturation, eq. 4)")
        f = lambda xx, uu: fm.step(xx, uu, t, dt, comm_steps, phi)  # noqa: E731
        ev0 = fm.evaluations
        x_next = f(x, u)
        cols = []
        for j in range(x.size):
            d = np.zeros(x.size)
            d[j] = rel_step * max(abs(x[j]), 1.0)
            cols.append((f(x + d, u) - f(x - d, u)) / (2 * d[j]))
        Phi = np.array(cols).T
        cols = []
        for j in range(n):
            d = np.zeros(n)
            d[j] = hu[j]
            cols.append((f(x, u + d) - f(x, u - d)) / (2 * d[j]))
        Gamma = np.array(cols).T
        return {"Phi": Phi, "Gamma": Gamma, "x_next": x_next, "evaluations": fm.evaluations - ev0}
    finally:
        if own:
            fm.close()


def zoh_step_matrices(plant_sys, x, u, phi, t: float, dt: float, along=None):
    """ZOH discretisation (``control.sample_system``) of the python-control linearisation of the plant.

    ``along=None``: linearised at ``(x, u, phi)`` and discretised over ``dt`` -- the
    frozen-point model :func:`sampled_loop` uses.  ``along``: a sequence of m states
    at the midpoints of m equal sub-intervals of the step; the plant is linearised at
    each, discretised over dt/m, and the pieces are composed::

        Phi = Phi_m ... Phi_1,   Gamma = sum_i Phi_m ... Phi_{i+1} Gamma_i

    the transition matrices of the linearisation along the step's own trajectory
    (exponential midpoint rule, error O((dt/m)^2)), which is what the Jacobian of the
    nonlinear step equals.  Returns ``(Phi, Gamma)``.
    """
    import control as ct

    n = len(np.atleast_1d(u))
    uu = np.concatenate((np.asarray(u, float), np.asarray(phi, float) * np.ones(n)))
    pts, h = ([np.asarray(x, float)], dt) if along is None else ([np.asarray(p, float) for p in along], dt / len(along))
    m = pts[0].size
    Phi, Gam = np.eye(m), np.zeros((m, n))
    for xp in pts:
        lin = ct.linearize(plant_sys, xp, uu, t=t)
        Pd = ct.sample_system(ct.ss(np.asarray(lin.A, float), np.asarray(lin.B, float)[:, :n], np.eye(m),
                                    np.zeros((m, n))), h, method="zoh")
        Pa, Pb = np.asarray(Pd.A, float), np.asarray(Pd.B, float)
        Phi, Gam = Pa @ Phi, Pa @ Gam + Pb
    return Phi, Gam


def entrywise_relative_error(ref, other, floor: float = FMU_CHECK_FLOOR) -> dict:
    """max_ij |other_ij - ref_ij| / max(|ref_ij|, floor * max|ref|), with where it is reached.

    See :data:`FMU_CHECK_FLOOR` for the floor.
    """
    ref, other = np.asarray(ref, float), np.asarray(other, float)
    scale = float(np.abs(ref).max()) if ref.size else 0.0
    den = np.maximum(np.abs(ref), floor * scale) if scale > 0 else np.ones_like(ref)
    r = np.abs(other - ref) / den
    i = np.unravel_index(int(np.argmax(r)), r.shape)
    return {"max": float(r.max()), "entry": [int(v) for v in i], "ref": float(ref[i]), "other": float(other[i]),
            "matrix_max_abs": scale}


def fmu_linearization_check(plant_params, plant_fmu, x, u, t: float = 0.0, dt: float | None = None,
                            phi=None, segments: int = 32, comm_steps: int = 16, rel_step: float = 1e-4,
                            frozen_only: bool = False) -> dict:
    """Cross-check of the python-control linearisation against finite differences of a plant FMU.

    Three Jacobians of the step over ``dt`` (default: the FMU's Ts) from ``(x, u)``
    at time ``t``:

    * ``fmu``: the FMU's own step, one ``doStep(t, dt)`` (what a master does);
    * ``fmu_fine``: the same step in ``comm_steps`` doStep calls (the FMU's
      integrator with ``comm_steps`` times shorter substeps: its discretisation
      error is removed from the comparison);
    * the ZOH of the python-control linearisation, ``frozen`` at (x, u) -- the
      model :func:`analyze` uses -- and ``along`` the step (``segments``
      sub-intervals, linearised at the midpoint states of the fine FMU
      trajectory, see :func:`zoh_step_matrices`).

    Criterion (the check): ``along`` vs ``fmu_fine`` within :data:`FMU_CHECK_RTOL`
    entry-wise (:func:`entrywise_relative_error`, floor :data:`FMU_CHECK_FLOOR`) in
    Phi and Gamma.  At an equilibrium the step's trajectory does not move, the three
    linear models coincide and ``frozen`` vs ``fmu`` is held to the same tolerance.
    Away from one, ``frozen`` differs from the step's Jacobian by O(dt |dA/dt|) (the
    linearisation changes along the step): reported as ``frozen_vs_fmu``, with
    ``fmu_vs_fmu_fine`` (the FMU's integration error at dt), not part of the criterion.

    ``frozen_only``: only ``frozen`` vs ``fmu`` (for an equilibrium; much cheaper).

    Returns
    -------
    dict of plain data: ``t``, ``x``, ``u``, ``dt``, ``criterion``, the comparisons
    (each with ``Phi`` and ``Gamma`` results of :func:`entrywise_relative_error`),
    ``max_rel`` (of the check), ``passes``, ``params_mismatch``, ``time_s``.
    """
    t0 = _time.perf_counter()
    if isinstance(plant_params, (str, Path)):
        plant_params = load_plant(plant_params)
    own = not isinstance(plant_fmu, PlantFmu)
    fm = PlantFmu(plant_fmu) if own else plant_fmu
    try:
        n = plant_params.n
        if fm.n != n:
            raise ValueError(f"{fm.path.name} has {fm.n} joints, the plant {n}")
        mismatch = fmu_params_mismatch(plant_params, fm.params)
        dt = fm.ts if dt is None else float(dt)
        x, u = np.asarray(x, float), np.asarray(u, float)
        phi_in = np.zeros(n) if phi is None else np.asarray(phi, float)
        # the disturbance enters eq. (3) additively: it moves the trajectory, not the Jacobians at a state
        phi_tot = phi_in + make_disturbance(plant_params.disturbance, n)(t)
        psys = plant_nlsys(plant_params)

        def both(ref, other):
            return {"Phi": entrywise_relative_error(ref[0], other[0]),
                    "Gamma": entrywise_relative_error(ref[1], other[1])}

        J1 = fmu_step_jacobian(fm, x, u, dt, t, phi_in, 1, rel_step)
        frozen = zoh_step_matrices(psys, x, u, phi_tot, t, dt)
        out = {"fmu": fm.path.name, "t": float(t), "x": x.tolist(), "u": u.tolist(), "dt": dt,
               "params_mismatch": mismatch,
               "frozen_vs_fmu": both(frozen, (J1["Phi"], J1["Gamma"]))}
        if frozen_only:
            check = out["frozen_vs_fmu"]
            out["criterion"] = (f"frozen-point ZOH vs one FMU doStep, entry-wise relative <= {FMU_CHECK_RTOL:g} "
                                f"(floor {FMU_CHECK_FLOOR:g} max|J|; valid at an equilibrium)")
        else:
            Jf = fmu_step_jacobian(fm, x, u, dt, t, phi_in, comm_steps, rel_step)
            h = dt / segments
            mids, xc = [], fm.step(x, u, t, 0.5 * h, 1, phi_in)
            mids.append(xc)
            for i in range(1, segments):
                xc = fm.step(xc, u, t + (i - 0.5) * h, h, 1, phi_in)
                mids.append(xc)
            along = zoh_step_matrices(psys, x, u, phi_tot, t, dt, along=mids)
            out["along_vs_fmu_fine"] = both(along, (Jf["Phi"], Jf["Gamma"]))
            out["fmu_vs_fmu_fine"] = both((Jf["Phi"], Jf["Gamma"]), (J1["Phi"], J1["Gamma"]))
            out["along_vs_fmu"] = both(along, (J1["Phi"], J1["Gamma"]))
            out["segments"], out["comm_steps"] = segments, comm_steps
            check = out["along_vs_fmu_fine"]
            out["criterion"] = (f"ZOH of the linearisation along the step ({segments} segments) vs the FMU step in "
                                f"{comm_steps} doStep calls, entry-wise relative <= {FMU_CHECK_RTOL:g} "
                                f"(floor {FMU_CHECK_FLOOR:g} max|J|)")
        out["max_rel"] = max(check["Phi"]["max"], check["Gamma"]["max"])
        out["passes"] = bool(out["max_rel"] <= FMU_CHECK_RTOL and not mismatch)
        out["rel_step"] = rel_step
        out["time_s"] = _time.perf_counter() - t0
        return out
    finally:
        if own:
            fm.close()


# --------------------------------------------------------------------------- analyze
def _controller_from(spec_or_obj, plant_params: PlantParams, ts: float):
    if isinstance(spec_or_obj, (str, Path)):
        from .presets import make_controller

        ctrl, label, kind = make_controller(str(spec_or_obj), plant_params, ts)
        return ctrl, label
    ctrl = spec_or_obj
    if abs(ctrl.ts - ts) > 1e-12 * ts:
        raise ValueError(f"controller sample time {ctrl.ts} s differs from ts = {ts} s")
    return ctrl, getattr(getattr(ctrl, "params", None), "name", type(ctrl).__name__)


TRACK_RMS, TRACK_MAX = BOUNDS["rms_error"], BOUNDS["max_abs_error"]
"""Tracking bounds (rad) on rms|e| and max|e| over the run's second half (10-20 s of the paper's run)."""


def _run_tracks(summary: dict) -> bool:
    return bool(summary.get("finite", False) and max(summary.get("rms_error", [math.inf])) <= TRACK_RMS
                and max(summary.get("max_abs_error", [math.inf])) <= TRACK_MAX)


def _verdict_reasons(out: dict, ctrl, kind: str, ts: float) -> list[str]:
    """Why the loop behaves as it does, in numbers: saturation, the S-loop pole, the spectral radius."""
    reasons = []
    frac = out["saturation"]["fraction"]
    if frac > 0.05:
        reasons.append(f"the unclipped command exceeds u_max in {frac:.1%} of the samples: there the loop runs at "
                       f"the voltage limit and the linear models do not hold")
    if kind == "fat" and out.get("paper_conditions"):
        lo = out["paper_conditions"]["D_i_range"][0]
        if lo > 0:
            pole = float(np.max(ctrl.gains.K_D)) / lo
            nyq = math.pi / ts
            if pole > nyq:
                reasons.append(f"the S-loop pole K_D/D_i = {pole:.3g} rad/s (K_D = {float(np.max(ctrl.gains.K_D)):.3g} s, "
                               f"D_i = D/(rK) >= {lo:.3g} s^2) lies above the Nyquist frequency pi/Ts = {nyq:.3g} rad/s: "
                               f"a loop sampled at Ts = {ts * 1e3:g} ms cannot realise it")
    if out["verdict_class"] == "unstable":
        w = out["worst"]
        where = ""
        if out["saturation"]["points_saturated"] == len(out["points"]):
            where = ", every analysis point saturated"
        elif w.get("unsaturated_spectral_radius") is not None:
            where = f"; {w['unsaturated_spectral_radius']:.3g} at the unsaturated points"
        reasons.append(f"the sampled loop's spectral radius reaches {w['spectral_radius']:.3g} at t = "
                       f"{w['t_max_spectral_radius']:.3g} s{where}")
    r = out["run"]
    if not r["tracks"]:
        reasons.append(f"the run does not track: rms|e| {max(r['rms_error']):.3g} rad, max|e| "
                       f"{max(r['max_abs_error']):.3g} rad over the second half (bounds {TRACK_RMS:g}, {TRACK_MAX:g})")
    return reasons


def _run_stable(summary: dict) -> bool:
    """Heuristic for "the run stayed stable": finite, and |e| over the second half below 0.25 rad."""
    return bool(summary.get("finite", False) and max(summary.get("max_abs_error", [math.inf])) < 0.25)


LTV_RATE_LIMIT = 0.05
"""Finite-time Lyapunov exponent (1/s) over the run's second half above which perturbations are said to grow."""


def _ltv_verdict(lt: dict) -> str:
    r = lt["lyapunov_rate_second_half"]
    if r > LTV_RATE_LIMIT:
        return (f"linearised sampled loop along the trajectory: perturbations grow, largest finite-time Lyapunov "
                f"exponent {r:.3g} 1/s over the second half (x{lt['total_growth_second_half']:.3g})")
    return (f"linearised sampled loop along the trajectory: perturbations do not grow, largest finite-time Lyapunov "
            f"exponent {r:.3g} 1/s over the second half (limit {LTV_RATE_LIMIT:g} 1/s)")


def _closest_to_zero(vals):
    """The value of smallest magnitude (worst gain margin in dB, up or down); inf if none."""
    vals = list(vals)
    return min(vals, key=abs) if vals else math.inf


GROWTH_LIMIT = 2.0
"""Frozen-time growth factor over a segment above which the verdict says "unstable"."""


def _verdict(tt, vals, sat_pts, ts: float, sampled: bool):
    """Verdict text and class ("stable", "marginal", "unstable") from values along the run.

    ``vals`` are spectral radii (sampled) or max real parts (1/s, continuous).  Each
    analysis point stands for the time up to the next one.  Over every contiguous
    segment of unstable points the frozen-time growth factor is
    exp(sum rate * duration) with rate = ln(rho)/Ts or Re(eig); a segment whose
    growth stays below :data:`GROWTH_LIMIT` is a slow frozen-time mode of a
    time-varying loop ("marginal"), not a loop instability.
    """
    tt, vals = np.asarray(tt, float), np.asarray(vals, float)
    bad = vals >= 1.0 if sampled else vals >= 0.0
    rate = np.log(np.maximum(vals, 1e-300)) / ts if sampled else vals
    dur = np.diff(tt, append=tt[-1] + (tt[-1] - tt[-2] if tt.size > 1 else ts))
    what = f"sampled loop at Ts = {ts * 1e3:g} ms" if sampled else "continuous model"
    worst_txt = (f"max spectral radius {vals.max():.4g}" if sampled else f"max Re(eig) {vals.max():.3g} 1/s")
    if not bad.any():
        return f"{what} stable along the trajectory ({worst_txt})", "stable", 1.0
    segs, k = [], 0
    while k < bad.size:
        if bad[k]:
            j = k
            while j + 1 < bad.size and bad[j + 1]:
                j += 1
            segs.append((k, j, float(np.exp(min(np.sum(rate[k:j + 1] * dur[k:j + 1]), 700.0)))))
            k = j + 1
        else:
            k += 1
    growth = max(g_ for *_, g_ in segs)
    first = segs[0][0]
    note = ""
    bad_sat = sat_pts[bad]
    if bad_sat.all():
        note = " (only at saturated samples, where the linear model does not hold)"
    elif bad_sat.any():
        note = f" ({int(bad_sat.sum())} of {int(bad.sum())} such points saturated)"
    if growth < GROWTH_LIMIT:
        a, b = segs[0][0], segs[-1][1]
        tc = (1.0 / rate[bad].max()) if rate[bad].max() > 0 else math.inf
        return (f"{what} stable along the trajectory except a slow frozen-time mode at t = {tt[a]:.3g}-"
                f"{tt[b] + dur[b]:.3g} s ({worst_txt}, time constant {tc:.3g} s, growth at most x{growth:.3g} "
                f"over a segment){note}"), "marginal", growth
    if sampled:
        txt = f"sampled loop unstable at Ts = {ts * 1e3:g} ms from t = {tt[first]:.3g} s: spectral radius {vals.max():.3g}"
    else:
        txt = f"continuous model unstable from t = {tt[first]:.3g} s: max Re(eig) {vals.max():.3g} 1/s"
    return txt + note, "unstable", growth


def analyze(plant_params, controller_spec_or_obj, stop_time: float = 20.0, ts: float = 0.01, points: int = 50,
            weights: str = "frozen", bode_points: int = 3, ltv: bool = False, return_result: bool = False,
            fmu_dir=None, fmu_points: int = 3, progress: Callable[[str], None] | None = None):
    """Linearised checks of the closed loop along a run, as plain data.

    Runs the in-process closed loop (:func:`fjedr.sim.simulate`), keeping the
    controller's state at ``points`` samples spread over (0, stop_time], and at each:

    * linearises plant (at the run's state and held voltage) and the continuous
      controller model (at the matching state) with ``control.linearize``; the
      frozen-time closed-loop eigenvalues (max real part; also from the
      ``control.interconnect`` model, as a cross-check);
    * breaks the loop at the plant voltage input, L = -K P: gain margin, phase
      margin, delay margin, sensitivity peak Ms (:func:`loop_margins`);
    * the sampled-data loop: the linearised plant discretised with ZOH at ts
      (``control.sample_system``) closed with the discrete controller linearised
      by finite differences of its own step (:func:`discrete_controller_jacobian`):
      spectral radius and the margins of the sampled loop;
    * flags the sample as saturated when the unclipped command exceeds u_max.

    Parameters
    ----------
    plant_params : PlantParams or str
    controller_spec_or_obj : str or controller
        A :func:`fjedr.presets.make_controller` spec ("baseline", "fat", "paper",
        a TOML path) or a controller object (it is reset).
    stop_time, ts : float
        Run length and controller sample time, s.
    points : int
        Number of analysis points.
    weights : {"frozen", "adaptive"}
        FAT weights frozen at the run's values, or states (see module docstring).
    bode_points : int
        Number of points (evenly spread) with Bode data of L for the report.
    ltv : bool
        Also linearise the sampled loop at every sample and multiply the loop
        matrices along the run (:func:`ltv_growth`): the growth of perturbations
        of the time-varying linearisation, without the frozen-time assumption.
        About 2-5 ms per sample.
    return_result : bool
        Also return the run's :class:`fjedr.sim.Result`.
    fmu_dir : path, optional
        Directory with the plant FMU ``fjedr_plant_<plant name>.fmu``: cross-check
        the plant linearisation against finite differences of the FMU
        (:func:`fmu_linearization_check`) at rest and at ``fmu_points`` analysis
        points whose command is inside +-u_max; result in ``fmu_check``.
    progress : callable, optional
        Called with a short message as the analysis proceeds (the command line
        prints them on stderr).

    Returns
    -------
    dict
        ``points``: per point t, max_real_eig, spectral_radius, gm (abs), gm_db,
        pm (deg), dm (s), Ms, the same of the sampled loop (``*_sampled``),
        saturated; ``saturation``: fraction of samples and segments [t0, t1];
        ``paper_conditions`` (FAT only, :func:`paper_conditions`); ``bode``;
        ``worst``; ``verdict`` (str), ``verdict_continuous``; ``run`` (summary and
        whether the verdict agrees); ``model`` (the modelling choices); ``timing_s``;
        ``fmu_check`` (None without ``fmu_dir``).
    """
    from .sim import simulate

    say = progress or (lambda msg: None)
    t_start = _time.perf_counter()
    if isinstance(plant_params, (str, Path)):
        plant_params = load_plant(plant_params)
    ctrl, label = _controller_from(controller_spec_or_obj, plant_params, ts)
    ctrl.reset()
    kind = _kind(ctrl)
    n = plant_params.n
    steps = int(round(stop_time / ts))
    idx = np.unique(np.round(np.linspace(1, steps, points)).astype(int))
    rec = _Recorder(ctrl, range(1, steps + 1) if ltv else idx)
    measured = kind == "fat" and ctrl.params.velocity == "measured"
    say(f"running {label} on {plant_params.name} for {stop_time:g} s at Ts = {ts * 1e3:g} ms")
    res = simulate(plant_params, rec, stop_time=stop_time, ts=ts, velocity_measured=measured)
    t_run = _time.perf_counter() - t_start
    say(f"run done in {t_run:.1f} s; linearising at {idx.size} points")

    plant_sys = plant_nlsys(plant_params)
    ctrl_sys = controller_nlsys(ctrl, weights=weights if kind == "fat" else "frozen")
    loop_sys = closed_loop(plant_sys, ctrl_sys)
    models = _Models(plant_sys, ctrl_sys, loop_sys, weights)
    phi_f = make_disturbance(plant_params.disturbance, n)
    X = np.column_stack([res.joint(b, n) for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")])
    UA = res.joint("u_applied", n)
    U_unsat = res.joint("u_unsat", n) if "u_unsat[1]" in res.columns else res.joint("u", n)
    u_max = np.asarray(plant_params.joint.u_max, float)
    over = np.any(np.abs(U_unsat) > u_max * (1 + 1e-12), axis=1)
    bode_at = set(idx[np.unique(np.round(np.linspace(0, idx.size - 1, bode_points)).astype(int))].tolist()) \
        if bode_points else set()
    bode_omega = np.logspace(-1, math.log10(max(10 * math.pi / ts, 1e3)), 400)
    rows, bode, loops = [], [], []
    saved = ctrl.get_state()
    t_lin = _time.perf_counter()
    for i_pt, k in enumerate(idx):
        if i_pt and (i_pt % 10 == 0):
            el = _time.perf_counter() - t_lin
            say(f"  point {i_pt}/{idx.size} (t = {k * ts:.3g} s), {el:.1f} s elapsed, "
                f"~{el / i_pt * (idx.size - i_pt):.0f} s left")
        r_ = rec.records[int(k)]
        pt = linearize_point(models, ctrl, r_, X[k], UA[k], phi_f(r_["t"]), ts,
                             bode_omega=bode_omega if int(k) in bode_at else None)
        pt["saturated"] = bool(over[k])
        loops.append(pt.pop("_loop"))
        if "_bode" in pt:
            b = pt.pop("_bode")
            b["saturated"] = pt["saturated"]
            bode.append(b)
        rows.append(pt)
    say(f"linearised {idx.size} points in {_time.perf_counter() - t_lin:.1f} s")
    ltv_out = None
    if ltv:
        say(f"LTV growth: linearising the sampled loop at all {steps} samples")
        t_ltv = _time.perf_counter()
        ltv_out = ltv_growth(models, ctrl, {k_: v_ for k_, v_ in rec.records.items() if k_ < steps}, X, UA, ts,
                             idx, weights=weights if kind == "fat" else "frozen")
        ltv_out["time_s"] = _time.perf_counter() - t_ltv
    ctrl.set_state(saved)

    rho = np.array([p["spectral_radius"] for p in rows])
    mre = np.array([p["max_real_eig"] for p in rows])
    tt = np.array([p["t"] for p in rows])
    sat_pts = np.array([p["saturated"] for p in rows])
    verdict, verdict_class, growth = _verdict(tt, rho, sat_pts, ts, sampled=True)
    verdict_ct, verdict_ct_class, _ = _verdict(tt, mre, sat_pts, ts, sampled=False)

    def worst(key, fn):
        # no finite value: infinite margins if the loop was stable somewhere, else none at all (NaN)
        vals = [p[key] for p in rows if np.isfinite(p[key])]
        stable_flag = "loop_stable_sampled" if key.endswith("_sampled") else "loop_stable"
        return fn(vals) if vals else (math.inf if any(p[stable_flag] for p in rows) else math.nan)

    run_stable = _run_stable(res.summary)
    verdict_stable = verdict_class != "unstable"
    out = {
        "plant": plant_params.name,
        "n": n,
        "controller": label,
        "controller_kind": kind,
        "ts": ts,
        "stop_time": stop_time,
        "model": {
            "signal_names": "1-based FMI structured names: theta[1], u[1], ... (as the CSV columns)",
            "saturation": "identity in the linear models; saturated samples flagged",
            "differentiators": {k_: v_ for k_, v_ in ctrl_sys.fjedr_info["tau_eq"].items()},
            "differentiator_note": "continuous s/(tau_eq s + 1), tau_eq = tau + Ts/2 (half-sample lag of the "
                                   "backward difference); the sampled check uses the exact discrete step map",
            "weights": (weights if kind == "fat" else None),
            "frozen_time": "eigenvalues and margins of the loop linearised at each time with time frozen "
                           "(necessary, not sufficient, for the time-varying loop)",
            "sampled_plant": "ZOH discretisation of the plant linearised at the sample (control.sample_system)",
            "sampled_controller": "central finite differences of the controller's own step (get_state/set_state)",
            "zoh_delay_s": ts / 2,
        },
        "points": rows,
        "saturation": {"fraction": float(np.mean(over)), "segments": _segments(res.time, over),
                       "points_saturated": int(sat_pts.sum())},
        "worst": {
            "max_real_eig": float(mre.max()),
            "spectral_radius": float(rho.max()),
            "t_max_spectral_radius": float(tt[int(np.argmax(rho))]),
            "gm_db": worst("gm_db", _closest_to_zero), "pm": worst("pm", min), "dm": worst("dm", min),
            "Ms": worst("Ms", max),
            "gm_db_sampled": math.nan if not any(p["loop_stable_sampled"] for p in rows) else
            _closest_to_zero([20 * math.log10(p["gm_sampled"]) for p in rows
                                               if np.isfinite(p["gm_sampled"]) and p["gm_sampled"] > 0]),
            "pm_sampled": worst("pm_sampled", min), "dm_sampled": worst("dm_sampled", min),
            "Ms_sampled": worst("Ms_sampled", max),
            "unsaturated_spectral_radius": float(rho[~sat_pts].max()) if (~sat_pts).any() else None,
        },
        "bode": bode,
        "verdict": verdict,
        "verdict_class": verdict_class,
        "frozen_time_growth": growth,
        "verdict_continuous": verdict_ct,
        "verdict_continuous_class": verdict_ct_class,
        "ltv": ltv_out,
        "verdict_ltv": (None if ltv_out is None else _ltv_verdict(ltv_out)),
        "run": {**{k_: res.summary[k_] for k_ in ("finite", "rms_error", "max_abs_error", "max_abs_u",
                                                  "saturation_fraction")},
                "stable": run_stable,
                "agrees_with_verdict": bool(run_stable == verdict_stable),
                "stable_rule": "finite and max |e| over the second half < 0.25 rad",
                "tracks": _run_tracks(res.summary),
                "tracking_rule": f"rms|e| <= {TRACK_RMS:g} rad and max|e| <= {TRACK_MAX:g} rad over the second half"},
    }
    out["worst"]["delay_margin_vs_zoh"] = (None if not np.isfinite(out["worst"]["dm"])
                                           else out["worst"]["dm"] / (ts / 2))
    # state-space (A, B, C, D) of L = -K P at the point of the largest spectral radius (Nyquist, |S|, |T|)
    out["worst_loop"] = {"t": float(tt[int(np.argmax(rho))]), "ts": ts, **loops[int(np.argmax(rho))]}
    out["fmu_check"] = None
    if fmu_dir is not None:
        out["fmu_check"] = _fmu_check_along_run(plant_params, fmu_dir, rows, X, UA, ts, u_max, fmu_points, say)
    if kind == "fat":
        out["paper_conditions"] = paper_conditions(plant_params, ctrl, res, ts)
    else:
        out["paper_conditions"] = None
        out["paper_conditions_note"] = "the paper's conditions (27)-(38) concern the FAT controller only"
    out["verdict_reasons"] = _verdict_reasons(out, ctrl, kind, ts)
    out["timing_s"] = {"run": t_run, "total": _time.perf_counter() - t_start, "points": len(rows)}
    return (out, res) if return_result else out


def _fmu_check_along_run(plant_params, fmu_dir, rows, X, UA, ts, u_max, fmu_points, say) -> dict:
    """:func:`fmu_linearization_check` at rest and at a few unsaturated analysis points of the run."""
    path = Path(fmu_dir) / f"fjedr_plant_{plant_params.name}.fmu"
    base = {"fmu": str(path), "criterion": None, "tolerance": FMU_CHECK_RTOL, "floor": FMU_CHECK_FLOOR}
    if not path.is_file():
        return {**base, "skipped": f"no plant FMU {path.name} in {fmu_dir} (build it with build_fmu.py --out DIR)"}
    n = plant_params.n
    t0 = _time.perf_counter()
    with PlantFmu(path) as fm:
        mismatch = fmu_params_mismatch(plant_params, fm.params)
        if mismatch:
            return {**base, "skipped": "the FMU's parameters differ from the analysed plant's: " + "; ".join(mismatch)}
        if abs(fm.ts - ts) > 1e-12 * ts:
            say(f"note: the FMU's Ts is {fm.ts} s, the analysis' {ts} s; checking steps of {ts} s")
        ok = [i for i, p in enumerate(rows)
              if np.all(np.abs(UA[p["k"]]) < 0.99 * u_max) and not p["saturated"]]
        pick = [ok[int(j)] for j in np.unique(np.round(np.linspace(0, len(ok) - 1, fmu_points)).astype(int))] \
            if ok and fmu_points > 0 else []
        say(f"FMU cross-check of the plant linearisation on {path.name}: at rest and at {len(pick)} points")
        note_pts = (None if pick else "no analysis point with the command inside +-u_max: checked at rest only "
                    "(the step is not differentiable in u at the voltage limit)")
        checks = [{"where": "rest", **fmu_linearization_check(plant_params, fm, np.zeros(5 * n), np.zeros(n),
                                                              t=0.0, dt=ts, frozen_only=True)}]
        for i in pick:
            k = rows[i]["k"]
            checks.append({"where": "run", **fmu_linearization_check(plant_params, fm, X[k], UA[k], t=k * ts, dt=ts)})
    frozen = [max(c["frozen_vs_fmu"]["Phi"]["max"], c["frozen_vs_fmu"]["Gamma"]["max"]) for c in checks]
    return {**base, "criterion": checks[-1]["criterion"], "checks": checks,
            "max_rel": max(c["max_rel"] for c in checks), "passes": all(c["passes"] for c in checks),
            "frozen_point_max_rel": max(frozen), "time_s": _time.perf_counter() - t0, "points_note": note_pts,
            "note": ("max_rel: the python-control linearisation vs the FMU's step Jacobian (the check); "
                     "frozen_point_max_rel: the ZOH at the sample's state (the analysis's sampled plant) vs one FMU "
                     "doStep, which also contains the change of the linearisation along the step")}


# --------------------------------------------------------------------------- JSON
def to_jsonable(obj):
    """Plain JSON data: numpy to lists/floats; non-finite floats to None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        return x if math.isfinite(x) else None
    return obj
