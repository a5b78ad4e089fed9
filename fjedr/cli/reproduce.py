"""``fjedr reproduce``: the paper's experiment (section 5) with the tuned and the paper preset, through the FMUs,
with the linear analysis report of each."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis import analyze
from ..build.fmu_build import build_all, plant_models
from ..core.argtypes import int_at_least, out_dir
from ..core.console import detail, info
from ..core.params import ParamError, joint_vector, load_plant
from ..core.presets import make_controller
from ..fmi.cosim import cosim
from ..fmi.ssp import fmu_parameter_values
from ..report.analysis_report import write_report
from ..report.figures import paper_figures
from ..sim.loop import simulate, write_result
from .options import DEFAULT_PLANT, add_run_arguments
from .simulate import print_summary

__all__ = ["add_arguments", "cmd_reproduce", "REPRODUCE_PRESETS"]


def add_arguments(rp) -> None:
    """The options of ``fjedr reproduce``."""
    rp.add_argument("--plant", default=DEFAULT_PLANT, help=f"plant (default: {DEFAULT_PLANT}, the paper's rig)")
    add_run_arguments(rp)
    rp.add_argument("--engine", choices=("fmu", "inprocess"), default="fmu",
                    help="fmu: build the FMUs into OUT/fmu and co-simulate them with fjedr's fmpy master "
                         "(checked against the in-process loop); inprocess: fjedr.sim.loop only (default: fmu)")
    rp.add_argument("--points", type=int_at_least(0), default=50,
                    help="linearisation points of the analysis report per run, 0 = no report (default: 50)")
    rp.add_argument("--out", type=out_dir, default="out", help="output directory (default: out/)")


REPRODUCE_PRESETS = (("fat", "tuned"), ("paper", "paper"))
"""(controller spec, run label) of the two runs of ``fjedr reproduce``."""


def _check_fmu_plant(plant) -> None:
    """The FMU engine of ``reproduce`` needs a shipped model (its plant FMU); else one line, exit 2."""

    if plant.name not in plant_models():
        raise ParamError("--plant", "--plant", plant.name, "the FMU engine needs a shipped model "
                         f"({', '.join(plant_models())}); use --engine inprocess for a plant file")


def _reproduce_fmus(plant, out):
    """Build the controller FMU for plant.n joints and the plant FMU into ``out`` (fresh every time)."""

    _check_fmu_plant(plant)
    info(f"building the FMUs into {out} ...")
    ctrl_fmu, plant_fmu = build_all(out, docs=None, n_values=(plant.n,), models=[plant.name])
    return ctrl_fmu, plant_fmu


def _reproduce_run(plant, preset: str, label: str, args, fmus, out):
    """One run of ``fjedr reproduce``: the in-process loop (with the analysis when asked), the FMUs, the files.

    Returns the run's summary and the analysis verdict (None without analysis).
    """

    ctrl, _, kind = make_controller(preset, plant, args.ts)
    extra = {"controller": label, "controller_kind": kind, "engine": args.engine}
    verdict = None
    if args.points > 0:
        info(f"  linearising the loop at {args.points} points ...")
        # analyze runs the in-process loop itself; that run is the oracle of the FMU check too
        analysis, oracle = analyze(plant, preset, stop_time=args.stop_time, ts=args.ts, points=args.points,
                                   return_result=True, progress=detail)
        report = write_report(analysis, oracle, out / label / "analysis")
        verdict = analysis["verdict"]
        extra["analysis_verdict"] = verdict
        extra["analysis_reasons"] = analysis.get("verdict_reasons", [])
    else:
        oracle = simulate(plant, ctrl, stop_time=args.stop_time, ts=args.ts)
    res = oracle
    if fmus:
        start = {"Ts": args.ts, **fmu_parameter_values(ctrl.params)}
        res = cosim(fmus[0], fmus[1], stop_time=args.stop_time, step=args.ts, order="gauss-seidel",
                    parameters={"controller": start})
        extra["fmus"] = [str(p) for p in fmus]
        extra["max_abs_theta_difference_vs_inprocess"] = float(
            np.max(np.abs(res.joint("theta", plant.n) - oracle.joint("theta", plant.n))))
    run_dir = write_result(res, out / label, extra)
    figs = paper_figures(res, out / "figures", label, plant.joint.u_max)
    print_summary(f"{plant.name} / {label}", res.summary)
    print(f"  -> {run_dir}/result.csv, summary.json, {len(figs)} figures in {out / 'figures'}")
    if fmus:
        print(f"  FMU co-simulation vs in-process loop: max |theta difference| = "
              f"{extra['max_abs_theta_difference_vs_inprocess']:.3g} rad")
    if verdict:
        print(f"  analysis: {verdict}\n  -> {report}")
    return res.summary, verdict


def cmd_reproduce(args) -> int:
    """Section 5 of the paper: single_link_rig, theta(0) = 0, 20 s, Ts = 10 ms, tuned and paper presets."""
    plant = load_plant(args.plant)
    out = Path(args.out)
    if args.engine == "fmu":
        _check_fmu_plant(plant)
    ref = make_controller(REPRODUCE_PRESETS[0][0], plant, args.ts)[0].params.reference
    info(f"Reproducing the experiment of section 5 on {plant.name}: {_reference_text(ref, plant.n)}, "
         f"theta(0) = 0, {args.stop_time:g} s, Ts = {args.ts * 1e3:g} ms, engine: {args.engine}")
    fmus = _reproduce_fmus(plant, out / "fmu") if args.engine == "fmu" else None
    rows = [(label, *_reproduce_run(plant, preset, label, args, fmus, out)) for preset, label in REPRODUCE_PRESETS]
    print("\nrun      joint  rms|e| [rad]  max|e| [rad]  max|u| [V]  saturated after 2 s  linear analysis")
    for label, s, verdict in rows:
        for i in range(plant.n):
            print(f"{label:<8} {i + 1:5d} {s['rms_error'][i]:13.4f}  {s['max_abs_error'][i]:12.4f}  "
                  f"{s['max_abs_u'][i]:10.2f}  {s['saturation_fraction_after_2s'][i]:19.1%}  "
                  f"{(verdict or '-') if i == 0 else ''}")
    return 0


def _reference_text(ref, n: int) -> str:
    """theta_d(t) of a :class:`fjedr.core.reference.ReferenceParams`, as ``reproduce`` prints it (per joint if they differ)."""
    if ref.kind == "sinusoid":
        c, a, f = (joint_vector(x, n) for x in (ref.offset, ref.amplitude, ref.frequency))
        parts = [f"{c[i]:g} - {a[i]:g} sin(2 pi {f[i]:g} t)" for i in range(n)]
    elif ref.kind == "quintic":
        q0, q1 = (joint_vector(x, n) for x in (ref.q0, ref.q1))
        parts = [f"quintic {q0[i]:g} -> {q1[i]:g} rad over {ref.t0:g}-{ref.t1:g} s" for i in range(n)]
    else:
        return "theta_d from the controller's reference input"
    if len(set(parts)) == 1:
        return f"theta_d = {parts[0]}" + (f" on each of the {n} joints" if n > 1 else "")
    return ", ".join(f"theta_d[{i + 1}] = {p}" for i, p in enumerate(parts))
