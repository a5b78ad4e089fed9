"""The ``fjedr`` command line.  Heavy imports happen inside each subcommand."""
from __future__ import annotations

import argparse
import sys

__all__ = ["main"]

DEFAULT_PLANT = "single_link_rig"


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive finite number of seconds")
    return v


def _print_summary(label: str, s: dict) -> None:
    def f(xs, fmt="{:.4f}"):
        return ", ".join(fmt.format(x) for x in xs)

    print(f"{label:<28} rms|e| [rad] {f(s['rms_error'])}   max|e| [rad] {f(s['max_abs_error'])}   "
          f"max|u| [V] {f(s['max_abs_u'], '{:.2f}')}   saturated {f(s['saturation_fraction'], '{:.1%}')}")


def cmd_simulate(args) -> int:
    from .params import load_plant
    from .presets import make_controller
    from .sim import simulate, write_result

    plant = load_plant(args.plant)
    ctrl, label, kind = make_controller(args.controller, plant, args.ts)
    res = simulate(plant, ctrl, stop_time=args.stop_time, ts=args.ts)
    out = write_result(res, args.out, {"controller": label, "controller_kind": kind})
    _print_summary(f"{plant.name} / {label}", res.summary)
    print(f"wrote {out / 'result.csv'} and {out / 'summary.json'}")
    return 0


REPRODUCE_PRESETS = ("fat", "paper")


def cmd_reproduce(args) -> int:
    """Section 5 of the paper: single_link_rig, theta(0) = 0, 20 s, Ts = 10 ms, tuned and paper presets."""
    from pathlib import Path

    from .figures import paper_figures
    from .params import load_plant
    from .presets import make_controller
    from .sim import simulate, write_result

    plant = load_plant(args.plant)
    out = Path(args.out)
    print(f"Reproducing the experiment of section 5 on {plant.name}: theta_d = 1 - 0.5 sin(0.4 pi t), "
          f"theta(0) = 0, {args.stop_time:g} s, Ts = {args.ts * 1e3:g} ms")
    for preset in REPRODUCE_PRESETS:
        ctrl, label, kind = make_controller(preset, plant, args.ts)
        res = simulate(plant, ctrl, stop_time=args.stop_time, ts=args.ts)
        label = "tuned" if preset == "fat" else preset
        write_result(res, out / label, {"controller": label, "controller_kind": kind})
        figs = paper_figures(res, out / "figures", label, plant.joint.u_max)
        _print_summary(f"{plant.name} / {label}", res.summary)
        print(f"  -> {out / label}/result.csv, summary.json, {len(figs)} figures in {out / 'figures'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fjedr", description="Robust adaptive (FAT) control of voltage-saturated "
                                 "flexible-joint electrically driven robots: simulation, FMUs, analysis.")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    sp = sub.add_parser("simulate", help="run the closed loop in-process and write result.csv + summary.json")
    sp.add_argument("--plant", default=DEFAULT_PLANT, help="plant TOML file or shipped model name "
                    f"(default: {DEFAULT_PLANT})")
    sp.add_argument("--controller", default="baseline", help="baseline | fat | paper | TOML file (default: baseline)")
    sp.add_argument("--stop-time", type=_positive, default=20.0, help="run length in s (default: 20)")
    sp.add_argument("--ts", type=_positive, default=0.01, help="controller sample time in s (default: 0.01)")
    sp.add_argument("--out", default="out", help="output directory (default: out/)")
    sp.set_defaults(func=cmd_simulate)

    rp = sub.add_parser("reproduce", help="the paper's experiment (section 5) with the tuned and the paper preset")
    rp.add_argument("--plant", default=DEFAULT_PLANT, help=f"plant (default: {DEFAULT_PLANT}, the paper's rig)")
    rp.add_argument("--stop-time", type=_positive, default=20.0, help="run length in s (default: 20)")
    rp.add_argument("--ts", type=_positive, default=0.01, help="controller sample time in s (default: 0.01)")
    rp.add_argument("--out", default="out", help="output directory (default: out/)")
    rp.set_defaults(func=cmd_reproduce)
    return ap


def main(argv=None) -> int:
    from .params import ParamError

    ap = build_parser()
    args = ap.parse_args(argv)
    if not getattr(args, "func", None):
        ap.print_help()
        return 0
    try:
        return args.func(args)
    except ParamError as exc:
        print(f"fjedr: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
