"""The native loader in front of every pythonfmu linux64 binary (``fmu_src/fjedr_fmi_loader.c``).

It loads libpython globally before the pythonfmu binary, reports status codes and fixes the
abort at exit (docs/fmu.md); :func:`compile_loader` compiles it per FMU, :func:`add_loader`
puts it into any pythonfmu 0.7.0 FMU.
"""
from __future__ import annotations

import os
import subprocess
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from ..errors import RunError
from ..core.atomic import atomic_open
from .specs import FMU_SRC

__all__ = ["BuildError", "LOADER_SRC", "compile_loader", "add_loader", "front_linux_binary", "write_fmu"]

LOADER_SRC = FMU_SRC / "fjedr_fmi_loader.c"
"""The native front of every linux64 FMU binary (libpython, status codes, state check, exit fix)."""
NATIVE_SRC = Path(__file__).resolve().parent / "native"
"""The native C sources (the loader includes their ``fmi_live.h``)."""
_PYSTATE_SYMBOL = "_ZN12_GLOBAL__N_17pyStateE"
"""pythonfmu 0.7.0's static interpreter handle (see the exit fix in fjedr_fmi_loader.c)."""


class BuildError(RunError, RuntimeError):
    """The FMUs cannot be built here (no C compiler, unexpected pythonfmu binary)."""


def write_fmu(fmu: Path, xml: bytes, files: dict[str, bytes]) -> None:
    """Write the FMU archive ``fmu`` (atomically): its modelDescription.xml, then the other members by name."""
    with atomic_open(fmu, "wb") as fh, zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", xml)
        for name in sorted(files):
            z.writestr(name, files[name])



def front_linux_binary(files: dict[str, bytes], model: str, guid: str) -> None:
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
    front_linux_binary(files, root.find("CoSimulation").get("modelIdentifier"), root.get("guid"))
    write_fmu(fmu, xml, files)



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
    cmd = [os.environ.get("CC", "cc"), "-std=c99", "-O2", "-Wall", "-shared", "-fPIC", f"-I{headers}",
           f"-I{NATIVE_SRC}"]  # fmi_live.h, shared with the native controller FMU
    cmd += [f"-D{k}={v}" for k, v in defines.items()]
    cmd += ["-o", str(out), str(LOADER_SRC), "-ldl", "-lpthread"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise BuildError(f"no C compiler for the FMU loader ({cmd[0]}: {exc}); install gcc or set CC") from None
    if proc.returncode != 0:
        raise BuildError(f"compiling {LOADER_SRC.name} failed: {proc.stderr.strip()}")
    return out.read_bytes()
