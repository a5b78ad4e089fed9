"""Study descriptions of campaigns: what to run, what is uncertain, how it is sampled (TOML).

A study names a plant, the controllers to compare, the run settings and the
uncertain quantities with their distributions; :func:`load_study` reads and
validates one (every problem is one :class:`~fjedr.core.params.ParamError`: file, key,
value, rule), :meth:`Study.samples` draws the sample table (deterministic for the
seed), :func:`sample_plant` / :func:`sample_controller_overrides` /
:func:`sample_x0` turn one sample into the objects a run needs.  The format is
documented in ``docs/campaigns.md``; shipped examples are in ``models/studies/``.

Sampling (``sampling``):

* ``montecarlo``: random sample i (1-based) is drawn from its own generator
  ``numpy.random.default_rng(seed + i - 1)``, one uniform number per dimension in
  the order of the ``[[uncertain]]`` entries (per joint within an entry).  So a
  sample does not depend on how many are drawn (a campaign can be extended), and
  a relative-uniform study over :data:`fjedr.core.params.PERTURBED_JOINT_KEYS` and the
  rigid parameters reproduces :func:`fjedr.core.params.perturb_plant` of seed
  ``seed + i - 1`` exactly (the robustness study of the command-line flags).
* ``lhs``: Latin hypercube of ``samples`` points from ``default_rng(seed)``: per
  dimension, one point in each of ``samples`` equal strata of the unit interval,
  strata shuffled independently.
* ``grid``: the Cartesian product of every dimension's ``levels`` (or ``points``
  values spread evenly, in log space for ``loguniform``), for gain sweeps.

Every number u in [0, 1) is mapped to a value by the inverse distribution
function: ``uniform`` low + (high - low) u; ``loguniform`` low (high/low)^u;
``normal`` the inverse normal CDF (truncated to [low, high] when given);
``choice`` the entry floor(u * len(values)).  ``relative = true`` makes the value
a factor on the nominal value (for ``disturbance.amplitude``: a share of the
smallest u_max).  Before any run, both ends of every distribution's support are
applied to the nominal plant and validated: a study whose sampled plants could
have a negative stiffness (``rel = 2``) is rejected with the rule.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..core.params import (MODELS_DIR, PERTURBED_JOINT_KEYS, JointParams, ParamError, load_toml, plant_from_dict,
                     resolve_model_file, shipped_plant_models)
from ..core.controller import FatParams
from ..core.limits import MAX_STUDY_SAMPLES, check_at_most
from ..core.presets import CONTROLLER_NAMES, controller_file

__all__ = ["Dimension", "Study", "Sample", "load_study", "study_from_table", "robustness_study", "check_sample_count",
           "sample_plant", "sample_controller_overrides", "sample_x0", "controller_quantities", "SAMPLINGS", "DISTRIBUTIONS",
           "ENGINES", "STUDIES_DIR"]

STUDIES_DIR = MODELS_DIR / "studies"
"""Shipped study files."""

SAMPLINGS = ("montecarlo", "lhs", "grid")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice")
ENGINES = ("auto", "batch", "perrun", "fmu", "native")
"""auto: the batched engine where it applies (:func:`fjedr.sim.batch.batch_key`), else perrun; native: the C loop
(:mod:`fjedr.build.native.engine`) where it applies (FAT on a closed-form plant), else perrun."""

_SCALAR_QUANTITIES = {
    "measurement.quantum": "nonnegative", "measurement.quantum_m": "nonnegative",
    "measurement.noise_std": "nonnegative",
    "disturbance.amplitude": "finite", "disturbance.frequency": "nonnegative", "disturbance.t0": "nonnegative",
    "disturbance.kind": "text", "payload": "nonnegative",
}
"""Plant quantities other than joint.* and rigid.*, with the rule of their values."""


# --------------------------------------------------------------------------- dimensions
@dataclasses.dataclass(frozen=True)
class Dimension:
    """One scalar uncertain quantity: its name in the results (``joint.K[1]``) and its distribution."""

    name: str
    quantity: str
    joint: int | None
    """0-based joint index for per-joint quantities; None: every joint the same value (or a scalar)."""
    dist: str
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    values: tuple = ()
    points: int | None = None
    relative: bool = False
    distance: float | None = None
    """Payload only: distance of the point mass from the joint axis (m)."""

    def value(self, u: float):
        """The value for a number u in [0, 1) (module docstring)."""
        if self.dist == "uniform":
            return self.low + (self.high - self.low) * u
        if self.dist == "loguniform":
            return float(math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low))))
        if self.dist == "normal":
            from scipy.special import ndtr, ndtri

            a = 0.0 if self.low is None else float(ndtr((self.low - self.mean) / self.std))
            b = 1.0 if self.high is None else float(ndtr((self.high - self.mean) / self.std))
            p = min(max(a + u * (b - a), 1e-300), 1.0 - 1e-16)
            return float(self.mean + self.std * ndtri(p))
        return self.values[min(int(u * len(self.values)), len(self.values) - 1)]

    def levels(self) -> list:
        """The grid levels of this dimension."""
        if self.values:
            return list(self.values)
        if self.dist == "loguniform":
            return [float(v) for v in np.geomspace(self.low, self.high, self.points)]
        return [float(v) for v in np.linspace(self.low, self.high, self.points)]

    def support(self) -> list:
        """The extreme values it can take (for validation against the parameter's rule)."""
        if self.dist == "choice" or self.values:
            return list(self.values)
        lo = -math.inf if self.low is None else self.low
        hi = math.inf if self.high is None else self.high
        return [lo, hi]


@dataclasses.dataclass(frozen=True)
class Sample:
    """One point of the study: an id (row key), a name, and the value of every dimension set."""

    id: int
    name: str
    values: dict


@dataclasses.dataclass(frozen=True)
class Study:
    """A validated study description (see the module docstring and docs/campaigns.md)."""

    name: str
    source: str
    plant_table: dict
    plant_file: str
    controllers: tuple
    """((label, spec), ...): spec is baseline, paper, a file path (fat presets resolved to their file)."""
    dims: tuple = ()
    cases: tuple = ()
    """((name, {quantity: value}), ...): fixed scenarios run besides the sampled ones."""
    sampling: str = "montecarlo"
    samples_count: int = 0
    seed: int = 1
    nominal: bool = True
    stop_time: float = 20.0
    ts: float = 0.01
    delay: int = 0
    engine: str = "auto"
    timeout: float = 600.0
    relax: float = 1.0
    description: str = ""
    plant_fmu: str | None = None
    controller_fmu: str | None = None
    port_map: dict | None = None

    @property
    def plant(self):
        """The nominal plant (:class:`~fjedr.core.params.PlantParams`)."""
        return plant_from_dict(self.plant_table, file=self.plant_file)

    def samples(self) -> list[Sample]:
        """The sample table: nominal (id 0) if asked, the fixed cases, then the sampled points."""
        out = []
        if self.nominal:
            out.append(Sample(0, "nominal", {}))
        for name, values in self.cases:
            out.append(Sample(len(out), name, dict(values)))
        for name, values in self._drawn():
            out.append(Sample(len(out), name, values))
        return out

    def _drawn(self):
        dims = self.dims
        if not dims:
            return []
        if self.sampling == "grid":
            combos = itertools.product(*(d.levels() for d in dims))
            return [(f"grid_{i + 1}", dict(zip((d.name for d in dims), c))) for i, c in enumerate(combos)]
        n = self.samples_count
        if self.sampling == "montecarlo":
            rows = []
            for i in range(n):
                rng = np.random.default_rng(self.seed + i)
                rows.append((f"mc_{self.seed + i}", {d.name: d.value(float(rng.random())) for d in dims}))
            return rows
        rng = np.random.default_rng(self.seed)
        U = np.empty((n, len(dims)))
        for j in range(len(dims)):
            U[:, j] = (rng.permutation(n) + rng.random(n)) / n
        return [(f"lhs_{i + 1}", {d.name: d.value(float(U[i, j])) for j, d in enumerate(dims)}) for i in range(n)]

    def fingerprint(self) -> str:
        """A hash of everything that decides the rows (not engine, timeout, name; not the Monte-Carlo count,
        since a Monte-Carlo sample does not depend on it: such a study can be extended in its folder)."""
        skip = {"engine", "timeout", "description", "source", "name"}
        if self.sampling == "montecarlo":
            skip.add("samples_count")
        key = {k: v for k, v in dataclasses.asdict(self).items() if k not in skip}
        return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- applying a sample
def _set_quantity(table: dict, quantity: str, joint: int | None, n: int, value, relative: bool,
                  distance: float | None = None) -> None:
    """Write one sampled value into a plant table (as read from TOML), in place."""
    if quantity == "payload":
        _add_payload(table, float(value), distance)
        return
    section, key = quantity.split(".", 1)
    tab = table.setdefault(section, {})
    if section == "joint":
        cur = list(tab[key])
        for j in (range(n) if joint is None else (joint,)):
            cur[j] = cur[j] * value if relative else value
        tab[key] = cur
    elif quantity == "disturbance.amplitude" and relative:
        tab[key] = float(value) * min(table["joint"]["u_max"])
    else:
        tab[key] = tab.get(key, 0.0) * value if relative and section == "rigid" else value


def _add_payload(table: dict, m_p: float, distance: float | None) -> None:
    """A point mass m_p (kg) on the last link at ``distance`` (m) from its joint: m, lc, I updated.

    New centre of mass by the lever rule, inertia about it by the parallel-axis theorem.
    Default distance: twice the centre-of-mass distance (the tip of a uniform bar).
    """
    rigid = table["rigid"]
    m, lc, I = (("m", "lc", "I") if rigid["kind"] == "single_link" else ("m2", "lc2", "I2"))
    m0, c0, i0 = rigid[m], rigid[lc], rigid[I]
    d = 2.0 * c0 if distance is None else distance
    m1 = m0 + m_p
    c1 = (m0 * c0 + m_p * d) / m1
    rigid[m], rigid[lc], rigid[I] = m1, c1, i0 + m0 * (c0 - c1) ** 2 + m_p * (d - c1) ** 2


def _dims_by_name(study: Study) -> dict:
    return {d.name: d for d in study.dims}


def sample_plant(study: Study, sample: Sample):
    """The plant of one sample: the nominal table with the sample's plant quantities applied, validated."""
    table = copy.deepcopy(study.plant_table)
    n = table["n"]
    dims = _dims_by_name(study)
    for name, value in sample.values.items():
        d = dims.get(name)
        if d is None:       # a fixed case: "quantity" or "quantity[j]" with absolute values
            quantity, joint = _split_joint(name)
            relative, distance = False, None
        else:
            quantity, joint, relative, distance = d.quantity, d.joint, d.relative, d.distance
        if quantity.startswith(("controller.", "initial.")):
            continue
        _set_quantity(table, quantity, joint, n, value, relative, distance)
    return plant_from_dict(table, file=study.plant_file)


def sample_controller_overrides(study: Study, sample: Sample, base: Mapping[str, Any]) -> dict:
    """FAT parameter overrides of one sample (``controller.K_D`` etc.), relative to the table ``base``."""
    dims = _dims_by_name(study)
    n = study.plant_table["n"]
    out: dict = {}
    for name, value in sample.values.items():
        d = dims.get(name)
        quantity, joint = (d.quantity, d.joint) if d else _split_joint(name)
        if not quantity.startswith("controller."):
            continue
        key = quantity.split(".", 1)[1]
        cur = out.get(key, base.get(key))
        if controller_quantities().get(key) == "scalar":
            out[key] = float(cur) * value if d is not None and d.relative else float(value)
            continue
        vec = list(np.broadcast_to(np.asarray(cur, float), (n,)))
        for j in (range(n) if joint is None else (joint,)):
            vec[j] = vec[j] * value if d is not None and d.relative else value
        out[key] = [float(v) for v in vec]
    return out


def sample_x0(study: Study, sample: Sample):
    """Initial state of one sample (None: at rest, theta = 0): ``initial.theta`` sets theta(0) = r theta_m(0)."""
    dims = _dims_by_name(study)
    n = study.plant_table["n"]
    theta0 = np.zeros(n)
    touched = False
    for name, value in sample.values.items():
        d = dims.get(name)
        quantity, joint = (d.quantity, d.joint) if d else _split_joint(name)
        if quantity != "initial.theta":
            continue
        touched = True
        for j in (range(n) if joint is None else (joint,)):
            theta0[j] = value
    if not touched:
        return None
    r = np.asarray(study.plant_table["joint"]["r"], float)
    z = np.zeros(n)
    return np.concatenate((theta0, z, theta0 / r, z, z))


def _split_joint(name: str):
    """``joint.K[2]`` -> ("joint.K", 1); ``payload`` -> ("payload", None)."""
    if name.endswith("]") and "[" in name:
        base, idx = name[:-1].split("[", 1)
        return base, int(idx) - 1
    return name, None


# --------------------------------------------------------------------------- loading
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
    if q in _SCALAR_QUANTITIES or q == "initial.theta":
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


def controller_quantities() -> dict:
    """``{FAT key: "joint" | "scalar"}``: the numeric FatParams fields a study may sample (``controller.<key>``).

    Per-joint gains (a vector broadcast from a scalar) and the scalar filter time
    constants (``tau_v``, ``tau_md``, ``tau_eta``, ...); not the structure (beta, omega)
    nor the text settings.
    """
    out = {}
    for f in dataclasses.fields(FatParams):
        if f.metadata.get("vector") == "broadcast":
            out[f.name] = "joint"
        elif f.type in (float, "float") and f.name.startswith("tau_"):
            out[f.name] = "scalar"
    return out


def _check_support(file, study: Study, i_of: dict) -> None:
    """Apply both ends of every plant dimension's support to the nominal plant; its rules must hold."""
    for d in study.dims:
        if d.quantity.startswith(("controller.", "initial.")):
            continue
        for v in d.support():
            if isinstance(v, float) and not math.isfinite(v):
                rule = _SCALAR_QUANTITIES.get(d.quantity, "positive")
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
            _check_quantity(file, f"case[{i}].set", _split_joint(q)[0], plant)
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
