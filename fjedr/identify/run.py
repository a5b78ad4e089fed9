"""The identification without files: :func:`run_identify` (estimate, validate), and the nominal plant of a kind.

Used by ``fjedr excite`` and ``fjedr identify`` (:mod:`fjedr.cli.excite`, :mod:`fjedr.cli.identify`).
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from ..core.console import info
from ..core.params import ParamError, PlantParams, joint_vector, load_plant
from . import greybox as gb
from .log import check_excitation, quantum_of, read_log
from .structure import FIXED, NOT_IDENTIFIABLE, check_gravity, structure_for, structure_of

__all__ = ["run_identify", "nominal_plant", "parse_fixed", "NOMINAL", "KINDS", "SEGMENT"]

NOMINAL = {"single_link": "single_link_rig", "planar_2link": "two_link_planar"}
"""The shipped plant whose fixed values (and start values of last resort) a kind uses by default."""

KINDS = ("single_link", "planar_2link", "urdf")

SEGMENT = {"single_link": 4.0, "planar_2link": 2.0}
"""Default multiple-shooting segment per kind, s: shorter segments batch more runs per numpy call (the two-link's
closed-form eq. (1) costs more per step), longer ones give the solver fewer initial states."""


def nominal_plant(kind: str, spec: str | None) -> PlantParams:
    """The nominal plant of a kind (``spec`` or the shipped model of :data:`NOMINAL`), checked for the kind."""
    structure_for(kind)                      # refuses urdf with its reason
    p = load_plant(spec or NOMINAL[kind])
    if p.kind != kind:
        raise ParamError(p.source or spec, "rigid.kind", p.kind, f"the nominal plant must be of --kind {kind}")
    check_gravity(p)
    return p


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
        out[key] = joint_vector(vals, n)
    return out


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
                   "segment_s": f.segment_rows * full.ts, "segments": int(f.X0.shape[0]), "substeps": f.substeps,
                   "input_period_s": None if f.period is None else f.period * full.ts},
        "validation": {"source": val_src, "samples": int(val_log.u.shape[0]), "fit_percent": fitp.tolist(),
                       "x0": x0.tolist(), "residuals": corr, "time": val_log.time, "y": val_log.y, "yhat": Yhat},
        "plant": {"joint." + k: list(getattr(plant.joint, k)) for k in ("K", "J", "B", "Km", "Kb", "Ra", "La")}
        | {"rigid." + fld.name: getattr(plant.rigid, fld.name) for fld in dataclasses.fields(plant.rigid)},
    }
    return plant, result
