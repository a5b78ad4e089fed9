"""``analyze``: run the loop in-process, linearise it at points along the run, gather checks and verdict."""
from __future__ import annotations

import dataclasses
import math
import time as _time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..core.atomic import strict_json
from ..core.params import ParamError, PlantParams, load_plant
from ..core.plant import make_disturbance
from .conditions import paper_conditions
from .fmu_check import fmu_check_along_run
from .linearize import Recorder, segments_of, linearize_point
from .models import Models, controller_kind, closed_loop, controller_nlsys, plant_nlsys
from .sampled import ltv_growth
from .verdict import (TRACK_MAX, TRACK_RMS, closest_to_zero, ltv_verdict, run_tracks, stayed_stable,
                      loop_verdict, verdict_reasons)
from ..core.presets import make_controller
from ..sim.loop import sample_count, simulate


def _controller_from(spec_or_obj, plant_params: PlantParams, ts: float):
    if isinstance(spec_or_obj, (str, Path)):
        ctrl, label, kind = make_controller(str(spec_or_obj), plant_params, ts)
        if kind == "lqg":
            raise ParamError("controller", "controller", str(spec_or_obj), "the linear analysis has models of "
                             "the FAT and baseline controllers only; the LQG's own linear loop is checked by "
                             "fjedr.core.lqg.closed_loop_matrix (docs/lqg.md)")
        return ctrl, label
    ctrl = spec_or_obj
    if abs(ctrl.ts - ts) > 1e-12 * ts:
        raise ValueError(f"controller sample time {ctrl.ts} s differs from ts = {ts} s")
    return ctrl, getattr(getattr(ctrl, "params", None), "name", type(ctrl).__name__)


def analyze(plant_params, controller_spec_or_obj, stop_time: float = 20.0, ts: float = 0.01, points: int = 50,
            weights: str = "frozen", bode_points: int = 3, ltv: bool = False, return_result: bool = False,
            fmu_dir=None, fmu_points: int = 3, progress: Callable[[str], None] | None = None, delay: int = 0):
    """Linearised checks of the closed loop along a run, as plain data.

    Runs the in-process closed loop (:func:`fjedr.sim.loop.simulate`), keeping the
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
        A :func:`fjedr.core.presets.make_controller` spec ("baseline", "fat", "paper",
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
        Also return the run's :class:`fjedr.sim.loop.Result`.
    fmu_dir : path, optional
        Directory with the plant FMU ``fjedr_plant_<plant name>.fmu``: cross-check
        the plant linearisation against finite differences of the FMU
        (:func:`fmu_linearization_check`) at rest and at ``fmu_points`` analysis
        points whose command is inside +-u_max; result in ``fmu_check``.
    progress : callable, optional
        Called with a short message as the analysis proceeds (the command line
        prints them on stderr).
    delay : {0, 1}
        Samples between a command and its application, in the run and in the
        sampled loop (:func:`fjedr.analysis.sampled_loop`): 1 is the loop a Jacobi
        master or a Simulink co-simulation runs.  The continuous checks ignore it.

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
    out, res, _ = analyze_with_run(plant_params, controller_spec_or_obj, stop_time=stop_time, ts=ts, points=points,
                           weights=weights, bode_points=bode_points, ltv=ltv, fmu_dir=fmu_dir,
                           fmu_points=fmu_points, progress=progress, delay=delay)
    return (out, res) if return_result else out


@dataclasses.dataclass
class RunContext:
    """What an analysis keeps of its run to linearise again at any analysed sample (see :class:`Analysis`)."""

    plant_params: PlantParams
    ctrl: Any
    models: Models
    records: dict
    X: np.ndarray
    UA: np.ndarray
    phi: Callable
    ts: float


def analyze_with_run(plant_params, controller_spec_or_obj, stop_time: float = 20.0, ts: float = 0.01, points: int = 50,
            weights: str = "frozen", bode_points: int = 3, ltv: bool = False,
            fmu_dir=None, fmu_points: int = 3, progress: Callable[[str], None] | None = None, delay: int = 0):
    """:func:`analyze`, also returning the run and its :class:`RunContext`."""

    say = progress or (lambda msg: None)
    t_start = _time.perf_counter()
    if isinstance(plant_params, (str, Path)):
        plant_params = load_plant(plant_params)
    ctrl, label = _controller_from(controller_spec_or_obj, plant_params, ts)
    ctrl.reset()
    kind = controller_kind(ctrl)
    n = plant_params.n
    steps = sample_count(stop_time, ts, "analyze")
    idx = np.unique(np.round(np.linspace(1, steps, points)).astype(int))
    rec = Recorder(ctrl, range(1, steps + 1) if ltv else idx)
    measured = kind == "fat" and ctrl.params.velocity == "measured"
    say(f"running {label} on {plant_params.name} for {stop_time:g} s at Ts = {ts * 1e3:g} ms")
    if delay not in (0, 1):
        raise ValueError(f"delay = {delay!r}: must be 0 or 1 sample")
    res = simulate(plant_params, rec, stop_time=stop_time, ts=ts, velocity_measured=measured, delay=delay)
    t_run = _time.perf_counter() - t_start
    say(f"run done in {t_run:.1f} s; linearising at {idx.size} points")

    models = _models(plant_params, ctrl, kind, weights)
    phi_f = make_disturbance(plant_params.disturbance, n)
    X = np.column_stack([res.joint(b, n) for b in ("theta", "dtheta", "theta_m", "dtheta_m", "i_a")])
    UA = res.joint("u_applied", n)
    U_unsat = res.joint("u_unsat", n) if "u_unsat[1]" in res.columns else res.joint("u", n)
    u_max = np.asarray(plant_params.joint.u_max, float)
    over = np.any(np.abs(U_unsat) > u_max * (1 + 1e-12), axis=1)
    saved = ctrl.get_state()
    rows, bode, loops = _linearize_along(models, ctrl, rec, idx, X, UA, phi_f, over, ts, bode_points, delay, say)
    ltv_weights = weights if kind == "fat" else "frozen"
    ltv_out = _ltv(models, ctrl, rec, steps, X, UA, ts, idx, ltv_weights, say) if ltv else None
    ctrl.set_state(saved)

    rho = np.array([p["spectral_radius"] for p in rows])
    mre = np.array([p["max_real_eig"] for p in rows])
    tt = np.array([p["t"] for p in rows])
    sat_pts = np.array([p["saturated"] for p in rows])
    verdict, verdict_class, growth = loop_verdict(tt, rho, sat_pts, ts, sampled=True, delay=delay)
    verdict_ct, verdict_ct_class, _ = loop_verdict(tt, mre, sat_pts, ts, sampled=False)
    out = {
        "plant": plant_params.name,
        "n": n,
        "controller": label,
        "controller_kind": kind,
        "ts": ts,
        "stop_time": stop_time,
        "delay": delay,
        "model": _model_notes(models.ctrl_sys, kind, weights, ts, delay),
        "points": rows,
        "saturation": {"fraction": float(np.mean(over)), "segments": segments_of(res.time, over),
                       "points_saturated": int(sat_pts.sum())},
        "worst": _worst_of(rows, rho, mre, tt, sat_pts),
        "bode": bode,
        "verdict": verdict,
        "verdict_class": verdict_class,
        "frozen_time_growth": growth,
        "verdict_continuous": verdict_ct,
        "verdict_continuous_class": verdict_ct_class,
        "ltv": ltv_out,
        "verdict_ltv": (None if ltv_out is None else ltv_verdict(ltv_out)),
        "run": _run_check(res.summary, verdict_class != "unstable"),
    }
    out["worst"]["delay_margin_vs_zoh"] = (None if not np.isfinite(out["worst"]["dm"])
                                           else out["worst"]["dm"] / (ts / 2))
    # state-space (A, B, C, D) of L = -K P at the point of the largest spectral radius (Nyquist, |S|, |T|)
    out["worst_loop"] = {"t": float(tt[int(np.argmax(rho))]), "ts": ts, **loops[int(np.argmax(rho))]}
    out["fmu_check"] = None
    if fmu_dir is not None:
        out["fmu_check"] = fmu_check_along_run(plant_params, fmu_dir, rows, X, UA, ts, u_max, fmu_points, say)
    out.update(_paper_conditions_entry(plant_params, ctrl, kind, res, ts))
    out["verdict_reasons"] = verdict_reasons(out, ctrl, kind, ts)
    out["timing_s"] = {"run": t_run, "total": _time.perf_counter() - t_start, "points": len(rows)}
    return out, res, RunContext(plant_params, ctrl, models, rec.records, X, UA, phi_f, ts)


def _models(plant_params: PlantParams, ctrl, kind: str, weights: str) -> Models:
    """The nonlinear plant, controller and closed-loop models the points are linearised on."""
    plant_sys = plant_nlsys(plant_params)
    ctrl_sys = controller_nlsys(ctrl, weights=weights if kind == "fat" else "frozen")
    loop_sys = closed_loop(plant_sys, ctrl_sys)
    return Models(plant_sys, ctrl_sys, loop_sys, weights)


def _ltv(models: Models, ctrl, rec: Recorder, steps: int, X: np.ndarray, UA: np.ndarray, ts: float,
         idx: np.ndarray, weights: str, say: Callable[[str], None]) -> dict:
    """The LTV growth of the sampled loop linearised at every sample (the ``ltv`` entry), with its time."""
    say(f"LTV growth: linearising the sampled loop at all {steps} samples")
    t_ltv = _time.perf_counter()
    ltv_out = ltv_growth(models, ctrl, {k_: v_ for k_, v_ in rec.records.items() if k_ < steps}, X, UA, ts,
                         idx, weights=weights)
    ltv_out["time_s"] = _time.perf_counter() - t_ltv
    return ltv_out


def _paper_conditions_entry(plant_params: PlantParams, ctrl, kind: str, res, ts: float) -> dict:
    """:func:`paper_conditions` for a FAT controller; for another, None and why."""
    if kind == "fat":
        return {"paper_conditions": paper_conditions(plant_params, ctrl, res, ts)}
    return {"paper_conditions": None,
            "paper_conditions_note": "the paper's conditions (27)-(38) concern the FAT controller only"}


def _linearize_along(models: Models, ctrl, rec: Recorder, idx: np.ndarray, X: np.ndarray, UA: np.ndarray,
                     phi_f: Callable, over: np.ndarray, ts: float, bode_points: int, delay: int,
                     say: Callable[[str], None]) -> tuple[list, list, list]:
    """:func:`linearize_point` at the samples ``idx`` of the run: the points, the Bode data, the loops L = -K P."""
    bode_at = set(idx[np.unique(np.round(np.linspace(0, idx.size - 1, bode_points)).astype(int))].tolist()) \
        if bode_points else set()
    bode_omega = np.logspace(-1, math.log10(max(10 * math.pi / ts, 1e3)), 400)
    rows, bode, loops = [], [], []
    t_lin = _time.perf_counter()
    for i_pt, k in enumerate(idx):
        if i_pt and (i_pt % 10 == 0):
            el = _time.perf_counter() - t_lin
            say(f"  point {i_pt}/{idx.size} (t = {k * ts:.3g} s), {el:.1f} s elapsed, "
                f"~{el / i_pt * (idx.size - i_pt):.0f} s left")
        r_ = rec.records[int(k)]
        pt = linearize_point(models, ctrl, r_, X[k], UA[k], phi_f(r_["t"]), ts,
                             bode_omega=bode_omega if int(k) in bode_at else None, delay=delay)
        pt["saturated"] = bool(over[k])
        loops.append(pt.pop("_loop"))
        if "_bode" in pt:
            b = pt.pop("_bode")
            b["saturated"] = pt["saturated"]
            bode.append(b)
        rows.append(pt)
    say(f"linearised {idx.size} points in {_time.perf_counter() - t_lin:.1f} s")
    return rows, bode, loops


def _model_notes(ctrl_sys, kind: str, weights: str, ts: float, delay: int) -> dict:
    """The modelling choices of the analysis, as its ``model`` entry."""
    return {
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
        "loop_delay_samples": delay,
        "loop_delay_note": ("the sampled loop holds the command one more sample (a state w_k = u_{k-1}); "
                            "the continuous checks do not model it") if delay else "none",
    }


def _worst_of(rows: list, rho: np.ndarray, mre: np.ndarray, tt: np.ndarray, sat_pts: np.ndarray) -> dict:
    """The worst eigenvalue, spectral radius and margins over the points (the ``worst`` entry)."""

    def worst(key, fn):
        # no finite value: infinite margins if the loop was stable somewhere, else none at all (NaN)
        vals = [p[key] for p in rows if np.isfinite(p[key])]
        stable_flag = "loop_stable_sampled" if key.endswith("_sampled") else "loop_stable"
        return fn(vals) if vals else (math.inf if any(p[stable_flag] for p in rows) else math.nan)

    return {
        "max_real_eig": float(mre.max()),
        "spectral_radius": float(rho.max()),
        "t_max_spectral_radius": float(tt[int(np.argmax(rho))]),
        "gm_db": worst("gm_db", closest_to_zero), "pm": worst("pm", min), "dm": worst("dm", min),
        "Ms": worst("Ms", max),
        "gm_db_sampled": math.nan if not any(p["loop_stable_sampled"] for p in rows) else
        closest_to_zero([20 * math.log10(p["gm_sampled"]) for p in rows
                         if np.isfinite(p["gm_sampled"]) and p["gm_sampled"] > 0]),
        "pm_sampled": worst("pm_sampled", min), "dm_sampled": worst("dm_sampled", min),
        "Ms_sampled": worst("Ms_sampled", max),
        "unsaturated_spectral_radius": float(rho[~sat_pts].max()) if (~sat_pts).any() else None,
    }


def _run_check(summary: dict, verdict_stable: bool) -> dict:
    """The run's own outcome next to the verdict (the ``run`` entry)."""
    run_stable = stayed_stable(summary)
    return {**{k_: summary[k_] for k_ in ("finite", "rms_error", "max_abs_error", "max_abs_u",
                                          "saturation_fraction")},
            "stable": run_stable,
            "agrees_with_verdict": bool(run_stable == verdict_stable),
            "stable_rule": "finite and max |e| over the second half < 0.25 rad",
            "tracks": run_tracks(summary),
            "tracking_rule": f"rms|e| <= {TRACK_RMS:g} rad and max|e| <= {TRACK_MAX:g} rad over the second half"}


def to_jsonable(obj):
    """Plain JSON data: numpy to lists/floats; non-finite floats to None (strict JSON)."""
    return strict_json(obj)[0]
