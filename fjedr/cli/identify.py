"""``fjedr identify LOG.csv --kind KIND --out my_rig.toml``: grey-box estimation (:mod:`fjedr.identify.greybox`,
:func:`fjedr.identify.run.run_identify`), validation on ``--validate LOG2`` or the held-out last ``--holdout`` share
of the log, a plant file and a report (``report.html``, ``identification.json``).
"""
from __future__ import annotations

from pathlib import Path

from ..core.argtypes import out_dir, positive_float
from ..core.atomic import write_text
from ..core.params import ParamError, load_plant
from ..identify.log import parse_columns
from ..identify.plantfile import plant_toml
from ..identify.report import write_report
from ..identify.run import KINDS, NOMINAL, SEGMENT, nominal_plant, parse_fixed, run_identify

__all__ = ["add_identify_arguments", "cmd_identify"]


def add_identify_arguments(p) -> None:
    """Options of ``fjedr identify``."""
    p.add_argument("log", help="the log: CSV with time, u[i], theta[i], theta_m[i] (optionally i_a[i])")
    p.add_argument("--kind", choices=KINDS, required=True, help="model kind of the rig")
    p.add_argument("--out", required=True, help="plant file to write (TOML), e.g. my_rig.toml")
    p.add_argument("--nominal", default=None, help="plant whose fixed values (Ra, Km, Kb, La, r, u_max, g0, masses) "
                   "are used (default: " + ", ".join(f"{k} -> {v}" for k, v in NOMINAL.items()) + ")")
    p.add_argument("--fix", default=None, help="own fixed values, e.g. Ra=2.5,Km=0.234,Kb=0.26 (V/A, N*m/A, V*s/rad)")
    p.add_argument("--columns", default=None, help="map log names to ours: theta[1]=arm,theta_m[1]=motor,u[1]=volts,"
                   "time=t")
    p.add_argument("--units", choices=("rad", "deg"), default="rad", help="angle unit of the log (default: rad)")
    p.add_argument("--validate", default=None, metavar="LOG2", help="second log for validation (else the held-out "
                   "end of the log)")
    p.add_argument("--holdout", type=float, default=0.25,
                   help="share of the log held out for validation when there is no --validate (default: 0.25)")
    p.add_argument("--segment", type=positive_float, default=None, help="multiple-shooting segment length in s "
                   "(default: " + ", ".join(f"{k} {v:g}" for k, v in SEGMENT.items()) + ")")
    p.add_argument("--name", default=None, help="name of the identified plant (default: the --out file's stem)")
    p.add_argument("--report", type=out_dir, default=None,
                   help="report folder (default: <out stem>_identification next to --out)")


def cmd_identify(args) -> int:
    """``fjedr identify``: fit, validate, write the plant file and the report; print the combinations."""

    nominal = nominal_plant(args.kind, args.nominal)
    out = Path(args.out)
    if out.suffix != ".toml":
        raise ParamError("--out", "--out", args.out, "must be a .toml plant file")
    name = args.name or "".join(ch if ch.isalnum() else "_" for ch in out.stem)
    if not name.isidentifier():
        name = "rig_" + name
    fixed = parse_fixed(args.fix, nominal.n)
    plant, result = run_identify(args.log, args.kind, nominal, fixed, parse_columns(args.columns), args.units,
                                 args.validate, args.holdout, args.segment, name)
    result["plant_file"] = str(out)
    header = [f"Identified by fjedr identify from {args.log} (kind {args.kind}, nominal {nominal.name}).",
              "Identified combinations (95 % intervals):"]
    header += [f"  {k} = {v['value']:.6g}  [{v['ci95'][0]:.6g}, {v['ci95'][1]:.6g}] {v['unit']}"
               for k, v in result["combinations"].items()]
    header += ["Fixed by convention (not identifiable without the current): " + "; ".join(result["not_identifiable"])]
    header += [f"Validation ({result['validation']['source']}): fit % " +
               ", ".join(f"{x:.2f}" for x in result["validation"]["fit_percent"]) + " (theta..., theta_m...)"]
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(out, plant_toml(plant, header + result["notes"]))
    load_plant(out)                        # what every command will do with it: must load
    report_dir = Path(args.report) if args.report else out.with_name(out.stem + "_identification")
    page = write_report(result, report_dir)
    print(f"{'combination':<22} {'value':>12} {'95 % interval':>29}  unit")
    for k, v in result["combinations"].items():
        print(f"{k:<22} {v['value']:12.6g} [{v['ci95'][0]:12.6g}, {v['ci95'][1]:12.6g}]  {v['unit']}")
    print("not identifiable (fixed): " + "; ".join(result["not_identifiable"]))
    for note in result["notes"]:
        print("note: " + note)
    fp = result["validation"]["fit_percent"]
    print(f"validation ({result['validation']['source']}): fit % theta " +
          ", ".join(f"{x:.2f}" for x in fp[:nominal.n]) + "; theta_m " + ", ".join(f"{x:.2f}" for x in fp[nominal.n:]))
    print(f"wrote {out} and {page} ({result['solver']['seconds']:.1f} s fit)")
    return 0
