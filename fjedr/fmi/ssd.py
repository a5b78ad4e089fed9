"""SSP 1.0 ``SystemStructure.ssd`` files: the data model, reading (checked), writing, packing into ``.ssp``.

A :class:`SystemStructure` holds the components (FMU sources and parameter bindings), the
scalar connections between them, the units of the connectors and a default experiment.
:func:`read_ssd` refuses a file beyond the size limit, a device, or a component source or
path binding that leaves its folder (one :class:`SspError` naming the file and what is wrong);
:func:`write_ssd` writes the same model back, and :func:`pack_ssp` zips it with its FMUs.
The closed loops fjedr ships are built on it in :mod:`fjedr.fmi.ssp`.
"""
from __future__ import annotations

import dataclasses
import zipfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from ..core.atomic import atomic_open, write_text
from ..core.limits import MAX_SSD_BYTES
from ..core.params import RIGID_KINDS, ParamError
from ..core.safezip import read_member, relative_name

__all__ = ["SSD_NS", "SSC_NS", "SSV_NS", "OSP_NS", "Connection", "Component", "SystemStructure", "SspError",
           "read_ssd", "write_ssd", "ssd_text", "pack_ssp", "format_value"]

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
"""Namespace of libcosim's annotation giving the fixed master step (``osp:FixedStepAlgorithm``)."""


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
def format_value(v) -> str:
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
                ET.SubElement(p, _q("ssv", _VALUE_TYPE[type(value)]), {"value": format_value(value)})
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
            ET.SubElement(u, _q("ssc", "BaseUnit"), {k: format_value(v) for k, v in s.units.get(name, {}).items()})
    de_attr = {"startTime": format_value(float(s.start_time))}
    if s.stop_time is not None:
        de_attr["stopTime"] = format_value(float(s.stop_time))
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), de_attr)
    if s.step_size is not None:
        ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            {"type": "com.opensimulationplatform"})
        alg = ET.SubElement(ann, _q("osp", "Algorithm"))
        ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": format_value(float(s.step_size))})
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
