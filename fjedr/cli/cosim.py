"""``fjedr cosim``: co-simulate a controller FMU and a plant FMU with fjedr's fmpy master (:mod:`fjedr.fmi.cosim`)."""
from __future__ import annotations

import sys
from pathlib import Path

from ..core.argtypes import out_dir, positive_float
from ..core.params import ParamError
from ..fmi.cosim import DEFAULT_FMU_DIR, ORDERS, CosimError, cosim, default_fmus
from ..sim.loop import write_result

__all__ = ["add_arguments", "cmd_cosim"]


def add_arguments(ap) -> None:
    """Add the ``fjedr cosim`` options to an argparse parser."""

    ap.add_argument("--controller", default=None,
                    help=f"controller FMU (default: {DEFAULT_FMU_DIR}/fjedr_controller_n1.fmu, built if missing)")
    ap.add_argument("--plant", default=None,
                    help=f"plant FMU (default: {DEFAULT_FMU_DIR}/fjedr_plant_single_link_rig.fmu, built if missing)")
    ap.add_argument("--ssd", default=None, help="SystemStructure.ssd or .ssp giving the connections and parameter "
                    "bindings (default: models/ssp/<plant model>.ssd)")
    ap.add_argument("--map", default=None, metavar="FILE",
                    help="port map TOML of a plant FMU with its own names (docs/foreign_plants.md; "
                         "`fjedr map-template PLANT.fmu` writes one to fill in)")
    ap.add_argument("--stop-time", type=positive_float, default=20.0, help="run length in s (default: 20)")
    ap.add_argument("--step", type=positive_float, default=0.01, help="macro step in s (default: 0.01)")
    ap.add_argument("--order", choices=ORDERS, default="gauss-seidel",
                    help="gauss-seidel: controller then plant, no extra delay (= simulate); "
                         "jacobi: parallel, one-step command delay (default: gauss-seidel)")
    ap.add_argument("--out", type=out_dir, default="out/cosim", help="output directory (default: out/cosim/)")


def cmd_cosim(args) -> int:
    """``fjedr cosim``: run the loop, write result.csv + summary.json, print a one-line summary."""
    controller, plant = args.controller, args.plant
    if controller is None or plant is None:
        c_def, p_def = default_fmus(build=True)
        controller, plant = controller or c_def, plant or p_def
    try:
        res = cosim(controller, plant, stop_time=args.stop_time, step=args.step, order=args.order,
                    connections=getattr(args, "ssd", None), port_map=getattr(args, "map", None))
    except ParamError:
        raise  # a bad option or file (a port map too): fjedr.cli prints it, exit 2
    except (CosimError, ValueError) as exc:
        print(f"fjedr cosim: error: {exc}", file=sys.stderr)
        return 1
    out = write_result(res, args.out)
    s = res.summary

    def f(xs, fmt="{:.4f}"):
        return ", ".join(fmt.format(x) for x in xs)

    print(f"cosim {Path(str(controller)).stem} + {Path(str(plant)).stem} ({args.order}, step {args.step:g} s, "
          f"{s['samples']} samples, {s['wall_time_s']:.2f} s wall): rms|e| [rad] {f(s['rms_error'])}   "
          f"max|e| [rad] {f(s['max_abs_error'])}   max|u| [V] {f(s['max_abs_u'], '{:.2f}')}   "
          f"saturated {f(s['saturation_fraction'], '{:.1%}')} -> {out / 'result.csv'}")
    return 0
