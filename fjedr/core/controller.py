"""The FAT robust adaptive controller of the paper, eqs. (7), (13), (15), (19) and corrected (25).

Symbols (ASCII, as in the paper; units SI, motor side = before the transmission r):

===========  ==========  =====================================================
theta        rad         measured link angles (n,)
theta_m      rad         measured motor angles, motor side (n,)
theta_d      rad         desired link angles and derivatives (n,)
e            rad         link error theta - theta_d
v            rad/s       reference velocity dtheta_d - Lambda e
S            rad/s       filtered error dtheta - v, eq. (7)
theta_md     rad         desired motor angle (fictitious control), eq. (13)
e_theta      rad         motor error theta_m - theta_md
u            V           voltage command, eq. (15), clipped to +-u_max
z            -           Fourier basis z(t), :mod:`fjedr.core.basis`
W_D, W_C     (n, n, beta) D_hat[j, k] = W_D[j, k, :] @ z, same for C_hat
W_g, W_eta   (n, beta)    g_hat[j] = W_g[j, :] @ z, eta_hat[j] = W_eta[j, :] @ z
===========  ==========  =====================================================

The update laws implemented are the ones that follow from the Lyapunov function
(21) (see ``docs/derivation.md``); the signs printed in (24)/(25) of the paper do
not cancel the cross terms.  Per joint j and entry k (q, sigma per joint)::

    dW_D[j,k,:]  = -(1/q_D[j])   (z dv[k] S[j]  + sigma_D[j]   W_D[j,k,:])
    dW_C[j,k,:]  = -(1/q_C[j])   (z  v[k] S[j]  + sigma_C[j]   W_C[j,k,:])
    dW_g[j,:]    = -(1/q_g[j])   (z       S[j]  + sigma_g[j]   W_g[j,:])
    dW_eta[j,:]  = -(1/q_eta[j]) (z e_theta[j]  + sigma_eta[j] W_eta[j,:])

Two options change the D/C learning (``docs/derivation.md`` section 8; defaults are the
paper's form above, bit-identical): ``regressor = "desired"`` puts ddtheta_d, dtheta_d
in place of dv, v, both in theta_md (13) and in the D/C laws; ``hold_saturated = true``
sets every rate of joint j to zero at a sample where u_j is clipped.

Discrete time (sample time Ts, one call of :meth:`FatController.step` per sample
t_k): u_k is computed from W_k, then W_{k+1} = W_k + Ts * dW(t_k) (explicit Euler).
Derivatives of measured/computed signals use the backward-Euler discretisation of
s/(tau s + 1)::

    y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + Ts),   y_0 = 0

(tau = 0 gives the plain backward difference).

Internally the four weight arrays are packed into one array ``W`` of shape
(n, 2n+2, beta): ``W[:, :n] = W_D``, ``W[:, n:2n] = W_C``, ``W[:, 2n] = W_g``,
``W[:, 2n+1] = W_eta`` (see :func:`pack_weights`), so that one matrix product
gives every estimate and one expression every rate.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Mapping

import numpy as np

from .basis import DEFAULT_BETA, DEFAULT_OMEGA, basis_at, harmonics
from .differentiator import filtered_derivative
from .params import ParamError, from_mapping, load_toml, param, resolve_model_file, table
from .reference import ReferenceParams, make_reference

__all__ = [
    "FatParams",
    "FatGains",
    "FatController",
    "load_controller",
    "check_condition_28",
    "error_signals",
    "p_matrix",
    "pack_weights",
    "unpack_weights",
    "estimates",
    "fictitious_control",
    "regressor_signals",
    "voltage_control",
    "weight_rates",
    "eta_observer",
    "motor_lead",
    "update_rates",
    "lyapunov",
    "filtered_derivative_response",
    "g_term_weights",
]


REGRESSORS = ("measured", "desired")
"""Choices of :attr:`FatParams.regressor`."""


# --------------------------------------------------------------------------- parameters
@dataclasses.dataclass(frozen=True)
class FatParams:
    """Parameters of the FAT controller; defaults are the paper's section 5 values.

    Per-joint gains are the diagonals of the paper's diagonal gain matrices; a
    scalar in TOML is broadcast to every joint.  ``r`` and ``u_max`` normally come
    from the plant (see :func:`load_controller`); a controller file may override
    them (e.g. to study a mismatch).
    """

    r: tuple = param("", "transmission ratio r used by the controller (spring twist r*theta_m - theta)",
                     rule="positive", vector="broadcast")
    u_max: tuple = param("V", "voltage limit applied to the command, eq. (4)", rule="positive",
                         vector="broadcast")
    K_D: tuple = param("s", "gain on S in theta_md, eq. (13) (rad of theta_md per rad/s of S)",
                       rule="positive", vector="broadcast", default=200.0)
    Kb_hat: tuple = param("V*s/rad", "back-EMF estimate, eq. (15)", rule="positive", vector="broadcast",
                          default=0.26)
    alpha: tuple = param("1/s", "motor-error gain, eq. (15)", rule="positive", vector="broadcast",
                         default=10.0)
    Lambda: tuple = param("1/s", "filtered-error bandwidth, eq. (7)", rule="positive", vector="broadcast",
                          default=10.0)
    Q_D: tuple = param("rad^2/s^4", "learning weight q of Q_D = q I_beta, row j of D_hat", rule="positive",
                       vector="broadcast", default=10.0)
    Q_C: tuple = param("rad^2/s^2", "learning weight q of Q_C = q I_beta, row j of C_hat", rule="positive",
                       vector="broadcast", default=10.0)
    Q_g: tuple = param("", "learning weight q of Q_g = q I_beta", rule="positive", vector="broadcast",
                       default=1.0)
    Q_eta: tuple = param("rad*s/V", "learning weight q of Q_eta = q I_beta", rule="positive",
                         vector="broadcast", default=10.0)
    Q_g_order_power: float = param("", "the learning weight of the W_g terms of harmonic order k >= 1 of the basis "
                                   "(sin, cos k omega t) is Q_g / k^p: p = 0 is the paper's Q_g = q I_beta; p > 0 "
                                   "learns the higher harmonics faster (docs/derivation.md section 10)",
                                   rule="nonnegative", default=0.0)
    sigma_D: tuple = param("rad^2/s^5", "sigma-modification (leakage) of W_D, eq. (25)", rule="nonnegative",
                           vector="broadcast", default=0.0)
    sigma_C: tuple = param("rad^2/s^3", "sigma-modification (leakage) of W_C, eq. (25)", rule="nonnegative",
                           vector="broadcast", default=0.0)
    sigma_g: tuple = param("1/s", "sigma-modification (leakage) of W_g, eq. (25)", rule="nonnegative",
                           vector="broadcast", default=0.0)
    sigma_eta: tuple = param("rad/V", "sigma-modification (leakage) of W_eta, eq. (25)", rule="nonnegative",
                             vector="broadcast", default=0.0)
    beta: int = param("", "number of Fourier basis terms", rule="int>=1", default=DEFAULT_BETA)
    omega: float = param("rad/s", "fundamental frequency of the Fourier basis", rule="positive",
                         default=DEFAULT_OMEGA)
    velocity: str = param("-", "link velocity source: measured input or backward difference of theta",
                          rule="text", default="estimated", choices=("measured", "estimated"))
    tau_v: float = param("s", "time constant of the filter on the estimated link velocity (0 = none)",
                         rule="nonnegative", default=0.0)
    tau_md: float = param("s", "time constant of the filter on dtheta_md (0 = none)", rule="nonnegative",
                          default=0.0)
    tau_eta: float = param("s", "time constant of the observer of the motor-loop residual eta - eta_hat (eq. 17 "
                           "measured directly; docs/derivation.md section 9); 0 = no observer (the paper)",
                           rule="nonnegative", default=0.0)
    tau_m: float = param("s", "time constant of the filter on the estimated motor velocity used by the observer "
                         "(0 = backward difference)", rule="nonnegative", default=0.0)
    Tm_hat: tuple = param("s", "motor time constant of the nominal motor model u = Kb_hat (dtheta_m + Tm_hat "
                          "ddtheta_m) used by the observer and by the lead of the voltage law (needs tau_eta > 0; "
                          "0 = back-EMF only; docs/derivation.md section 9)",
                          rule="nonnegative", vector="broadcast", default=0.0)
    tau_lead: float = param("s", "time constant of the filter on the derivative of the commanded motor velocity in "
                            "the lead Kb_hat Tm_hat dv_m/dt of the voltage law", rule="nonnegative", default=0.0)
    regressor: str = param("-", "signals multiplying D_hat and C_hat in eq. (13) and in their update laws: "
                           "'measured' = dv, v of eq. (7) (the paper), 'desired' = ddtheta_d, dtheta_d "
                           "(no differentiated angles; docs/derivation.md section 8)",
                           rule="text", default="measured", choices=REGRESSORS)
    hold_saturated: bool = param("-", "hold the weights of joint j while its command is clipped to +-u_max "
                                 "(docs/derivation.md section 8)", rule="bool", default=False)
    D_hat0: tuple = param("s^2", "initial constant-term weight of the diagonal entry D_hat[j, j]",
                          vector="broadcast", default=0.0)
    C_hat0: tuple = param("s", "initial constant-term weight of the diagonal entry C_hat[j, j]",
                          vector="broadcast", default=0.0)
    g_hat0: tuple = param("rad", "initial constant-term weight of g_hat[j]", vector="broadcast", default=0.0)
    eta_hat0: tuple = param("V", "initial constant-term weight of eta_hat[j]", vector="broadcast", default=0.0)
    name: str = param("-", "preset name", rule="text", default="fat")
    description: str = param("-", "free text", rule="text", default="")
    reference: ReferenceParams = table(ReferenceParams, "built-in reference trajectory ([reference] table)")

    def validate(self, file=None, n: int | None = None) -> "FatParams":
        """Check what single-key rules cannot: vector lengths and condition (28)."""
        for f in dataclasses.fields(self):
            if f.metadata.get("vector") and n is not None:
                val = getattr(self, f.name)
                if isinstance(val, tuple) and len(val) not in (1, n):
                    raise ParamError(file, f.name, val, f"must have length n = {n} (one entry per joint)")
        check_condition_28(self.K_D, self.Kb_hat, self.alpha, file=file, n=n)
        if self.tau_eta == 0.0 and any(x > 0 for x in self.Tm_hat):
            raise ParamError(file, "Tm_hat", self.Tm_hat, "needs the eta observer (tau_eta > 0): the nominal motor "
                             "model without the observer's compensation is not a design of docs/derivation.md")
        return self


def _per_joint(x, n: int) -> np.ndarray:
    return np.array(np.broadcast_to(np.asarray(x, dtype=float), (n,)))


def check_condition_28(K_D, Kb_hat, alpha, *, file=None, n: int | None = None) -> np.ndarray:
    """Reject gains for which P of eq. (27) is not positive definite.

    Condition (28) of the paper, per joint j: K_D[j] > 0 and
    K_D[j] * Kb_hat[j] * alpha[j] > 0.25.  Returns the products.
    """
    n = n or max(np.size(K_D), np.size(Kb_hat), np.size(alpha))
    kd, kb, al = (_per_joint(x, n) for x in (K_D, Kb_hat, alpha))
    prod = kd * kb * al
    for j in range(n):
        if not (kd[j] > 0 and prod[j] > 0.25):
            raise ParamError(
                file, "K_D*Kb_hat*alpha", [float(p) for p in prod],
                f"violates condition (28) of the paper (K_D > 0 and K_D*Kb_hat*alpha > 0.25, i.e. P of "
                f"eq. (27) positive definite): joint {j + 1} has K_D = {kd[j]:g}, Kb_hat = {kb[j]:g}, "
                f"alpha = {al[j]:g}, product = {prod[j]:g}")
    return prod


def load_controller(path_or_table, n: int, *, r, u_max, file=None) -> FatParams:
    """Load and validate FAT controller parameters.

    Parameters
    ----------
    path_or_table : str, Path or mapping
        A TOML file path, the name of a shipped preset in ``models/``, or an
        already-read table (top-level keys of :class:`FatParams`, plus an
        optional ``[reference]`` table of :class:`fjedr.core.reference.ReferenceParams`).
    n : int
        Number of joints.
    r, u_max : float or sequence
        Transmission ratio and voltage limit of the plant; used unless the
        table sets ``r`` / ``u_max`` itself.
    file : str, optional
        File name for error messages when a table is given.
    """
    if isinstance(path_or_table, (str, Path)):
        path = resolve_model_file(path_or_table)
        data = load_toml(path)
        file = path if file is None else file
    else:
        data = path_or_table
    if not isinstance(data, Mapping):
        raise ParamError(file, "<root>", data, "must be a table")
    data = dict(data)
    for key, plant_value in (("r", r), ("u_max", u_max)):
        if key not in data:
            try:
                data[key] = [float(x) for x in np.broadcast_to(np.asarray(plant_value, float), (n,))]
            except ValueError:
                raise ParamError(file, key, plant_value, f"plant value must be a scalar or {n} numbers") from None
    return from_mapping(FatParams, data, file=file, n=n).validate(file=file, n=n)


# --------------------------------------------------------------------------- gains as arrays
@dataclasses.dataclass(frozen=True)
class FatGains:
    """Per-joint gains of :class:`FatParams` as arrays, precomputed for the pure laws.

    ``inv_q`` and ``sigma`` have shape (n, 2n+2, 1) matching the packed weight
    layout (D block, C block, g column, eta column), ready to broadcast over beta.
    """

    n: int
    beta: int
    K_D: np.ndarray
    Kb_hat: np.ndarray
    alpha: np.ndarray
    Lambda: np.ndarray
    r_inv: np.ndarray
    u_max: np.ndarray
    q_D: np.ndarray
    q_C: np.ndarray
    q_g: np.ndarray
    q_eta: np.ndarray
    inv_q: np.ndarray
    sigma: np.ndarray
    kw: np.ndarray
    phase: np.ndarray

    @classmethod
    def from_params(cls, p: FatParams, n: int) -> "FatGains":
        pj = lambda x: _per_joint(x, n)  # noqa: E731
        q = np.empty((n, 2 * n + 2, 1))
        s = np.empty((n, 2 * n + 2, 1))
        q[:, :n, 0] = pj(p.Q_D)[:, None]
        q[:, n:2 * n, 0] = pj(p.Q_C)[:, None]
        q[:, 2 * n, 0] = pj(p.Q_g)
        q[:, 2 * n + 1, 0] = pj(p.Q_eta)
        s[:, :n, 0] = pj(p.sigma_D)[:, None]
        s[:, n:2 * n, 0] = pj(p.sigma_C)[:, None]
        s[:, 2 * n, 0] = pj(p.sigma_g)
        s[:, 2 * n + 1, 0] = pj(p.sigma_eta)
        kw, phase = harmonics(int(p.beta), float(p.omega))
        inv_q = 1.0 / q
        if p.Q_g_order_power > 0.0:  # one weight per basis term in the g column (else (n, 2n+2, 1), bit-identical)
            inv_q = np.repeat(inv_q, int(p.beta), axis=2)
            inv_q[:, 2 * n, :] = 1.0 / g_term_weights(p, n)
        return cls(n=n, beta=int(p.beta), K_D=pj(p.K_D), Kb_hat=pj(p.Kb_hat), alpha=pj(p.alpha),
                   Lambda=pj(p.Lambda), r_inv=1.0 / pj(p.r), u_max=pj(p.u_max), q_D=pj(p.Q_D),
                   q_C=pj(p.Q_C), q_g=pj(p.Q_g), q_eta=pj(p.Q_eta), inv_q=inv_q, sigma=s, kw=kw,
                   phase=phase)


def g_term_weights(p: FatParams, n: int) -> np.ndarray:
    """Learning weight of every W_g term, (n, beta): Q_g[j] / k^p for the term of harmonic order k >= 1.

    Term i of the basis has order k = (i + 1) // 2 (:func:`fjedr.core.basis.harmonics`); the
    constant term (k = 0) and k = 1 keep Q_g.  p = ``Q_g_order_power`` = 0 gives Q_g for
    every term, the paper's Q_g = q I_beta.  Q_g = diag(q_i) stays positive definite, so the
    Lyapunov function (21) and the update law keep their form (docs/derivation.md section 10).
    """
    k = np.maximum((np.arange(int(p.beta)) + 1) // 2, 1).astype(float)
    return _per_joint(p.Q_g, n)[:, None] / k ** float(p.Q_g_order_power)


# --------------------------------------------------------------------------- pure laws
def pack_weights(W_D, W_C, W_g, W_eta) -> np.ndarray:
    """Pack W_D (n,n,beta), W_C (n,n,beta), W_g (n,beta), W_eta (n,beta) into W (n, 2n+2, beta)."""
    W_D = np.asarray(W_D, float)
    n, _, beta = W_D.shape
    W = np.empty((n, 2 * n + 2, beta))
    W[:, :n] = W_D
    W[:, n:2 * n] = W_C
    W[:, 2 * n] = W_g
    W[:, 2 * n + 1] = W_eta
    return W


def unpack_weights(W: np.ndarray):
    """Views (W_D, W_C, W_g, W_eta) into a packed weight array (see :func:`pack_weights`)."""
    n = W.shape[-3]  # a leading batch axis (B, n, 2n+2, beta) is kept
    return W[..., :n, :], W[..., n:2 * n, :], W[..., 2 * n, :], W[..., 2 * n + 1, :]


def estimates(W: np.ndarray, z: np.ndarray):
    """Estimates of eqs. (12) and (19) from packed weights: (D_hat, C_hat, g_hat, eta_hat).

    D_hat[j, k] = W_D[j, k, :] @ z (s^2), C_hat[j, k] = W_C[j, k, :] @ z (s),
    g_hat[j] = W_g[j, :] @ z (rad), eta_hat[j] = W_eta[j, :] @ z (V).
    A leading batch axis of W (B, n, 2n+2, beta) gives estimates with that axis first.
    """
    est = W @ z
    n = W.shape[-3]
    return est[..., :n], est[..., n:2 * n], est[..., 2 * n], est[..., 2 * n + 1]


def regressor_signals(v, dv, dtheta_d, ddtheta_d, regressor: str = "measured"):
    """The signals (a, w) that multiply D_hat and C_hat, in eq. (13) and in their update laws.

    ``"measured"`` (the paper): a = dv (rad/s^2), w = v (rad/s) of eq. (7), which
    contain the estimated link velocity.  ``"desired"``: a = ddtheta_d, w = dtheta_d,
    the reference alone (docs/derivation.md section 8).
    """
    if regressor == "desired":
        return ddtheta_d, dtheta_d
    return dv, v


def error_signals(theta, dtheta, theta_d, dtheta_d, ddtheta_d, Lambda):
    """The error signals of eq. (7): (e in rad, v in rad/s, dv in rad/s^2, S in rad/s).

    e = theta - theta_d, v = dtheta_d - Lambda e, dv = ddtheta_d - Lambda (dtheta - dtheta_d),
    S = dtheta - v.  Element-wise: a sample (n,), a batch (B, n) or a run (T, n) alike.
    """
    e = theta - theta_d
    v = dtheta_d - Lambda * e
    dv = ddtheta_d - Lambda * (dtheta - dtheta_d)
    return e, v, dv, dtheta - v


def fictitious_control(theta, dtheta, theta_d, dtheta_d, ddtheta_d, D_hat, C_hat, g_hat, K_D, Lambda, r_inv,
                       regressor: str = "measured"):
    """Desired motor angle theta_md of eq. (13) and the error signals of eq. (7).

    theta_md = D_hat a + C_hat w + g_hat + r^-1 theta - K_D S, with
    e = theta - theta_d, v = dtheta_d - Lambda e, dv = ddtheta_d - Lambda (dtheta - dtheta_d),
    S = dtheta - v, and (a, w) = (dv, v) as in (13) or the reference's (ddtheta_d,
    dtheta_d), see :func:`regressor_signals`.  (Eq. (9) prints ``D_hat v``;
    substituting it into (8) does not give the error equation (10), ``D_hat dv`` of
    (13) does.)

    Returns
    -------
    theta_md (rad), e (rad), S (rad/s), v (rad/s), dv (rad/s^2), all shape (n,).
    """
    e, v, dv, S = error_signals(theta, dtheta, theta_d, dtheta_d, ddtheta_d, Lambda)
    a, w = regressor_signals(v, dv, dtheta_d, ddtheta_d, regressor)
    if D_hat.ndim == 2:
        theta_md = np.dot(D_hat, a) + np.dot(C_hat, w) + g_hat + r_inv * theta - K_D * S  # np.dot: @, faster
    else:  # a leading batch axis (fjedr.sim.batch): (B, n, n) times (B, n) per member
        theta_md = (np.matmul(D_hat, a[..., None])[..., 0] + np.matmul(C_hat, w[..., None])[..., 0] + g_hat
                    + r_inv * theta - K_D * S)
    return theta_md, e, S, v, dv


def voltage_control(theta_m, theta_md, dtheta_md, eta_hat, Kb_hat, alpha):
    """Voltage law of eq. (15) before saturation: (u_unsat in V, e_theta in rad).

    u = Kb_hat (dtheta_md - alpha e_theta) + eta_hat, e_theta = theta_m - theta_md.
    """
    e_theta = theta_m - theta_md
    return Kb_hat * (dtheta_md - alpha * e_theta) + eta_hat, e_theta


def eta_observer(u_prev, dtheta_m, ddtheta_m_f, eta_hat_prev, lowpass_prev, Kb_hat, Tm_hat, tau_eta, ts):
    """Observer of the motor-loop residual eta - eta_hat, from eq. (17) measured directly (V).

    The motor subsystem of (17) is u = Kb dtheta_m + eta (eta lumps Ra i_a, La di_a/dt
    and the disturbance phi of eq. 3), so over the last sample interval the voltage the
    motor took beyond its back-EMF, ``u_prev - Kb_hat dtheta_m``, *is* eta, up to
    the back-EMF estimate.  Most of it is the motor's own inertia, Kb Tm ddtheta_m
    (Tm = J Ra / (Km Kb), the mechanical time constant): with ``Tm_hat`` that part is
    taken out as a nominal model, and the observer estimates the rest.  What the basis
    estimate eta_hat_prev = W_eta z did not hold of it is low-passed with the
    backward-Euler first-order filter Q = 1/(tau_eta s + 1)::

        eps_k      = u_{k-1} - Kb_hat dtheta_m,k - eta_hat_{k-1}
        lowpass_k  = (tau_eta lowpass_{k-1} + Ts eps_k) / (tau_eta + Ts)        (Q eps)
        eta_obs_k  = lowpass_k - Kb_hat Tm_hat ddtheta_m_f,k                    (- Kb_hat Tm_hat Q s dtheta_m)

    u_{k-1} is the command the controller applied (clipped to +-u_max: saturation
    does not wind the observer up), dtheta_m,k the (filtered) backward difference of
    the measured motor angle, the mean motor velocity over the same interval, and
    ddtheta_m_f,k its derivative filtered with the same tau_eta (Q s, one
    :func:`fjedr.differentiator.filtered_derivative`).  Returns (eta_obs_k, lowpass_k).
    The voltage law (15) then uses eta_hat + eta_obs (docs/derivation.md section 9).
    """
    eps = u_prev - Kb_hat * dtheta_m - eta_hat_prev
    lowpass = (tau_eta * lowpass_prev + ts * eps) / (tau_eta + ts)
    return lowpass - Kb_hat * Tm_hat * ddtheta_m_f, lowpass


def motor_lead(u, dtheta_md, e_theta, v_m_prev, dv_m_prev, Kb_hat, alpha, Tm_hat, tau_lead, ts, first: bool):
    """The lead of the voltage law for the nominal motor u = Kb (dtheta_m + Tm ddtheta_m) (V).

    With v_m = dtheta_md - alpha e_theta the motor velocity that (15) commands, the
    law for a motor with its own time constant Tm is Kb_hat (v_m + Tm_hat dv_m/dt) + eta_hat:
    (15) plus ``Kb_hat Tm_hat dv_m/dt``, dv_m/dt the filtered backward difference
    (time constant ``tau_lead``, 0 at the first sample).  Then the motor velocity error
    s_m = dtheta_m - v_m = de_theta/dt + alpha e_theta obeys Kb Tm ds_m/dt + Kb s_m =
    eta_hat - eta (docs/derivation.md section 9).  Returns (u + lead, v_m, dv_m).
    """
    v_m = dtheta_md - alpha * e_theta
    dv_m = np.zeros_like(v_m) if first else filtered_derivative(v_m, v_m_prev, dv_m_prev, tau_lead, ts)
    return u + Kb_hat * Tm_hat * dv_m, v_m, dv_m


def weight_rates(z, S, v, dv, e_theta, W, inv_q, sigma, out=None) -> np.ndarray:
    """Rates dW/dt of the packed weights: the update laws derived from V of (21).

    S, v, dv, e_theta (B, n), W (B, n, 2n+2, beta) and inv_q, sigma (B, n, 2n+2, 1) step B
    controllers at once (:mod:`fjedr.sim.batch`).  Row j of every block is driven by joint j's error (S[j] for D, C, g;
    e_theta[j] for eta)::

        dW[j, c, :] = -inv_q[j, c] * (phi[j, c] * z + sigma[j, c] * W[j, c, :])
        phi[j, :] = [S[j] dv[0..n-1], S[j] v[0..n-1], S[j], e_theta[j]]

    This is the continuous-time form; the discrete controller integrates it with
    one explicit Euler step per sample.

    Parameters
    ----------
    z : (beta,) basis at time t.  S, v, dv, e_theta : (n,) signals of eqs. (7), (13), (15).
    W : (n, 2n+2, beta) packed weights.  inv_q, sigma : (n, 2n+2, 1), see :class:`FatGains`;
    ``sigma=None`` means no leakage (as zeros, up to the sign of zero entries of the result).
    out : optional array like W to write the result into.
    """
    n = S.shape[-1]
    if S.ndim == 1:
        regress = np.concatenate((dv, v, _ONE_ZERO))
    else:  # a leading batch axis (fjedr.sim.batch); dv, v may be the reference's, shared by the members
        regress = np.concatenate((np.broadcast_to(dv, S.shape), np.broadcast_to(v, S.shape),
                                  np.broadcast_to(_ONE_ZERO, S.shape[:-1] + (2,))), axis=-1)
    phi = S[..., None] * regress[..., None, :]  # [S dv, S v, S, -]; S * 1 is exact
    phi[..., 2 * n + 1] = e_theta
    out = np.multiply(phi[..., None], z, out=out)
    if sigma is not None:
        out += sigma * W
    out *= inv_q
    np.negative(out, out=out)
    return out


_ONE_ZERO = np.array([1.0, 0.0])


def update_rates(z, S, v, dv, e_theta, W_D, W_C, W_g, W_eta, params: FatParams):
    """Unpacked convenience form of :func:`weight_rates`: (dW_D, dW_C, dW_g, dW_eta)."""
    S = np.atleast_1d(np.asarray(S, float))
    g = FatGains.from_params(params, S.shape[0])
    W = pack_weights(W_D, W_C, W_g, W_eta)
    rates = weight_rates(np.asarray(z, float), S, np.atleast_1d(v), np.atleast_1d(dv),
                         np.atleast_1d(e_theta), W, g.inv_q, g.sigma)
    return tuple(np.array(x) for x in unpack_weights(rates))


def p_matrix(K_D, Kb_hat, alpha, gamma: float = 1.0) -> np.ndarray:
    """P of eq. (27), shape (2n, 2n): [[K_D, -I/2], [-I/2, gamma Kb_hat alpha]] (paper: gamma = 1).

    dV/dt = -[S; e_theta]^T P [S; e_theta] in the ideal case (29).  ``gamma`` is the
    optional weight on the motor part of V (see ``docs/derivation.md``).
    """
    kd = np.atleast_1d(np.asarray(K_D, float))
    n = kd.size
    kb, al = _per_joint(Kb_hat, n), _per_joint(alpha, n)
    P = np.zeros((2 * n, 2 * n))
    P[:n, :n] = np.diag(kd)
    P[n:, n:] = np.diag(gamma * kb * al)
    P[:n, n:] = P[n:, :n] = -0.5 * np.eye(n)
    return P


def lyapunov(S, e_theta, D_i, Kb_hat, W_tilde_D, W_tilde_C, W_tilde_g, W_tilde_eta, params: FatParams,
             *, rK=None, gamma: float = 1.0) -> float:
    """Lyapunov function V of eq. (21), with the row weighting that makes it valid for n > 1.

    V = 1/2 S^T M D_i S + gamma/2 e_theta^T M Kb_hat e_theta
        + 1/2 sum_j m_j [ q_D[j] |W~_D[j]|^2 + q_C[j] |W~_C[j]|^2 + q_g[j] |W~_g[j]|^2
                          + gamma q_eta[j] |W~_eta[j]|^2 ]

    with M = diag(m) = diag(rK) when ``rK`` (the per-joint product r_j K_j of the
    true plant) is given, else M = I, which is (21) as printed (valid when rK is a
    multiple of I, in particular for n = 1).  W~ = W - W_hat (true minus estimate).
    With M = rK, M D_i = D is symmetric and M C_i = C, so dD/dt - 2C skew-symmetric
    cancels the Coriolis term.  gamma = 1 is the paper's choice.

    Parameters
    ----------
    S, e_theta : (n,)   D_i : (n, n) true r^-1 K^-1 D   Kb_hat : (n,) or scalar
    W_tilde_D, W_tilde_C : (n, n, beta)   W_tilde_g, W_tilde_eta : (n, beta)
    """
    S = np.atleast_1d(np.asarray(S, float))
    e_theta = np.atleast_1d(np.asarray(e_theta, float))
    n = S.shape[0]
    m = np.ones(n) if rK is None else _per_joint(rK, n)
    D_i = np.asarray(D_i, float).reshape(n, n)
    kb = _per_joint(Kb_hat, n)
    qD, qC, qe = (_per_joint(x, n) for x in (params.Q_D, params.Q_C, params.Q_eta))
    def sq(W):  # squared norm of each row j
        return np.sum(np.asarray(W, float).reshape((n, -1)) ** 2, axis=1)

    V = 0.5 * S @ (m[:, None] * D_i) @ S + 0.5 * gamma * np.sum(m * kb * e_theta ** 2)
    qg_terms = g_term_weights(params, n)  # (n, beta): Q_g / k^p per term (Q_g for p = 0)
    g_part = np.sum(qg_terms * np.asarray(W_tilde_g, float).reshape((n, -1)) ** 2, axis=1)
    V += 0.5 * np.sum(m * (qD * sq(W_tilde_D) + qC * sq(W_tilde_C) + g_part
                           + gamma * qe * sq(W_tilde_eta)))
    return float(V)


def filtered_derivative_response(tau: float, ts: float, omega: float) -> complex:
    """Frequency response of the discrete filtered derivative relative to the exact derivative j omega.

    The controller's y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + Ts) is
    H(z) = (1 - z^-1) / (tau + Ts - tau z^-1); returned is H(e^{j omega Ts}) / (j omega):
    1 for an exact derivative, about exp(-j omega Ts/2) for tau = 0 (the half-sample
    lag), about 1 / (1 + j omega tau) for tau >> Ts.  ``abs()`` is the gain, ``-angle``
    the phase lag (rad) at ``omega`` (rad/s).
    """
    zi = np.exp(-1j * omega * ts)
    return complex((1.0 - zi) / (tau + ts - tau * zi) / (1j * omega))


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
        self._Tm_hat = _per_joint(params.Tm_hat, self.n)
        self._tau_lead = np.array([float(params.tau_lead)])
        # scalars as (1,) arrays: numpy combines arrays faster than an array with a Python float
        self._tau_v, self._tau_md, self._ts_1 = (np.array([float(x)]) for x in (params.tau_v, params.tau_md, ts))
        # without leakage the term sigma*W is skipped: the weights stay bit-identical (W + 0 = W)
        self._sigma = g.sigma if np.any(g.sigma) else None
        self._ref = make_reference(params.reference, self.n)
        self._W0 = np.zeros((self.n, 2 * self.n + 2, g.beta))
        jj = np.arange(self.n)
        self._W0[jj, jj, 0] = _per_joint(params.D_hat0, self.n)
        self._W0[jj, self.n + jj, 0] = _per_joint(params.C_hat0, self.n)
        self._W0[:, 2 * self.n, 0] = _per_joint(params.g_hat0, self.n)
        self._W0[:, 2 * self.n + 1, 0] = _per_joint(params.eta_hat0, self.n)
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
        if theta_d is None:
            if self._ref is None:
                raise ValueError("step: reference kind is 'external' but no theta_d was given")
            theta_d, dtheta_d, ddtheta_d = self._ref(t)
        else:
            theta_d = self._vec(theta_d, "theta_d")
            dtheta_d = self._zeros if dtheta_d is None else self._vec(dtheta_d, "dtheta_d")
            ddtheta_d = self._zeros if ddtheta_d is None else self._vec(ddtheta_d, "ddtheta_d")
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


def _frobenius(a: np.ndarray) -> np.float64:
    """np.linalg.norm(a) (sqrt of the dot product of the flattened array), without its generic dispatch."""
    a = a.ravel()
    return np.float64(math.sqrt(a.dot(a)))
