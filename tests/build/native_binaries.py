"""Checks of the binaries inside a native FMU: which platforms, which architectures, which exported names."""
from __future__ import annotations

import zipfile
from pathlib import Path

from fjedr.build.native.exports import exported_symbols
from fjedr.build.native_fmi3 import function_types
from fjedr.build.native_fmu import FMI_FUNCTIONS


def binaries(fmu: Path, tmp: Path) -> dict[str, dict[str, set[str]]]:
    """``binaries/<platform>/<file>`` of ``fmu`` -> {architecture: exported names} (extracted into ``tmp``)."""
    out = {}
    with zipfile.ZipFile(fmu) as z:
        for name in z.namelist():
            if name.startswith("binaries/") and not name.endswith("/"):
                f = Path(tmp) / f"{Path(fmu).stem}_{name.split('/')[1]}_{Path(name).name}"
                f.write_bytes(z.read(name))
                out[name] = exported_symbols(f)
    return out


def assert_fmi2_binaries(fmu: Path, tmp: Path, platforms) -> None:
    """One binary per platform in ``platforms``; darwin64 one universal binary with both slices; every slice
    exports every FMI 2.0 function."""
    bins = binaries(fmu, tmp)
    assert {b.split("/")[1] for b in bins} == set(platforms), sorted(bins)
    for b, arches in bins.items():
        assert set(arches) == ({"arm64", "x86_64"} if b.startswith("binaries/darwin64/") else {"x86_64"}), b
        for arch, names in arches.items():
            assert set(FMI_FUNCTIONS) <= names, (b, arch, set(FMI_FUNCTIONS) - names)


def assert_fmi3_binaries(fmu: Path, tmp: Path, platforms) -> None:
    """One binary per FMI 3.0 platform folder in ``platforms``; each exports every FMI 3.0 function and no FMI
    2.0 name (the plant's FMI 2.0 code is static, the controller's renamed to names of this FMU)."""
    wanted = {name for _, name, _ in function_types()}
    stem = Path(fmu).stem
    bins = binaries(fmu, tmp)
    assert {b.split("/")[1] for b in bins} == set(platforms), sorted(bins)
    for b, arches in bins.items():
        for arch, exported in arches.items():
            assert wanted <= exported, (b, arch, wanted - exported)
            assert not any(e.startswith("fmi2") or e.startswith("fj2_") for e in exported), b
            assert all(e.startswith(("fmi3", stem)) or not e.startswith(("fmi", "fjedr")) for e in exported), b
