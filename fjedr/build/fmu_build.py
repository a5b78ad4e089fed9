"""Build the FMI 2.0 co-simulation FMUs: one controller FMU per DOF count, one plant FMU per model.

For every FMU a tiny script is generated that subclasses a thin class of
``fmu_src/`` with fixed structure (n, beta, model) and validated default
parameters; ``pythonfmu`` (0.7.0) builds it with the ``fjedr`` package, the
``models/`` files and a ``requirements.txt`` in the FMU resources.  The
modelDescription.xml that pythonfmu writes is then completed (units, min/max,
explicit causality/variability/initial, output start values, output
dependencies, DefaultExperiment, state capabilities) and the FMU rewritten.

Usage::

    from fjedr.build.fmu_build import build_all
    paths = build_all("build/fmu")          # also regenerates docs/fmu.md

or ``python build_fmu.py --out build/fmu``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
import pprint
import re
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from ..errors import RunError
from .._version import __version__
from ..core.atomic import atomic_open, write_bytes, write_text
from ..core.params import MODELS_DIR, ParamError, load_plant, load_toml, shipped_plant_models
from ..core.resources import PACKAGE_DIR, checkout_dir, shipped_dir
from ..core.controller import load_controller
from ..core.presets import PAPER_PRESET, preset_file
from .native import SOURCE_DIR as NATIVE_DIR, bundle as bundle_native, source_files as native_files

__all__ = ["build_all", "fmu_specs", "FmuSpec", "controller_defaults", "plant_defaults", "plant_models",
           "postprocess", "content_guid", "compile_loader", "add_loader", "BuildError", "write_docs", "unit_definition",
           "DEFAULT_OUT", "DEFAULT_DOCS", "DEFAULT_EXPERIMENT"]

FMU_SRC = shipped_dir("fmu_src")
DEFAULT_OUT = Path("build") / "fmu"
"""Default output folder, relative to the working directory."""
DEFAULT_DOCS = None if checkout_dir() is None else checkout_dir() / "docs" / "fmu.md"
"""The port reference a build regenerates by default: docs/fmu.md of the checkout (None, i.e. none, when installed)."""
DEFAULT_EXPERIMENT = {"startTime": "0.0", "stopTime": "20.0", "stepSize": "0.01"}
CONTROLLER_N = (1, 2, 3)
TS_DEFAULT = 0.01
_N_PLANT = {1: "single_link_rig", 2: "two_link_planar", 3: "arm3"}
"""The plant whose r and u_max (and tuned preset, if any) give the defaults of the controller FMU with n joints."""
_REQUIREMENTS = ("numpy>=1.24", "scipy>=1.10")
LOADER_SRC = FMU_SRC / "fjedr_fmi_loader.c"
"""The native front of every linux64 FMU binary (libpython, status codes, state check, exit fix)."""
_PYSTATE_SYMBOL = "_ZN12_GLOBAL__N_17pyStateE"
"""pythonfmu 0.7.0's static interpreter handle (see the exit fix in fjedr_fmi_loader.c)."""


class BuildError(RunError, RuntimeError):
    """The FMUs cannot be built here (no C compiler, unexpected pythonfmu binary)."""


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


# --------------------------------------------------------------------------- staging and build
def _bundle(staging: Path) -> tuple[Path, Path, str]:
    """Copy fjedr/ and models/ into ``staging``; returns (fjedr copy, models copy, build id)."""
    h = hashlib.sha256()
    pkg, models = staging / "fjedr", staging / "models"
    pkg.mkdir(parents=True)
    models.mkdir()
    # hashed under their repository paths (fjedr/core/x.py, fjedr/build/native/x, fmu_src/x.py, models/x): the same
    # id from a checkout or a wheel
    modules = [p for p in sorted(PACKAGE_DIR.rglob("*.py"))
               if "__pycache__" not in p.parts and not p.resolve().is_relative_to(NATIVE_DIR)]
    srcs = ([(Path("fjedr", p.relative_to(PACKAGE_DIR)).parent.as_posix(), p) for p in modules]
            + [("fjedr/build/native", p) for p in native_files()]
            + [("fmu_src", p) for p in sorted(FMU_SRC.glob("*.py"))])
    for folder, p in srcs:
        h.update(f"{folder}/{p.name}".encode() + b"\0" + p.read_bytes())
    for p in sorted(MODELS_DIR.iterdir()):
        if p.is_file() and p.suffix in (".toml", ".urdf"):
            h.update(f"models/{p.name}".encode() + b"\0" + p.read_bytes())
            shutil.copy2(p, models / p.name)
    build_id = h.hexdigest()
    for p in modules:  # every sub-package (core/, sim/, fmi/, ...), with its folders
        dest = pkg / p.relative_to(PACKAGE_DIR)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, dest)
    bundle_native(pkg / "build" / "native")  # the C step and its prebuilt libraries (controller parameter step_impl = 2)
    (pkg / "_fmu_build.json").write_text(json.dumps({"build": build_id, "version": __version__}) + "\n")
    return pkg, models, build_id


def fmu_script(spec: FmuSpec, build_id: str) -> str:
    module, base = spec.base
    lines = [f'"""FMU script generated by fjedr.fmu_build (do not edit): {spec.attrs["DESCRIPTION"]}"""',
             "import ctypes as _ctypes", "",
             f"from {module} import {base}", "",
             "# pythonfmu 0.7.0 executes this file again at every fmi2Instantiate and then releases one",
             "# reference to this module's globals that it never took (findClass: Py_DECREF of the borrowed",
             "# PyModule_GetDict): take that reference here, once per execution, or the second instance crashes.",
             "_ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))", "",
             f"class {spec.class_name}({base}):",
             f"    MODEL_NAME = {spec.name!r}",
             f"    BUILD_ID = {build_id!r}"]
    for key, value in spec.attrs.items():
        text = pprint.pformat(value, width=100, sort_dicts=False)
        lines.append(f"    {key} = " + text.replace("\n", "\n    " + " " * (len(key) + 3)))
    return "\n".join(lines) + "\n"


def _use_installed_pythonfmu() -> None:
    """Make the build import the installed pythonfmu and ``fmu_src/``, not copies bundled in an FMU.

    A pythonfmu FMU instantiated in this process (fmpy, libcosim) puts its extracted
    resources folder at the front of ``sys.path`` and imports the pythonfmu copy and the
    wrapper modules it bundles from there; building with those gives FMUs without
    binaries or with stale wrappers.  Forget such modules (the running FMU keeps its own
    references) and drop folders holding a pythonfmu copy from ``sys.path``.
    """
    from importlib.metadata import distribution

    installed = Path(distribution("pythonfmu").locate_file("pythonfmu")).resolve()
    own = {"pythonfmu": installed, "fjedr_fmu_": FMU_SRC.resolve()}
    for name in list(sys.modules):
        home = next((h for prefix, h in own.items() if name.startswith(prefix)), None)
        f = getattr(sys.modules[name], "__file__", None) if home else None
        if f and not Path(f).resolve().is_relative_to(home):
            del sys.modules[name]
    sys.path[:] = [p for p in sys.path
                   if not (Path(p or ".") / "pythonfmu").is_dir() or (Path(p or ".") / "pythonfmu").resolve() == installed]


def _build_one(spec: FmuSpec, staging: Path, pkg: Path, models: Path, build_id: str, out_dir: Path) -> Path:
    from pythonfmu.builder import FmuBuilder

    work = staging / spec.name
    work.mkdir()
    script = work / f"{spec.name}.py"
    script.write_text(fmu_script(spec, build_id))
    (work / "requirements.txt").write_text("\n".join(spec.requirements) + "\n")
    module, _ = spec.base
    project = [pkg, models, FMU_SRC / "fjedr_fmu_base.py", FMU_SRC / f"{module}.py", work / "requirements.txt"]
    sys.modules.pop(spec.name, None)  # a previous build in this process must not be reused
    path = FmuBuilder.build_FMU(script, dest=staging / "built" / f"{spec.name}.fmu", project_files=project,
                                canGetAndSetFMUstate=True, canSerializeFMUstate=True)
    cls = getattr(importlib.import_module(spec.name), spec.class_name)
    slave = cls(instance_name="fjedr_build", resources=str(staging))
    postprocess(Path(path), slave)
    sys.modules.pop(spec.name, None)
    # built in the staging folder, then renamed into place: an interrupted build leaves no half FMU
    return write_bytes(out_dir / f"{spec.name}.fmu", Path(path).read_bytes())


def build_all(out_dir=DEFAULT_OUT, *, docs=DEFAULT_DOCS, n_values=CONTROLLER_N, models=None) -> list[Path]:
    """Build every FMU into ``out_dir``; regenerate the port reference ``docs`` (None: skip).

    Returns the FMU paths, controllers first.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    specs = fmu_specs(n_values, models)
    _use_installed_pythonfmu()
    added = str(FMU_SRC) not in sys.path
    if added:
        sys.path.insert(0, str(FMU_SRC))
    before = list(sys.path)
    try:
        with tempfile.TemporaryDirectory(prefix="fjedr_fmu_build_") as tmp:
            staging = Path(tmp)
            pkg, models_dir, build_id = _bundle(staging)
            paths = [_build_one(s, staging, pkg, models_dir, build_id, out_dir) for s in specs]
    finally:
        # pythonfmu leaves each script folder on sys.path
        sys.path[:] = [p for p in sys.path if p in before or not p.startswith(tempfile.gettempdir())]
        if added and str(FMU_SRC) in sys.path:
            sys.path.remove(str(FMU_SRC))
    if docs is not None:
        write_docs(paths, docs, specs)
    return paths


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

    by_name = {v.name: v for v in slave.vars.values()}
    units: dict[str, dict] = {}
    variables = root.find("ModelVariables")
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

    pos = list(root).index(cosim) + 1
    if units:
        ud = ET.Element("UnitDefinitions")
        for uname in sorted(units):
            u = ET.SubElement(ud, "Unit", name=uname)
            ET.SubElement(u, "BaseUnit", {b: str(e) for b, e in units[uname].items()})
        root.insert(pos, ud)
    root.insert(list(root).index(variables), ET.Element("DefaultExperiment", DEFAULT_EXPERIMENT))

    ms = root.find("ModelStructure")
    for el in list(ms):
        ms.remove(el)
    outs = ET.SubElement(ms, "Outputs")
    for name, meta in slave.meta.items():
        if meta["causality"] == "output":
            deps = " ".join(str(index[d]) for d in meta["depends"])
            ET.SubElement(outs, "Unknown", index=str(index[name]), dependencies=deps)

    ET.indent(root, space="  ")
    files = {name: data for name, data in entries if name != "modelDescription.xml"}
    guid = content_guid(root, files)
    root.set("guid", guid)
    xml = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"

    _front_linux_binary(files, cosim.get("modelIdentifier"), guid)
    _write_fmu(fmu, xml, files)


def _write_fmu(fmu: Path, xml: bytes, files: dict[str, bytes]) -> None:
    with atomic_open(fmu, "wb") as fh, zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        for name in sorted(files):
            z.writestr(name, files[name])


def _front_linux_binary(files: dict[str, bytes], model: str, guid: str) -> None:
    """Put the pythonfmu linux64 binary of ``files`` (zip members) behind the native loader."""
    linux = f"binaries/linux64/{model}.so"
    if linux not in files:
        return
    inner = f"binaries/linux64/{model}_pythonfmu.so"
    files[inner] = files.pop(linux)
    with tempfile.TemporaryDirectory(prefix="fjedr_loader_") as tmpdir:
        so = Path(tmpdir) / "inner.so"
        so.write_bytes(files[inner])
        files[linux] = compile_loader(model, Path(inner).name, guid, _symbol_offset(so, _PYSTATE_SYMBOL),
                                      Path(tmpdir) / "loader.so")


def add_loader(fmu: Path) -> None:
    """Put the native loader in front of the linux64 binary of any pythonfmu 0.7.0 FMU (GUID kept).

    For FMUs not built by :func:`build_all` (the benchmark's pass-through FMU), so that
    they load and report status as the fjedr FMUs do.
    """
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as z:
        files = {info.filename: z.read(info.filename) for info in z.infolist()}
    xml = files.pop("modelDescription.xml")
    root = ET.fromstring(xml)
    _front_linux_binary(files, root.find("CoSimulation").get("modelIdentifier"), root.get("guid"))
    _write_fmu(fmu, xml, files)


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


def _symbol_offset(so: Path, symbol: str) -> int:
    """Address of ``symbol`` in the symbol table of the shared library ``so`` (via ``nm``)."""
    try:
        out = subprocess.run(["nm", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise BuildError(f"cannot read the symbols of the pythonfmu binary with nm (binutils): {exc}") from None
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == symbol:
            return int(parts[0], 16)
    raise BuildError(f"the pythonfmu binary has no symbol {symbol}: this loader is written for pythonfmu 0.7.0")


def _libpython() -> tuple[str, str]:
    """(soname, absolute path) of the libpython of the interpreter running the build."""
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY") or ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    path = os.path.join(libdir, soname) if soname and libdir else ""
    return soname, (path if os.path.exists(path) else "")


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def compile_loader(model: str, inner: str, guid: str, pystate_offset: int, out: Path) -> bytes:
    """Compile ``fmu_src/fjedr_fmi_loader.c`` for FMU ``model`` with the C compiler ($CC, else cc).

    ``inner`` is the file name of the pythonfmu binary next to the loader, ``guid``
    the GUID the loader accepts, ``pystate_offset`` the address of pythonfmu's
    ``pyState`` in ``inner``.  Returns the shared library's bytes.
    """
    import fmpy

    soname, path = _libpython()
    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    defines = {"FJEDR_MODEL": _c_string(model), "FJEDR_INNER": _c_string(inner), "FJEDR_GUID": _c_string(guid),
               "FJEDR_PYSTATE_OFFSET": hex(pystate_offset), "FJEDR_LIBPYTHON_SONAME": _c_string(soname),
               "FJEDR_LIBPYTHON_PATH": _c_string(path)}
    cmd = [os.environ.get("CC", "cc"), "-std=c99", "-O2", "-Wall", "-shared", "-fPIC", f"-I{headers}"]
    cmd += [f"-D{k}={v}" for k, v in defines.items()]
    cmd += ["-o", str(out), str(LOADER_SRC), "-ldl", "-lpthread"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise BuildError(f"no C compiler for the FMU loader ({cmd[0]}: {exc}); install gcc or set CC") from None
    if proc.returncode != 0:
        raise BuildError(f"compiling {LOADER_SRC.name} failed: {proc.stderr.strip()}")
    return out.read_bytes()


# --------------------------------------------------------------------------- documentation
_GROUP = re.compile(r"^(?P<base>.*?)\[(?P<idx>[0-9,]+)\]$")


def _read_md(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def _rows(root: ET.Element) -> dict[str, list[dict]]:
    """Variables of a modelDescription grouped by base name (``K_D[1..3]`` is one row)."""
    groups: dict[str, dict] = {}
    order = []
    for sv in root.find("ModelVariables"):
        typ = sv[0]
        m = _GROUP.match(sv.get("name"))
        base = m.group("base") if m else sv.get("name")
        desc = re.sub(r" \(joint \d+\)$|, entry \(\d+,\d+\)$", "", sv.get("description", ""))
        key = (base, sv.get("causality"))
        if key not in groups:
            groups[key] = {"base": base, "idx": [], "type": typ.tag, "causality": sv.get("causality"),
                           "variability": sv.get("variability"), "unit": typ.get("unit", ""),
                           "start": [], "min": typ.get("min", ""), "max": typ.get("max", ""), "desc": desc}
            order.append(key)
        g = groups[key]
        if m:
            g["idx"].append(m.group("idx"))
        g["start"].append(typ.get("start", ""))
    by_causality: dict[str, list[dict]] = {}
    for key in order:
        g = groups[key]
        by_causality.setdefault(g["causality"], []).append(g)
    return by_causality


def _name_cell(g: dict) -> str:
    if not g["idx"]:
        return f"`{g['base']}`"
    if "," in g["idx"][0]:
        n = int(g["idx"][-1].split(",")[0])
        return f"`{g['base']}[i,j]`, i, j = 1..{n}"
    return f"`{g['base']}[i]`, i = 1..{len(g['idx'])}"


def _start_cell(g: dict) -> str:
    s = g["start"]
    if len(set(s)) == 1:
        return s[0] if len(s) == 1 else f"{s[0]} (all)"
    return ", ".join(s)


def _table(groups: list[dict], with_start: bool = True, with_limits: bool = False) -> list[str]:
    head = ["name", "type", "unit"] + (["start"] if with_start else []) + (["min", "max"] if with_limits else []) \
        + ["variability", "description"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        cells = [_name_cell(g), g["type"], g["unit"]] + ([_start_cell(g)] if with_start else []) \
            + ([g["min"], g["max"]] if with_limits else []) + [g["variability"], g["desc"].replace("|", "\\|")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def reference_markdown(fmus: list[Path], specs: list[FmuSpec] | None = None) -> str:
    """The generated part of docs/fmu.md: ports and parameters of every FMU, from its modelDescription."""
    out = []
    for fmu in fmus:
        root = _read_md(fmu)
        co = root.find("CoSimulation")
        de = root.find("DefaultExperiment")
        rows = _rows(root)
        out += [f"### `{fmu.name}`", "", root.get("description", ""), "",
                f"- modelIdentifier `{co.get('modelIdentifier')}`, FMI 2.0 co-simulation, "
                f"DefaultExperiment {de.get('startTime')} .. {de.get('stopTime')} s, step {de.get('stepSize')} s",
                f"- {sum(len(g['start']) for g in rows.get('input', []))} inputs, "
                f"{sum(len(g['start']) for g in rows.get('output', []))} outputs, "
                f"{sum(len(g['start']) for g in rows.get('parameter', []))} parameters", ""]
        out += ["Inputs:", ""] + _table(rows.get("input", [])) + [""]
        out += ["Outputs:", ""] + _table(rows.get("output", [])) + [""]
        out += ["Parameters (all `fixed`: set them before `fmi2ExitInitializationMode`):", ""]
        out += _table(rows.get("parameter", []), with_limits=True) + [""]
        if rows.get("local"):
            out += ["Structural constants:", ""] + _table(rows["local"]) + [""]
    return "\n".join(line for line in out if line is not None)


def write_docs(fmus: list[Path], path=DEFAULT_DOCS, specs: list[FmuSpec] | None = None) -> Path:
    """Write docs/fmu.md: the user guide followed by the generated port and parameter reference."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = _GUIDE.replace("{version}", __version__).rstrip() + "\n\n" + reference_markdown(fmus, specs).rstrip() + "\n"
    return write_text(path, text)


_GUIDE = """\
# FMUs: ports, parameters, timing and deployment

<!-- Generated by fjedr.build.fmu_build.write_docs (python build_fmu.py); edit the text in fjedr/build/fmu_build.py. -->

`python build_fmu.py` (or `fjedr.build.fmu_build.build_all(out_dir)`) builds, with pythonfmu 0.7.0,
FMI 2.0 co-simulation FMUs into `build/fmu/` and regenerates this page:

- `fjedr_controller_n1.fmu`, `fjedr_controller_n2.fmu`, `fjedr_controller_n3.fmu`: the FAT
  robust adaptive voltage controller (`fjedr.core.controller.FatController`) for 1, 2, 3 joints;
- `fjedr_plant_<model>.fmu`: one plant per `models/<model>.toml` with a `[rigid]` table
  (`fjedr.core.plant.Plant` integrated by `fjedr.core.integrate.Integrator`).

FMI 2.0 has no arrays: vectors are scalar variables with structured names, 1-based,
`theta[1]`, `u[2]`, `D_hat[1,2]` (row, column).  Parameter names are the keys of the TOML
files (`K_D`, `reference.kind`, `joint.K`, `rigid.m`, `measurement.quantum`), so an error
message of the library names the FMU variable.  Units are declared in `<UnitDefinitions>` in
Modelica syntax (`N.m/rad`, `kg.m2`, `rad/s2`) with their SI base exponents.  Text settings
with a fixed set of values are Integer codes (`velocity`: 1 = measured, 2 = estimated;
`reference.kind`: 1 = sinusoid, 2 = quintic, 3 = external; `disturbance.kind`: 1 = none, ...).
Structural choices (n, and beta of the Fourier basis) are fixed per built FMU and shown as
constants.  Every parameter is `fixed`: the FMU builds the library object from the
parameters in `fmi2ExitInitializationMode`; a value set later is ignored with an error
message.

## Timing (what a master must do to reproduce `fjedr.sim.loop.simulate`)

`fjedr.sim.loop.simulate` is the in-process oracle: at t_k = k Ts it measures the plant state
x_k (sensor sample k), computes the command u_k = controller(t_k, y_k) and holds it over
[t_k, t_k+1] (zero-order hold, `sat(u_k)` applied, `phi(t_k)` held).  The FMUs implement
exactly that with these rules:

- **Plant**: the outputs at a communication point t are those of the state at t: after
  initialisation the state x0 (parameters `x0.*`), after `fmi2DoStep(t, dt)` the state at
  t + dt.  `theta[i]`, `theta_m[i]` are the measured angles (sensor model of the TOML:
  noise, quantisation) with sample index **k = round(t / Ts)** (output `sample`), the same
  index `simulate` uses for x_k.  `fmi2DoStep(t, dt)` integrates over [t, t + dt] with the
  inputs set before the call held: `u` (saturated to ±`joint.u_max` inside, eq. 4) and
  `phi` + built-in disturbance at t.  A step within 1e-9 Ts of Ts is taken as exactly Ts.
- **Controller**: `fmi2DoStep(t, dt)` runs the controller at each sample instant
  t_k = k Ts in [t, t + dt) (t_k computed as k * Ts from the step count) with the inputs
  set before the call, and sets its outputs to the result.  With dt = Ts that is one
  sample: **reading `u` after `fmi2DoStep(t_k, Ts)` gives u_k, computed from the inputs
  at t_k**.  Between sample instants (dt < Ts) the outputs are held.  The outputs have no
  direct feedthrough (`dependencies=""`): they change only in `fmi2DoStep`.

So the master order per macro step k, which reproduces `simulate` bit for bit, is
(Gauss-Seidel, controller first):

```
for k = 0 .. N-1, t_k = k*Ts:
    y_k = plant.get(theta, theta_m [, dtheta])        # state x_k, sample k
    controller.set(y_k); controller.doStep(t_k, Ts)
    u_k = controller.get(u)
    plant.set(u = u_k);  plant.doStep(t_k, Ts)        # x_k -> x_k+1
```

Row k of a result (time t_k) then holds the plant outputs at t_k and the u_k read after the
controller's step at t_k, as in `simulate`.  A **Jacobi** master (all FMUs step, then values
are exchanged once after all have stepped) applies u_k
over [t_k+1, t_k+2]: one sample of extra delay.  No FMU design can avoid that with one
exchange per step, because u_k depends on y_k, which exists only after the plant's step
ending at t_k; such a master reproduces `simulate` with a one-sample transport delay on u.

What the hosts do (each measured against `simulate` in the tests):

| host | stepping order | loop delay | test |
|---|---|---|---|
| `fjedr cosim` (fmpy), default | Gauss-Seidel, controller first | as `simulate` (bit for bit) | `tests/test_cosim.py` |
| `fjedr cosim --order jacobi` | Jacobi | one sample more: `simulate(delay=1)` | `tests/test_cosim.py` |
| the C host of `tests/chost/` | Gauss-Seidel, controller first | as `simulate` (bit for bit) | `tests/test_c_host.py` |
| libcosim (`libcosimpy`) | Jacobi (all FMUs step in parallel) | one sample more | `tests/test_independent_masters.py` |
| `fmucontainer` container FMU | sequential or parallel, as built | as `simulate` / one sample more | `tests/test_independent_masters.py` |
| `ecos` | Jacobi | one sample more | not tested here (needs libtbb) |
| Simulink / Dymola / OpenModelica | the block execution order | as `simulate` if the controller block runs first, else one sample more | not tested here |

With `fmpy simulate` the controller FMU alone behaves the same way: the inputs of the CSV
row at t are set before `doStep(t, Ts)`, and the output row recorded at t + Ts is the command
computed from them; the row at the start time shows the start values (zeros).

```
fmpy simulate build/fmu/fjedr_controller_n1.fmu --input-file in.csv --output-interval 0.01 \\
    --stop-time 2 --output-file out.csv
```

`in.csv` has a `time` column and the input columns (`theta[1]`, `theta_m[1]`, ...); always pass
`--output-interval` equal to Ts (without it fmpy enlarges the step until there are at most
1000 steps).  The matrix outputs `D_hat[i,j]`, `C_hat[i,j]` have a comma in their names: the
header of fmpy's output CSV quotes them, but `fmpy.util.read_csv` splits at every comma, so
read such files with a CSV reader that honours quotes or pass `--output-variables`.

## Use in a Simulink-like tool

- Import the controller FMU as a co-simulation block with **sample time Ts** (parameter
  `Ts`, default 0.01 s); set the same Ts on the plant block (or use a faster plant step,
  the controller then holds its command between samples).
- Wire plant `theta[i]` -> controller `theta[i]`, plant `theta_m[i]` -> controller
  `theta_m[i]`, controller `u[i]` -> plant (or amplifier) `u[i]`.  For the measured-velocity
  variant set `velocity = 1` and wire `dtheta[i]`; for an external trajectory set
  `reference.kind = 3` and wire `theta_d[i]`, `dtheta_d[i]`, `ddtheta_d[i]`.
- The controller block must execute before the plant block in each sample (the order
  above).  If the tool steps the plant first, or feeds the controller output to the plant
  only at the next sample, the loop has one sample more delay than `simulate`; fix the
  execution order (block priorities) where the tool allows it.
- Set the gains (`K_D`, `Kb_hat`, `alpha`, `Lambda`, `Q_*`, `sigma_*`), `omega`,
  `u_max`, `r`, `Ts`, the differentiator time constants `tau_v`, `tau_md` and the reference
  as block parameters; condition (28) of the paper is checked at initialisation.

## What a host needs (a tested recipe per host family)

pythonfmu FMUs embed CPython: the FMU runs its Python code in the interpreter of a Python
host, or starts one.  The FMU carries its Python code (`fjedr`, the thin wrapper,
pythonfmu's runtime) and `models/` in `resources/`, but not numpy/scipy (nor `pin` for the
URDF arm): the interpreter must have them.  `pythonfmu deploy -f X.fmu` installs the FMU's
`resources/requirements.txt` into the Python that runs the command.

On Linux, `binaries/linux64/<id>.so` is a small native loader (`fmu_src/fjedr_fmi_loader.c`,
compiled by the build) in front of pythonfmu's binary (`<id>_pythonfmu.so`).  It loads
libpython with `RTLD_GLOBAL` unless the process already has it (so **no `LD_PRELOAD`**),
starts the interpreter, forwards every FMI call, turns what the FMU logs into the status
of the call (below), checks serialized states and the GUID, and prevents the abort at
exit of pythonfmu 0.7.0 (below).  The libpython it loads is, in this order: the file named
by `FJEDR_LIBPYTHON`, the libpython of the interpreter that built the FMU, the soname
(`libpython3.X.so.1.0`) on the library search path.

- **Python hosts** (fmpy, libcosimpy, `fjedr cosim`): nothing more; the host's interpreter
  is used.  Tested by every FMU test (`tests/test_fmu_*.py`, `tests/test_cosim.py`).
- **C/C++ hosts on Linux** (OMSimulator, ecos, your own master): make numpy/scipy
  importable, nothing else:

  ```
  export PYTHONPATH=$(python3 -c 'import site; print(site.getsitepackages()[0])')   # e.g. a venv's site-packages
  export FJEDR_LIBPYTHON=/path/to/libpython3.11.so.1.0   # only if the FMU was built on another machine
  ```

  `.pth` files of that folder are read by the FMU (the `pin` wheel is found only through
  `cmeel.pth`).  Tested by `tests/test_c_host.py`: a C99 host (`tests/chost/fjedr_host.c`,
  dlopen + the FMI 2.0 calls, every status checked) runs every shipped loop with exactly
  this environment, reproduces `fjedr.sim.loop.simulate` bit for bit, terminates, frees and
  exits 0, also with both FMUs freed and loaded again in one process.
- **Simulink-like tools on Linux** (Simulink's FMU Import block, Dymola, OpenModelica,
  Amesim): they are C/C++ hosts; start the tool from a shell with the `PYTHONPATH` above
  (and `FJEDR_LIBPYTHON` if needed).  Set the block's sample time to Ts and the execution
  order of the previous section.
- **Windows** (Simulink, Dymola, ...): the FMU ships `binaries/win64/<id>.dll`, pythonfmu's
  binary **without** the loader: the directory holding `python3X.dll` of a matching CPython
  3 must be on `PATH` (or next to the host executable), `PYTHONHOME` set to that Python
  and `PYTHONPATH` to its site-packages, with numpy/scipy installed (`pythonfmu deploy`).
  There, refusals are logged with status error but pythonfmu's own status is returned
  (`fmi2ExitInitializationMode` and `fmi2SetFMUstate` return fmi2OK, a refused
  `fmi2DoStep` fmi2Discard); check the log, or use the Linux binaries for a status-driven
  host.  (Not tested here: no Windows host on this machine.)
- Several fjedr FMUs in one process share one interpreter: the first FMU loaded provides
  the `fjedr` package and the thin wrapper modules for all (each FMU script and class has a
  unique name, so any combination can be instantiated together).  FMUs from different
  builds warn when this happens; rebuild them together.

**The abort at exit (fixed).**  A C host that had loaded a plant FMU aborted after
`fmi2FreeInstance` had returned, at `exit` (`free(): corrupted unsorted chunks` in
libgfortran's `close_units`, bundled with scipy).  valgrind shows the cause in pythonfmu
0.7.0: it keeps the interpreter handle in a static `std::shared_ptr` and releases it twice
at exit, by the C++ static destructor (which frees the shared control block) and by its ELF
destructor `finalizePythonInterpreter`, which then decrements counters inside the freed
block; those writes hit glibc's free-list pointers and the next `free` at exit aborts.
The loader registers an exit handler that runs before both and empties the handle, and
it owns the interpreter, so nothing is finalised twice (the interpreter is not finalised
at exit, as in a host that embeds Python and exits).

## Status codes, FMU state, reset, errors

Every failure is reported by the call where it happens, with a log message naming the
variable (messages reach the host only if it instantiated the FMU with logging on; the
return status does not depend on that):

| failure | call | status |
|---|---|---|
| parameter out of range, condition (28), unknown code | `fmi2ExitInitializationMode` (and every later `fmi2DoStep`) | fmi2Error |
| non-finite input (NaN, ±Inf) | the `fmi2DoStep` that would use it (state unchanged) | fmi2Error |
| negative or non-finite step, step of more than `MAX_SAMPLES_PER_STEP` = 100000 samples Ts (e.g. `doStep(0, 1e9)`, or Ts = 1e-300 then `doStep(0, 0.01)`) | `fmi2DoStep` (refused at once, state unchanged) | fmi2Error |
| bytes that are not a state of this FMU (random, truncated, another FMU, another n, other layout version, CRC mismatch) | `fmi2DeSerializeFMUstate` | fmi2Error |
| a well-formed state that does not fit (wrong shapes) | `fmi2SetFMUstate` (applied all or nothing: nothing changes) | fmi2Error |
| unknown value reference, wrong type | `fmi2Get*` / `fmi2Set*` | fmi2Error |
| setting an output, a constant or a fixed parameter after initialisation | `fmi2Set*` (value ignored) | fmi2Error |
| illegal call sequence (`fmi2DoStep` before initialisation, `fmi2ExitInitializationMode` twice, `fmi2Terminate` before initialisation) | that call (ignored) | fmi2Error |
| a GUID of another build | `fmi2Instantiate` | NULL |
| several samples in one step (inputs held) | `fmi2DoStep` (once) | fmi2Warning |

A refused call leaves the instance usable (an FMI 2.0 host may retry from a saved state).
On Linux the loader gives these statuses: every call returns the worse of pythonfmu's
status and the worst status the FMU logged during the call.  With logging off, messages
are not kept: the Python-side queue is drained after every call and capped at
`LOG_QUEUE_MAX` = 200 entries if a host never drains it.  `tests/test_fmu_status.py`
checks every row from fmpy and from the C host; `tests/test_fuzz_fmi.py` runs random legal
and illegal call sequences on every FMU against this table (`FJEDR_FUZZ_EXAMPLES=500` for a
longer run than CI's 12 per FMU).

- The plant outputs are declared `initial="exact"` with the start values of the default
  initial state (x0 = 0); with other `x0.*` parameters they take the values of that state
  at `fmi2ExitInitializationMode`.
- `canGetAndSetFMUstate` and `canSerializeFMUstate` are true.  The state is the whole
  internal state as JSON (no pickle): parameters, inputs, outputs and the controller state
  (`FatController.get_state()`: weights, differentiator memories, sample counter), or the
  plant state vector, time and sample counter.  Serialized, it is one header line
  `FJEDR-FMU-STATE <version> <modelIdentifier> <CRC-32> <length>` and the JSON
  (`fjedr.fmi.fmu_state`).  Restoring it continues bit-identically; a state with other
  parameters rebuilds the library object first.
- `fmi2Reset` returns to the state after instantiation (parameters at their start values);
  a new initialisation then reproduces the first run.
- The GUID is a content hash (SHA-256) of the modelDescription.xml without its `guid` and
  `generationDateAndTime` and of every file in `resources/`: the same sources build the
  same GUID, any change to a variable, a start value, a bundled module or a model file a
  new one (`fjedr.build.fmu_build.content_guid`).
- Nothing raised inside the Python code escapes into pythonfmu (that would be `fmi2Fatal`
  and destroy the instance): the host process survives every bad input.

## Reference (generated from each modelDescription.xml, fjedr {version})
"""
