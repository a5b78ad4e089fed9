"""From the rows a master recorded to a :class:`fjedr.sim.loop.Result`, and what it knows of the plant.

Shared by fjedr's fmpy master (:mod:`.cosim`) and the external masters (:mod:`.external`):
the number of macro steps, the result of rows 0..N (schema order, V_tracking, the summary at
the controller's samples), the controller FMU's settings, and the plant's parameters for the
summary (from fjedr's parameter file, u_max read back from the FMU, or what a plant FMU without
one exposes: :class:`ExposedPlant`).
"""
from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from ..core.params import PlantParams, load_plant
from ..core.result_schema import ordered
from ..sim.loop import Result, add_tracking_lyapunov, sample_count, summarize
from .slave import Slave

__all__ = ["macro_steps", "plant_model_of", "finish_result", "controller_settings", "ExposedPlant",
           "plant_parameter_values", "plant_params_from_fmu"]


def macro_steps(stop_time: float, step: float) -> int:
    """Macro steps N of a co-simulation (:func:`fjedr.sim.loop.sample_count`: whole, at most MAX_SAMPLES)."""
    return sample_count(stop_time, step, "cosim")


def plant_model_of(md) -> str:
    """The shipped model name of one of fjedr's plant FMUs (``fjedr_plant_<model>``)."""
    return md.modelName.removeprefix("fjedr_plant_")


def finish_result(cols: dict, steps: int, step: float, stop_time: float, plant_params: PlantParams,
                  controller: Mapping[str, float]) -> Result:
    """The result of rows 0..N: schema order, V_tracking, the summary at the controller's samples.

    ``controller``: the controller FMU's settings as run (``Ts``, ``Kb_hat[i]``, where known).
    """
    res = Result(np.arange(steps + 1) * step, cols)
    kb = [controller.get(f"Kb_hat[{i + 1}]") for i in range(plant_params.n)]
    if all(x is not None for x in kb) and isinstance(plant_params, PlantParams):  # needs the plant's D(theta)
        add_tracking_lyapunov(res, plant_params, kb)
    res.columns = ordered(res.columns)
    res.summary = summarize(res, plant_params, step, stop_time, controller_ts=controller.get("Ts", step))
    return res


def controller_settings(md, bindings: Mapping[str, object] | None = None) -> dict[str, float]:
    """``Ts`` and ``Kb_hat[i]`` of a controller FMU: start values of ``md``, then the ``bindings``."""
    out = {v.name: float(v.start) for v in md.modelVariables
           if (v.name == "Ts" or v.name.startswith("Kb_hat[")) and v.start is not None}
    out.update({k: float(v) for k, v in (bindings or {}).items() if k in out})
    return out


@dataclasses.dataclass(frozen=True)
class ExposedPlant:
    """What a plant FMU without a fjedr parameter file tells the summary (:func:`fjedr.sim.loop.summarize`).

    ``name``, ``n`` and the voltage limit ``u_max`` (V per joint, the controller's
    clipping limit); ``joint`` is this object itself, so that ``joint.u_max`` reads
    as it does on a :class:`fjedr.core.params.PlantParams`.
    """

    name: str
    n: int
    u_max: tuple

    @property
    def joint(self) -> "ExposedPlant":
        return self


def plant_parameter_values(pl: Slave) -> dict:
    """The plant FMU's Real, Integer and Boolean parameters as set (what the plant exposes)."""
    out = {}
    for v in pl.md.modelVariables:
        if v.causality != "parameter" or v.type not in ("Real", "Integer", "Boolean"):
            continue
        get = {"Real": pl.fmu.getReal, "Integer": pl.fmu.getInteger, "Boolean": pl.fmu.getBoolean}[v.type]
        out[v.name] = pl.call(f"reading parameter {v.name}", None, get, [v.valueReference])[0]
    return out


def plant_params_from_fmu(pl: Slave, plant_params: PlantParams | None) -> PlantParams | None:
    """The plant's parameters for the summary, with u_max as actually set in the FMU.

    None when none are given and the FMU is not one of fjedr's plants with a shipped model.
    """
    if plant_params is None:
        if "theta_true[1]" not in pl.vars:  # not one of fjedr's plant FMUs
            return None
        try:
            plant_params = load_plant(plant_model_of(pl.md))
        except (ValueError, OSError):  # a plant with fjedr's names whose model is not shipped here
            return None
    names = [f"joint.u_max[{i + 1}]" for i in range(plant_params.n)]
    if all(n in pl.vars for n in names):
        u_max = pl.call("getReal of joint.u_max", None, pl.fmu.getReal, [pl.vars[n].valueReference for n in names])
        plant_params = dataclasses.replace(plant_params,
                                           joint=dataclasses.replace(plant_params.joint, u_max=tuple(u_max)))
    return plant_params

