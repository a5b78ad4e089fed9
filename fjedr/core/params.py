"""Typed parameter sets, TOML loading and validation.

Every parameter set is a frozen dataclass whose fields carry a unit, a doc string
and a validation rule in their metadata (see :func:`param`).  Files are TOML under
``models/``.  Any problem raises a single :class:`ParamError` whose message names
the file, the key, the value and the violated rule, e.g.::

    models/bad.toml: joint.K = [-1.0]: must be > 0 (joint stiffness, N*m/rad)

The command line prints exactly that line on stderr and exits with code 2.
"""
from __future__ import annotations

import dataclasses
import math
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..errors import ParamError
from .resources import MODELS_DIR  # shipped plants and presets; re-exported
from .limits import FIELD_MAX, LimitError, MAGNITUDE_BOUNDED, MAX_PARAM_FILE_BYTES, magnitude_violation
from .safezip import inside

__all__ = [
    "ParamError",
    "joint_vector",
    "param",
    "table",
    "from_mapping",
    "load_toml",
    "JointParams",
    "SingleLinkParams",
    "Planar2LinkParams",
    "UrdfParams",
    "MeasurementParams",
    "DisturbanceParams",
    "PlantParams",
    "load_plant",
    "resolve_model_file",
    "shipped_plant_models",
    "MODELS_DIR",
]


# --------------------------------------------------------------------------- fields
def param(unit: str, doc: str, *, rule: str = "finite", vector: bool = False,
          default: Any = dataclasses.MISSING, choices: tuple[str, ...] | None = None):
    """A dataclass field with unit, doc and validation rule.

    Parameters
    ----------
    unit : str
        SI unit of the value ("" for dimensionless, "-" for text).
    doc : str
        One line saying what the value is.
    rule : {"finite", "positive", "nonnegative", "text", "int>=1", "bool", "path"}
        Validation rule.  ``positive`` means every entry > 0.
    vector : bool or "broadcast"
        If true the value is a per-joint vector of length n (stored as a tuple);
        ``"broadcast"`` also accepts a scalar, repeated for every joint.
    default : optional
        Default value; without it the key is required in the file.
    choices : tuple of str, optional
        Allowed values for ``rule="text"``.
    """
    meta = {"unit": unit, "doc": doc, "rule": rule, "vector": vector, "choices": choices}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def table(cls, doc: str):
    """A dataclass field holding a nested parameter table of type ``cls`` (TOML sub-table)."""
    meta = {"unit": "-", "doc": doc, "rule": "table", "vector": False, "choices": None, "cls": cls}
    return dataclasses.field(default_factory=cls, metadata=meta)


_RULE_TEXT = {
    "finite": "must be a finite number",
    "positive": "must be > 0",
    "nonnegative": "must be >= 0",
    "int>=1": "must be an integer >= 1",
}


def _violation(x: Any, rule: str) -> str | None:
    """None if ``x`` satisfies ``rule``, else the rule text to report."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return "must be a number" if rule != "int>=1" else _RULE_TEXT[rule]
    if rule == "int>=1":
        return None if isinstance(x, int) and x >= 1 else _RULE_TEXT[rule]
    if not math.isfinite(x):
        return "must be a finite number (NaN and inf are not allowed)"
    if rule == "positive" and not x > 0:
        return _RULE_TEXT[rule]
    if rule == "nonnegative" and not x >= 0:
        return _RULE_TEXT[rule]
    return None


def _bounded_violation(cls_name: str, x: Any, rule: str) -> str | None:
    """:func:`_violation`, then, for the classes of :data:`fjedr.core.limits.MAGNITUDE_BOUNDED`, the magnitude rule."""
    bad = _violation(x, rule)
    if bad is None and cls_name in MAGNITUDE_BOUNDED and rule in ("finite", "positive", "nonnegative"):
        bad = magnitude_violation(float(x), rule)
    return bad


def _convert(cls_name: str, f: dataclasses.Field, raw: Any, n: int | None, file, key: str):
    meta = f.metadata
    rule = meta["rule"]
    if rule == "table":
        return from_mapping(meta["cls"], raw, file=file, prefix=key + ".", n=n)
    what = f" ({meta['doc']}, {meta['unit']})" if meta["unit"] not in ("", "-") else f" ({meta['doc']})"
    if rule == "text":
        if not isinstance(raw, str):
            raise ParamError(file, key, raw, "must be a string" + what)
        if meta["choices"] and raw not in meta["choices"]:
            raise ParamError(file, key, raw, f"must be one of {list(meta['choices'])}")
        return raw
    if rule == "bool":
        if not isinstance(raw, bool):
            raise ParamError(file, key, raw, "must be true or false" + what)
        return raw
    if rule == "path":
        if not isinstance(raw, str):
            raise ParamError(file, key, raw, "must be a file path string" + what)
        return raw
    if meta["vector"] == "broadcast" and not isinstance(raw, (list, tuple)):
        bad = _bounded_violation(cls_name, raw, rule)
        if bad:
            raise ParamError(file, key, raw, bad + what)
        return (float(raw),) * (n or 1)
    if meta["vector"]:
        if not isinstance(raw, (list, tuple)):
            raise ParamError(file, key, raw, f"must be a list of {n} numbers, one per joint" + what)
        if n is not None and len(raw) != n:
            raise ParamError(file, key, raw, f"must have length n = {n} (one entry per joint), got {len(raw)}")
        for x in raw:
            bad = _bounded_violation(cls_name, x, rule)
            if bad:
                raise ParamError(file, key, raw, "every entry " + bad + what)
        return tuple(float(x) for x in raw)
    bad = _bounded_violation(cls_name, raw, rule)
    if bad:
        raise ParamError(file, key, raw, bad + what)

    limit = FIELD_MAX.get(f"{cls_name}.{f.name}")
    if limit is not None and raw > limit:
        raise LimitError(file, key, raw, f"exceeds the limit of {limit}{what}")
    return int(raw) if rule == "int>=1" else float(raw)


def from_mapping(cls, data: Mapping[str, Any], *, file=None, prefix: str = "", n: int | None = None):
    """Build the frozen dataclass ``cls`` from a TOML table, validating every key.

    Unknown keys, missing keys, wrong types, wrong vector lengths, NaN/Inf and
    rule violations each raise one :class:`ParamError`.
    """
    if not isinstance(data, Mapping):
        raise ParamError(file, prefix.rstrip(".") or "<root>", data, "must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            raise ParamError(file, prefix + key, data[key],
                             f"unknown key (allowed: {', '.join(sorted(fields))})")
    values = {}
    for name, f in fields.items():
        key = prefix + name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:  # type: ignore[misc]
                raise ParamError(file, key, None, f"missing required key ({f.metadata['doc']}, {f.metadata['unit']})")
            if f.metadata.get("rule") == "table":
                values[name] = from_mapping(f.metadata["cls"], {}, file=file, prefix=key + ".", n=n)
            elif f.metadata.get("vector") == "broadcast":
                values[name] = _convert(cls.__name__, f, f.default, n, file, key)
            continue
        values[name] = _convert(cls.__name__, f, data[name], n, file, key)
    return cls(**values)


def load_toml(path: str | Path) -> dict:
    """Read a TOML file; any problem with the file becomes a :class:`ParamError`.

    Refused: a missing file, a directory or device (``/dev/zero``), a file over
    :data:`fjedr.core.limits.MAX_PARAM_FILE_BYTES`, invalid UTF-8, invalid TOML and nesting
    too deep for the parser (a 20000-deep array).
    """

    path = Path(path)
    try:
        if path.is_dir():
            raise IsADirectoryError(path)
        if path.exists() and not path.is_file():  # a device or a FIFO: opening may block, reading never end
            raise ParamError(path, "<file>", str(path), "is not a regular file")
        with open(path, "rb") as fh:
            data = fh.read(MAX_PARAM_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ParamError(path, "<file>", str(path), "file not found") from None
    except IsADirectoryError:
        raise ParamError(path, "<file>", str(path), "is a directory, not a TOML file") from None
    except OSError as exc:
        raise ParamError(path, "<file>", str(path), f"cannot be read: {exc.strerror or exc}") from None
    if len(data) > MAX_PARAM_FILE_BYTES:
        raise ParamError(path, "<file>", str(path), f"is larger than {MAX_PARAM_FILE_BYTES} bytes "
                         "(the limit for a parameter file)")
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ParamError(path, "<file>", str(path), f"is not valid UTF-8 (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParamError(path, "<file>", str(path), f"invalid TOML: {exc}") from None
    except RecursionError:
        raise ParamError(path, "<file>", str(path), "invalid TOML: arrays or tables nested too deeply") from None


def resolve_model_file(name_or_path: str | Path, suffix: str = ".toml", known=None) -> Path:
    """A path as given if it exists, else ``models/<name><suffix>``.

    ``known``: a callable giving the shipped names to list when neither exists
    (default: every ``models/*<suffix>`` without a second dot in its stem).
    """
    if not isinstance(name_or_path, (str, Path)) or not str(name_or_path).strip():
        raise ParamError(None, "<file>", name_or_path, "must name a file or a shipped model (got an empty name)")
    p = Path(name_or_path)
    if p.exists():
        return p
    cand = MODELS_DIR / f"{name_or_path}{suffix}"
    if cand.exists():
        return cand
    known = known() if known else sorted(q.stem for q in MODELS_DIR.glob(f"*{suffix}") if "." not in q.stem)
    raise ParamError(name_or_path, "<file>", str(name_or_path),
                     f"no such file and no shipped model of that name (shipped: {', '.join(known)})")


# --------------------------------------------------------------------------- plant
@dataclasses.dataclass(frozen=True)
class JointParams:
    """Actuator, transmission and electrical parameters of eqs. (1)-(3), per joint.

    The motor side quantities (J, B, Km, Kb, theta_m) are those of the paper's
    eq. (2)-(3); ``r`` maps them to the link side: the spring twist is
    ``r*theta_m - theta``.  With r = 1 the motor quantities are referred to the
    gearbox output.
    """

    K: tuple = param("N*m/rad", "joint (spring) stiffness", rule="positive", vector=True)
    J: tuple = param("kg*m^2", "motor inertia (motor side of r)", rule="positive", vector=True)
    B: tuple = param("N*m*s/rad", "motor viscous damping", rule="nonnegative", vector=True)
    r: tuple = param("", "transmission ratio: spring twist = r*theta_m - theta", rule="positive", vector=True)
    Km: tuple = param("N*m/A", "torque constant (motor side of r)", rule="positive", vector=True)
    Kb: tuple = param("V*s/rad", "back-EMF constant", rule="positive", vector=True)
    La: tuple = param("H", "armature inductance", rule="positive", vector=True)
    Ra: tuple = param("ohm", "armature resistance", rule="positive", vector=True)
    u_max: tuple = param("V", "amplifier voltage limit, eq. (4)", rule="positive", vector=True)


@dataclasses.dataclass(frozen=True)
class SingleLinkParams:
    """One rigid link on a horizontal axis; theta = 0 hangs straight down."""

    m: float = param("kg", "link mass", rule="positive")
    lc: float = param("m", "distance from joint axis to link centre of mass", rule="nonnegative")
    I: float = param("kg*m^2", "link inertia about its centre of mass", rule="nonnegative")
    g0: float = param("m/s^2", "gravitational acceleration (0 for a horizontal plane)", rule="nonnegative",
                      default=9.81)


@dataclasses.dataclass(frozen=True)
class Planar2LinkParams:
    """Two links in a vertical plane; theta = 0 hangs straight down, theta[2] relative."""

    m1: float = param("kg", "mass of link 1", rule="positive")
    m2: float = param("kg", "mass of link 2", rule="positive")
    l1: float = param("m", "length of link 1 (joint 1 to joint 2)", rule="positive")
    lc1: float = param("m", "joint 1 to centre of mass of link 1", rule="nonnegative")
    lc2: float = param("m", "joint 2 to centre of mass of link 2", rule="nonnegative")
    I1: float = param("kg*m^2", "inertia of link 1 about its centre of mass", rule="positive")
    I2: float = param("kg*m^2", "inertia of link 2 about its centre of mass", rule="positive")
    g0: float = param("m/s^2", "gravitational acceleration", rule="nonnegative", default=9.81)


@dataclasses.dataclass(frozen=True)
class UrdfParams:
    """A serial arm from a URDF file; D, C, g computed by Pinocchio."""

    urdf: str = param("-", "URDF file, relative to the TOML file and inside its folder", rule="path")
    g0: float = param("m/s^2", "gravitational acceleration along -z", rule="nonnegative", default=9.81)


@dataclasses.dataclass(frozen=True)
class MeasurementParams:
    """Angle sensors: one on each link (theta), one on each motor (theta_m, motor side of r)."""

    noise_std: float = param("rad", "white noise standard deviation on measured angles", rule="nonnegative",
                             default=0.0)
    quantum: float = param("rad", "quantisation step of the link angle sensor (0 = none)", rule="nonnegative",
                           default=0.0)
    quantum_m: float = param("rad", "quantisation step of the motor angle sensor, motor side of r (0 = none)",
                             rule="nonnegative", default=0.0)
    seed: int = param("", "noise seed", rule="int>=1", default=1)


@dataclasses.dataclass(frozen=True)
class DisturbanceParams:
    """Voltage disturbance phi(t) of eq. (3), per joint (same shape on every joint)."""

    kind: str = param("-", "disturbance shape", rule="text", default="none",
                      choices=("none", "constant", "sinusoid", "step", "noise"))
    amplitude: float = param("V", "amplitude (constant value, sine amplitude, step height, noise std)",
                             default=0.0)
    frequency: float = param("Hz", "sine frequency, or noise bandwidth", rule="nonnegative", default=1.0)
    t0: float = param("s", "step time", rule="nonnegative", default=0.0)
    seed: int = param("", "noise seed", rule="int>=1", default=1)


RIGID_KINDS = {"single_link": SingleLinkParams, "planar_2link": Planar2LinkParams, "urdf": UrdfParams}


@dataclasses.dataclass(frozen=True)
class PlantParams:
    """A complete FJEDR plant: rigid-body part, joint/motor/electrical part, sensors, disturbance."""

    name: str
    n: int
    kind: str
    rigid: Any
    joint: JointParams
    measurement: MeasurementParams = MeasurementParams()
    disturbance: DisturbanceParams = DisturbanceParams()
    description: str = ""
    source: str = ""

    def vec(self, key: str) -> np.ndarray:
        """Per-joint parameter ``key`` of :class:`JointParams` as an array."""
        return np.asarray(getattr(self.joint, key), dtype=float)


def joint_vector(x, n: int) -> np.ndarray:
    """A per-joint value (scalar or sequence) as a new float array of shape (n,), a scalar broadcast."""
    return np.array(np.broadcast_to(np.asarray(x, float), (n,)))


def plant_from_dict(data: Mapping[str, Any], file=None) -> PlantParams:
    """Validate a plant table (as read from TOML) into :class:`PlantParams`."""
    allowed = {"name", "description", "n", "rigid", "joint", "measurement", "disturbance"}
    for key in data:
        if key not in allowed:
            raise ParamError(file, key, data[key], f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in ("name", "n", "rigid", "joint"):
        if key not in data:
            raise ParamError(file, key, None, "missing required key")
    name = data["name"]
    if not isinstance(name, str) or not name.isidentifier():
        raise ParamError(file, "name", name, "must be an identifier-like string (letters, digits, _)")
    n = data["n"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ParamError(file, "n", n, "must be an integer >= 1 (number of joints)")
    rigid_tab = data["rigid"]
    if not isinstance(rigid_tab, Mapping):
        raise ParamError(file, "rigid", rigid_tab, "must be a table")
    kind = rigid_tab.get("kind")
    if not isinstance(kind, str) or kind not in RIGID_KINDS:
        raise ParamError(file, "rigid.kind", kind, f"must be one of {list(RIGID_KINDS)}")
    expected_n = {"single_link": 1, "planar_2link": 2}.get(kind)
    if expected_n is not None and n != expected_n:
        raise ParamError(file, "n", n, f"rigid.kind = {kind!r} has {expected_n} joint(s)")
    rigid = from_mapping(RIGID_KINDS[kind], {k: v for k, v in rigid_tab.items() if k != "kind"},
                         file=file, prefix="rigid.")
    if kind == "single_link" and not 0 < _inertia_about_axis(rigid) < math.inf:
        raise ParamError(file, "rigid.I", rigid.I, "the link inertia about the axis I + m lc^2 must be > 0 and "
                         f"finite (here m = {rigid.m!r} kg, lc = {rigid.lc!r} m)")
    if kind == "urdf":
        base = Path(file).parent if file else Path.cwd()
        urdf_path = inside(base, rigid.urdf, str(file or "<params>"), "rigid.urdf")  # no absolute path, no '..'
        if not urdf_path.exists():
            raise ParamError(file, "rigid.urdf", rigid.urdf, f"file not found (looked at {urdf_path})")
        if not urdf_path.is_file() or urdf_path.stat().st_size > MAX_PARAM_FILE_BYTES:
            raise ParamError(file, "rigid.urdf", rigid.urdf, f"must be a regular file of at most "
                             f"{MAX_PARAM_FILE_BYTES} bytes ({urdf_path})")
        rigid = dataclasses.replace(rigid, urdf=str(urdf_path))
    joint = from_mapping(JointParams, data["joint"], file=file, prefix="joint.", n=n)
    meas = from_mapping(MeasurementParams, data.get("measurement", {}), file=file, prefix="measurement.")
    dist = from_mapping(DisturbanceParams, data.get("disturbance", {}), file=file, prefix="disturbance.")
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ParamError(file, "description", desc, "must be a string")
    return PlantParams(name=name, n=n, kind=kind, rigid=rigid, joint=joint, measurement=meas,
                       disturbance=dist, description=desc, source=str(file or ""))


def _inertia_about_axis(p: SingleLinkParams) -> float:
    """I + m lc^2 in kg*m^2, computed as :class:`fjedr.core.rigid.SingleLink` does (inf where that overflows)."""
    try:
        return p.I + p.m * p.lc ** 2
    except OverflowError:
        return math.inf


def load_plant(name_or_path: str | Path) -> PlantParams:
    """Load and validate a plant file: a path, or the name of a shipped model in ``models/``."""
    path = resolve_model_file(name_or_path, known=shipped_plant_models)
    return plant_from_dict(load_toml(path), file=path)


def shipped_plant_models() -> list[str]:
    """Stems of every ``models/*.toml`` that has a ``[rigid]`` table (plants, not controller presets)."""
    return [p.stem for p in sorted(MODELS_DIR.glob("*.toml")) if "rigid" in load_toml(p)]


# --------------------------------------------------------------------------- perturbation
PERTURBED_JOINT_KEYS = ("K", "J", "B", "Km", "Kb", "La", "Ra")
"""Joint parameters a robustness study varies; r and u_max (gear ratio, amplifier limit) are known."""


def perturb_plant(p: PlantParams, rel: float, seed: int) -> PlantParams:
    """A copy of ``p`` with every uncertain physical parameter scaled by U(1 - rel, 1 + rel).

    Joint parameters: :data:`PERTURBED_JOINT_KEYS`, independently per joint.  Rigid-body
    parameters of the closed-form models (masses, lengths, inertias; not g0) likewise;
    a URDF arm's rigid part is left as it is.  Deterministic for a given ``seed``.
    """
    rng = np.random.default_rng(seed)

    def scale(x):
        return tuple(float(v) for v in np.asarray(x, float) * rng.uniform(1 - rel, 1 + rel, np.size(x)))

    joint = dataclasses.replace(p.joint, **{k: scale(getattr(p.joint, k)) for k in PERTURBED_JOINT_KEYS})
    rigid = p.rigid
    if p.kind != "urdf":
        rigid = dataclasses.replace(rigid, **{f.name: scale(getattr(rigid, f.name))[0]
                                               for f in dataclasses.fields(rigid) if f.name != "g0"})
    return dataclasses.replace(p, joint=joint, rigid=rigid, name=f"{p.name}_perturbed_{seed}")
