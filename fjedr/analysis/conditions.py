"""The paper's own stability conditions (27), (28), (32), (38) evaluated with the numbers of a run."""
from __future__ import annotations

import math

import numpy as np

from ..core.params import PlantParams, joint_vector
from ..core.plant import Plant, make_disturbance, sat
from .models import reference_of
from ..core.basis import basis_at
from ..core.fat_laws import error_signals, p_matrix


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

    n = plant_params.n
    plant = Plant(plant_params)
    g = ctrl.gains
    out: dict = {}
    eigP = _p_conditions(g, out)
    X = np.column_stack([res.joint(b, n) for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")])
    th, dth, thm = (X[:, b * n:(b + 1) * n] for b in range(3))
    D_i, C_i, g_i, lam_min_A, lam_max_A = _a_bounds(plant, g, th, dth, out)
    sig, terms, delta = _delta(ctrl.params, g, n, eigP, lam_max_A, out)

    # signals of the error equations from the true states
    ref = reference_of(ctrl)
    R = [ref(x) for x in res.time]
    th_d, dth_d, ddth_d = (np.array([joint_vector(r_[k], n) for r_ in R]) for k in range(3))
    e, v, dv, S = error_signals(th, dth, th_d, dth_d, ddth_d, g.Lambda)
    Z = basis_at(res.time, g.kw, g.phase)
    u_unsat = res.joint("u_unsat", n) if "u_unsat[1]" in res.columns else res.joint("u", n)
    comp, dia = _eta_components(plant, plant_params, g, res, X, u_unsat)
    half = res.time >= 0.5 * res.time[-1]
    W = _approximation(Z, D_i, C_i, g_i, comp, v, dv, half, out)
    why = _bound_38(out, W, sig, n, delta, terms, lam_min_A, eigP, res, thm, S, half)
    out["violations"] = _violations(plant, out, delta, why, dia, u_unsat, n)
    return out


def _p_conditions(g, out: dict) -> np.ndarray:
    """P of eq. (27) and condition (28) into ``out``; the eigenvalues of P."""
    P = p_matrix(g.K_D, g.Kb_hat, g.alpha)
    eigP = np.linalg.eigvalsh(P)
    prod = g.K_D * g.Kb_hat * g.alpha
    out["P_eigenvalues"] = eigP.tolist()
    out["lambda_min_P"] = float(eigP.min())
    out["P_positive_definite"] = bool(eigP.min() > 0)
    out["condition_28"] = {"K_D*Kb_hat*alpha": prod.tolist(), "holds": bool(np.all(g.K_D > 0) and np.all(prod > 0.25))}
    return eigP


def _a_bounds(plant: Plant, g, th: np.ndarray, dth: np.ndarray, out: dict):
    """A of (22)-(23) along the run into ``out``; D_i, C_i, g_i of the true plant and lambda_min, lambda_max of A."""
    n = th.shape[1]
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
    return D_i, C_i, g_i, lam_min_A, lam_max_A


def _delta(p, g, n: int, eigP: np.ndarray, lam_max_A: float, out: dict):
    """delta of (32) and its terms into ``out``; the sigma per weight family, the terms and delta."""
    qs = {"D": g.q_D, "C": g.q_C, "g": g.q_g, "eta": g.q_eta}
    sig = {"D": np.asarray(p.sigma_D, float) * np.ones(n), "C": np.asarray(p.sigma_C, float) * np.ones(n),
           "g": np.asarray(p.sigma_g, float) * np.ones(n), "eta": np.asarray(p.sigma_eta, float) * np.ones(n)}
    terms = {"P/A": float(eigP.min() / lam_max_A)}
    for key in qs:
        terms[f"sigma_{key}/lambda_max(Q_{key})"] = float(sig[key].min() / qs[key].max())
    delta = min(terms.values())
    out["delta_terms"] = terms
    out["delta"] = float(delta)
    return sig, terms, delta


def _eta_components(plant: Plant, plant_params: PlantParams, g, res, X: np.ndarray, u_unsat: np.ndarray):
    """The terms of eta of (16) from the plant, L dI_a + R I_a - (Kb_hat - Kb) dtheta_m + phi + dzn(u); and dI_a."""
    n = plant_params.n
    t = res.time
    u_app = res.joint("u_applied", n)
    phi_f = make_disturbance(plant_params.disturbance, n)
    Phi = np.array([phi_f(x) for x in t])
    dia = np.array([plant.rhs(xk, ua, ph)[4 * n:] for xk, ua, ph in zip(X, u_app, Phi)])
    ia, dthm = X[:, 4 * n:5 * n], X[:, 3 * n:4 * n]
    comp = {"La*di_a": plant.La * dia, "Ra*i_a": plant.Ra * ia, "-(Kb_hat-Kb)*dtheta_m": -(g.Kb_hat - plant.Kb) * dthm,
            "phi": Phi, "dzn(u)": u_unsat - sat(u_unsat, plant.u_max)}
    return comp, dia


def _r2(F, E) -> float:
    """Share of the variance of F explained by a fit with residuals E."""
    var = np.sum((F - F.mean(axis=0)) ** 2)
    return float(1.0 - np.sum(E ** 2) / var) if var > 0 else 1.0


def _approximation(Z, D_i, C_i, g_i, comp: dict, v, dv, half, out: dict) -> tuple:
    """The approximation errors (least-squares fit on z(t)) into ``out``; the ideal weights W* (D, C, g, eta)."""
    n = g_i.shape[1]
    N = len(Z)
    eta = sum(comp.values())
    WD, eps_D = _fit_time_basis(Z, D_i.reshape(N, -1))
    WC, eps_C = _fit_time_basis(Z, C_i.reshape(N, -1))
    Wg, eps_g = _fit_time_basis(Z, g_i)
    We, eps_eta = _fit_time_basis(Z, eta)
    eps_D, eps_C = eps_D.reshape(-1, n, n), eps_C.reshape(-1, n, n)
    eps_1 = -(np.einsum("tjk,tk->tj", eps_D, dv) + np.einsum("tjk,tk->tj", eps_C, v) + eps_g)
    eps_norm = np.sqrt(np.sum(eps_1 ** 2, axis=1) + np.sum(eps_eta ** 2, axis=1))
    out["approximation"] = {
        "method": "least-squares fit of the true functions along the run on the controller's basis z(t)",
        "sup_eps_1": float(np.max(np.linalg.norm(eps_1, axis=1))),
        "sup_eps_eta": float(np.max(np.linalg.norm(eps_eta, axis=1))),
        "sup_eps": float(eps_norm.max()),
        "sup_eps_second_half": float(eps_norm[half].max()),
        "rms_eps": float(np.sqrt(np.mean(eps_norm ** 2))),
        "eta_fit_r2": _r2(eta, eps_eta),
        "g_i_fit_r2": _r2(g_i, eps_g),
        "eta_components_max_abs_V": {k_: float(np.max(np.abs(v_))) for k_, v_ in comp.items()},
        "max_abs_eta_V": float(np.max(np.abs(eta))),
    }
    return WD, WC, Wg, We


def _bound_38(out: dict, W: tuple, sig: dict, n: int, delta: float, terms: dict, lam_min_A: float,
              eigP: np.ndarray, res, thm: np.ndarray, S: np.ndarray, half) -> str:
    """The ultimate bound (38) against the run's second half into ``out``; why there is none ("" if there is)."""
    WD, WC, Wg, We = W

    def rows(Wf, per_row):  # row norms of the ideal weights per joint j: Wf (beta, n*per_row) -> (n,) sums of squares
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
    return why


def _violations(plant: Plant, out: dict, delta: float, why: str, dia: np.ndarray, u_unsat: np.ndarray,
                n: int) -> list[dict]:
    """Which assumptions of the paper the run violates, each with the numbers that show it."""
    rK = plant.r * plant.K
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
    return violations
