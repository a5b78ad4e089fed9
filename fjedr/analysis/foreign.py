"""Plant FMUs fjedr did not generate: linearised analysis and campaigns through a port map.

A foreign plant FMU is a black box with its own state: fjedr cannot set it to a chosen
state vector.  What it can do is what a test engineer does on a rig: apply a small pulse
of voltage on top of the run's command at sample k and record how the mapped outputs
(theta, theta_m, and dtheta if the controller takes it) deviate afterwards.  Central
differences of two such runs (+-delta) give the Markov parameters of the sampled plant
linearised along the run::

    h_j = d y_{k+j} / d u_k,   j = 1 .. 2m+1     (y: the controller's inputs, u: volts)

and the Eigensystem Realisation Algorithm (ERA: SVD of the block Hankel matrix of the
h_j) turns them into a state-space model (Phi, Gamma, C) of the order the data supports.
That model is closed with the discrete controller's step map linearised by
:func:`fjedr.analysis.discrete_controller_jacobian` -- the same closed-loop matrix and
loop margins as the sampled check of :func:`fjedr.analysis.analyze`.

How the run is restarted at sample k:

* ``state``: the FMU can get and set its state (``canGetAndSetFMUstate``): the state is
  saved at k during the nominal run and restored for each pulse (cheap);
* ``re-simulation``: it cannot: the FMU is instantiated again and re-run from t = 0 with
  the recorded commands up to k (cost ~ k steps per pulse; fewer points by default).

The identified model is that of the plant *along* the run over the pulse window (2m+2
samples), not at a frozen point: where the linearisation changes along that window the
result differs from :func:`fjedr.analysis.analyze` (which linearises the known equations at
the sample's state) by that change.  :class:`InProcessPlant` runs the same procedure on
fjedr's own plant model, so the two can be compared method for method.  The adapters
(:class:`FmuPlant`, :class:`InProcessPlant`, :func:`run_loop`, :class:`ForeignPlant`) are in
:mod:`fjedr.fmi.foreign` and re-exported here.
"""
from __future__ import annotations

import math
import time as _time
from typing import Callable

import numpy as np

from ..build.fmu_build import controller_defaults
from ..core.controller import FatController
from ..core.fat_params import load_controller
from ..fmi.foreign import FmuPlant, ForeignPlant, InProcessPlant, perturbed_maps, run_loop, tune_cases
from ..sim.loop import sample_count
from .linearize import Recorder
from .margins import loop_margins
from .stepmap import discrete_controller_jacobian

__all__ = ["FmuPlant", "InProcessPlant", "run_loop", "ForeignPlant", "tune_cases", "linear_check_foreign",
           "markov_parameters", "era", "analyze_foreign", "default_controller",
           "perturbed_maps"]

PULSE = 1e-3
"""Voltage pulse delta (V) of the central differences (times max(1, |u_k|/u_max))."""

ERA_ROWS = 6
"""Block rows (= columns) m of the ERA Hankel matrix: 2m + 1 Markov parameters per point."""

ERA_RTOL = 1e-6
"""Hankel singular values below ERA_RTOL times the largest are noise and truncated."""


# --------------------------------------------------------------------------- identification
def _outputs(y: dict, measured: bool) -> np.ndarray:
    return np.concatenate([y["theta"], y["theta_m"]] + ([y["dtheta"]] if measured else []))


def markov_parameters(plant, k: int, U: np.ndarray, ts: float, count: int, measured: bool, token=None,
                      delta: float = PULSE) -> np.ndarray:
    """h_1 .. h_count (count, ny, n): deviations of the outputs after a voltage pulse at sample k.

    ``U`` (samples, n): the run's voltages; sample k + j is held over [t_k+j, t_k+j+1].
    The plant is brought to sample k by ``restore(token)`` or, without a token, by
    ``restart()`` and re-simulation with U[0:k].
    """
    n = U.shape[1]
    cols = []
    for j in range(n):
        runs = []
        for sgn in (1.0, -1.0):
            if token is not None:
                plant.restore(token)
            else:
                plant.restart()
                for i in range(k):
                    plant.step(i * ts, ts, U[i])
            ys = []
            for i in range(count):
                u = U[k + i].copy()
                if i == 0:
                    u[j] += sgn * delta
                plant.step((k + i) * ts, ts, u)
                ys.append(_outputs(plant.read(), measured))
            runs.append(np.array(ys))
        cols.append((runs[0] - runs[1]) / (2 * delta))
    return np.stack(cols, axis=2)


def era(h: np.ndarray, rows: int = ERA_ROWS, rtol: float = ERA_RTOL, order: int | None = None):
    """Eigensystem Realisation Algorithm: (Phi, Gamma, C, singular values) from Markov parameters h_1..h_{2m+1}.

    ``h`` has shape (>= 2 rows + 1, ny, n).  The block Hankel matrix H0[i, j] = h_{i+j+1}
    and its shift H1[i, j] = h_{i+j+2} (i, j < rows) give, with H0 ~ U_r S_r V_r^T truncated
    to the singular values above ``rtol`` times the largest (or to ``order``)::

        Phi = S^-1/2 U_r^T H1 V_r S^-1/2,   Gamma = S^1/2 V_r^T [:, :n],   C = U_r S^1/2 [:ny, :]
    """
    ny, n = h.shape[1], h.shape[2]
    H0 = np.block([[h[i + j] for j in range(rows)] for i in range(rows)])
    H1 = np.block([[h[i + j + 1] for j in range(rows)] for i in range(rows)])
    U, s, Vt = np.linalg.svd(H0)
    r = order or max(1, int(np.sum(s > rtol * s[0])))
    Ur, Vr, sr = U[:, :r], Vt[:r].T, np.sqrt(s[:r])
    Phi = (Ur.T @ H1 @ Vr) / np.outer(sr, sr)
    Gamma = (sr[:, None] * Vr.T)[:, :n]
    C = (Ur * sr)[:ny, :]
    return Phi, Gamma, C, s


def _loop(Phi, Gamma, C, jac, ts):
    """Closed-loop matrix, its spectral radius and the sampled loop margins (broken at the plant input)."""
    Fc, Fy, Hc, Hy = jac["F_c"], jac["F_y"], jac["H_c"], jac["H_y"]
    n = Gamma.shape[1]
    M = np.block([[Phi + Gamma @ Hy @ C, Gamma @ Hc], [Fy @ C, Fc]])
    A = np.block([[Phi, np.zeros((Phi.shape[0], Fc.shape[0]))], [Fy @ C, Fc]])
    B = np.vstack([Gamma, np.zeros((Fc.shape[0], n))])
    Cl = -np.hstack([Hy @ C, Hc])
    m = loop_margins(A, B, Cl, np.zeros((n, n)), dt=ts)
    if not m["closed_loop_stable"]:
        m.update(gm=math.nan, gm_db=math.nan, pm=math.nan, Ms=math.nan, dm=0.0)
    eig = np.linalg.eigvals(M)
    return float(np.max(np.abs(eig))), m


def linear_check_foreign(plant: ForeignPlant, ctrl, ts: float = 0.01, stop_time: float = 20.0,
                         points: int = 20) -> dict:
    """:func:`analyze_foreign` of ``ctrl`` on the nominal FMU: the worst numbers, as ``fjedr tune`` writes them."""
    with FmuPlant(plant.fmu, plant.port_map) as fp:
        a = analyze_foreign(fp, ctrl, stop_time, ts, points)
    w = a["worst"]
    worst_t = max((p for p in a["points"] if not p["saturated"]), key=lambda p: p["spectral_radius"],
                  default={"t": math.nan})["t"]
    return {"frozen": {  # weights frozen, as fjedr.analysis.analyze's "frozen" entry; no "adaptive" entry
        "spectral_radius": float(w["spectral_radius"]), "t_max_spectral_radius": float(worst_t),
        "gm_db_sampled": float(w["gm_db"]), "pm_sampled": float(w["pm"]), "dm_sampled": float(w["dm"]),
        "verdict": a["verdict"], "plant_linearisation": a["plant_linearisation"]}}


# --------------------------------------------------------------------------- the analysis
def default_controller(n: int, ts: float, spec: str | None = None):
    """The FAT controller the controller FMU for n joints runs by default, or one from a controller TOML file."""

    params, source = controller_defaults(n)
    if spec:
        params = load_controller(spec, n, r=params.r, u_max=params.u_max, file=spec)
        source = str(spec)
    return FatController(params, n, ts), source


def analyze_foreign(plant, ctrl=None, stop_time: float = 20.0, ts: float = 0.01, points: int | None = None,
                    progress: Callable[[str], None] | None = None) -> dict:
    """Sampled-data linear analysis of the loop of ``ctrl`` with a black-box ``plant`` (see the module docstring).

    Parameters
    ----------
    plant : FmuPlant or InProcessPlant
    ctrl : FAT controller (default: the controller FMU's defaults for plant.n joints)
    stop_time, ts : float, s
    points : int or sequence of sample indices, optional
        Analysis points spread over the run (default 20 with the FMU state, 5 with
        re-simulation), or the samples k themselves; points whose command (+- the
        pulse) reaches u_max are marked saturated and not linearised.

    Returns
    -------
    dict of plain data: ``plant_linearisation`` (method, in words), ``points`` (t, k,
    spectral_radius, gm_db, pm, dm, Ms, order, saturated), ``worst``, ``verdict``,
    ``run`` (tracking summary of the analysed run), ``timing_s``.
    """
    say = progress or (lambda msg: None)
    t0 = _time.perf_counter()
    n = plant.n
    if ctrl is None:
        ctrl, _ = default_controller(n, ts)
    ctrl.reset()
    method = "state" if plant.can_get_state else "re-simulation"
    steps = sample_count(stop_time, ts, "black-box analysis")
    count = 2 * ERA_ROWS + 1
    idx = _analysis_samples(points, method, steps, stop_time, count)
    rec = Recorder(ctrl, idx)
    tokens = {}
    say(f"nominal run of {plant.label} for {stop_time:g} s")
    res = run_loop(plant, rec, stop_time, ts, on_sample=lambda k: tokens.__setitem__(k, plant.snapshot())
                   if k in rec.indices and method == "state" else None)
    U, Uu = res.joint("u", n), res.joint("u_unsat", n)
    u_max = np.asarray(ctrl.params.u_max, float)
    saved = ctrl.get_state()
    say(f"linearising at {idx.size} points by {method}")
    rows = [_foreign_point(plant, ctrl, rec.records[int(k)], int(k), U, Uu, u_max, ts, count, tokens.get(int(k)))
            for k in idx]
    ctrl.set_state(saved)
    for tok in tokens.values():
        plant.release(tok)
    lin = [p for p in rows if not p["saturated"]]
    worst = _foreign_worst(lin)
    how = ("through the FMU's own state (fmi2GetFMUstate at each point, fmi2SetFMUstate before each pulse)"
           if method == "state" else
           "by re-simulation from the start (the FMU cannot get/set its state): re-run with the recorded commands "
           "up to each point before each pulse")
    return {
        "plant": plant.label,
        "n": n,
        "ts": ts,
        "stop_time": stop_time,
        "plant_linearisation": f"{how}; central differences of a {PULSE:g} V pulse, outputs over {count} samples, "
                               f"ERA ({ERA_ROWS} block rows, singular values above {ERA_RTOL:g} of the largest)",
        "method": method,
        "points": rows,
        "worst": worst,
        "verdict": _foreign_verdict(lin, worst),
        "saturation": {"points_saturated": int(sum(p["saturated"] for p in rows)),
                       "fraction": float(np.mean(np.any(np.abs(Uu) > u_max * (1 + 1e-12), axis=1)))},
        "run": {k_: res.summary[k_] for k_ in ("finite", "rms_error", "max_abs_error", "max_abs_u",
                                                "saturation_fraction", "samples")},
        "timing_s": _time.perf_counter() - t0,
    }


def _analysis_samples(points, method: str, steps: int, stop_time: float, count: int) -> np.ndarray:
    """The samples k analysed: ``points`` spread over the run or given, each with its pulse window after it."""
    last = steps - count
    if last < 1:
        raise ValueError(f"stop_time = {stop_time} s is too short for the pulse window of {count} samples")
    if points is None or np.isscalar(points):
        points = points or (20 if method == "state" else 5)
        return np.unique(np.round(np.linspace(1, last, points)).astype(int))
    idx = np.unique(np.asarray(points, int))
    if idx.size == 0 or idx[0] < 0 or idx[-1] > last:
        raise ValueError(f"analysis samples {idx.tolist()}: must lie in 0..{last} (the pulse window needs "
                         f"{count} samples after each)")
    return idx


def _foreign_point(plant, ctrl, r_: dict, k: int, U: np.ndarray, Uu: np.ndarray, u_max: np.ndarray, ts: float,
                   count: int, token) -> dict:
    """One analysis point: saturated (not linearised), or the sampled loop of the plant's ERA model."""
    saturated = bool(np.any(np.abs(Uu[k]) > u_max * (1 + 1e-12)) or np.any(np.abs(U[k]) + 2 * PULSE >= u_max))
    pt = {"t": float(k * ts), "k": int(k), "saturated": saturated}
    if not saturated:
        h = markov_parameters(plant, k, U, ts, count, ctrl.params.velocity == "measured", token)
        Phi, Gam, C, sv = era(h)
        jac = discrete_controller_jacobian(ctrl, r_["state"], float(r_["t"]), r_["theta"], r_["theta_m"],
                                           r_.get("dtheta"))
        rho, m = _loop(Phi, Gam, C, jac, ts)
        pt.update(spectral_radius=rho, gm_db=m["gm_db"], pm=m["pm"], dm=m["dm"], Ms=m["Ms"],
                  loop_stable=bool(m["closed_loop_stable"]), order=int(Phi.shape[0]),
                  hankel_sv=[float(x) for x in sv[:8]])
    return pt


def _foreign_worst(lin: list[dict]) -> dict:
    """The worst spectral radius and margins over the linearised points (NaN without any)."""
    rho = [p["spectral_radius"] for p in lin]
    return {"spectral_radius": max(rho) if rho else math.nan,
            "gm_db": min((p["gm_db"] for p in lin if np.isfinite(p["gm_db"])), default=math.nan, key=abs),
            "pm": min((p["pm"] for p in lin if np.isfinite(p["pm"])), default=math.nan),
            "dm": min((p["dm"] for p in lin), default=math.nan),
            "Ms": max((p["Ms"] for p in lin if np.isfinite(p["Ms"])), default=math.nan)}


def _foreign_verdict(lin: list[dict], worst: dict) -> str:
    """The verdict of the sampled loop over the linearised points."""
    if not lin:
        return "no unsaturated point to linearise: no verdict"
    if worst["spectral_radius"] < 1.0:
        return (f"sampled loop stable at all {len(lin)} unsaturated points (max spectral radius "
                f"{worst['spectral_radius']:.4f} < 1)")
    return f"sampled loop UNSTABLE at some points (max spectral radius {worst['spectral_radius']:.4f} >= 1)"
