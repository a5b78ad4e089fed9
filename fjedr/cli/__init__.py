"""The ``fjedr`` command line: the parser, one function per command, exit codes."""
from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, FjedrError
from ..analysis import analyze
from ..build.fmu_build import build_all, plant_models
from ..build.native_fmu import build_native
from ..build.native_fmi3 import build_native_controllers_fmi3, build_native_plants_fmi3
from ..build.native_plant_fmu import build_native_plants
from ..build.native.engine import simulate_native
from ..campaign import add_arguments as add_campaign_arguments, cmd_campaign
from ..core.argtypes import int_at_least, out_dir, positive_float
from ..core.extras import missing_extra_message
from ..core.params import ParamError, load_plant
from ..core.presets import make_controller
from ..fmi.cosim import cosim
from ..fmi.portmap import cmd_map_template
from ..fmi.ssp import LOOPS, build_loop_ssp, fmu_parameter_values
from ..report.ablate import add_ablate_arguments, cmd_ablate
from ..report.analysis_report import add_analyze_arguments, cmd_analyze, write_report
from ..report.figures import paper_figures
from ..report.plot import add_arguments as add_plot_arguments, cmd_plot
from ..sim.loop import sample_count, simulate, write_result
from ..identify.cli import add_excite_arguments, add_identify_arguments, cmd_excite, cmd_identify
from ..core.console import NORMAL, QUIET, detail, info, quiet_stderr, set_verbosity
from .cosim import add_arguments as add_cosim_arguments, cmd_cosim
from .tune import add_tune_arguments, cmd_tune_or_study

__all__ = ["main"]

DEFAULT_PLANT = "single_link_rig"
DEFAULT_CONTROLLER = "fat"
"""The controller every command uses unless told otherwise: the plant's tuned FAT preset (models/<plant>.fat.toml)."""
CONTROLLER_HELP = ("fat (the plant's tuned model-free FAT preset, zero initial weights) | fat_priors (the comparison "
                   "preset with initial weights from the nominal model) | paper (the paper's gains, eqs. 39-40) "
                   "| baseline (P-PI cascade) | lqg (model-based peer: discrete LQG from the nominal model, docs/lqg.md) "
                   f"| TOML file (default: {DEFAULT_CONTROLLER})")


def _print_summary(label: str, s: dict) -> None:
    def f(xs, fmt="{:.4f}"):
        return ", ".join(fmt.format(x) for x in xs)

    print(f"{label:<28} rms|e| [rad] {f(s['rms_error'])}   max|e| [rad] {f(s['max_abs_error'])}   "
          f"max|u| [V] {f(s['max_abs_u'], '{:.2f}')}   saturated {f(s['saturation_fraction'], '{:.1%}')}")


def cmd_simulate(args) -> int:
    plant = load_plant(args.plant)
    ctrl, label, kind = make_controller(args.controller, plant, args.ts)
    if args.engine == "native":

        res = simulate_native(plant, ctrl, stop_time=args.stop_time, ts=args.ts)
    else:
        res = simulate(plant, ctrl, stop_time=args.stop_time, ts=args.ts)
    out = write_result(res, args.out, {"controller": label, "controller_kind": kind, "engine": args.engine})
    _print_summary(f"{plant.name} / {label}", res.summary)
    print(f"wrote {out / 'result.csv'} and {out / 'summary.json'}")
    return 0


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
    _print_summary(f"{plant.name} / {label}", res.summary)
    print(f"  -> {run_dir}/result.csv, summary.json, {len(figs)} figures in {out / 'figures'}")
    if fmus:
        print(f"  FMU co-simulation vs in-process loop: max |theta difference| = "
              f"{extra['max_abs_theta_difference_vs_inprocess']:.3g} rad")
    if verdict:
        print(f"  analysis: {verdict}\n  -> {report}")
    return res.summary, verdict


def cmd_reproduce(args) -> int:
    """Section 5 of the paper: single_link_rig, theta(0) = 0, 20 s, Ts = 10 ms, tuned and paper presets."""
    from pathlib import Path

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
        c, a, f = (np.broadcast_to(np.asarray(x, float), (n,)) for x in (ref.offset, ref.amplitude, ref.frequency))
        parts = [f"{c[i]:g} - {a[i]:g} sin(2 pi {f[i]:g} t)" for i in range(n)]
    elif ref.kind == "quintic":
        q0, q1 = (np.broadcast_to(np.asarray(x, float), (n,)) for x in (ref.q0, ref.q1))
        parts = [f"quintic {q0[i]:g} -> {q1[i]:g} rad over {ref.t0:g}-{ref.t1:g} s" for i in range(n)]
    else:
        return "theta_d from the controller's reference input"
    if len(set(parts)) == 1:
        return f"theta_d = {parts[0]}" + (f" on each of the {n} joints" if n > 1 else "")
    return ", ".join(f"theta_d[{i + 1}] = {p}" for i, p in enumerate(parts))


def cmd_build_fmu(args) -> int:
    """Every FMU, and one SSP archive per default loop (the shipped .ssd with its two FMUs)."""

    if args.native:
        paths = build_native(args.out) + build_native_plants(args.out)
        paths += build_native_controllers_fmi3(args.out) + build_native_plants_fmi3(args.out)
    else:
        paths = build_all(args.out, docs=None)
        paths += [build_loop_ssp(loop, args.out) for loop in LOOPS]
    for p in paths:
        print(p)
    return 0


class _OneLineParser(argparse.ArgumentParser):
    """argparse with the usage error as one line, ``fjedr: error: simulate: argument --ts: ...``, exit 2."""

    def error(self, message: str):
        sub = self.prog.partition(" ")[2]
        self.exit(2, f"fjedr: error: {sub + ': ' if sub else ''}{message} (see {self.prog} --help)\n")


def _add_simulate_arguments(sp) -> None:
    sp.add_argument("--plant", default=DEFAULT_PLANT, help="plant TOML file or shipped model name "
                    f"(default: {DEFAULT_PLANT})")
    sp.add_argument("--controller", default=DEFAULT_CONTROLLER, help=CONTROLLER_HELP)
    sp.add_argument("--stop-time", type=positive_float, default=20.0, help="run length in s (default: 20)")
    sp.add_argument("--ts", type=positive_float, default=0.01, help="controller sample time in s (default: 0.01)")
    sp.add_argument("--out", type=out_dir, default="out/simulate", help="output directory (default: out/simulate/)")
    sp.add_argument("--engine", choices=("inprocess", "native"), default="inprocess",
                    help="inprocess: fjedr.sim (numpy, the reference); native: the C controller and C plant in one "
                         "call (FAT on single_link / planar_2link plants; same rows to 1e-12) (default: inprocess)")


def _add_reproduce_arguments(rp) -> None:
    rp.add_argument("--plant", default=DEFAULT_PLANT, help=f"plant (default: {DEFAULT_PLANT}, the paper's rig)")
    rp.add_argument("--stop-time", type=positive_float, default=20.0, help="run length in s (default: 20)")
    rp.add_argument("--ts", type=positive_float, default=0.01, help="controller sample time in s (default: 0.01)")
    rp.add_argument("--engine", choices=("fmu", "inprocess"), default="fmu",
                    help="fmu: build the FMUs into OUT/fmu and co-simulate them with fjedr's fmpy master "
                         "(checked against the in-process loop); inprocess: fjedr.sim.loop only (default: fmu)")
    rp.add_argument("--points", type=int_at_least(0), default=50,
                    help="linearisation points of the analysis report per run, 0 = no report (default: 50)")
    rp.add_argument("--out", type=out_dir, default="out", help="output directory (default: out/)")


def _add_build_fmu_arguments(bp) -> None:
    bp.add_argument("--out", type=out_dir, default="build/fmu", help="output directory (default: build/fmu/)")
    bp.add_argument("--native", action="store_true",
                    help="build the native C FMUs instead: controllers fjedr_controller_native_n<k>.fmu and the "
                         "closed-form plants fjedr_plant_native_<model>.fmu, and both as FMI 3.0 FMUs "
                         "fjedr_controller_native3_n<k>.fmu, fjedr_plant_native3_<model>.fmu (sources, "
                         "linux64 binary; win64 and darwin64 with the ziglang package: pip install 'fjedr[native]')")


def _add_map_template_arguments(mp) -> None:
    mp.add_argument("fmu", help="the plant FMU")


COMMANDS = (
    ("simulate", "run the closed loop in-process and write result.csv + summary.json",
     _add_simulate_arguments, cmd_simulate),
    ("reproduce", "the paper's experiment (section 5) with the tuned and the paper preset, through the FMUs, with "
     "the linear analysis report of each", _add_reproduce_arguments, cmd_reproduce),
    ("build-fmu", "build every FMU (controller per n, plant per model) and an SSP archive per default loop",
     _add_build_fmu_arguments, cmd_build_fmu),
    ("cosim", "co-simulate a controller FMU and a plant FMU (fmpy, fixed step)", add_cosim_arguments, cmd_cosim),
    ("map-template", "print a port map to fill in for a plant FMU with its own names (its ports and parameters, "
     "with units)", _add_map_template_arguments, cmd_map_template),
    ("analyze", "linearised checks of the loop along the run; report.html + analysis.json",
     add_analyze_arguments, cmd_analyze),
    ("tune", "gain assistant: robust search of the FAT gains, checked by the linear analysis; writes a preset",
     add_tune_arguments, cmd_tune_or_study),
    ("ablate", "ablation table of a FAT preset: frozen adaptation, zero priors, each learning term alone, paper "
     "gains, baseline, at delay 0 and 1", add_ablate_arguments, cmd_ablate),
    ("campaign", "run a study (models/studies/*.toml) or the robustness study of the flags on dask workers; "
     "resumable; exit 0 all within bounds, 1 violations/failures, 2 bad input, 130 interrupted",
     add_campaign_arguments, cmd_campaign),
    ("plot", "overlay runs: theta and theta_d, e(t), u with saturation, theta_m, weights",
     add_plot_arguments, cmd_plot),
    ("excite", "design an identification experiment (multisine, PRBS, chirp), checked on the nominal model; "
     "writes the voltage CSV, and with --run/--run-fmu a log", add_excite_arguments, cmd_excite),
    ("identify", "grey-box identification of a rig's log: plant TOML with 95 %% intervals of the identifiable "
     "combinations, validation fit %%, report", add_identify_arguments, cmd_identify),
)
"""The commands of ``fjedr``, in the order of its help: (name, help, function adding its options, function running it)."""


def build_parser() -> argparse.ArgumentParser:
    """The ``fjedr`` parser: one sub-command per entry of :data:`COMMANDS`, and the global flags."""
    ap = _OneLineParser(prog="fjedr", description="Robust adaptive (FAT) control of voltage-saturated "
                                 "flexible-joint electrically driven robots: simulation, FMUs, analysis.")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text, add_arguments, run in COMMANDS:
        sp = sub.add_parser(name, help=help_text)
        add_arguments(sp)
        sp.set_defaults(func=run)
    _add_global_flags(ap, sub)
    return ap


def _add_global_flags(ap: argparse.ArgumentParser, sub) -> None:
    """--version, and -q / -v before or after the command (``fjedr -q simulate`` = ``fjedr simulate -q``)."""
    ap.add_argument("--version", action="version", version=f"fjedr {__version__}")
    for parser, default in [(ap, 0)] + [(p, argparse.SUPPRESS) for p in sub.choices.values()]:
        g = parser.add_mutually_exclusive_group()
        g.add_argument("-q", "--quiet", action="store_true", default=default,
                       help="results and errors only: no progress output")
        g.add_argument("-v", "--verbose", action="count", default=default,
                       help="more progress output (e.g. each analysis step of reproduce)")


def _check_combinations(args) -> None:
    """Options that are valid alone but not together, refused before any work: one ParamError."""

    ts = getattr(args, "ts", None) or getattr(args, "step", None)
    stop_time = getattr(args, "stop_time", None)
    if ts is not None and stop_time is not None:
        sample_count(stop_time, ts, args.command)


# Exit codes (fjedr.errors): 0 done; 1 the run itself failed (RunError: an FMU error, a build that cannot
# be done here, a runaway, a failed check); 2 bad input (InputError: a command line, file, parameter,
# limit); 130 interrupted by SIGINT.  Every one ends in one line on stderr.


def _error(message: str, code: int = EXIT_USAGE) -> int:
    print(f"fjedr: error: {' '.join(str(message).split())}", file=sys.stderr)
    return code


@contextlib.contextmanager
def _one_line_warnings():
    """Warnings of a command (numpy's overflow warnings...) as one line each, after it succeeded.

    Python prints a warning with its source line as it happens, before the error line
    a failing command ends with.  Here they are collected; a command that returns 0
    prints each distinct one as ``fjedr: warning: ...``, one that fails only its error.
    """
    import warnings

    result: list = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default", RuntimeWarning)  # once per location; other filters unchanged
        yield result
    if result and result[0] == EXIT_OK:
        seen = set()
        for w in caught:
            line = f"fjedr: warning: {w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})"
            if line not in seen:
                seen.add(line)
                print(line, file=sys.stderr)


def main(argv=None) -> int:
    """Run one ``fjedr`` command; every expected failure ends in one line on stderr and an exit code.

    A traceback is left only for what is a bug in fjedr itself.
    """

    try:
        ap = build_parser()
        args = ap.parse_args(argv)
        if not getattr(args, "func", None):
            ap.print_help()
            return EXIT_OK
        set_verbosity(QUIET if args.quiet else NORMAL + (args.verbose or 0))
        _check_combinations(args)
        with quiet_stderr(bool(args.quiet)), _one_line_warnings() as result:
            result.append(args.func(args))
            return result[0]
    except KeyboardInterrupt:
        print("fjedr: interrupted (SIGINT); files already written are complete, the one being written was "
              "not replaced", file=sys.stderr)
        return EXIT_INTERRUPTED
    except FjedrError as exc:  # InputError -> 2, RunError -> 1 (fjedr.errors)
        return _error(str(exc), exc.exit_code)
    except ModuleNotFoundError as exc:  # an optional extra (fjedr[urdf], fjedr[campaign]) is not installed

        msg = missing_extra_message(exc)
        if msg is None:
            raise
        return _error(msg)
    except RecursionError:
        return _error("input nested too deeply to be processed")
    except BrokenPipeError:  # output piped into e.g. `head`: the reader left, the work is done
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:  # --out an existing file, an unwritable folder, a full disk ...
        where = f"{exc.filename}: " if exc.filename else ""
        return _error(f"{where}{exc.strerror or exc}")
