"""The ``fjedr`` command line: the parser (one module of this package per command), ``main`` and its exit codes."""
from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from .._version import __version__
from ..errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, FjedrError
from ..core.console import NORMAL, QUIET, quiet_stderr, set_verbosity
from ..core.extras import missing_extra_message
from ..sim.loop import sample_count
from .ablate import add_ablate_arguments, cmd_ablate
from .analyze import add_analyze_arguments, cmd_analyze
from .build_fmu import add_arguments as add_build_fmu_arguments, cmd_build_fmu
from .campaign import add_arguments as add_campaign_arguments, cmd_campaign
from .cosim import add_arguments as add_cosim_arguments, cmd_cosim
from .excite import add_excite_arguments, cmd_excite
from .identify import add_identify_arguments, cmd_identify
from .map_template import add_arguments as add_map_template_arguments, cmd_map_template
from .plot import add_arguments as add_plot_arguments, cmd_plot
from .reproduce import add_arguments as add_reproduce_arguments, cmd_reproduce
from .simulate import add_arguments as add_simulate_arguments, cmd_simulate
from .tune import add_tune_arguments, cmd_tune_or_study

__all__ = ["main"]


class _OneLineParser(argparse.ArgumentParser):
    """argparse with the usage error as one line, ``fjedr: error: simulate: argument --ts: ...``, exit 2."""

    def error(self, message: str):
        sub = self.prog.partition(" ")[2]
        self.exit(2, f"fjedr: error: {sub + ': ' if sub else ''}{message} (see {self.prog} --help)\n")


COMMANDS = (
    ("simulate", "run the closed loop in-process and write result.csv + summary.json",
     add_simulate_arguments, cmd_simulate),
    ("reproduce", "the paper's experiment (section 5) with the tuned and the paper preset, through the FMUs, with "
     "the linear analysis report of each", add_reproduce_arguments, cmd_reproduce),
    ("build-fmu", "build every FMU (controller per n, plant per model) and an SSP archive per default loop",
     add_build_fmu_arguments, cmd_build_fmu),
    ("cosim", "co-simulate a controller FMU and a plant FMU (fmpy, fixed step)", add_cosim_arguments, cmd_cosim),
    ("map-template", "print a port map to fill in for a plant FMU with its own names (its ports and parameters, "
     "with units)", add_map_template_arguments, cmd_map_template),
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
