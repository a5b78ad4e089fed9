"""Study descriptions of campaigns: what to run, what is uncertain, how it is sampled.

A study names a plant, the controllers to compare, the run settings and the
uncertain quantities with their distributions; :func:`fjedr.campaign.study_file.load_study`
reads and validates one from TOML (every problem is one :class:`~fjedr.core.params.ParamError`:
file, key, value, rule), :meth:`Study.samples` draws the sample table (deterministic for the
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
from typing import Any, Mapping

import numpy as np

from ..core.fat_params import FatParams
from ..core.params import MODELS_DIR, joint_vector, plant_from_dict

__all__ = ["Dimension", "Study", "Sample", "sample_plant", "sample_controller_overrides", "sample_x0",
           "controller_quantities", "split_joint", "SAMPLINGS", "DISTRIBUTIONS", "ENGINES", "STUDIES_DIR",
           "SCALAR_QUANTITIES"]

STUDIES_DIR = MODELS_DIR / "studies"
"""Shipped study files."""

SAMPLINGS = ("montecarlo", "lhs", "grid")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice")
ENGINES = ("auto", "batch", "perrun", "fmu", "native")
"""auto: the batched engine where it applies (:func:`fjedr.sim.batch.batch_key`), else perrun; native: the C loop
(:mod:`fjedr.build.native.engine`) where it applies (FAT on a closed-form plant or a serial URDF chain), else perrun."""

SCALAR_QUANTITIES = {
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
            quantity, joint = split_joint(name)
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
        quantity, joint = (d.quantity, d.joint) if d else split_joint(name)
        if not quantity.startswith("controller."):
            continue
        key = quantity.split(".", 1)[1]
        cur = out.get(key, base.get(key))
        if controller_quantities().get(key) == "scalar":
            out[key] = float(cur) * value if d is not None and d.relative else float(value)
            continue
        vec = list(joint_vector(cur, n))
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
        quantity, joint = (d.quantity, d.joint) if d else split_joint(name)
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


def split_joint(name: str):
    """``joint.K[2]`` -> ("joint.K", 1); ``payload`` -> ("payload", None)."""
    if name.endswith("]") and "[" in name:
        base, idx = name[:-1].split("[", 1)
        return base, int(idx) - 1
    return name, None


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
