"""Gain assistant for the FAT controller: ``fjedr tune`` (its command line: :mod:`fjedr.cli.tune`).

A tuned preset must meet the acceptance bounds of ``tests/core/test_presets.py`` (at
Ts = 10 ms, theta(0) = 0, 20 s, errors over 10-20 s): rms(e) <= 0.02 rad,
max|e| <= 0.05 rad, command saturated in <= 5 % of the samples after 2 s, weights
bounded; on perturbed plants (+-20 %) and with a constant disturbance of 10 % of
u_max the same bounds relaxed 2x.  This module searches for such gains:

* :func:`case_cost` -- the cost of one run summary, normalised by its bounds::

      J = rms/(RMS r) + max|e|/(MAX r) + 10 max(0, sat/(SAT r) - 1)   (r: relaxation)

  (+100 if a weight norm reaches :data:`WEIGHT_BOUND`, :data:`FAIL_COST` if the run
  is not finite or the controller cannot be built);
* :func:`make_cases` / :func:`evaluate` -- the plants a candidate is run on: the
  nominal plant (r = 1), ``robust`` seeded perturbed plants from
  :func:`fjedr.core.params.perturb_plant` and the nominal plant with a constant
  disturbance (both r = 2).  The total is the worst case plus a tenth of the mean
  (the mean only breaks ties between equally bad worst cases);
* :func:`search` -- Nelder-Mead (``scipy.optimize.minimize``) in log-parameter
  space, v = v0 exp(x) per searched key (one factor per key, shared by all
  joints so their ratios are kept).  Keys whose start value is 0 stay 0 (log
  space cannot leave 0).  The best point seen, the start included, is kept,
  so the search never returns something worse than its start;
* :func:`round_table` -- the written values are rounded (3 significant digits)
  and measured again after rounding; if rounding made the cost exceed the
  start's, 4 and then 6 digits are tried, and failing that the start is written;
* :func:`linear_check` -- :func:`fjedr.analysis.analyze` of the written gains on the
  nominal plant: worst spectral radius of the sampled loop with the weights
  frozen and with the weight dynamics, worst sampled margins;
* :func:`prior_weights` -- optional: the constant-term initial weights g_hat0 and
  eta_hat0 from the nominal model (the mean spring twist g_i = r^-1 K^-1 g(theta_d)
  and the mean holding voltage Ra r g(theta_d) / Km over the reference).

The seeds of the perturbed plants in the search are ``seed + 1 .. seed + robust``
(default seed 1000), distinct from the acceptance sample (seeds 1..20), so the
acceptance test is a check on plants the search has not seen.
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
import time
from typing import Callable, Sequence

import numpy as np

from .core.acceptance import BOUNDS, WEIGHT_BOUND, Case, disturbed_plant, violations
from .core.controller import fat_controller
from .core.fat_params import FatParams
from .core.params import ParamError, PlantParams, from_mapping, joint_vector, perturb_plant
from .core.reference import ReferenceParams, make_reference
from .core.rigid import make_rigid
from .sim.loop import simulate
from .analysis import analyze
from .analysis.foreign import linear_check_foreign
from .analysis.rest import loop_decay

__all__ = [
    "RMS", "MAX", "SAT", "WEIGHT_BOUND", "FAIL_COST", "DEFAULT_KEYS",
    "Case", "make_cases", "case_cost", "meets_bounds", "run_case", "evaluate", "search",
    "parse_delays", "compare_lines", "round_sig", "round_table", "prior_weights", "margin_penalty",
    "linear_check", "format_preset", "tune", "format_summary", "worst_summary",
    "key_values", "set_key_values", "check_search",
]

RMS, MAX, SAT = BOUNDS["rms_error"], BOUNDS["max_abs_error"], BOUNDS["saturation_fraction_after_2s"]
"""Acceptance bounds (:data:`fjedr.core.acceptance.BOUNDS`): rms(e), max|e| over the second half (rad), saturated share."""
FAIL_COST = 1e3
"""Cost of a run that is not finite or of gains the controller rejects."""
DEFAULT_KEYS = ("K_D", "alpha", "Lambda", "Q_D", "Q_g", "Q_eta", "tau_v", "tau_md")
"""Searched keys (Q_C follows Q_D when both start equal, see :func:`search`)."""
SIGMA_KEYS = ("sigma_D", "sigma_C", "sigma_g", "sigma_eta")


# --------------------------------------------------------------------------- cases and cost
def parse_delays(text) -> tuple[int, ...]:
    """``"0,1"`` -> (0, 1): the loop delays (samples) every case is run with."""
    try:
        vals = tuple(int(x) for x in str(text).split(",") if x.strip())
    except ValueError:
        vals = ()
    if not vals or any(v not in (0, 1) for v in vals) or len(set(vals)) != len(vals):
        raise ParamError("parse_delays()", "delays", text, "must be 0, 1 or 0,1 (samples between command and "
                         "application; each listed delay is checked)")
    return vals


def make_cases(plant: PlantParams, robust: int = 3, seed: int = 1000, rel: float = 0.2,
               disturbance: float = 0.1, delays: Sequence[int] = (0,)) -> list[Case]:
    """Nominal plant, ``robust`` perturbed plants (seeds seed+1..seed+robust), disturbed nominal plant.

    ``disturbance`` is the constant voltage disturbance as a fraction of the
    smallest u_max (0: no disturbed case).  Every case is run once per entry of
    ``delays`` (samples of loop delay, see :func:`fjedr.sim.loop.simulate`); labels of
    delayed cases end in ", delay 1".
    """
    delays = parse_delays(",".join(str(d) for d in delays))
    if isinstance(robust, bool) or not isinstance(robust, (int, np.integer)) or robust < 0:
        raise ParamError("make_cases()", "robust", robust, "must be an integer >= 0 (number of perturbed plants)")
    if not (isinstance(rel, (int, float)) and 0 <= rel < 1):
        raise ParamError("make_cases()", "rel", rel, "must be a number in [0, 1) (relative parameter spread)")
    if not (isinstance(disturbance, (int, float)) and math.isfinite(disturbance) and disturbance >= 0):
        raise ParamError("make_cases()", "disturbance", disturbance, "must be a finite number >= 0 "
                         "(fraction of u_max)")
    cases = [Case("nominal", plant, 1.0)]
    cases += [Case(f"perturbed seed {seed + i}", perturb_plant(plant, rel, seed + i), 2.0)
              for i in range(1, robust + 1)]
    if disturbance > 0:
        disturbed = disturbed_plant(plant, disturbance)
        cases.append(Case(f"disturbance {disturbed.disturbance.amplitude:g} V", disturbed, 2.0))
    return [dataclasses.replace(c, label=c.label + (f", delay {d}" if d else ""), delay=d)
            for d in delays for c in cases]


def case_cost(summary: dict | None, relax: float = 1.0) -> float:
    """Cost of one run summary (see the module docstring); <= 2 with every term <= 1 meets the bounds."""
    if not summary or not summary.get("finite", False):
        return FAIL_COST
    rms = max(summary["rms_error"]) / (RMS * relax)
    mx = max(summary["max_abs_error"]) / (MAX * relax)
    sat = max(summary["saturation_fraction_after_2s"]) / (SAT * relax)
    c = rms + mx + 10.0 * max(0.0, sat - 1.0)
    if max(summary.get("max_weight_norm", {}).values(), default=0.0) >= WEIGHT_BOUND:
        c += 100.0
    return float(min(c, FAIL_COST)) if math.isfinite(c) else FAIL_COST


def meets_bounds(summary: dict | None, relax: float = 1.0) -> bool:
    """Whether a run summary meets the acceptance bounds relaxed by ``relax``."""
    return bool(summary) and not violations(summary, relax)


def run_case(table: dict, case: Case, ts: float = 0.01, stop_time: float = 20.0) -> tuple[float, dict | None]:
    """Run one case; returns (cost, summary).  Rejected gains or a numeric blow-up cost FAIL_COST."""

    try:
        ctrl = fat_controller(table, case.plant, ts)
    except ParamError:
        return FAIL_COST, None
    try:
        with np.errstate(all="ignore"):
            res = (case.plant.simulate(ctrl, stop_time, ts) if hasattr(case.plant, "simulate")  # a plant FMU
                   else simulate(case.plant, ctrl, stop_time=stop_time, ts=ts, delay=case.delay))
    except (ValueError, FloatingPointError, OverflowError, np.linalg.LinAlgError):
        return FAIL_COST, None
    return case_cost(res.summary, case.relax), res.summary


def evaluate(table: dict, cases: Sequence[Case], ts: float = 0.01, stop_time: float = 20.0,
             stop_above: float | None = None) -> dict:
    """Run ``table`` on every case: ``total`` = worst cost + mean/10, plus per-case costs and summaries.

    ``stop_above``: stop after a case whose cost alone exceeds it (the total is
    then a lower bound; used by the search to skip hopeless points early).
    """
    costs, summaries = [], []
    for case in cases:
        c, s = run_case(table, case, ts, stop_time)
        costs.append(c)
        summaries.append(s)
        if stop_above is not None and c > stop_above:
            break
    total = max(costs) + 0.1 * float(np.mean(costs))
    return {"total": float(total), "costs": costs, "summaries": summaries,
            "complete": len(costs) == len(cases)}


# --------------------------------------------------------------------------- search
_JOINT_KEY = re.compile(r"^(\w+)\[([0-9]+)\]$")


def joint_key(key: str) -> tuple[str, int | None]:
    """``"K_D[2]"`` -> ("K_D", 1): a search key for one joint's entry (1-based, as theta[j]); ``"K_D"`` -> ("K_D", None)."""
    m = _JOINT_KEY.match(key)
    return (m.group(1), int(m.group(2)) - 1) if m else (key, None)


def key_values(table: dict, key: str) -> np.ndarray:
    base, j = joint_key(key)
    if base in table:
        full = np.atleast_1d(np.asarray(table[base], float))
    else:
        f = {f.name: f for f in dataclasses.fields(FatParams)}[base]
        full = np.atleast_1d(np.asarray(f.default, float))
    if j is None:
        return full
    if not 0 <= j < full.size:
        raise ParamError("search()", "keys", key, f"needs a start value of {base} with at least {j + 1} entries "
                         f"(one per joint), got {full.tolist()}")
    return full[j:j + 1]


def set_key_values(table: dict, key: str, vals: np.ndarray) -> None:
    base, j = joint_key(key)
    vals = np.asarray(vals, float)
    if j is not None:
        full = key_values(table, base).copy()
        full[j] = vals[0]
        vals = full
    table[base] = float(vals[0]) if vals.size == 1 else [float(v) for v in vals]


def search(start: dict, cases: Sequence[Case], keys: Sequence[str] = DEFAULT_KEYS, max_evals: int = 100,
           ts: float = 0.01, stop_time: float = 20.0, step: float = 0.3, progress_every: int = 5,
           log: Callable[[str], None] | None = None, margin_plants: Sequence[PlantParams] = (),
           min_decay: float = 1.0, evaluator: Callable[[dict], dict] | None = None,
           margin_delays: Sequence[int] = (0,)) -> dict:
    """Nelder-Mead over log factors of ``keys``; returns the best table seen (the start included).

    Parameters
    ----------
    start : controller table (top-level keys of :class:`fjedr.core.fat_params.FatParams`)
    cases : plants to run on (:func:`make_cases`)
    keys : keys to scale (``"K_D[2]"``: joint 2's entry of a per-joint gain alone, :func:`joint_key`); keys
        whose start values are all 0 are left out.  If Q_D
        is searched and Q_C starts equal to it, Q_C follows Q_D.
    max_evals : evaluations of the objective, the start included
    step : initial simplex size in log space (0.3: +-35 %)
    margin_plants, min_decay : the objective adds :func:`margin_penalty` of the worst
        :func:`loop_decay` over these plants (none: no margin term), at every delay of ``margin_delays``
    evaluator : optional ``table -> dict`` with ``total`` and ``complete`` used instead
        of :func:`evaluate` over ``cases`` (e.g. :func:`fjedr.campaign.tuning.study_cost`)

    Returns
    -------
    dict with ``table`` (best), ``result`` (its :func:`evaluate`), ``start_result``,
    ``evaluations``, ``keys`` (actually searched), ``history`` (total per evaluation).
    """
    from scipy.optimize import minimize

    check_search(max_evals, keys)
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    v0 = {k: key_values(start, k) for k in keys}
    keys = [k for k in keys if np.any(v0[k] != 0)]
    tie_C = ("Q_D" in keys and "Q_C" not in keys
             and np.allclose(key_values(start, "Q_C"), key_values(start, "Q_D")))

    def table_of(x) -> dict:
        t = dict(start)
        for k, xi in zip(keys, x):
            set_key_values(t, k, v0[k] * math.exp(float(np.clip(xi, -30, 30))))
        if tie_C:
            t["Q_C"] = t["Q_D"]
        return t

    cache: dict[tuple, float] = {}
    state = {"n": 0, "best": None, "best_total": math.inf, "best_res": None, "history": [], "t0": time.time()}

    def objective(x):
        key = tuple(np.round(np.asarray(x, float), 12))
        if key in cache:
            return cache[key]
        t = table_of(x)
        # a point already twice as bad as the best is not run on every case
        stop = None if state["best"] is None else 2.0 * state["best_total"]
        r = evaluator(t) if evaluator else evaluate(t, cases, ts, stop_time, stop_above=stop)
        if margin_plants:
            r["decay"] = min(loop_decay(q, t, ts, delay=d) for q in margin_plants for d in margin_delays)
            r["total"] += margin_penalty(r["decay"], min_decay)
        state["n"] += 1
        state["history"].append(r["total"])
        if r["complete"] and r["total"] < state["best_total"]:
            state.update(best=t, best_total=r["total"], best_res=r)
        if state["n"] == 1:
            state["start_res"] = r
        if state["n"] % progress_every == 0 or state["n"] == 1:
            log(_progress_line(state, r, t, keys))
        cache[key] = r["total"]
        return r["total"]

    x0 = np.zeros(len(keys))
    objective(x0)
    if keys and max_evals > 1:  # x0 is cached: scipy counts it, so maxfev = max_evals
        simplex = np.vstack([x0] + [x0 + step * np.eye(len(keys))[i] for i in range(len(keys))])
        minimize(objective, x0, method="Nelder-Mead",
                 options={"maxfev": max_evals, "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-4})
    best = state["best"] if state["best"] is not None else dict(start)
    best_res = state["best_res"] if state["best_res"] is not None else state["start_res"]
    return {"table": best, "result": best_res, "start_result": state["start_res"], "evaluations": state["n"],
            "keys": keys, "tie_Q_C": tie_C, "history": state["history"]}


def check_search(max_evals, keys: Sequence[str]) -> None:
    """``max_evals`` an integer >= 1 and every key a positive gain of the FAT controller, else a ParamError."""
    if isinstance(max_evals, bool) or not isinstance(max_evals, (int, np.integer)) or max_evals < 1:
        raise ParamError("search()", "max_evals", max_evals, "must be an integer >= 1")

    known = {f.name for f in dataclasses.fields(FatParams)}
    for key in keys:
        k, _ = joint_key(key)
        if k not in known or k in ("beta", "omega", "velocity", "name", "description", "reference", "r", "u_max"):
            raise ParamError("search()", "keys", key, "must be a positive gain of the FAT controller "
                             f"({', '.join(DEFAULT_KEYS + SIGMA_KEYS + ('Kb_hat', 'Q_C'))}), or one joint's "
                             "entry of a per-joint gain, e.g. K_D[2]")


def _progress_line(state: dict, r: dict, t: dict, keys: Sequence[str]) -> str:
    """The search's progress line after an evaluation: its cost, the best so far and the best point's values."""
    shown = ", ".join(f"{k} {key_values(state['best'] or t, k)[0]:.4g}" for k in keys)
    dec = f"  decay {r['decay']:.3g} 1/s" if "decay" in r else ""
    return (f"tune: eval {state['n']:4d}  cost {r['total']:8.4f}{dec}  best {state['best_total']:8.4f}  "
            f"({time.time() - state['t0']:.0f} s)  best: {shown}")


# --------------------------------------------------------------------------- rounding
def round_sig(x: float, digits: int = 3) -> float:
    """``x`` rounded to ``digits`` significant digits."""
    x = float(x)
    if x == 0 or not math.isfinite(x):
        return x
    return float(f"{x:.{digits - 1}e}")


def round_table(table: dict, keys: Sequence[str], digits: int = 3) -> dict:
    """A copy of ``table`` with ``keys`` rounded to ``digits`` significant digits."""
    t = dict(table)
    for k in keys:
        if joint_key(k)[0] in t:
            set_key_values(t, k, np.array([round_sig(a, digits) for a in key_values(t, k)]))
    return t


# --------------------------------------------------------------------------- prior weights
def prior_weights(plant: PlantParams, table: dict, stop_time: float = 20.0, ts: float = 0.01) -> dict:
    """Constant-term initial weights from the nominal model, averaged over the reference.

    g_hat0 = mean of r^-1 K^-1 g(theta_d(t)) (rad, the spring twist that holds
    gravity) and eta_hat0 = mean of Ra r g(theta_d(t)) / Km (V, the voltage that
    holds it at rest), per joint, over [0, stop_time].  Zero for a plant without
    gravity.  The reference is the table's ``[reference]`` (default: the paper's).
    """

    ref_p = from_mapping(ReferenceParams, table.get("reference", {}), prefix="reference.", n=plant.n)
    ref = make_reference(ref_p)
    if ref is None:
        raise ParamError("prior_weights()", "reference.kind", "external",
                         "prior weights need a built-in reference (sinusoid or quintic)")
    rg = make_rigid(plant)
    n = plant.n
    g = np.array([rg.g(joint_vector(ref(t)[0], n))
                  for t in np.arange(0.0, stop_time + 0.5 * ts, ts)])
    gm = g.mean(axis=0)
    r, K, Ra, Km = (plant.vec(k) for k in ("r", "K", "Ra", "Km"))
    g_i = gm / (r * K)
    eta = Ra * r * gm / Km
    out = {}
    set_key_values(out, "g_hat0", np.array([round_sig(v, 3) for v in g_i]))
    set_key_values(out, "eta_hat0", np.array([round_sig(v, 3) for v in eta]))
    return out


# --------------------------------------------------------------------------- linear check
def linear_check(plant: PlantParams, table: dict, ts: float = 0.01, stop_time: float = 20.0,
                 points: int = 20) -> dict:
    """:func:`fjedr.analysis.analyze` on the nominal plant, weights frozen and adaptive: worst numbers."""

    if hasattr(plant, "simulate"):  # a plant FMU: the black-box sampled analysis of fjedr.analysis.foreign

        return linear_check_foreign(plant, fat_controller(table, plant, ts), ts, stop_time, points)

    out = {}
    for weights in ("frozen", "adaptive"):
        a = analyze(plant, fat_controller(table, plant, ts), stop_time=stop_time, ts=ts, points=points,
                    weights=weights, bode_points=0)
        w = a["worst"]
        out[weights] = {"spectral_radius": float(w["spectral_radius"]),
                        "t_max_spectral_radius": float(w["t_max_spectral_radius"]),
                        "gm_db_sampled": float(w["gm_db_sampled"]), "pm_sampled": float(w["pm_sampled"]),
                        "dm_sampled": float(w["dm_sampled"]), "verdict": a["verdict"]}
    return out


# --------------------------------------------------------------------------- linear margin
def margin_penalty(decay: float, min_decay: float) -> float:
    """2 max(0, 1 - decay/min_decay): a loop with no decay margin costs as much as two bounds at their limit."""
    if not min_decay > 0:
        return 0.0
    if not math.isfinite(decay):
        return 0.0 if decay > 0 else 2.0 * FAIL_COST
    return 2.0 * max(0.0, 1.0 - decay / min_decay)


# --------------------------------------------------------------------------- writing
def _fmt_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def format_summary(s: dict | None) -> str:
    """One run summary as preset headers and ``fjedr tune`` print it: rms, max and saturated share per joint."""
    if not s:
        return "failed (not finite or gains rejected)"
    f = lambda xs, fmt="{:.4f}": "/".join(fmt.format(x) for x in xs)  # noqa: E731
    return (f"rms {f(s['rms_error'])} rad, max {f(s['max_abs_error'])} rad, "
            f"saturated {f(s['saturation_fraction_after_2s'], '{:.1%}')} after 2 s")


def worst_summary(summaries) -> dict | None:
    """Per joint, the worst rms, max|e| and saturated share over ``summaries`` (None if any run failed)."""
    ok = [s for s in summaries if s]
    if len(ok) < len(summaries) or not ok:
        return None
    n = len(ok[0]["rms_error"])
    return {k: [max(s[k][j] for s in ok) for j in range(n)]
            for k in ("rms_error", "max_abs_error", "saturation_fraction_after_2s")}


def format_preset(table: dict, header: Sequence[str]) -> str:
    """TOML text of a controller table, with ``header`` lines as the leading comment."""

    lines = [("# " + h).rstrip() for h in header]
    order = [f.name for f in dataclasses.fields(FatParams)]
    body = {k: v for k, v in table.items() if k != "reference"}
    first = [k for k in ("controller", "name", "description") if k in body]
    rest = [k for k in order if k in body and k not in first] + [k for k in body if k not in order and k not in first]
    lines += [f"{k} = {_fmt_value(body[k])}" for k in first + rest]
    if "reference" in table:
        lines += ["", "[reference]"] + [f"{k} = {_fmt_value(v)}" for k, v in table["reference"].items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- driver
def tune(plant: PlantParams, start: dict, *, robust: int = 3, max_evals: int = 100, seed: int = 1000,
         keys: Sequence[str] = DEFAULT_KEYS, rel: float = 0.2, disturbance: float = 0.1, ts: float = 0.01,
         stop_time: float = 20.0, use_prior: bool = False, analyze_points: int = 20, step: float = 0.3,
         progress_every: int = 5, log: Callable[[str], None] | None = None, margin: int = 0,
         min_decay: float = 1.0, delays: Sequence[int] = (0,), cases: Sequence[Case] | None = None) -> dict:
    """Search, round, measure again, check linearly; returns everything :func:`fjedr.cli.tune.cmd_tune` writes.

    The start is checked linearly too (``start_linear``), so that the written
    preset's margins can be shown next to the start's (:func:`compare_lines`).
    ``cases``: the plants to run on instead of :func:`make_cases` (e.g. a plant FMU's,
    :func:`fjedr.fmi.foreign.tune_cases`).
    """
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    start = dict(start)
    if use_prior:
        start.update(prior_weights(plant, start, stop_time, ts))
    for k in SIGMA_KEYS:
        if k in keys and not np.any(key_values(start, k) > 0):
            log(f"tune: {k} starts at 0 and is not searched (log space); set it > 0 in the start preset")
    cases = cases or make_cases(plant, robust, seed, rel, disturbance, delays)
    log(f"tune: {plant.name}: {len(cases)} cases ({', '.join(c.label for c in cases)}), "
        f"at most {max_evals} evaluations")
    if isinstance(margin, bool) or not isinstance(margin, (int, np.integer)) or margin < 0:
        raise ParamError("tune()", "margin", margin, "must be an integer >= 0 (plants of the linear margin)")
    if not (isinstance(min_decay, (int, float)) and math.isfinite(min_decay) and min_decay > 0):
        raise ParamError("tune()", "min_decay", min_decay, "must be a positive finite rate in 1/s")
    mplants = ([plant] + [perturb_plant(plant, rel, seed + 500 + i) for i in range(1, margin + 1)]) if margin else []

    def total(t, r):
        if mplants:
            r["decay"] = min(loop_decay(q, t, ts, delay=d) for q in mplants for d in delays)
            r["total"] += margin_penalty(r["decay"], min_decay)
        return r

    s = search(start, cases, keys, max_evals, ts, stop_time, step, progress_every, log, mplants, min_decay,
               margin_delays=delays)
    searched = list(s["keys"]) + (["Q_C"] if s["tie_Q_C"] else [])
    start_total = s["start_result"]["total"]
    chosen, chosen_res, digits = None, None, None
    for d in (3, 4, 6):
        t = round_table(s["table"], searched, d)
        r = total(t, evaluate(t, cases, ts, stop_time))
        if r["total"] <= start_total:
            chosen, chosen_res, digits = t, r, d
            break
        log(f"tune: rounded to {d} digits the cost is {r['total']:.4f} > start {start_total:.4f}")
    if chosen is None:
        chosen, chosen_res, digits = dict(start), s["start_result"], None
        log("tune: no rounded point beats the start; writing the start values")
    log(f"tune: cost start {start_total:.4f} -> written {chosen_res['total']:.4f}; linear check ...")
    lin = linear_check(plant, chosen, ts, stop_time, analyze_points) if analyze_points > 0 else None
    start_lin = linear_check(plant, start, ts, stop_time, analyze_points) if analyze_points > 0 else None
    return {"table": chosen, "result": chosen_res, "start_result": s["start_result"], "cases": cases,
            "start_linear": start_lin,
            "search": s, "digits": digits, "linear": lin, "start_total": start_total,
            "margin": {"plants": len(mplants), "min_decay": min_decay, "seeds": f"{seed + 501}..{seed + 500 + margin}"}
            if mplants else None}


def _verdict(res: dict, cases: Sequence[Case]) -> str:
    """"meets the bounds" or the labels of the cases that do not (relaxed bounds where relaxed)."""
    bad = [c.label for c, sm in zip(cases, res["summaries"]) if not meets_bounds(sm, c.relax)]
    return "meets the bounds on every case" if not bad else "FAILS on " + "; ".join(bad)


_MARGINS = (  # (label, key in linear_check()["frozen"], unit, larger is better)
    ("worst spectral radius, weights frozen", "spectral_radius", "", False),
    ("worst sampled gain margin", "gm_db_sampled", "dB", True),
    ("worst sampled phase margin", "pm_sampled", "deg", True),
    ("worst sampled delay margin", "dm_sampled", "s", True),
)


def compare_lines(out: dict) -> list[str]:
    """Terminal table: start preset vs written preset (cost, verdict, margins), then a warning per worse margin.

    A margin that got worse is never silent: every entry of the linear check and
    the decay rate of the cost that is worse for the written preset than for the
    start gives a ``WARNING`` line.
    """
    cases, a, b = out["cases"], out["start_result"], out["result"]
    rows = [("cost", f"{a['total']:.4f}", f"{b['total']:.4f}")]
    rows.append(("nominal", format_summary(a["summaries"][0]), format_summary(b["summaries"][0])))
    rob = [i for i, c in enumerate(cases) if c.relax != 1.0]
    if rob:
        wa = worst_summary([a["summaries"][i] for i in rob]) if a["complete"] else None
        wb = worst_summary([b["summaries"][i] for i in rob])
        rows.append((f"worst of {len(rob)} perturbed/disturbed",
                     format_summary(wa) if wa else "not run (search skipped the rest)", format_summary(wb)))
    rows.append(("verdict", _verdict(a, cases) if a["complete"] else "-", _verdict(b, cases)))
    worse = []
    if "decay" in b and "decay" in a:
        rows.append(("worst linear decay rate (1/s)", f"{a['decay']:.3g}", f"{b['decay']:.3g}"))
        if b["decay"] < a["decay"]:
            worse.append(("worst linear decay rate", a["decay"], b["decay"], "1/s"))
    la, lb = out.get("start_linear"), out.get("linear")
    if la and lb:
        for label, key, unit, larger in _MARGINS:
            va, vb = la["frozen"][key], lb["frozen"][key]
            rows.append((f"{label}{' (' + unit + ')' if unit else ''}", f"{va:.4g}", f"{vb:.4g}"))
            if math.isnan(vb) and not math.isnan(va) or (vb < va if larger else vb > va):
                worse.append((label, va, vb, unit))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows + [("", "start")])
    lines = [f"{'':{w0}}  {'start':{w1}}  written"] + [f"{r[0]:{w0}}  {r[1]:{w1}}  {r[2]}" for r in rows]
    lines += [f"WARNING: the written preset's {label} is worse than the start's: {va:.4g} -> {vb:.4g} {unit}".rstrip()
              for label, va, vb, unit in worse]
    return lines
