"""The study file format: read and validate a study TOML file into a :class:`~fjedr.campaign.study.Study`.

:func:`load_study` reads a file (or a shipped study by name), :func:`study_from_table` validates a
table (every problem is one :class:`~fjedr.core.params.ParamError`: file, key, value, rule; both
ends of every distribution's support are applied to the nominal plant before any run),
:func:`robustness_study` builds the study of the command-line flags. The format is documented in
``docs/campaigns.md``.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Mapping

from ..core.limits import MAX_STUDY_SAMPLES, check_at_most
from ..core.params import (PERTURBED_JOINT_KEYS, JointParams, ParamError, load_toml, plant_from_dict, resolve_model_file,
                           shipped_plant_models)
from ..core.presets import CONTROLLER_NAMES, controller_file
from .study import (DISTRIBUTIONS, ENGINES, SAMPLINGS, SCALAR_QUANTITIES, STUDIES_DIR, Dimension, Sample, Study,
                    controller_quantities, sample_plant, split_joint)

__all__ = ["load_study", "study_from_table", "robustness_study", "check_sample_count"]

SAMPLES_REASON = "the sample table is drawn in memory before the first run: fjedr.core.limits.MAX_STUDY_SAMPLES"


def check_sample_count(source, key: str, count: int) -> int:
    """``count`` if at most :data:`fjedr.core.limits.MAX_STUDY_SAMPLES`, else one :class:`LimitError` naming ``key``."""
    check_at_most(source, key, count, MAX_STUDY_SAMPLES, SAMPLES_REASON)
    return count


def load_study(path: str | Path) -> Study:
    """Read and validate a study TOML file (a path, or the name of a file in ``models/studies/``)."""
    p = Path(path)
    if not p.exists() and (STUDIES_DIR / f"{path}.toml").exists():
        p = STUDIES_DIR / f"{path}.toml"
    if not p.exists():
        shipped = sorted(q.stem for q in STUDIES_DIR.glob("*.toml"))
        raise ParamError(path, "<file>", str(path),
                         f"no such study file and no shipped study of that name (shipped: {', '.join(shipped)})")
    return study_from_table(load_toml(p), file=p)


_TOP_KEYS = {"name", "description", "seed", "sampling", "samples", "nominal", "plant", "controllers", "run",
             "uncertain", "case"}
_RUN_KEYS = {"stop_time": "positive", "ts": "positive", "delay": "int", "engine": "text", "timeout": "positive",
             "relax": "positive"}
_DIM_KEYS = {"quantity", "dist", "low", "high", "mean", "std", "values", "points", "relative", "rel", "joint",
             "distance"}


def _number(file, key, value, rule: str = "finite") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(file, key, value, "must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(file, key, value, "must be a finite number (NaN and inf are not allowed)")
    if rule == "positive" and not v > 0:
        raise ParamError(file, key, value, "must be > 0")
    if rule == "nonnegative" and not v >= 0:
        raise ParamError(file, key, value, "must be >= 0")
    return v


def _integer(file, key, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ParamError(file, key, value, f"must be an integer >= {low}")
    return int(value)


def _table(file, key, value) -> dict:
    if not isinstance(value, Mapping):
        raise ParamError(file, key, value, "must be a table")
    return dict(value)


def _unknown(file, prefix: str, data: Mapping, allowed) -> None:
    for k in data:
        if k not in allowed:
            raise ParamError(file, prefix + k, data[k], f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _relpath(base: Path, value: str) -> str:
    p = Path(value)
    return str(p if p.is_absolute() or p.exists() else (base / p))


def _plant_source(file, base: Path, plant: Mapping):
    """(table, file) of the nominal plant: ``model`` is a shipped name or a file relative to the study."""
    _unknown(file, "plant.", plant, {"model", "fmu", "controller_fmu", "port_map"})
    model = plant.get("model")
    if not isinstance(model, str) or not model:
        raise ParamError(file, "plant.model", model, "must be a shipped model name or a plant TOML file")
    cand = Path(_relpath(base, model))
    path = cand if cand.exists() else resolve_model_file(model, known=shipped_plant_models)
    return load_toml(path), str(path)


def _controllers(file, base: Path, raw, plant) -> tuple:
    if isinstance(raw, list):
        raw = {str(s) if s in CONTROLLER_NAMES else Path(str(s)).stem: s for s in raw}
    raw = _table(file, "controllers", raw)
    if not raw:
        raise ParamError(file, "controllers", raw, "must name at least one controller")
    out = []
    for label, spec in raw.items():
        if not isinstance(spec, str):
            raise ParamError(file, f"controllers.{label}", spec,
                             "must be baseline | fat | fat_priors | paper | lqg | a TOML file")
        spec = spec if spec in CONTROLLER_NAMES else _relpath(base, spec)
        try:
            resolved = controller_file(spec, plant)
        except ParamError as exc:
            raise ParamError(file, f"controllers.{label}", spec, exc.rule) from None
        # a plant's own preset (fat, fat_priors) is resolved to its file once, for every sampled plant
        out.append((label, str(resolved) if spec in ("fat", "fat_priors") else spec))
    return tuple(out)


def _dimensions(file, i: int, entry: Mapping, plant) -> list[Dimension]:
    pre = f"uncertain[{i}]."
    _unknown(file, pre, entry, _DIM_KEYS)
    quantities = entry.get("quantity")
    quantities = [quantities] if isinstance(quantities, str) else quantities
    if not isinstance(quantities, list) or not quantities or not all(isinstance(q, str) for q in quantities):
        raise ParamError(file, pre + "quantity", entry.get("quantity"), "must be a quantity name or a list of them "
                         "(joint.<key>, rigid.<key>, payload, measurement.quantum, measurement.noise_std, "
                         "disturbance.<key>, initial.theta, controller.<FAT key>)")
    rel = entry.get("rel")
    dist = entry.get("dist", "uniform" if rel is not None else None)
    if dist not in DISTRIBUTIONS:
        raise ParamError(file, pre + "dist", dist, f"must be one of {list(DISTRIBUTIONS)}")
    spec: dict = {"dist": dist, "relative": entry.get("relative", rel is not None)}
    if not isinstance(spec["relative"], bool):
        raise ParamError(file, pre + "relative", spec["relative"], "must be true or false")
    if rel is not None:
        r = _number(file, pre + "rel", rel, "nonnegative")
        if not r < 1:
            raise ParamError(file, pre + "rel", rel, "must be < 1: the factor 1 - rel must stay > 0 "
                             "(stiffness, inertia, resistance ... cannot become zero or negative)")
        spec.update(low=1.0 - r, high=1.0 + r, relative=True)
    for k in ("low", "high", "mean", "std", "distance"):
        if k in entry:
            spec[k] = _number(file, pre + k, entry[k], "positive" if k in ("std",) else "finite")
    if "values" in entry:
        vals = entry["values"]
        if not isinstance(vals, list) or not vals:
            raise ParamError(file, pre + "values", vals, "must be a non-empty list")
        spec["values"] = tuple(vals)
    if "points" in entry:
        spec["points"] = _integer(file, pre + "points", entry["points"], 2)
    need = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("mean", "std"),
            "choice": ("values",)}[dist]
    for k in need:
        if k not in spec:
            raise ParamError(file, pre + k, None, f"missing: dist = {dist!r} needs {' and '.join(need)}")
    if dist in ("uniform", "loguniform") and not spec["low"] < spec["high"]:
        raise ParamError(file, pre + "high", spec["high"], f"must be > low = {spec['low']}")
    if dist == "loguniform" and not spec["low"] > 0:
        raise ParamError(file, pre + "low", spec["low"], "must be > 0 for dist = 'loguniform'")
    joint = entry.get("joint")
    if joint is not None and joint != "all":
        joint = _integer(file, pre + "joint", joint, 1)
        if joint > plant.n:
            raise ParamError(file, pre + "joint", joint, f"must be <= n = {plant.n}")
    out = []
    for q in quantities:
        _check_quantity(file, pre + "quantity", q, plant)
        scalar = q.startswith("controller.") and controller_quantities().get(q.split(".", 1)[1]) == "scalar"
        per_joint = (q.startswith(("joint.", "initial.", "controller.")) and not scalar and plant.n > 1
                     and joint is None)
        joints = range(plant.n) if per_joint else [None if joint in (None, "all") else joint - 1]
        for j in joints:
            name = q if j is None else f"{q}[{j + 1}]"
            out.append(Dimension(name=name, quantity=q, joint=j, **spec))
    return out


def _check_quantity(file, key, q: str, plant) -> None:
    if q in SCALAR_QUANTITIES or q == "initial.theta":
        if q == "payload" and plant.kind == "urdf":
            raise ParamError(file, key, q, "payload needs a closed-form rigid model (single_link, planar_2link)")
        return
    section, _, name = q.partition(".")
    if section == "joint" and name in {f.name for f in dataclasses.fields(JointParams)}:
        return
    if section == "rigid" and plant.kind != "urdf" and name in {f.name for f in dataclasses.fields(plant.rigid)}:
        return
    if section == "controller" and name:
        fields = controller_quantities()
        if name in fields:
            return
        raise ParamError(file, key, q, f"controller quantities are the FAT gains and filter constants: "
                         f"{', '.join(sorted(fields))}")
    raise ParamError(file, key, q, "unknown quantity (joint.<key>, rigid.<key> of a closed-form model, payload, "
                     "measurement.quantum, measurement.noise_std, disturbance.<key>, initial.theta, controller.<key>)")


def _check_support(file, study: Study, i_of: dict) -> None:
    """Apply both ends of every plant dimension's support to the nominal plant; its rules must hold."""
    for d in study.dims:
        if d.quantity.startswith(("controller.", "initial.")):
            continue
        for v in d.support():
            if isinstance(v, float) and not math.isfinite(v):
                rule = SCALAR_QUANTITIES.get(d.quantity, "positive")
                if d.quantity.startswith("joint.") or rule != "finite":
                    raise ParamError(file, f"uncertain[{i_of[d.name]}].dist", d.dist,
                                     f"{d.name} must stay in its range ({rule}): give the normal distribution "
                                     "finite bounds low/high, or use uniform or loguniform")
                continue
            probe = Sample(0, "probe", {d.name: v})
            try:
                sample_plant(study, probe)
            except ParamError as exc:
                raise ParamError(file, f"uncertain[{i_of[d.name]}]", {d.name: v},
                                 f"this end of the distribution gives {exc.key} = {exc.value!r}: {exc.rule}") from None
            except (TypeError, KeyError, ValueError) as exc:
                raise ParamError(file, f"uncertain[{i_of[d.name]}]", {d.name: v}, f"cannot be applied: {exc}") from None


def study_from_table(data: Mapping, file=None, base: Path | None = None) -> Study:
    """Validate a study table (as read from TOML); paths are relative to the file's folder."""
    file = str(file or "<study>")
    base = Path(file).parent if base is None else base
    data = _table(file, "<root>", data)
    _unknown(file, "", data, _TOP_KEYS)
    plant_raw = _table(file, "plant", data.get("plant", {}))
    plant_table, plant_file = _plant_source(file, base, plant_raw)
    plant = plant_from_dict(plant_table, file=plant_file)
    settings = _run_settings(file, _table(file, "run", data.get("run", {})))
    sampling = data.get("sampling", "montecarlo")
    if sampling not in SAMPLINGS:
        raise ParamError(file, "sampling", sampling, f"must be one of {list(SAMPLINGS)}")
    seed = _integer(file, "seed", data.get("seed", 1), 0)
    nominal = data.get("nominal", True)
    if not isinstance(nominal, bool):
        raise ParamError(file, "nominal", nominal, "must be true or false")
    dims, i_of = _uncertain(file, data.get("uncertain", []), plant)
    count = _study_sample_count(file, data, sampling, dims, i_of)
    cases = _cases(file, data.get("case", []), plant)
    desc = data.get("description", "")
    name = data.get("name", Path(file).stem)
    if not isinstance(name, str) or not isinstance(desc, str):
        raise ParamError(file, "name", name, "name and description must be strings")
    study = Study(name=name, source=file, plant_table=plant_table, plant_file=plant_file,
                  controllers=_controllers(file, base, data.get("controllers", ["fat"]), plant), dims=tuple(dims),
                  cases=tuple(cases), sampling=sampling, samples_count=count, seed=seed, nominal=nominal,
                  description=desc, plant_fmu=plant_raw.get("fmu"), controller_fmu=plant_raw.get("controller_fmu"),
                  port_map=plant_raw.get("port_map"), **settings)
    _check_support(file, study, i_of)
    for i, (cname, values) in enumerate(cases):
        try:
            sample_plant(study, Sample(0, cname, values))
        except ParamError as exc:
            raise ParamError(file, f"case[{i}].set", values, f"gives {exc.key} = {exc.value!r}: {exc.rule}") from None
    return study


def _run_settings(file: str, run: dict) -> dict:
    """The ``[run]`` table checked: delay, engine and the numbers; stop_time a whole number of samples."""
    _unknown(file, "run.", run, _RUN_KEYS)
    settings: dict = {}
    for k, rule in _RUN_KEYS.items():
        if k not in run:
            continue
        if k == "delay":
            v = run[k]
            if v not in (0, 1) or isinstance(v, bool):
                raise ParamError(file, "run.delay", v, "must be 0 or 1 sample")
            settings[k] = int(v)
        elif k == "engine":
            if run[k] not in ENGINES:
                raise ParamError(file, "run.engine", run[k], f"must be one of {list(ENGINES)}")
            settings[k] = run[k]
        else:
            settings[k] = _number(file, f"run.{k}", run[k], rule)
    stop, ts = settings.get("stop_time", 20.0), settings.get("ts", 0.01)
    steps = round(stop / ts)
    if steps < 1 or not math.isclose(steps * ts, stop, rel_tol=1e-9, abs_tol=1e-12):
        raise ParamError(file, "run.stop_time", stop, f"must be a whole number of samples ts = {ts} s")
    return settings


def _uncertain(file: str, raw_dims, plant) -> tuple[list, dict]:
    """The uncertain quantities of the ``[[uncertain]]`` entries, and the entry each comes from."""
    if not isinstance(raw_dims, list):
        raise ParamError(file, "uncertain", raw_dims, "must be an array of tables ([[uncertain]])")
    dims, i_of = [], {}
    for i, entry in enumerate(raw_dims):
        for d in _dimensions(file, i, _table(file, f"uncertain[{i}]", entry), plant):
            if d.name in i_of:
                raise ParamError(file, f"uncertain[{i}].quantity", d.name, "is already uncertain in an earlier entry")
            dims.append(d)
            i_of[d.name] = i
    return dims, i_of


def _study_sample_count(file: str, data: dict, sampling: str, dims: list, i_of: dict) -> int:
    """The number of samples: the grid's size (every quantity with levels) or ``samples`` (Monte Carlo, LHS)."""
    if sampling != "grid":
        count = check_sample_count(file, "samples", _integer(file, "samples", data.get("samples", 0), 0))
        if count and not dims:
            raise ParamError(file, "samples", count, "needs at least one [[uncertain]] quantity to sample")
        return count
    if "samples" in data:
        raise ParamError(file, "samples", data["samples"], "must not be set with sampling = 'grid' "
                         "(the grid's size is the product of the levels)")
    for d in dims:
        if not d.values and d.points is None:
            raise ParamError(file, f"uncertain[{i_of[d.name]}].points", None,
                             "sampling = 'grid' needs points (or values) for every uncertain quantity")
    for d in dims:
        if not d.values:
            check_at_most(file, f"uncertain[{i_of[d.name]}].points", d.points, MAX_STUDY_SAMPLES, SAMPLES_REASON)
    count = math.prod(len(d.values) or d.points for d in dims) if dims else 0
    check_at_most(file, "samples", count, MAX_STUDY_SAMPLES, "the grid's size, the product of its levels; "
                  + SAMPLES_REASON)
    return count


def _cases(file: str, raw_cases, plant) -> list[tuple[str, dict]]:
    """The named ``[[case]]`` entries: (name, the quantities they set)."""
    cases = []
    for i, case in enumerate(raw_cases):
        case = _table(file, f"case[{i}]", case)
        _unknown(file, f"case[{i}].", case, {"name", "set"})
        name = case.get("name")
        if not isinstance(name, str) or not name or name == "nominal":
            raise ParamError(file, f"case[{i}].name", name, "must be a non-empty name other than 'nominal'")
        values = _table(file, f"case[{i}].set", case.get("set", {}))
        for q in values:
            _check_quantity(file, f"case[{i}].set", split_joint(q)[0], plant)
        cases.append((name, values))
    return cases


def robustness_study(plant_spec: str = "single_link_rig", controller: str = "fat", samples: int = 20,
                     rel: float = 0.2, disturbance: float = 0.1, seed: int = 1, stop_time: float = 20.0,
                     ts: float = 0.01, relax: float = 2.0, delay: int = 0) -> Study:
    """The robustness study of the command-line flags (``fjedr campaign --plant ... --rel ...``).

    Nominal plant, ``samples`` plants with every uncertain parameter scaled by
    U(1 - rel, 1 + rel) (equal to :func:`fjedr.core.params.perturb_plant` of seeds seed ..
    seed + samples - 1), and the nominal plant with a constant disturbance of
    ``disturbance`` times u_max (none if 0); ``delay`` samples of command delay (0 or 1).
    Invalid values raise the flag's ParamError.
    """
    for flag, value, rule in (("--rel", rel, "nonnegative"), ("--disturbance", disturbance, "nonnegative")):
        _number(flag, flag, value, rule)
    _integer("--seed", "--seed", seed, 0)
    check_sample_count("--samples", "--samples", samples)
    if not rel < 1:
        raise ParamError("--rel", "--rel", rel, "must be < 1: the factor 1 - rel must stay > 0 (stiffness, "
                         "inertia, resistance ... cannot become zero or negative)")
    path = Path(_relpath(Path.cwd(), plant_spec))
    path = path if path.exists() else resolve_model_file(plant_spec, known=shipped_plant_models)
    plant = plant_from_dict(load_toml(path), file=path)
    quantities = [f"joint.{k}" for k in PERTURBED_JOINT_KEYS]
    if plant.kind != "urdf":
        quantities += [f"rigid.{f.name}" for f in dataclasses.fields(plant.rigid) if f.name != "g0"]
    table: dict = {"name": f"robustness_{plant.name}", "seed": seed, "samples": samples, "sampling": "montecarlo",
                   "plant": {"model": str(path)}, "controllers": [controller],
                   "run": {"stop_time": stop_time, "ts": ts, "relax": relax, "delay": delay}}
    if samples:
        table["uncertain"] = [{"quantity": quantities, "rel": rel}]
    if disturbance > 0:
        amp = float(disturbance * min(plant.joint.u_max))
        table["case"] = [{"name": f"disturbance_{amp:g}V",
                          "set": {"disturbance.kind": "constant", "disturbance.amplitude": amp}}]
    if rel == 0 and samples:
        table["uncertain"] = [{"quantity": quantities, "dist": "choice", "values": [1.0], "relative": True}]
    return study_from_table(table, file="<command line>", base=Path.cwd())
