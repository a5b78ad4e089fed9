"""The modelDescription.xml pythonfmu writes, completed: units, min/max, explicit causality,
variability and initial, output start values and dependencies, DefaultExperiment, state
capabilities, and a content GUID (the quality of the Reference FMUs, docs/fmu.md)."""
from __future__ import annotations

import hashlib
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from .._version import __version__
from .loader import front_linux_binary, write_fmu
from .specs import DEFAULT_EXPERIMENT

__all__ = ["postprocess", "content_guid", "unit_definition"]


# --------------------------------------------------------------------------- units
_SI = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1}, "ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2}, "Hz": {"s": -1},
}
_MODELICA_SYMBOL = {"ohm": "Ohm"}


def unit_definition(unit: str) -> tuple[str, dict[str, int]]:
    """FMI unit name (Modelica syntax, e.g. ``N.m/rad``, ``kg.m2``) and SI base exponents of a fjedr unit.

    fjedr writes units as ``N*m/rad``, ``kg*m^2``, ``rad^2/s^4``, ``1/s``.
    """
    num, *dens = unit.split("/")
    exps: dict[str, int] = {}

    def factors(part: str, sign: int) -> list[str]:
        names = []
        for f in part.split("*"):
            sym, _, e = f.strip().partition("^")
            if sym == "1":
                continue
            if sym not in _DERIVED:
                raise ValueError(f"unknown unit symbol {sym!r} in {unit!r}")
            k = int(e) if e else 1
            for b, x in _DERIVED[sym].items():
                exps[b] = exps.get(b, 0) + sign * k * x
            names.append(_MODELICA_SYMBOL.get(sym, sym) + (str(k) if k != 1 else ""))
        return names

    top = factors(num, 1)
    name = ".".join(top) if top else "1"
    for d in dens:
        below = factors(d, -1)
        name += "/" + (below[0] if len(below) == 1 else "(" + ".".join(below) + ")")
    return name, {b: exps[b] for b in _SI if exps.get(b)}


# --------------------------------------------------------------------------- modelDescription
def _fmt(kind: str, value) -> str:
    if kind == "Real":
        return repr(float(value))
    if kind == "Integer":
        return str(int(value))
    if kind == "Boolean":
        return "true" if value else "false"
    return str(value)


_COSIM = {"needsExecutionTool": "true", "canHandleVariableCommunicationStepSize": "true",
          "canInterpolateInputs": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
          "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": "true",
          "canSerializeFMUstate": "true", "providesDirectionalDerivative": "false"}


def postprocess(fmu: Path, slave) -> None:
    """Complete the modelDescription.xml of a pythonfmu-built FMU and rewrite the zip.

    ``slave`` is an instance of the FMU's class (its ``meta`` holds unit, min, max
    and output dependencies; its getters give the start values).
    """
    import pythonfmu

    with zipfile.ZipFile(fmu) as z:
        entries = [(info.filename, z.read(info.filename)) for info in z.infolist()]
    md = dict(entries)["modelDescription.xml"]
    root = ET.fromstring(md)

    attrib = dict(root.attrib)
    root.attrib.clear()
    for key in ("fmiVersion", "modelName", "guid"):
        root.set(key, attrib[key])
    root.set("description", slave.description or slave.modelName)
    root.set("version", __version__)
    root.set("generationTool", f"fjedr {__version__} (fjedr.build.fmu_build, PythonFMU {pythonfmu.__version__})")
    root.set("generationDateAndTime", attrib["generationDateAndTime"])
    root.set("variableNamingConvention", "structured")

    cosim = root.find("CoSimulation")
    for key, value in _COSIM.items():
        cosim.set(key, value)
    for tag in ("UnitDefinitions", "TypeDefinitions", "DefaultExperiment"):
        for el in root.findall(tag):
            root.remove(el)

    variables = root.find("ModelVariables")
    units, index = _complete_variables(variables, slave)

    pos = list(root).index(cosim) + 1
    if units:
        ud = ET.Element("UnitDefinitions")
        for uname in sorted(units):
            u = ET.SubElement(ud, "Unit", name=uname)
            ET.SubElement(u, "BaseUnit", {b: str(e) for b, e in units[uname].items()})
        root.insert(pos, ud)
    root.insert(list(root).index(variables), ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))

    _output_dependencies(root.find("ModelStructure"), slave, index)

    ET.indent(root, space="  ")
    files = {name: data for name, data in entries if name != "modelDescription.xml"}
    guid = content_guid(root, files)
    root.set("guid", guid)
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"

    front_linux_binary(files, cosim.get("modelIdentifier"), guid)
    write_fmu(fmu, xml, files)


def _complete_variables(variables: ET.Element, slave) -> tuple[dict[str, dict], dict[str, int]]:
    """Every ScalarVariable with fjedr's attributes (description, unit, min, max, start); the units used and the
    1-based index of each variable."""
    by_name = {v.name: v for v in slave.vars.values()}
    units: dict[str, dict] = {}
    index = {}
    for i, sv in enumerate(variables.findall("ScalarVariable")):
        name = sv.get("name")
        index[name] = i + 1
        meta, var = slave.meta[name], by_name[name]
        old = dict(sv.attrib)
        sv.attrib.clear()
        sv.set("name", name)
        sv.set("valueReference", old["valueReference"])
        sv.set("description", meta["description"])
        sv.set("causality", meta["causality"])
        sv.set("variability", meta["variability"])
        if meta["causality"] != "input":  # FMI 2.0 allows no 'initial' on inputs
            sv.set("initial", "exact")
        typ = sv.find(meta["type"])
        typ.attrib.clear()
        unit = meta["unit"]
        if unit and meta["type"] == "Real":
            uname, base = unit_definition(unit)
            units[uname] = base
            typ.set("unit", uname)
        for key in ("min", "max"):
            if meta[key] is not None:
                typ.set(key, _fmt(meta["type"], meta[key]))
        typ.set("start", _fmt(meta["type"], var.getter()))
    return units, index


def _output_dependencies(ms: ET.Element, slave, index: dict[str, int]) -> None:
    """The ModelStructure: every output with the indices of the variables it depends on."""
    for el in list(ms):
        ms.remove(el)
    outs = ET.SubElement(ms, "Outputs")
    for name, meta in slave.meta.items():
        if meta["causality"] == "output":
            deps = " ".join(str(index[d]) for d in meta["depends"])
            ET.SubElement(outs, "Unknown", index=str(index[name]), dependencies=deps)


def content_guid(root: ET.Element, files: dict[str, bytes]) -> str:
    """GUID of an FMU from what defines it: its modelDescription (without guid and date) and resources.

    SHA-256 over the canonical modelDescription.xml with the ``guid`` and
    ``generationDateAndTime`` attributes removed, then every ``resources/`` file
    (name and bytes, sorted by name, ``__pycache__`` left out), shown as a UUID
    in braces.  The same sources give the same GUID on every build; any change
    to a variable, a start value, a unit, a bundled module or a model file gives
    another.  The binaries are not hashed: they are made from these files.
    """
    md = ET.fromstring(ET.tostring(root))
    for key in ("guid", "generationDateAndTime"):
        md.attrib.pop(key, None)
    h = hashlib.sha256(ET.tostring(md, encoding="utf-8"))
    for name in sorted(files):
        if name.startswith("resources/") and "__pycache__" not in name:
            h.update(b"\0" + name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16])) + "}"
