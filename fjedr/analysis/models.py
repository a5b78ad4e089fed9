"""python-control models of the FJEDR loop and linearised checks along a trajectory.

Models (``control.nlsys``), with the signal names of the CSV columns and FMU
variables, 1-based as in FMI structured naming (``theta[1]``, ``u[2]``; python-control
matches ``theta`` to every ``theta[i]`` and ``theta[1:3]`` to a range of them):

* :func:`plant_nlsys` -- eqs. (1)-(3).  States ``theta[i], dtheta[i], theta_m[i],
  dtheta_m[i], i_a[i]`` (the order of :mod:`fjedr.core.plant`), inputs ``u[i]`` (V, the
  voltage at the motor terminals) and ``phi[i]`` (V, disturbance of eq. 3), outputs
  ``theta[i], theta_m[i], dtheta[i]``.  The saturation (4) is identity unless the
  parameter ``plant_saturate`` is true: the linear models are valid only where the
  command is inside +-u_max, and the analysis marks the samples where it is not.
* :func:`controller_nlsys` -- the continuous-time counterpart of a discrete
  controller (:class:`~fjedr.core.controller.FatController` or
  :class:`~fjedr.core.baseline.BaselineController`): inputs ``theta[i], theta_m[i]``
  (and ``dtheta[i]`` for a FAT controller with ``velocity = "measured"``), output
  ``u[i]``, the command before clipping.
* :func:`closed_loop` -- ``control.interconnect`` of the two by signal name.

Parameter keys are unique across blocks (``interconnect`` hands one dict to every
block): ``plant_saturate`` (bool) for the plant, ``ctrl_W`` (frozen packed FAT
weights, shape (n, 2n+2, beta)) for the FAT controller.

Continuous approximation of the discrete differentiators
-------------------------------------------------------
The controllers differentiate sampled angles with the backward-Euler filter
``y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + Ts)`` (:mod:`fjedr.core.differentiator`).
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
the update laws of :func:`fjedr.core.fat_laws.weight_rates`.  At frozen time only the
component of each weight row along z(t) affects the loop; the beta - 1 orthogonal
components of every row are decoupled modes at ``-sigma/q`` (continuous) or
``1 - Ts sigma/q`` (sampled), i.e. at 0 / 1 with the paper's sigma = 0.  They are
removed exactly by a change of basis before eigenvalues and margins are computed
(:func:`reduce_weight_modes`), and reported separately.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..core.params import PlantParams, joint_vector, load_plant
from ..core.plant import Plant, sat, unpack
from ..core.fat_laws import estimates, fictitious_control, regressor_signals, voltage_control, weight_rates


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


def controller_kind(ctrl) -> str:
    name = type(ctrl).__name__
    if name == "FatController":
        return "fat"
    if name == "BaselineController":
        return "baseline"
    raise TypeError(f"no continuous-time model for a controller of type {name}")


def reference_of(ctrl):
    ref = getattr(ctrl, "_ref", None) if controller_kind(ctrl) == "fat" else getattr(ctrl, "reference", None)
    return ref


def controller_nlsys(ctrl, weights: str = "frozen", reference: Callable | None = None, name: str = "ctrl",
                     reference_input: bool = False):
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
    reference_input : bool
        Add the inputs ``r[i]`` (rad), offsets added to the reference angle
        theta_d(t) (its derivatives are not offset): the reference input of the
        closed loop (:func:`closed_loop`).

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``theta[i], theta_m[i]`` (+ ``dtheta[i]`` if the FAT controller
        measures velocity, + ``r[i]`` with ``reference_input``), output ``u[i]``
        (V, unclipped command).

        Baseline states: ``x_I[i]`` (V, speed-loop integrator) and ``w_m[i]``
        (rad, low-pass of theta_m for its differentiator).  The anti-windup is not
        modelled (saturation is identity in the linear analysis).

        FAT states: ``w_v[i]`` (rad, low-pass of theta, if velocity is estimated),
        ``w_md[i]`` (rad, low-pass of theta_md), then the weights ``W_D[j,k,b]``,
        ``W_C[j,k,b]``, ``W_g[j,b]``, ``W_eta[j,b]`` if ``weights = "adaptive"``.
        Laws: eqs. (7), (13), (15), (19) via the pure functions of
        :mod:`fjedr.core.controller`, the differentiators as in :func:`tau_equivalent`.
    """
    kind = controller_kind(ctrl)
    ref = reference or reference_of(ctrl)
    if ref is None:
        raise ValueError("the controller has an external reference: pass reference=callable")
    if reference_input:
        ref = _offset_reference(ref, ctrl.n)
    sys = _baseline_nlsys(ctrl, ref, name, reference_input) if kind == "baseline" else \
        _fat_nlsys(ctrl, weights, ref, name, reference_input)
    sys.fjedr_info["reference_input"] = reference_input
    return sys


def _offset_reference(ref: Callable, n: int) -> Callable:
    """``ref(t, u) -> (theta_d + r, dtheta_d, ddtheta_d)`` with r the last n entries of the input vector u."""
    def shifted(t, u):
        th_d, dth_d, ddth_d = (joint_vector(a, n) for a in ref(t))
        return th_d + u[-n:], dth_d, ddth_d

    return shifted


def _reference_at(ref: Callable, t, u, reference_input: bool):
    """(theta_d, dtheta_d, ddtheta_d) at t, offset by the input r if the model has it."""
    return ref(t, u) if reference_input else ref(t)


def _baseline_nlsys(ctrl, ref, name, reference_input=False):
    """P-PI cascade of :class:`~fjedr.core.baseline.BaselineController` (see :func:`controller_nlsys`)."""
    import control as ct

    n, ts = ctrl.n, ctrl.ts
    theta_n, thetam_n, u_n = signal_names("theta", n), signal_names("theta_m", n), signal_names("u", n)
    tq = tau_equivalent(ctrl.params.tau_v, ts)
    kp, kv, Ti, r = ctrl.kp * np.ones(n), ctrl.kv * np.ones(n), ctrl.Ti * np.ones(n), ctrl.r

    def _law(t, x, u):
        x_I, w_m = x[:n], x[n:]
        th, thm = u[:n], u[n:2 * n]
        th_d, dth_d, _ = _reference_at(ref, t, u, reference_input)
        w = r * (thm - w_m) / tq
        ew = np.asarray(dth_d) + kp * (np.asarray(th_d) - th) - w
        return x_I, w_m, thm, ew

    def updfcn(t, x, u, params):
        x_I, w_m, thm, ew = _law(t, x, u)
        return np.concatenate((kv / Ti * ew, (thm - w_m) / tq))

    def outfcn(t, x, u, params):
        x_I, _, _, ew = _law(t, x, u)
        return kv * ew + x_I

    sys = ct.nlsys(updfcn, outfcn, name=name, inputs=theta_n + thetam_n + (signal_names("r", n) if reference_input else []),
                   outputs=u_n,
                   states=signal_names("x_I", n) + signal_names("w_m", n), params={})
    sys.fjedr_info = {"kind": "baseline", "tau_eq": {"theta_m": tq}, "weights": None, "n_filter": 2 * n}
    return sys


def _fat_nlsys(ctrl, weights, ref, name, reference_input=False):
    """FAT controller, eqs. (7), (13), (15), (19) (see :func:`controller_nlsys`)."""
    import control as ct

    n, ts = ctrl.n, ctrl.ts
    theta_n, thetam_n, u_n = signal_names("theta", n), signal_names("theta_m", n), signal_names("u", n)
    if weights not in ("frozen", "adaptive"):
        raise ValueError(f"weights must be 'frozen' or 'adaptive', got {weights!r}")
    g = ctrl.gains
    beta = g.beta
    measured = ctrl.params.velocity == "measured"
    regressor = ctrl.params.regressor  # "measured" (the paper's v, dv) or "desired" (dtheta_d, ddtheta_d)
    tv, tm = tau_equivalent(ctrl.params.tau_v, ts), tau_equivalent(ctrl.params.tau_md, ts)
    observe = ctrl.params.tau_eta > 0.0   # the eta observer and motor lead (docs/derivation.md section 9)
    t_m, t_a = tau_equivalent(ctrl.params.tau_m, ts), tau_equivalent(ctrl.params.tau_eta, ts)
    t_lp, t_l = float(ctrl.params.tau_eta), tau_equivalent(ctrl.params.tau_lead, ts)
    Tm_hat = joint_vector(ctrl.params.Tm_hat, n)
    no = 4 * n if observe else 0          # observer/lead filter states: w_m, w_a, y_obs, w_lead
    nf = (0 if measured else n) + n + no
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
        z = basis_at(ctrl, t)
        D_hat, C_hat, g_hat, eta_hat = estimates(W, z)
        th_d, dth_d, ddth_d = (joint_vector(a, n) for a in _reference_at(ref, t, u, reference_input))
        theta_md, e, S, v, dv = fictitious_control(th, dth, th_d, dth_d, ddth_d, D_hat, C_hat, g_hat,
                                                   g.K_D, g.Lambda, g.r_inv, regressor)
        a, w = regressor_signals(v, dv, dth_d, ddth_d, regressor)  # what multiplies D_hat, C_hat in the laws
        dtheta_md = (theta_md - w_md) / tm
        if not observe:
            u_unsat, e_theta = voltage_control(thm, theta_md, dtheta_md, eta_hat, g.Kb_hat, g.alpha)
            return dict(z=z, W=W, dth=dth, S=S, w=w, a=a, e_theta=e_theta, dtheta_md=dtheta_md, u=u_unsat)
        o = nf - no
        w_m, w_a, y_obs, w_l = (x[o + i * n:o + (i + 1) * n] for i in range(4))
        dthm = (thm - w_m) / t_m                         # motor velocity estimate
        ddthm = (dthm - w_a) / t_a                       # Q s dtheta_m
        eta_obs = y_obs - g.Kb_hat * Tm_hat * ddthm
        u_obs, e_theta = voltage_control(thm, theta_md, dtheta_md, eta_hat + eta_obs, g.Kb_hat, g.alpha)
        v_m = dtheta_md - g.alpha * e_theta
        dv_m = (v_m - w_l) / t_l
        u_unsat = u_obs + g.Kb_hat * Tm_hat * dv_m
        # the lowpass of the observer, d/dt y = (u - Kb_hat dtheta_m - eta_hat - y) / tau_eta, with the
        # controller's own command (the sampled step uses the previous sample's, clipped: exact there)
        dy = (u_unsat - g.Kb_hat * dthm - eta_hat - y_obs) / t_lp
        return dict(z=z, W=W, dth=dth, S=S, w=w, a=a, e_theta=e_theta, dtheta_md=dtheta_md, u=u_unsat,
                    obs=np.concatenate((dthm, ddthm, dy, dv_m)))

    def updfcn(t, x, u, params):
        s = _law(t, x, u, params)
        parts = [] if measured else [s["dth"]]
        parts.append(s["dtheta_md"])
        if observe:
            parts.append(s["obs"])
        if nw:
            parts.append(weight_rates(s["z"], s["S"], s["w"], s["a"], s["e_theta"], s["W"],
                                      g.inv_q, g.sigma).ravel())
        return np.concatenate(parts)

    def outfcn(t, x, u, params):
        return _law(t, x, u, params)["u"]

    inputs = theta_n + thetam_n + (signal_names("dtheta", n) if measured else []) \
        + (signal_names("r", n) if reference_input else [])
    sys = ct.nlsys(updfcn, outfcn, name=name, inputs=inputs, outputs=u_n,
                   states=_fat_states(n, beta, measured, observe, nw > 0), params={"ctrl_W": W_default})
    sys.fjedr_info = {"kind": "fat", "weights": weights, "n_filter": nf, "beta": beta,
                      "tau_eq": ({} if measured else {"theta": tv}) | {"theta_md": tm}
                      | ({"theta_m": t_m, "dtheta_m": t_a, "eta_obs_lowpass": t_lp, "v_m": t_l} if observe else {})}
    return sys


def _fat_states(n: int, beta: int, measured: bool, observe: bool, adaptive: bool) -> list[str]:
    """State names of the FAT controller model: the differentiators, the observer and lead filters, the weights."""
    states = ([] if measured else signal_names("w_v", n)) + signal_names("w_md", n)
    if observe:
        states += sum((signal_names(b, n) for b in ("w_m", "w_a", "y_obs", "w_lead")), [])
    if adaptive:
        states += _weight_names(n, beta)
    return states


def closed_loop(plant_sys, ctrl_sys, name: str = "loop"):
    """The closed loop, ``control.interconnect`` of plant, controller and the break point ``u``.

    The controller's command ``u_ctrl[i]`` and the input disturbance ``d_u[i]`` add up
    at the break point (system ``break``) to the plant voltage ``u[i]``.

    Inputs (in this order): ``phi[i]`` (V, disturbance of eq. 3), ``d_u[i]`` (V, at the
    break point), and ``r[i]`` (rad, reference offset) if ``ctrl_sys`` was made with
    ``reference_input=True``.  Outputs: ``theta[i], theta_m[i], dtheta[i]``, ``u[i]``
    (V, plant voltage) and ``u_ctrl[i]`` (V, controller command).  State vector: the
    plant's 5n states, then the controller's.  :func:`open_loop` cuts the loop there.
    """
    return _interconnect(plant_sys, ctrl_sys, name, closed=True)


def open_loop(plant_sys, ctrl_sys, name: str = "open_loop"):
    """The loop cut at the break point ``u`` (plant voltage input): ``u[i]`` in, ``u_ctrl[i]`` out.

    Inputs ``u[i]`` (V, plant voltage), ``phi[i]`` (V) (and ``r[i]`` as in
    :func:`closed_loop`); outputs as :func:`closed_loop`.  Linearised from ``u`` to
    ``u_ctrl`` this is K P; the return ratio with the negative-feedback convention of
    ``control.stability_margins`` (closed loop 1 + L) is L = -K P.
    """
    return _interconnect(plant_sys, ctrl_sys, name, closed=False)


def _interconnect(plant_sys, ctrl_sys, name: str, closed: bool):
    import control as ct

    n = plant_sys.fjedr_plant.n
    meas = [s for s in ctrl_sys.input_labels if not s.startswith("r[")]        # theta, theta_m (, dtheta)
    conns = [[f"ctrl.{s}", f"plant.{s}"] for s in meas]
    u, u_ctrl, d_u, phi = (signal_names(b, n) for b in ("u", "u_ctrl", "d_u", "phi"))
    ref = signal_names("r", n) if ctrl_sys.fjedr_info.get("reference_input") else []
    systems = [plant_sys, ctrl_sys]
    if closed:
        brk = ct.ss(np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros((n, 0)), np.hstack([np.eye(n), np.eye(n)]),
                    inputs=u_ctrl + d_u, outputs=u, name="break")
        systems.append(brk)
        conns += [[f"break.{a}", f"ctrl.{b}"] for a, b in zip(u_ctrl, u)] + [[f"plant.{s}", f"break.{s}"] for s in u]
        inplist, inputs = [f"plant.{s}" for s in phi] + [f"break.{s}" for s in d_u], phi + d_u
    else:
        inplist, inputs = [f"plant.{s}" for s in u] + [f"plant.{s}" for s in phi], u + phi
    inplist += [f"ctrl.{s}" for s in ref]
    outs = signal_names("theta", n) + signal_names("theta_m", n) + signal_names("dtheta", n)
    outlist = [f"plant.{s}" for s in outs] + ([f"break.{s}" for s in u] if closed else [f"plant.{s}" for s in u]) \
        + [f"ctrl.{s}" for s in u]
    sys = ct.interconnect(systems, name=name, connections=conns, inplist=inplist, inputs=inputs + ref,
                          outlist=outlist, outputs=outs + u + u_ctrl, check_unused=False)
    sys.fjedr_plant = plant_sys.fjedr_plant
    return sys


@dataclasses.dataclass
class Models:
    """The python-control models of one analysis: plant, controller, their interconnection, and the FAT weights mode."""

    plant_sys: Any
    ctrl_sys: Any
    loop_sys: Any
    weights: str


def controller_op(ctrl, state: dict, diag: dict, theta, weights: str = "frozen"):
    """Continuous controller state and parameters matching a discrete state at a sample.

    ``state`` is ``ctrl.get_state()`` before the step, ``diag`` the diagnostics
    after it, ``theta`` the angles the step was given.  The low-pass states are
    ``w = x - tau_eq y`` so that the continuous derivative estimate equals the one
    the discrete controller computed; weights are those the step used.
    Returns ``(x_ctrl, params)``.
    """
    kind = controller_kind(ctrl)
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
    if ctrl.params.tau_eta > 0.0:   # observer and lead filters, from the memories after the step
        o = {k: np.asarray(v, float) for k, v in diag["_observer"].items()}
        t_m, t_a = tau_equivalent(ctrl.params.tau_m, ts), tau_equivalent(ctrl.params.tau_eta, ts)
        t_l = tau_equivalent(ctrl.params.tau_lead, ts)
        parts += [np.asarray(diag["_theta_m"], float) - t_m * o["dtheta_m_est"],
                  o["dtheta_m_est"] - t_a * o["ddtheta_m_f"], o["lowpass"], o["v_m_prev"] - t_l * o["dv_m"]]
    if weights == "adaptive":
        parts.append(W.ravel())
    return np.concatenate(parts), {"ctrl_W": W}


def basis_at(ctrl, t) -> np.ndarray:
    """The FAT basis z(t) of the controller's gains (z[0] = 1), shape (beta,)."""
    g = ctrl.gains
    z = np.sin(g.kw * t + g.phase)
    z[0] = 1.0
    return z
