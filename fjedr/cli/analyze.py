"""``fjedr analyze``: linearised analysis of one run (:mod:`fjedr.analysis`), written as report.html and
analysis.json (:mod:`fjedr.report.analysis_report`); with ``--plant-fmu`` the black-box analysis of a plant FMU
(:mod:`fjedr.analysis.foreign`)."""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable

from ..analysis import analyze, to_jsonable
from ..analysis.foreign import analyze_foreign, default_controller
from ..core.argtypes import int_at_least
from ..core.atomic import write_json
from ..core.params import load_plant
from ..fmi.foreign import FmuPlant
from ..fmi.slave import CosimError
from ..report.analysis_report import verdict_lines, write_report
from .options import add_plant_fmu_arguments, add_run_arguments

__all__ = ["DEFAULT_OUT", "add_analyze_arguments", "cmd_analyze", "cmd_analyze_foreign"]

DEFAULT_OUT = "out/analysis"


def add_analyze_arguments(parser) -> None:
    """The options of ``fjedr analyze`` (see :func:`cmd_analyze`)."""
    parser.add_argument("--plant", default="single_link_rig",
                        help="shipped model name or plant TOML file (default: single_link_rig)")
    parser.add_argument("--controller", default="fat",
                        help="baseline | fat | paper | controller TOML file (default: fat, the tuned preset)")
    add_run_arguments(parser)
    parser.add_argument("--points", type=int_at_least(2), default=50,
                        help="number of linearisation points along the run (default: 50)")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default: {DEFAULT_OUT}/)")
    parser.add_argument("--delay", type=int, choices=(0, 1), default=0,
                        help="samples between command and application, in the run and the sampled loop: 1 = the "
                             "loop a Jacobi master or Simulink co-simulation runs (default: 0)")
    parser.add_argument("--fmu-dir", default=None,
                        help="directory with the plant FMU fjedr_plant_<plant>.fmu (as built by build_fmu.py): "
                             "cross-check the plant linearisation against finite differences of the FMU")

    add_plant_fmu_arguments(parser)


def cmd_analyze(args) -> int:
    """``fjedr analyze``: linearised analysis of one run, written as DIR/report.html and DIR/analysis.json.

    Progress goes to stderr, the verdict lines to stdout.  Returns 0 (the exit
    status does not depend on the verdict).
    """
    if getattr(args, "plant_fmu", None):  # a plant FMU with its own names: black-box sampled analysis

        return cmd_analyze_foreign(args)
    progress = _progress()

    plant = load_plant(args.plant)
    analysis, run = analyze(plant, args.controller, stop_time=args.stop_time, ts=args.ts, points=args.points,
                            return_result=True, fmu_dir=args.fmu_dir, progress=progress,
                            delay=getattr(args, "delay", 0))
    progress("writing the report")
    path = write_report(analysis, run, args.out)
    for line in verdict_lines(analysis):
        print(line)
    print(f"wrote {path} and {Path(args.out) / 'analysis.json'}")
    return 0


def _progress() -> Callable[[str], None]:
    """Progress lines on stderr, each with the seconds since this call."""
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    return progress


def cmd_analyze_foreign(args) -> int:
    """``fjedr analyze --plant-fmu PLANT.fmu --map MAP.toml``: analysis.json and the verdict lines."""
    progress = _progress()

    spec = None if args.controller in ("fat", None) else args.controller
    try:
        with FmuPlant(args.plant_fmu, args.map) as plant:
            ctrl, source = default_controller(plant.n, args.ts, spec)
            points = None if args.points == 50 else args.points  # 50: analyze's default, too many for re-simulation
            a = analyze_foreign(plant, ctrl, stop_time=args.stop_time, ts=args.ts, points=points, progress=progress)
    except CosimError as exc:  # the FMU failed or cannot be connected: its message, exit 1
        print(f"fjedr analyze: error: {exc}", file=sys.stderr)
        return 1
    a["controller"] = source
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "analysis.json", to_jsonable(a))
    w, r = a["worst"], a["run"]
    print(a["verdict"])
    print(f"worst over the points: gm {w['gm_db']:.2f} dB, pm {w['pm']:.1f} deg, delay margin {w['dm'] * 1e3:.1f} ms, "
          f"Ms {w['Ms']:.2f}; {a['saturation']['points_saturated']} of {len(a['points'])} points saturated")
    print(f"run: rms|e| {max(r['rms_error']):.4g} rad, max|e| {max(r['max_abs_error']):.4g} rad over the second half")
    print(f"plant linearised {a['plant_linearisation']}")
    print(f"wrote {out / 'analysis.json'}")
    return 0
