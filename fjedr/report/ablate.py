"""Ablation of a FAT preset: ``fjedr ablate``.

Which part of the controller does the work?  The preset is run, at Ts = 10 ms from
theta(0) = 0 for 20 s (errors over 10-20 s, as in the acceptance bounds of
:data:`fjedr.core.acceptance.BOUNDS`), in each of these variants, each with every loop
delay asked for (:func:`fjedr.sim.loop.simulate`'s ``delay``):

============================  ==========================================================
as shipped                    the preset file itself
frozen adaptation             every Q = 1e12: the weights stay at their start values
zero priors                   D_hat0 = C_hat0 = g_hat0 = eta_hat0 = 0 (the paper's start)
only g learns                 Q of the other three terms = 1e12 (likewise for eta, D/C)
no D/C learning               Q_D = Q_C = 1e12, the rest as shipped
paper regressor               ``regressor = "measured"`` (dv, v of eq. (7)), the rest as shipped
                              (only when the preset uses ``"desired"``)
no motor model                ``Tm_hat = 0``: the observer's nominal motor is its back-EMF alone and
                              the voltage law has no lead (only when the preset has the observer)
no eta observer               ``tau_eta = 0, Tm_hat = 0``: the voltage law (15) as the paper writes it,
                              the other gains as shipped (only when the preset has the observer)
with model priors             ``models/<plant>.fat_priors.toml`` (only if it exists)
paper gains                   ``models/fat_paper.toml`` (eqs. (39)-(40))
baseline                      the P-PI cascade (``--controller baseline``)
lqg (model-based peer)        the LQG of ``models/<plant>.lqg.toml``, designed for the row's delay
                              (only if it exists; docs/lqg.md)
============================  ==========================================================

A Q of 1e12 (the largest magnitude a parameter may have, :data:`fjedr.core.limits.MAX_MAGNITUDE`)
makes the rate of every weight at least 1e6 times smaller than with the shipped Q (at most 1e6), i.e.
that term does not learn within a run.  Each variant is run on the
nominal plant and, beside it, with the time-varying voltage disturbance
:data:`DISTURBANCE` (phi(t) = 10 % of u_max, sinusoid at 1 Hz, eq. (3)): the
columns ``rms_error_phi``, ``max_abs_error_phi`` and ``meets_bounds_phi``.  The table has one row
per variant and delay, with the per-joint numbers and whether the run meets the
bounds; it is written as CSV, JSON and Markdown (:func:`write_ablation`).
"""
from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..core.acceptance import violations
from ..core.params import MODELS_DIR, PlantParams
from ..core.controller import FatController
from ..core.fat_params import load_controller
from ..core.limits import MAX_MAGNITUDE
from ..core.presets import make_controller
from ..sim.loop import simulate

__all__ = ["FROZEN_Q", "LEARNING", "DISTURBANCE", "disturbed", "variants", "run_variant", "ablate", "markdown_table", "write_ablation"]

FROZEN_Q = MAX_MAGNITUDE
"""Learning weight that stands for "this term does not learn" (rates divided by 1e12)."""
LEARNING = {"g": ("Q_g",), "eta": ("Q_eta",), "D/C": ("Q_D", "Q_C")}
"""The learning terms of the FAT controller and their learning-weight keys."""
PRIOR_KEYS = ("D_hat0", "C_hat0", "g_hat0", "eta_hat0")
DISTURBANCE = {"kind": "sinusoid", "share": 0.1, "frequency": 1.0}
"""The disturbed run of every variant: phi(t) = share * min(u_max) * sin(2 pi frequency t) (V, Hz)."""


def disturbed(plant: PlantParams) -> PlantParams:
    """The plant with the disturbance of :data:`DISTURBANCE`."""
    import dataclasses

    d = dataclasses.replace(plant.disturbance, kind=DISTURBANCE["kind"], frequency=DISTURBANCE["frequency"],
                            amplitude=DISTURBANCE["share"] * float(np.min(plant.joint.u_max)))
    return dataclasses.replace(plant, disturbance=d)


def _freeze(table: dict, keys: Sequence[str]) -> dict:
    t = dict(table)
    for k in keys:
        t[k] = FROZEN_Q
    return t


def variants(table: dict, plant: PlantParams) -> list[tuple[str, object]]:
    """(label, controller) per variant: a FAT table (dict) or a preset spec (str) for ``make_controller``."""
    out: list[tuple[str, object]] = [("as shipped", dict(table))]
    out.append(("frozen adaptation", _freeze(table, [k for ks in LEARNING.values() for k in ks])))
    out.append(("zero priors", {**table, **{k: 0.0 for k in PRIOR_KEYS}}))
    for term, keys in LEARNING.items():
        others = [k for t, ks in LEARNING.items() if t != term for k in ks]
        out.append((f"only {term} learns", _freeze(table, others)))
    out.append(("no D/C learning", _freeze(table, LEARNING["D/C"])))
    if table.get("regressor", "measured") == "desired":
        out.append(("paper regressor (dv, v)", {**table, "regressor": "measured"}))
    if float(table.get("tau_eta", 0.0)) > 0:
        out.append(("no motor model (Tm_hat = 0)", {**table, "Tm_hat": 0.0}))
        out.append(("no eta observer (tau_eta = 0)", {**table, "tau_eta": 0.0, "Tm_hat": 0.0}))
    priors = MODELS_DIR / f"{plant.name}.fat_priors.toml"
    if priors.exists():
        out.append(("with model priors", str(priors)))
    out.append(("paper gains", "paper"))
    out.append(("baseline", "baseline"))
    if (MODELS_DIR / f"{plant.name}.lqg.toml").exists():
        out.append(("lqg (model-based peer)", "lqg"))
    return out


def run_variant(plant: PlantParams, controller, delay: int = 0, ts: float = 0.01,
                stop_time: float = 20.0) -> dict | None:
    """Summary (:func:`fjedr.sim.loop.summarize`) of one run, None if the controller rejects the gains."""

    if isinstance(controller, dict):
        data = {k: v for k, v in controller.items() if k != "controller"}
        p = load_controller(data, plant.n, r=plant.joint.r, u_max=plant.joint.u_max)
        ctrl = FatController(p, plant.n, ts)
    else:
        ctrl = make_controller(controller, plant, ts, delay=delay)[0]   # the LQG designs for the delay
    with np.errstate(all="ignore"):
        try:
            return simulate(plant, ctrl, stop_time=stop_time, ts=ts, delay=delay).summary
        except ValueError as exc:  # the controller refuses a non-finite state: a diverged run
            return {"finite": False, "error": str(exc)}


def _row(label: str, delay: int, s: dict | None, n: int, s_phi: dict | None = None) -> dict:
    nan = [math.nan] * n
    ok = bool(s) and s.get("finite", False)
    ok_phi = bool(s_phi) and s_phi.get("finite", False)
    row = {"variant": label, "delay": delay,
           "rms_error": s["rms_error"] if ok else nan,
           "max_abs_error": s["max_abs_error"] if ok else nan,
           "saturation_fraction_after_2s": s["saturation_fraction_after_2s"] if ok else nan,
           "max_weight_norm": max(s.get("max_weight_norm", {}).values(), default=math.nan) if ok else math.nan,
           "finite": ok}
    row["meets_bounds"] = ok and not violations(s)
    row["violations"] = "; ".join(violations(s)) if ok else "diverged"
    row["rms_error_phi"] = s_phi["rms_error"] if ok_phi else nan
    row["max_abs_error_phi"] = s_phi["max_abs_error"] if ok_phi else nan
    row["meets_bounds_phi"] = ok_phi and not violations(s_phi)
    return row


def ablate(plant: PlantParams, table: dict, delays: Sequence[int] = (0, 1), ts: float = 0.01,
           stop_time: float = 20.0, log: Callable[[str], None] | None = None) -> list[dict]:
    """Every variant of :func:`variants` at every delay: one row dict each (see :func:`_row`)."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    rows = []
    phi_plant = disturbed(plant)
    for label, ctrl in variants(table, plant):
        for d in delays:
            s = run_variant(plant, ctrl, d, ts, stop_time)
            s_phi = run_variant(phi_plant, ctrl, d, ts, stop_time)
            rows.append(_row(label, d, s, plant.n, s_phi))
            r = rows[-1]
            log(f"ablate: {label}, delay {d}: {'meets the bounds' if r['meets_bounds'] else r['violations']}; "
                f"with phi(t): {'meets the bounds' if r['meets_bounds_phi'] else 'does not'}")
    return rows


def _joints(xs, fmt: str) -> str:
    return "/".join("nan" if not math.isfinite(x) else fmt.format(x) for x in xs)


def markdown_table(rows: Sequence[dict]) -> str:
    """The rows as a Markdown table (per joint values separated by /)."""
    lines = ["| variant | delay | rms \\|e\\| [rad] | max \\|e\\| [rad] | saturated after 2 s | max weight norm | "
             "meets bounds | with phi(t): rms / max \\|e\\| [rad] | meets bounds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        w = r["max_weight_norm"]
        lines.append(f"| {r['variant']} | {r['delay']} | {_joints(r['rms_error'], '{:.4f}')} | "
                     f"{_joints(r['max_abs_error'], '{:.4f}')} | "
                     f"{_joints(r['saturation_fraction_after_2s'], '{:.1%}')} | "
                     f"{'nan' if not math.isfinite(w) else f'{w:.3g}'} | {'yes' if r['meets_bounds'] else 'no'} | "
                     f"{_joints(r['rms_error_phi'], '{:.4f}')} / {_joints(r['max_abs_error_phi'], '{:.4f}')} | "
                     f"{'yes' if r['meets_bounds_phi'] else 'no'} |")
    return "\n".join(lines) + "\n"


def write_ablation(rows: Sequence[dict], out_dir, meta: dict) -> Path:
    """``ablation.csv``, ``ablation.json`` (rows plus ``meta``) and ``ablation.md`` in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = len(rows[0]["rms_error"]) if rows else 0
    per_joint = ("rms_error", "max_abs_error", "saturation_fraction_after_2s", "rms_error_phi", "max_abs_error_phi")
    fields = ["variant", "delay"] + [f"{k}[{j + 1}]" for k in per_joint for j in range(n)] + [
        "max_weight_norm", "finite", "meets_bounds", "violations", "meets_bounds_phi"]
    with open(out / "ablation.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            flat = {k: v for k, v in r.items() if k not in per_joint}
            flat.update({f"{k}[{j + 1}]": r[k][j] for k in per_joint for j in range(n)})
            w.writerow(flat)
    (out / "ablation.json").write_text(json.dumps({**meta, "rows": list(rows)}, indent=1))
    (out / "ablation.md").write_text(markdown_table(rows))
    return out
