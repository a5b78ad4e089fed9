"""The cross-compiled binaries of the native FMUs (zig cc): every platform a user's build gets.

The fast suite builds this machine's binary only (``fmu_fixtures.native_dir``, ``--host-only``); here one
controller and one plant are cross-compiled for macOS (both slices of the universal binary, and the
FMI 3.0 arm64 folder), and the slow test checks every FMU of ``fjedr build-fmu --native`` on every
platform, Windows included (on a fresh machine zig first builds the Windows C library: minutes).
"""
from __future__ import annotations

import pytest

from fmu_fixtures import native_cross_dir  # noqa: F401
from fjedr.build.native_fmi3 import FMI3_PLATFORMS, build_native_plants_fmi3
from fjedr.build.native_fmu import NATIVE_PLATFORMS, build_native
from fjedr.build.native_plant_fmu import native_plant_models
from fjedr.build.native.toolchain import compile_shared, zig_available
from native_binaries import assert_fmi2_binaries, assert_fmi3_binaries

needs_zig = pytest.mark.skipif(not zig_available(), reason="cross-compiling needs the ziglang package (extra 'native')")


@needs_zig
def test_a_controller_and_a_plant_cross_compile_for_macos(tmp_path):
    (fmu,) = build_native(tmp_path, n_values=(1,), platforms=("linux64", "darwin64"))
    assert_fmi2_binaries(fmu, tmp_path, {"linux64", "darwin64"})
    (fmu3,) = build_native_plants_fmi3(tmp_path, models=["single_link_rig"], platforms=("aarch64-darwin",))
    assert_fmi3_binaries(fmu3, tmp_path, {"aarch64-darwin"})


@pytest.mark.slow
@pytest.mark.parametrize("name", [f"fjedr_controller_native_n{n}" for n in (1, 2, 3)]
                         + [f"fjedr_plant_native_{m}" for m in native_plant_models()])
def test_every_fmi2_fmu_has_every_platform(native_cross_dir, name, tmp_path):
    assert_fmi2_binaries(native_cross_dir / f"{name}.fmu", tmp_path, NATIVE_PLATFORMS)


@pytest.mark.slow
@pytest.mark.parametrize("name", [f"fjedr_controller_native3_n{n}" for n in (1, 2, 3)]
                         + [f"fjedr_plant_native3_{m}" for m in native_plant_models()])
def test_every_fmi3_fmu_has_every_platform(native_cross_dir, name, tmp_path):
    assert_fmi3_binaries(native_cross_dir / f"{name}.fmu", tmp_path, FMI3_PLATFORMS)


def _twice_built(tmp_path, target: str, suffix: str) -> tuple[bytes, bytes]:
    src = tmp_path / "twice.c"
    src.write_text("double fj_twice(double x) { return 2.0 * x; }\n")
    return tuple(compile_shared([src], tmp_path / folder / f"lib{suffix}", target=target).read_bytes()
                 for folder in ("a", "another_folder"))


@needs_zig
def test_a_cross_compiled_library_does_not_depend_on_its_build_folder(tmp_path):
    """The bytes (so the FMU's GUID) are the same on every machine: the Mach-O UUID is not a hash of the path."""
    a, b = _twice_built(tmp_path, "aarch64-macos", ".dylib")
    assert a == b


@pytest.mark.slow
@needs_zig
def test_a_windows_library_does_not_depend_on_its_build_folder(tmp_path):
    """Nor the PE timestamp and CodeView GUID of a DLL (zig's first Windows compile builds its C library: slow)."""
    a, b = _twice_built(tmp_path, "x86_64-windows-gnu", ".dll")
    assert a == b
