"""C compilers for the native controller: the system compiler for this machine, ``zig cc`` for the others.

The FMI 2.0 platforms fjedr builds for, and the zig target triple of each::

    linux64   x86_64-linux-gnu.2.17 (or the system C compiler, ``cc``)
    win64     x86_64-windows-gnu
    darwin64  x86_64-macos and aarch64-macos, joined into one universal (fat) Mach-O file

Every compile uses ``-std=c99 -O3 -ffp-contract=off`` (no fused multiply-add, so every
platform rounds like numpy does) and links libm only.
"""
from __future__ import annotations

import os
import shutil
import struct
import subprocess
import tempfile
import sys
from pathlib import Path

from ...errors import RunError

__all__ = ["CFLAGS", "ZIG_TARGETS", "NativeBuildError", "system_cc", "zig_available", "compile_shared",
           "compile_executable", "lipo", "library_suffix"]

CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra")
ZIG_TARGETS = {
    "linux64": ("x86_64-linux-gnu.2.17",),
    "win64": ("x86_64-windows-gnu",),
    "darwin64": ("x86_64-macos", "aarch64-macos"),
}
"""FMI 2.0 binaries folder -> zig target triples (darwin64: both slices of one universal binary)."""


def library_suffix(system: str) -> str:
    """The file ending of a shared library for ``system``: a ``sys.platform``, an FMI binaries folder (``win64``,
    ``x86_64-darwin``) or a zig target (``x86_64-macos``): ``.dylib`` on macOS, ``.dll`` on Windows, else ``.so``."""
    if "darwin" in system or "macos" in system:
        return ".dylib"
    return ".dll" if "win" in system else ".so"


class NativeBuildError(RunError, RuntimeError):
    """A compiler is missing or a compile failed (the message holds the command and its output)."""


def system_cc() -> str:
    """The host C compiler: $CC, else cc, gcc or clang on PATH."""
    for cand in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand.split()[0]):
            return cand
    raise NativeBuildError("no C compiler found (set CC, or install gcc or clang)")


def zig_available() -> bool:
    """True if ``python -m ziglang`` (PyPI ``ziglang``, extra ``native``) is installed."""
    import importlib.util

    return importlib.util.find_spec("ziglang") is not None


def _cc(target: str | None) -> list[str]:
    if target is None:
        return system_cc().split()
    if not zig_available():
        raise NativeBuildError(f"cross-compiling for {target} needs the zig toolchain: pip install 'fjedr[native]'")
    # -s: without its symbol table and debug directory the linked file does not depend on the folder it was
    # built in (zig's linkers hash the output path into the PE timestamp and CodeView GUID, the Mach-O UUID), so
    # two machines build the same bytes and the FMU the same GUID; the exported names stay (and a Mach-O
    # library gets the install name @rpath/<file>, see compile_shared)
    return [sys.executable, "-m", "ziglang", "cc", "-target", target, "-s"]


def _run(cmd: list[str]) -> None:
    env = dict(os.environ)
    env.setdefault("ZIG_GLOBAL_CACHE_DIR", str(Path.home() / ".cache" / "zig"))
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise NativeBuildError(f"compile failed ({proc.returncode}): {' '.join(map(str, cmd))}\n"
                               f"{proc.stdout}{proc.stderr}")


def compile_shared(sources, out, *, target: str | None = None, include=(), defines: dict | None = None) -> Path:
    """Compile C ``sources`` into the shared library ``out`` (host compiler if ``target`` is None)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = _cc(target) + list(CFLAGS) + ["-shared"]
    if target is None or "linux" in target:
        cmd.append("-fPIC")
    if target is not None and "macos" in target:  # its install name, not the path it was built at
        cmd.append(f"-Wl,-install_name,@rpath/{out.name}")
    cmd += [f"-I{p}" for p in include]
    cmd += [f"-D{k}={v}" for k, v in (defines or {}).items()]
    # compiled under its final name in a private folder: a DLL records its own file name, so a
    # temporary name would make every compile's bytes differ
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp = tmpdir / out.name
    cmd += [str(s) for s in sources] + ["-o", str(tmp)]
    if target is None or "windows" not in target:
        cmd.append("-lm")
    try:
        _run(cmd)
        try:
            os.link(tmp, out)  # the first finished compile wins: a library in the cache never changes under a reader
        except FileExistsError:
            pass
        except OSError:        # no hard links here: atomic replace, a concurrent loader never sees half a file
            if not out.exists():
                tmp.replace(out)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return out


def compile_executable(sources, out, *, include=(), defines: dict | None = None, libs=("m", "dl")) -> Path:
    """Compile and link a host executable (the C examples and hosts of the tests)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = _cc(None) + list(CFLAGS) + [f"-I{p}" for p in include]
    cmd += [f"-D{k}={v}" for k, v in (defines or {}).items()]
    cmd += [str(s) for s in sources] + ["-o", str(out)] + [f"-l{lib}" for lib in libs]
    _run(cmd)
    return out


def lipo(slices: list[Path], out: Path) -> Path:
    """Join thin Mach-O files (one per architecture) into one universal binary ``out``.

    The fat header (big-endian): magic 0xcafebabe, count, then per slice cputype,
    cpusubtype, offset, size, align (2^14); slices are placed at 16 KiB boundaries.
    """
    datas = [Path(p).read_bytes() for p in slices]
    align = 14
    header = struct.pack(">II", 0xCAFEBABE, len(datas))
    offset = 1 << align
    entries, body = b"", b""
    for data in datas:
        magic, cputype, cpusubtype = struct.unpack("<III", data[:12])
        if magic != 0xFEEDFACF:
            raise NativeBuildError(f"not a 64-bit little-endian Mach-O file: {slices[datas.index(data)]}")
        entries += struct.pack(">iiIII", cputype, cpusubtype, offset, len(data), align)
        pad = (-(offset + len(data))) % (1 << align)
        body += data + b"\0" * pad
        offset += len(data) + pad
    first = header + entries
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(first + b"\0" * ((1 << align) - len(first)) + body)
    return out
