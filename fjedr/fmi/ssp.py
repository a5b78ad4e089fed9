"""SSP system structures of the closed loops: read, generate, pack.

A closed loop is described the FMI world's standard way, by an SSP 1.0
``SystemStructure.ssd``: two components (``controller`` and ``plant``), the scalar
connections between them, optional parameter bindings (start values applied
before initialisation) and a default experiment.  One file per default loop is
shipped in ``models/ssp/<loop>.ssd``; its component sources are
``resources/<fmu file>``, so that :func:`pack_ssp` can zip it with the built FMUs
into ``build/fmu/fjedr_loop_<loop>.ssp``, the archive libcosim (and other SSP
tools) load directly.

The shipped files are generated, not hand-edited: :func:`loop_system` derives them
from the FMUs' modelDescription.xml, and ``python -m fjedr.fmi.ssp_tool`` rewrites them
(the tests check that the shipped files equal what the FMUs imply).  The SSD data model,
reading and writing are in :mod:`fjedr.fmi.ssd`, the container FMU description in
:mod:`fjedr.fmi.container`; this module wires the loops and their parameter bindings.

Default loops (:data:`LOOPS`): the controller FMU with one joint per plant joint,
``fjedr_controller_n<k>.fmu``, against ``fjedr_plant_<model>.fmu``.
Connections, per joint i: plant ``theta[i]`` -> controller ``theta[i]``, plant
``theta_m[i]`` -> controller ``theta_m[i]`` (the measured angles), controller
``u[i]`` -> plant ``u[i]`` (the command).  The controller estimates the link rate
itself (its optional ``dtheta[i]`` input stays unconnected, as in
``fjedr.sim.loop.simulate(velocity_measured=False)``).
"""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Mapping

from ..build.fmu_build import controller_defaults
from ..core.fat_params import load_controller
from ..core.params import MODELS_DIR, load_plant
from ..core.presets import preset_file
from .container import container_description  # re-exported: the loop as one container FMU
from .ssd import (OSP_NS, SSC_NS, SSD_NS, SSV_NS, Component, Connection, SspError, SystemStructure, pack_ssp,
                  read_ssd, ssd_text, write_ssd)  # re-exported: the SSD data model and its I/O

__all__ = [
    "SSD_NS", "SSC_NS", "SSV_NS", "OSP_NS",
    "Connection", "Component", "SystemStructure", "SspError",
    "LOOPS", "SSP_DIR", "CONTROLLER", "PLANT",
    "read_ssd", "write_ssd", "ssd_text", "pack_ssp", "loop_system", "shipped_ssd", "loop_fmu_names",
    "build_loop_ssp", "container_description", "model_variables", "fmu_parameter_values", "bindings_for",
    "loop_controller_params", "default_loop_system",
]

SSP_DIR = MODELS_DIR / "ssp"
"""Shipped system structures, ``models/ssp/<loop>.ssd``."""

CONTROLLER, PLANT = "controller", "plant"
"""Component names of the two FMUs of a loop."""

LOOPS: dict[str, int] = {
    "single_link_rig": 1,
    "quanser_rotflex": 1,
    "two_link_planar": 2,
    "arm3": 3,
}
"""Default loops: plant model name -> number of joints (= controller FMU size).
``single_link_rig`` is the paper's case."""



# ----------------------------------------------------------------------------------------------- loops
def loop_fmu_names(loop: str) -> tuple[str, str]:
    """File names (controller, plant) of the FMUs of a default loop."""
    if loop not in LOOPS:
        raise SspError(f"unknown loop {loop!r}: the default loops are {', '.join(LOOPS)}")
    return f"fjedr_controller_n{LOOPS[loop]}.fmu", f"fjedr_plant_{loop}.fmu"


def shipped_ssd(loop: str) -> Path:
    """The shipped system structure of a default loop, ``models/ssp/<loop>.ssd``."""
    loop_fmu_names(loop)
    return SSP_DIR / f"{loop}.ssd"


def model_variables(fmu: str | Path):
    """``(model_description, {name: ScalarVariable})`` of an FMU file, read with fmpy."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu), validate=False)
    return md, {v.name: v for v in md.modelVariables}


_INDEXED = re.compile(r"^(?P<base>[A-Za-z_][A-Za-z0-9_]*)\[(?P<i>\d+)\]$")


def _joint_vars(variables: Mapping, base: str, causality: str) -> list[str]:
    """``base[1]``, ``base[2]``, ... of the given causality, in index order."""
    found = []
    for name, v in variables.items():
        m = _INDEXED.match(name)
        if m and m["base"] == base and v.causality == causality:
            found.append((int(m["i"]), name))
    return [name for _, name in sorted(found)]


def _connector(v) -> tuple[str, str, str | None]:
    return (v.causality, v.type, getattr(v, "unit", None) or getattr(getattr(v, "declaredType", None), "unit", None))


def _base_units(md) -> dict[str, dict[str, float]]:
    out = {}
    for u in getattr(md, "unitDefinitions", []) or []:
        b = getattr(u, "baseUnit", None)
        if b is None:
            out[u.name] = {}
            continue
        d = {}
        for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
            val = getattr(b, key, 0)
            if val:
                d[key] = int(val)
        if getattr(b, "factor", 1.0) != 1.0:
            d["factor"] = float(b.factor)
        if getattr(b, "offset", 0.0) != 0.0:
            d["offset"] = float(b.offset)
        out[u.name] = d
    return out


def loop_system(controller_fmu: str | Path, plant_fmu: str | Path, *, name: str | None = None,
                parameters: Mapping[str, Mapping[str, object]] | None = None, step_size: float | None = 0.01,
                stop_time: float | None = 20.0, source_dir: str = "resources") -> SystemStructure:
    """The closed loop controller <-> plant implied by the two FMUs' model descriptions.

    Per joint i (i = 1..n, n from the plant's ``u[i]`` inputs): plant ``theta[i]``
    and ``theta_m[i]`` -> controller inputs of the same name, controller ``u[i]``
    -> plant ``u[i]``.  Connectors list exactly the connected variables.

    Parameters
    ----------
    parameters : {"controller": {var: value}, "plant": {...}}, optional
        Parameter bindings; every name must be a parameter of that FMU.
    step_size, stop_time : float, s
        Written into the DefaultExperiment (the step as libcosim's
        ``osp:FixedStepAlgorithm`` annotation).
    """
    cmd, cvars = model_variables(controller_fmu)
    pmd, pvars = model_variables(plant_fmu)
    n_plant = len(_joint_vars(pvars, "u", "input"))
    n_ctrl = len(_joint_vars(cvars, "u", "output"))
    if n_plant == 0 or n_plant != n_ctrl:
        raise SspError(f"{plant_fmu} has {n_plant} command inputs u[i] but {controller_fmu} has {n_ctrl} "
                       f"command outputs u[i]: they do not make a loop")
    comps = {
        CONTROLLER: Component(CONTROLLER, f"{source_dir}/{Path(controller_fmu).name}"),
        PLANT: Component(PLANT, f"{source_dir}/{Path(plant_fmu).name}"),
    }
    conns = []
    for i in range(1, n_plant + 1):
        for sig in ("theta", "theta_m"):
            v = f"{sig}[{i}]"
            if pvars.get(v) is None or pvars[v].causality != "output":
                raise SspError(f"{plant_fmu}: no output {v}")
            if cvars.get(v) is None or cvars[v].causality != "input":
                raise SspError(f"{controller_fmu}: no input {v}")
            conns.append(Connection(PLANT, v, CONTROLLER, v))
        conns.append(Connection(CONTROLLER, f"u[{i}]", PLANT, f"u[{i}]"))
    for c in conns:
        comps[c.start_element].connectors[c.start_connector] = _connector(
            (pvars if c.start_element == PLANT else cvars)[c.start_connector])
        comps[c.end_element].connectors[c.end_connector] = _connector(
            (pvars if c.end_element == PLANT else cvars)[c.end_connector])
    # connectors in a stable order: inputs first, then outputs, each by name order of the file
    for comp, variables in ((comps[CONTROLLER], cvars), (comps[PLANT], pvars)):
        order = list(variables)
        comp.connectors = dict(sorted(comp.connectors.items(),
                                      key=lambda kv: (kv[1][0] != "input", order.index(kv[0]))))
    for comp_name, values in (parameters or {}).items():
        if comp_name not in comps:
            raise SspError(f"parameters for unknown component {comp_name!r} (components: controller, plant)")
        variables = cvars if comp_name == CONTROLLER else pvars
        for var, value in values.items():
            v = variables.get(var)
            if v is None or v.causality != "parameter":
                raise SspError(f"{comp_name}: {var!r} is not a parameter of {comps[comp_name].source}")
            comps[comp_name].parameters[var] = value
    units = {**_base_units(pmd), **_base_units(cmd)}
    plant_name = pmd.modelName
    return SystemStructure(name or f"fjedr_loop_{Path(plant_fmu).stem.removeprefix('fjedr_plant_')}",
                           comps, conns, 0.0, stop_time, step_size, units,
                           f"closed loop: {cmd.modelName} controls {plant_name} ({n_plant} joint(s))").check()


# ----------------------------------------------------------------------------------------------- parameters
_NOT_FMU_PARAMS = ("name", "description", "beta")
"""FatParams fields that are not FMU parameters (labels, and beta: structural, fixed per built FMU)."""


def fmu_parameter_values(params, prefix: str = "") -> dict[str, object]:
    """A fjedr parameter dataclass as FMU parameter values: ``K_D[1]``, ``reference.kind``, ...

    Vectors become 1-based ``name[i]``; text settings with fixed choices become their
    1-based Integer code (the FMUs' convention, docs/fmu.md); nested tables are
    dotted.  Labels (name, description) and the structural beta are left out.
    """
    out: dict[str, object] = {}
    for f in dataclasses.fields(params):
        if not prefix and f.name in _NOT_FMU_PARAMS:
            continue
        value, meta = getattr(params, f.name), f.metadata
        key = prefix + f.name
        if meta.get("rule") == "table":
            out.update(fmu_parameter_values(value, key + "."))
        elif meta.get("choices"):
            out[key] = list(meta["choices"]).index(value) + 1
        elif isinstance(value, tuple):
            for i, x in enumerate(value):
                out[f"{key}[{i + 1}]"] = float(x)
        elif isinstance(value, bool) or isinstance(value, str):
            out[key] = value
        elif meta.get("rule") == "int>=1":
            out[key] = int(value)
        else:
            out[key] = float(value)
    return out


def _start(v):
    if v.start is None:
        return None
    if v.type == "Real":
        return float(v.start)
    if v.type in ("Integer", "Enumeration"):
        return int(v.start)
    if v.type == "Boolean":
        return str(v.start).lower() in ("true", "1")
    return v.start


def bindings_for(fmu: str | Path, values: Mapping[str, object]) -> dict[str, object]:
    """The entries of ``values`` that differ from the FMU's start values (all must be its parameters)."""
    _, variables = model_variables(fmu)
    out = {}
    for name, value in values.items():
        v = variables.get(name)
        if v is None or v.causality != "parameter":
            raise SspError(f"{fmu}: {name!r} is not a parameter of this FMU")
        if _start(v) != value:
            out[name] = value
    return out


def loop_controller_params(loop: str, ts: float = 0.01):
    """The FAT parameters the controller of a default loop runs with (and the in-process oracle uses).

    ``models/<loop>.fat.toml`` if it exists; otherwise the defaults of the controller
    FMU with n joints (:func:`fjedr.build.fmu_build.controller_defaults`) with the plant's
    transmission r and voltage limit u_max.
    """

    loop_fmu_names(loop)
    plant = load_plant(loop)
    own = preset_file(loop)
    if own is not None:
        return load_controller(own, plant.n, r=plant.joint.r, u_max=plant.joint.u_max)
    params, _ = controller_defaults(plant.n)
    return dataclasses.replace(params, r=tuple(plant.joint.r), u_max=tuple(plant.joint.u_max))


def default_loop_system(loop: str, fmu_dir: str | Path) -> SystemStructure:
    """The system structure of a default loop: :func:`loop_system` plus the controller's parameter
    bindings (the values of :func:`loop_controller_params` that differ from the FMU's defaults)."""
    c, p = loop_fmu_names(loop)
    c, p = Path(fmu_dir) / c, Path(fmu_dir) / p
    bind = bindings_for(c, fmu_parameter_values(loop_controller_params(loop)))
    return loop_system(c, p, name=f"fjedr_loop_{loop}", parameters={CONTROLLER: bind} if bind else None)


def build_loop_ssp(loop: str, fmu_dir: str | Path, out: str | Path | None = None,
                   ssd: str | Path | None = None) -> Path:
    """Pack the shipped ``models/ssp/<loop>.ssd`` with the FMUs of ``fmu_dir`` into
    ``<fmu_dir>/fjedr_loop_<loop>.ssp`` (or ``out``)."""
    ssd = Path(ssd) if ssd else shipped_ssd(loop)
    s = read_ssd(ssd)
    fmu_dir = Path(fmu_dir)
    fmus = {}
    for comp in s.components.values():
        f = fmu_dir / Path(comp.source).name
        if not f.exists():
            raise SspError(f"{ssd}: component {comp.name} needs {f}, which does not exist (build the FMUs first)")
        fmus[comp.source] = f
    return pack_ssp(ssd, fmus, out or fmu_dir / f"fjedr_loop_{loop}.ssp")
