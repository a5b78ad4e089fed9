"""The FAT robust adaptive controller of the paper, sample by sample: :class:`FatController`.

Each call of :meth:`FatController.step` measures, forms the eq. (7) signals, the fictitious desired
motor angle (13) and the voltage (15) from the current weights, then advances the weights by one
explicit-Euler step of the update laws. The laws, their symbols and units are in
:mod:`fjedr.core.fat_laws` (derivation: docs/derivation.md); the parameters in
:mod:`fjedr.core.fat_params`.
"""
from __future__ import annotations

import math

import numpy as np

from .basis import basis_at
from .differentiator import filtered_derivative
from .fat_laws import (estimates, eta_observer, fictitious_control, motor_lead, regressor_signals, unpack_weights,
                       voltage_control, weight_rates)
from .fat_params import FatGains, FatParams, load_controller
from .params import joint_vector
from .reference import make_reference

__all__ = ["FatController", "OBSERVER_KEYS", "fat_controller", "initial_weights"]


# --------------------------------------------------------------------------- controller
_INPUTS = ("t", "theta", "theta_m", "dtheta", "theta_d", "dtheta_d", "ddtheta_d")

OBSERVER_KEYS = ("theta_m_prev", "dtheta_m_est", "ddtheta_m_f", "lowpass", "eta_obs", "u_prev", "eta_hat_prev",
                 "v_m_prev", "dv_m")
"""Memories of the eta observer (:func:`eta_observer`), zero at reset."""


class FatController:
    """Discrete-time FAT controller for n joints at sample time ``ts``.

    Holds the parameters and the state (weights, differentiator memories, step
    counter); all control arithmetic is in the module's pure functions.
    """

    def __init__(self, params: FatParams, n: int, ts: float):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        if not (isinstance(ts, (int, float)) and math.isfinite(ts) and ts > 0):
            raise ValueError(f"ts must be a finite number > 0 (s), got {ts!r}")
        params.validate(n=n)
        self.params, self.n, self.ts = params, int(n), float(ts)
        self.gains = g = FatGains.from_params(params, self.n)
        self._shape = (self.n,)
        self._neg_umax = -g.u_max
        self._zeros = np.zeros(self.n)
        self._zeros.setflags(write=False)
        self._measured = params.velocity == "measured"
        self._regressor = params.regressor
        self._hold = bool(params.hold_saturated)
        self._observe = params.tau_eta > 0.0
        self._tau_eta, self._tau_m = (np.array([float(x)]) for x in (params.tau_eta, params.tau_m))
        self._Tm_hat = joint_vector(params.Tm_hat, self.n)
        self._tau_lead = np.array([float(params.tau_lead)])
        # scalars as (1,) arrays: numpy combines arrays faster than an array with a Python float
        self._tau_v, self._tau_md, self._ts_1 = (np.array([float(x)]) for x in (params.tau_v, params.tau_md, ts))
        # without leakage the term sigma*W is skipped: the weights stay bit-identical (W + 0 = W)
        self._sigma = g.sigma if np.any(g.sigma) else None
        self._ref = make_reference(params.reference, self.n)
        self._W0 = initial_weights(params, self.n, g.beta)
        self._W = np.empty_like(self._W0)
        self._rates = np.empty_like(self._W0)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the initial weights, empty differentiator memories, step counter 0."""
        n = self.n
        self._W[...] = self._W0
        self._k = 0
        self._theta_prev = np.zeros(n)
        self._dtheta_est = np.zeros(n)
        self._theta_md_prev = np.zeros(n)
        self._dtheta_md = np.zeros(n)
        self._observer = {key: np.zeros(n) for key in OBSERVER_KEYS}
        z = np.zeros(n)
        self._last = dict(e=z, S=z, e_theta=z, theta_md=z, dtheta_md=z, theta_d=z, dtheta=z, u_unsat=z, u=z,
                          eta_hat=z, D_hat=np.zeros((n, n)), C_hat=np.zeros((n, n)), g_hat=z)

    @property
    def W(self) -> np.ndarray:
        """Packed weights (n, 2n+2, beta), current (after the last update). Read-only copy."""
        return self._W.copy()

    def weights(self):
        """Copies of (W_hat_D, W_hat_C, W_hat_g, W_hat_eta), current."""
        return tuple(np.array(x) for x in unpack_weights(self._W))

    def get_state(self) -> dict:
        """The whole internal state as JSON-safe plain data.

        Version 1 is the paper's controller; a controller with the eta observer
        (``tau_eta > 0``) writes version 2, which adds the observer's memories.
        """
        state = {
            "kind": "fjedr.FatController",
            "version": 2 if self._observe else 1,
            "n": self.n,
            "beta": self.gains.beta,
            "ts": self.ts,
            "k": self._k,
            "W": self._W.tolist(),
            "theta_prev": self._theta_prev.tolist(),
            "dtheta_est": self._dtheta_est.tolist(),
            "theta_md_prev": self._theta_md_prev.tolist(),
            "dtheta_md": self._dtheta_md.tolist(),
            "last": {k: np.asarray(v).tolist() for k, v in self._last.items()},
        }
        if self._observe:
            state["observer"] = {key: val.tolist() for key, val in self._observer.items()}
        return state

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (continuation is bit-identical).

        The version must match the controller's: 2 with the eta observer, else 1.
        """
        try:
            version = 2 if self._observe else 1
            if state.get("kind") != "fjedr.FatController" or state.get("version") != version:
                raise ValueError(f"not a FatController state (version {version}"
                                 f"{', with eta observer memories' if self._observe else ''})")
            if state["n"] != self.n or state["beta"] != self.gains.beta or float(state["ts"]) != self.ts:
                raise ValueError(f"state is for n={state['n']}, beta={state['beta']}, ts={state['ts']}; "
                                 f"controller has n={self.n}, beta={self.gains.beta}, ts={self.ts}")
            W = np.array(state["W"], dtype=float)
            if W.shape != self._W.shape:
                raise ValueError(f"W has shape {W.shape}, expected {self._W.shape}")
            vecs = {key: np.array(state[key], dtype=float).reshape(self._shape)
                    for key in ("theta_prev", "dtheta_est", "theta_md_prev", "dtheta_md")}
            last = {key: np.array(val, dtype=float) for key, val in state["last"].items()}
            observer = ({key: np.array(state["observer"][key], dtype=float).reshape(self._shape)
                         for key in OBSERVER_KEYS} if self._observe else self._observer)
            k = int(state["k"])
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"invalid FatController state: {exc!r}") from None
        self._W[...] = W
        self._theta_prev, self._dtheta_est = vecs["theta_prev"], vecs["dtheta_est"]
        self._theta_md_prev, self._dtheta_md = vecs["theta_md_prev"], vecs["dtheta_md"]
        self._last = last
        self._observer = observer
        self._k = k

    # ------------------------------------------------------------------ step
    def _vec(self, x, name: str) -> np.ndarray:
        a = np.asarray(x, dtype=float)
        if a.shape != self._shape:
            if a.size != self.n:
                raise ValueError(f"step: input {name!r} must have {self.n} entries, got shape {a.shape}")
            a = a.reshape(self._shape)
        return a

    def _raise_nonfinite(self, values: dict) -> None:
        for name in _INPUTS:
            val = values.get(name)
            if val is not None and not np.all(np.isfinite(val)):
                raise ValueError(f"step: input {name!r} is not finite: {np.asarray(val).tolist()!r}")
        raise ValueError("step: the command u is not finite although every input is (numeric overflow; "
                         "check gains and inputs)")

    def step(self, t, theta, theta_m, dtheta=None, theta_d=None, dtheta_d=None, ddtheta_d=None) -> np.ndarray:
        """One sample: returns the clipped voltage command u (n,) in V, then updates the weights.

        Parameters
        ----------
        t : float
            Sample time t_k in s (the basis z is evaluated there).
        theta, theta_m : (n,)
            Measured link and motor angles, rad.
        dtheta : (n,), optional
            Measured link velocity, rad/s; required if ``velocity = "measured"``,
            ignored if ``"estimated"`` (then the filtered backward difference of theta).
        theta_d, dtheta_d, ddtheta_d : (n,), optional
            Reference; all None uses the built-in reference of ``params.reference``.
            If theta_d is given, missing derivatives are taken as 0.

        Raises
        ------
        ValueError
            If an input is NaN/Inf (naming it) or has the wrong size; the state
            is then left unchanged.
        """
        g = self.gains
        theta = self._vec(theta, "theta")
        theta_m = self._vec(theta_m, "theta_m")
        theta_d, dtheta_d, ddtheta_d = self._reference(t, theta_d, dtheta_d, ddtheta_d)
        first = self._k == 0
        if self._measured:
            if dtheta is None:
                raise ValueError("step: velocity = 'measured' needs the input 'dtheta'")
            dth = self._vec(dtheta, "dtheta")
        else:
            dth = self._zeros if first else filtered_derivative(theta, self._theta_prev, self._dtheta_est,
                                                                 self._tau_v, self._ts_1)

        z = basis_at(t, g.kw, g.phase)
        D_hat, C_hat, g_hat, eta_hat = estimates(self._W, z)
        theta_md, e, S, v, dv = fictitious_control(theta, dth, theta_d, dtheta_d, ddtheta_d, D_hat, C_hat,
                                                   g_hat, g.K_D, g.Lambda, g.r_inv, self._regressor)
        dtheta_md = self._zeros if first else filtered_derivative(theta_md, self._theta_md_prev, self._dtheta_md,
                                                                   self._tau_md, self._ts_1)
        if self._observe:
            eta_obs, obs = self._observe_eta(theta_m, first)
            u_unsat, e_theta = voltage_control(theta_m, theta_md, dtheta_md, eta_hat + eta_obs, g.Kb_hat, g.alpha)
            u_unsat, obs["v_m_prev"], obs["dv_m"] = motor_lead(u_unsat, dtheta_md, e_theta, obs["v_m_prev"],
                                                               obs["dv_m"], g.Kb_hat, g.alpha, self._Tm_hat,
                                                               self._tau_lead, self._ts_1, first)
        else:
            u_unsat, e_theta = voltage_control(theta_m, theta_md, dtheta_md, eta_hat, g.Kb_hat, g.alpha)
        check = u_unsat.sum() if (self._measured or dtheta is None) else u_unsat.sum() + np.sum(dtheta)
        if not math.isfinite(check):
            self._raise_nonfinite(dict(t=t, theta=theta, theta_m=theta_m, dtheta=dtheta, theta_d=theta_d,
                                       dtheta_d=dtheta_d, ddtheta_d=ddtheta_d))
        u = np.minimum(np.maximum(u_unsat, self._neg_umax), g.u_max)

        a, w = regressor_signals(v, dv, dtheta_d, ddtheta_d, self._regressor)
        rates = weight_rates(z, S, w, a, e_theta, self._W, g.inv_q, self._sigma, out=self._rates)
        rates *= self._ts_1
        if self._hold:
            rates[u != u_unsat] = 0.0  # rows of the clipped joints
        self._W += rates

        self._k += 1
        self._theta_prev = theta.copy()  # the caller may reuse its array
        self._dtheta_est = dth
        self._theta_md_prev = theta_md
        self._dtheta_md = dtheta_md
        self._last = dict(e=e, S=S, e_theta=e_theta, theta_md=theta_md, dtheta_md=dtheta_md, theta_d=theta_d,
                          dtheta=dth, u_unsat=u_unsat, u=u, eta_hat=eta_hat, D_hat=D_hat, C_hat=C_hat,
                          g_hat=g_hat)
        if self._observe:
            obs.update(u_prev=u, eta_hat_prev=eta_hat)
            self._observer = obs
        return u

    def _reference(self, t, theta_d, dtheta_d, ddtheta_d):
        """(theta_d, dtheta_d, ddtheta_d) at t: the built-in reference if theta_d is None, else the inputs (missing derivatives 0)."""
        if theta_d is None:
            if self._ref is None:
                raise ValueError("step: reference kind is 'external' but no theta_d was given")
            return self._ref(t)
        return (self._vec(theta_d, "theta_d"),
                self._zeros if dtheta_d is None else self._vec(dtheta_d, "dtheta_d"),
                self._zeros if ddtheta_d is None else self._vec(ddtheta_d, "ddtheta_d"))

    def _observe_eta(self, theta_m, first: bool):
        """(eta_obs_k, the observer memories after this sample but for u and eta_hat), see :func:`eta_observer`."""
        o = self._observer
        if first:
            return o["eta_obs"], dict(o, theta_m_prev=theta_m.copy())
        dthm = filtered_derivative(theta_m, o["theta_m_prev"], o["dtheta_m_est"], self._tau_m, self._ts_1)
        # the velocity estimate of sample 0 is 0 (y_0 = 0, as for every differentiator), so is its derivative
        ddthm = filtered_derivative(dthm, o["dtheta_m_est"], o["ddtheta_m_f"], self._tau_eta, self._ts_1)
        eta_obs, lowpass = eta_observer(o["u_prev"], dthm, ddthm, o["eta_hat_prev"], o["lowpass"],
                                        self.gains.Kb_hat, self._Tm_hat, self._tau_eta, self._ts_1)
        return eta_obs, dict(o, theta_m_prev=theta_m.copy(), dtheta_m_est=dthm, ddtheta_m_f=ddthm, lowpass=lowpass,
                             eta_obs=eta_obs)

    def diagnostics(self) -> dict:
        """Signals of the last step (zeros before the first), plus Frobenius norms of the current weights.

        Keys: e, S, e_theta, theta_md, dtheta_md, theta_d, dtheta (velocity used),
        u_unsat (before clipping), u, eta_hat, D_hat (n,n), C_hat (n,n), g_hat (n,),
        eta_obs (the observer's part of the eta estimate, zeros without observer),
        norm_W_D, norm_W_C, norm_W_g, norm_W_eta (after this step's update, i.e.
        the weights the next step uses).
        """
        d = {k: np.array(v) for k, v in self._last.items()}
        d["eta_obs"] = np.array(self._observer["eta_obs"])
        W_D, W_C, W_g, W_eta = unpack_weights(self._W)
        d["norm_W_D"] = _frobenius(W_D)
        d["norm_W_C"] = _frobenius(W_C)
        d["norm_W_g"] = _frobenius(W_g)
        d["norm_W_eta"] = _frobenius(W_eta)
        return d


def initial_weights(params: FatParams, n: int, beta: int) -> np.ndarray:
    """Packed weights (n, 2n+2, beta) at reset: D_hat0, C_hat0 on the diagonals, g_hat0, eta_hat0, on the constant term."""
    W0 = np.zeros((n, 2 * n + 2, beta))
    jj = np.arange(n)
    W0[jj, jj, 0] = joint_vector(params.D_hat0, n)
    W0[jj, n + jj, 0] = joint_vector(params.C_hat0, n)
    W0[:, 2 * n, 0] = joint_vector(params.g_hat0, n)
    W0[:, 2 * n + 1, 0] = joint_vector(params.eta_hat0, n)
    return W0


def _frobenius(a: np.ndarray) -> np.float64:
    """np.linalg.norm(a) (sqrt of the dot product of the flattened array), without its generic dispatch."""
    a = a.ravel()
    return np.float64(math.sqrt(a.dot(a)))


def fat_controller(table: dict, plant, ts: float) -> FatController:
    """The FAT controller of a preset table on ``plant`` (PlantParams) at ``ts`` (ParamError if the gains are rejected)."""
    data = {k: v for k, v in table.items() if k != "controller"}
    p = load_controller(data, plant.n, r=plant.joint.r, u_max=plant.joint.u_max)
    return FatController(p, plant.n, ts)
