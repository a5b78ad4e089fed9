"""``fjedr simulate``: the closed loop in-process (:func:`fjedr.sim.loop.simulate`) or in C, written as result.csv + summary.json."""
from __future__ import annotations

from ..build.native.engine import simulate_native
from ..core.argtypes import out_dir
from ..core.params import load_plant
from ..core.presets import make_controller
from ..sim.loop import simulate, write_result
from .options import CONTROLLER_HELP, DEFAULT_CONTROLLER, DEFAULT_PLANT, add_run_arguments

__all__ = ["add_arguments", "cmd_simulate", "print_summary"]


def add_arguments(sp) -> None:
    """The options of ``fjedr simulate``."""
    sp.add_argument("--plant", default=DEFAULT_PLANT, help="plant TOML file or shipped model name "
                    f"(default: {DEFAULT_PLANT})")
    sp.add_argument("--controller", default=DEFAULT_CONTROLLER, help=CONTROLLER_HELP)
    add_run_arguments(sp)
    sp.add_argument("--out", type=out_dir, default="out/simulate", help="output directory (default: out/simulate/)")
    sp.add_argument("--engine", choices=("inprocess", "native"), default="inprocess",
                    help="inprocess: fjedr.sim (numpy, the reference); native: the C controller and C plant in one "
                         "call (FAT on single_link / planar_2link plants and serial revolute URDF arms; same rows to 1e-12) "
                         "(default: inprocess)")


def print_summary(label: str, s: dict) -> None:
    """One line of a run's summary: rms|e|, max|e|, max|u| and the saturated share per joint."""

    def f(xs, fmt="{:.4f}"):
        return ", ".join(fmt.format(x) for x in xs)

    print(f"{label:<28} rms|e| [rad] {f(s['rms_error'])}   max|e| [rad] {f(s['max_abs_error'])}   "
          f"max|u| [V] {f(s['max_abs_u'], '{:.2f}')}   saturated {f(s['saturation_fraction'], '{:.1%}')}")


def cmd_simulate(args) -> int:
    """``fjedr simulate``: run the loop in-process (or natively), write result.csv + summary.json."""
    plant = load_plant(args.plant)
    ctrl, label, kind = make_controller(args.controller, plant, args.ts)
    if args.engine == "native":

        res = simulate_native(plant, ctrl, stop_time=args.stop_time, ts=args.ts)
    else:
        res = simulate(plant, ctrl, stop_time=args.stop_time, ts=args.ts)
    out = write_result(res, args.out, {"controller": label, "controller_kind": kind, "engine": args.engine})
    print_summary(f"{plant.name} / {label}", res.summary)
    print(f"wrote {out / 'result.csv'} and {out / 'summary.json'}")
    return 0
