"""What the builders of the native FMUs share (:mod:`fjedr.build.native_fmu`, :mod:`fjedr.build.native_plant_fmu`,
:mod:`fjedr.build.native_fmi3`).

The modelDescription of a native FMU starts from the pythonfmu FMU's (:func:`python_description`), gets its
identity from the C sources and the variables (:func:`content_guid`, :func:`native_fmi2_xml`); the FMU is a
folder ``sources/`` (C files of :data:`fjedr.build.native.SOURCE_DIR`, the FMI headers fmpy ships and the
generated headers, :func:`stage_sources`), the binaries compiled from it (:func:`compile_platform`) and the
description, zipped by :func:`write_fmu`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import os
import re
import shutil
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ..core.atomic import atomic_open
from . import fmu_build
from .native import SOURCE_DIR, files_hash
from .native.toolchain import ZIG_TARGETS, compile_shared, library_suffix, lipo, zig_available

__all__ = ["build_parallel", "FMI_HEADERS", "NAME_GROUP", "fmi_headers_dir", "python_slave", "python_description", "source_hash",
           "content_guid", "native_fmi2_xml", "CVariable", "c_variables", "c_rows", "store_sizes", "c_str", "c_num",
           "stage_sources", "compile_platform", "write_fmu", "NATIVE_PLATFORMS", "HOST_PLATFORM", "default_platforms", "build_fmi2"]

FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
NATIVE_PLATFORMS = ("linux64", "win64", "darwin64")
"""The FMI 2.0 binaries folders a native FMU can hold (win64 and darwin64 cross-compiled with ziglang)."""
HOST_PLATFORM = "linux64"
"""The FMI 2.0 binaries folder of the host compiler's build (the only one without ziglang)."""
NAME_GROUP = re.compile(r"^(?P<base>.*?)(\[(?P<idx>[0-9,]+)\])?$")


def fmi_headers_dir() -> Path:
    """fmpy's copy of the FMI 2.0 standard headers."""
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


# --------------------------------------------------------------------------- the one variable list
def python_slave(spec, staging: Path):
    """An instance of the pythonfmu class of ``spec`` (as fjedr.build.fmu_build builds it)."""
    script = staging / f"{spec.name}.py"
    script.write_text(fmu_build.fmu_script(spec, "native-build"))
    added = str(fmu_build.FMU_SRC) not in sys.path
    if added:
        sys.path.insert(0, str(fmu_build.FMU_SRC))
    try:
        mod_spec = importlib.util.spec_from_file_location(f"_fjedr_native_{spec.name}", script)
        mod = importlib.util.module_from_spec(mod_spec)
        mod_spec.loader.exec_module(mod)
        cls = getattr(mod, spec.class_name)
        return cls(instance_name="fjedr_native_build", resources=str(staging))
    finally:
        if added:
            sys.path.remove(str(fmu_build.FMU_SRC))


def python_description(spec) -> ET.Element:
    """The modelDescription root of the pythonfmu FMU of ``spec`` (after :func:`fmu_build.postprocess`)."""
    with tempfile.TemporaryDirectory(prefix="fjedr_native_md_") as tmp:
        staging = Path(tmp)
        slave = python_slave(spec, staging)
        xml = ET.tostring(slave.to_xml({"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}))
        fake = staging / "md.fmu"
        with zipfile.ZipFile(fake, "w") as z:
            z.writestr("modelDescription.xml", xml)
        fmu_build.postprocess(fake, slave)
        with zipfile.ZipFile(fake) as z:
            return ET.fromstring(z.read("modelDescription.xml"))


# --------------------------------------------------------------------------- identity
def source_hash(files) -> str:
    """sha256 (hex) of the named C files of :data:`SOURCE_DIR`, names included."""
    return files_hash(SOURCE_DIR / name for name in files)


def content_guid(root: ET.Element, sources_hash: str, salt: bytes = b"") -> str:
    """``{uuid}`` from the ModelVariables of ``root``, ``salt`` and the hash of the C sources."""
    body = ET.tostring(root.find("ModelVariables")) + salt + sources_hash.encode()
    return "{" + str(uuid.UUID(hashlib.sha256(body).hexdigest()[:32])) + "}"


def native_fmi2_xml(root: ET.Element, name: str, guid: str, description: str, tool: str, main: str) -> bytes:
    """Give ``root`` the identity of the native FMI 2.0 FMU ``name`` (compiled from ``main``); its bytes."""
    root.set("modelName", name)
    root.set("guid", guid)
    root.set("description", description)
    root.set("generationTool", tool)
    co = root.find("CoSimulation")
    co.set("modelIdentifier", name)
    co.set("needsExecutionTool", "false")
    for el in list(co):
        co.remove(el)
    files = ET.SubElement(co, "SourceFiles")
    ET.SubElement(files, "File", name=main)
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


# --------------------------------------------------------------------------- the C variable table
@dataclasses.dataclass(frozen=True)
class CVariable:
    """One ModelVariable as a native FMU's C table holds it."""

    name: str
    base: str          # the name without its [i] index
    causality: str
    type: str          # Real, Integer, Boolean, String
    store: str         # rpar, ipar (parameters and Integer outputs, locals), str, in, out
    index: int         # position in its store
    start: float       # the start value as a double (Boolean 0/1; 0 for a String)
    start_text: str    # the start attribute as written ("" if none)


_C_TYPE = {"Real": "REAL", "Integer": "INT", "Boolean": "BOOL", "String": "STRING"}
_C_KIND = {"parameter": "PAR", "input": "IN", "output": "OUT"}


def _store(causality: str, type_: str) -> str:
    if causality == "parameter":
        return {"String": "str", "Real": "rpar"}.get(type_, "ipar")
    if causality == "input":
        return "in"
    if causality == "output" and type_ == "Real":
        return "out"
    return "ipar"


def c_variables(root: ET.Element, types, what: str) -> list[CVariable]:
    """The ModelVariables of ``root`` with their C storage; ValueError for value references out of order or a type
    not in ``types`` (``what``: the FMU, for the message)."""
    variables, counts = [], {}
    for i, sv in enumerate(root.find("ModelVariables")):
        if int(sv.get("valueReference")) != i:
            raise ValueError(f"value references are not 0..N-1 in order: {sv.get('name')}")
        typ = sv[0]
        if typ.tag not in types:
            raise ValueError(f"variable {sv.get('name')}: type {typ.tag} is not supported by the {what}")
        store = _store(sv.get("causality"), typ.tag)
        counts[store] = counts.get(store, 0) + 1
        text = typ.get("start", "")
        start = 0.0 if typ.tag == "String" else 1.0 if text == "true" else 0.0 if text == "false" else float(text or "0")
        variables.append(CVariable(sv.get("name"), NAME_GROUP.match(sv.get("name")).group("base"),
                                   sv.get("causality"), typ.tag, store, counts[store] - 1, start, text))
    return variables


def c_rows(variables: list[CVariable], prefix: str) -> list[str]:
    """The lines of the C table ``{name, PREFIX_TYPE, PREFIX_KIND, index, start},`` indexed by value reference."""
    return [f"    {{{c_str(v.name)}, {prefix}_{_C_TYPE[v.type]}, {prefix}_{_C_KIND.get(v.causality, 'CONST')}, "
            f"{v.index}, {c_num(v.start)}}}," for v in variables]


def store_sizes(variables: list[CVariable]) -> dict:
    """Entries per store (rpar, ipar, in, out, str; 0 where there are none)."""
    sizes = dict.fromkeys(("rpar", "ipar", "in", "out", "str"), 0)
    for v in variables:
        sizes[v.store] += 1
    return sizes


# --------------------------------------------------------------------------- C text
def c_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def c_num(x: float) -> str:
    return repr(float(x)) if x == x and abs(x) != float("inf") else "0.0"


# --------------------------------------------------------------------------- build
def stage_sources(work: Path, files, headers, generated: dict) -> Path:
    """``work/sources``: ``files`` from :data:`SOURCE_DIR`, fmpy's FMI ``headers``, the ``generated`` texts."""
    src = work / "sources"
    src.mkdir()
    for f in files:
        shutil.copy2(SOURCE_DIR / f, src / f)
    for f in headers:
        shutil.copy2(fmi_headers_dir() / f, src / f)
    for f, text in generated.items():
        (src / f).write_text(text)
    return src


def compile_platform(platform: str, src: Path, work: Path, name: str, main: str = "fmi2_fat.c") -> Path:
    """The FMI 2.0 binary of ``platform`` compiled from ``src/main`` (darwin64: a universal binary)."""
    out = work / platform / f"{name}{library_suffix(platform)}"
    if platform == "linux64":
        return compile_shared([src / main], out, include=[src])
    slices = []
    for target in ZIG_TARGETS[platform]:
        dest = out if len(ZIG_TARGETS[platform]) == 1 else work / target / out.name
        slices.append(compile_shared([src / main], dest, target=target, include=[src]))
    if len(slices) > 1:
        lipo(slices, out)
    return out


def write_fmu(fmu: Path, xml: bytes, src: Path, binaries: dict) -> Path:
    """Zip the FMU: modelDescription.xml, every file of ``src`` under sources/, ``binaries`` (platform -> path)."""
    with atomic_open(fmu, "wb") as fh, zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        for f in sorted(src.iterdir()):
            z.write(f, f"sources/{f.name}")
        for platform, path in binaries.items():
            z.write(path, f"binaries/{platform}/{path.name}")
    return fmu


def default_platforms(platforms=None) -> tuple:
    """``platforms`` if given, else linux64, and win64, darwin64 when ``ziglang`` is installed."""
    if platforms is not None:
        return tuple(platforms)
    return NATIVE_PLATFORMS if zig_available() else (HOST_PLATFORM,)


def build_fmi2(fmu: Path, xml: bytes, files, generated: dict, main: str, platforms=None) -> Path:
    """The native FMI 2.0 FMU ``fmu``: ``files`` and the ``generated`` headers staged, ``main`` compiled for each of
    ``platforms`` (default: :func:`default_platforms`), zipped with the description ``xml``."""
    platforms = default_platforms(platforms)
    fmu.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fjedr_native_") as tmp:
        work = Path(tmp)
        src = stage_sources(work, files, FMI_HEADERS, generated)
        binaries = {p: compile_platform(p, src, work / "bin", fmu.stem, main=main) for p in platforms}
        return write_fmu(fmu, xml, src, binaries)


def build_parallel(jobs) -> list[Path]:
    """Run the FMU builds ``jobs`` (callables returning the FMU's path) on every core, paths in the order given.

    A build's time is its compiles (subprocesses, which run in parallel beside this process); each build stages
    and zips in a temporary folder of its own and writes a file of its own."""
    jobs = list(jobs)
    with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), os.cpu_count() or 1))) as pool:
        return list(pool.map(lambda job: job(), jobs))
