"""Robust tuning against a study: ``fjedr tune --study STUDY.toml`` (its command line: :mod:`fjedr.cli.tune`).

:mod:`fjedr.tuning` tunes on a handful of hand-picked cases.  Here the cases are a
sample of a study's distribution (:mod:`fjedr.campaign.study`): every evaluation runs the
candidate gains on the *same* training plants (common random numbers, so two
candidates are compared on equal terms) through the batched engine, at every
delay asked, and the cost is a smooth stand-in for the pass rate::

    m_i = max(rms_i / RMS, max|e|_i / MAX, sat_i / SAT)      (bounds x relax of the study)
    J   = mean(min(m_i, 3)) + 0.5 q90(min(m_i, 10)) + 2 share(m_i > 1) + 0.3 T

m_i <= 1 is a run within the bounds; q90 is the 90 % quantile over the runs; T is
the transient of the nominal plant, max(0, t_0.05 - 3 s) + max(0, t_0.02 - 6 s)
with t_x the last time |e| exceeds x rad (0 if it never does).  With ``acceptance = N``
the cost adds the same J (without T) over N plants of the preset acceptance sample's
distribution (:func:`fjedr.campaign.study.robustness_study`: every uncertain parameter,
rigid body included, off by up to +-20 %, and the nominal plant with a constant 10 %
u_max disturbance; bounds x2), drawn with ``acceptance_seed`` (default 1001: the
acceptance tests use perturb_plant seeds 1-20), so a search against the compare study
does not lose what tests/core/test_presets.py checks.  The training sample is drawn
from the study's distribution with another seed (``train_seed``) than the study's
own, so the study as written, and any further seed of it, is a validation sample
the search has not seen: :func:`tune_study` reports the pass rate on it.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Callable, Sequence

import numpy as np

from ..build.native.engine import native_supported, simulate_native
from ..core.acceptance import BOUNDS
from ..core.controller import FatController
from ..core.fat_params import load_controller
from ..core.params import ParamError
from ..sim.batch import batch_key, run_grouped, simulate_batch
from ..sim.loop import simulate
from ..tuning import search
from .study import sample_plant, sample_x0
from .study_file import check_sample_count, robustness_study

__all__ = ["ENGINES", "TrainingSet", "training_set", "acceptance_set", "run_ratios", "study_cost", "transient_times",
           "tune_study", "TRANSIENT"]

TRANSIENT = ((0.05, 3.0), (0.02, 6.0))
"""(|e| threshold in rad, time in s after which |e| must stay below it) of the nominal transient."""


@dataclasses.dataclass(frozen=True)
class TrainingSet:
    """Plants and initial states of a study sample, with the study's run settings."""

    study: object
    names: tuple
    plants: tuple
    x0s: tuple


def training_set(study, seed: int, samples: int) -> TrainingSet:
    """The study's distribution sampled with ``seed`` (``samples`` points, plus its nominal plant and cases)."""
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ParamError(study.source, "train samples", samples, "must be an integer >= 1")
    check_sample_count(study.source, "train samples", samples)
    st = dataclasses.replace(study, seed=int(seed), samples_count=int(samples))
    drawn = st.samples()
    return TrainingSet(st, tuple(s.name for s in drawn), tuple(sample_plant(st, s) for s in drawn),
                       tuple(sample_x0(st, s) for s in drawn))


def _ratio(summary, relax: float) -> float:
    if not summary or not summary.get("finite", False):
        return 10.0
    m = max(max(summary["rms_error"]) / (BOUNDS["rms_error"] * relax),
            max(summary["max_abs_error"]) / (BOUNDS["max_abs_error"] * relax),
            max(summary["saturation_fraction_after_2s"]) / (BOUNDS["saturation_fraction_after_2s"] * relax))
    return float(m) if math.isfinite(m) else 10.0


def transient_times(res, thresholds=TRANSIENT) -> list[float]:
    """For each (x, _) of ``thresholds``: the last time (s) any joint's |theta - theta_d| exceeds x (0: never)."""
    n = sum(1 for c in res.columns if c.startswith("theta_d["))
    e = np.abs(np.stack([res.columns[f"theta[{i + 1}]"] - res.columns[f"theta_d[{i + 1}]"] for i in range(n)]))
    out = []
    for x, _ in thresholds:
        bad = np.nonzero(np.max(e, axis=0) > x)[0]
        out.append(float(res.time[bad[-1]]) if bad.size else 0.0)
    return out


ENGINES = ("batch", "native")
"""How :func:`run_ratios` runs the training plants: numpy (batched where it can) or the C loop engine."""


def _one_run(engine: str, plant, ctrl, st, x0, delay: int):
    """One loop of a training plant, None if it diverges or raises (the per-run path of :func:`run_ratios`)."""
    native = engine == "native" and native_supported(plant, ctrl) is None
    try:
        if native:
            return simulate_native(plant, ctrl, st.stop_time, st.ts, x0=x0, delay=delay)
        return simulate(plant, ctrl, st.stop_time, st.ts, x0=x0, delay=delay)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):
        return None


def run_ratios(table: dict, ts: TrainingSet, delay: int = 0, engine: str = "batch"):
    """Run ``table`` on every training plant at ``delay``: (ratios m_i, Result or None per plant).

    ``engine = "batch"``: batched where :func:`fjedr.sim.batch.batch_key` allows, else the per-run
    loop; ``"native"``: the C loop engine (:func:`fjedr.build.native.engine.simulate_native`,
    equal to the in-process loop to 1e-12 rad) for every plant it runs, else the per-run loop.
    A run that diverges or raises has m_i = 10.  Gains the controller refuses raise ParamError.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r}: must be one of {', '.join(ENGINES)}")
    st = ts.study
    data = {k: v for k, v in table.items() if k != "controller"}
    ctrls = [FatController(load_controller(data, p.n, r=p.joint.r, u_max=p.joint.u_max), p.n, st.ts)
             for p in ts.plants]
    keys = [batch_key(p, c, st.ts, delay) if engine == "batch" else None for p, c in zip(ts.plants, ctrls)]
    with np.errstate(all="ignore"):
        results = run_grouped(
            keys, lambda i: _one_run(engine, ts.plants[i], ctrls[i], st, ts.x0s[i], delay),
            lambda idx: simulate_batch([ts.plants[i] for i in idx], [ctrls[i] for i in idx], st.stop_time, st.ts,
                                       x0s=[ts.x0s[i] for i in idx], delay=delay))
    ratios = np.array([_ratio(r.summary if r is not None else None, st.relax) for r in results])
    return ratios, results


def study_cost(table: dict, ts: TrainingSet, delays: Sequence[int] = (0, 1), engine: str = "batch",
               extra: TrainingSet | None = None) -> dict:
    """The cost J of the module docstring for ``table`` over the training set at every delay.

    Returns ``total`` (J), ``ratios`` (delays x plants), ``pass_rate`` (share of runs
    with m_i <= 1), ``transient`` (t_0.05, t_0.02 of the nominal plant at the first
    delay, s), ``complete`` (True).  Refused gains cost 1e3.  ``extra``: a second
    training set (the acceptance sample of :func:`acceptance_set`) whose J without the
    transient term is added to ``total``; its pass rate is ``extra_pass_rate``.
    """
    if extra is not None:
        out = study_cost(table, ts, delays, engine)
        more = study_cost(table, extra, delays, engine)
        return dict(out, total=out["total"] + more["total"] - more["transient_cost"],
                    extra_pass_rate=more["pass_rate"])
    try:
        runs = [run_ratios(table, ts, d, engine) for d in delays]
    except ParamError:
        return {"total": 1e3, "ratios": None, "pass_rate": 0.0, "transient": None, "transient_cost": 0.0,
                "complete": True}
    m = np.stack([r[0] for r in runs])
    nominal = runs[0][1][ts.names.index("nominal")] if "nominal" in ts.names else None
    times = transient_times(nominal) if nominal is not None else [math.inf, math.inf]
    T = sum(max(0.0, t - limit) for t, (_, limit) in zip(times, TRANSIENT))
    J = (float(np.mean(np.minimum(m, 3.0))) + 0.5 * float(np.quantile(np.minimum(m, 10.0), 0.9))
         + 2.0 * float(np.mean(m > 1.0)) + 0.3 * min(T, 40.0))
    return {"total": J, "ratios": m, "pass_rate": float(np.mean(m <= 1.0)), "transient": times,
            "transient_cost": 0.3 * min(T, 40.0), "complete": True}


def acceptance_set(study, samples: int, seed: int = 1001) -> TrainingSet:
    """``samples`` plants of the preset acceptance sample's distribution for ``study``'s plant, drawn with ``seed``.

    :func:`fjedr.campaign.study.robustness_study` (+-20 % on every uncertain parameter, a
    constant 10 % u_max disturbance on the nominal plant, bounds x2) with the study's run length and sample time.
    """
    src = study.plant.source or study.plant.name
    st = robustness_study(str(src), "fat", samples=samples, seed=seed, stop_time=study.stop_time, ts=study.ts)
    return training_set(st, seed, samples)


def tune_study(study, start: dict, *, keys: Sequence[str], max_evals: int = 100, train_seed: int | None = None,
               train_samples: int = 32, delays: Sequence[int] = (0, 1), step: float = 0.3,
               validate: bool = True, log: Callable[[str], None] | None = None, engine: str = "batch",
               acceptance: int = 0, acceptance_seed: int = 1001) -> dict:
    """Nelder-Mead (:func:`fjedr.tuning.search`) over ``keys`` minimising :func:`study_cost` on a training sample.

    ``train_seed`` defaults to the study's seed + 1000; ``engine`` runs the loops (:data:`ENGINES`);
    ``acceptance`` > 0 adds that many plants of :func:`acceptance_set` (``acceptance_seed``) to the cost.  With ``validate`` the written
    gains and the start are run on the study as written (its own seed and sample
    count) at every delay: ``validation`` holds their pass rates per delay.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    seed = study.seed + 1000 if train_seed is None else int(train_seed)
    if seed == study.seed:
        raise ParamError(study.source, "train seed", seed, "must differ from the study's own seed (the validation "
                         "sample): tuning on the samples it is judged on is not a robustness claim")
    t0 = time.time()
    ts = training_set(study, seed, train_samples)
    log(f"tune: study {study.name}: {len(ts.plants)} training plants (seed {seed}) x delays "
        f"{','.join(map(str, delays))}, at most {max_evals} evaluations")
    if isinstance(acceptance, bool) or not isinstance(acceptance, int) or acceptance < 0:
        raise ParamError(study.source, "acceptance", acceptance, "must be an integer >= 0 (plants of the acceptance "
                         "sample added to the training cost)")
    extra = acceptance_set(study, acceptance, acceptance_seed) if acceptance else None
    if extra is not None:
        log(f"tune: and {len(extra.plants)} plants of the acceptance sample (seed {acceptance_seed}, bounds x2)")
    s = search(start, (), keys, max_evals, study.ts, study.stop_time, step, log=log,
               evaluator=lambda t: study_cost(t, ts, delays, engine, extra))
    out = {"search": s, "table": s["table"], "result": s["result"], "start_result": s["start_result"],
           "train_seed": seed, "train_samples": len(ts.plants), "delays": tuple(delays), "validation": None,
           "acceptance": len(extra.plants) if extra is not None else 0, "acceptance_seed": acceptance_seed}
    if validate:
        full = training_set(study, study.seed, study.samples_count) if study.samples_count else ts
        out["validation"] = {
            label: {d: float(np.mean(run_ratios(t, full, d, engine)[0] <= 1.0)) for d in delays}
            for label, t in (("start", start), ("written", s["table"]))}
        out["validation_samples"] = len(full.plants)
    log(f"tune: done in {time.time() - t0:.0f} s")
    return out
