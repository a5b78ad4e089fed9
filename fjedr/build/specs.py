"""What is built: one :class:`FmuSpec` per FMU (the controller for each joint count, the plant per model).

The controller FMU's defaults come from the tuned preset of the plant with that many joints
(:func:`controller_defaults`, the preset lookup of :func:`fjedr.core.presets.preset_file`), the
plant FMU's from its model file (:func:`plant_defaults`).
"""
from __future__ import annotations

import dataclasses
import re

from ..core.params import MODELS_DIR, ParamError, load_plant, load_toml, shipped_plant_models
from ..core.resources import shipped_dir
from ..core.fat_params import load_controller
from ..core.presets import PAPER_PRESET, preset_file

__all__ = ["FmuSpec", "fmu_specs", "controller_defaults", "plant_defaults", "plant_models", "FMU_SRC",
           "DEFAULT_EXPERIMENT", "CONTROLLER_N", "TS_DEFAULT"]

FMU_SRC = shipped_dir("fmu_src")
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.01"}
CONTROLLER_N = (1, 2, 3)
TS_DEFAULT = 0.01
_N_PLANT = {1: "single_link_rig", 2: "two_link_planar", 3: "arm3"}
"""The plant whose r and u_max (and tuned preset, if any) give the defaults of the controller FMU with n joints."""
_REQUIREMENTS = ("numpy>=1.24", "scipy>=1.10")


# --------------------------------------------------------------------------- what to build
@dataclasses.dataclass
class FmuSpec:
    """One FMU to build."""

    name: str                 # file stem and modelIdentifier, e.g. fjedr_controller_n1
    kind: str                 # "controller" or "plant"
    class_name: str           # generated class, unique per FMU
    attrs: dict               # class attributes of the generated subclass
    requirements: tuple
    source: str               # where the defaults came from (documentation)

    @property
    def base(self) -> tuple[str, str]:
        return ("fjedr_fmu_controller", "ControllerSlave") if self.kind == "controller" else \
            ("fjedr_fmu_plant", "PlantSlave")


plant_models = shipped_plant_models
"""The models that get a plant FMU: :func:`fjedr.core.params.shipped_plant_models`."""


def _tuplist(x):
    if isinstance(x, dict):
        return {k: _tuplist(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_tuplist(v) for v in x]
    return x


def controller_defaults(n: int):
    """Default FAT parameters of the controller FMU with ``n`` joints, and where they came from.

    The tuned preset of the plant with n joints (``models/<plant>.fat.toml``) if it
    exists, else the tuned single-link preset broadcast to n joints, else
    ``models/fat_paper.toml``, else the paper's values (the FatParams defaults).
    r and u_max come from the plant with n joints unless its own preset sets them.
    """

    plant_name = _N_PLANT.get(n) or next(m for m in plant_models() if load_plant(m).n == n)
    plant = load_plant(plant_name)
    table, source, path = {}, "the paper's values (FatParams defaults)", None
    for p in (preset_file(plant_name), preset_file("single_link_rig"), PAPER_PRESET):
        if p is None or not p.exists():
            continue
        data = dict(load_toml(p))
        if data.pop("controller", "fat") != "fat":
            continue
        table, source, path = data, f"models/{p.name}", p
        if not p.name.startswith(plant_name + "."):
            table.pop("r", None)
            table.pop("u_max", None)
        break
    if n > 1:  # a single-link preset may spell scalars as one-element lists
        def collapse(d):
            return {k: (collapse(v) if isinstance(v, dict) else v[0] if isinstance(v, list) and len(v) == 1 else v)
                    for k, v in d.items()}
        table = collapse(table)
    params = load_controller(table, n, r=plant.joint.r, u_max=plant.joint.u_max, file=path)
    return params, f"{source}; r, u_max of models/{plant_name}.toml unless set there"


def plant_defaults(stem: str) -> dict:
    """Validated parameter table of ``models/<stem>.toml`` (URDF path kept relative to models/)."""
    path = MODELS_DIR / f"{stem}.toml"
    p = load_plant(path)
    rigid = {"kind": p.kind, **dataclasses.asdict(p.rigid)}
    if p.kind == "urdf":
        rel = load_toml(path)["rigid"]["urdf"]
        if not (MODELS_DIR / rel).resolve().is_relative_to(MODELS_DIR.resolve()):
            raise ParamError(path, "rigid.urdf", rel, "must lie inside models/ to be bundled into the FMU")
        rigid["urdf"] = rel
    return _tuplist({"name": p.name, "description": p.description, "n": p.n, "rigid": rigid,
                     "joint": dataclasses.asdict(p.joint), "measurement": dataclasses.asdict(p.measurement),
                     "disturbance": dataclasses.asdict(p.disturbance)})


def _camel(name: str) -> str:
    return "".join(part[:1].upper() + part[1:] for part in re.split(r"[^0-9A-Za-z]+", name) if part)


def fmu_specs(n_values=CONTROLLER_N, models=None) -> list[FmuSpec]:
    """Specs of the controller FMUs for ``n_values`` and the plant FMUs of ``models`` (default: all)."""
    specs = []
    for n in n_values:
        params, source = controller_defaults(n)
        name = f"fjedr_controller_n{n}"
        defaults = _tuplist(dataclasses.asdict(params))
        specs.append(FmuSpec(
            name, "controller", _camel(name),
            {"N": n, "BETA": int(params.beta), "TS": TS_DEFAULT, "PRESET": source, "DEFAULTS": defaults,
             "DESCRIPTION": f"FAT robust adaptive voltage controller for {n} flexible joint(s) (beta = "
                            f"{params.beta}); defaults: {source}"},
            _REQUIREMENTS, source))
    for stem in (plant_models() if models is None else models):
        d = plant_defaults(stem)
        name = f"fjedr_plant_{stem}"
        reqs = _REQUIREMENTS + (("pin>=3.0",) if d["rigid"]["kind"] == "urdf" else ())
        specs.append(FmuSpec(
            name, "plant", _camel(name),
            {"N": d["n"], "KIND": d["rigid"]["kind"], "MODEL_FILE": f"{stem}.toml", "TS": TS_DEFAULT,
             "DEFAULTS": d, "DESCRIPTION": f"FJEDR plant {stem}: {d['description']}"},
            reqs, f"models/{stem}.toml"))
    return specs
