"""The work of one campaign task, on a worker: a chunk of (sample, controller) jobs -> one record each.

Engines:

* ``perrun``: :func:`fjedr.sim.loop.simulate` per job;
* ``batch``: the jobs of the chunk that share a :func:`fjedr.sim.batch.batch_key` are
  integrated together by :func:`fjedr.sim.batch.simulate_batch` (the rest, and any
  member that diverged, run per job so that their records are the per-run ones);
* ``auto``: ``batch`` (the same rows, faster where it applies);
* ``fmu``: :func:`fjedr.fmi.cosim.cosim` of the study's controller and plant FMUs per
  job, the sampled plant and controller parameters set as FMU start values.
* ``native``: :func:`fjedr.build.native.engine.native_summary` per job (the C loop engine,
  summary only); a job it does not run (not a FAT controller, a URDF arm) runs per job.

The chunk's :class:`Presets` read each preset file once and build each FAT parameter set once.

A record: sample id and name, controller label, the sampled values, status
(``ok``/``violation``/``failed``/``timeout``), reason, the run's summary, engine,
wall time.  A run that raises is a ``failed`` record with the exception text,
never an error of the task.
"""
from __future__ import annotations

import time
from pathlib import Path

from ..errors import RunError
from ..core.params import ParamError
from .study import Sample, Study, sample_controller_overrides, sample_plant, sample_x0
from ..core.acceptance import violations
from ..core.controller import FatController
from ..core.fat_params import FatParams, load_controller
from ..core.integrate import Integrator
from ..core.plant import Plant, RunawayError
from ..core.presets import make_controller, preset_table
from ..fmi.cosim import cosim
from ..fmi.ssp import fmu_parameter_values
from ..sim.batch import BatchTimeout, batch_key, run_grouped, simulate_batch
from ..sim.loop import simulate
from ..build.native.engine import native_summary, params_supported

__all__ = ["run_chunk", "build_controller", "Presets", "RunTimeout"]


class RunTimeout(RunError, TimeoutError):
    """A run passed the study's per-run timeout."""


class _Deadline:
    """A controller that raises :class:`RunTimeout` once ``time.perf_counter()`` passes ``deadline``."""

    def __init__(self, ctrl, deadline: float, timeout: float):
        self._ctrl, self._deadline, self._timeout = ctrl, deadline, timeout

    def step(self, t, *args, **kwargs):
        if time.perf_counter() > self._deadline:
            raise RunTimeout(f"run passed the per-run timeout of {self._timeout:g} s at t = {t:g} s")
        return self._ctrl.step(t, *args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._ctrl, name)


class Presets:
    """The controllers of one chunk: each preset file read once, each FAT parameter set built once.

    A set is shared by the runs whose plant has the same ``r`` and ``u_max`` (what a FAT preset takes
    from the plant) and whose sampled gains are the same; :class:`FatParams` is immutable.
    """

    def __init__(self, study: Study):
        self.study = study
        self._tables: dict = {}
        self._fat: dict = {}
        self._gains_sampled = any(d.quantity.startswith("controller.") for d in study.dims) or any(
            q.startswith("controller.") for _, vals in study.cases for q in vals)

    def fat_params(self, label: str, plant, sample: Sample) -> FatParams | None:
        """The FAT parameters of controller ``label`` for one sample's plant and gains; None: not a FAT controller."""
        study = self.study
        spec = dict(study.controllers)[label]
        key = (spec, plant.name)
        if key not in self._tables:
            self._tables[key] = preset_table(spec, plant)
        path, data, kind = self._tables[key]
        if self._gains_sampled and kind != "fat":
            raise ParamError(study.source, "uncertain.quantity", "controller.*",
                             f"controller quantities apply to FAT controllers; {label!r} is not one")
        if kind != "fat":
            return None
        overrides = {}
        if self._gains_sampled:
            defaults = {f.name: f.default for f in FatParams.__dataclass_fields__.values()}
            overrides = sample_controller_overrides(study, sample, {**defaults, **data})
        fat_key = (key, plant.n, repr(plant.joint.r), repr(plant.joint.u_max), repr(overrides))
        p = self._fat.get(fat_key)
        if p is None:
            p = self._fat[fat_key] = load_controller({**data, **overrides}, plant.n, r=plant.joint.r,
                                                     u_max=plant.joint.u_max, file=path)
        return p


def build_controller(study: Study, label: str, plant, sample: Sample, presets: Presets | None = None):
    """The controller ``label`` of the study for one sample's plant, with the sample's gain overrides.

    ``presets``: the chunk's :class:`Presets` (default: a new one, reading the preset file).
    """
    p = (presets or Presets(study)).fat_params(label, plant, sample)
    if p is None:   # baseline, lqg: built by their preset as in fjedr simulate
        return make_controller(dict(study.controllers)[label], plant, study.ts, delay=study.delay)[0]
    return FatController(p, plant.n, study.ts)


def _record(study: Study, sample: Sample, label: str, engine: str) -> dict:
    return {"sample": sample.id, "sample_name": sample.name, "controller": label, "sampled": sample.values,
            "engine": engine}


def _finish(study: Study, rec: dict, summary: dict, t0: float) -> dict:
    bad = violations(summary, study.relax)
    rec.update(status="violation" if bad else "ok", reason="; ".join(bad), summary=summary,
               wall_time_s=time.perf_counter() - t0)
    return rec


def _failed(rec: dict, exc: BaseException, t0: float) -> dict:
    """A run that raised: ``timeout``, ``violation`` for a runaway (the loop diverged), else ``failed``."""

    status = ("timeout" if isinstance(exc, TimeoutError) else "violation" if isinstance(exc, RunawayError)
              else "failed")
    rec.update(status=status, reason=f"{type(exc).__name__}: {exc}", summary=None,
               wall_time_s=time.perf_counter() - t0)
    return rec


def _run_perrun(study: Study, sample: Sample, label: str, engine: str = "perrun",
                presets: Presets | None = None) -> dict:
    t0 = time.perf_counter()
    rec = _record(study, sample, label, engine)
    presets = presets or Presets(study)
    try:
        plant = sample_plant(study, sample)
        params = presets.fat_params(label, plant, sample) if engine == "native" else None
        if params is not None and params_supported(plant, params) is None:
            # one C call per run: the per-run timeout cannot interrupt it (a 20 s run takes milliseconds);
            # no controller object and no result table, only the summary a record keeps
            summary = native_summary(plant, params, stop_time=study.stop_time, ts=study.ts,
                                     x0=sample_x0(study, sample), delay=study.delay)
        else:
            ctrl = _Deadline(build_controller(study, label, plant, sample, presets), t0 + study.timeout,
                             study.timeout)
            if engine == "fmu":
                res = _cosim(study, plant, ctrl, sample_x0(study, sample))
            else:
                rec["engine"] = "perrun"
                res = simulate(plant, ctrl, stop_time=study.stop_time, ts=study.ts, x0=sample_x0(study, sample),
                               delay=study.delay)
            summary = res.summary
    except Exception as exc:  # recorded, not fatal: the campaign goes on
        return _failed(rec, exc, t0)
    return _finish(study, rec, summary, t0)


_FMU_CHECKED: set = set()


def _cosim(study: Study, plant, ctrl, x0):
    """One run through the study's FMUs (``plant.fmu``, ``plant.controller_fmu``), parameters as start values."""

    if not study.plant_fmu or not study.controller_fmu:
        raise ParamError(study.source, "plant.fmu", study.plant_fmu,
                         "engine = 'fmu' needs plant.fmu and plant.controller_fmu (built by fjedr build-fmu)")
    if not hasattr(ctrl.params, "Kb_hat"):
        raise ParamError(study.source, "controllers", type(ctrl.params).__name__,
                         "the FMU engine runs the FAT controller FMU; use the in-process engines for the baseline and lqg")
    ctrl_p = {"Ts": study.ts, **fmu_parameter_values(ctrl.params)}
    plant_p = {"Ts": study.ts}
    for prefix, table in (("joint.", plant.joint), ("measurement.", plant.measurement),
                          ("disturbance.", plant.disturbance)):
        plant_p.update(fmu_parameter_values(table, prefix))
    if plant.kind != "urdf":
        plant_p.update(fmu_parameter_values(plant.rigid, "rigid."))
    if x0 is not None:
        raise ParamError(study.source, "uncertain.quantity", "initial.theta",
                         "is not supported by the FMU engine (use the in-process engines)")
    order = "jacobi" if study.delay else "gauss-seidel"
    kwargs = {"port_map": study.port_map} if study.port_map else {}
    base = Path(study.source).parent
    fmus = [str(p if Path(p).is_absolute() else base / p) for p in (study.controller_fmu, study.plant_fmu)]
    return cosim(fmus[0], fmus[1], stop_time=study.stop_time, step=study.ts, order=order,
                 parameters={"controller": ctrl_p, "plant": plant_p}, plant_params=plant, **kwargs)


def _run_batched(study: Study, jobs: list, deadline: float, presets: Presets) -> list[dict]:
    members: dict[int, tuple] = {}
    keys = []
    for i, (sample, label) in enumerate(jobs):
        try:
            plant = sample_plant(study, sample)
            ctrl = build_controller(study, label, plant, sample, presets)
            integ = Integrator(Plant(plant)) if plant.kind == "single_link" else None
            keys.append(batch_key(plant, ctrl, study.ts, study.delay, integ))
            members[i] = (plant, ctrl, sample_x0(study, sample), integ)
        except Exception:
            keys.append(None)

    def group(idx: list[int]) -> list[dict]:
        t0 = time.perf_counter()
        try:
            results = simulate_batch([members[i][0] for i in idx], [members[i][1] for i in idx], study.stop_time,
                                     study.ts, x0s=[members[i][2] for i in idx], delay=study.delay, deadline=deadline,
                                     integrators=[members[i][3] for i in idx])
        except BatchTimeout as exc:
            return [_failed(_record(study, *jobs[i], "batch"), exc, t0) for i in idx]
        per_run = (time.perf_counter() - t0) / len(idx)
        records = []
        for i, res in zip(idx, results):
            if res is None:                 # diverged: the per-run loop gives its exact record
                records.append(_run_perrun(study, *jobs[i], presets=presets))
            else:
                rec = _finish(study, _record(study, *jobs[i], "batch"), res.summary, time.perf_counter())
                rec["wall_time_s"] = per_run
                records.append(rec)
        return records

    return run_grouped(keys, lambda i: _run_perrun(study, *jobs[i], presets=presets), group)


def run_chunk(study: Study, jobs: list[tuple[Sample, str]], engine: str) -> list[dict]:
    """Run a chunk of (sample, controller label) jobs with ``engine``; one record per job, in order."""
    presets = Presets(study)
    if engine in ("batch", "auto"):
        return _run_batched(study, jobs, time.perf_counter() + study.timeout, presets)
    return [_run_perrun(study, sample, label, engine, presets) for sample, label in jobs]
