"""``fjedr plot``: overlay runs (:func:`fjedr.report.plot.plot_runs`) and list the files written."""
from __future__ import annotations

from pathlib import Path

from ..core.params import ParamError
from ..report.plot import FORMATS, plot_runs, read_result
from ..sim.loop import Result

__all__ = ["add_arguments", "cmd_plot"]


def add_arguments(ap) -> None:
    """The options of ``fjedr plot``."""
    ap.add_argument("results", nargs="+", metavar="RESULT",
                    help="run directory (result.csv + summary.json) or result.csv; several are overlaid")
    ap.add_argument("--out", default="out/plot", help="output directory (default: out/plot/)")
    ap.add_argument("--format", nargs="+", choices=FORMATS, default=["png", "svg"], dest="formats",
                    help="file formats, each figure in each (default: png svg)")
    ap.add_argument("--label", action="append", default=None,
                    help="legend label of each RESULT in order (default: the summary's controller, or the folder name)")


def _label(path: str, res: Result) -> str:
    p = Path(path)
    d = p if p.is_dir() else p.parent
    ctrl = res.summary.get("controller")
    return f"{d.name} ({ctrl})" if ctrl and ctrl != d.name else d.name


def cmd_plot(args) -> int:
    """``fjedr plot``: read the runs, write the figures, list the files."""
    runs = [read_result(p) for p in args.results]
    labels = args.label or []
    if len(labels) not in (0, len(runs)):
        raise ParamError("--label", "--label", str(len(labels)), f"give one label per RESULT ({len(runs)})")
    labelled = [(labels[k] if labels else _label(p, r), r) for k, (p, r) in enumerate(zip(args.results, runs))]
    for path in plot_runs(labelled, args.out, args.formats):
        print(path)
    return 0
