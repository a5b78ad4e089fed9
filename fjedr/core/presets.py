"""Controller presets: from a ``--controller`` value to a ready controller.

``NAME`` is one of

* ``baseline``: the P-PI cascade with ``models/<plant>.baseline.toml`` (defaults if absent);
* ``fat``: the FAT controller with the tuned model-free preset ``models/<plant>.fat.toml``
  (zero initial weights);
* ``fat_priors``: the comparison preset whose initial weights come from the nominal model,
  ``models/<plant>.fat_priors.toml`` (single_link_rig, two_link_planar, arm3);
* ``paper``: the FAT controller with the paper's gains, ``models/fat_paper.toml``;
* ``lqg``: the model-based peer, a discrete LQG designed from the nominal plant file,
  ``models/<plant>.lqg.toml`` (:mod:`fjedr.core.lqg`, docs/lqg.md);
* a path to a TOML file whose ``controller`` key says ``"fat"`` (default), ``"baseline"`` or ``"lqg"``.
"""
from __future__ import annotations

from pathlib import Path

from .params import MODELS_DIR, ParamError, PlantParams, load_toml
from .lqg import load_lqg, nominal_plant
from .lqg_controller import LqgController
from .baseline import BaselineController, load_baseline
from .controller import FatController
from .fat_params import load_controller

__all__ = ["controller_file", "make_controller", "preset_table", "preset_file", "PAPER_PRESET", "CONTROLLER_NAMES"]

CONTROLLER_NAMES = ("baseline", "fat", "fat_priors", "paper", "lqg")


PAPER_PRESET = MODELS_DIR / "fat_paper.toml"
"""The FAT preset with the paper's gains (eqs. 39-40)."""


def preset_file(plant_name: str, kind: str = "fat") -> Path | None:
    """The shipped preset ``models/<plant_name>.<kind>.toml`` (kind: fat, fat_priors, baseline), None if there is none.

    The one place a plant's preset is looked up (the CLI's ``--controller``, the controller FMU's
    defaults, the SSP loops).
    """
    p = MODELS_DIR / f"{plant_name}.{kind}.toml"
    return p if p.exists() else None


def controller_file(spec: str, plant: PlantParams) -> Path | None:
    """The preset file a controller spec refers to (None: built-in defaults)."""
    if spec == "baseline":
        return preset_file(plant.name, spec)
    if spec in ("fat", "fat_priors", "lqg"):
        p = preset_file(plant.name, spec)
        if p is None:
            what = "LQG preset" if spec == "lqg" else f"tuned FAT preset {spec!r}"
            raise ParamError(MODELS_DIR / f"{plant.name}.{spec}.toml", "<file>", spec,
                             f"no {what} for plant {plant.name!r}")
        return p
    if spec == "paper":
        return PAPER_PRESET
    p = Path(spec)
    if not p.exists():
        raise ParamError(spec, "--controller", spec,
                         f"must be one of {list(CONTROLLER_NAMES)} or an existing TOML file")
    return p


def preset_table(spec: str, plant: PlantParams) -> tuple[Path | None, dict, str]:
    """(file, its table without the ``controller`` key, kind) of a controller spec; kind: "fat", "baseline", "lqg".

    The one place a spec's kind is decided: the file's ``controller`` key, else the spec's name.
    """
    path = controller_file(spec, plant)
    data = load_toml(path) if path else {}
    return path, data, data.pop("controller", {"baseline": "baseline", "lqg": "lqg"}.get(spec, "fat"))


def make_controller(spec: str, plant: PlantParams, ts: float, delay: int | None = None):
    """Build the controller named by ``spec`` for ``plant`` at sample time ``ts``.

    ``delay``: the loop delay (samples) of the run, if known; the model-based ``lqg``
    designs for it (its preset's ``delay`` otherwise), the other controllers ignore it.
    Returns ``(controller, label, kind)`` where kind is "fat", "baseline" or "lqg".
    """
    path, data, kind = preset_table(spec, plant)
    label = spec if spec in CONTROLLER_NAMES else Path(spec).stem
    if kind == "baseline":
        p = load_baseline(data, plant.n, file=path)
        return BaselineController(p, plant.n, ts, plant.joint.r, plant.joint.u_max), label, kind
    if kind == "fat":
        p = load_controller(data, plant.n, r=plant.joint.r, u_max=plant.joint.u_max, file=path)
        return FatController(p, plant.n, ts), label, kind
    if kind == "lqg":
        p = load_lqg(data, plant.n, file=path)
        nominal = nominal_plant(p, plant.n, file=path)
        return LqgController(p, plant.n, ts, plant.joint.r, plant.joint.u_max, nominal, delay=delay), label, kind
    raise ParamError(path, "controller", kind, 'must be "fat", "baseline" or "lqg"')
