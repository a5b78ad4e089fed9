"""``fjedr excite`` and ``fjedr identify``: argument setup and handlers.

``fjedr excite --kind KIND``: design an excitation, check it on the nominal model, write
``excitation.csv`` (time, u[i]) and ``experiment.json``; ``--run PLANT`` or ``--run-fmu FMU``
also runs it and writes ``log.csv`` (time, u[i], theta[i], theta_m[i] as the sensors give them).

``fjedr identify LOG.csv --kind KIND --out my_rig.toml``: grey-box estimation
(:mod:`fjedr.identify.greybox`), validation on ``--validate LOG2`` or the held-out last
``--holdout`` share of the log, a plant file and a report (``report.html``,
``identification.json``).
"""
from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from ..core.argtypes import int_at_least, out_dir, positive_float
from ..core.atomic import strict_json, write_text
from ..core.console import info
from ..core.params import ParamError, PlantParams, load_plant
from .structure import check_gravity, structure_for
from .experiment import (Experiment, check_limits, excitation, log_of_result, run_fmu, run_in_process,
                             write_log, write_voltage_csv)
from . import greybox as gb
from .log import check_excitation, quantum_of, read_log
from .structure import FIXED, NOT_IDENTIFIABLE, structure_of
from .log import parse_columns
from .plantfile import plant_toml
from .report import write_report

__all__ = ["add_excite_arguments", "add_identify_arguments", "cmd_excite", "cmd_identify", "run_identify",
           "NOMINAL", "parse_fixed"]

NOMINAL = {"single_link": "single_link_rig", "planar_2link": "two_link_planar"}
"""The shipped plant whose fixed values (and start values of last resort) a kind uses by default."""

KINDS = ("single_link", "planar_2link", "urdf")

SEGMENT = {"single_link": 4.0, "planar_2link": 2.0}
"""Default multiple-shooting segment per kind, s: shorter segments batch more runs per numpy call (the two-link's
closed-form eq. (1) costs more per step), longer ones give the solver fewer initial states."""


def _band(text: str) -> tuple[float, float]:
    import argparse

    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be F_LO,F_HI in Hz, e.g. 0.1,5") from None
    return lo, hi


def _nominal(kind: str, spec: str | None) -> PlantParams:

    structure_for(kind)                      # refuses urdf with its reason
    p = load_plant(spec or NOMINAL[kind])
    if p.kind != kind:
        raise ParamError(p.source or spec, "rigid.kind", p.kind, f"the nominal plant must be of --kind {kind}")
    check_gravity(p)
    return p


# --------------------------------------------------------------------------- excite
def add_excite_arguments(p) -> None:
    """Options of ``fjedr excite``."""
    p.add_argument("--kind", choices=KINDS, default="single_link", help="model kind (default: single_link)")
    p.add_argument("--plant", default=None, help="nominal plant the limits are checked on (default: the shipped "
                   "model of the kind: " + ", ".join(f"{k} -> {v}" for k, v in NOMINAL.items()) + ")")
    p.add_argument("--signal", choices=("multisine", "prbs", "chirp"), default="multisine",
                   help="excitation shape (default: multisine)")
    p.add_argument("--band", type=_band, default=(0.1, 5.0), help="F_LO,F_HI in Hz (default: 0.1,5)")
    p.add_argument("--amplitude", type=positive_float, default=None,
                   help="peak voltage in V (default: 25 %% of u_max)")
    p.add_argument("--duration", type=positive_float, default=60.0, help="length in s (default: 60)")
    p.add_argument("--ts", type=positive_float, default=0.01, help="sample time in s (default: 0.01)")
    p.add_argument("--seed", type=int_at_least(0), default=1, help="seed of the phases / register (default: 1)")
    p.add_argument("--period", type=positive_float, default=20.0,
                   help="multisine period in s: frequency grid 1/period (default: 20)")
    p.add_argument("--loop-kp", type=float, default=0.0,
                   help="stabilising motor-angle loop u = u_exc + KP (theta_m(0) - theta_m), V/rad (default: 0, "
                        "open loop)")
    p.add_argument("--theta-max", type=positive_float, default=1.2,
                   help="largest |theta| allowed on the nominal model, rad (default: 1.2)")
    p.add_argument("--theta-m-max", type=positive_float, default=None,
                   help="largest |theta_m| allowed, rad, motor side (default: 2 theta-max / r)")
    p.add_argument("--run", default=None, metavar="PLANT",
                   help="also run the experiment on this plant model (file or shipped name; its sensors) -> log.csv")
    p.add_argument("--run-fmu", default=None, metavar="FMU", help="also run it on this plant FMU -> log.csv")
    p.add_argument("--map", default=None, help="port map of --run-fmu (default: fjedr's own names)")
    p.add_argument("--out", type=out_dir, default="out/excite", help="output folder (default: out/excite/)")


def cmd_excite(args) -> int:
    """``fjedr excite``: design, check on the nominal model, write; optionally run (see the module docstring)."""

    nominal = _nominal(args.kind, args.plant)
    u_max = np.asarray(nominal.joint.u_max, float)
    amp = args.amplitude if args.amplitude is not None else 0.25 * float(u_max.min())
    exp = Experiment(args.signal, args.band[0], args.band[1], amp, args.duration, args.ts, args.seed, args.period,
                     args.loop_kp)
    exp.check(u_max)
    thm_max = args.theta_m_max if args.theta_m_max is not None else 2 * args.theta_max / nominal.vec("r")
    t, u = excitation(exp, nominal.n)
    nom_run = run_in_process(nominal, exp, u)
    got = check_limits(nom_run, nominal.n, u_max, args.theta_max, thm_max)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = write_voltage_csv(out / "excitation.csv", t, u)
    meta = {"experiment": dataclasses.asdict(exp), "kind": args.kind, "nominal_plant": nominal.name,
            "law": "u = sat(u_exc + kp (theta_m(0) - theta_m))" if exp.kp else "u = u_exc (open loop)",
            "limits": {"theta_max": args.theta_max, "theta_m_max": np.broadcast_to(thm_max, (nominal.n,)).tolist(),
                       "u_max": u_max.tolist()}, "nominal_run": got}
    print(f"wrote {csv_path} ({t.size} samples, {exp.signal} {exp.f_lo:g}-{exp.f_hi:g} Hz, peak {amp:g} V); on "
          f"{nominal.name}: max|theta| {', '.join(f'{x:.3f}' for x in got['max_abs_theta'])} rad, max|theta_m| "
          f"{', '.join(f'{x:.3f}' for x in got['max_abs_theta_m'])} rad")
    if args.run or args.run_fmu:
        if args.run:
            plant = load_plant(args.run)
            if plant.n != nominal.n:
                raise ParamError(plant.source, "n", plant.n, f"--run needs a plant with n = {nominal.n}")
            res = run_in_process(plant, exp, u)
            meta["run"] = plant.source or plant.name
        else:
            res = run_fmu(args.run_fmu, args.map, exp, u, u_max)
            meta["run"] = str(args.run_fmu)
        log = write_log(out / "log.csv", *log_of_result(res, nominal.n))
        print(f"wrote {log} (the experiment run on {meta['run']}, sensors included)")
    clean, _ = strict_json(meta)
    write_text(out / "experiment.json", json.dumps(clean, indent=1) + "\n")
    return 0


# --------------------------------------------------------------------------- identify
def parse_fixed(text: str | None, n: int) -> dict:
    """``"Ra=2.5,Km=0.234"`` (scalars, or ``Ra=2.5;2.1`` per joint) -> {"Ra": array(n)}; only Ra, Km, Kb, La."""
    out = {}
    for part in (text or "").split(","):
        if not part.strip():
            continue
        key, eq, val = part.partition("=")
        key = key.strip()
        if key not in ("Ra", "Km", "Kb", "La") or not eq:
            raise ParamError("--fix", "--fix", part, "each entry must be Ra|Km|Kb|La=VALUE (VALUE;VALUE per joint)")
        try:
            vals = np.array([float(x) for x in val.split(";")])
        except ValueError:
            raise ParamError("--fix", f"--fix {key}", val, "must be a number (or numbers separated by ;)") from None
        if vals.size not in (1, n) or not np.all(np.isfinite(vals) & (vals > 0)):
            raise ParamError("--fix", f"--fix {key}", val, f"must be 1 or {n} positive finite numbers")
        out[key] = np.broadcast_to(vals, (n,)).copy()
    return out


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


def run_identify(log_path, kind: str, nominal: PlantParams, fixed: dict | None = None, columns=None,
                 units: str = "rad", validate=None, holdout: float = 0.25, segment: float | None = None,
                 name: str = "identified") -> tuple[PlantParams, dict]:
    """The whole ``identify`` computation without files: (identified plant, result dictionary for the report)."""

    st = structure_of(nominal)
    full = read_log(log_path, st.n, columns, units)
    check_excitation(full, nominal.joint.u_max)
    if full.i_a is not None:
        info("note: the log has i_a columns; this version fits theta and theta_m only (the current is not used)")
    if validate:
        fit_log, val_log, val_src = full, read_log(validate, st.n, columns, units), str(validate)
        check_excitation(val_log, nominal.joint.u_max)
    else:
        if not 0.05 <= holdout <= 0.5:
            raise ParamError("--holdout", "--holdout", holdout, "must be in [0.05, 0.5] (share of the log)")
        N = full.u.shape[0]
        k = int(round(N * (1 - holdout)))
        fit_log, val_log = full.segment(0, k), full.segment(k, N)
        val_src = f"held-out last {holdout:.0%} of the log (rows {k}-{N - 1})"
    t0 = time.perf_counter()
    f = gb.fit(fit_log, st, nominal, fixed, segment=segment or SEGMENT[kind])
    seconds = time.perf_counter() - t0
    q = [quantum_of(full.theta[:, i]) for i in range(st.n)], [quantum_of(full.theta_m[:, i]) for i in range(st.n)]
    meas = dataclasses.replace(nominal.measurement, quantum=max(q[0]), quantum_m=max(q[1]), noise_std=0.0)
    exact = st.plant(f.c, nominal, fixed, physical=False)
    plant = dataclasses.replace(st.plant(f.c, nominal, fixed, physical=True, name=name), measurement=meas,
                                description=f"identified from {Path(str(log_path)).name} by fjedr identify ({kind})")
    Yhat, x0 = gb.simulate_log(exact, val_log, m=f.substeps)
    fitp = gb.fit_percent(val_log.y, Yhat)
    corr = gb.correlations(val_log.y - Yhat, val_log.u)
    fx = {k: (fixed or {}).get(k, nominal.vec(k)).tolist() for k in ("Ra", "Km", "Kb", "La")}
    fx.update({"r": list(nominal.joint.r), "u_max": list(nominal.joint.u_max), "g0": nominal.rigid.g0})
    fx["masses"] = ({"m": plant.rigid.m} if kind == "single_link" else {"m1": plant.rigid.m1, "m2": plant.rigid.m2})
    adjusted = [k for k, v in fx["masses"].items() if v != getattr(nominal.rigid, k)]
    notes = []
    if adjusted:
        notes.append(f"mass {', '.join(adjusted)} raised from the nominal value so that the link inertia is >= 0")
    if np.any(np.array(plant.joint.B) != np.array(exact.joint.B)):
        notes.append("B Ra/Km + Kb came out below the fixed Kb: B written as 0 (fix a smaller Kb with --fix)")
    unid = list(NOT_IDENTIFIABLE)
    if not st.gravity:
        unid[3] = "the split of the link's D into m lc^2 and I (no gravity torque): m and lc kept, I makes up D"
    if kind == "planar_2link":
        unid[0] += "; Km[2]/Ra[2] follows from K[2]/K[1] and is written with the fixed Ra[2]"
    result = {
        "name": name, "kind": kind, "n": st.n, "log": str(log_path), "ts": full.ts,
        "samples_fitted": int(fit_log.u.shape[0]), "combinations": f.as_dict(),
        "correlation": f.corr.tolist(), "sigma": f.sigma.tolist(), "fixed_by_convention": list(FIXED),
        "fixed": fx, "not_identifiable": unid, "notes": notes,
        "solver": {"status": f.status, "nfev": f.nfev, "njev": f.njev, "seconds": seconds,
                   "segment_s": f.segment_rows * full.ts, "segments": int(f.X0.shape[0]), "substeps": f.substeps},
        "validation": {"source": val_src, "samples": int(val_log.u.shape[0]), "fit_percent": fitp.tolist(),
                       "x0": x0.tolist(), "residuals": corr, "time": val_log.time, "y": val_log.y, "yhat": Yhat},
        "plant": {"joint." + k: list(getattr(plant.joint, k)) for k in ("K", "J", "B", "Km", "Kb", "Ra", "La")}
        | {"rigid." + fld.name: getattr(plant.rigid, fld.name) for fld in dataclasses.fields(plant.rigid)},
    }
    return plant, result


def cmd_identify(args) -> int:
    """``fjedr identify``: fit, validate, write the plant file and the report; print the combinations."""

    nominal = _nominal(args.kind, args.nominal)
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
