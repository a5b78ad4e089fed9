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
from the FMUs' modelDescription.xml, and ``python -m fjedr.fmi.ssp`` rewrites them
(the tests check that the shipped files equal what the FMUs imply).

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
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

from ..core.atomic import atomic_open, write_text
from ..core.limits import MAX_SSD_BYTES
from ..core.params import MODELS_DIR, ParamError
from ..core.safezip import read_member, relative_name
from ..build.fmu_build import controller_defaults
from ..core.controller import load_controller
from ..core.presets import preset_file
from ..core.params import RIGID_KINDS, load_plant

__all__ = [
    "SSD_NS", "SSC_NS", "SSV_NS", "OSP_NS",
    "Connection", "Component", "SystemStructure", "SspError",
    "LOOPS", "SSP_DIR", "CONTROLLER", "PLANT",
    "read_ssd", "write_ssd", "ssd_text", "pack_ssp", "loop_system", "shipped_ssd", "loop_fmu_names",
    "build_loop_ssp", "container_description", "model_variables", "fmu_parameter_values", "bindings_for",
    "loop_controller_params", "default_loop_system",
]

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
"""Namespace of libcosim's annotation giving the fixed master step (``osp:FixedStepAlgorithm``)."""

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

_TAGS = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS}
for _p, _u in _TAGS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{_TAGS[prefix]}}}{tag}"


class SspError(ParamError):
    """A system structure that cannot be used: names the file and what is wrong (a bad input file: exit 2)."""

    def __init__(self, message: str):
        ValueError.__init__(self, message)
        self.file, self.key, self.value, self.rule = "", "", None, message


@dataclass(frozen=True)
class Connection:
    """One scalar connection ``start_element.start_connector -> end_element.end_connector``."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str

    def __str__(self) -> str:
        return f"{self.start_element}.{self.start_connector} -> {self.end_element}.{self.end_connector}"


@dataclass
class Component:
    """An FMU in the system: its name, its source (relative to the .ssd), its connectors and bound parameters."""

    name: str
    source: str
    connectors: dict[str, tuple[str, str, str | None]] = field(default_factory=dict)
    """connector name -> (kind, type, unit): kind input/output/parameter, type Real/Integer/Boolean/String."""
    parameters: dict[str, float | int | bool | str] = field(default_factory=dict)
    """Parameter bindings: variable name -> value (set before initialisation)."""


@dataclass
class SystemStructure:
    """The content of a SystemStructure.ssd that the masters use."""

    name: str
    components: dict[str, Component]
    connections: list[Connection]
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None
    """Fixed master step from libcosim's ``osp:FixedStepAlgorithm`` annotation, s."""
    units: dict[str, dict[str, float]] = field(default_factory=dict)
    """Unit name -> SI base-unit exponents (and factor/offset), as in modelDescription ``BaseUnit``."""
    description: str = ""
    path: str = ""
    """Where it was read from (for error messages)."""

    def inputs_of(self, element: str) -> list[Connection]:
        """The connections that end at ``element``, in file order."""
        return [c for c in self.connections if c.end_element == element]

    def check(self) -> "SystemStructure":
        """Every connection joins declared components; no input is driven twice."""
        seen: dict[tuple[str, str], Connection] = {}
        for c in self.connections:
            for el in (c.start_element, c.end_element):
                if el not in self.components:
                    raise SspError(f"{self.path or self.name}: connection {c}: no component named {el!r} "
                                   f"(components: {', '.join(self.components)})")
            key = (c.end_element, c.end_connector)
            if key in seen:
                raise SspError(f"{self.path or self.name}: input {c.end_element}.{c.end_connector} is driven "
                               f"twice ({seen[key]} and {c})")
            seen[key] = c
        return self


# ----------------------------------------------------------------------------------------------- reading
def _ssd_bytes(path: Path) -> tuple[bytes, str]:
    """The bytes of SystemStructure.ssd from a .ssd file, a directory holding it, or a .ssp archive."""
    if path.is_dir():
        path = path / "SystemStructure.ssd"
    if not path.exists():
        raise SspError(f"{path}: no such file")
    if not path.is_file():
        raise SspError(f"{path}: not a regular file")
    if zipfile.is_zipfile(path):
        try:  # every member is checked (names, sizes) before anything is read
            return read_member(path, "SystemStructure.ssd", MAX_SSD_BYTES), f"{path}!SystemStructure.ssd"
        except KeyError:
            raise SspError(f"{path}: SSP archive without SystemStructure.ssd") from None
    if path.stat().st_size > MAX_SSD_BYTES:
        raise SspError(f"{path}: larger than {MAX_SSD_BYTES} bytes (the limit for a SystemStructure.ssd)")
    return path.read_bytes(), str(path)


def _path_parameters() -> frozenset[str]:
    """FMU parameter names that are file paths (the plant's ``rigid.urdf``): rule "path" in fjedr.core.params."""

    return frozenset(f"rigid.{f.name}" for cls in RIGID_KINDS.values() for f in dataclasses.fields(cls)
                     if f.metadata.get("rule") == "path")


def _value(el: ET.Element, where: str):
    for typ in ("Real", "Integer", "Boolean", "String", "Enumeration"):
        v = el.find(_q("ssv", typ))
        if v is not None:
            text = v.get("value")
            if text is None:
                raise SspError(f"{where}: <ssv:{typ}> without a value")
            if typ == "Real":
                return float(text)
            if typ == "Integer":
                return int(text)
            if typ == "Boolean":
                return text.strip().lower() in ("true", "1")
            return text
    raise SspError(f"{where}: parameter without a value element")


def read_ssd(path: str | Path) -> SystemStructure:
    """Parse a SystemStructure.ssd (a .ssd file, a directory holding one, or a .ssp archive).

    Reads the top-level system's components (name, source, connectors, inline
    parameter bindings), its connections, the default experiment and libcosim's
    fixed-step annotation.  Nested systems and external parameter files (.ssv) are
    not supported and raise :class:`SspError`.
    """
    data, where = _ssd_bytes(Path(path))
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise SspError(f"{where}: not well-formed XML: {exc}") from None
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SspError(f"{where}: root element is {root.tag}, expected ssd:SystemStructureDescription")
    system = root.find(_q("ssd", "System"))
    if system is None:
        raise SspError(f"{where}: no ssd:System")
    components: dict[str, Component] = {}
    elements = system.find(_q("ssd", "Elements"))
    for el in (elements if elements is not None else []):
        if el.tag == _q("ssd", "System"):
            raise SspError(f"{where}: nested systems are not supported")
        if el.tag != _q("ssd", "Component"):
            continue
        name, source = el.get("name"), el.get("source")
        if not name or not source:
            raise SspError(f"{where}: ssd:Component needs a name and a source")
        relative_name(source, where, f"component {name}: source")  # inside the SSP, never absolute or '..'
        comp = Component(name, source)
        for con in el.findall(f"{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}"):
            typ, unit = "Real", None
            for child in con:
                if child.tag.startswith(f"{{{SSC_NS}}}"):
                    typ, unit = child.tag.split("}")[1], child.get("unit")
            comp.connectors[con.get("name")] = (con.get("kind", ""), typ, unit)
        for binding in el.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
            if binding.get("source"):
                raise SspError(f"{where}: component {name}: external parameter file "
                               f"{binding.get('source')!r} is not supported (inline the values)")
            prefix = binding.get("prefix", "")
            for p in binding.iter(_q("ssv", "Parameter")):
                key = prefix + str(p.get("name"))
                value = comp.parameters[key] = _value(p, f"{where}: {name}.{key}")
                if key in _path_parameters():  # resolved by the FMU inside its own resources/models/
                    relative_name(value if isinstance(value, str) else "", where, f"{name}.{key}")
        components[name] = comp
    connections = []
    for c in system.findall(f"{_q('ssd', 'Connections')}/{_q('ssd', 'Connection')}"):
        try:
            connections.append(Connection(c.attrib["startElement"], c.attrib["startConnector"],
                                          c.attrib["endElement"], c.attrib["endConnector"]))
        except KeyError as exc:
            raise SspError(f"{where}: ssd:Connection without {exc.args[0]} (system-level connectors "
                           f"are not supported)") from None
    units = {}
    for u in root.findall(f"{_q('ssd', 'Units')}/{_q('ssc', 'Unit')}"):
        b = u.find(_q("ssc", "BaseUnit"))
        units[u.get("name")] = {k: float(v) for k, v in (b.attrib.items() if b is not None else [])}
    start, stop, step = 0.0, None, None
    de = root.find(_q("ssd", "DefaultExperiment"))
    if de is not None:
        start = float(de.get("startTime", 0.0))
        stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
        fs = de.find(f".//{_q('osp', 'FixedStepAlgorithm')}")
        if fs is not None and fs.get("baseStepSize"):
            step = float(fs.get("baseStepSize"))
    return SystemStructure(root.get("name", system.get("name", "")), components, connections, start, stop, step,
                           units, system.get("description", ""), where).check()


# ----------------------------------------------------------------------------------------------- writing
def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


_VALUE_TYPE = {bool: "Boolean", int: "Integer", float: "Real", str: "String"}


def ssd_text(s: SystemStructure) -> str:
    """The XML text of a SystemStructure.ssd (SSP 1.0) for ``s``."""
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {"version": "1.0", "name": s.name})
    system = ET.SubElement(root, _q("ssd", "System"), {"name": s.name})
    if s.description:
        system.set("description", s.description)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for comp in s.components.values():
        el = ET.SubElement(elements, _q("ssd", "Component"),
                           {"name": comp.name, "type": "application/x-fmu-sharedlibrary", "source": comp.source})
        if comp.connectors:
            cons = ET.SubElement(el, _q("ssd", "Connectors"))
            for name, (kind, typ, unit) in comp.connectors.items():
                con = ET.SubElement(cons, _q("ssd", "Connector"), {"name": name, "kind": kind})
                t = ET.SubElement(con, _q("ssc", typ))
                if unit and typ == "Real":
                    t.set("unit", unit)
        if comp.parameters:
            pbs = ET.SubElement(el, _q("ssd", "ParameterBindings"))
            pb = ET.SubElement(pbs, _q("ssd", "ParameterBinding"))
            pv = ET.SubElement(pb, _q("ssd", "ParameterValues"))
            ps = ET.SubElement(pv, _q("ssv", "ParameterSet"), {"version": "1.0", "name": f"{comp.name}_parameters"})
            params = ET.SubElement(ps, _q("ssv", "Parameters"))
            for name, value in comp.parameters.items():
                p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": name})
                ET.SubElement(p, _q("ssv", _VALUE_TYPE[type(value)]), {"value": _fmt(value)})
    if s.connections:
        cons = ET.SubElement(system, _q("ssd", "Connections"))
        for c in s.connections:
            ET.SubElement(cons, _q("ssd", "Connection"),
                          {"startElement": c.start_element, "startConnector": c.start_connector,
                           "endElement": c.end_element, "endConnector": c.end_connector})
    used = sorted({u for comp in s.components.values() for (_, _, u) in comp.connectors.values() if u})
    if used:
        units = ET.SubElement(root, _q("ssd", "Units"))
        for name in used:
            u = ET.SubElement(units, _q("ssc", "Unit"), {"name": name})
            ET.SubElement(u, _q("ssc", "BaseUnit"), {k: _fmt(v) for k, v in s.units.get(name, {}).items()})
    de_attr = {"startTime": _fmt(float(s.start_time))}
    if s.stop_time is not None:
        de_attr["stopTime"] = _fmt(float(s.stop_time))
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), de_attr)
    if s.step_size is not None:
        ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            {"type": "com.opensimulationplatform"})
        alg = ET.SubElement(ann, _q("osp", "Algorithm"))
        ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": _fmt(float(s.step_size))})
    ET.indent(root, "  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_ssd(s: SystemStructure, path: str | Path) -> Path:
    """Write ``s`` as a SystemStructure.ssd file at ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, ssd_text(s))


def pack_ssp(ssd: str | Path | SystemStructure, fmus: Mapping[str, str | Path], out: str | Path) -> Path:
    """Zip a system structure and its FMUs into an .ssp archive.

    Parameters
    ----------
    ssd : path of a .ssd file, or a :class:`SystemStructure`
    fmus : component source (as written in the .ssd, e.g. ``resources/x.fmu``) -> FMU file
    out : path of the .ssp archive to write
    """
    s = read_ssd(ssd) if not isinstance(ssd, SystemStructure) else ssd
    text = Path(ssd).read_text(encoding="utf-8") if not isinstance(ssd, SystemStructure) else ssd_text(ssd)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    missing = [c.source for c in s.components.values() if c.source not in fmus]
    if missing:
        raise SspError(f"{s.path or s.name}: no FMU file given for source(s) {', '.join(missing)}")
    with atomic_open(out, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", text)
        for comp in s.components.values():
            z.write(fmus[comp.source], comp.source)
    return out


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


def container_description(s: SystemStructure, *, sequential: bool, step_size: float,
                          outputs: Iterable[tuple[str, str, str]] = (), name: str | None = None) -> dict:
    """The JSON description for ``fmucontainer`` of the loop ``s`` (one container FMU).

    The embedded FMUs are named by their source file names; links are the SSD
    connections, start values its parameter bindings (the toolbox's own SSP reader
    drops those, and its scheduling flag too, hence JSON).  ``sequential`` steps
    the FMUs one after the other in component order (controller first: each sees
    the outputs just computed = Gauss-Seidel); otherwise all step on the previous
    step's outputs (Jacobi).  ``outputs`` = (component, variable, exposed name).
    """
    fmu_of = {c.name: Path(c.source).name for c in s.components.values()}
    return {
        "name": name or f"{s.name}_{'sequential' if sequential else 'parallel'}.fmu",
        "step_size": step_size,
        "sequential": bool(sequential),
        "mt": False,
        "auto_link": False, "auto_input": False, "auto_output": False, "auto_parameter": False,
        "fmu": list(fmu_of.values()),
        "link": [[fmu_of[c.start_element], c.start_connector, fmu_of[c.end_element], c.end_connector]
                 for c in s.connections],
        "output": [[fmu_of[comp], var, exposed] for comp, var, exposed in outputs],
        "start": [[fmu_of[comp.name], var, _fmt(value)] for comp in s.components.values()
                  for var, value in comp.parameters.items()],
    }


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m fjedr.fmi.ssp",
                                 description="regenerate models/ssp/<loop>.ssd from built FMUs, or pack .ssp files")
    ap.add_argument("--fmu-dir", default="build/fmu", help="directory of the built FMUs (default: build/fmu)")
    ap.add_argument("--pack", action="store_true", help="pack <fmu-dir>/fjedr_loop_<loop>.ssp instead")
    ap.add_argument("loops", nargs="*", default=list(LOOPS), help=f"loops (default: all: {', '.join(LOOPS)})")
    args = ap.parse_args(argv)
    for loop in args.loops:
        if args.pack:
            print(build_loop_ssp(loop, args.fmu_dir))
        else:
            print(write_ssd(default_loop_system(loop, args.fmu_dir), shipped_ssd(loop)))
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
