"""``python -m fjedr.fmi.ssp_tool``: regenerate the shipped ``models/ssp/<loop>.ssd`` from built FMUs, or pack ``.ssp`` files."""
from __future__ import annotations

import argparse

from .ssd import write_ssd
from .ssp import LOOPS, build_loop_ssp, default_loop_system, shipped_ssd

__all__ = ["main"]


def main(argv=None) -> int:
    """Write the .ssd of each loop (or pack its .ssp with --pack); print the paths."""
    ap = argparse.ArgumentParser(prog="python -m fjedr.fmi.ssp_tool",
                                 description="regenerate models/ssp/<loop>.ssd from built FMUs, or pack .ssp files")
    ap.add_argument("--fmu-dir", default="build/fmu", help="directory of the built FMUs (default: build/fmu)")
    ap.add_argument("--pack", action="store_true", help="pack <fmu-dir>/fjedr_loop_<loop>.ssp instead")
    ap.add_argument("loops", nargs="*", default=list(LOOPS), help=f"loops (default: all: {', '.join(LOOPS)})")
    args = ap.parse_args(argv)
    for loop in args.loops:
        if args.pack:
            print(build_loop_ssp(loop, args.fmu_dir))
        else:
            print(write_ssd(default_loop_system(loop, args.fmu_dir), shipped_ssd(loop)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
