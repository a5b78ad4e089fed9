"""``fjedr build-fmu``: every FMU, and an SSP archive per default loop (or the native C FMUs)."""
from __future__ import annotations

from ..build.fmu_build import build_all
from ..build.native_common import HOST_PLATFORM
from ..build.native_fmi3 import FMI3_HOST_PLATFORM, build_native_controllers_fmi3, build_native_plants_fmi3
from ..build.native_fmu import build_native
from ..build.native_plant_fmu import build_native_plants
from ..core.argtypes import out_dir
from ..errors import InputError
from ..fmi.ssp import LOOPS, build_loop_ssp

__all__ = ["add_arguments", "cmd_build_fmu"]


def add_arguments(bp) -> None:
    """The options of ``fjedr build-fmu``."""
    bp.add_argument("--out", type=out_dir, default="build/fmu", help="output directory (default: build/fmu/)")
    bp.add_argument("--native", action="store_true",
                    help="build the native C FMUs instead: controllers fjedr_controller_native_n<k>.fmu and the "
                         "plants fjedr_plant_native_<model>.fmu of every shipped model, and both as FMI 3.0 FMUs "
                         "fjedr_controller_native3_n<k>.fmu, fjedr_plant_native3_<model>.fmu (sources, "
                         "linux64 binary; win64 and darwin64 with the ziglang package: pip install 'fjedr[native]')")
    bp.add_argument("--host-only", action="store_true",
                    help="with --native: this machine's binary only (linux64 / x86_64-linux), no cross-compiles "
                         "(seconds instead of minutes on a fresh machine, where zig first builds the Windows C library)")


def cmd_build_fmu(args) -> int:
    """Every FMU, and one SSP archive per default loop (the shipped .ssd with its two FMUs)."""

    if args.host_only and not args.native:
        raise InputError("--host-only applies to the native FMUs only: add --native")
    if args.native:
        fmi2, fmi3 = ((HOST_PLATFORM,), (FMI3_HOST_PLATFORM,)) if args.host_only else (None, None)
        paths = build_native(args.out, platforms=fmi2) + build_native_plants(args.out, platforms=fmi2)
        paths += build_native_controllers_fmi3(args.out, platforms=fmi3) + build_native_plants_fmi3(args.out, platforms=fmi3)
    else:
        paths = build_all(args.out, docs=None)
        paths += [build_loop_ssp(loop, args.out) for loop in LOOPS]
    for p in paths:
        print(p)
    return 0
