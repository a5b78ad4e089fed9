"""Exported function names of a shared library, read from the file: ELF, PE (DLL) and Mach-O (thin or universal).

No tool of the target platform is needed, so the binaries of every FMI platform can be
checked on any machine::

    exported_symbols(Path("binaries/win64/x.dll"))    # {"x86_64": {"fmi2DoStep", ...}}
"""
from __future__ import annotations

import struct
from pathlib import Path

__all__ = ["exported_symbols"]


def exported_symbols(path) -> dict[str, set[str]]:
    """{architecture: exported names} of the shared library at ``path`` (one entry per Mach-O slice)."""
    data = Path(path).read_bytes()
    if data[:4] == b"\x7fELF":
        return {"x86_64" if struct.unpack_from("<H", data, 18)[0] == 62 else "elf": _elf(data)}
    if data[:2] == b"MZ":
        return {"x86_64": _pe(data)}
    magic = struct.unpack_from(">I", data, 0)[0]
    if magic == 0xCAFEBABE:  # universal: big-endian fat header
        out = {}
        for i in range(struct.unpack_from(">I", data, 4)[0]):
            cputype, _, offset, size, _ = struct.unpack_from(">iiIII", data, 8 + 20 * i)
            out[_CPU.get(cputype, str(cputype))] = _macho(data[offset:offset + size])
        return out
    if struct.unpack_from("<I", data, 0)[0] == 0xFEEDFACF:
        return {_CPU.get(struct.unpack_from("<i", data, 4)[0], "?"): _macho(data)}
    raise ValueError(f"{path}: not an ELF, PE or Mach-O file")


_CPU = {0x01000007: "x86_64", 0x0100000C: "arm64"}


def _cstr(data: bytes, off: int) -> str:
    end = data.index(b"\0", off)
    return data[off:end].decode("ascii", "replace")


def _elf(data: bytes) -> set[str]:
    """Global defined symbols of .dynsym (64-bit little-endian ELF)."""
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize) for i in range(shnum)]
    names = set()
    for sh in sections:
        if sh[1] != 11:  # SHT_DYNSYM
            continue
        strtab = sections[sh[6]]
        for k in range(sh[5] // 24):
            st_name, st_info, _, st_shndx, _, _ = struct.unpack_from("<IBBHQQ", data, sh[4] + 24 * k)
            if st_shndx != 0 and (st_info >> 4) in (1, 2) and (st_info & 0xF) == 2:  # defined global FUNC
                names.add(_cstr(data, strtab[4] + st_name))
    return names


def _pe(data: bytes) -> set[str]:
    """Names in the export directory of a PE32+ DLL."""
    pe, = struct.unpack_from("<I", data, 0x3C)
    nsec, = struct.unpack_from("<H", data, pe + 6)
    opt_size, = struct.unpack_from("<H", data, pe + 20)
    opt = pe + 24
    if struct.unpack_from("<H", data, opt)[0] != 0x20B:
        raise ValueError("not a PE32+ (64-bit) image")
    export_rva, _ = struct.unpack_from("<II", data, opt + 112)
    secs = [struct.unpack_from("<8sIIII", data, opt + opt_size + 40 * i) for i in range(nsec)]

    def off(rva):
        for _, vsize, va, rawsize, raw in secs:
            if va <= rva < va + max(vsize, rawsize):
                return raw + rva - va
        raise ValueError(f"RVA {rva:#x} outside every section")

    if export_rva == 0:
        return set()
    e = off(export_rva)
    n_names, = struct.unpack_from("<I", data, e + 24)
    names_rva, = struct.unpack_from("<I", data, e + 32)
    table = off(names_rva)
    return {_cstr(data, off(struct.unpack_from("<I", data, table + 4 * i)[0])) for i in range(n_names)}


def _macho(data: bytes) -> set[str]:
    """External defined symbols of the LC_SYMTAB of a 64-bit Mach-O image (leading '_' removed)."""
    ncmds, = struct.unpack_from("<I", data, 16)
    p = 32
    names = set()
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, p)
        if cmd == 0x2:  # LC_SYMTAB
            symoff, nsyms, stroff, _ = struct.unpack_from("<IIII", data, p + 8)
            for k in range(nsyms):
                strx, ntype, nsect, _, _ = struct.unpack_from("<IBBHQ", data, symoff + 16 * k)
                if (ntype & 0x0E) == 0x0E and (ntype & 0x01) and not (ntype & 0xE0):  # N_SECT | N_EXT
                    name = _cstr(data, stroff + strx)
                    names.add(name[1:] if name.startswith("_") else name)
        p += size
    return names
