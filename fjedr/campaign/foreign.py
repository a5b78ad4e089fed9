"""Robustness campaigns on a plant FMU fjedr did not generate: its port map's parameters perturbed, run by cosim on dask.

The FMU adapters are in :mod:`fjedr.fmi.foreign`, the black-box analysis in :mod:`fjedr.analysis.foreign`; this module
runs :func:`fjedr.fmi.foreign.perturbed_maps` through :func:`fjedr.fmi.cosim.cosim` on a
dask cluster (:func:`fjedr.campaign.execute.cluster_client`) and writes the records.
"""
from __future__ import annotations

import csv
import io
import tempfile
import time as _time
import traceback
from pathlib import Path

from ..fmi.foreign import perturbed_maps
from ..core.acceptance import BOUNDS, violations
from ..core.atomic import strict_json, write_json, write_text
from ..fmi.cosim import cosim
from ..fmi.portmap import PortMap, as_port_map
from .execute import cluster_client

__all__ = ["foreign_campaign", "write_foreign_campaign"]


def _run_fmu_case(name: str, controller_fmu: str, plant_fmu: str, pm: PortMap, values: dict, stop_time: float,
                  step: float) -> dict:
    """One campaign run through :func:`fjedr.fmi.cosim.cosim`; an exception becomes a ``failed`` record."""
    t0 = _time.perf_counter()
    record = {"name": name, "plant": pm.name or Path(plant_fmu).stem, "controller": Path(controller_fmu).name,
              "parameters": values}
    try:
        res = cosim(controller_fmu, plant_fmu, stop_time=stop_time, step=step, port_map=pm)
    except Exception as exc:  # recorded, not fatal: the campaign goes on
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=4))
    else:
        s = dict(res.summary)
        s.pop("plant_parameters", None)
        record.update(status="ok", summary=s)
    record["wall_time_s"] = _time.perf_counter() - t0
    return record


def foreign_campaign(controller_fmu, plant_fmu, port_map, samples: int = 4, rel: float = 0.2, seed: int = 1,
                     stop_time: float = 20.0, step: float = 0.01, workers: int = 2, client=None) -> list[dict]:
    """A robustness campaign on a plant FMU: :func:`perturbed_maps` run by cosim on a dask cluster.

    Records in case order: ``name``, ``status``, the run's ``summary`` (or its
    ``error``) and the perturbed ``parameters``; :func:`write_foreign_campaign` writes them.
    """

    pm = as_port_map(port_map)
    cases = perturbed_maps(pm, samples, rel, seed)
    # without a client: a LocalCluster with dask's scratch space in a private folder
    with cluster_client(None, workers, Path(tempfile.gettempdir()), client) as client:
        futures = [client.submit(_run_fmu_case, name, str(controller_fmu), str(plant_fmu), m, values, stop_time,
                                 step, pure=False) for name, m, values in cases]
        records = []
        for (name, _, values), fut in zip(cases, futures):
            try:
                records.append(fut.result())
            except Exception as exc:  # the worker died with the task
                records.append({"name": name, "status": "failed", "parameters": values,
                                "error": f"{type(exc).__name__}: {exc} (task lost)"})
        return records


def write_foreign_campaign(records: list[dict], out_dir, relax: float = 1.0) -> Path:
    """``campaign.csv`` (one row per run, worst joint) and ``campaign.json`` (the full records), atomically."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fields = ["name", "status", *BOUNDS, "max_abs_u", "violations", "error"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, restval="")
    w.writeheader()
    for r in records:
        row = {"name": r["name"], "status": r["status"], "error": r.get("error", "")}
        s = r.get("summary")
        if s:
            row.update({k: max(s[k]) for k in BOUNDS}, max_abs_u=max(s["max_abs_u"]),
                       violations="; ".join(violations(s, relax)))
            if row["violations"]:
                row["status"] = "violation"
        w.writerow(row)
    write_text(out / "campaign.csv", buf.getvalue())
    data, _ = strict_json({"relax": relax, "bounds": BOUNDS, "records": records})
    write_json(out / "campaign.json", data)
    return out
