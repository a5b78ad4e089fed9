"""In-process closed loop (no FMI): the oracle the FMUs must match.

Sample-and-hold timing, the same as a fixed-step co-simulation master whose plant
outputs at t_k feed the controller at t_k:

    for k = 0 .. N:   t_k = k * ts                      (from the step count)
        y_k  = measure(x_k)                              (sensor model, sample k)
        u_k  = controller.step(t_k, y_k)                 (command, clipped to +-u_max)
        x_k+1 = integrate x over [t_k, t_k+1] with sat(u_k) and phi(t_k) held

Row k of the result holds x_k, u_k and the controller's diagnostics at t_k; the
last row's command is computed but not applied.

``delay=1`` holds u_{k-1} over [t_k, t_k+1] instead (u_{-1} = 0): the one-sample
delay of a Jacobi co-simulation master, where every FMU steps with the outputs of
the previous macro step, and of a real controller that writes its output one
sample after reading its inputs.  Column ``u_applied`` is always the voltage that
actually reached the motor over [t_k, t_k+1].
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.atomic import atomic_group, atomic_open, strict_json, write_json
from ..core.integrate import Integrator
from ..core.limits import MAX_SAMPLES, check_at_most
from ..core.params import ParamError, PlantParams, joint_vector
from ..core.plant import STATE_NAMES, Plant, make_disturbance, measure, sat, unpack
from ..core.result_schema import DIAGNOSTIC_RENAMES, ordered, units_of

__all__ = ["Result", "simulate", "assemble_result", "sample_count", "summarize", "summary_of", "write_result", "column_names",
           "add_tracking_lyapunov", "controller_rows", "check_controller_inputs",
           "check_params_inputs"]


@dataclass
class Result:
    """A run: ``time`` plus named columns (FMU variable names), and its summary."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    summary: dict = field(default_factory=dict)

    def joint(self, name: str, n: int) -> np.ndarray:
        """Columns ``name[1..n]`` stacked as an array of shape (samples, n)."""
        return np.column_stack([self.columns[f"{name}[{i + 1}]"] for i in range(n)])


def column_names(name: str, value) -> list[str]:
    """FMI structured names of a diagnostic: ``e[1]``, ``D_hat[1,2]``, or ``norm_W_D``."""
    a = np.asarray(value)
    if a.ndim == 0:
        return [name]
    if a.ndim == 1:
        return [f"{name}[{i + 1}]" for i in range(a.size)]
    return [f"{name}[{i + 1},{j + 1}]" for i in range(a.shape[0]) for j in range(a.shape[1])]


def check_controller_inputs(controller, velocity_measured: bool) -> None:
    """Refuse, before the run, a controller that needs an input this loop does not provide."""
    check_params_inputs(getattr(controller, "params", None), velocity_measured)


def check_params_inputs(params, velocity_measured: bool) -> None:
    """:func:`check_controller_inputs` of a controller's parameters (None: nothing to check)."""
    if getattr(params, "velocity", None) == "measured" and not velocity_measured:
        raise ParamError("controller", "velocity", "measured", "needs a measured link velocity, which this run does "
                         'not provide (use velocity = "estimated", or simulate(velocity_measured=True))')
    if getattr(getattr(params, "reference", None), "kind", None) == "external":
        raise ParamError("controller", "reference.kind", "external", "needs theta_d from outside, which the "
                         "in-process loop has no source of (use a built-in reference, or the controller FMU "
                         "with a theta_d input)")


def sample_count(stop_time: float, ts: float, what: str = "simulate") -> int:
    """Number of intervals N = stop_time / ts of a run, checked.

    Raises :class:`~fjedr.core.params.ParamError` if stop_time is not a whole positive number
    of samples, or :class:`~fjedr.core.limits.LimitError` if the run would have more than
    :data:`~fjedr.core.limits.MAX_SAMPLES` samples.
    """
    if not (ts > 0 and math.isfinite(ts)):
        raise ParamError(what, "ts", ts, "must be a positive finite number of seconds")
    if not (stop_time > 0 and math.isfinite(stop_time)):
        raise ParamError(what, "stop_time", stop_time, "must be a positive finite number of seconds")
    ratio = stop_time / ts
    check_at_most(what, "samples (stop_time / ts + 1)", round(ratio) + 1 if ratio < 1e15 else ratio, MAX_SAMPLES,
                  "every sample is a result row kept in memory")
    steps = int(round(ratio))
    if steps < 1 or not math.isclose(steps * ts, stop_time, rel_tol=1e-9, abs_tol=1e-12):
        raise ParamError(what, "stop_time", stop_time,
                         f"must be a whole number of samples: a whole positive number of steps of {ts} s")
    return steps


def simulate(plant_params: PlantParams, controller, stop_time: float = 20.0, ts: float = 0.01,
             x0=None, velocity_measured: bool = False, delay: int = 0) -> Result:
    """Run the sampled closed loop from ``x0`` (default: at rest, theta = 0) to ``stop_time``.

    Parameters
    ----------
    plant_params : PlantParams
    controller : object with ``step(t, theta, theta_m, dtheta=None)`` and ``diagnostics()``
    stop_time, ts : float
        Run length and sample time, s.  The number of samples is round(stop_time / ts).
    velocity_measured : bool
        Pass the true link velocity to the controller (else it must estimate it).
    delay : {0, 1}
        Samples between a command and its application (see the module docstring).
    """
    if delay not in (0, 1):
        raise ValueError(f"delay = {delay!r}: must be 0 or 1 sample")
    steps = sample_count(stop_time, ts)
    check_controller_inputs(controller, velocity_measured)
    plant = Plant(plant_params)
    integ = Integrator(plant)
    n = plant.n
    phi = make_disturbance(plant_params.disturbance, n)
    x = np.zeros(5 * n) if x0 is None else np.asarray(x0, float)
    plant.check_state(0.0, x)
    time = np.arange(steps + 1) * ts
    rows_x, rows_meas, rows_u, rows_ua, diags = [], [], [], [], []
    u_held = np.zeros(n)
    for k in range(steps + 1):
        t = time[k]
        th, dth, thm, _, _ = unpack(x, n)
        th_meas, thm_meas = measure(th, thm, plant_params.measurement, k)
        u = controller.step(t, th_meas, thm_meas, dtheta=dth.copy() if velocity_measured else None)
        u = np.asarray(u, float)
        u_now = u if delay == 0 else u_held
        rows_x.append(x)
        rows_meas.append((th_meas, thm_meas))
        rows_u.append(u)
        rows_ua.append(sat(u_now, plant.u_max))
        diags.append({k_: np.array(v, float) for k_, v in controller.diagnostics().items()})
        if k < steps:
            x = integ.step(x, ts, u_now, phi(t))
            plant.check_state(time[k + 1], x)
        u_held = u
    X = np.array(rows_x)
    tau_s = np.array([plant.spring_torque(x) for x in X])
    energy = np.array([plant.energy(x) for x in X])
    stacked = {name: (diags[0][name], np.array([d[name] for d in diags]).reshape(len(diags), -1))
               for name in diags[0]}
    return assemble_result(plant_params, time, X, np.array(rows_meas), np.array(rows_u), np.array(rows_ua), tau_s,
                           energy, stacked, getattr(controller, "params", None), ts, stop_time)


def assemble_result(plant_params: PlantParams, time, X, meas, U, UA, tau_s, energy, diagnostics: dict, fat_params,
                    ts: float, stop_time: float, inertia=None) -> Result:
    """The :class:`Result` of a loop from its rows (the in-process loop's, or the native engine's).

    ``X`` (rows, 5n) the states, ``meas`` (rows, 2, n) the measured (theta, theta_m), ``U``/``UA``
    (rows, n) the commands and applied voltages (V), ``tau_s`` (rows, n) N*m, ``energy`` (rows,) J,
    ``diagnostics``: name -> (one row's value, for the column names; the rows stacked as (rows, m)),
    ``fat_params``: the controller's parameters (a FAT controller's give ``V_tracking``), ``inertia``:
    D(theta) of every row (rows, n, n) if the caller has it (else computed here).
    """
    n = plant_params.n
    cols: dict[str, np.ndarray] = {}
    for b, name in enumerate(STATE_NAMES):
        for i in range(n):
            cols[f"{name}[{i + 1}]"] = X[:, b * n + i]
    cols["energy"] = energy
    for i in range(n):
        cols[f"tau_s[{i + 1}]"] = tau_s[:, i]
        cols[f"theta_meas[{i + 1}]"] = meas[:, 0, i]
        cols[f"theta_m_meas[{i + 1}]"] = meas[:, 1, i]
        cols[f"u[{i + 1}]"] = U[:, i]
        cols[f"u_applied[{i + 1}]"] = UA[:, i]
    for name, (first, stacked) in diagnostics.items():
        for j, cname in enumerate(column_names(DIAGNOSTIC_RENAMES.get(name, name), first)):
            cols.setdefault(cname, stacked[:, j])
    res = Result(time, cols)
    if hasattr(fat_params, "Kb_hat"):
        add_tracking_lyapunov(res, plant_params, fat_params.Kb_hat, inertia)
    res.columns = ordered(res.columns)
    res.summary = summarize(res, plant_params, ts, stop_time)
    return res


def add_tracking_lyapunov(res: Result, plant_params: PlantParams, Kb_hat, inertia=None) -> None:
    """Add column ``V_tracking`` (J) to a FAT run: the S/e_theta part of V of eq. (21), true D(theta).

    V_tracking = 1/2 S^T D(theta) S + 1/2 e_theta^T (rK) Kb_hat e_theta, i.e.
    :func:`fjedr.core.fat_laws.lyapunov` with the row weighting M = rK (M D_i = D) and the
    weight errors W~ set to zero: the true weights W of the Fourier approximation are
    not defined on a real plant (only on the ideal plant of the tests, where the full
    V is checked).  ``Kb_hat``: the controller's per-joint Kb_hat (V*s/rad).  Needs the
    true ``theta[i]`` and the controller's ``S[i]``, ``e_theta[i]``; a result without
    them is left unchanged.  ``inertia``: D(theta) of every row (rows, n, n), if the caller has it.
    """
    n = plant_params.n
    if "S[1]" not in res.columns or "e_theta[1]" not in res.columns:
        return
    S, e_theta = res.joint("S", n), res.joint("e_theta", n)
    weight = plant_params.vec("r") * plant_params.vec("K") * joint_vector(Kb_hat, n)
    if inertia is None:
        rigid = Plant(plant_params).rigid
        inertia = np.array([rigid.D(x) for x in res.joint("theta", n)])
    DS = np.einsum("kij,kj->ki", inertia, S)
    res.columns["V_tracking"] = 0.5 * np.einsum("ki,ki->k", S, DS) + 0.5 * (e_theta ** 2) @ weight


def controller_rows(time: np.ndarray, sample_time: float) -> np.ndarray:
    """Boolean mask of the rows at the controller's samples t = k * sample_time (all rows if the grid is that)."""
    k = np.round(time / sample_time)
    return np.abs(time - k * sample_time) <= 1e-9 * max(sample_time, 1e-300)


def summarize(res: Result, plant_params: PlantParams, ts: float, stop_time: float,
              controller_ts: float | None = None) -> dict:
    """Metrics of a run, per joint: errors over the second half, saturation, weights.

    Errors e = theta - theta_d (true link angle against the reference) and the command
    statistics are taken at the controller's samples t = k * ``controller_ts`` only
    (default: ``ts``, every row): between two samples a co-simulation with a finer
    step holds theta_d of the last sample, which is not the tracking error.
    ``saturation_fraction`` is the share of samples whose unclipped command exceeded
    u_max (from the controller's ``u_unsat``); ``..._after_2s`` ignores the start-up.
    ``ts`` is the row spacing (the macro step of a co-simulation), s.
    """
    n = plant_params.n
    u_unsat = res.joint("u_unsat", n) if "u_unsat[1]" in res.columns else None
    norms = {k: v for k, v in res.columns.items() if k.startswith("norm_W")}
    return summary_of(res.time, res.joint("theta", n), res.joint("theta_d", n), res.joint("u", n), u_unsat, norms,
                      plant_params, ts, stop_time, controller_ts)


def summary_of(time, theta, theta_d, u, u_unsat, norms: dict, plant_params: PlantParams, ts: float,
               stop_time: float, controller_ts: float | None = None) -> dict:
    """:func:`summarize` from the rows themselves: ``theta``, ``theta_d``, ``u`` and ``u_unsat`` (rows, n)
    (``u_unsat`` None: the command was never clipped), ``norms``: column name -> rows of the ``norm_W*``
    columns, in the result's column order.  For a loop that needs the summary and not the result table.
    """
    n = plant_params.n
    cts = ts if controller_ts is None else controller_ts
    rows = controller_rows(time, cts)
    t = time[rows]
    u_max = np.asarray(plant_params.joint.u_max)
    e = (theta - theta_d)[rows]
    half = t >= 0.5 * stop_time - 1e-12
    u = u[rows]
    u_unsat = u if u_unsat is None else u_unsat[rows]
    over = np.abs(u_unsat) > u_max * (1 + 1e-12)
    after2 = t > 2.0
    finite = bool(np.all(np.isfinite(e)))
    s = {
        "plant": plant_params.name,
        "ts": ts,
        "controller_ts": cts,
        "stop_time": stop_time,
        "samples": int(time.size),
        "controller_samples": int(t.size),
        "finite": finite,
        "rms_error": np.sqrt(np.mean(e[half] ** 2, axis=0)).tolist(),
        "max_abs_error": np.max(np.abs(e[half]), axis=0).tolist(),
        "max_abs_u": np.max(np.abs(u), axis=0).tolist(),
        "u_max": u_max.tolist(),
        "saturation_fraction": np.mean(over, axis=0).tolist(),
        "saturation_fraction_after_2s": np.mean(over[after2], axis=0).tolist() if after2.any() else [0.0] * n,
    }
    if norms:
        s["max_weight_norm"] = {k: float(np.max(np.abs(v))) for k, v in norms.items()}
    return s


def write_result(res: Result, out_dir: str | Path, extra_summary: dict | None = None) -> Path:
    """Write ``result.csv`` (time first) and ``summary.json`` (with a ``units`` map of the
    columns) into ``out_dir``, each atomically.

    The pair always belongs together: both are written to temporary names, then
    replaced together with SIGINT held back (:func:`fjedr.core.atomic.atomic_group`),
    so an interrupted write leaves the old pair or the new pair.  The summary is strict JSON:
    non-finite numbers are written as null and their keys listed under
    ``"non_finite_values"`` (absent when every number is finite).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(res.columns)
    summary, bad = strict_json({**res.summary, **(extra_summary or {}), "units": units_of(["time", *names])})
    if bad:
        summary["non_finite_values"] = bad
    with atomic_group() as pair:
        with atomic_open(out / "result.csv", "w", pair, newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["time", *names])
            data = np.column_stack([res.time, *(res.columns[k] for k in names)])
            for row in data:
                w.writerow([repr(float(v)) for v in row])
        write_json(out / "summary.json", summary, pair)
    return out
