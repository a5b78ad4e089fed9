"""Campaigns: many closed-loop runs (perturbed plants, disturbances) on a dask.distributed cluster.

A campaign is a list of :class:`Case` (a plant, a controller spec, the run settings);
:func:`run_campaign` runs them on a ``dask.distributed`` cluster (a
``LocalCluster`` of worker processes unless a client is given) and returns one
record per case, in case order.  A case that raises is recorded with its error
text (``status = "failed"``), never fatal to the campaign; a run that diverges
(non-finite states) is a completed run whose record says ``finite = false``.

:func:`robustness_cases` builds the robustness study of the controller issue:
the nominal plant, ``count`` seeded plants with every uncertain parameter off by
up to +-``rel`` (:func:`fjedr.params.perturb_plant`), and the nominal plant with a
constant disturbance phi of ``disturbance`` * u_max.  :func:`violations` checks a
run summary against the tracking bounds (:data:`BOUNDS`), optionally relaxed.

Command line: ``fjedr campaign --plant single_link_rig --controller fat --samples 20``.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from .argtypes import int_at_least, positive_float
from .params import DisturbanceParams, PlantParams, load_plant, perturb_plant

__all__ = ["Case", "BOUNDS", "WEIGHT_BOUND", "violations", "disturbed_plant", "robustness_cases", "run_case",
           "run_campaign", "write_campaign", "add_arguments", "cmd_campaign"]

BOUNDS = {"rms_error": 0.02, "max_abs_error": 0.05, "saturation_fraction_after_2s": 0.05}
"""Tracking bounds of the controller issue (rad, rad, share of samples), per joint, errors over 10-20 s."""

WEIGHT_BOUND = 1e3
"""A weight-matrix norm above this counts as unbounded (divergent adaptation)."""


@dataclasses.dataclass(frozen=True)
class Case:
    """One closed-loop run of a campaign."""

    name: str
    plant: PlantParams
    controller: str = "fat"
    stop_time: float = 20.0
    ts: float = 0.01
    delay: int = 0
    """Samples between command and application (:func:`fjedr.sim.simulate`)."""


def violations(summary: dict, relax: float = 1.0) -> list[str]:
    """The bounds of :data:`BOUNDS` (times ``relax``) a run summary violates, as readable text."""
    if not summary.get("finite", False):
        return ["states not finite (the run diverged)"]
    out = [f"{key} = {max(summary[key]):.4g} > {relax * bound:.4g}"
           for key, bound in BOUNDS.items() if max(summary[key]) > relax * bound]
    out += [f"max_abs_u[{i + 1}] = {u:.4g} V > u_max = {um:.4g} V"
            for i, (u, um) in enumerate(zip(summary.get("max_abs_u", ()), summary.get("u_max", ()))) if u > um]
    worst_w = max(summary.get("max_weight_norm", {}).values(), default=0.0)
    if not worst_w < WEIGHT_BOUND:
        out.append(f"max weight norm = {worst_w:.4g} >= {WEIGHT_BOUND:g}")
    return out


def disturbed_plant(plant: PlantParams, share: float) -> PlantParams:
    """``plant`` with a constant disturbance phi of ``share`` times its smallest u_max (V)."""
    amp = float(share * np.min(plant.joint.u_max))
    return dataclasses.replace(plant, disturbance=DisturbanceParams(kind="constant", amplitude=amp))


def robustness_cases(plant: PlantParams, controller: str = "fat", count: int = 20, rel: float = 0.2,
                     disturbance: float = 0.1, seed: int = 1, stop_time: float = 20.0,
                     ts: float = 0.01, delay: int = 0) -> list[Case]:
    """Nominal, ``count`` perturbed plants (seeds seed .. seed+count-1) and the disturbed nominal plant.

    A preset name (``fat``: the tuned preset of ``plant``) is resolved to its file once,
    so that every perturbed plant runs the nominal plant's preset.
    """
    from .presets import controller_file

    preset = controller_file(controller, plant) if controller in ("fat", "fat_priors", "paper") else None
    controller = str(preset) if preset else controller
    cases = [Case("nominal", plant, controller, stop_time, ts, delay)]
    cases += [Case(f"perturbed_{s}", perturb_plant(plant, rel, s), controller, stop_time, ts, delay)
              for s in range(seed, seed + count)]
    if disturbance > 0:
        disturbed = disturbed_plant(plant, disturbance)
        cases.append(Case(f"disturbance_{disturbed.disturbance.amplitude:g}V", disturbed, controller, stop_time, ts,
                          delay))
    return cases


def run_case(case: Case) -> dict:
    """Run one case in this process; any exception becomes a ``failed`` record."""
    from .presets import make_controller
    from .sim import simulate

    t0 = time.perf_counter()
    record = {"name": case.name, "plant": case.plant.name, "controller": case.controller}
    try:
        ctrl, _, _ = make_controller(case.controller, case.plant, case.ts)
        summary = simulate(case.plant, ctrl, stop_time=case.stop_time, ts=case.ts, delay=case.delay).summary
    except Exception as exc:  # recorded, not fatal: the campaign goes on
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                      traceback=traceback.format_exc(limit=4))
    else:
        record.update(status="ok", summary=summary)
    record["wall_time_s"] = time.perf_counter() - t0
    return record


def run_campaign(cases: list[Case], client=None, workers: int = 2, progress: bool = True) -> list[dict]:
    """Run every case on a dask.distributed cluster; records in case order.

    ``client``: an existing ``dask.distributed.Client``; otherwise a LocalCluster with
    ``workers`` single-threaded worker processes is started and closed here.  A task
    lost with its worker (e.g. the worker process died) is recorded as failed too.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    own = client is None
    if own:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    try:
        futures = {client.submit(run_case, case, pure=False): i for i, case in enumerate(cases)}
        records: list[dict | None] = [None] * len(cases)
        for done, fut in enumerate(as_completed(futures), 1):
            i = futures[fut]
            try:
                records[i] = fut.result()
            except Exception as exc:
                records[i] = {"name": cases[i].name, "plant": cases[i].plant.name,
                              "controller": cases[i].controller, "status": "failed",
                              "error": f"{type(exc).__name__}: {exc} (task lost)"}
            if progress:
                r = records[i]
                print(f"[{done}/{len(cases)}] {r['name']}: {r['status']}", file=sys.stderr, flush=True)
        return records
    finally:
        if own:
            client.close()
            cluster.close()


def _row(record: dict, relax: float) -> dict:
    row = {"name": record["name"], "status": record["status"], "error": record.get("error", "")}
    s = record.get("summary")
    if s:
        for key in BOUNDS:
            row[key] = max(s[key])
        row["max_abs_u"] = max(s["max_abs_u"])
        row["finite"] = s["finite"]
        row["violations"] = "; ".join(violations(s, relax))
    return row


def write_campaign(records: list[dict], out_dir, relax: float = 1.0) -> Path:
    """``campaign.csv`` (one row per case, worst joint) and ``campaign.json`` (full records)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [_row(r, relax) for r in records]
    fields = ["name", "status", *BOUNDS, "max_abs_u", "finite", "violations", "error"]
    with open(out / "campaign.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(rows)
    (out / "campaign.json").write_text(json.dumps({"relax": relax, "bounds": BOUNDS, "records": records},
                                                  indent=1, default=float))
    return out


def add_arguments(ap) -> None:
    """The ``fjedr campaign`` options."""
    ap.add_argument("--plant", default="single_link_rig", help="plant TOML file or model name (default: single_link_rig)")
    ap.add_argument("--controller", default="fat", help="baseline | fat | paper | TOML file (default: fat)")
    ap.add_argument("--samples", type=int_at_least(0), default=20, help="number of perturbed plants (default: 20)")
    ap.add_argument("--rel", type=positive_float, default=0.2, help="relative parameter perturbation (default: 0.2 = +-20 %%)")
    ap.add_argument("--disturbance", type=float, default=0.1,
                    help="constant disturbance as a share of u_max, 0 = none (default: 0.1)")
    ap.add_argument("--relax", type=positive_float, default=2.0, help="factor on the tracking bounds (default: 2)")
    ap.add_argument("--seed", type=int, default=1, help="first perturbation seed (default: 1)")
    ap.add_argument("--stop-time", type=positive_float, default=20.0, help="run length in s (default: 20)")
    ap.add_argument("--ts", type=positive_float, default=0.01, help="controller sample time in s (default: 0.01)")
    ap.add_argument("--delay", type=int, choices=(0, 1), default=0,
                    help="samples between command and application, 0 or 1 (default: 0)")
    ap.add_argument("--workers", type=int_at_least(1), default=2, help="dask worker processes (default: 2)")
    ap.add_argument("--out", default="out/campaign", help="output directory (default: out/campaign/)")
    from .foreign import add_arguments as add_foreign_arguments

    add_foreign_arguments(ap)
    ap.add_argument("--controller-fmu", default=None, metavar="FMU",
                    help="with --plant-fmu: the controller FMU (default: build/fmu/fjedr_controller_n1.fmu)")


def cmd_campaign(args) -> int:
    """Run the robustness campaign; exit 0 when every case ran and met the (relaxed) bounds, else 1."""
    if getattr(args, "plant_fmu", None):  # a plant FMU through its port map: fjedr.foreign
        from .foreign import cmd_campaign_foreign

        return cmd_campaign_foreign(args)
    plant = load_plant(args.plant)
    cases = robustness_cases(plant, args.controller, args.samples, args.rel, args.disturbance, args.seed,
                             args.stop_time, args.ts, args.delay)
    print(f"campaign: {len(cases)} runs of {args.controller} on {plant.name} (+-{args.rel:.0%} parameters, "
          f"disturbance {args.disturbance:.0%} of u_max) on {args.workers} dask workers", flush=True)
    records = run_campaign(cases, workers=args.workers)
    out = write_campaign(records, args.out, args.relax)
    ok = [r for r in records if r["status"] == "ok"]
    bad = {r["name"]: violations(r["summary"], args.relax) for r in ok}
    bad = {k: v for k, v in bad.items() if v}
    failed = [r for r in records if r["status"] != "ok"]
    if ok:
        worst = {key: max(max(r["summary"][key]) for r in ok) for key in BOUNDS}
        print("worst over the completed runs: rms|e| {rms_error:.4f} rad, max|e| {max_abs_error:.4f} rad, "
              "saturated after 2 s {saturation_fraction_after_2s:.1%}".format(**worst))
    print(f"{len(ok) - len(bad)}/{len(cases)} runs meet the bounds x{args.relax:g}; {len(bad)} violate, "
          f"{len(failed)} failed -> {out / 'campaign.csv'}")
    for name, v in bad.items():
        print(f"  {name}: {'; '.join(v)}")
    for r in failed:
        print(f"  {r['name']}: failed: {r['error']}")
    return 0 if not bad and not failed else 1
