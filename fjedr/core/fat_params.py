"""The FAT controller's parameters: :class:`FatParams` (one preset file's ``[controller]``-level keys,
validated with file, key, value and rule), :func:`load_controller` (a preset by name, path or table),
:func:`check_condition_28` (the paper's gain condition) and :class:`FatGains` (the gains as arrays).

The symbols and the laws they parameterise are in :mod:`fjedr.core.fat_laws`; the controller that
runs them sample by sample is :class:`fjedr.core.controller.FatController`.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Mapping

import numpy as np

from .basis import DEFAULT_BETA, DEFAULT_OMEGA, harmonics
from .params import ParamError, from_mapping, joint_vector, load_toml, param, resolve_model_file, table
from .reference import ReferenceParams

__all__ = ["FatParams", "FatGains", "REGRESSORS", "load_controller", "check_condition_28", "g_term_weights"]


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


def check_condition_28(K_D, Kb_hat, alpha, *, file=None, n: int | None = None) -> np.ndarray:
    """Reject gains for which P of eq. (27) is not positive definite.

    Condition (28) of the paper, per joint j: K_D[j] > 0 and
    K_D[j] * Kb_hat[j] * alpha[j] > 0.25.  Returns the products.
    """
    n = n or max(np.size(K_D), np.size(Kb_hat), np.size(alpha))
    kd, kb, al = (joint_vector(x, n) for x in (K_D, Kb_hat, alpha))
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
                data[key] = [float(x) for x in joint_vector(plant_value, n)]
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
        pj = lambda x: joint_vector(x, n)  # noqa: E731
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
    return joint_vector(p.Q_g, n)[:, None] / k ** float(p.Q_g_order_power)
