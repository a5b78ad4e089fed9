"""Linearisation along a run: recording the controller at chosen samples, and every linear check at one of them."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

from .margins import frequency_response, loop_margins
from .models import Models, basis_at, controller_kind, controller_op
from .sampled import sampled_loop
from .stepmap import reduce_weight_modes


def _ss_parts(sys):
    return (np.asarray(sys.A, float), np.asarray(sys.B, float), np.asarray(sys.C, float), np.asarray(sys.D, float))


def linearize_point(models: Models, ctrl, rec: dict, x: np.ndarray, u_applied, phi, ts: float,
                    bode_omega=None, delay: int = 0) -> dict:
    """All linear checks at one sample of a run.

    Parameters
    ----------
    models : the plant, controller and closed-loop nlsys (see :func:`analyze`)
    ctrl : the discrete controller (its state is set and restored)
    rec : the recorded sample: ``t``, ``k``, ``state`` (before the step),
        ``diag`` (after it), ``theta``, ``theta_m``, ``dtheta`` (controller inputs)
    x : (5n,) plant state at the sample; u_applied, phi : (n,) V held over the interval
    delay : samples of command delay in the sampled loop (0 or 1; see :func:`sampled_loop`):
        the sampled plant then carries the held command as a state, in M and in L

    Returns
    -------
    dict of numbers (see :func:`analyze`), plus ``_bode`` data if ``bode_omega`` is given.
    """
    n = ctrl.n
    t = float(rec["t"])
    kind = controller_kind(ctrl)
    weights = models.weights if kind == "fat" else "frozen"
    # ---- continuous: plant and controller linearised separately, then the loop
    lp = _linear_parts(models, ctrl, rec, x, u_applied, phi, t, kind, weights)
    # closed loop (plant input = controller output): the full linearised interconnection
    Acl = np.block([[lp.Ap + lp.Bp @ lp.Dk @ lp.Cy, lp.Bp @ lp.Ck], [lp.Bk @ lp.Cy, lp.Ak]])
    eig_ct = np.linalg.eigvals(Acl)
    eig_ic = _interconnect_eigs(models, lp, x, phi, t, n)
    # loop broken at the plant voltage input: L = -K P
    L = _broken_loop(lp, n)
    m_ct = loop_margins(*L)
    # ---- sampled: ZOH plant with the discrete step map
    sd = sampled_loop(ctrl, rec, lp.Ap, lp.Bp, lp.Cy, ts, weights, lp.z, delay=delay)
    Ld = _sampled_broken_loop(sd, lp.Cy, n, delay, L[3])
    eig_dt = np.linalg.eigvals(sd["M"])
    m_dt = loop_margins(*Ld, dt=ts)
    for m in (m_ct, m_dt):
        if not m["closed_loop_stable"]:  # margins of an unstable loop are not margins
            m.update(gm=math.nan, gm_db=math.nan, pm=math.nan, Ms=math.nan, dm=0.0)
    out = _point_entries(t, rec, eig_ct, eig_ic, eig_dt, m_ct, m_dt, sd, lp.removed_ct)
    out["_loop"] = {"continuous": [m.tolist() for m in L], "sampled": [m.tolist() for m in Ld]}
    if bode_omega is not None:
        out["_bode"] = _bode_data(L, Ld, bode_omega, ts, t, n)
    return out


@dataclasses.dataclass
class _LinearParts:
    """The plant and the controller linearised at one sample (continuous time)."""

    Ap: np.ndarray
    Bp: np.ndarray  # voltage inputs only
    Cy: np.ndarray  # the rows of the controller's inputs: theta, theta_m (, dtheta)
    Ak: np.ndarray
    Bk: np.ndarray
    Ck: np.ndarray
    Dk: np.ndarray
    xc: np.ndarray  # the controller model's state
    params: dict  # the controller model's parameters at the sample
    z: np.ndarray | None  # the basis z(t) (adaptive weights only)
    w_slice: slice | None  # the weight states in the controller model (adaptive weights only)
    removed_ct: np.ndarray  # eigenvalues of the weight modes removed (adaptive weights only)


def _linear_parts(models: Models, ctrl, rec: dict, x: np.ndarray, u_applied, phi, t: float, kind: str,
                  weights: str) -> _LinearParts:
    """Plant (at the run's state and held voltage) and controller model (at the matching state), linearised."""
    import control as ct

    n = ctrl.n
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
        z = basis_at(ctrl, t)
        nf = models.ctrl_sys.fjedr_info["n_filter"]
        w_slice = slice(nf, Ak.shape[0])
        Ak, Bk, Ck, _, removed_ct = reduce_weight_modes(Ak, Bk, Ck, w_slice, z)
    Cy = Cp[: Bk.shape[1]]                            # theta, theta_m (, dtheta) rows
    return _LinearParts(Ap, Bp, Cy, Ak, Bk, Ck, Dk, xc, params, z, w_slice, removed_ct)


def _interconnect_eigs(models: Models, lp: _LinearParts, x: np.ndarray, phi, t: float, n: int) -> np.ndarray:
    """The closed-loop eigenvalues from control.interconnect's own linearisation (a cross-check)."""
    import control as ct

    xl = np.concatenate((x, lp.xc))
    u_loop = np.concatenate((phi, np.zeros(models.loop_sys.ninputs - n)))    # phi, then d_u (and r) at 0
    Lsys = ct.linearize(models.loop_sys, xl, u_loop, t=t, params=lp.params)
    A_ic = np.asarray(Lsys.A, float)
    if lp.w_slice is not None:
        A_ic, _, _, _, _ = reduce_weight_modes(A_ic, None, None, slice(5 * n + lp.w_slice.start, A_ic.shape[0]), lp.z)
    return np.linalg.eigvals(A_ic)


def _broken_loop(lp: _LinearParts, n: int) -> tuple:
    """(A, B, C, D) of the continuous loop broken at the plant voltage input, L = -K P."""
    A_L = np.block([[lp.Ap, np.zeros((lp.Ap.shape[0], lp.Ak.shape[0]))], [lp.Bk @ lp.Cy, lp.Ak]])
    B_L = np.vstack([lp.Bp, np.zeros((lp.Ak.shape[0], n))])
    C_L = -np.hstack([lp.Dk @ lp.Cy, lp.Ck])
    D_L = np.zeros((n, n))
    return A_L, B_L, C_L, D_L


def _sampled_broken_loop(sd: dict, Cy: np.ndarray, n: int, delay: int, D_L: np.ndarray) -> tuple:
    """(A, B, C, D) of the sampled loop broken at the plant voltage input (ZOH plant, discrete step map)."""
    Phi, Gam, Fc, Fy, Hc, Hy = (sd[k_] for k_ in ("Phi", "Gamma", "F_c", "F_y", "H_c", "H_y"))
    Cyd = Cy
    if delay:  # the held command w = u_{k-1} as a plant state: x+ = Phi x + Gamma w, w+ = u
        nx = Phi.shape[0]
        Phi = np.block([[Phi, Gam], [np.zeros((n, nx)), np.zeros((n, n))]])
        Gam = np.vstack([np.zeros((nx, n)), np.eye(n)])
        Cyd = np.hstack([Cy, np.zeros((Cy.shape[0], n))])
    A_Ld = np.block([[Phi, np.zeros((Phi.shape[0], Fc.shape[0]))], [Fy @ Cyd, Fc]])
    B_Ld = np.vstack([Gam, np.zeros((Fc.shape[0], n))])
    C_Ld = -np.hstack([Hy @ Cyd, Hc])
    return A_Ld, B_Ld, C_Ld, D_L


def _point_entries(t: float, rec: dict, eig_ct: np.ndarray, eig_ic: np.ndarray, eig_dt: np.ndarray, m_ct: dict,
                   m_dt: dict, sd: dict, removed_ct: np.ndarray) -> dict:
    """The numbers of one point (see :func:`analyze`), the pole maps of the report included."""
    removed_dt = sd["removed"]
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
    return out


def _bode_data(L: tuple, Ld: tuple, bode_omega: np.ndarray, ts: float, t: float, n: int) -> dict:
    """Frequency responses of the diagonal of L = -K P, continuous and sampled (below the Nyquist frequency)."""
    Lw = frequency_response(*L, 1j * bode_omega)
    wd = bode_omega[bode_omega < math.pi / ts]
    Lwd = frequency_response(*Ld, np.exp(1j * wd * ts))
    return {"t": t, "omega": bode_omega.tolist(),
            "mag": [np.abs(Lw[:, i, i]).tolist() for i in range(n)],
            "phase_deg": [np.degrees(np.unwrap(np.angle(Lw[:, i, i]))).tolist() for i in range(n)],
            "omega_sampled": wd.tolist(),
            "mag_sampled": [np.abs(Lwd[:, i, i]).tolist() for i in range(n)],
            "phase_deg_sampled": [np.degrees(np.unwrap(np.angle(Lwd[:, i, i]))).tolist()
                                  for i in range(n)]}


class Recorder:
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
            after = self.ctrl.get_state()
            if "observer" in after:   # the eta observer's memories after the step (analysis.models.controller_op)
                rec["diag"]["_observer"] = {k_: np.array(v, float) for k_, v in after["observer"].items()}
            self.records[k] = rec
        self.k += 1
        return u

    def diagnostics(self):
        return self.ctrl.diagnostics()


def segments_of(time, mask) -> list[list[float]]:
    """[t_start, t_end] (s) of the runs of True in ``mask`` (end = start of the next sample; one sample = one row)."""
    time, mask = np.asarray(time, float), np.asarray(mask, bool)
    dt = float(time[1] - time[0]) if time.size > 1 else 0.0
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(int), [0]))))
    return [[float(time[a]), float(time[b - 1] + dt)] for a, b in zip(edges[::2], edges[1::2])]
